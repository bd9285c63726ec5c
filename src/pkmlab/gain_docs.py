"""The fields of a gains dataclass as `pkmlab list --blocks --gains` shows them: name, unit, default, doc.

The gains are frozen dataclasses whose fields are documented where they are declared: a docstring
right after the field (``kp: float = 2500.0``, then on the next line a string ``[N.m/rad] ...``), or a comment on its line
(``inertia: float = 0.25  # [kg m^2] ...``, as plug-ins may write). The unit is the first ``[...]`` of
that text without a comma (``[a_1, b_1]`` names a pair, it is no unit); failing it, the ``units=dict(...)`` that ``__post_init__`` passes to ``check_fields``. Read
from the class's source (``inspect``/``ast``); a class without source (built dynamically) gets its
names and defaults only. Nothing here imports the controllers: give it the class.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import re
import textwrap

_UNIT = re.compile(r"\[([^\[\]]+)\]")


def _source_notes(cls) -> tuple[dict[str, str], dict[str, str]]:
    """({field: its docstring or line comment}, {field: unit from __post_init__'s units=dict(...)})."""
    try:
        lines, _ = inspect.getsourcelines(cls)
    except (OSError, TypeError):
        return {}, {}
    src = textwrap.dedent("".join(lines))
    try:
        tree = ast.parse(src)
    except SyntaxError:
        return {}, {}
    body = next((n for n in tree.body if isinstance(n, ast.ClassDef)), None)
    if body is None:
        return {}, {}
    src_lines = src.splitlines()
    docs: dict[str, str] = {}
    units: dict[str, str] = {}
    stmts = body.body
    for i, node in enumerate(stmts):
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            name = node.target.id
            nxt = stmts[i + 1] if i + 1 < len(stmts) else None
            if isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant) and isinstance(nxt.value.value, str):
                docs[name] = " ".join(nxt.value.value.split())
            else:
                line = src_lines[node.end_lineno - 1] if node.end_lineno else ""
                if "#" in line:
                    docs[name] = line.split("#", 1)[1].strip()
        elif isinstance(node, ast.FunctionDef) and node.name == "__post_init__":
            for call in ast.walk(node):
                if not isinstance(call, ast.Call):
                    continue
                for kw in call.keywords:
                    if kw.arg == "units" and isinstance(kw.value, ast.Call) and not kw.value.args:
                        for k in kw.value.keywords:
                            if k.arg and isinstance(k.value, ast.Constant) and isinstance(k.value.value, str):
                                units.setdefault(k.arg, k.value.value)
                    elif kw.arg == "units" and isinstance(kw.value, ast.Dict):
                        for k, v in zip(kw.value.keys, kw.value.values):
                            if isinstance(k, ast.Constant) and isinstance(v, ast.Constant):
                                units.setdefault(str(k.value), str(v.value))
    return docs, units


def gain_fields(cls) -> list[dict]:
    """One dict per field of the gains dataclass ``cls``, in declaration order: ``name``, ``unit`` (""
    when none is written), ``default`` (the value of ``cls()``, which computes derived defaults; the
    declared default if ``cls()`` cannot be built), ``doc`` (its note, its leading ``[unit]`` removed; "")."""
    if not dataclasses.is_dataclass(cls):
        return []
    try:
        inst = cls()
    except Exception:  # noqa: BLE001 - a class whose defaults do not validate: show what is declared
        inst = None
    docs, units = _source_notes(cls)
    out = []
    for f in dataclasses.fields(cls):
        if inst is not None:
            default = getattr(inst, f.name)
        elif f.default is not dataclasses.MISSING:
            default = f.default
        elif f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
            default = f.default_factory()  # type: ignore[misc]
        else:
            default = None
        doc = docs.get(f.name, "")
        m = next((m for m in _UNIT.finditer(doc) if "," not in m[1]), None)  # not a "[a_1, b_1]" pair
        unit = m[1].strip() if m else units.get(f.name, "")
        if m and doc.startswith(m[0]):
            doc = doc[len(m[0]):].strip()
        out.append({"name": f.name, "unit": unit, "default": default, "doc": doc})
    return out


def format_default(v) -> str:
    """A default as TOML would read it: 2500.0 -> 2500, (0.2, 0.00015) -> [0.2, 0.00015], None -> (none)."""
    if v is None:
        return "(none)"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, (tuple, list)):
        return "[" + ", ".join(format_default(x) for x in v) + "]"
    return str(v)


__all__ = ["gain_fields", "format_default"]
