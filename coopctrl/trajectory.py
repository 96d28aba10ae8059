"""Smooth bounded desired trajectories with their first and second time derivatives.

Vector trajectories (:class:`Sinusoid`, :class:`ConstantVelocity`, sums of them) are evaluated
as ``x, xd, xdd = traj.evaluate(t)`` and return floats when their parameters are scalars (the
1-D study) and numpy arrays (one entry per axis) otherwise. Pose trajectories
(:class:`SE3Sinusoid`, :class:`MinimumJerkSE3`) return ``p, R, twist, acceleration`` with the
twist ``[v; w]`` and acceleration ``[a; alpha]`` in world axes.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
import pinocchio as pin

from . import _algebra as alg
from . import _kernels as kern
from ._validation import finite, nonnegative, positive
from .errors import ConfigurationError, DimensionError, NonFiniteInputError

__all__ = [
    "Trajectory",
    "Sinusoid",
    "ConstantVelocity",
    "SumTrajectory",
    "SE3Trajectory",
    "SE3Sinusoid",
    "MinimumJerkSE3",
]


class Trajectory(ABC):
    """A desired trajectory ``x_d(t)`` with ``xd_d(t)`` and ``xdd_d(t)``."""

    @abstractmethod
    def evaluate(self, t: float):
        """``(x_d, xd_d, xdd_d)`` at time ``t`` [s], in the units of the task space."""

    def __add__(self, other: Trajectory) -> SumTrajectory:
        if not isinstance(other, Trajectory):
            return NotImplemented
        return SumTrajectory(self, other)


def _vector_param(name: str, value, check):
    """A scalar parameter as a float, a per-axis one as an array, each entry checked."""
    arr = alg.as_param(value)
    if type(arr) is float:
        return check(name, arr)
    for entry in arr.ravel():
        check(name, entry)
    return arr


class Sinusoid(Trajectory):
    """``x_d(t) = offset + amplitude sin(omega t + phase)``, per axis.

    Args:
        offset: centre of the motion (unit of x).
        amplitude: amplitude >= 0 (unit of x).
        omega: angular frequency >= 0 [rad/s].
        phase: phase [rad].
    """

    def __init__(self, offset, amplitude, omega, phase=0.0) -> None:
        self.offset = _vector_param("offset", offset, finite)
        self.amplitude = _vector_param("amplitude", amplitude, nonnegative)
        self.omega = _vector_param("omega", omega, nonnegative)
        self.phase = _vector_param("phase", phase, finite)

    def evaluate(self, t: float):
        """Position, velocity and acceleration at ``t``."""
        arg = self.omega * t + self.phase
        s, c = alg.sin(arg), alg.cos(arg)
        a, w = self.amplitude, self.omega
        return self.offset + a * s, a * w * c, -a * w * w * s

    def __repr__(self) -> str:
        return (
            f"Sinusoid(offset={self.offset!r}, amplitude={self.amplitude!r},"
            f" omega={self.omega!r}, phase={self.phase!r})"
        )


class ConstantVelocity(Trajectory):
    """``x_d(t) = start + velocity t``: the premise of the baseline estimator [14].

    Args:
        start: position at ``t = 0`` (unit of x).
        velocity: constant velocity (unit of x per second).
    """

    def __init__(self, start, velocity) -> None:
        self.start = _vector_param("start", start, finite)
        self.velocity = _vector_param("velocity", velocity, finite)

    def evaluate(self, t: float):
        """Position, velocity and zero acceleration at ``t``."""
        return self.start + self.velocity * t, self.velocity, 0.0 * self.velocity


class SumTrajectory(Trajectory):
    """The sum of two vector trajectories (``a + b``), axis by axis."""

    def __init__(self, first: Trajectory, second: Trajectory) -> None:
        self.first = first
        self.second = second

    def evaluate(self, t: float):
        """The sum of both trajectories' values and derivatives."""
        x1, v1, a1 = self.first.evaluate(t)
        x2, v2, a2 = self.second.evaluate(t)
        return x1 + x2, v1 + v2, a1 + a2


