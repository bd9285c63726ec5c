"""Modal identification of the elastic transmissions from a drive excitation (issue 19, part 3).

Data: a log of the drives' torques u = tau_applied (N, n) [N m] (a real drive: its current times the
torque constant), the encoders y = q_meas (N, n) [rad] (the motor side, theta of (E1)-(E2) in
docs/elastic.md) and the excitation r (N, n) [N m] (``control/excitation.py``: one drive at a time, a
periodic multisine or chirp, the robot held at a pose by a joint PD).

1. **FRF.** Per excited drive e and realization, the steady periods (the first period of each
   realization, the transient, dropped): the DFT of u and y over each period at the excited lines
   f_l = l / period (periodic data in a whole number of periods: no leakage, no window), averaged over
   the periods, U(f), Y(f) (n each). The torque lines are the continuous torque's
   (``held_torque_factor``: the drive's current loop under a held command). The drive's own FRF is
   H1 = S_uy / S_uu (``scipy.signal.csd`` / ``welch``, a boxcar window of one period, no overlap), from
   its torque u_e to its encoder y_e, with the ordinary coherence |S_uy|^2 / (S_uu S_yy) (1 for
   noise-free linear data; noise, a nonlinearity and what is not periodic lower it). The other drives
   are held by the PD meanwhile: their torques are not zero, so this H1 is the drive's FRF *with the
   others under feedback*, not one entry of the open-loop matrix.
2. **Friction.** The motors' friction is taken off the torques with the robot's own model and
   parameters (``without_friction``): its Coulomb part would otherwise distort the data (on r4-30g's
   4.12 N m motors the fit's f_1 +4.5 %, zeta +60 %).
3. **Model fit.** The open-loop FRF matrix of the linearised elastic robot at the held pose (L1-L3 of
   ``plant/modes.py``, motors free): H(w) = [K - w^2 M + i w C]^-1 restricted to the motor
   coordinates, M = diag(A, J_m I), K = [[G^T k G, -G^T k], [-k G, k]], C = c-weighted alike
   (+ diag(0, b) with ``fit_friction``), with the mechanism's inertia A and Jacobian G from the robot's
   own (known) geometry and masses (A with the rotor's share J_m moved to the motor side). The
   transmission stiffness k [N m/rad], damping c [N m s/rad] and motor-side inertia J_m [kg m^2] are
   fitted by least squares on every drive's response to *all* measured torques, Y = H U (the output
   error, each line weighted by 1 / |Y|: the antiresonances, where the motors hardly move, carry c),
   from a grid over k then ``scipy.optimize.least_squares``. Using the measured u of every drive makes
   the fit independent of the hold controller. With every drive excited, the same fit with one k_i,
   c_i per joint follows (``_per_joint``).
4. **Modes.** The fitted model's modes (``plant.modes.modes``): with the motors *locked* (the
   definition of ``first_mode_hz`` / ``damping_ratio`` of ``[plant.params]``: the plate swinging on
   the transmissions, omega^2 = k lambda(G^T G, A), zeta = c omega / (2 k)) and *free* (the resonances
   of the drive's own FRF: for a redundant R4 the lowest is the rotors' internal mode,
   omega^2 = k / J_m). The relation between the modes and k, c is the plant's own: f_1 locked at the
   reference pose fixes k = (2 pi f_1 / omega_1(k = 1))^2 and c = 2 zeta_1 k / omega_1
   (``ElasticParams.resolve``), so the result is written as that ``[plant.params]``.

Why not a pole fit of H1 alone: the drive's FRF shows the motors-free resonances (R4: four modes
within 4 % of each other, damped by the friction), and its antiresonances are the modes with *its*
motor locked and the others free; the locked modes of the whole robot are the poles of the
dynamic stiffness H^-1 of the full n x n matrix. The model fit uses every entry the data have.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.optimize
import scipy.signal

from ..plant.elastic_params import ElasticParams, _rotor_inertia
from ..plant.linearised import linear_model
from ..plant.modes import modes as model_modes
from .regressor import IdentificationError

MAX_RESIDUAL = 0.5
"""The fit's relative residual (RMS over the lines) above which it is refused: the model does not describe
the data (measured: 0.02-0.18 on the elastic robots' runs, ~0.9 when it locks on a wrong solution)."""
MIN_PERIODS = 2
"""Periods per block: one transient, at least one steady."""


@dataclass(frozen=True)
class DriveLog:
    """t (N,) [s], u (N, n) [N m] drive torques, y (N, n) [rad] encoders, r (N, n) [N m] excitation."""

    t: np.ndarray
    u: np.ndarray
    y: np.ndarray
    r: np.ndarray


def check_drive_log(t, u, y, r, torque_limit: float | None = None) -> DriveLog:
    """The refusals of a drive log (one line each): shapes, NaN rows, time not strictly increasing or
    not uniform, too short, no excitation, saturated torques."""
    from .data import _check_log

    r = np.asarray(r, dtype=float)
    if np.shape(u) != r.shape:
        raise IdentificationError(f"mismatched columns: torques {np.shape(u)}, excitation {r.shape} (one row per "
                                  "sample, one column per drive)")
    if not np.all(np.isfinite(r)):
        bad = int(np.sum(~np.all(np.isfinite(r), axis=1)))
        raise IdentificationError(f"{bad} rows hold NaN or infinite excitation values: cut the log to a clean window")
    t, y, u, _ = _check_log(t, y, u, 16)  # shapes, NaN rows, too short, time strictly increasing and uniform
    if not np.any(r != 0.0):
        raise IdentificationError("not exciting: the excitation columns are all zero (run a `pkmlab identify design "
                                  "--modal` scenario)")
    if torque_limit is not None:
        sat = np.any(np.abs(u) >= (1.0 - 1e-6) * torque_limit, axis=1)
        if sat.any():
            raise IdentificationError(f"{int(sat.sum())} samples have a saturated torque (the first at t = "
                                      f"{t[int(np.argmax(sat))]:.4g} s): lower the excitation's amplitude")
    return DriveLog(t, u, y, r)


def _columns(cols: dict, name: str) -> np.ndarray:
    keys = sorted((k for k in cols if k.startswith(name + "_") and k[len(name) + 1:].isdigit()),
                  key=lambda k: int(k[len(name) + 1:]))
    if not keys:
        raise IdentificationError(f"the log has no {name}_1, {name}_2, ... columns")
    return np.column_stack([np.asarray(cols[k], dtype=float) for k in keys])


def read_drive_log(path) -> tuple[DriveLog, str | None]:
    """(DriveLog, the scenario's TOML or None) of a run folder (its signals-*.parquet with excitation
    columns, and the scenario in its manifest) or of a Parquet / CSV file with the columns t,
    tau_applied_i, q_meas_i, excitation_i (i = 1 .. n)."""
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    path = Path(path)
    scenario = None
    if path.is_dir():
        files = sorted(path.glob("signals-*.parquet"))
        if not files:
            raise IdentificationError(f"{path}: no signals-*.parquet: not a pkmlab run folder")
        mf = path / "manifest.json"
        if mf.is_file():
            scenario = json.loads(mf.read_text(encoding="utf-8")).get("scenario_toml")
        tables = [pq.read_table(f) for f in files]
        tables = [tb for tb in tables if "excitation_1" in tb.column_names] or tables
        table = tables[0]
    elif path.is_file():
        try:
            table = pq.read_table(path) if path.suffix == ".parquet" else pacsv.read_csv(path)
        except Exception as e:  # noqa: BLE001 - pyarrow's errors: a file it cannot read
            raise IdentificationError(f"{path}: cannot read it as {'Parquet' if path.suffix == '.parquet' else 'CSV'} "
                                      f"({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''})") from None
    else:
        raise IdentificationError(f"{path}: no such run folder or log file")
    cols = {k: table.column(k).to_numpy(zero_copy_only=False) for k in table.column_names}
    if "t" not in cols:
        raise IdentificationError(f"{path}: the log has no t column")
    return check_drive_log(cols["t"], _columns(cols, "tau_applied"), _columns(cols, "q_meas"),
                           _columns(cols, "excitation")), scenario


VELOCITY_BAND = 5.0
"""The encoders are low-passed (zero phase, 2nd-order Butterworth) at this multiple of the excitation's
highest line before their difference gives the friction's velocity (``without_friction``): it keeps the
motion's first harmonics and drops the quantisation's noise, whose sign errors near a reversal the
Coulomb term turns into torque errors. Measured on r4-30g (38 N m, every drive): f_1 / zeta_1 errors
+4.4 % / -11 % at 3x, +0.9 % / +2.5 % at 5x, +0.2 % / +13 % at 8x, -0.1 % / +27 % unfiltered."""


def without_friction(log: DriveLog, robot, f_max_hz: float) -> DriveLog:
    """The log with the motors' friction taken off the drive torques, u - f_v y' - f_c tanh(y' / v_s)
    (the robot's own friction model (E4) and parameters: known, or identified by ``identify dynamics``;
    y' the derivative of the encoders low-passed at VELOCITY_BAND f_max_hz [Hz], the excitation's highest
    line): what then drives the motor and its transmission is linear."""
    pr = robot.params
    Ts = float(log.t[1] - log.t[0])
    cut = min(VELOCITY_BAND * f_max_hz, 0.4 / Ts)
    y = scipy.signal.filtfilt(*scipy.signal.butter(2, cut, fs=1.0 / Ts), log.y, axis=0)
    v = np.gradient(y, Ts, axis=0)
    f = pr.viscous_friction * v + pr.dry_friction * np.tanh(v / pr.dry_friction_velocity)
    return DriveLog(log.t, log.u - f, log.y, log.r)


# ---------------------------------------------------------------------------------------------------
# 1. FRF
# ---------------------------------------------------------------------------------------------------


def held_torque_factor(f, Ts: float, time_constant: float) -> np.ndarray:
    """F (L,): the continuous drive torque's Fourier coefficient at the frequencies f (L,) [Hz] per unit
    DFT coefficient of its samples, for a drive whose current loop is first order (``time_constant`` [s],
    0: none) under a command held over each period Ts [s] (the plants' drives, docs/elastic.md).

    Within period k the torque is u(t_k + s) = c_k + (u_k - c_k) e^{-s / tau}, the held command
    c_k = (u_{k+1} - E u_k) / (1 - E), E = e^{-Ts / tau} (``data.period_torques``), so over whole periods
    of periodic data its integral against e^{-i w t} is A DFT(c) + B DFT(u - c), with
    A = (1 - e^{-i w Ts}) / (i w), B = (1 - e^{-(1 / tau + i w) Ts}) / (1 / tau + i w) and
    DFT(c) = g DFT(u), g = (e^{i w Ts} - E) / (1 - E). So F = (A g + B (1 - g)) / Ts: the sampled torque
    lags the one that acts by about half a period (2 kHz, 65 Hz: 0.1 rad of phase, which a damping ratio
    would absorb)."""
    w = 2.0 * math.pi * np.asarray(f, dtype=float)
    z = np.exp(1j * w * Ts)
    A = (1.0 - 1.0 / z) / (1j * w)
    if time_constant > 0:
        a = 1.0 / time_constant
        E = math.exp(-a * Ts)
        g = (z - E) / (1.0 - E)
        B = (1.0 - np.exp(-(a + 1j * w) * Ts)) / (a + 1j * w)
    else:
        g, B = z, 0.0
    return (A * g + B * (1.0 - g)) / Ts


@dataclass(frozen=True)
class Block:
    """One excited drive's steady data at the excited lines: f (L,) [Hz], U, Y (L, n) (mean DFT over
    the steady periods), the drive's H1 (L,) [rad / N m] and coherence (L,)."""

    drive: int
    f: np.ndarray
    U: np.ndarray
    Y: np.ndarray
    h1: np.ndarray
    coherence: np.ndarray
    periods: int


def frf_blocks(log: DriveLog, period_s: float, periods: int = 2, f_band=None,
               time_constant: float | None = None) -> list[Block]:
    """The blocks of ``log`` (module docstring, step 1), one per drive and realization: each drive whose
    excitation is non-zero, from its first non-zero sample, realizations of ``periods`` periods of
    ``period_s`` [s] each (the first period of each dropped); lines in ``f_band`` (lo, hi) [Hz] only
    (default all excited lines). A drive's H1 and coherence average over all its steady periods.
    ``time_constant`` [s]: the drives' current-loop time constant; given, the torque lines are the
    continuous torque's (``held_torque_factor``), else the samples'."""
    Ts = float(log.t[1] - log.t[0])
    M = int(round(period_s / Ts))
    if not M >= 8 or abs(M * Ts - period_s) > 1e-6 * period_s:
        raise IdentificationError(f"the period {period_s:g} s is not a whole number (>= 8) of the log's sampling "
                                  f"period {Ts:g} s")
    if int(periods) != periods or periods < MIN_PERIODS:
        raise IdentificationError(f"periods must be an integer >= {MIN_PERIODS} (the first is the transient), got "
                                  f"{periods}")
    blocks, short = [], []
    f = np.fft.rfftfreq(M, Ts)
    kw = dict(fs=1.0 / Ts, window="boxcar", nperseg=M, noverlap=0, detrend=False)
    for e in range(log.r.shape[1]):
        nz = np.flatnonzero(log.r[:, e] != 0.0)
        if nz.size == 0:
            continue
        k0, k1 = int(nz[0]), int(nz[-1]) + 1
        n_real = (k1 - k0 + M // 2) // (M * periods)
        if n_real < 1 or k0 + n_real * M * periods > log.t.size:  # cut short: used only if no other is whole
            short.append(f"drive {e + 1}'s excitation lasts {(k1 - k0) * Ts:.4g} s")
            continue
        R = np.fft.rfft(log.r[k0:k0 + M, e])
        lines = np.flatnonzero(np.abs(R) > 1e-3 * np.abs(R).max())
        lines = lines[lines > 0]
        if f_band is not None:
            lines = lines[(f[lines] >= f_band[0]) & (f[lines] <= f_band[1])]
        if lines.size < 4:
            raise IdentificationError(f"not exciting: drive {e + 1}'s excitation has {lines.size} lines in the band "
                                      f"(at least 4 needed)")
        steady = [(k0 + (m * periods + 1) * M, k0 + (m + 1) * periods * M) for m in range(n_real)]
        S = np.zeros((3, f.size), complex)
        for s0, s1 in steady:
            ue, ye = log.u[s0:s1, e], log.y[s0:s1, e]
            S[0] += scipy.signal.csd(ue, ye, **kw)[1]
            S[1] += scipy.signal.welch(ue, **kw)[1]
            S[2] += scipy.signal.welch(ye, **kw)[1]
        F = held_torque_factor(f[lines], Ts, time_constant) if time_constant is not None else np.ones(lines.size)
        h1 = S[0, lines] / S[1, lines] / F
        coh = np.abs(S[0, lines]) ** 2 / (S[1, lines].real * S[2, lines].real)
        for s0, s1 in steady:
            P = (s1 - s0) // M
            U, Y = (np.fft.rfft(a[s0:s1].reshape(P, M, -1), axis=1)[:, lines].mean(axis=0) for a in (log.u, log.y))
            U = U * F[:, None]
            blocks.append(Block(e, f[lines], U, Y, h1, coh, P))
    if not blocks and short:
        raise IdentificationError(f"the log is too short: {short[0]}, at least {MIN_PERIODS} periods of {period_s:g} s "
                                  "needed (the first is the transient)")
    if not blocks:
        raise IdentificationError("not exciting: no drive was excited")
    return blocks


# ---------------------------------------------------------------------------------------------------
# 2. The model and its fit
# ---------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Mechanism:
    """The held pose's mechanism: A0 (nd, nd) [kg or kg m^2] with the whole rotor on the motor side,
    G (n, nd) (q' = G xi'), the rotor inertia I_rot [kg m^2] of the robot's model."""

    A0: np.ndarray
    G: np.ndarray
    rotor: float


def mechanism(robot, pose) -> Mechanism:
    rotor = _rotor_inertia(robot)
    lm = linear_model(robot, 1.0, 0.0, rotor, pose, "free", "none")
    nd = lm.n_rigid
    return Mechanism(lm.M[:nd, :nd], -lm.K[nd:, :nd], rotor)


def _stiffness(G: np.ndarray, k) -> np.ndarray:
    """[[G^T k G, -G^T k], [-k G, k]] with k = diag(k_i) (k a scalar or (n,)): the springs of (E1) in
    z = (xi, theta)."""
    n = G.shape[0]
    kd = np.diag(np.broadcast_to(np.asarray(k, dtype=float), (n,)))
    return np.block([[G.T @ kd @ G, -G.T @ kd], [-kd @ G, kd]])


def model_frf(mech: Mechanism, f, k, c, Jm: float, b: float) -> np.ndarray:
    """H (L, n, n) [rad / N m]: the motors' angles per unit motor torque of the linearised elastic robot
    (module docstring, step 2) at the frequencies f (L,) [Hz]; k, c scalars (every joint's) or (n,) (one
    per joint)."""
    G = mech.G
    n, nd = G.shape
    M = np.zeros((nd + n, nd + n))
    M[:nd, :nd] = mech.A0 + (mech.rotor - Jm) * G.T @ G
    M[nd:, nd:] = Jm * np.eye(n)
    C = _stiffness(G, c)
    C[nd:, nd:] += b * np.eye(n)
    w = 2.0 * math.pi * np.asarray(f, dtype=float)
    D = _stiffness(G, k)[None] - (w * w)[:, None, None] * M[None] + 1j * w[:, None, None] * C[None]
    return np.linalg.inv(D)[:, nd:, nd:]


@dataclass(frozen=True)
class ModalFit:
    """The fitted transmission (k [N m/rad], c [N m s/rad], J_m [kg m^2], b [N m s/rad]), the fit's relative
    residual RMS, the locked and free modes (frequencies [Hz], damping ratios), f_1 and zeta_1 as the
    plant's [plant.params] define them (locked, at the reference pose), and per joint k_i, c_i."""

    k: float
    c: float
    Jm: float
    b: float
    residual: float
    locked_hz: np.ndarray
    locked_zeta: np.ndarray
    free_hz: np.ndarray
    free_zeta: np.ndarray
    first_mode_hz: float
    damping_ratio: float
    k_joint: np.ndarray
    """(n,) [N m/rad] each joint's stiffness, fitted with the others when every drive was excited (else k)."""
    c_joint: np.ndarray
    """(n,) [N m s/rad] each joint's damping, likewise."""

    def plant_params(self) -> dict:
        """The elastic plant's [plant.params] of this fit."""
        return {"first_mode_hz": float(self.first_mode_hz), "damping_ratio": float(self.damping_ratio),
                "motor_inertia": float(self.Jm)}


def _residuals(theta, mech, blocks, b_fixed=None):
    k, c, Jm = np.exp(theta[:3])
    b = theta[3] if b_fixed is None else b_fixed
    out = []
    for bl in blocks:
        H = model_frf(mech, bl.f, k, c, Jm, b)
        E = (np.einsum("lij,lj->li", H, bl.U) - bl.Y) / np.abs(bl.Y)
        out += [E.real.ravel(), E.imag.ravel()]
    return np.concatenate(out)


def fit_transmission(robot, pose, blocks: list[Block], fit_friction: bool = False,
                     k_guess: float | None = None) -> ModalFit:
    """The fit of step 2 and the modes of step 3 (module docstring) at the held plate position ``pose``.
    ``fit_friction``: fit the motor friction's slope b too (data whose friction was not taken off,
    ``without_friction``); else b = 0. k_guess [N m/rad]: the centre of the grid over k (default the
    robot's chosen parts, ``ElasticParams().resolve``)."""
    mech = mechanism(robot, pose)
    nominal = ElasticParams().resolve(robot)
    k0 = nominal.stiffness if k_guess is None else float(k_guess)
    fixed = None if fit_friction else 0.0

    def start(k):  # c from a 2 % damping ratio of the nominal first mode scaled to k, J_m the rotor
        w1 = 2.0 * math.pi * nominal.first_mode_hz * math.sqrt(k / nominal.stiffness)
        x = [math.log(k), math.log(2.0 * 0.02 * k / w1), math.log(mech.rotor)]
        return np.array(x + [0.0] if fit_friction else x)

    top = mech.rotor + robot.params.arm_inertia  # J_m is part of the rotor + arm inertia (E3)
    grid = k0 * np.logspace(-1.0, 1.0, 25)
    costs = [float(np.sum(_residuals(start(k), mech, blocks, fixed) ** 2)) for k in grid]
    x0 = start(grid[int(np.argmin(costs))])
    lo = [-np.inf, -np.inf, math.log(0.01 * mech.rotor)] + ([0.0] if fit_friction else [])
    hi = [np.inf, np.inf, math.log(top)] + ([np.inf] if fit_friction else [])
    x0[2] = min(x0[2], hi[2] - 1e-9)
    sol = scipy.optimize.least_squares(_residuals, x0, args=(mech, blocks, fixed), bounds=(lo, hi), method="trf",
                                       max_nfev=400)
    k, c, Jm = (float(v) for v in np.exp(sol.x[:3]))
    b = float(sol.x[3]) if fit_friction else 0.0
    rel = float(np.sqrt(np.mean(sol.fun ** 2)))
    if not rel < MAX_RESIDUAL:
        raise IdentificationError(f"the elastic model does not fit the FRFs (relative residual {rel:.3g} RMS, above "
                                  f"{MAX_RESIDUAL:g}): a transmission other than (E1)-(E3), or a band the data do not "
                                  "show (try --band around the first mode)")
    kj, cj = np.full(mech.G.shape[0], k), np.full(mech.G.shape[0], c)
    if {bl.drive for bl in blocks} == set(range(mech.G.shape[0])):
        kj, cj = _per_joint(mech, blocks, k, c, Jm, fixed if fixed is not None else b)
    tr = ElasticParams(stiffness=k, damping=c, motor_inertia=Jm).resolve(robot)
    lk = model_modes(robot, tr, pose, "locked", "none")
    fr = model_modes(robot, tr, pose, "free", "none")
    return ModalFit(k, c, Jm, b, rel, lk.frequencies_hz, lk.damping_ratios, fr.frequencies_hz, fr.damping_ratios,
                    tr.first_mode_hz, tr.damping_ratio, kj, cj)


def _per_joint(mech, blocks, k, c, Jm, b):
    """(k_i, c_i) (n each): the same fit with one stiffness and one damping per joint (J_m and b kept),
    from the common fit (every drive excited: each joint's transmission is seen from its own drive)."""
    n = mech.G.shape[0]

    def res(theta):
        H = [model_frf(mech, bl.f, np.exp(theta[:n]), np.exp(theta[n:]), Jm, b) for bl in blocks]
        E = [(np.einsum("lij,lj->li", h, bl.U) - bl.Y) / np.abs(bl.Y) for h, bl in zip(H, blocks)]
        return np.concatenate([np.r_[e.real.ravel(), e.imag.ravel()] for e in E])

    sol = scipy.optimize.least_squares(res, np.log(np.r_[np.full(n, k), np.full(n, c)]), method="trf", max_nfev=200)
    return np.exp(sol.x[:n]), np.exp(sol.x[n:])


def identify_modes(log: DriveLog, robot, pose, period_s: float, periods: int = 2, f_band=None,
                   friction: bool = True, time_constant: float | None = None) -> tuple[list[Block], ModalFit]:
    """Steps 1-3 (module docstring) on a drive log: ``robot`` the robot's model (its geometry, masses and
    friction: known or identified), ``pose`` the plate position it was held at, the excitation's
    ``period_s`` [s] and ``periods`` per realization, ``f_band`` (lo, hi) [Hz] the lines used;
    ``friction``: take the robot's own motor friction off the torques (``without_friction``) and fit no
    friction slope; False: fit its linear slope b instead (the Coulomb friction's distortion then stays
    in the data); ``time_constant`` [s]: the drives' current loop (``frf_blocks``)."""
    if friction:  # the excitation's highest line, from the first excited drive's first period
        M = int(round(period_s / float(log.t[1] - log.t[0])))
        e = int(np.flatnonzero(np.any(log.r != 0.0, axis=0))[0]) if np.any(log.r != 0.0) else 0
        k0 = int(np.flatnonzero(log.r[:, e] != 0.0)[0]) if np.any(log.r[:, e] != 0.0) else 0
        R = np.abs(np.fft.rfft(log.r[k0:k0 + M, e]))
        f_max = float(np.fft.rfftfreq(M, log.t[1] - log.t[0])[np.flatnonzero(R > 1e-3 * R.max())[-1]])
    data = without_friction(log, robot, f_max) if friction else log
    blocks = frf_blocks(data, period_s, periods, f_band, time_constant)
    return blocks, fit_transmission(robot, pose, blocks, fit_friction=not friction)


__all__ = ["DriveLog", "check_drive_log", "read_drive_log", "without_friction", "Block", "frf_blocks", "Mechanism",
           "mechanism", "model_frf", "ModalFit", "fit_transmission", "identify_modes"]
