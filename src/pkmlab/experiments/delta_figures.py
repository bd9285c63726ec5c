"""Figures of the Delta-family scenarios (R4 Figs 12-19, the Delta on the Adept cycle).

SI units (errors in mm, torques in N.m, accelerations in m/s² and G), one colour and line style per
controller throughout, readable labels (``figures.readable``). The time axis starts where the
trajectory starts: the samples before ``t0`` (the settle hold at the start point, see
``delta_family``) are not drawn and ``t0`` is subtracted, as the paper's figures start at 0.

The error figures draw the error from the encoders (what the robot reports) and, thin dashed in the
same colour, the true plate's (``figures.TRUE_ERROR_STYLE``). A panel whose signal is float rounding
noise (the Y axis of a motion in the XZ plane) is drawn as identically ~0 with a note, not autoscaled
(``figures.mark_near_zero``). The ``write_*`` functions take ``formats`` (e.g. ``("png", "pdf")``,
see ``figures.set_formats``); they return the PNG paths.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .figures import (  # noqa: F401  (importing .figures also sets Agg and the rcParams)
    ENCODER_ERROR_TITLE,
    LABELS,
    NOISE_FLOOR_M,
    TRUE_ERROR_STYLE,
    _save,
    _shade_windows,
    is_float_noise,
    mark_stops,
    mark_near_zero,
    output_formats,
    plot_true_error,
    plt,
    readable,
    true_error_proxy,
)

G_EARTH = 9.81

STYLE = {
    "dual_space_ff": dict(ls="-", color="tab:blue", label=LABELS["dual_space_ff"]),
    "dual_space_ff_retuned": dict(ls="-.", color="tab:green", label=LABELS["dual_space_ff_retuned"]),
    "dual_space_ff_as_given": dict(ls=(0, (5, 1.5)), color="tab:cyan", label=LABELS["dual_space_ff_as_given"]),
    "dual_space_adaptive": dict(ls="-", color="tab:red", label=LABELS["dual_space_adaptive"]),
    "dual_space_adaptive_paper_gains": dict(ls=":", color="tab:orange",
                                            label=LABELS["dual_space_adaptive_paper_gains"]),
    "pd": dict(ls="--", color="0.45", label="Joint PD"),
}
REF_STYLE = dict(ls=":", color="k", label="Reference")
DEFAULT_LABELS = ("dual_space_ff", "dual_space_ff_retuned", "dual_space_adaptive")
MOTOR_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:cyan")
MOTOR_STYLES = ("-", "-", "--", "-.", ":", "--")
"""Motors that mirror each other (symmetric paths) overlap: the line styles, and widths decreasing
with the motor's number (motor 1 widest, drawn first), keep each visible."""
AXES = ("X", "Y", "Z")
ENVELOPE_BINS = 400
"""Windows of the min/max bands of Figs 18-19: 50 ms each over the 20 s run, longer than the 22.5 Hz
carrier's period, so each window's min and max are the oscillation's envelope there."""


def _style(label: str) -> dict:
    return dict(STYLE.get(label) or {"label": readable(label)})


def _motor_widths(n: int, widest: float = 1.3, thinnest: float = 0.7) -> np.ndarray:
    return np.linspace(widest, thinnest, n) if n > 1 else np.array([0.5 * (widest + thinnest)])


def _labels(logs: dict, labels) -> list[str]:
    """The labels to draw: ``labels`` (those present in ``logs``), by default ff / ff_retuned / adaptive
    (or every log when none of those is present)."""
    if labels is None:
        chosen = [k for k in DEFAULT_LABELS if k in logs] or list(logs)
    else:
        missing = [k for k in labels if k not in logs]
        if missing:
            raise KeyError(f"no log for {missing}; have {sorted(logs)}")
        chosen = list(labels)
    if not chosen:
        raise ValueError("nothing to plot: no logs")
    return chosen


def _window(log, t0: float) -> tuple[slice, np.ndarray]:
    """(rows of the trajectory: t >= t0 within n_steps, their time shifted to start at 0)."""
    n = log.n_steps
    k0 = int(np.searchsorted(log.t[:n], t0 - 1e-12))
    sl = slice(k0, n)
    return sl, log.t[sl] - t0


