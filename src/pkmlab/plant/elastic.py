"""Elastic transmissions: each actuated joint is a motor inertia coupled to its arm by a torsional
spring-damper, in both plants (Delta family, five-bar PAR2). Design note: ``docs/elastic.md``.

Model (per actuated joint i; theta_i the motor angle the encoder reads, q_i the arm angle)::

    tau_s,i  = k (theta_i - q_i) + c (theta_i' - q_i')                               (E1)
    J_m theta_i'' = tau_m,i - tau_f(theta_i') - tau_s,i                              (E2)
    mechanism: the rigid plant's dynamics with tau_s in place of the motor torques,
               the motor-side inertia J_m taken off the joint inertia, no joint friction   (E3)
    tau_f(v) = f_v v + f_d tanh(v / v_s)          (the rigid model's joint friction)   (E4)

The friction sits on the motor side: on a direct-drive joint the bearings and the motor's own
losses are on the rotor and its shaft, before the compliant chain (shaft, hub clamp, arm). The
mechanism (E3) is ``plant_dynamics_kernel`` (Delta family: Cartesian state, thin-rod forearms) or
``par2._forward_dynamics`` (five-bar: joint state) of the *arm-side robot* (``arm_side_robot``):
the same robot with J_m removed from the actuator inertia and its friction set to 0. Gravity
acts on the mechanism only (a rotor is balanced about its axis).

Energy (tests/test_elastic.py checks it to 1e-6 over random-torque runs)::

    work = int tau_m . theta' dt
         = Delta(T_mech + 1/2 J_m |theta'|^2 + V_gravity + 1/2 k |theta - q|^2) + loss
    loss = int [c |theta' - q'|^2 + tau_f(theta') . theta'] dt                        (E5)

``work`` and ``loss`` are integrated in the state by the same RK4 as the mechanics.

States (SI):

* Delta family (n legs): y = [x (3), x' (3), theta (n), theta' (n), tau (n), work, loss];
* five-bar: y = [q (2), q' (2), theta (2), theta' (2), tau (2), work, loss];

tau is the applied motor torque, the rigid plants' current-loop state (first-order lag under the
held command, in closed form at each RK4 stage time). The encoders read theta. ``k = inf`` (or
``rigid = true``) is the rigid plant itself: ``DeltaFamilyPlant`` / ``Par2Plant``, the same
kernels and signals (``ElasticParams.is_rigid``).

Stiffness and damping come from chosen parts (``TransmissionParts``; nothing here is measured),
or from a first-mode frequency and damping ratio (``ElasticParams.from_mode``): the two numbers
issue 9 calibrates. The modes themselves are in ``plant/modes.py``.

This module holds the plants (``ElasticDeltaPlant``, ``ElasticPar2Plant``, their state
``ElasticPlantState``, the energy terms of (E5)) and what a scenario may name (``BLOCKS``); the rest
of the model is in

* ``plant/elastic_parts.py``: the parts and the joint stiffness they give (``TransmissionParts``,
  ``transmission_stiffness``, ``reference_pose``);
* ``plant/elastic_params.py``: the setting and its numbers (``ElasticParams``, ``Transmission``) and
  the bounds a setting is checked against;
* ``plant/elastic_kernels.py``: the compiled kernels of (E1)-(E5) (derivative, RK4 advance, outputs).

Every name of those is importable from here too. Play (a dead band in the spring, P1-P5) is an option
of both plants, ``play`` (``plant/play.py``; off by default: the plants unchanged bit for bit), and so
is the passive joints' friction, ``passive_friction`` (``plant/passive_friction.py``; its dissipation in
``loss``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from ..blocks import PlantKind
from ..errors import ConfigError
from ..robots.delta_family import (
    LEG_PITCH,
    OK,
    W_TS,
    DeltaFamily,
    ik_kernel,
    leg_scratch,
    plant_kinetic_energy_kernel,
)
from ..robots.par2 import Par2
from .base import PLANT_OK, PlantState
from .delta_plant import DeltaFamilyPlant, DrivenPlant, delta_hold_torque, r4_actuator, r4_encoder
from .elastic_kernels import (  # noqa: F401 - the kernels, importable from here as before
    E_C,
    E_DRV,
    E_FD,
    E_FV,
    E_IJM,
    E_JM,
    E_K,
    E_MODE,
    E_PLAY,
    E_STRUCT,
    E_RTS,
    E_VS,
    _angle_from,
    _elastic_vector,
    elastic_delta_advance,
    elastic_delta_derivative,
    elastic_delta_outputs,
    elastic_par2_advance,
    elastic_par2_derivative,
    elastic_par2_outputs,
)
from .elastic_params import (  # noqa: F401 - the setting, importable from here as before
    MAX_GRAVITY_TWIST_RAD,
    MIN_FIRST_MODE_HZ,
    RK4_MAX_RATE_STEP,
    ElasticParams,
    Transmission,
    _rotor_inertia,
    _splittable_inertia,
)
from .elastic_parts import (  # noqa: F401 - the parts, importable from here as before
    DELTA_PARTS,
    NOMINAL_DAMPING_RATIO,
    PAR2_PARTS,
    PARTS_RANGE,
    R4_PARTS,
    STEEL_SHEAR_MODULUS,
    StiffnessBudget,
    TransmissionParts,
    _geometry,
    joint_levers,
    nominal_parts,
    reference_pose,
    rod_axial_stiffness,
    transmission_stiffness,
    tube_area,
    tube_polar_moment,
    tube_second_moment,
)
from .drive_errors import pack
from .hardware import ActuatorParams, Drives, EncoderParams, check_timing, read_encoders
from .passive_friction import PassiveFrictionParams, checked, vector_of
from . import play as PL
from . import structure as ST
from .play import PlayParams
from .structure import StructureParams
from .linearised import arm_side_robot, max_rate
from .par2_plant import Par2Plant


@dataclass
class ElasticPlantState(PlantState):
    """PlantState (q: the arm angles) plus the motor side: theta, theta' (what the encoders read),
    the spring torque tau_s = k (theta - q) + c (theta' - q') and the losses so far [J] (nan for a
    rigid setting, which does not track them; there theta = q and tau_s = tau)."""

    theta: np.ndarray | None = None
    thetad: np.ndarray | None = None
    spring_torque: np.ndarray | None = None
    loss: float = 0.0

    @property
    def deflection(self) -> np.ndarray:
        """theta - q [rad]: the transmission's twist."""
        return self.theta - self.q


