"""The compiled kernels of coopctrl._kernels against independent references: Pinocchio's SO(3)
maps, numpy's linear algebra, the law on floats against the same law on arrays."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

import coopctrl
from coopctrl import _kernels as kern
from coopctrl import load_robot

seeds = st.integers(0, 100_000)


def _rotation(rng, angle=None):
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = rng.uniform(0.0, np.pi) if angle is None else angle
    return pin.exp3(angle * axis)


@given(
    seed=seeds,
    angle=st.one_of(
        st.floats(0.0, np.pi),
        st.floats(0.0, 1e-4),  # the series branch near the identity
        st.floats(np.pi - 1e-3, np.pi),  # the diagonal branch near pi
        st.just(np.pi),
    ),
)
def test_log3_of_product_is_pinocchios_log3(seed, angle):
    rng = np.random.default_rng(seed)
    B = _rotation(rng)
    R = _rotation(rng, angle)
    A = R @ B
    out = np.full(6, np.nan)
    kern.log3_of_product_bt(A, B, out, 3)
    w = out[3:]
    assert np.all(np.isnan(out[:3]))  # only its slot is written
    assert np.linalg.norm(w) <= np.pi + 1e-9
    assert np.allclose(pin.exp3(w), A @ B.T, atol=1e-9)  # a logarithm of A B^T
    if angle < np.pi - 1e-6:  # away from the antipodal ambiguity it is *the* logarithm
        assert np.allclose(w, pin.log3(A @ B.T), atol=1e-8)


@given(seed=seeds, scale=st.sampled_from([0.0, 1e-9, 1e-5, 0.3, 2.0, 3.1]))
def test_exp3_times_and_the_se3_euler_step(seed, scale):
    rng = np.random.default_rng(seed)
    w = scale * rng.normal(size=3)
    R = _rotation(rng)
    out = np.empty((3, 3))
    kern.exp3_times(w, R, out)
    assert np.allclose(out, pin.exp3(w) @ R, atol=1e-12)
    p, twist, dt = rng.normal(size=3), rng.normal(size=6), 1e-3
    p_out, R_out = np.empty(3), np.empty((3, 3))
    kern.se3_euler_step(p, R, twist, dt, p_out, R_out)
    assert np.allclose(p_out, p + dt * twist[:3])
    assert np.allclose(R_out, pin.exp3(dt * twist[3:]) @ R, atol=1e-12)


@given(seed=seeds)
def test_object_and_grasp_kernels_against_their_definitions(seed):
    rng = np.random.default_rng(seed)
    R, l, w = _rotation(rng), rng.normal(size=3), rng.normal(size=3)
    A = rng.normal(size=(3, 3))
    I_b = A @ A.T + np.eye(3)
    J = np.empty((6, 6))
    kern.grasp_jacobian(l, J)
    assert np.allclose(J[:3, 3:], -pin.skew(l)) and np.allclose(J[3:, :3], 0.0)
    assert np.allclose(J[:3, :3], np.eye(3)) and np.allclose(J[3:, 3:], np.eye(3))
    drift = np.empty(6)
    kern.grasp_drift(l, w, drift)
    assert np.allclose(drift[:3], np.cross(w, np.cross(w, l))) and not drift[3:].any()
    inv_M = np.empty((6, 6))
    kern.object_inverse_inertia(R, 0.5, np.linalg.inv(I_b), inv_M)
    M = np.zeros((6, 6))
    M[:3, :3], M[3:, 3:] = 2.0 * np.eye(3), R @ I_b @ R.T
    assert np.allclose(inv_M @ M, np.eye(6), atol=1e-10)
    bias = np.empty(6)
    weight = rng.normal(size=3)
    kern.object_bias(R, w, I_b, weight, bias)
    assert np.allclose(bias, np.concatenate([weight, np.cross(w, R @ I_b @ R.T @ w)]))
    # object state from a grasp: the CoM recovered, and the grasp point moves rigidly
    R_oi, l_b, twist = _rotation(rng), rng.normal(size=3), rng.normal(size=6)
    R_o, p_o, xd_o, l_w = np.empty((3, 3)), np.empty(3), np.empty(6), np.empty(3)
    p_i = rng.normal(size=3)
    kern.object_state(R @ R_oi, p_i, twist, R_oi.T.copy(), l_b, R_o, p_o, xd_o, l_w)
    assert np.allclose(R_o, R) and np.allclose(p_o + R @ l_b, p_i) and np.allclose(l_w, R @ l_b)
    assert np.allclose(_J(l_w) @ xd_o, twist)  # (6): the grasp twist is J_oi xd_o


def _J(l):
    J = np.eye(6)
    J[:3, 3:] = -pin.skew(l)
    return J


@given(seed=seeds)
def test_grasp_wrench_and_effort_limits(seed):
    rng = np.random.default_rng(seed)
    R_a, R_b, lam = _rotation(rng), _rotation(rng), rng.normal(size=6)
    out = np.empty(6)
    kern.grasp_wrench(R_a, R_b, lam, out)
    R = R_a @ R_b
    assert np.allclose(out, np.concatenate([R @ lam[:3], R @ lam[3:]]))
    tau, limit = rng.normal(size=9), rng.uniform(0.3, 2.0, 8)
    ratio = np.abs(tau[:8]) / limit
    expected = np.concatenate([np.clip(tau[:8], -limit, limit), tau[8:]])
    peak, over = kern.effort_limits(tau, limit, True)
    assert peak == pytest.approx(ratio.max()) and over == np.count_nonzero(ratio > 1.0)
    assert np.allclose(tau, expected)


@given(seed=seeds, c=st.floats(0.05, 0.95))
def test_the_law_on_floats_is_one_axis_of_the_law_on_arrays(seed, c):
    """The 1-D law (floats) and the 6-D law (arrays) are one compiled source: with diagonal
    matrices, every axis of the array result is the float result on that axis."""
    rng = np.random.default_rng(seed)
    D, K = rng.uniform(1, 5, 6), rng.uniform(1, 50, 6)
    e, xo, xd, xdd, f_int, b, drift, bias = (rng.normal(size=6) for _ in range(8))
    lam, inv_m = rng.uniform(0.5, 5, 6), rng.uniform(0.1, 2, 6)
    U = kern.task_wrench_offset(
        e, xo, xd, xdd, D, K, c, f_int, np.diag(inv_m), b, np.diag(lam), np.eye(6), drift, bias
    )
    G = kern.wrench_feedthrough(np.diag(lam), np.eye(6), np.diag(inv_m))
    for j in range(6):
        args = (e[j], xo[j], xd[j], xdd[j], D[j], K[j], c, f_int[j], inv_m[j], b[j], lam[j])
        u = kern.task_wrench_offset(*args, 1.0, drift[j], bias[j])
        assert isinstance(u, float) and u == pytest.approx(U[j], rel=1e-12, abs=1e-12)
        assert kern.wrench_feedthrough(lam[j], 1.0, inv_m[j]) == pytest.approx(G[j, j])
    assert np.allclose(G - np.diag(np.diag(G)), 0.0)
    xd_a, xdd_a, peak_a = kern.prescribed_performance_rates(0.1 * e, xo, 0.5, -0.2, 2.0, 1.4, 0.999)
    for j in range(6):
        xd_f, xdd_f, _ = kern.prescribed_performance_rates(0.1 * e[j], xo[j], 0.5, -0.2, 2.0, 1.4,
                                                           0.999)  # fmt: skip
        assert xd_f == pytest.approx(xd_a[j], rel=1e-12) and xdd_f == pytest.approx(xdd_a[j])
    assert peak_a == pytest.approx(np.max(np.abs(0.1 * e * 1.4 / 0.5)))


def test_the_estimator_saturates_per_axis_at_its_barrier():
    error = np.array([0.0, 0.1, -0.1, 0.49, -0.6, 0.2])  # rho = 0.5, 1/(1 - w) = 1
    xd, xdd, peak = kern.prescribed_performance_rates(error, np.zeros(6), 0.5, 0.0, 1.0, 1.0, 0.99)
    assert peak == pytest.approx(1.2)
    assert xdd[4] == 0.0 and np.all(xdd[[1, 2, 3, 5]] != 0.0)  # only the axis at the barrier
    assert xd[4] == pytest.approx(-2.0 * np.arctanh(0.99))  # (22) at the clipped xi


@settings(max_examples=30)
@given(seed=seeds, shrink=st.floats(1e-12, 1.0))
@example(seed=0, shrink=1e-12)  # damped
@example(seed=0, shrink=1.0)  # regular
def test_task_space_terms_condition_check_is_numpys(seed, shrink):
    """Damped exactly when the reciprocal 1-norm condition number of ``J M^-1 J^T`` is below
    the threshold; otherwise ``Lambda`` is its inverse."""
    rng = np.random.default_rng(seed)
    nv = 8
    A = rng.normal(size=(nv, nv))
    M = A @ A.T + nv * np.eye(nv)
    J = rng.normal(size=(6, nv))
    J[5] = J[4] + shrink * J[5]  # nearly dependent rows as shrink -> 0
    nle, g, dJv = rng.normal(size=nv), rng.normal(size=nv), rng.normal(size=6)
    Lam, JbarT, mu, p, twist = np.empty((6, 6)), np.empty((6, nv)), *np.empty((3, 6))
    v = rng.normal(size=nv)
    args = (M, J, nle, g, dJv, 1e-7, 1e-4, kern.task_space_work(nv), Lam, JbarT, mu, p, twist)
    status = kern.task_space_terms(np.zeros(nv), v, *args)
    A6 = J @ np.linalg.solve(M, J.T)
    rcond = 1.0 / np.linalg.cond(A6, 1)
    if abs(np.log10(max(rcond, 1e-300) / 1e-7)) > 0.01:  # away from the threshold: numpy's call
        assert status == (1 if rcond < 1e-7 else 0)
    if status == 0:
        assert np.allclose(Lam @ A6, np.eye(6), atol=1e-6 * np.linalg.cond(A6))
    else:
        damped = A6 + 1e-4 * np.trace(A6) / 6 * np.eye(6)
        assert np.allclose(Lam, np.linalg.inv(damped), rtol=1e-6, atol=1e-9 * np.abs(Lam).max())
    assert np.allclose(JbarT, Lam @ J @ np.linalg.inv(M), atol=1e-8 * max(1.0, np.abs(Lam).max()))
    assert np.allclose(twist, J @ v)


def test_task_space_terms_refuses_nan_state_and_indefinite_inertia():
    nv = 3
    args = lambda M: (  # noqa: E731
        M, np.eye(6, nv), np.zeros(nv), np.zeros(nv), np.zeros(6), 1e-7, 1e-4,
        kern.task_space_work(nv), np.empty((6, 6)), np.empty((6, nv)), *np.empty((3, 6)),
    )  # fmt: skip
    assert kern.task_space_terms(np.zeros(nv), np.array([0, np.nan, 0]), *args(np.eye(nv))) == -2
    assert kern.task_space_terms(np.zeros(nv), np.zeros(nv), *args(-np.eye(nv))) == -1


def test_robot_update_names_a_bad_state():
    robot = load_robot("youbot")
    q = robot.q_home.copy()
    q[4] = np.inf
    with pytest.raises(coopctrl.NonFiniteInputError, match="finite"):
        robot.update(q, np.zeros(robot.nv))
    with pytest.raises(
        coopctrl.DimensionError, match=r"q must be a numpy array of shape \(8,\) of real.* got list"
    ):
        robot.update(robot.q_home.tolist(), np.zeros(robot.nv))
    with pytest.raises(coopctrl.DimensionError, match=r"shape \(8,\)"):
        robot.update(robot.q_home[:5], np.zeros(robot.nv))


@given(seed=seeds, turns=st.integers(-3, 3))
def test_planar_base_reference_follows_the_object(seed, turns):
    """The reference base pose, seen from the object's planar frame, is the recorded one; its
    yaw is the equivalent nearest the current yaw; its velocity is the rigid motion's."""
    rng = np.random.default_rng(seed)
    heading = rng.uniform(-np.pi, np.pi)
    R_o = pin.exp3(np.array([0.0, 0.0, heading])) @ pin.exp3(0.2 * rng.normal(size=3) * [1, 1, 0])
    heading = np.arctan2(R_o[1, 0], R_o[0, 0])
    p_o, xd_o = rng.normal(size=3), rng.normal(size=6)
    base_in_object = rng.normal(size=3)
    q = rng.normal(size=8)
    q[2] += 2 * np.pi * turns
    q_ref, v_ref = q.copy(), np.full(8, np.nan)
    kern.planar_base_reference(p_o, R_o, xd_o, q, base_in_object, q_ref, v_ref)
    c, s = np.cos(heading), np.sin(heading)
    d = q_ref[:2] - p_o[:2]
    assert np.allclose([c * d[0] + s * d[1], -s * d[0] + c * d[1]], base_in_object[:2])
    turn = q_ref[2] - q[2]
    assert -np.pi - 1e-12 <= turn <= np.pi + 1e-12
    assert np.isclose(np.cos(q_ref[2] - heading), np.cos(base_in_object[2]))
    assert np.isclose(np.sin(q_ref[2] - heading), np.sin(base_in_object[2]))
    w = np.array([0.0, 0.0, xd_o[5]])
    v_rigid = xd_o[:3] + np.cross(w, np.append(d, 0.0))
    assert np.allclose(v_ref[:3], [v_rigid[0], v_rigid[1], xd_o[5]])
    assert np.all(v_ref[3:] == 0.0) and np.all(q_ref[3:] == q[3:])