def envelope(t: np.ndarray, y: np.ndarray, n_bins: int = 2000) -> tuple[np.ndarray, np.ndarray]:
    """Min/max decimation for plotting: each of ``n_bins`` windows keeps its minimum and its maximum
    (in time order), so a line through them draws what the full signal draws at figure resolution."""
    t, y = np.asarray(t), np.asarray(y)
    N = y.size
    if N <= 2 * n_bins:
        return t, y
    k = int(np.ceil(N / n_bins))
    nb = N // k
    head_t, head_y = t[: nb * k].reshape(nb, k), y[: nb * k].reshape(nb, k)
    i_min, i_max = np.argmin(head_y, axis=1), np.argmax(head_y, axis=1)
    first = np.minimum(i_min, i_max)
    second = np.maximum(i_min, i_max)
    rows = np.arange(nb)
    tt = np.column_stack([head_t[rows, first], head_t[rows, second]]).ravel()
    yy = np.column_stack([head_y[rows, first], head_y[rows, second]]).ravel()
    if nb * k < N:  # the tail window
        tail_t, tail_y = t[nb * k:], y[nb * k:]
        j = sorted({int(np.argmin(tail_y)), int(np.argmax(tail_y))})
        tt, yy = np.concatenate([tt, tail_t[j]]), np.concatenate([yy, tail_y[j]])
    return tt, yy


def band(t: np.ndarray, y: np.ndarray, n_bins: int = 1000) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(window centres, per-window minimum, per-window maximum) of y over ``n_bins`` equal windows:
    the amplitude envelope of a fast oscillation (Figs 18-19)."""
    t, y = np.asarray(t), np.asarray(y)
    k = max(1, int(np.ceil(y.size / n_bins)))
    nb = int(np.ceil(y.size / k))
    pad = nb * k - y.size
    yp = np.concatenate([y, np.full(pad, y[-1])]).reshape(nb, k)
    tp = np.concatenate([t, np.full(pad, t[-1])]).reshape(nb, k)
    return tp.mean(axis=1), yp.min(axis=1), yp.max(axis=1)


def _band_plot(ax, t, y, color, label, n_bins=1000, alpha=0.35):
    tc, lo, hi = band(t, y, n_bins)
    ax.fill_between(tc, lo, hi, color=color, alpha=alpha, lw=0, label=label)
    ax.plot(tc, lo, color=color, lw=0.7)
    ax.plot(tc, hi, color=color, lw=0.7)


def _top_legend(ax, extra=(), title: str | None = None):
    """The legend in one row above the top panel (the curves fill the panels); ``extra``: handles
    added after the panel's own (e.g. ``true_error_proxy``), ``title`` over the entries."""
    handles, labels = ax.get_legend_handles_labels()
    handles, labels = handles + list(extra), labels + [h.get_label() for h in extra]
    ax.legend(handles, labels, loc="lower center", bbox_to_anchor=(0.5, 1.0), fontsize=7, ncol=min(len(labels), 4),
              frameon=False, title=title, title_fontsize=7)


def _shade(ax, stop_windows, label: str | None = "stop points"):
    _shade_windows(ax, stop_windows, label=label, color="0.9")


def _spread(values, about_zero: bool) -> float:
    v = np.concatenate([np.ravel(x) for x in values])
    v = v[np.isfinite(v)]
    if not v.size:
        return float("nan")
    return float(np.max(np.abs(v))) if about_zero else float(np.ptp(v))


def _flat_panels(axs, spreads, centres, unit: str, floor: float, names, default_half: float) -> list[bool]:
    """Mark the panels whose spread is float noise (``figures.is_float_noise`` against the other
    panels' spreads and ``floor``): y range of the other panels' half-height (or ``default_half``)
    about the centre, and the note. Returns which panels were marked."""
    flat = [is_float_noise(s, [o for k, o in enumerate(spreads) if k != j], floor) for j, s in enumerate(spreads)]
    halves = [0.5 * float(np.diff(ax.get_ylim())[0]) for ax, f in zip(axs, flat) if not f]
    half = max(halves, default=default_half)
    for ax, s, c, f, name in zip(axs, spreads, centres, flat, names):
        if f:
            mark_near_zero(ax, s, unit, name, centre=0.0 if abs(c) <= floor else c, half_range=half)
    return flat


