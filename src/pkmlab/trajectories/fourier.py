"""Exciting trajectories for dynamic identification (issue 19): a finite Fourier series (Swevers,
Ganseman, Tukel, De Schutter, Van Brussel 1997), periodic, with zero mean velocity, and a hold.

Coordinate j of the plate position (the Delta family: x, y, z [m]; PAR2: x, z [m], the plane its
other trajectories move in), H harmonics of the base frequency f_f [Hz], w_f = 2 pi f_f::

    x_j(t)   = c_j + sum_l [ a_jl / (w_f l) sin(w_f l t) - b_jl / (w_f l) cos(w_f l t) ]
    x_j'(t)  = sum_l [ a_jl cos(w_f l t) + b_jl sin(w_f l t) ]                     [m/s]
    x_j''(t) = sum_l w_f l [ -a_jl sin(w_f l t) + b_jl cos(w_f l t) ]               [m/s^2]

c_j is the mean position (the centre). The velocity has zero mean and the motion repeats every
1 / f_f, so ``cycles`` periods are identical cycles (the data of several periods average). It
starts (and, periodic, ends) at rest with zero acceleration when, for every j,

    sum_l a_jl = 0   (x'(0) = 0)      and      sum_l l b_jl = 0   (x''(0) = 0),

which ``fourier`` checks (``identification.excitation`` designs coefficients that satisfy it exactly).
At rest, the start point is x(0) = c - sum_l b_l / (w_f l), not c. Before t = 0 and after the last
period the plate rests there.

``peak_acceleration_g`` scales the coefficients (the shape and the timing are kept) so that
max_t |x''(t)| is that many G, as every trajectory kind here does; a designed scenario writes the
designed peak, so its scale is 1.

``hold``: the plate at rest at ``centre`` for ``duration`` [s] (what a drive excitation holds,
``control/excitation.py``); it has no acceleration, so its peak_acceleration_g is not used.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar

from ..blocks import TrajectoryKind
from .cartesian import G_EARTH
from .pick_and_place import PickAndPlace

REST_TOL = 1e-9
"""|x'(0)| [m/s] and |x''(0)| / (w_f H) [m/s] above this fraction of the velocity's scale sum |a| + |b|
are refused as not starting at rest."""
PEAK_GRID = 4096
"""Samples per period on which the peak |x''| is bracketed before refining it."""


@dataclass(frozen=True)
class FourierTrajectory:
    """One or more periods of the finite Fourier series (module docstring). a, b: (dim, H) [m/s]."""

    centre: np.ndarray
    frequency_hz: float
    a: np.ndarray
    b: np.ndarray
    periods: int = 1

    @property
    def dim(self) -> int:
        return int(self.centre.size)

    @property
    def harmonics(self) -> int:
        return int(self.a.shape[1])

    @property
    def period(self) -> float:
        return 1.0 / self.frequency_hz

    @property
    def duration(self) -> float:
        return self.periods * self.period

    def sample(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """x, x', x'' (N, dim) [m, m/s, m/s^2] at the times t (N,) [s]; at rest at x(0) outside [0, duration]."""
        t = np.asarray(t, dtype=float).reshape(-1)
        inside = (t >= 0.0) & (t <= self.duration)
        tt = np.where(inside, t, 0.0)
        w = 2.0 * math.pi * self.frequency_hz
        lw = w * np.arange(1, self.harmonics + 1)
        s, c = np.sin(np.outer(tt, lw)), np.cos(np.outer(tt, lw))
        x = self.centre + (s @ (self.a / lw).T) - (c @ (self.b / lw).T)
        xd = c @ self.a.T + s @ self.b.T
        xdd = -(s @ (self.a * lw).T) + c @ (self.b * lw).T
        xd[~inside] = 0.0
        xdd[~inside] = 0.0
        return x, xd, xdd

    def peak_acceleration(self) -> float:
        """max_t |x''(t)| [m/s^2] over one period (bracketed on a grid, refined by a bounded search)."""
        t = np.linspace(0.0, self.period, PEAK_GRID, endpoint=False)
        acc = np.linalg.norm(self.sample(t)[2], axis=1)
        k = int(np.argmax(acc))
        dt = t[1] - t[0]
        res = minimize_scalar(lambda v: -np.linalg.norm(self.sample([v])[2][0]),
                              bounds=(max(t[k] - dt, 0.0), t[k] + dt), method="bounded",
                              options={"xatol": 1e-12 * self.period})
        return float(max(acc[k], -res.fun))


