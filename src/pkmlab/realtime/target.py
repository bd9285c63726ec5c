"""The virtual target: a pkmlab plant in its own process, stepped in real time, behind UDP.

Two ends, as the paper's host and target PCs (messages: ``pkmlab.realtime.protocol``):

* ``TargetServer`` (``pkmlab target serve``) owns the simulated robot. Every control period,
  against ``time.monotonic`` (sleep, then spin for the last part), it takes the newest valid
  COMMAND's torques, steps the plant one period and sends a STATE (encoder angles, and the true
  state for the log) to the controller.
* ``UdpHardware`` is the controller's side: a ``HardwareInterface`` for ``ControlLoop``;
  ``run_against_target`` (``pkmlab target run``) runs a scenario's controllers through it and
  writes a run folder like a simulation's.

Where the code is: ``target_server`` (the target: ``TargetServer``, its session, ``serve``),
``target_period`` and ``target_kernels`` (the target's period compiled), ``udp_hardware`` (the
controller's side: ``UdpHardware``, ``TargetError``), ``target_run``
(``run_against_target``), ``link`` (what both ends share: the default watchdog). Every name is
importable from here as before.
"""

from __future__ import annotations

from .address import RCVBUF, bind_udp, is_loopback, parse_target, resolve_address
from .link import DEFAULT_WATCHDOG_S, _is_loopback, _Ring
from .target_run import _only, _realtime_section, _rehearse, _supervisor, run_against_target
from .target_server import (HELD_STATE_EVERY_S, IDLE_POLL_S, PHASE_WINDOW, TargetCounters, TargetServer, load_scenario,
                            scenario_plant, serve)
from .udp_hardware import DEFAULT_CONNECT_TIMEOUT_S, WAIT_NOTICE_S, TargetError, UdpHardware

__all__ = [
    "TargetServer", "TargetCounters", "serve", "scenario_plant", "load_scenario", "HELD_STATE_EVERY_S", "IDLE_POLL_S",
    "PHASE_WINDOW", "UdpHardware", "TargetError", "DEFAULT_CONNECT_TIMEOUT_S", "WAIT_NOTICE_S", "run_against_target",
    "_supervisor", "_rehearse", "_realtime_section", "_only", "DEFAULT_WATCHDOG_S", "_is_loopback", "_Ring",
    # re-exported from address
    "RCVBUF", "bind_udp", "is_loopback", "parse_target", "resolve_address",
]