def cartesian_tracking(logs: dict, path: Path, t0: float, labels=None, noise_floor_m: float = NOISE_FLOOR_M) -> Path:
    """Figs 12 / 15: X, Y, Z [m] of the plate (FK of the encoders) for each controller, and the reference.
    An axis along which nothing moves (peak-to-peak below ``noise_floor_m`` or float noise next to
    the other axes) is drawn flat at its value with a note, not autoscaled to the rounding noise."""
    chosen = _labels(logs, labels)
    fig, axs = plt.subplots(3, 1, figsize=(6.5, 5.6), sharex=True)
    spreads, centres = [], []
    for j, ax in enumerate(axs):
        vals = []
        for name in chosen:
            log = logs[name]
            sl, t = _window(log, t0)
            ax.plot(t, log.x_est[sl, j], lw=1.1, **_style(name))
            vals.append(log.x_est[sl, j])
        log = logs[chosen[0]]
        sl, t = _window(log, t0)
        ax.plot(t, log.x_ref[sl, j], lw=1.3, **REF_STYLE)
        vals.append(log.x_ref[sl, j])
        spreads.append(_spread(vals, about_zero=False))
        centres.append(float(np.mean(log.x_ref[sl, j])))
        ax.set_ylabel(f"{AXES[j]} [m]")
    _flat_panels(axs, spreads, centres, "m", noise_floor_m, AXES, 1e-3)
    _top_legend(axs[0])
    axs[-1].set_xlabel("t [s]")
    axs[-1].set_xlim(0, t[-1])
    return _save(fig, path)


def cartesian_errors(logs: dict, path: Path, t0: float, labels=None, stop_windows=(),
                     noise_floor_m: float = NOISE_FLOOR_M) -> Path:
    """Figs 13 / 16: e = x_d - x [mm] per axis. The controllers' curves are the error from the
    encoders (x = x_est, FK of the encoder angles: what the robot reports, as the paper's figures);
    the true error x_d - x_true (the plant's plate) is overlaid thin dashed in the same colour
    (``figures.TRUE_ERROR_STYLE``; a log without x_true has none). ``stop_windows`` (trajectory
    time, s) are shaded. An axis whose errors are float noise (below ``noise_floor_m``, or a 1e-9
    fraction of the other axes') is drawn as identically ~0 with a note."""
    chosen = _labels(logs, labels)
    fig, axs = plt.subplots(3, 1, figsize=(6.5, 5.6), sharex=True)
    t_end = 0.0
    spreads = []
    has_true = False
    for j, ax in enumerate(axs):
        _shade(ax, stop_windows, "stop points" if j == 0 else None)
        vals = []
        for name in chosen:
            log = logs[name]
            sl, t = _window(log, t0)
            t_end = max(t_end, float(t[-1]))
            e = 1000.0 * (log.x_ref[sl, j] - log.x_est[sl, j])
            vals.append(e)
            tt, ed = envelope(t, e, 3000)
            (line,) = ax.plot(tt, ed, lw=0.9, **_style(name))
            x_true = getattr(log, "x_true", None)
            if x_true is not None:
                e_true = 1000.0 * (log.x_ref[sl, j] - x_true[sl, j])
                vals.append(e_true)
                plot_true_error(ax, *envelope(t, e_true, 3000), line)
                has_true = True
        spreads.append(_spread(vals, about_zero=True))
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_ylabel(f"e{AXES[j].lower()} [mm]")
    _flat_panels(axs, spreads, [0.0] * 3, "mm", 1000.0 * noise_floor_m, [f"e{a.lower()}" for a in AXES], 1.0)
    mark_stops(axs, {k: logs[k] for k in chosen}, t0)
    _top_legend(axs[0], [true_error_proxy("plate")] if has_true else (), ENCODER_ERROR_TITLE if has_true else None)
    axs[-1].set_xlabel("t [s]")
    axs[-1].set_xlim(0, t_end)
    return _save(fig, path)


def motor_torques(logs: dict, path: Path, t0: float, torque_limit: float, labels=None) -> Path:
    """Figs 14 / 17: applied torque of every motor [N.m], one panel per controller, +-limit drawn.
    Motors are told apart by colour and line style, and drawn with decreasing widths (motor 1 widest,
    at the bottom) so a motor whose torque equals another's (symmetric paths) stays visible."""
    chosen = _labels(logs, labels)
    fig, axs = plt.subplots(len(chosen), 1, figsize=(6.5, 1.2 + 1.9 * len(chosen)), sharex=True, squeeze=False)
    axs = axs[:, 0]
    t_end = 0.0
    for ax, name in zip(axs, chosen):
        log = logs[name]
        sl, t = _window(log, t0)
        t_end = max(t_end, float(t[-1]))
        tau = log.tau_applied[sl]
        widths = _motor_widths(tau.shape[1])
        for i in range(tau.shape[1]):
            tt, u = envelope(t, tau[:, i], 3000)
            ax.plot(tt, u, lw=widths[i], color=MOTOR_COLORS[i % len(MOTOR_COLORS)],
                    ls=MOTOR_STYLES[i % len(MOTOR_STYLES)], zorder=2 + 0.01 * i, label=f"motor {i + 1}")
        for s in (1, -1):
            ax.axhline(s * torque_limit, color="k", lw=0.8, ls="-.",
                       label=f"±{torque_limit:g} N.m limit" if s > 0 else None)
        ax.set_ylim(-1.12 * torque_limit, 1.12 * torque_limit)
        ax.set_ylabel("torque [N.m]")
        ax.set_title(f"{_style(name)['label']}  (peak |τ| {np.max(np.abs(tau)):.1f} N.m)", fontsize=9)
    axs[0].legend(loc="lower right", fontsize=7, ncol=min(5, 1 + log.tau_applied.shape[1]))
    axs[-1].set_xlabel("t [s]")
    axs[-1].set_xlim(0, t_end)
    return _save(fig, path)


