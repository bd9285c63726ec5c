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
