"""No stale numbers in the README (issue 15, item 6): its measured figures are generated blocks
rendered from the committed snapshots in docs/measured/ (pkmlab.report.measured), the snapshot
agrees with a fresh run where that is cheap, and the measured sections hold no hand-written
measurement outside the blocks."""

import json
import math
import re
from pathlib import Path

import pytest

from pkmlab.report import measured as M

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text()
SNAP = M.load_snapshot(ROOT / "docs" / "measured")


# -- (a) the blocks are the rendering of the committed snapshot ---------------------------------------

def test_every_block_is_the_rendering_of_the_committed_snapshot():
    assert M.update_text(README, SNAP) == README, "stale or hand-edited block: run python -m pkmlab.report.measured"


def test_every_renderer_has_its_block_once():
    names = [n for n, _ in M.blocks(README)]
    assert sorted(names) == sorted(M.RENDERERS), names


def test_a_hand_edited_block_is_caught():
    name, body = next((n, b) for n, b in M.blocks(README) if n == "prediction")
    edited = README.replace(body, body.replace("| 1.69 |", "| 1.70 |", 1) if "| 1.69 |" in body else body + "x", 1)
    assert edited != README and M.update_text(edited, SNAP) != edited


def test_the_snapshots_say_where_and_when_they_were_measured():
    for key in ("reproduce", "bench"):
        st = SNAP[key]["stamp"]
        assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", st["date_utc"]), st
        assert st["commit"] and not st["commit"].endswith("+dirty"), f"{key}: measured on uncommitted code: {st}"
        assert st["cpus"] >= 1


def test_the_snapshots_tables_are_those_of_its_scenarios():
    """measured.collect over the stored scenarios' metrics gives the stored prediction table, comparisons
    and counts (prediction.py's): no hand edit of the JSON, and collect keeps what it is given."""
    rp = SNAP["reproduce"]
    results = [{"name": n, "metrics": m, "seconds": rp["reproduce"]["seconds"][n]} for n, m in rp["scenarios"].items()]
    out = json.loads(json.dumps(M.collect(results, rp["reproduce"]["wall_s"], rp["reproduce"]["kernels_cached_at_start"])))
    assert out.keys() == rp.keys() and out["stamp"].keys() == rp["stamp"].keys()
    assert out["reproduce"] == rp["reproduce"]
    assert _same(out["scenarios"], rp["scenarios"], rel=0.0)
    assert _same(out["prediction"], rp["prediction"], rel=0.0)
    assert out["prediction"]["summary"]["predicted_rows"] == 14  # 28 rows, 14 training rows (issue 17)


# -- (b) the snapshot against a fresh run --------------------------------------------------------------

def _same(a, b, rel=1e-9, path="") -> bool:
    if isinstance(a, dict) and isinstance(b, dict):
        assert a.keys() == b.keys(), f"{path}: keys {sorted(set(a) ^ set(b))}"
        return all(_same(a[k], b[k], rel, f"{path}.{k}") for k in a)
    if isinstance(a, list) and isinstance(b, list):
        assert len(a) == len(b), path
        return all(_same(x, y, rel, f"{path}[{i}]") for i, (x, y) in enumerate(zip(a, b)))
    if isinstance(a, float) or isinstance(b, float):
        if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
            if math.isnan(a) and math.isnan(b):
                return True
            assert math.isclose(a, b, rel_tol=rel, abs_tol=1e-12), f"{path}: fresh {a!r}, snapshot {b!r}"
            return True
    assert a == b, f"{path}: fresh {a!r}, snapshot {b!r}"
    return True


def _scenario(name: str):
    from pkmlab.studies.pipeline import RIGID_SUFFIX, rigid_twin
    from pkmlab.scenarios import Scenario

    if name.endswith(RIGID_SUFFIX):
        return rigid_twin(Scenario.builtin(name[: -len(RIGID_SUFFIX)]))
    return Scenario.builtin(name)


FRESH = tuple(SNAP["reproduce"]["scenarios"])
"""Every scenario of the snapshot (reproduce's: the built-in ones and the paper's on the rigid robot),
rerun without writing figures: a few seconds each warm. Deterministic seeds: the same code gives the
same figures to the last bit, so a tolerance of 1e-9 only absorbs a different summation order."""


@pytest.mark.slow(reason="about 20 s on the 2-core machine")
@pytest.mark.parametrize("name", FRESH)
def test_the_snapshot_is_a_fresh_run_of(name):
    from pkmlab.studies import pipeline as P
    from pkmlab.report.writer import metrics_document

    doc = metrics_document(P.run(_scenario(name)), {})
    fresh = json.loads(json.dumps({k: v for k, v in doc.items() if k not in M._DROP}))
    _same(fresh, SNAP["reproduce"]["scenarios"][name], path=name)


def test_every_built_in_scenario_is_in_the_snapshot():
    from pkmlab.scenarios import builtin_names

    assert set(builtin_names()) <= set(FRESH)


# -- (c) no hand-written measurement in the measured sections ----------------------------------------

SCANNED = ("## Quick start", "## The safety supervisor and faults", "## Real time", "## Results measured",
           "### Sweeps", "### Gain tuning", "### Benchmarks")
