"""The compiled real-time step (pkmlab.realtime.step, issue 18): ControlLoop's periods as one numba
call for pkmlab's own blocks give the Python path's signals bit for bit, on every observer/controller
pair it takes and through every way a period can stop (a NaN reading, a watchdog, the torque limit),
and a user's block keeps the Python path."""

import numpy as np
import pytest

from pkmlab.realtime.loop import ControlLoop
from pkmlab.realtime.ringlog import FLAG_OVERRUN, FLAG_STALE, RingLog
from pkmlab.realtime.simulated import SimulatedHardware
from pkmlab.realtime.step import CompiledStep
from pkmlab.simulation.closed_loop import default_supervisor
from pkmlab.studies.pipeline import make_supervisor
from test_realtime_loop import FIELDS, Setup

CASES = [("par2-20g", "dual_mode", 240), ("par2-20g", "pd", 240), ("r4-20g-payload", "dual_space_adaptive", 120),
         ("r4-30g", "dual_space_ff_retuned", 120), ("r4-20g-payload", "pd", 120)]


def _equal(a, b):
    return (a is None and b is None) or (a is not None and b is not None and np.array_equal(a, b, equal_nan=True))


def _run(s, compiled, hw_kw=None, **kw):
    loop, hw = s.loop(hw_kw=hw_kw, compiled=compiled, stale_timeout_s=1e9, **kw)
    return loop, loop.run()


def _same_runs(s, hw_kw=None, **kw):
    _, a = _run(s, True, hw_kw, **kw)
    _, b = _run(s, False, hw_kw, **kw)
    assert a.scheduling["compiled_step"] and not b.scheduling["compiled_step"]
    assert a.log.n_steps == b.log.n_steps > 0
    for f in FIELDS:
        assert _equal(getattr(a.log, f), getattr(b.log, f)), f
    skip = {"exec_time", "start", "flags"}  # the clock's, not the blocks'
    assert set(a.log.internals) == set(b.log.internals)
    for k in set(a.log.internals) - skip:
        assert _equal(a.log.internals[k], b.log.internals[k]), k
    no_overrun = lambda r: r.log.internals["flags"].astype(int) & ~FLAG_OVERRUN  # noqa: E731 - the clock's bit
    assert np.array_equal(no_overrun(a), no_overrun(b))
    assert a.estop == b.estop and a.result == b.result
    return a


@pytest.mark.parametrize("name,controller,n", CASES)
def test_the_compiled_step_gives_the_python_path_s_signals_bit_for_bit(name, controller, n):
    s = Setup(name, controller, n)
    res = _same_runs(s)
    assert res.ok and res.estop is None


class _NanOnce(SimulatedHardware):
    """Reads a NaN encoder sample at period ``nan_at`` (a sensor glitch)."""

    nan_at = 40

    def read(self):
        s = super().read()
        if self.reads == self.nan_at:
            s.q = np.full_like(s.q, np.nan)
        return s


@pytest.mark.parametrize("name,controller", [("par2-20g", "dual_mode"), ("r4-20g-payload", "dual_space_adaptive")])
def test_a_sensor_nan_stops_both_paths_alike(name, controller):
    s = Setup(name, controller, 120)
    runs = []
    for compiled in (True, False):
        plant, obs, ctrl = s.objects()
        hw = _NanOnce(plant, q0=s.ref.q[0], qd0=s.ref.qd[0])
        loop = ControlLoop(hw, obs, ctrl, default_supervisor(plant), s.ref, period_s=2e-3, realtime=False,
                           hold_s=0.01, overrun_policy="continue", stale_timeout_s=1e9, compiled=compiled)
        runs.append(loop.run())
    a, b = runs
    assert a.scheduling["compiled_step"] and not b.scheduling["compiled_step"]
    assert a.estop is not None and a.estop == b.estop and "non-finite" in a.estop["cause"]
    for f in FIELDS:
        assert _equal(getattr(a.log, f), getattr(b.log, f)), f


