"""A drive excitation for modal identification (issue 19): a joint PD holds the robot at its
reference point and a periodic torque (multisine or log chirp) is added to its command, one drive
at a time.

The excitation belongs where a real robot's drive command is made: in the controller, so the same
scenario runs on the simulated plant and through the real-time loop (``pkmlab target``) unchanged,
and the drives' torque limit and the safety supervisor still act on the sum.

Schedule (``ExcitationGains``): from ``start_s`` [s] (after the hold settles), block e = 0 .. n - 1
excites drive e alone for ``periods`` periods of ``period_s`` [s] each; then nothing. The first
period of a block is the transient the analysis drops (``identification.modal``), the others are
steady-state periodic, so their DFT lines at l / period_s carry no leakage. The excitation of
each period is the same signal r(t) (n = 1 .. N lines):

* ``"multisine"``: r = A sum_l cos(2 pi f_l t + phi_l) / max|.|, every DFT line f_l = l / period_s
  in [f_min_hz, f_max_hz], Schroeder's phases phi_l = -pi l (l - 1) / L (a flat amplitude spectrum
  with a low crest factor, ~1.7: Schroeder 1970);
* ``"chirp"``: a logarithmic sweep from f_min_hz to f_max_hz over one period, r = A sin(phase).

A [N m] is the peak ``amplitude`` of the added torque. The signal r of every drive is logged as the
controller's signal ``excitation`` (n columns): the log then says which drive was excited when.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..blocks import ControllerKind
from ..validation import check_choice, check_fields, check_int, check_period, fail
from .dual_space import DeltaJointPD, JointPDGains
from .pd import JointPD, PDGains

SIGNALS = ("multisine", "chirp")


@dataclass(frozen=True)
class ExcitationGains:
    """The hold PD and the excitation added to its torque (module docstring)."""

    kp: float = 440.0
    """[N m/rad] the hold PD's stiffness per joint (R4's r4-30g PD)."""
    kd: float = 8.6
    """[N m s/rad] its damping."""
    signal: str = "multisine"
    """"multisine" or "chirp"."""
    amplitude: float = 10.0
    """[N m] peak of the added torque."""
    f_min_hz: float = 10.0
    """[Hz] lowest excited frequency."""
    f_max_hz: float = 400.0
    """[Hz] highest excited frequency."""
    period_s: float = 0.5
    """[s] one period of the excitation (the frequency resolution 1 / period_s)."""
    periods: int = 2
    """periods of each realization (the first one the transient)."""
    realizations: int = 1
    """realizations per drive: each a new draw of the multisine's random phases (averaging over them
    turns the nonlinear distortion, e.g. of the motors' Coulomb friction, into noise that averages out:
    the best linear approximation)."""
    seed: int = 0
    """the random phases' seed."""
    start_s: float = 0.3
    """[s] when the first block starts (after the hold has settled)."""

    def __post_init__(self):
        """kp > 0, kd >= 0, amplitude > 0, 0 < f_min_hz < f_max_hz, period_s > 0 with at least one line
        in the band, periods >= 2, start_s >= 0."""
        check_fields(self, positive=("kp", "amplitude", "f_min_hz", "f_max_hz", "period_s"),
                     nonnegative=("kd", "start_s"),
                     units=dict(kp="N m/rad", kd="N m s/rad", amplitude="N m", f_min_hz="Hz", f_max_hz="Hz",
                                period_s="s", start_s="s"))
        check_choice(self, "signal", self.signal, SIGNALS)
        check_int(self, "periods", self.periods, 2)
        check_int(self, "realizations", self.realizations, 1)
        check_int(self, "seed", self.seed, 0)
        if not self.f_min_hz < self.f_max_hz:
            raise fail(self, "f_max_hz", f"a frequency above f_min_hz = {self.f_min_hz:g} Hz", self.f_max_hz)
        if len(self.lines()) < 1:
            raise fail(self, "period_s", f"a period with at least one line l / period_s in [{self.f_min_hz:g}, "
                       f"{self.f_max_hz:g}] Hz", self.period_s)

    def lines(self) -> np.ndarray:
        """The excited DFT lines l (frequencies l / period_s [Hz]) of the multisine."""
        lo = math.ceil(self.f_min_hz * self.period_s - 1e-9)
        hi = math.floor(self.f_max_hz * self.period_s + 1e-9)
        return np.arange(max(lo, 1), hi + 1)

    def duration(self, n_drives: int) -> float:
        """[s] from t = 0 to the end of the last block."""
        return self.start_s + n_drives * self.realizations * self.periods * self.period_s


