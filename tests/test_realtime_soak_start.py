"""The soak's start of its target (realtime/soak.py): it waits for the "serving" line, not the
"listening" one that comes first, so that a target that cannot build its plant is said there."""

import subprocess
import sys
import time

import pytest

from pkmlab.errors import ConfigError
from pkmlab.realtime.soak import _start_target, wait_for_line


def _child(code):
    return subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, bufsize=0)


def test_wait_for_line_skips_to_the_line_asked_for():
    p = _child("import time\nprint('listening on udp://127.0.0.1:9 (building)', flush=True)\ntime.sleep(0.3)\n"
               "print('serving x on udp://127.0.0.1:9 (watchdog 50 ms)', flush=True)\nprint('more')")
    try:
        assert wait_for_line(p.stdout, "serving", 10.0) == "serving x on udp://127.0.0.1:9 (watchdog 50 ms)"
    finally:
        p.wait(5)
        p.stdout.close()
    p = _child("print('listening on udp://127.0.0.1:9 (building)', flush=True)")  # then exits: no serving line
    try:
        assert wait_for_line(p.stdout, "serving", 10.0) == "listening on udp://127.0.0.1:9 (building)"
    finally:
        p.wait(5)
        p.stdout.close()
    p = _child("import time\ntime.sleep(5)")
    t0 = time.monotonic()
    try:
        assert wait_for_line(p.stdout, "serving", 0.3) == ""  # bounded: nothing said in time
        assert time.monotonic() - t0 < 2.0
    finally:
        p.kill()
        p.wait(5)
        p.stdout.close()


def test_a_target_that_cannot_build_is_said_by_the_soak(tmp_path):
    with pytest.raises(ConfigError) as e:
        _start_target("no-such-scenario", [], 50.0, tmp_path)
    assert str(e.value).startswith("the virtual target did not start: ") and "no-such-scenario" in str(e.value)


def test_a_soak_s_verdict_checks_each_of_issue_18_s_targets():
    from pkmlab.cli.bench import soak_verdict

    def result(overruns, p99, jitter, rmse, result="ok"):
        return {"result": result, "timing": {"periods_run": 600000, "overruns": overruns,
                                             "exec_time_s": {"p99": p99}, "start_jitter_s": {"p99": jitter}},
                "metrics": {"target": {"rmse_mm": rmse}, "simulation": {"rmse_mm": 1.124}}}

    good = soak_verdict(result(600, 40e-6, 15e-6, 1.124 * 1.009))
    assert all(d["holds"] for d in good.values()), good
    assert good["on_time"]["value"] == 0.999
    for bad, name in ((result(601, 40e-6, 15e-6, 1.124), "on_time"), (result(0, 51e-6, 15e-6, 1.124), "exec_p99_s"),
                      (result(0, 40e-6, 21e-6, 1.124), "jitter_p99_s"), (result(0, 40e-6, 15e-6, 1.14), "rmse_rel"),
                      (result(0, 40e-6, 15e-6, 1.124, "stale encoder"), "finished")):
        v = soak_verdict(bad)
        assert [k for k, d in v.items() if not d["holds"]] == [name]


def test_a_verdict_judges_only_what_it_is_asked_to():
    from pkmlab.cli.bench import soak_verdict

    r = {"result": "ok", "timing": {"periods_run": 1000, "overruns": 0, "exec_time_s": {"p99": 110e-6},
                                    "start_jitter_s": {"p99": 1e-6}},
         "metrics": {"target": {"rmse_deg": 1.18}, "simulation": {"rmse_deg": 1.17}}}
    v = soak_verdict(r, ("finished",))
    assert v["finished"]["holds"] is True and v["exec_p99_s"]["holds"] is None and v["exec_p99_s"]["value"] == 110e-6
    assert soak_verdict(r)["exec_p99_s"]["holds"] is False


def test_back_to_back_sessions_sum_their_counts_keep_the_worst_percentiles_and_the_first_failure():
    from pkmlab.realtime.soak import _worst

    def run(result, periods, overruns, p99, rmse):
        timing = {"period_s": 5e-4, "achieved_rate_hz": 2000.0 - overruns, "periods_run": periods,
                  "samples_logged": periods, "samples_lost": 0, "stale_samples": overruns, "wall_time_s": periods * 5e-4,
                  "exec_time_s": {"min": 4e-5, "mean": 6e-5, "p50": 6e-5, "p99": p99, "p99_9": p99, "max": p99},
                  "start_jitter_s": {"p50": 0.0, "p99": 1e-6, "max": 2e-6},
                  "period_deviation_s": {"p99": 1e-6, "max": None}, "overruns": overruns,
                  "max_consecutive_overruns": overruns}
        return ({"result": result, "estop": None, "timing": timing, "link": {"valid": periods, "late": overruns},
                 "scheduling": {}}, {"rmse_deg": rmse})

    r, m = _worst([run("ok", 100, 1, 9e-5, 1.18), run("ok", 100, 3, 7e-5, 1.25), run("stopped", 40, 0, 8e-5, 1.2)],
                  {"rmse_deg": 1.17})
    t = r["timing"]
    assert r["result"] == "stopped" and t["periods_run"] == 240 and t["overruns"] == 4
    assert t["exec_time_s"]["p99"] == 9e-5 and t["max_consecutive_overruns"] == 3 and t["achieved_rate_hz"] == 1997.0
    assert r["link"] == {"valid": 240, "late": 4} and m == {"rmse_deg": 1.25}
