"""``pkmlab validate``: pkmlab's dynamics against an independent engine, MuJoCo (docs/mujoco.md).

At ``n_states`` random states (plate positions drawn from the workspace, velocities ~ N(0, 1 m/s) per axis,
motor torques ~ N(0, ``TORQUE_SIGMA``), for the elastic model twists ~ N(0, 1 mrad) and twist rates
~ N(0, 0.1 rad/s)), the accelerations of each of pkmlab's models

* lumped (H2; ``DeltaFamily.forward_dynamics_lumped``, ``Par2.forward_dynamics``: PAR2's plant),
* rods (the Delta family's plant, ``plant_acceleration``),
* elastic (``ElasticDeltaPlant`` / ``ElasticPar2Plant.state_derivative``: the plate or arms and the rotors),

against MuJoCo's exact constrained acceleration of the exported model (``mjstate.exact_acceleration``),
as relative errors |a_mujoco - a_pkmlab| / |a_pkmlab| per state (the plate or the arms; the rotors
separately for the elastic model), their median and worst. Then: pkmlab's inverse dynamics (lumped) fed
to MuJoCo must give back the acceleration asked for; MuJoCo's own integrator (its soft constraints) over
``drift_time`` keeps the loops closed (the largest closure residual) and balances the energy; and a
planted error, +10 % plate mass in the MuJoCo model, must be caught (its median error above
``CAUGHT_FACTOR`` times the tolerance).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from ..plant.delta_plant import plant_acceleration
from ..plant.elastic import ElasticDeltaPlant, ElasticPar2Plant
from ..plant.elastic_parts import reference_pose
from ..robots.delta_family import DeltaFamily
from .mjcf import TIMESTEP, LUMPED_LINK_MASS_RATIO, SIM_LINK_MASS_RATIO, ExportError, check_fidelity, mjcf, robot_kind
from .mjstate import Layout, closure_residuals, exact_acceleration, set_state

ACCEL_TOL = 1e-9
"""Largest relative acceleration error accepted (the issue's acceptance; measured ~1e-14, docs/mujoco.md)."""
DRIFT_TOL = 1e-8
"""[m] largest loop-closure residual accepted over MuJoCo's own integration."""
ENERGY_TOL = 1e-3
"""Largest energy-balance error accepted, relative to the energy exchanged (MuJoCo's soft constraints and
its RK4 step are not exactly conservative)."""
CAUGHT_FACTOR = 1e3
"""A planted error is caught when its median relative error exceeds this many times ACCEL_TOL."""
TORQUE_SIGMA = 30.0
"""[N m] standard deviation of the random motor torques (the Delta family; PAR2: 3x, its motors are larger)."""
PLANTED_MASS = 1.10
"""The planted error: the plate's mass times this."""


@dataclass(frozen=True)
class Check:
    """One line of the report: what, median and worst (of a relative error, or a value), its bound, pass."""

    name: str
    median: float
    worst: float
    bound: float
    passed: bool
    unit: str = ""
    note: str = ""

    def line(self) -> str:
        verdict = "ok" if self.passed else "FAILED"
        u = f" {self.unit}" if self.unit else ""
        return (f"{self.name:<38} median {self.median:.3g}{u}, worst {self.worst:.3g}{u} (bound {self.bound:.3g}{u})"
                f" {verdict}{'; ' + self.note if self.note else ''}")


@dataclass(frozen=True)
class Report:
    robot: str
    n_states: int
    checks: tuple[Check, ...] = field(default_factory=tuple)

    @property
    def passed(self) -> bool:
        return all(c.passed for c in self.checks)

    def lines(self) -> list[str]:
        return [f"{self.robot}: pkmlab against MuJoCo {mujoco.__version__} (exact constrained solve), "
                f"{self.n_states} random states"] + [c.line() for c in self.checks] + [
                    "all checks passed" if self.passed else "SOME CHECKS FAILED"]

    def as_dict(self) -> dict:
        return {"robot": self.robot, "n_states": self.n_states, "passed": self.passed,
                "checks": [c.__dict__ for c in self.checks]}


@dataclass
class Engine:
    """A MuJoCo model of ``robot`` at ``fidelity`` with its data and layout (the model's Coulomb friction
    left out: pkmlab's smoothed one is applied as a generalised force, ``friction_force``)."""

    robot: object
    fidelity: str
    transmission: object = None
    link_mass_ratio: float = LUMPED_LINK_MASS_RATIO

    def __post_init__(self):
        self.x_ref = reference_pose(self.robot)
        self.model = mujoco.MjModel.from_xml_string(mjcf(self.robot, self.fidelity, transmission=self.transmission,
                                                         coulomb="none", x_ref=self.x_ref,
                                                         link_mass_ratio=self.link_mass_ratio))
        self.data = mujoco.MjData(self.model)
        self.layout = Layout.of(self.model, self.robot, self.x_ref)

    def forces(self, tau, motor_velocity) -> np.ndarray:
        """Generalised forces (nv,): the motor torques tau less pkmlab's f_d tanh(v / v_s) at the motor
        velocities (the viscous part is the model's joint damping)."""
        pr = self.robot.params
        f = np.zeros(self.model.nv)
        f[self.layout.motor_v] = np.asarray(tau) - pr.dry_friction * np.tanh(np.asarray(motor_velocity)
                                                                              / pr.dry_friction_velocity)
        return f

    def accelerate(self, x, xd, q, qd, tau, theta=None, thetad=None) -> np.ndarray:
        set_state(self.layout, self.data, x, xd, q, qd, theta, thetad)
        return exact_acceleration(self.model, self.data, self.layout,
                                  self.forces(tau, qd if thetad is None else thetad))


def _states(robot, n: int, rng):
    """n random states: (x, x', q, q') of the plate (PAR2: (x, z)) and the arms."""
    out = []
    if robot_kind(robot) == "delta":
        for x in robot.workspace.sample(n, rng):
            xd = rng.normal(0.0, 1.0, 3)
            out.append((x, xd, robot.inverse_kinematics(x), robot.inverse_jacobian(x) @ xd))
    else:
        for x in robot.workspace.sample(n, rng):
            q = robot.inverse_kinematics(x)
            xd = rng.normal(0.0, 1.0, 2)
            qd = np.linalg.solve(robot.jacobian(q), xd)
            out.append((x, xd, q, qd))
    return out


def _rel(a, b) -> float:
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b)) / max(np.linalg.norm(b), 1e-300))


