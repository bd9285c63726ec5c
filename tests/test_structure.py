"""The compliant plate mount (plant/structure.py): the parts' stiffness, the static sag, the energy balance,
a measured mode against the two-body prediction, the rigid-mount limit, off is the plant bit for bit, the
compiled loop is the Python plant bit for bit, payload changes, a scenario with [plant.structure], and bad
input refused in one line."""

import math

import numpy as np
import pytest

from pkmlab.errors import ConfigError
from pkmlab.plant import elastic as E
from pkmlab.plant import structure as ST
from pkmlab.plant.delta_plant import DeltaFamilyPlant, plant_kinetic_energy
from pkmlab.plant.elastic_parts import R4_PARTS, reference_pose, rod_axial_stiffness
from pkmlab.plant.passive_friction import TYPICAL as PF_TYPICAL
from pkmlab.plant.play import PlayParams
from pkmlab.plant.structure import StructureParams
from pkmlab.robots.delta_family import R4
from pkmlab.scenarios import Scenario, resolve
from pkmlab.simulation.closed_loop import simulate
from pkmlab.simulation.delta_loop import simulate_delta
from pkmlab.studies import delta_family as D
from pkmlab.trajectories import Reference
from pkmlab.validation import REFERENCE_FIELDS

SIGNALS = ("q_meas", "q_true", "qd_true", "tau_cmd", "tau_applied", "x_true", "xd_true", "xdd_true", "work", "x_est",
           "xd_est")
R4_MODE = E.ElasticParams.from_mode(60.0, 0.03)
MOUNT = StructureParams()  # R4's parts (S7)


@pytest.fixture(scope="module")
def r4():
    """R4 at 30 G: its first 900 periods (the hold and the first move's acceleration phase)."""
    exp = D.r4_30g(settle_time=0.01)
    full = exp.reference()[1]
    return exp, Reference(**{f: getattr(full, f)[:900] for f in REFERENCE_FIELDS})


def _plant(exp, structure=None, rigid=False, substeps=None, elastic=R4_MODE, **options):
    """R4's plant of ``exp``; ``options``: passive_friction (both), play (elastic)."""
    nsub = substeps or exp.substeps
    if rigid:
        return DeltaFamilyPlant(exp.true_robot, exp.Ts, nsub, exp.actuator, exp.encoder, exp.seed, structure=structure,
                                **options)
    return E.ElasticDeltaPlant(exp.true_robot, exp.Ts, nsub, exp.actuator, exp.encoder, exp.seed, elastic,
                               structure=structure, **options)


def _same(a, b, signals=SIGNALS):
    assert a.n_steps == b.n_steps and a.result == b.result
    for f in signals:
        assert np.array_equal(getattr(a, f), getattr(b, f), equal_nan=True), f


def _u(plant):
    """[u, u'] of the plant's state (the mount's entries, last)."""
    return plant.y[-6:]


# -- the parts ---------------------------------------------------------------------------------------

def test_the_parts_stiffness_of_r4():
    """(S7) by hand: k_leg = 2 / (l / (E A) + 2 / k_ball), summed along the forearms at the reference pose;
    the numbers docs/structure.md quotes."""
    r = R4()
    A = math.pi / 4 * (0.012**2 - 0.0105**2)
    k_leg = 2.0 / (0.70 / (130e9 * A) + 2.0 / 5e6)
    assert rod_axial_stiffness(R4_PARTS, 0.70) == pytest.approx(k_leg, rel=1e-12)
    N = ST.forearm_directions(r, reference_pose(r))
    assert np.allclose(np.linalg.norm(N, axis=1), 1.0)
    K = ST.stiffness_matrix(r)
    assert np.allclose(K, k_leg * sum(np.outer(v, v) for v in N), rtol=1e-12, atol=1e-6)
    kxy, kz = ST.from_parts(r)
    assert kxy == pytest.approx(3.891e6, rel=1e-3) and kz == pytest.approx(5.482e6, rel=1e-3)
    m = MOUNT.mount(r)
    assert m.plate_mass == pytest.approx(0.495)
    assert m.frequencies_hz == pytest.approx((446.2, 529.6), rel=1e-3)
    assert m.vertical_damping == pytest.approx(2 * 0.02 * math.sqrt(kz * 0.495), rel=1e-12)
    # given as frequencies: k = m_p (2 pi f)^2
    mf = StructureParams(lateral_frequency=300.0, vertical_frequency=700.0).mount(r)
    assert mf.frequencies_hz == pytest.approx((300.0, 700.0), rel=1e-12)


