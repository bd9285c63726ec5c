"""The hardware lifecycle (pkmlab.realtime.lifecycle, after ros2_control): every legal transition
and each illegal one, read/write only while ACTIVE, the e-stop from every state, FAILURE vs ERROR
vs an exception in each hook, close; then ControlLoop driving it: a failure in configure, in
activate (nothing written), mid-run (an emergency stop with its cause, deactivate and cleanup
still called), and the interface before the lifecycle (a plain object); and the example."""

import dataclasses
import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

from pkmlab.realtime.interface import Sample
from pkmlab.realtime.lifecycle import (ACTIVE, ERROR, FAILURE, FINALIZED, INACTIVE, SUCCESS, UNCONFIGURED,
                                       HardwareError, HardwareLifecycle, LegacyHardware, NotActiveError, State,
                                       TransitionError)
from pkmlab.realtime.loop import ControlLoop
from pkmlab.realtime.simulated import SimulatedHardware

ROOT = Path(__file__).resolve().parent.parent
HOOKS = ("on_configure", "on_activate", "on_deactivate", "on_cleanup")
TRANSITION_OF = {"on_configure": "configure", "on_activate": "activate", "on_deactivate": "deactivate",
                 "on_cleanup": "cleanup"}
PATHS = {UNCONFIGURED: [], INACTIVE: ["configure"], ACTIVE: ["configure", "activate"], FINALIZED: ["shutdown"]}
LEGAL = {UNCONFIGURED: {"configure"}, INACTIVE: {"activate", "cleanup"}, ACTIVE: {"deactivate"}, FINALIZED: set()}


class Boom(RuntimeError):
    pass


class Driver(HardwareLifecycle):
    """Records every hook and I/O call; ``outcome[hook]`` says what a hook does: a CallbackReturn,
    an exception (raised) or anything else (returned)."""

    n_joints = 2
    torque_limit = 1.0

    def __init__(self, **outcome):
        self.outcome = outcome
        self.calls = []
        self.written = []

    def _hook(self, name, *args):
        self.calls.append(name if not args else (name, *args))
        r = self.outcome.get(name, SUCCESS)
        if isinstance(r, BaseException) or (isinstance(r, type) and issubclass(r, BaseException)):
            raise r
        return r

    def on_configure(self):
        return self._hook("on_configure")

    def on_activate(self):
        return self._hook("on_activate")

    def on_deactivate(self):
        return self._hook("on_deactivate")

    def on_cleanup(self):
        return self._hook("on_cleanup")

    def on_shutdown(self):
        return self._hook("on_shutdown")

    def on_error(self, previous_state):
        return self._hook("on_error", previous_state)

    def on_estop(self):
        self.calls.append("on_estop")

    def read(self):
        self.calls.append("read")
        return Sample(0.0, np.zeros(2), 0, True)

    def write(self, tau):
        self.calls.append("write")
        self.written.append(np.array(tau, dtype=float))


def _in(state, **outcome):
    d = Driver(**outcome)
    for t in PATHS[state]:
        getattr(d, t)()
    assert d.state is state
    d.calls.clear()
    return d


# -- the state machine ------------------------------------------------------------------------------

def test_every_legal_transition_calls_its_hook_and_ends_in_its_state():
    d = Driver()
    assert d.state is UNCONFIGURED and d.transition_state is None
    for t, hook, state in (("configure", "on_configure", INACTIVE), ("activate", "on_activate", ACTIVE),
                           ("deactivate", "on_deactivate", INACTIVE), ("cleanup", "on_cleanup", UNCONFIGURED),
                           ("configure", "on_configure", INACTIVE), ("activate", "on_activate", ACTIVE)):
        assert getattr(d, t)() is state and d.state is state
        assert d.calls[-1] == hook and d.history[-1] == (t, "SUCCESS", state.name)
    d.calls.clear()
    assert d.shutdown() is FINALIZED and d.closed
    # shutdown walks down, one state per hook
    assert d.calls == ["on_deactivate", "on_cleanup", "on_shutdown"] and d.last_error is None
    assert [h[0] for h in d.history[-3:]] == ["deactivate", "cleanup", "shutdown"]


