"""The real-time soak (issue 10): a scenario's controller against the virtual target for a minute,
at the scenario's rate, beside the same run in simulation.

``soak(...)`` starts ``pkmlab target serve`` in a child process (it dies with this one), runs
``run_against_target`` for ``seconds`` of trajectory (whole cycles), and returns the achieved rate,
the execution-time and jitter percentiles, the overruns, the link counters and the tracking
metrics next to the simulation's. ``pkmlab bench --realtime`` runs it (par2-20g with Dual Mode at
2 kHz for 60 s, then R4 at 10 kHz for one cycle) and prints the table.
"""

from __future__ import annotations

import functools
import math
import os
import select
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from .._process import die_with_parent
from ..errors import ConfigError

TRACKED = ("rmse_deg", "rmse_mm", "stop_point_errors_deg", "error_peaks_deg", "error_peaks_xy_mm", "torque_peak_nm")


def wait_for_line(pipe, prefix: str, timeout_s: float) -> str:
    """The first line read from ``pipe`` (an unbuffered binary pipe: select sees all it holds) that
    starts with ``prefix``; else the last line read when the pipe closes or ``timeout_s`` [s] pass
    ("" if none)."""
    fd = pipe.fileno()
    t_end = time.monotonic() + timeout_s
    buf, last = b"", ""
    while True:
        while b"\n" in buf:
            raw, buf = buf.split(b"\n", 1)
            last = raw.decode(errors="replace")
            if last.startswith(prefix):
                return last
        r, _, _ = select.select([fd], [], [], max(0.0, t_end - time.monotonic()))
        chunk = os.read(fd, 4096) if r else b""
        if not chunk:
            return last
        buf += chunk


def _start_target(scenario: str, sets: list[str], watchdog_ms: float, folder: Path):
    args = [sys.executable, "-m", "pkmlab.realtime.cli", "serve", scenario, "--port", "0", "--watchdog-ms",
            str(watchdog_ms), "--counters", str(folder / "target-counters.json")]
    for s in sets:
        args += ["--set", s]
    err = open(folder / "target-stderr.txt", "w")
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=err, bufsize=0,
                            preexec_fn=functools.partial(die_with_parent, os.getpid()))
    # its first line says it listens, the next that it serves (the plant built): wait for that one, so
    # that a scenario it cannot build is said here
    line = wait_for_line(proc.stdout, "serving", 120.0)
    if not line.startswith("serving") or "udp://127.0.0.1:" not in line:
        proc.kill()
        proc.wait(5)
        err.close()
        proc.stdout.close()
        why = (folder / "target-stderr.txt").read_text().strip()[-500:] or line.strip() or "no output"
        raise ConfigError(f"the virtual target did not start: {why}")
    port = int(line.split("udp://127.0.0.1:")[1].split()[0])
    return proc, err, port


def _stop_target(proc, err) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
    err.close()
    proc.stdout.close()
    return proc.returncode


def _target_side(path: Path) -> dict | None:
    """The target's own report of the soak (its counters file, written at its exit): its work per period
    and wake-up lateness [us], whether its period ran compiled, its scheduling; None if it wrote none."""
    import json

    try:
        rep = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    t = rep.get("timing", {})
    return {"work_us": t.get("work_us"), "wake_late_us": t.get("wake_late_us"),
            "compiled_period": rep.get("compiled_period"), "scheduling": rep.get("scheduling")}


CHUNK_S = 100.0
"""[s] a soak longer than this runs as back-to-back sessions of whole cycles of at most this long against
the same target process (a scenario's trajectory is sampled whole: PAR2's at most 120 s)."""


