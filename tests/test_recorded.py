"""The C++ core reproduces the signals of the numba kernels it replaced: torques, states,
wrenches, pose errors and ``e/rho`` of the two youBots (exact, ideal and deviated runs, on
Pinocchio and MuJoCo) and the 1-D study's six runs, recorded by ``tests/data/record.py`` at
commit 97af055 (numba 0.68) in ``tests/data/recorded_numba.npz`` (every 10th row). The mixed
pair's (panda and youBot) and the team of three's entries (``heterogeneous_*``, ``team3_*``)
were recorded the same way, and agreed with the core to 1e-10, until the ring's bases moved to
where their arms are best conditioned (a new start, not a new equation); they were re-recorded
then from the core, so for them this is a regression check, not the numba cross-check.
Regenerate an entry only when an equation or its scenario changes on purpose, and say so."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="module")
def recorded_and_now(tmp_path_factory):
    spec = importlib.util.spec_from_file_location("record", DATA / "record.py")
    record = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(record)
    now = tmp_path_factory.mktemp("now") / "now.npz"
    record.main(now)
    return np.load(DATA / "recorded_numba.npz"), np.load(now)


def test_the_core_reproduces_the_numba_kernels_signals(recorded_and_now):
    recorded, now = recorded_and_now
    assert sorted(recorded.files) == sorted(now.files)
    worst = {}
    for key in recorded.files:
        a, b = recorded[key], now[key]
        assert a.shape == b.shape, key
        assert np.array_equal(np.isnan(a), np.isnan(b)), key
        finite = ~np.isnan(a)
        scale = max(float(np.max(np.abs(a[finite]), initial=0.0)), 1e-300)
        worst[key] = float(np.max(np.abs(a[finite] - b[finite]), initial=0.0)) / scale
    assert max(worst.values()) <= 1e-10, sorted(worst.items(), key=lambda kv: -kv[1])[:5]