def _check_rates(plant, robot, tr: Transmission, pose) -> None:
    rate = max_rate(robot, tr, pose)
    dt = plant.Ts / plant.substeps
    if rate * dt > RK4_MAX_RATE_STEP:
        need = math.ceil(rate * plant.Ts / RK4_MAX_RATE_STEP)
        raise ConfigError(f"plant.substeps: expected at least {need} RK4 sub-steps per period for this transmission "
                          f"(its fastest eigenvalue {rate:.4g} 1/s times the sub-step {dt:.3g} s must stay <= "
                          f"{RK4_MAX_RATE_STEP}), got {plant.substeps}")


# ---------------------------------------------------------------------------
# The model's gravity potential (the energy balance, E5)
# ---------------------------------------------------------------------------


def delta_potential_energy(robot: DeltaFamily, x) -> float:
    """[J] gravity potential of the plant's model: M_tot g z + sum_i (c_a M_arm + M_f / 2) g z_elbow,i
    (z_elbow,i = h_i - L sin q_i): its gradients are the plant kernel's M_tot g e_z and G_q."""
    pr = robot.params
    q = robot.inverse_kinematics(x)
    h = np.asarray(pr.leg_heights if pr.leg_heights is not None else (0.0,) * pr.n_legs)
    w = pr.gravity * (pr.arm_com_ratio * pr.arm_mass + 0.5 * pr.forearm_mass)
    return float(pr.moving_mass * pr.gravity * x[2] + w * np.sum(h - pr.arm_length * np.sin(q)))


