"""Exceptions raised by coopctrl.

Every error coopctrl raises on purpose is a :class:`CoopCtrlError`, so a caller can catch the whole
family at once; the subclasses say what kind of thing went wrong. Messages name the offending
parameter and what is allowed.
"""

from __future__ import annotations

import re

__all__ = [
    "CoopCtrlError",
    "ConfigurationError",
    "DimensionError",
    "NonFiniteInputError",
    "EstimatorBoundsError",
    "InfeasibleQPError",
    "UnknownNameError",
    "UnknownRobotError",
    "UnknownFrameError",
    "SingularGraspError",
    "SimulationDivergedError",
    "ClockError",
    "SensorFaultError",
    "ClusterError",
    "RecordingError",
]


class CoopCtrlError(Exception):
    """Root of every error coopctrl raises on purpose."""


class ConfigurationError(CoopCtrlError, ValueError):
    """A parameter or configuration value is outside what is allowed."""


class DimensionError(ConfigurationError):
    """An array has the wrong shape."""


class NonFiniteInputError(CoopCtrlError, ValueError):
    """An input (a measurement, a state, a parameter) holds NaN or inf."""


class EstimatorBoundsError(CoopCtrlError):
    """The prescribed-performance condition ``|e_j| < rho_j`` does not hold where it must."""


class InfeasibleQPError(CoopCtrlError):
    """The internal-force QP has no solution (bounds incompatible with ``G F = 0``)."""


class FrictionConeError(InfeasibleQPError):
    """No internal-force setpoint keeps every hand inside its friction cone with the margin
    asked for (and its joints within their limits): names the hands and how much wider their
    cones would have to be."""


class UnknownNameError(CoopCtrlError, KeyError):
    """A name (of a robot, a frame, a scenario) is not one coopctrl knows."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class UnknownRobotError(UnknownNameError):
    """The robot name is not one of the models coopctrl can load."""


class UnknownFrameError(UnknownNameError):
    """The frame name is not in the robot model."""


class SingularGraspError(CoopCtrlError):
    """The grasp geometry makes a matrix that must be invertible singular."""


class SimulationDivergedError(CoopCtrlError):
    """A simulation produced non-finite states: a failure of the run, not bad input."""


class ClockError(CoopCtrlError, ValueError):
    """A controller refused a timestamp: not finite, not after the last step, or a step longer
    than the controller accepts. The controller is left as it was before the call."""


class SensorFaultError(CoopCtrlError):
    """A wrist sensor failed in a way the controller cannot ride through (a fault that
    persisted, or no good reading to start from): a failure of the run, not bad input."""


class ClusterError(CoopCtrlError):
    """A compute cluster (the Dask scheduler of a sweep) was lost or could not be reached: a
    failure of the run; the results done so far are kept."""


class RecordingError(CoopCtrlError):
    """A run's recording (MCAP) cannot be read as coopctrl wrote it: not an MCAP file, a topic
    missing, or messages of another layout. The message names the file and the topic."""


def _without_source_locations(message: str) -> str:
    """A library's error text without the Rust source locations it carries (Zenoh's ``... at
    /root/.cargo/.../orchestrator.rs:388.``): a user's one line names what failed, not where in
    a dependency's build."""
    return re.sub(r"\s+at\s+\S+\.rs:\d+\.?", "", str(message)).strip()
