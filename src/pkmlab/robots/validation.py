"""Input checks shared by the robot models."""

import numpy as np


def as_vec(v, n: int, name: str) -> np.ndarray:
    """``v`` as a float 1-D array of n finite values, or a ValueError naming it."""
    a = np.asarray(v, dtype=float)
    if a.shape != (n,):
        raise ValueError(f"{name} must be a 1-D array of {n} values, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} has a non-finite value: {a}")
    return a
