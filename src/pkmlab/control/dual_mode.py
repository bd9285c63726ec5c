"""Dual Mode adaptive controller, eq. (6)-(17) of Chemori et al. 2013 (PAR2).

Errors (6):  q~ = q - q_d,  s = q~' + lambda q~,  q'_r = q'_d - lambda q~  (so s = q' - q'_r),
             q''_r = q''_d - lambda q~'.
Control (7)-(8), with the stabilising signs for this definition of s:

    tau = Y(q, q'_r, q''_r) a_hat - d Sat(alpha s) - K s,     Sat(v) = v / (||v|| + 1)

Adaptation (9)-(12) on theta = a_hat - a_nom (10):

    theta' = -sigma theta - Gamma Y^T s
    sigma  = sigma_eq = -(theta^T Gamma Y^T s) / ||theta||^2   if ||theta|| >= M_theta and sigma_eq >= 0
           = 0                                                  otherwise

so ||theta|| never grows past M_theta (the sigma-projection). The paper writes a scalar gamma;
a diagonal Gamma (one gain per parameter) is allowed because the four parameters have
different units. Integrated with explicit Euler at Ts; the discrete step can overshoot the
bound by O(Ts^2), so theta is projected back onto the ball afterwards.

Controller model (13)-(17): platform neglected, D = I_m + I_a (diagonal), f = f_v q',
G = -(g/2)(M_arm + M_forearm) [l1 cos q1, l2 cos q2]^T (the sign of the gravity torque on
arms that point downwards, q positive down, as in pkmlab.robots.Par2):

    Y = [[q''_1r, 0,      q'_1r, -l1 cos q1],
         [0,      q''_2r, q'_2r, -l2 cos q2]]
    a = [I_m + I_a, I_m + I_a, f_v, (g/2)(M_arm + M_forearm)]

The controller's model is its own: it is built from ``DualModeModel`` (datasheet/CAD values
a designer would have), never from the simulated robot's true parameters.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

DEG = math.pi / 180.0


@dataclass(frozen=True)
class DualModeModel:
    """What the controller believes about PAR2 (eq. 15-17). Values a designer would take from
    the motor datasheet and the CAD of the arms, without the platform; not the plant's."""

    motor_inertia: float = 0.20
    """I_m [kg m^2]: rotor inertia from the motor datasheet."""
    arm_inertia: float = 0.05
    """I_a [kg m^2]: arm inertia about its pivot from CAD (bare arm: no hub clamp, cables, ball joints)."""
    viscous_friction: float = 1.0
    """f_v [N m s/rad]: a guess."""
    arm_mass: float = 1.9
    """M_arm [kg]: from CAD."""
    forearm_mass: float = 0.2
    """M_forearm [kg]: rod pair, weighed."""
    arm_length: float = 0.28
    """l [m]: arm length (geometry is known well)."""
    gravity: float = 9.81

    def nominal_parameters(self) -> np.ndarray:
        """a_nom of eq. (17)."""
        i = self.motor_inertia + self.arm_inertia
        return np.array([i, i, self.viscous_friction, 0.5 * self.gravity * (self.arm_mass + self.forearm_mass)])


@dataclass(frozen=True)
class DualModeGains:
    """Gains of eq. (6)-(12). Table II's values are in unstated units; these are tuned for the
    pkmlab PAR2 model (see the report for both side by side)."""

    lam: float = 50.0
    """lambda [1/s]: sliding-surface constant, w / (2 zeta) with w = 100 rad/s, zeta = 1 (Table II: 25)."""
    K: float = 50.0
    """[N.m.s/rad] stabilising gain, K = k I; 2 zeta I_nom w with I_nom = 0.25 kg m^2 (Table II: K = 2 I)."""
    d: float = 2.5
    """[N.m] smooth variable-structure gain (Table II: 2.5)."""
    alpha: float = 0.05 / DEG
    """[s/rad] smooth variable-structure slope (Table II: 0.05, read per deg/s)."""
    gamma: tuple[float, float, float, float] = (1e-4, 1e-4, 1e-2, 1.0)
    """Gamma, diagonal adaptation gain for (a1, a2, a3, a4) of eq. (17) (Table II: scalar 0.3345, which
    makes a1, a2 move by their own size within a few ms here: Y^T s ~ q''_r s ~ 10^2)."""
    m_theta: float = 0.25
    """M_theta: bound on ||a_hat - a_nom|| (Table II: 0.25)."""

    def __post_init__(self):
        if not (self.lam > 0 and self.K > 0 and self.d >= 0 and self.alpha > 0 and self.m_theta > 0):
            raise ValueError("Dual Mode gains must satisfy lam, K, alpha, m_theta > 0 and d >= 0")
        if len(self.gamma) != 4 or min(self.gamma) < 0:
            raise ValueError("gamma must be 4 non-negative values")


