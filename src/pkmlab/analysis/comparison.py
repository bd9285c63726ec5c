"""What a run is compared with: the paper's measured values, which run stands for which of the paper's
controllers (roles), and the ratios a scenario's ``[comparison]`` derives. Read by the writer (metrics.json,
figures) and by the report; depends on neither."""

from __future__ import annotations

import dataclasses
import json
import math
from importlib import resources
from types import SimpleNamespace

import numpy as np

from ..studies.delta_family import PAPER_GAMMA, PAPER_LAMBDA0
from ..studies.pipeline import Result


def finite(v) -> bool:
    """v is a number that was measured (not None, NaN or inf): a stopped run's metrics may not be."""
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def fmt_num(v, fmt: str = ".3f") -> str:
    """A number for the report; "-" for what was not measured (None, NaN: a run stopped before)."""
    return format(v, fmt) if finite(v) else "-"


def fmt_range(v, fmt: str = "+.2f") -> str:
    """[min, max] for the report; "-" for a range that was not measured."""
    if v is None or not all(finite(x) for x in v):
        return "-"
    return f"[{v[0]:{fmt}}, {v[1]:{fmt}}]"


def paper_results() -> dict:
    return json.loads(resources.files("pkmlab").joinpath("data/paper_results.json").read_text())


PAPER_ROBOT = {"par2-20g": "par2", "r4-20g-payload": "r4", "r4-30g": "r4", "r4-100g": "r4"}
"""The preset each of the paper's entries was measured on."""
PROTOTYPE_UNKNOWNS = {"r4": ("dry_friction", "dry_friction_velocity", "viscous_friction"),
                      "par2": ("drive_inertia", "arm_inertia", "plate_mass", "dry_friction", "dry_friction_velocity",
                               "viscous_friction")}
"""The robot parameters the paper does not give, which a calibration infers (issue 17; analysis/inference.py):
a run with other values of these is still of the paper's robot; any other change (the geometry, a
mass the paper gives) makes it a robot of the user's."""


def is_papers_robot(result: Result, key: str) -> bool:
    """The run's robot is the one the paper's entry ``key`` was measured on: that preset, unchanged (a
    user's robot copied from a built-in scenario keeps its [comparison] but is not the paper's)."""
    from ..scenarios import registry as R

    preset = R.ROBOT_PRESETS.get(PAPER_ROBOT.get(key, ""))
    if preset is None or result.resolved.family != preset.family:
        return False
    nominal = preset.params()
    unknown = PROTOTYPE_UNKNOWNS.get(PAPER_ROBOT[key], ())
    mine = result.resolved.robot_params
    return dataclasses.replace(mine, **{f: getattr(nominal, f) for f in unknown}) == nominal


def paper_entry(result: Result) -> dict | None:
    """The paper's measured values this run compares with: [comparison] paper's entry, None when it
    names none or the robot is not the paper's."""
    key = result.scenario.comparison.paper
    if not key or not is_papers_robot(result, key):
        return None
    return paper_results().get(key)


# -- roles: which run stands for which of the paper's controllers ---------------------------------

def roles(result: Result) -> dict[str, str]:
    """Map the report's roles (the paper's controllers: "dual_space_ff" = the feedforward compared
    with the paper's, "dual_space_ff_retuned", "dual_space_adaptive", "dual_space_adaptive_paper_gains",
    "pd") to this scenario's controller names, from the comparison's columns and the kinds."""
    cols = result.scenario.comparison.columns
    by_kind: dict[str, list[str]] = {}
    for rc in result.resolved.controllers:
        by_kind.setdefault(rc.kind.kind, []).append(rc.name)
    out = {}
    rcs = {rc.name: rc for rc in result.resolved.controllers}

    def second(kind, name) -> bool:
        """A second feedforward is "retuned" when its K_ffc is this scenario's own sweep; a second
        adaptive runs "the paper's gains" when its gamma and lambda_0 are the paper's."""
        if kind == "dual_space_ff":
            ref = rcs[name].refs.get("k_ffc", "")
            return ref.startswith("@") and "/" not in ref
        g = result.runs[name].gains
        return tuple(g.gamma) == PAPER_GAMMA and g.lambda0 == PAPER_LAMBDA0

    for kind in ("dual_space_ff", "dual_space_adaptive"):
        names = by_kind.get(kind, [])
        main = next((c for c, p in cols.items() if p == kind and c in names), names[0] if names else None)
        if main is None:
            continue
        out[kind] = main
        rest = [n for n in names if n != main and second(kind, n)]
        if rest:
            out[kind + ("_retuned" if kind == "dual_space_ff" else "_paper_gains")] = rest[0]
    if "pd" in by_kind:
        out["pd"] = by_kind["pd"][0]
    if "dual_mode" in by_kind:
        out["dual_mode"] = by_kind["dual_mode"][0]
    return out


