"""Robot models: frozen parameter objects plus the functions of their kinematics and dynamics."""

from .delta_family import Delta, DeltaFamily, DeltaFamilyParams, DeltaParams, R4, R4Params, delta_params, r4_params
from .par2 import Par2, Par2Params, Par2Workspace

__all__ = ["Par2", "Par2Params", "Par2Workspace", "DeltaFamily", "DeltaFamilyParams", "R4", "R4Params", "Delta", "DeltaParams",
           "r4_params", "delta_params"]
