"""The inverse-dynamics-model estimators (IDIM) of Gautier & Khalil, as BIRDy names them.

The identification model stacks the data equation of every sample, y = W beta_b + rho
(``regressor.data_equation`` on the base columns, ``base.BaseParameters.columns``): y the measured
torques (N n,), W the observation matrix (N n, r), rho the error (noise and model error).

* IDIM-OLS: beta = argmin |y - W beta|^2 = W^+ y. With rho white, of variance s^2 estimated as
  s^2 = |y - W beta|^2 / (N n - r), the covariance is s^2 (W^T W)^-1 and the standard deviation of
  each estimate sigma_j = sqrt(s^2 [(W^T W)^-1]_jj); the relative sigma % = 100 sigma_j / |beta_j|
  (Gautier & Khalil's quality index: under ~1-5 % an estimate is well identified).
* IDIM-WLS: the two-step weighted least squares. Each joint's error has its own variance
  s_i^2 = |y_i - W_i beta_OLS|^2 / (N - r) (y_i, W_i: the rows of joint i); the rows of joint i
  are divided by s_i and the OLS repeated on the weighted system, whose s^2 (~1) and covariance
  then give sigma.
* Bounded (physically consistent) least squares: ``scipy.optimize.lsq_linear`` with each base
  parameter >= 0 when it is a sum of masses, inertias and frictions with positive coefficients
  (every base parameter of these models), on the weighted system of the WLS.

``Estimate`` also carries cond(W) on unit-norm columns (the excitation: a large one means a
direction of beta the data hardly see) and the residual's RMS [N m], overall and per joint.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.optimize

from .regressor import IdentificationError

COND_LIMIT = 1.0e3
"""cond(W) on unit-norm columns above which the data are refused as not exciting (``check_excitation``).
A 30 G pick-and-place of R4 gives ~30 (its 12 base parameters), random states ~10."""


@dataclass(frozen=True)
class Estimate:
    """beta (r,) with sigma (r,), rel_sigma_pct (r,), names (r,), method ("IDIM-OLS", "IDIM-WLS",
    "IDIM-WLS bounded", "IDIM-IV"), cond (on unit-norm columns), residual_rms [N m] and per joint
    (n,), joint_sigma (n,) the per-joint error standard deviations (WLS's weights), rows used."""

    beta: np.ndarray
    sigma: np.ndarray
    rel_sigma_pct: np.ndarray
    names: list[str]
    method: str
    cond: float
    residual_rms: float
    joint_rms: np.ndarray
    joint_sigma: np.ndarray
    rows: int

    def table(self, truth=None) -> str:
        """A plain-text table: name, estimate, sigma, sigma % (and the truth and the error % if given)."""
        lines = [f"{self.method}: cond {self.cond:.3g}, residual RMS {self.residual_rms:.4g} N m, {self.rows} rows"]
        for j, nm in enumerate(self.names):
            s = f"  {nm:34s} {self.beta[j]:12.6g} +- {self.sigma[j]:.3g} ({self.rel_sigma_pct[j]:.3g} %)"
            if truth is not None:
                s += f"   true {truth[j]:.6g}, error {100 * (self.beta[j] - truth[j]) / abs(truth[j]):+.3g} %"
            lines.append(s)
        return "\n".join(lines)


def scaled_cond(W: np.ndarray) -> float:
    """cond(W) after scaling each column to unit norm (the units of beta do not count)."""
    norms = np.linalg.norm(W, axis=0)
    if np.any(norms == 0):
        return float("inf")
    return float(np.linalg.cond(W / norms))


def check_excitation(W: np.ndarray, limit: float = COND_LIMIT) -> float:
    """cond(W) on unit-norm columns; IdentificationError above ``limit`` (the motion does not excite
    every base parameter: a richer trajectory, or fewer parameters)."""
    c = scaled_cond(W)
    if not c <= limit:
        raise IdentificationError(f"the data are not exciting: cond(W) = {c:.3g} on unit-norm columns, above the "
                                  f"limit {limit:g} (some base parameter is hardly seen: excite with a richer motion)")
    return c


def _check(W, y, n_joints):
    W = np.asarray(W, dtype=float)
    y = np.asarray(y, dtype=float).reshape(-1)
    if W.ndim != 2 or W.shape[0] != y.size:
        raise IdentificationError(f"W must be (rows, r) with rows = len(y) = {y.size}, got shape {W.shape}")
    if W.shape[0] % n_joints:
        raise IdentificationError(f"{W.shape[0]} rows are not a whole number of samples of {n_joints} joints")
    if W.shape[0] <= W.shape[1]:
        raise IdentificationError(f"{W.shape[0]} rows for {W.shape[1]} parameters: too few data")
    if not (np.all(np.isfinite(W)) and np.all(np.isfinite(y))):
        raise IdentificationError("W or y holds NaN or infinite values")
    return W, y


def _ls(W, y):
    """OLS with its covariance: (beta, s^2, (W^T W)^-1, residual)."""
    beta, *_ = np.linalg.lstsq(W, y, rcond=None)
    r = y - W @ beta
    m, p = W.shape
    s2 = float(r @ r) / (m - p)
    Winv = np.linalg.pinv(W)
    return beta, s2, Winv @ Winv.T, r


def hac_covariance(W, r, n_joints: int, lags: int, Z=None) -> np.ndarray:
    """The covariance of the least-squares estimate when the errors r of nearby samples are
    correlated (Newey-West, Bartlett weights over ``lags`` samples): (W^T W)^-1 Omega (W^T W)^-1,
    Omega = G_0 + sum_l (1 - l / (lags + 1)) (G_l + G_l^T), G_l = sum_k g_k g_{k-l}^T, g_k = W_k^T r_k
    (the rows of sample k). A low-pass before the decimation correlates the errors of a few samples
    (at 200 Hz and a 1 kHz data set, ~5): s^2 (W^T W)^-1 then understates sigma. With instruments Z
    (IDIM-IV): (Z^T W)^-1 Omega (W^T Z)^-1, g_k = Z_k^T r_k."""
    m, p = W.shape
    Z = W if Z is None else Z
    g = (Z * r[:, None]).reshape(m // n_joints, n_joints, p).sum(axis=1)
    omega = g.T @ g
    for lag in range(1, lags + 1):
        G = g[lag:].T @ g[:-lag]
        omega += (1.0 - lag / (lags + 1.0)) * (G + G.T)
    A = np.linalg.pinv(Z.T @ W)
    return A @ omega @ A.T


def _estimate(W, y, beta, cov, names, method, n_joints, cond) -> Estimate:
    sigma = np.sqrt(np.maximum(np.diag(cov), 0.0))
    r = (y - W @ beta).reshape(-1, n_joints)
    N = r.shape[0]
    with np.errstate(divide="ignore"):
        rel = 100.0 * sigma / np.abs(beta)
    p = W.shape[1]
    return Estimate(beta, sigma, rel, list(names), method, cond, float(np.sqrt(np.mean(r * r))),
                    np.sqrt(np.mean(r * r, axis=0)), np.sqrt(np.sum(r * r, axis=0) / max(N - p, 1)), W.shape[0])


def idim_ols(W, y, names, n_joints: int, lags: int = 0) -> Estimate:
    """IDIM-OLS (module docstring). W (N n, r) the base observation matrix, y (N n,), rows sample-major;
    lags > 0: sigma from ``hac_covariance`` (errors correlated over that many samples)."""
    W, y = _check(W, y, n_joints)
    beta, s2, C, r = _ls(W, y)
    cov = hac_covariance(W, r, n_joints, lags) if lags > 0 else s2 * C
    return _estimate(W, y, beta, cov, names, "IDIM-OLS", n_joints, scaled_cond(W))


def joint_weights(W, y, n_joints: int) -> np.ndarray:
    """The WLS weights 1 / s_i (n,) of the two-step method: s_i^2 the OLS residual variance of joint i."""
    W, y = _check(W, y, n_joints)
    beta, *_ = np.linalg.lstsq(W, y, rcond=None)
    r = (y - W @ beta).reshape(-1, n_joints)
    s2 = np.sum(r * r, axis=0) / max(r.shape[0] - W.shape[1], 1)
    if np.any(s2 <= 0):
        s2 = np.where(s2 > 0, s2, np.max(s2) if np.max(s2) > 0 else 1.0)  # exact data: equal weights
    return 1.0 / np.sqrt(s2)


def idim_wls(W, y, names, n_joints: int, lags: int = 0) -> Estimate:
    """IDIM-WLS, the two-step weighted least squares (module docstring); lags as ``idim_ols``."""
    W, y = _check(W, y, n_joints)
    w = np.tile(joint_weights(W, y, n_joints), W.shape[0] // n_joints)
    Ww, yw = W * w[:, None], y * w
    beta, s2, C, r = _ls(Ww, yw)
    cov = hac_covariance(Ww, r, n_joints, lags) if lags > 0 else s2 * C
    return _estimate(W, y, beta, cov, names, "IDIM-WLS", n_joints, scaled_cond(W))


def idim_wls_bounded(W, y, names, n_joints: int, lower=None, upper=None, lags: int = 0) -> Estimate:
    """IDIM-WLS with bounds (physical consistency): lsq_linear on the weighted system; lower (r,)
    defaults to 0 (every base parameter of these models is a positive combination of masses,
    inertias and frictions), upper to +inf. sigma: the unbounded WLS's covariance (a bound that is
    active makes it an upper estimate)."""
    W, y = _check(W, y, n_joints)
    r = W.shape[1]
    lo = np.zeros(r) if lower is None else np.asarray(lower, dtype=float)
    hi = np.full(r, np.inf) if upper is None else np.asarray(upper, dtype=float)
    w = np.tile(joint_weights(W, y, n_joints), W.shape[0] // n_joints)
    Ww, yw = W * w[:, None], y * w
    norms = np.linalg.norm(Ww, axis=0)
    sol = scipy.optimize.lsq_linear(Ww / norms, yw, bounds=(lo * norms, hi * norms), method="bvls", tol=1e-12)
    beta = sol.x / norms
    _, s2, C, r = _ls(Ww, yw)
    cov = hac_covariance(Ww, r, n_joints, lags) if lags > 0 else s2 * C
    return _estimate(W, y, beta, cov, names, "IDIM-WLS bounded", n_joints, scaled_cond(W))


__all__ = ["COND_LIMIT", "Estimate", "scaled_cond", "check_excitation", "idim_ols", "hac_covariance", "joint_weights", "idim_wls",
           "idim_wls_bounded"]
