"""Robot models: frozen parameter objects plus the functions of their kinematics and dynamics."""

from .par2 import Par2, Par2Params, Par2Workspace

__all__ = ["Par2", "Par2Params", "Par2Workspace"]
