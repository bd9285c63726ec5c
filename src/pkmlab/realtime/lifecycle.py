"""The lifecycle of a hardware interface, after ros2_control's hardware components.

Primary states (``State``): UNCONFIGURED (constructed; no communication), INACTIVE (configured:
communication up, drives not powered), ACTIVE (drives powered: ``read``/``write`` allowed) and
FINALIZED (shut down, released: nothing more is possible). Transitions, each calling a hook the
driver writes:

================  =================  ===================  ====================================
transition        from               hook                 to, on SUCCESS
================  =================  ===================  ====================================
``configure()``   UNCONFIGURED       ``on_configure``     INACTIVE
``activate()``    INACTIVE           ``on_activate``      ACTIVE
``deactivate()``  ACTIVE             ``on_deactivate``    INACTIVE
``cleanup()``     INACTIVE           ``on_cleanup``       UNCONFIGURED
``shutdown()``    any but FINALIZED  ``on_shutdown``      FINALIZED (always; see below)
``error(cause)``  any but FINALIZED  ``on_error``         UNCONFIGURED (FINALIZED if it fails)
``estop()``       any                ``on_estop``         (the same state; latched)
================  =================  ===================  ====================================

A hook returns a ``CallbackReturn`` (None counts as SUCCESS): FAILURE leaves the previous state
(the hook undoes what it did; the transition may be tried again); ERROR, an exception raised in
the hook, or anything else returned goes through error processing: ``estop()`` (torque off), then
``on_error(previous_state)``: SUCCESS -> UNCONFIGURED, otherwise FINALIZED. A transition not
listed for the current state raises ``TransitionError``; the reason of the last FAILURE or ERROR
is ``last_error`` (and its exception ``last_exception``); ``history`` lists every transition
(configure, activate, deactivate, cleanup, shutdown, error, and on_error for error processing).

``read``/``write`` are allowed only while ACTIVE (``NotActiveError`` names the state otherwise;
ros2_control also lets INACTIVE hardware be read: here one consumer, ControlLoop, takes every
sample). An exception in them is raised as ``HardwareError`` (the state is left as it is: the
control loop stops, e-stops, deactivates and cleans up). A driver that finds its hardware broken
calls ``self.error(cause)`` (ros2_control's ``error()``): the next ``read``/``write`` fail.

``estop()`` works from every state: it latches (every later ``write`` sends zero torque, until
the next successful ``activate``) and calls the driver's ``on_estop``, which must cut the torque
in whatever state the drives are (doing nothing where none can flow). ``shutdown()`` walks down
(deactivate, cleanup) so that each hook handles one state, then calls ``on_shutdown``; it always
ends FINALIZED (what failed on the way is in ``last_error``, the drives e-stopped) and ``close()``
is ``shutdown()``: idempotent.

A driver subclasses ``HardwareLifecycle`` (once: no deeper hierarchy is needed) and writes the
``on_*`` hooks it needs plus ``read`` and ``write``; the state checks wrap its ``read``/``write``
when the class is defined. ``LegacyHardware`` gives an object with only read/write/estop(/close),
the interface before the lifecycle, the same methods (ControlLoop wraps such objects in it).
"""

from __future__ import annotations

import enum
import functools

import numpy as np

from ..errors import PkmlabError


class State(enum.Enum):
    """The primary lifecycle states (ros2_control / rclcpp_lifecycle names)."""

    UNCONFIGURED = "unconfigured"
    INACTIVE = "inactive"
    ACTIVE = "active"
    FINALIZED = "finalized"


class CallbackReturn(enum.Enum):
    """What a transition's hook returns (ros2_control's CallbackReturn)."""

    SUCCESS = "success"
    FAILURE = "failure"
    ERROR = "error"


UNCONFIGURED, INACTIVE, ACTIVE, FINALIZED = State.UNCONFIGURED, State.INACTIVE, State.ACTIVE, State.FINALIZED
SUCCESS, FAILURE, ERROR = CallbackReturn.SUCCESS, CallbackReturn.FAILURE, CallbackReturn.ERROR

