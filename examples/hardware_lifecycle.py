"""The hardware lifecycle (pkmlab.realtime.lifecycle, after ros2_control) against the simulated
robot: the whole lifecycle by hand, a run of ControlLoop, a drive that will not activate, and an
encoder link that fails in the middle of the run.

    PYTHONPATH=src python examples/hardware_lifecycle.py [--periods N]

Prints the states and each run's stop cause; exits 0 when every step went as this file expects
(the test suite runs it: tests/test_hardware_lifecycle.py).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

import numpy as np

from pkmlab.realtime.lifecycle import FAILURE, HardwareError
from pkmlab.realtime.loop import ControlLoop
from pkmlab.realtime.simulated import SimulatedHardware
from pkmlab.scenarios.schema import Scenario
from pkmlab.simulation.closed_loop import default_supervisor
from pkmlab.studies.pipeline import build, make_controller, make_observer, make_plant
from pkmlab.trajectories import Reference


class DriveWillNotEnable(SimulatedHardware):
    """A drive whose CiA 402 state machine stops short of "Operation enabled": activate fails."""

    def on_activate(self):
        self.last_error = "drive 2 stuck in 'Switched on' (statusword 0x0233), not 'Operation enabled'"
        return FAILURE


class EncoderDropsOut(SimulatedHardware):
    """An encoder link that fails at its ``fail_at``-th read (a lost fieldbus frame)."""

    fail_at = 40

    def read(self):
        if self.reads == self.fail_at:
            raise OSError("encoder frame lost (working counter 0, expected 3)")
        return super().read()


def _setup(periods: int):
    b = build(Scenario.builtin("par2-20g"))
    rc = next(c for c in b.resolved.controllers if c.name == "dual_mode")
    ref = b.reference()
    ref = Reference(*(getattr(ref, f.name)[:periods] for f in dataclasses.fields(ref)))

    def loop(hw_cls):
        plant = make_plant(b)
        hw = hw_cls(plant, q0=ref.q[0], qd0=ref.qd[0])
        # logical plant time: any period works; "continue" so that a loaded machine does not stop it
        return ControlLoop(hw, make_observer(b, rc), make_controller(b, rc), default_supervisor(plant), ref,
                           period_s=2e-3, realtime=False, overrun_policy="continue", hold_s=0.005), hw, plant

    return loop


def _lifecycle(entries) -> str:
    return "; ".join(f"{t} {outcome}" for t, outcome, _ in entries)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--periods", type=int, default=200, help="periods of the reference to run (default 200)")
    args = ap.parse_args(argv)
    loop_of = _setup(args.periods)
    ok = True

    print("1. the whole lifecycle by hand")
    _, hw, _ = loop_of(SimulatedHardware)
    states = [hw.state.name]
    for step in (hw.configure, hw.activate):
        states.append(step().name)
    s = hw.read()
    hw.write(np.zeros(hw.n_joints))
    for step in (hw.deactivate, hw.cleanup):
        states.append(step().name)
    hw.close()
    states.append(hw.state.name)
    print("   " + " -> ".join(states) + f" (read q = {np.round(s.q, 4)} rad, one write)")
    ok &= states == ["UNCONFIGURED", "INACTIVE", "ACTIVE", "INACTIVE", "UNCONFIGURED", "FINALIZED"]

    print("2. a run of ControlLoop: it configures, activates, runs, deactivates and cleans up")
    loop, hw, _ = loop_of(SimulatedHardware)
    res = loop.run()
    print(f"   result: {res.result}; {res.timing.periods_run} periods; lifecycle: {_lifecycle(res.lifecycle)}")
    ok &= res.ok and hw.state.name == "UNCONFIGURED"

    print("3. a failure in activate: the run does not start")
    loop, hw, plant = loop_of(DriveWillNotEnable)
    try:
        loop.run()
        ok = False
        print("   (the run started: unexpected)")
    except HardwareError as e:
        print(f"   activate failed: {e}")
    print(f"   writes to the plant: {hw.writes}; state {hw.state.name}; lifecycle: {_lifecycle(hw.history)}")
    ok &= hw.writes == 0 and hw.state.name == "UNCONFIGURED"

    print("4. a failure mid-run: an emergency stop with its cause; deactivate and cleanup still run")
    loop, hw, _ = loop_of(EncoderDropsOut)
    EncoderDropsOut.fail_at = min(40, args.periods // 2)
    res = loop.run()
    print(f"   result: {res.result}")
    print(f"   stopped at t = {res.estop['time_s']:.4f} s after {res.timing.periods_run} periods; e-stopped: "
          f"{hw.estopped}; lifecycle: {_lifecycle(res.lifecycle)}; state {hw.state.name}")
    ok &= (not res.ok and res.hardware_error is not None and hw.estopped and hw.state.name == "UNCONFIGURED"
           and [t for t, *_ in res.lifecycle][-2:] == ["deactivate", "cleanup"])

    print("all as expected" if ok else "NOT as expected")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
