"""Robot models and task-space terms (8)-(9), each against an independent computation."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from _own_robots import OWN_ROBOTS
from hypothesis import given, settings
from hypothesis import strategies as st

from coopctrl import (
    DimensionError,
    MobileManipulator,
    NonFiniteInputError,
    UnknownFrameError,
    UnknownRobotError,
    load_robot,
    posture_torque,
    wrench_to_torque,
)
from coopctrl.robots import ROBOT_NAMES

#: the shipped robots and two built from example-robot-data URDFs by robot_from_urdf
ROBOTS = {name: load_robot(name) for name in ROBOT_NAMES} | {
    name: build() for name, build in OWN_ROBOTS.items()
}


def _state(robot, seed):
    rng = np.random.default_rng(seed)
    pin.seed(seed)  # randomConfiguration draws from Pinocchio's own generator
    model = robot.model
    lo = np.maximum(model.lowerPositionLimit, -3.0)
    hi = np.minimum(model.upperPositionLimit, 3.0)
    q = pin.randomConfiguration(model, lo, hi)
    v = rng.uniform(-1.0, 1.0, model.nv)
    return q, v


def _pose(robot, q):
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    return pin.SE3(data.oMf[robot.grasp_frame])


robot_names = st.sampled_from(list(ROBOTS))
seeds = st.integers(0, 2**31 - 1)


@settings(max_examples=12)
@given(name=robot_names, seed=seeds)
def test_jacobian_is_the_derivative_of_the_grasp_pose(name, seed):
    robot = ROBOTS[name]
    q, v = _state(robot, seed)
    J = robot.update(q, v).J.copy()
    eps = 1e-6
    fd = np.empty_like(J)
    for j in range(robot.nv):
        dq = np.zeros(robot.nv)
        dq[j] = eps
        plus = _pose(robot, pin.integrate(robot.model, q, dq))
        minus = _pose(robot, pin.integrate(robot.model, q, -dq))
        fd[:3, j] = (plus.translation - minus.translation) / (2 * eps)
        fd[3:, j] = pin.log3(plus.rotation @ minus.rotation.T) / (2 * eps)
    assert np.allclose(J, fd, atol=1e-6)


@settings(max_examples=12)
@given(name=robot_names, seed=seeds)
def test_the_compiled_pinocchio_pass_is_the_python_bindings_pass(name, seed):
    """``update`` runs Pinocchio in C++ on the robot's own model and data (one crossing); the
    same algorithms called through Pinocchio's Python bindings on a second data give the same
    M (both triangles: C++ fills the upper one only), h, g, frame Jacobian, drift and
    placement, bit for bit."""
    robot = ROBOTS[name]
    q, v = _state(robot, seed)
    terms = robot.update(q, v)
    model, data, frame = robot.model, robot.model.createData(), robot.grasp_frame
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    pin.computeAllTerms(model, data, q, v)
    assert np.array_equal(terms.M, data.M) and np.array_equal(terms.M, terms.M.T)
    assert np.array_equal(terms.h, data.nle) and np.array_equal(terms.g, data.g)
    assert np.array_equal(terms.J, pin.getFrameJacobian(model, data, frame, lwa))
    assert np.array_equal(terms.dJv, pin.getFrameClassicalAcceleration(model, data, frame, lwa))
    assert np.array_equal(terms.pose.homogeneous, data.oMf[frame].homogeneous)
    assert np.allclose(terms.twist, terms.J @ v, rtol=1e-12, atol=1e-12)


@settings(max_examples=12)
@given(name=robot_names, seed=seeds)
def test_drift_is_the_time_derivative_of_J_v(name, seed):
    robot = ROBOTS[name]
    q, v = _state(robot, seed)
    dJv = robot.update(q, v).dJv.copy()
    eps = 1e-6
    Jv = []
    for sign in (1, -1):
        robot.update(pin.integrate(robot.model, q, sign * eps * v), v)
        Jv.append(robot.terms.J @ v)
    assert np.allclose(dJv, (Jv[0] - Jv[1]) / (2 * eps), atol=1e-6)


@settings(max_examples=12)
@given(name=robot_names, seed=seeds)
def test_operational_space_identities(name, seed):
    robot = ROBOTS[name]
    q, v = _state(robot, seed)
    t = robot.update(q, v)
    M = pin.crba(robot.model, robot.model.createData(), q)
    M = np.triu(M) + np.triu(M, 1).T
    assert np.allclose(t.M, M, atol=1e-12)  # computeAllTerms against crba
    Minv = pin.computeMinverse(robot.model, robot.model.createData(), q)
    assert np.allclose(Minv @ M, np.eye(robot.nv), atol=1e-9)
    assert np.allclose(t.Lambda @ (t.J @ np.linalg.solve(M, t.J.T)), np.eye(6), atol=1e-8)
    assert np.allclose(t.Lambda, t.Lambda.T, atol=1e-9)
    assert np.allclose(t.J @ t.Jbar, np.eye(6), atol=1e-9)  # Jbar is a right inverse of J
    assert np.allclose(t.Jbar, np.linalg.solve(M, t.J.T) @ t.Lambda, atol=1e-9)
    assert np.allclose(t.J @ np.linalg.solve(M, t.N.T), 0.0, atol=1e-9)  # J M^-1 N^T = 0
    assert np.allclose(t.N @ t.N, t.N, atol=1e-9)  # a projector
    g = pin.computeGeneralizedGravity(robot.model, robot.model.createData(), q)
    h = pin.rnea(robot.model, robot.model.createData(), q, v, np.zeros(robot.nv))
    assert np.allclose(t.g, g) and np.allclose(t.h, h)
    assert np.allclose(t.p, t.JbarT @ g)
    assert np.allclose(t.mu, t.JbarT @ (h - g) - t.Lambda @ t.dJv, atol=1e-9)
    data = robot.model.createData()  # the twist (J v, compiled) against Pinocchio's frame velocity
    pin.forwardKinematics(robot.model, data, q, v)
    twist = pin.getFrameVelocity(robot.model, data, robot.grasp_frame, pin.LOCAL_WORLD_ALIGNED)
    assert np.allclose(t.twist, twist.vector, atol=1e-12)


def _wrench_as_joint_forces(robot, data, wrench_world):
    """The wrench [f; tau about the grasp origin] (world axes) as aba's per-joint fext."""
    frame = robot.model.frames[robot.grasp_frame]
    p = data.oMf[robot.grasp_frame].translation
    f_world = pin.SE3(np.eye(3), p).act(pin.Force(wrench_world))
    fext = pin.StdVec_Force()
    for _ in range(robot.model.njoints):
        fext.append(pin.Force.Zero())
    fext[frame.parentJoint] = data.oMi[frame.parentJoint].actInv(f_world)
    return fext


