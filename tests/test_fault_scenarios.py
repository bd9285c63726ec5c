"""The built-in fault scenarios (issue 10) do what their reports say: a lost encoder at 30 G is
stopped by the supervisor in the period it freezes, within the torque limit, and the plate comes to
rest; after a payload drop the adaptive controller re-converges and the feedforward does not; a
drive at half torque degrades PAR2's tracking without a stop."""

import numpy as np
import pytest

from pkmlab.control.supervisor import SUP_STALE_ENCODER
from pkmlab.studies import pipeline as P
from pkmlab.scenarios import Scenario

K_FFC_PAYLOAD = 0.756  # r4-20g-payload's K_ffc sweep result (tested there); fixed here to keep the test short


def _run(name, *sets):
    return P.run(Scenario.builtin(name).override(list(sets)))


def test_lost_encoder_is_stopped_in_its_period_within_the_torque_limit():
    r = _run("r4-encoder-fault", "controllers.dual_space_ff.gains.k_ffc=0.7")
    fault = r.resolved.faults[0]
    Ts = r.scenario.plant.Ts
    assert r.code == "ok" and not r.unfinished and set(r.fault_stops) == set(r.runs)
    for name, run in r.runs.items():
        e = run.metrics["estop"]
        assert e["code"] == SUP_STALE_ENCODER and e["values"]["index"] == fault.joint
        assert fault.start_s - 1e-12 <= e["time_s"] <= fault.start_s + Ts + 1e-12  # within one period
        assert e["speed_at_stop_m_s"] > 2.0  # it was stopped mid-move
        assert e["time_to_rest_s"] is not None and e["time_to_rest_s"] < 0.05
        assert 1.0 < e["stopping_distance_mm"] < 30.0
        assert e["peak_torque_during_stop_nm"] <= r.resolved.actuator.torque_limit + 1e-9
        log = run.log
        assert np.all(np.abs(log.tau_applied[:log.n_steps]) <= r.resolved.actuator.torque_limit + 1e-9)
        assert log.n_steps == round(e["time_s"] / Ts) + 1 + round(r.resolved.supervisor.hold_time / Ts)


def test_payload_drop_the_adaptive_reconverges_the_feedforward_does_not():
    T = 0.42759  # r4-20g-payload's cycle time [s]
    r = _run("r4-payload-drop", "trajectory.cycles=3", f"plant.faults[0].start_s={0.3 + 1.5 * T:.4f}",
             f"controllers.dual_space_ff.gains.k_ffc={K_FFC_PAYLOAD}")
    assert r.code == "ok" and all(run.finished for run in r.runs.values())
    cyc = {k: [c["rmse_mm"] for c in run.metrics["per_cycle"]] for k, run in r.runs.items()}
    ff, ad = cyc["dual_space_ff"], cyc["dual_space_adaptive"]
    assert len(ff) == len(ad) == 3
    assert ff[2] > 3.0 * ff[0]  # the feedforward keeps the payload's K_ffc
    assert ad[2] < 1.3 * ad[0] and ad[2] < 0.3 * ff[2]  # the adaptive's M_hat follows the lighter plate
    th = r.runs["dual_space_adaptive"].log.internals["theta_hat"]
    k = round(r.resolved.faults[0].start_s / r.scenario.plant.Ts)
    n = r.runs["dual_space_adaptive"].log.n_steps
    assert th[k, 0] - th[n - 1, 0] > 0.1  # [kg] of the 0.2 kg dropped
    events = r.runs["dual_space_ff"].log.fault_events
    assert [e["fault"] for e in events] == ["payload"] and events[0]["time_s"] == pytest.approx(k * 1e-4)


def test_half_torque_drive_degrades_par2_without_a_stop():
    r = _run("par2-actuator-fault", "trajectory.cycles=2")
    clean = _run("par2-actuator-fault", "trajectory.cycles=2", "plant.faults=[]")
    assert r.code == clean.code == "ok"
    for name, run in r.runs.items():
        assert run.finished and run.metrics["estop"] is None
        before, after = (c["rmse_deg"] for c in run.metrics["per_cycle"])
        c_before, c_after = (c["rmse_deg"] for c in clean.runs[name].metrics["per_cycle"])
        assert before == pytest.approx(c_before, rel=1e-9)  # the fault starts at 0.5 s, in the second cycle
        assert after > 1.2 * c_after
    assert r.runs["dual_mode"].metrics["rmse_deg"] < r.runs["pd"].metrics["rmse_deg"]
