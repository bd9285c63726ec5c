"""Joint-velocity estimators working from encoder angles only (no velocity sensor).

HighGainObserver: the high-gain observer of the paper (Khalil's form), per joint,

    x1' = x2 + (alpha1 / eps) (q - x1)
    x2' = (alpha2 / eps^2) (q - x1)

Its estimation error obeys e' = A e + [0, q'']^T with A = [[-a1/eps, 1], [-a2/eps^2, 0]]:
poles at (-a1 +- sqrt(a1^2 - 4 a2)) / (2 eps), so 1/eps sets the bandwidth. Under a
constant acceleration the velocity estimate lags by alpha1 eps q'' / alpha2 (steady state of
the error equation) and the position by eps^2 q'' / alpha2.

Discretised at Ts with a first-order hold on q ("foh", default: exact when q is linear between
samples, stable for every Ts since the discrete poles are exp(p Ts)), or by forward Euler
("euler", what a hand-coded real-time loop often does; stable only if |1 + p Ts| < 1).

BackwardDifference: v_k = (q_k - q_{k-1}) / Ts, for comparison: no tuning, a Ts/2 lag, and
quantisation noise amplified by 1/Ts.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit
from scipy.linalg import expm

from ..validation import Found, check_int, check_period, check_positive, fail, fmt, is_number
from ..blocks import EstimatorKind


@dataclass(frozen=True)
class HGOGains:
    eps: float = 0.002
    """epsilon [s]: 1/eps is the observer bandwidth [rad/s] (Table II: 0.002)."""
    alpha1: float = 1.0
    alpha2: float = 1.0
    method: str = "foh"
    """Discretisation: "foh" (exact for piecewise-linear q) or "euler"."""

    def __post_init__(self):
        """eps finite > 0; alpha1, alpha2 finite > 0 (s^2 + alpha1 s + alpha2 Hurwitz: the continuous
        observer is stable); method "foh" or "euler" (the discrete stability depends on Ts: checked
        by HighGainObserver)."""
        check_positive(self, "eps", self.eps, "s")
        for name in ("alpha1", "alpha2"):
            if not (is_number(getattr(self, name)) and math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise fail(self, name, "a finite value > 0 (alpha1, alpha2 > 0 make the continuous observer "
                           "Hurwitz)", getattr(self, name))
        if self.method not in ("foh", "euler"):
            raise fail(self, "method", "a known HGO discretisation, 'foh' or 'euler'", self.method)

    def euler_max_Ts(self) -> float:
        """Largest Ts [s] (excluded) at which the forward-Euler discretisation is stable.

        Its poles are 1 + p Ts for the continuous poles p = mu / eps, mu^2 + alpha1 mu + alpha2 = 0;
        |1 + p Ts| < 1 iff Ts < -2 Re(p) / |p|^2. Complex mu (alpha1^2 < 4 alpha2): Ts < eps alpha1 /
        alpha2; real mu: the fastest pole decides, Ts < eps (alpha1 - sqrt(alpha1^2 - 4 alpha2)) / alpha2.
        (For the paper's alpha1 = alpha2 = 1: Ts < eps.)"""
        disc = self.alpha1**2 - 4.0 * self.alpha2
        if disc < 0:
            return self.eps * self.alpha1 / self.alpha2
        return self.eps * (self.alpha1 - math.sqrt(disc)) / self.alpha2

    def continuous_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        A = np.array([[-self.alpha1 / self.eps, 1.0], [-self.alpha2 / self.eps**2, 0.0]])
        B = np.array([self.alpha1 / self.eps, self.alpha2 / self.eps**2])
        return A, B

    def discrete_matrices(self, Ts: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(Phi, Gu, Gv) with z_k = Phi z_{k-1} + Gu q_{k-1} + Gv (q_k - q_{k-1}) / Ts."""
        A, B = self.continuous_matrices()
        if self.method == "euler":
            # z_k = z_{k-1} + Ts (A z_{k-1} + B q_k)
            return np.eye(2) + Ts * A, Ts * B, Ts * Ts * B
        E = _foh_exponential(self.alpha1, self.alpha2, self.eps, float(Ts))
        return E[:2, :2].copy(), E[:2, 2].copy(), E[:2, 3].copy()

    def lag_under_constant_acceleration(self, qdd: float) -> float:
        """Steady-state velocity error q' - x2 [rad/s] of the continuous observer under q'' = const."""
        return self.alpha1 * self.eps * qdd / self.alpha2


@functools.lru_cache(maxsize=256)
def _foh_exponential(alpha1: float, alpha2: float, eps: float, Ts: float) -> np.ndarray:
    """expm(F Ts) of the observer's first-order-hold augmentation F = [[A, B, 0], [0, 0, 1], [0, 0, 0]]
    (read only: shared by every observer of these gains; a calibration builds hundreds of them)."""
    A = np.array([[-alpha1 / eps, 1.0], [-alpha2 / eps**2, 0.0]])
    F = np.zeros((4, 4))
    F[:2, :2] = A
    F[:2, 2] = [alpha1 / eps, alpha2 / eps**2]
    F[2, 3] = 1.0
    E = expm(F * Ts)
    E.setflags(write=False)
    return E


@njit(cache=True)
def hgo_update(Phi, Gu, Gv, inv_Ts, z, q_prev, q, qd_out):
    """One observer period for every joint. z is (2, n): rows x1 (angle), x2 (velocity)."""
    for j in range(q.shape[0]):
        v = (q[j] - q_prev[j]) * inv_Ts
        z0 = Phi[0, 0] * z[0, j] + Phi[0, 1] * z[1, j] + Gu[0] * q_prev[j] + Gv[0] * v
        z1 = Phi[1, 0] * z[0, j] + Phi[1, 1] * z[1, j] + Gu[1] * q_prev[j] + Gv[1] * v
        z[0, j] = z0
        z[1, j] = z1
        q_prev[j] = q[j]
        qd_out[j] = z1


@njit(cache=True, _nrt=False)
def hgo_update_over(Phi, Gu, Gv, inv_Ts, z, q_prev, q, qd_out, periods):
    """``periods`` observer periods ending on the reading q (a real-time link missed the periods - 1
    readings before it): one ``hgo_update`` per period on the readings interpolated linearly from
    q_prev to q. One update over the whole gap (the difference over periods Ts, the observer advanced
    one period) put the estimate 15.6 rad/s off PAR2's true joint speed after 7 missed readings."""
    for j in range(q.shape[0]):
        q0 = q_prev[j]
        dq = (q[j] - q0) / periods
        qp = q0
        z0 = z[0, j]
        z1 = z[1, j]
        for i in range(1, periods + 1):
            qi = q[j] if i == periods else q0 + i * dq
            v = (qi - qp) * inv_Ts
            a = Phi[0, 0] * z0 + Phi[0, 1] * z1 + Gu[0] * qp + Gv[0] * v
            z1 = Phi[1, 0] * z0 + Phi[1, 1] * z1 + Gu[1] * qp + Gv[1] * v
            z0 = a
            qp = qi
        z[0, j] = z0
        z[1, j] = z1
        q_prev[j] = q[j]
        qd_out[j] = z1


@dataclass
class HighGainObserver:
    """High-gain velocity observer: gains (frozen) + state (z, last sample). One ``update`` per period."""

    gains: HGOGains
    Ts: float
    n: int
    z: np.ndarray = field(init=False)
    q_prev: np.ndarray = field(init=False)
    name: str = "hgo"

    def __post_init__(self):
        check_period(self, self.Ts)
        check_int(self, "n", self.n, 1)
        self.Phi, self.Gu, self.Gv = self.gains.discrete_matrices(self.Ts)
        if not all(np.all(np.isfinite(m)) for m in (self.Phi, self.Gu, self.Gv)):
            raise fail(self, "Ts", f"a discretisation with finite matrices (eps = {fmt(self.gains.eps)} s against "
                       f"Ts: eps too small?)", self.Ts)
        mag = np.abs(np.linalg.eigvals(self.Phi))
        if self.gains.method == "euler" and (self.Ts >= self.gains.euler_max_Ts() or mag.max() >= 1.0):
            raise fail(self, "Ts", f"Ts < {self.gains.euler_max_Ts():.6g} s for a stable forward-Euler HGO "
                       f"(|1 + p Ts| < 1 for both continuous poles p, with eps = {fmt(self.gains.eps)} s, alpha1 = "
                       f"{fmt(self.gains.alpha1)}, alpha2 = {fmt(self.gains.alpha2)}; or use method='foh')",
                       Found(f"{fmt(self.Ts)}: unstable, discrete poles of magnitude "
                             f"{', '.join(f'{m:.4g}' for m in mag)}"))
        self._inv_Ts = 1.0 / self.Ts
        self._qd = np.zeros(self.n)
        self.reset(np.zeros(self.n))

    def reset(self, q0, qd0=None) -> None:
        self.z = np.zeros((2, self.n))
        self.z[0] = q0
        if qd0 is not None:
            self.z[1] = qd0
        self.q_prev = np.array(q0, dtype=float)

    def update(self, q, periods: int = 1) -> np.ndarray:
        """Take the newest encoder angles q [rad], ``periods`` control periods after the previous
        reading (a real-time link may miss some: ``hgo_update_over`` then runs the observer over each
        missed period on interpolated readings); return the velocity estimate [rad/s]."""
        if periods == 1:
            hgo_update(self.Phi, self.Gu, self.Gv, self._inv_Ts, self.z, self.q_prev, q, self._qd)
        else:
            hgo_update_over(self.Phi, self.Gu, self.Gv, self._inv_Ts, self.z, self.q_prev, q, self._qd, int(periods))
        return self._qd

    def discrete_poles(self) -> np.ndarray:
        return np.linalg.eigvals(self.Phi)

    @property
    def angle_estimate(self) -> np.ndarray:
        return self.z[0]


@njit(cache=True)
def backward_difference_update(inv_Ts, q_prev, q, qd_out):
    for j in range(q.shape[0]):
        qd_out[j] = (q[j] - q_prev[j]) * inv_Ts
        q_prev[j] = q[j]


@dataclass
class BackwardDifference:
    """v_k = (q_k - q_{k-1}) / Ts."""

    Ts: float
    n: int
    name: str = "backward_difference"

    def __post_init__(self):
        check_period(self, self.Ts)
        check_int(self, "n", self.n, 1)
        self._inv_Ts = 1.0 / self.Ts
        self._qd = np.zeros(self.n)
        self.reset(np.zeros(self.n))

    def reset(self, q0, qd0=None) -> None:
        self.q_prev = np.array(q0, dtype=float)

    def update(self, q, periods: int = 1) -> np.ndarray:
        """v_k = (q_k - q_prev) / (periods Ts) [rad/s] (``periods``: as the other observers')."""
        inv = self._inv_Ts if periods == 1 else self._inv_Ts / periods
        backward_difference_update(inv, self.q_prev, q, self._qd)
        return self._qd


BLOCKS = (
    EstimatorKind("five_bar", "hgo", HGOGains, lambda p, Ts, robot: HighGainObserver(p, Ts, robot.n_joints),
                  "High-gain observer"),
    EstimatorKind("five_bar", "backward_difference", None, lambda p, Ts, robot: BackwardDifference(Ts, robot.n_joints),
                  "Backward difference"),
)
"""What a scenario may name here (see pkmlab.blocks)."""