# transition -> (the state it starts from, its hook, the state it ends in on SUCCESS, ros2's transition state)
TRANSITIONS = {
    "configure": (UNCONFIGURED, "on_configure", INACTIVE, "CONFIGURING"),
    "activate": (INACTIVE, "on_activate", ACTIVE, "ACTIVATING"),
    "deactivate": (ACTIVE, "on_deactivate", INACTIVE, "DEACTIVATING"),
    "cleanup": (INACTIVE, "on_cleanup", UNCONFIGURED, "CLEANINGUP"),
}


class LifecycleError(PkmlabError, RuntimeError):
    """Base class of the lifecycle's errors."""


class TransitionError(LifecycleError):
    """A transition that is not available in the current state (or one asked for during another)."""


class NotActiveError(LifecycleError):
    """``read``/``write`` outside ACTIVE."""


class HardwareError(LifecycleError):
    """The hardware failed: its ``read``/``write`` raised, it went through error processing while
    in use, or (raised by ControlLoop) it did not configure or activate."""


def _available(state: State) -> str:
    names = [t for t, (src, *_rest) in TRANSITIONS.items() if src is state]
    if state is not FINALIZED:
        names += ["shutdown", "error"]
    return ", ".join(names) or "none"


def _guard(fn, what: str):
    """``fn`` (a driver's read or write) refused unless ACTIVE, its exceptions as HardwareError.
    (Two closures, no *args: they run twice a period, about 0.3 µs each.)"""

    def failed(self, e):
        self.last_error = f"{type(self).__name__}.{what}: {type(e).__name__}: {e}"
        self.last_exception = e
        return HardwareError(self.last_error)

    def left_active(self):
        return HardwareError(f"{type(self).__name__}.{what}: {self.last_error}")

    if what == "read":
        def guarded(self):
            if self._lc_io:  # a subclass's read calling its base's: checked once, in the outer call
                return fn(self)
            if self._lc_state is not ACTIVE:
                raise self._not_active(what)
            self._lc_io = True
            try:
                out = fn(self)
            except LifecycleError:  # already ours (e.g. the driver's own error() refused)
                raise
            except Exception as e:
                raise failed(self, e) from e
            finally:
                self._lc_io = False
            if self._lc_state is not ACTIVE:  # the driver went through error() inside the call
                raise left_active(self)
            return out
    else:
        def guarded(self, tau):
            if self._lc_io:
                return fn(self, tau)
            if self._lc_state is not ACTIVE:
                raise self._not_active(what)
            if self.estopped:  # after an e-stop: zero torque, whatever the caller sends
                tau = self._lc_zeros()
            self._lc_io = True
            try:
                fn(self, tau)
            except LifecycleError:  # already ours (e.g. the driver's own error() refused)
                raise
            except Exception as e:
                raise failed(self, e) from e
            finally:
                self._lc_io = False
            if self._lc_state is not ACTIVE:
                raise left_active(self)

    functools.update_wrapper(guarded, fn)
    guarded._lifecycle_guard = True
    return guarded