@settings(max_examples=12)
@given(name=robot_names, seed=seeds)
def test_task_space_dynamics_8_reproduced_by_aba_with_torques_9(name, seed):
    """aba(q, v, tau(9), F at the grasp) gives Lambda xdd + mu + p = U + F, whatever tau_in."""
    robot = ROBOTS[name]
    rng = np.random.default_rng(seed)
    q, v = _state(robot, seed)
    t = robot.update(q, v)
    U, F = rng.normal(size=6) * 5, rng.normal(size=6) * 5
    tau_in = rng.normal(size=robot.nv) * 5
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    fext = _wrench_as_joint_forces(robot, data, F)
    xdd = []
    for tin in (tau_in, None):
        tau = wrench_to_torque(t, U, tin)
        qdd = pin.aba(robot.model, data, q, v, tau, fext).copy()
        # the external-force conversion agrees with M qdd + h = tau + J^T F
        assert np.allclose(t.M @ qdd + t.h, tau + t.J.T @ F, atol=1e-8)
        xdd.append(t.J @ qdd + t.dJv)
        assert np.allclose(t.Lambda @ xdd[-1] + t.mu + t.p, U + F, atol=1e-7)
    assert np.allclose(xdd[0], xdd[1], atol=1e-8)  # null-space torque does not move the grasp


@pytest.mark.parametrize("name", list(ROBOTS))
def test_jacobian_has_rank_6_at_random_configurations(name):
    robot = ROBOTS[name]
    for seed in range(20):
        q, v = _state(robot, seed)
        s = np.linalg.svd(robot.update(q, v).J, compute_uv=False)
        assert s[-1] > 1e-3, (seed, s)


