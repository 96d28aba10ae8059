"""Decentralized 6-D leader and follower controllers (Sec. IV) on real robot models.

Each robot runs its own controller, built from *offline constants only* (:class:`TeamConstants`:
the object model, every grasp transform, the common gains ``D, K``, the load shares ``c``, the
internal-force setpoint; Remark 3), plus the leader's desired trajectory or the follower's
estimator. Its :meth:`CooperativeController.step` takes only the robot's own measurements: the
time, its joint state ``q, v`` and its wrist wrench, and returns joint torques.

One step of robot ``i`` (DESIGN.md Sec. 3, in world axes):

1. task-space terms at its grasp frame (8) from its own ``q, v``;
2. the object pose from its own grasp, ``T_o = T_i T_oi^-1``, and twist
   ``xd_o = J_oi^-1 xd_i`` (5)-(6);
3. its desired trajectory (leader) or estimate (follower, (21)-(23) on six axes);
4. pose error ``[p_o - p_d; log3(R_o R_d^T)]`` (world axes; the paper writes orientation
   additively), the commanded acceleration (17) and the impedance law (13)-(15);
5. joint torques by (9) in Khatib's form, with a null-space torque for self-motion.
"""

from __future__ import annotations

import math
import warnings
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from . import _kernels as kern
from ._validation import positive, positive_vector
from .control import ImpedanceLaw, _default_null_space_torque, wrench_to_torque
from .errors import ConfigurationError, DimensionError, NonFiniteInputError
from .estimation import TrajectoryEstimator, check_follower_estimator
from .grasp import internal_force_projector
from .object import RigidObject, check_grasp_transform, grasp_jacobian
from .robot import MobileManipulator
from .sharing import load_shares
from .trajectory import SE3Trajectory

__all__ = [
    "TeamConstants",
    "grasp_frame_inertia",
    "NullSpaceTask",
    "DampedNullSpace",
    "ObjectFollowingPosture",
    "CooperativeController",
    "LeaderController",
    "FollowerController",
]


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
        from .grasp import grasp_matrix

        G = grasp_matrix([g.translation for g in self.grasps])
        return internal_force_projector(G) @ self.internal_wrench


def grasp_frame_inertia(robot: MobileManipulator, q: np.ndarray) -> np.ndarray:
    """A robot's task-space inertia ``Lambda`` (6, 6) at ``q`` in its grasp frame's axes: the
    value to share as :attr:`TeamConstants.task_inertias` before the task."""
    terms = robot.update(q, np.zeros(robot.nv))
    X = np.zeros((6, 6))
    X[:3, :3] = X[3:, 3:] = terms.pose.rotation
    return X.T @ terms.Lambda @ X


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
    """Hold a posture whose base follows the robot's own view of the object (DESIGN.md 4.4).

    At the first call the posture is the current configuration and the base pose (x, y, yaw)
    is recorded relative to the object's planar pose (its position and heading). Afterwards
    ``q_ref`` keeps the arm joints and moves the base with the object, ``v_ref`` is the base
    velocity that motion implies (the object's planar twist carried to the base), and
    ``tau_in = h + M (kp (q_ref (-) q) + kd (v_ref - v))`` with the same gains on every joint.
    It records its posture at the first call: give each controller its own instance.

    Args:
        kp: stiffness [1/s^2] (per unit inertia).
        kd: damping [1/s].
    """

    def __init__(self, kp: float = 25.0, kd: float = 10.0) -> None:
        self.kp = positive("kp", kp)
        self.kd = positive("kd", kd)
        self._q_ref: np.ndarray | None = None
        self._v_ref: np.ndarray | None = None
        self._base_in_object: np.ndarray | None = None

    def torque(self, robot, p_o, R_o, xd_o):
        """The posture torque; see the class docstring."""
        t = robot.terms
        if self._q_ref is None:  # the base pose (x, y, yaw) in the object's planar frame
            heading = math.atan2(R_o[1, 0], R_o[0, 0])
            c, s = math.cos(heading), math.sin(heading)
            dx, dy = t.q[0] - p_o[0], t.q[1] - p_o[1]
            self._q_ref = np.array(t.q, dtype=float)
            self._v_ref = np.zeros(robot.nv)
            self._base_in_object = np.array(
                [c * dx + s * dy, -s * dx + c * dy, t.q[2] - heading], dtype=float
            )
        q_ref, v_ref = self._q_ref, self._v_ref
        kern.planar_base_reference(p_o, R_o, xd_o, t.q, self._base_in_object, q_ref, v_ref)
        error = pin.difference(robot.model, t.q, q_ref)
        tau_in = np.empty(robot.nv)
        kern.null_space_torque(t.h, t.M, t.v, error, v_ref, self.kp, self.kd, tau_in)
        return tau_in


