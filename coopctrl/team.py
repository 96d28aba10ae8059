"""The offline constants of a team (Remark 3): what every robot agrees on before the task.

:class:`TeamConstants` holds the object model, every grasp transform, the common gains
``D, K``, the load shares ``c`` (16), the internal-force setpoint and, optionally, each robot's
nominal task-space inertia (:func:`grasp_frame_inertia`). A controller
(:mod:`coopctrl.controllers`) is built from these and its robot's own measurements only.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ._validation import positive_vector
from .errors import ConfigurationError, DimensionError, NonFiniteInputError
from .grasp import grasp_matrix, internal_force_projector
from .object import RigidObject, check_grasp_transform
from .robot import MobileManipulator
from .sharing import load_shares

__all__ = ["MIN_GRASP_DISTANCE", "TeamConstants", "grasp_frame_inertia"]


#: Two grasps closer than this [m] are one point held twice (refused by :class:`TeamConstants`).
MIN_GRASP_DISTANCE = 1e-3


@dataclass(frozen=True)
class TeamConstants:
    """The constants every robot of the team agrees on before the task (Remark 3).

    Attributes:
        object: the object model (mass, inertia).
        grasps: per robot, the pose of its grasp frame in the object's (centre-of-mass) frame,
            ``T_oi`` (``pin.SE3``); leader first.
        D: damping gains, diagonal of ``D`` (6,) or a scalar [1/s].
        K: stiffness gains, diagonal of ``K`` (6,) or a scalar [1/s^2].
        c: load shares (N,), positive, summing to one (16).
        internal_wrench: internal-force setpoint ``F_hat`` (6N,), each robot's block
            ``[force; torque]`` in *object* axes [N, N m]; default zero (the paper). Its
            projection ``(I - G^# G) F_hat`` is constant in the object frame, so each robot
            computes it once.
        task_inertias: optional, each robot's nominal task-space inertia ``Lambda_j`` (6, 6) at
            the start, in its grasp frame's axes (:func:`grasp_frame_inertia`). With them every
            robot computes the sampled force loop of the whole team exactly and so designs its
            wrench filter for it; without them each robot assumes the others are like itself.
    """

    object: RigidObject
    grasps: tuple
    D: np.ndarray
    K: np.ndarray
    c: np.ndarray
    internal_wrench: np.ndarray = field(default=None)
    task_inertias: tuple | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.object, RigidObject):
            raise ConfigurationError(f"object must be a RigidObject, got {type(self.object)}")
        grasps = tuple(check_grasp_transform(f"grasps[{i}]", g) for i, g in enumerate(self.grasps))
        for i, a in enumerate(grasps):
            for j, b in enumerate(grasps[:i]):
                if np.linalg.norm(a.translation - b.translation) < MIN_GRASP_DISTANCE:
                    raise ConfigurationError(
                        f"grasps[{i}]: at the point of grasps[{j}] (closer than"
                        f" {MIN_GRASP_DISTANCE * 1e3:g} mm): two hands cannot hold one point"
                    )
        c = load_shares(self.c)
        if c.size != len(grasps):
            raise ConfigurationError(
                f"c must have one entry per grasp ({len(grasps)}), got {c.size}"
            )
        n = len(grasps)
        F_hat = (
            np.zeros(6 * n)
            if self.internal_wrench is None
            else np.asarray(self.internal_wrench, dtype=float)
        )
        if F_hat.shape != (6 * n,):
            raise DimensionError(f"internal_wrench must have shape ({6 * n},), got {F_hat.shape}")
        if not np.all(np.isfinite(F_hat)):
            raise NonFiniteInputError("internal_wrench must be finite")
        object.__setattr__(self, "grasps", grasps)
        object.__setattr__(self, "c", c)
        object.__setattr__(self, "D", positive_vector("D", self.D, 6))
        object.__setattr__(self, "K", positive_vector("K", self.K, 6))
        object.__setattr__(self, "internal_wrench", F_hat)
        if self.task_inertias is not None:
            inertias = tuple(np.array(L, dtype=float) for L in self.task_inertias)
            if len(inertias) != n or any(L.shape != (6, 6) for L in inertias):
                raise DimensionError(f"task_inertias must hold {n} arrays of shape (6, 6)")
            for j, L in enumerate(inertias):
                if not np.all(np.isfinite(L)) or np.linalg.eigvalsh(0.5 * (L + L.T)).min() <= 0:
                    raise ConfigurationError(
                        f"task_inertias[{j}] must be finite, symmetric positive definite"
                    )
            object.__setattr__(self, "task_inertias", inertias)

    @property
    def n_robots(self) -> int:
        """Team size N."""
        return len(self.grasps)

    def internal_wrench_object_frame(self) -> np.ndarray:
        """``(I - G^# G) F_hat`` (6N,) with ``G`` of the offsets in object axes."""
        G = grasp_matrix([g.translation for g in self.grasps])
        return internal_force_projector(G) @ self.internal_wrench


def grasp_frame_inertia(robot: MobileManipulator, q: np.ndarray) -> np.ndarray:
    """A robot's task-space inertia ``Lambda`` (6, 6) at ``q`` in its grasp frame's axes: the
    value to share as :attr:`TeamConstants.task_inertias` before the task."""
    terms = robot.update(q, np.zeros(robot.nv))
    X = np.zeros((6, 6))
    X[:3, :3] = X[3:, 3:] = terms.pose.rotation
    return X.T @ terms.Lambda @ X
