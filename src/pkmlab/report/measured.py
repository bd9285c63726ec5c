"""The README's measured figures, generated (issue 15: no stale numbers).

``pkmlab reproduce`` writes ``measured.json`` beside its report.md (``collect``: every scenario's
metrics, the prediction table's rows, comparisons and counts, reproduce's own wall time, and a stamp
of where and when it ran); ``pkmlab bench --json`` writes bench.json. Snapshots of both are committed
under ``docs/measured/`` and every measured part of README.md is a generated block between markers::

    <!-- measured:NAME -->...<!-- /measured -->

rendered from those snapshots by ``render(NAME, snapshot)``. To measure again and update the README::

    pkmlab reproduce --out /tmp/rd && pkmlab bench --quick --json /tmp/bench.json
    python -m pkmlab.report.measured --reproduce /tmp/rd --bench /tmp/bench.json

(either option alone updates that snapshot only; no option re-renders the README from the committed
snapshots; ``--check`` only says whether the README is up to date, exit 1 if not). Numbers are
formatted as in the report (3 significant digits, ``prediction._fmt``).
"""

from __future__ import annotations

import json
import math
import os
import platform
import re
import subprocess
import sys
import time
from pathlib import Path

_PACKAGE_ROOT = Path(__file__).resolve().parents[3]
ROOT = _PACKAGE_ROOT if (_PACKAGE_ROOT / "pyproject.toml").is_file() else Path.cwd()
"""The source tree's root (README.md, docs/): pkmlab's own checkout when it runs from one (an editable
install), else the current folder (pkmlab installed into site-packages, run from a clone)."""
SNAPSHOT_DIR = ROOT / "docs" / "measured"
REPRODUCE_FILE, BENCH_FILE = "reproduce.json", "bench.json"
MEASURED_JSON = "measured.json"
"""The file reproduce writes beside report.md."""

BLOCK = re.compile(r"<!-- measured:([\w-]+) -->(.*?)<!-- /measured -->", re.S)

_DROP = ("figures", "rmse_definition", "kffc_sweep", "estimator_study")
"""metrics.json keys left out of measured.json: file names, prose, and the steps' rows kept once under "steps"."""


# -- what reproduce and bench write --------------------------------------------------------------

def _git_commit(root: Path = _PACKAGE_ROOT) -> str | None:
    """The commit of the checkout pkmlab runs from (with "+dirty" when files under src/, the code measured,
    differ from it), or None when pkmlab is installed, not run from a checkout."""
    if not (root / ".git").exists():
        return None
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "--short=12", "HEAD"], capture_output=True,
                              text=True, check=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no", "--", "src"],
                               capture_output=True, text=True, check=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return head + ("+dirty" if dirty else "")


def stamp() -> dict:
    """Where and when a measurement ran: UTC date, pkmlab version, git commit (None outside a checkout),
    CPUs, the 1-minute load average (timings on a shared machine depend on it), platform, Python."""
    from .. import __version__

    try:
        load = round(os.getloadavg()[0], 2)
    except (OSError, AttributeError):
        load = None
    return {"date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "pkmlab": __version__,
            "commit": _git_commit(), "cpus": os.cpu_count(), "loadavg_1m": load,
            "platform": platform.platform(), "python": sys.version.split()[0]}


def collect(results: list[dict], wall_s: float, kernels_cached_at_start: bool) -> dict:
    """measured.json from reproduce's results (``cli._run_scenarios``' dicts, each with "name" and
    "metrics"): the stamp, reproduce's wall time, every scenario's metrics (without file names), and
    the prediction table's rows, comparisons and summary counts (``prediction``)."""
    from ..analysis import prediction as PR
    from ..studies.pipeline import RIGID_SUFFIX

    scen = {r["name"]: {k: v for k, v in r["metrics"].items() if k not in _DROP} for r in results}
    out = {"stamp": stamp(),
           "reproduce": {"wall_s": float(wall_s), "kernels_cached_at_start": bool(kernels_cached_at_start),
                         "scenarios": len(results), "seconds": {r["name"]: float(r["seconds"]) for r in results}},
           "scenarios": scen}
    by = {n: s["controllers"] for n, s in scen.items()}
    if all(n in by and n + RIGID_SUFFIX in by for n in PR.PAPER_SCENARIOS):
        elastic = {n: by[n] for n in PR.PAPER_SCENARIOS}
        rigid = {n: by[n + RIGID_SUFFIX] for n in PR.PAPER_SCENARIOS}
        rows, comps = PR.prediction_rows(elastic, rigid), PR.comparisons(elastic, rigid)
        out["prediction"] = {"rows": rows, "comparisons": comps, "summary": PR.summary(rows, comps),
                             "transmissions": PR.transmissions_text()}
    return out


