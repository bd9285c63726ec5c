"""Pick-and-place cycles of the paper (Figs 8 and 11)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .cartesian import CartesianTrajectory, Segment, dwell, scale_to_peak_acceleration
from .motion_laws import DoubleS, Polynomial7


@dataclass(frozen=True)
class PickAndPlace:
    """A cycle repeated ``n_cycles`` times, with the windows where the robot must stand still."""

    trajectory: CartesianTrajectory
    stop_windows: tuple[tuple[float, float], ...]
    """(t0, t1) [s]: the stop-point windows over which the stop-point error is measured."""
    cycle_time: float
    n_cycles: int

    def stop_mask(self, t: np.ndarray) -> np.ndarray:
        m = np.zeros(t.shape, dtype=bool)
        for a, b in self.stop_windows:
            m |= (t >= a) & (t <= b)
        return m


def par2_pick_and_place(
    peak_acceleration_g: float = 20.0,
    n_cycles: int = 3,
    centre=(0.0, -0.70),
    lift_ratio: float = 0.10,
    move_time: float = 0.125,
    cycle_time: float = 0.4,
    law: DoubleS | Polynomial7 | None = None,
) -> PickAndPlace:
    """The 2D pick-and-place of Table III / Figs 8-10 (plane xOz).

    Each cycle: an arch from the left point to the right point in ``move_time`` (lift
    ``lift_ratio`` times the stroke), a dwell until ``cycle_time / 2``, the arch back, a
    dwell until ``cycle_time``. With the defaults the dwell windows of the paper,
    t in [0.125, 0.175] s and [0.325, 0.375] s of each cycle, are the first 50 ms after
    each arrival. The timing is kept and the stroke is scaled so that the peak Cartesian
    acceleration is ``peak_acceleration_g`` (the paper gives no stroke; at 20 G it comes
    out at about 0.4 m).

    ``centre`` [m] is the middle of the stroke, chosen where the PAR2 joints swing
    over about 20-60 deg (paper's Fig. 8).
    """
    if n_cycles < 1:
        raise ValueError(f"n_cycles must be >= 1, got {n_cycles}")
    if not 0 < move_time < cycle_time / 2:
        raise ValueError("move_time must be shorter than half the cycle")
    law = law or Polynomial7()
    c = np.asarray(centre, dtype=float)
    a = c + np.array([-0.5, 0.0])  # unit stroke, scaled below
    b = c + np.array([0.5, 0.0])
    lift = np.array([0.0, lift_ratio])
    hold = cycle_time / 2 - move_time
    one = [
        Segment(a, b, move_time, lift, law),
        dwell(b, hold),
        Segment(b, a, move_time, lift, law),
        dwell(a, hold),
    ]
    traj = scale_to_peak_acceleration(
        CartesianTrajectory(tuple(one * n_cycles)), peak_acceleration_g, keep="timing", centre=c
    )
    windows = []
    for k in range(n_cycles):
        t0 = k * cycle_time
        windows.append((t0 + move_time, t0 + move_time + 0.05))
        windows.append((t0 + cycle_time / 2 + move_time, t0 + cycle_time / 2 + move_time + 0.05))
    return PickAndPlace(traj, tuple(windows), cycle_time, n_cycles)
