"""Behaviours a mutation run of the suite showed unpinned (issue 15, item 11), each stated here from its
definition, with the expected answer computed in the test (not by calling the code under test twice):

  - the manifest's SHA-256 covers the whole of a file, not its first 4 KiB;
  - "within x1.5" of the prediction table has a lower bound (1 / 1.5) as well as an upper one;
  - the sub-step study flags a run shorter than its reference;
  - (a failed calibration run counts as above the target: tests/test_calibration.py).
"""

import hashlib
import math
from types import SimpleNamespace

import numpy as np
import pytest

from pkmlab.analysis import prediction as PR
from pkmlab.analysis import substeps as S
from pkmlab.report.rundir import module_records, verify_imports, verify_run_dir, write_manifest


# -- the manifest hashes whole files ------------------------------------------------------------------


def test_the_manifest_hash_covers_every_byte_of_a_large_file(tmp_path):
    d = tmp_path / "run"
    d.mkdir()
    rng = np.random.default_rng(7)
    data = bytearray(rng.integers(0, 256, 3 * 65536 + 123, dtype=np.uint8).tobytes())  # > 4 KiB, > 64 KiB
    (d / "signals-pd.parquet").write_bytes(bytes(data))
    m = write_manifest(d, scenario_toml="", seed=0, command=[], started=0, ended=0)
    assert m["files"]["signals-pd.parquet"] == hashlib.sha256(bytes(data)).hexdigest()
    for at in (4096 + 1, 65536 + 5, len(data) - 1):  # past the first 4 KiB, past the first block, the last byte
        changed = bytearray(data)
        changed[at] ^= 0x01
        (d / "signals-pd.parquet").write_bytes(bytes(changed))
        assert verify_run_dir(d) == ["tampered: signals-pd.parquet"], at
    (d / "signals-pd.parquet").write_bytes(bytes(data))
    assert verify_run_dir(d) == []
    with open(d / "signals-pd.parquet", "ab") as f:  # one byte appended
        f.write(b"\0")
    assert verify_run_dir(d) == ["tampered: signals-pd.parquet"]


def test_an_imported_module_is_hashed_whole(tmp_path):
    """The user module's record (issue 15, item 7) too: a change after its first 4 KiB is a change."""
    import sys

    mod = tmp_path / "big_user_module_gap.py"
    text = "X = 1\n" + "# padding\n" * 1000 + "Y = 2\n"  # ~10 KiB; Y's line is past 4 KiB
    assert len(text.encode()) > 8192
    mod.write_text(text)
    sys.modules["big_user_module_gap"] = SimpleNamespace(__file__=str(mod))
    try:
        recs = module_records([SimpleNamespace(name="s", imports=["big_user_module_gap"], folder=tmp_path)])
    finally:
        del sys.modules["big_user_module_gap"]
    assert recs[0]["sha256"] == hashlib.sha256(text.encode()).hexdigest()
    man = {"imports": recs}
    assert verify_imports(man) == []
    mod.write_text(text.replace("Y = 2", "Y = 3"))
    problems = verify_imports(man)
    assert len(problems) == 1 and problems[0].startswith("tampered: import big_user_module_gap")


# -- "within x1.5" has two sides ----------------------------------------------------------------------


def _scaled(scale: float) -> dict:
    """Metrics in our layout: the paper's values times ``scale`` (every ratio ours / paper's = scale)."""
    m = PR._paper_as_metrics(PR.paper_results())
    return {sc: {c: {k: ([scale * x for x in v] if isinstance(v, list) else scale * v)
                     for k, v in d.items() if isinstance(v, (list, float, int))} for c, d in ctrls.items()}
            for sc, ctrls in m.items()}


@pytest.mark.parametrize("scale, within", [
    (1.0, True), (1.49, True), (1.51, False), (3.0, False),
    (1 / 1.49, True),   # 0.671: above 1/1.5 = 0.667
    (1 / 1.51, False),  # 0.662: below it, as far off as 1.51 is above
    (0.5, False), (0.1, False), (1e-6, False),
])
def test_within_the_goal_means_between_one_over_1_5_and_1_5(scale, within):
    rows = PR.prediction_rows(_scaled(scale), _scaled(1.0))
    n_pred = sum(1 for r in rows if not r["calibrated"])
    assert n_pred == 14  # 28 rows, 14 of them training rows (issue 17: Table IV, Table III's PD)
    s = PR.summary(rows, PR.comparisons(_scaled(scale), _scaled(1.0)))
    assert s["elastic_within"] == (n_pred if within else 0), scale
    assert s["rigid_within"] == n_pred  # ratio 1 exactly
    md = PR.markdown(rows, [])
    bold = f"**{scale:.3g}**"
    assert (bold in md) is (not within), (scale, bold)


# -- the sub-step study flags a run shorter than its reference ----------------------------------------


def _log(n: int, offset: float = 0.0):
    """A stand-in closed-loop log: n rows of every signal the study reads, a ramp over [0, 1] (range 1)."""
    t = np.linspace(0.0, 1.0, 1000)[:n]
    cols = {name: np.stack([t + offset, 2 * t + offset], axis=1) for name in S.SIGNALS}
    return SimpleNamespace(n_steps=n, **cols)


def test_deviation_is_relative_to_the_reference_range():
    ref = _log(1000)
    d = S._deviation(_log(1000, offset=2e-6), ref)
    # |offset| / max column range of the reference: 2e-6 / 2 (the 2t column spans 2)
    assert set(d) == set(S.SIGNALS) and all(v == pytest.approx(1e-6) for v in d.values())
    assert S._deviation(_log(1000), ref) == {name: 0.0 for name in S.SIGNALS}


@pytest.mark.parametrize("n", [999, 500, 1])
def test_a_run_shorter_than_its_reference_is_flagged(n):
    """The same values on the rows both have, but the run stopped early: it is not accurate."""
    d = S._deviation(_log(n), _log(1000))
    assert max(d.values()) == math.inf
    assert S._deviation(_log(1000), _log(n))["n_steps"] == math.inf  # nor a reference that stopped early


def test_accuracy_and_choose_reject_a_setting_whose_run_stopped_early(monkeypatch):
    from pkmlab.studies import pipeline

    def closed_loop(b, rc):  # the 1-sub-step run stops at row 600, the others run to the end
        return _log(600 if b.scenario.plant.substeps == 1 else 1000)

    monkeypatch.setattr(pipeline, "closed_loop", closed_loop)
    from pkmlab.scenarios import Scenario

    sc = Scenario.builtin("par2-20g").override(["trajectory.cycles=1", "steps=[]"])
    r = S.accuracy(sc, substeps=1, controllers=("pd",))
    assert r["worst"] == math.inf and r["controllers"]["pd"]["deviation"]["n_steps"] == math.inf
    c = S.choose(sc, candidates=(1, 2), controllers=("pd",))
    assert c["substeps"] == 2 and [t["worst"] for t in c["tried"]] == [math.inf, 0.0]
