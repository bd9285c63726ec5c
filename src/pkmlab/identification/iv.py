"""IDIM-IV: instrumental variables with the simulated model as the instrument (Janot, Vandanjon &
Gautier 2014; BIRDy's IDIM-IV).

In closed loop the controller feeds the encoders' noise back into the torques, so the noise of W
(built from the measured q) and that of y are correlated and least squares is biased. The
instrument matrix Z is the same regressor built from a *simulation* of the robot with the current
estimate, under the same controller and reference: Z is correlated with W (the same motion, nearly)
but not with the measurement noise. Then

    beta_IV = (Z^T W)^-1 Z^T y,      cov = s^2 (Z^T W)^-1 Z^T Z (W^T Z)^-1,

s^2 = |y - W beta_IV|^2 / (rows - r), every row weighted by WLS's joint weights (or the HAC
sandwich with Z, ``estimators.hac_covariance``, for filtered data). The estimate
changes the simulated robot, so the step is repeated (``iterations``, 3 by default: it converges
in one or two on pkmlab's logs).

The simulation is the caller's (``simulate(robot) -> (t, q)``: the encoder-free q of a closed-loop
run of ``robot``): identification sits below what builds and runs scenarios (the tests pass
studies/pipeline.py's ``closed_loop`` with the estimated robot as the plant's).

The estimated robot: the base parameters are put on their leading standard parameter (the
regrouped ones at 0, an equivalent robot: the dynamics depend on beta through beta_b only), the
per-motor frictions averaged (the robots' models have one friction per robot; the instrument
only needs to be close), negative values clipped to 0 (the parameters' validation).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Callable

import numpy as np

from .base import BaseParameters, base_parameters
from .data import parallel_data_equation
from .estimators import Estimate, _check, _estimate, hac_covariance, joint_weights, scaled_cond
from .identified import params_of_standard
from .regressor import IdentificationError, standard_parameters


def robot_of(robot, bp: BaseParameters, beta_b) -> object:
    """A robot with ``robot``'s geometry whose base parameters are (about) beta_b (module docstring)."""
    beta = np.zeros(len(bp.standard_names))
    beta[bp.independent] = np.maximum(np.asarray(beta_b, dtype=float), 0.0)
    return replace(robot, params=params_of_standard(robot, dict(zip(bp.standard_names, beta)), keep_extra=False))


def idim_iv(robot, t, q, tau, simulate: Callable, start: Estimate, base: BaseParameters | None = None,
            iterations: int = 3, model: str = "plant", lags: int = 0, **filtering) -> tuple[Estimate, list[np.ndarray]]:
    """IDIM-IV (module docstring) from ``start`` (an IDIM-WLS estimate of the same data): (the
    estimate, the beta of each iteration). ``simulate(robot) -> (t, q)`` on the same time grid;
    ``filtering``: ``data.parallel_data_equation``'s keywords, the same for the data and the
    instruments (the torques of the simulation are not used); lags: sigma from
    ``estimators.hac_covariance`` with the instruments (``identify_log``'s default for filtered data)."""
    bp = base_parameters(robot, model) if base is None else base
    standard_parameters(robot)
    W, y, tk = parallel_data_equation(robot, t, q, tau, model=model, **filtering)
    keep = np.isin(np.asarray(t, dtype=float), tk)
    W = bp.columns(W)
    n = robot.n_joints
    W, y = _check(W, y, n)
    w = np.tile(joint_weights(W, y, n), W.shape[0] // n)
    Ww, yw = W * w[:, None], y * w
    beta = np.asarray(start.beta, dtype=float)
    history = [beta]
    sim_filtering = {k: v for k, v in filtering.items() if k not in ("torque_limit", "drive_time_constant")}
    for _ in range(iterations):
        ts, qs = simulate(robot_of(robot, bp, beta))
        ts, qs = np.asarray(ts, dtype=float), np.asarray(qs, dtype=float)
        if ts.shape != np.asarray(t).shape or not np.allclose(ts, t, rtol=0, atol=1e-9):
            raise IdentificationError("the simulation must return the log's time grid (the same reference and period)")
        Z, _, _ = parallel_data_equation(robot, ts, qs, np.zeros_like(qs), model=model, keep=keep, **sim_filtering)
        Zw = bp.columns(Z) * w[:, None]
        beta = np.linalg.solve(Zw.T @ Ww, Zw.T @ yw)
        history.append(beta)
    r = yw - Ww @ beta
    if lags > 0:
        cov = hac_covariance(Ww, r, n, lags, Zw)
    else:
        s2 = float(r @ r) / (Ww.shape[0] - Ww.shape[1])
        A = np.linalg.inv(Zw.T @ Ww)
        cov = s2 * A @ (Zw.T @ Zw) @ A.T
    return _estimate(W, y, beta, cov, bp.names, "IDIM-IV", n, scaled_cond(W)), history


__all__ = ["robot_of", "idim_iv"]
