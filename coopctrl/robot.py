"""A mobile manipulator and its task-space dynamics at the grasp frame, from Pinocchio.

For robot i, at its grasp frame, in world-aligned axes (``pin.LOCAL_WORLD_ALIGNED``), the joint
dynamics ``M qdd + h = tau + J^T F`` become the task-space dynamics (8)::

    Lambda xdd + mu + p = U + F,     xdd = J qdd + dJv  (classical acceleration)
    Lambda = (J M^-1 J^T)^-1,  Jbar = M^-1 J^T Lambda,
    p = Jbar^T g,  mu = Jbar^T (h - g) - Lambda dJv

with ``h`` the nonlinear effects (Coriolis, centrifugal, gravity) and ``g`` the gravity torques.
"""

from __future__ import annotations

import math

import eigenpy
import numpy as np
import pinocchio as pin

from .errors import DimensionError, NonFiniteInputError, UnknownFrameError

__all__ = ["MobileManipulator", "TaskSpaceTerms"]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_LLT_OK = eigenpy.ComputationInfo.Success


class TaskSpaceTerms:
    """The terms of (8) at the grasp frame, for one state ``(q, v)``.

    A robot owns one instance and overwrites it at every :meth:`MobileManipulator.update`, as
    Pinocchio does with its ``Data``: the arrays are valid until the next update of that robot;
    copy what you keep. ``M``, ``h`` and ``g`` are views of the robot's Pinocchio data.

    Attributes:
        q: configuration (nq,) [m, rad]; the array passed to ``update``.
        v: joint velocity (nv,) [m/s, rad/s]; the array passed to ``update``.
        M: joint-space inertia (nv, nv) [kg, kg m, kg m^2].
        h: nonlinear effects ``C(q, v) v + g(q)`` (nv,) [N, N m].
        g: gravity torques ``g(q)`` (nv,) [N, N m].
        J: grasp-frame Jacobian (6, nv), world-aligned: ``[v; w] = J v``.
        dJv: classical drift ``dJ v`` (6,) [m/s^2, rad/s^2]: ``xdd = J qdd + dJv``.
        Lambda: task-space inertia ``(J M^-1 J^T)^-1`` (6, 6), (8).
        JbarT: ``Jbar^T = Lambda J M^-1`` (6, nv); ``Jbar`` is its transpose.
        mu: ``Jbar^T (h - g) - Lambda dJv`` (6,) [N, N m], (8).
        p: ``Jbar^T g`` (6,) [N, N m], (8).
        pose: the grasp frame in the world (``pin.SE3``).
        twist: grasp-frame velocity ``[v; w]`` (6,) [m/s, rad/s], world axes.
        singular: whether ``Lambda`` was damped at this state (see
            :attr:`MobileManipulator.singular_rcond`).
    """

    __slots__ = (
        "J",
        "JbarT",
        "Lambda",
        "M",
        "dJv",
        "g",
        "h",
        "mu",
        "p",
        "pose",
        "q",
        "singular",
        "twist",
        "v",
    )

    @property
    def Jbar(self) -> np.ndarray:
        """Dynamically consistent inverse ``Jbar = M^-1 J^T Lambda`` (nv, 6)."""
        return self.JbarT.T

    @property
    def N(self) -> np.ndarray:
        """Null-space projector ``N = I - Jbar J`` (nv, nv); null-space torques are ``N^T tau_in``.

        Computed on access (controllers apply ``N^T`` without forming it).
        """
        return np.eye(self.J.shape[1]) - self.JbarT.T @ self.J


