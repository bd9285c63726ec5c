"""Base parameters: the identifiable combinations of the standard parameters (as in FIGAROH,
Gautier 1991's numerical method).

A standard parameter whose column of Y is zero on every motion (a mass no equation sees) or a
linear combination of other columns (I_act and I_arm both multiply q'' only) cannot be told apart
from the others. On a stacked regressor W of many random states, the QR decomposition with column
pivoting W P = Q R gives the rank r: the number of diagonal entries |R_jj| > tol |R_00|. The
columns are first scaled to unit norm so that the units (kg against kg m^2) do not decide the rank.
The independent set is then chosen greedily in the order of the standard vector (the earlier
parameter of a dependent pair is kept, ``regressor``'s docstring), and the dependent columns
are expressed in it, W_d = W_b K (least squares, exact up to rounding): then

    W beta = W_b beta_b,    beta_b = beta_b,std + K beta_d

so each base parameter is its standard parameter plus the dependent ones regrouped into it with the
coefficients of K (e.g. "M_p + 2 M_f" in the lumped R4: M_tot = M_p + n M_f / 2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from .regressor import IdentificationError, describe, regressor, standard_parameters

RANK_TOL = 1e-8
"""Relative tolerance of the numerical rank: |R_jj| > RANK_TOL |R_00| on the unit-norm columns. The
exactly dependent columns of these models give |R_jj| ~ 1e-16; the weakest independent one (the
forearm mass of the thin-rod R4) ~0.1 on random states: a gap of 15 decades."""
COEF_TOL = 1e-9
"""A regrouping coefficient below this (on the unit-norm columns) is rounding, dropped."""


@dataclass(frozen=True)
class BaseParameters:
    """The base parameters of a robot's standard parameter vector (module docstring).

    independent: indices of the standard parameters kept (r,); dependent: the others; K (r, p - r):
    beta_b = beta[independent] + K beta[dependent]; names: a formula per base parameter; rank r;
    tol: RANK_TOL; diag: |R_jj| / |R_00| of the pivoted QR (p,), the margin of the rank decision."""

    independent: np.ndarray
    dependent: np.ndarray
    K: np.ndarray
    names: list[str]
    words: list[str]
    standard_names: list[str]
    rank: int
    tol: float
    diag: np.ndarray

    def of(self, beta) -> np.ndarray:
        """beta_b (r,) of a standard vector beta (p,)."""
        beta = np.asarray(beta, dtype=float)
        return beta[self.independent] + self.K @ beta[self.dependent]

    def columns(self, W: np.ndarray) -> np.ndarray:
        """W_b: the base columns of a regressor W (rows, p)."""
        return W[:, self.independent]


def _fmt(c: float) -> str:
    s = f"{abs(c):.6g}"
    return "" if s == "1" else s + " "


def _formula(lead: str, coefs, names) -> str:
    out = lead
    for c, nm in zip(coefs, names):
        out += f" {'+' if c > 0 else '-'} {_fmt(c)}{nm}"
    return out


def find_base_parameters(W: np.ndarray, names: list[str], tol: float = RANK_TOL) -> BaseParameters:
    """The base parameters of the regressor W (rows, p) whose columns are the standard parameters
    ``names`` (module docstring)."""
    W = np.asarray(W, dtype=float)
    p = W.shape[1]
    if W.shape[0] < p:
        raise IdentificationError(f"{W.shape[0]} rows cannot show the rank of {p} parameters")
    norms = np.linalg.norm(W, axis=0)
    scale = np.where(norms > 0, norms, 1.0)
    Wn = W / scale
    _, R, piv = scipy.linalg.qr(Wn, mode="economic", pivoting=True)
    d = np.abs(np.diag(R))
    diag = np.zeros(p)
    diag[piv] = d / d[0]
    rank = int(np.sum(d > tol * d[0]))
    keep = []
    R0 = np.linalg.qr(Wn, mode="r")  # Wn = Q R0: the columns of R0 (p x p) have Wn's singular values, cheaply
    for j in range(p):  # greedy in the standard order: keep j if it raises the rank
        if norms[j] <= tol * norms.max():
            continue
        trial = keep + [j]
        s = np.linalg.svd(R0[:, trial], compute_uv=False)
        if s[-1] > tol * s[0] and len(trial) <= rank:
            keep = trial
    if len(keep) != rank:
        raise IdentificationError(f"the greedy choice found {len(keep)} independent columns, the pivoted QR "
                                  f"{rank}: the rank is ill-determined at tol = {tol:g}")
    ind = np.array(keep, dtype=int)
    dep = np.array([j for j in range(p) if j not in keep], dtype=int)
    if dep.size:
        Kn = np.linalg.lstsq(Wn[:, ind], Wn[:, dep], rcond=None)[0]  # on unit columns: scale-free
        Kn = np.where(np.abs(Kn) > COEF_TOL, Kn, 0.0)
        K = Kn * scale[dep][None, :] / scale[ind][:, None]
    else:
        K = np.zeros((rank, 0))
    fnames, words = [], []
    for a, j in enumerate(ind):
        nz = [b for b in range(dep.size) if K[a, b] != 0.0]
        fnames.append(_formula(names[j], [K[a, b] for b in nz], [names[dep[b]] for b in nz]))
        words.append(_formula(describe(names[j]), [K[a, b] for b in nz], [describe(names[dep[b]]) for b in nz]))
    return BaseParameters(ind, dep, K, fnames, words, list(names), rank, tol, diag)


def random_states(robot, n_states: int = 400, rng: np.random.Generator | None = None):
    """(q, q', q'') (n_states, n) of random workspace points, velocities and accelerations: plate
    velocity ~N(0, 1 m/s), acceleration ~N(0, 100 m/s^2) per axis (Delta family); joint velocity
    ~N(0, 5 rad/s), acceleration ~N(0, 200 rad/s^2) (PAR2). Exciting every term at once, for the
    rank."""
    rng = np.random.default_rng(0) if rng is None else rng
    X = robot.workspace.sample(n_states, rng)
    n = robot.n_joints
    Q, Qd, Qdd = (np.empty((n_states, n)) for _ in range(3))
    if hasattr(robot, "inverse_jacobian"):  # Delta family: plate motion -> joints
        for k, x in enumerate(X):
            xd = rng.normal(0.0, 1.0, 3)
            xdd = rng.normal(0.0, 100.0, 3)
            Jm = robot.inverse_jacobian(x)
            Q[k] = robot.inverse_kinematics(x)
            Qd[k] = Jm @ xd
            Qdd[k] = Jm @ xdd + robot.inverse_jacobian_derivative(x, xd) @ xd
    else:
        for k, x in enumerate(X):
            Q[k] = robot.inverse_kinematics(x)
        Qd[:] = rng.normal(0.0, 5.0, (n_states, n))
        Qdd[:] = rng.normal(0.0, 200.0, (n_states, n))
    return Q, Qd, Qdd


def base_parameters(robot, model: str = "plant", n_states: int = 400, seed: int = 0,
                    tol: float = RANK_TOL) -> BaseParameters:
    """The base parameters of ``robot``'s regressor (``model``: the Delta family's "plant" or "lumped")
    from ``n_states`` random states (``random_states``)."""
    Q, Qd, Qdd = random_states(robot, n_states, np.random.default_rng(seed))
    W, names = regressor(robot, Q, Qd, Qdd, model)
    return find_base_parameters(W, names, tol)


def true_base_parameters(robot, bp: BaseParameters) -> np.ndarray:
    """beta_b of the robot's own (true) standard parameters."""
    return bp.of(standard_parameters(robot)[0])


__all__ = ["RANK_TOL", "COEF_TOL", "BaseParameters", "find_base_parameters", "random_states", "base_parameters",
           "true_base_parameters"]