def test_youbot_masses_and_limits_are_the_datasheets():
    model = ROBOTS["youbot"].model
    masses = {model.names[i]: model.inertias[i].mass for i in range(1, model.njoints)}
    assert masses["base_yaw"] == pytest.approx(20.0 + 0.961)  # base + arm link 0 (fixed)
    for joint, mass in zip(
        [f"arm_joint_{k}" for k in range(1, 6)], [1.390, 1.318, 0.821, 0.769, 0.687]
    ):
        assert masses[joint] == pytest.approx(mass)
    deg = math.pi / 180
    assert model.effortLimit[3:] == pytest.approx([9.5, 9.5, 6.0, 2.0, 1.0])
    assert model.lowerPositionLimit[3:] == pytest.approx(
        [-169 * deg, -65 * deg, -151 * deg, -102 * deg, -167 * deg], abs=1e-5
    )
    assert model.upperPositionLimit[3:] == pytest.approx(
        [169 * deg, 90 * deg, 146 * deg, 102 * deg, 167 * deg], abs=1e-5
    )
    # the tool point is 217.5 mm beyond joint 4 (datasheet)
    data = model.createData()
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    j4 = data.oMi[model.getJointId("arm_joint_4")].translation
    tool = data.oMf[model.getFrameId("grasp")].translation
    assert np.linalg.norm(tool - j4) == pytest.approx(0.2175, abs=1e-3)


def test_prefix_renames_joints_and_frames():
    robot = load_robot("panda", prefix="left/")
    names = [robot.model.names[i] for i in range(1, robot.model.njoints)]
    assert all(n.startswith("left/") for n in names)
    assert all(f.name.startswith("left/") for f in robot.model.frames[1:])
    assert robot.model.frames[robot.grasp_frame].name == "left/grasp"
    assert names[:3] == ["left/base_x", "left/base_y", "left/base_yaw"]
    assert robot.nv == 10  # 3 base + 7 arm, fingers locked


def test_posture_torque_holds_a_still_robot_at_its_reference():
    robot = ROBOTS["kinova"]  # nq != nv: exercises the configuration difference
    q = robot.q_home.copy()
    v = np.zeros(robot.nv)
    robot.update(q, v)
    tau_in = posture_torque(robot, q, kp=100.0, kd=20.0)
    assert np.allclose(tau_in, robot.terms.g)  # at the reference, only gravity remains


def test_bad_input():
    with pytest.raises(UnknownRobotError, match="known robots: youbot, panda, ur5, kinova"):
        load_robot("r2d2")
    with pytest.raises(UnknownRobotError, match=r"robot_from_urdf\(example_robot_urdf\('xarm7'\)"):
        load_robot("xarm7")  # example-robot-data's: the message says how to build it
    robot = ROBOTS["youbot"]
    with pytest.raises(UnknownFrameError, match="frames: universe"):
        MobileManipulator(robot.model, "hand")
    q, v = robot.q_home.copy(), np.zeros(robot.nv)
    with pytest.raises(DimensionError, match=r"q must be a numpy array of shape \(8,\)"):
        robot.update(q[:5], v)
    with pytest.raises(DimensionError):
        robot.update(q, np.zeros(3))
    bad = q.copy()
    bad[4] = np.nan
    with pytest.raises(NonFiniteInputError):
        robot.update(bad, v)
    with pytest.raises(NonFiniteInputError):
        robot.update(q, np.full(robot.nv, np.inf))


def _single_urdf(name: str) -> str:
    """The same mobile manipulator as ``load_robot(name)`` written as ONE URDF: the holonomic
    base's links and joints, then the arm's URDF under a fixed mount joint."""
    import xml.etree.ElementTree as ET

    from coopctrl.robots import _ARMS, ARM_BASE, _example_robot_urdf

    arm = ET.parse(_example_robot_urdf(_ARMS[name][0])).getroot()
    children = {j.find("child").get("link") for j in arm.findall("joint")}
    root = next(
        link.get("name") for link in arm.findall("link") if link.get("name") not in children
    )
    b = ARM_BASE
    a, w, h = b.size
    ixx, iyy, izz = (b.mass / 12 * (w * w + h * h), b.mass / 12 * (a * a + h * h),
                     b.mass / 12 * (a * a + w * w))  # fmt: skip
    lim = b.travel
    base = f"""
  <link name="base_root"/><link name="base_x_link"/><link name="base_y_link"/>
  <link name="mobile_base"><inertial><origin xyz="0 0 0"/><mass value="{b.mass}"/>
    <inertia ixx="{ixx}" iyy="{iyy}" izz="{izz}" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="base_x" type="prismatic"><parent link="base_root"/><child link="base_x_link"/>
    <axis xyz="1 0 0"/><limit lower="{-lim}" upper="{lim}" effort="1" velocity="1"/></joint>
  <joint name="base_y" type="prismatic"><parent link="base_x_link"/><child link="base_y_link"/>
    <axis xyz="0 1 0"/><limit lower="{-lim}" upper="{lim}" effort="1" velocity="1"/></joint>
  <joint name="base_yaw" type="revolute"><parent link="base_y_link"/><child link="mobile_base"/>
    <origin xyz="0 0 {b.height}"/><axis xyz="0 0 1"/>
    <limit lower="-6.3" upper="6.3" effort="1" velocity="1"/></joint>
  <joint name="arm_mount" type="fixed"><parent link="mobile_base"/><child link="{root}"/>
    <origin xyz="{b.mount[0]} {b.mount[1]} {b.mount[2]}"/></joint>"""
    body = "".join(ET.tostring(e, encoding="unicode") for e in arm if e.tag in ("link", "joint"))
    return f'<robot name="{name}_single">{base}{body}</robot>'


