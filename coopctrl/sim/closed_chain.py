"""Closed-chain plant on Pinocchio: N robots rigidly grasping one free-flying object.

One Pinocchio model holds every robot (each appended with its own name prefix) and the object
(a free-flyer joint). Each grasp is a 6-D ``RigidConstraintModel`` between the robot's grasp
frame and the grasp point on the object, stabilised by Baumgarte terms; the forward dynamics
is ``pin.constraintDynamics``, integrated semi-implicitly (``v += dt a``, ``q = q (+) dt v``).

``data.lambda_c`` holds, per grasp, the wrench the object exerts on the robot's end effector in
the grasp frame (LOCAL); rotated to world axes it is DESIGN.md's ``F_i``, the true value of what
a wrist F/T sensor measures (:class:`WristSensor` adds the sensor's errors).

The plant's robots and object are its own models: build them with :func:`perturbed` to make
the plant's inertial parameters differ from those the controllers believe.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .. import _kernels as kern
from .._validation import nonnegative, positive
from ..errors import ConfigurationError, DimensionError, SimulationDivergedError
from ..object import RigidObject, check_grasp_transform
from ..robot import MobileManipulator
from ..sharing import load_shares

__all__ = ["ClosedChainPlant", "WristSensor", "perturbed", "perturbed_object", "solve_grasp_ik"]


def perturbed(robot: MobileManipulator, deviation: float, rng: np.random.Generator):
    """A copy of ``robot`` whose every link mass and rotational inertia is scaled by its own
    random factor ``1 + u``, ``u`` uniform in ``[-deviation, deviation]`` (centres of mass kept).

    Args:
        robot: the nominal robot (what the controller believes).
        deviation: largest relative deviation, in [0, 1).
        rng: the random generator (seeded by the caller).
    """
    deviation = nonnegative("deviation", deviation)
    if deviation >= 1.0:
        raise ConfigurationError(f"deviation must be in [0, 1), got {deviation}")
    model = pin.Model(robot.model)
    for i in range(1, model.njoints):
        inertia = model.inertias[i]
        if inertia.mass <= 0.0:
            continue
        fm, fi = 1.0 + rng.uniform(-deviation, deviation, 2)
        model.inertias[i] = pin.Inertia(fm * inertia.mass, inertia.lever, fi * inertia.inertia)
    return MobileManipulator(
        model,
        robot.model.frames[robot.grasp_frame].name,
        name=robot.name,
        visual_model=robot.visual_model,
        q_home=robot.q_home,
    )


def perturbed_object(obj: RigidObject, deviation: float, rng: np.random.Generator) -> RigidObject:
    """A copy of ``obj``, its mass and inertia scaled by random factors in ``1 +- deviation``."""
    fm, fi = 1.0 + rng.uniform(-deviation, deviation, 2)
    return RigidObject(fm * obj.mass, fi * obj.inertia_body, obj.com, obj.box_size)


def solve_grasp_ik(
    robot: MobileManipulator,
    target: pin.SE3,
    q_guess: np.ndarray,
    posture_weight: float = 0.1,
    iterations: int = 500,
    tolerance: float = 1e-9,
) -> np.ndarray:
    """A configuration whose grasp frame is at ``target``: Gauss-Newton from ``q_guess``,
    pulled towards ``q_guess`` in the null space of the task (a pull that fades over the
    iterations) and kept inside the joint limits.

    Raises:
        ConfigurationError: no configuration within ``tolerance`` (target out of reach).
    """
    model, data, fid = robot.model, robot.model.createData(), robot.grasp_frame
    q_guess = np.array(q_guess, dtype=float)
    if q_guess.shape != (model.nq,):
        raise DimensionError(f"q_guess must have shape ({model.nq},), got {q_guess.shape}")
    q = q_guess.copy()
    lo, hi = model.lowerPositionLimit, model.upperPositionLimit
    err = np.inf
    for iteration in range(iterations):
        pin.framesForwardKinematics(model, data, q)
        current = data.oMf[fid]
        e = np.concatenate(
            [
                target.translation - current.translation,
                pin.log3(target.rotation @ current.rotation.T),
            ]
        )
        err = float(np.linalg.norm(e))
        if err < tolerance:
            return q
        pin.computeJointJacobians(model, data, q)
        J = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
        damping = 1e-9 if err < 1e-3 else 1e-4  # damped far from the target, exact near it
        J_pinv = J.T @ np.linalg.inv(J @ J.T + damping * np.eye(6))
        weight = posture_weight * 0.95**iteration  # fades so it never stalls the task
        toward_guess = weight * pin.difference(model, q, q_guess)
        dq = J_pinv @ e + toward_guess - J_pinv @ (J @ toward_guess)  # posture in the null space
        norm = float(np.linalg.norm(dq))
        if norm > 0.3:  # keep Gauss-Newton steps small far from the solution
            dq *= 0.3 / norm
        q = np.clip(pin.integrate(model, q, dq), lo, hi)
    raise ConfigurationError(
        f"grasp IK did not converge for {robot.name} (target out of reach?): residual {err:.3g}"
    )


@dataclass
class WristSensor:
    """A wrist F/T sensor: ``F_meas = scale * F + bias + noise``, saturated and with dropouts.

    Attributes:
        scale: multiplicative error (1 is exact), a scalar or per axis (6,).
        bias: additive error (6,) [N, N m].
        noise_std: standard deviation of white noise, a scalar or per axis [N, N m].
        saturation: the sensor's range: readings are clipped to ``+-saturation`` (scalar or per
            axis) [N, N m]; ``None`` for no limit.
        dropout_rate: probability that a sample is lost (read as NaN), in [0, 1).
        seed: seed of the noise and dropouts.
    """

    scale: float | np.ndarray = 1.0
    bias: np.ndarray | None = None
    noise_std: float | np.ndarray = 0.0
    saturation: float | np.ndarray | None = None
    dropout_rate: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        self.scale = np.broadcast_to(np.asarray(self.scale, dtype=float), (6,)).copy()
        self.bias = np.zeros(6) if self.bias is None else np.asarray(self.bias, dtype=float)
        self.noise_std = np.broadcast_to(np.asarray(self.noise_std, dtype=float), (6,)).copy()
        if self.bias.shape != (6,):
            raise DimensionError(f"bias must have shape (6,), got {self.bias.shape}")
        for name in ("scale", "bias", "noise_std"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ConfigurationError(f"{name} must be finite")
        if np.any(self.noise_std < 0):
            raise ConfigurationError("noise_std must be >= 0")
        if not 0.0 <= self.dropout_rate < 1.0:
            raise ConfigurationError(f"dropout_rate must be in [0, 1), got {self.dropout_rate}")
        if self.saturation is not None:
            self.saturation = np.broadcast_to(np.asarray(self.saturation, float), (6,)).copy()
            if np.any(self.saturation <= 0):
                raise ConfigurationError("saturation must be > 0")
        self._rng = np.random.default_rng(self.seed)
        self._noisy = bool(np.any(self.noise_std > 0))
        #: readings lost (NaN) so far; readings clipped at the range so far.
        self.dropouts = 0
        self.saturations = 0

    def read(self, wrench: np.ndarray) -> np.ndarray:
        """The reading of the true wrench ``wrench`` (6,)."""
        F = self.scale * wrench + self.bias
        if self._noisy:
            F = F + self.noise_std * self._rng.standard_normal(6)
        if self.saturation is not None and np.any(np.abs(F) > self.saturation):
            self.saturations += 1
            F = np.clip(F, -self.saturation, self.saturation)
        if self.dropout_rate and self._rng.random() < self.dropout_rate:
            self.dropouts += 1
            return np.full(6, np.nan)
        return F

    def is_exact(self) -> bool:
        """Whether the reading is the true wrench (used by the ideal sensing mode)."""
        return (
            np.all(self.scale == 1.0)
            and not np.any(self.bias)
            and not self._noisy
            and self.saturation is None
            and self.dropout_rate == 0.0
        )


class ClosedChainPlant:
    """Robots and a free-flying object joined by rigid 6-D grasp constraints.

    Args:
        robots: the plant's robots (each a :class:`MobileManipulator` with a unique prefix).
        object: the plant's object.
        grasps: ``T_oi``, each robot's grasp frame in the object's CoM frame.
        dt: integration step [s] (1 kHz by default).
        baumgarte: ``(Kp, Kd)`` of the constraint stabilisation [1/s^2, 1/s].
        clip_efforts: clip each robot's torques at its effort limits (and count it).
    """

    def __init__(
        self,
        robots: list[MobileManipulator],
        object: RigidObject,
        grasps: list[pin.SE3],
        dt: float = 1e-3,
        baumgarte: tuple[float, float] = (100.0, 20.0),
        clip_efforts: bool = True,
    ) -> None:
        if len(robots) != len(grasps) or len(robots) < 2:
            raise ConfigurationError("robots and grasps must have one entry per robot (>= 2)")
        self.dt = positive("dt", dt)
        self.robots = list(robots)
        self.object = object
        self.grasps = [check_grasp_transform(f"grasps[{i}]", g) for i, g in enumerate(grasps)]
        self.clip_efforts = bool(clip_efforts)

        model, geom = pin.Model(robots[0].model), pin.GeometryModel(robots[0].visual_model)
        for robot in robots[1:]:
            model, geom = pin.appendModel(
                model, robot.model, geom, robot.visual_model, 0, pin.SE3.Identity()
            )
        obj_joint = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "object")
        model.appendBodyToJoint(
            obj_joint,
            pin.Inertia(object.mass, np.zeros(3), object.inertia_body),
            pin.SE3.Identity(),
        )
        obj_frame = model.addJointFrame(obj_joint, 0)
        if object.box_size is not None:
            import coal

            box = pin.GeometryObject(
                "object_box",
                obj_joint,
                obj_frame,
                pin.SE3(np.eye(3), -object.com),
                coal.Box(*object.box_size),
            )
            box.meshColor = np.array([0.2, 0.5, 0.9, 1.0])
            geom.addGeometryObject(box)
        self.model, self.visual_model = model, geom
        self.data = model.createData()
        self.object_joint = obj_joint

        # each robot's slices of q and v in the whole model (appended in order, contiguous)
        self._q_slices, self._v_slices = [], []
        q0, v0 = 0, 0
        for robot in robots:
            self._q_slices.append(slice(q0, q0 + robot.nq))
            self._v_slices.append(slice(v0, v0 + robot.nv))
            q0, v0 = q0 + robot.nq, v0 + robot.nv
        self._q_obj = slice(q0, q0 + 7)
        self._v_obj = slice(v0, v0 + 6)

        self.constraint_models = pin.StdVec_RigidConstraintModel()
        self._grasp_frames = []
        for robot, grasp in zip(robots, self.grasps):
            frame = model.getFrameId(robot.model.frames[robot.grasp_frame].name)
            parent = model.frames[frame].parentJoint
            cm = pin.RigidConstraintModel(
                pin.ContactType.CONTACT_6D,
                model,
                parent,
                model.frames[frame].placement,
                obj_joint,
                grasp,
                pin.ReferenceFrame.LOCAL,
            )
            cm.setBaumgarteCorrectorParameters(
                pin.BaumgarteCorrectorParameters(float(baumgarte[0]), float(baumgarte[1]))
            )
            self.constraint_models.append(cm)
            self._grasp_frames.append(frame)
        # pinocchio copies a Frame at every model.frames[f]: keep what the step needs, the
        # parent joint's world rotation (a view of the data, updated by every evaluation) and
        # the frame's rotation in that joint
        self._grasp_frame_rotations = [
            (self.data.oMi[model.frames[f].parentJoint].rotation,
             model.frames[f].placement.rotation.copy())
            for f in self._grasp_frames
        ]  # fmt: skip
        self.constraint_datas = pin.StdVec_RigidConstraintData()
        for cm in self.constraint_models:
            self.constraint_datas.append(cm.createData())
        pin.initConstraintDynamics(model, self.data, self.constraint_models, self.constraint_datas)
        self._prox = pin.ProximalSettings(1e-12, 1e-12, 1e-8, 20)
        self.tau = np.zeros(model.nv)
        self._lambda = np.zeros(6 * len(robots))
        #: number of (step, joint) pairs whose torque was clipped at its effort limit
        self.saturated = 0
        #: largest |tau_j| / limit_j requested so far (before clipping)
        self.peak_effort_ratio = 0.0
        self._limit = np.concatenate([r.effort_limit for r in robots])
        #: The true grasp wrenches ``F_i`` (N, 6) of the last step, world axes: what the wrist
        #: sensors read next; at a new state, :meth:`hold_wrenches`.
        self.last_wrenches: np.ndarray
        self.set_state(pin.neutral(model))

    # -- state -------------------------------------------------------------------------------
    @property
    def n_robots(self) -> int:
        """Number of robots."""
        return len(self.robots)

    def set_state(self, q: np.ndarray, v: np.ndarray | None = None) -> None:
        """Set the whole state (nq,), (nv,); :attr:`last_wrenches` become the still hold's
        (:meth:`hold_wrenches`)."""
        if q.shape != (self.model.nq,):
            raise DimensionError(f"q must have shape ({self.model.nq},), got {q.shape}")
        self.q = np.array(q, dtype=float)
        self.v = np.zeros(self.model.nv) if v is None else np.array(v, dtype=float)
        self.last_wrenches = self.hold_wrenches()

    def hold_wrenches(self, shares=None) -> np.ndarray:
        """The grasp wrenches ``F_i`` (N, 6) that hold the object still at the current pose,
        each hand carrying the share ``s_i`` of the weight as if at the centre of mass:
        ``F_i = -J_oi^-T s_i G_o`` (so ``sum_i J_oi^T F_i = -G_o``, (11) at rest; with
        ``s_i = c_i`` this is (15) at rest with no internal force).

        They are what the wrist sensors read before the first step (as if the robots had been
        holding the object): the first readings of a run.

        Args:
            shares: ``s_i`` (N,), positive, summing to one; default equal shares.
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
        return out

    def initial_state(
        self, object_pose: pin.SE3, q_guesses: list[np.ndarray], shares=None
    ) -> np.ndarray:
        """Place the object at ``object_pose`` and solve each robot's grasp IK; at rest, the
        object held with ``shares`` of its weight (:meth:`hold_wrenches`).

        Args:
            object_pose: the object's CoM pose.
            q_guesses: one start configuration per robot (base placement and arm posture): the
                IK starts there and stays near it, so they choose where the bases stand.
            shares: the weight shares of the hold before the start (default equal).

        Returns:
            The whole configuration (also set as the plant's state).
        """
        q = pin.neutral(self.model)
        for i, (robot, guess) in enumerate(zip(self.robots, q_guesses)):
            q[self._q_slices[i]] = solve_grasp_ik(robot, object_pose * self.grasps[i], guess)
        q[self._q_obj] = np.concatenate(
            [object_pose.translation, pin.Quaternion(object_pose.rotation).coeffs()]
        )
        self.set_state(q)
        self.last_wrenches = self.hold_wrenches(shares)
        return self.q

    def velocity_slice(self, i: int) -> slice:
        """Where robot ``i``'s velocities (and torques) sit in the whole model's (nv,)."""
        return self._v_slices[i]

    def robot_state(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Robot ``i``'s own joint state ``(q_i, v_i)`` (copies): what its encoders give."""
        return self.q[self._q_slices[i]].copy(), self.v[self._v_slices[i]].copy()

    def object_pose(self) -> pin.SE3:
        """The object's CoM pose."""
        x = self.q[self._q_obj]
        return pin.SE3(pin.Quaternion(x[6], x[3], x[4], x[5]).matrix(), x[:3].copy())

    def object_twist(self) -> np.ndarray:
        """The object's twist ``[v; w]`` (6,), world axes."""
        R = self.object_pose().rotation
        v = self.v[self._v_obj]
        return np.concatenate([R @ v[:3], R @ v[3:]])

    # -- dynamics ----------------------------------------------------------------------------
    def full_torque(self, torques) -> np.ndarray:
        """The whole model's torque vector (nv,) from each robot's torques (zero on the object)."""
        tau = np.zeros(self.model.nv)
        for i, t in enumerate(torques):
            tau[self._v_slices[i]] = t
        return tau

    def _apply_limits(self, tau: np.ndarray) -> np.ndarray:
        """Record the peak effort ratio; clip at the limits (in place) when asked."""
        peak, over = kern.effort_limits(tau, self._limit, self.clip_efforts)
        self.peak_effort_ratio = max(self.peak_effort_ratio, peak)
        if self.clip_efforts:
            self.saturated += over
        return tau

    def accelerations(self, tau_full: np.ndarray) -> np.ndarray:
        """Joint accelerations for the whole torque vector at the current state (fills the
        constraint wrenches)."""
        a = pin.constraintDynamics(
            self.model,
            self.data,
            self.q,
            self.v,
            tau_full,
            self.constraint_models,
            self.constraint_datas,
            self._prox,
        )
        self._lambda = self.data.lambda_c.copy()
        return a

    def wrenches(self) -> np.ndarray:
        """``F_i`` (N, 6): the wrench the object exerts on each end effector at the last
        evaluation, ``[force; torque about the grasp origin]``, world axes."""
        out = np.empty((self.n_robots, 6))
        lam = self._lambda
        for i, (R_joint, R_in_joint) in enumerate(self._grasp_frame_rotations):
            kern.grasp_wrench(R_joint, R_in_joint, lam[6 * i : 6 * i + 6], out[i])
        return out

    def step(self, torques: list[np.ndarray]) -> np.ndarray:
        """Advance one ``dt`` with each robot's torques (held over the step).

        Returns:
            The true grasp wrenches ``F_i`` (N, 6) of this step (also :attr:`last_wrenches`:
            what the wrist sensors read at the next control step).
        """
        tau = self._apply_limits(self.full_torque(torques))
        self.tau = tau
        a = self.accelerations(tau)
        F = self.wrenches()
        if not math.isfinite(a.dot(a)):
            raise SimulationDivergedError("the closed chain diverged (non-finite accelerations)")
        self.v = self.v + self.dt * a
        self.q = pin.integrate(self.model, self.q, self.dt * self.v)
        self.last_wrenches = F
        return F

    def constraint_error(self) -> float:
        """Largest grasp position error [m] at the current configuration."""
        pin.framesForwardKinematics(self.model, self.data, self.q)
        T_o = self.object_pose()
        worst = 0.0
        for frame, grasp in zip(self._grasp_frames, self.grasps):
            err = (T_o * grasp).translation - self.data.oMf[frame].translation
            worst = max(worst, float(math.sqrt(err @ err)))
        return worst
