"""Smooth bounded desired trajectories with their first and second time derivatives.

A trajectory is evaluated as ``x, xd, xdd = traj.evaluate(t)``. Vector trajectories (this module's
:class:`Sinusoid`, :class:`ConstantVelocity`, sums of them) return floats when their parameters
are scalars, which is what the 1-D study uses, and numpy arrays (one entry per axis) otherwise.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

from . import _algebra as alg
from ._validation import finite, nonnegative

__all__ = ["Trajectory", "Sinusoid", "ConstantVelocity", "SumTrajectory"]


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
