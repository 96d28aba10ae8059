"""The impedance law (13)-(17): its simplified form against the literal equations."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from coopctrl import ConfigurationError, ImpedanceLaw, impedance_weights, load_shares


def _skew(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def _random_case(seed):
    rng = np.random.default_rng(seed)
    l_i = rng.uniform(-0.5, 0.5, 3)
    J_oi = np.eye(6)
    J_oi[:3, 3:] = -_skew(l_i)
    A = rng.normal(size=(6, 6))
    M_o = A @ A.T + 6 * np.eye(6)
    B = rng.normal(size=(6, 6))
    Lam = B @ B.T + 6 * np.eye(6)
    return rng, J_oi, M_o, Lam


@given(seed=st.integers(0, 10_000), c=st.floats(0.05, 0.95))
def test_simplified_14_15_equals_the_literal_equations(seed, c):
    rng, J_oi, M_o, Lam = _random_case(seed)
    law = ImpedanceLaw(D=rng.uniform(1, 5, 6), K=rng.uniform(1, 50, 6), c=c)
    err, xd_o, xd_d, xdd_d = (rng.normal(size=6) for _ in range(4))
    F, F_int, b_o, drift, bias = (rng.normal(size=6) for _ in range(5))

    xdd_cmd = law.commanded_acceleration(err, xd_o, xd_d, xdd_d)
    assert np.allclose(xdd_cmd, xdd_d - law.D * (xd_o - xd_d) - law.K * err)

    # literal (15) then (14) then (13), with explicit inverses
    F_d = F_int - np.linalg.inv(J_oi.T) @ (c * (b_o + M_o @ xdd_cmd))
    V_lit = xdd_cmd + np.linalg.solve(M_o, J_oi.T @ (F - F_d))
    U_lit = -F + Lam @ (J_oi @ V_lit + drift) + bias

    V = law.object_acceleration(xdd_cmd, J_oi.T @ F, J_oi.T @ F_int, np.linalg.inv(M_o), b_o)
    U = law.task_wrench(V, F, Lam, J_oi, drift, bias)
    assert np.allclose(V, V_lit, rtol=1e-10, atol=1e-10)
    assert np.allclose(U, U_lit, rtol=1e-10, atol=1e-10)


@given(seed=st.integers(0, 10_000))
def test_wrench_feedthrough_is_dU_dF(seed):
    rng, J_oi, M_o, Lam = _random_case(seed)
    law = ImpedanceLaw(2.0, 1.0, 0.5)
    inv_M_o = np.linalg.inv(M_o)
    xdd_cmd, b_o, drift, bias = (rng.normal(size=6) for _ in range(4))

    def U(F):
        V = law.object_acceleration(xdd_cmd, J_oi.T @ F, 0 * F, inv_M_o, b_o)
        return law.task_wrench(V, F, Lam, J_oi, drift, bias)

    jac = np.column_stack([U(np.eye(6)[j]) - U(np.zeros(6)) for j in range(6)])
    assert np.allclose(law.wrench_feedthrough(Lam, J_oi, inv_M_o), jac, atol=1e-10)


def test_1d_law_on_floats():
    law = ImpedanceLaw(2.0, 1.0, 0.5)
    V = law.object_acceleration(0.3, 1.0, 0.0, 0.5, 0.0)
    assert isinstance(V, float)
    assert pytest.approx(1.5 * 0.3 + 0.5) == V
    assert law.wrench_feedthrough(10.0, 1.0, 0.5) == pytest.approx(4.0)


def test_load_shares_and_weights():
    assert impedance_weights([0.5, 0.5]) == pytest.approx([0.5, 0.5])
    w = impedance_weights([0.2, 0.3, 0.5])
    assert w.sum() == pytest.approx(1.0)
    assert w == pytest.approx([(1.2) / 4, 1.3 / 4, 1.5 / 4])
    with pytest.raises(ConfigurationError, match="sum to 1"):
        load_shares([0.5, 0.6])
    with pytest.raises(ConfigurationError, match="> 0"):
        load_shares([1.5, -0.5])
    with pytest.raises(ConfigurationError, match="one coefficient per robot"):
        load_shares([1.0])


@pytest.mark.parametrize(
    ("D", "K", "c", "match"),
    [(0.0, 1.0, 0.5, "D must"), (1.0, [1.0, -1.0], 0.5, "K must"), (1, 1, 1.2, "c must")],
)
def test_bad_gains(D, K, c, match):
    with pytest.raises(ConfigurationError, match=match):
        ImpedanceLaw(D, K, c)
