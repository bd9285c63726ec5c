"""Metrics of a run, as in the paper's tables. Errors are reference minus measurement (what the
real robot's encoders report; the true error differs by at most one encoder count)."""

from __future__ import annotations

import numpy as np

from ..simulation.closed_loop import Log

G_EARTH = 9.81


def _range(a: np.ndarray) -> list[float]:
    """[min, max] of ``a``; NaN for no sample (a run stopped before the window)."""
    if a.size == 0:
        return [float("nan")] * 2
    return [float(np.min(a)), float(np.max(a))]


def _rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(a))) if a.size else float("nan")


def _max(a: np.ndarray) -> float:
    return float(np.max(a)) if a.size else float("nan")


def joint_metrics(log: Log, stop_mask: np.ndarray, torque_limit: float, window: np.ndarray | None = None) -> dict:
    """Table III metrics (degrees) plus torque, achieved acceleration and saturation.

    error_peaks_deg: [min, max] of q_d - q_meas over every joint and the whole run (or the rows in
    ``window``); stop_point_errors_deg: the same inside the stop windows; rmse_deg: RMS over every
    joint. Torque and acceleration peaks over the same rows; saturation over the whole run.
    """
    n = log.n_steps
    w = np.ones(n, dtype=bool) if window is None else np.asarray(window[:n], dtype=bool)
    e = np.degrees(log.q_ref[:n] - log.q_meas[:n])
    e_stop = e[stop_mask[:n] & w]
    e = e[w]
    return {
        "error_peaks_deg": _range(e),
        "stop_point_errors_deg": _range(e_stop) if e_stop.size else [float("nan")] * 2,
        "rmse_deg": _rms(e**2),
        "torque_peak_nm": _max(np.abs(log.tau_applied[:n][w])),
        "torque_command_peak_nm": _max(np.abs(log.tau_cmd[:n][w][np.isfinite(log.tau_cmd[:n][w])])),
        "peak_acceleration_g": _max(np.linalg.norm(log.xdd_true[:n][w], axis=1)) / G_EARTH,
        "saturated": bool(log.saturated or _max(np.abs(log.tau_cmd[:n][np.isfinite(log.tau_cmd[:n])])) >= torque_limit),
        "result": log.result,
    }


def velocity_rms_error(log: Log) -> float:
    """RMS over both joints of the velocity estimate minus the true velocity [rad/s]."""
    n = log.n_steps
    return float(np.sqrt(np.mean((log.qd_est[:n] - log.qd_true[:n]) ** 2)))


def cartesian_metrics(log: Log, mask: np.ndarray, torque_limit: float) -> dict:
    """Tables IV-V metrics (mm) over the rows in ``mask``, plus torque, acceleration, saturation.

    The error is e_c = x_d - x_meas with x_meas = FK(encoder angles), what the robot reports (as in
    the paper); rmse_mm is the RMS of its Euclidean norm, sqrt(mean |e_c|^2) ("the errors in all
    axes equally"); rmse_true_mm uses the plant's true plate position instead.
    error_peaks_xy_mm: [min, max] over the X and Y errors; error_peaks_z_mm: over Z.
    torque_peak_nm: max |applied motor torque|; peak_acceleration_g: max |x''| of the true plate.
    For the adaptive controller: m_tot_hat_kg, i_tot_hat_kgm2 at the last sample.
    """
    n = log.n_steps
    m = mask[:n]
    e = (log.x_ref[:n] - log.x_est[:n])[m] * 1000.0
    e_true = (log.x_ref[:n] - log.x_true[:n])[m] * 1000.0
    out = {
        "error_peaks_xy_mm": _range(e[:, :2]),
        "error_peaks_z_mm": _range(e[:, 2]),
        "rmse_mm": _rms(np.sum(e**2, axis=1)),
        "rmse_axes_mm": [float(v) for v in np.sqrt(np.mean(e**2, axis=0))] if len(e) else [float("nan")] * 3,
        "rmse_true_mm": _rms(np.sum(e_true**2, axis=1)),
        "torque_peak_nm": _max(np.abs(log.tau_applied[:n][m])),
        "torque_command_peak_nm": _max(np.abs(log.tau_cmd[:n][m][np.isfinite(log.tau_cmd[:n][m])])),
        "peak_acceleration_g": _max(np.linalg.norm(log.xdd_true[:n][m], axis=1)) / G_EARTH,
        "saturated": bool(log.saturated or _max(np.abs(log.tau_cmd[:n][np.isfinite(log.tau_cmd[:n])])) >= torque_limit),
        "result": log.result,
    }
    if "theta_hat" in log.internals:
        th = log.internals["theta_hat"][n - 1]
        out["m_tot_hat_kg"] = float(th[0])
        out["i_tot_hat_kgm2"] = float(th[1])
    return out


REST_SPEED = 5e-3
"""[m/s] below this plate speed a stopped robot counts as at rest (for ``stop_metrics``)."""


def stop_metrics(log: Log) -> dict | None:
    """The supervisor's stop as metrics.json records it (``Log.estop``: time, cause, code, values), with
    what the stop did, from the stop's period to the end of the hold: the plate's speed at the stop
    [m/s], the stopping distance (the largest distance of the plate from where it was at the stop)
    [mm], the time until its speed is below REST_SPEED [s] (None if not within the hold), and the
    peak applied torque during the stop [N.m]. None when the supervisor did not stop the run."""
    if log.estop is None:
        return None
    out = dict(log.estop)
    n = log.n_steps
    k0 = int(np.searchsorted(log.t[:n], log.estop["time_s"] - 1e-12))
    x = log.x_true[k0:n]
    if log.xd_true is not None:
        v = np.linalg.norm(log.xd_true[k0:n], axis=1)
    else:  # a five-bar logs no plate velocity: the difference of its positions
        Ts = float(log.t[1] - log.t[0]) if n > 1 else 1.0
        v = np.linalg.norm(np.diff(log.x_true[max(k0 - 1, 0):n], axis=0), axis=1) / Ts
        v = np.concatenate([v[:1], v])[-len(x):] if len(v) else np.zeros(len(x))
    ok = np.all(np.isfinite(x), axis=1)
    if len(x) == 0 or not ok[0]:
        out.update(speed_at_stop_m_s=None, stopping_distance_mm=None, time_to_rest_s=None, peak_torque_during_stop_nm=None)
        return out
    d = np.linalg.norm(x[ok] - x[0], axis=1)
    rest = np.nonzero(v < REST_SPEED)[0]
    tau = np.abs(log.tau_applied[k0:n])
    out.update(
        speed_at_stop_m_s=float(v[0]),
        stopping_distance_mm=float(1e3 * d.max()),
        time_to_rest_s=float(log.t[k0 + rest[0]] - log.t[k0]) if len(rest) else None,
        peak_torque_during_stop_nm=float(np.nanmax(tau)) if np.any(np.isfinite(tau)) else None,
        hold_s=float(log.t[n - 1] - log.t[k0]),
    )
    return out
