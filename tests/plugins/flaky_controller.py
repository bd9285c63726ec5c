"""A user's plug-in controller that fails on purpose: pkmlab's own joint PD (five-bar or Delta
family) until ``fail_at_s``, then what ``mode`` says. Used by the tests of what a failing user
controller does to a run (it stops that run, never pkmlab, and the other runs are kept).

mode: 0 step raises, 1 returns the wrong shape, 2 a scalar, 3 None, 4 a string, 5 NaN torques,
6 the factory raises, 7 reset raises, 8 signals raises at fail_at_s."""

from dataclasses import dataclass

import numpy as np

from pkmlab.control.dual_space import DeltaJointPD, JointPDGains
from pkmlab.control.pd import JointPD, PDGains
from pkmlab.scenarios.registry import ControllerKind, register_controller

MODES = ("raises", "wrong shape", "scalar", "None", "string", "NaN", "factory raises", "reset raises",
         "signals raise")


@dataclass(frozen=True)
class FlakyGains:
    kp: float = 2500.0
    kd: float = 50.0
    fail_at_s: float = 0.0
    mode: float = 0.0

    def __post_init__(self):
        if not (self.kp > 0 and self.kd >= 0 and self.fail_at_s >= 0 and 0 <= self.mode < len(MODES)):
            raise ValueError("FlakyGains: kp > 0, kd >= 0, fail_at_s >= 0, 0 <= mode < 9")


class Flaky:
    def __init__(self, gains, inner, Ts):
        self.g, self.inner, self.Ts = gains, inner, Ts
        self.mode = int(gains.mode)
        self.k = 0

    def reset(self):
        self.k = 0
        self.inner.reset()
        if self.mode == 7:
            raise RuntimeError("flaky reset")

    def _failing(self):
        return self.k * self.Ts >= self.g.fail_at_s - 1e-12

    def step(self, q, est, ref):
        tau = np.array(self.inner.step(q, est, ref), dtype=float)
        failing = self._failing()
        self.k += 1
        if not failing or self.mode in (6, 7, 8):
            return tau
        return [lambda: (_ for _ in ()).throw(ZeroDivisionError("flaky step")), lambda: np.append(tau, 1.0),
                lambda: 3.0, lambda: None, lambda: "torque", lambda: tau * np.nan][self.mode]()

    def signals(self):
        if self.mode == 8 and self.k > 0 and (self.k - 1) * self.Ts >= self.g.fail_at_s - 1e-12:
            raise KeyError("flaky signals")
        return {"calls": np.array([float(self.k)])}


def _build(family):
    def build(g, model, Ts, robot):
        if int(g.mode) == 6:
            raise ValueError("flaky factory")
        inner = JointPD(PDGains(g.kp, g.kd), 2) if family == "five_bar" else \
            DeltaJointPD(JointPDGains(g.kp, g.kd), robot, Ts)
        return Flaky(g, inner, Ts)
    return build


register_controller(ControllerKind("five_bar", "flaky", FlakyGains, _build("five_bar"), estimator="hgo",
                                   description="joint PD that fails on purpose (a test plug-in)"))
register_controller(ControllerKind("delta", "flaky", FlakyGains, _build("delta"), estimator="fk_difference",
                                   description="joint PD that fails on purpose (a test plug-in)"))