class HardwareLifecycle:
    """The lifecycle (see the module docstring) for a driver: subclass it and write ``read()``,
    ``write(tau)`` and the hooks ``on_configure``, ``on_activate``, ``on_deactivate``,
    ``on_cleanup``, ``on_shutdown``, ``on_error(previous_state)`` and ``on_estop`` you need (the
    defaults succeed and do nothing). No ``__init__`` call is needed: the state starts
    UNCONFIGURED. Transitions return the state they end in."""

    _lc_state: State = UNCONFIGURED
    _lc_busy: str | None = None
    _lc_io = False  # inside a guarded read/write
    last_error: str | None = None
    """why the last transition failed, or the hardware failed (None: nothing failed yet)"""
    last_exception: BaseException | None = None
    estopped: bool = False
    """latched by estop(); cleared by a successful activate()"""

    def __init_subclass__(cls, **kw):
        super().__init_subclass__(**kw)
        for what in ("read", "write"):
            fn = getattr(cls, what, None)  # (through the MRO: a read from a mixin is guarded too)
            if fn is not None and not getattr(fn, "_lifecycle_guard", False):
                setattr(cls, what, _guard(fn, what))

    # -- what a driver writes
    def on_configure(self):
        return SUCCESS

    def on_activate(self):
        return SUCCESS

    def on_deactivate(self):
        return SUCCESS

    def on_cleanup(self):
        return SUCCESS

    def on_shutdown(self):
        return SUCCESS

    def on_error(self, previous_state: State):
        return SUCCESS

    def on_estop(self) -> None:
        """Cut the drives' torque now (must work in every state; must not block)."""

    # -- the state
    @property
    def state(self) -> State:
        return self._lc_state

    @property
    def transition_state(self) -> str | None:
        """The ros2 transition state while a hook runs ("CONFIGURING", ...), else None."""
        return self._lc_busy

    @property
    def history(self) -> list[tuple[str, str, str]]:
        """Every transition so far: (transition, outcome, the state it ended in)."""
        h = self.__dict__.get("_lc_history")
        if h is None:
            h = self.__dict__["_lc_history"] = []
        return h

    @property
    def closed(self) -> bool:
        return self._lc_state is FINALIZED

    def _not_active(self, what: str) -> NotActiveError:
        return NotActiveError(f"{type(self).__name__}.{what}: the hardware is {self._lc_state.name}; {what} is "
                              "allowed only while ACTIVE" +
                              ("" if self.last_error is None else f" (last error: {self.last_error})"))

    def _lc_zeros(self) -> np.ndarray:
        z = self.__dict__.get("_lc_zero")
        if z is None:
            z = self.__dict__["_lc_zero"] = np.zeros(int(self.n_joints))
        return z

    def _check(self, transition: str, allowed: tuple) -> None:
        if self._lc_busy is not None:
            raise TransitionError(f"{type(self).__name__}.{transition}: a transition is in progress "
                                  f"({self._lc_busy}); a hook reports failure by returning FAILURE or ERROR")
        if self._lc_state not in allowed:
            raise TransitionError(f"{type(self).__name__}.{transition}: not available from {self._lc_state.name} "
                                  f"(available: {_available(self._lc_state)})")

    def _call(self, hook: str, busy: str, *args):
        """The hook's CallbackReturn, or ERROR for an exception or anything else returned, with the
        reason in last_error (a hook may set last_error before returning FAILURE or ERROR to say
        why); a KeyboardInterrupt (or other BaseException) propagates."""
        self.last_error = self.last_exception = None
        self._lc_busy = busy
        try:
            r = getattr(self, hook)(*args)
        except Exception as e:
            self.last_exception = e
            self.last_error = f"{hook} raised {type(e).__name__}: {e}"
            return ERROR
        finally:
            self._lc_busy = None
        if r is None:
            return SUCCESS
        if not isinstance(r, CallbackReturn):
            self.last_error = f"{hook} returned {r!r}, expected a CallbackReturn"
            return ERROR
        if r is not SUCCESS:
            reason = self.last_error
            self.last_error = f"{hook} returned {r.name}" + (f": {reason}" if reason else "")
        return r

    def _note(self, transition: str, outcome: str) -> State:
        self.history.append((transition, outcome, self._lc_state.name))
        return self._lc_state

    def _transition(self, transition: str) -> State:
        src, hook, dst, busy = TRANSITIONS[transition]
        self._check(transition, (src,))
        try:
            r = self._call(hook, busy)
        except BaseException as e:  # KeyboardInterrupt in a hook: torque off, error processing, then raise
            self.last_error = f"{hook} interrupted ({type(e).__name__})"
            self._note(transition, "ERROR")
            self._process_error(src)
            raise
        if r is SUCCESS:
            self._lc_state = dst
            if dst is ACTIVE:
                self.estopped = False  # the drives were switched on again, on purpose
                self._lc_zeros()  # what a write after an e-stop sends: allocated now, not in the loop
            return self._note(transition, "SUCCESS")
        if r is FAILURE:
            return self._note(transition, f"FAILURE ({self.last_error})")
        self._note(transition, f"ERROR ({self.last_error})")
        return self._process_error(src)

    def _process_error(self, previous: State) -> State:
        """Torque off, then on_error: UNCONFIGURED on SUCCESS, else FINALIZED."""
        self._estop_quietly()
        cause, exc = self.last_error, self.last_exception
        try:
            r = self._call("on_error", "ERRORPROCESSING", previous)
        except BaseException:
            self._lc_state = FINALIZED
            self.last_error, self.last_exception = f"{cause}; then on_error interrupted", exc
            self._note("on_error", "ERROR (interrupted)")
            raise
        self._lc_state = UNCONFIGURED if r is SUCCESS else FINALIZED
        outcome = "SUCCESS" if r is SUCCESS else f"{r.name} ({self.last_error})"
        if r is not SUCCESS:
            cause = f"{cause}; then {self.last_error}"
        self.last_error, self.last_exception = cause, exc  # what went wrong first stays the cause
        return self._note("on_error", outcome)

    def _estop_quietly(self) -> None:
        try:
            self.estop()
        except Exception as e:  # noqa: BLE001 - the state change must still happen; the failure is kept
            self.last_error = f"{self.last_error}; on_estop raised {type(e).__name__}: {e}"

    # -- transitions
    def configure(self) -> State:
        """UNCONFIGURED -> INACTIVE: open the communication, check the hardware."""
        return self._transition("configure")

    def activate(self) -> State:
        """INACTIVE -> ACTIVE: power the drives; read/write allowed from now on."""
        return self._transition("activate")

    def deactivate(self) -> State:
        """ACTIVE -> INACTIVE: the drives stop applying torque (communication stays up)."""
        return self._transition("deactivate")

    def cleanup(self) -> State:
        """INACTIVE -> UNCONFIGURED: release the communication (configure may follow again)."""
        return self._transition("cleanup")

    def error(self, cause: str) -> State:
        """The driver found its hardware broken (ros2_control's ``error()``): torque off, then
        on_error -> UNCONFIGURED (FINALIZED if on_error fails)."""
        self._check("error", (UNCONFIGURED, INACTIVE, ACTIVE))
        previous = self._lc_state
        self.last_error, self.last_exception = str(cause), None
        self._note("error", f"ERROR ({cause})")
        return self._process_error(previous)

    def shutdown(self) -> State:
        """Any state -> FINALIZED, walking down (deactivate, cleanup, then on_shutdown); always
        ends FINALIZED, with the drives e-stopped if something on the way failed (last_error)."""
        if self._lc_state is FINALIZED:
            return FINALIZED
        self._check("shutdown", (UNCONFIGURED, INACTIVE, ACTIVE))
        problems = []
        if self._lc_state is ACTIVE:
            if self.deactivate() is not INACTIVE:
                problems.append(self.last_error)
            if self._lc_state is ACTIVE:
                self._estop_quietly()  # the drives would not deactivate: cut them
        if self._lc_state is INACTIVE and self.cleanup() is not UNCONFIGURED:
            problems.append(self.last_error)
        if self._lc_state is not FINALIZED:  # (error processing on the way may have finalized it)
            try:
                r = self._call("on_shutdown", "SHUTTINGDOWN")
            except BaseException:
                self._estop_quietly()
                self._lc_state = FINALIZED
                self._note("shutdown", "ERROR (interrupted)")
                raise
            if r is not SUCCESS:
                self._estop_quietly()
                problems.append(self.last_error)
            self._lc_state = FINALIZED
            self._note("shutdown", "SUCCESS" if r is SUCCESS else f"{r.name} ({self.last_error})")
        self.last_error = "; ".join(p for p in problems if p) or None
        return FINALIZED

    def close(self) -> None:
        """``shutdown()`` (idempotent)."""
        self.shutdown()

    def estop(self) -> None:
        """Emergency stop, from any state: latched (every later write sends zero torque) and the
        driver's on_estop called; its exception, if any, is raised (the latch holds)."""
        self.estopped = True
        self.on_estop()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


class LegacyHardware(HardwareLifecycle):
    """An object with the interface before the lifecycle (read, write, estop, n_joints; close and
    fault optional) behind the lifecycle: configure, activate, deactivate and cleanup do nothing
    (ControlLoop used it as it came, and never closed it), ``on_estop`` is its ``estop()`` and
    ``on_shutdown`` its ``close()`` (if it has one)."""

    def __init__(self, hw):
        self.hw = hw
        self.n_joints = int(hw.n_joints)

    @property
    def torque_limit(self) -> float:
        return float(self.hw.torque_limit)

    def read(self):
        return self.hw.read()

    def write(self, tau) -> None:
        self.hw.write(tau)

    def on_estop(self) -> None:
        self.hw.estop()

    def on_shutdown(self):
        close = getattr(self.hw, "close", None)
        if close is not None:
            close()
        return SUCCESS