def excitation_period(g: ExcitationGains, Ts: float, rng: np.random.Generator | None = None) -> np.ndarray:
    """One period of the excitation r sampled every Ts [s] (period_s / Ts samples), peak g.amplitude [N m];
    the multisine's phases Schroeder's, or uniform random ones drawn from ``rng``."""
    m = int(round(g.period_s / Ts))
    if abs(m * Ts - g.period_s) > 1e-9 * g.period_s:
        raise fail(g, "period_s", f"a whole number of control periods Ts = {Ts:g} s", g.period_s)
    t = np.arange(m) * Ts
    if g.signal == "multisine":
        lines = g.lines()
        L = lines.size
        phases = -math.pi * np.arange(1, L + 1) * np.arange(L) / L if rng is None else rng.uniform(0, 2 * math.pi, L)
        r = np.cos(2.0 * math.pi * np.outer(t, lines / g.period_s) + phases).sum(axis=1)
    else:
        f0, f1, T = g.f_min_hz, g.f_max_hz, g.period_s
        k = math.log(f1 / f0)
        r = np.sin(2.0 * math.pi * f0 * T / k * (np.exp(t * k / T) - 1.0))
    return g.amplitude * r / np.max(np.abs(r))


class DriveExcitation:
    """A joint PD hold (the family's own PD) plus the scheduled excitation (module docstring)."""

    name = "excitation"

    def __init__(self, gains: ExcitationGains, robot, Ts: float, family: str):
        check_period(type(self).__name__, Ts)
        self.gains = gains
        self.n = robot.n_joints
        self.Ts = Ts
        if family == "delta":
            self.hold = DeltaJointPD(JointPDGains(gains.kp, gains.kd), robot, Ts)
            self.robot = robot  # the supervisor and the loops read it
        else:
            self.hold = JointPD(PDGains(gains.kp, gains.kd), self.n)
        if gains.realizations == 1 or gains.signal == "chirp":
            self._waves = np.tile(excitation_period(gains, Ts), (self.n, gains.realizations, 1))
        else:
            rng = np.random.default_rng(gains.seed)
            self._waves = np.array([[excitation_period(gains, Ts, rng) for _ in range(gains.realizations)]
                                    for _ in range(self.n)])
        self._M = self._waves.shape[2]
        self._k0 = int(round(gains.start_s / Ts))
        self._block = self._M * gains.periods * gains.realizations
        self._r = np.zeros(self.n)
        self._tau = np.zeros(self.n)
        self._k = 0

    @property
    def status(self) -> int:
        return getattr(self.hold, "status", 0)

    def reset(self) -> None:
        self.hold.reset()
        self._k = 0
        self._r[:] = 0.0

    def excitation(self, k: int) -> np.ndarray:
        """r (n,) [N m] at control period k."""
        r = np.zeros(self.n)
        j = k - self._k0
        if 0 <= j < self.n * self._block:
            e, i = divmod(j, self._block)
            r[e] = self._waves[e, i // (self._M * self.gains.periods), i % self._M]
        return r

    def step(self, q, est, ref) -> np.ndarray:
        """The hold PD's torque plus the excitation of this period [N m]."""
        self._r[:] = self.excitation(self._k)
        self._k += 1
        self._tau[:] = self.hold.step(q, est, ref) + self._r
        return self._tau

    def signals(self) -> dict[str, np.ndarray]:
        return {"excitation": self._r}


BLOCKS = tuple(
    ControllerKind(fam, "drive_excitation", ExcitationGains,
                   (lambda f: lambda g, m, Ts, robot: DriveExcitation(g, robot, Ts, f))(fam),
                   estimator=est, description="joint PD hold + a multisine or chirp on one drive at a time "
                                              "(modal identification)")
    for fam, est in (("delta", "fk_difference"), ("five_bar", "backward_difference")))
"""What a scenario may name here (see pkmlab.blocks)."""