def write(folder, results: list[dict], wall_s: float, kernels_cached_at_start: bool) -> Path:
    path = Path(folder) / MEASURED_JSON
    path.write_text(json.dumps(collect(results, wall_s, kernels_cached_at_start), indent=1) + "\n")
    return path


# -- formatting ------------------------------------------------------------------------------------

def _g(v, digits: int = 3) -> str:
    """As the report's tables (``prediction._fmt``): 3 significant digits, "-" when missing."""
    return "-" if v is None or not math.isfinite(v) else f"{v:.{digits}g}"


def _r(pair, digits: int = 3) -> str:
    """A [min, max] range with signs, as the report's: [-1.75, +1.27]."""
    return f"[{_sg(pair[0], digits)}, {_sg(pair[1], digits)}]"


def _sg(v, digits: int = 3) -> str:
    t = _g(v, digits)
    return t if t.startswith("-") else "+" + t


def _span(values, digits: int = 3) -> str:
    lo, hi = _g(min(values), digits), _g(max(values), digits)
    return lo if lo == hi else f"{lo}-{hi}"


def _ctrl(snap: dict, scenario: str, controller: str) -> dict:
    return snap["reproduce"]["scenarios"][scenario]["controllers"][controller]


def _where(st: dict) -> str:
    load = f", load average {st['loadavg_1m']:g}" if st.get("loadavg_1m") is not None else ""
    return f"{st['date_utc'][:10]}, commit {st.get('commit') or 'unknown'}, {st['cpus']} CPUs{load}"


# -- the blocks --------------------------------------------------------------------------------------

def _quickstart(snap: dict) -> str:
    rp, st = snap["reproduce"]["reproduce"], snap["reproduce"]["stamp"]
    cache = "already compiled" if rp["kernels_cached_at_start"] else "compiled during the run (an empty cache)"
    s = (f"Measured ({_where(st)}; `docs/measured/{REPRODUCE_FILE}`): `pkmlab reproduce` ran its "
         f"{rp['scenarios']} scenarios in {rp['wall_s']:.1f} s, with the numba kernels {cache}.")
    b = snap.get("bench", {}).get("reproduce_s")
    if b:
        s += f" `pkmlab bench` timed it at {b['cold']:.1f} s cold (every kernel compiling) and {b['warm']:.1f} s warm."
    return s


def _prediction(snap: dict) -> str:
    from ..analysis import prediction as PR

    p = snap["reproduce"]["prediction"]
    md = PR.markdown(p["rows"], p["comparisons"])
    return p["transmissions"] + "\n\n" + md[md.index("| table |"):].rstrip("\n")


def _cycles(c: dict, key: str, t_fault: float) -> tuple[str, int]:
    """The per-cycle RMSEs ("a, b, c (the fault's cycle), d") and the index of the fault's cycle."""
    cyc = c["per_cycle"]
    k = next((i for i, x in enumerate(cyc) if x["start_s"] <= t_fault < x["end_s"]), len(cyc))
    parts = [_g(x[key]) + (" (the fault's cycle)" if i == k else "") for i, x in enumerate(cyc)]
    return ", ".join(parts), k


def _fault_time(c: dict) -> float:
    return float(c["faults"][0]["time_s"])


