"""Figures in the style of the paper (PNG, vector-clean lines, SI units or degrees as in the paper)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

STYLE = {"pd": dict(ls="--", color="tab:red", label="PD"), "dual_mode": dict(ls="-", color="tab:blue", label="Dual Mode")}
plt.rcParams.update({"font.size": 9, "axes.grid": True, "grid.alpha": 0.3, "savefig.dpi": 150})


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def joint_tracking(logs: dict, path: Path, t_max: float | None = None) -> Path:
    """Fig. 8: q1, q2 [deg] of each controller against the reference."""
    fig, axs = plt.subplots(2, 1, figsize=(6.5, 4.2), sharex=True)
    any_log = next(iter(logs.values()))
    for j, ax in enumerate(axs):
        for name, log in logs.items():
            n = log.n_steps
            ax.plot(log.t[:n], np.degrees(log.q_meas[:n, j]), lw=1, **STYLE.get(name, {"label": name}))
        ax.plot(any_log.t, np.degrees(any_log.q_ref[:, j]), ":", color="k", lw=1, label="Ref. trajectory")
        ax.set_ylabel(f"q{j + 1} [deg]")
        if t_max:
            ax.set_xlim(0, t_max)
    axs[0].legend(loc="best", fontsize=8)
    axs[-1].set_xlabel("t [s]")
    return _save(fig, path)


def joint_errors(logs: dict, path: Path, stop_windows=()) -> Path:
    """Fig. 9: tracking errors q_d - q [deg]; stop windows shaded."""
    fig, axs = plt.subplots(2, 1, figsize=(6.5, 4.2), sharex=True)
    for j, ax in enumerate(axs):
        for a, b in stop_windows:
            ax.axvspan(a, b, color="0.85", lw=0)
        for name, log in logs.items():
            n = log.n_steps
            ax.plot(log.t[:n], np.degrees(log.q_ref[:n, j] - log.q_meas[:n, j]), lw=1, **STYLE.get(name, {"label": name}))
        ax.set_ylabel(f"error q{j + 1} [deg]")
    axs[0].legend(loc="best", fontsize=8)
    axs[-1].set_xlabel("t [s]  (shaded: stop-point windows)")
    return _save(fig, path)


def joint_torques(logs: dict, path: Path, limit: float, t_max: float | None = None) -> Path:
    """Fig. 10: applied motor torques [N.m]."""
    fig, axs = plt.subplots(2, 1, figsize=(6.5, 4.2), sharex=True)
    for j, ax in enumerate(axs):
        for name, log in logs.items():
            n = log.n_steps
            ax.plot(log.t[:n], log.tau_applied[:n, j], lw=1, **STYLE.get(name, {"label": name}))
        ax.axhline(limit, color="k", lw=0.6, ls="-.")
        ax.axhline(-limit, color="k", lw=0.6, ls="-.")
        ax.set_ylabel(f"u{j + 1} [N.m]")
        if t_max:
            ax.set_xlim(0, t_max)
    axs[0].legend(loc="best", fontsize=8)
    axs[-1].set_xlabel("t [s]  (dash-dot: torque limit)")
    return _save(fig, path)


def velocity_estimates(logs: dict, path: Path, t_max: float | None = None) -> Path:
    """Velocity estimates (HGO, backward difference) against the true joint velocity, joint 1."""
    fig, axs = plt.subplots(2, 1, figsize=(6.5, 4.2), sharex=True)
    ref = next(iter(logs.values()))
    n = ref.n_steps
    axs[0].plot(ref.t[:n], ref.qd_true[:n, 0], color="k", lw=1.2, label="true")
    for name, log in logs.items():
        m = log.n_steps
        axs[0].plot(log.t[:m], log.qd_est[:m, 0], lw=0.8, label=name)
        axs[1].plot(log.t[:m], log.qd_est[:m, 0] - log.qd_true[:m, 0], lw=0.8, label=name)
    axs[0].set_ylabel("q1' [rad/s]")
    axs[1].set_ylabel("estimate - true [rad/s]")
    axs[0].legend(fontsize=8)
    axs[-1].set_xlabel("t [s]")
    if t_max:
        axs[0].set_xlim(0, t_max)
    return _save(fig, path)


def estimator_sweep(rows: list[dict], path: Path) -> Path:
    """RMS velocity error and Dual Mode RMSE against encoder resolution, for each estimator."""
    fig, axs = plt.subplots(1, 2, figsize=(7.5, 3.2))
    for est, mk in (("hgo", "o-"), ("backward_difference", "s--")):
        r = [x for x in rows if x["estimator"] == est]
        bits = [np.log2(x["counts_per_rev"]) for x in r]
        axs[0].semilogy(bits, [x["velocity_rms_error"] for x in r], mk, label=est)
        axs[1].semilogy(bits, [x["dual_mode_rmse_deg"] for x in r], mk, label=est)
    axs[0].set_xlabel("encoder resolution [bits/rev]")
    axs[0].set_ylabel("RMS velocity error [rad/s]")
    axs[1].set_xlabel("encoder resolution [bits/rev]")
    axs[1].set_ylabel("Dual Mode RMSE [deg]")
    axs[0].legend(fontsize=8)
    return _save(fig, path)


def adaptive_parameters(log, a_nom, path: Path) -> Path:
    """a_hat - a_nom of the Dual Mode controller over time."""
    fig, ax = plt.subplots(figsize=(6.5, 2.8))
    a = log.internals["a_hat"][: log.n_steps]
    for i in range(a.shape[1]):
        ax.plot(log.t[: log.n_steps], a[:, i] - a_nom[i], lw=1, label=f"theta{i + 1} = a{i + 1} - a{i + 1},nom")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("theta (SI units of each a_i)")
    ax.legend(fontsize=7, ncol=2)
    return _save(fig, path)
