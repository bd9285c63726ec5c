"""An animation of the robot following its trajectory (``figures/animation.gif`` of a run folder),
drawn from the run's log (no re-simulation): the robot at the true state of each frame, the reference
beside it, the error magnified.

What is drawn, per frame (``Frames``, pure arrays; ``Canvas`` draws them):

- left, the whole robot at its true state: the arms (pivot -> elbow at the true arm angle), the
  forearms (elbow -> plate attachment), the plate at the true plate position, the reference path
  (thin dotted) and the reference point (+); the Delta family in an axonometric view
  (``AXONOMETRIC``, azimuth -70 deg, elevation 20 deg), PAR2 in its own plane (x, z);
- right, the path's plane (the two axes the reference moves most along over the window, in mm): the
  reference path, the reference point, the true plate with its error from the reference magnified
  x N (``error_scale``), the magnified true path so far;
- the text: the scenario, the robot, the controller, the time [s], "slowed x M" (the GIF's playing
  time against real time), "errors x N", once a fault has started its kind and start, and once the
  supervisor stopped the run, the stop's time.

The window: one cycle of a pick-and-place (the cycle in which the first fault starts, or the
supervisor stopped the run; else the first), three periods of an oscillation around its largest
reference acceleration, otherwise the whole trajectory. Frames past the log's last row show the robot
where it stopped while the reference goes on.

Cost: one figure for all frames, the static parts drawn once (blitting on the Agg canvas), GIF written
by Pillow with one palette. About 0.1-0.2 s of CPU per animation; docs/animation.md has the figures.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...errors import PkmlabError
from .style import readable

FRAMES = 60
"""Default number of frames (``[outputs] animation_frames``)."""
FRAME_MS = 50
"""[ms] each frame's display time in the GIF (20 frames/s; browsers slow down delays below 20 ms)."""
SIZE_PX = (480, 320)
"""The canvas [px]."""
OSCILLATION_PERIODS = 3.0
"""Periods of an oscillation shown (around its largest reference acceleration)."""
ERROR_FRACTION = 0.2
"""The automatic error scale makes the 95th percentile of the error this fraction of the path's span."""
AZIMUTH_DEG, ELEVATION_DEG = -70.0, 20.0


class RendererMissing(PkmlabError, RuntimeError):
    """The GIF cannot be written: Pillow is missing or refused the file."""


def _axonometric(az_deg: float = AZIMUTH_DEG, el_deg: float = ELEVATION_DEG) -> np.ndarray:
    """(2, 3) orthographic projection: rows = screen right, screen up, for a camera at azimuth ``az``
    (about z, from x) and elevation ``el`` above the horizontal."""
    az, el = math.radians(az_deg), math.radians(el_deg)
    right = np.array([-math.sin(az), math.cos(az), 0.0])
    up = np.array([-math.sin(el) * math.cos(az), -math.sin(el) * math.sin(az), math.cos(el)])
    return np.stack([right, up])


AXONOMETRIC = _axonometric()


@dataclass
class Frames:
    """What each frame draws (SI; frame k of F). ``rows``: the log's row of each frame (past the last
    logged row: that row, the robot where it stopped)."""

    t: np.ndarray  # (F,) [s] the frame's time on the run's clock
    rows: np.ndarray  # (F,) log rows
    plate: np.ndarray  # (F, d) [m] true plate position
    ref: np.ndarray  # (F, d) [m] reference position
    pivots: np.ndarray  # (n, d) [m]
    elbows: np.ndarray  # (F, n, d) [m]
    attach: np.ndarray  # (F, n, d) [m]
    path: np.ndarray  # (P, d) [m] the reference over the window (for the thin line)
    true_path: np.ndarray  # (P, d) [m] the true plate over the window, same samples as path
    path_t: np.ndarray  # (P,) [s]
    projection: np.ndarray  # (2, d): the robot panel's screen coordinates = projection @ point
    axes: tuple[int, int]  # the path panel's two coordinates
    axis_names: tuple[str, str]
    error_scale: float  # N: the drawn error is N (plate - ref)
    slowed: float  # M: playing time / real time
    stopped_at: float | None  # [s] the supervisor's stop, or None
    faults: tuple  # ((start [s], kind), ...) of the scenario's injected faults
    scenario: str
    robot: str
    controller: str
    frame_ms: int = FRAME_MS

    @property
    def n(self) -> int:
        return len(self.t)