@pytest.mark.parametrize("name", ["panda", "ur5", "kinova"])
def test_appended_model_equals_the_same_robot_from_one_urdf(name):
    """The arm appended to the base (pin.appendModel) against the same robot parsed from a
    single URDF: mass matrix, centre of mass and grasp Jacobian at random states. (pin 3.8
    appended a wrong model: M off by 0.13, CoM by 2 mm; hence pin >= 4.1.)"""
    from coopctrl.robots import _ARMS

    robot = load_robot(name)
    single = pin.buildModelFromXML(_single_urdf(name))
    locked = _ARMS[name][2]
    if locked:
        single = pin.buildReducedModel(
            single, [single.getJointId(j) for j in locked], pin.neutral(single)
        )
    assert [single.names[j] for j in range(1, single.njoints)] == [
        robot.model.names[j] for j in range(1, robot.model.njoints)
    ]
    tool = single.getFrameId(_ARMS[name][1])
    d1, d2 = robot.model.createData(), single.createData()
    rng = np.random.default_rng(0)
    pin.seed(0)  # randomConfiguration draws from Pinocchio's own generator
    for _ in range(10):
        q = pin.randomConfiguration(robot.model)
        q[:2] = rng.uniform(-2, 2, 2)
        M1 = pin.crba(robot.model, d1, q)
        M2 = pin.crba(single, d2, q)
        assert np.abs(np.triu(M1) - np.triu(M2)).max() < 1e-12
        assert np.allclose(pin.centerOfMass(robot.model, d1, q),
                           pin.centerOfMass(single, d2, q), atol=1e-12)  # fmt: skip
        J1 = pin.computeFrameJacobian(
            robot.model, d1, q, robot.grasp_frame, pin.LOCAL_WORLD_ALIGNED
        )
        J2 = pin.computeFrameJacobian(single, d2, q, tool, pin.LOCAL_WORLD_ALIGNED)
        assert np.abs(J1 - J2).max() < 1e-12


def test_a_robot_pickles_and_copies_as_a_new_robot_with_its_own_compiled_terms():
    """A robot binds its Pinocchio data to the compiled core; pickled or deep-copied it is
    built again (its own data and core, the same settings), and both compute the same terms
    without touching each other's."""
    import copy
    import pickle

    robot = ROBOTS["youbot"]
    robot.damping = 2e-4
    q, v = _state(robot, 5)
    for other in (pickle.loads(pickle.dumps(robot)), copy.deepcopy(robot)):
        assert other.data is not robot.data and other.damping == 2e-4
        M = robot.update(q, v).Lambda.copy()
        other.update(pin.neutral(other.model), np.zeros(other.nv))
        assert np.array_equal(robot.terms.Lambda, M)
        assert np.array_equal(other.update(q, v).Lambda, M)
    robot.damping = 1e-4
    with pytest.raises(AttributeError):  # the core is bound to them: no silent rebinding
        robot.data = robot.model.createData()


def test_a_model_or_data_changed_after_the_robot_was_built_is_refused_not_a_crash():
    """A resized data.M crashed the process (SIGSEGV/SIGABRT) and a joint added to the model
    gave boost::bad_get; both are a ConfigurationError saying what changed, from update() and
    from a controller's compiled step."""
    from coopctrl import ConfigurationError

    robot = load_robot("youbot", "a/")
    q, v = robot.q_home.copy(), np.zeros(robot.nv)
    robot.update(q, v)
    robot.data.M = np.zeros((3, 3))
    with pytest.raises(ConfigurationError, match="data: resized after the robot was built"):
        robot.update(q, v)
    other = load_robot("youbot", "b/")
    other.model.addJoint(other.model.njoints - 1, pin.JointModelRZ(), pin.SE3.Identity(), "x")
    with pytest.raises(ConfigurationError, match="model: changed after the robot was built"):
        other.update(q, v)
    follower, q1, v1, F = _follower_at_its_compiled_step()
    follower.robot.data.nle = np.zeros(2)
    with pytest.raises(ConfigurationError, match="data: resized"):
        follower.step(3e-3, q1, v1, F)