def plottable(result: Result) -> list[str]:
    """The runs with at least two samples in the trajectory window (a run stopped during the hold at
    the start point has nothing to plot; the report says so)."""
    t0 = result.scenario.protocol.settle_time_s - 1e-12
    return [k for k, r in result.runs.items() if int(np.sum(r.log.t[:r.log.n_steps] >= t0)) >= 2]


def elastic_transmissions(result: Result) -> bool:
    """Whether the run's simulated robot has elastic transmissions (``plant.model = "elastic"``, not set
    rigid): its encoders read the motors, and its errors from the encoders differ from the true ones by
    the transmissions' twist (``metrics`` module docstring)."""
    return result.scenario.plant.model == "elastic" and not getattr(result.resolved.plant_params, "is_rigid", False)


def first_mode_hz(result: Result) -> float | None:
    """f_1 [Hz] of the run's elastic transmissions (motors locked, ``ElasticParams.resolve``), None for a
    rigid robot."""
    if not elastic_transmissions(result):
        return None
    from ..studies.pipeline import build

    return float(result.resolved.plant_params.resolve(build(result.scenario).true_robot).first_mode_hz)


def by_role(result: Result, names=None) -> tuple[dict, SimpleNamespace]:
    """The result as the report and figure sections read it (runs keyed by role, see ``roles``), and the
    values they read from the experiment (bounds, torque limit, acceleration, payload, cycles, whether
    the transmissions are elastic)."""
    rl = roles(result)
    back = {v: k for k, v in rl.items()}
    keep = set(result.runs if names is None else names)
    logs = {back.get(k, k): r.log for k, r in result.runs.items() if k in keep}
    met = {back.get(k, k): r.metrics for k, r in result.runs.items()}
    d = {"logs": logs, "metrics": met, "cycle": result.cycle, "reference": result.reference,
         "reference_info": result.reference_info, "truth": result.truth}
    for s in result.steps.values():
        if s["kind"] == "kffc_sweep":
            d["kffc_sweep"], d["k_ffc_tuned"] = s["rows"], s["value"]
    sc = result.scenario
    adaptive = next((r.gains for r in result.runs.values() if r.kind == "dual_space_adaptive"), None)
    ff = next((r.gains for r in result.runs.values() if r.kind == "dual_space_ff"), None)
    exp = SimpleNamespace(adaptive=adaptive, ff=ff, actuator=result.resolved.actuator,
                          payload_kg=sc.protocol.payload_kg, peak_acceleration_g=sc.trajectory.peak_acceleration_g,
                          n_cycles=sc.trajectory.cycles, settle_time=sc.protocol.settle_time_s,
                          elastic=elastic_transmissions(result))
    return d, exp


def metric_value(result: Result, ref: str):
    """Value of "CONTROLLER.METRIC[:range|:peak]" or "paper.ENTRY.METRIC[:...]" (None if absent)."""
    ref, _, op = ref.partition(":")
    parts = ref.split(".")
    if parts[0] == "paper":
        src = (paper_entry(result) or {}).get(parts[1], {})
        key = parts[2] if len(parts) > 2 else None
    else:
        src = result.metrics.get(parts[0], {})
        key = parts[1] if len(parts) > 1 else None
    v = src.get(key) if key else None
    if v is None:
        return None
    if op == "range":
        return float(v[1] - v[0])
    if op == "peak":
        return float(max(abs(v[0]), abs(v[1])))
    return float(v)


def ratios(result: Result) -> list[dict]:
    """The comparison's ratios, pkmlab's and (where the paper has both values) the paper's. A ratio
    involving a run that did not finish is left out (None) and says why."""
    out = []
    cols = result.scenario.comparison.columns
    for r in result.scenario.comparison.ratios:
        num, den = metric_value(result, r.num), metric_value(result, r.den)
        ok = all(result.runs[c].finished for c in (r.num.split(".")[0], r.den.split(".")[0]) if c in result.runs)
        row = {"label": r.label, "num": r.num, "den": r.den,
               "pkmlab": (num / den if ok and num is not None and den else None)}
        if not ok:
            row["note"] = "a run did not finish"

        def paper_ref(ref):
            c, _, rest = ref.partition(".")
            return f"paper.{cols[c]}.{rest}" if c in cols else None

        pn, pd = paper_ref(r.num), paper_ref(r.den)
        if pn and pd:
            a, b = metric_value(result, pn), metric_value(result, pd)
            row["paper"] = a / b if a is not None and b else None
        out.append(row)
    return out