def test_the_compiled_core_refuses_what_would_write_out_of_bounds():
    """The C++ core checks the buffers it is handed: a vector where a matrix is expected, a
    step buffer shorter than its layout or a generic law's vectors of different lengths raise,
    naming what was expected, instead of reading or writing past an array."""
    with pytest.raises(ValueError, match="a matrix expected"):
        kern.pose_error(np.zeros(3), np.zeros(9), np.zeros(3), np.eye(3), np.zeros(6))
    with pytest.raises(ValueError, match="6 entries expected, got 3"):
        kern.pose_error(np.zeros(3), np.eye(3), np.zeros(3), np.eye(3), np.zeros(3))
    short = np.zeros(kern.STEP_SIZE - 1)
    constants = np.zeros(kern.CONSTANTS_SIZE)
    with pytest.raises(ValueError, match=f"the step buffer: {kern.STEP_SIZE}"):
        kern.cooperative_prepare(short, constants, np.zeros(0), np.zeros(0), 0.0, 1e-3,
                                 np.eye(3), np.zeros(3), np.zeros(6), np.eye(6), np.zeros(6),
                                 np.zeros(6))  # fmt: skip
    with pytest.raises(ValueError, match="vectors of different lengths: 6 and 3"):
        kern.commanded_acceleration(np.zeros(6), np.zeros(3), 0.0, 0.0, 1.0, 1.0)
    with pytest.raises(TypeError, match="a number or an array of numbers"):
        kern.commanded_acceleration("x", 0.0, 0.0, 0.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="model: a Pinocchio model expected"):
        kern.RobotTerms(object(), object(), 0, *([np.zeros(6)] * 9), np.zeros((30, 9)))
    robot = coopctrl.load_robot("youbot")
    other = pin.buildSampleModelManipulator()
    with pytest.raises(ValueError, match="data: not the data of this model"):
        kern.RobotTerms(robot.model, other.createData(), 0, *([np.zeros(6)] * 9),
                        np.zeros((30, 9)))  # fmt: skip
    with pytest.raises(ValueError, match="q, v: float64 numpy vectors"):
        robot._core.update(np.zeros(3), np.zeros(robot.nv))
    # integer arrays and lists are read as numbers, as numbers are
    got = kern.commanded_acceleration(np.arange(3), [0.0, 1.0, 2.0], 0.0, 0.0, 1.0, np.ones(3))
    assert np.array_equal(got, -2.0 * np.arange(3.0))


