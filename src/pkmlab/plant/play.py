"""Play (backlash) in the elastic transmissions: a dead band of total width b_j [rad] in each actuated
joint's spring (E1 of ``plant/elastic.py``), a plant option of the elastic plants, off by default
(``ElasticDeltaPlant(..., play=...)``, ``ElasticPar2Plant(..., play=...)``, a scenario's
``[plant.play]``). The rigid plants have no transmission to put it in: they refuse it.

Units: rad, N.m, N.m.s/rad, J. Per joint j, with delta = theta_j - q_j the transmission's twist
(motor angle minus arm angle) and h_j = b_j / 2::

    tau_s = k dz(delta) + c g(delta) delta'                                             (P1)
    dz(delta) = delta - h (delta >= h), 0 (|delta| < h), delta + h (delta <= -h)        (P2)
    V(delta) = k int_0^delta dz = k/2 dz(delta)^2                                       (P3)
    loss' = c g(delta) delta'^2  (>= 0: the damping only dissipates)                    (P4)

(P1) replaces (E1); (P3) replaces E5's 1/2 k |theta - q|^2, (P4) its c |theta' - q'|^2.

Damping in the band: g = dz'(delta), so c acts in contact only (g = 1) and not in the gap (g = 0).
c models the structural damping of the clamped and bolted chain (``NOMINAL_DAMPING_RATIO``), which
needs the parts to be loaded against each other; in the gap only the grease's shear couples them,
orders of magnitude less. (Keeping c in the band would also couple the arm to the rotor there, which
hides the play's effect on the arm's free motion.)

Smoothing (what RK4 integrates): each corner of dz is blended over a width w_j = min(w, b_j)
(``smoothing`` w, default ``DEFAULT_SMOOTHING``) centred on +-h_j: with s = (|delta| - h + w/2) / w
in [0, 1],

    dz = sign(delta) w (s^3 - s^4 / 2),   g = dz' = 3 s^2 - 2 s^3                         (P5)
    V  = k w^2 (s^4 / 4 - s^5 / 10);  beyond the corner V = k ((|delta| - h)^2 / 2 + w^2 / 40)

so dz is C2 (its slope, the contact stiffness fraction g, rises as a smoothstep), exactly 0 in the
band |delta| <= h - w/2 and exactly delta -+ h beyond |delta| >= h + w/2: the static results (P2) hold
exactly outside the corners, and V differs from k/2 dz^2 there by the constant k w^2 / 40 (that is the
potential of the smoothed law, the one whose gradient the plant integrates: the energy balance is
exact with it). A C2 law keeps RK4 accurate as long as a corner spans a few sub-steps of the twist's
motion. The default w = 1e-4 rad (10 % of the plausible top width) was chosen by measuring R4 (Ts
1e-4 s, 4 sub-steps) with b = 1 mrad: replaying a 30 G run's torque commands open loop, 4 against 8
sub-steps changes the twist by 3e-5 rad with w = 1e-4 (4e-5 with w = 2e-5, 3e-6 with w = 3e-4) and the
plate position about twice what it does without play (~1e-5 m against ~6e-6 m, the open-loop
drift); under random torques
the energy balance closes to 3e-6 of the work at 4 sub-steps and 2e-9 at 8 (w = 2e-5: 4e-6 and 2e-6).
tests/test_play.py checks these bounds. A smaller w (a sharper corner) needs more sub-steps. Event
detection would be exact at any width but would break the fixed sub-step that the compiled loops, the
substeps analysis and the rate check share.

Plausible range. R4's motors are direct drives (no gearbox backlash): the play lumps the arm's hub
(key and clamp: a keyed hub with a sliding fit has ~10-20 um of clearance at the key, over a 10 mm
shaft radius ~1-2 mrad if not clamped; a clamped hub ~0) and the passive joints' clearances seen at the
arm (ball joints' radial clearances of 10-50 um over the arm's 0.1-0.3 m lever: 0.03-0.5 mrad). So
plausible 0 .. 1 mrad for a well-made direct-drive arm; a geared Delta's planetary gearbox adds its
backlash (precision planetaries 1-3 arcmin = 0.3-0.9 mrad, standard ones up to ~10 arcmin = 3 mrad).
Accepted: [0, ``MAX_WIDTH``] = [0, 0.05] rad. These clearance figures are from memory of catalogue
values (ball-joint and rod-end radial clearances, planetary gearbox backlash classes) and should be
checked against the parts' data sheets; none is measured.

The kernels read ``pack(params, n)`` at an offset o (``dead_zone``): [h_0 .. h_{n-1}, w_0 .. w_{n-1}].
The elastic plants append it last to their parameter vector e and store o in e[E_PLAY] (0: no play,
the kernels take the branch of E1 itself: bit for bit the plant without play).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from ..errors import ConfigError
from ..validation import check_in_range, fail, fmt

MAX_WIDTH = 0.05
"""[rad] the widest play accepted (plausible <= 1e-3 for a direct drive, module docstring)."""
DEFAULT_SMOOTHING = 1e-4
"""[rad] the default corner width w of (P5): the convergence test's choice (module docstring)."""
MAX_SMOOTHING = 1e-3
"""[rad] the widest corner accepted."""