def dominant_frequency(t: np.ndarray, y: np.ndarray) -> float | None:
    """[Hz] the frequency of the largest spectral peak of y (its mean removed), None if too short."""
    y = np.asarray(y, dtype=float)
    if y.size < 8:
        return None
    dt = float(np.median(np.diff(t)))
    spec = np.abs(np.fft.rfft(y - y.mean()))
    spec[0] = 0.0
    f = float(np.fft.rfftfreq(y.size, dt)[int(np.argmax(spec))])
    return f if f > 0 else None


def motor_torque_envelopes(log, path: Path, t0: float, torque_limit: float, label: str = "dual_space_ff",
                           frequency_hz: float | None = None, zoom_periods: float = 3.0,
                           n_bins: int = ENVELOPE_BINS) -> Path:
    """The motor torques [N.m] of a long fast oscillation (the 100 G run: 20 s at ~22 Hz), readable:

    - one panel per motor: the min/max band of its torque over ``n_bins`` windows (the oscillation's
      envelope; semi-transparent, its edges drawn), in the motor's colour, with the +-limit, its
      peak and its largest difference to motor 1 (symmetric motions make motors coincide);
    - a panel zoomed on ``zoom_periods`` periods of the carrier (``frequency_hz``, by default the
      reference Z's dominant frequency) around the peak plate acceleration, every sample of every
      motor (widths decreasing with the motor's number so coinciding curves stay visible); the zoom
      window is shaded in the band panels."""
    sl, t = _window(log, t0)
    tau = log.tau_applied[sl]
    nm = tau.shape[1]
    acc = log.xdd_true[sl] if log.xdd_true is not None else log.xdd_ref[sl]
    a_norm = np.linalg.norm(acc, axis=1)
    kp = int(np.argmax(a_norm))
    f = frequency_hz if frequency_hz and frequency_hz > 0 else dominant_frequency(t, log.x_ref[sl, 2])
    half = 0.5 * zoom_periods / f if f else 0.05 * float(t[-1] - t[0])
    a, b = max(float(t[0]), float(t[kp]) - half), min(float(t[-1]), float(t[kp]) + half)
    w_ms = 1000.0 * float(t[-1] - t[0]) / max(1, min(n_bins, t.size))
    peaks = np.max(np.abs(tau), axis=0)
    diff = np.max(np.abs(tau - tau[:, :1]), axis=0)

    fig = plt.figure(figsize=(6.5, 1.15 * nm + 3.2), layout="constrained")
    gs = fig.add_gridspec(nm + 1, 1, height_ratios=[1.0] * nm + [2.3])
    band_axs = []
    for i in range(nm):
        ax = fig.add_subplot(gs[i], sharex=band_axs[0] if band_axs else None)
        band_axs.append(ax)
        c = MOTOR_COLORS[i % len(MOTOR_COLORS)]
        _band_plot(ax, t, tau[:, i], c, f"min/max per {w_ms:.0f} ms window" if i == 0 else None, n_bins)
        ax.axvspan(a, b, color="tab:orange", alpha=0.3, lw=0, zorder=0,
                   label="zoom window (bottom)" if i == 0 else None)
        for s in (1, -1):
            ax.axhline(s * torque_limit, color="k", lw=0.7, ls="-.",
                       label=f"±{torque_limit:g} N.m limit" if (s > 0 and i == 0) else None)
        ax.set_ylim(-1.15 * torque_limit, 1.15 * torque_limit)
        ax.set_ylabel(f"τ{i + 1} [N.m]")
        note = f"motor {i + 1}: peak |τ| {peaks[i]:.1f} N.m"
        if i > 0:
            note += f", max |τ{i + 1} − τ1| {diff[i]:.2g} N.m"
        ax.text(0.005, 0.93, note, transform=ax.transAxes, ha="left", va="top", fontsize=7, color=c,
                bbox=dict(boxstyle="round,pad=0.2", fc="white", ec=c, alpha=0.9), zorder=10)
        ax.tick_params(labelbottom=(i == nm - 1))
    band_axs[0].set_xlim(0, float(t[-1]))
    band_axs[-1].set_xlabel("t [s]")
    n = len(band_axs[0].get_legend_handles_labels()[1])
    band_axs[0].legend(loc="lower center", bbox_to_anchor=(0.5, 1.0), fontsize=7, ncol=n, frameon=False,
                       title=f"{_style(label)['label']}: motor torques", title_fontsize=8)

    axz = fig.add_subplot(gs[nm])
    m = (t >= a) & (t <= b)
    widths = _motor_widths(nm, 2.6, 0.9)
    for i in range(nm):
        axz.plot(t[m], tau[m, i], color=MOTOR_COLORS[i % len(MOTOR_COLORS)], ls=MOTOR_STYLES[i % len(MOTOR_STYLES)],
                 lw=widths[i], zorder=2 + 0.01 * i, label=f"motor {i + 1}")
    for s in (1, -1):
        axz.axhline(s * torque_limit, color="k", lw=0.7, ls="-.")
    axz.set_xlim(a, b)
    axz.set_ylim(-1.15 * torque_limit, 1.15 * torque_limit)
    axz.set_xlabel("t [s]")
    axz.set_ylabel("torque [N.m] (zoom)")
    period = f" of {1000.0 / f:.1f} ms" if f else ""
    axz.set_title(f"zoom: {zoom_periods:g} periods{period} around the peak plate acceleration "
                  f"({a_norm[kp] / G_EARTH:.1f} G at t = {t[kp]:.2f} s)", fontsize=8)
    if nm > 1 and np.max(diff) <= 1e-3 * max(float(np.max(peaks)), 1e-12):
        axz.text(0.005, 0.04, f"motors 1-{nm} coincide within {np.max(diff):.1g} N.m (symmetric motion)",
                 transform=axz.transAxes, ha="left", va="bottom", fontsize=7,
                 bbox=dict(boxstyle="round,pad=0.2", fc="white", ec="0.6", alpha=0.9), zorder=10)
    axz.legend(loc="upper right", fontsize=7, ncol=nm)
    return _save(fig, path)