class MobileManipulator:
    """A robot (Pinocchio model + data) with a grasp frame and its task-space terms.

    Args:
        model: the Pinocchio model (a holonomic base and an arm, or any fixed-base chain).
        grasp_frame: name of the frame where the object is held.
        name: a label (the robot kind, e.g. ``"youbot"``).
        visual_model: optional ``pin.GeometryModel`` for drawing.
        q_home: a reference configuration (nq,), e.g. for the null-space posture; default the
            neutral configuration.

    Raises:
        UnknownFrameError: ``grasp_frame`` is not a frame of ``model`` (the message lists them).
    """

    def __init__(
        self,
        model: pin.Model,
        grasp_frame: str,
        name: str = "robot",
        visual_model: pin.GeometryModel | None = None,
        q_home: np.ndarray | None = None,
    ) -> None:
        if not model.existFrame(grasp_frame):
            names = ", ".join(f.name for f in model.frames)
            raise UnknownFrameError(
                f"grasp_frame {grasp_frame!r} is not in the model; frames: {names}"
            )
        self.model = model
        self.data = model.createData()
        self.name = name
        self.visual_model = visual_model
        self.grasp_frame = model.getFrameId(grasp_frame)
        q_home = pin.neutral(model) if q_home is None else np.array(q_home, dtype=float)
        if q_home.shape != (model.nq,):
            raise DimensionError(f"q_home must have shape ({model.nq},), got {q_home.shape}")
        self.q_home = pin.normalize(model, q_home)  # unit (cos, sin) of continuous joints
        self.terms = TaskSpaceTerms()
        #: ``J M^-1 J^T`` is near singular when its Cholesky factorisation fails or its
        #: reciprocal condition estimate falls below this: ``Lambda`` is then
        #: ``(J M^-1 J^T + d tr/6 I)^-1`` with ``d = damping`` (a damped least-squares
        #: inverse), ``terms.singular`` is set and the state counted in ``singular_steps``.
        self.singular_rcond = 1e-7
        self.damping = 1e-4
        self.singular_steps = 0
        self._llt_M = eigenpy.LLT(model.nv)  # Cholesky of M
        self._llt = eigenpy.LLT(6)  # Cholesky of J M^-1 J^T
        self._eye6 = np.eye(6)

    @property
    def nq(self) -> int:
        """Size of the configuration vector."""
        return self.model.nq

    @property
    def nv(self) -> int:
        """Number of degrees of freedom (size of the velocity vector)."""
        return self.model.nv

    @property
    def effort_limit(self) -> np.ndarray:
        """Joint effort limits (nv,) [N, N m], from the model."""
        return self.model.effortLimit

    def check_state(self, q: np.ndarray, v: np.ndarray) -> None:
        """Raise if ``q``/``v`` have the wrong shape or hold NaN/inf."""
        if q.shape != (self.model.nq,) or v.shape != (self.model.nv,):
            raise DimensionError(
                f"q must have shape ({self.model.nq},) and v ({self.model.nv},);"
                f" got {q.shape} and {v.shape}"
            )
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
            raise NonFiniteInputError("q and v must be finite")

    def update(self, q: np.ndarray, v: np.ndarray) -> TaskSpaceTerms:
        """Compute the task-space terms (8) at the grasp frame for the state ``(q, v)``.

        One ``computeAllTerms`` (M, h, g, joint Jacobians, and the zero-acceleration kinematics
        whose frame acceleration is the classical drift ``dJ v``), a Cholesky factorisation of
        ``M`` (for ``M^-1 J^T``) and one of the 6 x 6 ``J M^-1 J^T``; no explicit inverse.

        Args:
            q: configuration (nq,).
            v: velocity (nv,).

        Returns:
            :attr:`terms`, overwritten (see :class:`TaskSpaceTerms`).

        Raises:
            DimensionError: wrong sizes. NonFiniteInputError: NaN or inf in ``q`` or ``v``.
        """
        try:
            finite = math.isfinite(q.dot(q) + v.dot(v))  # one cheap check for NaN and inf
        except (AttributeError, ValueError):
            finite = False
        if not finite or q.shape != (self.model.nq,) or v.shape != (self.model.nv,):
            self.check_state(np.asarray(q, dtype=float), np.asarray(v, dtype=float))
        model, data, fid = self.model, self.data, self.grasp_frame
        pin.computeAllTerms(model, data, q, v)
        J = pin.getFrameJacobian(model, data, fid, _LWA)  # also places data.oMf[fid]
        dJv = pin.getFrameClassicalAcceleration(model, data, fid, _LWA).vector
        self._llt_M.compute(data.M)
        MinvJT = self._llt_M.solve(J.T)
        llt = self._llt
        A = J @ MinvJT
        llt.compute(A)
        if llt.info() != _LLT_OK or llt.rcond() < self.singular_rcond:  # near singular: damp
            A = A + self.damping * np.trace(A) / 6.0 * self._eye6
            llt.compute(A)
            self.singular_steps += 1
            t_singular = True
        else:
            t_singular = False
        Lam = llt.solve(self._eye6)
        JbarT = llt.solve(MinvJT.T)
        g = data.g
        p = JbarT @ g
        t = self.terms
        t.q, t.v, t.M, t.h, t.g = q, v, data.M, data.nle, g
        t.J, t.dJv, t.Lambda, t.JbarT, t.p = J, dJv, Lam, JbarT, p
        t.mu = JbarT @ data.nle - p - Lam @ dJv
        t.pose = data.oMf[fid]
        t.singular = t_singular
        t.twist = pin.getFrameVelocity(model, data, fid, _LWA).vector
        return t

    def __repr__(self) -> str:
        frame = self.model.frames[self.grasp_frame].name
        return f"MobileManipulator({self.name!r}, nq={self.nq}, nv={self.nv}, grasp={frame!r})"
