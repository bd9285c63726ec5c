"""Fault injection (pkmlab.plant.faults): FaultyPlant in the Python loop (the compiled loops give the same
runs: tests/test_faults_compiled.py) gives the inner plant's run bit for bit without faults; each fault
does what it says on the faulted joint, in its window only, and is recorded in ``events``; a payload
change reaches the true robot; FaultParams are checked.

The faults' effects are checked on the built-in scenarios' rigid twins (``pipeline.rigid_twin``; the
fault scenarios are rigid too): there the encoders read the arm angles (the checks compare the faulty
reading with the encoders' reading of q_true; an elastic robot's encoders read the motors) and the plate's
acceleration is the rigid robot's (the payload drop's check)."""

import math

import numpy as np
import pytest

from pkmlab.errors import ConfigError
from pkmlab.studies import pipeline as P
from pkmlab.plant.delta_plant import delta_hold_torque, plant_acceleration
from pkmlab.plant.faults import FaultParams, FaultyPlant, grid_window
from pkmlab.plant.hardware import quantize
from pkmlab.scenarios import Scenario, ScenarioError
from pkmlab.simulation.closed_loop import simulate
from pkmlab.simulation.dispatch import compiled_loop_for
from pkmlab.trajectories.reference import Reference

FIELDS = ("q_meas", "q_true", "qd_true", "tau_cmd", "tau_applied", "x_true", "xdd_true", "work")
REF_FIELDS = ("t", "x", "xd", "xdd", "q", "qd", "qdd")


def _rigid(name: str) -> Scenario:
    """A built-in scenario on the rigid robot (its rigid twin; the same scenario if it is rigid)."""
    sc = Scenario.builtin(name)
    twin = sc if sc.plant.model == "rigid" else P.rigid_twin(sc)
    assert twin.plant.model == "rigid"
    return twin


@pytest.fixture(scope="module")
def par2():
    return P.build(_rigid("par2-20g"))


@pytest.fixture(scope="module")
def r4_payload():
    # without the cogging and the passive joints' friction: the payload test checks the plant against the
    # rigid robot's own acceleration (plant_acceleration), which has neither
    return P.build(_rigid("r4-20g-payload").override(["plant.passive_friction={}", "plant.actuator.drive_errors={}"]))


def _run(b, ctl, plant, N):
    rc = next(c for c in b.resolved.controllers if c.name == ctl)
    ref = b.reference()
    ref = Reference(*(getattr(ref, f)[:N] for f in REF_FIELDS))
    return simulate(plant, P.make_observer(b, rc), P.make_controller(b, rc), ref)


def _same(a, b, upto=None):
    n = a.n_steps if upto is None else upto
    assert upto is not None or a.n_steps == b.n_steps
    for f in FIELDS:
        assert np.array_equal(getattr(a, f)[:n], getattr(b, f)[:n]), f


def _encoder_reading(b, q_true):
    """What the (noise-free) encoders read at the true angles, row by row."""
    out = np.empty_like(q_true)
    z = np.zeros(q_true.shape[1])
    for k in range(q_true.shape[0]):
        quantize(q_true[k], b.resolved.encoder.quantum, z, out[k])
    return out


def _toml_list(tables) -> str:
    """[{...}, ...] as a TOML inline array (for --set)."""
    def val(v):
        return f'"{v}"' if isinstance(v, str) else repr(v)
    return "[" + ", ".join("{" + ", ".join(f"{k} = {val(v)}" for k, v in t.items()) + "}" for t in tables) + "]"


def _ev(t, kind, joint, what, value):
    return {"time_s": t, "fault": kind, "joint": joint, "what": what, "value": value}