def _check(name, errs, bound, unit="", note="") -> Check:
    e = np.asarray(errs, float)
    return Check(name, float(np.median(e)), float(np.max(e)), bound, bool(np.all(e <= bound)), unit, note)


def _rigid_reference(robot, fidelity, x, xd, q, qd, tau):
    """pkmlab's acceleration of the plate (Delta family) or the arms (PAR2)."""
    if robot_kind(robot) == "delta":
        return plant_acceleration(robot, x, xd, tau) if fidelity == "rods" else robot.forward_dynamics_lumped(x, xd,
                                                                                                             tau)
    return robot.forward_dynamics(q, qd, tau)


def _output(lay, a):
    """The compared part of MuJoCo's acceleration: the plate's (Delta family) or the arms' (PAR2; the arm's
    is the motor's plus, elastic, the twist's)."""
    if lay.kind == "delta":
        return a[lay.plate_v]
    return a[lay.motor_v] + (a[lay.twist_v] if lay.elastic else 0.0)


def elastic_plant(robot, transmission=None):
    """pkmlab's elastic plant of ``robot`` for its state derivative (sub-steps enough for any stiffness)."""
    from ..plant.elastic_params import ElasticParams

    cls = ElasticDeltaPlant if isinstance(robot, DeltaFamily) else ElasticPar2Plant
    return cls(robot, 1e-4, 200, elastic=transmission or ElasticParams())


