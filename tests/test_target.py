"""The virtual target over UDP (127.0.0.1 only): a target process (`python -m pkmlab.realtime.cli
serve`) and clients exchanging packets with it.

- start-up: `target serve` says it listens (its port bound) long before it serves, and a
  controller connecting in between waits, then is answered; `target run` with no target waits for
  --connect-timeout saying so, then says what to do in one `error:` line;
- a flood of garbage interleaved with valid COMMANDs: the target keeps serving STATEs and applying
  the valid commands, and counts the garbage by reason;
- a controller that stops sending: the target stops applying torque within its watchdog, by itself;
- a target that dies mid-run (SIGKILL) or freezes (SIGSTOP): the controller side's ControlLoop
  e-stops, the run is reported as "link lost" first (not as a stale encoder), once, and the run
  folder is written with the cause;
- `pkmlab target run` against a live target writes a run folder with the timing statistics;
- no process is left behind (every target is terminated, or killed, in a finally).
"""

import functools
import json
import os
import select
import signal
import socket
import struct
import subprocess
import sys
import time
import zlib

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from pkmlab._process import die_with_parent
from pkmlab.realtime import protocol as P
from udp_client import RawClient
from pkmlab.realtime.cli import target_app
from pkmlab.realtime.target import UdpHardware

WATCHDOG_S = 0.05
HOST = "127.0.0.1"


class Lines:
    """The lines of a child's unbuffered stdout pipe, each with its arrival time [s] after ``t0``."""

    def __init__(self, pipe, t0):
        self.fd, self.t0, self.buf, self.seen = pipe.fileno(), t0, b"", []

    def next_with(self, prefix, timeout):
        """(line, arrival time) of the first line not yet returned that starts with ``prefix``."""
        t_end = time.monotonic() + timeout
        while True:
            while b"\n" in self.buf:
                raw, self.buf = self.buf.split(b"\n", 1)
                line = raw.decode()
                self.seen.append(line)
                if line.startswith(prefix):
                    return line, self.at
            left = t_end - time.monotonic()
            r, _, _ = select.select([self.fd], [], [], max(0.0, left))
            chunk = os.read(self.fd, 4096) if r else b""
            assert chunk, f"no line starting with {prefix!r} within {timeout} s (got {self.seen})"
            self.at = time.monotonic() - self.t0
            self.buf += chunk


def _port(line):
    return int(line.split("udp://127.0.0.1:")[1].split()[0])


