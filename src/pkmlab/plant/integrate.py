"""Pieces of the fixed-step RK4 that every plant shares.

Each plant writes its own sub-step loop calling its derivative directly (a compiled function
passed as an argument does not survive numba's on-disk cache across processes), using these
helpers for the arithmetic:

    k1 = f(y);  k2 = f(y + dt/2 k1);  k3 = f(y + dt/2 k2);  k4 = f(y + dt k3)
    y += dt/6 (k1 + 2 k2 + 2 k3 + k4)
"""

import numpy as np
from numba import njit

from .base import PLANT_NONFINITE as NONFINITE


@njit(cache=True)
def axpy(y, a, k, out):
    """out = y + a k."""
    for i in range(y.shape[0]):
        out[i] = y[i] + a * k[i]


@njit(cache=True)
def rk4_combine(y, dt, k1, k2, k3, k4):
    """y += dt/6 (k1 + 2 k2 + 2 k3 + k4); returns NONFINITE if y stops being finite, else 0."""
    for i in range(y.shape[0]):
        y[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        if not np.isfinite(y[i]):
            return NONFINITE
    return 0