@pytest.mark.parametrize("start", [UNCONFIGURED, INACTIVE])
def test_shutdown_from_lower_states(start):
    d = _in(start)
    assert d.shutdown() is FINALIZED
    assert d.calls == (["on_cleanup"] if start is INACTIVE else []) + ["on_shutdown"]


@pytest.mark.parametrize("state,transition", [(s, t) for s in State for t in ("configure", "activate", "deactivate",
                                                                             "cleanup") if t not in LEGAL[s]])
def test_an_illegal_transition_is_refused_naming_the_state(state, transition):
    d = _in(state)
    with pytest.raises(TransitionError, match=f"{transition}: not available from {state.name}"):
        getattr(d, transition)()
    assert d.state is state and d.calls == []  # no hook ran


def test_error_is_refused_once_finalized_and_a_hook_may_not_start_a_transition():
    d = _in(FINALIZED)
    with pytest.raises(TransitionError, match="FINALIZED"):
        d.error("late")
    assert d.shutdown() is FINALIZED and d.calls == []  # shutdown (close) is idempotent

    class Reentrant(Driver):
        def on_configure(self):
            return self.activate()

    r = Reentrant()
    assert r.configure() is UNCONFIGURED  # the TransitionError inside the hook is its ERROR
    assert "in progress (CONFIGURING)" in r.last_error and isinstance(r.last_exception, TransitionError)


@pytest.mark.parametrize("state", [UNCONFIGURED, INACTIVE, FINALIZED])
def test_read_and_write_are_refused_unless_active(state):
    d = _in(state)
    with pytest.raises(NotActiveError,
                       match=f"Driver.read: the hardware is {state.name}; read is allowed only while ACTIVE"):
        d.read()
    with pytest.raises(NotActiveError, match=f"Driver.write: the hardware is {state.name}"):
        d.write(np.ones(2))
    assert d.calls == [] and d.written == []
    d = _in(INACTIVE)
    d.activate()
    d.read()
    d.write(np.ones(2))
    assert d.calls[-2:] == ["read", "write"]


@pytest.mark.parametrize("state", list(State))
def test_estop_works_from_every_state_and_leaves_the_torque_off(state):
    d = _in(state)
    d.estop()
    assert d.estopped and d.calls == ["on_estop"] and d.state is state
    if state is not ACTIVE:
        return
    d.write(np.array([3.0, -4.0]))  # after an e-stop the drives get zero torque, whatever is sent
    np.testing.assert_array_equal(d.written[-1], 0.0)
    d.deactivate()
    assert d.estopped  # latched until the drives are switched on again on purpose
    d.activate()
    assert not d.estopped
    d.write(np.array([3.0, -4.0]))
    np.testing.assert_array_equal(d.written[-1], [3.0, -4.0])


@pytest.mark.parametrize("hook", HOOKS)
def test_a_failure_leaves_the_previous_state(hook):
    t = TRANSITION_OF[hook]
    start = {"configure": UNCONFIGURED, "activate": INACTIVE, "deactivate": ACTIVE, "cleanup": INACTIVE}[t]
    d = _in(start, **{hook: FAILURE})
    assert getattr(d, t)() is start and d.state is start
    assert d.last_error == f"{hook} returned FAILURE" and d.history[-1][1].startswith("FAILURE")
    assert "on_error" not in [c[0] if isinstance(c, tuple) else c for c in d.calls]
    assert "on_estop" not in d.calls
    d.outcome.clear()
    assert getattr(d, t)() is not start  # may be tried again
    assert d.last_error is None


@pytest.mark.parametrize("hook", HOOKS)
@pytest.mark.parametrize("how", ["ERROR", "exception", "bad return"])
@pytest.mark.parametrize("on_error", [SUCCESS, FAILURE, "raises"])
def test_an_error_goes_through_on_error_with_the_torque_off(hook, how, on_error):
    t = TRANSITION_OF[hook]
    start = {"configure": UNCONFIGURED, "activate": INACTIVE, "deactivate": ACTIVE, "cleanup": INACTIVE}[t]
    what = {"ERROR": ERROR, "exception": Boom("bus off"), "bad return": False}[how]
    d = _in(start, **{hook: what, "on_error": Boom("worse") if on_error == "raises" else on_error})
    end = getattr(d, t)()
    assert end is d.state is (UNCONFIGURED if on_error is SUCCESS else FINALIZED)
    # the torque was cut before on_error ran, which was told the state the error happened in
    i = d.calls.index(hook)
    assert d.calls[i + 1:] == ["on_estop", ("on_error", start)]
    assert d.estopped
    cause = {"ERROR": f"{hook} returned ERROR", "exception": f"{hook} raised Boom: bus off",
             "bad return": f"{hook} returned False, expected a CallbackReturn"}[how]
    assert d.last_error.startswith(cause)
    if how == "exception":
        assert isinstance(d.last_exception, Boom)
    if on_error is not SUCCESS:
        assert "on_error" in d.last_error  # and why it failed too
        with pytest.raises(TransitionError):
            d.configure()  # FINALIZED: nothing more