# -- statics ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("rigid", [False, True])
def test_the_static_sag(rigid):
    """The plate hangs m_p g / k_z below the chain's end point (S6): the reset puts it there, at rest (an
    equilibrium: the plate stays to 1e-9 of the sag over 0.1 s with the motors holding), and the true
    plate the plant reports is the plate body."""
    r = R4()
    st = StructureParams(lateral_stiffness=2e6, vertical_stiffness=4e6, damping_ratio=0.05)
    plant = DeltaFamilyPlant(r, structure=st) if rigid else E.ElasticDeltaPlant(r, structure=st)
    x0 = reference_pose(r)
    plant.reset_cartesian(x0)
    sag = 0.495 * r.params.gravity / 4e6
    s = plant.true_state()
    assert np.array_equal(plant.y[0:3], x0)
    assert s.x[2] - x0[2] == pytest.approx(-sag, rel=1e-9)
    assert np.max(np.abs(s.xdd)) < 1e-9
    hold = s.tau.copy()
    for _ in range(1000):
        assert plant.step(hold) == 0
    u = _u(plant)
    assert u[2] == pytest.approx(-sag, rel=1e-9) and np.max(np.abs(u[0:2])) < 1e-9 * sag
    assert np.array_equal(plant.true_state().x, plant.y[0:3] + u[0:3])


def test_a_payload_moves_to_the_plate_body():
    """set_payload: the plate body's mass changes (its sag grows to (m_p + m) g / k_z once settled, the chain
    held by a stiff motor PD), the chain's does not."""
    r = R4()
    st = StructureParams(lateral_stiffness=2e6, vertical_stiffness=4e6, damping_ratio=1.0)
    plant = E.ElasticDeltaPlant(r, elastic=E.ElasticParams.from_mode(60.0, 0.3), structure=st)
    p_chain = plant._pa.copy()
    n = plant.n_joints
    tau0, th0 = plant.true_state().tau.copy(), plant.measure().copy()
    plant.set_payload(0.2)
    assert np.array_equal(plant._pa, p_chain)  # the chain carries no payload
    for _ in range(3000):
        th = plant.y[6:6 + n]
        assert plant.step(tau0 + 3000.0 * (th0 - th) - 3.0 * plant.y[6 + n:6 + 2 * n]) == 0
    assert _u(plant)[2] == pytest.approx(-0.695 * r.params.gravity / 4e6, rel=1e-6)


# -- energy ------------------------------------------------------------------------------------------

def _rigid_energy(plant):
    """[J] the rigid plant's stored energy with a mount: chain (kinetic, gravity), plate body, mount."""
    y, n = plant.y, plant.n_joints
    chain = ST.chain_robot(plant.robot)
    t = ST.energy_terms(plant.robot, plant._e[plant._so:], y[0:3], y[3:6], y[8 + n:14 + n])
    return (plant_kinetic_energy(chain, y[0:3], y[3:6]) + E.delta_potential_energy(chain, y[0:3])
            + t["kinetic_plate"] + t["mount"] + t["gravity_plate"])


