"""Injected faults in the compiled loops (plant/faults.py, plant/fault_kernels.py): a FaultyPlant around
pkmlab's own plants runs compiled, and its run is the Python loop's bit for bit (every Log field, the
internals, the supervisor's stop, the saturation flag) with the same ``events``, for every fault kind,
on PAR2 and R4, rigid and elastic; several kinds at once, a fault from period 0 and one past the run's
end; the built-in fault scenarios run compiled with the metrics of the Python loop."""

import dataclasses
import math

import numpy as np
import pytest

from pkmlab.control.supervisor import Supervisor, SupervisorLimits
from pkmlab.plant import elastic as E
from pkmlab.plant.faults import FaultParams, FaultyPlant
from pkmlab.scenarios import Scenario
from pkmlab.simulation.closed_loop import Log, simulate
from pkmlab.simulation.delta_loop import simulate_delta
from pkmlab.simulation.dispatch import compiled_loop_for
from pkmlab.simulation.par2_loop import simulate_par2
from pkmlab.studies import pipeline as P
from pkmlab.trajectories.reference import Reference

REF_FIELDS = ("t", "x", "xd", "xdd", "q", "qd", "qdd")


def _same_value(a, b) -> bool:
    """Equal, NaN equal to NaN, through dicts, lists and arrays."""
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same_value(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return isinstance(b, (list, tuple)) and len(a) == len(b) and all(map(_same_value, a, b))
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True)
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return type(a) is type(b) and a == b


def _assert_same_log(a: Log, b: Log):
    for f in dataclasses.fields(Log):
        x, y = getattr(a, f.name), getattr(b, f.name)
        assert _same_value(x, y), f.name


@pytest.fixture(scope="module")
def built():
    cache = {}

    def get(name, rigid, *sets):
        key = (name, rigid, sets)
        if key not in cache:
            sc = Scenario.builtin(name)
            if rigid:
                sc = P.rigid_twin(sc)
            cache[key] = P.build(sc.override(list(sets)) if sets else sc)
        return cache[key]

    return get


def _both(b, ctl, faults, N, seed=3, make=None, supervisor=None):
    """(Python loop's log, its FaultyPlant, compiled loop's log, its FaultyPlant) over the first N periods;
    the plant the scenario's, or ``make(b)``; the supervisor the scenario's, or ``supervisor(b)``."""
    rc = next(c for c in b.resolved.controllers if c.name == ctl)
    ref = b.reference()
    ref = Reference(*(getattr(ref, f)[:N] for f in REF_FIELDS))
    out = []
    for compiled in (False, True):
        fp = FaultyPlant((make or P.make_plant)(b), faults, seed)
        obs, ctrl = P.make_observer(b, rc), P.make_controller(b, rc)
        loop = compiled_loop_for(fp, obs, ctrl) if compiled else simulate
        if not compiled and b.family == "delta":
            # simulate starts the plant from q_ref's FK, simulate_delta from x_ref (test_elastic_loops.py: equal to
            # roundoff); from the same start the two are equal bit for bit
            fp.reset = lambda q0, qd0=None, fp=fp: fp.reset_cartesian(ref.x[0], ref.xd[0])
        assert loop in ((simulate_par2, simulate_delta) if compiled else (simulate,))
        out += [loop(fp, obs, ctrl, ref, supervisor=(supervisor or P.make_supervisor)(b)), fp]
    return out


def _check(b, ctl, N, faults, seed=3, make=None, supervisor=None):
    py, fp_py, co, fp_co = _both(b, ctl, faults, N, seed, make, supervisor)
    _assert_same_log(py, co)
    assert fp_co.events == fp_py.events
    assert fp_co.saturated == fp_py.saturated and fp_co.n_steps == fp_py.n_steps
    if any(f.kind == "payload" for f in fp_py.faults):
        assert fp_co.payload_kg == fp_py.payload_kg
    return py, fp_py


PAR2 = ("par2-20g", "pd", 300)
PAR2_DM = ("par2-20g", "dual_mode", 300)
R4 = ("r4-30g", "dual_space_adaptive", 400)
Ts_PAR2, Ts_R4 = 5e-4, 1e-4


def _win(Ts, k0, k1=None):
    return dict(start_s=k0 * Ts, end_s=math.inf if k1 is None else k1 * Ts)