def test_a_keyboard_interrupt_in_a_hook_cuts_the_torque_and_is_raised():
    d = _in(INACTIVE, on_activate=KeyboardInterrupt)
    with pytest.raises(KeyboardInterrupt):
        d.activate()
    assert d.state is UNCONFIGURED and d.estopped and d.calls[-2:] == ["on_estop", ("on_error", INACTIVE)]


def test_an_exception_in_read_or_write_is_a_hardware_error_the_state_kept():
    class Failing(Driver):
        def read(self):
            raise Boom("no frame")

        def write(self, tau):
            raise OSError("bus")

    d = Failing()
    d.configure()
    d.activate()
    with pytest.raises(HardwareError, match="Failing.read: Boom: no frame") as e:
        d.read()
    assert isinstance(e.value.__cause__, Boom) and d.state is ACTIVE  # the caller (the loop) decides
    with pytest.raises(HardwareError, match="Failing.write: OSError: bus"):
        d.write(np.zeros(2))


def test_a_driver_that_finds_its_hardware_broken_calls_error():
    class Broken(Driver):
        def read(self):
            self.error("slave 2 left OP")
            return super().read()

    d = Broken()
    d.configure()
    d.activate()
    with pytest.raises(HardwareError, match="Broken.read: slave 2 left OP"):
        d.read()
    assert d.state is UNCONFIGURED and d.estopped and ("on_error", ACTIVE) in d.calls
    with pytest.raises(NotActiveError, match="UNCONFIGURED.*last error: slave 2 left OP"):
        d.read()


def test_close_is_shutdown_idempotent_and_final_even_when_a_step_fails():
    d = _in(ACTIVE, on_deactivate=FAILURE)
    d.close()
    assert d.state is FINALIZED and d.estopped  # the drives would not deactivate: e-stopped
    assert "on_deactivate returned FAILURE" in d.last_error
    assert d.calls == ["on_deactivate", "on_estop", "on_shutdown"]  # cleanup is not available from ACTIVE
    d.close()
    assert d.calls == ["on_deactivate", "on_estop", "on_shutdown"]
    d = _in(INACTIVE, on_shutdown=Boom("stuck"))
    d.close()
    assert d.state is FINALIZED and d.estopped and "on_shutdown raised Boom: stuck" in d.last_error
    with Driver() as d:
        d.configure()
    assert d.state is FINALIZED


def test_a_read_from_a_mixin_is_guarded_too():
    class Reads:
        def read(self):
            return "sample"

    class D(Reads, Driver):
        pass

    d = D()
    with pytest.raises(NotActiveError, match="D.read: the hardware is UNCONFIGURED"):
        d.read()
    d.configure()
    d.activate()
    assert d.read() == "sample"


def test_a_plain_object_behind_legacy_hardware():
    class Plain:
        n_joints = 2
        torque_limit = 5.0

        def __init__(self):
            self.log = []

        def read(self):
            self.log.append("read")
            return Sample(0.0, np.zeros(2), 0, True)

        def write(self, tau):
            self.log.append("write")

        def estop(self):
            self.log.append("estop")

        def close(self):
            self.log.append("close")

    p = Plain()
    h = LegacyHardware(p)
    assert h.state is UNCONFIGURED and h.torque_limit == 5.0
    h.configure()
    h.activate()
    h.read()
    h.write(np.zeros(2))
    h.estop()
    h.deactivate()
    h.cleanup()
    assert p.log == ["read", "write", "estop"]  # the transitions do nothing to it
    h.close()
    assert p.log[-1] == "close"