@pytest.mark.parametrize("rigid", [False, True])
def test_energy_balance_with_the_mount(rigid):
    """R4 under random torques about a stiff encoder PD: the motors' work = the stored energy change (the
    chain, the plate body, the mount's 1/2 u^T K u) + the losses (the mount's damping included), to 1e-7 of
    the work at 8 sub-steps (measured 1.3e-8 elastic, 4.6e-8 rigid; 1.7e-7 and 5e-7 at 4, 9e-10 and 3e-9 at
    16: RK4's error, the elastic plant's the same without the mount); the mount's loss is a visible share
    of the work. The rigid plant without joint friction (its state has no loss entry for it)."""
    r = R4()
    if rigid:
        r = R4(r.params.replace(viscous_friction=0.0, dry_friction=0.0))
    st = StructureParams(damping_ratio=0.05)
    plant = DeltaFamilyPlant(r, substeps=8, structure=st) if rigid else E.ElasticDeltaPlant(r, substeps=8, structure=st)
    plant.reset_cartesian(np.array([0.05, -0.03, -0.54]))
    n = plant.n_joints
    if rigid:
        e0 = _rigid_energy(plant)
    else:
        en = plant.energy()
        e0 = sum(v for k, v in en.items() if k not in ("work", "loss"))
    hold = plant.true_state().tau.copy()
    rng = np.random.default_rng(1)
    q0, prev, noise = plant.measure().copy(), plant.measure().copy(), np.zeros(n)
    mount_loss = 0.0
    for k in range(3000):
        th = plant.measure().copy()
        if k % 10 == 0:
            noise = rng.normal(0.0, 5.0, n)
        assert plant.step(hold + 300.0 * (q0 - th) - 0.3 * (th - prev) / plant.Ts + noise) == 0
        prev = th
        v = _u(plant)[3:6]
        m = plant.mount
        mount_loss += plant.Ts * (m.lateral_damping * (v[0] ** 2 + v[1] ** 2) + m.vertical_damping * v[2] ** 2)
    if rigid:
        work, loss, stored = plant.y[6 + n], plant.y[7 + n], _rigid_energy(plant) - e0
    else:
        en = plant.energy()
        work, loss = en["work"], en["loss"]
        stored = sum(v for k, v in en.items() if k not in ("work", "loss")) - e0
    assert abs(work - loss - stored) <= 1e-7 * abs(work), (work, loss, stored)
    assert mount_loss > 1e-4 * abs(work)  # the mount rings and its damping dissipates (a rectangle-rule estimate)


# -- dynamics ----------------------------------------------------------------------------------------

def _zero_crossing_rate(t, s):
    """[Hz] the frequency of an oscillation s(t) from its up-crossings (linear interpolation)."""
    i = np.flatnonzero((s[:-1] < 0) & (s[1:] >= 0))
    tc = t[i] - s[i] * (t[i + 1] - t[i]) / (s[i + 1] - s[i])
    return (len(tc) - 1) / (tc[-1] - tc[0])


def test_a_mode_measured_is_the_two_body_prediction():
    """Free vibration of the plate body (undamped mount, the motors' torques held) at 16 sub-steps of 1e-4
    s: the lateral and vertical frequencies are those of u'' = -(M_c^-1 + 1 / m_p) K u (M_c the chain's
    Cartesian mass matrix, the transmissions neglected), within 3 % (measured 806 Hz against 797, 845
    against 838: +1.1 % and +0.8 %, the transmissions' springs hold the chain a little), and above
    sqrt(k / m_p) (the chain's end moves)."""
    r = R4()
    st = StructureParams(damping_ratio=0.0)
    plant = E.ElasticDeltaPlant(r, substeps=16, structure=st)
    hold = plant.true_state().tau.copy()
    sag = _u(plant)[2]
    plant.y[-6] += 1e-7  # a lateral and a vertical displacement of the plate, the chain at rest
    plant.y[-4] += 1e-7
    plant._outputs()
    us = []
    for _ in range(400):  # 40 ms: ~32 periods of ~800 Hz
        assert plant.step(hold) == 0
        us.append(_u(plant)[0:3].copy())
    us = np.array(us)
    t = plant.Ts * np.arange(1, len(us) + 1)
    x0 = reference_pose(r)
    M = ST.chain_mass_matrix(plant._pa, x0)
    A = np.linalg.inv(M) + np.eye(3) / 0.495
    m = plant.mount
    pred = np.sqrt(np.diag(A) * [m.lateral_stiffness, m.lateral_stiffness, m.vertical_stiffness]) / (2 * math.pi)
    fx = _zero_crossing_rate(t, us[:, 0])
    fz = _zero_crossing_rate(t, us[:, 2] - sag)
    assert fx == pytest.approx(pred[0], rel=0.03) and fz == pytest.approx(pred[2], rel=0.03), (fx, fz, pred)
    assert fx > m.frequencies_hz[0] and fz > m.frequencies_hz[1]