@pytest.mark.parametrize("name", coopctrl.ROBOT_NAMES)
@settings(max_examples=30, deadline=None)
@given(seed=seeds, scale=st.sampled_from([0.1, 1.0, 3.0, 10.0]))
def test_configuration_difference_is_pinocchios(name, seed, scale):
    """The compiled ``q1 (-) q0`` of the posture task against ``pin.difference``, on every robot
    (the kinova's continuous joints are (cos, sin) pairs), far apart and close."""
    from coopctrl.robot import joint_table

    model = load_robot(name).model
    rng = np.random.default_rng(seed)
    q0 = pin.integrate(model, pin.neutral(model), rng.normal(scale=scale, size=model.nv))
    q1 = pin.integrate(model, q0, rng.normal(scale=scale, size=model.nv))
    out = np.full(model.nv, np.nan)
    kern.configuration_difference(joint_table(model), q0, q1, out)
    assert np.allclose(out, pin.difference(model, q0, q1), atol=1e-12)


def test_joint_table_refuses_a_joint_it_cannot_difference():
    from coopctrl import ConfigurationError
    from coopctrl.robot import joint_table

    model = pin.Model()
    model.addJoint(0, pin.JointModelSpherical(), pin.SE3.Identity(), "ball")
    with pytest.raises(ConfigurationError, match="'ball'"):
        joint_table(model)


def test_the_core_refuses_a_pinocchio_release_it_was_not_built_against():
    """The core shares Pinocchio's Model and Data types with the pin wheel it was built against:
    under another release coopctrl does not import, and says why and what to do."""
    import subprocess
    import sys

    code = "import pinocchio; pinocchio.__version__ = '0.0.1'; import coopctrl"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode != 0
    assert f"built against Pinocchio {pin.__version__}" in out.stderr
    assert "has 0.0.1: reinstall coopctrl" in out.stderr


def test_a_process_ending_with_a_robot_still_held_prints_nothing():
    """A command that exits while something still holds a robot (a Zenoh callback, a daemon
    thread) ends with its own line only: nanobind's list of "leaked" core objects, which the
    interpreter's teardown leaves to the OS, is not printed after it (it made a one-line error
    of `serve-plant` twenty lines long)."""
    code = (
        "import threading, time\n"
        "from coopctrl.robots import load_robot\n"
        "robot = load_robot('youbot')\n"
        "threading.Thread(target=lambda r=robot: time.sleep(100), daemon=True).start()\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr[-500:]