def test_a_user_block_keeps_the_python_path():
    s = Setup("par2-20g", "pd", 60)
    plant, obs, ctrl = s.objects()

    class MyPD(type(ctrl)):  # a user's controller: its own step, never compiled
        def step(self, q, qd_hat, ref):
            return super().step(q, qd_hat, ref) * 0.5

    mine = MyPD(ctrl.gains, ctrl.n)
    sup = default_supervisor(plant)
    ring = RingLog.for_loop(2, 10, cartesian=False, m=2)
    assert CompiledStep.build(obs, mine, sup, s.ref, ring, np.zeros(2), False) is None
    assert CompiledStep.build(obs, ctrl, sup, s.ref, ring, np.zeros(2), False) is not None
    hw = SimulatedHardware(plant, q0=s.ref.q[0])
    res = ControlLoop(hw, obs, mine, sup, s.ref, period_s=2e-3, realtime=False, overrun_policy="continue").run()
    full = _run(s, True)[1]
    assert res.ok and full.ok and not res.scheduling["compiled_step"] and full.scheduling["compiled_step"]
    assert np.array_equal(res.log.tau_cmd[0], 0.5 * full.log.tau_cmd[0])  # the user's step ran, at period 0 already


def test_time_step_measures_the_compiled_step_and_a_period_it_cannot_hold_is_refused():
    from pkmlab.errors import ConfigError
    from pkmlab.realtime.step import time_step
    from pkmlab.realtime.target_run import check_period_holds

    s = Setup("par2-20g", "dual_mode", 400)
    plant, obs, ctrl = s.objects()
    sup = default_supervisor(plant)
    t = time_step(obs, ctrl, sup, s.ref, periods=400)
    assert t["compiled"] and t["periods"] == 400 and 0 < t["p50"] <= t["p99"] <= t["max"]
    assert not sup.stopped and np.array_equal(ctrl.theta, np.zeros(4))  # the blocks are left reset
    assert check_period_holds(t, 4 * t["p99"], "dual_mode", True) is t
    with pytest.raises(ConfigError, match=r"--period-ms .*dual_mode's control step takes p99 .* us on this machine "
                                          r"\(compiled, measured over 400 periods\).*at least"):
        check_period_holds(t, 1.5 * t["p99"], "dual_mode", True)
    mine = type("MyPD", (type(s.objects()[2]),), {})(ctrl.gains, ctrl.model, ctrl.Ts)  # a user's subclass
    assert not time_step(obs, mine, sup, s.ref, periods=100)["compiled"]


def test_target_run_refuses_a_period_too_short_for_the_step_before_it_asks_the_target(tmp_path):
    from pkmlab.errors import ConfigError
    from pkmlab.realtime.target_run import run_against_target

    # nothing listens on the port: the period is refused first, and nothing is written
    with pytest.raises(ConfigError, match=r"--period-ms 0\.002: dual_mode's control step takes p99 .* us"):
        run_against_target("par2-20g", "127.0.0.1:9", tmp_path / "out", controller="dual_mode", period_s=2e-6,
                           connect_timeout_s=0.5)
    assert not (tmp_path / "out").exists()


class _Drops(SimulatedHardware):
    """A link that misses STATEs: at the periods in ``drops`` the read repeats the last sample, not
    fresh (the plant still moves under every write), as UdpHardware does when no STATE came."""

    drops = frozenset()

    def read(self):
        if self.reads in self.drops and self._last is not None:
            self.reads += 1
            last = self._last
            return type(last)(last.t, last.q, last.seq, False, last.truth)
        return super().read()


def test_a_missed_sample_holds_the_estimate_instead_of_a_double_step():
    """R4 at 30 G in full motion with one STATE in 40 missed: the observer's estimate and the backward
    difference are held on the stale period and taken over two periods on the next one (pkmlab.realtime.
    step, ``periods``), both paths alike. The supervisor's joint velocity stays what the link without
    misses gives; the single-period difference of the same readings doubles it (what tripped the
    supervisor's 40 rad/s limit at 0.34 s in the 10 kHz soak)."""
    n = 4200  # the 0.3 s hold, then 0.12 s of the cycle (joint speeds up to ~20 rad/s)
    s = Setup("r4-30g", "dual_space_adaptive", n)
    drops = frozenset(range(3020, n, 40))
    _Drops.drops = drops
    clean = s.loop(period_s=1e-6, stale_timeout_s=1e9)[0].run()
    runs = []
    for compiled in (True, False):
        plant, obs, ctrl = s.objects()
        hw = _Drops(plant, q0=s.ref.q[0], qd0=s.ref.qd[0])
        runs.append(ControlLoop(hw, obs, ctrl, default_supervisor(plant), s.ref, period_s=1e-6, realtime=False,
                                hold_s=0.01, overrun_policy="continue", stale_timeout_s=1e9, compiled=compiled).run())
    a, b = runs
    assert a.scheduling["compiled_step"] and not b.scheduling["compiled_step"]
    assert clean.ok and a.ok and b.ok
    for f in FIELDS:
        assert _equal(getattr(a.log, f), getattr(b.log, f)), f
    for k in ("qd_sup", "tau_out"):
        assert _equal(a.log.internals[k], b.log.internals[k]), k
    stale = np.nonzero(a.log.internals["flags"].astype(int) & FLAG_STALE)[0]
    assert set(stale + 1) == drops  # (the loop reads a first sample before period 0)
    qd_sup, qd_clean = np.abs(a.log.internals["qd_sup"]), np.abs(clean.log.internals["qd_sup"])
    peak = qd_clean[3000:].max()
    assert peak > 10.0  # in full motion
    assert qd_sup[3000:].max() <= 1.1 * peak
    naive = np.abs(np.diff(a.log.q_meas, axis=0)) * 1e4  # what one-period differences of the same readings give
    assert naive[3000:].max() > 1.7 * peak