def test_the_rigid_mount_limit(r4):
    """The stiffer the mount, the closer the true plate to the plant without it: the rigid plant's 30 G start
    (the dual-space feedforward's torque commands of a compiled run, replayed open loop, so that no encoder
    count flips), its plate's largest difference shrinks like 1 / k (k = 1e7, 1e8, 1e9 N/m, both
    directions; each ratio within 15 % of 10)."""
    exp, ref = r4
    log = simulate_delta(_plant(exp, rigid=True), exp.observer(), exp.controller("dual_space_ff"), ref)
    assert log.ok

    def replay(st):
        p, x = _plant(exp, st, rigid=True, substeps=12), []
        p.reset_cartesian(ref.x[0], ref.xd[0])
        for u in log.tau_cmd[:log.n_steps - 1]:
            assert p.step(u) == 0
            x.append(p.true_state().x)
        return np.array(x)

    base = replay(None)
    err = [float(np.max(np.abs(replay(StructureParams(lateral_stiffness=k, vertical_stiffness=k)) - base)))
           for k in (1e7, 1e8, 1e9)]
    assert 8.5 < err[0] / err[1] < 11.5 and 8.5 < err[1] / err[2] < 11.5, err


# -- off, and the loops ------------------------------------------------------------------------------

@pytest.mark.parametrize("rigid", [False, True])
def test_off_is_the_plant_bit_for_bit(r4, rigid):
    """Absent or disabled: the same signals bit for bit, both loops, and the same state vector."""
    exp, ref = r4
    off = StructureParams(lateral_stiffness=1e6, vertical_stiffness=1e6, enabled=False)
    for run in (simulate_delta, simulate):
        a = run(_plant(exp, rigid=rigid), exp.observer(), exp.controller("dual_space_ff"), ref)
        p = _plant(exp, off, rigid=rigid)
        b = run(p, exp.observer(), exp.controller("dual_space_ff"), ref)
        assert a.ok and p.y.shape == (7 + 4 if rigid else 8 + 12,)
        _same(a, b)


@pytest.mark.parametrize("rigid, options", [(False, {}), (True, {}), (True, {"passive_friction": PF_TYPICAL}),
                                             (False, {"passive_friction": PF_TYPICAL, "play": PlayParams(width=1e-3)})])
def test_the_compiled_loop_is_the_python_plant_bit_for_bit(r4, rigid, options):
    """With the mount on (alone, or after the passive friction and the play in e): the compiled loop's true
    plate (the plate body) is, bit for bit, what the Python plant's steps give under the loop's own torque
    commands; the Python loop agrees within 1e-9 (it starts by another route, tests/test_elastic_loops.py);
    and the mount shows in the plate."""
    exp, ref = r4
    a = simulate_delta(_plant(exp, MOUNT, rigid=rigid, **options), exp.observer(), exp.controller("dual_space_ff"),
                       ref)
    assert a.ok
    p = _plant(exp, MOUNT, rigid=rigid, **options)
    p.reset_cartesian(ref.x[0], ref.xd[0])
    x, xdd, work = [], [], []
    for k in range(a.n_steps):
        s = p.true_state()
        x.append(s.x)
        xdd.append(s.xdd)
        work.append(s.work)
        if k < a.n_steps - 1:
            assert p.step(a.tau_cmd[k]) == 0
    n = a.n_steps
    assert np.array_equal(np.array(x), a.x_true[:n]) and np.array_equal(np.array(xdd), a.xdd_true[:n])
    assert np.array_equal(np.array(work), a.work[:n])
    b = simulate(_plant(exp, MOUNT, rigid=rigid, **options), exp.observer(), exp.controller("dual_space_ff"), ref)
    assert b.ok and b.n_steps == n
    for f in ("q_meas", "x_true", "tau_applied", "work"):
        u, v = getattr(a, f), getattr(b, f)
        assert float(np.max(np.abs(u - v))) <= 1e-9 * float(np.max(np.abs(u))), f
    assert a.x_true[0, 2] - ref.x[0, 2] == pytest.approx(-p.mount.sag * p.robot.params.gravity / 9.81, rel=1e-9)
    if options.get("passive_friction"):  # the passive friction still acts, and its loss adds to the mount's
        c = simulate_delta(_plant(exp, MOUNT, rigid=rigid), exp.observer(), exp.controller("dual_space_ff"), ref)
        assert np.max(np.abs(c.x_true - a.x_true)) > 1e-6


