"""Normalised rest-to-rest motion laws s(u), u in [0, 1] -> s in [0, 1].

A motion of duration T between two points follows s(t / T); its derivatives in time are
s'(u) / T, s''(u) / T^2. Only the shape is chosen here; the trajectory scales it so that
the Cartesian peak acceleration is the one asked for.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.interpolate import PPoly


@dataclass(frozen=True)
class DoubleS:
    """Jerk-limited trapezoidal-acceleration law ("double S").

    In each half of the motion the acceleration ramps up at constant jerk, holds, and ramps
    down; the second half mirrors the first with the opposite sign, so velocity and
    acceleration are continuous and zero at both ends (the jerk is bounded).

    ``ramp_fraction`` in (0, 1]: the share of each half spent ramping the acceleration.
    1 gives a triangular acceleration (no hold); small values approach bang-bang.
    """

    ramp_fraction: float = 0.5

    def __post_init__(self):
        if not 0.0 < self.ramp_fraction <= 1.0:
            raise ValueError(f"ramp_fraction must be in (0, 1], got {self.ramp_fraction}")

    @cached_property
    def _polys(self) -> tuple[PPoly, PPoly, PPoly, PPoly]:
        r = 0.25 * self.ramp_fraction  # duration of one jerk ramp, in normalised time
        h = 0.5 - 2 * r  # acceleration hold in each half
        breaks = np.array([0, r, r + h, 0.5, 0.5 + r, 0.5 + r + h, 1.0])
        jerk = np.array([1.0, 0.0, -1.0, -1.0, 0.0, 1.0])
        keep = np.diff(breaks) > 0  # drop empty holds
        bk = np.concatenate([[0.0], breaks[1:][keep]])
        jk = PPoly(jerk[keep][None, :], bk)
        acc = jk.antiderivative()
        vel = acc.antiderivative()
        pos = vel.antiderivative()
        scale = 1.0 / float(pos(1.0))
        return tuple(PPoly(p.c * scale, p.x) for p in (pos, vel, acc, jk))

    def __call__(self, u, order: int = 0) -> np.ndarray:
        """s^(order)(u) for u in [0, 1] (clipped), order 0..3."""
        u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
        return self._polys[order](u)

    @property
    def peak_acceleration(self) -> float:
        """max |s''(u)| (normalised)."""
        r = 0.25 * self.ramp_fraction
        return float(abs(self._polys[2](r if r < 0.25 else 0.25)))


@dataclass(frozen=True)
class Cycloidal:
    """s(u) = u - sin(2 pi u) / (2 pi): sinusoidal acceleration, zero at both ends."""

    def __call__(self, u, order: int = 0) -> np.ndarray:
        u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
        w = 2 * np.pi
        if order == 0:
            return u - np.sin(w * u) / w
        if order == 1:
            return 1 - np.cos(w * u)
        if order == 2:
            return w * np.sin(w * u)
        if order == 3:
            return w * w * np.cos(w * u)
        raise ValueError("order must be 0..3")

    @property
    def peak_acceleration(self) -> float:
        return 2 * np.pi


@dataclass(frozen=True)
class Polynomial7:
    """s(u) = 35 u^4 - 84 u^5 + 70 u^6 - 20 u^7: velocity, acceleration and jerk zero at both ends,
    all continuous (the smoothest of the three; no jerk step to excite the structure or the loop)."""

    def __call__(self, u, order: int = 0) -> np.ndarray:
        u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
        c = np.array([0, 0, 0, 0, 35.0, -84.0, 70.0, -20.0])
        p = np.polynomial.Polynomial(c)
        if not 0 <= order <= 3:
            raise ValueError("order must be 0..3")
        return p.deriv(order)(u) if order else p(u)

    @property
    def peak_acceleration(self) -> float:
        u = np.linspace(0, 1, 20001)
        return float(np.max(np.abs(self(u, 2))))
