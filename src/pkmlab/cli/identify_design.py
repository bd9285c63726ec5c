"""`pkmlab identify design` and `pkmlab identify modes` (see ``identify``; issue 19, parts 2-3).

``design`` writes a scenario: the robot, an exciting Fourier trajectory (``identification.excitation``)
or, with ``--modal``, a hold with a drive excitation (``control/excitation.py``), the plant, drives,
encoders, supervisor and a tracking controller of the robot's built-in scenario, and full-rate signals.
``modes`` reads a run folder of such a scenario (or a log and the scenario it ran) and writes the
modal identification (``identification.modal``): modes.json, report.md, figures/frf.png and the
elastic plant's [plant.params] (plant-params.toml).
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np
import typer

from ..errors import ConfigError
from ..exits import err, out, run_errors
from .common import _check_out_file, _progress, _read_toml, _write_text_file
from .identify import identify_app

FAMILY_SCENARIO = {"r4": "r4-30g", "par2": "par2-20g", "delta": "delta-adept"}
"""The built-in scenario whose plant, drives, encoders, supervisor and controllers a preset's design takes."""
TRACKING_KINDS = {"delta": "dual_space_ff", "five_bar": "pd"}
"""The controller kind of the base scenario that tracks the designed trajectory."""
VELOCITY_FRACTION = 0.75
"""The design's joint velocity bound: this fraction of the supervisor's joint_velocity_limit."""
BOX_FRACTION = 0.7
"""The design's box: this fraction of the supervisor's workspace box about the centre (and of its radius)."""
DEFAULT_BOX = {"delta": (0.10, 0.10, 0.04), "five_bar": (0.20, 0.08)}
"""[m] the design's half-widths when the supervisor states no workspace box."""
BAND = (0.5, 4.0)
"""The drive excitation's band, in units of the plant's first mode f_1: the antiresonances of the locked
modes and, above, the drives' own resonances (R4's rotors at ~3.6 f_1). Measured: up to 4 f_1 the fit's
relative residual stays below 0.1 on r4-30g and par2-20g; with PAR2's lines up to 5 f_1 (its 2 kHz
samples, its 2^17-count encoders) the model no longer fits (0.9)."""
DEFAULT_VELOCITY_LIMIT = 40.0
"""[rad/s] the joint velocity bound's base when the supervisor has none (the built-in scenarios' limit)."""
MODAL_AMPLITUDE = 0.3
"""The drive excitation's peak: this fraction of the drives' torque limit (r4-30g: 38 N m, its peak applied
torque 33 N m; at 0.45 the rotors' internal mode deflects the encoders beyond what the forward kinematics
closes and the estimator stops the run)."""


def _base(source: str) -> tuple[dict, str]:
    """(the scenario dict a design starts from, its robot's name) of a preset, a built-in scenario, a
    scenario file or a robot file."""
    from ..scenarios import Scenario, builtin_names, registry as R

    if source in R.ROBOT_PRESETS:
        d = Scenario.builtin(FAMILY_SCENARIO[source]).to_dict()
        d["robot"] = {"preset": source}
        return d, source
    if source in builtin_names():
        return Scenario.builtin(source).to_dict(), source
    path = Path(source)
    if not path.is_file():
        raise ConfigError(f"--robot {source}: not a robot ({', '.join(R.ROBOT_PRESETS)}), a built-in scenario "
                          f"({', '.join(builtin_names())}) or a file")
    data = _read_toml(path, f"--robot {path}")
    if "trajectory" in data:
        return Scenario.from_toml(path).to_dict(), path.stem
    if not isinstance(data.get("robot"), dict):
        raise ConfigError(f"--robot {path}: expected a [robot] table (preset, or family with params), as in a scenario")
    rob = data["robot"]
    fam = R.ROBOT_PRESETS[rob["preset"]].family if rob.get("preset") in R.ROBOT_PRESETS else rob.get("family")
    name = {"five_bar": "par2-20g", "delta": "r4-30g"}.get(fam)
    if name is None:
        raise ConfigError(f"--robot {path}: robot.family must be five_bar or delta (or a preset), got {fam!r}")
    d = Scenario.builtin(name).to_dict()
    d["robot"] = rob
    return d, path.stem


