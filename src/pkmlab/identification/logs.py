"""A robot's log as identification reads it: the time t, the measured joint angles q and the motor torques.

Two sources (``read_log``):

* a **pkmlab run folder** (``pkmlab run --out DIR``): one ``signals-<controller>.parquet`` per
  controller, and the scenario that made it (its ``manifest.json``'s ``scenario_toml``, which the caller
  reads with ``report.rundir`` and passes: ``read_log(scenario_of=...)``). One controller's log
  is identified: the only one, or the one ``controller`` names (a folder with several and no choice is
  refused with the list: each controller's run is a different experiment, and a user picks one as
  they would pick a log file). Its columns are pkmlab's own (``DEFAULT_COLUMNS``), in SI units.
* a **log file**, Parquet (``.parquet``) or CSV (a header row, then one row per control period, comma
  separated), its columns named by ``columns`` (``parse_columns``: ``time=t,q=q_meas_*,tau=tau_applied_*``
  by default). A pattern with ``*`` takes every column it matches with a number in place of the ``*``,
  in the order of the numbers, which must be 1..n (``q_meas_1 .. q_meas_4``); an explicit list is
  separated by ``;`` (``q=enc_a;enc_b;enc_c``). Units: the time in s or ms, the angles in rad or deg,
  the torques in N.m or mN.m (``angle_unit``, ``torque_unit``, ``time_unit``), converted to SI here.

``check_robot`` then refuses a log that does not belong to the robot: another joint count, angles
outside the robot's joint limits or whose forward kinematics fails (another geometry, or another
zero), angles beyond a turn read as radians (degrees?), torques above the drives' limit (mN.m?).
``data``'s refusals (NaN rows, time not increasing or not uniform, too short) run here too, before
any work. Every refusal is one ``IdentificationError`` line.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .data import _check_log
from .regressor import IdentificationError, regressor_terms

DEFAULT_COLUMNS = {"time": "t", "q": "q_meas_*", "tau": "tau_applied_*"}
"""The column mapping of pkmlab's own logs: the encoders' angles [rad] and the drives' torques [N m]
(``tau_cmd_*`` are the commands, before the drives' delay and current loop)."""
ANGLE_UNITS = {"rad": 1.0, "deg": math.pi / 180.0}
TORQUE_UNITS = {"N.m": 1.0, "mN.m": 1e-3}
TIME_UNITS = {"s": 1.0, "ms": 1e-3}
ROLES = ("time", "q", "tau")


@dataclass(frozen=True)
class RobotLog:
    """A log in SI units: t (N,) [s], q (N, n) [rad], tau (N, n) [N m]; ``source`` (the path as given),
    ``kind`` ("run" or "file"), ``columns`` (role -> the column names read), ``controller`` (a run
    folder's), ``scenario_toml`` (a run folder's scenario, else None), ``meta`` (the Parquet file's
    pkmlab metadata, e.g. its signals decimation)."""

    t: np.ndarray
    q: np.ndarray
    tau: np.ndarray
    source: str
    kind: str
    columns: dict
    controller: str | None = None
    scenario_toml: str | None = None
    meta: dict = field(default_factory=dict)

    @property
    def n_joints(self) -> int:
        return self.q.shape[1]

    @property
    def rate_hz(self) -> float:
        return 1.0 / float(np.median(np.diff(self.t)))


def parse_columns(text: str | None) -> dict:
    """``time=...,q=...,tau=...`` (any of them; the others keep ``DEFAULT_COLUMNS``) as a mapping."""
    out = dict(DEFAULT_COLUMNS)
    if text is None or not text.strip():
        return out
    for part in text.split(","):
        role, eq, pattern = part.partition("=")
        role, pattern = role.strip(), pattern.strip()
        if not eq or role not in ROLES or not pattern:
            raise IdentificationError(f"--columns: expected ROLE=COLUMNS with ROLE one of {', '.join(ROLES)}, e.g. "
                                      f"time=t,q=q_meas_*,tau=tau_applied_*; got {part.strip()!r}")
        out[role] = pattern
    return out


def _matching(names: list[str], pattern: str, role: str, where: str) -> list[str]:
    """The columns a pattern names (module docstring), in order."""
    if "*" in pattern:
        rx = re.compile("^" + re.escape(pattern).replace(r"\*", r"(\d+)") + "$")
        found = sorted(((int(m.group(1)), nm) for nm in names if (m := rx.match(nm))), key=lambda p: p[0])
        if not found:
            raise IdentificationError(f"{where}: no column matches {role}={pattern} (its columns: "
                                      f"{_short(names)}); give the mapping with --columns")
        idx = [i for i, _ in found]
        if idx != list(range(1, len(idx) + 1)):
            raise IdentificationError(f"{where}: the {role} columns {', '.join(n for _, n in found)} are not numbered "
                                      f"1..{len(idx)}: a joint's column is missing or repeated")
        return [nm for _, nm in found]
    cols = [c.strip() for c in pattern.split(";") if c.strip()]
    missing = [c for c in cols if c not in names]
    if missing:
        raise IdentificationError(f"{where}: no column {missing[0]!r} ({role}); its columns: {_short(names)}")
    return cols


def _short(names, k: int = 8) -> str:
    return ", ".join(names[:k]) + (f", ... ({len(names)} in all)" if len(names) > k else "")


def _table(path: Path):
    """The pyarrow table of a Parquet or CSV file."""
    import pyarrow as pa
    import pyarrow.csv as pcsv
    import pyarrow.parquet as pq

    try:
        if path.suffix.lower() in (".parquet", ".pq"):
            return pq.read_table(path)
        if path.suffix.lower() in (".csv", ".txt"):
            return pcsv.read_csv(path)
    except (pa.ArrowException, OSError) as e:
        raise IdentificationError(f"{path}: cannot read it as {path.suffix.lower()[1:].upper()} "
                                  f"({str(e).splitlines()[0] if str(e) else type(e).__name__})") from None
    raise IdentificationError(f"{path}: expected a .parquet or .csv log (or a pkmlab run folder)")


def _arrays(table, mapping: dict, where: str):
    """(t, q, tau, columns used) of a table, as floats, in the table's units."""
    import pyarrow.types as pt

    names = list(table.column_names)
    t_col = _matching(names, mapping["time"], "time", where)
    if len(t_col) != 1:
        raise IdentificationError(f"{where}: time={mapping['time']} names {len(t_col)} columns; one expected")
    q_cols = _matching(names, mapping["q"], "q", where)
    tau_cols = _matching(names, mapping["tau"], "tau", where)
    if len(q_cols) != len(tau_cols):
        raise IdentificationError(f"{where}: {len(q_cols)} angle columns ({_short(q_cols)}) but {len(tau_cols)} "
                                  f"torque columns ({_short(tau_cols)}): one of each per motor")
    out = []
    for c in t_col + q_cols + tau_cols:
        col = table.column(c)
        if not (pt.is_floating(col.type) or pt.is_integer(col.type)):
            raise IdentificationError(f"{where}: column {c!r} is not numeric ({col.type}): a text cell in it?")
        out.append(col.to_numpy(zero_copy_only=False).astype(float))
    n = len(q_cols)
    a = np.column_stack(out) if out[0].size else np.zeros((0, 1 + 2 * n))
    return a[:, 0], a[:, 1:1 + n], a[:, 1 + n:], {"time": t_col, "q": q_cols, "tau": tau_cols}


def _unit(option: str, value: str, units: dict) -> float:
    if value not in units:
        raise IdentificationError(f"{option} must be one of {', '.join(units)}, got {value!r}")
    return units[value]


def read_file(path, columns: dict | None = None, *, angle_unit: str = "rad", torque_unit: str = "N.m",
              time_unit: str = "s") -> RobotLog:
    """A Parquet or CSV log (module docstring) in SI units."""
    path = Path(path)
    mapping = dict(DEFAULT_COLUMNS, **(columns or {}))
    ka = _unit("--angle-unit", angle_unit, ANGLE_UNITS)
    kt = _unit("--torque-unit", torque_unit, TORQUE_UNITS)
    ks = _unit("--time-unit", time_unit, TIME_UNITS)
    table = _table(path)
    t, q, tau, used = _arrays(table, mapping, str(path))
    meta = _pkmlab_meta(table)
    log = RobotLog(t * ks, q * ka, tau * kt, str(path), "file", used, meta.get("controller"), None, meta)
    return _checked(log)


def _pkmlab_meta(table) -> dict:
    raw = (table.schema.metadata or {}).get(b"pkmlab")
    try:
        return json.loads(raw) if raw else {}
    except (ValueError, UnicodeDecodeError):
        return {}


def _checked(log: RobotLog) -> RobotLog:
    """``data``'s refusals (NaN rows, time, shapes) before any work, the source named."""
    try:
        _check_log(log.t, log.q, log.tau, 2)
    except IdentificationError as e:
        raise IdentificationError(f"{log.source}: {e}") from None
    return log


def read_run(folder, controller: str | None = None, scenario_toml: str | None = None) -> RobotLog:
    """One controller's log of a pkmlab run folder (module docstring); ``scenario_toml``: its scenario (the
    caller reads the manifest: ``report.rundir`` is above identification)."""
    import pyarrow.parquet as pq

    folder = Path(folder)
    logs = {p.name[len("signals-"):-len(".parquet")]: p for p in sorted(folder.glob("signals-*.parquet"))}
    if not logs:
        raise IdentificationError(f"{folder}: the run folder holds no signals-<controller>.parquet: nothing to "
                                  "identify")
    if controller is None:
        if len(logs) > 1:
            raise IdentificationError(f"{folder} holds the logs of {len(logs)} controllers ({', '.join(logs)}): choose "
                                      "one with --controller")
        controller = next(iter(logs))
    elif controller not in logs:
        raise IdentificationError(f"{folder}: no log of controller {controller!r}; it holds {', '.join(logs)}")
    path = logs[controller]
    try:
        table = pq.read_table(path)
    except Exception as e:  # noqa: BLE001 - pyarrow's many error types: one line
        raise IdentificationError(f"{path}: cannot read it ({type(e).__name__}: {e})") from None
    t, q, tau, used = _arrays(table, DEFAULT_COLUMNS, str(path))
    log = RobotLog(t, q, tau, str(folder), "run", used, controller, scenario_toml or None, _pkmlab_meta(table))
    return _checked(log)


def read_log(source, *, controller: str | None = None, columns: dict | None = None, angle_unit: str = "rad",
             torque_unit: str = "N.m", time_unit: str = "s", scenario_of=None) -> RobotLog:
    """A run folder (``read_run``) or a log file (``read_file``); the mapping and units are for files only
    (a run folder's are pkmlab's own). ``scenario_of(folder) -> str``: a run folder's scenario (and the
    check that pkmlab wrote it: the command's ``rundir``), None: not read."""
    p = Path(source)
    if p.is_dir():
        toml = scenario_of(p) if scenario_of is not None else None  # first: refuses a folder pkmlab did not write
        changed = [o for o, v, d in (("--columns", columns, None), ("--angle-unit", angle_unit, "rad"),
                                     ("--torque-unit", torque_unit, "N.m"), ("--time-unit", time_unit, "s"))
                   if v not in (d, DEFAULT_COLUMNS)]
        if changed:
            raise IdentificationError(f"{source} is a pkmlab run folder (pkmlab's own columns, SI units): "
                                      f"{', '.join(changed)} is for a log file")
        return read_run(p, controller, toml)
    if not p.exists():
        raise IdentificationError(f"{source}: no such file or folder (a pkmlab run folder, or a .parquet/.csv log)")
    if controller is not None:
        raise IdentificationError(f"--controller chooses among a run folder's logs; {source} is a file")
    return read_file(p, columns, angle_unit=angle_unit, torque_unit=torque_unit, time_unit=time_unit)


def check_robot(robot, log: RobotLog, torque_limit=None, samples: int = 200) -> None:
    """Refuse a log that is not this robot's (module docstring): the joint count, the angles' turn
    (radians?), the joint limits, the forward kinematics of ``samples`` rows spread over the log, and
    torques above ``torque_limit`` [N m] by more than 5 % (units?)."""
    n = robot.n_joints
    name = getattr(robot, "name", type(robot).__name__)
    if log.n_joints != n:
        raise IdentificationError(f"{log.source}: the log has {log.n_joints} joints, the robot {name} has {n}: not "
                                  "this robot's log")
    span = float(np.max(np.abs(log.q)))
    if span > 2 * math.pi:
        raise IdentificationError(f"{log.source}: joint angles up to {span:.4g} rad (more than a turn): degrees? "
                                  "pass --angle-unit deg")
    lo, hi = robot.params.joint_limits
    tol = 1e-3  # [rad] the encoders' and the elastic arms' excursions past a limit the supervisor allows
    out = (log.q < lo - tol) | (log.q > hi + tol)
    if out.any():
        k, j = np.argwhere(out)[0]
        raise IdentificationError(f"{log.source}: joint {j + 1} at {math.degrees(log.q[k, j]):.4g} deg (row {k}) is "
                                  f"outside {name}'s joint limits [{math.degrees(lo):.4g}, {math.degrees(hi):.4g}] "
                                  "deg: "
                                  "another robot's log, another zero, or degrees read as radians")
    rows = np.unique(np.linspace(0, log.t.size - 1, min(samples, log.t.size)).astype(int))
    z = np.zeros((rows.size, n))
    try:
        regressor_terms(robot, log.q[rows], z, z)
    except IdentificationError as e:
        raise IdentificationError(f"{log.source}: the robot's geometry does not match the log ({e})") from None
    if torque_limit is not None:
        lim = float(np.min(np.asarray(torque_limit, dtype=float)))
        peak = float(np.max(np.abs(log.tau)))
        if peak > 1.05 * lim:
            raise IdentificationError(f"{log.source}: torques up to {peak:.4g} N.m, above the drives' limit {lim:.4g} "
                                      "N.m: other units (--torque-unit mN.m?) or another robot")


__all__ = ["DEFAULT_COLUMNS", "ANGLE_UNITS", "TORQUE_UNITS", "TIME_UNITS", "RobotLog", "parse_columns", "read_file",
           "read_run", "read_log", "check_robot"]
