"""report.html beside report.md: the same report as one page that needs no network, with interactive
plots (docs/html-report.md).

The page is report.md rendered (the ``markdown`` package: its tables become HTML tables, its figures
and figures/animation.gif stay linked relative to the run folder, as in report.md), with each run's
interactive plots under its section's heading, drawn by plotly.js (the ``plotly`` package's copy,
inlined once in the file). What a run gets (``run_plots``), for the runs that reached their
trajectory (``analysis.comparison.plottable``):

- the tracking errors from the encoders over time, one trace per controller (the legend hides or
  shows a controller in every panel; drag zooms, a double-click resets): per joint, q_d - q_meas
  [deg], for a five-bar robot, per axis, x_d - FK(q_meas) [mm], for the Delta family (over the
  trajectory: t from the end of the settle time);
- the applied motor torques [N.m], one panel per motor, one trace per controller, the +-limit
  dash-dotted.

Each trace is the min/max envelope of ``PLOT_BINS`` windows (``figures.style.envelope``): a 10 kHz
signal becomes at most 2 * PLOT_BINS points, which draw what the full signal draws at the page's
resolution, and the arrays are float32 in base64 (plotly.js's typed-array form), so a run's plots
weigh a few hundred kB beside plotly.js's 4.8 MB. A scenario with ``outputs.figures = false`` gets
no plots (its page has the tables only, without plotly.js)."""

from __future__ import annotations

import base64
import json
import math
import re
from html import escape  # the standard library's (absolute import), not this module
from pathlib import Path

import numpy as np

PLOT_BINS = 1000
"""Envelope windows per trace: 2000 points, a few pixels' worth of time each on a wide screen."""

HTML_NAME = "report.html"


class RendererMissing(RuntimeError):
    """What report.html is drawn with (plotly.js from the ``plotly`` package, the ``markdown``
    package) is not installed: report.html is not written, the run is kept."""


def check_renderer() -> bool:
    """True, or RendererMissing (one line) naming what to install."""
    missing = []
    for module in ("plotly", "markdown"):
        try:
            __import__(module)
        except ImportError:
            missing.append(module)
    if missing:
        raise RendererMissing(f"report.html: {' and '.join(missing)} not installed (pip install {' '.join(missing)}); "
                              "report.md has the same tables and figures")
    return True


# -- the plots: plotly.js figures as plain JSON-able dicts --------------------------------------------

def _array(x) -> dict:
    """plotly.js's typed-array form: float32, base64 (a quarter of the JSON text of the numbers)."""
    return {"dtype": "f4", "bdata": base64.b64encode(np.ascontiguousarray(x, dtype="<f4").tobytes()).decode("ascii")}


_DASH = {"-": "solid", "--": "dash", "-.": "dashdot", ":": "dot"}


def _line(style: dict) -> dict:
    """A matplotlib line style of the PNG figures (``figures.style``) as plotly.js's, so a controller
    has the same colour and dash on the page as in the PNGs."""
    from matplotlib.colors import to_hex

    line = {"width": 1.2}
    if "color" in style:
        line["color"] = to_hex(style["color"])
    ls = style.get("ls", "-")
    line["dash"] = _DASH.get(ls, "dash") if isinstance(ls, str) else "dash"
    return line


def _stacked(rows: list[str], x_title: str, height_per_row: int = 190) -> dict:
    """A layout of ``rows`` panels (their y titles) stacked on one shared time axis: a zoom in time
    zooms every panel."""
    n, gap = len(rows), 0.04
    layout = {"height": 90 + height_per_row * n, "margin": {"l": 70, "r": 20, "t": 30, "b": 50},
              "legend": {"orientation": "h", "y": 1.0, "yanchor": "bottom", "x": 0.0},
              "xaxis": {"title": {"text": x_title}, "anchor": f"y{n}" if n > 1 else "y", "zeroline": False},
              "hovermode": "closest", "shapes": [], "annotations": []}
    for i, title in enumerate(rows):
        top, bottom = 1.0 - i / n, 1.0 - (i + 1) / n
        layout["yaxis" if i == 0 else f"yaxis{i + 1}"] = {
            "title": {"text": title}, "domain": [bottom + (gap if i < n - 1 else 0.0), top],
            "anchor": "x", "zeroline": True, "zerolinecolor": "#bbb"}
    return layout


