"""Scenario par2-20g: PAR2 on the 2D pick-and-place at 20 G, PD vs Dual Mode (Table III, Figs 8-10),
plus the velocity-estimator study (HGO vs backward difference across encoder resolutions)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from ..control.dual_mode import DEG, DualModeController, DualModeGains, DualModeModel
from ..control.pd import JointPD, PDGains
from ..estimation import BackwardDifference, HGOGains, HighGainObserver
from ..plant.hardware import ActuatorParams, EncoderParams
from ..plant.par2_plant import Par2Plant
from ..robots.par2 import Par2, Par2Params
from ..simulation.closed_loop import Log
from ..simulation.par2_loop import simulate_par2
from ..trajectories import PickAndPlace, Reference, joint_reference, par2_pick_and_place
from . import figures
from .metrics import joint_metrics, velocity_rms_error

# Table II as printed (units unstated), for the report.
PAPER_TABLE_II = {
    "Kp": 94.5, "Kd": 2.1, "lambda": 25, "K": "2 I", "d": 2.5, "alpha": 0.05,
    "eps, alpha_HGO1, alpha_HGO2": "0.002, 1, 1", "M_theta": 0.25, "gamma": 0.3345, "Ts [s]": 0.0005, "n cycles": 3,
}


@dataclass(frozen=True)
class Par2Experiment:
    """Everything that defines the par2-20g run. Copy with changes for studies."""

    peak_acceleration_g: float = 20.0
    n_cycles: int = 3
    payload_kg: float = 0.0
    Ts: float = 0.5e-3
    substeps: int = 4
    robot: Par2Params = field(default_factory=Par2Params)
    actuator: ActuatorParams = field(default_factory=ActuatorParams)
    encoder: EncoderParams = field(default_factory=EncoderParams)
    hgo: HGOGains = field(default_factory=HGOGains)
    pd: PDGains = field(default_factory=PDGains)
    dual_mode: DualModeGains = field(default_factory=DualModeGains)
    dual_mode_model: DualModeModel = field(default_factory=DualModeModel)
    estimator_study_bits: tuple[int, ...] = (10, 12, 14, 16, 17, 18, 20)
    seed: int = 0

    def replace(self, **changes) -> "Par2Experiment":
        return replace(self, **changes)

    @property
    def true_robot(self) -> Par2:
        """The simulated robot (payload included). Only the plant is built from it."""
        return Par2(self.robot.replace(payload_mass=self.payload_kg))

    def cycle(self) -> PickAndPlace:
        return par2_pick_and_place(self.peak_acceleration_g, self.n_cycles)

    def reference(self) -> tuple[PickAndPlace, Reference]:
        pp = self.cycle()
        t = np.arange(0.0, pp.trajectory.duration + self.Ts / 2, self.Ts)
        # the reference is planned on the nominal robot (what the user commands)
        return pp, joint_reference(Par2(self.robot), pp.trajectory, t)

    def plant(self, encoder: EncoderParams | None = None) -> Par2Plant:
        return Par2Plant(self.true_robot, self.Ts, self.substeps, self.actuator, encoder or self.encoder, self.seed)

    def observer(self, estimator: str = "hgo"):
        if estimator == "hgo":
            return HighGainObserver(self.hgo, self.Ts, 2)
        if estimator == "backward_difference":
            return BackwardDifference(self.Ts, 2)
        raise ValueError(f"unknown estimator {estimator!r}")

    def controller(self, name: str):
        if name == "pd":
            return JointPD(self.pd, 2)
        if name == "dual_mode":
            return DualModeController(self.dual_mode, self.dual_mode_model, self.Ts)
        raise ValueError(f"unknown controller {name!r}")

    def run_one(self, controller: str, ref: Reference, estimator: str = "hgo", encoder=None) -> Log:
        return simulate_par2(self.plant(encoder), self.observer(estimator), self.controller(controller), ref)


CONTROLLERS = ("pd", "dual_mode")


def run(exp: Par2Experiment, progress=None) -> dict:
    """Run the scenario; returns {"metrics": ..., "logs": {...}, "study_logs": {...}, "cycle": ...}."""
    pp, ref = exp.reference()
    mask = pp.stop_mask(ref.t)
    lim = exp.actuator.torque_limit
    logs, metrics = {}, {}
    tick = progress or (lambda label: None)
    for name in CONTROLLERS:
        tick(f"{name} (HGO)")
        logs[name] = exp.run_one(name, ref)
        metrics[name] = joint_metrics(logs[name], mask, lim)
        metrics[name]["velocity_rms_error_rad_s"] = velocity_rms_error(logs[name])
    # estimator study: the Dual Mode controller with each estimator and encoder resolution
    rows, study_logs = [], {}
    for bits in exp.estimator_study_bits:
        enc = replace(exp.encoder, counts_per_rev=2**bits)
        for est in ("hgo", "backward_difference"):
            tick(f"estimators: {est}, 2^{bits} counts/rev")
            log = exp.run_one("dual_mode", ref, est, enc)
            m = joint_metrics(log, mask, lim)
            rows.append({
                "estimator": est, "counts_per_rev": 2**bits, "velocity_rms_error": velocity_rms_error(log),
                "dual_mode_rmse_deg": m["rmse_deg"], "dual_mode_error_peaks_deg": m["error_peaks_deg"],
                "dual_mode_stop_point_errors_deg": m["stop_point_errors_deg"],
                "dual_mode_peak_acceleration_g": m["peak_acceleration_g"], "saturated": m["saturated"],
                "result": m["result"],
            })
            if enc.counts_per_rev == exp.encoder.counts_per_rev:
                study_logs[est] = log
    swing = np.degrees([ref.q.min(), ref.q.max()])
    return {
        "metrics": metrics,
        "estimator_study": rows,
        "logs": logs,
        "study_logs": study_logs,
        "cycle": pp,
        "reference": ref,
        "reference_info": {
            "peak_acceleration_g_on_samples": float(np.max(np.linalg.norm(ref.xdd, axis=1)) / 9.81),
            "joint_swing_deg": [float(swing[0]), float(swing[1])],
            "stroke_m": float(np.ptp(ref.x[:, 0])),
            "lift_m": float(np.ptp(ref.x[:, 1])),
            "duration_s": float(ref.t[-1]),
        },
    }


def gains_table(exp: Par2Experiment) -> list[tuple[str, str, str]]:
    """(parameter, paper's Table II, pkmlab) rows for the report."""
    g, p, h = exp.dual_mode, exp.pd, exp.hgo
    return [
        ("Kp (PD)", "94.5", f"{p.kp:.0f} N.m/rad ({p.kp * DEG:.1f} N.m/deg)"),
        ("Kd (PD)", "2.1", f"{p.kd:.1f} N.m.s/rad ({p.kd * DEG:.2f} N.m.s/deg)"),
        ("lambda", "25", f"{g.lam:g} 1/s"),
        ("K", "2 I", f"{g.K:g} I N.m.s/rad ({g.K * DEG:.2f} per deg)"),
        ("d", "2.5", f"{g.d:g} N.m"),
        ("alpha", "0.05", f"{g.alpha:.3g} s/rad ({g.alpha * DEG:.3g} per deg/s)"),
        ("eps, alpha_HGO1, alpha_HGO2", "0.002, 1, 1", f"{h.eps:g} s, {h.alpha1:g}, {h.alpha2:g} ({h.method})"),
        ("M_theta", "0.25", f"{g.m_theta:g}"),
        ("gamma", "0.3345", "diag(" + ", ".join(f"{v:g}" for v in g.gamma) + ")"),
        ("Ts", "0.0005 s", f"{exp.Ts:g} s"),
        ("n (cycles)", "3", f"{exp.n_cycles}"),
    ]


def write_figures(result: dict, exp: Par2Experiment, fig_dir: Path) -> dict[str, str]:
    fig_dir.mkdir(parents=True, exist_ok=True)
    logs, pp = result["logs"], result["cycle"]
    out = {
        "tracking": figures.joint_tracking(logs, fig_dir / "fig08_tracking.png", t_max=pp.cycle_time),
        "errors": figures.joint_errors(logs, fig_dir / "fig09_errors.png", pp.stop_windows),
        "torques": figures.joint_torques(logs, fig_dir / "fig10_torques.png", exp.actuator.torque_limit, t_max=pp.cycle_time),
        "velocity": figures.velocity_estimates(result["study_logs"], fig_dir / "velocity_estimates.png", t_max=pp.cycle_time),
        "estimators": figures.estimator_sweep(result["estimator_study"], fig_dir / "estimator_sweep.png"),
        "adaptation": figures.adaptive_parameters(logs["dual_mode"], exp.dual_mode_model.nominal_parameters(),
                                                  fig_dir / "adaptive_parameters.png"),
    }
    return {k: str(v.relative_to(fig_dir.parent)) for k, v in out.items()}


def config_dict(exp: Par2Experiment) -> dict:
    return asdict(exp)
