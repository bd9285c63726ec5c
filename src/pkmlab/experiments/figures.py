"""Figures in the style of the paper, and what every pkmlab figure shares.

Shared here (``delta_figures`` and the sweep plots use them too):

- Output formats. Every figure is written as PNG (the path the functions return, which the reports
  link) and, next to it with the same stem, in each extra format chosen with ``set_formats`` (module
  default) or ``output_formats`` (a ``with`` block): ``set_formats(("png", "pdf", "svg"))``. Vector
  files stay small: an artist with more than ``RASTERIZE_ABOVE`` points (a 20 s, 10 kHz signal) is
  rasterized inside the PDF/SVG, the axes, labels and sparse lines stay vector.
- Readable labels: ``readable(name)`` maps pkmlab's internal names (controllers, estimators) to the
  words a paper uses; unknown names get underscores replaced by spaces and a capital.
  ``param_label(name)`` does the same for sweep parameters (with their unit).
- Signals at float-noise level: ``is_float_noise`` / ``mark_near_zero`` show a panel whose signal is
  rounding noise (a Y error of 1e-13 mm on a motion in the XZ plane) as identically ~0, with a note,
  instead of autoscaling the noise into what looks like a signal.
- ``capture_figures()``: the figures written inside the block are kept open and listed (path,
  Figure), for inspection (tests), and closed when the block ends.
- Tracking errors twice: each controller's curve is the error from the encoders (what the robot
  reports), the true error (arm angles, true plate) is overlaid thin dashed in the same colour
  (``TRUE_ERROR_STYLE``, ``plot_true_error``), with one legend entry for all (``true_error_proxy``).

Units: SI, errors in mm, joint angles in deg, torques in N.m, accelerations in m/s^2 and G.
"""

from __future__ import annotations

import contextlib
import math
import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..errors import ConfigError  # noqa: E402

plt.rcParams.update({"font.size": 9, "axes.grid": True, "grid.alpha": 0.3, "savefig.dpi": 150})

# --- readable labels -------------------------------------------------------------------------------

LABELS = {
    "pd": "PD",
    "dual_mode": "Dual Mode",
    "dual_space_ff": "Dual-space feedforward",
    "dual_space_ff_retuned": "Dual-space FF (retuned)",
    "dual_space_ff_as_given": "Dual-space FF (as given)",
    "dual_space_adaptive": "Dual-space adaptive",
    "dual_space_adaptive_paper_gains": "Dual-space adaptive (paper's gains)",
    "hgo": "High-gain observer",
    "backward_difference": "Backward difference",
}
"""Internal name -> label shown in figures."""


def readable(name, labels: dict | None = None) -> str:
    """The label of an internal name (``LABELS``, then ``labels``); otherwise the name with its
    underscores replaced by spaces and a capital first letter ("my_controller" -> "My controller")."""
    name = str(name)
    table = LABELS if labels is None else {**LABELS, **labels}
    if name in table:
        return table[name]
    text = re.sub(r"[\s_]+", " ", name).strip()
    return text[:1].upper() + text[1:] if text else name


PARAM_LABELS = {
    "payload_kg": ("Payload", "kg"),
    "peak_acceleration_g": ("Peak acceleration", "G"),
    "n_cycles": ("Number of cycles", ""),
    "mass_error": ("Plant mass error (relative)", ""),
    "inertia_error": ("Plant inertia error (relative)", ""),
    "encoder_bits": ("Encoder resolution", "bits/rev"),
    "encoder_noise_counts": ("Encoder noise", "counts"),
    "trajectory.cycles": ("Number of cycles", ""),
    "trajectory.peak_acceleration_g": ("Peak acceleration", "G"),
    "protocol.payload_kg": ("Payload", "kg"),
    "plant.encoder.counts_per_rev": ("Encoder resolution", "counts/rev"),
}
GAIN_LABELS = {
    "kp": ("$K_p$", ""), "kd": ("$K_d$", ""), "ki": ("$K_i$", ""),
    "k_ffc": (r"$K_\mathrm{ffc}$", "kg"), "k_ffj": (r"$K_\mathrm{ffj}$", ""),
    "lambda0": (r"$\lambda_0$", ""), "lam": (r"$\lambda$", "1/s"), "gamma": (r"$\gamma$", ""),
    "alpha": (r"$\alpha$", ""), "delta": (r"$\delta$", ""), "m_theta": (r"$M_\theta$", ""),
    "K": ("$K$", ""), "d": ("$d$", "N.m"),
    "m_tot_bounds": ("$M$ bound", "kg"), "i_tot_bounds": ("$I$ bound", "kg.m²"),
}