def _faults(snap: dict) -> str:
    S = snap["reproduce"]["scenarios"]
    L = ["| scenario | fault | what happens (measured) |", "|---|---|---|"]
    if "r4-payload-drop" in S:
        ad, ff = _ctrl(snap, "r4-payload-drop", "dual_space_adaptive"), _ctrl(snap, "r4-payload-drop", "dual_space_ff")
        sc = S["r4-payload-drop"]
        t = _fault_time(ad)
        ca, _ = _cycles(ad, "rmse_mm", t)
        cf, k = _cycles(ff, "rmse_mm", t)
        before = ff["per_cycle"][k - 1]["rmse_mm"] if k > 0 else math.nan
        growth = ff["per_cycle"][-1]["rmse_mm"] / before
        after = sc["truth"]["m_tot_kg"] - sc["payload_kg"]
        L.append(f"| `r4-payload-drop` | R4 at {_g(sc['peak_acceleration_g'])} G carries a {_g(1000 * sc['payload_kg'])} g "
                 f"payload and releases it during cycle {k + 1} of {len(ff['per_cycle'])} (t = {t:.4g} s) | The adaptive "
                 f"re-converges: its cycle RMSE is {ca} mm, and its M̂_tot ends at {ad['m_tot_hat_kg']:.3f} kg (the robot "
                 f"without the payload: M_tot = {after:.3f} kg). The feedforward keeps the K_ffc tuned with the payload "
                 f"({ff['k_ffc']:.3f} kg): {cf} mm, {_g(growth)}x its error before the drop. |")
    if "r4-encoder-fault" in S:
        names = list(S["r4-encoder-fault"]["controllers"])
        cs = [_ctrl(snap, "r4-encoder-fault", n) for n in names]
        es = [c["estop"] for c in cs]
        t = _fault_time(cs[0])
        fault = cs[0]["faults"][0]
        if all(e is not None for e in es):
            per = " / ".join(names)

            def each(key, scale=1.0, digits=3):
                return " / ".join(_g(scale * e[key], digits) for e in es)

            what = (f"The supervisor stops the robot at t = {_span([e['time_s'] for e in es], 4)} s "
                    f"({'; '.join(sorted({e['cause'].split(':')[0] for e in es}))}), for both controllers ({per}): "
                    f"the plate was moving at {each('speed_at_stop_m_s')} m/s, stops within "
                    f"{each('stopping_distance_mm')} mm and is at rest {each('time_to_rest_s', 1000.0)} ms later, "
                    f"with at most {each('peak_torque_during_stop_nm')} N.m during the stop.")
        else:
            what = "Not every run stopped: " + ", ".join(f"{n}: {c['result']}" for n, c in zip(names, cs)) + "."
        L.append(f"| `r4-encoder-fault` | the encoder of motor {fault['joint'] + 1} freezes mid-move at "
                 f"{_g(S['r4-encoder-fault']['peak_acceleration_g'])} G (t = {t:.4g} s) | {what} |")
    if "par2-actuator-fault" in S:
        pd, dm = _ctrl(snap, "par2-actuator-fault", "pd"), _ctrl(snap, "par2-actuator-fault", "dual_mode")
        t = _fault_time(dm)
        fault = dm["faults"][0]
        stops = [c["estop"] for c in (pd, dm)]
        cp, _ = _cycles(pd, "rmse_deg", t)
        cd, _ = _cycles(dm, "rmse_deg", t)
        peak = max(max(abs(v) for v in c["error_peaks_deg"]) for c in (pd, dm))
        head = ("The run continues degraded, no stop" if not any(stops) else "A supervised stop")
        L.append(f"| `par2-actuator-fault` | motor {fault['joint'] + 1}'s drive delivers {_g(fault['value'])} x its torque "
                 f"from t = {t:.4g} s | {head}: the largest tracking error is {_g(peak)} deg. Cycle RMSE: PD {cp} deg; "
                 f"Dual Mode {cd} deg (its stop points {_r(dm['stop_point_errors_deg'])} deg). |")
    return "\n".join(L)