def _follower_at_its_compiled_step():
    """The two-youBot follower after three steps of a still hold (its next step a compiled
    one), with the state and reading it steps on."""
    from coopctrl.scenarios.youbots3d import Youbots3DConfig, build

    setup = build(Youbots3DConfig(hold=100.0), "exact")
    follower, (q1, v1) = setup.controllers[1], setup.plant.robot_state(1)
    F = setup.plant.last_wrenches[1]
    for n in range(3):
        follower.step(n * 1e-3, q1, v1, F)
    assert follower._compiled.current is not None
    return follower, q1, v1, F


def test_a_state_whose_terms_overflow_is_refused():
    """v = 1e155 is finite, and h, dJv, mu overflowed to inf without an error; it is a
    NonFiniteInputError now, and the next good state is computed as before."""
    from coopctrl import NonFiniteInputError

    robot = load_robot("youbot")
    q = robot.q_home.copy()
    good = robot.update(q, np.full(robot.nv, 0.1)).mu.copy()
    with pytest.raises(NonFiniteInputError, match="overflow at this state"):
        robot.update(q, np.full(robot.nv, 1e155))
    assert np.array_equal(robot.update(q, np.full(robot.nv, 0.1)).mu, good)


def _snapshot(robot) -> dict:
    """Every task-space term and the data's frame placements, copied."""
    t = robot.terms
    names = ("q", "v", "M", "h", "g", "J", "dJv", "Lambda", "JbarT", "mu", "p", "twist",
             "rotation", "translation")  # fmt: skip
    out = {name: np.array(getattr(t, name)) for name in names}
    out["oMf"] = np.array([f.homogeneous for f in robot.data.oMf])
    return out


def test_a_refused_update_leaves_every_term_as_it_was():
    """Issue 36: a refused update() (NaN, an overflowing v, a model changed under the core)
    left q, v and the terms it had written by then (h, J, dJv ... at the refused state); every
    term, and the data's placements, are now bit-equal to the last accepted state's, also
    before any update (the terms at q_home at rest), on the compiled step's path too."""
    from coopctrl import ConfigurationError, NonFiniteInputError

    robot = load_robot("youbot")
    fresh = _snapshot(robot)
    twin = load_robot("youbot")
    twin.update(twin.q_home.copy(), np.zeros(twin.nv))
    assert all(np.array_equal(a, b) for a, b in zip(fresh.values(), _snapshot(twin).values()))
    rng = np.random.default_rng(3)
    q = pin.randomConfiguration(robot.model, -np.ones(robot.nq), np.ones(robot.nq))
    v = rng.normal(size=robot.nv)
    q_nan = q.copy()
    q_nan[4] = np.nan
    for state, before in ((None, fresh), ((q, v), None)):
        if state is not None:
            robot.update(*state)
            before = _snapshot(robot)
        for bad_q, bad_v in ((q_nan, v), (q, np.full(robot.nv, 1e155))):
            with pytest.raises(NonFiniteInputError):
                robot.update(bad_q, bad_v)
            after = _snapshot(robot)
            for name, value in before.items():
                assert np.array_equal(after[name], value), name
    other = load_robot("youbot", "b/")
    other.update(q, v)
    before = _snapshot(other)
    other.model.addJoint(other.model.njoints - 1, pin.JointModelRZ(), pin.SE3.Identity(), "x")
    with pytest.raises(ConfigurationError):
        other.update(q + 0.1 * np.r_[0, 0, 0, 0, np.ones(robot.nq - 4)], -v)
    assert all(np.array_equal(before[k], _snapshot(other)[k]) for k in ("q", "v", "mu", "J"))
    follower, q1, _, F = _follower_at_its_compiled_step()
    before = _snapshot(follower.robot)
    with pytest.raises(NonFiniteInputError):
        follower.step(3e-3, q1, np.full(follower.robot.nv, 1e155), F)
    after = _snapshot(follower.robot)
    assert all(np.array_equal(after[k], before[k]) for k in before)
