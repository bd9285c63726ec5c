"""Metrics of a run, as in the paper's tables. Errors are reference minus measurement (what the
real robot's encoders report; the true error differs by at most one encoder count)."""

from __future__ import annotations

import numpy as np

from ..simulation.closed_loop import Log

G_EARTH = 9.81


def _range(a: np.ndarray) -> list[float]:
    return [float(np.min(a)), float(np.max(a))]


def joint_metrics(log: Log, stop_mask: np.ndarray, torque_limit: float) -> dict:
    """Table III metrics (degrees) plus torque, achieved acceleration and saturation.

    error_peaks_deg: [min, max] of q_d - q_meas over both joints and the whole run;
    stop_point_errors_deg: the same inside the stop windows; rmse_deg: RMS over both joints.
    """
    n = log.n_steps
    e = np.degrees(log.q_ref[:n] - log.q_meas[:n])
    e_stop = e[stop_mask[:n]]
    return {
        "error_peaks_deg": _range(e),
        "stop_point_errors_deg": _range(e_stop) if e_stop.size else [float("nan")] * 2,
        "rmse_deg": float(np.sqrt(np.mean(e**2))),
        "torque_peak_nm": float(np.max(np.abs(log.tau_applied[:n]))),
        "torque_command_peak_nm": float(np.max(np.abs(log.tau_cmd[:n]))),
        "peak_acceleration_g": float(np.max(np.linalg.norm(log.xdd_true[:n], axis=1)) / G_EARTH),
        "saturated": bool(log.saturated or np.max(np.abs(log.tau_cmd[:n])) >= torque_limit),
        "result": log.result,
    }


def velocity_rms_error(log: Log) -> float:
    """RMS over both joints of the velocity estimate minus the true velocity [rad/s]."""
    n = log.n_steps
    return float(np.sqrt(np.mean((log.qd_est[:n] - log.qd_true[:n]) ** 2)))