def _results(snap: dict) -> str:
    S = snap["reproduce"]["scenarios"]
    comps = {c["key"]: c for c in snap["reproduce"]["prediction"]["comparisons"]}
    L = []
    a, b = S["r4-20g-payload"]["controllers"], S["r4-30g"]["controllers"]
    dual = {**{("20 G", k): v for k, v in a.items() if k != "pd"}, **{("30 G", k): v for k, v in b.items() if k != "pd"}}
    ratios = [v["rmse_true_mm"] / v["rmse_mm"] for v in dual.values()]
    ff = a["dual_space_ff_tuned"]
    L.append(f"- **Encoders and the true plate.** On the elastic R4 the true plate's RMSE is {_span(ratios, 2)}x the "
             f"encoders' (dual-space controllers, 20 and 30 G):\n"
             f"  - {_g(ff['rmse_true_mm'])} mm true against {_g(ff['rmse_mm'])} mm from the encoders (tuned feedforward, 20 G);\n"
             f"  - {_span([v['rmse_true_mm'] for v in b.values() if v is not b.get('pd')])} mm true at 30 G.\n\n"
             f"  The reports and the error figures show both.")
    ad = a["dual_space_adaptive"]
    c20 = comps["adaptive_ff_20g"]
    L.append(f"- **The feedforward's tuning.** The paper's best K_ffc, 0.825 and 0.625 kg (20 G with the 200 g "
             f"payload, 30 G without), differ by the payload, as a stiff robot's would. The fitted R4 (issue 17) finds "
             f"{S['r4-20g-payload']['k_ffc_tuned_kg']:.3g} and {b['dual_space_ff_retuned']['k_ffc']:.3g} kg; the robot "
             f"before it, soft enough for its plate to lag on the transmissions (f_1 = 30.8 Hz), wanted 1.09 and "
             f"0.842 kg. The adaptive's M̂_tot ends at {ad['m_tot_hat_kg']:.3g} kg. At 20 G the adaptive / "
             f"feedforward RMSE is {_g(c20['elastic'])} (paper {_g(c20['paper'])}).")
    e, r = _ctrl(snap, "r4-100g", "dual_space_ff"), _ctrl(snap, "r4-100g-rigid", "dual_space_ff")
    lim = S["r4-100g"]["paper"]["torque_limit_nm"]
    sat = "saturated" if e["saturated"] else "no saturation"
    L.append(f"- **r4-100g on the elastic robot:**\n"
             f"  - the true plate peaks at {e['peak_acceleration_g']:.1f} G for the "
             f"{_g(S['r4-100g']['peak_acceleration_g'])} G asked;\n"
             f"  - {e['torque_peak_nm']:.1f} N.m of torque ({100 * e['torque_peak_nm'] / lim:.0f} % of the {lim:g} N.m "
             f"limit, {sat});\n"
             f"  - Z error {_r(e['error_peaks_z_mm'])} mm from the encoders, {_r(e['error_peaks_z_true_mm'])} mm at the "
             f"true plate;\n"
             f"  - {e['vibration_rms_g']:.1f} G RMS of acceleration beyond the reference's, at {e['vibration_hz']:.1f} Hz "
             f"(the reference's frequency: {S['r4-100g']['reference']['frequency_hz']:.1f} Hz): a forced response below the "
             f"transmissions' first modes;\n"
             f"  - from the encoders, as Fig. 19: {e['peak_acceleration_encoder_g']:.1f} G.\n\n"
             f"  On the rigid robot: {r['peak_acceleration_g']:.1f} G, {r['torque_peak_nm']:.0f} N.m, RMSE "
             f"{_g(r['rmse_mm'])} mm.")
    p2 = S["par2-20g"]["controllers"]
    L.append(f"- **PAR2** (fitted on Table III's PD rows, issue 17). Its figures barely change between the two robots "
             f"(the prediction table). The transmission's effect is on which gains are possible (`docs/prediction.md` "
             f"§2): on the robot of the chosen parts, Table II's PD read per degree is unstable even rigid, and its "
             f"scalar gamma shakes the elastic plate. The margin-limited gains give PD peaks {_r(p2['pd']['error_peaks_deg'])} deg against the paper's [-4.15, +3.3], Dual Mode "
             f"{_r(p2['dual_mode']['error_peaks_deg'])} deg against [-2.8, +1.9].")
    d = S["delta-adept"]["controllers"]
    L.append(f"- **delta-adept** (not in the paper, rigid): RMSE {_g(d['dual_space_ff']['rmse_mm'])} mm (feedforward), "
             f"{_g(d['dual_space_adaptive']['rmse_mm'])} mm (adaptive), {_g(d['pd']['rmse_mm'])} mm (joint PD) at "
             f"{_g(S['delta-adept']['peak_acceleration_g'])} G, {_span([c['torque_peak_nm'] for c in d.values()], 2)} N.m "
             f"peak against the 150 N.m chosen limit.")
    return "\n".join(L)