def _strip_studies(d: dict) -> dict:
    for k in ("steps", "comparison", "reproduces"):
        d.pop(k, None)
    d["outputs"] = dict(d.get("outputs", {}), signals_decimation=1)
    # a gain that refers to a step ("@...") is left to the robot's default: the studies are gone
    d["controllers"] = [dict(c, gains={k: v for k, v in c.get("gains", {}).items()
                                       if not (isinstance(v, str) and v.startswith("@"))}) for c in d["controllers"]]
    return d


def _controller(d: dict, kind: str) -> dict:
    """The base scenario's first controller of ``kind`` (else its first)."""
    return next((c for c in d["controllers"] if c["kind"] == kind), d["controllers"][0])


def _limits(res, family: str, centre):
    from ..identification.excitation import DesignLimits

    sup = res.supervisor
    box = DEFAULT_BOX[family]
    wb = getattr(sup, "workspace_box", None)  # sup: None when the scenario has no [supervisor]
    if wb is not None and family == "delta":
        half = [min(c - lo, hi - c) for c, (lo, hi) in zip(centre, np.asarray(wb).reshape(3, 2))]
        box = [BOX_FRACTION * h for h in half]
        rad = getattr(sup, "workspace_radius", None)
        if rad:
            box[0] = min(box[0], 0.98 * (rad - math.hypot(centre[0], centre[1])) / math.sqrt(2))
            box[1] = min(box[1], box[0])
        if min(box) <= 0:
            raise ConfigError(f"the centre {list(centre)} m is outside the supervisor's workspace box {wb}")
    vlim = getattr(sup, "joint_velocity_limit", 0.0) or DEFAULT_VELOCITY_LIMIT
    return DesignLimits(box=tuple(float(b) for b in box), torque_limit=float(res.actuator.torque_limit),
                        joint_velocity_limit=VELOCITY_FRACTION * vlim)


def modal_gains(d: dict, family: str, res, seconds: float | None, seed: int) -> dict:
    """The drive excitation's gains for the base scenario ``d`` (resolved ``res``): the hold PD of its
    joint PD controller, the band BAND x f_1 of its elastic plant (the plant's own f_1, else the
    robot's parts'), 0.25 s periods (4 Hz lines), 2 periods per realization, ``seconds`` of data over
    the drives (default 6 realizations each), the peak MODAL_AMPLITUDE of the torque limit."""
    from ..control.excitation import ExcitationGains
    from ..plant.elastic_params import ElasticParams

    pd = next((c for c in d["controllers"] if c["kind"] == "pd"), None)
    g = ExcitationGains()
    kp, kd = (pd["gains"].get("kp", g.kp), pd["gains"].get("kd", g.kd)) if pd else (g.kp, g.kd)
    pp = res.plant_params if isinstance(res.plant_params, ElasticParams) else ElasticParams()
    f1 = pp.resolve(res.robot).first_mode_hz
    period, periods, start = 0.25, 2, max(0.3, d["protocol"].get("settle_time_s", 0.0))
    n = res.robot.n_joints
    per_real = n * periods * period
    real = 6 if seconds is None else max(1, int(round((seconds - start) / per_real)))
    return {"kp": float(kp), "kd": float(kd), "signal": "multisine",
            "amplitude": round(MODAL_AMPLITUDE * float(res.actuator.torque_limit), 3),
            "f_min_hz": round(BAND[0] * f1, 1), "f_max_hz": round(BAND[1] * f1, 1), "period_s": period,
            "periods": periods,
            "realizations": real, "seed": int(seed), "start_s": start}


def _centre(res):
    from ..plant.elastic_parts import reference_pose

    return [float(v) for v in reference_pose(res.robot)]


