"""Robots from a URDF (``robot_from_urdf``): against example-robot-data's own models, refused
where a robot cannot be one, and held still by the posture task on a fixed base."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from _own_robots import OFFSET, TILTED, xarm7_on_a_table

import coopctrl as cc
from coopctrl import ConfigurationError, UnknownFrameError, UnknownRobotError
from coopctrl.robots import ARM_BASE, FixedBase, example_robot_urdf, robot_from_urdf


def _erd_model(name: str) -> pin.Model:
    """example-robot-data's own model of ``name``, through its own loader."""
    import example_robot_data

    return example_robot_data.load(name).model


def test_a_fixed_base_arm_is_example_robot_datas_arm_placed_in_the_world():
    """The xArm 7 on a tilted base against example-robot-data's xArm 7 at its own root: the
    same joint-space inertia, the gravity torques of the world's gravity seen in the root's axes,
    and the grasp frame at ``T_base * T_root_tool * T_offset`` with its Jacobian rotated."""
    robot = xarm7_on_a_table("a/")
    erd = _erd_model("xarm7")
    erd.gravity = pin.Motion(np.concatenate([TILTED.rotation.T @ erd.gravity.linear, np.zeros(3)]))
    data, tool = erd.createData(), erd.getFrameId("link_eef")
    rng = np.random.default_rng(0)
    for _ in range(5):
        q, v = rng.uniform(-1.5, 1.5, 7), rng.uniform(-1.0, 1.0, 7)
        t = robot.update(q, v)
        pin.computeAllTerms(erd, data, q, v)
        pin.updateFramePlacements(erd, data)
        assert np.allclose(t.M, np.triu(data.M) + np.triu(data.M, 1).T, atol=1e-12)
        assert np.allclose(t.h, data.nle, atol=1e-10)
        pose = TILTED * data.oMf[tool] * OFFSET
        assert np.allclose(t.rotation, pose.rotation, atol=1e-12)
        assert np.allclose(t.translation, pose.translation, atol=1e-12)
        J_local = pin.getFrameJacobian(erd, data, tool, pin.LOCAL)  # the tool's own axes
        J_grasp = OFFSET.inverse().toActionMatrix() @ J_local  # the grasp's own axes
        R = pose.rotation
        assert np.allclose(t.J, np.vstack([R @ J_grasp[:3], R @ J_grasp[3:]]), atol=1e-10)
    assert not robot.has_planar_base
    assert [robot.model.names[j] for j in (1, 7)] == ["a/joint1", "a/joint7"]
    assert robot.model.existFrame("a/grasp")


def test_a_shipped_arm_is_the_same_robot_from_its_urdf():
    """``load_robot("ur5")`` and ``robot_from_urdf`` of its URDF on the same base: one assembly
    (the base's joints first, ``q[:3]`` its planar pose), the same terms to the bit."""
    shipped = cc.load_robot("ur5", "u/")
    own = robot_from_urdf(example_robot_urdf("ur5"), "tool0", base=ARM_BASE, prefix="u/",
                          visuals="capsules", q_home=shipped.q_home[3:])  # fmt: skip
    assert own.has_planar_base and shipped.has_planar_base
    assert [own.model.names[j] for j in range(own.model.njoints)] == [
        shipped.model.names[j] for j in range(shipped.model.njoints)
    ]
    rng = np.random.default_rng(1)
    for _ in range(3):
        q, v = rng.uniform(-1.0, 1.0, shipped.nq), rng.uniform(-1.0, 1.0, shipped.nv)
        a, b = shipped.update(q, v), own.update(q, v)
        assert np.array_equal(a.M, b.M) and np.array_equal(a.h, b.h)
        assert np.array_equal(a.J, b.J) and np.array_equal(a.Lambda, b.Lambda)
    assert np.array_equal(own.q_home, shipped.q_home)
    assert np.array_equal(own.effort_limit, shipped.effort_limit)


def test_locked_joints_are_held_where_q_home_puts_them():
    """The panda with its fingers locked at 3 cm each: the locked model's inertia is example-
    robot-data's with the fingers there (the arm's block of it)."""
    fingers = ("panda_finger_joint1", "panda_finger_joint2")
    robot = robot_from_urdf(example_robot_urdf("panda"), "panda_hand_tcp", locked_joints=fingers,
                            q_home={"panda_finger_joint1": 0.03, "panda_finger_joint2": 0.03,
                                    "panda_joint4": -2.0})  # fmt: skip
    assert robot.nv == 7 and robot.q_home[3] == -2.0
    erd = _erd_model("panda")
    q = np.concatenate([robot.q_home, [0.03, 0.03]])
    data = erd.createData()
    pin.crba(erd, data, q)
    M = np.triu(data.M) + np.triu(data.M, 1).T
    assert np.allclose(robot.update(robot.q_home, np.zeros(7)).M, M[:7, :7], atol=1e-12)