def main_controller(result, name: str | None = None) -> str:
    """The run an animation shows: ``name``, or the comparison's first column, or the scenario's first
    controller, among the runs with samples in the trajectory window."""
    from ...analysis.comparison import plottable

    ok = plottable(result)
    if name is not None:
        if name not in ok:
            raise ValueError(f"controller {name!r} has no samples in the trajectory window to animate")
        return name
    order = [c for c in result.scenario.comparison.columns] + [c.name for c in result.scenario.controllers]
    for c in order:
        if c in ok:
            return c
    raise ValueError("no run has samples in the trajectory window: nothing to animate")


def window(result, log) -> tuple[float, float]:
    """(t0, t1) [s] of the animation on the run's clock (module docstring)."""
    settle = result.scenario.protocol.settle_time_s
    t = log.t
    t_end = float(t[-1])
    cycle = getattr(result.cycle, "cycle_time", None)
    freq = result.reference_info.get("frequency_hz")
    if cycle:
        n_cycles = int(getattr(result.cycle, "n_cycles", 1) or 1)
        events = [f.start_s for f in result.resolved.faults] + ([log.estop["time_s"]] if log.estop else [])
        k = int((min(events) - settle) // cycle) if events else 0
        t0 = settle + min(max(k, 0), n_cycles - 1) * cycle
        return t0, min(t0 + cycle, t_end)
    if freq:
        sl = t >= settle
        acc = np.linalg.norm(np.nan_to_num(log.xdd_ref[sl]), axis=1)
        tc = float(t[sl][int(np.argmax(acc))])
        half = 0.5 * OSCILLATION_PERIODS / freq
        t0 = min(max(tc - half, settle), max(t_end - 2 * half, settle))
        return t0, min(t0 + 2 * half, t_end)
    return settle, t_end


def nice_scale(target: float) -> float:
    """The largest of 1, 2, 5 x 10^k not above ``target`` (at least 1)."""
    if not math.isfinite(target) or target <= 1.0:
        return 1.0
    k = math.floor(math.log10(target))
    return float(max(m * 10**k for m in (1, 2, 5) if m * 10**k <= target))


def frames(result, controller: str | None = None, n_frames: int = FRAMES, error_scale: float | None = None,
           frame_ms: int = FRAME_MS) -> Frames:
    """The frames of ``result``'s animation (module docstring). ValueError when the log's true state
    is not finite on a frame (nothing true to draw)."""
    from ...robots.points import leg_points

    name = main_controller(result, controller)
    log = result.runs[name].log
    robot = result.resolved.robot
    t0, t1 = window(result, log)
    last = max(log.n_steps - 1, 0)
    t = np.linspace(t0, t1, int(n_frames))
    rows = np.minimum(np.searchsorted(log.t, t - 1e-12), last)
    plate, q = log.x_true[rows], log.q_true[rows]
    bad = ~(np.isfinite(plate).all(axis=1) & np.isfinite(q).all(axis=1))
    if bad.any():
        k = int(rows[np.argmax(bad)])
        raise ValueError(f"the log of {name} has no finite true state at t = {log.t[k]:.6g} s (row {k}): "
                         "nothing true to draw")
    pivots, elbows, attach = leg_points(robot, plate, q)
    i0, i1 = np.searchsorted(log.t, [t0 - 1e-12, t1 + 1e-12])
    step = max(1, (i1 - i0) // 400)
    prow = np.arange(i0, i1, step)
    path, true_path = log.x_ref[prow], log.x_true[np.minimum(prow, last)]
    d = path.shape[1]
    if d == 3:
        spans = np.ptp(path, axis=0)
        top = [int(a) for a in np.argsort(-spans, kind="stable")[:2]]
        if spans[top[1]] <= 1e-6:  # a straight line: beside it x (z for a line along x)
            top[1] = 0 if top[0] != 0 else 2
        axes = tuple(sorted(top))
        names, projection = ("X", "Y", "Z"), AXONOMETRIC
    else:
        axes, names, projection = (0, 1), ("X", "Z"), np.eye(2)
    stopped = log.estop["time_s"] if log.estop else None
    if error_scale is None:
        live = prow[(prow <= last) & (log.t[prow] <= (np.inf if stopped is None else stopped))]  # the tracking
        err = np.linalg.norm((log.x_true[live] - log.x_ref[live])[:, list(axes)], axis=1)
        err = err[np.isfinite(err)]
        p95 = float(np.percentile(err, 95)) if err.size else 0.0
        span = max(float(np.ptp(path[:, list(axes)], axis=0).max()), 0.01)
        error_scale = nice_scale(ERROR_FRACTION * span / p95) if p95 > 0 else 1.0
    slowed = n_frames * frame_ms / 1000.0 / max(t1 - t0, 1e-9)
    ref = log.x_ref[np.searchsorted(log.t, t - 1e-12).clip(0, len(log.t) - 1)]  # the reference goes on after a stop
    return Frames(t=t, rows=rows, plate=plate, ref=ref, pivots=pivots, elbows=elbows, attach=attach, path=path,
                  true_path=true_path, path_t=log.t[prow], projection=projection, axes=axes,
                  axis_names=(names[axes[0]], names[axes[1]]), error_scale=float(error_scale), slowed=float(slowed),
                  stopped_at=stopped, faults=tuple((f.start_s, f.kind) for f in result.resolved.faults),
                  scenario=result.scenario.name, robot=result.resolved.robot_name, controller=readable(name),
                  frame_ms=frame_ms)


def _segments(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(3n, 2): segments a_i -> b_i separated by NaN rows (one Line2D draws them all)."""
    out = np.full((3 * len(a), 2), np.nan)
    out[0::3], out[1::3] = a, b
    return out


def _fit(ax, lo, hi, size_px, pad: float = 0.05) -> None:
    """Limits of ``ax`` holding the box lo..hi with one scale on both axes (its box's aspect)."""
    pos = ax.get_position()
    aspect = pos.width * size_px[0] / (pos.height * size_px[1])  # the box's width / height
    c, half = 0.5 * (lo + hi), 0.5 * (hi - lo) * (1 + 2 * pad)
    half = np.maximum(half, [half[1] * aspect, half[0] / aspect])
    ax.set_xlim(c[0] - half[0], c[0] + half[0])
    ax.set_ylim(c[1] - half[1], c[1] + half[1])


def _pil():
    """Pillow's Image, ImageDraw and ImageFont, or RendererMissing (one line)."""
    try:
        from PIL import Image, ImageDraw, ImageFont
    except ImportError:
        raise RendererMissing("animation: Pillow (PIL) is not installed, so no GIF can be written "
                              "(pip install pillow)") from None
    return Image, ImageDraw, ImageFont


class Canvas:
    """One Agg figure drawing ``Frames`` frame after frame: the static parts are drawn once and
    restored for each frame, the moving artists updated (set_data) and drawn over them; the clock is
    written by Pillow (a matplotlib text costs ~4 ms a frame, Pillow's 0.2 ms)."""

    def __init__(self, fr: Frames, size_px=SIZE_PX):
        from matplotlib import font_manager
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        self.Image, self.ImageDraw, font = _pil()
        self.font = font.truetype(font_manager.findfont(font_manager.FontProperties()), 10)
        self.fr = fr
        dpi = 100
        self.fig = fig = Figure(figsize=(size_px[0] / dpi, size_px[1] / dpi), dpi=dpi)
        self.canvas = FigureCanvasAgg(fig)
        P = fr.projection
        self.robot_ax = ra = fig.add_axes((0.0, 0.0, 0.5, 0.84))
        self.path_ax = pa = fig.add_axes((0.60, 0.17, 0.38, 0.64))
        ra.set_axis_off()
        pts = np.concatenate([fr.pivots @ P.T, (fr.elbows @ P.T).reshape(-1, 2), (fr.attach @ P.T).reshape(-1, 2),
                              fr.path @ P.T])
        _fit(ra, pts.min(axis=0), pts.max(axis=0), size_px)
        base = fr.pivots @ P.T
        ring = np.vstack([base, base[:1]]) if len(base) > 2 else base
        ra.plot(ring[:, 0], ring[:, 1], color="0.6", lw=1.0 if len(base) > 2 else 3.0, solid_capstyle="butt")
        ra.plot(base[:, 0], base[:, 1], "s", color="0.3", ms=4)
        pp = fr.path @ P.T
        ra.plot(pp[:, 0], pp[:, 1], ls=":", color="k", lw=0.8)
        i, j = fr.axes
        mm = 1e3
        pa.plot(fr.path[:, i] * mm, fr.path[:, j] * mm, color="k", lw=0.7, label="reference")
        sub = fr.path[:, [i, j]] * mm
        c, half = 0.5 * (sub.max(axis=0) + sub.min(axis=0)), 0.5 * max(float(np.ptp(sub, axis=0).max()), 10.0) * 1.35
        pa.set_xlim(c[0] - half, c[0] + half)
        pa.set_ylim(c[1] - half, c[1] + half)
        pa.set_aspect("equal", adjustable="box")
        pa.tick_params(labelsize=6, length=2, pad=1)
        pa.set_xlabel(f"{fr.axis_names[0]} [mm]", fontsize=7, labelpad=1)
        pa.set_ylabel(f"{fr.axis_names[1]} [mm]", fontsize=7, labelpad=1)
        pa.grid(True, alpha=0.3)
        pa.set_title(f"path in the {fr.axis_names[0]}-{fr.axis_names[1]} plane", fontsize=7, pad=2)
        fig.text(0.01, 0.975, f"{fr.scenario} ({fr.robot}): {fr.controller}", fontsize=8, va="top", weight="bold")
        fig.text(0.99, 0.895, f"errors x {fr.error_scale:g}    slowed x {fr.slowed:.3g}", fontsize=7, va="top",
                 ha="right")
        anim = dict(animated=True)
        self.arms = ra.plot([], [], color="tab:blue", lw=2.4, solid_capstyle="round", **anim)[0]
        self.forearms = ra.plot([], [], color="0.35", lw=1.0, **anim)[0]
        self.plate = ra.plot([], [], color="tab:orange", lw=2.0, **anim)[0]
        self.ref_mark = ra.plot([], [], "+", color="k", ms=7, mew=1.2, **anim)[0]
        self.trail = pa.plot([], [], color="tab:red", lw=0.7, label=f"true plate, error x {fr.error_scale:g}",
                             **anim)[0]
        self.err = pa.plot([], [], color="tab:red", lw=1.2, marker="o", ms=4, markevery=[1], **anim)[0]
        self.ref_dot = pa.plot([], [], "o", mfc="none", mec="k", ms=6, **anim)[0]
        pa.legend(loc="upper center", bbox_to_anchor=(0.5, -0.17), fontsize=6, frameon=False, ncol=2,
                  handlelength=1.5)
        self.canvas.draw()
        self.background = self.canvas.copy_from_bbox(fig.bbox)
        self.mag_path = fr.path + fr.error_scale * (fr.true_path - fr.path)

    def screen(self, points: np.ndarray) -> np.ndarray:
        """The robot panel's coordinates of ``points`` (..., d)."""
        return points @ self.fr.projection.T

    def clock(self, k: int) -> str:
        fr = self.fr
        text = f"t = {fr.t[k]:.4f} s"
        for start, kind in fr.faults:
            if fr.t[k] >= start:
                text += f"   {kind.replace('_', ' ')} fault from {start:.4g} s"
        if fr.stopped_at is not None and fr.t[k] >= fr.stopped_at:
            text += f"   (supervisor stop at {fr.stopped_at:.4f} s)"
        return text

    def draw(self, k: int):
        """Frame k as an RGB PIL image."""
        fr, (i, j), mm = self.fr, self.fr.axes, 1e3
        self.canvas.restore_region(self.background)
        piv, elb, att = self.screen(fr.pivots), self.screen(fr.elbows[k]), self.screen(fr.attach[k])
        self.arms.set_data(*_segments(piv, elb).T)
        self.forearms.set_data(*_segments(elb, att).T)
        ring = att if len(att) == 2 else np.vstack([att, att[:1]])
        self.plate.set_data(*ring.T)
        r = self.screen(fr.ref[k])
        self.ref_mark.set_data([r[0]], [r[1]])
        mag = fr.ref[k] + fr.error_scale * (fr.plate[k] - fr.ref[k])
        upto = fr.path_t <= fr.t[k] + 1e-12
        self.trail.set_data(self.mag_path[upto, i] * mm, self.mag_path[upto, j] * mm)
        self.err.set_data([fr.ref[k, i] * mm, mag[i] * mm], [fr.ref[k, j] * mm, mag[j] * mm])
        self.ref_dot.set_data([fr.ref[k, i] * mm], [fr.ref[k, j] * mm])
        for a in (self.forearms, self.arms, self.plate, self.ref_mark):
            self.robot_ax.draw_artist(a)
        for a in (self.trail, self.err, self.ref_dot):
            self.path_ax.draw_artist(a)
        w, h = self.canvas.get_width_height()
        im = self.Image.frombuffer("RGBA", (w, h), self.canvas.buffer_rgba(), "raw", "RGBA", 0, 1).convert("RGB")
        self.ImageDraw.Draw(im).text((4, 20), self.clock(k), fill=(0, 0, 0), font=self.font)
        return im


def write_gif(images: list, path: Path, frame_ms: int = FRAME_MS, colors: int = 64) -> Path:
    """``images`` (RGB PIL images) as a looping GIF at ``frame_ms`` per frame, one adaptive palette of
    ``colors`` (from the first, middle and last frames). RendererMissing (one line) without Pillow or
    when the file cannot be written."""
    Image, _, _ = _pil()
    sample = Image.new("RGB", (images[0].width, 3 * images[0].height))
    for n, im in enumerate((images[0], images[len(images) // 2], images[-1])):
        sample.paste(im, (0, n * im.height))
    palette = sample.quantize(colors=colors, method=Image.Quantize.FASTOCTREE)
    frames_p = [im.quantize(palette=palette, dither=Image.Dither.NONE) for im in images]
    path = Path(path)
    try:  # optimize=False: Pillow's palette optimisation per frame triples the time for 2.5x smaller files
        frames_p[0].save(path, save_all=True, append_images=frames_p[1:], duration=int(frame_ms), loop=0,
                         optimize=False)
    except (OSError, ValueError) as e:
        path.unlink(missing_ok=True)  # no half-written file left in the run folder
        raise RendererMissing(f"animation: the GIF {path.name} could not be written "
                              f"({type(e).__name__}: {e})") from None
    return path


def write_animation(result, path: Path, controller: str | None = None, n_frames: int = FRAMES,
                    error_scale: float | None = None) -> Path:
    """Draw ``result``'s animation (module docstring) into ``path`` (a GIF). Returns ``path``."""
    fr = frames(result, controller, n_frames, error_scale)
    cv = Canvas(fr)
    return write_gif([cv.draw(k) for k in range(fr.n)], path, fr.frame_ms)
