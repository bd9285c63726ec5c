"""Identification of a parallel robot's dynamic parameters from its own logs (issue 19, the numerical core).

``regressor`` (tau = Y(q, q', q'') beta for the Delta family, any number of legs, and PAR2; the
standard parameter vector), ``base`` (the identifiable combinations, by pivoted QR), ``data`` (a log
to filtered samples q, q', q'', tau), ``estimators`` (IDIM-OLS, IDIM-WLS, bounded WLS, with sigma,
sigma %, the condition number and the residual), ``iv`` (IDIM-IV, the simulated model as the
instrument, the simulation the caller's). ``identify`` (samples) and ``identify_log`` / ``identify_data`` (a
log, through the parallel filter) chain them. ``logs`` reads a log (a run folder's signals, a Parquet or
CSV file with a column mapping) and refuses one that is not the robot's; ``identified`` maps an estimate
back to the robot's parameters and a [robot] table (`pkmlab identify dynamics`, docs/identification.md).

Layer: above the models and the loops (it imports robots/ and, for a log, nothing else; ``logs`` reads a run
folder's signals, the caller its manifest); nothing
below imports it.
"""

from __future__ import annotations

import math

import numpy as np

from .base import BaseParameters, base_parameters, true_base_parameters
from .data import CUTOFF_HZ, DECIMATION, Samples, from_log, parallel_data_equation, prepare
from .estimators import COND_LIMIT, Estimate, check_excitation, idim_ols, idim_wls, idim_wls_bounded
from .regressor import IdentificationError, data_equation, regressor, standard_parameters

METHODS = {"ols": idim_ols, "wls": idim_wls, "bounded": idim_wls_bounded}


def identify(robot, samples: Samples, method: str = "wls", model: str = "plant", base: BaseParameters | None = None,
             cond_limit: float = COND_LIMIT) -> tuple[Estimate, BaseParameters]:
    """The base parameters of ``robot``'s model (its geometry known, its dynamics unknown) from
    ``samples``: the data equation (``regressor.data_equation``), the base columns (``base``, by
    default ``base_parameters(robot, model)``), the excitation check (cond(W) <= cond_limit) and the
    estimator ``method`` ("ols", "wls", "bounded"). The robot's own dynamic parameters are not used
    (only its geometry, g and the friction's v_s)."""
    if method not in METHODS:
        raise IdentificationError(f"method must be one of {sorted(METHODS)}, got {method!r}")
    bp = base_parameters(robot, model) if base is None else base
    W, y = data_equation(robot, samples.q, samples.qd, samples.qdd, samples.tau, model)
    Wb = bp.columns(W)
    check_excitation(Wb, cond_limit)
    return METHODS[method](Wb, y, bp.names, robot.n_joints), bp


def identify_log(robot, t, q, tau, method: str = "wls", model: str = "plant", base: BaseParameters | None = None,
                 cond_limit: float = COND_LIMIT, lags: int | None = None, **filtering) -> tuple[Estimate, BaseParameters]:
    """``identify`` on a log's t (N,) [s], encoder angles q (N, n) [rad] and drive torques tau (N, n)
    [N m] through Gautier's parallel filtering (``data.parallel_data_equation``, whose keywords
    ``filtering`` takes: cutoff_hz, diff_cutoff_hz, decimation, min_speed, torque_limit,
    drive_time_constant, ...). sigma: ``estimators.hac_covariance`` over ``lags`` samples (default
    ceil(data rate / cutoff), 5 at 1 kHz and 200 Hz: measured 2-sigma coverage 93 % on R4 over 20 seeds,
    against 71 % with the white-noise formula)."""
    est, bp, _ = identify_data(robot, t, q, tau, method, model, base, cond_limit, lags, **filtering)
    return est, bp


def identify_data(robot, t, q, tau, method: str = "wls", model: str = "plant", base: BaseParameters | None = None,
                  cond_limit: float = COND_LIMIT, lags: int | None = None,
                  **filtering) -> tuple[Estimate, BaseParameters, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """``identify_log`` with its data: (estimate, base, (W_b (M n, r), y (M n,), t (M,))), the filtered
    and decimated data equation the estimate fits (the measured torques y against W_b beta)."""
    if method not in METHODS:
        raise IdentificationError(f"method must be one of {sorted(METHODS)}, got {method!r}")
    W, y, tk = parallel_data_equation(robot, t, q, tau, model=model, **filtering)  # its refusals first
    bp = base_parameters(robot, model) if base is None else base
    Wb = bp.columns(W)
    check_excitation(Wb, cond_limit)
    if lags is None:
        lags = default_lags(t, filtering)
    return METHODS[method](Wb, y, bp.names, robot.n_joints, lags=lags), bp, (Wb, y, tk)


def default_lags(t, filtering: dict) -> int:
    """The HAC covariance's lags: the low-pass correlates the errors over ~ (data rate / cutoff) samples."""
    rate = 1.0 / (float(t[1] - t[0]) * filtering.get("decimation", DECIMATION))
    return max(1, math.ceil(rate / filtering.get("cutoff_hz", CUTOFF_HZ)))


__all__ = ["IdentificationError", "regressor", "data_equation", "standard_parameters", "BaseParameters",
           "base_parameters", "true_base_parameters", "Samples", "prepare", "from_log", "Estimate", "idim_ols",
           "idim_wls", "idim_wls_bounded", "check_excitation", "identify", "identify_log", "identify_data",
           "default_lags", "parallel_data_equation", "METHODS"]