def _urdf(tmp_path, joint: str, name: str = "arm.urdf") -> str:
    """A two-link arm whose second joint is ``joint`` (its XML)."""
    text = f"""<robot name="arm">
  <link name="root"/>
  <link name="upper"><inertial><mass value="1"/><origin xyz="0 0 0.2"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.001" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="lower"><inertial><mass value="1"/><origin xyz="0 0 0.2"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.001" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><geometry><mesh filename="package://nowhere/lower.stl"/></geometry></visual></link>
  <joint name="shoulder" type="revolute"><parent link="root"/><child link="upper"/>
    <axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="40" velocity="2"/></joint>
  {joint}
</robot>"""
    path = tmp_path / name
    path.write_text(text)
    return str(path)


ELBOW = """<joint name="elbow" type="revolute"><parent link="upper"/><child link="lower"/>
    <origin xyz="0 0 0.4"/><axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="{effort}"
    velocity="2"/></joint>"""


def test_bad_robots_are_refused_naming_the_joint_or_the_key(tmp_path):
    urdf = _urdf(tmp_path, ELBOW.format(effort=20))
    with pytest.raises(ConfigurationError, match="urdf: no file"):
        robot_from_urdf(tmp_path / "none.urdf", "lower")
    with pytest.raises(UnknownFrameError, match=r"tool_frame 'hand' is not in arm.urdf; links:"):
        robot_from_urdf(urdf, "hand", visuals="none")
    with pytest.raises(ConfigurationError, match=r"visuals: the meshes of .* cannot be loaded"):
        robot_from_urdf(urdf, "lower")
    assert robot_from_urdf(urdf, "lower", visuals="capsules").nv == 2
    with pytest.raises(ConfigurationError, match="locked_joints: no joint 'wrist'"):
        robot_from_urdf(urdf, "lower", visuals="none", locked_joints=("wrist",))
    with pytest.raises(ConfigurationError, match="effort_limits: no joint 'wrist'"):
        robot_from_urdf(urdf, "lower", visuals="none", effort_limits={"wrist": 3.0})
    with pytest.raises(ConfigurationError, match=r"q_home must be 2 finite numbers"):
        robot_from_urdf(urdf, "lower", visuals="none", q_home=[0.0, 0.0, 0.0])
    with pytest.raises(ConfigurationError, match=r"q_home must be 2 finite numbers"):
        robot_from_urdf(urdf, "lower", visuals="none", q_home=["up", "down"])
    with pytest.raises(ConfigurationError, match=r"q_home\['elbow'\] must be a number"):
        robot_from_urdf(urdf, "lower", visuals="none", q_home={"elbow": "up"})
    with pytest.raises(ConfigurationError, match="base must be a FixedBase or a BaseSpec"):
        robot_from_urdf(urdf, "lower", visuals="none", base=pin.SE3.Identity())
    with pytest.raises(ConfigurationError, match=r"FixedBase\.pose must be a pinocchio\.SE3"):
        FixedBase(np.eye(4))
    # the tool on the upper link: the elbow moves nothing the robot holds
    with pytest.raises(ConfigurationError, match=r"joint 'elbow' of arm\.urdf does not move"):
        robot_from_urdf(urdf, "upper", visuals="none")
    assert robot_from_urdf(urdf, "upper", visuals="none", locked_joints=("elbow",)).nv == 1
    with pytest.raises(ConfigurationError, match="'panda_finger_joint1', 'panda_finger_joint2'"):
        robot_from_urdf(example_robot_urdf("panda"), "panda_hand_tcp")
    with pytest.raises(UnknownRobotError, match="'xarm9' is not an example-robot-data robot"):
        example_robot_urdf("xarm9")


def test_a_joint_without_effort_limits_is_refused_unless_given(tmp_path):
    urdf = _urdf(tmp_path, ELBOW.format(effort=0))
    with pytest.raises(ConfigurationError, match=r"effort_limits: joint 'elbow' of arm\.urdf"):
        robot_from_urdf(urdf, "lower", visuals="none")
    robot = robot_from_urdf(urdf, "lower", visuals="none", effort_limits={"elbow": 15.0})
    assert robot.effort_limit.tolist() == [40.0, 15.0]


