"""The virtual target over UDP (127.0.0.1 only): a target process (`python -m pkmlab.realtime.cli
serve`) and clients exchanging packets with it.

- a flood of garbage interleaved with valid COMMANDs: the target keeps serving STATEs and applying
  the valid commands, and counts the garbage by reason;
- a controller that stops sending: the target stops applying torque within its watchdog, by itself;
- a killed target (SIGKILL): the controller side's ControlLoop e-stops on its watchdog and the
  run folder is written with the cause;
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
from typer.testing import CliRunner

from pkmlab._process import die_with_parent
from pkmlab.realtime import protocol as P
from pkmlab.realtime.cli import target_app

WATCHDOG_S = 0.05
HOST = "127.0.0.1"


class TargetProcess:
    """`pkmlab target serve par2-20g --port 0` in a child process that dies with this one."""

    def __init__(self, folder, name):
        self.counters = folder / f"{name}-counters.json"
        self.err = open(folder / f"{name}-stderr.txt", "w")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "pkmlab.realtime.cli", "serve", "par2-20g", "--port", "0", "--watchdog-ms",
             str(WATCHDOG_S * 1e3), "--counters", str(self.counters)],
            stdout=subprocess.PIPE, stderr=self.err, text=True, preexec_fn=functools.partial(die_with_parent, os.getpid()))
        self.port = None

    def wait_ready(self, timeout=90.0):
        if self.port is None:
            r, _, _ = select.select([self.proc.stdout], [], [], timeout)
            line = self.proc.stdout.readline() if r else ""
            assert "udp://127.0.0.1:" in line, f"the target did not start: {line!r}"
            self.port = int(line.split("udp://127.0.0.1:")[1].split()[0])
        return self.port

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


class Client:
    """A raw protocol client (no ControlLoop): HELLO, COMMANDs, and the STATEs it gets back."""

    def __init__(self, port):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.connect((HOST, port))
        self.sock.setblocking(False)
        self.seq = 0
        self.states = []  # (arrival time, message)

    def send(self, data):
        self.sock.send(data)

    def next_seq(self):
        self.seq += 1
        return self.seq

    def hello(self):
        self.send(P.encode_hello(self.next_seq(), 0, time.monotonic(), 2))

    def command(self, tau):
        data = P.encode_command(self.next_seq(), self.states[-1][1].seq if self.states else 0, time.monotonic(), tau)
        self.send(data)
        return data

    def drain(self):
        while True:
            try:
                data = self.sock.recv(4096)
            except BlockingIOError:
                return
            code, m = P.decode(data)
            assert code == P.OK, P.CODE_NAMES[code]
            if m.type == P.STATE:
                self.states.append((time.monotonic(), m))

    def connect(self, timeout=5.0):
        t_end = time.monotonic() + timeout
        while not self.states:
            assert time.monotonic() < t_end, "no STATE from the target"
            self.hello()
            time.sleep(0.02)
            self.drain()
        return self.states[-1][1]

    def close(self):
        self.send(P.encode_bye(self.next_seq(), 0, time.monotonic()))
        self.sock.close()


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


def test_a_flood_of_garbage_does_not_stop_the_target_serving_valid_packets(targets):
    c = Client(targets["shared"].wait_ready())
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
        while time.monotonic() - t0 < 0.6:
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
    c = Client(targets["shared"].wait_ready())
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


def test_a_killed_target_makes_the_controller_e_stop_and_write_its_run_folder(targets, tmp_path):
    from pkmlab.realtime.target import run_against_target

    victim = targets["victim"]
    port = victim.wait_ready()
    killed = {}

    def progress(name, k, N):
        if k > 0 and not killed:  # the loop runs (its progress comes every 0.5 s): kill the target
            victim.proc.kill()
            killed["k"] = k

    out = tmp_path / "run"
    # the supervisor's stale-encoder check off: the loop's own watchdog is what notices (with it on,
    # the stale encoder would stop the run a few periods earlier, as it should)
    res = run_against_target("par2-20g", f"{HOST}:{port}", out, controller="pd", watchdog_s=WATCHDOG_S,
                             overrun_policy="continue", progress=progress, sets=["supervisor.stale_samples=0"])
    victim.proc.wait(5)
    assert killed
    assert res["code"] == "incomplete"
    r = res["runs"]["pd"]
    assert r["estop"] is not None and "watchdog" in r["estop"]["cause"], r["estop"]
    assert "no valid packet from the target" in r["result"] and "udp://127.0.0.1" in r["result"]
    assert r["estop"]["time_s"] >= killed["k"] * 5e-4 - 1e-9
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["result"] == "incomplete"
    assert metrics["estop"]["pd"]["cause"] == r["estop"]["cause"]
    assert "no valid packet from the target" in metrics["estop"]["pd"]["link"]
    assert metrics["controllers"]["pd"]["finished"] is False
    rt = metrics["realtime"]["controllers"]["pd"]
    assert rt["timing"]["periods_run"] > killed["k"] and rt["link"]["accepted"] > 0
    assert rt["timing"]["stale_samples"] >= WATCHDOG_S / 5e-4
    report = (out / "report.md").read_text()
    assert "emergency stop" in report and "no valid packet from the target" in report
    assert (out / "manifest.json").is_file() and (out / "figures" / "exec_time_pd.png").is_file()
    assert (out / "signals-pd.parquet").is_file()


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
    assert r.exit_code == 2 and "error:" in r.output
    busy = targets["shared"].wait_ready()
    r = runner.invoke(target_app, ["serve", "par2-20g", "--port", str(busy), "--duration", "0.1"])
    assert r.exit_code == 2 and "cannot listen" in r.output
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind((HOST, 0))
    free = s.getsockname()[1]
    s.close()
    r = runner.invoke(target_app, ["run", "par2-20g", "--target", f"{HOST}:{free}", "--out", str(tmp_path / "x"),
                                   "--connect-timeout", "0.3", "--no-realtime"])
    assert r.exit_code == 2 and "no answer from a target" in r.output and not (tmp_path / "x").exists()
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