# -- UdpHardware's lifecycle, against a stand-in target (a socket of this test) ---------------------

class _Target:
    """Answers a HELLO with one STATE (2 joints, period 5e-4 s); ``got()`` the types received since."""

    def __init__(self):
        import socket

        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(2.0)
        self.port = self.sock.getsockname()[1]
        self.peer = None

    def answer_hello(self):
        from pkmlab.realtime import protocol as P

        while True:
            data, self.peer = self.sock.recvfrom(4096)
            if P.decode(data)[1].type == P.HELLO:
                break
        self.sock.sendto(P.encode_state(1, 0, 0.0, 0.0, 5e-4, [0.1, 0.2]), self.peer)

    def got(self):
        from pkmlab.realtime import protocol as P

        self.sock.settimeout(0.05)
        out = []
        try:
            while True:
                m = P.decode(self.sock.recvfrom(4096)[0])[1]
                out.append({P.HELLO: "HELLO", P.COMMAND: "COMMAND", P.ESTOP: "ESTOP", P.BYE: "BYE"}[m.type])
        except OSError:  # timeout: nothing more
            pass
        self.sock.settimeout(2.0)
        return [t for t in out if t != "HELLO"]  # (HELLOs repeat until the STATE came)


def test_udp_hardware_follows_the_lifecycle():
    import threading

    from pkmlab.realtime.udp_hardware import TargetError, UdpHardware

    tgt = _Target()
    hw = UdpHardware("127.0.0.1", tgt.port, 2, 10.0, period_s=5e-4, connect_timeout_s=2.0)
    try:
        assert hw.state is UNCONFIGURED and hw.sock is None
        with pytest.raises(NotActiveError):
            hw.read()
        th = threading.Thread(target=tgt.answer_hello)
        th.start()
        assert hw.configure() is INACTIVE  # a session: its first STATE
        th.join()
        np.testing.assert_array_equal(hw.first_sample.q, [0.1, 0.2])
        with pytest.raises(NotActiveError):
            hw.write(np.zeros(2))
        assert hw.activate() is ACTIVE
        hw.write(np.array([1.0, 2.0]))
        assert hw.deactivate() is INACTIVE
        assert tgt.got() == ["COMMAND", "COMMAND"]  # the command, then the zero torque of deactivate
        assert hw.cleanup() is UNCONFIGURED and hw.sock is None and tgt.got() == ["BYE", "BYE"]
        # a new session, e-stopped: it may not drive again
        th = threading.Thread(target=tgt.answer_hello)
        th.start()
        hw.connect()
        th.join()
        assert hw.state is ACTIVE
        hw.estop()
        hw.write(np.array([1.0, 2.0]))  # none sent: the target ignores COMMANDs after an ESTOP
        assert hw.deactivate() is INACTIVE and tgt.got() == ["ESTOP"] * 3
        assert hw.activate() is INACTIVE and "e-stopped in this session" in hw.last_error
        hw.close()
        assert hw.state is FINALIZED and tgt.got() == ["BYE", "BYE"]
    finally:
        hw.close()
        tgt.sock.close()
    # no target: configure goes through on_error (the socket released), the TargetError kept
    hw = UdpHardware("127.0.0.1", tgt.port, 2, 10.0, connect_timeout_s=0.2)
    assert hw.configure() is UNCONFIGURED and hw.sock is None
    assert isinstance(hw.last_exception, TargetError) and "on_configure raised TargetError" in hw.last_error
    with pytest.raises(TargetError, match="no target"):
        hw.start_session()
    hw.close()


# -- ControlLoop drives it ----------------------------------------------------------------------------

T = 2e-3
N_REF = 60


@pytest.fixture(scope="module")
def par2():
    from pkmlab.scenarios.schema import Scenario
    from pkmlab.simulation.closed_loop import default_supervisor
    from pkmlab.studies.pipeline import build, make_controller, make_observer, make_plant
    from pkmlab.trajectories import Reference

    b = build(Scenario.builtin("par2-20g"))
    rc = next(c for c in b.resolved.controllers if c.name == "dual_mode")
    ref = b.reference()
    ref = Reference(*(getattr(ref, f.name)[:N_REF] for f in dataclasses.fields(ref)))

    def loop(hw_cls=SimulatedHardware, hw_kw=None, **kw):
        plant = make_plant(b)
        hw = hw_cls(plant, q0=ref.q[0], qd0=ref.qd[0], **(hw_kw or {})) if hw_cls is not None else None
        kw = {"period_s": T, "realtime": False, "hold_s": 0.004, "overrun_policy": "continue", **kw}
        return (lambda h: ControlLoop(h, make_observer(b, rc), make_controller(b, rc), default_supervisor(plant),
                                      ref, **kw)), hw, plant

    return loop


