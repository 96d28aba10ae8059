"""A mobile manipulator and its task-space dynamics at the grasp frame, from Pinocchio.

For robot i, at its grasp frame, in world-aligned axes (``pin.LOCAL_WORLD_ALIGNED``), the joint
dynamics ``M qdd + h = tau + J^T F`` become the task-space dynamics (8)::

    Lambda xdd + mu + p = U + F,     xdd = J qdd + dJv  (classical acceleration)
    Lambda = (J M^-1 J^T)^-1,  Jbar = M^-1 J^T Lambda,
    p = Jbar^T g,  mu = Jbar^T (h - g) - Lambda dJv

with ``h`` the nonlinear effects (Coriolis, centrifugal, gravity) and ``g`` the gravity torques.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from . import _kernels as kern
from ._validation import measurement, nonnegative, positive
from .errors import ConfigurationError, DimensionError, NonFiniteInputError, UnknownFrameError

__all__ = ["MobileManipulator", "TaskSpaceTerms"]

_FLOAT = np.dtype(np.float64)


class TaskSpaceTerms:
    """The terms of (8) at the grasp frame, for one state ``(q, v)``.

    A robot owns one instance and overwrites it at every :meth:`MobileManipulator.update`, as
    Pinocchio does with its ``Data``: the arrays are valid until the next update of that robot;
    copy what you keep. ``M``, ``h`` and ``g`` are views of the robot's Pinocchio data. Before
    the first update they are the terms at ``q_home`` at rest; a refused update leaves every
    term (and the data) as the last accepted state made them.

    Attributes:
        q: configuration (nq,) [m, rad]: a copy of the one passed to ``update``.
        v: joint velocity (nv,) [m/s, rad/s]: a copy of the one passed to ``update``.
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
        rotation: ``pose.rotation`` (3, 3), a view kept for the hot path.
        translation: ``pose.translation`` (3,) [m], likewise.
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
        "rotation",
        "singular",
        "translation",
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
        self._model, self._data = model, model.createData()  # the compiled core binds both
        self.name = name
        self.visual_model = visual_model
        self.grasp_frame = model.getFrameId(grasp_frame)
        q_home = pin.neutral(model) if q_home is None else np.array(q_home, dtype=float)
        if q_home.shape != (model.nq,):
            raise DimensionError(f"q_home must have shape ({model.nq},), got {q_home.shape}")
        self.q_home = pin.normalize(model, q_home)  # unit (cos, sin) of continuous joints
        self.terms = TaskSpaceTerms()
        self.singular_steps = 0
        self._q_shape, self._v_shape = (model.nq,), (model.nv,)
        t = self.terms
        # views of Pinocchio's data (its storage never moves) and arrays filled at each update
        t.M, t.h, t.g = self.data.M, self.data.nle, self.data.g
        t.pose = self.data.oMf[self.grasp_frame]
        t.rotation, t.translation = t.pose.rotation, t.pose.translation
        t.q, t.v = np.zeros(model.nq), np.zeros(model.nv)
        t.J, t.dJv = np.zeros((6, model.nv)), np.zeros(6)
        t.Lambda, t.JbarT = np.zeros((6, 6)), np.zeros((6, model.nv))
        t.mu, t.p, t.twist = np.zeros(6), np.zeros(6), np.zeros(6)
        # Pinocchio's pass and (8) in one compiled call, writing into the arrays above
        self._core = kern.RobotTerms(
            model, self.data, self.grasp_frame, t.q, t.v, t.J, t.dJv, t.Lambda, t.JbarT, t.mu,
            t.p, t.twist, kern.task_space_work(model.nv),
        )  # fmt: skip
        self._core.update(self.q_home, np.zeros(model.nv))  # the terms before any update
        self.singular_rcond = 1e-7
        self.damping = 1e-4

    def __reduce__(self):
        """Pickled (and deep-copied) as what builds it: a new robot with its own data and
        compiled terms, the same settings."""
        frame = self.model.frames[self.grasp_frame].name
        args = (self.model, frame, self.name, self.visual_model, self.q_home)
        state = {"singular_rcond": self.singular_rcond, "damping": self.damping,
                 "singular_steps": self.singular_steps}  # fmt: skip
        return (type(self), args, state)

    def __setstate__(self, state: dict) -> None:
        for name, value in state.items():
            setattr(self, name, value)

    @property
    def singular_rcond(self) -> float:
        """``J M^-1 J^T`` is near singular when its Cholesky factorisation fails or its
        reciprocal 1-norm condition number falls below this: ``Lambda`` is then
        ``(J M^-1 J^T + d tr/6 I)^-1`` with ``d =`` :attr:`damping` (a damped least-squares
        inverse), ``terms.singular`` is set and the state counted in ``singular_steps``."""
        return self._core.rcond_min

    @singular_rcond.setter
    def singular_rcond(self, value: float) -> None:
        self._core.rcond_min = nonnegative("singular_rcond", value)

    @property
    def damping(self) -> float:
        """The damping ``d`` of ``Lambda`` at a near-singular state (:attr:`singular_rcond`)."""
        return self._core.damping

    @damping.setter
    def damping(self, value: float) -> None:
        self._core.damping = positive("damping", value)

    @property
    def model(self) -> pin.Model:
        """The Pinocchio model (read-only: the compiled core is bound to it)."""
        return self._model

    @property
    def data(self) -> pin.Data:
        """The Pinocchio data :meth:`update` writes (read-only, likewise)."""
        return self._data

    @property
    def nq(self) -> int:
        """Size of the configuration vector."""
        return self.model.nq

    @property
    def nv(self) -> int:
        """Number of degrees of freedom (size of the velocity vector)."""
        return self.model.nv

    @property
    def has_planar_base(self) -> bool:
        """Whether the model starts with a holonomic base: joints ``x`` (prismatic along the
        world's x), ``y`` (along y) and ``yaw`` (revolute about z) from the world, so that
        ``q[:3]`` is the base's planar pose (:func:`~coopctrl.robots.load_robot`'s robots and
        :func:`~coopctrl.robots.robot_from_urdf`'s on a :class:`~coopctrl.robots.BaseSpec`);
        else the arm is on a fixed base (or floats)."""
        model = self.model
        if model.njoints < 4:
            return False
        kinds = [model.joints[j].shortname() for j in (1, 2, 3)]
        return kinds == ["JointModelPX", "JointModelPY", "JointModelRZ"] and list(
            model.parents[1:4]
        ) == [0, 1, 2]

    @property
    def effort_limit(self) -> np.ndarray:
        """Joint effort limits (nv,) [N, N m], from the model."""
        return self.model.effortLimit

    def joint_name(self, v_index: int) -> str:
        """The name of the joint that holds velocity (and torque) index ``v_index``."""
        model = self.model
        for j in range(1, model.njoints):
            if model.joints[j].idx_v <= v_index < model.joints[j].idx_v + model.joints[j].nv:
                return model.names[j]
        raise DimensionError(f"v_index: in [0, {model.nv}), got {v_index!r}")

    def check_state(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``q``, ``v`` as native float64 arrays of shapes (nq,), (nv,) (the input policy of
        :func:`coopctrl._validation.measurement`), or raise if they are not, or hold NaN/inf."""
        q = measurement("q", q, self.model.nq)
        v = measurement("v", v, self.model.nv)
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
            raise NonFiniteInputError("q and v must be finite")
        return q, v

    def update(self, q: np.ndarray, v: np.ndarray) -> TaskSpaceTerms:
        """Compute the task-space terms (8) at the grasp frame for the state ``(q, v)``.

        One compiled call (:class:`coopctrl._kernels.RobotTerms`) on this robot's Pinocchio
        model and data: ``computeAllTerms`` (M, h, g, joint Jacobians, and the
        zero-acceleration kinematics whose frame acceleration is the classical drift ``dJ v``),
        the frame's Jacobian, drift and placement, then a Cholesky factorisation of ``M`` (for
        ``M^-1 J^T``) and one of the 6 x 6 ``J M^-1 J^T``
        (:func:`coopctrl._kernels.task_space_terms`); no explicit inverse of ``M``.

        Args:
            q: configuration (nq,).
            v: velocity (nv,).

        Returns:
            :attr:`terms`, overwritten (see :class:`TaskSpaceTerms`).

        Raises:
            DimensionError: wrong sizes. NonFiniteInputError: NaN or inf in ``q`` or ``v``.
            ConfigurationError: the model or its data changed after this robot was built.
        """
        t = self.terms
        if not (
            q.__class__ is np.ndarray
            and v.__class__ is np.ndarray
            and q.shape == self._q_shape
            and v.shape == self._v_shape
            and q.dtype == _FLOAT
            and v.dtype == _FLOAT
            and q.dtype.isnative
            and v.dtype.isnative
        ):
            q, v = self.check_state(q, v)  # converted, or the DimensionError that says which
        try:
            status = self._core.update(q, v)
        except ValueError as exc:  # the core's check: the model or data changed since built
            raise ConfigurationError(f"{self.name}: {exc}") from None
        if status < 0:
            if status == -2:
                raise NonFiniteInputError("q and v must be finite")
            if status == -3:
                raise NonFiniteInputError(
                    f"the task-space terms of {self.name!r} overflow at this state (max |v| ="
                    f" {np.max(np.abs(v)):.3g}): q or v too large to be a measurement"
                )
            raise NonFiniteInputError(
                f"the joint-space inertia of {self.name!r} is not positive definite at this q"
            )
        t.singular = status == 1
        self.singular_steps += status
        return t

    def __repr__(self) -> str:
        frame = self.model.frames[self.grasp_frame].name
        return f"MobileManipulator({self.name!r}, nq={self.nq}, nv={self.nv}, grasp={frame!r})"


def joint_limit_distance(model: pin.Model, q: np.ndarray) -> np.ndarray:
    """Each coordinate's distance to its nearer position limit, ``(..., nq)`` like ``q`` [rad
    or m]: ``inf`` for the ``(cos, sin)`` of an unbounded revolute joint and for a coordinate
    without finite limits (or with a range of 1000 or more)."""
    lo, hi = model.lowerPositionLimit, model.upperPositionLimit
    one_coordinate = np.zeros(model.nq, dtype=bool)
    for joint in model.joints[1:]:
        if joint.nq == joint.nv == 1:
            one_coordinate[joint.idx_q] = True
    bounded = one_coordinate & np.isfinite(lo) & np.isfinite(hi) & (hi - lo < 1e3)
    q = np.asarray(q, dtype=float)
    return np.where(bounded, np.minimum(q - lo, hi - q), np.inf)


def joint_table(model: pin.Model) -> np.ndarray:
    """The joints of ``model`` for the compiled configuration difference
    (:func:`coopctrl._kernels.configuration_difference`, Pinocchio's ``difference``): one row
    ``[index in q, index in v, kind]`` per degree of freedom, int64 (nv, 3).

    Raises:
        ConfigurationError: a joint that is neither one coordinate per degree of freedom
            (revolute, prismatic, helical) nor an unbounded revolute joint ``(cos, sin)``.
    """
    rows = []
    for j in range(1, model.njoints):
        joint = model.joints[j]
        if joint.nq == joint.nv == 1:
            rows.append((joint.idx_q, joint.idx_v, kern.JOINT_VECTOR))
        elif joint.nq == 2 and joint.nv == 1 and joint.shortname().startswith("JointModelRUB"):
            rows.append((joint.idx_q, joint.idx_v, kern.JOINT_CIRCLE))
        elif joint.nv > 0:
            raise ConfigurationError(
                f"joint {model.names[j]!r} ({joint.shortname()}): only one-coordinate joints and"
                " unbounded revolute joints are supported here"
            )
    return np.array(rows, dtype=np.int64).reshape(-1, 3)
