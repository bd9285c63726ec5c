"""The paper's extreme test (Figs 18-19): a vertical oscillation whose amplitude swells and fades, up to 100 G.

    z(t) = z0 + A(t) sin(w t),    A(t) = A_max sin^2(pi t / T),    x = x0, y = y0,   0 <= t <= T

with the exact derivatives (A' = A_max (pi/T) sin(2 pi t/T), A'' = 2 A_max (pi/T)^2 cos(2 pi t/T))

    z'  = A' sin(w t) + A w cos(w t)
    z'' = (A'' - A w^2) sin(w t) + 2 A' w cos(w t)

A(0) = A'(0) = 0, so the motion starts at rest with z''(0) = 0; at t = T the same holds for z
and z', and z''(T) = 2 A_max (pi/T)^2 sin(w T), zero when w T is a multiple of pi (which
``vertical_100g`` arranges).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar

from ..errors import ConvergenceError
from .cartesian import G_EARTH
from ..blocks import TrajectoryKind

_CHUNK = 1_000_000  # samples per block in peak_acceleration (keeps a 20 s / 1e-5 s scan at ~100 MB)


@dataclass(frozen=True)
class VerticalOscillation:
    """z(t) = z0 + A_max sin^2(pi t / T) sin(omega t) about ``centre``; rest at ``centre`` outside [0, T].

    Same duck type as ``CartesianTrajectory`` (``duration``, ``dim``, ``sample``, ``peak_acceleration``).
    """

    centre: np.ndarray
    """(x0, y0, z0) [m]: the point the plate oscillates about (and rests at, before and after)."""
    amplitude: float
    """A_max [m]: the envelope's peak, reached at t = T / 2 (peak-to-peak ~ 2 A_max)."""
    duration: float
    """T [s]: the envelope grows from zero and shrinks back to zero over [0, T]."""
    omega: float
    """w [rad/s]: carrier angular frequency (w / 2 pi Hz)."""

    def __post_init__(self):
        c = np.array(self.centre, dtype=float).reshape(-1)
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise ValueError(f"centre must be 3 finite coordinates [m], got {self.centre}")
        object.__setattr__(self, "centre", c)
        for name in ("amplitude", "duration", "omega"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be finite and > 0, got {v}")

    @property
    def dim(self) -> int:
        return 3

    @property
    def frequency(self) -> float:
        """Carrier frequency w / 2 pi [Hz]."""
        return self.omega / (2.0 * math.pi)

    def sample_z(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """z - z0, z', z'' [m, m/s, m/s^2] at the times t (1-D array); zero outside [0, T]."""
        t = np.asarray(t, dtype=float).reshape(-1)
        T, w, a = self.duration, self.omega, self.amplitude
        inside = (t >= 0.0) & (t <= T)
        tt = np.where(inside, t, 0.0)
        k = math.pi / T
        se, ce = np.sin(k * tt), np.cos(k * tt)
        A = a * se * se
        Ad = a * k * 2.0 * se * ce  # A_max (pi/T) sin(2 pi t / T)
        Add = 2.0 * a * k * k * (ce * ce - se * se)  # 2 A_max (pi/T)^2 cos(2 pi t / T)
        s, c = np.sin(w * tt), np.cos(w * tt)
        z = np.where(inside, A * s, 0.0)
        zd = np.where(inside, Ad * s + A * w * c, 0.0)
        zdd = np.where(inside, (Add - A * w * w) * s + 2.0 * Ad * w * c, 0.0)
        return z, zd, zdd

    def sample(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """x, x', x'' at the times t (1-D array); each N x 3 (only z moves)."""
        z, zd, zdd = self.sample_z(t)
        n = z.size
        x = np.empty((n, 3))
        x[:] = self.centre
        x[:, 2] += z
        xd = np.zeros((n, 3))
        xdd = np.zeros((n, 3))
        xd[:, 2] = zd
        xdd[:, 2] = zdd
        return x, xd, xdd

    def peak_acceleration(self, dt: float = 1e-5) -> float:
        """max |x''| over the grid 0, dt, ..., T [m/s^2] (scanned in blocks)."""
        n = int(math.floor(self.duration / dt + 0.5)) + 1
        peak = 0.0
        for i0 in range(0, n, _CHUNK):
            t = np.arange(i0, min(n, i0 + _CHUNK)) * dt
            peak = max(peak, float(np.max(np.abs(self.sample_z(t)[2]))))
        return peak


def _middle_extremes(osc: VerticalOscillation) -> tuple[float, float]:
    """(max z - min z, max |z''|) of ``osc``, as continuous extrema.

    Only a window of +-3 carrier periods around T / 2 is searched: the envelope sin^2(pi t/T)
    peaks there and decreases monotonically away from it while the carrier's shape does not
    change, so the extrema of z and of z'' (whose envelope is ~ A w^2 to within 2 pi / (w T))
    are within one carrier period of T / 2. Bracketed on a grid of 1/2000 period, then refined
    by a bounded scalar search (~1e-13 relative).
    """
    period = 2.0 * math.pi / osc.omega
    t = osc.duration / 2 + np.linspace(-3 * period, 3 * period, 12001)
    dt = t[1] - t[0]
    z, _, zdd = osc.sample_z(t)

    def refine(f, k):
        res = minimize_scalar(lambda v: -f(v), bounds=(t[k] - dt, t[k] + dt), method="bounded",
                              options={"xatol": 1e-14, "maxiter": 200})
        return max(f(t[k]), -res.fun)

    zmax = refine(lambda v: osc.sample_z([v])[0][0], int(np.argmax(z)))
    zmin = -refine(lambda v: -osc.sample_z([v])[0][0], int(np.argmin(z)))
    amax = refine(lambda v: abs(osc.sample_z([v])[2][0]), int(np.argmax(np.abs(zdd))))
    return float(zmax - zmin), float(amax)


def vertical_100g(
    peak_acceleration_g: float = 100.0,
    peak_to_peak: float = 0.10,
    duration: float = 20.0,
    centre=(0.0, 0.0, -0.55),
) -> VerticalOscillation:
    """The paper's Figs 18-19 profile: the amplitude grows to ``peak_to_peak`` [m] and shrinks back
    to zero over ``duration`` [s], about ``centre`` [m], peaking at ``peak_acceleration_g`` G.

    Three conditions fix the three parameters exactly (each to ~1e-12 relative):
    - max z - min z = peak_to_peak (A_max slightly above peak_to_peak / 2: the carrier's trough
      nearest the middle sits half a period off the envelope's peak);
    - max |z''| = peak_acceleration_g * 9.81 (w slightly below sqrt(a / A_max));
    - w T = (2 k + 1) pi: the duration is the odd number of carrier half-periods nearest to
      ``duration`` (so it moves by at most pi / w ~ 22 ms), which makes z''(T) = 0 exactly (the
      motion ends at rest with zero acceleration, like it starts) and puts a crest exactly at T / 2.
    w is found by a fixed-point iteration on w^2 ~ max|z''| / (max z - min z) x peak_to_peak,
    starting from sqrt(a / (peak_to_peak / 2)); A_max then follows linearly.

    Defaults (measured): A_max = 0.0500003 m (+6.2e-6 relative over 5 cm), w = 140.0708 rad/s,
    i.e. 22.2930 Hz (the paper: "a sine of 5 cm amplitude reaches 100 G at about 22.5 Hz"; a pure
    sine gives sqrt(981 / 0.05) / 2 pi = 22.2931 Hz, so the paper's 22.5 is a rounding), k = 445,
    T = 891 pi / w = 19.9839 s.
    """
    if not (math.isfinite(peak_acceleration_g) and peak_acceleration_g > 0):
        raise ValueError(f"peak_acceleration_g must be a finite value > 0 G, got {peak_acceleration_g}")
    if not (math.isfinite(peak_to_peak) and peak_to_peak > 0):
        raise ValueError(f"peak_to_peak must be a finite length > 0 m, got {peak_to_peak}")
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be a finite time > 0 s, got {duration}")
    target = peak_acceleration_g * G_EARTH
    w = math.sqrt(target / (0.5 * peak_to_peak))
    k = int(round((w * duration / math.pi - 1.0) / 2.0))
    if k < 5:
        raise ValueError(
            f"duration {duration} s holds only {w * duration / (2 * math.pi):.1f} carrier periods at "
            f"{w / (2 * math.pi):.2f} Hz: need >= 5 for a slowly varying amplitude")
    ratio = target / peak_to_peak  # the w^2-like quantity max|z''| / (max z - min z) must equal
    for _ in range(30):
        unit = VerticalOscillation(centre, 1.0, (2 * k + 1) * math.pi / w, w)
        p2p, peak = _middle_extremes(unit)
        w_new = w * math.sqrt(ratio / (peak / p2p))
        done = abs(w_new - w) <= 1e-13 * w
        w = w_new
        if done:
            break
    else:
        raise ConvergenceError(f"vertical_100g: omega did not converge (last {w} rad/s)")
    unit = VerticalOscillation(centre, 1.0, (2 * k + 1) * math.pi / w, w)
    p2p, _ = _middle_extremes(unit)
    return VerticalOscillation(centre, peak_to_peak / p2p, (2 * k + 1) * math.pi / w, w)


BLOCKS = (TrajectoryKind("delta", "vertical_oscillation", vertical_100g, False, "oscillation",
                         "vertical sine with a swelling amplitude (Figs 18-19)"),)
"""What a scenario may name here (see pkmlab.blocks)."""