@pytest.mark.parametrize("scenario, ctl, N", [("par2-20g", "pd", 300), ("r4-30g", "dual_space_adaptive", 400)])
def test_without_faults_the_wrapped_plant_gives_the_same_run_bitwise(scenario, ctl, N):
    b = P.build(Scenario.builtin(scenario))  # the default plant (elastic): wrapping changes nothing there either
    alone = _run(b, ctl, P.make_plant(b), N)
    rc = next(c for c in b.resolved.controllers if c.name == ctl)
    obs, ctrl = P.make_observer(b, rc), P.make_controller(b, rc)
    # the bare plant and the wrapped one run compiled (tests/test_faults_compiled.py); here, both in simulate
    assert compiled_loop_for(P.make_plant(b), obs, ctrl) is compiled_loop_for(FaultyPlant(P.make_plant(b)), obs, ctrl)
    assert compiled_loop_for(P.make_plant(b), obs, ctrl) is not None
    late = [FaultParams("encoder_spike", 10.0, 11.0, 0, 1.0), FaultParams("actuator_gain", 10.0, value=0.0),
            FaultParams("delay_spike", 10.0, value=3)]  # after the run's end: never active
    for faults in ([], late):
        fp = FaultyPlant(P.make_plant(b), faults)
        log = _run(b, ctl, fp, N)
        assert log.ok and alone.ok
        _same(log, alone)
        assert fp.events == [] and fp.saturated == alone.saturated
        assert fp.n_joints == b.model.n_joints and fp.Ts == b.Ts and fp.t == pytest.approx((N - 1) * b.Ts)


@pytest.mark.parametrize("kind, joint, value", [("encoder_spike", 1, 2e-3), ("encoder_spike", -1, -1e-3),
                                                ("encoder_stale", 0, 0.0), ("encoder_noise", 1, 2e-4)])
def test_an_encoder_fault_changes_the_faulted_joints_reading_in_its_window_only(par2, kind, joint, value):
    N, k0, k1 = 300, 100, 130 if kind == "encoder_stale" else 220  # t = 0.05 .. 0.065 or 0.11 s at Ts = 0.5 ms
    t0, t1 = k0 * par2.Ts, k1 * par2.Ts
    base = _run(par2, "pd", P.make_plant(par2), N)
    fp = FaultyPlant(P.make_plant(par2), [FaultParams(kind, t0, t1, joint, value)], seed=3)
    log = _run(par2, "pd", fp, N)
    assert log.ok
    _same(log, base, upto=k0)  # nothing changes before the fault
    diff = log.q_meas - _encoder_reading(par2, log.q_true)  # the faulty reading minus the encoder's own
    faulted = np.zeros(diff.shape, bool)
    faulted[k0:k1, slice(None) if joint == -1 else joint] = True
    assert np.all(diff[~faulted] == 0.0)  # other joints and outside the window: the encoder's reading
    d = diff[faulted]
    if kind == "encoder_spike":
        assert np.allclose(d, value, rtol=0, atol=1e-12)
    elif kind == "encoder_stale":  # frozen at the last reading before the fault, bit for bit
        assert np.all(log.q_meas[k0:k1, joint] == log.q_meas[k0 - 1, joint])
        assert np.ptp(log.q_true[k0:k1, joint]) > 1e-3  # while the joint moved
    else:
        assert np.all(d != 0.0) and abs(d.mean()) < 0.3 * value
        assert np.std(d) == pytest.approx(value, rel=0.25)  # plus at most a count of quantisation
    assert fp.events == [_ev(t0, kind, joint, "started", value), _ev(t1, kind, joint, "ended", value)]
    assert log.t[k0] == t0 and log.t[k1] == t1