def accelerations(robot, fidelity: str, n_states: int, seed: int, planted: float = 1.0, transmission=None):
    """The relative errors (list per state; for the elastic model also the rotors') of pkmlab's ``fidelity``
    against MuJoCo's exact solve; ``planted`` scales the plate mass of the MuJoCo model only."""
    check_fidelity(robot, fidelity)
    rng = np.random.default_rng(seed)
    kind = robot_kind(robot)
    mj_robot = robot if planted == 1.0 else robot.with_params(plate_mass=robot.params.plate_mass * planted)
    sigma = TORQUE_SIGMA * (1.0 if kind == "delta" else 3.0)
    errs, rot = [], []
    if fidelity == "elastic":
        plant = elastic_plant(robot, transmission)
        eng = Engine(mj_robot, "elastic", plant.transmission)
    else:
        eng = Engine(mj_robot, fidelity)
    n = eng.layout.n
    for x, xd, q, qd in _states(robot, n_states, rng):
        tau = rng.normal(0.0, sigma, n)
        if fidelity != "elastic":
            a = eng.accelerate(x, xd, q, qd, tau)
            errs.append(_rel(_output(eng.layout, a), _rigid_reference(robot, fidelity, x, xd, q, qd, tau)))
            continue
        th = q + rng.normal(0.0, 1e-3, n)
        thd = qd + rng.normal(0.0, 0.1, n)
        y = np.concatenate([x, xd, th, thd, tau, [0.0, 0.0]]) if kind == "delta" else np.concatenate(
            [q, qd, th, thd, tau, [0.0, 0.0]])
        K = plant.state_derivative(y, tau)
        a = eng.accelerate(x, xd, q, qd, tau, th, thd)
        ref_mech = K[3:6] if kind == "delta" else K[2:4]
        ref_rot = K[6 + n:6 + 2 * n] if kind == "delta" else K[6:8]
        errs.append(_rel(_output(eng.layout, a), ref_mech))
        rot.append(_rel(a[eng.layout.motor_v], ref_rot))
    return errs, rot


def inverse_dynamics_errors(robot, n_states: int, seed: int):
    """pkmlab's lumped inverse dynamics (``inverse_dynamics_lumped``, PAR2's ``inverse_dynamics``) at random
    states and accelerations, fed to MuJoCo's exact solve: the relative error of the acceleration it gives."""
    rng = np.random.default_rng(seed + 1)
    eng = Engine(robot, "lumped")
    errs = []
    for x, xd, q, qd in _states(robot, n_states, rng):
        if eng.layout.kind == "delta":
            xdd = rng.normal(0.0, 100.0, 3)
            tau = robot.inverse_dynamics_lumped(x, xd, xdd)
            errs.append(_rel(eng.accelerate(x, xd, q, qd, tau)[eng.layout.plate_v], xdd))
        else:
            qdd = rng.normal(0.0, 100.0, 2)
            tau = robot.inverse_dynamics(q, qd, qdd)
            errs.append(_rel(eng.accelerate(x, xd, q, qd, tau)[eng.layout.motor_v], qdd))
    return errs


