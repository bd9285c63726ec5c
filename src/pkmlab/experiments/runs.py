"""One closed-loop evaluation of a scenario at a parameter point: the unit of sweeps, tuning and batches.

A parameter point is a flat dict of names to numbers:

  payload_kg, peak_acceleration_g, n_cycles     the task (what the controllers are not told)
  mass_error, inertia_error                     relative errors of the plant's masses and inertias
                                                against the nominal robot (0.1 = 10 % heavier)
  encoder_bits, encoder_noise_counts            the sensors
  <controller>.<gain>                           a gain of one controller, e.g. dual_mode.lam,
                                                dual_space_ff.k_ffc, dual_space_adaptive.gamma[0]

``run_point(scenario, point)`` runs every controller of the scenario (no K_ffc search, no figures)
and returns one row per controller: the point, the controller, and every metric as a flat column.
It is a plain function of its arguments (the seed included), so a sweep gives the same table on
any backend.
"""

from __future__ import annotations

import math
import re
import time
from dataclasses import replace

from ..errors import ConfigError

TASK_PARAMS = ("payload_kg", "peak_acceleration_g", "n_cycles")
MODEL_PARAMS = ("mass_error", "inertia_error")
SENSOR_PARAMS = ("encoder_bits", "encoder_noise_counts")

CONTROLLERS = {
    "par2-20g": ("pd", "dual_mode"),
    "r4-20g-payload": ("dual_space_ff", "dual_space_adaptive", "pd"),
    "r4-30g": ("dual_space_ff", "dual_space_adaptive", "pd"),
    "r4-100g": ("dual_space_ff",),
    "delta-adept": ("dual_space_ff", "dual_space_adaptive", "pd"),
}

# the gains dataclass of each controller, by the experiment attribute that holds it
_GAIN_FIELD = {
    "par2-20g": {"pd": "pd", "dual_mode": "dual_mode"},
    "delta": {"dual_space_ff": "ff", "dual_space_adaptive": "adaptive", "pd": "pd"},
}

_GAIN_KEY = re.compile(r"^(?P<ctrl>[a-z_]+)\.(?P<field>[A-Za-z_0-9]+)(\[(?P<index>\d+)\])?$")


def param_names(scenario: str) -> list[str]:
    """The parameter names a sweep of ``scenario`` may vary (gains as <controller>.<field>)."""
    from dataclasses import fields

    exp = experiment(scenario, {})
    names = list(TASK_PARAMS + MODEL_PARAMS + SENSOR_PARAMS)
    for ctrl, attr in _gain_fields(scenario).items():
        for f in fields(getattr(exp, attr)):
            v = getattr(getattr(exp, attr), f.name)
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                names.append(f"{ctrl}.{f.name}")
            elif isinstance(v, tuple) and all(isinstance(e, (int, float)) for e in v):
                names += [f"{ctrl}.{f.name}[{i}]" for i in range(len(v))]
    return names


def _gain_fields(scenario: str) -> dict:
    return _GAIN_FIELD["par2-20g" if scenario == "par2-20g" else "delta"]


def _check_scenario(scenario: str) -> None:
    if scenario not in CONTROLLERS:
        raise ConfigError(f"unknown scenario {scenario!r}; known: {', '.join(CONTROLLERS)}")


def apply_gains(scenario: str, exp, gains: dict):
    """``exp`` with gains changed: {"<controller>.<field>[index]": value}. Unknown names raise ConfigError."""
    table = _gain_fields(scenario)
    for key, value in gains.items():
        m = _GAIN_KEY.match(key)
        if not m or m["ctrl"] not in table:
            raise ConfigError(f"{scenario}: unknown gain {key!r}; controllers: {', '.join(table)} "
                              f"(write <controller>.<field>, e.g. {next(iter(table))}.kp)")
        attr = table[m["ctrl"]]
        g = getattr(exp, attr)
        if not hasattr(g, m["field"]):
            raise ConfigError(f"{scenario}: {m['ctrl']} has no gain {m['field']!r}")
        old = getattr(g, m["field"])
        if m["index"] is not None:
            i = int(m["index"])
            if not isinstance(old, tuple) or i >= len(old):
                raise ConfigError(f"{scenario}: {m['ctrl']}.{m['field']} is not a tuple with an element {i}")
            new = tuple(float(value) if j == i else v for j, v in enumerate(old))
        else:
            if isinstance(old, tuple):
                raise ConfigError(f"{scenario}: {m['ctrl']}.{m['field']} is a tuple: give {key}[0], {key}[1], ...")
            new = float(value)
        try:
            exp = replace(exp, **{attr: replace(g, **{m["field"]: new})})
        except ValueError as e:
            raise ConfigError(f"{scenario}: {key} = {value}: {e}") from None
    return exp


