"""Play in the elastic transmissions (plant/play.py): the dead-zone law and its potential, the arm's
static displacement b/2 + tau/k and the free band, the energy balance, width 0 is the plant bit for
bit (Python and compiled loops), the loops agree with play, halving the sub-step changes a run by
less than the stated tolerance, and bad input is refused in one line."""

import numpy as np
import pytest

from pkmlab.errors import ConfigError
from pkmlab.plant import elastic as E
from pkmlab.plant.play import DEFAULT_SMOOTHING, PlayParams, dead_zone_of, potential, twist_for
from pkmlab.robots.delta_family import R4
from pkmlab.scenarios import Scenario, resolve
from pkmlab.simulation.closed_loop import simulate
from pkmlab.simulation.delta_loop import simulate_delta
from pkmlab.simulation.par2_loop import simulate_par2
from pkmlab.studies import delta_family as D
from pkmlab.studies.par2_20g import Par2Experiment
from pkmlab.trajectories import Reference
from pkmlab.validation import REFERENCE_FIELDS

SIGNALS = ("q_meas", "q_true", "qd_true", "tau_cmd", "tau_applied", "x_true", "xd_true", "xdd_true", "work", "x_est",
           "xd_est")
PAR2_SIGNALS = ("q_meas", "q_true", "qd_true", "tau_cmd", "tau_applied", "x_true", "xdd_true", "work", "qd_est")
R4_MODE = E.ElasticParams.from_mode(60.0, 0.03)
PAR2_MODE = E.ElasticParams.from_mode(40.0, 0.03)
PLAY = PlayParams(width=1e-3)  # the top of the plausible range for R4 (plant/play.py)


@pytest.fixture(scope="module")
def r4():
    """R4 at 30 G: its first 900 periods (the hold and the first move's acceleration phase)."""
    exp = D.r4_30g(settle_time=0.01)
    full = exp.reference()[1]
    return exp, Reference(**{f: getattr(full, f)[:900] for f in REFERENCE_FIELDS})


@pytest.fixture(scope="module")
def par2():
    exp = Par2Experiment(n_cycles=1)
    return exp, exp.reference()[1]


def _r4(exp, play=None, substeps=None):
    return E.ElasticDeltaPlant(exp.true_robot, exp.Ts, substeps or exp.substeps, exp.actuator, exp.encoder, exp.seed,
                               R4_MODE, play=play)


def _par2(exp, play=None):
    return E.ElasticPar2Plant(exp.true_robot, exp.Ts, exp.substeps, exp.actuator, exp.encoder, exp.seed, PAR2_MODE,
                              play=play)


def _same(a, b, signals):
    assert a.n_steps == b.n_steps and a.result == b.result
    for f in signals:
        assert np.array_equal(getattr(a, f), getattr(b, f), equal_nan=True), f


def _close(a, b, signals, rel=1e-9):
    assert a.n_steps == b.n_steps and a.result == b.result
    for f in signals:
        x, y = getattr(a, f), getattr(b, f)
        assert float(np.max(np.abs(x - y))) <= rel * max(float(np.max(np.abs(x))), 1e-300), f


# -- the law ---------------------------------------------------------------------------------------

def test_the_dead_zone_law_and_its_potential():
    """dz is exactly 0 in the band and exactly delta -+ b/2 beyond the corners, g its slope (0 .. 1),
    V's gradient is k dz (through the corners too) and twist_for inverts dz."""
    b, w = np.array([1e-3, 2e-4, 0.0]), DEFAULT_SMOOTHING
    pp = PlayParams(width=tuple(b))
    h = b / 2
    band = np.array([0.999 * (h[0] - w / 2), -0.3 * h[1], 0.0])
    z, g = dead_zone_of(pp, band)
    assert np.array_equal(z[:2], [0.0, 0.0]) and np.array_equal(g[:2], [0.0, 0.0])
    out = np.array([h[0] + w / 2 + 3e-5, -(h[1] + w / 2 + 1e-6), -4e-4])
    z, g = dead_zone_of(pp, out)
    assert np.allclose(z, [3e-5 + w / 2, -(1e-6 + w / 2), -4e-4], rtol=0, atol=1e-18) and np.array_equal(g, [1, 1, 1])
    d = np.linspace(-2e-3, 2e-3, 40001)[:, None] * np.ones(3)
    z, g = dead_zone_of(pp, d)
    assert np.all(np.diff(z, axis=0) >= 0) and np.all((g >= 0) & (g <= 1))
    k, eps = 1e4, 1e-9
    V = potential(pp, k, d)
    dV = (potential(pp, k, d + eps) - potential(pp, k, d - eps)) / (2 * eps)
    assert np.max(np.abs(dV - k * z)) <= 1e-5 * k * 1e-3
    assert np.all(V >= 0) and np.allclose(V[:, 2], 0.5 * k * d[:, 2] ** 2, rtol=1e-12, atol=0)
    for t in (3e-6, -1e-7, 1e-4, -2e-5):
        dl = twist_for(pp, np.full(3, t))
        assert np.allclose(dead_zone_of(pp, dl)[0], t, rtol=1e-10, atol=1e-16), t