def test_a_missed_sample_is_not_a_stale_encoder_but_a_frozen_one_is():
    """The supervisor's stale-encoder check (stale_samples = 2 on par2-20g: a third identical reading while
    the reference moves away stops) judges the sensor, not the link: readings the hardware marks not fresh
    hold its count (ControlLoop, both paths), so three missed STATEs in a row during PAR2's motion do not
    stop the run (without the hold: a stale-encoder stop at t = 0.4475 s); fresh readings that repeat one
    value (a frozen encoder) still do."""
    n = 1400  # the first cycle's motion
    s = Setup("par2-20g", "dual_mode", n)
    assert make_supervisor(s.b).limits.stale_samples == 2
    drops = frozenset(k for a in range(700, n - 50, 97) for k in range(a, a + 3))  # three in a row, every 97
    _Drops.drops = drops
    for compiled in (True, False):
        plant, obs, ctrl = s.objects()
        hw = _Drops(plant, q0=s.ref.q[0], qd0=s.ref.qd[0])
        res = ControlLoop(hw, obs, ctrl, make_supervisor(s.b), s.ref, period_s=1e-6, realtime=False,
                          hold_s=0.01, overrun_policy="continue", stale_timeout_s=1e9, compiled=compiled).run()
        assert res.ok and res.estop is None, res.estop

    class _Frozen(SimulatedHardware):  # fresh readings of one value from period 900 on: the sensor froze
        def read(self):
            s = super().read()
            if self.reads > 900:
                s.q = self._frozen
            else:
                self._frozen = s.q.copy()
            return s

    plant, obs, ctrl = s.objects()
    res = ControlLoop(_Frozen(plant, q0=s.ref.q[0], qd0=s.ref.qd[0]), obs, ctrl, make_supervisor(s.b), s.ref,
                      period_s=1e-6, realtime=False, hold_s=0.01, overrun_policy="continue",
                      stale_timeout_s=1e9).run()
    assert res.estop is not None and "stale encoder" in res.estop["cause"]


def test_the_high_gain_observer_runs_over_a_gap_of_missed_readings():
    """PAR2's HGO after seven missed STATEs in a row (every 97 periods of the motion): it runs one period
    per missed reading on readings interpolated to the fresh one (``hgo_update_over``, both loop paths
    alike), so its error to the true joint speed stays what it is without misses (measured: 2.02 against
    1.78 rad/s; one update over the whole gap gave 15.6 rad/s)."""
    n = 1400
    s = Setup("par2-20g", "dual_mode", n)

    def run(drops, compiled=True):
        _Drops.drops = drops
        plant, obs, ctrl = s.objects()
        hw = _Drops(plant, q0=s.ref.q[0], qd0=s.ref.qd[0])
        res = ControlLoop(hw, obs, ctrl, make_supervisor(s.b), s.ref, period_s=1e-6, realtime=False, hold_s=0.01,
                          overrun_policy="continue", stale_timeout_s=1e9, compiled=compiled).run()
        assert res.ok
        return res.log.qd_est, np.nanmax(np.abs(res.log.qd_est - res.log.qd_true))

    gaps = frozenset(k for a in range(700, n - 50, 97) for k in range(a, a + 7))
    _, clean = run(frozenset())
    qd_a, err = run(gaps)
    qd_b, _ = run(gaps, compiled=False)
    assert np.array_equal(qd_a, qd_b, equal_nan=True)
    assert err <= 1.5 * clean