@identify_app.command("design")
def design(
    robot: str = typer.Option(..., "--robot", metavar="PRESET|FILE|SCENARIO", help="A robot preset (r4, par2, delta), a robot file, a built-in scenario or a scenario file: its plant, drives, encoders, supervisor and controllers are the written scenario's."),
    out_file: Path = typer.Option(..., "--out", "-o", metavar="FILE", help="The scenario file to write (TOML)."),
    modal: bool = typer.Option(False, "--modal", help="A drive excitation (multisine, one drive at a time, the robot held at its reference point) for `pkmlab identify modes`, instead of an exciting trajectory."),
    seconds: float = typer.Option(None, "--seconds", help="Length of the data [s] (default: 5 s of trajectory; --modal: 6 realizations per drive)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the design's optimiser (or of the multisine's phases)."),
    frequency: float = typer.Option(4.0, "--frequency", help="The Fourier series' base frequency f_f [Hz]."),
    harmonics: int = typer.Option(5, "--harmonics", help="Its number of harmonics H."),
    budget: int = typer.Option(800, "--budget", help="The optimiser's evaluations."),
    force: bool = typer.Option(False, "--force", help="Replace the --out file if it exists."),
):
    """Write a scenario that excites the robot for identification: a Fourier-series trajectory whose base
    regressor is best conditioned within the workspace, joint, velocity and torque limits (`pkmlab
    identify dynamics` reads its run), or with --modal a drive excitation (`pkmlab identify modes`).
    Run it with `pkmlab run --config FILE`, or on a robot through `pkmlab target` / the real-time loop."""
    from ..scenarios import Scenario, resolve

    with run_errors():
        _check_out_file(out_file, force)
        if seconds is not None and not (math.isfinite(seconds) and seconds > 0):
            raise ConfigError(f"--seconds must be a duration > 0 s, got {seconds}")
        d, name = _base(robot)
        d = _strip_studies(d)
        res = resolve(Scenario.from_dict(d, f"--robot {robot}"), place=False)
        fam = res.family
        centre = _centre(res)
        if modal:
            g = modal_gains(d, fam, res, seconds, seed)
            est = next((c for c in d["controllers"] if c["kind"] == "pd"), d["controllers"][0]).get("estimator")
            from ..control.excitation import ExcitationGains

            dur = ExcitationGains(**g).duration(res.robot.n_joints) + 0.01
            d["name"] = f"{name}-modal"
            d["description"] = (f"drive excitation of {res.robot_name} for modal identification: a multisine of "
                                f"{g['amplitude']:g} N m peak over {g['f_min_hz']:g}-{g['f_max_hz']:g} Hz on one drive "
                                f"at "
                                f"a time, held at {centre} m (`pkmlab identify modes RUN_DIR`)")
            d["controllers"] = [{"name": "excitation", "kind": "drive_excitation", "description": "joint PD hold + "
                                 "multisine on one drive at a time", "gains": g, **({"estimator": est} if est else {})}]
            d["trajectory"] = {"kind": "hold", "peak_acceleration_g": 1.0,
                               "params": {"duration": dur, "centre": centre}}
            d["protocol"] = dict(d["protocol"], settle_time_s=0.0)
            head = (f"# written by `pkmlab identify design --modal` (seed {seed}): {d['description']}\n"
                    f"# {g['realizations']} realizations x {g['periods']} periods of {g['period_s']:g} s per drive, "
                    f"{dur:.2f} s in all\n")
            if d["plant"].get("model") != "elastic":  # a real robot is its own plant; a rigid simulated one has none
                head += ("# the simulated plant is rigid (no transmission to identify): run this on a robot, or set "
                         "plant.model = \"elastic\"\n")
        else:
            from ..identification.excitation import design_excitation

            lim = _limits(res, fam, centre)
            with _progress() as bar:
                task = bar.add_task("designing the exciting trajectory", total=budget)
                dz = design_excitation(res.robot, centre, lim, frequency_hz=frequency, harmonics=harmonics, seed=seed,
                                       evaluations=budget, progress=lambda k, n: bar.update(task, completed=k))
            tr = dz.trajectory
            T = 5.0 if seconds is None else seconds
            cycles = max(1, int(round(T * frequency)))
            ctrl = dict(_controller(d, TRACKING_KINDS[fam]), name=TRACKING_KINDS[fam])
            d["name"] = f"{name}-excitation"
            d["description"] = (f"exciting trajectory of {res.robot_name} for dynamic identification: cond(W_b) "
                                f"{dz.cond:.3g}, {cycles} periods of {1 / frequency:g} s")
            d["controllers"] = [ctrl]
            d["trajectory"] = {"kind": "fourier", "peak_acceleration_g": float(dz.peak_acceleration_g),
                               "cycles": cycles,
                               "params": {"frequency_hz": float(frequency), "harmonics": int(harmonics),
                                          "a": [float(v) for v in tr.a.ravel()], "b": [float(v) for v in tr.b.ravel()],
                                          "centre": centre}}
            used = ", ".join(f"{k} {100 * v:.0f} %" for k, v in dz.margins.items())
            head = (f"# written by `pkmlab identify design` (seed {seed}, {dz.evaluations} evaluations): cond(W_b) = "
                    f"{dz.cond:.4g} on unit-norm columns ({len(dz.base_names)} base parameters)\n"
                    f"# limits used: {used} (box {list(lim.box)} m, torque {lim.torque_fraction:g} x "
                    f"{lim.torque_limit:g} N m, joint velocity {lim.joint_velocity_limit:g} rad/s)\n")
        sc = Scenario.from_dict(d, str(out_file))  # what is written loads
        _write_text_file(out_file, head + sc.to_toml(), force)
    out.print(f"wrote {out_file}: " + head.splitlines()[0].split(": ", 1)[1], highlight=False)


