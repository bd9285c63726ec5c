"""pkmlab bench: the figures exist, are positive and consistent (not their speed: that is measured, not tested)."""

import json

import pytest

from typer.testing import CliRunner

from pkmlab import bench
from pkmlab.cli import app
from pkmlab.cli.bench import _print_bench


@pytest.mark.slow(reason="about 2 s on the 2-core machine")
def test_bench_parts_have_the_documented_keys(tmp_path):
    res = {
        "closed_loop": bench.bench_closed_loop(repeats=1, scenarios=("delta-adept",)),
        "controller_step_us": bench.bench_controller_step(calls=500, repeats=1),
        "batch": bench.bench_batch(batch_size=2, repeats=1, scenario="delta-adept"),  # no derived gains: short
    }
    loop = res["closed_loop"]["delta-adept"]
    assert loop["control_periods"] > 9000 and loop["steps_per_s"] > 0
    # real-time factor = simulated time / wall time = periods per second x Ts (medians of an odd count)
    assert abs(loop["realtime_factor"] - loop["steps_per_s"] * loop["Ts_s"]) < 1e-9 * loop["realtime_factor"]
    assert abs(loop["us_per_step"] - 1e6 / loop["steps_per_s"]) < 1e-9 * loop["us_per_step"]
    for name, s in res["controller_step_us"].items():
        assert 0 < s["p50"] <= s["p99"], name
    assert set(res["controller_step_us"]) == {"r4/dual_space_ff", "r4/dual_space_adaptive", "r4/pd", "par2/pd", "par2/dual_mode"}
    b = res["batch"]
    assert b["batch_size"] == 2 and b["robot_steps_per_s"] > 0 and b["speedup"] > 0
    rp = bench.bench_run_point("delta-adept", repeats=1)
    assert 0 < rp["loops_s"] and 0 < rp["loop_share"] == rp["loops_s"] / rp["run_point_s"]
    path = tmp_path / "b.json"
    bench.write_json(res, path)
    assert json.loads(path.read_text())["batch"]["batch_size"] == 2
    _print_bench(res)  # the table renders


def test_bench_rejects_unknown_options():
    r = CliRunner().invoke(app, ["bench", "--nope"])
    assert r.exit_code != 0


def test_baseline_must_be_a_pkmlab_tree(tmp_path):
    from pkmlab.bench import bench_compare
    from pkmlab.errors import ConfigError

    with pytest.raises(ConfigError, match="not a pkmlab source tree"):
        bench_compare(tmp_path)


def test_supervisor_soak_counts_what_it_claims():
    r = bench.bench_supervisor_soak(n_inputs=20_000, n_joints=3)
    assert r["inputs"] == 20_000 and r["ns_per_period"] > 0
    assert r["outputs_outside_limits"] == 0 and r["nonfinite_inputs_missed"] == 0
    assert 0 < r["stops"] < r["inputs"]  # the calm half of the periods mostly runs
    _print_bench({"supervisor_soak": r})


def test_the_target_period_bench_has_its_parts():
    r = bench.bench_target_period(periods=50, repeats=1, realtime=False)
    assert set(r) == {"r4-30g", "par2-20g"}
    for name, row in r.items():
        assert row["periods"] == 50 and row["plant"].startswith("Elastic"), name
        for key in ("python", "compiled"):
            w, s, o = (row[key][p] for p in ("work", "socket", "own"))
            assert 0 < s["p50"] < w["p50"] and 0 < o["p50"] < w["p50"] and w["p50"] <= w["p99"], (name, key)
        assert row["ratio_p50"] > 0 and row["scheduling"]["policy"] == "SCHED_OTHER"
    _print_bench({"target_period_us": r})