def _one_of_each(Ts, n):
    """One fault of each kind, in windows inside a 300-period run (PAR2's Ts) or a 400-period one."""
    return {
        "encoder_spike": [FaultParams("encoder_spike", **_win(Ts, 100, 220), joint=1, value=2e-3)],
        "encoder_spike_all": [FaultParams("encoder_spike", **_win(Ts, 100, 220), joint=-1, value=-1e-3)],
        "encoder_stale": [FaultParams("encoder_stale", **_win(Ts, 100, 130), joint=0)],
        "encoder_noise": [FaultParams("encoder_noise", **_win(Ts, 100, 220), joint=-1, value=2e-4)],
        "actuator_gain": [FaultParams("actuator_gain", **_win(Ts, 100, 200), joint=n - 1, value=0.5)],
        "actuator_lost": [FaultParams("actuator_gain", **_win(Ts, 100, 200), joint=-1, value=0.0)],
        "delay_spike": [FaultParams("delay_spike", **_win(Ts, 100, 130), value=3)],
        "payload": [FaultParams("payload", **_win(Ts, 150), value=0.3)],
    }


@pytest.mark.parametrize("rigid", [True, False], ids=["rigid", "elastic"])
@pytest.mark.parametrize("kind", list(_one_of_each(1.0, 2)))
def test_par2_each_fault_kind_compiled_is_the_python_loop_bitwise(built, rigid, kind):
    b = built(PAR2[0], rigid)
    _check(b, *PAR2[1:], _one_of_each(Ts_PAR2, 2)[kind])


@pytest.mark.parametrize("rigid", [True, False], ids=["rigid", "elastic"])
@pytest.mark.parametrize("kind", list(_one_of_each(1.0, 4)))
def test_r4_each_fault_kind_compiled_is_the_python_loop_bitwise(built, rigid, kind):
    b = built(R4[0], rigid)
    _check(b, *R4[1:], _one_of_each(Ts_R4, 4)[kind])


def _combination(Ts, n):
    """Several kinds at once: from period 0 (a lost encoder, a delay spike, a payload at the reset),
    overlapping on one joint (a spike and a noise burst, a gain under a delay spike, a noise burst on a
    lost encoder), two noise bursts at once (their draws interleaved), a second payload change, a noise
    burst and a gain past the run's end (no end), a spike shorter than a period off the grid."""
    return [FaultParams("encoder_stale", **_win(Ts, 0, 40), joint=n - 1),
            FaultParams("delay_spike", **_win(Ts, 0, 12), value=5),
            FaultParams("payload", **_win(Ts, 0), value=0.1),
            FaultParams("encoder_spike", **_win(Ts, 60, 160), joint=0, value=1e-3),
            FaultParams("encoder_noise", start_s=80 * Ts, joint=0, value=1e-4),
            FaultParams("actuator_gain", **_win(Ts, 100, 140), joint=0, value=0.7),
            FaultParams("delay_spike", **_win(Ts, 120, 124), value=64),
            FaultParams("payload", **_win(Ts, 170), value=0.0),
            FaultParams("actuator_gain", start_s=250 * Ts, joint=-1, value=0.9),
            FaultParams("encoder_spike", start_s=1e-4 + 90 * Ts, end_s=2e-4 + 90 * Ts, joint=n - 1, value=3e-3),
            FaultParams("encoder_noise", **_win(Ts, 100, 200), joint=n - 1, value=3e-4),  # draws interleaved
            FaultParams("encoder_stale", **_win(Ts, 150, 170), joint=n - 1)]  # the noise added to the frozen reading


@pytest.mark.parametrize("rigid", [True, False], ids=["rigid", "elastic"])
@pytest.mark.parametrize("case", ["par2", "par2_dual_mode", "r4"])
def test_several_fault_kinds_at_once_from_period_0_and_past_the_end(built, rigid, case):
    name, ctl, N = {"par2": PAR2, "par2_dual_mode": PAR2_DM, "r4": R4}[case]
    b = built(name, rigid)
    n = b.model.n_joints
    py, fp = _check(b, ctl, N, _combination(b.Ts, n))
    assert py.ok
    burst = [e["what"] for e in fp.events if e["fault"] == "encoder_noise" and e["joint"] == 0]
    assert burst == ["started"]  # on past the run's end
    assert fp.events[0]["fault"] == "payload" and fp.events[0]["time_s"] == 0.0