def _trace(name: str, label: str, t, y, style: dict, row: int) -> dict:
    from .figures.style import envelope

    tt, yy = envelope(t, y, PLOT_BINS)
    return {"type": "scatter", "mode": "lines", "name": label, "legendgroup": name, "showlegend": row == 0,
            "x": _array(tt), "y": _array(yy), "yaxis": "y" if row == 0 else f"y{row + 1}", "xaxis": "x",
            "line": _line(style), "hovertemplate": f"{label}<br>t %{{x:.4f}} s<br>%{{y:.4g}}<extra></extra>"}


def _stops(layout: dict, result, names, t0: float) -> None:
    """The supervisor's stops as vertical lines across every panel (as the PNGs' ``mark_stops``)."""
    for name in names:
        stop = result.runs[name].log.estop
        if stop and stop.get("time_s") is not None and math.isfinite(stop["time_s"]):
            x = float(stop["time_s"]) - t0
            layout["shapes"].append({"type": "line", "xref": "x", "yref": "paper", "x0": x, "x1": x, "y0": 0, "y1": 1,
                                     "line": {"color": "#d62728", "width": 1, "dash": "dashdot"}})
            layout["annotations"].append({"xref": "x", "yref": "paper", "x": x, "y": 1.0, "showarrow": False,
                                          "text": f"stop ({name})", "font": {"size": 10, "color": "#d62728"},
                                          "xanchor": "left", "yanchor": "bottom"})


def _flat_rows(layout: dict, spreads, rows: list[str]) -> None:
    """A panel whose errors are float rounding (an axis the robot does not move along: the PNGs'
    ``_flat_panels``) drawn flat, at the other panels' scale, with a note, not autoscaled to 1e-13 mm."""
    from .figures.style import NEAR_ZERO_TAG, NOISE_FLOOR_M, _power_above, is_float_noise

    flat = [is_float_noise(sp, [o for k, o in enumerate(spreads) if k != j], 1000.0 * NOISE_FLOOR_M)
            for j, sp in enumerate(spreads)]
    half = 1.1 * max((sp for sp, f in zip(spreads, flat) if not f), default=1.0)
    for j, (sp, f) in enumerate(zip(spreads, flat)):
        if f:
            axis = "y" if j == 0 else f"y{j + 1}"
            layout["yaxis" if j == 0 else f"yaxis{j + 1}"]["range"] = [-half, half]
            bound = "exactly 0" if sp <= 0 else f"below {_power_above(sp)} mm"
            layout["annotations"].append({"xref": "x domain", "yref": f"{axis} domain", "x": 0.01, "y": 0.95,
                                          "showarrow": False, "xanchor": "left", "yanchor": "top",
                                          "text": f"{rows[j].split(' ')[0]}: {NEAR_ZERO_TAG} ({bound}, float rounding)",
                                          "bgcolor": "white", "bordercolor": "#999", "font": {"size": 11}})