def adaptive_estimates(log, path: Path, t0: float, truth: dict, m_bounds, i_bounds, title: str | None = None) -> Path:
    """M̂ [kg] and Î [kg.m²] of the adaptive controller over time, with the plant's parameter,
    its effective value along the reference (what a perfect adaptation would reach) and the
    adaptation bounds (dashed; the admissible range between them shaded, with its legend entry)."""
    th = log.internals["theta_hat"]
    sl, t = _window(log, t0)
    spec = (
        (r"$\hat{M}$ [kg]", "kg", 0, m_bounds, truth.get("m_tot_kg"), truth.get("m_tot_effective_kg")),
        (r"$\hat{I}$ [kg.m²]", "kg.m²", 1, i_bounds, truth.get("i_tot_kgm2"), truth.get("i_tot_effective_kgm2")),
    )
    fig, axs = plt.subplots(2, 1, figsize=(6.5, 4.4), sharex=True)
    for ax, (ylabel, unit, j, (a, b), par, eff) in zip(axs, spec):
        ax.axhspan(a, b, color="0.9", lw=0, zorder=0, label="shaded: admissible range (between the bounds)")
        ax.axhline(a, color="0.4", lw=0.8, ls="--", label=f"adaptation bounds [{a:.4g}, {b:.4g}] {unit}")
        ax.axhline(b, color="0.4", lw=0.8, ls="--")
        if par is not None:
            ax.axhline(par, color="k", lw=1.0, ls=":", label=f"plant parameter {par:.4g} {unit}")
        if eff is not None:
            ax.axhline(eff, color="tab:green", lw=1.2, ls="-.", label=f"plant effective {eff:.4g} {unit}")
        ax.plot(t, th[sl, j], color="tab:red", lw=1.2, label=f"estimate (end {th[sl, j][-1]:.4g} {unit})")
        ax.set_ylabel(ylabel)
        lo = min(a, float(np.min(th[sl, j])), *(v for v in (par, eff) if v is not None))
        hi = max(b, float(np.max(th[sl, j])), *(v for v in (par, eff) if v is not None))
        pad = 0.08 * (hi - lo)
        ax.set_ylim(lo - pad, hi + pad)
        ax.legend(loc="best", fontsize=7)
    if title:
        axs[0].set_title(title, fontsize=9)
    axs[-1].set_xlabel("t [s]")
    axs[-1].set_xlim(0, t[-1])
    return _save(fig, path)


