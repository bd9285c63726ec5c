"""Exciting trajectories for the IDIM (issue 19, part 2): the coefficients of a finite Fourier series
(``trajectories/fourier.py``) that make the base regressor well conditioned within the robot's limits.

Problem (Swevers et al. 1997; Gautier & Khalil 1992's criterion)::

    minimise   cond(W_b(a, b))            W_b: the base columns of the data equation (``regressor``,
                                           projected for a redundant robot), stacked over one period
                                           sampled at ``samples`` instants, each column at unit norm
                                           (``estimators.scaled_cond``)
    subject to |x_j(t) - c_j| <= box_j                     (a box about the centre, in the workspace)
               conditioning of J_m (or J) >= min_conditioning + conditioning_margin   (the workspace)
               q_lo + joint_margin <= q_i(t) <= q_hi - joint_margin                  (the joint limits)
               |q_i'(t)| <= joint_velocity_limit
               |tau_i(t)| <= torque_fraction * torque_limit   (tau: the robot's own inverse dynamics,
                                           Y beta of its standard parameters; the fraction leaves the
                                           feedback and the model's errors their share)
               x'(0) = 0, x''(0) = 0       (eliminated: a_j1 = -sum_{l>1} a_jl, b_j1 = -sum_{l>1} l b_jl)

The free parameters are the 2 dim (H - 1) coefficients a_jl, b_jl (l > 1), in units of
v = 2 pi f_f min(box) / H [m/s]. The constraints enter as an exact penalty (each violation, relative to
its bound, times ``PENALTY`` plus its square), and the penalised log10 cond is minimised by CMA-ES
(``cma``, seeded: the same seed gives the same design) from a random start. The result is then checked on
a grid ``CHECK_FACTOR`` times finer and, if a limit is crossed between the samples, its amplitude shrunk
by 3 % steps until none is. ``Design`` reports the condition number and every margin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..robots.delta_family import DeltaFamily
from ..trajectories.cartesian import G_EARTH
from ..trajectories.fourier import FourierTrajectory
from .base import base_parameters
from .estimators import scaled_cond
from .regressor import IdentificationError, range_projectors, regressor_terms, standard_parameters

PENALTY = 100.0
"""Weight of a relative constraint violation against log10 cond (a violation of 1 % costs as much as
a factor 10^0.01 x 100 = 10 in cond: feasibility first)."""
CHECK_FACTOR = 8
"""The final check's grid is this many times finer than the design's."""


@dataclass(frozen=True)
class DesignLimits:
    """The limits a design respects (module docstring). box (dim,) [m] half-widths about the centre;
    torque_limit [N m]; torque_fraction [-]; joint_velocity_limit [rad/s]; joint_margin [rad];
    conditioning_margin [-] above the workspace's min_conditioning."""

    box: tuple
    torque_limit: float
    joint_velocity_limit: float
    torque_fraction: float = 0.6
    joint_margin: float = math.radians(5.0)
    conditioning_margin: float = 0.05


@dataclass(frozen=True)
class Design:
    """A designed trajectory (one period: ``trajectory``), its cond(W_b) on the design's samples and on
    the check's grid, the margins (each "used": the fraction of its bound reached, <= 1), the optimiser's
    evaluations and the seed."""

    trajectory: FourierTrajectory
    cond: float
    cond_check: float
    margins: dict
    evaluations: int
    seed: int
    base_names: list = field(default_factory=list)

    @property
    def peak_acceleration_g(self) -> float:
        return self.trajectory.peak_acceleration() / G_EARTH


def _unpack(x, dim, H, v):
    """(a, b) (dim, H) [m/s] of the free vector x (rest at t = 0 by construction)."""
    X = np.asarray(x, dtype=float).reshape(2, dim, H - 1) * v
    lv = np.arange(2, H + 1)
    a = np.concatenate([-X[0].sum(axis=1, keepdims=True), X[0]], axis=1)
    b = np.concatenate([-(X[1] * lv).sum(axis=1, keepdims=True), X[1]], axis=1)
    return a, b