def _velocity(snap: dict) -> str:
    rows = snap["reproduce"]["scenarios"]["par2-20g"]["steps"]["estimators"]["rows"]
    by = {}
    for x in rows:
        by.setdefault(x["counts_per_rev"], {})[x["estimator"]] = x
    counts = sorted(by)
    bd, hgo = "backward_difference", "hgo"

    def bits(n):
        return f"2^{round(math.log2(n))}"

    wins = [n for n in counts if by[n][bd]["velocity_rms_error"] < by[n][hgo]["velocity_rms_error"]]
    from_ = next((n for n in counts if all(m in wins for m in counts if m >= n)), None)
    default, low = 131072, counts[0]

    def v(n, e):
        return _g(by[n][e]["velocity_rms_error"], 2)

    s = (f"Velocity estimation (par2-20g, Dual Mode, encoder resolution swept {bits(counts[0])} to {bits(counts[-1])} "
         f"counts/rev): ")
    s += (f"the backward difference gives the smaller RMS velocity error from {bits(from_)} counts/rev up "
          if from_ is not None else "the HGO gives the smaller RMS velocity error at every resolution ")
    if default in by:
        s += f"({v(default, bd)} vs {v(default, hgo)} rad/s at the default {bits(default)})"
    s += f". At {bits(low)}: {v(low, hgo)} rad/s with the HGO, {v(low, bd)} with the backward difference. "
    better = all(by[n][hgo]["rmse_deg"] < by[n][bd]["rmse_deg"] for n in counts)
    track = ("Tracking, however, is better with the HGO at every resolution" if better
             else "Tracking is not better with the HGO at every resolution")
    if default in by:
        track += (f" (Dual Mode RMSE {_g(by[default][hgo]['rmse_deg'], 2)} vs {_g(by[default][bd]['rmse_deg'], 2)} "
                  f"deg at {bits(default)})")
    return s + track + (": its smoothing keeps the quantisation out of the torque." if better else ".")


def _par2_swing(snap: dict) -> str:
    return _span(snap["reproduce"]["scenarios"]["par2-20g"]["reference"]["joint_swing_deg"]) + " deg"


def _par2_pd_overshoot(snap: dict) -> str:
    return f"{_ctrl(snap, 'par2-20g', 'pd')['peak_acceleration_g']:.1f} G"


def _r4_torques(snap: dict) -> str:
    S = snap["reproduce"]["scenarios"]

    def peaks(n):  # the dual-space controllers' torque peaks (the joint PD is a baseline)
        return [c["torque_peak_nm"] for k, c in S[n]["controllers"].items() if k.startswith("dual_space")]

    cyc = peaks("r4-20g-payload") + peaks("r4-30g")
    cyc_r = peaks("r4-20g-payload-rigid") + peaks("r4-30g-rigid")
    return (f"the 100 G oscillation needs {max(peaks('r4-100g')):.0f} N.m on the elastic robot "
            f"({max(peaks('r4-100g-rigid')):.0f} N.m rigid), the 20-30 G cycles {_span(cyc, 2)} N.m "
            f"({_span(cyc_r, 2)} N.m rigid) with the dual-space controllers")


def _r4_cycles(snap: dict) -> str:
    S = snap["reproduce"]["scenarios"]
    return " and ".join(f"{S[n]['reference']['cycle_time_s']:.3f} s at {_g(S[n]['peak_acceleration_g'])} G"
                        for n in ("r4-20g-payload", "r4-30g"))


def _r4_100g_frequency(snap: dict) -> str:
    return f"{snap['reproduce']['scenarios']['r4-100g']['reference']['frequency_hz']:.2f} Hz"


_TARGETS = {"r4-30g": "<= 5 us per period (issue 4)", "par2-20g": "as fast as R4 (issue 4)",
            "r4-30g-elastic/2-substeps": "<= 4 us (issue 9)"}


