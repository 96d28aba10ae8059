"""What a robot does with its redundancy: the null-space torque ``tau_in`` of (9).

A :class:`NullSpaceTask` gives a controller (:mod:`coopctrl.controllers`) its self-motion
torque at every step. :class:`DampedNullSpace` (the default) compensates the nonlinear effects
and damps self-motion; :class:`ObjectFollowingPosture` holds a posture whose planar base follows
the robot's own view of the object (docs/design.md 4.4); :func:`posture_reference` is that
posture's reference where the object is somewhere else (what a design's grasp inverse
kinematics starts from).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod

import numpy as np

from . import _kernels as kern
from ._validation import positive
from .robot import MobileManipulator, joint_table

__all__ = [
    "NullSpaceTask",
    "DampedNullSpace",
    "ObjectFollowingPosture",
    "base_in_object",
    "posture_reference",
]


class NullSpaceTask(ABC):
    """What a robot does with its redundancy: the torque ``tau_in`` of (9)."""

    @abstractmethod
    def torque(
        self, robot: MobileManipulator, p_o: np.ndarray, R_o: np.ndarray, xd_o: np.ndarray
    ) -> np.ndarray | None:
        """``tau_in`` (nv,) at the robot's current terms, or ``None`` for the default of
        :func:`~coopctrl.control.wrench_to_torque`.

        Args:
            robot: the robot, updated at the current state.
            p_o, R_o: the object's CoM position (3,) and rotation (3, 3), as this robot
                measures them.
            xd_o: the object's twist ``[v; w]`` (6,), as this robot measures it.
        """


class DampedNullSpace(NullSpaceTask):
    """Compensate the nonlinear effects in the null space and damp self-motion (the default)."""

    def torque(self, robot, p_o, R_o, xd_o):
        """``None``: :func:`~coopctrl.control.wrench_to_torque`'s ``h - d M v``."""
        return None


class ObjectFollowingPosture(NullSpaceTask):
    """Hold a posture whose base follows the robot's own view of the object (docs/design.md 4.4).

    At the first call the posture is the current configuration and the base pose (x, y, yaw)
    is recorded relative to the object's planar pose (its position and heading). Afterwards
    ``q_ref`` keeps the arm joints and moves the base with the object, ``v_ref`` is the base
    velocity that motion implies (the object's planar twist carried to the base), and
    ``tau_in = h + M (kp (q_ref (-) q) + kd (v_ref - v))`` with the same gains on every joint.
    A robot without a planar base (:attr:`~coopctrl.robot.MobileManipulator.has_planar_base`:
    an arm on a fixed base) holds the posture of its first call (``v_ref = 0``).
    It records its posture at the first call: give each controller its own instance.

    Args:
        kp: stiffness [1/s^2] (per unit inertia).
        kd: damping [1/s].
    """

    def __init__(self, kp: float = 25.0, kd: float = 10.0) -> None:
        self.kp = positive("kp", kp)
        self.kd = positive("kd", kd)
        self._joints = self._error = None
        self._q_ref: np.ndarray | None = None
        self._v_ref: np.ndarray | None = None
        self._base_in_object: np.ndarray | None = None

    def torque(self, robot, p_o, R_o, xd_o):
        """The posture torque; see the class docstring."""
        t = robot.terms
        if self._q_ref is None:  # the base pose (x, y, yaw) in the object's planar frame
            self._q_ref = np.array(t.q, dtype=float)
            self._v_ref = np.zeros(robot.nv)
            # no base to move: the posture stays where it was
            self._base_in_object = base_in_object(robot, t.q, p_o, R_o)
            self._joints = joint_table(robot.model)
            self._error = np.zeros(robot.nv)
        tau_in = np.empty(robot.nv)
        kern.object_following_posture(
            p_o, R_o, xd_o, t.q, t.v, t.h, t.M, self._base_in_object, self._joints, self.kp,
            self.kd, self._q_ref, self._v_ref, self._error, tau_in,
        )  # fmt: skip
        return tau_in


def base_in_object(robot, q: np.ndarray, p_o: np.ndarray, R_o: np.ndarray) -> np.ndarray:
    """A planar base's pose (x, y, yaw) at ``q`` in the object's planar frame (its position
    ``p_o`` and heading from ``R_o``), what :class:`ObjectFollowingPosture` holds; empty
    (0,) for a robot without a planar base."""
    if not robot.has_planar_base:
        return np.zeros(0)
    heading = math.atan2(R_o[1, 0], R_o[0, 0])
    c, s = math.cos(heading), math.sin(heading)
    dx, dy = q[0] - p_o[0], q[1] - p_o[1]
    return np.array([c * dx + s * dy, -s * dx + c * dy, q[2] - heading], dtype=float)


def posture_reference(robot, q_first: np.ndarray, pose_first, pose) -> np.ndarray:
    """:class:`ObjectFollowingPosture`'s ``q_ref`` when the object is at ``pose`` (an SE(3)),
    having recorded ``q_first`` with the object at ``pose_first``: the arm at ``q_first``, a
    planar base carried with the object's planar pose (the compiled posture's arithmetic)."""
    q_first = np.array(q_first, dtype=float)
    q_ref = q_first.copy()
    base = base_in_object(robot, q_first, pose_first.translation, pose_first.rotation)
    if base.size:
        kern.planar_base_reference(np.array(pose.translation), np.array(pose.rotation),
                                   np.zeros(6), q_first, base, q_ref,
                                   np.zeros(robot.nv))  # fmt: skip
    return q_ref