class CooperativeController(ABC):
    """The part of (13)-(17) that leader and follower share.

    Args:
        robot: this robot's model (its controller believes these parameters).
        team: the offline constants.
        index: this robot's index in ``team.grasps`` (0 is the leader by convention).
        null_space: the self-motion task; default :class:`DampedNullSpace`.
    """

    def __init__(
        self,
        robot: MobileManipulator,
        team: TeamConstants,
        index: int,
        null_space: NullSpaceTask | None = None,
    ) -> None:
        if not isinstance(robot, MobileManipulator):
            raise ConfigurationError(f"robot must be a MobileManipulator, got {type(robot)}")
        if not isinstance(team, TeamConstants):
            raise ConfigurationError(f"team must be TeamConstants, got {type(team).__name__}")
        if not (isinstance(index, int) and 0 <= index < team.n_robots):
            raise ConfigurationError(f"index must be in [0, {team.n_robots}), got {index!r}")
        self.robot = robot
        self.object = team.object
        self.index = index
        self.law = ImpedanceLaw(team.D, team.K, float(team.c[index]))
        self.null_space = null_space or DampedNullSpace()
        grasp = team.grasps[index]
        self._team_grasps = team.grasps  # every grasp: offline constants (Remark 3)
        self._team_inertias = team.task_inertias
        self._R_oi_T = grasp.rotation.T.copy()  # object axes in grasp axes
        self._l_body = grasp.translation.copy()  # grasp origin from the CoM, object axes
        # J_oi^T F_int is constant in object axes: [f; tau + l_b x f] of the object-frame block
        f_int = team.internal_wrench_object_frame()[6 * index : 6 * index + 6]
        self._f_int_obj_body = grasp_jacobian(self._l_body).T @ f_int
        self._has_f_int = bool(np.any(self._f_int_obj_body))
        self._inv_mass = 1.0 / team.object.mass
        self._weight = team.object.weight()
        # per-step arrays, overwritten at every prepare
        self._R_o, self._p_o, self._l = np.empty((3, 3)), np.empty(3), np.empty(3)
        self._xd_o = np.empty(6)
        self._inv_M_o, self._U0, self._alpha = np.empty((6, 6)), np.empty(6), np.empty((6, 6))
        self._wrench_held: np.ndarray | None = None
        #: Number of non-finite wrench readings replaced by the last finite one.
        self.sensor_faults = 0
        #: Optional filter of the reading (:class:`~coopctrl.sensing.WrenchFilter`), for
        #: sampled sensing; ``None`` uses the reading as it is (the paper's assumption).
        self.wrench_filter = None
        self._pending = None

    # -- object state from this robot's own grasp ------------------------------------------
    def object_state(self, terms):
        """Object pose and twist from the grasp frame, (5)-(6).

        Returns:
            ``(p_o, R_o, xd_o, l)``: CoM position (3,), rotation (3, 3), twist ``[v_o; w_o]``
            (6,) in world axes, and the grasp offset ``l = p_i - p_o`` (3,) in world axes;
            arrays of the controller, overwritten at the next call (copy what you keep).
        """
        p_o, R_o, xd_o, l = self._p_o, self._R_o, self._xd_o, self._l
        kern.object_state(
            terms.rotation, terms.translation, terms.twist, self._R_oi_T, self._l_body,
            R_o, p_o, xd_o, l,
        )  # fmt: skip
        return p_o, R_o, xd_o, l

    @abstractmethod
    def _reference(self, t: float, p_o, R_o, xd_o):
        """``(p_d, R_d, xd_d, xdd_d)`` this controller tracks at ``t``."""

    def _commit_reference(self) -> None:  # noqa: B027 - optional hook
        """Accept the reference computed by the last :meth:`prepare` (followers advance)."""

    # -- the step -----------------------------------------------------------------------------
    def prepare(self, t: float, q: np.ndarray, v: np.ndarray) -> None:
        """Everything of the step that does not depend on the wrench reading.

        Args:
            t: time [s].
            q: this robot's configuration (nq,).
            v: this robot's velocity (nv,).
        """
        if not math.isfinite(t):
            raise NonFiniteInputError(f"t must be finite, got {t!r}")
        terms = self.robot.update(q, v)
        p_o, R_o, xd_o, l = self.object_state(terms)
        p_d, R_d, xd_d, xdd_d = self._reference(t, p_o, R_o, xd_o)
        law, inv_M_o, U0, alpha = self.law, self._inv_M_o, self._U0, self._alpha
        error = np.empty(6)
        kern.cooperative_wrench(
            p_o, R_o, xd_o, l, p_d, R_d, xd_d, xdd_d,
            law.D, law.K, law.c, self._inv_mass, self.object.inertia_body,
            self.object.inertia_body_inv, self._weight, self._f_int_obj_body, self._has_f_int,
            terms.Lambda, terms.mu, terms.p,
            error, inv_M_o, U0, alpha,
        )  # fmt: skip
        tau_in = self.null_space.torque(self.robot, p_o, R_o, xd_o)
        if tau_in is None:
            tau_in = _default_null_space_torque(terms)
        # the prepared step: (t, terms, M_o^-1, U0, tau_in, error, alpha = dU/dF)
        self._pending = (t, terms, inv_M_o, U0, tau_in, error, alpha)

    def wrench_feedthrough(self) -> np.ndarray:
        """``dU/dF = Lambda J_oi M_o^-1 J_oi^T - I`` (6, 6) at the prepared state: the
        force-loop gain of DESIGN.md Sec. 4."""
        return self._pending[6]

    def estimated_loop_matrix(self) -> np.ndarray:
        """This robot's estimate of the sampled force loop ``K`` (:mod:`coopctrl.sensing`) at
        the prepared state, from its own model and the offline constants only.

        Each robot's task-space inertia is taken in its grasp frame's axes and carried to world
        axes with the grasp's rotation ``R_o R_oj`` (``R_o`` as this robot measures it): the
        shared :attr:`TeamConstants.task_inertias` when the team agreed on them, else this
        robot's own ``Lambda_i`` for every robot (exact for identical robots holding the object
        alike).
        """
        from .sensing import loop_matrix

        terms, inv_M_o = self._pending[1], self._pending[2]
        R_o = terms.pose.rotation @ self._R_oi_T
        if self._team_inertias is None:
            X = np.zeros((6, 6))
            X[:3, :3] = X[3:, 3:] = terms.pose.rotation
            inertias = [X.T @ terms.Lambda @ X] * len(self._team_grasps)
        else:
            inertias = self._team_inertias
        Lambdas, J_ois = [], []
        for grasp, Lam_grasp in zip(self._team_grasps, inertias):
            X = np.zeros((6, 6))
            X[:3, :3] = X[3:, 3:] = R_o @ grasp.rotation
            Lambdas.append(X @ Lam_grasp @ X.T)
            J_ois.append(grasp_jacobian(R_o @ grasp.translation))
        return loop_matrix(Lambdas, J_ois, inv_M_o)

    def torque_affine(self) -> tuple[np.ndarray, np.ndarray]:
        """``(tau0, T)`` with ``tau = tau0 + T F`` at the prepared state, for a plant that
        solves the algebraic force loop exactly (the paper's instantaneous sensing).

        ``tau0`` (nv,) is the torque for a zero reading, ``T = J^T dU/dF`` (nv, 6).
        """
        _, terms, _, U0, tau_in, _, alpha = self._pending
        return wrench_to_torque(terms, U0, tau_in), terms.J.T @ alpha

    def torque(self, wrench: np.ndarray) -> np.ndarray:
        """Joint torques (nv,) for the wrench reading at the prepared state.

        A reading with NaN or inf (a sensor dropout) is replaced by the last finite one and
        counted in :attr:`sensor_faults`; with no finite reading yet it is refused. With a
        :attr:`wrench_filter` (sampled sensing) the law sees the filtered reading.

        Args:
            wrench: ``F_i``, the wrench the object exerts on this end effector, ``[force;
                torque about the grasp origin]`` in world axes (6,) [N, N m].
        """
        if self._pending is None:
            raise ConfigurationError("call prepare(t, q, v) before torque(wrench)")
        F = np.asarray(wrench, dtype=float)
        if F.shape != (6,):
            raise DimensionError(f"wrench must have shape (6,), got {F.shape}")
        if not math.isfinite(F.dot(F)):
            if self._wrench_held is None:
                raise NonFiniteInputError("wrench must be finite (no earlier finite reading)")
            self.sensor_faults += 1
            F = self._wrench_held
        else:
            self._wrench_held = F.copy()
        _, terms, _, U0, tau_in, _, alpha = self._pending
        if self.wrench_filter is not None:
            F = self.wrench_filter(F, alpha)
        tau = np.empty(terms.J.shape[1])
        kern.reading_torque(terms.J, terms.JbarT, U0, alpha, F, tau_in, tau)
        return tau

    def commit(self) -> None:
        """Accept the prepared step (the follower's estimate advances from it)."""
        self._commit_reference()

    def step(self, t: float, q: np.ndarray, v: np.ndarray, wrench: np.ndarray) -> np.ndarray:
        """One control step on this robot's own measurements.

        Args:
            t: time [s].
            q: configuration (nq,); v: velocity (nv,).
            wrench: wrist reading ``F_i`` (6,) [N, N m], world axes, about the grasp origin.

        Returns:
            Joint torques (nv,) [N, N m].
        """
        self.prepare(t, q, v)
        tau = self.torque(wrench)
        self.commit()
        return tau

    @property
    def last_error(self) -> np.ndarray:
        """Pose error ``x_o (-) x_d`` (6,) of the last prepared step."""
        return self._pending[5]