def _drive_filter_check(b, log, gain):
    """The applied torques are the current loop's exact response to the drives' commands:
    tau[k+1] = v + (tau[k] - v) exp(-Ts / tc), v = gain[k] x clip(tau_cmd[k-1]) (one sample of delay)."""
    act = b.resolved.actuator
    f = math.exp(-b.Ts / act.current_loop_time_constant)
    n = log.n_steps
    v = gain[1:n - 1] * np.clip(log.tau_cmd[:n - 2], -act.torque_limit, act.torque_limit)
    expected = v + (log.tau_applied[1:n - 1] - v) * f
    assert np.allclose(log.tau_applied[2:n], expected, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("value", [0.5, 0.0])
def test_a_weak_or_lost_drive_delivers_that_fraction_of_its_torque(par2, value):
    N, k0, k1, j = 300, 100, 160, 1
    fp = FaultyPlant(P.make_plant(par2), [FaultParams("actuator_gain", k0 * par2.Ts, k1 * par2.Ts, j, value)])
    log = _run(par2, "pd", fp, N)
    assert log.ok
    gain = np.ones((N, 2))
    gain[k0:k1, j] = value  # over the periods of the window, at the motor
    _drive_filter_check(par2, log, gain)
    _drive_filter_check(par2, _run(par2, "pd", P.make_plant(par2), N), np.ones((N, 2)))  # the check's own baseline
    assert np.ptp(log.tau_applied[k0 + 20:k1, j]) > 1.0 if value else np.all(np.abs(log.tau_applied[k0 + 20:k1, j])
                                                                              < 1e-9)
    assert np.max(np.abs(log.tau_applied[k0 + 20:k1, 1 - j])) > 10.0  # the other motor drives on
    assert fp.events == [_ev(k0 * par2.Ts, "actuator_gain", j, "started", value),
                         _ev(k1 * par2.Ts, "actuator_gain", j, "ended", value)]


def _spy(plant):
    """Record what the plant's step receives."""
    got, step = [], plant.step

    def spy(u):
        got.append(np.array(u, dtype=float))
        return step(u)

    plant.step = spy
    return got


def test_a_delay_spike_shifts_the_commands_reaching_the_motors(par2):
    N, k0, k1, D = 300, 100, 130, 3
    inner = P.make_plant(par2)
    got = _spy(inner)
    fp = FaultyPlant(inner, [FaultParams("delay_spike", k0 * par2.Ts, k1 * par2.Ts, value=D)])
    log = _run(par2, "pd", fp, N)
    assert log.ok
    got = np.array(got)
    k = np.arange(N - 1)
    src = np.where((k + 1 >= k0) & (k + 1 < k1), k - D, k)  # the command given in period k reaches the motor at k + 1
    assert np.array_equal(got, log.tau_cmd[src])
    assert np.array_equal(log.tau_applied[:k0 + 1], _run(par2, "pd", P.make_plant(par2), N).tau_applied[:k0 + 1])
    assert fp.events == [_ev(k0 * par2.Ts, "delay_spike", -1, "started", D),
                         _ev(k1 * par2.Ts, "delay_spike", -1, "ended", D)]
    # from the start: before any command the motors get the drives' holding torque (here the reset's)
    inner = P.make_plant(par2)
    got = _spy(inner)
    fp = FaultyPlant(inner, [FaultParams("delay_spike", 0.0, 0.004, value=5.0)])  # an integral float is accepted
    log = _run(par2, "pd", fp, 20)
    got = np.array(got)
    # the commands of periods 0..6 reach the motors in periods 1..7 of the window 0..7: those of -5..1
    assert np.array_equal(got[:5], np.tile(log.tau_applied[0], (5, 1)))
    assert np.array_equal(got[5:7], log.tau_cmd[0:2]) and np.array_equal(got[7:], log.tau_cmd[7:19])


def test_a_payload_drop_mid_run_changes_the_true_robots_plate_mass(r4_payload):
    b, N, k0 = r4_payload, 1300, 1000  # drop at 0.1 s, in the 0.3 s hold before the motion
    base_plant = P.make_plant(b)
    base = _run(b, "dual_space_adaptive", base_plant, N)
    fp = FaultyPlant(P.make_plant(b), [FaultParams("payload", 0.1, value=0.0)])
    log = _run(b, "dual_space_adaptive", fp, N)
    assert log.ok
    _same(log, base, upto=k0 + 1)  # the state at t_k0 is the drop's instant: unchanged until then
    assert not np.array_equal(log.xdd_true[k0 + 1], base.xdd_true[k0 + 1])
    assert fp.payload_kg == 0.0 and fp.robot.params.payload_mass == 0.0
    assert b.true_robot.params.payload_mass == pytest.approx(0.2)  # the scenario's robot is not changed
    # the plant integrates the new mass from the drop on: its acceleration is the new robot's
    k = k0 + 1
    for robot, same in ((fp.robot, True), (base_plant.robot, False)):
        a = plant_acceleration(robot, log.x_true[k], log.xd_true[k], log.tau_applied[k])
        assert np.allclose(a, log.xdd_true[k], rtol=0, atol=1e-9) == same
    # 0.2 kg less to hold: J_m^T (hold before - hold after) = 0.2 kg x g, vertical
    x = log.x_true[k].copy()
    before, after = np.empty(4), np.empty(4)
    delta_hold_torque(base_plant.robot.p, x, before)
    delta_hold_torque(fp.robot.p, x, after)
    force = fp.robot.inverse_jacobian(x).T @ (before - after)
    assert np.allclose(force, [0.0, 0.0, 0.2 * b.true_robot.params.gravity], rtol=0, atol=1e-9)
    assert fp.events == [_ev(0.1, "payload", -1, "started", 0.0)]
    again = _run(b, "dual_space_adaptive", fp, N)  # reset restores the payload the plant had
    _same(again, log)
    assert fp.events == [_ev(0.1, "payload", -1, "started", 0.0)]


def test_a_payload_drop_at_the_start_is_the_scenario_without_payload(r4_payload):
    b0 = P.build(_rigid("r4-20g-payload").override(["protocol.payload_kg=0", "plant.passive_friction={}",
                                                    "plant.actuator.drive_errors={}"]))
    fp = FaultyPlant(P.make_plant(r4_payload), [FaultParams("payload", 0.0, value=0.0)])
    _same(_run(r4_payload, "dual_space_adaptive", fp, 300), _run(b0, "dual_space_adaptive", P.make_plant(b0), 300))
    assert fp.events == [_ev(0.0, "payload", -1, "started", 0.0)]


def test_a_payload_pick_on_par2_holds_m_g_more_through_the_jacobian(par2):
    plant = P.make_plant(par2)
    q = par2.reference().q[0]
    plant.reset(q)
    g0 = plant.robot.gravity_torque(q)
    xdd0 = plant.true_state().xdd.copy()
    plant.set_payload(0.3)
    assert plant.payload_kg == 0.3 and par2.true_robot.params.payload_mass == 0.0
    dtau = plant.robot.gravity_torque(q) - g0
    J = plant.robot.jacobian(q)  # x' = J q'; tau = J^T F
    assert np.allclose(np.linalg.solve(J.T, dtau), [0.0, 0.3 * plant.robot.params.gravity], rtol=0, atol=1e-9)
    assert plant.true_state().xdd[1] < xdd0[1] - 0.1  # the drives hold the old mass: the plate starts falling
    plant.reset(q)  # reset keeps the new payload (and holds it)
    assert plant.payload_kg == 0.3 and np.allclose(plant.true_state().tau, g0 + dtau)


def test_events_of_several_faults_in_order(par2):
    Ts = par2.Ts
    faults = [FaultParams("encoder_spike", 0.02, 0.03, 0, 1e-3), FaultParams("actuator_gain", 0.025, 0.06, 1, 0.8),
              {"kind": "encoder_stale", "start_s": 0.04, "end_s": 0.0401, "joint": 1}]  # shorter than a period: one
    fp = FaultyPlant(P.make_plant(par2), faults)
    log = _run(par2, "pd", fp, 200)
    assert log.ok
    assert [(e["time_s"], e["fault"], e["what"]) for e in fp.events] == [
        (40 * Ts, "encoder_spike", "started"), (50 * Ts, "actuator_gain", "started"),
        (60 * Ts, "encoder_spike", "ended"), (80 * Ts, "encoder_stale", "started"),
        (81 * Ts, "encoder_stale", "ended"), (120 * Ts, "actuator_gain", "ended")]
    assert np.array_equal(np.flatnonzero(log.q_meas[:, 1] != _encoder_reading(par2, log.q_true)[:, 1]), [80])


@pytest.mark.parametrize("kw, match", [
    (dict(kind="spike", start_s=0.0), r"FaultParams\.kind: expected one of 'encoder_spike'"),
    (dict(kind="encoder_spike", start_s=math.nan, value=1e-3), r"FaultParams\.start_s: expected a finite value >= 0 s"),
    (dict(kind="encoder_spike", start_s=-0.1, value=1e-3), r"FaultParams\.start_s"),
    (dict(kind="encoder_spike", start_s=math.inf, value=1e-3), r"FaultParams\.start_s.*got inf"),
    (dict(kind="encoder_spike", start_s=0.2, end_s=0.2), r"FaultParams\.end_s: expected a time > start_s = 0\.2 s"),
    (dict(kind="encoder_spike", start_s=0.2, end_s=math.nan), r"FaultParams\.end_s.*got nan"),
    (dict(kind="encoder_spike", start_s=0.0, joint=-2), r"FaultParams\.joint: expected an integer joint index >= 0 \(0-based\), or -1"),
    (dict(kind="encoder_spike", start_s=0.0, joint=1.0), r"FaultParams\.joint"),
    (dict(kind="encoder_spike", start_s=0.0, value=math.inf), r"FaultParams\.value: expected a finite angle \[rad\]"),
    (dict(kind="encoder_stale", start_s=0.0, value=1.0), r"FaultParams\.value: expected 0"),
    (dict(kind="encoder_noise", start_s=0.0, value=-1e-3), r"FaultParams\.value: expected a finite value >= 0 rad"),
    (dict(kind="actuator_gain", start_s=0.0, value=1.5),
     r"FaultParams\.value: expected a finite value in \[0\.0, 1\.0\]"),
    (dict(kind="actuator_gain", start_s=0.0, value=math.nan), r"FaultParams\.value.*got nan"),
    (dict(kind="payload", start_s=0.1, value=-0.2), r"FaultParams\.value: expected a finite value >= 0 kg"),
    (dict(kind="payload", start_s=0.1, end_s=0.2, value=0.0), r"FaultParams\.end_s: expected inf"),
    (dict(kind="payload", start_s=0.1, joint=0, value=0.0), r"FaultParams\.joint: expected -1"),
    (dict(kind="delay_spike", start_s=0.1, value=0), r"FaultParams\.value: expected an integer in \[1, 64\]"),
    (dict(kind="delay_spike", start_s=0.1, value=65), r"FaultParams\.value: expected an integer in \[1, 64\]"),
    (dict(kind="delay_spike", start_s=0.1, value=2.5), r"FaultParams\.value.*got 2\.5"),
    # a value is required where the kind has one: 0 by default would be no spike, a lost drive, a drop
    (dict(kind="encoder_spike", start_s=0.1), r"FaultParams\.value: expected a value for an encoder_spike fault "
     r"\(the angle added to the reading \[rad\]\), got nothing"),
    (dict(kind="encoder_noise", start_s=0.1), r"FaultParams\.value: expected a value for .*standard deviation"),
    (dict(kind="actuator_gain", start_s=0.1, joint=0), r"FaultParams\.value: expected a value for .*fraction of the torque"),
    (dict(kind="payload", start_s=0.1), r"FaultParams\.value: expected a value for .*0 for a drop"),
    (dict(kind="delay_spike", start_s=0.1), r"FaultParams\.value: expected a value for .*1 \.\. 64"),
])
def test_bad_fault_params_are_refused_naming_the_field(kw, match):
    with pytest.raises(ConfigError, match=match):
        FaultParams(**kw)


def test_faults_that_do_not_fit_the_plant_are_refused(par2):
    plant = P.make_plant(par2)
    assert issubclass(ConfigError, ValueError)
    with pytest.raises(ConfigError, match=r"FaultParams\.joint: expected a joint index in \[0, 1\] or -1"):
        FaultyPlant(plant, [FaultParams("encoder_spike", 0.0, joint=2, value=1e-3)])
    with pytest.raises(ConfigError, match=r"FaultParams\.strat_s: expected one of the fields"):
        FaultyPlant(plant, [{"kind": "payload", "strat_s": 0.1}])
    with pytest.raises(ConfigError, match=r"FaultyPlant\.faults: expected a list of FaultParams"):
        FaultyPlant(plant, FaultParams("payload", 0.1, value=0.0))
    with pytest.raises(ConfigError, match=r"FaultyPlant\.seed"):
        FaultyPlant(plant, [], seed=-1)
    with pytest.raises(ConfigError, match=r"FaultParams\.start_s: expected a value \(kind and start_s are required\), "
                       "got nothing"):
        FaultyPlant(plant, [{"kind": "payload"}])


def test_a_lost_encoder_needs_no_value():
    assert FaultParams("encoder_stale", 0.1, joint=0).value == 0.0
    assert FaultParams("encoder_stale", 0.1, joint=0, value=0.0).value == 0.0


@pytest.mark.parametrize("kind, value", [("encoder_spike", 1e-3), ("actuator_gain", 0.0)])
def test_a_fault_shorter_than_a_period_off_the_grid_acts_in_the_period_it_overlaps(par2, kind, value):
    """[40.2 Ts, 40.6 Ts) holds no t_k: it acts in period 40, [40 Ts, 41 Ts) (not in none, not in 41, after
    its end). An encoder fault changes reading 40; a drive fault the torque reaching the motor in period 40."""
    Ts, N = par2.Ts, 120
    f = FaultParams(kind, 40.2 * Ts, 40.6 * Ts, 1, value)
    assert grid_window(f, Ts) == (40, 41)
    base = _run(par2, "pd", P.make_plant(par2), N)
    fp = FaultyPlant(P.make_plant(par2), [f])
    log = _run(par2, "pd", fp, N)
    assert fp.events == [_ev(40 * Ts, kind, 1, "started", value), _ev(41 * Ts, kind, 1, "ended", value)]
    if kind == "encoder_spike":
        diff = log.q_meas - _encoder_reading(par2, log.q_true)
        assert np.flatnonzero(np.any(diff != 0.0, axis=1)).tolist() == [40]
        assert diff[40, 1] == pytest.approx(value, abs=1e-12) and diff[40, 0] == 0.0
    else:  # the drive delivers nothing in period 40: the current loop then relaxes towards 0 over that period
        _same(log, base, upto=41)  # the commands up to period 40 are the same (the fault reaches the motor only)
        d = log.tau_applied[41] - base.tau_applied[41]
        assert abs(d[1]) > 1e-3 and d[0] == 0.0
    # on the grid, the rule is unchanged: t_k in [start_s, end_s)
    assert grid_window(FaultParams(kind, 40 * Ts, 40.6 * Ts, 1, value), Ts) == (40, 41)
    assert grid_window(FaultParams(kind, 40.2 * Ts, 42.6 * Ts, 1, value), Ts) == (41, 43)
    assert grid_window(FaultParams(kind, 40.2 * Ts, 41 * Ts, 1, value), Ts) == (40, 41)  # ends at t_41: holds none


@pytest.mark.parametrize("a, b, refused", [
    (("encoder_spike", 0.02, 0.03, 0, 1e-3), ("encoder_spike", 0.025, 0.04, 0, 2e-3), True),
    (("encoder_spike", 0.02, 0.03, 0, 1e-3), ("encoder_spike", 0.025, 0.04, -1, 2e-3), True),  # -1: every joint
    (("encoder_spike", 0.02, 0.03, 0, 1e-3), ("encoder_spike", 0.025, 0.04, 1, 2e-3), False),  # another joint
    (("encoder_spike", 0.02, 0.03, 0, 1e-3), ("encoder_spike", 0.03, 0.04, 0, 2e-3), False),  # back to back
    (("encoder_spike", 0.02, 0.03, 0, 1e-3), ("encoder_stale", 0.025, 0.04, 0, None), False),  # kinds compose
    (("actuator_gain", 0.02, math.inf, 1, 0.5), ("actuator_gain", 0.3, 0.4, 1, 0.0), True),
    (("delay_spike", 0.02, 0.03, -1, 2), ("delay_spike", 0.029, 0.05, -1, 5), True),
    (("payload", 0.1, math.inf, -1, 0.0), ("payload", 0.2, math.inf, -1, 0.2), False),  # a drop, then a pick
    (("payload", 0.1, math.inf, -1, 0.0), ("payload", 0.1, math.inf, -1, 0.2), True),  # both at once
    # two faults shorter than a period, off the grid, in the same period: both would act in it
    (("encoder_spike", 0.04005, 0.0401, 0, 1e-3), ("encoder_spike", 0.0402, 0.0403, 0, 1e-3), True),
])
def test_overlapping_faults_of_one_kind_on_one_joint_are_refused(par2, a, b, refused):
    fa, fb = FaultParams(*a), FaultParams(*b)
    plant = P.make_plant(par2)
    if not refused:
        FaultyPlant(plant, [fa, fb])
        return
    with pytest.raises(ConfigError, match=rf"FaultyPlant\.faults\[1\]: expected one {fa.kind} fault at a time "
                       r"\(two of a kind .* compose ambiguously.*\), but it overlaps faults\[0\]: "):
        FaultyPlant(plant, [fa, fb])
    # and in a scenario, naming the key
    sc = Scenario.builtin("par2-actuator-fault")
    t = [{k: v for k, v in zip(("kind", "start_s", "end_s", "joint", "value"), f) if v is not None and v != math.inf}
         for f in (a, b)]
    with pytest.raises(ScenarioError, match=r"with --set: plant\.faults\[1\]: expected one "):
        sc.override([f"plant.faults={_toml_list(t)}"])
