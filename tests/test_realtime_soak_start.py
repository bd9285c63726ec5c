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