def _transitions(history):
    return [(h[0], h[1].split(" ")[0]) for h in history]


def test_the_loop_goes_through_the_whole_lifecycle(par2):
    make, hw, plant = par2()
    res = make(hw).run()
    assert res.ok and hw.writes == N_REF and hw.state is UNCONFIGURED
    assert _transitions(res.lifecycle) == [("configure", "SUCCESS"), ("activate", "SUCCESS"),
                                           ("deactivate", "SUCCESS"), ("cleanup", "SUCCESS")]
    # run again: configure resets the plant to q0
    res2 = make(hw).run()
    assert res2.ok and hw.writes == 2 * N_REF
    np.testing.assert_allclose(res2.log.q_meas[0], res.log.q_meas[0], atol=1e-3)
    # hardware the caller configured is left configured (INACTIVE) for the caller
    hw.configure()
    res3 = make(hw).run()
    assert res3.ok and hw.state is INACTIVE and [h[0] for h in res3.lifecycle] == ["activate", "deactivate"]
    hw.close()
    with pytest.raises(HardwareError, match="FINALIZED"):
        make(hw).run()


class _FailingConfigure(SimulatedHardware):
    def on_configure(self):
        raise ConnectionError("no EtherCAT slaves found on eth1")


class _FailingActivate(SimulatedHardware):
    def on_activate(self):
        self.last_error = "drive 2 did not reach Operation enabled"
        return FAILURE


class _ErrorActivate(SimulatedHardware):
    def on_activate(self):
        self.torque_on = True  # half-way: the drives switched on, then the check failed
        return ERROR


@pytest.mark.parametrize("cls,step,cause", [
    (_FailingConfigure, "configure", "on_configure raised ConnectionError: no EtherCAT slaves found on eth1"),
    (_FailingActivate, "activate", "on_activate returned FAILURE: drive 2 did not reach Operation enabled"),
    (_ErrorActivate, "activate", "on_activate returned ERROR")])
def test_a_failure_in_configure_or_activate_is_raised_and_nothing_is_written(par2, cls, step, cause):
    make, hw, plant = par2(cls)
    t0 = plant.t
    loop = make(hw)
    with pytest.raises(HardwareError, match=f"did not {step}") as e:
        loop.run()
    assert cause in str(e.value) and "no torque was written" in str(e.value)
    assert hw.writes == 0 and hw.reads == 0 and plant.t == t0  # the plant never stepped
    assert hw.state is UNCONFIGURED and not hw.torque_on and loop.last_result is None
    if cls is _FailingConfigure:
        assert isinstance(e.value.__cause__, ConnectionError)
        assert hw.estop_calls == 1  # error processing cut the torque
    elif cls is _FailingActivate:
        assert [h[0] for h in hw.history] == ["configure", "activate", "cleanup"]  # what it configured, cleaned up
        assert hw.estop_calls == 0
    else:
        assert [h[0] for h in hw.history] == ["configure", "activate", "on_error"] and hw.estop_calls == 1
        assert hw.history[1][1] == "ERROR (on_activate returned ERROR)"


class _FailsAtRead(SimulatedHardware):
    """Raises in its n-th read (reads counted from 0; read 0 is taken before the first period)."""

    at = 20

    def read(self):
        if self.reads == self.at:
            raise OSError("encoder frame lost")
        return super().read()


class _FailsAtWrite(SimulatedHardware):
    at = 20

    def write(self, tau):
        if self.writes == self.at:
            raise OSError("drive did not acknowledge")
        return super().write(tau)


class _GoesToError(SimulatedHardware):
    at = 20

    def read(self):
        s = super().read()
        if self.reads == self.at + 1:
            self.error("slave 2 left OP (AL status 0x001b)")
        return s