class LeaderController(CooperativeController):
    """The leader: it knows the desired trajectory of the object's centre of mass.

    Args:
        robot, team, index, null_space: as :class:`CooperativeController`.
        trajectory: the desired object pose ``x_dl(t)`` (an :class:`~coopctrl.trajectory.
            SE3Trajectory`).
    """

    def __init__(self, robot, team, index, trajectory: SE3Trajectory, null_space=None) -> None:
        super().__init__(robot, team, index, null_space)
        if not isinstance(trajectory, SE3Trajectory):
            raise ConfigurationError(
                f"trajectory must be an SE3Trajectory, got {type(trajectory).__name__}"
            )
        self.trajectory = trajectory

    def _reference(self, t, p_o, R_o, xd_o):
        return self.trajectory.evaluate(t)


class FollowerController(CooperativeController):
    """A follower: it estimates the leader's desired trajectory from the object's motion.

    Its constructor takes no trajectory and its step no leader data: only offline constants and
    its own measurements. The estimate starts at the object's pose at the first step
    (``x_df(0) = x_o(0)``) and advances by explicit Euler on SE(3) between steps:
    ``p_df += dt v_df``, ``R_df = exp3(dt w_df) R_df``; (23) gives ``xdd_df`` analytically from
    the measured object velocity (DESIGN.md Sec. 4.2). The orientation error rate is taken as
    ``w_o - w_df``, exact to first order in the error.

    Args:
        robot, team, index, null_space: as :class:`CooperativeController`.
        estimator: the estimator law, e.g. a
            :class:`~coopctrl.estimation.PrescribedPerformanceEstimator` with six axes.
        allow_communication: must be ``True`` to accept an estimator that is told the
            leader's trajectory (:class:`~coopctrl.estimation.ExplicitReference`), which is a
            comparison, not a decentralized method.
        initial_estimate: where the estimate starts (default: the object's pose at the first
            step, the paper's choice, which makes ``e(0) = 0``). A start with
            ``|e_j(0)| >= rho_j(0)`` is refused at the first step (Theorem 2 needs it strict).
    """

    def __init__(
        self,
        robot,
        team,
        index,
        estimator: TrajectoryEstimator,
        null_space=None,
        allow_communication: bool = False,
        initial_estimate: pin.SE3 | None = None,
    ) -> None:
        super().__init__(robot, team, index, null_space)
        self._initial = None if initial_estimate is None else pin.SE3(initial_estimate)
        self.estimator = check_follower_estimator(estimator, allow_communication)
        self._t0: float | None = None
        self._p_df: np.ndarray | None = None
        self._R_df: np.ndarray | None = None
        self._aux = None
        self._rates = None  # (t, xd_df, aux_rate) of the last committed step
        self._proposed = None
        #: Steps at which the estimator met its barrier (``|e_j/rho_j| >= xi_max``, clipped).
        self.barrier_events = 0
        self._xi_max = getattr(estimator, "xi_max", None)  # prescribed-performance estimators

    @property
    def estimate(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The current estimate ``(p_df, R_df)`` of the leader's desired pose, or ``None``."""
        return None if self._p_df is None else (self._p_df.copy(), self._R_df.copy())

    def _reference(self, t, p_o, R_o, xd_o):
        est = self.estimator
        if self._p_df is None:  # first step: x_df(0) = x_o(0) unless told otherwise
            start = pin.SE3(R_o, p_o) if self._initial is None else self._initial
            error0 = np.concatenate([p_o - start.translation, pin.log3(R_o @ start.rotation.T)])
            est.check_initial(0.0, error0)
            self._t0 = t
            self._p_df, self._R_df = start.translation.copy(), start.rotation.copy()
            self._aux = est.initial_aux(xd_o.copy()) if est.has_aux else None
            p_df, R_df, aux = self._p_df, self._R_df, self._aux
        elif self._rates is not None:  # advance from the last committed step
            t_prev, xd_df, aux_rate = self._rates
            dt = t - t_prev
            p_df, R_df = np.empty(3), np.empty((3, 3))
            kern.se3_euler_step(self._p_df, self._R_df, xd_df, dt, p_df, R_df)
            aux = None if aux_rate is None else self._aux + dt * aux_rate
        else:
            p_df, R_df, aux = self._p_df, self._R_df, self._aux
        error = np.empty(6)
        kern.pose_error(p_o, R_o, p_df, R_df, error)
        xd_df, xdd_df, aux_rate = est.rates(t - self._t0, error, xd_o, aux)
        if self._xi_max is not None and est.last_max_abs_xi >= self._xi_max:
            if self.barrier_events == 0:
                warnings.warn(
                    f"follower {self.index}: estimation error at its barrier (|e/rho| = "
                    f"{est.last_max_abs_xi:.3g} at t = {t:.3f} s); the estimator saturates"
                    f" at |e/rho| = {self._xi_max} until it recovers (counted in"
                    " barrier_events)",
                    stacklevel=4,
                )
            self.barrier_events += 1
        self._proposed = (t, p_df, R_df, aux, xd_df, aux_rate)
        return p_df, R_df, xd_df, xdd_df

    def _commit_reference(self) -> None:
        t, p_df, R_df, aux, xd_df, aux_rate = self._proposed
        self._p_df, self._R_df, self._aux = p_df, R_df, aux
        self._rates = (t, xd_df, aux_rate)

    def normalized_error(self) -> np.ndarray | None:
        """``xi = e/rho`` (6,) of the last prepared step (prescribed-performance estimators)."""
        t = self._proposed[0] if self._proposed else None
        if t is None or not hasattr(self.estimator, "normalized_error"):
            return None
        return self.estimator.normalized_error(t - self._t0, self.last_error)