@dataclass(frozen=True)
class PlayParams:
    """The play of every actuated joint's transmission (module docstring, P1-P5).

    width: b [rad], the dead band's total width, in [0, 0.05]: one value for every joint or one per joint
        (a list; plausible 0 .. 1e-3 for R4's direct drives). All 0: off (``active`` False).
    smoothing: w [rad] in (0, 1e-3], each corner's blend width (P5), capped at each joint's b.
    """

    width: Any = 0.0
    """b [rad]: a number (every joint) or a list (one per joint)."""
    smoothing: float = DEFAULT_SMOOTHING
    """w [rad]: the corners' blend width (P5)."""

    def __post_init__(self):
        """width a finite number or a non-empty list of them in [0, MAX_WIDTH] rad; smoothing in (0, MAX_SMOOTHING] rad."""
        w = self.width
        if isinstance(w, np.ndarray):
            w = tuple(w.tolist())
        if isinstance(w, list):
            w = tuple(w)
        values = w if isinstance(w, tuple) else (w,)
        if not values or not all(isinstance(x, numbers.Real) and not isinstance(x, (bool, np.bool_))
                                 and math.isfinite(x) and 0.0 <= x <= MAX_WIDTH for x in values):
            raise fail(self, "width", f"a value in [0.0, {fmt(MAX_WIDTH)}] rad, or a list of them (one per joint; "
                       "plausible <= 0.001)", self.width)
        object.__setattr__(self, "width", tuple(float(x) for x in w) if isinstance(w, tuple) else float(w))
        check_in_range(self, "smoothing", self.smoothing, 0.0, MAX_SMOOTHING, "rad")
        if not self.smoothing > 0.0:
            raise fail(self, "smoothing", f"a value in (0.0, {fmt(MAX_SMOOTHING)}] rad (0 would leave corners RK4 "
                       "cannot integrate)", self.smoothing)
        object.__setattr__(self, "smoothing", float(self.smoothing))

    @property
    def active(self) -> bool:
        """Whether any joint has play (inactive: the plant runs without the option)."""
        return any(x > 0.0 for x in (self.width if isinstance(self.width, tuple) else (self.width,)))

    def check_joints(self, n: int, owner="PlayParams") -> None:
        """ConfigError unless a per-joint width list has n values."""
        if isinstance(self.width, tuple) and len(self.width) != n:
            raise fail(owner, "width", f"one value, or {n} (one per joint of this {n}-joint robot)", self.width)

    def widths(self, n: int) -> np.ndarray:
        """b [rad] (n,)."""
        self.check_joints(n)
        return np.asarray(self.width, float) if isinstance(self.width, tuple) else np.full(n, self.width)


def checked(owner, value) -> "PlayParams | None":
    """A plant's ``play`` field: PlayParams or None, else ConfigError."""
    if value is not None and not isinstance(value, PlayParams):
        raise ConfigError(f"{type(owner).__name__}.play: expected PlayParams or None, got {type(value).__name__}")
    return value


def pack(params: PlayParams, n: int) -> np.ndarray:
    """The kernels' vector for an n-joint plant: [h (n), w (n)], h = b / 2, w = min(smoothing, b) [rad]."""
    b = params.widths(n)
    return np.concatenate([0.5 * b, np.minimum(params.smoothing, b)])


