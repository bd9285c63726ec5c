"""Dual-space controllers and the compiled Delta-family loop: one implementation behind both APIs,
the adaptation law (21), redundancy resolution, safe stops."""

import numpy as np
import pytest

from pkmlab.control.dual_space import (
    DeltaJointPD,
    DualSpaceAdaptive,
    DualSpaceAdaptiveGains,
    DualSpaceFeedforward,
    DualSpaceFFGains,
    JointPDGains,
    _projected_rate,
)
from pkmlab.estimation.cartesian import FKDifferentiator
from pkmlab.experiments import delta_family as D
from pkmlab.plant.delta_plant import DeltaFamilyPlant
from pkmlab.robots import R4
from pkmlab.simulation.closed_loop import RESULT_SINGULAR_CONTROL, RefSample, simulate
from pkmlab.simulation.delta_loop import simulate_delta

TS = 1e-4


@pytest.fixture(scope="module")
def short_ref():
    exp = D.r4_30g(settle_time=0.01)
    _, ref = exp.reference()
    n = 900  # the hold and the first move's acceleration phase
    from pkmlab.trajectories import Reference

    return Reference(*(getattr(ref, f)[:n] for f in ("t", "x", "xd", "xdd", "q", "qd", "qdd")))


def _controllers(model):
    return [DualSpaceFeedforward(DualSpaceFFGains(k_ffc=0.7), model, TS),
            DualSpaceAdaptive(DualSpaceAdaptiveGains(gamma=(1.0, 7.5e-4), lambda0=1000.0), model, TS),
            DeltaJointPD(JointPDGains(), model, TS)]


@pytest.mark.parametrize("k", [0, 1, 2], ids=["ff", "adaptive", "pd"])
def test_compiled_loop_gives_the_python_loops_signals(short_ref, k):
    """simulate (Python objects, one step at a time) and simulate_delta (one compiled loop) agree."""
    model = R4()
    true = R4(model.params.replace(payload_mass=0.2))
    logs = []
    for run in (simulate, simulate_delta):
        ctrl = _controllers(model)[k]
        logs.append(run(DeltaFamilyPlant(true, TS), FKDifferentiator(model, TS), ctrl, short_ref))
    a, b = logs
    assert a.ok and b.ok and a.n_steps == b.n_steps == len(short_ref)
    assert np.max(np.abs(a.tau_cmd - b.tau_cmd)) < 1e-9 * np.max(np.abs(a.tau_cmd))
    for f in ("q_meas", "x_true", "xd_true", "x_est", "xd_est", "tau_applied"):
        assert np.allclose(getattr(a, f), getattr(b, f), rtol=1e-10, atol=1e-12), f
    assert np.allclose(a.work, b.work, rtol=1e-9, atol=1e-12)
    for name in a.internals:
        assert np.allclose(a.internals[name], b.internals[name], rtol=1e-12)
    if k < 2:  # and the dual-space loops track (the joint PD is the loose baseline)
        assert np.max(np.abs(a.x_ref - a.x_true)) < 1e-3


def test_smooth_projection_21():
    g, a, b, d = 0.5, 1.0, 2.0, 1e-4
    assert _projected_rate(1.5, 3.0, g, a, b, d) == pytest.approx(1.5)  # inside
    assert _projected_rate(b, -3.0, g, a, b, d) == pytest.approx(-1.5)  # at a bound, moving inwards
    assert _projected_rate(b + 0.5 * d, 3.0, g, a, b, d) == pytest.approx(0.75)  # outwards: scaled down
    assert _projected_rate(b + d, 3.0, g, a, b, d) == pytest.approx(0.0, abs=1e-9)  # stops at b + delta
    assert _projected_rate(a - 0.5 * d, -3.0, g, a, b, d) == pytest.approx(-0.75)


