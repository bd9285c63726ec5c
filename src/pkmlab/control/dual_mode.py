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

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from ..validation import check_fields, check_period, check_values
from ..blocks import ControllerKind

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
    """g [m/s^2] (>= 0: along -z by convention)."""

    def __post_init__(self):
        """Every value finite; arm_length > 0; inertias, friction, masses and gravity >= 0."""
        check_fields(self, positive=("arm_length",),
                     nonnegative=("motor_inertia", "arm_inertia", "viscous_friction", "arm_mass", "forearm_mass",
                                  "gravity"),
                     units=dict(arm_length="m", gravity="m/s^2"))

    @classmethod
    def for_robot(cls, params) -> "DualModeModel":
        """The model a designer of the five-bar ``params`` (``Par2Params``) has: PAR2's own datasheet and
        CAD values (the defaults) for PAR2 itself (``params`` equal to ``Par2Params()``, the payload
        aside), else that robot's values: I_m = drive_inertia, I_a = arm_inertia [kg m^2], f_v =
        viscous_friction [N m s/rad], M_arm = arm_mass, M_forearm = rod_mass [kg], l = arm_length [m],
        g = gravity [m/s^2] (eq. 15-17 neglect the platform). A scenario's [controllers.model] table
        changes any of them."""
        from ..robots.par2 import Par2Params

        if dataclasses.replace(params, payload_mass=0.0) == Par2Params():
            return cls()
        return cls(motor_inertia=params.drive_inertia, arm_inertia=params.arm_inertia,
                   viscous_friction=params.viscous_friction, arm_mass=params.arm_mass, forearm_mass=params.rod_mass,
                   arm_length=params.arm_length, gravity=params.gravity)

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
        """lam, K, alpha, m_theta finite > 0; d finite >= 0; gamma 4 finite values >= 0."""
        check_fields(self, positive=("lam", "K", "alpha", "m_theta"), nonnegative=("d",),
                     units=dict(lam="1/s", K="N.m.s/rad", alpha="s/rad", d="N.m"))
        check_values(self, "gamma", self.gamma, length=4, minimum=0.0)


# packed gains read by dual_mode_step: (lam, K, d, alpha, m_theta, l_arm, gamma_1..4)
DM_LAM, DM_K, DM_D, DM_ALPHA, DM_MTHETA, DM_LARM, DM_GAMMA = range(7)


def pack_gains(gains: DualModeGains, model: DualModeModel) -> np.ndarray:
    return np.array([gains.lam, gains.K, gains.d, gains.alpha, gains.m_theta, model.arm_length, *gains.gamma])


