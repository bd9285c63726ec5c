"""Velocity estimators: stability at Ts and lag under constant acceleration."""

import numpy as np
import pytest

from pkmlab.errors import ConfigError

from pkmlab.estimation import BackwardDifference, HGOGains, HighGainObserver

TS = 0.5e-3


@pytest.mark.parametrize("method", ["foh", "euler"])
def test_paper_hgo_is_stable_at_ts(method):
    obs = HighGainObserver(HGOGains(eps=0.002, alpha1=1, alpha2=1, method=method), TS, 2)
    assert np.max(np.abs(obs.discrete_poles())) < 1.0


def test_euler_hgo_unstable_when_ts_too_large_but_foh_stays_stable():
    g = dict(eps=0.002, alpha1=1, alpha2=1)
    euler = HGOGains(**g, method="euler")
    assert np.max(np.abs(np.linalg.eigvals(euler.discrete_matrices(5e-3)[0]))) > 1.0
    with pytest.raises(ConfigError, match="unstable"):  # refused at construction, before any run
        HighGainObserver(euler, 5e-3, 1)
    assert np.max(np.abs(HighGainObserver(HGOGains(**g, method="foh"), 5e-3, 1).discrete_poles())) < 1.0


@pytest.mark.parametrize("alpha1,alpha2", [(1.0, 1.0), (2.0, 1.0), (3.0, 2.0)])
def test_hgo_velocity_lag_under_constant_acceleration(alpha1, alpha2):
    gains = HGOGains(eps=0.002, alpha1=alpha1, alpha2=alpha2)
    obs = HighGainObserver(gains, TS, 1)
    a = 500.0
    t = np.arange(0, 0.2, TS)
    q = 0.5 * a * t**2
    obs.reset(q[:1], np.zeros(1))
    lag = None
    for k in range(1, t.size):
        qd_hat = obs.update(q[k : k + 1])[0]
        lag = a * t[k] - qd_hat
    assert lag == pytest.approx(gains.lag_under_constant_acceleration(a), rel=0.02)


def test_hgo_tracks_a_sine_with_bounded_error():
    obs = HighGainObserver(HGOGains(), TS, 1)
    t = np.arange(0, 0.5, TS)
    w = 20.0
    q = np.sin(w * t)
    obs.reset(q[:1], np.array([w]))
    errs = [obs.update(q[k : k + 1])[0] - w * np.cos(w * t[k]) for k in range(1, t.size)]
    # |1 - H(jw)| for the observer at w = 20 rad/s, 1/eps = 500 rad/s: about 4 %
    assert np.max(np.abs(errs[200:])) < 0.06 * w


def test_backward_difference_lags_half_a_sample():
    bd = BackwardDifference(TS, 1)
    a = 500.0
    t = np.arange(0, 0.01, TS)
    q = 0.5 * a * t**2
    bd.reset(q[:1])
    for k in range(1, t.size):
        v = bd.update(q[k : k + 1])[0]
    assert a * t[-1] - v == pytest.approx(a * TS / 2, rel=1e-9)


def test_bad_gains_rejected():
    with pytest.raises(ValueError):
        HGOGains(eps=0.0)
    with pytest.raises(ValueError):
        HGOGains(method="rk4")
