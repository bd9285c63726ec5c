"""Logs with a known truth for identification (issue 19): the bench's, the example file's, the tests'.

``rigid_scenario``: a built-in scenario on the rigid plant without the drives' cogging and the passive
joints' friction (exactly the model the regressor writes), one controller, no derived steps: the
plant's robot is then the truth of every base parameter. ``log_columns``: a closed-loop log's time,
encoder angles and drive torques under the names a log file maps (``identification.logs``), with
white torque noise as a real drive's current measurement has.
"""

from __future__ import annotations

import math

import numpy as np

from ..scenarios import Scenario


def rigid_scenario(name: str, controller: str, cycles: int | None = None, seconds: float | None = None,
                   **tables) -> Scenario:
    """Built-in scenario ``name`` on the rigid plant (its Ts, drives' limit, current loop and delay, encoder
    resolution; RK4 at 4 sub-steps; no cogging, passive friction or encoder noise), only ``controller``,
    no steps; ``cycles`` of the trajectory, or enough of them for ``seconds`` [s] of log; ``tables``:
    top-level tables replaced (e.g. robot={...}, trajectory={...})."""
    d = Scenario.builtin(name).to_dict()
    pl = d["plant"]
    d["plant"] = {"model": "rigid", "Ts": pl["Ts"], "substeps": 4,
                  "actuator": {k: pl["actuator"][k] for k in ("torque_limit", "current_loop_time_constant",
                                                              "delay_samples")},
                  "encoder": {"counts_per_rev": pl["encoder"]["counts_per_rev"], "noise_counts": 0.0}}
    d["steps"], d["comparison"] = [], {}
    d["controllers"] = [c for c in d["controllers"] if c["name"] == controller]
    d.update(tables)
    if cycles is not None:
        d["trajectory"]["cycles"] = cycles
    d["name"] = f"{name}-rigid-{controller}".replace("_", "-")
    sc = Scenario.from_dict(d, f"{name} on the rigid plant")
    if seconds is not None:
        from .pipeline import build

        b = build(sc)
        per_cycle = (b.held.duration - b.settle) / sc.trajectory.cycles
        sc = sc.override([f"trajectory.cycles={max(1, math.ceil((seconds - b.settle) / per_cycle))}"])
    return sc


def log_columns(log, tau_noise: float = 0.0, seed: int = 0, n: int | None = None) -> dict[str, np.ndarray]:
    """{"t", "q_meas_i", "tau_applied_i"} of the first ``n`` rows (default: the run's) of a Log, the torques
    plus white noise of ``tau_noise`` [N m] (``seed``)."""
    n = log.n_steps if n is None else min(n, log.n_steps)
    cols = {k: v[:n] for k, v in log.columns().items() if k == "t" or k.startswith(("q_meas_", "tau_applied_"))}
    rng = np.random.default_rng(seed)
    for k in cols:
        if tau_noise and k.startswith("tau_applied_"):
            cols[k] = cols[k] + rng.normal(0.0, tau_noise, n)
    return cols


__all__ = ["rigid_scenario", "log_columns"]