# ---------------------------------------------------------------------------------------------------
# modes
# ---------------------------------------------------------------------------------------------------


def _excitation_of(scenario_text: str, where: str):
    """(robot, pose, ExcitationGains, ActuatorParams) of a drive-excitation scenario's text."""
    from ..scenarios import Scenario, resolve

    sc = Scenario.from_text(scenario_text, where)
    res = resolve(sc, place=False)
    rc = next((c for c in res.controllers if c.kind.kind == "drive_excitation"), None)
    if rc is None:
        raise ConfigError(f"{where}: no drive_excitation controller: not a `pkmlab identify design --modal` scenario")
    pose = np.asarray(sc.trajectory.params.get("centre", _centre(res)), dtype=float)
    robot = res.robot.with_params(payload_mass=sc.protocol.payload_kg) if sc.protocol.payload_kg else res.robot
    return robot, pose, rc.gains, res.actuator


def _report(fit, blocks, truth_note: str, src: str) -> str:
    lines = [f"# Modal identification of {src}", "",
             "The drive torque (tau_applied) -> encoder (q_meas, the motor side) FRFs, the elastic model fitted on "
             "them (`pkmlab.identification.modal`, docs/excitation-and-modes.md) and its modes.", "",
             "![FRF](figures/frf.png)", "",
             "| transmission | value |", "|---|---|",
             f"| stiffness k | {fit.k:.6g} N m/rad |", f"| damping c | {fit.c:.6g} N m s/rad |",
             f"| motor-side inertia J_m | {fit.Jm:.6g} kg m^2 |", f"| motor friction slope b | {fit.b:.4g} N m s/rad |",
             f"| fit's relative residual (RMS) | {fit.residual:.3g} |",
             f"| per joint k_i [N m/rad] | {', '.join(f'{v:.5g}' for v in fit.k_joint)} |",
             f"| per joint c_i [N m s/rad] | {', '.join(f'{v:.4g}' for v in fit.c_joint)} |", "",
             "| mode | locked f_n [Hz] | zeta | free f_n [Hz] | zeta |", "|---|---|---|---|---|"]
    for j in range(max(len(fit.locked_hz), len(fit.free_hz))):
        lk = (f"{fit.locked_hz[j]:.3f} | {fit.locked_zeta[j]:.4f}" if j < len(fit.locked_hz) else " | ")
        fr = (f"{fit.free_hz[j]:.3f} | {fit.free_zeta[j]:.4f}" if j < len(fit.free_hz) else " | ")
        lines.append(f"| {j + 1} | {lk} | {fr} |")
    coh = min(float(np.min(b.coherence)) for b in blocks)
    lines += ["", f"First mode (motors locked, reference pose: the elastic plant's first_mode_hz): "
              f"**{fit.first_mode_hz:.3f} Hz**, zeta_1 **{fit.damping_ratio:.4f}**. Drives excited: "
              f"{sorted({b.drive + 1 for b in blocks})}; {len(blocks)} realizations; lowest coherence {coh:.3f}.",
              "", "The elastic plant's parameters (plant-params.toml):", "", "```toml", _snippet(fit), "```"]
    if truth_note:
        lines += ["", truth_note]
    return "\n".join(lines) + "\n"


def _snippet(fit) -> str:
    kj = ", ".join(f"{v:.5g}" for v in fit.k_joint)
    return (f"[plant.params]\n# identified: k = {fit.k:.6g} N m/rad, c = {fit.c:.6g} N m s/rad (every joint; "
            f"per joint k_i = {kj})\n"
            f"first_mode_hz = {fit.first_mode_hz:.6g}\ndamping_ratio = {fit.damping_ratio:.6g}\n"
            f"motor_inertia = {fit.Jm:.6g}\n")


