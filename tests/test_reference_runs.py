"""The numerical core against stored reference runs (tests/data/reference_runs.npz, written by
tests/make_reference_runs.py): a rewrite of a loop or kernel must give the same signals."""

from pathlib import Path

import numpy as np
import pytest

import make_reference_runs as mk

REF = np.load(Path(__file__).parent / "data" / "reference_runs.npz")


@pytest.fixture(scope="module")
def fresh():
    out = {}
    for key, log, stride in mk.runs():
        n = log.n_steps
        for f in mk.FIELDS:
            out[f"{key}/{f}"] = getattr(log, f)[:n:stride]
        for name, a in log.internals.items():
            out[f"{key}/{name}"] = a[:n:stride]
    return out


@pytest.mark.parametrize("key", sorted(REF.files))
def test_signals_match_the_stored_reference(fresh, key):
    a, b = fresh[key], REF[key]
    assert a.shape == b.shape
    scale = max(np.max(np.abs(b)), 1e-12)
    assert np.max(np.abs(a - b)) <= 1e-9 * scale, key
