"""Checks of configuration values, shared by every parameter and gains dataclass.

Each check raises :class:`pkmlab.errors.ConfigError` (a ValueError) with one message format,

    "<Owner>.<field>: expected <what was expected>, got <the value found>"

e.g. ``"Par2Params.arm_length: expected a finite value > 0 m, got -0.28"``, and returns the
value unchanged, so a ``__post_init__`` reads as a list of rules. Owners are passed as strings
or as the object itself (its class name is used). These run once, at construction: nothing
here is called from a control loop.

This module sits at the top of the package (not in ``robots/``) so that ``plant/``,
``estimation/``, ``control/`` and ``simulation/`` use it without importing the robot models.
"""

from __future__ import annotations

import math
import numbers

import numpy as np

from .errors import ConfigError

REFERENCE_RATE_RTOL = 1e-9
"""Relative tolerance on the reference's time step against the plant's control period (the
round-off of ``np.arange(0, T, Ts)`` is ~1e-12 relative for T of a few minutes at 0.1 ms)."""

REFERENCE_FIELDS = ("t", "x", "xd", "xdd", "q", "qd", "qdd")


def fmt(value) -> str:
    """A value as a message shows it: floats as repr (0.5, nan, inf, -inf), sequences element-wise."""
    if isinstance(value, (bool, np.bool_)):
        return repr(bool(value))
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        return repr(float(value))
    if isinstance(value, np.ndarray) and value.ndim <= 1 and value.size <= 8:
        value = tuple(value.tolist())
    if isinstance(value, (tuple, list)):
        inner = ", ".join(fmt(v) for v in value)
        return f"({inner},)" if len(value) == 1 else f"({inner})"
    return repr(value)


def _owner(owner) -> str:
    return owner if isinstance(owner, str) else type(owner).__name__


class Found(str):
    """What was found, already in words (``fail`` shows it as is, not as a value)."""


def fail(owner, name: str, expected: str, got) -> ConfigError:
    """The ConfigError of ``owner.name``: ``expected`` (text), ``got`` (a value, formatted by
    ``fmt``, or a ``Found`` text shown as is)."""
    found = got if isinstance(got, Found) else fmt(got)
    return ConfigError(f"{_owner(owner)}.{name}: expected {expected}, got {found}")


def _unit(unit: str) -> str:
    return f" {unit}" if unit else ""


def is_number(value) -> bool:
    """A real number (Python or NumPy), not a bool."""
    t = type(value)
    if t is float or t is int:  # the common case, without the ABC checks
        return True
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def check_finite(owner, name: str, value, unit: str = ""):
    """``value`` a finite real number."""
    if not (is_number(value) and math.isfinite(value)):
        raise fail(owner, name, f"a finite number{_unit(unit)}", value)
    return value


def check_positive(owner, name: str, value, unit: str = ""):
    """``value`` finite and > 0."""
    if not (is_number(value) and math.isfinite(value) and value > 0):
        raise fail(owner, name, f"a finite value > 0{_unit(unit)}", value)
    return value


def check_nonnegative(owner, name: str, value, unit: str = ""):
    """``value`` finite and >= 0."""
    if not (is_number(value) and math.isfinite(value) and value >= 0):
        raise fail(owner, name, f"a finite value >= 0{_unit(unit)}", value)
    return value


def check_in_range(owner, name: str, value, low: float, high: float, unit: str = ""):
    """``value`` finite and in the closed interval [low, high]."""
    if not (is_number(value) and math.isfinite(value) and low <= value <= high):
        raise fail(owner, name, f"a finite value in [{fmt(low)}, {fmt(high)}]{_unit(unit)}", value)
    return value


def check_int(owner, name: str, value, minimum: int):
    """``value`` an integer (Python or NumPy, not a bool, not a float) >= minimum."""
    if not (isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_)) and value >= minimum):
        raise fail(owner, name, f"an integer >= {minimum}", value)
    return value


def check_choice(owner, name: str, value, choices: tuple):
    """``value`` one of ``choices``."""
    if is_number(value):
        ok = any(is_number(c) and value == c for c in choices)
    else:
        ok = isinstance(value, str) and value in [c for c in choices if isinstance(c, str)]
    if not ok:
        raise fail(owner, name, "one of " + ", ".join(fmt(c) if is_number(c) else repr(c) for c in choices), value)
    return value


def check_sequence(owner, name: str, value, length: int | None = None, min_length: int = 0) -> tuple:
    """``value`` a tuple, list or 1-D array of ``length`` (or at least ``min_length``) values;
    returned as a tuple (the checks of the elements are the caller's)."""
    if isinstance(value, np.ndarray) and value.ndim == 1:
        value = tuple(value.tolist())
    if not isinstance(value, (tuple, list)):
        raise fail(owner, name, f"a sequence of {length if length is not None else 'numbers'}", value)
    if length is not None and len(value) != length:
        raise fail(owner, name, f"{length} values", value)
    if len(value) < min_length:
        raise fail(owner, name, f"at least {min_length} values", value)
    return tuple(value)