def run_plots(result) -> list[dict]:
    """The interactive plots of ``result``: [{"id", "title", "caption", "data", "layout"}], plotly.js
    figures as JSON-able dicts; [] when the scenario draws no figures or no run reached its
    trajectory."""
    from ..analysis.comparison import plottable
    from .figures.style import AXES, _cartesian_style, _style

    names = plottable(result)
    if not result.scenario.outputs.figures or not names:
        return []
    five_bar = result.resolved.family == "five_bar"
    t0 = 0.0 if five_bar else result.scenario.protocol.settle_time_s
    style = _style if five_bar else _cartesian_style
    slug = re.sub(r"[^A-Za-z0-9_-]+", "-", result.scenario.name)
    labels = {k: style(k)["label"] for k in names}
    windows = {}
    for k in names:
        log = result.runs[k].log
        n = log.n_steps
        k0 = int(np.searchsorted(log.t[:n], t0 - 1e-12))
        windows[k] = (slice(k0, n), log.t[k0:n] - t0)
    any_log = result.runs[names[0]].log
    t_title = "t [s]" if five_bar else "t [s] (from the end of the settle time)"

    if five_bar:
        rows = [f"error q{j + 1} [deg]" for j in range(any_log.q_ref.shape[1])]
        what = "q_d - q_meas, from the encoders"
    else:
        rows = [f"e{a.lower()} [mm]" for a in AXES]
        what = "x_d - FK(encoders)"
    err = {"id": f"plot-{slug}-errors", "title": f"{result.scenario.name}: tracking errors ({what})",
           "data": [], "layout": _stacked(rows, t_title)}
    spreads = np.zeros(len(rows))
    for name in names:
        log = result.runs[name].log
        sl, t = windows[name]
        for j in range(len(rows)):
            e = (np.degrees(log.q_ref[sl, j] - log.q_meas[sl, j]) if five_bar
                 else 1000.0 * (log.x_ref[sl, j] - log.x_est[sl, j]))
            finite = np.abs(e[np.isfinite(e)])
            spreads[j] = max(spreads[j], float(finite.max(initial=0.0)))
            err["data"].append(_trace(name, labels[name], t, e, style(name), j))
    if not five_bar:
        _flat_rows(err["layout"], spreads, rows)
    for a, b in getattr(result.cycle, "stop_windows", ()):  # trajectory time, as the PNGs shade them
        err["layout"]["shapes"].append({"type": "rect", "xref": "x", "yref": "paper", "x0": float(a), "x1": float(b),
                                        "y0": 0, "y1": 1, "fillcolor": "#e5e5e5", "opacity": 0.6, "layer": "below",
                                        "line": {"width": 0}})
    _stops(err["layout"], result, names, t0)

    n_motors = any_log.tau_applied.shape[1]
    limit = float(result.resolved.actuator.torque_limit)
    tau = {"id": f"plot-{slug}-torques", "title": f"{result.scenario.name}: applied motor torques",
           "data": [], "layout": _stacked([f"motor {i + 1} [N.m]" for i in range(n_motors)], t_title, 150)}
    for name in names:
        sl, t = windows[name]
        for i in range(n_motors):
            tau["data"].append(_trace(name, labels[name], t, result.runs[name].log.tau_applied[sl, i], style(name), i))
    for i in range(n_motors if math.isfinite(limit) else 0):  # an unlimited drive: autoscaled, no lines
        for s in (1.0, -1.0):
            tau["layout"]["shapes"].append({"type": "line", "xref": "x domain", "x0": 0, "x1": 1,
                                            "yref": "y" if i == 0 else f"y{i + 1}", "y0": s * limit, "y1": s * limit,
                                            "line": {"color": "#333", "width": 0.8, "dash": "dashdot"}})
        tau["layout"]["yaxis" if i == 0 else f"yaxis{i + 1}"]["range"] = [-1.12 * limit, 1.12 * limit]
    _stops(tau["layout"], result, names, t0)
    err["caption"] = ("One trace per controller: click a controller in the legend to hide or show it in every "
                      "panel; drag to zoom (time is shared by the panels), double-click to reset."
                      + (" Grey: the stop points." if getattr(result.cycle, "stop_windows", ()) else ""))
    tau["caption"] = "The torques the drives applied" + (
        f"; the dash-dotted lines are the ±{limit:g} N.m limit." if math.isfinite(limit) else ".")
    return [err, tau]


# -- the page -------------------------------------------------------------------------------------

_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, "DejaVu Sans", sans-serif; color: #1d1d1f;
       background: #fff; margin: 0; line-height: 1.45; }