@njit(cache=True)
def dual_mode_step(lam, K, d, alpha, gamma, m_theta, l_arm, a_nom, theta, Ts, q, qd_hat, q_d, qd_d, qdd_d, tau_out):
    """One period of eq. (6)-(12) for 2 joints. Updates theta in place, writes tau_out."""
    n = 2
    s = np.empty(n)
    qdr = np.empty(n)
    qddr = np.empty(n)
    for j in range(n):
        e = q[j] - q_d[j]
        ed = qd_hat[j] - qd_d[j]
        s[j] = ed + lam * e
        qdr[j] = qd_d[j] - lam * e
        qddr[j] = qdd_d[j] - lam * ed
    # regressor (16), as 2 x 4
    Y = np.zeros((n, 4))
    Y[0, 0] = qddr[0]
    Y[1, 1] = qddr[1]
    Y[0, 2] = qdr[0]
    Y[1, 2] = qdr[1]
    Y[0, 3] = -l_arm * math.cos(q[0])
    Y[1, 3] = -l_arm * math.cos(q[1])
    ns = 0.0
    for j in range(n):
        ns += (alpha * s[j]) ** 2
    ns = math.sqrt(ns)
    for j in range(n):
        ya = 0.0
        for i in range(4):
            ya += Y[j, i] * (a_nom[i] + theta[i])
        tau_out[j] = ya - d * alpha * s[j] / (ns + 1.0) - K * s[j]
    # adaptation (9)-(12)
    u = np.empty(4)  # Gamma Y^T s
    for i in range(4):
        acc = 0.0
        for j in range(n):
            acc += Y[j, i] * s[j]
        u[i] = gamma[i] * acc
    nt2 = 0.0
    tu = 0.0
    for i in range(4):
        nt2 += theta[i] * theta[i]
        tu += theta[i] * u[i]
    sigma = 0.0
    if nt2 > 0.0 and math.sqrt(nt2) >= m_theta:
        sigma_eq = -tu / nt2
        if sigma_eq >= 0.0:
            sigma = sigma_eq
    nt2 = 0.0
    for i in range(4):
        theta[i] += Ts * (-sigma * theta[i] - u[i])
        nt2 += theta[i] * theta[i]
    nt = math.sqrt(nt2)
    if nt > m_theta:
        for i in range(4):
            theta[i] *= m_theta / nt


@dataclass
class DualModeController:
    """Dual Mode adaptive controller: gains and model (frozen) + state theta. ``step`` once per Ts."""

    gains: DualModeGains
    model: DualModeModel
    Ts: float
    theta: np.ndarray = field(init=False)
    name: str = "dual_mode"

    def __post_init__(self):
        if not self.Ts > 0:
            raise ValueError("Ts must be > 0")
        self._a_nom = self.model.nominal_parameters()
        self._gamma = np.asarray(self.gains.gamma, dtype=float)
        self._tau = np.zeros(2)
        self.reset()

    def reset(self) -> None:
        self.theta = np.zeros(4)

    @property
    def a_hat(self) -> np.ndarray:
        """Current parameter estimate a_hat = a_nom + theta (eq. 10)."""
        return self._a_nom + self.theta

    def step(self, q, qd_hat, ref) -> np.ndarray:
        """q [rad] measured, qd_hat [rad/s] estimated, ref with q, qd, qdd; returns tau [N.m]."""
        g = self.gains
        dual_mode_step(g.lam, g.K, g.d, g.alpha, self._gamma, g.m_theta, self.model.arm_length, self._a_nom,
                       self.theta, self.Ts, q, qd_hat, ref.q, ref.qd, ref.qdd, self._tau)
        return self._tau

    def signals(self) -> dict[str, np.ndarray]:
        return {"a_hat": self.a_hat}