class _Problem:
    """The design's evaluations: the motion, its constraints and cond(W_b) on ``samples`` instants."""

    def __init__(self, robot, centre, frequency_hz, harmonics, limits: DesignLimits, samples, model):
        self.robot, self.limits, self.model = robot, limits, model
        self.centre = np.asarray(centre, dtype=float)
        self.dim = self.centre.size
        self.f, self.H = float(frequency_hz), int(harmonics)
        self.box = np.broadcast_to(np.asarray(limits.box, dtype=float), (self.dim,))
        self.v = 2.0 * math.pi * self.f * float(self.box.min()) / self.H
        self.t = np.arange(samples) / (samples * self.f)
        self.beta = standard_parameters(robot)[0]
        self.bp = base_parameters(robot, model)
        self.delta = isinstance(robot, DeltaFamily)
        self.lo, self.hi = robot.params.joint_limits
        self.mc = robot.workspace.min_conditioning + limits.conditioning_margin

    def trajectory(self, x, t=None):
        a, b = _unpack(x, self.dim, self.H, self.v)
        return FourierTrajectory(self.centre, self.f, a, b, 1)

    def evaluate(self, x, t=None) -> tuple[float, dict]:
        """(cond, used): used[name] = the largest fraction of each bound reached (> 1: violated)."""
        t = self.t if t is None else t
        X, Xd, Xdd = self.trajectory(x).sample(t)
        used = {"box": float(np.max(np.abs(X - self.centre) / self.box))}
        lim = self.limits
        if self.delta:
            cmap = self.robot.workspace.conditioning_map(X)
            worst = float(cmap.min())
        else:
            worst = 1.0
            try:
                Q = self.robot.joint_motion(X, Xd, Xdd)[0]
                worst = float(min(self.robot.conditioning(q) for q in Q[:: max(1, len(Q) // 64)]))
            except Exception:  # noqa: BLE001 - outside PAR2's workspace: the penalty says how far (box)
                worst = -1.0
        # conditioning used: 1 at the design's threshold, above 1 below it (and far above outside)
        used["conditioning"] = float(self.mc / worst) if worst > 0 else 10.0 + used["box"]
        if worst < (self.mc - lim.conditioning_margin):
            return math.inf, used
        try:
            if self.delta:
                Q, Qd, Qdd = self.robot.joint_motion(X, Xd, Xdd, min_conditioning=0.0)
            else:
                Q, Qd, Qdd = self.robot.joint_motion(X, Xd, Xdd)
        except Exception:  # noqa: BLE001 - a sample outside the workspace
            return math.inf, used
        span = 0.5 * (self.hi - self.lo) - lim.joint_margin
        mid = 0.5 * (self.hi + self.lo)
        used["joints"] = float(np.max(np.abs(Q - mid)) / span)
        used["joint_velocity"] = float(np.max(np.abs(Qd)) / lim.joint_velocity_limit)
        Y, J = regressor_terms(self.robot, Q, Qd, Qdd, self.model)
        tau = Y @ self.beta
        used["torque"] = float(np.max(np.abs(tau)) / (lim.torque_fraction * lim.torque_limit))
        P = range_projectors(J)
        W = (np.einsum("kil,klp->kip", P, Y) if P is not None else Y).reshape(-1, Y.shape[2])
        return scaled_cond(self.bp.columns(W)), used

    def cost(self, x) -> float:
        c, used = self.evaluate(x)
        over = sum(max(0.0, u - 1.0) for u in used.values())
        obj = math.log10(c) if math.isfinite(c) else 12.0
        return obj + PENALTY * (over + over * over)


def design_excitation(robot, centre, limits: DesignLimits, *, frequency_hz: float = 1.0, harmonics: int = 4,
                      samples: int = 96, seed: int = 0, evaluations: int = 1500, model: str = "plant",
                      progress=None) -> Design:
    """The exciting Fourier trajectory of ``robot`` about ``centre`` (module docstring). ``frequency_hz``
    the base frequency f_f [Hz], ``harmonics`` H >= 2, ``samples`` per period for cond(W_b), ``evaluations``
    the optimiser's budget, ``seed`` its random start and search; ``progress(done, total)`` if given."""
    import cma

    if int(harmonics) != harmonics or harmonics < 2:
        raise IdentificationError(f"harmonics must be an integer >= 2 (one is spent on starting at rest), got "
                                  f"{harmonics}")
    pb = _Problem(robot, centre, frequency_hz, int(harmonics), limits, int(samples), model)
    if not robot.workspace.contains(pb.centre):
        raise IdentificationError(f"the centre {pb.centre.tolist()} m is outside {robot.name}'s workspace")
    n = 2 * pb.dim * (pb.H - 1)
    rng = np.random.default_rng(seed)
    x0 = rng.normal(0.0, 0.3, n)
    es = cma.CMAEvolutionStrategy(x0, 0.3, {"seed": int(seed) + 1, "maxfevals": int(evaluations), "verbose": -9,
                                            "tolfun": 1e-6, "tolx": 1e-6})
    done = 0
    while not es.stop():
        X = es.ask()
        es.tell(X, [pb.cost(x) for x in X])
        done += len(X)
        if progress is not None:
            progress(min(done, evaluations), evaluations)
    x = np.asarray(es.result.xbest, dtype=float)
    cond = pb.evaluate(x)[0]
    fine = np.arange(int(samples) * CHECK_FACTOR) / (int(samples) * CHECK_FACTOR * pb.f)
    for _ in range(60):  # the fine grid: shrink until no bound is crossed between the design's samples
        cond_fine, used = pb.evaluate(x, fine)
        if math.isfinite(cond_fine) and max(used.values()) <= 1.0:
            break
        x = 0.97 * x
    else:
        raise IdentificationError(f"no feasible design found within {evaluations} evaluations (the limits leave "
                                  f"no motion: a larger box, velocity or torque limit, or another centre)")
    cond = pb.evaluate(x)[0]
    return Design(pb.trajectory(x), float(cond), float(cond_fine), used, int(es.result.evaluations), int(seed),
                  list(pb.bp.names))


def trajectory_cond(robot, Q, Qd, Qdd, model: str = "plant") -> float:
    """cond(W_b) on unit-norm columns of the joint motion (Q, Qd, Qdd) (N, n): how well a given motion
    (e.g. a pick-and-place reference) excites the base parameters."""
    bp = base_parameters(robot, model)
    Y, J = regressor_terms(robot, Q, Qd, Qdd, model)
    P = range_projectors(J)
    W = (np.einsum("kil,klp->kip", P, Y) if P is not None else Y).reshape(-1, Y.shape[2])
    return scaled_cond(bp.columns(W))


__all__ = ["PENALTY", "CHECK_FACTOR", "DesignLimits", "Design", "design_excitation", "trajectory_cond"]