def kffc_sweep(rows: list[dict], path: Path, k_tuned: float, adaptive_rmse: float | None = None,
               k_not_retuned: float | None = None, not_retuned_rmse: float | None = None) -> Path:
    """RMSE of the dual-space feedforward against K_ffc [kg]; the tuned (minimising) gain marked, the
    adaptive controller's RMSE as a horizontal line, and the not-retuned gain (r4-30g) marked."""
    rows = sorted(rows, key=lambda r: r["k_ffc_kg"])
    k = np.array([r["k_ffc_kg"] for r in rows])
    e = np.array([r["rmse_mm"] for r in rows])
    kf = r"$K_\mathrm{ffc}$"
    fig, ax = plt.subplots(figsize=(6.0, 3.4))
    ax.plot(k, e, "o-", color="tab:blue", ms=4, lw=1.1, label=LABELS["dual_space_ff"])
    e_t = float(e[np.argmin(np.abs(k - k_tuned))])
    ax.plot([k_tuned], [e_t], "*", color="tab:green", ms=13, zorder=5,
            label=f"tuned {kf} = {k_tuned:.3f} kg ({e_t:.3f} mm)")
    if k_not_retuned is not None:
        e_n = not_retuned_rmse if not_retuned_rmse is not None else float(np.interp(k_not_retuned, k, e))
        ax.axvline(k_not_retuned, color="tab:blue", lw=0.8, ls="--")
        ax.plot([k_not_retuned], [e_n], "s", color="tab:blue", ms=7, mfc="white", zorder=5,
                label=f"not retuned {kf} = {k_not_retuned:.3f} kg ({e_n:.3f} mm)")
    if adaptive_rmse is not None:
        ax.axhline(adaptive_rmse, color="tab:red", lw=1.2,
                   label=f"{LABELS['dual_space_adaptive']} ({adaptive_rmse:.3f} mm)")
    ax.set_xlabel(f"{kf} [kg]")
    ax.set_ylabel("RMSE [mm]")
    ax.set_ylim(bottom=0.0)
    ax.legend(loc="best", fontsize=7)
    return _save(fig, path)


def _peak_window(log, sl, t, half_width: float):
    """Zoom window of +-half_width [s] (trajectory time) around the reference's largest |z - z_start|."""
    z = log.x_ref[sl, 2]
    kp = int(np.argmax(np.abs(z - z[0])))
    tc = float(t[kp])
    return (tc - half_width, tc + half_width)


def vertical_tracking(log, path: Path, t0: float, zoom_s: float = 0.15, label: str = "dual_space_ff") -> Path:
    """Fig. 18: Z [m] over the whole run (the controller's band of min/max per window, the desired
    envelope dotted), a panel zoomed on ``zoom_s`` seconds around the largest excursion (every
    sample), and the Z error band [mm]: from the encoders (z = FK of the encoder angles, filled) and,
    where the log has x_true, the true plate's (its edges thin dashed, ``figures.TRUE_ERROR_STYLE``)."""
    sl, t = _window(log, t0)
    z_ref, z = log.x_ref[sl, 2], log.x_est[sl, 2]
    ff = _style(label)
    ff.setdefault("color", "tab:blue")
    fig, axs = plt.subplots(3, 1, figsize=(6.5, 6.6), gridspec_kw={"height_ratios": [1.2, 1.2, 0.9]})
    ax = axs[0]
    _band_plot(ax, t, z, ff["color"], f"{ff['label']} (min/max band)", ENVELOPE_BINS)
    tc, lo, hi = band(t, z_ref, ENVELOPE_BINS)
    ax.plot(tc, lo, ":", color="k", lw=1.0, label="Desired (envelope)")
    ax.plot(tc, hi, ":", color="k", lw=1.0)
    a, b = _peak_window(log, sl, t, zoom_s / 2)
    ax.axvspan(a, b, color="tab:orange", alpha=0.5, lw=0)
    ax.axvline(0.5 * (a + b), color="tab:orange", lw=1.0, label="zoomed window")
    ax.set_xlim(0, t[-1])
    ax.set_xlabel("t [s]")
    ax.set_ylabel("Z [m]")
    ax.legend(loc="lower center", bbox_to_anchor=(0.5, 1.0), fontsize=7, ncol=3, frameon=False)
    ax = axs[1]
    m = (t >= a) & (t <= b)
    ax.plot(t[m], z[m], lw=1.2, **ff)
    ax.plot(t[m], z_ref[m], lw=1.4, **dict(REF_STYLE, label="Desired"))
    ax.set_xlim(a, b)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("Z [m] (zoom)")
    ax.legend(loc="upper right", fontsize=7)
    ax = axs[2]
    x_true = getattr(log, "x_true", None)
    _band_plot(ax, t, 1000.0 * (z_ref - z), ff["color"], None if x_true is None else "from the encoders", ENVELOPE_BINS)
    if x_true is not None:  # the true plate's error band: its edges, thin dashed over the encoders' band
        tc, lo, hi = band(t, 1000.0 * (z_ref - x_true[sl, 2]), ENVELOPE_BINS)
        ax.plot(tc, lo, color=ff["color"], label="true plate", **TRUE_ERROR_STYLE)
        ax.plot(tc, hi, color=ff["color"], **TRUE_ERROR_STYLE)
        ax.legend(loc="upper right", fontsize=7, title="ez (min/max band)", title_fontsize=7)
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_xlim(0, t[-1])
    ax.set_xlabel("t [s]")
    ax.set_ylabel("ez [mm]")
    return _save(fig, path)