# -- configuration -----------------------------------------------------------------------------------

@pytest.mark.parametrize("kw, expected", [
    ({"lateral_stiffness": float("nan"), "vertical_stiffness": 1e6}, "StructureParams.lateral_stiffness: expected a "
     "finite value > 0 N/m, got nan"),
    ({"lateral_stiffness": 1e6, "vertical_stiffness": float("inf")}, "StructureParams.vertical_stiffness: expected a "
     "finite value > 0 N/m, got inf"),
    ({"lateral_stiffness": -1e6, "vertical_stiffness": 1e6}, "StructureParams.lateral_stiffness: expected a finite "
     "value > 0 N/m, got -1000000.0"),
    ({"lateral_stiffness": 0.0, "vertical_stiffness": 1e6}, "StructureParams.lateral_stiffness: expected a finite "
     "value > 0 N/m, got 0.0"),
    ({"lateral_stiffness": 10.0, "vertical_stiffness": 1e6}, "StructureParams.lateral_stiffness: expected a finite "
     "value in [1000.0, 10000000000.0] N/m, got 10.0"),
    ({"lateral_stiffness": 1e6}, "StructureParams.vertical_stiffness: expected a value [N/m] too"),
    ({"vertical_frequency": 500.0}, "StructureParams.lateral_frequency: expected a value [Hz] too"),
    ({"lateral_frequency": 0.0, "vertical_frequency": 500.0}, "StructureParams.lateral_frequency: expected a finite "
     "value > 0 Hz, got 0.0"),
    ({"lateral_stiffness": 1e6, "vertical_stiffness": 1e6, "lateral_frequency": 300.0, "vertical_frequency": 500.0},
     "StructureParams.lateral_frequency: expected no frequency when the stiffness is given"),
    ({"damping_ratio": -0.1}, "StructureParams.damping_ratio: expected a finite value in [0.0, 1.0]"),
    ({"damping_ratio": float("nan")}, "StructureParams.damping_ratio: expected a finite value in [0.0, 1.0]"),
    ({"enabled": 1}, "StructureParams.enabled: expected true or false, got 1"),
])
def test_bad_parameters(kw, expected):
    with pytest.raises(ConfigError) as e:
        StructureParams(**kw)
    assert expected in str(e.value) and "\n" not in str(e.value), str(e.value)


def test_plants_refuse_what_they_cannot_integrate():
    """Too few sub-steps for the mount's fastest mode: refused with the number needed; not StructureParams."""
    r = R4()
    assert ST.RK4_MAX_RATE_STEP == E.RK4_MAX_RATE_STEP  # the elastic plant's bound
    with pytest.raises(ConfigError, match=r"plant.substeps: expected at least \d+ RK4 sub-steps per period for this "
                                          "plate mount") as e:
        E.ElasticDeltaPlant(r, structure=StructureParams(lateral_stiffness=1e9, vertical_stiffness=1e9))
    assert "\n" not in str(e.value)
    with pytest.raises(ConfigError, match="plant.substeps: expected at least"):
        DeltaFamilyPlant(r, Ts=1e-3, substeps=1, structure=MOUNT)
    with pytest.raises(ConfigError, match="ElasticDeltaPlant.structure: expected StructureParams or None, got float"):
        E.ElasticDeltaPlant(r, structure=1e6)
    with pytest.raises(ConfigError, match="StructureParams.vertical_frequency: expected a frequency whose stiffness"):
        StructureParams(lateral_frequency=300.0, vertical_frequency=1.0).mount(r)