def par2_potential_energy(robot: Par2, q) -> float:
    """[J] gravity potential of PAR2's model: M_p g z + sum_i (c_a M_a + M_f / 2) g (-L sin q_i)."""
    pr = robot.params
    x = robot.forward_kinematics(q)
    w = pr.gravity * (pr.arm_com_ratio * pr.arm_mass + 0.5 * pr.rod_mass)
    return float(pr.carried_mass * pr.gravity * x[1] - w * pr.arm_length * np.sum(np.sin(q)))


# ---------------------------------------------------------------------------
# Delta family: the plant
# ---------------------------------------------------------------------------


class _ElasticPlant(DrivenPlant):
    """What the two elastic plants share: the transmission, a rigid setting that delegates everything
    to the rigid plant inside (``_rigid``), the encoders on the motors (``y[_ith:_ith + n]``), the
    step (drives, ``_advance``, ``_outputs``) and the payload change."""

    def _init_transmission(self, rigid_cls, **rigid_kw) -> bool:
        """Check the timing and resolve the transmission; a rigid setting builds the rigid plant inside
        (with ``rigid_kw``; and returns True), an elastic one the arm-side robot and the elastic vector."""
        check_timing(self.Ts, self.substeps)
        self.transmission = self.elastic.check_against(self.robot)  # the rates: _check_rates, below
        self._rigid = None
        pl = PL.checked(self, self.play)
        if pl is not None:
            pl.check_joints(self.n_joints, type(self).__name__ + ".play")
        self._play = pl if pl is not None and pl.active else None
        if self.transmission.rigid:
            if self._play is not None:
                raise ConfigError(f"{type(self).__name__}.play: expected no play with a rigid setting (play is a dead "
                                  "band in the elastic transmission's spring), got width = "
                                  f"{self._play.width!r}")
            self._rigid = rigid_cls(self.robot, self.Ts, self.substeps, self.actuator, self.encoder, self.seed,
                                    **rigid_kw)
            return True
        self.arm_robot = self._arm_side()
        self._pa = self.arm_robot.p
        self._e = np.concatenate([_elastic_vector(self.robot, self.transmission),
                                  pack(self.actuator.drive_errors, self.n_joints)])  # drive errors from E_DRV
        self._q_meas = np.empty(self.n_joints)
        return False

    def _arm_side(self):
        """The mechanism the kernels integrate: the arm-side robot (``arm_side_robot``); with a plate mount
        the chain's (``ElasticDeltaPlant``)."""
        return arm_side_robot(self.robot, self.transmission.motor_inertia)

    def _append_play(self) -> None:
        """Append the play's vector (if any) last to e and store its offset in e[E_PLAY]."""
        if self._play is not None:
            o = self._e.shape[0]
            self._e = np.concatenate([self._e, PL.pack(self._play, self.n_joints)])
            self._e[E_PLAY] = float(o)

    def _twist_at_rest(self, hold) -> np.ndarray:
        """theta - q [rad] of the springs carrying the torques ``hold`` [N.m] at rest: hold / k (E1), with
        play the dead zone's inverse (P2, P5)."""
        if self._play is None:
            return hold / self.transmission.stiffness
        return PL.twist_for(self._play, hold / self.transmission.stiffness)

    def _spring_energy(self, d) -> float:
        """[J] the springs' potential at the twists d: 1/2 k |d|^2 (E5), with play sum V (P3, P5)."""
        if self._play is None:
            return 0.5 * self.transmission.stiffness * float(d @ d)
        return float(np.sum(PL.potential(self._play, self.transmission.stiffness, d)))

    @property
    def saturated(self) -> bool:
        """Whether a command reached the torque limit since reset."""
        return self._rigid.saturated if self._rigid is not None else self.drives.saturated

    @property
    def t(self) -> float:
        return self._rigid.t if self._rigid is not None else self._t

    @t.setter
    def t(self, value: float) -> None:
        if self._rigid is not None:
            self._rigid.t = value
        else:
            self._t = value

    @property
    def status(self) -> int:
        return self._rigid.status if self._rigid is not None else self._status

    def measure(self) -> np.ndarray:
        """The encoders: the motor angles theta, quantised (and noisy) as the rigid plant's."""
        if self._rigid is not None:
            return self._rigid.measure()
        return read_encoders(self.encoder, self.y[self._ith:self._ith + self.n_joints], self.rng, self._q_meas)

    def step(self, u) -> int:
        if self._rigid is not None:
            return self._rigid.step(u)
        st = self._advance(self.drives.command(u))
        self._t += self.Ts
        if st == PLANT_OK:
            st = self._outputs()
        self._status = st
        return st

    def _rigid_state(self) -> "ElasticPlantState":
        """A rigid setting's state: the rigid plant's, with theta = q and tau_s = tau."""
        s = self._rigid.true_state()
        return ElasticPlantState(s.q, s.qd, s.tau, s.x, s.xdd, s.work, s.xd, s.q.copy(), s.qd.copy(), s.tau.copy(),
                                 math.nan)

    def _elastic_only(self, what: str) -> None:
        if self._rigid is not None:
            raise ValueError(f"{what}: a rigid setting has no elastic state")

    def set_payload(self, kg: float) -> None:
        """From now on the plate carries ``kg`` [kg] (as the rigid plants' ``set_payload``): the robot and
        its arm side become copies with the new payload, the transmission stays (k, c, J_m are the
        parts'), the state, the drives and the time go on; the outputs (and the first RK4 stage the
        Delta family reuses) are recomputed."""
        if self._rigid is not None:
            self._rigid.set_payload(kg)
            self.robot = self._rigid.robot
            return
        self.robot = dataclasses.replace(self.robot, params=self.robot.params.replace(payload_mass=kg))
        self.arm_robot = self._arm_side()
        self._pa = self.arm_robot.p
        if getattr(self, "_so", 0):  # the plate mount: the payload is on the plate body (plant/structure.py)
            m = ST.plate_mass(self.robot)
            self._e[self._so + ST.S_M], self._e[self._so + ST.S_IM] = m, 1.0 / m
        st = self._outputs()
        if self._status == PLANT_OK:
            self._status = st