def check_values(owner, name: str, value, length: int | None = None, min_length: int = 0,
                 minimum: float | None = None, unit: str = "") -> tuple:
    """A sequence (see ``check_sequence``) of finite numbers, each >= ``minimum`` if given."""
    v = check_sequence(owner, name, value, length, min_length)
    for x in v:
        if not (is_number(x) and math.isfinite(x)) or (minimum is not None and not x >= minimum):
            what = "finite values" + (f" >= {fmt(minimum)}" if minimum is not None else "")
            raise fail(owner, name, what + _unit(unit), value)
    return v


def check_bounds(owner, name: str, value, minimum: float | None = None, maximum: float | None = None,
                 unit: str = "") -> tuple[float, float]:
    """``value`` = (low, high), both finite, low < high, and minimum <= low, high <= maximum if given.
    The message reads "expected (low, high) with low < high, got (1.0, 0.5)"."""
    v = check_sequence(owner, name, value, 2)
    lo, hi = v
    cond = "low < high"
    if minimum is not None:
        cond = f"{_bound(minimum)} <= " + cond
    if maximum is not None:
        cond = cond + f" <= {_bound(maximum)}"
    u = f" [{unit}]" if unit else ""
    if not all(is_number(x) and math.isfinite(x) for x in v):
        raise fail(owner, name, f"(low, high){u} finite with {cond}", value)
    if not (lo < hi and (minimum is None or lo >= minimum) and (maximum is None or hi <= maximum)):
        raise fail(owner, name, f"(low, high){u} with {cond}", value)
    return lo, hi


def _bound(v) -> str:
    return {math.pi: "pi", -math.pi: "-pi"}.get(v, fmt(v))


def check_fields(obj, positive=(), nonnegative=(), finite=(), units: dict | None = None) -> None:
    """Apply check_positive / check_nonnegative / check_finite to the named fields of ``obj``."""
    units = units or {}
    for name in positive:
        check_positive(obj, name, getattr(obj, name), units.get(name, ""))
    for name in nonnegative:
        check_nonnegative(obj, name, getattr(obj, name), units.get(name, ""))
    for name in finite:
        check_finite(obj, name, getattr(obj, name), units.get(name, ""))


def check_period(owner, Ts, name: str = "Ts"):
    """A sampling period: finite and > 0 [s]."""
    return check_positive(owner, name, Ts, "s")


def check_reference(reference, Ts: float, n_joints: int | None = None) -> None:
    """A Reference fit to play on a plant of control period ``Ts``: at least one sample; every
    field (t, x, xd, xdd, q, qd, qdd) with one row per sample and finite; the time step
    np.diff(reference.t) equal to Ts within a relative REFERENCE_RATE_RTOL at every sample; and,
    if given, n_joints joint columns. A one-off vectorised check, run before a loop starts."""
    t = np.asarray(reference.t)
    N = t.shape[0] if t.ndim == 1 else -1
    if N < 1:
        raise fail("reference", "t", "a 1-D array of at least one sample time [s]", Found(f"shape {t.shape}"))
    for f in REFERENCE_FIELDS:
        a = np.asarray(getattr(reference, f))
        if a.shape[:1] != (N,) or a.ndim != (1 if f == "t" else 2):
            raise fail("reference", f, f"{'a 1-D array' if f == 't' else 'an array'} of {N} rows "
                       f"(one per sample of reference.t)", Found(f"shape {a.shape}"))
        bad = ~np.isfinite(a)
        if bad.any():
            k = int(np.argwhere(bad)[0][0])
            raise fail("reference", f, f"finite values (first non-finite at sample {k}, t = {fmt(t[k])} s)",
                       a[k])
    if n_joints is not None and np.asarray(reference.q).shape[1] != n_joints:
        raise fail("reference", "q", f"{n_joints} joint columns (the plant's joints)",
                   Found(f"{np.asarray(reference.q).shape[1]} columns"))
    if N > 1:
        dt = np.diff(t)
        off = np.abs(dt - Ts) > REFERENCE_RATE_RTOL * Ts
        if off.any():
            k = int(np.argmax(off))
            raise fail("reference", "t", f"a uniform time step equal to the plant's control period Ts = "
                       f"{fmt(Ts)} s (within a relative {REFERENCE_RATE_RTOL:g})",
                       Found(f"a time step np.diff(reference.t) of {dt[k]:.10g} s at sample {k} "
                             f"(range {dt.min():.10g} .. {dt.max():.10g} s)"))


def cos_range(low: float, high: float) -> tuple[float, float]:
    """(min, max) of cos q over q in [low, high] (exact at the multiples of pi inside)."""
    if high - low >= 2.0 * math.pi:
        return -1.0, 1.0
    vals = [math.cos(low), math.cos(high)]
    for k in range(math.ceil(low / math.pi), math.floor(high / math.pi) + 1):
        vals.append(1.0 if k % 2 == 0 else -1.0)
    return min(vals), max(vals)