def _bench(snap: dict) -> str:
    b = snap["bench"]
    st = b.get("stamp") or {"date_utc": "unknown", "cpus": b["machine"]["cpus"]}
    L = [f"Measured ({_where(st)}; `docs/measured/{BENCH_FILE}`, `pkmlab bench --quick --json`; medians of repeats "
         f"[min-max]):", "",
         "| what | measured | target |", "|---|---|---|"]
    for label, r in b.get("closed_loop", {}).items():
        sp = r["steps_per_s_spread"]
        rf = r["realtime_factor_spread"]
        L.append(f"| closed loop, {label} ({r['plant']}, {r['substeps']} sub-step{'s' if r['substeps'] != 1 else ''}, {r['controller']}, "
                 f"{r['control_periods']} periods) | {r['us_per_step']:.2f} us per period [{1e6 / sp['max']:.2f}-"
                 f"{1e6 / sp['min']:.2f}], {r['realtime_factor']:.0f}x real time [{rf['min']:.0f}-{rf['max']:.0f}] | "
                 f"{_TARGETS.get(label, '')} |")
    for label, r in b.get("controller_step_us", {}).items():
        sp = r["p99_spread"]
        L.append(f"| controller step from Python, observer included, {label}, p50 / p99 | {r['p50']:.2f} / "
                 f"{r['p99']:.2f} us [p99 {sp['min']:.2f}-{sp['max']:.2f}] | p99 <= 10 us (issue 4) |")
    for label, r in b.get("realtime_step_us", {}).items():
        c, p = r["compiled"], r["python"]
        L.append(f"| real-time step (observer + controller + supervisor + log row), {label}, compiled p50 / p99 | "
                 f"{c['p50']:.2f} / {c['p99']:.2f} us [p99 {c['p99_spread']['min']:.2f}-{c['p99_spread']['max']:.2f}]; "
                 f"ControlLoop's Python calls {p['p50']:.2f} / {p['p99']:.2f} us (x{r['ratio_p50']:.1f}) | "
                 f"p99 <= 10 us (issue 18) |")
    for label, r in b.get("target_period_us", {}).items():
        c, p = r["compiled"], r["python"]
        L.append(f"| virtual target's work per period (COMMAND received to STATE sent), {label} ({r['plant']}), compiled "
                 f"p50 / p99 | {c['work']['p50']:.1f} / {c['work']['p99']:.1f} us, of which the socket calls "
                 f"{c['socket']['p50']:.1f} and its own work {c['own']['p50']:.1f} / {c['own']['p99']:.1f}; the Python path "
                 f"{p['work']['p50']:.1f} / {p['work']['p99']:.1f} us (x{r['ratio_p50']:.1f}) | own work <= 15 us on R4 "
                 f"(issue 18) |")
    if "batch" in b:
        r = b["batch"]
        L.append(f"| batch of {r['batch_size']} runs of {r['scenario']} over {r['workers']} processes | "
                 f"{r['robot_steps_per_s']:,.0f} robot steps/s vs {r['single_run_steps_per_s']:,.0f} one run at a time "
                 f"(x{r['speedup']:.2f}) | >= x1.7 (issue 4) |")
    if "run_point" in b:
        r = b["run_point"]
        L.append(f"| whole runs (`run_point`, as in sweeps), {r['scenario']} | {r['run_point_s']:.3f} s, its closed loops "
                 f"{r['loops_s']:.3f} s: {100 * r['loop_share']:.0f} % of the time in the loops | >= 85 % (issue 9) |")
    if "supervisor_soak" in b:
        r = b["supervisor_soak"]
        L.append(f"| supervisor soak, {r['inputs']:,} random and adversarial periods ({r['joints']} joints) | "
                 f"{r['ns_per_period']:.0f} ns per period; {r['outputs_outside_limits']} outputs outside the limits, "
                 f"{r['nonfinite_inputs_missed']} non-finite inputs missed, {r['stops']:,} stops | 0 outside, 0 missed |")
    if "reproduce_s" in b:
        r = b["reproduce_s"]
        L.append(f"| `pkmlab reproduce` (`pkmlab bench`, fresh processes) | {r['cold']:.1f} s cold, {r['warm']:.1f} s "
                 f"warm | |")
    rp = snap["reproduce"]["reproduce"]
    L.append(f"| `pkmlab reproduce` (its own wall time, `docs/measured/{REPRODUCE_FILE}`, "
             f"{_where(snap['reproduce']['stamp'])}) | {rp['wall_s']:.1f} s, kernels "
             f"{'cached' if rp['kernels_cached_at_start'] else 'compiled in the run'} | |")
    return "\n".join(L)