@dataclass
class ElasticDeltaPlant(_ElasticPlant):
    """A Delta-family robot with elastic transmissions, as the controller meets it: torque commands in,
    encoder angles of the *motors* out (the same drives and encoders as ``DeltaFamilyPlant``).

    ``elastic`` sets k, c and J_m (``ElasticParams``; default: the robot's chosen parts). With a
    rigid setting the plant is a ``DeltaFamilyPlant`` inside (same kernels, same signals) and
    theta = q. Not a DeltaFamilyPlant: the compiled loop ``simulation.delta_loop.simulate_delta``
    runs it with the elastic kernels (``dispatch.compiled_loop_for``). ``passive_friction``: the
    passive joints' friction (plant/passive_friction.py; None or all 0: none), its dissipation in
    the state's ``loss`` with the transmission's. ``play``: a dead band in each spring
    (plant/play.py; None or width 0: none). ``structure``: a compliant plate mount (plant/structure.py;
    None or disabled: none): the plate becomes its own body on a Cartesian spring-damper, the state ends
    with [u, u'] (u = x_p - x), the true plate reported is the plate body.
    """

    robot: DeltaFamily
    Ts: float = 1e-4
    substeps: int = 4
    actuator: ActuatorParams = field(default_factory=r4_actuator)
    encoder: EncoderParams = field(default_factory=r4_encoder)
    seed: int = 0
    elastic: ElasticParams = field(default_factory=ElasticParams)
    passive_friction: PassiveFrictionParams | None = None
    play: PlayParams | None = None
    structure: StructureParams | None = None

    def __post_init__(self):
        n = self.robot.n_joints
        self.n_joints = n
        self.n_dof = 3
        pf = checked(self, self.passive_friction)
        mount = ST.checked(self, self.structure)
        self._so = 0  # the mount's offset in e (0: none), set below
        self._mount_on = mount is not None
        if self._init_transmission(DeltaFamilyPlant, passive_friction=pf, structure=mount):
            return
        self._e = np.concatenate([self._e, vector_of(pf)])  # + the passive friction, if any, after the drive errors
        self._append_play()
        m = 8 + 3 * n
        if mount is not None:  # the mount's vector last, its state [u, u'] after the loss (plant/structure.py)
            self.mount = mount.mount(self.robot)
            self._so = self._e.shape[0]
            self._e = np.concatenate([self._e, ST.pack(self.mount, ST.plate_mass(self.robot), m)])
            self._e[E_STRUCT] = float(self._so)
            m += 6
        self._m = m
        self._ith = 6
        self._K = np.empty(4 * m)
        self._W = leg_scratch(n)
        self._R = np.empty((3, n))
        self._scratch = (np.empty(m), np.empty(n), np.empty(n))
        self._q = np.empty(n)
        self._qd = np.empty(n)
        self._xdd = np.empty(3)
        x0 = reference_pose(self.robot)
        _check_rates(self, self.robot, self.transmission, x0)
        if self._so:
            ST.check_substeps(self, self._pa, self._e[self._so:], x0)
        self.reset_cartesian(x0)

    def _arm_side(self):
        r = ST.chain_robot(self.robot) if self._mount_on else self.robot
        return arm_side_robot(r, self.transmission.motor_inertia)

    # -- the Plant interface ---------------------------------------------------------------------
    def reset_cartesian(self, x0, xd0=None) -> None:
        """Start at plate position x0 [m] (velocity xd0, default rest), the drives holding it: the motors
        apply the rigid plant's holding torques, the springs carry them, theta = q(x0) + tau_hold / k,
        theta' = q' (E1 at rest)."""
        if self._rigid is not None:
            self._rigid.reset_cartesian(x0, xd0)
            return
        n = self.n_joints
        self._t = 0.0
        self.rng = np.random.default_rng(self.seed)
        y = np.zeros(self._m)
        y[0:3] = x0
        if xd0 is not None:
            y[3:6] = xd0
        x = y[0:3].copy()
        hold = np.empty(n)
        if delta_hold_torque(self.robot.p, x, hold) != OK or ik_kernel(self._pa, x, self._q) != OK:
            self.robot.workspace.check(x)  # raises the specific error
        y[6:6 + n] = self._q + self._twist_at_rest(hold)
        y[6 + n:6 + 2 * n] = self.robot.inverse_jacobian(x) @ y[3:6]
        y[6 + 2 * n:6 + 3 * n] = hold
        if self._so:  # the plate hangs at its static sag (S6), at rest on the chain's end point
            y[8 + 3 * n + 2] = -ST.plate_mass(self.robot) * self.robot.params.gravity / self._e[self._so + ST.S_KZ]
        self.y = y
        self._R[0] = self._q
        self._R[1] = np.cos(self._q)
        self._R[2] = np.sin(self._q)
        self.drives = Drives(self.actuator, hold)
        self._status = self._outputs()

    def reset(self, q0, qd0=None) -> None:
        """Plant Protocol: start at the arm angles q0 (FK) with velocity qd0 (least squares x' = J_m^+ q0')."""
        if self._rigid is not None:
            self._rigid.reset(q0, qd0)
            return
        x0 = self.robot.forward_kinematics(q0)
        xd0 = None if qd0 is None else np.linalg.lstsq(self.robot.inverse_jacobian(x0), qd0, rcond=None)[0]
        self.reset_cartesian(x0, xd0)

    def _advance(self, cmd) -> int:
        yt, tau0, tau = self._scratch
        return elastic_delta_advance(self._pa, self._e, self.y, cmd, self.current_loop_table(), self.Ts / self.substeps,
                                     self.substeps, self._K, yt, tau0, tau, self._R, self._W)

    def _outputs(self) -> int:
        return elastic_delta_outputs(self._pa, self._e, self.y, self._R, self._q, self._qd, self._xdd, self._K, self._W)

    def spring_torques(self) -> np.ndarray:
        """tau_s [N.m] (n,) of the current state (E1), as the last output evaluation left them."""
        P = LEG_PITCH
        return self._W[W_TS * P:W_TS * P + self.n_joints].copy()

    def true_state(self) -> ElasticPlantState:
        """The arm angles q = IK(x) and their velocities, the applied torques, the plate (with a mount the
        plate body's x + u, x' + u', x'' + u''), the work, and the motor side (theta, theta', spring
        torques, losses)."""
        if self._rigid is not None:
            return self._rigid_state()
        y, n = self.y, self.n_joints
        return ElasticPlantState(self._q.copy(), self._qd.copy(), y[6 + 2 * n:6 + 3 * n].copy(), self._plate(0),
                                 self._xdd.copy(), float(y[6 + 3 * n]), self._plate(3), y[6:6 + n].copy(),
                                 y[6 + n:6 + 2 * n].copy(), self.spring_torques(), float(y[7 + 3 * n]))

    def _plate(self, i: int) -> np.ndarray:
        """The true plate's position (i = 0) or velocity (i = 3): the chain's end point, or with a mount the
        plate body's, x + u (the loop's arithmetic)."""
        if self._so:
            o = 8 + 3 * self.n_joints + i
            return self.y[i:i + 3] + self.y[o:o + 3]
        return self.y[i:i + 3].copy()

    @property
    def plate_velocity(self) -> np.ndarray:
        return self._rigid.plate_velocity if self._rigid is not None else self._plate(3)

    # -- diagnostics -----------------------------------------------------------------------------
    def state_derivative(self, y=None, tau=None) -> np.ndarray:
        """dy/dt of the elastic state y (default the current one) under applied torques tau (default the
        state's): the model the plant integrates, for linearisations and checks."""
        self._elastic_only("state_derivative")
        n = self.n_joints
        y = np.array(self.y if y is None else y, dtype=float)
        tau = y[6 + 2 * n:6 + 3 * n].copy() if tau is None else np.asarray(tau, dtype=float)
        q = np.empty(n)
        R = np.empty((3, n))
        if ik_kernel(self._pa, y[0:3].copy(), q) != OK:
            self.robot.workspace.check(y[0:3])
        R[0], R[1], R[2] = q, np.cos(q), np.sin(q)
        K = np.empty(self._m)
        st = elastic_delta_derivative(self._pa, self._e, y, tau, R, K, 0, leg_scratch(n))
        if st != OK:
            raise ValueError(f"the elastic plant's dynamics failed at x = {y[0:3]} (status {st})")
        return K

    def energy(self) -> dict[str, float]:
        """[J] the terms of the energy balance (E5) now: kinetic (mechanism, motors), gravity, spring,
        and the work and losses integrated since reset. work - loss - the rest is constant. With play the
        spring term is the dead zone's potential (P3, P5 of plant/play.py). With a plate mount the
        mechanism is the chain, and the plate body's kinetic energy and the mount's potential 1/2 u^T K u
        (S5) are two more terms ("kinetic_plate", "mount"), its gravity in "gravity"."""
        self._elastic_only("energy")
        n, y, tr = self.n_joints, self.y, self.transmission
        x, xd = y[0:3].copy(), y[3:6].copy()
        d = y[6:6 + n] - self._q
        out = {"kinetic_mechanism": float(plant_kinetic_energy_kernel(self._pa, x, xd, np.empty(n))),
               "kinetic_motors": 0.5 * tr.motor_inertia * float(y[6 + n:6 + 2 * n] @ y[6 + n:6 + 2 * n]),
               "gravity": delta_potential_energy(self.robot, x), "spring": self._spring_energy(d),
               "work": float(y[6 + 3 * n]), "loss": float(y[7 + 3 * n])}
        if self._so:
            out.update(ST.energy_terms(self.robot, self._e[self._so:], x, xd, y[8 + 3 * n:14 + 3 * n]))
            out["gravity"] = delta_potential_energy(self.arm_robot, x) + out.pop("gravity_plate")
        return out


