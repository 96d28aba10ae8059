"""The plant protocol: what the runner, the metrics, the logs and the animation need of a
simulator of N robots rigidly holding one object.

A :class:`Plant` holds its own (true) robot models and object, one grasp transform ``T_oi`` per
robot, and a fixed step ``dt``. It speaks the project's conventions and nothing else:

* a robot's state ``(q_i, v_i)`` in that robot model's own layout (:class:`~coopctrl.robot.
  MobileManipulator`: base ``x, y, yaw`` then the arm, as Pinocchio orders the joints);
* the grasp wrenches ``F_i`` (N, 6): the wrench the object exerts on robot i's end effector,
  ``[force; torque about the grasp origin]`` in world axes: what a wrist F/T sensor measures;
* the object's pose (centre of mass) and twist ``[v; w]`` in world axes.

Implementations: :class:`~coopctrl.sim.closed_chain.ClosedChainPlant` (Pinocchio constraint
dynamics) and :class:`~coopctrl.sim.mujoco_plant.MujocoPlant` (MuJoCo, welds at the grasps).
The controllers never see a plant.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod

import numpy as np
import pinocchio as pin

from .. import _kernels as kern
from .._validation import MEASUREMENT_KINDS, positive
from ..errors import ConfigurationError, DimensionError, SimulationDivergedError
from ..friction import JointEfforts
from ..ik import solve_grasp_ik
from ..object import RigidObject, check_grasp_transform, grasp_jacobian
from ..sharing import load_shares

_FLOAT = np.dtype(np.float64)

__all__ = [
    "MAX_DT", "BRAKE_TIME", "Plant", "scene_model", "scene_configuration", "solve_grasp_ik",
]  # fmt: skip

#: The longest plant step [s]: rigid grasps make the chain stiff, and the controllers are
#: designed for periods of a few milliseconds (``SafetyLimits.max_period`` is 0.1 s).
MAX_DT = 0.02
#: The braking time constant of :meth:`Plant.brake_torques` [s].
BRAKE_TIME = 0.02


def scene_model(robots, object: RigidObject) -> tuple[pin.Model, pin.GeometryModel]:
    """One Pinocchio model of every robot (appended in order) and the object (a free-flyer
    joint, its box drawn blue), with their visual geometry: what a plant simulates or an
    animation draws. Its configuration is :func:`scene_configuration`."""
    model, geom = pin.Model(robots[0].model), pin.GeometryModel(robots[0].visual_model)
    for robot in robots[1:]:
        model, geom = pin.appendModel(
            model, robot.model, geom, robot.visual_model, 0, pin.SE3.Identity()
        )
    obj_joint = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "object")
    model.appendBodyToJoint(
        obj_joint, pin.Inertia(object.mass, np.zeros(3), object.inertia_body), pin.SE3.Identity()
    )
    obj_frame = model.addJointFrame(obj_joint, 0)
    if object.box_size is not None:
        import coal

        box = pin.GeometryObject(
            "object_box", obj_joint, obj_frame, pin.SE3(np.eye(3), -object.com),
            coal.Box(*object.box_size),
        )  # fmt: skip
        box.meshColor = np.array([0.2, 0.5, 0.9, 1.0])
        geom.addGeometryObject(box)
    return model, geom


def scene_configuration(q_robots, object_pose: pin.SE3) -> np.ndarray:
    """The configuration of :func:`scene_model`: each robot's ``q_i``, then the object's
    position and unit quaternion ``(x, y, z, w)``."""
    quat = pin.Quaternion(object_pose.rotation).coeffs()
    return np.concatenate([*q_robots, object_pose.translation, quat])


class Plant(ABC):
    """N robots rigidly grasping one free object, stepped at a fixed ``dt`` (module docstring).

    Args:
        robots: the plant's robots (each a :class:`~coopctrl.robot.MobileManipulator` with a
            unique prefix): its true models.
        object: the plant's object.
        grasps: ``T_oi``, each robot's grasp frame in the object's CoM frame.
        dt: the step [s], in ``(0, MAX_DT]``.
        clip_efforts: clip each robot's torques at its effort limits (and count it).

    The contract every engine keeps (enforced here): no step before :meth:`initial_state` (or
    ``set_configuration``); torques of each robot's shape ``(nv_i,)``, finite, or a
    :class:`~coopctrl.errors.DimensionError` / :class:`~coopctrl.errors.SimulationDivergedError`
    naming the robot and joint, the plant unchanged; robot indices in ``[0, N)``; an engine that
    cannot take a step raises :class:`~coopctrl.errors.SimulationDivergedError` naming the time
    instead of carrying on from a state it did not reach.

    Attributes:
        last_wrenches: the true ``F_i`` (N, 6) of the last step, what the wrist sensors read
            next; at a new state, the still hold of :meth:`hold_wrenches`.
        saturated: (step, joint) pairs whose torque was clipped at its effort limit.
        peak_effort_ratio: the largest ``|tau_j|/limit_j`` asked for so far (before clipping).
    """

    #: A short name of the engine, recorded in the metrics.
    engine: str = "plant"

    def __init__(self, robots, object: RigidObject, grasps, dt: float, clip_efforts: bool):
        if len(robots) != len(grasps) or len(robots) < 2:
            raise ConfigurationError("robots and grasps must have one entry per robot (>= 2)")
        if not isinstance(object, RigidObject):
            raise ConfigurationError(f"object must be a RigidObject, got {type(object)}")
        self.robots = list(robots)
        seen: dict[str, int] = {}
        for i, robot in enumerate(self.robots):
            for name in robot.model.names[1:]:
                if name in seen:
                    raise ConfigurationError(
                        f"robots: robot {i} and robot {seen[name]} both have a joint {name!r};"
                        " give each robot its own prefix (load_robot(kind, 'r1/'))"
                    )
                seen[name] = i
        self.object = object
        self.grasps = [check_grasp_transform(f"grasps[{i}]", g) for i, g in enumerate(grasps)]
        self.dt = positive("dt", dt)
        if self.dt > MAX_DT:
            raise ConfigurationError(f"dt: a plant step must be in (0, {MAX_DT}] s, got {dt!r}")
        self.time = 0.0  # [s] since the last initial_state
        self.clip_efforts = bool(clip_efforts)
        self.saturated = 0
        self.peak_effort_ratio = 0.0
        self._limit = np.concatenate([r.effort_limit for r in self.robots])
        self._v_slices, v0 = [], 0
        for robot in self.robots:
            self._v_slices.append(slice(v0, v0 + robot.nv))
            v0 += robot.nv
        self.last_wrenches = np.zeros((self.n_robots, 6))
        self._scene = None
        self._placed = False  # set by initial_state / set_configuration

    @property
    def n_robots(self) -> int:
        """Number of robots N."""
        return len(self.robots)

    def _index(self, i) -> int:
        """``i`` as a robot index, or :class:`~coopctrl.errors.ConfigurationError`."""
        if i.__class__ is int and 0 <= i < len(self.robots):
            return i
        if (
            isinstance(i, bool)
            or not isinstance(i, (int, np.integer))
            or not (0 <= i < self.n_robots)
        ):
            raise ConfigurationError(f"i: a robot index in [0, {self.n_robots}), got {i!r}")
        return int(i)

    # -- what every plant provides -----------------------------------------------------------
    @abstractmethod
    def robot_state(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Robot ``i``'s ``(q_i, v_i)`` (copies) in its model's layout: what its encoders give."""

    @abstractmethod
    def object_pose(self) -> pin.SE3:
        """The object's CoM pose."""

    @abstractmethod
    def object_twist(self) -> np.ndarray:
        """The object's twist ``[v; w]`` (6,), world axes."""

    @abstractmethod
    def grasp_error(self) -> float:
        """Largest distance [m] between a robot's grasp frame and its grasp point on the
        object (zero for rigid grasps; a plant's constraint drift or compliance)."""

    @abstractmethod
    def set_configuration(self, q_robots, object_pose: pin.SE3) -> None:
        """Set every robot's ``q_i`` and the object's pose, all at rest."""

    @abstractmethod
    def _advance(self, tau: np.ndarray) -> np.ndarray:
        """Advance one ``dt`` with the whole torque vector (sum of nv_i,), already limited;
        return ``F_i`` (N, 6) of the step."""

    def wrenches_for(self, torques) -> np.ndarray:
        """The ``F_i`` (N, 6) the current state would give with these torques, without
        stepping (for the ideal, instantaneous sensing of :func:`~coopctrl.sim.runner.
        run_closed_chain`). Optional; the torques are not limited."""
        raise NotImplementedError(f"{type(self).__name__} cannot evaluate wrenches unstepped")

    # -- shared ------------------------------------------------------------------------------
    def _require_placed(self, what: str) -> None:
        """Refuse a query or a step of a plant not placed yet (its state is no grasp)."""
        if not self._placed:
            raise ConfigurationError(
                f"{what}: the plant is not placed yet; call initial_state (or set_configuration)"
            )

    def step(self, torques) -> np.ndarray:
        """Advance one ``dt`` with each robot's torques (held over the step); effort limits are
        applied and counted.

        Returns:
            The true ``F_i`` (N, 6) of this step (also :attr:`last_wrenches`).
        """
        self._require_placed("step")
        tau = Plant.full_torque(self, torques)  # the robots' (a plant may add its own dofs)
        peak, over = kern.effort_limits(tau, self._limit, self.clip_efforts)
        self.peak_effort_ratio = max(self.peak_effort_ratio, peak)
        if self.clip_efforts:
            self.saturated += over
        self.last_wrenches = self._advance(tau)
        self.time += self.dt
        return self.last_wrenches

    def full_torque(self, torques) -> np.ndarray:
        """Every robot's torques in one vector (sum of nv_i,).

        Raises:
            DimensionError: not one ``(nv_i,)`` array per robot (no broadcasting).
            SimulationDivergedError: a torque that is not finite, naming robot and joint.
        """
        if (
            not hasattr(torques, "__len__")
            or (isinstance(torques, np.ndarray) and torques.ndim != 2)
            or len(torques) != self.n_robots
        ):
            raise DimensionError(
                f"torques: one array per robot ({self.n_robots}), each of its nv_i values"
            )
        tau = np.empty(self._limit.size)
        for i, (sl, t) in enumerate(zip(self._v_slices, torques)):
            if not (t.__class__ is np.ndarray and t.dtype == _FLOAT and t.ndim == 1):
                t = np.asarray(t)  # the input policy of the measurements: real numbers only
                if t.dtype.kind not in MEASUREMENT_KINDS:
                    raise DimensionError(
                        f"torques[{i}]: real numbers [N m] expected, got dtype {t.dtype}"
                    )
                t = t.astype(float)
            if t.ndim != 1 or t.shape[0] != sl.stop - sl.start:
                raise DimensionError(
                    f"torques[{i}]: robot {i} takes shape ({sl.stop - sl.start},), got {t.shape}"
                )
            tau[sl] = t
        if not math.isfinite(tau.dot(tau)):
            for i, sl in enumerate(self._v_slices):
                bad = np.flatnonzero(~np.isfinite(tau[sl]))
                if bad.size:
                    raise SimulationDivergedError(
                        f"torques[{i}]: robot {i}'s joint {self.robots[i].joint_name(bad[0])}"
                        f" is given {float(tau[sl][bad[0]])} at t = {self.time:.4f} s"
                    )
            raise SimulationDivergedError(  # finite torques whose squares overflow
                f"torques: effort beyond any limit at t = {self.time:.4f} s"
            )
        return tau

    def robot_configurations(self) -> list[np.ndarray]:
        """Every robot's ``q_i``."""
        return [self.robot_state(i)[0] for i in range(self.n_robots)]

    def initial_state(
        self, object_pose: pin.SE3, q_guesses, shares=None, internal=None
    ) -> np.ndarray:
        """Place the object at ``object_pose``, each robot at its grasp (:func:`solve_grasp_ik`
        on the plant's own models: every plant starts from the same configurations), all at
        rest, the object held with ``shares`` of its weight (:meth:`hold_wrenches`).

        Args:
            object_pose: the object's CoM pose.
            q_guesses: one start configuration per robot (base placement and arm posture): the
                IK starts there and stays near it, so they choose where the bases stand.
            shares: the weight shares of the hold before the start (default equal).
            internal: the internal wrench held before the start, each hand's block in object
                axes (N, 6) (``TeamConstants.internal_wrench_object_frame``), or ``None``.

        Returns:
            The configuration of :meth:`scene` at the start.
        """
        if len(q_guesses) != self.n_robots:
            raise ConfigurationError(f"q_guesses must have one entry per robot ({self.n_robots})")
        qs = [
            solve_grasp_ik(robot, object_pose * grasp, guess)
            for robot, grasp, guess in zip(self.robots, self.grasps, q_guesses)
        ]
        self.set_configuration(qs, object_pose)
        self.last_wrenches = self.hold_wrenches(shares, internal)
        self._placed, self.time = True, 0.0
        return self.scene_configuration()

    def _gravity_and_jacobian(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Robot ``i``'s ``g(q)`` and grasp-frame Jacobian (world axes) at the current state."""
        robot = self.robots[i]
        q, _ = self.robot_state(i)
        data = robot.model.createData()
        g = pin.computeGeneralizedGravity(robot.model, data, q)
        pin.computeJointJacobians(robot.model, data, q)
        pin.updateFramePlacements(robot.model, data)
        return g, pin.getFrameJacobian(robot.model, data, robot.grasp_frame,
                                       pin.LOCAL_WORLD_ALIGNED)  # fmt: skip

    def hold_torques(self) -> list[np.ndarray]:
        """Each robot's torques (nv_i,) [N, N m] that hold the current state still against
        :attr:`last_wrenches`: ``tau = g(q) - J^T F_i`` (``J`` at the grasp frame, world axes)."""
        out = []
        for i in range(self.n_robots):
            g, J = self._gravity_and_jacobian(i)
            out.append(g - J.T @ self.last_wrenches[i])
        return out

    def hold_joint_efforts(self, shares=None) -> list[JointEfforts]:
        """Each robot's still-hold torques at the current state as a function of its internal
        wrench (object axes), with its effort limits, for
        :func:`~coopctrl.friction.friction_setpoint`: ``tau = g(q) - J^T (F_i + R_o F_hat_i)``
        with ``F_i`` the hold of :meth:`hold_wrenches` (``shares``) without internal force."""
        F = self.hold_wrenches(shares)
        to_world = np.kron(np.eye(2), self.object_pose().rotation)  # blkdiag(R_o, R_o)
        out = []
        for i, robot in enumerate(self.robots):
            g, J = self._gravity_and_jacobian(i)
            out.append(JointEfforts(g - J.T @ F[i], -J.T @ to_world, robot.effort_limit))
        return out

    def brake_torques(self, time_constant: float = BRAKE_TIME) -> list[np.ndarray]:
        """Each robot's braking torques (nv_i,) [N, N m]: the still hold of
        :meth:`hold_torques` and joint damping ``diag(M(q)) / time_constant`` that stops each
        joint in about ``time_constant`` [s]: ``tau = g(q) - J^T F_i - diag(M) v / T``: a
        stop of the whole team, every robot at once (braking one robot while the others move
        the object fights them: ``coopctrl serve-plant`` holds a late robot at
        :meth:`hold_torques` instead)."""
        time_constant = positive("time_constant", time_constant)
        out = []
        for i, (robot, hold) in enumerate(zip(self.robots, self.hold_torques())):
            q, v = self.robot_state(i)
            M = pin.crba(robot.model, robot.model.createData(), q)
            out.append(hold - np.diag(M) * v / time_constant)
        return out

    def hold_effort_ratios(self) -> list[np.ndarray]:
        """Each robot's ``|tau_j|/limit_j`` (nv_i,) of :meth:`hold_torques`."""
        return [np.abs(t) / r.effort_limit for t, r in zip(self.hold_torques(), self.robots)]

    def check_hold_efforts(self) -> None:
        """Refuse a start that no robot can hold: a joint whose still hold
        (:meth:`hold_effort_ratios`) needs more than its effort limit.

        Raises:
            ConfigurationError: naming the robot, the joint and the ratio.
        """
        for i, ratio in enumerate(self.hold_effort_ratios()):
            j = int(np.argmax(ratio))
            if ratio[j] > 1.0:
                raise ConfigurationError(
                    f"the start: holding the object still needs {ratio[j]:.3g} x the effort"
                    f" limit of robot {i}'s joint {self.robots[i].joint_name(j)}; lighten or"
                    " shrink the object, or move the grasps"
                )

    def hold_wrenches(self, shares=None, internal=None) -> np.ndarray:
        """The grasp wrenches ``F_i`` (N, 6) that hold the object still at the current pose,
        each hand carrying the share ``s_i`` of the weight as if at the centre of mass:
        ``F_i = -J_oi^-T s_i G_o`` (so ``sum_i J_oi^T F_i = -G_o``, (11) at rest; with
        ``s_i = c_i`` this is (15) at rest with no internal force).

        They are what the wrist sensors read before the first step (as if the robots had been
        holding the object): the first readings of a run.

        Args:
            shares: ``s_i`` (N,), positive, summing to one; default equal shares.
            internal: an internal wrench (N, 6) added to the hold, each hand's block in object
                axes (rotated here to world axes); it must lie in the null space of the grasp
                matrix (it changes no net wrench on the object).

        Raises:
            ConfigurationError: bad shares; an ``internal`` wrench of the wrong shape, not
                finite, or with a net wrench on the object.
        """
        n = self.n_robots
        s = np.full(n, 1.0 / n) if shares is None else load_shares(shares)
        if s.size != n:
            raise ConfigurationError(f"shares must have one entry per robot ({n}), got {s.size}")
        T_o = self.object_pose()
        f = -self.object.weight()  # -G_o, linear part: the share pulls the hand down
        out = np.empty((n, 6))
        for i, grasp in enumerate(self.grasps):
            l = T_o.rotation @ grasp.translation
            out[i, :3] = s[i] * f
            out[i, 3:] = -np.cross(l, s[i] * f)  # J_oi^-T [f; 0] = [f; -l x f]
        if internal is not None:
            F_int = np.asarray(internal, dtype=float)
            if F_int.shape != (n, 6) or not np.all(np.isfinite(F_int)):
                raise ConfigurationError(f"internal must be a finite ({n}, 6) array")
            net = sum(grasp_jacobian(g.translation).T @ F_int[i] for i, g in enumerate(self.grasps))
            if np.abs(net).max() > 1e-9 * (1.0 + np.abs(F_int).max()):
                raise ConfigurationError(
                    f"internal: not in the null space of the grasp matrix (net wrench {net})"
                )
            R = T_o.rotation
            out[:, :3] += F_int[:, :3] @ R.T
            out[:, 3:] += F_int[:, 3:] @ R.T
        return out

    def scene(self) -> tuple[pin.Model, pin.GeometryModel]:
        """The Pinocchio model and geometry that draw this plant (:func:`scene_model`); its
        configuration is :meth:`scene_configuration`."""
        if self._scene is None:
            self._scene = scene_model(self.robots, self.object)
        return self._scene

    def scene_configuration(self) -> np.ndarray:
        """The current configuration of :meth:`scene`."""
        return scene_configuration(self.robot_configurations(), self.object_pose())

    def joint_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """Every robot's position limits, concatenated in the layout of the ``q_i``."""
        lo = np.concatenate([r.model.lowerPositionLimit for r in self.robots])
        hi = np.concatenate([r.model.upperPositionLimit for r in self.robots])
        return lo, hi