# -- the arm's static displacement and the free band -------------------------------------------------

def test_static_displacement_and_the_free_band():
    """R4 holding against gravity with its motors held by a stiff encoder PD: from the middle of the band
    (theta = q, spring torque exactly 0) the arms fall through the band and settle at the twist
    b/2 + |tau|/k (tau the torque the spring carries, here gravity's), within the sub-micro-radian the
    settling leaves; the reset puts the plant there at once, an equilibrium."""
    b = 1e-3
    plant = E.ElasticDeltaPlant(R4(), elastic=E.ElasticParams.from_mode(60.0, 0.3), play=PlayParams(width=b))
    k, n = plant.transmission.stiffness, plant.n_joints
    s0 = plant.true_state()
    t_hold = s0.tau / k
    assert np.allclose(s0.deflection, np.sign(t_hold) * (b / 2 + np.abs(t_hold)), rtol=0, atol=1e-15)
    assert np.allclose(s0.spring_torque, s0.tau, rtol=1e-12, atol=0)
    assert np.max(np.abs(plant.state_derivative()[3:6 + 2 * n])) < 1e-6  # at rest: an equilibrium
    # into the middle of the band, motors at rest, held where they are
    plant.y[6:6 + n] = s0.q
    plant.y[6 + n:6 + 2 * n] = 0.0
    plant._outputs()
    th0 = plant.y[6:6 + n].copy()
    assert np.array_equal(plant.spring_torques(), np.zeros(n))  # inside the band: no torque at all
    xdd = plant.true_state().xdd
    assert xdd[2] < -0.5 * 9.81  # the plate falls, carried by nothing but the arms' own inertia
    for _ in range(4000):  # 0.4 s: 25 periods of the 60 Hz mode at zeta 0.3
        s = plant.true_state()
        th = plant.y[6:6 + n]
        assert plant.step(s0.tau + 3000.0 * (th0 - th) - 3.0 * plant.y[6 + n:6 + 2 * n]) == 0
    s = plant.true_state()
    t = s.spring_torque / k
    assert np.allclose(s.spring_torque, s0.tau, rtol=1e-3)  # gravity's torque, carried by the springs again
    assert np.allclose(s.deflection, np.sign(t) * (b / 2 + np.abs(t)), rtol=0, atol=1e-9)
    assert np.max(np.abs(s.deflection - s0.deflection)) < 1e-6


# -- energy ------------------------------------------------------------------------------------------

def test_energy_balance_with_play():
    """R4 under random torques that take the transmissions through the band again and again: the motors'
    work = the stored energy change (the dead zone's potential for the springs) + the losses, to 1e-6 of
    the work without play, with play to 1e-5 at 4 sub-steps (measured 3e-6: the corners' RK4 error) and
    1e-7 at 8 (2e-9); the springs' twist crosses the band."""
    twists = []
    for pl, nsub, tol in ((None, 4, 1e-6), (PLAY, 4, 1e-5), (PLAY, 8, 1e-7)):
        plant = E.ElasticDeltaPlant(R4(), substeps=nsub, play=pl)
        plant.reset_cartesian(np.array([0.05, -0.03, -0.54]))
        e0 = plant.energy()
        hold = plant.true_state().tau.copy()
        rng = np.random.default_rng(1)
        q0, prev, r = plant.measure().copy(), plant.measure().copy(), np.zeros(4)
        for k in range(5000):
            th = plant.measure().copy()
            if k % 10 == 0:
                r = rng.normal(0.0, 5.0, 4)
            assert plant.step(hold + 300.0 * (q0 - th) - 0.3 * (th - prev) / plant.Ts + r) == 0
            prev = th
            if k % 7 == 0 and nsub == 4:
                twists.append((pl is not None, plant.true_state().deflection))
        e1 = plant.energy()
        stored = sum(e1[k] - e0[k] for k in ("kinetic_mechanism", "kinetic_motors", "gravity", "spring"))
        assert abs(e1["work"] - e1["loss"] - stored) <= tol * e1["work"], (pl, nsub, e1)
    d = np.array([t for on, t in twists if on])
    assert np.mean(d > PLAY.width / 2) > 0.05 and np.mean(d < -PLAY.width / 2) > 0.05  # contact on both flanks
    assert np.mean(np.abs(d) < PLAY.width / 2) > 0.05  # and in the band