# ---------------------------------------------------------------------------
# Five-bar (PAR2): the plant
# ---------------------------------------------------------------------------


@dataclass
class ElasticPar2Plant(_ElasticPlant):
    """PAR2 with elastic transmissions: torque commands in, quantised encoder angles of the *motors* out
    (the drives and encoders of ``Par2Plant``). ``elastic`` as for ``ElasticDeltaPlant``; a rigid
    setting is a ``Par2Plant`` inside. Not a Par2Plant: the compiled loop
    ``simulation.par2_loop.simulate_par2`` runs it with the elastic kernels. ``passive_friction``: the
    passive joints' friction (plant/passive_friction.py, "The five-bar"; None or all 0: none), its
    dissipation in the state's ``loss``. ``play``: as for ``ElasticDeltaPlant`` (plant/play.py)."""

    robot: Par2
    Ts: float = 0.5e-3
    substeps: int = 4
    actuator: ActuatorParams = field(default_factory=ActuatorParams)
    encoder: EncoderParams = field(default_factory=EncoderParams)
    seed: int = 0
    elastic: ElasticParams = field(default_factory=ElasticParams)
    passive_friction: PassiveFrictionParams | None = None
    play: PlayParams | None = None

    def __post_init__(self):
        self.n_joints = 2
        self.n_dof = 2
        pf = checked(self, self.passive_friction)
        if self._init_transmission(Par2Plant, passive_friction=pf):
            return
        self._e = np.concatenate([self._e, vector_of(pf)])  # + the passive friction, if any, after the drive errors
        self._append_play()
        self._ith = 4
        self._K = np.empty(48)
        self._scratch = (np.empty(12), np.empty(2), np.empty(2), np.empty((5, 2)))
        self._J = np.empty((2, 2))
        self._Jd = np.empty((2, 2))
        self._x = np.empty(2)
        self._xdd = np.empty(2)
        x0 = reference_pose(self.robot)
        _check_rates(self, self.robot, self.transmission, x0)
        self.reset(self.robot.inverse_kinematics(x0))

    def _advance(self, cmd) -> int:
        return elastic_par2_advance(self._pa, self._e, self.y, cmd, self.current_loop_table(), self.Ts / self.substeps,
                                    self.substeps, self._K, *self._scratch)

    def _outputs(self) -> int:
        return elastic_par2_outputs(self._pa, self._e, self.y, self._x, self._xdd, self._K, self._scratch[3], self._J,
                                    self._Jd)

    def reset(self, q0, qd0=None) -> None:
        """Start at the arm angles q0 (velocity qd0, default rest), the drives holding the robot against
        gravity through the springs: theta = q0 + G(q0) / k, theta' = q0'."""
        if self._rigid is not None:
            self._rigid.reset(q0, qd0)
            return
        self._t = 0.0
        self.rng = np.random.default_rng(self.seed)
        y = np.zeros(12)
        y[0:2] = q0
        if qd0 is not None:
            y[2:4] = qd0
        hold = self.robot.gravity_torque(y[0:2])
        y[4:6] = y[0:2] + self._twist_at_rest(hold)
        y[6:8] = y[2:4]
        y[8:10] = hold
        self.y = y
        self.drives = Drives(self.actuator, hold)
        self._status = self._outputs()

    def true_state(self) -> ElasticPlantState:
        if self._rigid is not None:
            return self._rigid_state()
        y = self.y
        return ElasticPlantState(y[0:2].copy(), y[2:4].copy(), y[8:10].copy(), self._x.copy(), self._xdd.copy(),
                                 float(y[10]), None, y[4:6].copy(), y[6:8].copy(), self._scratch[3][E_RTS].copy(),
                                 float(y[11]))

    def state_derivative(self, y=None, tau=None) -> np.ndarray:
        """dy/dt of the elastic state y (default the current one) under applied torques tau (default the
        state's)."""
        self._elastic_only("state_derivative")
        y = np.array(self.y if y is None else y, dtype=float)
        tau = y[8:10].copy() if tau is None else np.asarray(tau, dtype=float)
        K = np.empty(12)
        R = np.empty((5, 2))
        st = elastic_par2_derivative(self._pa, self._e, y, tau, R, K, 0, R)
        if st != OK:
            raise ValueError(f"the elastic plant's dynamics failed at q = {y[0:2]} (status {st})")
        return K

    def energy(self) -> dict[str, float]:
        """[J] the terms of the energy balance (E5), as ``ElasticDeltaPlant.energy``."""
        self._elastic_only("energy")
        y, tr = self.y, self.transmission
        d = y[4:6] - y[0:2]
        return {"kinetic_mechanism": self.arm_robot.kinetic_energy(y[0:2], y[2:4]),
                "kinetic_motors": 0.5 * tr.motor_inertia * float(y[6:8] @ y[6:8]),
                "gravity": par2_potential_energy(self.robot, y[0:2]), "spring": self._spring_energy(d),
                "work": float(y[10]), "loss": float(y[11])}