# --------------------------------------------------------------------------------------------
# SE(3) trajectories
# --------------------------------------------------------------------------------------------


class SE3Trajectory(ABC):
    """A desired pose trajectory ``T_d(t)`` with its twist and acceleration, world axes.

    ``evaluate(t)`` returns ``(position (3,), rotation (3, 3), twist (6,), acceleration (6,))``:
    the twist is ``[v; w]`` (linear velocity of the origin and angular velocity, world axes)
    and the acceleration ``[a; alpha]`` its time derivative (classical).
    """

    @abstractmethod
    def evaluate(self, t: float):
        """``(p_d, R_d, xd_d, xdd_d)`` at time ``t`` [s]."""

    def pose(self, t: float) -> pin.SE3:
        """The desired pose at ``t`` as a ``pin.SE3``."""
        p, R, _, _ = self.evaluate(t)
        return pin.SE3(R, p)

    def poses(self, times) -> tuple[np.ndarray, np.ndarray]:
        """The desired positions (K, 3) [m] and rotations (K, 3, 3) at ``times`` (K,) [s],
        each exactly as :meth:`evaluate` gives it."""
        times = np.asarray(times, dtype=float).reshape(-1)
        p, R = np.empty((times.size, 3)), np.empty((times.size, 3, 3))
        for k, t in enumerate(times):
            p[k], R[k] = self.evaluate(float(t))[:2]
        return p, R


_AXES = np.eye(3)


