"""What the command modules share: the progress bar, scenario loading with --config/--set/--gains, number lists, output files checked before any work."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from ..errors import ConfigError
from ..exits import err, fail as _fail, out


def _progress():
    # transient: an error line is not preceded by a half-drawn bar (the summary follows a finished run)
    return Progress(SpinnerColumn(), TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                    TimeElapsedColumn(), TextColumn("left"), TimeRemainingColumn(), console=err, transient=True)


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" if n == 1 else f"{n} {word}es" if word.endswith("s") else f"{n} {word}s"


def _scenario(name: str | None, config: Path | None, sets, legacy: dict, gains_file: Path | None,
              variant: str | None = None):
    from ..scenarios import Scenario, load

    if (name is None) == (config is None):
        raise ConfigError("give a scenario name (see `pkmlab list`) or --config FILE, not both" if name else
                          "give a scenario name (see `pkmlab list`) or --config FILE")
    sc = Scenario.from_toml(config) if config is not None else load(name)
    assignments = []
    if variant is not None:  # a named robot variant first: the user's --set may change it further
        from ..analysis.inference import variant_assignments

        assignments += variant_assignments(variant, sc.name)
    assignments += [f"{k}={v!r}" if isinstance(v, str) else f"{k}={_toml_value(v)}" for k, v in legacy.items() if v is not None]
    assignments += list(sets or ())
    extra = {}
    if gains_file is not None:
        from ..studies.tune import load_gains_file

        spec = load_gains_file(gains_file, sc)
        assignments += gains_assignments(sc, spec)
        extra["gains_file"] = {"path": spec["path"], "tuned_on": spec["scenario"], "controller": spec["controller"],
                               "file": spec["gains"]}
    sc = sc.override(assignments) if assignments else sc
    if gains_file is not None:
        extra["gains_file"]["used"] = {k: _gain_value(sc, k) for k in spec["gains"]}
    return sc, extra


def _gain_value(sc, key: str):
    """The value a scenario's controller runs for "<controller>.<field>[i]" (by name, else by kind)."""
    ctrl, _, rest = key.partition(".")
    field, _, idx = rest.partition("[")
    c = next((c for c in sc.controllers if c.name == ctrl), None) or next(c for c in sc.controllers if c.kind == ctrl)
    v = c.gains.get(field)
    return float(v[int(idx.rstrip("]"))]) if idx else float(v)


def _toml_value(v) -> str:
    if isinstance(v, float) and v != v:
        return "nan"
    if isinstance(v, float) and v in (float("inf"), float("-inf")):
        return "inf" if v > 0 else "-inf"
    return repr(v)


def gains_assignments(sc, spec: dict) -> list[str]:
    """A `pkmlab tune` file's gains as --set assignments: "<controller>.<field>[i]" applies to the
    scenario's controller of that name, else to every controller of that kind."""
    values: dict[tuple[str, str], object] = {}
    for key, value in spec["gains"].items():
        ctrl, _, rest = key.partition(".")
        field, _, idx = rest.partition("[")
        targets = [c for c in sc.controllers if c.name == ctrl] or [c for c in sc.controllers if c.kind == ctrl]
        for c in targets:
            if not idx:
                values[(c.name, field)] = float(value)
                continue
            cur = values.get((c.name, field))
            if cur is None:
                cur = c.gains.get(field)
                cur = [] if isinstance(cur, str) else list(cur or [])  # "auto": from the default, as left out
                if not cur:  # the dataclass default (the scenario leaves it out)
                    from ..scenarios import registry as R

                    cur = list(getattr(R.controller(_family(sc), c.kind).gains(), field))
            cur[int(idx.rstrip("]"))] = float(value)
            values[(c.name, field)] = cur
    return [f"controllers.{name}.gains.{field}={v!r}" for (name, field), v in values.items()]


def _family(sc) -> str:
    from ..scenarios import resolve

    return resolve(sc).family


def _floats_n(option: str, text: str | None, n: int) -> tuple[float, ...] | None:
    v = _floats(option, text)
    if v is not None and len(v) != n:
        _fail(ConfigError(f"{option} takes {n} comma-separated numbers, got {text!r}"))
    return None if v is None else tuple(v)


