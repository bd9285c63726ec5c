"""Calibration of the elastic robots on one designated row of the paper per robot (issue 9, item 4).

The elastic plant (``plant/elastic.py``) has a few numbers the paper does not give. All but one per
robot are chosen from the parts (materials and dimensions, ``nominal_parts``); the one left is
calibrated here so that the simulated robot matches **one** measured figure of the paper, and
every other figure of Tables III-V is then a prediction (``analysis/prediction.py``).

=====  =====================================  ==========================  =======================
robot  calibrated number                      plausible range             designated row
=====  =====================================  ==========================  =======================
R4     f_1, first mode with the motors        20-150 Hz                   Table IV, feedforward
       locked [Hz] (sets k; zeta_1 = 0.02     (light carbon-arm Delta     RMSE 1.7 mm (20 G,
       kept, the parts' choice)               robots: tens of Hz)         200 g payload)
PAR2   zeta_1, the first mode's damping       0.01-0.20 (bolted steel /   Table III, PD
       ratio (f_1 from the parts kept)        aluminium structures with   stop-point range:
                                              clamped hubs: 1-10 %; 20 %  [-2.3, 2.3] deg,
                                              with a damped coupling)     width 4.6 deg
=====  =====================================  ==========================  =======================

Why these two numbers. On R4, the feedback bandwidth the margins allow is set by the derivative gain
against the rotor inertia and the loop's delay (``docs/margins.md``), almost independent of f_1; the
errors then grow as the transmission softens (the plate lags and rings on it): with the scenarios'
gains the feedforward's RMSE falls monotonically with f_1 (9.4 mm at 20 Hz, 1.75 at 30.4, 1.19 at
35.0, 0.53 at 51.3, 0.24 at 150, measured with this module's ``evaluate``). On PAR2 the reverse holds: the slow stop-point errors of a PD do
not see the 87 Hz mode, but the mode's resonance peak (1 / (2 zeta)) caps the gain margin, so the
largest PD bandwidth meeting 6 dB / 30 deg grows with zeta_1, and PD's stop-point range falls as it
grows. Each calibration therefore re-designs the PD at every candidate zeta_1 (``propose_gains``
on a coarse pose grid: the largest bandwidth of the PD's critically damped design meeting the
margins), as a designer of the real robot would have had to.

``calibrate(name)`` reruns the procedure (brentq on the log of the number, within its plausible
range or given bounds; it says when the target is not reached there); ``CALIBRATED`` holds the values it landed on, which the built-in scenarios use (a test
reruns it and checks it lands there).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable


from ..errors import ConfigError


@dataclass(frozen=True)
class Calibration:
    """One robot's calibration: set ``parameter`` (a dotted scenario path) so that ``metric`` of
    ``controller`` in ``scenario`` equals ``target`` (the paper's figure), within ``bounds``."""

    robot: str
    scenario: str
    controller: str
    parameter: str
    unit: str
    bounds: tuple[float, float]
    """the physically plausible range, stated before calibrating."""
    metric: str
    """"rmse_mm", or "stop_range_deg" (max - min of the stop-point errors)."""
    target: float
    row: str
    """the paper's row, in words."""
    redesign: tuple[str, ...] = ()
    """controllers whose feedback is re-placed at the largest bandwidth meeting the margins at each
    candidate value (``propose_gains``), before the run."""
    fixed: tuple[str, ...] = ()
    """scenario assignments applied at every candidate (the plant model, the chosen other number)."""
    why: str = ""


CALIBRATIONS = {
    "r4": Calibration(
        robot="r4", scenario="r4-20g-payload", controller="dual_space_ff_tuned",
        parameter="plant.params.first_mode_hz", unit="Hz", bounds=(20.0, 150.0), metric="rmse_mm", target=1.7,
        row="Table IV, dual-space feedforward RMSE (20 G, 200 g payload, K_ffc tuned)",
        fixed=('plant.model="elastic"', "plant.params.damping_ratio=0.02"),
        why="the feedforward's RMSE falls monotonically with f_1 at fixed (margin-limited) gains"),
    "par2": Calibration(
        robot="par2", scenario="par2-20g", controller="pd",
        parameter="plant.params.damping_ratio", unit="", bounds=(0.01, 0.2), metric="stop_range_deg", target=4.6,
        row="Table III, PD stop-point errors [-2.3, 2.3] deg (range 4.6 deg)", redesign=("pd",),
        fixed=('plant.model="elastic"',),
        why="the PD bandwidth the margins allow grows with zeta_1, and its stop-point range falls"),
}


CALIBRATED = {"r4": 30.8, "par2": 0.033}
"""The values ``calibrate`` lands on (R4 30.77 Hz, PAR2 0.0328; rounded to 0.1 Hz and 0.001), used by the built-in
scenarios' ``[plant.params]``. Rerun with ``pkmlab calibrate r4`` / ``pkmlab calibrate par2``."""


COARSE_POSES = 3
"""Poses per axis of the grid ``propose_gains`` checks during a calibration (the final gains of the
scenarios are checked on the full grid by ``analysis/margins.py`` and its tests)."""


def _metric(row: dict, metric: str) -> float:
    if metric == "stop_range_deg":
        lo, hi = row.get("stop_point_errors_deg_min"), row.get("stop_point_errors_deg_max")
        return float(hi - lo) if lo is not None and hi is not None else math.nan
    return float(row[metric])


def redesigned(cal: Calibration, scenario, value: float):
    """The scenario with ``cal.parameter = value`` and the ``redesign`` controllers' feedback re-placed
    at the largest bandwidth meeting the margins there. Returns (scenario, {controller: gains})."""
    from .margins import pose_grid, propose_gains
    from ..studies.pipeline import build
    from ..studies.runs import assignment

    sc = scenario.override(list(cal.fixed) + [assignment(scenario, cal.parameter, value)])
    gains = {}
    for name in cal.redesign:
        b = build(sc)
        grid = pose_grid(b, COARSE_POSES)
        g = propose_gains(b, name, grid=grid, rtol=0.01, n_scan=16)
        if g["gains"] is None:
            raise ConfigError(f"calibration of {cal.robot}: no bandwidth of {name} meets the margins at "
                              f"{cal.parameter} = {value:.4g}")
        gains[name] = g["gains"]
        sc = sc.override([f"controllers.{name}.gains.{k}={float(v)!r}" for k, v in g["gains"].items()])
    return sc, gains


def evaluate(cal: Calibration, value: float, scenario=None) -> dict:
    """The designated metric at ``cal.parameter = value``: {"value", "metric", "gains", ...}. The
    run is the scenario's own protocol (its K_ffc sweep included). A run that raises, stops (E-stop)
    or does not finish (``result`` other than "ok") has no metric: ``metric`` is nan and ``failed``
    says why. A value the plant model refuses (a ConfigError about ``plant.``..., e.g. a transmission
    too stiff for the scenario's RK4 sub-steps) is no run at all: ``invalid`` holds the message too."""
    from ..scenarios.schema import load
    from ..studies.runs import run_point

    if scenario is None:  # the robot this single-number calibration is of: the one before issue 17
        from .inference import before_issue_17

        base = load(cal.scenario).override(before_issue_17(cal.scenario))
    else:
        base = scenario
    gains = {}
    try:
        sc, gains = redesigned(cal, base, value)
        rows = run_point(sc, {}, controllers=(cal.controller,))
    except ConfigError as e:
        out = {"value": float(value), "metric": math.nan, "gains": gains, "error": str(e), "failed": str(e)}
        key = getattr(e, "path", None) or str(e)  # a ScenarioError names its key; a plain ConfigError starts with it
        if key.startswith("plant."):  # the plant model refuses the value (e.g. too stiff for the RK4 sub-steps)
            out["invalid"] = str(e)
        # else e.g. no feedforward run of the K_ffc sweep finished: too soft a robot, a failed run
        return out
    row = rows[0]
    m = _metric(row, cal.metric)
    failed = ""
    if row.get("estop_code"):
        failed = f"stopped: {row.get('estop_cause', '')}"  # a stopped run has no stop-point range to compare
    elif row.get("result", "ok") != "ok" or row.get("finished") is False:
        failed = f"not finished: {row.get('result')}"
    if failed:
        m = math.nan
    out = {"value": float(value), "metric": m, "gains": gains, "estop": row.get("estop_cause", "")}
    if failed:
        out["failed"] = failed
    return out


FAILED = 1e3
"""The bracketing function's value (log of metric / target) for a run without a metric (failed, stopped,
not finished): far above the target, never below it. Both calibrated metrics are errors that grow as
the robot gets worse (softer R4, less damped PAR2), and a run that fails is the worst."""

METRIC_RTOL = 0.1
"""A calibration has converged when brentq converged and the run at the value found has a metric within
this relative distance of the target (not a jump between a failed run and one below the target)."""


def calibrate(name: str, bounds: tuple[float, float] | None = None, xtol: float = 0.005,
              progress: Callable[[dict], None] | None = None, scenario=None) -> dict:
    """Rerun robot ``name``'s calibration: brentq on log(value) of log(metric(value) / target) within
    ``bounds`` (default the plausible range, ``Calibration.bounds``), to a relative tolerance ``xtol``.
    A run that fails, stops or does not finish counts as above the target (``FAILED``), never below; a
    value the plant model refuses (``evaluate``'s ``invalid``) ends the search, not converged.

    Returns {"robot", "scenario", "controller", "parameter", "unit", "metric_name", "target", "row",
    "bounds", "bounds_given" (bool: ``bounds`` passed, not the plausible range), "ends" ({"value",
    "metric", "failed"} at each bound), "evaluations" (``evaluate()`` of every run), "converged",
    "value", "metric", "gains", "why"}. When the target is not bracketed (the metric is on the same side
    of the target at both bounds, a failed run counting as above) or brentq lands where the metric is
    not within ``METRIC_RTOL`` of the target: "converged" False, "why" in words, "value", "metric" and
    "gains" those of the run closest to the target (None when no run has a metric).
    ConfigError only for bad input (unknown robot, bounds not 0 < lo < hi)."""
    from scipy.optimize import brentq

    if name not in CALIBRATIONS:
        raise ConfigError(f"no calibration for {name!r}; there are: {', '.join(CALIBRATIONS)}")
    cal = CALIBRATIONS[name]
    lo, hi = cal.bounds if bounds is None else bounds
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
        raise ConfigError(f"calibration bounds must be 0 < lo < hi, finite; got {lo!r}, {hi!r}")
    evals = []
    seen = {}

    class _Invalid(Exception):
        pass

    def f(logv, value=None):
        if logv in seen:  # brentq evaluates the bounds again
            return seen[logv]
        r = evaluate(cal, math.exp(logv) if value is None else value, scenario)
        evals.append(r)
        if progress:
            progress(r)
        m = r["metric"]
        seen[logv] = math.log(m / cal.target) if math.isfinite(m) and m > 0 else FAILED
        if r.get("invalid"):
            raise _Invalid(r)
        return seen[logv]

    def at_bound(v):
        try:
            return f(math.log(v), v)  # the bound itself, not exp(log(v))
        except _Invalid:
            return seen[math.log(v)]

    flo, fhi = at_bound(lo), at_bound(hi)  # both ends, whatever the first gave
    ends = [{"value": float(r["value"]), "metric": r["metric"], "failed": r.get("failed", "")} for r in evals[:2]]
    doc = {"robot": name, "scenario": cal.scenario, "controller": cal.controller, "parameter": cal.parameter,
           "unit": cal.unit, "metric_name": cal.metric, "target": cal.target, "row": cal.row,
           "bounds": [float(lo), float(hi)], "bounds_given": bounds is not None, "ends": ends}
    x, ok = None, False
    bad = next((r for r in evals[:2] if r.get("invalid")), None)
    if bad is not None:
        why = (f"{cal.parameter} = {bad['value']:g} cannot be simulated ({bad['invalid']}): choose bounds the "
               f"plant model accepts")
    elif flo * fhi > 0:
        side = "above" if flo > 0 else "below"
        why = (f"{cal.metric} = {cal.target:g} is not reached within {cal.parameter} in [{lo:g}, {hi:g}]: "
               f"{_shown(ends[0])} at {lo:g} and {_shown(ends[1])} at {hi:g}, both {side} the target")
    else:
        try:
            x, info = brentq(f, math.log(lo), math.log(hi), xtol=xtol, rtol=xtol, full_output=True, disp=False)
            ok, why = bool(info.converged), ("" if info.converged else f"brentq did not converge ({info.flag})")
        except _Invalid as e:
            r = e.args[0]
            why = (f"the search reached {cal.parameter} = {r['value']:g}, which cannot be simulated "
                   f"({r['invalid']}): narrow the bounds")
    scored = [r for r in evals if math.isfinite(r["metric"]) and r["metric"] > 0]
    if x is not None:
        final = min(evals, key=lambda r: abs(math.log(r["value"]) - x))
    else:
        final = min(scored, key=lambda r: abs(math.log(r["metric"] / cal.target)), default=None)
    if ok and not (final is not None and math.isfinite(final["metric"])
                   and abs(final["metric"] / cal.target - 1) <= METRIC_RTOL):
        ok = False
        why = (f"the search ended at {cal.parameter} = {math.exp(x):.4g} where {cal.metric} is "
               f"{_shown(final)}, not within {METRIC_RTOL:.0%} of {cal.target:g} (a failed run next to one "
               f"below the target?)")
    doc.update(converged=ok, why=why,
               value=(math.exp(x) if x is not None else (final["value"] if final else None)),
               metric=(final["metric"] if final else None), gains=(final["gains"] if final else None),
               evaluations=evals)
    return doc


def _shown(r: dict) -> str:
    m = r.get("metric")
    if m is not None and math.isfinite(m):
        return f"{m:.4g}"
    return f"no result ({r.get('failed') or r.get('error') or r.get('estop') or 'failed'})"


def describe(result: dict) -> str:
    """One paragraph of a calibration's result, for the CLI and the report: the value found (or that the
    target was not reached, with the metric at both bounds), and every run."""
    unit = f" {result['unit']}" if result["unit"] else ""
    lo, hi = result["bounds"]
    where = (f"searched within the given bounds {lo:g}-{hi:g}{unit}" if result.get("bounds_given")
             else f"plausible range {lo:g}-{hi:g}{unit}")
    n = len(result["evaluations"])
    if result.get("converged", True):
        head = (f"{result['robot']}: {result['parameter']} = {result['value']:.4g}{unit} ({where}), "
                f"{result['metric_name']} = {result['metric']:.4g} against the paper's {result['target']:g} "
                f"({result['row']}); {n} runs")
    else:
        head = f"{result['robot']}: NOT CALIBRATED ({where}): {result['why']}; {n} runs"
    lines = [head]
    for r in result["evaluations"]:
        lines.append(f"  {result['parameter']} = {r['value']:.4g}: {result['metric_name']} = {_shown(r)}")
    return "\n".join(lines)


__all__ = ["Calibration", "CALIBRATIONS", "CALIBRATED", "evaluate", "redesigned", "calibrate", "describe"]
