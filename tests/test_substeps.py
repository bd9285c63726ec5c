"""Integrator sub-steps chosen by measured accuracy (issue 9, performance): every built-in scenario's
default keeps its signals within 1e-6 of their range of a run with 16x the sub-steps (here against 8x:
RK4's error falls as h^4, so the 8x run's own error is 1/4096 of the default's and the deviation from
it is the default's error to 0.03 %, at about half the cost of the 16x reference)."""

import pytest

from pkmlab.analysis import substeps as S
from pkmlab.scenarios import Scenario, builtin_names


def _short(name: str) -> Scenario:
    """The scenario on a shorter run, its integration otherwise unchanged (one cycle; r4-100g's swell
    over 2 s, which still reaches its 100 G at the middle)."""
    sc = Scenario.builtin(name)
    if sc.trajectory.cycles:
        return sc.override(["trajectory.cycles=1"])
    if "duration" in sc.trajectory.params:
        return sc.override(["trajectory.params.duration=2.0"])
    return sc


@pytest.mark.slow(reason="about 14 s on the 2-core machine")
@pytest.mark.parametrize("name", builtin_names())
def test_default_substeps_are_within_1e_6_of_16_times_as_many(name):
    r = S.accuracy(_short(name), factor=8)
    assert r["reference_substeps"] == 8 * r["substeps"]
    for ctrl, c in r["controllers"].items():
        assert c["worst"] <= S.TOLERANCE, (name, ctrl, c["signal"], c["worst"])


def test_too_few_substeps_are_caught():
    """The study can fail: one sub-step per 0.5 ms period on the elastic PAR2 is ~3e-4 of range off."""
    r = S.accuracy(_short("par2-20g"), substeps=1, controllers=("pd",))
    assert r["worst"] > 100 * S.TOLERANCE
    c = S.choose(_short("par2-20g"), candidates=(1, 6), controllers=("pd",))
    assert c["substeps"] == 6 and len(c["tried"]) == 2