def param_label(name: str, unit: bool = True) -> str:
    """A sweep parameter's axis label: "payload_kg" -> "Payload [kg]", "dual_space_ff.k_ffc" ->
    "Dual-space feedforward: K_ffc [kg]" (mathtext), "pd.kp" -> "PD: K_p", a dotted path
    "plant.actuator.delay_samples" -> "Plant, actuator: delay samples"; otherwise readable()."""
    if name in PARAM_LABELS:
        text, u = PARAM_LABELS[name]
    else:
        m = re.fullmatch(r"([A-Za-z0-9_+-]+(?:\.[A-Za-z0-9_+-]+)*)\.([A-Za-z0-9_]+)(?:\[(\d+)\])?", name)
        if not m:
            return readable(name)
        ctrl, gain, idx = m.groups()
        ctrl = ", ".join([readable(ctrl.split(".")[0])] + [readable(q).lower() for q in ctrl.split(".")[1:]])
        g, u = GAIN_LABELS.get(gain, (readable(gain).lower(), ""))
        if idx is not None:
            if gain.endswith("_bounds"):
                g = ("lower " if idx == "0" else "upper " if idx == "1" else f"#{idx} ") + g
            else:
                g = f"{g} (component {int(idx) + 1})"
        text = f"{ctrl}: {g}"
    return f"{text} [{u}]" if unit and u else text


# --- output formats, saving, capture --------------------------------------------------------------

FORMATS: tuple[str, ...] = ("png",)
"""The formats every figure is written in (PNG always first); see ``set_formats``."""
KNOWN_FORMATS = ("png", "pdf", "svg", "eps")
RASTERIZE_ABOVE = 10_000
"""Artists with more points than this are rasterized in vector outputs (pdf, svg, eps)."""
_CAPTURED: list | None = None


def check_formats(formats) -> tuple[str, ...]:
    """("png", ...) from a sequence or a comma-separated string ("pdf,svg"); PNG is always written
    (the returned paths and the reports use it). ConfigError for a format pkmlab does not write."""
    if formats is None:
        return FORMATS
    if isinstance(formats, str):
        formats = re.split(r"[,\s]+", formats)
    out = ["png"]
    for f in formats:
        f = str(f).strip().lower().lstrip(".")
        if not f:
            continue
        if f not in KNOWN_FORMATS:
            raise ConfigError(f"figure format {f!r} is not one of {', '.join(KNOWN_FORMATS)}")
        if f not in out:
            out.append(f)
    return tuple(out)


def set_formats(formats=("png",)) -> tuple[str, ...]:
    """Set the formats every figure is written in, e.g. ``set_formats(("png", "pdf"))`` or
    ``set_formats("pdf,svg")``; PNG is always included. Returns the previous setting."""
    global FORMATS
    new = check_formats(formats)
    prev, FORMATS = FORMATS, new
    return prev


def get_formats() -> tuple[str, ...]:
    return FORMATS


@contextlib.contextmanager
def output_formats(formats):
    """``with output_formats(("png", "svg")):`` the figures written in the block use these formats
    (``None``: leave the current setting)."""
    if formats is None:
        yield FORMATS
        return
    prev = set_formats(formats)
    try:
        yield FORMATS
    finally:
        set_formats(prev)


@contextlib.contextmanager
def capture_figures():
    """``with capture_figures() as figs:`` every figure saved in the block is also appended to
    ``figs`` as (path, Figure) and left open for inspection; all are closed when the block ends."""
    global _CAPTURED
    prev, _CAPTURED = _CAPTURED, []
    figs = _CAPTURED
    try:
        yield figs
    finally:
        _CAPTURED = prev
        for _, f in figs:
            plt.close(f)


def _n_points(artist) -> int:
    from matplotlib.collections import Collection
    from matplotlib.lines import Line2D

    if isinstance(artist, Line2D):
        return len(artist.get_xdata(orig=False))
    if isinstance(artist, Collection):
        n = len(artist.get_offsets()) if artist.get_offsets() is not None else 0
        try:
            n = max(n, sum(len(p.vertices) for p in artist.get_paths()))
        except (TypeError, AttributeError):  # pragma: no cover (collections without paths)
            pass
        return n
    return 0


def rasterize_dense(fig, threshold: int = RASTERIZE_ABOVE) -> int:
    """Rasterize (in vector outputs only) the lines and collections of more than ``threshold``
    points; returns how many artists were rasterized."""
    n = 0
    for ax in fig.axes:
        for art in [*ax.lines, *ax.collections]:
            if _n_points(art) > threshold:
                art.set_rasterized(True)
                n += 1
    return n


