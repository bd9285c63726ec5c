"""Estimators: what the controllers know of the robot's velocity, from encoder angles only."""

from .velocity import BackwardDifference, HGOGains, HighGainObserver

__all__ = ["BackwardDifference", "HGOGains", "HighGainObserver"]