# ---------------------------------------------------------------------------
# What a scenario may name
# ---------------------------------------------------------------------------


def _build_delta(robot, Ts, nsub, act, enc, seed, params):
    params = params if params is not None else ElasticParams()
    if params.is_rigid:  # the rigid plant itself, which the compiled loop runs
        return DeltaFamilyPlant(robot, Ts, nsub, act, enc, seed)
    return ElasticDeltaPlant(robot, Ts, nsub, act, enc, seed, params)


def _build_par2(robot, Ts, nsub, act, enc, seed, params):
    params = params if params is not None else ElasticParams()
    if params.is_rigid:
        return Par2Plant(robot, Ts, nsub, act, enc, seed)
    return ElasticPar2Plant(robot, Ts, nsub, act, enc, seed, params)


BLOCKS = (
    PlantKind("delta", "elastic", _build_delta, ElasticParams,
              "Delta family with elastic transmissions (motor inertia, torsional spring-damper, encoders on the "
              "motors); rigid = true is the rigid plant"),
    PlantKind("five_bar", "elastic", _build_par2, ElasticParams,
              "five-bar with elastic transmissions (motor inertia, torsional spring-damper, encoders on the "
              "motors); rigid = true is the rigid plant"),
)
"""What a scenario may name here (see pkmlab.blocks)."""

__all__ = ["ElasticParams", "Transmission", "TransmissionParts", "StiffnessBudget", "ElasticDeltaPlant",
           "ElasticPar2Plant", "ElasticPlantState", "R4_PARTS", "PAR2_PARTS", "DELTA_PARTS", "PARTS_RANGE",
           "nominal_parts", "transmission_stiffness", "rod_axial_stiffness", "reference_pose", "arm_side_robot",
           "elastic_delta_derivative", "elastic_delta_advance", "elastic_delta_outputs", "elastic_par2_derivative",
           "elastic_par2_advance", "elastic_par2_outputs", "delta_potential_energy", "par2_potential_energy",
           "NOMINAL_DAMPING_RATIO", "tube_area", "tube_second_moment", "tube_polar_moment"]
