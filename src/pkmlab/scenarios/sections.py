"""The tables of a scenario file, one pydantic model per section, with the bounds each key accepts.

``Spec`` is their base: an unknown key is refused (``extra="forbid"``), values are checked in
pydantic's strict mode (a string is not a number), a built table is frozen, and NaN and infinity
are refused. Units as the keys say (SI): ``PlantSpec.Ts`` [s] in [1e-6, 0.1], ``mass_error`` /
``inertia_error`` as fractions (0.1 = 10 % heavier than the controllers believe),
``TrajectorySpec.peak_acceleration_g`` [G], ``ProtocolSpec.payload_kg`` [kg] and
``settle_time_s`` [s]; ``[plant.passive_friction]`` (the passive joints' friction, N m and
N m s/rad: plant/passive_friction.py), ``[plant.play]`` (play in the elastic transmissions, rad:
plant/play.py) and ``[plant.structure]`` (a compliant plate mount, N/m or Hz: plant/structure.py) are
absent unless given. The whole document, ``Scenario``, and how it is loaded, copied and resolved
are in ``schema.py``; the values inside the free tables (``params``, ``gains``, ``actuator``, ...)
are checked when the scenario is resolved.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

NAME_RE = r"^[A-Za-z][A-Za-z0-9_.+-]*$"
Table = dict[str, Any]


class Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


class RobotSpec(Spec):
    preset: str | None = None
    family: str | None = None
    name: str | None = None
    params: Table = Field(default_factory=dict)


class PlantSpec(Spec):
    model: str = "rigid"
    Ts: float = Field(ge=1e-6, le=0.1)
    substeps: int = Field(default=4, ge=1, le=1000)  # how many a scenario needs is measured: analysis/substeps.py
    params: Table = Field(default_factory=dict)
    actuator: Table = Field(default_factory=dict)
    encoder: Table = Field(default_factory=dict)
    mass_error: float = Field(default=0.0, gt=-1.0, le=10.0)
    inertia_error: float = Field(default=0.0, gt=-1.0, le=10.0)
    faults: list[Table] = Field(default_factory=list, max_length=1000)
    passive_friction: Table | None = None  # [plant.passive_friction]: plant/passive_friction.py (absent: none)
    play: Table | None = None  # [plant.play]: plant/play.py, the elastic plants only (absent: none)
    structure: Table | None = None  # [plant.structure]: plant/structure.py, the Delta plants only (absent: none)


class TrajectorySpec(Spec):
    kind: str
    peak_acceleration_g: float = Field(ge=1e-6, le=1000.0)  # below 1e-6 G the timing overflows
    cycles: int | None = Field(default=None, ge=1, le=10_000)
    params: Table = Field(default_factory=dict)


class EstimatorSpec(Spec):
    kind: str
    params: Table = Field(default_factory=dict)


class ControllerSpec(Spec):
    name: str = Field(pattern=NAME_RE, max_length=64)
    kind: str
    description: str = ""
    gains: Table = Field(default_factory=dict)
    model: Table = Field(default_factory=dict)
    estimator: EstimatorSpec | None = None


class ProtocolSpec(Spec):
    payload_kg: float = Field(default=0.0, ge=0.0, le=1000.0)
    settle_time_s: float = Field(default=0.0, ge=0.0, le=60.0)
    seed: int = Field(default=0, ge=0, lt=2**63)


class StepSpec(Spec):
    name: str = Field(pattern=NAME_RE, max_length=64)
    kind: Literal["kffc_sweep", "estimator_study"]
    controller: str
    params: Table = Field(default_factory=dict)


class RatioSpec(Spec):
    label: str
    num: str
    den: str


class ComparisonSpec(Spec):
    paper: str | None = None
    title: str | None = None
    table: str | None = None
    figures: list[int] = Field(default_factory=list)
    columns: dict[str, str] = Field(default_factory=dict)
    ratios: list[RatioSpec] = Field(default_factory=list)
    change_from: str | None = None


class MetricsSpec(Spec):
    space: Literal["auto", "joint", "cartesian"] = "auto"
    """Which errors: "joint" (Table III: degrees, per joint, stop points) or "cartesian" (Tables IV-V:
    mm, per axis, RMSE of the plate position); "auto": joint for a five-bar, cartesian for the Delta
    family (a five-bar has no Cartesian estimate: its controllers work in joint space)."""
    window: Literal["auto", "run", "trajectory"] = "auto"
    """Over which samples: the whole "run" (the hold at the start point included) or the
    "trajectory" (t >= protocol.settle_time_s); "auto": the paper's (run for Table III, trajectory
    for Tables IV-V)."""


class OutputSpec(Spec):
    signals_decimation: int = Field(default=1, ge=1, le=10_000)
    figure_formats: list[Literal["png", "pdf", "svg"]] = Field(default_factory=lambda: ["png"])
    figures: bool = True
    """false: no figures and no animation (the run folder holds its signals, metrics and report:
    ``pkmlab reproduce``'s rigid twins, whose figures ``pkmlab run NAME --set 'plant.model="rigid"' --set
    'plant.params={}'`` draws)."""
    animation: bool = True
    """figures/animation.gif, the robot following its trajectory (report/figures/animation.py, docs/animation.md)."""
    animation_frames: int = Field(default=60, ge=2, le=500)
    """Frames of the animation (20 a second of the GIF: 60 play in 3 s)."""
    animation_error_scale: float | None = Field(default=None, gt=0.0, le=1e6)
    """N: the errors drawn x N (absent: chosen so the error shows, 1, 2 or 5 x 10^k)."""
    animation_controller: str | None = Field(default=None, pattern=NAME_RE, max_length=64)
    """The controller animated (absent: the comparison's first column, else the first controller)."""