def vector_of(params: "PlayParams | None", n: int) -> np.ndarray:
    """What the plants append to e: ``pack`` if the play is active, else an empty array (off)."""
    return pack(params, n) if params is not None and params.active else np.zeros(0)


@njit(cache=True, inline="always")
def dead_zone(e, o, n, j, d):
    """(dz (P2, P5) [rad], g = dz' [-]) of joint j of n at the twist d [rad], the packed vector at e[o:].
    b_j = 0 (h = w = 0): dz = d, g = 1 (the corner branch is empty; at d = 0 exactly, g = 0)."""
    h = e[o + j]
    w = e[o + n + j]
    a = abs(d)
    if a <= h - 0.5 * w:
        return 0.0, 0.0
    if a >= h + 0.5 * w:
        return d - h if d > 0.0 else d + h, 1.0
    s = min(max((a - h + 0.5 * w) / w, 0.0), 1.0)
    z = w * s * s * s * (1.0 - 0.5 * s)
    return (z if d > 0.0 else -z), s * s * (3.0 - 2.0 * s)


@njit(cache=True)
def _dead_zone_array(e, n, d, z, g):
    for i in range(d.shape[0]):
        j = i % n
        z[i], g[i] = dead_zone(e, 0, n, j, d[i])


def dead_zone_of(params: PlayParams, delta) -> tuple[np.ndarray, np.ndarray]:
    """(dz [rad], g [-]) of the kernels at the twists ``delta`` (n,) or (N, n) [rad]: for tests and plots."""
    d = np.asarray(delta, float)
    n = d.shape[-1]
    z, g = np.empty(d.size), np.empty(d.size)
    _dead_zone_array(pack(params, n), n, np.ascontiguousarray(d).ravel(), z, g)
    return z.reshape(d.shape), g.reshape(d.shape)


def potential(params: PlayParams, stiffness: float, delta) -> np.ndarray:
    """V [J] per joint (P3, P5) at the twists ``delta`` (n,) or (N, n) [rad]: k int_0^delta dz."""
    d = np.asarray(delta, float)
    n = d.shape[-1]
    v = pack(params, n)
    h, w = v[:n], v[n:]
    a = np.abs(d)
    ws = np.where(w > 0.0, w, 1.0)
    s = np.clip((a - h + 0.5 * w) / ws, 0.0, 1.0)
    corner = w * w * (s**4 / 4.0 - s**5 / 10.0)
    beyond = 0.5 * (a - h) ** 2 + w * w / 40.0
    return stiffness * np.where(a >= h + 0.5 * w, beyond, np.where(a <= h - 0.5 * w, 0.0, corner))


def twist_for(params: PlayParams, t) -> np.ndarray:
    """The twist delta [rad] (n,) whose dz is t [rad] (n,) (t = tau / k: the static twist under the torque
    tau [N.m]): |t| >= w/2: sign(t) (h + |t|) exactly; on a corner, Newton on (P5) from the exact law.
    t = 0: delta = 0 (the middle of the band)."""
    t = np.asarray(t, float)
    n = t.shape[-1]
    v = pack(params, n)
    h, w = v[:n], v[n:]
    a = np.abs(t)
    out = np.where(t > 0.0, h + a, np.where(t < 0.0, -(h + a), 0.0))
    for j in np.flatnonzero((a < 0.5 * w) & (a > 0.0)):
        s = min(1.0, max(1e-3, (a[j] / w[j] * 2.0) ** (1.0 / 3.0)))  # s^3 ~ 2 a / w near s = 0
        for _ in range(60):
            f = w[j] * s**3 * (1.0 - 0.5 * s) - a[j]
            s = min(1.0, max(1e-12, s - f / (w[j] * s * s * (3.0 - 2.0 * s))))
        out[j] = math.copysign(h[j] - 0.5 * w[j] + s * w[j], t[j])
    return out


__all__ = ["PlayParams", "MAX_WIDTH", "DEFAULT_SMOOTHING", "MAX_SMOOTHING", "checked", "pack", "vector_of", "dead_zone",
           "dead_zone_of", "potential", "twist_for"]
