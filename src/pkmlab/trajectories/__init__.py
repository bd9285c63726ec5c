"""Motion laws, Cartesian pick-and-place paths, the 100 G vertical oscillation, and their joint references."""

from .cartesian import CartesianTrajectory, Segment, dwell, scale_to_peak_acceleration
from .fourier import FourierTrajectory, Hold
from .motion_laws import Cycloidal, DoubleS, Polynomial7
from .pick_and_place import (
    PickAndPlace, delta_adept_cycle, par2_pick_and_place, r4_pick_and_place, unit_peak_acceleration,
)
from .reference import Reference, joint_reference
from .vertical import VerticalOscillation, vertical_100g

__all__ = [
    "CartesianTrajectory", "Segment", "dwell", "scale_to_peak_acceleration", "Cycloidal", "DoubleS", "Polynomial7",
    "PickAndPlace", "par2_pick_and_place", "r4_pick_and_place", "delta_adept_cycle", "unit_peak_acceleration",
    "Reference", "joint_reference", "VerticalOscillation", "vertical_100g", "FourierTrajectory", "Hold",
]