# -- off is the plant, and the loops agree ----------------------------------------------------------

def test_width_zero_is_the_plant_bit_for_bit(r4, par2):
    """Absent, or width 0 (one value or per joint): the same signals bit for bit, both plants, both loops."""
    exp, ref = r4
    for run in (simulate_delta, simulate):
        a = run(_r4(exp), exp.observer(), exp.controller("dual_space_ff"), ref)
        assert a.ok
        for pl in (PlayParams(), PlayParams(width=(0.0,) * 4, smoothing=1e-4)):
            _same(a, run(_r4(exp, pl), exp.observer(), exp.controller("dual_space_ff"), ref), SIGNALS)
    exp, ref = par2
    for run in (simulate_par2, simulate):
        a = run(_par2(exp), exp.observer(), exp.controller("dual_mode"), ref)
        assert a.ok
        _same(a, run(_par2(exp, PlayParams(width=0.0)), exp.observer(), exp.controller("dual_mode"), ref), PAR2_SIGNALS)


def test_compiled_loops_give_the_python_loops_signals_with_play(r4, par2):
    """The tolerance of tests/test_elastic_loops.py: 1e-9 of each signal's range for the Delta loops
    (which start by different routes), bit for bit for the five-bar; and the play acts."""
    exp, ref = r4
    a = simulate(_r4(exp, PLAY), exp.observer(), exp.controller("dual_space_ff"), ref)
    b = simulate_delta(_r4(exp, PLAY), exp.observer(), exp.controller("dual_space_ff"), ref)
    c = simulate_delta(_r4(exp), exp.observer(), exp.controller("dual_space_ff"), ref)
    assert a.ok and b.ok
    _close(a, b, ("q_meas", "q_true", "x_true", "tau_applied", "tau_cmd", "work"))
    assert np.max(np.abs(b.q_meas - b.q_true - (c.q_meas - c.q_true))) > 0.3 * PLAY.width  # the twist shows the band
    exp, ref = par2
    pl = PlayParams(width=(1e-3, 5e-4))
    a = simulate(_par2(exp, pl), exp.observer(), exp.controller("dual_mode"), ref)
    b = simulate_par2(_par2(exp, pl), exp.observer(), exp.controller("dual_mode"), ref)
    c = simulate_par2(_par2(exp), exp.observer(), exp.controller("dual_mode"), ref)
    assert a.ok and b.ok
    _same(a, b, PAR2_SIGNALS)
    assert np.max(np.abs(b.q_true - c.q_true)) > 1e-4


def test_halving_the_substep_changes_little(r4):
    """R4's 30 G start with 1 mrad of play: its compiled run's torque commands replayed open loop at the
    scenario's 4 sub-steps and at 8. The twist changes by < 5 % of the band (measured 3 %), the plate by
    no more than 3 x what halving the sub-step changes without play (the open-loop drift, ~1e-5 m),
    both far under the play's own effect on the plate."""
    exp, ref = r4
    log = simulate_delta(_r4(exp, PLAY), exp.observer(), exp.controller("dual_space_ff"), ref)
    assert log.ok

    def replay(pl, m):
        p, x, d = _r4(exp, pl, substeps=m), [], []
        for u in log.tau_cmd[:log.n_steps]:
            assert p.step(u) == 0
            s = p.true_state()
            x.append(s.x)
            d.append(s.deflection)
        return np.array(x), np.array(d)

    (x4, d4), (x8, d8) = replay(PLAY, 4), replay(PLAY, 8)
    (y4, _), (y8, _) = replay(None, 4), replay(None, 8)
    assert np.max(np.abs(d4 - d8)) <= 0.05 * PLAY.width
    floor = np.max(np.abs(y4 - y8))
    assert np.max(np.abs(x4 - x8)) <= 3.0 * floor + 1e-7  # measured 1.9 x
    assert np.max(np.abs(x4 - y4)) > 5.0 * np.max(np.abs(x4 - x8))  # the play's effect


