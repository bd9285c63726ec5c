"""Cartesian state from encoders, as on the real R4: x from the forward kinematics of the
measured joint angles, x' by numerical differentiation (paper, Section IV).

    x_k  = FK(q_k)                      (least squares for R4, warm-started at x_{k-1}: 1-3 iterations)
    v_k  = (x_k - x_{k-1}) / Ts         (backward difference: a Ts/2 lag, noise ~ quantum / Ts)
    x'_k = a x'_{k-1} + (1 - a) v_k,    a = exp(-2 pi f_c Ts)   (optional first-order low-pass;
                                                                 f_c = 0: none, a = 0)

For the redundant R4 the FK is a least-squares fit of 4 legs to 3 unknowns, so the encoder
quantisation of all four joints averages into x instead of one leg's count deciding it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..robots.delta_family import DeltaFamily
from ..robots.delta_kinematics import fk_solve
from ..robots.delta_parameters import OK
from ..validation import check_nonnegative, check_period, fail, fmt
from ..blocks import EstimatorKind
# ``_nrt=False`` on the kernels a loop calls every period: see robots/delta_kinematics.py, "Compiled kernels".


@njit(cache=True, _nrt=False)
def fk_differentiator_update(p, q, inv_Ts, a, x_est, xd_est, x_prev, C, A, Am, g, dlt, xn):
    """One period: x_est <- FK(q) warm-started at x_est, xd_est <- filtered backward difference.
    x_prev (3,) and the rest (fk_solve's): scratch. Returns the FK status (x_est, xd_est untouched
    unless OK)."""
    for r in range(3):
        x_prev[r] = x_est[r]
    st = fk_solve(p, q, x_prev, True, x_est, C, A, Am, g, dlt, xn)
    if st != OK:
        for r in range(3):
            x_est[r] = x_prev[r]
        return st
    for r in range(3):
        v = (x_est[r] - x_prev[r]) * inv_Ts
        xd_est[r] = a * xd_est[r] + (1.0 - a) * v
    return OK


@dataclass(frozen=True)
class FKDifferentiatorParams:
    velocity_cutoff_hz: float = 0.0
    """f_c [Hz] of the first-order low-pass on the differentiated position; 0 = none (the paper's
    plain numerical derivative)."""

    def __post_init__(self):
        """velocity_cutoff_hz finite >= 0 (below the Nyquist frequency of the control period: checked by
        FKDifferentiator, which knows Ts)."""
        check_nonnegative(self, "velocity_cutoff_hz", self.velocity_cutoff_hz, "Hz")

    def smoothing(self, Ts: float) -> float:
        """a = exp(-2 pi f_c Ts) (0 without filter)."""
        return 0.0 if self.velocity_cutoff_hz == 0 else math.exp(-2.0 * math.pi * self.velocity_cutoff_hz * Ts)


class FKDifferentiator:
    """Plate position and velocity estimate from encoder angles, for the Delta family.

    ``update(q)`` returns z = [x (3), x' (3)] [m, m/s]; if the FK fails (joint data that no
    plate position closes, or no convergence) it returns NaN and ``status`` holds the FK's
    status code, so the closed loop stops safely instead of acting on a stale position.
    """

    cartesian = True  # the closed loop logs z as (x_est, xd_est)

    def __init__(self, robot: DeltaFamily, Ts: float, params: FKDifferentiatorParams | None = None):
        check_period(self, Ts)
        params = params or FKDifferentiatorParams()
        # the low-pass a = exp(-2 pi f_c Ts) is stable for every f_c >= 0, but a cutoff at or above the
        # Nyquist frequency 1 / (2 Ts) is not one a sampled filter can have
        if not params.velocity_cutoff_hz < 0.5 / Ts:
            raise fail("FKDifferentiatorParams", "velocity_cutoff_hz", f"a cutoff below the Nyquist frequency "
                       f"1 / (2 Ts) = {0.5 / Ts:.6g} Hz of Ts = {fmt(Ts)} s (or 0: no filter)",
                       params.velocity_cutoff_hz)
        self.robot = robot
        self.Ts = Ts
        self.params = params or FKDifferentiatorParams()
        self._p = robot.p
        self._inv_Ts = 1.0 / Ts
        self._a = self.params.smoothing(Ts)
        self.x = np.zeros(3)
        self.xd = np.zeros(3)
        self._x_prev = np.zeros(3)
        n = robot.n_joints
        self._fk_scratch = (np.empty((n, 4)), np.empty((3, 3)), np.empty((3, 3)), np.empty(3), np.empty(3), np.empty(3))
        self._z = np.zeros(6)
        self.status = OK
        self.name = "fk_differentiator"

    def reset(self, q0, qd0=None) -> None:
        """Start at FK(q0) (cold start), velocity from qd0 if given (least squares), else rest."""
        self.x[:] = self.robot.forward_kinematics(q0)
        self.xd[:] = 0.0 if qd0 is None else np.linalg.lstsq(self.robot.inverse_jacobian(self.x), qd0, rcond=None)[0]
        self.status = OK

    def update(self, q, periods: int = 1) -> np.ndarray:
        """Take the encoder angles q [rad], ``periods`` control periods after the previous reading (a
        real-time link may miss one: ``ControlLoop``); return z = [x, x'] [m, m/s]."""
        inv = self._inv_Ts if periods == 1 else self._inv_Ts / periods
        self.status = fk_differentiator_update(self._p, q, inv, self._a, self.x, self.xd, self._x_prev,
                                               *self._fk_scratch)
        if self.status != OK:
            self._z[:] = np.nan
        else:
            self._z[0:3] = self.x
            self._z[3:6] = self.xd
        return self._z


BLOCKS = (EstimatorKind("delta", "fk_difference", FKDifferentiatorParams, lambda p, Ts, robot: FKDifferentiator(robot, Ts, p),
                        "FK of the encoders + backward difference"),)
"""What a scenario may name here (see pkmlab.blocks)."""