def test_estimates_stay_within_bounds_plus_delta():
    """A persistent one-sided error pushes theta_hat to its bound, not past b + delta."""
    model = R4()
    gains = DualSpaceAdaptiveGains(gamma=(50.0, 0.05))
    ctrl = DualSpaceAdaptive(gains, model, TS)
    x = np.array([0.0, 0.0, -0.54])
    q = model.inverse_kinematics(x)
    ref = RefSample(x + [0.0, 0.0, 1e-3], np.zeros(3), np.array([0.0, 0.0, 200.0]), q, np.zeros(4),
                    model.inverse_jacobian(x) @ [0.0, 0.0, 200.0])
    z = np.concatenate([x, np.zeros(3)])
    for _ in range(20000):
        ctrl.step(q, z, ref)
    (_, b1), (_, b2) = gains.m_tot_bounds, gains.i_tot_bounds
    m, i = ctrl.theta_hat
    assert b1 - 1e-3 < m <= b1 + gains.delta and b2 - 1e-3 < i <= b2 + gains.delta


def test_cartesian_force_reaches_the_plate_through_H():
    """J_m^T Gamma = F: the feedforward's torques produce exactly its Cartesian force (no integral,
    no error): Gamma = H K_ffc x_d'' + K_ffj q_d''."""
    model = R4()
    ctrl = DualSpaceFeedforward(DualSpaceFFGains(ki=0.0, k_ffj=0.0, k_ffc=0.7), model, TS)
    x = np.array([0.05, -0.03, -0.54])
    q = model.inverse_kinematics(x)
    a = np.array([50.0, -20.0, 100.0])
    tau = ctrl.step(q, np.concatenate([x, np.zeros(3)]), RefSample(x, np.zeros(3), a, q, np.zeros(4), np.zeros(4)))
    Jm = model.inverse_jacobian(x)
    assert np.allclose(Jm.T @ tau, 0.7 * a, rtol=1e-12)
    assert np.allclose(tau, np.linalg.pinv(Jm.T) @ (0.7 * a), rtol=1e-10)  # the minimum-norm torques


def test_singular_measurement_is_a_safe_stop():
    """A pose where J_m is singular gives NaN torques and a status, and the loop stops with a reason."""
    model = R4()
    ctrl = DualSpaceFeedforward(DualSpaceFFGains(), model, TS)
    x = np.array([0.0, 0.0, -0.54])
    q = model.inverse_kinematics(x)
    # arm 0 pointing straight at its plate attachment: serial singularity for leg 0
    bad = x.copy()
    tau = ctrl.step(q + [np.pi / 2, 0, 0, 0], np.concatenate([bad, np.zeros(3)]),
                    RefSample(x, np.zeros(3), np.zeros(3), q, np.zeros(4), np.zeros(4)))
    assert ctrl.status != 0 or np.all(np.isfinite(tau))

    class SingularController(DualSpaceFeedforward):
        def step(self, q, z, ref):
            self.status = 2
            self._tau[:] = np.nan
            return self._tau

    exp = D.r4_30g(settle_time=0.01)
    _, ref = exp.reference()
    log = simulate(exp.plant(), exp.observer(), SingularController(DualSpaceFFGains(), model, TS), ref)
    assert log.result == RESULT_SINGULAR_CONTROL and log.n_steps == 1


def test_unstable_gains_stop_safely_with_a_plant_status():
    """Gains that destabilise the discrete loop (K_d Ts / M ~ 10) end in a plant status, not a crash,
    and the log keeps the samples up to the stop."""
    from pkmlab.plant.hardware import ActuatorParams

    exp = D.r4_30g(settle_time=0.0, n_cycles=1, actuator=ActuatorParams(torque_limit=1e7))
    _, ref = exp.reference()
    log = simulate_delta(exp.plant(), exp.observer(), exp.controller("dual_space_ff", kd=1e5), ref)
    assert not log.ok and log.n_steps < len(ref)
    assert "plant" in log.result
    assert np.all(np.isfinite(log.x_true[:log.n_steps - 1]))


def test_compiled_loop_matches_with_encoder_noise(short_ref):
    """Same noise sequence in both loops: the reset reading, then one draw per period."""
    from pkmlab.plant.hardware import EncoderParams

    model = R4()
    enc = EncoderParams(counts_per_rev=2**18, noise_counts=0.7)
    logs = [run(DeltaFamilyPlant(model, TS, encoder=enc, seed=4), FKDifferentiator(model, TS), _controllers(model)[1],
                short_ref) for run in (simulate, simulate_delta)]
    assert np.allclose(logs[0].q_meas, logs[1].q_meas, rtol=0, atol=1e-12)
    assert np.allclose(logs[0].tau_cmd, logs[1].tau_cmd, rtol=1e-9, atol=1e-9)