RENDERERS = {
    "quickstart": (_quickstart, False),
    "faults": (_faults, False),
    "prediction": (_prediction, False),
    "results": (_results, False),
    "velocity": (_velocity, False),
    "bench": (_bench, False),
    "par2-swing": (_par2_swing, True),
    "par2-pd-overshoot": (_par2_pd_overshoot, True),
    "r4-torques": (_r4_torques, True),
    "r4-cycles": (_r4_cycles, True),
    "r4-100g-frequency": (_r4_100g_frequency, True),
}
"""Block name -> (renderer of the snapshot, inline). A block's text is the renderer's, between its
markers: on lines of its own (a blank line either side), or inline in a sentence."""


WIDTH = 100
"""The README's line width: a block's prose lines are wrapped to it (table rows are not)."""


def _wrap(text: str) -> str:
    import textwrap

    out = []
    for line in text.split("\n"):
        if not line.strip() or line.startswith("|"):
            out.append(line)
            continue
        prefix = re.match(r"\s*(?:- )?", line)[0]
        body = re.sub(r"(\d) (?=[A-Za-zµ%])", "\\1\0", line[len(prefix):])  # a number and its unit on one line
        out.append(textwrap.fill(body, WIDTH, initial_indent=prefix, subsequent_indent=" " * len(prefix),
                                 break_long_words=False, break_on_hyphens=False).replace("\0", " "))
    return "\n".join(out)


def render(name: str, snap: dict) -> str:
    fn, inline = RENDERERS[name]
    text = fn(snap)
    return text if inline else "\n\n" + _wrap(text) + "\n\n"


def load_snapshot(folder: Path = SNAPSHOT_DIR) -> dict:
    """{"reproduce": docs/measured/reproduce.json, "bench": docs/measured/bench.json}."""
    return {k: json.loads((Path(folder) / f).read_text()) for k, f in (("reproduce", REPRODUCE_FILE), ("bench", BENCH_FILE))}


def blocks(text: str) -> list[tuple[str, str]]:
    """The generated blocks of a text, in order: (name, content between the markers)."""
    return BLOCK.findall(text)


def update_text(text: str, snap: dict) -> str:
    """The text with every generated block re-rendered from ``snap``; an unknown block name is an error."""
    from ..errors import ConfigError

    unknown = sorted({n for n, _ in blocks(text)} - set(RENDERERS))
    if unknown:
        raise ConfigError(f"README blocks with no renderer in report/measured.py: {unknown}")
    return BLOCK.sub(lambda m: f"<!-- measured:{m[1]} -->{render(m[1], snap)}<!-- /measured -->", text)


def main(argv: list[str] | None = None) -> int:
    import argparse
    import shutil

    ap = argparse.ArgumentParser(prog="python -m pkmlab.report.measured", description=__doc__.split("\n\n")[0])
    ap.add_argument("--reproduce", type=Path, metavar="DIR", help="a `pkmlab reproduce --out DIR` folder: its "
                    f"{MEASURED_JSON} becomes docs/measured/{REPRODUCE_FILE}")
    ap.add_argument("--bench", type=Path, metavar="FILE", help=f"a `pkmlab bench --json FILE`: becomes docs/measured/{BENCH_FILE}")
    ap.add_argument("--readme", type=Path, default=ROOT / "README.md")
    ap.add_argument("--snapshots", type=Path, default=SNAPSHOT_DIR, metavar="DIR",
                    help="the snapshots' folder (default: docs/measured of the source tree)")
    ap.add_argument("--check", action="store_true", help="only check that the README's blocks are up to date (exit 1 if not)")
    a = ap.parse_args(argv)
    if a.check and (a.reproduce or a.bench):
        ap.error("--check takes no new measurement")
    a.snapshots.mkdir(parents=True, exist_ok=True)
    if a.reproduce is not None:
        shutil.copyfile(a.reproduce / MEASURED_JSON, a.snapshots / REPRODUCE_FILE)
    if a.bench is not None:
        shutil.copyfile(a.bench, a.snapshots / BENCH_FILE)
    text = a.readme.read_text()
    new = update_text(text, load_snapshot(a.snapshots))
    if a.check:
        if new != text:
            print(f"{a.readme}: generated blocks differ from docs/measured/ (run python -m pkmlab.report.measured)")
            return 1
        print(f"{a.readme}: {len(blocks(text))} generated blocks up to date")
        return 0
    if new != text:
        a.readme.write_text(new)
    print(f"{a.readme}: {len(blocks(new))} generated blocks rendered from {a.snapshots}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
