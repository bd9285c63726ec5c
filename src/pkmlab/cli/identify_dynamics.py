"""`pkmlab identify dynamics`: a robot's dynamic parameters from its own log (issue 19, docs/identification.md).

The source is a pkmlab run folder (one controller's signals, the scenario in its manifest) or a log file
(Parquet or CSV, ``identification.logs``); the numerics are ``pkmlab.identification``'s (the parallel
filter, the base parameters, IDIM-OLS / WLS / bounded WLS / IV). This module checks the options,
chains the steps with a progress bar and writes the run folder (``report.identification``) through
``rundir.staged_run_dir``: nothing is written unless every step succeeded.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from pathlib import Path

import typer

from ..errors import ConfigError
from ..exits import err, out, run_errors
from .common import _progress
from .identify import identify_app

METHOD_NAMES = ("ols", "wls", "bounded", "iv")


@dataclasses.dataclass
class Source:
    """What the data come with: the nominal robot, its torque limit and drives' time constant, and the
    scenario that made the log (a run folder, or --robot given as a scenario), or None."""

    robot: object
    torque_limit: float | None
    drive_time_constant: float | None
    scenario: object | None
    truth_robot: object | None = None
    truth_source: str = ""


def _run_scenario(folder: Path) -> str:
    """A pkmlab run folder's scenario (its manifest's; ConfigError for a folder pkmlab did not write). A
    combined folder's (``pkmlab reproduce``) manifest holds every scenario, each after a ``# ---- name ----``
    line: the one of this sub-folder."""
    import re

    from ..report import rundir

    root, under = rundir.find_run(folder)
    text = rundir.read_manifest(root).get("scenario_toml") or ""
    parts = re.split(r"^# ---- (\S+) ----$", text, flags=re.M)
    return dict(zip(parts[1::2], parts[2::2])).get(under, "") if len(parts) > 1 else text


def _scenario_of(text: str, where: str):
    from ..scenarios import Scenario

    return Scenario.from_text(text, where)


def _source(log, robot_opt: str | None) -> Source:
    """The nominal robot and what comes with it (module docstring of ``Source``)."""
    from ..studies import pipeline as P

    sc = _scenario_of(log.scenario_toml, f"{log.source}/manifest.json") if log.scenario_toml else None
    if robot_opt is not None:
        from ..scenarios import Scenario, builtin_names
        from .robot import _robot_and_limit

        robot, limit = _robot_and_limit(robot_opt)
        tc = None
        if sc is None and (robot_opt in builtin_names() or (Path(robot_opt).is_file() and _has_trajectory(robot_opt))):
            sc = Scenario.builtin(robot_opt) if robot_opt in builtin_names() else Scenario.from_toml(Path(robot_opt))
        if sc is not None:
            act = P.build(sc).resolved.actuator
            limit, tc = act.torque_limit, act.current_loop_time_constant
        src = Source(robot, limit, tc, sc)
    elif sc is not None:
        b = P.build(sc)
        src = Source(b.model, b.resolved.actuator.torque_limit, b.resolved.actuator.current_loop_time_constant, sc)
    else:
        raise ConfigError(f"{log.source}: a log file needs --robot PRESET|SCENARIO|FILE (its geometry and nominal "
                          "values)")
    if log.kind == "run" and sc is not None:  # pkmlab's own run: the plant's robot is the truth
        b = P.build(sc)
        same = type(b.true_robot) is type(src.robot) and b.true_robot.n_joints == src.robot.n_joints
        if same:
            src.truth_robot = b.true_robot
            src.truth_source = (f"the plant's robot of scenario {sc.name!r} (plant model {sc.plant.model!r}: "
                                f"{'the rigid model itself' if sc.plant.model == 'rigid' else 'its rigid parameters'})")
    return src


def _has_trajectory(path: str) -> bool:
    import tomllib

    try:
        return "trajectory" in tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False


def _simulator(sc, controller: str, decimation: int):
    """IDIM-IV's instrument: simulate(robot) -> (t, q_true) of the scenario's closed loop of ``controller``
    with ``robot`` as the plant's robot, on the log's grid (its signals decimation)."""
    from ..studies import pipeline as P

    b = P.build(sc)
    rc = next((c for c in b.resolved.controllers if c.name == controller), None)
    if rc is None:
        raise ConfigError(f"--method iv: the scenario has no controller {controller!r} to simulate")
    if rc.refs:
        raise ConfigError(f"--method iv: controller {controller!r}'s gains come from a derived step "
                          f"({', '.join(rc.refs.values())}): its simulation is not supported; use --method wls")

    def simulate(robot):
        log = P.closed_loop(dataclasses.replace(b, true_robot=robot), rc)
        n = log.n_steps
        return log.t[:n:decimation], log.q_true[:n:decimation]

    return simulate


def _filtering(log, src: Source, cutoff_hz, decimation, diff_cutoff_hz, min_speed, drive_time_constant,
               torque_limit) -> dict:
    from ..identification.data import EDGE_S, ORDER, default_filter

    f = default_filter(log.rate_hz)
    for k, v in (("cutoff_hz", cutoff_hz), ("decimation", decimation), ("diff_cutoff_hz", diff_cutoff_hz)):
        if v is not None:
            f[k] = v
    f.update(order=ORDER, edge_s=EDGE_S, min_speed=min_speed,
             drive_time_constant=drive_time_constant if drive_time_constant is not None else src.drive_time_constant,
             torque_limit=torque_limit if torque_limit is not None else src.torque_limit)
    if f["drive_time_constant"] is not None and log.meta.get("decimation", 1) > 1:
        f["drive_time_constant"] = None  # the period torques need every control period: a decimated log has not
    return f


def _doc_parameters(est, bp, truth) -> list[dict]:
    rows = []
    for j, nm in enumerate(bp.names):
        r = {"name": nm, "words": bp.words[j], "value": float(est.beta[j]), "sigma": float(est.sigma[j]),
             "sigma_pct": float(est.rel_sigma_pct[j])}
        if truth is not None:
            r["truth"] = float(truth[j])
            r["bias_pct"] = float(100.0 * (est.beta[j] - truth[j]) / abs(truth[j])) if truth[j] != 0 else math.nan
        rows.append(r)
    return rows


def _robot_toml(robot, bp, beta, src: Source, log, method: str) -> tuple[str, dict, dict, str]:
    """(robot.toml's text, the identified fields, their notes, how to use it): a whole scenario (the source's,
    its [robot] the identified one) when the scenario is known, else the [robot] table alone."""
    import tomli_w

    from ..identification.identified import robot_params, robot_table

    params, notes = robot_params(robot, bp, beta)
    name = f"{getattr(robot, 'name', 'robot')}-identified".replace(" ", "-")
    table = robot_table(robot, params, name)
    fields = {k: table["params"][k] for k in notes}
    head = [f"# The robot identified by `pkmlab identify dynamics` ({method}) from {log.source}.",
            "# Its dynamic parameters (robot.params):"]
    head += [f"#   {k} = {fields[k]:.6g}: {v}" for k, v in notes.items()]
    head += ["# Geometry, gravity, v_s and the joint limits: the nominal robot's (identification assumes them)."]
    if src.scenario is not None:
        d = src.scenario.to_dict()
        d["name"] = f"{src.scenario.name}-identified"
        d["description"] = f"{src.scenario.name} on the robot identified from {Path(log.source).name}"
        d["robot"] = table
        d["plant"]["mass_error"] = d["plant"]["inertia_error"] = 0.0
        d["protocol"]["payload_kg"] = 0.0
        head += ["# The rest is the source's scenario; the plant's mass and inertia errors and the payload are 0 here:",
                 "# the identified values are the plant's own (the payload identified with the plate)."]
        use = ("robot.toml is a whole scenario (the source's, on the identified robot): `pkmlab run --config "
               "robot.toml --out DIR` runs it; `pkmlab robot robot.toml` summarises the robot.")
    else:
        d = {"robot": table}
        use = ("robot.toml holds the [robot] table: copy it into a scenario (`pkmlab show SCENARIO` prints one) "
               "to run `pkmlab run --config`; `pkmlab robot robot.toml` summarises the robot.")
    return "\n".join(head) + "\n\n" + tomli_w.dumps(d), fields, notes, use


def _validation(robot, bp, est, vlog, model, filtering) -> tuple[dict, tuple]:
    import numpy as np

    from ..identification import parallel_data_equation

    W, y, tk = parallel_data_equation(robot, vlog.t, vlog.q, vlog.tau, model=model, **filtering)
    y_hat = bp.columns(W) @ est.beta
    n = robot.n_joints
    e = (y - y_hat).reshape(-1, n)
    doc = {"path": vlog.source, "rms_nm": float(np.sqrt(np.mean(e * e))),
           "joint_rms_nm": np.sqrt(np.mean(e * e, axis=0)).tolist(),
           "relative_pct": float(100.0 * np.sqrt(np.mean(e * e)) / np.sqrt(np.mean(y * y)))}
    return doc, (tk, y.reshape(-1, n), y_hat.reshape(-1, n))


def identify_dynamics(source: str, robot_opt: str | None, method: str = "wls", model: str = "plant", *,
                      controller: str | None = None, columns: str | None = None, angle_unit: str = "rad",
                      torque_unit: str = "N.m", time_unit: str = "s", cutoff_hz: float | None = None,
                      decimation: int | None = None, diff_cutoff_hz: float | None = None, min_speed: float = 1.0,
                      drive_time_constant: float | None = None, torque_limit: float | None = None,
                      cond_limit: float | None = None, validate: str | None = None, iterations: int = 3,
                      tick=None) -> tuple[dict, dict, str]:
    """Every step but the writing: (estimate.json's doc, the figures' arrays, robot.toml's text).
    ``tick(label)`` as each step starts."""
    import numpy as np

    from ..identification import COND_LIMIT, default_lags, identify_data
    from ..identification.iv import idim_iv
    from ..identification.identified import check_physical
    from ..identification.logs import check_robot, parse_columns, read_log
    from ..identification.regressor import MODELS, IdentificationError

    tick = tick or (lambda label: None)
    for option, v, low in (("--cutoff-hz", cutoff_hz, 0.0), ("--diff-cutoff-hz", diff_cutoff_hz, 0.0),
                           ("--drive-time-constant", drive_time_constant, 0.0), ("--torque-limit", torque_limit, 0.0),
                           ("--cond-limit", cond_limit, 1.0), ("--min-speed", min_speed, None),
                           ("--decimation", decimation, 0)):
        if v is not None and not (math.isfinite(v) and (v >= 0 if low is None else v > low)):
            raise IdentificationError(f"{option} must be a number {'>= 0' if low is None else f'> {low:g}'}, got {v}")
    if method not in METHOD_NAMES:
        raise IdentificationError(f"--method must be one of {', '.join(METHOD_NAMES)}, got {method!r}")
    if model not in MODELS:
        raise IdentificationError(f"--model must be one of {', '.join(MODELS)}, got {model!r}")
    cond_limit = COND_LIMIT if cond_limit is None else cond_limit
    if robot_opt is None and not Path(source).is_dir():
        raise IdentificationError(f"{source}: a log file needs --robot PRESET|SCENARIO|FILE (its geometry and "
                                  "nominal values)")
    if method == "iv" and not Path(source).is_dir():
        raise IdentificationError("--method iv needs the closed loop that made the log, simulated with each estimate: "
                                  "a pkmlab run folder (a log file has no scenario)")
    tick("reading the log")
    t0 = time.perf_counter()
    mapping = parse_columns(columns) if columns else None
    units = dict(angle_unit=angle_unit, torque_unit=torque_unit, time_unit=time_unit)
    log = read_log(source, controller=controller, columns=mapping, scenario_of=_run_scenario, **units)
    src = _source(log, robot_opt)
    robot = src.robot
    check_robot(robot, log, src.torque_limit if torque_limit is None else torque_limit)
    vlog = None
    if validate is not None:
        same = log.controller is not None and (Path(validate) / f"signals-{log.controller}.parquet").is_file()
        vlog = read_log(validate, controller=log.controller if same else None,
                        columns=mapping if not Path(validate).is_dir() else None,
                        scenario_of=_run_scenario, **(units if not Path(validate).is_dir() else {}))
        check_robot(robot, vlog, src.torque_limit if torque_limit is None else torque_limit)
    read_s = time.perf_counter() - t0
    filtering = _filtering(log, src, cutoff_hz, decimation, diff_cutoff_hz, min_speed, drive_time_constant,
                           torque_limit)
    tick("filtering, regressor, estimation")
    t1 = time.perf_counter()
    est, bp, (Wb, y, tk) = identify_data(robot, log.t, log.q, log.tau, "wls" if method == "iv" else method, model,
                                         cond_limit=cond_limit, **filtering)
    iv = None
    if method == "iv":
        if src.scenario is None:
            raise IdentificationError(f"--method iv: {log.source}'s manifest holds no scenario to simulate")
        tick(f"IDIM-IV: {iterations} closed-loop simulations")
        sim = _simulator(src.scenario, log.controller, int(log.meta.get("decimation", 1)))
        est, hist = idim_iv(robot, log.t, log.q, log.tau, sim, est, bp, iterations, model,
                            lags=default_lags(log.t, filtering), **filtering)
        iv = {"iterations": iterations, "simulation": f"scenario {src.scenario.name!r}, controller {log.controller!r}",
              "history": [h.tolist() for h in hist],
              "last_change": float(np.max(np.abs(hist[-1] - hist[-2]) / np.maximum(np.abs(hist[-1]), 1e-300)))}
    if method != "bounded":
        check_physical(est, log.source)
    estimate_s = time.perf_counter() - t1
    n = robot.n_joints
    truth = None
    if src.truth_robot is not None:
        from ..identification import true_base_parameters

        truth = true_base_parameters(src.truth_robot, bp)
    validation, vfit = (None, None)
    if vlog is not None:
        tick("validation on the held-out log")
        validation, vfit = _validation(robot, bp, est, vlog, model, filtering)
    text, fields, notes, use = _robot_toml(robot, bp, est.beta, src, log, method)
    doc = {
        "robot": getattr(robot, "name", type(robot).__name__), "model": model, "method": est.method,
        "source": {"path": log.source, "kind": log.kind, "controller": log.controller, "columns": log.columns,
                   "samples": int(log.t.size), "rate_hz": log.rate_hz, "duration_s": float(log.t[-1] - log.t[0])},
        "filter": filtering, "cond": est.cond, "cond_limit": cond_limit, "rows": est.rows,
        "residual_rms_nm": est.residual_rms, "joint_rms_nm": est.joint_rms.tolist(),
        "projected": bool(n > 3 and hasattr(robot, "inverse_jacobian")),
        "parameters": _doc_parameters(est, bp, truth), "validation": validation, "iv": iv,
        "truth_source": src.truth_source if truth is not None else None,
        "robot_fields": fields, "robot_notes": notes, "robot_toml_use": use,
        "seconds": {"read": read_s, "identify": estimate_s},
    }
    y_hat = Wb @ est.beta
    doc["residual_pct"] = 100.0 * est.residual_rms / max(float(np.sqrt(np.mean(y * y))), 1e-300)
    if doc["residual_pct"] > MODEL_FIT_PCT:
        doc["model_warning"] = (
            f"the model leaves {doc['residual_pct']:.3g} % of the torques' RMS unexplained (above {MODEL_FIT_PCT:g} %): "
            "the robot has dynamics the rigid model does not hold (transmission elasticity, cogging, passive-joint "
            "friction: docs/identification.md), the estimates are biased by them and sigma % covers the noise only")
    fits = {"fit": (tk, y.reshape(-1, n), y_hat.reshape(-1, n)), "validation": vfit}
    return doc, fits, text


MODEL_FIT_PCT = 5.0
"""[%] a torque residual above this share of the torques' RMS is reported as a model that does not fit
(measured: 0.09 % on the rigid R4 without cogging, 9.7 % with pkmlab's default R4's cogging and passive
friction on the design's trajectory, where the plate mass came out 44 % high with sigma 1.5 %)."""


@identify_app.command("dynamics")
def dynamics(
    source: str = typer.Argument(..., metavar="RUN_DIR|LOG", help="A pkmlab run folder (one controller's signals and its scenario) or a log file (.parquet or .csv, see --columns)."),
    out_dir: Path = typer.Option(..., "--out", "-o", metavar="DIR", help="Output folder (must not exist or be empty; --force replaces a pkmlab run folder)."),
    robot: str = typer.Option(None, "--robot", metavar="PRESET|SCENARIO|FILE", help="The robot's geometry and nominal values: r4, par2, delta, a built-in scenario, a scenario file or a robot file ([robot] table). Default for a run folder: its scenario's robot."),
    method: str = typer.Option("wls", "--method", help="ols, wls (two-step weighted), bounded (wls with every base parameter >= 0) or iv (instrumental variables, the simulated closed loop as instrument: a run folder only)."),
    model: str = typer.Option("plant", "--model", help="The Delta family's model: plant (thin-rod forearms, the simulated robot) or lumped (half forearms, H2); PAR2 has one."),
    controller: str = typer.Option(None, "--controller", metavar="NAME", help="A run folder's controller whose log to identify (needed when it holds several)."),
    columns: str = typer.Option(None, "--columns", metavar="MAP", help="A log file's columns: time=t,q=q_meas_*,tau=tau_applied_* (the default; * is the joint's number 1..n, or a ;-separated list)."),
    angle_unit: str = typer.Option("rad", "--angle-unit", help="A log file's angle unit: rad or deg."),
    torque_unit: str = typer.Option("N.m", "--torque-unit", help="A log file's torque unit: N.m or mN.m."),
    time_unit: str = typer.Option("s", "--time-unit", help="A log file's time unit: s or ms."),
    cutoff_hz: float = typer.Option(None, "--cutoff-hz", metavar="HZ", help="The parallel filter's low-pass [Hz] (default min(200, rate/20): 200 Hz at 10 kHz, 100 Hz at 2 kHz)."),
    decimation: int = typer.Option(None, "--decimation", metavar="N", help="Keep every N-th filtered sample (default floor(rate / (5 cutoff)): 10 at 10 kHz, 4 at 2 kHz)."),
    diff_cutoff_hz: float = typer.Option(None, "--diff-cutoff-hz", metavar="HZ", help="The angles' low-pass before differentiation [Hz] (default min(500, rate/4))."),
    min_speed: float = typer.Option(1.0, "--min-speed", metavar="RAD_S", help="Drop the samples where a joint turns slower than this [rad/s] (the Coulomb friction's reversals)."),
    drive_time_constant: float = typer.Option(None, "--drive-time-constant", metavar="S", help="The drives' current-loop time constant [s]: the torques as the second difference sees them (default: the scenario's; none for a log file)."),
    torque_limit: float = typer.Option(None, "--torque-limit", metavar="NM", help="The drives' limit [N.m]: saturated samples are refused (default: the scenario's or the robot's)."),
    cond_limit: float = typer.Option(None, "--cond-limit", metavar="C", help="Refuse data whose cond(W) on unit-norm columns is above C (not exciting; default 1000)."),
    validate: str = typer.Option(None, "--validate", metavar="RUN_DIR|LOG", help="A held-out log of the same robot: the identified model's torque error on it."),
    iterations: int = typer.Option(3, "--iterations", min=1, max=20, help="IDIM-IV's iterations."),
    force: bool = typer.Option(False, "--force", help="Replace --out if it is a pkmlab run folder (never anything else)."),
):
    """Identify a robot's dynamic parameters (masses, inertias, friction) from its log: the base parameters
    with sigma %, the condition number, the torque residual, a report with figures and robot.toml, the
    identified robot as a scenario or robot file `pkmlab run --config` and `pkmlab robot` take.

    Exit codes: 0 written; 2 bad input (nothing written)."""
    from ..report import rundir
    from ..report.identification import write_identification

    with run_errors():
        target = rundir.check_out_dir(out_dir, force)  # before any work
        for given in (source, validate):
            if given is not None and Path(given).exists():
                p = Path(given).resolve()
                if p == target or target in p.parents:
                    raise ConfigError(f"--out {out_dir} holds the log {given}: writing there would replace it; choose "
                                      "another folder")
        started = time.time()
        with _progress() as bar:
            task = bar.add_task("starting", total=4 + (validate is not None) + (method == "iv"))

            def tick(label):
                bar.advance(task)
                bar.update(task, description=label)

            doc, fits, text = identify_dynamics(
                source, robot, method, model, controller=controller, columns=columns, angle_unit=angle_unit,
                torque_unit=torque_unit, time_unit=time_unit, cutoff_hz=cutoff_hz, decimation=decimation,
                diff_cutoff_hz=diff_cutoff_hz, min_speed=min_speed, drive_time_constant=drive_time_constant,
                torque_limit=torque_limit, cond_limit=cond_limit, validate=validate, iterations=iterations, tick=tick)
            tick("writing the report and figures")
            with rundir.staged_run_dir(out_dir, force) as stage:
                write_identification(stage, doc, fits, text)
                rundir.write_manifest(stage, scenario_toml="", seed=None, command=sys.argv, started=started,
                                      ended=time.time(), extra={"identification": {"source": doc["source"]["path"],
                                                                                   "method": doc["method"]}})
    _print(doc, out_dir)


def _print(doc: dict, out_dir: Path) -> None:
    out.print(f"wrote {out_dir}: estimate.json, report.md, figures/, robot.toml, manifest.json", highlight=False)
    out.print(f"  {doc['method']} on {doc['source']['samples']} samples ({doc['rows']} rows): cond {doc['cond']:.3g}, "
              f"residual RMS {doc['residual_rms_nm']:.4g} N.m", highlight=False)
    truth = any("truth" in p for p in doc["parameters"])
    for p in doc["parameters"]:
        line = f"  {p['name']:<28} {p['value']:12.6g}  sigma {p['sigma_pct']:6.2g} %"
        if truth:
            line += f"   truth {p['truth']:.6g}, bias {p['bias_pct']:+.2f} %"
        out.print(line, highlight=False)
    if doc.get("model_warning"):
        err.print(f"warning: {doc['model_warning']}", highlight=False)
    v = doc.get("validation")
    if v:
        out.print(f"  validation on {v['path']}: torque error RMS {v['rms_nm']:.4g} N.m ({v['relative_pct']:.3g} % of "
                  "its torques)", highlight=False)