def rest_residuals(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(x'(0) (dim,) [m/s], x''(0) / w_f (dim,) [m/s]): both zero for a start at rest."""
    lv = np.arange(1, a.shape[1] + 1)
    return a.sum(axis=1), (b * lv).sum(axis=1)


def _coefficients(name: str, v, dim: int, harmonics: int) -> np.ndarray:
    a = np.asarray(v if v is not None else (), dtype=float).reshape(-1)
    if a.size != dim * harmonics or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be {dim} x {harmonics} = {dim * harmonics} finite numbers (row-major: the "
                         f"{harmonics} harmonics of each coordinate in turn) [m/s], got {a.size}")
    return a.reshape(dim, harmonics)


def _fourier(peak_acceleration_g, n_cycles, frequency_hz, harmonics, a, b, centre, dim) -> PickAndPlace:
    if not (math.isfinite(frequency_hz) and frequency_hz > 0):
        raise ValueError(f"frequency_hz must be a finite base frequency > 0 Hz, got {frequency_hz}")
    if not (float(harmonics).is_integer() and 1 <= harmonics <= 100):
        raise ValueError(f"harmonics must be an integer in [1, 100], got {harmonics}")
    H = int(harmonics)
    c = np.asarray(centre, dtype=float).reshape(-1)
    if c.shape != (dim,) or not np.all(np.isfinite(c)):
        raise ValueError(f"centre must be {dim} finite coordinates [m], got {centre}")
    A, B = _coefficients("a", a, dim, H), _coefficients("b", b, dim, H)
    scale = float(np.abs(A).sum() + np.abs(B).sum())
    if not scale > 0:
        raise ValueError("a and b are all zero: no motion (a `hold` trajectory rests at a point)")
    v0, a0 = rest_residuals(A, B)
    if max(np.abs(v0).max(), np.abs(a0).max()) > REST_TOL * scale:
        raise ValueError(f"the series does not start at rest: sum_l a_jl = {np.round(v0, 9).tolist()} and "
                         f"sum_l l b_jl = {np.round(a0, 9).tolist()} must be 0 for every coordinate j "
                         "(x'(0) = x''(0) = 0)")
    if isinstance(n_cycles, bool) or int(n_cycles) != n_cycles or n_cycles < 1:
        raise ValueError(f"cycles must be an integer >= 1, got {n_cycles}")
    unit = FourierTrajectory(c, float(frequency_hz), A, B, 1)
    k = peak_acceleration_g * G_EARTH / unit.peak_acceleration()
    traj = FourierTrajectory(c, float(frequency_hz), A * k, B * k, int(n_cycles))
    return PickAndPlace(traj, (), traj.period, int(n_cycles))


def fourier_delta(peak_acceleration_g: float = 10.0, n_cycles: int = 1, frequency_hz: float = 1.0,
                  harmonics: float = 1, a=None, b=None, centre=(0.0, 0.0, -0.54)) -> PickAndPlace:
    """The Fourier series of the plate's (x, y, z) [m] for the Delta family (module docstring): base
    frequency ``frequency_hz`` [Hz], ``harmonics`` H, ``a`` and ``b`` 3 x H [m/s] row-major, ``centre``
    the mean position [m]; ``n_cycles`` periods; scaled to ``peak_acceleration_g``."""
    return _fourier(peak_acceleration_g, n_cycles, frequency_hz, harmonics, a, b, centre, 3)


def fourier_par2(peak_acceleration_g: float = 10.0, n_cycles: int = 1, frequency_hz: float = 1.0,
                 harmonics: float = 1, a=None, b=None, centre=(0.0, -0.70)) -> PickAndPlace:
    """The Fourier series of PAR2's plate (x, z) [m] (module docstring); a and b 2 x H [m/s]."""
    return _fourier(peak_acceleration_g, n_cycles, frequency_hz, harmonics, a, b, centre, 2)


@dataclass(frozen=True)
class Hold:
    """The plate at rest at ``centre`` for ``duration`` [s]."""

    centre: np.ndarray
    duration: float

    @property
    def dim(self) -> int:
        return int(self.centre.size)

    def sample(self, t):
        n = np.asarray(t, dtype=float).reshape(-1).size
        return np.tile(self.centre, (n, 1)), np.zeros((n, self.dim)), np.zeros((n, self.dim))

    def peak_acceleration(self) -> float:
        return 0.0


def _hold(centre, duration, dim) -> Hold:
    c = np.asarray(centre, dtype=float).reshape(-1)
    if c.shape != (dim,) or not np.all(np.isfinite(c)):
        raise ValueError(f"centre must be {dim} finite coordinates [m], got {centre}")
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be a finite time > 0 s, got {duration}")
    return Hold(c, float(duration))


def hold_delta(peak_acceleration_g: float = 1.0, duration: float = 1.0, centre=(0.0, 0.0, -0.54)) -> Hold:
    """The Delta family's plate at rest at ``centre`` [m] for ``duration`` [s] (peak_acceleration_g unused)."""
    return _hold(centre, duration, 3)


def hold_par2(peak_acceleration_g: float = 1.0, duration: float = 1.0, centre=(0.0, -0.70)) -> Hold:
    """PAR2's plate at rest at ``centre`` (x, z) [m] for ``duration`` [s] (peak_acceleration_g unused)."""
    return _hold(centre, duration, 2)


HOLD_WORDS = "the plate at rest at a point (drive excitation)"
BLOCKS = (
    TrajectoryKind("delta", "fourier", fourier_delta, True, "cycle",
                   "periodic finite Fourier series of the plate position (exciting trajectory, identification)"),
    TrajectoryKind("five_bar", "fourier", fourier_par2, True, "cycle",
                   "periodic finite Fourier series of the plate position (exciting trajectory, identification)"),
    TrajectoryKind("delta", "hold", hold_delta, False, "oscillation", HOLD_WORDS),
    TrajectoryKind("five_bar", "hold", hold_par2, False, "oscillation", HOLD_WORDS),
)
"""What a scenario may name here (see pkmlab.blocks)."""
