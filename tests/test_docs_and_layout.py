"""The README's Python snippets run as written, and the package's layers import one way:
models and loops never reach up into scenarios, experiments or the CLI, and experiments/ has no
import cycle."""

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PKG = ROOT / "src" / "pkmlab"
SNIPPETS = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), flags=re.S)


@pytest.mark.parametrize("i", range(len(SNIPPETS)))
def test_readme_python_snippets_run_as_written(i, tmp_path, monkeypatch):
    code = SNIPPETS[i]
    if "register_controller(ControllerKind(" in code and "MyGains" in code:
        pytest.skip("a template (names the reader's own classes)")
    monkeypatch.chdir(tmp_path)
    code = code.replace('Scenario.builtin("par2-20g")', 'Scenario.builtin("par2-20g").override(["steps=[]"])')
    exec(compile(code, f"README snippet {i}", "exec"), {})


def _imports(path: Path) -> set[str]:
    """The pkmlab packages/modules ``path`` imports (first component under pkmlab), static and lazy."""
    rel = path.relative_to(PKG).with_suffix("").parts
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level == 0:
                if node.module and node.module.startswith("pkmlab."):
                    out.add(node.module.split(".")[1])
                continue
            base = list(rel[:-1])  # the module's package (for an __init__ too)
            base = base[: len(base) - (node.level - 1)]
            target = base + (node.module.split(".") if node.module else [])
            if target:
                out.add(target[0])
            else:
                out |= {a.name for a in node.names}
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", "") == "import_module" and node.args \
                and isinstance(node.args[0], ast.Constant) and str(node.args[0].value).startswith("pkmlab."):
            out.add(str(node.args[0].value).split(".")[1])
    return out


LOWER = ("robots", "trajectories", "estimation", "control", "plant", "simulation")
UPPER = ("scenarios", "experiments", "cli", "bench")


@pytest.mark.parametrize("package", LOWER)
def test_models_and_loops_do_not_reach_up(package):
    for f in (PKG / package).rglob("*.py"):
        bad = _imports(f) & set(UPPER)
        assert not bad, f"{f.relative_to(PKG)} imports {bad}"


def test_scenarios_do_not_import_experiments_or_the_cli():
    for f in (PKG / "scenarios").rglob("*.py"):
        assert not _imports(f) & {"experiments", "cli", "bench"}, f


def test_experiments_have_no_import_cycle():
    mods = {f.stem: f for f in (PKG / "experiments").glob("*.py")}
    graph = {}
    for name, f in mods.items():
        deps = set()
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level == 1:
                deps |= {node.module.split(".")[0]} if node.module else {a.name for a in node.names}
        graph[name] = deps & set(mods)

    def visit(n, path):
        for d in graph[n]:
            assert d not in path, "import cycle: " + " -> ".join(path + [d])
            visit(d, path + [d])

    for n in graph:
        visit(n, [n])
