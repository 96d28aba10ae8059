"""Robots of example-robot-data the package does not ship, built by ``robot_from_urdf``: the
tests' own robots (an arm bolted to a wall-side table, tilted; an arm on a holonomic base)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from coopctrl.robots import ARM_BASE, FixedBase, example_robot_urdf, robot_from_urdf

#: A tilted mount (a wedge on the table) and an offset grasp: nothing lines up by accident.
TILTED = pin.SE3(pin.rpy.rpyToMatrix(0.2, -0.1, 0.7), np.array([0.3, -0.2, 0.75]))
OFFSET = pin.SE3(pin.rpy.rpyToMatrix(0.0, 0.0, 0.3), np.array([0.0, 0.01, 0.05]))


def xarm7_on_a_table(prefix: str = "") -> object:
    """The xArm 7 on a tilted fixed base, its grasp 5 cm beyond its flange."""
    return robot_from_urdf(
        example_robot_urdf("xarm7"), "link_eef", base=FixedBase(TILTED), grasp_offset=OFFSET,
        prefix=prefix, q_home={"joint2": 0.3, "joint4": 1.2, "joint6": 0.9},
    )  # fmt: skip


def z1_on_a_base(prefix: str = "") -> object:
    """Unitree's Z1 arm (its gripper joint locked) on the holonomic base of the shipped arms."""
    return robot_from_urdf(
        example_robot_urdf("z1"), "link06", base=ARM_BASE, prefix=prefix,
        locked_joints=("jointGripper",), q_home={"joint2": 1.0, "joint3": -1.2},
    )  # fmt: skip


OWN_ROBOTS = {"xarm7 on a table": xarm7_on_a_table, "z1 on a base": z1_on_a_base}