class TargetProcess:
    """`pkmlab target serve par2-20g --port 0` in a child process that dies with this one."""

    def __init__(self, folder, name):
        self.counters = folder / f"{name}-counters.json"
        self.err_path = folder / f"{name}-stderr.txt"
        self.err = open(self.err_path, "w")
        t0 = time.monotonic()
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "pkmlab.realtime.cli", "serve", "par2-20g", "--port", "0", "--watchdog-ms",
             str(WATCHDOG_S * 1e3), "--counters", str(self.counters)],
            stdout=subprocess.PIPE, stderr=self.err, bufsize=0,
            preexec_fn=functools.partial(die_with_parent, os.getpid()))
        self.lines = Lines(self.proc.stdout, t0)
        self.port = None
        self.listening_s = self.serving_s = None
        """[s] from the start of the process to its "listening" and "serving" lines"""

    def wait_listening(self, timeout=90.0):
        if self.port is None:
            line, self.listening_s = self.lines.next_with("listening on udp://127.0.0.1:", timeout)
            self.port = _port(line)
        return self.port

    def wait_ready(self, timeout=90.0):
        """The port, once the target serves (its plant built)."""
        port = self.wait_listening(timeout)
        if self.serving_s is None:
            line, self.serving_s = self.lines.next_with("serving par2-20g on udp://127.0.0.1:", timeout)
            assert _port(line) == port
        return port

    def stop(self, sig=signal.SIGTERM, timeout=10.0):
        """Signal it and wait; SIGKILL if it does not exit. Returns its exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self.err.close()
        self.proc.stdout.close()
        return self.proc.returncode

    def report(self):
        return json.loads(self.counters.read_text())


@pytest.mark.slow(reason="about 2 s on the 2-core machine")
def test_serve_listens_at_once_and_a_controller_connecting_meanwhile_waits_for_it(tmp_path):
    early = TargetProcess(tmp_path, "early")
    try:
        port = early.wait_listening()
        notes = []
        hw = UdpHardware(HOST, port, 2, 100.0, period_s=5e-4)
        try:
            s0 = hw.connect(timeout_s=90.0, notice=notes.append)  # the target is still building its plant
        finally:
            hw.close()
        early.wait_ready()
    finally:
        code = early.stop()
    print(f"target serve: listening after {early.listening_s:.2f} s, serving after {early.serving_s:.2f} s; "
          f"connected after waiting {hw.connect_report['waited_s']:.2f} s")
    assert code == 143
    # the port is bound and said first, the plant built after: the listening line comes long before
    assert early.listening_s < 0.5 * early.serving_s
    # the controller waited (saying so once), was answered once the target served, and its HELLOs were
    # never refused: the port was bound from the listening line on, the HELLOs waited in it
    assert notes[0] == f"waiting for the target at {HOST}:{port} (up to 90 s)..."
    assert len(notes) == 2 and notes[1].startswith(f"the target at {HOST}:{port} answered after ")
    assert hw.connect_report["refused"] == 0 and hw.connect_report["hellos"] >= 5
    assert s0.q.shape == (2,) and s0.truth is not None
    assert not early.lines.seen[0].startswith("serving") and "Ctrl-C" in early.lines.seen[1]


def test_target_run_waits_for_the_target_then_says_what_to_do(tmp_path):
    runner = CliRunner()
    cmd = typer.main.get_command(target_app).commands["run"]
    assert next(p for p in cmd.params if p.name == "connect_timeout").default >= 15.0
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind((HOST, 0))
    free = s.getsockname()[1]
    s.close()
    silent = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # bound, never answers
    silent.bind((HOST, 0))
    try:
        for port, why in ((free, "nothing listens on that port"), (silent.getsockname()[1], "its port is open but "
                                                                     "nothing answered")):
            t0 = time.monotonic()
            r = runner.invoke(target_app, ["run", "par2-20g", "--target", f"{HOST}:{port}", "--out",
                                           str(tmp_path / "x"), "--connect-timeout", "0.6", "--no-realtime"])
            assert r.exit_code == 2 and not (tmp_path / "x").exists(), r.output
            assert f"waiting for the target at {HOST}:{port} (up to 0.6 s)..." in r.output
            errors = [x for x in r.output.splitlines() if x.startswith("error:")]
            assert len(errors) == 1 and why in errors[0], r.output
            assert f"`pkmlab target serve par2-20g --port {port}`" in errors[0] and "--connect-timeout" in errors[0]
            assert "Traceback" not in r.output and r.output.count("waiting for the target") == 1
            assert time.monotonic() - t0 < 30
    finally:
        silent.close()


@pytest.fixture(scope="module")
def targets(tmp_path_factory):
    folder = tmp_path_factory.mktemp("targets")
    procs = {name: TargetProcess(folder, name) for name in ("shared", "victim")}  # started together
    try:
        for t in procs.values():
            t.wait_ready()
        yield procs
    finally:
        for t in procs.values():
            t.stop(signal.SIGKILL)
        assert all(t.proc.poll() is not None for t in procs.values())


SENT = {}  # what the tests sent the shared target, checked against its counters at the end


def _garbage(rng, valid_old):
    kind = rng.integers(6)
    if kind == 0:
        return rng.bytes(int(rng.integers(0, 200))), "random"
    good = P.encode_command(int(rng.integers(1, 1000)), 0, 0.0, [1.0, 2.0])
    if kind == 1:
        return good[:int(rng.integers(0, len(good)))], "truncated"
    if kind == 2:
        return good[:-1] + bytes([good[-1] ^ 0x10]), "bad_crc"
    if kind == 3:
        b = bytearray(good)
        b[2] = 7
        b[-4:] = struct.pack("<I", zlib.crc32(bytes(b[:-4])))
        return bytes(b), "bad_version"
    if kind == 4:
        return P.encode_command(int(rng.integers(1, 1000)), 0, 0.0, [float("nan"), 0.0]), "nonfinite"
    return valid_old, "replayed"


@pytest.mark.slow(reason="about 3 s on the 2-core machine")
def test_a_flood_of_garbage_does_not_stop_the_target_serving_valid_packets(targets):
    # the sender off the target's CPU (the target takes the lowest under SCHED_FIFO): sharing it with a
    # real-time target that drains a flood, the sender could not read the target's answers
    allowed = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    if allowed and len(allowed) > 1:
        os.sched_setaffinity(0, {max(allowed)})
    try:
        _flood(targets)
    finally:
        if allowed and len(allowed) > 1:
            os.sched_setaffinity(0, allowed)


def _flood(targets):
    c = RawClient(targets["shared"].wait_ready())
    rng = np.random.default_rng(1)
    try:
        pool = [_garbage(rng, None) for _ in range(4000)]  # None: a replay of the first valid COMMAND
        s0 = c.connect()
        assert not s0.flags & P.RUNNING and s0.period == pytest.approx(5e-4)
        hold = s0.truth()["tau"]  # the drives' holding torque at the start point
        first = c.command(hold)
        pool = [(first if d is None else d, kind) for d, kind in pool]
        sent = {"valid": 1}
        t0 = time.monotonic()
        n_start = len(c.states)
        i = 0
        # at least 0.6 s and 5000 garbage datagrams (a loaded machine sends them slower), at most 5 s
        while (time.monotonic() - t0 < 0.6 or sum(sent.values()) - sent["valid"] < 5000) \
                and time.monotonic() - t0 < 5.0:
            for data, kind in pool[i:i + 25]:
                c.send(data)
                sent[kind] = sent.get(kind, 0) + 1
            i = (i + 25) % len(pool)
            c.command(hold)
            sent["valid"] += 1
            c.drain()
            time.sleep(0.0005)
        time.sleep(0.01)
        c.drain()
        elapsed = time.monotonic() - t0
        during = [m for _, m in c.states[n_start:]]
        # the target kept its rate (2 kHz) despite about 25 garbage datagrams per valid one
        assert len(during) >= 0.5 * elapsed / 5e-4, (len(during), elapsed)
        running = [m for m in during if m.flags & P.RUNNING]
        assert len(running) >= 0.9 * len(during)
        assert not any(m.flags & (P.WATCHDOG | P.ESTOPPED | P.PLANT_FAULT) for m in during)
        # the valid commands were applied: the drives got the holding torque every period
        for m in running[5:]:
            assert np.allclose(m.truth()["u"], hold)
        assert max(m.echo for m in during) > 0.9 * sent["valid"]  # the newest valid COMMAND is seen
        assert sum(sent.values()) > max(10 * sent["valid"], 5000)
    finally:
        c.close()
    SENT["flood"] = sent


def test_a_silent_controller_gets_no_torque_after_the_watchdog(targets):
    c = RawClient(targets["shared"].wait_ready())
    try:
        s0 = c.connect()
        hold = s0.truth()["tau"]
        t0 = time.monotonic()
        while time.monotonic() - t0 < 0.3:  # a controller holding the robot...
            c.command(hold)
            t_last = time.monotonic()
            time.sleep(0.0005)
            c.drain()
        n_last = len(c.states)
        while time.monotonic() - t_last < 0.25:  # ...then killed: nothing more is sent
            time.sleep(0.002)
            c.drain()
        after = c.states[n_last:]
        wd = [(t, m) for t, m in after if m.flags & P.WATCHDOG]
        assert wd, "the target never reported its watchdog"
        t_wd = wd[0][1].timestamp  # the target's send time (the same monotonic clock)
        assert WATCHDOG_S - 1e-3 <= t_wd - t_last <= WATCHDOG_S + 0.04, t_wd - t_last
        for _, m in after:
            tr = m.truth()
            if m.flags & P.WATCHDOG:
                assert np.all(tr["u"] == 0.0)  # the target gives the drives nothing, by itself
            else:
                assert np.allclose(tr["u"], hold)
        # the motors' true torque (one period of delay, then the current loop's lag) is gone
        # within a few periods of the watchdog
        late = [m for t, m in after if m.timestamp >= t_wd + 0.005]
        assert late and all(np.max(np.abs(m.truth()["tau"])) < 1e-6 for m in late)
        assert np.max(np.abs(hold)) > 1.0
    finally:
        c.close()
    SENT["watchdog"] = True


def _on_write(monkeypatch, n, action):
    """Call ``action()`` in the ``n``-th COMMAND a UdpHardware writes (the control loop runs), before
    it is sent."""
    count = {"n": 0}
    write = UdpHardware.write

    def hooked(self, tau):
        count["n"] += 1
        if count["n"] == n:
            action()
        write(self, tau)

    monkeypatch.setattr(UdpHardware, "write", hooked)
    return count


@pytest.mark.slow(reason="about 2 s on the 2-core machine")
def test_a_frozen_target_is_told_as_a_lost_link_not_a_stale_encoder(targets, tmp_path, monkeypatch):
    from pkmlab.realtime.target import run_against_target

    victim = targets["victim"]
    port = victim.wait_ready()
    frozen = {}

    def freeze():  # alive but silent: no port-unreachable, only silence
        os.kill(victim.proc.pid, signal.SIGSTOP)
        frozen["at"] = time.monotonic()

    _on_write(monkeypatch, 5, freeze)  # early in the run: nothing else has stopped it yet
    try:
        res = run_against_target("par2-20g", f"{HOST}:{port}", tmp_path / "run", controller="pd",
                                 watchdog_s=WATCHDOG_S, overrun_policy="continue")
    finally:
        os.kill(victim.proc.pid, signal.SIGCONT)
    assert frozen
    r = res["runs"]["pd"]
    assert res["code"] == "incomplete" and r["estop"] is not None
    # the stop came on the supervisor's stale-encoder check or the loop's watchdog, whichever first;
    # the result says why first: the silence, told after waiting out the watchdog
    assert r["result"].startswith(f"link lost: no valid packet from the target at udp://{HOST}:{port} for "), \
        r["result"]
    assert r["result"].count("link lost") == 1 and f"; emergency stop: {r['estop']['cause']}" in r["result"]
    assert r["estop"]["link"] == r["link_lost"] and r["estop"]["time_s"] >= 4 * 5e-4


@pytest.mark.slow(reason="about 2 s on the 2-core machine")
def test_a_killed_target_is_reported_as_a_lost_link_once_and_the_run_folder_written(targets, tmp_path,
                                                                                      monkeypatch):
    victim = targets["victim"]
    port = victim.wait_ready()

    def kill():
        victim.proc.kill()
        victim.proc.wait(5)  # gone before this COMMAND is sent: the kernel answers it port-unreachable

    _on_write(monkeypatch, 5, kill)
    out = tmp_path / "run"
    r = CliRunner().invoke(target_app, ["run", "par2-20g", "--target", f"{HOST}:{port}", "--out", str(out),
                                        "--controller", "pd", "--overrun-policy", "continue",
                                        "--watchdog-ms", str(WATCHDOG_S * 1e3)])
    assert victim.proc.poll() is not None
    assert r.exit_code == 3, r.output
    # the port-unreachable of the first COMMAND after the death tells it at once: the loop stops on the
    # lost link in the next period, before the stale-encoder check (par2-20g: 2 identical readings) or
    # the 50 ms watchdog could
    gone = f"link lost: the target at udp://{HOST}:{port} is gone (its port is closed: the target process ended)"
    assert r.output.count("link lost") == 1, r.output
    line = next(x for x in r.output.splitlines() if x.startswith("  pd: "))
    assert line.startswith(f"  pd: {gone}; emergency stop: watchdog"), line
    assert "stale encoder" not in r.output and "Traceback" not in r.output
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["result"] == "incomplete" and metrics["controllers"]["pd"]["finished"] is False
    assert metrics["estop"]["pd"]["link"] == gone and "watchdog" in metrics["estop"]["pd"]["cause"]
    # the kill is in period 4's write: the stop is in period 5, the next read (2 more allowed), not on
    # a watchdog 50 ms (100 periods) after the last STATE
    assert 5 * 5e-4 - 1e-9 <= metrics["estop"]["pd"]["time_s"] <= 7 * 5e-4 + 1e-9
    rt = metrics["realtime"]["controllers"]["pd"]
    assert rt["result"].startswith(gone) and rt["link"]["accepted"] > 0 and rt["link"]["port_unreachable"] >= 1
    assert rt["link"]["connect"]["refused"] == 0  # the target was serving when this run connected
    report = (out / "report.md").read_text()
    assert "emergency stop" in report and "L" + gone[1:] in report
    assert (out / "manifest.json").is_file() and (out / "figures" / "exec_time_pd.png").is_file()
    assert (out / "signals-pd.parquet").is_file()


@pytest.mark.slow(reason="about 2 s on the 2-core machine")
def test_target_run_cli_writes_a_run_folder_with_the_timing(targets, tmp_path):
    port = targets["shared"].wait_ready()
    out = tmp_path / "cli-run"
    r = CliRunner().invoke(target_app, ["run", "par2-20g", "--target", f"{HOST}:{port}", "--out", str(out),
                                        "--controller", "pd", "--set", "trajectory.cycles=1",
                                        "--overrun-policy", "continue"])
    assert r.exit_code in (0, 3), r.output
    m = json.loads((out / "metrics.json").read_text())
    t = m["controllers"]["pd"]["realtime"]["timing"]
    assert t["periods_run"] > 0 and t["exec_time_s"]["p99"] is not None
    assert m["realtime"]["target"] == f"{HOST}:{port}"
    if r.exit_code == 0:  # a finished run on a quiet machine
        assert m["estop"]["pd"] is None and m["result"] == "ok"
        assert t["periods_run"] == m["controllers"]["pd"]["n_steps_planned"]
        assert m["controllers"]["pd"]["peak_acceleration_g"] > 5
        assert "pd: ok" in r.output
    SENT["run"] = True


def test_cli_errors_are_one_line(targets, tmp_path):
    runner = CliRunner()
    r = runner.invoke(target_app, ["serve", "no-such-scenario", "--port", "0"])
    # the port is bound (and said) before the scenario is read: then the error, once
    assert r.exit_code == 2 and r.output.startswith("listening on udp://127.0.0.1:"), r.output
    assert [x for x in r.output.splitlines() if x.startswith("error:")] and "Traceback" not in r.output
    assert r.output.count("error:") == 1 and "no-such-scenario" in r.output
    r = runner.invoke(target_app, ["serve", "par2-20g", "--port", "0", "--duration", "-1"])
    assert r.exit_code == 2 and r.output.startswith("error: --duration") and "listening" not in r.output
    busy = targets["shared"].wait_ready()
    r = runner.invoke(target_app, ["serve", "par2-20g", "--port", str(busy), "--duration", "0.1"])
    assert r.exit_code == 2 and r.output.startswith("error: cannot listen") and r.output.count("\n") == 1
    r = runner.invoke(target_app, ["run", "par2-20g", "--target", "nohost", "--out", str(tmp_path / "y")])
    assert r.exit_code == 2 and "HOST:PORT" in r.output
    r = runner.invoke(target_app, ["run", "par2-20g", "--target", f"{HOST}:{busy}", "--out", str(tmp_path / "z"),
                                   "--controller", "nope"])
    assert r.exit_code == 2 and "nope" in r.output and "pd" in r.output


def test_the_target_counts_everything_and_stops_cleanly_on_sigterm(targets):
    shared = targets["shared"]
    shared.wait_ready()
    assert shared.stop(signal.SIGTERM) == 143
    rep = shared.report()
    assert rep["result"] == "stopped" and "SIGTERM" in rep["cause"]
    link, c = rep["link"], rep["counters"]
    sent = SENT.get("flood")
    if sent:
        mal = link["malformed"]
        for kind in ("truncated", "bad_crc", "bad_version", "nonfinite"):
            assert mal.get(kind, 0) >= 0.95 * sent[kind], (kind, mal, sent)
        # replays of an old valid COMMAND: duplicates while in the window, too old after
        assert link["duplicate"] + link["too_old"] >= 0.95 * sent["replayed"] and link["too_old"] > 0
        assert link["malformed_total"] >= 0.95 * (sent["random"] + sent["truncated"] + sent["bad_crc"]
                                                  + sent["bad_version"] + sent["nonfinite"])
        assert link["received"] >= 0.95 * sum(sent.values())
        assert c["commands_applied"] > 0.5 * sent["valid"]
    if SENT.get("watchdog"):
        assert link["watchdog_expiries"] >= 1 and c["zero_torque_periods"] > 0
    assert c["sessions"] >= len([k for k in ("flood", "watchdog", "run") if k in SENT])
    assert rep["address"].startswith("127.0.0.1:")