def drift_run(robot, fidelity: str, duration: float, seed: int = 0, transmission=None):
    """MuJoCo's own integration (RK4, its soft closures) of ``fidelity`` from rest at the reference pose,
    under the torques holding the robot plus a 20 Hz sine of 20 % of them: (the largest closure residual
    [m], the energy-balance error relative to the energy exchanged, the number of steps).

    The balance: E(t) - E(0) = int (qfrc_applied + qfrc_actuator + qfrc_damper) . qvel dt (trapezoid), E
    MuJoCo's kinetic + potential (gravity, springs). A lumped model's links carry ``SIM_LINK_MASS_RATIO`` of
    the rods' mass here."""
    eng = Engine(robot, fidelity, transmission, SIM_LINK_MASS_RATIO)
    m, d, lay = eng.model, eng.data, eng.layout
    m.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY
    x0 = eng.x_ref
    q0 = robot.inverse_kinematics(x0)
    set_state(lay, d, x0, np.zeros_like(x0), q0, np.zeros_like(q0))
    hold = _hold(robot, x0, q0)
    steps = int(round(duration / m.opt.timestep))
    mujoco.mj_forward(m, d)
    e0 = float(d.energy[0] + d.energy[1])
    work, worst = 0.0, 0.0
    rng = np.random.default_rng(seed)
    phase = rng.uniform(0.0, 2.0 * math.pi, lay.n)
    dt = m.opt.timestep
    for k in range(steps):
        d.ctrl[:] = hold * (1.0 + 0.2 * np.sin(2.0 * math.pi * 20.0 * k * dt + phase))
        mujoco.mj_forward(m, d)
        p0 = float((d.qfrc_actuator + d.qfrc_damper) @ d.qvel)
        mujoco.mj_step(m, d)
        mujoco.mj_forward(m, d)  # the step's end under the same command: the trapezoid's second point
        work += 0.5 * (p0 + float((d.qfrc_actuator + d.qfrc_damper) @ d.qvel)) * dt
        worst = max(worst, float(np.max(np.abs(closure_residuals(d, lay)))))
    e1 = float(d.energy[0] + d.energy[1])
    exchanged = max(abs(work), abs(e1 - e0), 1e-300)
    return worst, abs(e1 - e0 - work) / exchanged, steps


def _hold(robot, x, q) -> np.ndarray:
    """Motor torques [N m] holding the robot still at x (lumped statics: the rods' weight splits the same)."""
    if robot_kind(robot) == "delta":
        return robot.inverse_dynamics_lumped(x, np.zeros(3), np.zeros(3))
    return robot.gravity_torque(q)


def validate(robot, n_states: int = 200, seed: int = 0, drift_time: float = 0.02, name: str | None = None) -> Report:
    """The checks of the module docstring on ``robot`` (DeltaFamily or Par2), as a Report."""
    if not (isinstance(n_states, int) and n_states >= 1):
        raise ExportError(f"n_states: expected an integer >= 1, got {n_states!r}")
    kind = robot_kind(robot)
    fids = ("lumped", "rods", "elastic") if kind == "delta" else ("lumped", "elastic")
    checks = []
    for f in fids:
        errs, rot = accelerations(robot, f, n_states, seed)
        what = "plate" if kind == "delta" else "arms"
        checks.append(_check(f"accelerations, {f} ({what})", errs, ACCEL_TOL))
        if rot:
            checks.append(_check(f"accelerations, {f} (rotors)", rot, ACCEL_TOL))
    checks.append(_check("inverse dynamics (lumped) fed to MuJoCo", inverse_dynamics_errors(robot, n_states, seed),
                         ACCEL_TOL))
    main = "rods" if kind == "delta" else "elastic"
    drift, energy, steps = drift_run(robot, main, drift_time, seed)
    checks.append(Check(f"loop closure, MuJoCo's RK4 ({main}, {1e3 * drift_time:g} ms)", drift, drift, DRIFT_TOL,
                        drift <= DRIFT_TOL, "m", f"{steps} steps of {TIMESTEP:g} s"))
    checks.append(Check(f"energy balance, MuJoCo's RK4 ({main})", energy, energy, ENERGY_TOL, energy <= ENERGY_TOL))
    planted, _ = accelerations(robot, main, max(20, n_states // 10), seed, planted=PLANTED_MASS)
    med = float(np.median(planted))
    checks.append(Check("planted error +10 % plate mass caught", med, float(np.max(planted)),
                        CAUGHT_FACTOR * ACCEL_TOL, med > CAUGHT_FACTOR * ACCEL_TOL,
                        note="caught" if med > CAUGHT_FACTOR * ACCEL_TOL else "NOT caught"))
    return Report(name or getattr(robot, "name", kind), n_states, tuple(checks))

__all__ = ["validate", "Report", "Check", "Engine", "accelerations", "inverse_dynamics_errors", "drift_run",
           "ACCEL_TOL", "DRIFT_TOL", "PLANTED_MASS"]