# -- configuration -----------------------------------------------------------------------------------

@pytest.mark.parametrize("kw, expected", [
    ({"width": -1e-4}, "PlayParams.width: expected a value in [0.0, 0.05] rad, or a list of them"),
    ({"width": 0.1}, "PlayParams.width: expected a value in [0.0, 0.05] rad"),
    ({"width": (1e-3, float("nan"))}, "PlayParams.width: expected a value in [0.0, 0.05] rad"),
    ({"width": ()}, "PlayParams.width: expected"),
    ({"width": "1e-3"}, "PlayParams.width: expected"),
    ({"width": 1e-3, "smoothing": 0.0}, "PlayParams.smoothing: expected a value in (0.0, 0.001] rad"),
    ({"width": 1e-3, "smoothing": 0.01}, "PlayParams.smoothing: expected a finite value in [0.0, 0.001] rad"),
])
def test_bad_parameters(kw, expected):
    with pytest.raises(ConfigError) as e:
        PlayParams(**kw)
    assert expected in str(e.value) and "\n" not in str(e.value), str(e.value)


def test_plants_refuse_what_they_cannot_model():
    with pytest.raises(ConfigError, match=r"ElasticDeltaPlant.play.width: expected one value, or 4 \(one per joint"):
        E.ElasticDeltaPlant(R4(), play=PlayParams(width=(1e-3, 1e-3)))
    with pytest.raises(ConfigError, match="ElasticDeltaPlant.play: expected no play with a rigid setting"):
        E.ElasticDeltaPlant(R4(), elastic=E.ElasticParams(rigid=True), play=PLAY)
    with pytest.raises(ConfigError, match="ElasticDeltaPlant.play: expected PlayParams or None, got float"):
        E.ElasticDeltaPlant(R4(), play=1e-3)


@pytest.mark.parametrize("sets, expected", [
    (["plant.model=rigid", "plant.params={}", "plant.play.width=1e-3"],
     "plant.play: expected no table: play is a dead band in the elastic transmission, not available on the delta "
     "'rigid' plant"),
    (["plant.params={}", "plant.params.rigid=true", "plant.play.width=1e-3"],
     "plant.play: expected no table with plant.params.rigid = true"),
    (["plant.play.width=-1e-3"], "plant.play.width: expected a value in [0.0, 0.05] rad"),
    (["plant.play.width=[1e-3, 1e-3]"], "plant.play.width: expected one value, or 4 (one per joint"),
    (["plant.play.widht=1e-3"], "plant.play.widht: expected one of the known keys (unknown key 'widht'; did you mean"),
    (["plant.play=3"], "plant.play: expected a table"),
])
def test_bad_scenario_tables(sets, expected):
    with pytest.raises(ConfigError) as e:
        resolve(Scenario.builtin("r4-30g").override(sets), place=False)
    msg = str(e.value)
    assert expected in msg and "\n" not in msg, msg


def test_a_scenario_reaches_the_plant():
    """``[plant.play]`` on the elastic plants (R4 and the five-bar): resolved, built into the plant, written
    back by to_toml; absent, no such table in the TOML; the rigid twin drops it."""
    from pkmlab.studies.pipeline import build, make_plant, rigid_twin

    sc = Scenario.builtin("r4-30g")
    assert "play" not in sc.to_toml()
    sc = sc.override(["plant.play.width=5e-4"])
    assert Scenario.from_text(sc.to_toml()) == sc
    plant = make_plant(build(sc))
    assert isinstance(plant, E.ElasticDeltaPlant) and plant.play == PlayParams(width=5e-4)
    assert rigid_twin(sc).plant.play is None
    sc = Scenario.builtin("par2-20g").override(["plant.play.width=[1e-3, 2e-4]", "plant.play.smoothing=1e-5"])
    plant = make_plant(build(sc))
    assert isinstance(plant, E.ElasticPar2Plant) and plant.play == PlayParams(width=(1e-3, 2e-4), smoothing=1e-5)