def _save(fig, path: Path, formats=None) -> Path:
    """Write ``fig`` to ``path`` (PNG) and, with the same stem, in every other format of ``formats``
    (default: the module's ``FORMATS``); close it (unless inside ``capture_figures``). Returns ``path``."""
    path = Path(path)
    fmts = check_formats(formats)
    try:
        rasterize_dense(fig)
        if fig.get_layout_engine() is None:
            fig.tight_layout()
        fig.savefig(path)
        primary = path.suffix.lower().lstrip(".")
        for f in fmts:
            if f != primary:
                fig.savefig(path.with_suffix(f".{f}"), format=f)
    except BaseException:
        plt.close(fig)
        raise
    if _CAPTURED is not None:
        _CAPTURED.append((path, fig))
    else:
        plt.close(fig)
    return path


# --- signals at float-noise level -----------------------------------------------------------------

FLOAT_NOISE_REL = 1e-9
"""A panel whose spread is below this fraction of the other panels' is rounding noise."""
NOISE_FLOOR_M = 1e-9
"""[m] an absolute floor: a position or error varying by less than this is shown as constant."""
NEAR_ZERO_TAG = "identically ~0"


def is_float_noise(spread: float, others=(), floor: float = 0.0) -> bool:
    """True if ``spread`` (a panel's max |value| or peak-to-peak) is below ``floor`` or below
    ``FLOAT_NOISE_REL`` times the largest of ``others`` (the other panels' spreads)."""
    ref = max((float(o) for o in others if np.isfinite(o)), default=0.0)
    return bool(np.isfinite(spread) and spread <= max(floor, FLOAT_NOISE_REL * ref))


def _power_above(v: float) -> str:
    if v <= 0:
        return "0"
    return f"{10.0 ** math.ceil(math.log10(v)):.0e}".replace("e-0", "e-").replace("e+0", "e")


def mark_near_zero(ax, spread: float, unit: str, what: str, centre: float = 0.0,
                   half_range: float = 1.0) -> str:
    """Show a panel whose signal is float noise as what it is: the y range set to
    centre +- ``half_range`` (the curves draw as flat lines) and a note saying the signal is
    identically ~``centre`` (its variation below the power of ten above ``spread``)."""
    ax.set_ylim(centre - half_range, centre + half_range)
    fmt = ax.yaxis.get_major_formatter()
    if hasattr(fmt, "set_useOffset"):
        fmt.set_useOffset(False)
    bound = "exactly 0" if spread <= 0 else f"below {_power_above(spread)} {unit}"
    if abs(centre) <= 1e-6 * half_range:
        text = f"{what}: {NEAR_ZERO_TAG} ({bound}, float rounding)"
    else:
        text = f"{what}: constant at {centre:.4g} {unit} (variation {bound}, float rounding)"
    ax.text(0.01, 0.94, text, transform=ax.transAxes, ha="left", va="top", fontsize=7,
            bbox=dict(boxstyle="round,pad=0.25", fc="white", ec="0.6", alpha=0.9), zorder=10)
    return text


def _shade_windows(ax, windows, label: str | None = "stop-point windows", color: str = "0.85"):
    for i, (a, b) in enumerate(windows):
        ax.axvspan(a, b, color=color, lw=0, zorder=0, label=label if i == 0 else None)


# --- the true error beside the encoders' ------------------------------------------------------------

TRUE_ERROR_STYLE = dict(ls=(0, (3, 2)), lw=0.6)
"""The true error's overlay on a controller's error curve (which is the encoders' error, what the robot
reports): thin short dashes in the curve's own colour, drawn over it. On a rigid robot the two agree to
an encoder count (the dashes run inside the curve); on an elastic one they part by the transmission's twist."""
ENCODER_ERROR_TITLE = "Error from the encoders"
"""The legend's title over the controllers' entries of an error figure (their curves are the encoders' error)."""


def true_error_proxy(what: str):
    """The legend entry of the true-error overlays ("True error (<what>)"), a thin grey dashed sample."""
    from matplotlib.lines import Line2D

    return Line2D([], [], color="0.3", label=f"True error ({what})", **TRUE_ERROR_STYLE)


def plot_true_error(ax, t, e, line):
    """Overlay the true error ``e`` on ``line`` (the encoders' error of the same run): TRUE_ERROR_STYLE
    in the line's colour, no legend entry of its own (``true_error_proxy`` gives one for all)."""
    ax.plot(t, e, color=line.get_color(), zorder=line.get_zorder() + 0.1, label="_nolegend_", **TRUE_ERROR_STYLE)