main { max-width: 1150px; margin: 0 auto; padding: 1rem 1.5rem 4rem; }
h1 { font-size: 1.6rem; border-bottom: 2px solid #ddd; padding-bottom: .3rem; }
h2 { font-size: 1.3rem; margin-top: 2.5rem; border-bottom: 1px solid #e3e3e3; padding-bottom: .2rem; }
h3 { font-size: 1.1rem; margin-top: 1.8rem; }
table { border-collapse: collapse; margin: .8rem 0; font-size: .88rem; display: block; overflow-x: auto; }
th, td { border: 1px solid #d0d0d0; padding: .25rem .55rem; text-align: left; vertical-align: top; }
th { background: #f3f4f6; }
tr:nth-child(even) td { background: #fafafa; }
blockquote { margin: .8rem 0; padding: .4rem .9rem; border-left: 4px solid #e0a100; background: #fff8e6; }
code { background: #f3f4f6; padding: 0 .25rem; border-radius: 3px; font-size: .9em; }
img { max-width: 100%; height: auto; display: block; margin: .6rem 0; }
figure.image { margin: 1rem 0; }
figure.image figcaption { font-size: .85rem; color: #555; }
nav.toc { background: #f7f7f9; border: 1px solid #e3e3e3; padding: .5rem 1rem; font-size: .9rem; }
nav.toc ul { margin: .2rem 0; padding-left: 1.2rem; }
figure.plot { margin: 1rem 0 1.6rem; border: 1px solid #e3e3e3; padding: .4rem; }
figure.plot figcaption { font-size: .85rem; color: #555; margin: .2rem .4rem; }
figure.plot .plotly-plot { width: 100%; }
"""

_DRAW = """
(function () {
  var plots = JSON.parse(document.getElementById("pkmlab-plots").textContent);
  var config = {responsive: true, displaylogo: false, scrollZoom: false};
  plots.forEach(function (p) { Plotly.newPlot(p.id, p.data, p.layout, config); });
})();
"""


def _toc(tokens) -> str:
    items = []
    for tok in tokens:
        sub = _toc(tok["children"]) if tok["level"] < 3 and tok.get("children") else ""
        items.append(f'<li><a href="#{tok["id"]}">{tok["name"]}</a>{sub}</li>')
    return "<ul>" + "".join(items) + "</ul>" if items else ""


_IMAGE = re.compile(r'<p>(<img alt="([^"]*)" src="[^"]*">)</p>')
"""A figure of report.md alone in its paragraph (``![caption](figures/x.png)``), as markdown renders it."""


def _marker(i: int) -> str:
    return f"<!-- pkmlab-plots-{i} -->"


def page(text: str, runs: list[tuple[str, list[dict]]], title: str) -> str:
    """The page of report.md's ``text``; ``runs``: (a section's heading line, as report.md has it,
    or its first line; its plots), the plots placed under that heading (at the end when no heading
    matches). plotly.js is inlined only when there is a plot."""
    import markdown
    from plotly.offline import get_plotlyjs

    lines = text.split("\n")
    tail = []
    for i, (heading, plots) in enumerate(runs):
        if not plots:
            continue
        wanted = heading.split("\n", 1)[0].lstrip("#").strip()
        at = next((k for k, line in enumerate(lines) if line.startswith("#") and line.lstrip("#").strip() == wanted),
                  None)
        if at is None:
            tail.append(i)
        else:
            lines[at + 1:at + 1] = ["", _marker(i), ""]
    lines += [x for i in tail for x in ("", _marker(i), "")]
    md = markdown.Markdown(extensions=["tables", "toc", "fenced_code"], output_format="html")
    body = md.convert("\n".join(lines))
    body = _IMAGE.sub(r'<figure class="image">\1<figcaption>\2</figcaption></figure>', body)  # the caption shown
    all_plots = []
    for i, (_, plots) in enumerate(runs):
        if not plots:
            continue
        figs = "\n".join(f'<figure class="plot"><figcaption><strong>{escape(p["title"])}</strong>. {escape(p["caption"])}'
                         f'</figcaption><div class="plotly-plot" id="{p["id"]}"></div></figure>' for p in plots)
        body = body.replace(_marker(i), figs)
        all_plots += [{k: p[k] for k in ("id", "data", "layout")} for p in plots]
    toc = f'<nav class="toc"><strong>Contents</strong>{_toc(md.toc_tokens[0]["children"] if len(md.toc_tokens) == 1 else md.toc_tokens)}</nav>'
    scripts = ""
    if all_plots:
        data = json.dumps(all_plots, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")
        scripts = (f'<script type="application/json" id="pkmlab-plots">{data}</script>\n'
                   f"<script>{get_plotlyjs()}</script>\n<script>{_DRAW}</script>")
    first, _, rest = body.partition("\n")  # the report's title, then the contents
    return (f'<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
            f'<meta name="viewport" content="width=device-width, initial-scale=1">\n'
            f'<link rel="icon" href="data:,">\n<title>{escape(title)}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n<main>\n'
            f"{first}\n{toc}\n{rest}\n</main>\n{scripts}\n</body>\n</html>\n")


def write_html(folder: Path, text: str, runs: list[tuple[str, list[dict]]], title: str) -> Path:
    """``folder``/report.html: ``page(text, runs, title)``."""
    path = Path(folder) / HTML_NAME
    path.write_text(page(text, runs, title), encoding="utf-8")
    return path