def soak(scenario: str = "par2-20g", controller: str = "dual_mode", seconds: float = 60.0, out_dir=None,
         overrun_policy: str = "continue", sets=(), watchdog_ms: float = 50.0) -> dict:
    """Run ``controller`` of ``scenario`` against the virtual target for about ``seconds`` of
    trajectory (whole cycles) and in simulation; returns {"scenario", "controller", "cycles",
    "result", "estop", "timing", "link", "scheduling", "target" (the target's own work per period and
    wake-up lateness [us], ``_target_side``, over every session), "metrics": {"target": ...,
    "simulation": ...}}. ``out_dir``: the run folder of the real-time run (a temporary one if None).
    The overrun policy is "continue" by default: a soak measures the overruns (the default of a run,
    "stop", would end it at the first burst of them). Longer than CHUNK_S: sessions of at most CHUNK_S back to back on one
    target, the first stop ending the soak; "chunks" then lists each, the timing sums the counts and
    takes the worst percentiles, and "metrics" holds the worst chunk's tracking."""
    from ..studies import pipeline as PL
    from ..scenarios import Scenario
    from .target_run import run_against_target

    sc = Scenario.builtin(scenario) if not str(scenario).endswith(".toml") else Scenario.from_toml(scenario)
    sc = sc.override(list(sets))
    cycle_s = getattr(PL.build(sc).cycle, "cycle_time", None)
    n_chunks, extra = 1, []
    if cycle_s:
        total = max(1, math.ceil(seconds / cycle_s))
        per = max(1, min(total, int(CHUNK_S // cycle_s)))
        n_chunks = math.ceil(total / per)
        extra = [f"trajectory.cycles={per}"]
    sets = list(sets) + extra
    chunks = []
    with tempfile.TemporaryDirectory(prefix="pkmlab-soak-") as tmp:
        folder = Path(tmp)
        proc, err, port = _start_target(str(scenario), sets, watchdog_ms, folder)
        try:
            for i in range(n_chunks):
                out = Path(out_dir) / f"session-{i + 1}" if out_dir is not None and n_chunks > 1 else \
                    Path(out_dir) if out_dir is not None else folder / f"run-{i + 1}"
                res = run_against_target(str(scenario), f"127.0.0.1:{port}", out, sets=sets, controller=controller,
                                         force=out_dir is not None, overrun_policy=overrun_policy,
                                         watchdog_s=watchdog_ms / 1e3, rehearse_s=None if i == 0 else 0.0)
                import json

                metrics = json.loads((out / "metrics.json").read_text())["controllers"][controller]
                chunks.append((res["runs"][controller], metrics))
                if res["runs"][controller]["result"] != "ok":
                    break
        finally:
            _stop_target(proc, err)
        target = _target_side(folder / "target-counters.json")  # written at the target's exit
    sim = PL.run(sc.override(sets))
    sim_m = sim.runs[controller].metrics
    r, metrics = chunks[0] if len(chunks) == 1 else _worst(chunks, sim_m)
    out = {"scenario": str(scenario), "controller": controller,
           "cycles": int(extra[0].split("=")[1]) * len(chunks) if extra else None,
           "result": r["result"], "estop": r.get("estop"), "timing": r["timing"], "link": r["link"],
           "scheduling": r["scheduling"], "target": target,
           "metrics": {"target": {k: metrics.get(k) for k in TRACKED if k in metrics},
                       "simulation": {k: sim_m.get(k) for k in TRACKED if k in sim_m}}}
    if len(chunks) > 1 or n_chunks > 1:
        out["chunks"] = [{"result": c["result"], "timing": c["timing"]} for c, _ in chunks]
        out["sessions_planned"] = n_chunks
    return out


def _worst(chunks: list, sim_m: dict) -> tuple[dict, dict]:
    """One run record of back-to-back sessions: counts summed, percentiles and maxima the worst, the
    first failure's result (else ok), the link counters summed; the metrics of the session whose RMSE
    is farthest from the simulation's."""
    runs = [c for c, _ in chunks]
    first_bad = next((c for c in runs if c["result"] != "ok"), runs[-1])
    t = {k: v for k, v in runs[0]["timing"].items()}
    for key in ("periods_run", "overruns", "stale_samples"):
        t[key] = sum(c["timing"][key] for c in runs)
    t["max_consecutive_overruns"] = max(c["timing"]["max_consecutive_overruns"] for c in runs)
    for key in ("exec_time_s", "start_jitter_s", "period_deviation_s"):
        t[key] = {q: max((c["timing"][key][q] for c in runs if c["timing"][key][q] is not None), default=None)
                  for q in runs[0]["timing"][key]}
        if "min" in t[key]:
            t[key]["min"] = min(c["timing"][key]["min"] for c in runs)
    for key in ("samples_logged", "samples_lost", "wall_time_s"):
        t[key] = sum(c["timing"][key] or 0 for c in runs)
    rate = [c["timing"]["achieved_rate_hz"] for c in runs if c["timing"]["achieved_rate_hz"] is not None]
    t["achieved_rate_hz"] = min(rate) if rate else None
    link = dict(runs[0]["link"])
    for key, v in link.items():
        if isinstance(v, (int, float)) and not isinstance(v, bool) and all(
                isinstance(c["link"].get(key), (int, float)) for c in runs):
            link[key] = sum(c["link"][key] for c in runs)
    rm = next((k for k in ("rmse_mm", "rmse_deg") if sim_m.get(k)), None)
    metrics = max((m for _, m in chunks), key=lambda m: abs(m.get(rm, 0.0) - sim_m[rm]) if rm else 0.0)
    return dict(first_bad, timing=t, link=link), metrics