"""The README sections whose measured figures must all be generated (the model and parameter sections,
"What is modelled and what was chosen", give chosen values: inputs, checked by the tests that pin them)."""

UNIT = (r"(?:x|\s?%|\s(?:s|ms|us|µs|ns|min|h|mm|um|m|deg|rad|rad/s|m/s|G|g|kg|N\.m(?:\.s/rad)?|N/m|Hz|kHz|dB|"
        r"runs/s|steps/s))")
MEASUREMENT = re.compile(r"(?<![\w.^/\[-])-?\d+(?:\.\d+)?(?:-\d+(?:\.\d+)?)?" + UNIT + r"(?![\w/^])")

INPUTS = {
    "10 kHz", "2 kHz",            # the paper's control rates
    "6 dB", "30 deg",             # the margins the gains must keep
    "20 G", "30 G", "100 G",      # the paper's scenarios
    "0.4 kg",                     # tuning's payloads 0, 0.2 and 0.4 kg
    "24 h",                       # sweep's and tune's time limit (above it, --yes)
    "30 s",                       # target run's default --connect-timeout
}
"""Numbers with a unit in the scanned sections that are inputs (chosen values), not measurements."""


def _sections(text: str) -> dict:
    out = {}
    lines = text.splitlines()
    for head in SCANNED:
        level = head.split()[0]
        i = next(k for k, line in enumerate(lines) if line.startswith(head))
        j = next((k for k in range(i + 1, len(lines)) if re.match(r"#{1,%d} " % len(level), lines[k])), len(lines))
        out[head] = "\n".join(lines[i:j])
    return out


def hand_written_measurements(text: str) -> list[tuple[str, str]]:
    """(section, number with unit) outside generated blocks, code blocks and inline code, not in INPUTS."""
    found = []
    for head, body in _sections(text).items():
        body = M.BLOCK.sub("", body)
        body = re.sub(r"```.*?```", "", body, flags=re.S)
        body = re.sub(r"`[^`\n]*`", "", body)
        found += [(head, m[0]) for m in MEASUREMENT.finditer(body) if m[0] not in INPUTS]
    return found


def test_the_measured_sections_hold_no_hand_written_measurement():
    assert hand_written_measurements(README) == []


def test_the_scan_finds_a_planted_measurement_and_spares_blocks_code_and_inputs():
    planted = README.replace("## Results measured: Tables III-V predicted\n",
                             "## Results measured: Tables III-V predicted\n\nIt took 57 s, 6.4 runs/s, 1.5-3.7x, 83 %, "
                             "0.17 us each.\n", 1)
    found = [m for _, m in hand_written_measurements(planted)]
    assert found == ["57 s", "6.4 runs/s", "1.5-3.7x", "83 %", "0.17 us"], found
    spared = README.replace("## Results measured: Tables III-V predicted\n",
                            "## Results measured: Tables III-V predicted\n\nat 10 kHz, `took 57 s`, "
                            "<!-- measured:velocity -->took 57 s<!-- /measured -->\n```sh\nabout 80 s\n```\n", 1)
    assert hand_written_measurements(spared) == []


def test_the_comparison_catches_a_changed_figure():
    snap = SNAP["reproduce"]["scenarios"]["delta-adept"]
    changed = json.loads(json.dumps(snap))
    changed["controllers"]["pd"]["rmse_mm"] *= 1 + 1e-6
    assert _same(snap, json.loads(json.dumps(snap)))
    with pytest.raises(AssertionError, match="rmse_mm"):
        _same(changed, snap)


def test_the_update_command_checks_and_rewrites_a_stale_readme(tmp_path, capsys):
    stale = tmp_path / "README.md"
    body = next(b for n, b in M.blocks(README) if n == "faults")
    stale.write_text(README.replace(body, "\n\n| hand-written | 1.0 mm |\n\n", 1))
    snaps = ["--snapshots", str(ROOT / "docs" / "measured")]  # the clone's (pkmlab may be installed elsewhere)
    assert M.main(["--check", "--readme", str(stale), *snaps]) == 1
    assert M.main(["--readme", str(stale), *snaps]) == 0
    assert stale.read_text() == README
    assert M.main(["--check", "--readme", str(stale), *snaps]) == 0


def test_the_modelled_sections_modes_are_the_models():
    """"What is modelled" quotes the calibrated robots' first modes (motors locked), as reproduce's report
    gives them (prediction.modes_figures): computed here from the model, not copied."""
    from pkmlab.studies.pipeline import build
    from pkmlab.analysis.prediction import MODE_SCENARIOS
    from pkmlab.plant.modes import first_mode_range
    from pkmlab.scenarios import Scenario

    text = " ".join(README.split())
    modes = {}
    for name, sc in MODE_SCENARIOS.items():
        b = build(Scenario.builtin(sc))
        robot = b.true_robot.with_params(payload_mass=0.0)
        tr = b.resolved.plant_params.resolve(robot)
        modes[name] = (tr.first_mode_hz, first_mode_range(robot, tr, motors="locked"))
    f, rng = modes["R4"]
    assert f"f_1 = {f:.1f} Hz at the reference pose ({rng['min_hz']:.1f}-{rng['max_hz']:.1f} Hz over the workspace)" in text
    assert f"f_1 = {modes['PAR2'][0]:.1f} Hz from the chosen parts (motors locked)" in text