@pytest.mark.parametrize("base, sets, expected", [
    ("par2-20g", ["plant.structure.vertical_stiffness=1e6"], "plant.structure: expected no table: a compliant plate "
     "mount is not available on the five-bar plant"),
    ("r4-30g", ["plant.structure.vertical_stiffness=-1e6", "plant.structure.lateral_stiffness=1e6"],
     "plant.structure.vertical_stiffness: expected a finite value > 0 N/m"),
    ("r4-30g", ["plant.structure.vertical_stiffness=0.0", "plant.structure.lateral_stiffness=1e6"],
     "plant.structure.vertical_stiffness: expected a finite value > 0 N/m"),
    ("r4-30g", ["plant.structure.vertical_stiffness=1e6"], "plant.structure.lateral_stiffness: expected a value [N/m] "
     "too"),
    ("r4-30g", ["plant.structure.stiffness=1e6"], "plant.structure.stiffness: expected one of the known keys"),
    ("r4-30g", ["plant.structure=3"], "plant.structure: expected a table"),
    ("r4-30g", ["plant.structure.vertical_stiffness=nan", "plant.structure.lateral_stiffness=1e6"],
     "plant.structure.vertical_stiffness: expected a finite number, found nan"),
    ("r4-30g", ["plant.structure.vertical_stiffness=1e6", "plant.structure.lateral_stiffness=inf"],
     "plant.structure.lateral_stiffness: expected a finite number, found inf"),
    ("r4-30g", ["plant.model=rigid", "plant.params={}", "plant.structure.damping_ratio=2"],
     "plant.structure.damping_ratio: expected a finite value in [0.0, 1.0], got 2.0"),
])
def test_bad_scenario_tables(base, sets, expected):
    with pytest.raises(ConfigError) as e:
        resolve(Scenario.builtin(base).override(sets), place=False)
    msg = str(e.value)
    assert expected in msg and "\n" not in msg, msg


def test_a_scenario_with_a_mount_runs():
    """``[plant.structure]`` on R4 (elastic and rigid): resolved, built into the plant, written back by
    to_toml, kept by the rigid twin; a closed loop runs on it and reports the plate body."""
    from pkmlab.studies.pipeline import build, closed_loop, make_plant, rigid_twin

    sc = Scenario.builtin("r4-30g")
    assert "structure" not in sc.to_toml()
    sc = sc.override(["plant.structure.damping_ratio=0.03", "trajectory.cycles=1"])
    assert Scenario.from_text(sc.to_toml()) == sc
    b = build(sc)
    plant = make_plant(b)
    assert isinstance(plant, E.ElasticDeltaPlant) and plant.structure == StructureParams(damping_ratio=0.03)
    assert plant.y.shape == (8 + 12 + 6,)
    rc = b.resolved.controllers[0]
    log = closed_loop(b, rc)
    assert log.ok
    assert log.x_true[0, 2] - log.x_ref[0, 2] == pytest.approx(-plant.mount.sag * plant.robot.params.gravity / 9.81,
                                                               rel=1e-6)
    tw = rigid_twin(sc)
    assert tw.plant.structure == {"damping_ratio": 0.03}
    assert isinstance(make_plant(build(tw)), DeltaFamilyPlant)
    stiff = sc.override(["plant.structure.vertical_stiffness=1e10", "plant.structure.lateral_stiffness=1e10"])
    with pytest.raises(ConfigError, match=r"plant.substeps: expected at least \d+ RK4 sub-steps per period for this "
                                          "plate mount"):
        make_plant(build(stiff))
