"""Joint-space PD: tau = -Kp (q - q_d) - Kd (q'_hat - q'_d), the paper's baseline (Table II, Figs 8-10)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..validation import check_fields, check_int
from ..blocks import ControllerKind

DEG = math.pi / 180.0


@dataclass(frozen=True)
class PDGains:
    kp: float = 2500.0
    """[N.m/rad] I w^2 with I = 0.25 kg m^2 (the controllers' nominal joint inertia) and w = 100 rad/s.
    Table II gives Kp = 94.5 in unstated units (see the report)."""
    kd: float = 50.0
    """[N.m.s/rad] 2 zeta I w with zeta = 1 (critically damped). Table II: Kd = 2.1.
    The same linear feedback as the Dual Mode controller's K s (K = Kd, K lambda = Kp), so the
    comparison isolates what the Dual Mode adds: its model, its adaptation, its VS term."""

    def __post_init__(self):
        """kp finite > 0, kd finite >= 0."""
        check_fields(self, positive=("kp",), nonnegative=("kd",), units=dict(kp="N.m/rad", kd="N.m.s/rad"))


@njit(cache=True)
def pd_step(kp, kd, q, qd_hat, q_d, qd_d, tau_out):
    for j in range(q.shape[0]):
        tau_out[j] = -kp * (q[j] - q_d[j]) - kd * (qd_hat[j] - qd_d[j])


@dataclass
class JointPD:
    """Stateless joint PD; ``step`` once per control period."""

    gains: PDGains
    n: int
    name: str = "pd"

    def __post_init__(self):
        check_int(self, "n", self.n, 1)
        self._tau = np.zeros(self.n)

    def reset(self) -> None:
        pass

    def step(self, q, qd_hat, ref) -> np.ndarray:
        """q [rad] measured, qd_hat [rad/s] estimated, ref with q, qd [rad, rad/s]; returns tau [N.m]."""
        pd_step(self.gains.kp, self.gains.kd, q, qd_hat, ref.q, ref.qd, self._tau)
        return self._tau

    def signals(self) -> dict[str, np.ndarray]:
        return {}


BLOCKS = (ControllerKind("five_bar", "pd", PDGains, lambda g, m, Ts, robot: JointPD(g, 2), estimator="hgo",
                         description="joint PD (the paper's baseline for PAR2)"),)
"""What a scenario may name here (see pkmlab.blocks)."""