@pytest.mark.parametrize("delay", [0, 2])
def test_the_drives_delay_sets_when_an_actuator_fault_acts_and_is_recorded(built, delay):
    b = built("par2-20g", True, f"plant.actuator.delay_samples={delay}", "plant.encoder.noise_counts=0.5")
    faults = [FaultParams("delay_spike", **_win(Ts_PAR2, 1, 30), value=4),
              FaultParams("actuator_gain", **_win(Ts_PAR2, 0, 1), joint=0, value=0.2),  # within the delay: never
              FaultParams("actuator_gain", **_win(Ts_PAR2, 40, 80), joint=1, value=0.3),
              FaultParams("encoder_noise", **_win(Ts_PAR2, 0, 50), joint=1, value=1e-4)]  # and the encoders' own
    _, fp = _check(b, "pd", 120, faults)
    gains = [e for e in fp.events if e["fault"] == "actuator_gain"]
    assert len(gains) == (4 if delay == 0 else 2)


def test_a_stop_caused_by_a_fault_is_the_same_record(built):
    b = built("par2-20g", True)
    faults = [FaultParams("encoder_spike", **_win(Ts_PAR2, 50, 60), joint=0, value=0.5),  # beyond the tracking limit
              FaultParams("actuator_gain", **_win(Ts_PAR2, 52, 70), joint=1, value=0.5)]
    py, fp = _check(b, "pd", 300, faults)
    assert py.estop is not None and py.n_steps < 300
    assert [e["what"] for e in fp.events] == ["started", "started", "ended", "ended"]


@pytest.mark.parametrize("name, ctl", [PAR2[:2], R4[:2]], ids=["par2", "r4"])
def test_a_plant_failure_after_a_fault_ends_both_runs_alike(built, name, ctl):
    """Lost drives under a 200 kg payload and a supervisor with only the torque limit: the plant fails
    (non-finite state, or out of the workspace) in a step, which the events and n_steps count."""
    b = built(name, True)
    faults = [FaultParams("actuator_gain", **_win(b.Ts, 40), joint=-1, value=0.0),
              FaultParams("payload", **_win(b.Ts, 50), value=200.0)]

    def permissive(b):
        lim = SupervisorLimits(torque_limit=b.resolved.actuator.torque_limit, joint_limits=(-100.0, 100.0))
        return Supervisor(lim, b.model.n_joints, b.Ts)

    py, fp = _check(b, ctl, 3000, faults, supervisor=permissive)
    assert py.result.startswith("plant") or "then plant" in py.result
    assert fp.n_steps == py.n_steps  # the last period was stepped (and failed)


def test_a_fault_after_the_run_leaves_no_event(built):
    b = built(*R4[:1], True)
    late = [FaultParams("encoder_spike", 10.0, 11.0, 0, 1.0), FaultParams("actuator_gain", 10.0, value=0.0, joint=1),
            FaultParams("delay_spike", 10.0, value=3), FaultParams("payload", 10.0, value=1.0)]
    py, fp = _check(b, *R4[1:], late)
    assert fp.events == [] and py.ok


def _close(a, b, rel=1e-6) -> bool:
    """Equal, numbers within ``rel`` (NaN equal to NaN), through dicts and lists."""
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_close(a[k], b[k], rel) for k in a)
    if isinstance(a, (list, tuple)):
        return isinstance(b, (list, tuple)) and len(a) == len(b) and all(_close(x, y, rel) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, (int, float)):
        return (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b, rel=rel, abs=1e-12)
    return a == b


@pytest.mark.parametrize("name, sets", [
    ("r4-encoder-fault", ("controllers.dual_space_ff.gains.k_ffc=0.7",)),
    ("r4-payload-drop", ("trajectory.cycles=1", "plant.faults[0].start_s=0.5138",
                         "controllers.dual_space_ff.gains.k_ffc=0.756")),
    ("par2-actuator-fault", ("trajectory.cycles=2",)),
])
def test_the_builtin_fault_scenarios_run_compiled_with_the_python_loops_metrics(name, sets, monkeypatch):
    sc = Scenario.builtin(name).override(list(sets))
    b = P.build(sc)
    assert b.resolved.faults
    for rc in b.resolved.controllers:
        fp = P.make_plant(b)
        assert isinstance(fp, FaultyPlant)
        assert compiled_loop_for(fp, P.make_observer(b, rc), P.make_controller(b, rc)) is not None
    compiled = P.run(sc)
    import pkmlab.simulation.dispatch as D

    compiled_for = D.compiled_loop_for
    monkeypatch.setattr(D, "compiled_loop_for",  # the faulty runs in the Python loop, as before
                        lambda plant, *a: None if isinstance(plant, FaultyPlant) else compiled_for(plant, *a))
    python = P.run(sc)
    assert compiled.code == python.code and set(compiled.runs) == set(python.runs)
    for k, run in compiled.runs.items():
        # the Delta loops start from the reference by different routes (see _both): equal to roundoff
        assert _close(run.metrics, python.runs[k].metrics, rel=0 if b.family != "delta" else 1e-6), k
        assert run.log.fault_events == python.runs[k].log.fault_events and run.log.fault_events
        if b.family != "delta":
            _assert_same_log(run.log, python.runs[k].log)
    if b.family == "delta":  # from the compiled loop's start, the Python loop's runs are the compiled ones bit for bit
        ref = b.reference()
        monkeypatch.setattr(FaultyPlant, "reset", lambda self, q0, qd0=None: self.reset_cartesian(ref.x[0], ref.xd[0]))
        same_start = P.run(sc)
        for k, run in compiled.runs.items():
            _assert_same_log(run.log, same_start.runs[k].log)
            assert _same_value(run.metrics, same_start.runs[k].metrics), k


