"""The MuJoCo plant (issue 20): a scenario's robot integrated by MuJoCo instead of pkmlab's kernels, with
pkmlab's drives, encoders and faults around it (``[plant] model = "mujoco"``; docs/mujoco.md).

The mechanism is the exported MJCF (``interop.mjcf``): the Delta family's thin-rod forearms, PAR2's lumped
model (its links carrying ``SIM_LINK_MASS_RATIO`` of the rods' mass, which MuJoCo's soft closures need), and
unless ``[plant.params] rigid = true`` the elastic transmissions (a rotor, a twist hinge with k and c; the
``[plant.params]`` are those of ``model = "elastic"``, ``ElasticParams``). MuJoCo integrates it with its RK4
at a step of at most ``interop.mjcf.TIMESTEP`` (``max(plant.substeps, ceil(Ts / TIMESTEP))`` steps a
period), its loops closed by stiff soft constraints.

What pkmlab's own code does around it, reused as is: the drives' saturation and delay (``Drives``), the
first-order current loop (its closed form averaged over each MuJoCo step: the step holds the torque), the
drive errors (torque-constant error, cogging: ``drive_torque`` at the motor angle), the encoders
(``read_encoders``, on the motor joints) and the faults (``FaultyPlant`` wraps this plant like any other).
The joints' friction: f_v as MuJoCo's joint damping on the motor joints, f_d tanh(v / v_s) as a joint
torque held over each step. The passive joints' friction of the Delta family (``[plant.passive_friction]``):
pkmlab's generalised force on the plate coordinates (``passive_friction_force``, the same virtual power
as its joint torques) applied to the plate's slides, held over each step. Not modelled (refused by the
scenario's checks): the five-bar's passive friction, play and the plate mount. The run's loop-closure drift
(``closure_drift``) and energy balance (``energy``) are kept.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from ..blocks import PlantKind
from ..errors import ConfigError
from ..robots.delta_family import DeltaFamily
from .base import PLANT_LEFT_WORKSPACE, PLANT_NONFINITE, PLANT_OK
from .delta_plant import DrivenPlant, delta_hold_torque, r4_actuator, r4_encoder
from .drive_errors import drive_torque, pack
from .elastic import ElasticPlantState
from .elastic_params import ElasticParams
from .elastic_parts import reference_pose
from .hardware import ActuatorParams, Drives, EncoderParams, check_timing, read_encoders
from .passive_friction import PassiveFrictionParams, checked, passive_friction_force_kernel

CLOSURE_LIMIT = 1e-4
"""[m] a loop-closure residual above this stops the run (PLANT_LEFT_WORKSPACE): the soft constraints gave way
(a singular pose or a step too long); the runs here stay below 1e-9 m."""


@dataclass
class MujocoPlant(DrivenPlant):
    """A Delta-family robot or PAR2 on MuJoCo: torque commands in, encoder angles of the motors out (the
    Plant protocol, like ``ElasticDeltaPlant``; the module docstring says what is modelled)."""

    robot: object
    Ts: float = 1e-4
    substeps: int = 4
    actuator: ActuatorParams = field(default_factory=r4_actuator)
    encoder: EncoderParams = field(default_factory=r4_encoder)
    seed: int = 0
    elastic: ElasticParams = field(default_factory=ElasticParams)
    passive_friction: PassiveFrictionParams | None = None

    def __post_init__(self):
        import mujoco  # only this plant needs it

        from ..interop.mjcf import SIM_LINK_MASS_RATIO, TIMESTEP, mjcf
        from ..interop.mjstate import Layout

        check_timing(self.Ts, self.substeps)
        self._mj = mujoco
        self._delta = isinstance(self.robot, DeltaFamily)
        self.n_joints = self.robot.n_joints if self._delta else 2
        self.n_dof = 3 if self._delta else 2
        pf = checked(self, self.passive_friction)
        self._pf = pf if pf is not None and pf.active else None
        if self._pf is not None and not self._delta:
            raise ConfigError("MujocoPlant.passive_friction: not available on the five-bar's MuJoCo plant (the "
                              "Delta family's only)")
        if self._pf is not None:  # ``passive_friction_force``'s kernel with its vector and scratch, once
            from ..robots.delta_family import leg_scratch

            self._pf_vector = self._pf.vector()
            self._pf_scratch = (np.empty(6), leg_scratch(self.n_joints), np.empty(3))
        self.transmission = None if self.elastic.is_rigid else self.elastic.check_against(self.robot)
        self.fidelity = "elastic" if self.transmission is not None else ("rods" if self._delta else "lumped")
        self.steps = max(int(self.substeps), math.ceil(self.Ts / TIMESTEP - 1e-9))
        self.x_ref = reference_pose(self.robot)
        xml = mjcf(self.robot, self.fidelity, transmission=self.transmission, coulomb="none",
                   torque_limit=self.actuator.torque_limit, x_ref=self.x_ref, timestep=self.Ts / self.steps,
                   link_mass_ratio=SIM_LINK_MASS_RATIO)
        self.model = mujoco.MjModel.from_xml_string(xml)
        self.model.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY
        self.data = mujoco.MjData(self.model)
        self.layout = Layout.of(self.model, self.robot, self.x_ref)
        self._e = pack(self.actuator.drive_errors, self.n_joints)
        self._errors = bool(self._e[0] != 0.0 or self._e[1] != 0.0)
        self._plate_id = self.layout.plate_body
        self._q_meas = np.empty(self.n_joints)
        self.reset_cartesian(self.x_ref)

    # -- state -----------------------------------------------------------------------------------
    def reset_cartesian(self, x0, xd0=None) -> None:
        """Start at plate position x0 [m] (PAR2: (x, z)), velocity xd0 (default rest), the drives holding
        the robot still (``delta_hold_torque``; PAR2 its gravity torque), the springs (elastic) carrying it."""
        from ..interop.mjstate import set_state

        x0 = np.asarray(x0, float)
        xd0 = np.zeros_like(x0) if xd0 is None else np.asarray(xd0, float)
        q = self.robot.inverse_kinematics(x0)
        if self._delta:
            qd = self.robot.inverse_jacobian(x0) @ xd0
            hold = np.empty(self.n_joints)
            delta_hold_torque(self.robot.p, x0.copy(), hold)
        else:
            qd = np.linalg.solve(self.robot.jacobian(q), xd0)
            hold = self.robot.gravity_torque(q)
        theta = q if self.transmission is None else q + hold / self.transmission.stiffness
        self._mj.mj_resetData(self.model, self.data)
        set_state(self.layout, self.data, x0, xd0, q, qd, theta, qd)
        self.t = 0.0
        self.rng = np.random.default_rng(self.seed)
        self.tau = hold.copy()
        self.drives = Drives(self.actuator, hold)
        self.work = 0.0
        self.loss = 0.0
        self.closure_drift = 0.0
        self.status = PLANT_OK
        self._mj.mj_forward(self.model, self.data)
        self._energy0 = float(self.data.energy[0] + self.data.energy[1])

    def reset(self, q0, qd0=None) -> None:
        """Plant Protocol: start at the arm angles q0 [rad] (FK) with velocities qd0."""
        q0 = np.asarray(q0, float)
        x0 = self.robot.forward_kinematics(q0)
        if qd0 is None:
            xd0 = None
        elif self._delta:
            xd0 = np.linalg.lstsq(self.robot.inverse_jacobian(x0), qd0, rcond=None)[0]
        else:
            xd0 = self.robot.jacobian(q0) @ np.asarray(qd0, float)
        self.reset_cartesian(x0, xd0)

    def measure(self) -> np.ndarray:
        """The encoders on the motor joints (``read_encoders``)."""
        return read_encoders(self.encoder, self.data.qpos[self.layout.motor_q], self.rng, self._q_meas)

    def step(self, u) -> int:
        """One control period: the drives' command, then ``steps`` MuJoCo steps with the current loop's
        mean torque over each, the drive errors at the motor angle and f_d tanh(v / v_s) held."""
        mj, m, d, lay = self._mj, self.model, self.data, self.layout
        cmd = self.drives.command(u)
        tc = self.actuator.current_loop_time_constant
        dt = self.Ts / self.steps
        pr = self.robot.params
        fd, vs = pr.dry_friction, pr.dry_friction_velocity
        tau0 = self.tau
        n = self.n_joints
        for s in range(self.steps):
            if tc > 0.0:  # tau(t) = u + (tau0 - u) exp(-t / tc): its mean over [s dt, (s + 1) dt]
                f0, f1 = math.exp(-s * dt / tc), math.exp(-(s + 1) * dt / tc)
                tau = cmd + (tau0 - cmd) * (tc / dt) * (f0 - f1)
                tau_end = cmd + (tau0 - cmd) * f1
            else:
                tau = tau_end = cmd
            th = d.qpos[lay.motor_q]
            v = d.qvel[lay.motor_v]
            tm = np.array([drive_torque(self._e, 0, n, i, tau[i], th[i]) for i in range(n)]) if self._errors else tau
            fr = fd * np.tanh(v / vs)
            d.qfrc_applied[lay.motor_v] = -fr
            lp = 0.0
            if self._pf is not None:  # the passive joints' friction on the plate coordinates, held over the step
                sv, W, Q = self._pf_scratch
                sv[0:3] = d.qpos[lay.plate_q]
                sv[3:6] = d.qvel[lay.plate_v]
                lp = -passive_friction_force_kernel(self.robot.p, self._pf_vector, sv, W, Q)
                d.qfrc_applied[lay.plate_v] = Q
            d.ctrl[:] = tm
            p0 = float(tm @ v)
            l0 = float(fr @ v) - float(d.qfrc_damper @ d.qvel) + lp
            mj.mj_step(m, d)
            mj.mj_forward(m, d)  # the step's end (its outputs, the trapezoid's second point)
            v1 = d.qvel[lay.motor_v]
            self.work += 0.5 * dt * (p0 + float(tm @ v1))
            l1 = -float(d.qfrc_applied[lay.plate_v] @ d.qvel[lay.plate_v]) if self._pf is not None else 0.0
            self.loss += 0.5 * dt * (l0 + float(fr @ v1) - float(d.qfrc_damper @ d.qvel) + l1)
        self.tau = tau_end
        self.t += self.Ts
        self.status = self._check()
        return self.status

    def _check(self) -> int:
        from ..interop.mjstate import closure_residuals

        if not (np.all(np.isfinite(self.data.qpos)) and np.all(np.isfinite(self.data.qvel))):
            return PLANT_NONFINITE
        g = closure_residuals(self.data, self.layout)
        self.closure_drift = max(self.closure_drift, float(np.max(np.abs(g))))
        return PLANT_OK if self.closure_drift <= CLOSURE_LIMIT else PLANT_LEFT_WORKSPACE

    def _arms(self):
        """(q, q', q'') of the arms [rad, rad/s, rad/s^2]: the motor joints, plus the twist (elastic)."""
        d, lay = self.data, self.layout
        q, qd, qdd = d.qpos[lay.motor_q].copy(), d.qvel[lay.motor_v].copy(), d.qacc[lay.motor_v].copy()
        if lay.elastic:
            q += d.qpos[lay.twist_q]
            qd += d.qvel[lay.twist_v]
            qdd += d.qacc[lay.twist_v]
        return q, qd, qdd

    def true_state(self) -> ElasticPlantState:
        """The arms' q, q', the applied torques, the plate x (PAR2: (x, z)), x'', the work, and the motor side
        (theta, theta', the springs' torque k (theta - q) + c (theta' - q'), the losses)."""
        d, lay = self.data, self.layout
        q, qd, _ = self._arms()
        x = d.qpos[lay.plate_q].copy()
        xd = d.qvel[lay.plate_v].copy()
        xdd = d.qacc[lay.plate_v].copy()
        th, thd = d.qpos[lay.motor_q].copy(), d.qvel[lay.motor_v].copy()
        if self.transmission is not None:
            ts = self.transmission.stiffness * (th - q) + self.transmission.damping * (thd - qd)
        else:
            ts = self.tau.copy()
        return ElasticPlantState(q, qd, self.tau.copy(), x, xdd, float(self.work), xd if self._delta else None, th,
                                 thd, ts, float(self.loss))

    @property
    def plate_velocity(self) -> np.ndarray:
        return self.data.qvel[self.layout.plate_v].copy()

    def energy(self) -> dict[str, float]:
        """[J] MuJoCo's kinetic and potential (gravity, springs) energy now, the motors' work and the joints'
        losses since reset (damping and friction), and the balance's residual work - loss - (E - E_0)."""
        d = self.data
        E = float(d.energy[0] + d.energy[1])
        return {"kinetic": float(d.energy[1]), "potential": float(d.energy[0]), "work": float(self.work),
                "loss": float(self.loss), "residual": float(self.work - self.loss - (E - self._energy0))}

    def run_checks(self) -> dict:
        """What a run reports of MuJoCo's integration (the run's metrics, "plant_checks"): the largest
        loop-closure residual [m] since reset and the energy balance's terms [J] (``energy``), its residual
        relative to the motors' work."""
        e = self.energy()
        return {"engine": f"MuJoCo {self._mj.__version__}", "steps_per_period": int(self.steps),
                "closure_drift_m": float(self.closure_drift), "energy_j": e,
                "energy_residual_rel": abs(e["residual"]) / max(abs(e["work"]), 1e-300)}

    def set_payload(self, kg: float) -> None:
        """From now on the plate carries ``kg`` [kg] (a payload fault): the plate body's mass changes, the
        state goes on."""
        if not (isinstance(kg, (int, float)) and math.isfinite(kg) and kg >= 0.0):
            raise ConfigError(f"payload: expected a finite mass >= 0 kg, got {kg!r}")
        dm = float(kg) - self.robot.params.payload_mass
        self.model.body_mass[self._plate_id] += dm
        self.model.body_subtreemass[self._plate_id] += dm  # the plate has no children; the world holds them all
        self.model.body_subtreemass[0] += dm
        self.robot = dataclasses.replace(self.robot, params=self.robot.params.replace(payload_mass=float(kg)))
        self._mj.mj_forward(self.model, self.data)


def _build(robot, Ts, nsub, act, enc, seed, params):  # [plant.passive_friction]: pipeline.make_plant replaces it
    return MujocoPlant(robot, Ts, nsub, act, enc, seed, params if params is not None else ElasticParams())


BLOCKS = (
    PlantKind("delta", "mujoco", _build, ElasticParams,
              "the Delta family on MuJoCo (thin-rod forearms, elastic transmissions unless rigid = true), pkmlab's "
              "drives, encoders and faults around it"),
    PlantKind("five_bar", "mujoco", _build, ElasticParams,
              "the five-bar on MuJoCo (lumped rods, elastic transmissions unless rigid = true), pkmlab's drives, "
              "encoders and faults around it"),
)
"""What a scenario may name here (see pkmlab.blocks)."""

__all__ = ["MujocoPlant", "CLOSURE_LIMIT"]
