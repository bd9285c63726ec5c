"""The records a building block declares about itself, so that a scenario file can name it.

Each module of ``control/``, ``estimation/``, ``plant/`` and ``trajectories/`` that provides
something a scenario may name lists it in a module-level ``BLOCKS`` tuple of these records, next to
the code; ``scenarios.registry`` collects them. Adding a controller is therefore one module in
``control/`` (its gains dataclass, its controller, and its ``BLOCKS``), a plant variant one module
in ``plant/``. This module depends on nothing in pkmlab, so every layer can import it.

Families: ``five_bar`` (planar, 2 joints, joint-space controllers: PAR2) and ``delta`` (the Delta
family: n >= 3 legs, 3 translations, Cartesian-space controllers: R4, Delta).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable


@dataclass(frozen=True)
class ControllerKind:
    """A controller a scenario can name: ``build(gains, model, Ts, robot)`` -> an object with
    reset() / step(q, estimate, ref) -> tau / signals() (see ``simulation.closed_loop.simulate``);
    ``gains`` is its frozen gains dataclass, ``model`` its own model dataclass (or None), ``robot``
    the nominal robot model, ``estimator`` the estimator kind it takes by default; ``reports``: gains
    fields the run's metrics carry (e.g. the feedforward's K_ffc, which the report and the comparisons
    read), whether or not a derived step set them."""

    family: str
    kind: str
    gains: type
    build: Callable
    model: type | None = None
    estimator: str = ""
    description: str = ""
    reports: tuple[str, ...] = ()


@dataclass(frozen=True)
class EstimatorKind:
    """``build(params, Ts, robot)`` -> an observer with reset(q0, qd0) / update(q)."""

    family: str
    kind: str
    params: type | None
    build: Callable
    label: str


@dataclass(frozen=True)
class TrajectoryKind:
    """``make(peak_acceleration_g, n_cycles, **params)`` -> a PickAndPlace (pick-and-place cycles,
    with stop windows), or without cycles ``make(peak_acceleration_g, **params)`` -> a trajectory
    with ``sample(t)``, ``duration`` and ``dim``. ``shape`` chooses the figures: "cycle" or
    "oscillation". Its keyword parameters are the scenario's ``[trajectory.params]``."""

    family: str
    kind: str
    make: Callable
    cycles: bool
    shape: str
    description: str = ""


@dataclass(frozen=True)
class PlantKind:
    """A simulated robot a scenario can name in ``plant.model``: ``build(robot, Ts, substeps,
    actuator, encoder, seed, params)`` -> a Plant (reset / measure / step / true_state); ``params``
    its own parameter dataclass (``[plant.params]``), or None."""

    family: str
    kind: str
    build: Callable
    params: type | None = None
    description: str = ""