@pytest.mark.parametrize(
    "joint, kind",
    [
        ('<joint name="elbow" type="floating"><parent link="upper"/><child link="lower"/>'
         "</joint>", "JointModelFreeFlyer"),
        ('<joint name="elbow" type="planar"><parent link="upper"/><child link="lower"/>'
         '<axis xyz="0 0 1"/><limit effort="1" velocity="1"/></joint>', "JointModelPlanar"),
    ],
)  # fmt: skip
def test_a_floating_or_planar_joint_is_refused(tmp_path, joint, kind):
    urdf = _urdf(tmp_path, joint)
    with pytest.raises(ConfigurationError, match=f"joint 'elbow' of arm.urdf is a {kind}"):
        robot_from_urdf(urdf, "lower", visuals="none")


def test_a_wheeled_base_is_refused_naming_its_wheels():
    """TIAGo's URDF (without its hand): its wheels and head do not move its arm's tool."""
    with pytest.raises(ConfigurationError, match=r"joints .*wheel.* do not move"):
        robot_from_urdf(example_robot_urdf("tiago_no_hand"), "arm_tool_link", visuals="none")


def test_the_posture_of_a_fixed_arm_holds_its_first_configuration():
    """ObjectFollowingPosture on a robot without a planar base: ``tau_in = h + M (kp (q0 - q) -
    kd v)`` with ``q0`` the first call's configuration, whatever the object does afterwards
    (against Pinocchio's ``rnea``, ``crba``)."""
    robot = xarm7_on_a_table()
    task = cc.ObjectFollowingPosture(kp=25.0, kd=10.0)
    q0 = robot.q_home.copy()
    robot.update(q0, np.zeros(7))
    task.torque(robot, np.zeros(3), np.eye(3), np.zeros(6))
    rng = np.random.default_rng(2)
    model, data = robot.model, robot.model.createData()
    for _ in range(3):
        q, v = q0 + rng.uniform(-0.2, 0.2, 7), rng.uniform(-0.5, 0.5, 7)
        robot.update(q, v)
        p_o, R_o = rng.normal(size=3), pin.exp3(rng.normal(size=3))  # the object moved
        tau = task.torque(robot, p_o, R_o, rng.normal(size=6))
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        expected = pin.rnea(model, data, q, v, np.zeros(7)) + M @ (25.0 * (q0 - q) - 10.0 * v)
        assert np.allclose(tau, expected, atol=1e-9)


def test_two_arms_of_one_urdf_with_their_prefixes_form_a_closed_chain():
    """Two xArm 7 facing each other across a table hold a box: the plant accepts them (each its
    own prefix) and holds them still at the start."""
    box = cc.RigidObject.box(1.0, (0.3, 0.15, 0.1))
    arms = []
    for prefix, x, yaw in (("l/", -0.55, 0.0), ("f/", 0.55, math.pi)):
        base = FixedBase(pin.SE3(pin.rpy.rpyToMatrix(0.0, 0.0, yaw), np.array([x, 0.0, 0.0])))
        arms.append(robot_from_urdf(example_robot_urdf("xarm7"), "link_eef", base=base,
                                    prefix=prefix, q_home={"joint2": 0.3, "joint4": 1.2,
                                                           "joint6": 0.9}))  # fmt: skip
    grasps = [
        pin.SE3(pin.rpy.rpyToMatrix(0.0, math.pi / 2, 0.0), np.array([-0.15, 0.0, 0.0])),
        pin.SE3(pin.rpy.rpyToMatrix(0.0, -math.pi / 2, 0.0), np.array([0.15, 0.0, 0.0])),
    ]
    plant = cc.sim.ClosedChainPlant(arms, box, grasps)
    plant.initial_state(pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.35])), [a.q_home for a in arms])
    assert plant.grasp_error() < 1e-9
    plant.check_hold_efforts()


def test_the_grasp_ik_holds_the_joints_it_is_told_to_and_refuses_bad_indices():
    """``solve_grasp_ik(held=...)``: a holonomic base stays at its guess, the arm reaches."""
    from coopctrl.ik import solve_grasp_ik

    robot = cc.load_robot("panda")
    guess = robot.q_home.copy()
    guess[:3] = (0.1, -0.2, 0.3)
    robot.update(guess, np.zeros(robot.nv))
    target = pin.SE3(robot.terms.pose) * pin.SE3(pin.exp3(np.array([0.0, 0.2, 0.0])),
                                                 np.array([0.05, 0.0, 0.05]))  # fmt: skip
    q = solve_grasp_ik(robot, target, guess, held=(0, 1, 2))
    assert np.array_equal(q[:3], guess[:3])
    robot.update(q, np.zeros(robot.nv))
    assert np.allclose(robot.terms.translation, target.translation, atol=1e-8)
    for bad in ((10,), (-1,), (True,), (0.5,)):
        with pytest.raises(ConfigurationError, match=r"held: velocity indices in \[0, 10\)"):
            solve_grasp_ik(robot, target, guess, held=bad)