class SE3Sinusoid(SE3Trajectory):
    """Sinusoids per axis about a centre pose.

    Position: ``p(t) = p_c + a_p * sin(omega_p t + phi_p)`` per world axis. Orientation:
    ``R(t) = Rz(th_z) Ry(th_y) Rx(th_x) R_c``, rotations about the world z axis, then the once
    rotated y axis and the twice rotated x axis, each angle ``th_k = a_k sin(omega_k t + phi_k)``.
    The twist and acceleration are exact (products of exponentials, not a small-angle
    approximation).

    Args:
        center: centre pose (``pin.SE3``), the pose at zero phase.
        amplitude_position: (3,) [m].
        omega_position: (3,) [rad/s].
        amplitude_rotation: (3,) angles about (x, y, z) [rad].
        omega_rotation: (3,) [rad/s].
        phase_position: (3,) [rad]. phase_rotation: (3,) [rad].
    """

    def __init__(
        self,
        center: pin.SE3,
        amplitude_position=(0.0, 0.0, 0.0),
        omega_position=(0.0, 0.0, 0.0),
        amplitude_rotation=(0.0, 0.0, 0.0),
        omega_rotation=(0.0, 0.0, 0.0),
        phase_position=(0.0, 0.0, 0.0),
        phase_rotation=(0.0, 0.0, 0.0),
    ) -> None:
        self.center = pin.SE3(center)
        self.position = Sinusoid(
            self.center.translation.copy(),
            _vec3("amplitude_position", amplitude_position),
            _vec3("omega_position", omega_position),
            _vec3("phase_position", phase_position),
        )
        self.angles = Sinusoid(
            np.zeros(3),
            _vec3("amplitude_rotation", amplitude_rotation),
            _vec3("omega_rotation", omega_rotation),
            _vec3("phase_rotation", phase_rotation),
        )

    def evaluate(self, t: float):
        """Pose, twist and acceleration at ``t``."""
        p, v, a = self.position.evaluate(t)
        th, thd, thdd = self.angles.evaluate(t)
        # R = Rz Ry Rx Rc: axes in world of each factor and the angular velocity so far
        Rz = pin.exp3(th[2] * _AXES[2])
        Rzy = Rz @ pin.exp3(th[1] * _AXES[1])
        R = Rzy @ pin.exp3(th[0] * _AXES[0]) @ self.center.rotation
        az, ay, ax = _AXES[2], Rz @ _AXES[1], Rzy @ _AXES[0]
        w_z = az * thd[2]
        w_zy = w_z + ay * thd[1]
        w = w_zy + ax * thd[0]
        # d/dt (a_k thd_k) = a_k thdd_k + (w_prev x a_k) thd_k, with a_z fixed
        alpha = (
            az * thdd[2]
            + ay * thdd[1]
            + _cross(w_z, ay) * thd[1]
            + ax * thdd[0]
            + _cross(w_zy, ax) * thd[0]
        )
        return p, R, np.concatenate([v, w]), np.concatenate([a, alpha])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` for 3-vectors (``np.cross`` costs ~20 us on small arrays)."""
    return pin.skew(a) @ b


def _vec3(name: str, value) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (3,):
        raise DimensionError(f"{name} must have 3 entries, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise NonFiniteInputError(f"{name} must be finite, got {arr.tolist()}")
    return arr


class MinimumJerkSE3(SE3Trajectory):
    """Minimum-jerk motion through pose waypoints, at rest at each waypoint.

    Between waypoints ``T_a`` and ``T_b`` over duration ``T``, with ``s = s(t/T)`` the quintic
    ``10 tau^3 - 15 tau^4 + 6 tau^5``: ``p = p_a + s (p_b - p_a)`` and
    ``R = exp3(s r) R_a`` with ``r = log3(R_b R_a^T)`` (the world-frame geodesic). Velocity and
    acceleration vanish at every waypoint, so the motion is smooth (C2) throughout. Before the
    first time it holds the first pose, after the last the last pose.

    Args:
        waypoints: at least two poses (``pin.SE3``).
        durations: the duration of each segment, ``len(waypoints) - 1`` values > 0 [s].
        start_time: when the first segment starts [s].
    """

    def __init__(self, waypoints, durations, start_time: float = 0.0) -> None:
        poses = [pin.SE3(w) for w in waypoints]
        if len(poses) < 2:
            raise ConfigurationError(f"waypoints must hold at least two poses, got {len(poses)}")
        durations = [float(d) for d in durations]
        if len(durations) != len(poses) - 1:
            raise ConfigurationError(
                f"durations must have one entry per segment ({len(poses) - 1}),"
                f" got {len(durations)}"
            )
        for i, d in enumerate(durations):
            positive(f"durations[{i}]", d)
        self.waypoints = poses
        self.durations = durations
        self.start_time = finite("start_time", start_time)
        self._starts = [self.start_time]
        for d in durations:
            self._starts.append(self._starts[-1] + d)
        # the compiled form (:func:`coopctrl._kernels.min_jerk_point`): per segment its start,
        # duration, first pose and the 6-vector [p_b - p_a; log3(R_b R_a^T)] it runs along;
        # then the last pose
        rows = np.zeros((len(poses), kern.PATH_ROW))
        for i, pose in enumerate(poses):
            rows[i, 0] = self._starts[i]
            rows[i, 2:5], rows[i, 5:14] = pose.translation, pose.rotation.ravel()
            if i + 1 < len(poses):
                b = poses[i + 1]
                rows[i, 1] = durations[i]
                rows[i, 14:17] = b.translation - pose.translation
                rows[i, 17:20] = pin.log3(b.rotation @ pose.rotation.T)
        self.path_table = rows.ravel()

    @property
    def end_time(self) -> float:
        """When the last waypoint is reached [s]."""
        return self._starts[-1]

    def evaluate(self, t: float):
        """Pose, twist and acceleration at ``t`` [s] (finite)."""
        p, R, xd, xdd = np.empty(3), np.empty((3, 3)), np.empty(6), np.empty(6)
        kern.min_jerk_point(self.path_table, finite("t", t), p, R, xd, xdd)
        return p, R, xd, xdd

    def poses(self, times) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`SE3Trajectory.poses` from the compiled point (the one :meth:`evaluate`
        calls) written in place."""
        times = np.asarray(times, dtype=float).reshape(-1)
        if not np.all(np.isfinite(times)):
            raise ConfigurationError("times must be finite")
        p, R, xd, xdd = (
            np.empty((times.size, 3)),
            np.empty((times.size, 3, 3)),
            np.empty(6),
            np.empty(6),
        )
        point, table = kern.min_jerk_point, self.path_table
        for k in range(times.size):
            point(table, times[k], p[k], R[k], xd, xdd)
        return p, R
