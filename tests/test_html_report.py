"""report.html (report/html.py, docs/html-report.md) in a real headless browser: Debian's chromium,
driven by playwright (``executable_path``: no `playwright install`). One short PAR2 run, one browser
for the module: the page loads with no console error, every plot draws its traces and its
screenshot is not blank, every link and image resolves, and a click on the legend hides a
controller, a drag zooms. Without chromium the browser tests fail, saying so, unless
PKMLAB_NO_BROWSER=1 opts out (then they are skipped)."""

from __future__ import annotations

import base64
import builtins
import copy
import io
import json
import os
import shutil
import tempfile
from urllib.parse import unquote, urlparse

import numpy as np
import pytest

from pkmlab.report import html as H
from pkmlab.report import writer as W
from pkmlab.scenarios import Scenario
from pkmlab.studies import pipeline as P

CHROMIUM = "chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]
NOT_BLANK_STD = 8.0
"""Grey-level standard deviation of a plot's screenshot: a blank (white) one is 0, a drawn one about 20."""


@pytest.fixture(scope="module")
def par2():
    return P.run(Scenario.builtin("par2-20g").override(["trajectory.cycles=1", "steps=[]",
                                                        "outputs.animation_frames=8"]))


@pytest.fixture(scope="module")
def folder(par2, tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    w = W.write_run(par2, out)
    assert w["problems"] == [] and (out / "report.html").exists()
    return out


def _browser_or_fail():
    """Chromium's path; a failure saying what to install, or a skip when PKMLAB_NO_BROWSER=1."""
    if os.environ.get("PKMLAB_NO_BROWSER") == "1":
        pytest.skip("PKMLAB_NO_BROWSER=1: the headless-browser test of report.html is not run")
    path = shutil.which(CHROMIUM)
    if path is None:
        pytest.fail("report.html's browser test needs Debian's chromium: apt-get install -y chromium "
                    "(or PKMLAB_NO_BROWSER=1 to skip it)", pytrace=False)
    import importlib.util

    if importlib.util.find_spec("playwright") is None:
        pytest.fail("report.html's browser test needs playwright: pip install '.[test]' (no `playwright install`: "
                    "it drives the system chromium)", pytrace=False)
    return path


@pytest.fixture(scope="module")
def browser_page(folder):
    """The page loaded in chromium, with what its console and its loads said."""
    chromium = _browser_or_fail()
    from playwright.sync_api import sync_playwright

    said = {"console": [], "errors": [], "failed": []}
    with sync_playwright() as pw, tempfile.TemporaryDirectory() as profile:
        ctx = pw.chromium.launch_persistent_context(profile, executable_path=chromium, args=ARGS, headless=True,
                                                    viewport={"width": 1280, "height": 900})
        try:
            page = ctx.new_page()
            page.set_default_timeout(10_000)
            page.on("console", lambda m: said["console"].append((m.type, m.text)))
            page.on("pageerror", lambda e: said["errors"].append(str(e)))
            page.on("requestfailed", lambda r: said["failed"].append(r.url))
            page.goto((folder / "report.html").as_uri())
            page.wait_for_function("Array.from(document.querySelectorAll('.plotly-plot'))"
                                   ".every(d => d._fullLayout && d.querySelector('.main-svg'))", timeout=30_000)
            yield page, said
        finally:
            ctx.close()


def test_the_page_loads_with_no_error(browser_page):
    page, said = browser_page
    assert said["errors"] == [] and said["failed"] == []
    assert [m for m in said["console"] if m[0] == "error"] == []
    assert page.title() == "pkmlab: par2-20g"
    assert page.locator("table").count() >= 2  # report.md's tables as HTML tables
    assert page.locator("th", has_text="Dual Mode (pkmlab)").count() == 1
    assert page.locator("figure.image figcaption", has_text="animation of the robot").count() == 1


def test_every_plot_draws_its_traces(browser_page):
    from PIL import Image, ImageStat

    page, _ = browser_page
    ids = page.eval_on_selector_all(".plotly-plot", "els => els.map(e => e.id)")
    assert ids == ["plot-par2-20g-errors", "plot-par2-20g-torques"]
    for pid in ids:
        n_traces = page.evaluate(f"document.getElementById('{pid}').data.length")
        drawn = page.eval_on_selector_all(f"#{pid} path.js-line", "ps => ps.filter(p => (p.getAttribute('d') || '')"
                                                                  ".length > 100).length")
        assert n_traces == 4 and drawn == n_traces, (pid, n_traces, drawn)  # 2 controllers x 2 joints
        png = page.locator(f"#{pid}").screenshot()
        grey = Image.open(io.BytesIO(png)).convert("L")
        assert grey.size[0] > 600 and ImageStat.Stat(grey).stddev[0] > NOT_BLANK_STD, pid


def test_every_link_and_image_resolves(browser_page, folder):
    page, _ = browser_page
    refs = page.evaluate("""Array.from(document.querySelectorAll('a[href], img[src], link[href], script[src]'))
        .map(e => e.getAttribute('href') || e.getAttribute('src'))""")
    anchors = [r for r in refs if r.startswith("#")]
    files = [r for r in refs if not r.startswith("#") and not r.startswith("data:")]
    assert anchors and "figures/animation.gif" in files and "figures/fig09_errors.png" in files
    for a in anchors:
        assert page.evaluate(f"document.getElementById({json.dumps(unquote(a[1:]))}) !== null"), a
    for f in files:
        assert not urlparse(f).scheme and (folder / unquote(f)).is_file(), f  # nothing from the network
    broken = page.evaluate("Array.from(document.images).filter(i => !(i.complete && i.naturalWidth > 0))"
                           ".map(i => i.getAttribute('src'))")
    assert broken == []


def test_the_legend_hides_a_controller_and_a_drag_zooms(browser_page):
    page, _ = browser_page
    pid = "plot-par2-20g-errors"
    visible = f"document.getElementById('{pid}')._fullData.map(t => [t.name, t.visible])"
    assert all(v is True for _, v in page.evaluate(visible))
    page.locator(f"#{pid} .legend .traces", has_text="PD").first.locator(".legendtoggle").click()  # a person's click
    page.wait_for_function(f"document.getElementById('{pid}')._fullData.some(t => t.visible === 'legendonly')")
    after = page.evaluate(visible)
    assert {n for n, v in after if v == "legendonly"} == {"PD"}  # both panels' PD traces, Dual Mode kept
    assert {n for n, v in after if v is True} == {"Dual Mode"}

    x_range = f"document.getElementById('{pid}')._fullLayout.xaxis.range"
    before = page.evaluate(x_range)
    drag = page.locator(f"#{pid} .nsewdrag").first  # the first panel's drag layer
    drag.scroll_into_view_if_needed()
    box = drag.bounding_box()
    y = box["y"] + 0.5 * box["height"]
    page.mouse.move(box["x"] + 0.3 * box["width"], y)
    page.mouse.down()
    page.mouse.move(box["x"] + 0.45 * box["width"], y, steps=5)
    page.mouse.move(box["x"] + 0.6 * box["width"], y, steps=5)
    page.mouse.up()
    page.wait_for_function(f"{x_range}[1] - {x_range}[0] < 0.5 * ({before[1]} - {before[0]})")
    lo, hi = page.evaluate(x_range)
    assert before[0] < lo < hi < before[1]


def test_without_plotly_the_run_is_kept_and_says_so_in_one_line(par2, tmp_path, monkeypatch):
    real_import = builtins.__import__

    def no_plotly(name, *a, **k):
        if name == "plotly" or name.startswith("plotly."):
            raise ImportError(f"No module named {name!r}")
        return real_import(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_plotly)
    res = copy.copy(par2)
    res.scenario = par2.scenario.override(["outputs.figures=false", "outputs.animation=false"])  # the check is first
    w = W.write_run(res, tmp_path)
    assert [p["what"] for p in w["problems"]] == ["report.html"]
    error = w["problems"][0]["error"]
    assert error.startswith("RendererMissing: report.html: plotly not installed (pip install plotly)") and "\n" not in error
    assert not (tmp_path / "report.html").exists()
    assert "Not written: report.html" in (tmp_path / "report.md").read_text()
    assert json.loads((tmp_path / "metrics.json").read_text())["problems"] == w["problems"]
    assert (tmp_path / "signals-pd.parquet").exists() and json.loads((tmp_path / "metrics.json").read_text())[
        "controllers"]["pd"]["finished"]


def test_a_run_without_figures_gets_the_tables_without_plotly(par2, tmp_path):
    res = copy.copy(par2)
    res.scenario = par2.scenario.override(["outputs.figures=false", "outputs.animation=false"])
    w = W.write_run(res, tmp_path)
    text = (tmp_path / "report.html").read_text()
    assert w["plots"] == [] and "<table>" in text and "Plotly.newPlot" not in text and "plotly.js v" not in text
    assert (tmp_path / "report.html").stat().st_size < 100_000


def test_the_plots_are_decimated_with_their_units(par2):
    plots = H.run_plots(par2)
    assert len(json.dumps(plots)) < 400_000  # JSON-able, and small: float32 in base64
    log = par2.runs["pd"].log
    assert len(_values(plots[0]["data"][0]["y"])) == log.n_steps <= 2 * H.PLOT_BINS  # short: every sample
    assert plots[0]["layout"]["yaxis"]["title"]["text"] == "error q1 [deg]"
    assert plots[1]["layout"]["yaxis2"]["title"]["text"] == "motor 2 [N.m]"
    assert plots[0]["layout"]["xaxis"]["title"]["text"] == "t [s]"
    t = np.arange(100_000) * 1e-4  # 10 s at 10 kHz: the envelope keeps each window's extremes
    y = np.sin(2 * np.pi * 3 * t) + 1e-3 * np.cos(2 * np.pi * 900 * t)
    y[54_321] = 2.5
    trace = H._trace("pd", "PD", t, y, {"color": "tab:red", "ls": "--"}, 1)
    tt, yy = _values(trace["x"]), _values(trace["y"])
    assert len(yy) <= 2 * H.PLOT_BINS and yy.max() == np.float32(2.5) and yy.min() == np.float32(y.min())
    assert np.all(np.diff(tt) >= 0) and trace["yaxis"] == "y2" and trace["line"] == {
        "width": 1.2, "color": "#d62728", "dash": "dash"}


def _values(arr: dict) -> np.ndarray:
    assert arr["dtype"] == "f4"
    return np.frombuffer(base64.b64decode(arr["bdata"]), "<f4")


def test_a_combined_page_puts_each_scenarios_plots_under_its_heading(par2):
    from plotly.offline import get_plotlyjs

    plots = H.run_plots(par2)
    other = copy.deepcopy(plots)
    for p in other:
        p["id"] = p["id"].replace("par2-20g", "par2-20g-rigid")
    sec = "## par2-20g: PAR2\n\ntext one\n"  # reproduce demotes some sections one level ("###")
    page = H.page("# title\n\n" + sec + "\n### par2-20g-rigid: rigid\n\ntext two\n",
                  [(sec, plots), ("## par2-20g-rigid: rigid\n", other)], "t")
    i1, i2 = page.index('id="plot-par2-20g-errors"'), page.index('id="plot-par2-20g-rigid-errors"')
    assert i1 < page.index("text one") < i2 < page.index("text two")
    assert page.count(get_plotlyjs()[:300]) == 1  # plotly.js inlined once
