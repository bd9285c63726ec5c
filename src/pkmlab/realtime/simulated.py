"""A pkmlab plant as a ``HardwareInterface``, in the same process: the ControlLoop without a
network (tests, dry runs, the loop's own overhead).

Each ``write(tau)`` advances the plant one control period Ts with the torque tau [N.m] (the
plant's own drives add their delay, saturation and current-loop lag); each ``read()`` takes an
encoder sample of the plant as it is, as an encoder card read directly on a real-time target
does. The plant's time is logical: a loop may run at any wall-clock period, the plant still
advances Ts per write.

The lifecycle (realtime/lifecycle.py): ``configure`` resets the plant to q0 (if given) and loads
its compiled functions; ``activate`` switches the drives on; ``deactivate`` off (no write is
accepted until the next ``activate``); ``cleanup`` forgets the last sample.

Faults for tests of the loop: ``delay_s`` (a stall inside ``write``: for overrun tests) and
``freeze_after`` (the encoder link goes quiet: every later ``read`` repeats the last sample with
``fresh = False``, for the watchdog), ``corrupt`` (a function that may alter a sample's angles,
e.g. put a NaN in them).
"""

from __future__ import annotations

import copy
import time
from typing import Callable

import numpy as np

from ..plant.base import PLANT_OK, STATUS_NAMES
from ..validation import check_choice, check_int, check_nonnegative
from .interface import Sample
from .lifecycle import SUCCESS, HardwareLifecycle

SAMPLE_CLOCKS = ("plant", "wall")


class SimulatedHardware(HardwareLifecycle):
    """``plant`` (any pkmlab Plant) behind the HardwareInterface, with the lifecycle.

    sample_clock: the Sample's timestamp t [s]: "plant" (plant.t, the simulated robot's clock)
    or "wall" (time.monotonic()).
    q0, qd0: if given, ``configure`` resets the plant to q0 [rad] (velocity qd0 [rad/s]);
    otherwise it is used in the state it is in.
    delay_s: a stall [s] in each write (after the plant step): a number, or a function of the
    write's index (0, 1, ...) giving it.
    freeze_after: after this many samples, reads give the last sample again, not fresh (the
    plant keeps moving under the writes).
    corrupt: f(read_index, q) -> q, applied to every new sample's angles (a copy).

    ``estop()`` makes every later write apply zero torque (through the plant's drives, so their
    delay and current-loop lag still shape the decay). If the plant fails (leaves its workspace,
    a singularity, a non-finite state), ``fault`` names it, the plant is not stepped again and
    every later sample reads NaN, which the supervisor stops on.
    """

    def __init__(self, plant, *, sample_clock: str = "plant", q0=None, qd0=None,
                 delay_s: float | Callable[[int], float] = 0.0, freeze_after: int | None = None,
                 corrupt: Callable[[int, np.ndarray], np.ndarray] | None = None):
        check_choice("SimulatedHardware", "sample_clock", sample_clock, SAMPLE_CLOCKS)
        if not callable(delay_s):
            check_nonnegative("SimulatedHardware", "delay_s", delay_s, "s")
        if freeze_after is not None:
            check_int("SimulatedHardware", "freeze_after", freeze_after, 0)
        self.plant = plant
        self.n_joints = int(plant.n_joints)
        self.sample_clock = sample_clock
        self.delay_s = delay_s
        self.freeze_after = freeze_after
        self.corrupt = corrupt
        self.q0 = None if q0 is None else np.array(q0, dtype=float)
        self.qd0 = None if qd0 is None else np.array(qd0, dtype=float)
        self.reads = 0
        self.writes = 0
        self.estop_calls = 0
        self.torque_on = False
        """the drives are switched on (ACTIVE)"""
        self.fault: str | None = None
        self._last: Sample | None = None
        self._zero = np.zeros(self.n_joints)

    # -- the lifecycle
    def on_configure(self):
        if self.q0 is not None:
            self.plant.reset(self.q0.copy(), None if self.qd0 is None else self.qd0.copy())
        self._warm_up()
        return SUCCESS

    def on_activate(self):
        self.torque_on = True
        return SUCCESS

    def on_deactivate(self):
        self.torque_on = False
        return SUCCESS

    def on_cleanup(self):
        self._last = None
        return SUCCESS

    def on_error(self, previous_state):
        self.torque_on = False
        self._last = None
        return SUCCESS

    def on_estop(self) -> None:
        self.estop_calls += 1
        self.torque_on = False

    def _warm_up(self) -> None:
        """Step a copy of the plant once, so that its compiled functions are loaded now and not in
        the loop's first period (a first call of a numba function costs tens of ms)."""
        try:
            twin = copy.deepcopy(self.plant)
            twin.true_state()
            twin.measure()
            twin.step(self._zero)
        except Exception:  # noqa: BLE001 - only an optimisation; the real plant is untouched
            pass

    @property
    def torque_limit(self) -> float:
        return float(self.plant.torque_limit)

    @property
    def saturated(self) -> bool:
        """Whether a command reached the plant's torque limit (its drives' record)."""
        return bool(getattr(self.plant, "saturated", False))

    def read(self) -> Sample:
        """A new encoder sample of the plant (seq = the number of samples taken before it), with
        its true state {q, qd, tau, x, xdd, work, (xd)} as ``truth``."""
        if self.freeze_after is not None and self.reads >= self.freeze_after and self._last is not None:
            s = self._last
            return Sample(s.t, s.q, s.seq, False, s.truth)
        st = self.plant.true_state()
        q = self.plant.measure().copy()  # the plant reuses its measurement buffer
        if self.fault is not None:
            q[:] = np.nan
        if self.corrupt is not None:
            q = np.asarray(self.corrupt(self.reads, q), dtype=float)
        truth = {"q": st.q, "qd": st.qd, "tau": st.tau, "x": st.x, "xdd": st.xdd, "work": st.work}
        if st.xd is not None:
            truth["xd"] = st.xd
        t = float(self.plant.t) if self.sample_clock == "plant" else time.monotonic()
        s = Sample(t, q, self.reads, True, truth)
        self.reads += 1
        self._last = s
        return s

    def write(self, tau) -> None:
        """Step the plant one period with tau [N.m] (zero after an e-stop; the plant is not
        stepped once failed), then stall for delay_s."""
        i = self.writes
        self.writes = i + 1
        if self.fault is None:
            st = self.plant.step(self._zero if self.estopped else np.asarray(tau, dtype=float))
            if st != PLANT_OK:
                self.fault = STATUS_NAMES.get(st, f"plant status {st}")
        d = self.delay_s(i) if callable(self.delay_s) else self.delay_s
        if d > 0:
            time.sleep(d)
