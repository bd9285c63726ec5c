"""The package's import graph (issue 16): no import circle anywhere, and no upward import.

Every ``import`` and ``from ... import`` of a pkmlab module counts, at module level or inside a
function (a lazy import hides a circle from the interpreter, not from the design). Data flows one
way: the models and the loops (robots, trajectories, estimation, control, plant, simulation) never
import what runs studies, analyses, reports, scenarios or commands."""

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "src" / "pkmlab"

LOWER = ("robots", "trajectories", "estimation", "control", "plant", "simulation")
"""The models and the loops."""
UPPER = ("studies", "analysis", "report", "experiments", "scenarios", "realtime", "cli", "bench", "exits")
"""What runs, analyses, writes and commands them."""
COMMANDS = ("cli", "realtime", "bench")
"""The command line, the real-time target and the benchmarks: nothing in studies, analysis or
report imports them."""


def modules(root: Path = PKG) -> dict[str, Path]:
    out = {}
    for p in root.rglob("*.py"):
        parts = list(p.relative_to(root.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = p
    return out


def imports_of(name: str, path: Path, mods: dict) -> set[str]:
    """The pkmlab modules ``name`` imports (a name imported from a package counts as that package's
    submodule when one of that name exists, else as the package)."""
    here = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names if a.name.split(".")[0] == "pkmlab"]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = ".".join(here[:len(here) - node.level + 1] + ([node.module] if node.module else []))
            elif (node.module or "").split(".")[0] == "pkmlab":
                base = node.module
            else:
                continue
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base for a in node.names]
        else:
            continue
        for t in targets:
            while t not in mods and "." in t:
                t = t.rsplit(".", 1)[0]
            if t in mods and t != name:
                out.add(t)
    return out


def graph(root: Path = PKG) -> dict[str, set[str]]:
    mods = modules(root)
    return {m: imports_of(m, p, mods) for m, p in mods.items()}


def cycles(g: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan), each sorted."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(g[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(g):
        if v not in index:
            visit(v)
    return out


def test_the_package_has_no_import_circle():
    assert cycles(graph()) == []


def test_models_and_loops_import_nothing_above_them():
    up = [(m, d) for m, ds in graph().items() if m.split(".")[1:2] and m.split(".")[1] in LOWER
          for d in ds if d.split(".")[1:2] and d.split(".")[1] in UPPER]
    assert up == []


def _package(m: str) -> str:
    return m.split(".")[1] if m.count(".") else ""


def test_studies_analyses_and_reports_do_not_import_the_commands():
    up = [(m, d) for m, ds in graph().items() if _package(m) in ("studies", "analysis", "report")
          for d in ds if _package(d) in COMMANDS]
    assert up == []


def test_nothing_imports_the_deprecated_experiments_package():
    """``pkmlab.experiments`` only forwards old import paths to the new homes (issue 16)."""
    users = sorted(m for m, ds in graph().items() if _package(m) != "experiments"
                   and any(_package(d) == "experiments" for d in ds))
    assert users == []


IDENTIFICATION_MAY_IMPORT = ("identification", "robots", "trajectories", "simulation", "plant", "estimation", "control")
"""Identification (issue 19) sits above the models and the loops and below everything that runs,
reports or commands: it may import those, nothing else; and none of them imports it."""


def test_identification_imports_only_the_models_and_the_loops():
    g = graph()
    up = sorted((m, d) for m, ds in g.items() if _package(m) == "identification" for d in ds
                if _package(d) and _package(d) not in IDENTIFICATION_MAY_IMPORT + ("errors", "validation"))
    assert up == []
    down = sorted((m, d) for m, ds in g.items() if _package(m) in LOWER for d in ds if _package(d) == "identification")
    assert down == []


def test_a_log_s_metrics_need_only_the_log():
    """``analysis.metrics`` is the log -> metrics step: it imports no study, analysis or report."""
    assert {d for d in graph()["pkmlab.analysis.metrics"] if _package(d) in UPPER} == set()


def test_the_checks_find_a_circle_and_an_upward_import(tmp_path):
    """The checks can fail: a planted circle (a <-> b, one side lazy, inside a function) and a planted
    upward import (a loop importing the CLI) are found."""
    root = tmp_path / "pkmlab"
    for sub in ("plant", "simulation"):
        (root / sub).mkdir(parents=True)
        (root / sub / "__init__.py").write_text("")
    (root / "__init__.py").write_text("")
    (root / "cli.py").write_text("")
    (root / "plant" / "a.py").write_text("from .b import x\n")
    (root / "plant" / "b.py").write_text("def f():\n    from . import a\n    return a\nx = 1\n")
    (root / "simulation" / "loop.py").write_text("def main():\n    from .. import cli\n")
    g = graph(root)
    assert cycles(g) == [["pkmlab.plant.a", "pkmlab.plant.b"]]
    assert "pkmlab.cli" in g["pkmlab.simulation.loop"]


@pytest.mark.parametrize("name", ["pkmlab.plant.elastic", "pkmlab.realtime.cli"])
def test_the_two_former_circles_are_gone(name):
    g = graph()
    assert not any(name in g[d] for d in g[name]), [d for d in g[name] if name in g[d]]