def _floats(option: str, text: str | None) -> list[float] | None:
    if text is None:
        return None
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        _fail(ValueError(f"{option} must be comma-separated numbers, e.g. 0,0.2,0.4; got {text!r}"))


def _check_out_file(path: Path, force: bool, option: str = "--out") -> None:
    """Refuse, before any work, an output file that cannot be written: a folder, an existing file
    without ``force``, a path under a file, a folder that is not writable (missing parent folders
    are created when it is written)."""
    if path.is_dir():
        raise ConfigError(f"{option} {path} is a folder; give a file name" +
                          (" (--force replaces a file, never a folder)" if force else ""))
    if (path.exists() or path.is_symlink()) and not force:
        raise ConfigError(f"{option} {path} exists; choose another file or pass --force to replace it")
    parent = Path(os.path.abspath(path)).parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise ConfigError(f"{option} {path}: {parent} is a file, not a folder; choose another file")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ConfigError(f"{option} {path}: the folder {parent} is not writable; choose another file")


def _write_json_file(path: Path, doc: dict, force: bool) -> None:
    """Write ``doc`` to ``path`` atomically (``_write_text_file``); non-finite numbers are written as null."""

    def clean(v):
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [clean(x) for x in v]
        return v

    _write_text_file(path, json.dumps(clean(doc), indent=2, default=lambda o: o.tolist() if hasattr(o, "tolist")
                                      else float(o)) + "\n", force)


def _write_text_file(path: Path, text: str, force: bool, option: str = "--out") -> None:
    """Write ``text`` to ``path`` atomically (a hidden temporary file beside it, then a rename): a reader
    never sees half a file (``_check_out_file`` first)."""
    import secrets

    _check_out_file(path, force, option)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}-{secrets.token_hex(4)}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)
    except OSError as e:
        raise ConfigError(f"{option} {path}: cannot write it ({e.strerror or e})") from None
    finally:
        if tmp.exists():
            tmp.unlink()


def _read_toml(path: Path, label: str) -> dict:
    """The TOML document in ``path``; a ConfigError naming ``label`` if it cannot be read or is not TOML."""
    import tomllib

    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"{label}: cannot read it ({e})") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{label}: not valid TOML: {e}") from None


def _num(v, fmt: str) -> str:
    """A number for the terminal; "-" for what a stopped run did not measure (None, NaN)."""
    return "-" if v is None or not math.isfinite(v) else format(v, fmt)


def _summary(r: dict) -> None:
    m = r["metrics"]
    for p in r.get("problems") or ():  # a figure or a report section that failed: the results are written
        err.print(f"warning: {m['scenario']}: {p['what']} not written ({escape(p['error'])}); the results are in "
                  "metrics.json and the signals", highlight=False)
    for name, c in m["controllers"].items():
        keys = [k for k in ("rmse_deg", "rmse_mm") if k in c]
        extra = ("stop [{:+.2f}, {:+.2f}] deg".format(*c["stop_point_errors_deg"]) if "stop_point_errors_deg" in c else "")
        e = c.get("estop")
        stop = ""
        if e:  # after an injected fault: the supervisor's job; without one: the run did not finish
            stop = (f"  {'E-STOP after the fault' if c.get('faults') else 'NOT FINISHED: E-STOP'} at {e['time_s']:.4f} s: "
                    f"{e['cause'].split(' at t = ')[0]}")
            if e.get("stopping_distance_mm") is not None:  # its own line: one torque figure per line
                stop += (f"\n  {'':<15} {'':<32} stopped within {e['stopping_distance_mm']:.2f} mm, peak |tau| "
                         f"during the stop {_num(e['peak_torque_during_stop_nm'], '.0f')} N.m")
        elif not c.get("finished", True):
            stop = f"  NOT FINISHED: {c['result']}"
        flags = ("  SATURATED" if c.get("saturated") else "") + stop
        for w in c.get("supervisor_warnings") or ():
            flags += f"  warning: {w}"
        out.print(
            f"  {m['scenario']:<15} {name:<32} {keys[0]}={_num(c[keys[0]], '.3f')}  peak |tau|="
            f"{_num(c['torque_peak_nm'], '.0f')} N.m  peak acc={_num(c['peak_acceleration_g'], '.2f')} G  {extra}{flags}",
            highlight=False,
        )