@njit(cache=True)
def dual_mode_step(g, a_nom, theta, Ts, q, qd_hat, q_d, qd_d, qdd_d, tau_out):
    """One period of eq. (6)-(12) for the 2 joints, from the packed gains g (``pack_gains``).
    Updates theta in place, writes tau_out. Allocation-free (scalars for the 2 x 4 regressor)."""
    lam, K, d, alpha, m_theta, l_arm = g[DM_LAM], g[DM_K], g[DM_D], g[DM_ALPHA], g[DM_MTHETA], g[DM_LARM]
    e0 = q[0] - q_d[0]
    e1 = q[1] - q_d[1]
    ed0 = qd_hat[0] - qd_d[0]
    ed1 = qd_hat[1] - qd_d[1]
    s0 = ed0 + lam * e0
    s1 = ed1 + lam * e1
    qdr0 = qd_d[0] - lam * e0
    qdr1 = qd_d[1] - lam * e1
    # regressor (16): Y = [[q''_1r, 0, q'_1r, -l cos q1], [0, q''_2r, q'_2r, -l cos q2]]
    y00 = qdd_d[0] - lam * ed0
    y11 = qdd_d[1] - lam * ed1
    y03 = -l_arm * math.cos(q[0])
    y13 = -l_arm * math.cos(q[1])
    ns = math.sqrt((alpha * s0) ** 2 + (alpha * s1) ** 2)
    a0 = a_nom[0] + theta[0]
    a1 = a_nom[1] + theta[1]
    a2 = a_nom[2] + theta[2]
    a3 = a_nom[3] + theta[3]
    tau_out[0] = y00 * a0 + qdr0 * a2 + y03 * a3 - d * alpha * s0 / (ns + 1.0) - K * s0
    tau_out[1] = y11 * a1 + qdr1 * a2 + y13 * a3 - d * alpha * s1 / (ns + 1.0) - K * s1
    # adaptation (9)-(12): u = Gamma Y^T s, theta' = -sigma theta - u
    u0 = g[DM_GAMMA] * (y00 * s0)
    u1 = g[DM_GAMMA + 1] * (y11 * s1)
    u2 = g[DM_GAMMA + 2] * (qdr0 * s0 + qdr1 * s1)
    u3 = g[DM_GAMMA + 3] * (y03 * s0 + y13 * s1)
    t0, t1, t2, t3 = theta[0], theta[1], theta[2], theta[3]
    nt2 = t0 * t0 + t1 * t1 + t2 * t2 + t3 * t3
    tu = t0 * u0 + t1 * u1 + t2 * u2 + t3 * u3
    sigma = 0.0
    if nt2 > 0.0 and math.sqrt(nt2) >= m_theta:
        sigma_eq = -tu / nt2
        if sigma_eq >= 0.0:
            sigma = sigma_eq
    theta[0] = t0 + Ts * (-sigma * t0 - u0)
    theta[1] = t1 + Ts * (-sigma * t1 - u1)
    theta[2] = t2 + Ts * (-sigma * t2 - u2)
    theta[3] = t3 + Ts * (-sigma * t3 - u3)
    nt = math.sqrt(theta[0] ** 2 + theta[1] ** 2 + theta[2] ** 2 + theta[3] ** 2)
    if nt > m_theta:  # the discrete step can overshoot the ball by O(Ts^2): project back
        f = m_theta / nt
        for i in range(4):
            theta[i] *= f


@dataclass
class DualModeController:
    """Dual Mode adaptive controller: gains and model (frozen) + state theta. ``step`` once per Ts."""

    gains: DualModeGains
    model: DualModeModel
    Ts: float
    theta: np.ndarray = field(init=False)
    name: str = "dual_mode"

    def __post_init__(self):
        check_period(self, self.Ts)
        self._a_nom = self.model.nominal_parameters()
        self._g = pack_gains(self.gains, self.model)
        self._tau = np.zeros(2)
        m = self.gains.m_theta
        # what supervised_estimates returns, made once (the real-time loop calls it every period)
        self._sup = (np.zeros(1), np.array([-m]), np.array([m * (1.0 - 1e-12)]))
        self.reset()

    def reset(self) -> None:
        self.theta = np.zeros(4)

    @property
    def a_hat(self) -> np.ndarray:
        """Current parameter estimate a_hat = a_nom + theta (eq. 10)."""
        return self._a_nom + self.theta

    def step(self, q, qd_hat, ref) -> np.ndarray:
        """q [rad] measured, qd_hat [rad/s] estimated, ref with q, qd, qdd; returns tau [N.m]."""
        dual_mode_step(self._g, self._a_nom, self.theta, self.Ts, q, qd_hat, ref.q, ref.qd, ref.qdd, self._tau)
        return self._tau

    def signals(self) -> dict[str, np.ndarray]:
        return {"a_hat": self.a_hat}

    def supervised_estimates(self):
        """([||theta||], [-M_theta], [M_theta]) for the supervisor: the sigma-projection bounds the norm
        of theta = a_hat - a_nom, so that norm is what sits at a bound (to 1e-12, the projection's
        rounding)."""
        norm, lo, hi = self._sup
        norm[0] = math.sqrt(float(self.theta @ self.theta))
        return norm, lo, hi


BLOCKS = (ControllerKind("five_bar", "dual_mode", DualModeGains, lambda g, m, Ts, robot: DualModeController(g, m, Ts),
                         model=DualModeModel, estimator="hgo", description="Dual Mode adaptive controller, eq. (6)-(17)"),)
"""What a scenario may name here (see pkmlab.blocks)."""
