"""Motion laws, Cartesian pick-and-place paths, and their joint references."""

from .cartesian import CartesianTrajectory, Segment, dwell, scale_to_peak_acceleration
from .motion_laws import Cycloidal, DoubleS, Polynomial7
from .pick_and_place import PickAndPlace, par2_pick_and_place
from .reference import Reference, joint_reference

__all__ = [
    "CartesianTrajectory", "Segment", "dwell", "scale_to_peak_acceleration", "Cycloidal", "DoubleS", "Polynomial7",
    "PickAndPlace", "par2_pick_and_place", "Reference", "joint_reference",
]