def vertical_acceleration(log, path: Path, t0: float, g_lines: float | None = None) -> Path:
    """Fig. 19: the true plate's Z acceleration [m/s²] over the run (min/max band of every sample
    per window: 200k samples make a light PNG), with the +-``g_lines`` G lines (the scenario's asked
    peak; None: the reference's peak |z''|; g = 9.81 m/s²), the achieved peak marked, and a G scale
    on the right."""
    sl, t = _window(log, t0)
    a = log.xdd_true[sl, 2]
    fig, ax = plt.subplots(figsize=(6.5, 3.6))
    _band_plot(ax, t, a, "tab:blue", "plate Z acceleration (true, min/max band)", ENVELOPE_BINS)
    if g_lines is None:
        src = log.xdd_ref if getattr(log, "xdd_ref", None) is not None else log.xdd_true
        g_lines, what = float(np.max(np.abs(src[sl, 2]))) / G_EARTH, "reference peak"
    else:
        what = "asked"
    lim = g_lines * G_EARTH
    ax.axhline(lim, color="tab:red", lw=1.0, ls="--", label=f"±{g_lines:.3g} G ({what})")
    ax.axhline(-lim, color="tab:red", lw=1.0, ls="--")
    k = int(np.argmax(np.abs(a)))
    ax.plot([t[k]], [a[k]], "v" if a[k] > 0 else "^", color="k", ms=6,
            label=f"achieved peak |z''| {abs(a[k]):.0f} m/s² ({abs(a[k]) / G_EARTH:.1f} G)")
    ax.set_xlim(0, t[-1])
    top = 1.15 * max(lim, float(np.max(np.abs(a))))
    ax.set_ylim(-top, top)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("Z acceleration [m/s²]")
    sec = ax.secondary_yaxis("right", functions=(lambda v: v / G_EARTH, lambda v: v * G_EARTH))
    sec.set_ylabel("Z acceleration [G]")
    ax.legend(loc="lower center", bbox_to_anchor=(0.5, 1.0), fontsize=7, ncol=3, frameon=False)
    return _save(fig, path)


# --- per scenario --------------------------------------------------------------------------------


def _rel(out: dict, fig_dir: Path) -> dict[str, str]:
    return {k: str(Path(v).relative_to(fig_dir.parent)) for k, v in out.items()}


def _adaptive_figs(result, exp, fig_dir: Path, prefix: str, t0: float) -> dict:
    out = {}
    titles = {"dual_space_adaptive": f"{LABELS['dual_space_adaptive']} (pkmlab gains)",
              "dual_space_adaptive_paper_gains": f"{LABELS['dual_space_adaptive']} (paper's γ and λ0)"}
    for label, key, fname in (("dual_space_adaptive", "adaptation", "adaptive_estimates.png"),
                              ("dual_space_adaptive_paper_gains", "adaptation_paper_gains",
                               "adaptive_estimates_paper_gains.png")):
        if label in result["logs"] and "theta_hat" in result["logs"][label].internals:
            out[key] = adaptive_estimates(result["logs"][label], fig_dir / f"{prefix}{fname}", t0, result["truth"],
                                          exp.adaptive.m_tot_bounds, exp.adaptive.i_tot_bounds, titles[label])
    return out


