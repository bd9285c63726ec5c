"""What a control loop sees of a robot: the I/O of a real-time target.

A ``HardwareInterface`` is the boundary where a real robot's drives would be. pkmlab's
``ControlLoop`` (realtime/loop.py) runs the simulations' own observer, controller and
supervisor objects against one, at a fixed period. Implementations: ``SimulatedHardware``
(a pkmlab plant in the same process, stepped one period per write), ``UdpHardware`` (the
virtual target over UDP, realtime/udp_hardware.py), and a user's own drives. Each follows the
lifecycle of realtime/lifecycle.py (ros2_control's: configure, activate, deactivate, cleanup;
``HardwareLifecycle``); an object with only the methods of ``HardwareInterface`` below (the
interface before the lifecycle) still runs in ControlLoop, wrapped in ``LegacyHardware``. See
docs/hardware.md, also for how a fieldbus driver plugs in.

Units: seconds, radians, N.m.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np


@dataclass
class Sample:
    """One encoder reading.

    t: the sample's timestamp [s] on the robot's clock (monotonic);
    q: the encoder angles [rad], shape (n_joints,);
    seq: the sample's sequence number (increases by one per sample the robot takes);
    fresh: True when this sample was not returned by an earlier ``read`` (False: the robot
    sent nothing new since, the loop is working on a stale sample);
    truth: the simulated robot's true state for logging only (a dict of arrays, e.g.
    {"q": ..., "qd": ..., "x": ..., "tau": ...}) or None for a real robot. Controllers never
    see it."""

    t: float
    q: np.ndarray
    seq: int
    fresh: bool
    truth: dict | None = None


@runtime_checkable
class HardwareInterface(Protocol):
    """The drives and encoders of one robot: what ControlLoop calls while it runs (a
    ``HardwareLifecycle`` has these, and the transitions around them)."""

    n_joints: int
    torque_limit: float
    """[N.m] the drives' own clip, for the supervisor's default limit."""

    def read(self) -> Sample:
        """The newest encoder sample; never blocks for longer than a small fraction of a period."""

    def write(self, tau: np.ndarray) -> None:
        """Send the torques [N.m] (n_joints,) to the drives; never blocks. The array is the loop's,
        rewritten every period: copy it to keep it past the call."""

    def estop(self) -> None:
        """Emergency stop: the drives stop applying torque (and stay stopped)."""

    def close(self) -> None:
        """Release the connection (idempotent). A closed interface applies no torque."""
