"""The plant interface: what the closed loop sees of a (simulated or real) robot.

A plant takes torque commands and gives encoder readings, one control period at a time,
like the I/O of a real-time target. Its true state is available for logging and metrics
only; controllers never receive it. Implementations: ``Par2Plant`` (analytical model,
RK4); later a MuJoCo plant and a hardware bridge with the same methods.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

# Status codes returned by Plant.step (0 = OK).
PLANT_OK = 0
PLANT_LEFT_WORKSPACE = 1
PLANT_SINGULAR = 2
PLANT_NONFINITE = 3

STATUS_NAMES = {
    PLANT_OK: "ok",
    PLANT_LEFT_WORKSPACE: "plant left the workspace",
    PLANT_SINGULAR: "plant reached a singularity",
    PLANT_NONFINITE: "plant state became non-finite",
}


@dataclass
class PlantState:
    """True state at the current sample (SI): joint angles/velocities, applied torques, plate
    position and acceleration, the work done by the motor torques since reset (and the plate
    velocity where the plant integrates it)."""

    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    x: np.ndarray
    xdd: np.ndarray
    work: float
    xd: np.ndarray | None = None
    """plate velocity [m/s], where the plant's state has it (Delta family)."""


class Plant(Protocol):
    n_joints: int
    n_dof: int
    Ts: float
    t: float

    def reset(self, q0: np.ndarray, qd0: np.ndarray | None = None) -> None: ...

    def measure(self) -> np.ndarray:
        """Encoder angles [rad] at the current sample."""

    def step(self, u: np.ndarray) -> int:
        """Send the torque command u [N.m] and advance one control period; returns a status code."""

    def true_state(self) -> PlantState: ...

    @property
    def torque_limit(self) -> float: ...