STOP_STYLE = dict(color="tab:red", lw=1.0, ls="-.", alpha=0.85)
"""A supervisor's stop on an error figure: a red dash-dotted line at its time."""


def mark_stops(axs, logs: dict, t0: float = 0.0) -> bool:
    """A line at each run's supervisor stop (``log.estop``) on every panel of ``axs``, at t - ``t0``
    (the figure's time axis), labelled once on the first panel; stops before ``t0`` (in the hold) are
    not on the axis. Returns whether any was drawn."""
    times = sorted({float(log.estop["time_s"]) for log in logs.values()
                    if getattr(log, "estop", None) is not None and log.estop["time_s"] >= t0 - 1e-12})
    for i, ts in enumerate(times):
        for j, ax in enumerate(axs):
            ax.axvline(ts - t0, label="supervisor stop" if i == 0 and j == 0 else None, **STOP_STYLE)
    return bool(times)


# --- PAR2 (Figs 8-10 and the estimator study) ----------------------------------------------------

STYLE = {"pd": dict(ls="--", color="tab:red", label=LABELS["pd"]),
         "dual_mode": dict(ls="-", color="tab:blue", label=LABELS["dual_mode"])}
ESTIMATOR_STYLE = {"hgo": dict(marker="o", ls="-", color="tab:blue"),
                   "backward_difference": dict(marker="s", ls="--", color="tab:orange")}


def _style(name) -> dict:
    return dict(STYLE.get(name) or {"label": readable(name)})


def joint_tracking(logs: dict, path: Path, t_max: float | None = None) -> Path:
    """Fig. 8: q1, q2 [deg] of each controller against the reference."""
    fig, axs = plt.subplots(2, 1, figsize=(6.5, 4.2), sharex=True)
    any_log = next(iter(logs.values()))
    for j, ax in enumerate(axs):
        for name, log in logs.items():
            n = log.n_steps
            ax.plot(log.t[:n], np.degrees(log.q_meas[:n, j]), lw=1, **_style(name))
        ax.plot(any_log.t, np.degrees(any_log.q_ref[:, j]), ":", color="k", lw=1, label="Reference")
        ax.set_ylabel(f"q{j + 1} [deg]")
        if t_max:
            ax.set_xlim(0, t_max)
    axs[0].legend(loc="best", fontsize=8)
    axs[-1].set_xlabel("t [s]")
    return _save(fig, path)


def joint_errors(logs: dict, path: Path, stop_windows=()) -> Path:
    """Fig. 9: tracking errors [deg] of each joint: from the encoders, q_d - q_meas (the controllers'
    curves: what the robot reports, as the paper's figure), and the true error q_d - q_true (the arm
    angles) overlaid thin dashed in the same colour (``TRUE_ERROR_STYLE``; a log without q_true has
    none). Stop windows shaded. The legend says which is which."""
    fig, axs = plt.subplots(2, 1, figsize=(6.5, 4.2), sharex=True)
    has_true = False
    for j, ax in enumerate(axs):
        _shade_windows(ax, stop_windows)
        for name, log in logs.items():
            n = log.n_steps
            (line,) = ax.plot(log.t[:n], np.degrees(log.q_ref[:n, j] - log.q_meas[:n, j]), lw=1, **_style(name))
            q_true = getattr(log, "q_true", None)
            if q_true is not None:
                plot_true_error(ax, log.t[:n], np.degrees(log.q_ref[:n, j] - q_true[:n, j]), line)
                has_true = True
        ax.set_ylabel(f"error q{j + 1} [deg]")
    mark_stops(axs, logs)
    handles, labels = axs[0].get_legend_handles_labels()
    if has_true:
        handles.append(true_error_proxy("arm angles"))
        labels.append(handles[-1].get_label())
    axs[0].legend(handles, labels, loc="best", fontsize=8, title=ENCODER_ERROR_TITLE if has_true else None,
                  title_fontsize=8)
    axs[-1].set_xlabel("t [s]")
    return _save(fig, path)


def joint_torques(logs: dict, path: Path, limit: float, t_max: float | None = None) -> Path:
    """Fig. 10: applied motor torques [N.m], the +-limit dash-dotted."""
    fig, axs = plt.subplots(2, 1, figsize=(6.5, 4.2), sharex=True)
    for j, ax in enumerate(axs):
        for name, log in logs.items():
            n = log.n_steps
            ax.plot(log.t[:n], log.tau_applied[:n, j], lw=1, **_style(name))
        ax.axhline(limit, color="k", lw=0.6, ls="-.", label=f"±{limit:g} N.m limit")
        ax.axhline(-limit, color="k", lw=0.6, ls="-.")
        ax.set_ylabel(f"u{j + 1} [N.m]")
        if t_max:
            ax.set_xlim(0, t_max)
    axs[0].legend(loc="best", fontsize=8)
    axs[-1].set_xlabel("t [s]")
    return _save(fig, path)