@pytest.mark.parametrize("cls,cause", [(_FailsAtRead, "_FailsAtRead.read: OSError: encoder frame lost"),
                                       (_FailsAtWrite, "_FailsAtWrite.write: OSError: drive did not acknowledge"),
                                       (_GoesToError, "_GoesToError.read: slave 2 left OP (AL status 0x001b)")])
def test_a_failure_mid_run_is_an_emergency_stop_with_its_cause(par2, cls, cause):
    make, hw, plant = par2(cls)
    res = make(hw).run()  # not raised: a stop, reported
    assert not res.ok and res.hardware_error == cause
    assert res.result.startswith(f"emergency stop: hardware failure: {cause} at t = ")
    assert res.estop["cause"].startswith(f"hardware failure: {cause}") and res.estop["code"] is None
    assert hw.estopped and hw.estop_calls >= 1 and not hw.torque_on
    k = {"_FailsAtRead": 19, "_FailsAtWrite": 20, "_GoesToError": 19}[cls.__name__]  # the period it failed in
    Ts = res.log.t[1] - res.log.t[0]
    assert res.log.n_steps == k and res.timing.periods_run == k and res.estop["time_s"] == pytest.approx(k * Ts)
    names = [h[0] for h in res.lifecycle]
    if cls is _GoesToError:  # the driver went through on_error itself: UNCONFIGURED already
        assert names == ["configure", "activate", "error", "on_error"] and hw.state is UNCONFIGURED
    else:  # deactivate and cleanup still called
        assert _transitions(res.lifecycle)[-2:] == [("deactivate", "SUCCESS"), ("cleanup", "SUCCESS")]
        assert hw.state is UNCONFIGURED


def test_a_supervised_stop_and_ctrl_c_still_deactivate_and_clean_up(par2):
    make, hw, _ = par2(hw_kw={"freeze_after": 10}, stale_timeout_s=0.01)
    res = make(hw).run()
    assert "watchdog" in res.result and [h[0] for h in res.lifecycle][-2:] == ["deactivate", "cleanup"]

    class Interrupting(SimulatedHardware):
        def read(self):
            if self.reads == 15:
                raise KeyboardInterrupt
            return super().read()

    make, hw, _ = par2(Interrupting)
    with pytest.raises(KeyboardInterrupt) as e:
        make(hw).run()
    assert e.value.loop_result.interrupted and hw.state is UNCONFIGURED and hw.estop_calls == 1
    assert [h[0] for h in e.value.loop_result.lifecycle][-2:] == ["deactivate", "cleanup"]


def test_an_object_with_only_read_write_estop_still_runs(par2):
    make, inner, _ = par2()
    inner.configure()
    inner.activate()

    class Plain:  # the interface before the lifecycle
        n_joints = inner.n_joints
        torque_limit = inner.torque_limit

        def __init__(self):
            self.closed = False

        def read(self):
            return inner.read()

        def write(self, tau):
            inner.write(tau)

        def estop(self):
            inner.estop()

        def close(self):
            self.closed = True

    p = Plain()
    loop = make(p)
    assert loop.hw is p
    res = loop.run()
    assert res.ok and inner.writes == N_REF and inner.estop_calls == 0 and not p.closed  # used as before

    class NoEstop:
        n_joints = 2

        def read(self):
            pass

        def write(self, tau):
            pass

    with pytest.raises(ValueError, match="HardwareLifecycle.*'estop' missing"):
        make(NoEstop())


# -- the example --------------------------------------------------------------------------------------

def test_the_example_runs_the_whole_lifecycle_and_both_failures(capsys):
    spec = importlib.util.spec_from_file_location("hardware_lifecycle", ROOT / "examples" / "hardware_lifecycle.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.main(["--periods", "60"]) == 0
    out = capsys.readouterr().out
    assert "UNCONFIGURED -> INACTIVE -> ACTIVE -> INACTIVE -> UNCONFIGURED -> FINALIZED" in out
    assert "activate failed: " in out and "writes to the plant: 0" in out
    assert "emergency stop: hardware failure: " in out and "encoder frame lost" in out
    assert "deactivate SUCCESS" in out and "cleanup SUCCESS" in out
    assert math.isfinite(float(out.split("stopped at t = ")[1].split(" s")[0]))