@identify_app.command("modes")
def modes(
    source: Path = typer.Argument(..., metavar="RUN_DIR|LOG", help="A run folder of a `pkmlab identify design --modal` scenario, or a log (Parquet or CSV: t, tau_applied_i, q_meas_i, excitation_i) with --scenario."),
    out_dir: Path = typer.Option(..., "--out", "-o", metavar="DIR", help="Output folder: modes.json, report.md, figures/frf.png, plant-params.toml."),
    scenario: Path = typer.Option(None, "--scenario", metavar="FILE", help="The drive-excitation scenario the log ran (default: the run folder's own)."),
    band: str = typer.Option(None, "--band", metavar="LO,HI", help="The lines used [Hz] (default: every excited line)."),
    fit_friction: bool = typer.Option(False, "--fit-friction", help="Fit the motors' friction slope instead of taking the robot's own friction model off the torques."),
    force: bool = typer.Option(False, "--force", help="Replace a non-empty --out folder pkmlab wrote."),
):
    """Identify the elastic transmissions from a drive excitation: the drives' FRFs (H1) and coherence,
    the elastic model fitted on them, its modes (f_n, zeta) and per joint k and c, written as the
    elastic plant's [plant.params]."""
    import json

    from ..identification.modal import identify_modes, mechanism, read_drive_log
    from ..report import rundir
    from ..report.figures.modes import plot_drive_frf
    from .common import _floats_n

    with run_errors():
        rundir.check_out_dir(out_dir, force)
        f_band = _floats_n("--band", band, 2)
        log, text = read_drive_log(source)
        where = str(source)
        if scenario is not None:
            text, where = scenario.read_text(encoding="utf-8") if scenario.is_file() else None, str(scenario)
        if text is None:
            raise ConfigError(f"{source}: no scenario to read the excitation from: give --scenario FILE (the scenario "
                              "the log ran)")
        robot, pose, g, act = _excitation_of(text, where)
        started = time.time()
        from ..identification.modal import check_drive_log

        check_drive_log(log.t, log.u, log.y, log.r, act.torque_limit)
        blocks, fit = identify_modes(log, robot, pose, g.period_s, g.periods, f_band, friction=not fit_friction,
                                     time_constant=act.current_loop_time_constant)
        doc = {"source": str(source), "robot": robot.name, "pose_m": pose.tolist(),
               "frf": "H1 = S_uy / S_uu, u = tau_applied (drive torque), y = q_meas (encoder, motor side)",
               "drives_excited": sorted({b.drive + 1 for b in blocks}), "realizations": len(blocks),
               "lowest_coherence": min(float(np.min(b.coherence)) for b in blocks),
               "transmission": {"stiffness_nm_per_rad": fit.k, "damping_nms_per_rad": fit.c,
                                "motor_inertia_kgm2": fit.Jm, "motor_friction_slope_nms_per_rad": fit.b,
                                "per_joint": [{"joint": i + 1, "stiffness_nm_per_rad": float(fit.k_joint[i]),
                                               "damping_nms_per_rad": float(fit.c_joint[i])}
                                              for i in range(robot.n_joints)]},
               "fit_relative_residual": fit.residual,
               "modes_locked": [{"f_hz": float(f), "zeta": float(z)} for f, z in zip(fit.locked_hz, fit.locked_zeta)],
               "modes_free": [{"f_hz": float(f), "zeta": float(z)} for f, z in zip(fit.free_hz, fit.free_zeta)],
               "plant_params": fit.plant_params()}
        with rundir.staged_run_dir(out_dir, force) as tmp:
            (tmp / "figures").mkdir()
            plot_drive_frf(blocks, fit, mechanism(robot, pose), tmp / "figures" / "frf.png")
            (tmp / "modes.json").write_text(json.dumps(doc, indent=2) + "\n")
            (tmp / "plant-params.toml").write_text(_snippet(fit))
            (tmp / "report.md").write_text(_report(fit, blocks, "", str(source)))
            rundir.write_manifest(tmp, scenario_toml=text, seed=int(g.seed), command=sys.argv, started=started,
                                  ended=time.time(), extra={"kind": "identify modes"})
    out.print(f"wrote {out_dir}: f_1 = {fit.first_mode_hz:.3f} Hz, zeta_1 = {fit.damping_ratio:.4f} (motors locked), "
              f"k = {fit.k:.5g} N m/rad, c = {fit.c:.4g} N m s/rad", highlight=False)
    err.print(f"[plant.params] first_mode_hz = {fit.first_mode_hz:.6g}, damping_ratio = {fit.damping_ratio:.6g}",
              highlight=False)
