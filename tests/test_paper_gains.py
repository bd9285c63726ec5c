"""The paper scenarios' default gains on their default (elastic, calibrated) robot: the margins they
must meet, and where the paper's own gains are run or refused (issue 9, item 3)."""

import dataclasses
import math

import numpy as np
import pytest

from pkmlab.control import margins as mg
from pkmlab.control.dual_mode import DEG
from pkmlab.analysis import margins as smg
from pkmlab.studies import pipeline as P
from pkmlab.scenarios import Scenario


@pytest.mark.slow(reason="about 8 s on the 2-core machine")
@pytest.mark.parametrize("scenario", ["par2-20g", "r4-20g-payload", "r4-100g"])
def test_default_gains_meet_the_margins_on_the_default_robot(scenario):
    """>= 6 dB and >= 30 deg, loop-at-a-time in every channel, at the nominal pose and the worst of
    the grid (R4: its 2 x 2 x 2 corners to keep the test short), on the scenario's own elastic plant.
    r4-30g has r4-20g-payload's feedback gains and a smaller box (docs/margins.md has both)."""
    sc = Scenario.builtin(scenario)
    assert sc.plant.model == "elastic"
    b = P.build(sc)
    grid = smg.pose_grid(b, n=2) if b.family == "delta" else None
    seen = set()
    for rc in b.resolved.controllers:
        key = (rc.kind.kind, repr(smg._feedback_gains(rc.kind.kind, rc.gains, rc.model)))
        if key in seen:
            continue
        seen.add(key)
        r = smg.controller_margins(b, rc, "elastic", mimo=False, grid=grid)
        assert mg.margins_ok(r), (rc.name, r["poses"]["worst"]["min"])


def test_table_ii_pd_read_per_degree_is_unstable_even_rigid():
    """Table II's Kp = 94.5, Kd = 2.1 read per degree (5414 N.m/rad, 120 N.m.s/rad): with the HGO's
    eps = 2 ms and one period of delay the loop is unstable on PAR2 even without the transmission,
    which is why the scenario runs the largest PD bandwidth meeting the margins instead."""
    from pkmlab.analysis.inference import variant_assignments

    # on the robot of the chosen parts (before issue 17's fit; the fitted PAR2's lighter rotors and 18 %
    # transmission damping change the loop)
    b = P.build(Scenario.builtin("par2-20g").override(variant_assignments("par2-zeta-0.033", "par2-20g")))
    rc = next(c for c in b.resolved.controllers if c.name == "pd")
    g = dataclasses.replace(rc.gains, kp=94.5 / DEG, kd=2.1 / DEG)
    x = smg.nominal_pose(b)
    for model in ("rigid", "elastic"):
        m = mg.loop_margins(smg.build_loop(b, rc, x, model, g), mimo=False)
        assert not m["stable"], model
    assert mg.loop_margins(smg.build_loop(b, rc, x, "rigid"), mimo=False)["stable"]


def test_table_ii_gamma_shakes_the_elastic_plate():
    """Table II's gamma = 0.3345 (every parameter) on the elastic PAR2: the Dual Mode's estimates
    ripple and the true plate acceleration peaks far above the 20 G asked, while the scenario's
    diagonal gamma stays near it."""
    sc = Scenario.builtin("par2-20g").override(["trajectory.cycles=1"])
    b = P.build(sc)
    rc = next(c for c in b.resolved.controllers if c.name == "dual_mode")
    own = P.metrics_of(b, P.closed_loop(b, rc))
    paper = P.metrics_of(b, P.closed_loop(b, rc, dataclasses.replace(rc.gains, gamma=(0.3345,) * 4)))
    assert own["peak_acceleration_g"] < 1.25 * 20
    assert paper["peak_acceleration_g"] > 2.0 * 20
    assert paper["torque_peak_nm"] > 1.3 * own["torque_peak_nm"]


def test_r4_adaptive_runs_the_papers_adaptation_gains():
    """R4's adaptive controller in the paper scenarios has the paper's gamma, lambda_0, bounds and delta."""
    for name in ("r4-20g-payload", "r4-30g"):
        res = P.build(Scenario.builtin(name)).resolved
        g = next(c for c in res.controllers if c.name == "dual_space_adaptive").gains
        assert tuple(g.gamma) == (0.2, 1.5e-4) and g.lambda0 == 100.0 and g.delta == 1e-4
        assert tuple(g.m_tot_bounds) == (0.525, 1.0) and tuple(g.i_tot_bounds) == (0.006, 0.018)
        assert all(math.isfinite(v) for v in np.ravel(g.gamma))