@pytest.mark.parametrize("name, ctl, N", [PAR2, R4], ids=["par2", "r4"])
def test_an_elastic_plant_of_rigid_setting_runs_its_rigid_plant_with_the_faults(built, name, ctl, N):
    """``rigid = true``: the compiled loop integrates the rigid plant inside; the faults (a payload
    change through the elastic plant's set_payload) are the Python loop's."""
    b = built(name, True)
    cls = E.ElasticPar2Plant if b.family == "five_bar" else E.ElasticDeltaPlant
    res = b.resolved

    def make(b):
        plant = cls(b.true_robot, b.Ts, b.scenario.plant.substeps, res.actuator, res.encoder, b.scenario.protocol.seed,
                    E.ElasticParams(rigid=True))
        if res.passive_friction is not None:
            plant = dataclasses.replace(plant, passive_friction=res.passive_friction)
        return plant

    assert make(b)._rigid is not None
    n = b.model.n_joints
    faults = [FaultParams("payload", **_win(b.Ts, 0), value=0.05), FaultParams("payload", **_win(b.Ts, 120), value=0.25),
              FaultParams("encoder_stale", **_win(b.Ts, 50, 90), joint=n - 1),
              FaultParams("actuator_gain", **_win(b.Ts, 60, 100), joint=0, value=0.6)]
    _, fp = _check(b, ctl, N, faults, make=make)
    assert fp.payload_kg == 0.25 and fp.inner.robot.params.payload_mass == 0.25


@pytest.mark.parametrize("rigid", [True, False], ids=["rigid", "elastic"])
def test_a_payload_change_on_a_plate_mount_swaps_the_plate_bodys_mass(built, rigid):
    """With a plate mount the payload is on the plate body: its mass in the plant's extra vector (e) is
    swapped with the robot's vector."""
    b = built("r4-30g", rigid, "plant.structure.damping_ratio=0.03")
    assert P.make_plant(b)._so  # the mount's offset in e
    faults = [FaultParams("payload", **_win(Ts_R4, 100), value=0.3), FaultParams("payload", **_win(Ts_R4, 250), value=0.0),
              FaultParams("encoder_noise", **_win(Ts_R4, 80, 300), joint=2, value=1e-5)]
    _check(b, "dual_space_adaptive", 400, faults)


@pytest.mark.parametrize("name, ctl, N", [PAR2, R4], ids=["par2", "r4"])
def test_a_faulty_plant_run_twice_compiled_gives_the_same_run(built, name, ctl, N):
    """reset restores the payload the plant had and the faults' state (the noise draws start again)."""
    b = built(name, True)
    rc = next(c for c in b.resolved.controllers if c.name == ctl)
    ref = b.reference()
    ref = Reference(*(getattr(ref, f)[:N] for f in REF_FIELDS))
    fp = FaultyPlant(P.make_plant(b), _combination(b.Ts, b.model.n_joints), seed=5)
    logs, events = [], []
    for _ in range(2):
        obs, ctrl = P.make_observer(b, rc), P.make_controller(b, rc)
        logs.append(compiled_loop_for(fp, obs, ctrl)(fp, obs, ctrl, ref, supervisor=P.make_supervisor(b)))
        events.append(list(fp.events))
        assert fp.payload_kg == 0.0  # the last change applied (at period 170)
    _assert_same_log(*logs)
    assert events[0] == events[1] and events[0]
