"""Closed-chain plant on Pinocchio: N robots rigidly grasping one free-flying object.

One Pinocchio model holds every robot (each appended with its own name prefix) and the object
(a free-flyer joint). Each grasp is a 6-D ``RigidConstraintModel`` between the robot's grasp
frame and the grasp point on the object, stabilised by Baumgarte terms; the forward dynamics
is ``pin.constraintDynamics``, integrated semi-implicitly (``v += dt a``, ``q = q (+) dt v``).

``data.lambda_c`` holds, per grasp, the wrench the object exerts on the robot's end effector in
the grasp frame (LOCAL); rotated to world axes it is ``F_i`` (docs/design.md Sec. 2), the true
value of what a wrist F/T sensor measures (:class:`WristSensor` adds the sensor's errors).

The plant's robots and object are its own models: build them with :func:`perturbed` to make
the plant's inertial parameters differ from those the controllers believe.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .. import _kernels as kern
from ..errors import ConfigurationError, DimensionError, SimulationDivergedError
from ..object import RigidObject, perturbed_object
from ..robot import MobileManipulator
from ..robots import perturbed
from .plant import Plant, scene_configuration

__all__ = ["ClosedChainPlant", "WristSensor", "perturbed", "perturbed_object"]


def _state_view(name: str, doc: str) -> property:
    """A read-only view of the state array ``name`` that the compiled step writes in place;
    assigning to it is refused (``set_state`` sets the state)."""

    def get(self) -> np.ndarray:
        view = getattr(self, name).view()
        view.flags.writeable = False
        return view

    def refuse(self, value) -> None:
        raise ConfigurationError(f"{name[1:]}: the plant's state is set with set_state(q, v)")

    return property(get, refuse, doc=doc + " Read-only: set it with :meth:`set_state`.")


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
        self._exact = self.is_exact()
        #: readings lost (NaN) so far; readings clipped at the range so far.
        self.dropouts = 0
        self.saturations = 0

    def read(self, wrench: np.ndarray) -> np.ndarray:
        """The reading of the true wrench ``wrench`` (6,) (a new array)."""
        if self._exact:
            return wrench.copy()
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


class ClosedChainPlant(Plant):
    """Robots and a free-flying object joined by rigid 6-D grasp constraints (Pinocchio).

    One model (:func:`~coopctrl.sim.plant.scene_model`) holds every robot and the object; each
    grasp is a 6-D ``RigidConstraintModel`` with Baumgarte stabilisation, the forward dynamics
    ``pin.constraintDynamics``, integrated semi-implicitly.

    Args:
        robots: the plant's robots (each a :class:`MobileManipulator` with a unique prefix).
        object: the plant's object.
        grasps: ``T_oi``, each robot's grasp frame in the object's CoM frame.
        dt: integration step [s] (1 kHz by default).
        baumgarte: ``(Kp, Kd)`` of the constraint stabilisation [1/s^2, 1/s].
        clip_efforts: clip each robot's torques at its effort limits (and count it).
    """

    engine = "pinocchio"

    def __init__(
        self,
        robots: list[MobileManipulator],
        object: RigidObject,
        grasps: list[pin.SE3],
        dt: float = 1e-3,
        baumgarte: tuple[float, float] = (100.0, 20.0),
        clip_efforts: bool = True,
    ) -> None:
        super().__init__(robots, object, grasps, dt, clip_efforts)
        model, geom = self.scene()
        self.model, self.visual_model = model, geom
        self.data = model.createData()
        obj_joint = self.object_joint = model.njoints - 1

        # each robot's slice of q in the whole model (appended in order, contiguous)
        self._q_slices, q0 = [], 0
        for robot in self.robots:
            self._q_slices.append(slice(q0, q0 + robot.nq))
            q0 += robot.nq
        self._q_obj = slice(q0, q0 + 7)
        self._v_obj = slice(self._limit.size, self._limit.size + 6)

        self.constraint_models = pin.StdVec_RigidConstraintModel()
        self._grasp_frames = []
        for robot, grasp in zip(self.robots, self.grasps):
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
        self.constraint_datas = pin.StdVec_RigidConstraintData()
        for cm in self.constraint_models:
            self.constraint_datas.append(cm.createData())
        pin.initConstraintDynamics(model, self.data, self.constraint_models, self.constraint_datas)
        self._prox = pin.ProximalSettings(1e-12, 1e-12, 1e-8, 20)
        # the state, written in place by the compiled step (constraintDynamics, the grasps'
        # wrenches, the semi-implicit Euler step in one call on this model and data)
        self._q, self._v, self._a = np.zeros(model.nq), np.zeros(model.nv), np.zeros(model.nv)
        self._wrenches = np.zeros((self.n_robots, 6))  # of the last evaluation
        self._dynamics = kern.ClosedChainDynamics(
            model, self.data, self.constraint_models, self.constraint_datas, self._prox,
            self._q, self._v, self._a,
        )  # fmt: skip
        self.set_state(pin.neutral(model))
        self._placed = False  # a neutral pose is not a grasp: initial_state places the team

    # -- state -------------------------------------------------------------------------------
    q = _state_view("_q", "The whole configuration (nq,) of :attr:`model`.")
    v = _state_view("_v", "The whole velocity (nv,) of :attr:`model`.")

    def set_state(self, q: np.ndarray, v: np.ndarray | None = None) -> None:
        """Set the whole state (nq,), (nv,) of :attr:`model`; :attr:`last_wrenches` become the
        still hold's (:meth:`hold_wrenches`)."""
        q = np.asarray(q, dtype=float)
        v = np.zeros(self.model.nv) if v is None else np.asarray(v, dtype=float)
        if q.shape != (self.model.nq,) or v.shape != (self.model.nv,):
            raise DimensionError(
                f"q, v must have shapes ({self.model.nq},), ({self.model.nv},), got {q.shape},"
                f" {v.shape}"
            )
        self._q[:], self._v[:] = q, v
        self._placed = True
        self.last_wrenches = self.hold_wrenches()

    def set_configuration(self, q_robots, object_pose: pin.SE3) -> None:
        """Every robot's ``q_i`` and the object's pose, at rest."""
        self.set_state(scene_configuration(q_robots, object_pose))

    def velocity_slice(self, i: int) -> slice:
        """Where robot ``i``'s velocities (and torques) sit in the whole model's (nv,)."""
        return self._v_slices[i]

    def robot_state(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Robot ``i``'s own joint state ``(q_i, v_i)`` (copies): what its encoders give."""
        self._require_placed("robot_state")
        i = self._index(i)
        return self._q[self._q_slices[i]].copy(), self._v[self._v_slices[i]].copy()

    def object_pose(self) -> pin.SE3:
        """The object's CoM pose."""
        self._require_placed("object_pose")
        x = self._q[self._q_obj]
        return pin.SE3(pin.Quaternion(x[6], x[3], x[4], x[5]).matrix(), x[:3].copy())

    def object_twist(self) -> np.ndarray:
        """The object's twist ``[v; w]`` (6,), world axes."""
        self._require_placed("object_twist")
        R = self.object_pose().rotation
        v = self._v[self._v_obj]
        return np.concatenate([R @ v[:3], R @ v[3:]])

    def scene_configuration(self) -> np.ndarray:
        """The current configuration of :meth:`scene` (this plant's own ``q``)."""
        return self._q.copy()

    # -- dynamics ----------------------------------------------------------------------------
    def full_torque(self, torques) -> np.ndarray:
        """The whole model's torque vector (nv,) from each robot's torques (zero on the object)."""
        tau = np.zeros(self.model.nv)
        tau[: self._limit.size] = super().full_torque(torques)
        return tau

    def accelerations(self, tau_full: np.ndarray) -> np.ndarray:
        """Joint accelerations (nv,) for the whole torque vector at the current state
        (``pin.constraintDynamics``, compiled; the constraint wrenches are kept for
        :meth:`wrenches`)."""
        self._dynamics.evaluate(np.asarray(tau_full, dtype=float), self._wrenches)
        return self._a.copy()

    def wrenches(self) -> np.ndarray:
        """``F_i`` (N, 6): the wrench the object exerts on each end effector at the last
        evaluation, ``[force; torque about the grasp origin]``, world axes: the constraint's
        force on the hand (:func:`coopctrl._kernels.grasp_wrench`)."""
        return self._wrenches.copy()

    def wrenches_for(self, torques) -> np.ndarray:
        """``F_i`` (N, 6) at the current state with these torques, without stepping."""
        self._require_placed("wrenches_for")
        self.accelerations(self.full_torque(torques))
        return self.wrenches()

    def _advance(self, tau: np.ndarray) -> np.ndarray:
        """One compiled call: the accelerations and wrenches at the current state, then
        ``v += dt a``, ``q = q (+) dt v`` (unchanged when the accelerations are not finite)."""
        F = np.empty((self.n_robots, 6))
        if not self._dynamics.step(tau, self.dt, F):
            raise SimulationDivergedError("the closed chain diverged (non-finite accelerations)")
        self._wrenches[:] = F
        return F

    def grasp_error(self) -> float:
        """Largest grasp position error [m] at the current configuration."""
        self._require_placed("grasp_error")
        pin.framesForwardKinematics(self.model, self.data, self._q)
        T_o = self.object_pose()
        worst = 0.0
        for frame, grasp in zip(self._grasp_frames, self.grasps):
            err = (T_o * grasp).translation - self.data.oMf[frame].translation
            worst = max(worst, float(math.sqrt(err @ err)))
        return worst