def experiment(scenario: str, point: dict):
    """The scenario's experiment at ``point`` (see the module docstring)."""
    _check_scenario(scenario)
    point = dict(point)
    gains = {k: point.pop(k) for k in list(point) if "." in k}
    unknown = set(point) - set(TASK_PARAMS + MODEL_PARAMS + SENSOR_PARAMS)
    if unknown:
        raise ConfigError(f"{scenario}: unknown parameter(s) {', '.join(sorted(unknown))}; "
                          f"see `pkmlab sweep --help` for the names")
    for k, v in point.items():
        if not (isinstance(v, (int, float)) and math.isfinite(v)):
            raise ConfigError(f"{scenario}: parameter {k} must be a finite number, got {v!r}")
    task = {k: point[k] for k in TASK_PARAMS if k in point}
    if "n_cycles" in task:
        task["n_cycles"] = int(task["n_cycles"])
        if scenario == "r4-100g":
            raise ConfigError("r4-100g has no cycles")
    try:
        if scenario == "par2-20g":
            from .par2_20g import Par2Experiment

            exp = Par2Experiment(**task)
        else:
            from . import delta_family as D

            make = {"r4-20g-payload": D.r4_20g_payload, "r4-30g": D.r4_30g, "r4-100g": D.r4_100g,
                    "delta-adept": D.delta_adept}[scenario]
            exp = make(**task)
    except ValueError as e:
        raise ConfigError(f"{scenario}: {e}") from None
    exp = _model_errors(scenario, exp, point.get("mass_error", 0.0), point.get("inertia_error", 0.0))
    if "encoder_bits" in point or "encoder_noise_counts" in point:
        enc = exp.encoder
        bits = point.get("encoder_bits")
        try:
            enc = replace(enc, counts_per_rev=2 ** int(round(bits)) if bits is not None else enc.counts_per_rev,
                          noise_counts=float(point.get("encoder_noise_counts", enc.noise_counts)))
        except ValueError as e:
            raise ConfigError(f"{scenario}: {e}") from None
        exp = replace(exp, encoder=enc)
    return apply_gains(scenario, exp, gains)


def _model_errors(scenario: str, exp, mass_error: float, inertia_error: float):
    """The plant's robot with its masses scaled by (1 + mass_error), its inertias by (1 + inertia_error)."""
    if mass_error == 0.0 and inertia_error == 0.0:
        return exp
    if mass_error <= -1.0 or inertia_error <= -1.0:
        raise ConfigError("mass_error and inertia_error must be > -1 (a relative error)")
    km, ki = 1.0 + mass_error, 1.0 + inertia_error
    if scenario == "par2-20g":
        r = exp.robot
        return replace(exp, robot=r.replace(plate_mass=r.plate_mass * km, rod_mass=r.rod_mass * km,
                                            arm_mass=r.arm_mass * km, arm_inertia=r.arm_inertia * ki,
                                            drive_inertia=r.drive_inertia * ki))
    r = exp.model.params  # the controllers use only its geometry: its masses are the plant's
    return replace(exp, robot=r.replace(plate_mass=r.plate_mass * km, plate_extra_mass=r.plate_extra_mass * km,
                                        forearm_mass=r.forearm_mass * km, arm_mass=r.arm_mass * km,
                                        actuator_inertia=r.actuator_inertia * ki, arm_inertia=r.arm_inertia * ki))


def _flatten(metrics: dict) -> dict:
    out = {}
    for k, v in metrics.items():
        if isinstance(v, (list, tuple)):
            if len(v) == 2 and k.endswith(("peaks_deg", "errors_deg", "_mm")) and "axes" not in k:
                out[f"{k}_min"], out[f"{k}_max"] = float(v[0]), float(v[1])
            else:
                for i, e in enumerate(v):
                    out[f"{k}_{i}"] = float(e)
        else:
            out[k] = v
    return out


def run_point(scenario: str, point: dict, seed: int = 0, controllers: tuple[str, ...] | None = None) -> list[dict]:
    """Run the scenario's controllers at ``point``; one row per controller (see the module docstring)."""
    exp = replace(experiment(scenario, point), seed=int(seed))
    names = controllers or CONTROLLERS[scenario]
    rows = []
    if scenario == "par2-20g":
        from .metrics import joint_metrics, velocity_rms_error

        pp, ref = exp.reference()
        mask = pp.stop_mask(ref.t)
        for name in names:
            t0 = time.perf_counter()
            log = exp.run_one(name, ref)
            m = joint_metrics(log, mask, exp.actuator.torque_limit)
            m["velocity_rms_error_rad_s"] = velocity_rms_error(log)
            rows.append(_row(scenario, point, seed, name, m, log.n_steps, time.perf_counter() - t0))
        return rows
    _, ref = exp.reference()
    for name in names:
        t0 = time.perf_counter()
        log = exp.run_one(name, ref)
        rows.append(_row(scenario, point, seed, name, exp.metrics(log), log.n_steps, time.perf_counter() - t0))
    return rows


def _row(scenario, point, seed, controller, metrics, n_steps, seconds) -> dict:
    """The point's values, then the metrics; a metric named like a parameter (peak_acceleration_g: the
    achieved one) gets the suffix _achieved so that the asked value stays in its column."""
    row = {"scenario": scenario, **{k: float(v) for k, v in point.items()}, "seed": int(seed), "controller": controller}
    for k, v in _flatten(metrics).items():
        row[f"{k}_achieved" if k in point else k] = v
    row["n_steps"] = int(n_steps)
    row["wall_s"] = float(seconds)
    return row