def write_r4_figures(result: dict, exp, fig_dir: Path, prefix: str = "", formats=None,
                     fig_numbers: tuple[int, int, int] | None = None) -> dict[str, str]:
    """The pick-and-place figures of one R4 scenario, numbered ``fig_numbers`` (tracking, errors, torques:
    the scenario's comparison, e.g. Figs 12-14 for r4-20g-payload, 15-17 for r4-30g; None: 12-14, or
    15-17 when the result has a retuned feedforward). Returns name -> PNG path relative to
    ``fig_dir.parent``: tracking, errors, torques, kffc_sweep, adaptation[, adaptation_paper_gains].
    ``formats`` (e.g. ``("png", "pdf")``): also write these formats next to each PNG (default:
    ``figures.FORMATS``)."""
    fig_dir = Path(fig_dir)
    fig_dir.mkdir(parents=True, exist_ok=True)
    logs, met = result["logs"], result["metrics"]
    t0 = result["reference_info"]["settle_time_s"]
    n_track, n_err, n_tau = fig_numbers or ((15, 16, 17) if "dual_space_ff_retuned" in logs else (12, 13, 14))
    stops = getattr(result.get("cycle"), "stop_windows", ())
    main = [k for k in DEFAULT_LABELS if k in logs]
    with output_formats(formats):
        out = {
            "tracking": cartesian_tracking(logs, fig_dir / f"{prefix}fig{n_track}_tracking.png", t0, main),
            "errors": cartesian_errors(logs, fig_dir / f"{prefix}fig{n_err}_errors.png", t0, main, stops),
            "torques": motor_torques(logs, fig_dir / f"{prefix}fig{n_tau}_torques.png", t0,
                                     exp.actuator.torque_limit, main),
        }
        if result.get("kffc_sweep") and result.get("k_ffc_tuned") is not None:  # None: no run of the sweep finished
            retuned = "dual_space_ff_retuned" in met and met["dual_space_ff"].get("k_ffc") is not None
            out["kffc_sweep"] = kffc_sweep(
                result["kffc_sweep"], fig_dir / f"{prefix}kffc_sweep.png", result["k_ffc_tuned"],
                adaptive_rmse=met.get("dual_space_adaptive", {}).get("rmse_mm"),
                k_not_retuned=met["dual_space_ff"]["k_ffc"] if retuned else None,
                not_retuned_rmse=met["dual_space_ff"]["rmse_mm"] if retuned else None,
            )
        out.update(_adaptive_figs(result, exp, fig_dir, prefix, t0))
    return _rel(out, fig_dir)


def write_r4_100g_figures(result: dict, exp, fig_dir: Path, prefix: str = "", formats=None) -> dict[str, str]:
    """Figs 18-19 and the motor torques of the 100 G vertical run: tracking, acceleration, torques
    (per-motor envelopes and a zoom on the peak, ``motor_torque_envelopes``). The G lines of Fig. 19
    are the scenario's asked peak (``exp.peak_acceleration_g``). ``formats``: as ``write_r4_figures``."""
    fig_dir = Path(fig_dir)
    fig_dir.mkdir(parents=True, exist_ok=True)
    log = result["logs"]["dual_space_ff"]
    t0 = result["reference_info"]["settle_time_s"]
    g_asked = float(getattr(exp, "peak_acceleration_g", 0.0) or result["reference_info"].get(
        "peak_acceleration_g_on_samples", 100.0))
    with output_formats(formats):
        out = {
            "tracking": vertical_tracking(log, fig_dir / f"{prefix}fig18_vertical_tracking.png", t0),
            "acceleration": vertical_acceleration(log, fig_dir / f"{prefix}fig19_vertical_acceleration.png", t0,
                                                  g_lines=g_asked),
            "torques": motor_torque_envelopes(log, fig_dir / f"{prefix}torques.png", t0, exp.actuator.torque_limit,
                                              "dual_space_ff",
                                              frequency_hz=result["reference_info"].get("frequency_hz")),
        }
    return _rel(out, fig_dir)


def write_delta_figures(result: dict, exp, fig_dir: Path, prefix: str = "", formats=None) -> dict[str, str]:
    """The Delta on the Adept cycle: tracking, errors, torques (all its controllers), adaptation.
    ``formats``: as ``write_r4_figures``."""
    fig_dir = Path(fig_dir)
    fig_dir.mkdir(parents=True, exist_ok=True)
    logs = result["logs"]
    t0 = result["reference_info"]["settle_time_s"]
    labels = list(logs)
    stops = getattr(result.get("cycle"), "stop_windows", ())
    with output_formats(formats):
        out = {
            "tracking": cartesian_tracking(logs, fig_dir / f"{prefix}tracking.png", t0, labels),
            "errors": cartesian_errors(logs, fig_dir / f"{prefix}errors.png", t0, labels, stops),
            "torques": motor_torques(logs, fig_dir / f"{prefix}torques.png", t0, exp.actuator.torque_limit, labels),
        }
        out.update(_adaptive_figs(result, exp, fig_dir, prefix, t0))
    return _rel(out, fig_dir)
