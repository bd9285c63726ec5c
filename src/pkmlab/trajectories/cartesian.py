"""Cartesian trajectories as a sequence of rest-to-rest segments, sampled on a time grid.

A segment goes from ``start`` to ``end`` in ``duration`` seconds along

    p(s) = start + (end - start) s + lift sin(pi s),   s = law(t / duration)

so with ``lift`` = h e_z it is a pick-and-place arch of height h (zero lift: a straight
line; start == end: a dwell). Derivatives follow from the chain rule:

    p'  = p_s s',    p'' = p_ss s'^2 + p_s s''

Every segment starts and ends at rest, so consecutive segments join with continuous
velocity and acceleration.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .motion_laws import Cycloidal, DoubleS, Polynomial7

G_EARTH = 9.81


@dataclass(frozen=True)
class Segment:
    start: np.ndarray
    end: np.ndarray
    duration: float
    lift: np.ndarray | None = None
    law: DoubleS | Cycloidal | Polynomial7 = field(default_factory=DoubleS)

    def __post_init__(self):
        if not self.duration > 0:
            raise ValueError(f"segment duration must be > 0 s, got {self.duration}")


def dwell(point, duration: float) -> Segment:
    p = np.asarray(point, dtype=float)
    return Segment(p, p, duration)


@dataclass(frozen=True)
class CartesianTrajectory:
    """Positions, velocities, accelerations [m, m/s, m/s^2] as functions of time [s]."""

    segments: tuple[Segment, ...]

    @property
    def duration(self) -> float:
        return float(sum(s.duration for s in self.segments))

    @property
    def dim(self) -> int:
        return len(self.segments[0].start)

    def sample(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """x, x', x'' at the times t (1-D array); each N x dim. After the end: rest at the last point."""
        t = np.asarray(t, dtype=float)
        n, d = t.size, self.dim
        x = np.empty((n, d))
        xd = np.zeros((n, d))
        xdd = np.zeros((n, d))
        x[:] = self.segments[-1].end
        t0 = 0.0
        for k, seg in enumerate(self.segments):
            t1 = t0 + seg.duration
            last = k == len(self.segments) - 1
            m = (t >= t0) & ((t < t1) if not last else (t <= t1))
            if np.any(m):
                u = (t[m] - t0) / seg.duration
                T = seg.duration
                s, sd, sdd = seg.law(u, 0), seg.law(u, 1) / T, seg.law(u, 2) / T**2
                delta = seg.end - seg.start
                lift = np.zeros(d) if seg.lift is None else seg.lift
                ps = delta[None, :] + np.pi * np.cos(np.pi * s)[:, None] * lift[None, :]
                pss = -(np.pi**2) * np.sin(np.pi * s)[:, None] * lift[None, :]
                x[m] = seg.start + s[:, None] * delta + np.sin(np.pi * s)[:, None] * lift
                xd[m] = ps * sd[:, None]
                xdd[m] = pss * (sd**2)[:, None] + ps * sdd[:, None]
            t0 = t1
        return x, xd, xdd

    def peak_acceleration(self, dt: float = 1e-5) -> float:
        """max |x''| over a fine grid [m/s^2]."""
        t = np.arange(0.0, self.duration + dt / 2, dt)
        return float(np.max(np.linalg.norm(self.sample(t)[2], axis=1)))

    def scaled_about(self, centre, k: float) -> "CartesianTrajectory":
        """Geometry scaled by k about ``centre``, timing unchanged (accelerations scale by k)."""
        c = np.asarray(centre, dtype=float)
        segs = tuple(
            replace(
                s,
                start=c + k * (s.start - c),
                end=c + k * (s.end - c),
                lift=None if s.lift is None else k * s.lift,
            )
            for s in self.segments
        )
        return CartesianTrajectory(segs)

    def time_scaled(self, k: float) -> "CartesianTrajectory":
        """Same path, every duration multiplied by k (accelerations scale by 1/k^2)."""
        return CartesianTrajectory(tuple(replace(s, duration=s.duration * k) for s in self.segments))


def scale_to_peak_acceleration(
    traj: CartesianTrajectory, peak_acceleration_g: float, *, keep: str, centre=None, grid_dt: float = 1e-5
) -> CartesianTrajectory:
    """Scale ``traj`` so that max |x''| = peak_acceleration_g * 9.81 m/s^2.

    keep="timing": scale the geometry about ``centre`` (the paper's PAR2 cycle, whose dwell
    windows are fixed in time); keep="path": scale time (the R4 cycle, fixed in space).
    Both are exact because x'' is linear in the geometry and scales as 1/k^2 in time.
    """
    if not peak_acceleration_g > 0:
        raise ValueError(f"peak acceleration must be > 0 G, got {peak_acceleration_g}")
    target = peak_acceleration_g * G_EARTH
    peak = traj.peak_acceleration(grid_dt)
    if keep == "timing":
        return traj.scaled_about(centre, target / peak)
    if keep == "path":
        return traj.time_scaled(np.sqrt(peak / target))
    raise ValueError("keep must be 'timing' or 'path'")
