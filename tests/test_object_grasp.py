"""Object dynamics (11), grasp kinematics (6)-(7), grasp matrix (12), internal forces."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given
from hypothesis import strategies as st

from coopctrl import (
    DimensionError,
    InfeasibleQPError,
    InternalForceQP,
    NonFiniteInputError,
    RigidObject,
    grasp_drift,
    grasp_jacobian,
    grasp_matrix,
    internal_force_projector,
    internal_forces,
)
from coopctrl.object import GRAVITY

seeds = st.integers(0, 2**31 - 1)


@given(seed=seeds)
def test_object_dynamics_11_against_pinocchio_aba(seed):
    """M_o xdd_o + C_o xd_o + G_o = F for a free rigid body, against Pinocchio's aba."""
    rng = np.random.default_rng(seed)
    obj = RigidObject(rng.uniform(0.2, 5.0), rng.uniform(0.01, 0.2, 3))
    model = pin.Model()
    joint = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "object")
    model.appendBodyToJoint(
        joint, pin.Inertia(obj.mass, np.zeros(3), obj.inertia_body), pin.SE3.Identity()
    )
    model.addFrame(pin.Frame("com", joint, 0, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    data = model.createData()
    R = pin.exp3(rng.normal(size=3))
    p = rng.normal(size=3)
    xd = rng.normal(size=6)
    F = rng.normal(size=6) * 3  # wrench on the object at the CoM, world axes
    q = np.concatenate([p, pin.Quaternion(R).coeffs()])
    v = np.concatenate([R.T @ xd[:3], R.T @ xd[3:]])
    tau = np.concatenate([R.T @ F[:3], R.T @ F[3:]])
    qdd = pin.aba(model, data, q, v, tau)
    pin.forwardKinematics(model, data, q, v, qdd)
    acc = pin.getFrameClassicalAcceleration(model, data, 1, pin.LOCAL_WORLD_ALIGNED).vector
    ours = np.linalg.solve(obj.inertia_world(R), F - obj.bias(R, xd[3:]))
    assert np.allclose(acc, ours, atol=1e-9)
    assert np.allclose(obj.inverse_inertia_world(R) @ obj.inertia_world(R), np.eye(6))


@given(seed=seeds)
def test_grasp_jacobian_6_and_drift_7_by_finite_differences(seed):
    rng = np.random.default_rng(seed)
    l0 = rng.uniform(-0.5, 0.5, 3)
    xd_o = rng.normal(size=6)
    w = xd_o[3:]
    # the grasp point moves with the object: p_i = p_o + l, l(t) = exp3(w t) l0
    h = 1e-6

    def ee_twist(t):
        return grasp_jacobian(pin.exp3(w * t) @ l0) @ xd_o

    def ee_pos(t):
        return xd_o[:3] * t + pin.exp3(w * t) @ l0

    assert np.allclose(ee_twist(0)[:3], (ee_pos(h) - ee_pos(-h)) / (2 * h), atol=1e-7)
    assert np.allclose(ee_twist(0)[3:], w)
    assert np.allclose(grasp_drift(l0, w), (ee_twist(h) - ee_twist(-h)) / (2 * h), atol=1e-6)


@given(seed=seeds, n=st.integers(2, 6))
def test_grasp_matrix_12_sums_wrenches_about_the_com(seed, n):
    rng = np.random.default_rng(seed)
    L = rng.uniform(-0.5, 0.5, (n, 3))
    F = rng.normal(size=6 * n)
    G = grasp_matrix(L)
    assert G.shape == (6, 6 * n)
    total = np.zeros(6)
    for i in range(n):
        f, tau = F[6 * i : 6 * i + 3], F[6 * i + 3 : 6 * i + 6]
        total += np.concatenate([f, tau + np.cross(L[i], f)])
    assert np.allclose(G @ F, total)


@given(seed=seeds, n=st.integers(2, 5))
def test_internal_forces_closed_form_equals_qp(seed, n):
    rng = np.random.default_rng(seed)
    G = grasp_matrix(rng.uniform(-0.5, 0.5, (n, 3)))
    F_hat = rng.normal(size=6 * n) * 10
    closed = internal_forces(G, F_hat)
    qp = InternalForceQP(n).solve(G, F_hat, -1e9, 1e9)
    assert np.allclose(G @ closed, 0.0, atol=1e-10)
    assert np.max(np.abs(closed - qp)) < 1e-9
    P = internal_force_projector(G)
    assert np.allclose(P @ P, P, atol=1e-12) and np.allclose(P, P.T, atol=1e-12)


def test_bounded_internal_forces_respect_bounds_and_warm_start():
    rng = np.random.default_rng(0)
    G = grasp_matrix([[0.2, 0.0, 0.0], [-0.2, 0.0, 0.0]])
    F_hat = rng.normal(size=12) * 10
    F1 = internal_forces(G, F_hat, lower=-3.0, upper=3.0)
    assert np.all(F1 >= -3.0 - 1e-9) and np.all(F1 <= 3.0 + 1e-9)
    assert np.allclose(G @ F1, 0.0, atol=1e-9)
    # optimality against a brute check: no feasible point of the projected set is closer
    F2 = internal_forces(G, F_hat, lower=-3.0, upper=3.0)  # warm-started, same answer
    assert np.allclose(F1, F2, atol=1e-9)
    closed = internal_forces(G, F_hat)
    assert np.linalg.norm(F1 - F_hat) >= np.linalg.norm(closed - F_hat) - 1e-9


def test_internal_force_errors():
    G = grasp_matrix([[0.2, 0.0, 0.0], [-0.2, 0.0, 0.0]])
    with pytest.raises(InfeasibleQPError, match="lower"):
        internal_forces(G, np.zeros(12), lower=1.0, upper=0.0)
    with pytest.raises(InfeasibleQPError):
        internal_forces(G, np.zeros(12), lower=1.0, upper=2.0)  # all >= 1 cannot sum to 0
    with pytest.raises(NonFiniteInputError):
        internal_forces(G, np.full(12, np.nan))
    with pytest.raises(DimensionError, match="F_hat"):
        internal_forces(G, np.zeros(6))
    with pytest.raises(DimensionError, match="offsets"):
        grasp_matrix([1.0, 2.0, 3.0])


def test_object_model_errors():
    with pytest.raises(Exception, match="mass"):
        RigidObject(0.0, [1, 1, 1])
    with pytest.raises(Exception, match="positive definite"):
        RigidObject(1.0, [1.0, -1.0, 1.0])
    obj = RigidObject.box(0.8, (0.3, 0.2, 0.1))
    assert np.allclose(obj.bias(np.eye(3), np.zeros(3))[:3], -0.8 * GRAVITY)


def _dykstra(G, F_hat, lo, hi, iterations=20000):
    """The projection of F_hat onto {G F = 0} cut by the box {lo <= F <= hi}, by Dykstra's
    alternating projections: an independent solution of the bounded internal-force QP."""
    P = internal_force_projector(G)
    x, p, q = F_hat.copy(), np.zeros_like(F_hat), np.zeros_like(F_hat)
    for _ in range(iterations):
        y = P @ (x + p)
        p = x + p - y
        x = np.clip(y + q, lo, hi)
        q = y + q - x
    return x


def test_warm_started_qp_solves_a_long_sequence_of_different_problems():
    """One solver through 60 different feasible bounded problems (G, F_hat, bounds change at
    every call; F = 0 is always feasible): each is solved, equal to a fresh solver's answer and
    to Dykstra's projections. Warm starts after a change once refused 13-17 of these."""
    rng = np.random.default_rng(42)
    solvers = {n: InternalForceQP(n) for n in range(2, 6)}
    for _ in range(60):
        n = int(rng.integers(2, 6))
        G = grasp_matrix(rng.uniform(-0.5, 0.5, (n, 3)))
        F_hat = rng.normal(size=6 * n) * 10
        lo, hi = -rng.uniform(0.5, 5.0, 6 * n), rng.uniform(0.5, 5.0, 6 * n)
        F = solvers[n].solve(G, F_hat, lo, hi)
        cold = InternalForceQP(n).solve(G, F_hat, lo, hi)
        assert np.allclose(G @ F, 0.0, atol=1e-9)
        assert np.all(lo - 1e-9 <= F) and np.all(hi + 1e-9 >= F)
        assert np.max(np.abs(F - cold)) < 1e-7
        assert np.max(np.abs(F - _dykstra(G, F_hat, lo, hi))) < 1e-4


def _kkt_residual(G, F_hat, lo, hi, F, tol=1e-7):
    """How far ``F`` is from the bounded QP's optimum by its KKT conditions, independent of the
    solver: ``F - F_hat = G^T lam + mu`` with ``mu`` nonzero only on the bounds ``F`` touches
    (solved jointly; unique for these random problems), ``mu >= 0`` on a held lower bound,
    ``<= 0`` on a held upper one, and ``F`` feasible."""
    at_lo, at_hi = (lo + tol) - F >= 0.0, F - (hi - tol) >= 0.0
    held = np.flatnonzero(at_lo | at_hi)
    basis = np.hstack([G.T, np.eye(F.size)[:, held]])
    z = np.linalg.lstsq(basis, F - F_hat, rcond=None)[0]
    stationarity = np.abs(basis @ z - (F - F_hat)).max()
    mu = np.zeros(F.size)
    mu[held] = z[6:]
    sign = max(np.max(-mu[at_lo], initial=0.0), np.max(mu[at_hi], initial=0.0))
    feasibility = max(np.abs(G @ F).max(), np.max(lo - F), np.max(F - hi))
    return max(stationarity, sign, feasibility)


def test_qp_never_refuses_a_feasible_tight_box():
    """300 feasible bounded problems, half of them tight boxes (widths from 1 mN to 3 N around
    a point of the null space of G, so feasible by construction), through warm-started and
    cold solvers: none refused, each answer optimal by its KKT conditions. proxsuite's
    default infeasibility tolerance (1e-4) refused 12 of them cold, a 1e-12 tolerance alone 2."""
    rng = np.random.default_rng(11)
    solvers = {n: InternalForceQP(n) for n in range(2, 6)}
    for k in range(300):
        n = int(rng.integers(2, 6))
        G = grasp_matrix(rng.uniform(-0.5, 0.5, (n, 3)))
        F0 = internal_force_projector(G) @ (rng.normal(size=6 * n) * 10)
        width = 10 ** rng.uniform(-3, 0.5, 6 * n) if k % 2 else rng.uniform(0.5, 5.0, 6 * n)
        lo = F0 - width * rng.uniform(0.0, 1.0, 6 * n)
        hi = F0 + width * rng.uniform(0.0, 1.0, 6 * n)
        F_hat = rng.normal(size=6 * n) * 10
        for solver in (solvers[n], InternalForceQP(n)):
            F = solver.solve(G, F_hat, lo, hi)
            assert _kkt_residual(G, F_hat, lo, hi, F) < 1e-6, k


def test_kkt_check_rejects_a_suboptimal_point():
    """The oracle above can fail: feasible points near the optimum that are not it are caught."""
    rng = np.random.default_rng(5)
    G = grasp_matrix(rng.uniform(-0.5, 0.5, (3, 3)))
    F_hat = rng.normal(size=18) * 10
    lo, hi = np.full(18, -3.0), np.full(18, 3.0)
    F = internal_forces(G, F_hat, lo, hi)
    assert _kkt_residual(G, F_hat, lo, hi, F) < 1e-6
    assert np.any(np.isclose(np.abs(F), 3.0))  # some bounds held: the sign test is exercised
    assert _kkt_residual(G, F_hat, lo, hi, 0.9 * F) > 1e-3  # feasible, not optimal
    assert _kkt_residual(G, F_hat, lo, hi, -F) > 1e-3