def velocity_estimates(logs: dict, path: Path, t_max: float | None = None) -> Path:
    """Velocity estimates (one per estimator: HGO, backward difference) against the true joint
    velocity, joint 1, and the estimation error."""
    fig, axs = plt.subplots(2, 1, figsize=(6.5, 4.2), sharex=True)
    ref = next(iter(logs.values()))
    n = ref.n_steps
    axs[0].plot(ref.t[:n], ref.qd_true[:n, 0], color="k", lw=1.2, label="True velocity")
    for name, log in logs.items():
        m = log.n_steps
        st = ESTIMATOR_STYLE.get(name, {})
        kw = dict(color=st.get("color"), ls=st.get("ls", "-"), lw=0.8, label=readable(name))
        axs[0].plot(log.t[:m], log.qd_est[:m, 0], **kw)
        axs[1].plot(log.t[:m], log.qd_est[:m, 0] - log.qd_true[:m, 0], **kw)
    axs[0].set_ylabel("q1' [rad/s]")
    axs[1].set_ylabel("estimate - true [rad/s]")
    axs[0].legend(fontsize=8)
    axs[-1].set_xlabel("t [s]")
    if t_max:
        axs[0].set_xlim(0, t_max)
    return _save(fig, path)


def _row_failed(r: dict) -> bool:
    return (r.get("result", "ok") != "ok") or bool(r.get("error"))


def estimator_sweep(rows: list[dict], path: Path) -> Path:
    """RMS velocity error and Dual Mode RMSE against encoder resolution, for each estimator; runs
    that saturated are ringed in red, failed runs (result not "ok") drawn as red crosses and not
    joined by the line."""
    fig, axs = plt.subplots(1, 2, figsize=(7.5, 3.2))
    names = [e for e in ESTIMATOR_STYLE if any(x["estimator"] == e for x in rows)]
    names += sorted({x["estimator"] for x in rows} - set(names))
    flagged = {"sat": False, "fail": False}
    for est in names:
        st = ESTIMATOR_STYLE.get(est, dict(marker="^", ls=":", color=None))
        r = [x for x in rows if x["estimator"] == est]
        for ax, key in zip(axs, ("velocity_rms_error", "dual_mode_rmse_deg")):
            good = [x for x in r if not _row_failed(x)]
            bits = [np.log2(x["counts_per_rev"]) for x in good]
            ax.semilogy(bits, [x[key] for x in good], marker=st["marker"], ls=st["ls"], color=st["color"],
                        label=readable(est))
            sat = [x for x in good if x.get("saturated")]
            if sat:
                ax.plot([np.log2(x["counts_per_rev"]) for x in sat], [x[key] for x in sat], "o", ms=9, mfc="none",
                        mec="red", mew=1.2, label=None if flagged["sat"] else "saturated run")
            bad = [x for x in r if _row_failed(x) and np.isfinite(x.get(key, np.nan))]
            if bad:
                ax.plot([np.log2(x["counts_per_rev"]) for x in bad], [x[key] for x in bad], "x", ms=8, color="red",
                        label=None if flagged["fail"] else "failed run (not joined)")
        flagged["sat"] = flagged["sat"] or any(x.get("saturated") and not _row_failed(x) for x in r)
        flagged["fail"] = flagged["fail"] or any(_row_failed(x) for x in r)
    axs[0].set_xlabel("encoder resolution [bits/rev]")
    axs[0].set_ylabel("RMS velocity error [rad/s]")
    axs[1].set_xlabel("encoder resolution [bits/rev]")
    axs[1].set_ylabel("Dual Mode RMSE [deg]")
    axs[0].legend(fontsize=8)
    return _save(fig, path)


def adaptive_parameters(log, a_nom, path: Path) -> Path:
    """θi = a_i - a_i,nom of the Dual Mode controller over time."""
    fig, ax = plt.subplots(figsize=(6.5, 2.8))
    a = log.internals["a_hat"][: log.n_steps]
    for i in range(a.shape[1]):
        ax.plot(log.t[: log.n_steps], a[:, i] - a_nom[i], lw=1, label=f"θ{i + 1} = â{i + 1} − a{i + 1},nom")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("θi (SI unit of each ai)")
    ax.legend(fontsize=7, ncol=2)
    return _save(fig, path)
