"""What a controller tracks: the leader's desired trajectory, or a follower's estimate of it.

A :class:`~coopctrl.controllers.CooperativeController` asks its :class:`Reference` for the
desired object pose, twist and acceleration ``(p_d, R_d, xd_d, xdd_d)`` at each prepared step
and tells it when the step is accepted. The leader's is its trajectory
(:class:`TrajectoryReference`); a follower's is its estimate (21)-(23) of that trajectory from
the object's motion (:class:`EstimatedReference`), advanced by explicit Euler on SE(3) between
steps, which only the commit of a step makes its own.

A built-in reference (a :class:`~coopctrl.trajectory.MinimumJerkSE3`, or a
:class:`~coopctrl.estimation.PrescribedPerformanceEstimator` with an exponential performance
function on six axes) gives the compiled kernels its tables (:meth:`Reference.tables`) and is
evaluated inside them; any other is evaluated here, in Python, between the same kernels.
"""

from __future__ import annotations

import math
import warnings
from abc import ABC, abstractmethod

import numpy as np
import pinocchio as pin

from . import _kernels as kern
from ._buffers import BufferViews
from .errors import ClockError, ConfigurationError
from .estimation import (
    ExponentialPerformance,
    PrescribedPerformanceEstimator,
    TrajectoryEstimator,
)
from .safety import Faults
from .trajectory import MinimumJerkSE3, SE3Trajectory

__all__ = ["NO_TABLE", "Reference", "TrajectoryReference", "EstimatedReference"]

#: An empty table: no minimum-jerk path, no compiled estimate.
NO_TABLE = np.empty(0)
# the clock buffer's fields (kern.CLOCK_LAYOUT) an estimate reads and writes
_T0, _PEAK = (kern.CLOCK_LAYOUT[name][0] for name in ("t0", "peak"))


class Reference(ABC):
    """The reference of one controller (module docstring)."""

    def tables(self) -> tuple[np.ndarray, np.ndarray] | None:
        """``(path, estimate)``: the built-in reference the compiled kernels evaluate (a
        minimum-jerk path's table, or a follower's estimate buffer; the other empty), or
        ``None``: :meth:`evaluate` computes it in Python."""
        return None

    def check_first_time(self, t: float, faults: Faults) -> None:  # noqa: B027 - optional hook
        """Refuse (raise :class:`~coopctrl.errors.ClockError`, counting it in ``faults``) a
        first step time [s, the controller's own clock] this reference cannot start at."""

    @abstractmethod
    def evaluate(self, t: float, t_last: float | None, p_o, R_o, xd_o):
        """``(p_d, R_d, xd_d, xdd_d)`` at the controller's time ``t`` [s] (the last accepted
        step at ``t_last``) with the object at ``p_o, R_o`` moving at ``xd_o``, as this robot
        measures it."""

    def computed(self, t: float, peak: float) -> None:  # noqa: B027 - optional hook
        """The compiled prepare evaluated the reference at ``t`` (an estimate's ``max |xi|`` is
        ``peak``, 0 for a path)."""

    def step_taken(self, t: float) -> None:  # noqa: B027 - optional hook
        """The compiled step took a whole step at ``t``."""

    def commit(self) -> None:  # noqa: B027 - optional hook
        """Accept the reference of the last prepared step."""


class TrajectoryReference(Reference):
    """The leader's reference: its desired trajectory ``x_dl(t)`` of the object's centre of
    mass, ``t`` the time since the task's start.

    Args:
        trajectory: the desired object pose (an :class:`~coopctrl.trajectory.SE3Trajectory`).
    """

    def __init__(self, trajectory: SE3Trajectory) -> None:
        if not isinstance(trajectory, SE3Trajectory):
            raise ConfigurationError(
                f"trajectory must be an SE3Trajectory, got {type(trajectory).__name__}"
            )
        self.trajectory = trajectory
        # a built-in minimum-jerk path is evaluated inside the compiled step
        self._path = trajectory.path_table if type(trajectory) is MinimumJerkSE3 else None

    def tables(self):
        return None if self._path is None else (self._path, NO_TABLE)

    def check_first_time(self, t, faults):
        """The leader's ``t`` is its trajectory's time: a first step past the trajectory's end
        (an epoch or uptime clock) would jump the reference to the goal."""
        end = getattr(self.trajectory, "end_time", math.inf)
        if t > end:
            faults.clock += 1
            raise ClockError(
                f"t = {t!r} s is past the end of the leader's trajectory ({end:g} s): the"
                " leader's t is its trajectory's time, so step it with the time since the"
                " task's start (t - t_start)"
            )

    def evaluate(self, t, t_last, p_o, R_o, xd_o):
        return self.trajectory.evaluate(t)


def _fill_compiled_estimator(estimator, views: dict) -> bool:
    """Write the parameters of a prescribed-performance estimator with an exponential
    performance function into an estimate buffer (its ``views``); whether it is one (on six
    axes or scalar), which the compiled step then evaluates."""
    if not (
        type(estimator) is PrescribedPerformanceEstimator
        and type(estimator.performance) is ExponentialPerformance
    ):
        return False
    rho = estimator.performance
    try:
        views["rho_span"][:] = np.broadcast_to(rho.rho0 - rho.rho_inf, (6,))
        views["rho_inf"][:] = np.broadcast_to(rho.rho_inf, (6,))
        views["k"][:] = np.broadcast_to(estimator.k, (6,))
    except ValueError:  # not six axes: the Python path raises what it must
        return False
    views["rho_decay"][:] = rho.s
    views["inv_one_minus_w"][:] = 1.0 / (1.0 - estimator.weight)
    views["xi_max"][:] = estimator.xi_max
    return True


class EstimatedReference(BufferViews, Reference):
    """A follower's reference: its estimate ``(p_df, R_df, xd_df)`` of the leader's desired
    trajectory, (21)-(23) on six axes.

    The estimate starts at the first step (the estimator's
    :meth:`~coopctrl.estimation.TrajectoryEstimator.initial_estimate`, or ``initial``) and
    advances by explicit Euler on SE(3) from the last committed step: ``p_df += dt v_df``,
    ``R_df = exp3(dt w_df) R_df``; (23) gives ``xdd_df`` from the measured object velocity.
    Each step's estimate is a proposal in the buffer until :meth:`commit`.

    Args:
        estimator: the estimator law.
        index: the follower's index in the team (named in its warnings).
        clock: the controller's clock buffer (``kern.CLOCK_LAYOUT``): the estimate's start
            time ``t0`` and last ``max |xi|`` live there, where the compiled step reads them.
        initial: where the estimate starts, or ``None`` for the estimator's choice.
    """

    _BUFFERS = ("buffer",)

    def __init__(
        self,
        estimator: TrajectoryEstimator,
        index: int,
        clock: np.ndarray,
        initial: pin.SE3 | None = None,
    ) -> None:
        self.estimator, self.index, self._clock = estimator, index, clock
        self._initial = None if initial is None else pin.SE3(initial)
        #: The estimate in one buffer (``kern.ESTIMATE_LAYOUT``): committed, proposed and the
        #: compiled estimator's parameters.
        self.buffer = np.zeros(kern.ESTIMATE_SIZE)
        e = kern.buffer_views(self.buffer, kern.ESTIMATE_LAYOUT)
        #: The committed estimate: position (3,) [m], rotation (3, 3), twist (6,) [m/s, rad/s].
        self.p_df, self.R_df, self.xd_df = e["p_df"], e["R_df"], e["xd_df"]
        self._new = (e["new_p_df"], e["new_R_df"], e["new_xd_df"])
        self._xi = e["xi"]  # e/rho of a step the compiled estimator took
        self._rho = e["rho"]  # ... and its rho
        #: Whether the compiled step evaluates the estimator (a prescribed-performance
        #: estimator with an exponential performance function, six axes).
        self.compiled = _fill_compiled_estimator(estimator, e)
        self.started = False
        self._aux = self._aux_rate = None
        #: ``(t, t0, aux, aux_rate, barrier, peak, compiled)`` of the last prepared step.
        self.proposed = None
        #: Steps at which the estimator met its barrier (``|e_j/rho_j| >= xi_max``, clipped).
        self.barrier_events = 0
        self._xi_max = getattr(estimator, "xi_max", None)  # prescribed-performance estimators

    @property
    def t0(self) -> float | None:
        """The estimate's start time (the controller's own clock), or ``None``."""
        t = self._clock[_T0]
        return None if t != t else float(t)

    def tables(self):
        return (NO_TABLE, self.buffer) if self.compiled and self.started else None

    def step_taken(self, t):
        peak = self._clock.item(_PEAK)
        self.estimator.last_max_abs_xi = peak
        self.proposed = (t, self._clock.item(_T0), None, None, False, peak, True)

    def computed(self, t, peak):
        self.estimator.last_max_abs_xi = peak
        self.proposed = (t, self.t0, None, None, peak >= self._xi_max, peak, True)

    def evaluate(self, t, t_last, p_o, R_o, xd_o):
        est = self.estimator
        p_df, R_df, xd_new = self._new
        if not self.started:  # first step: the estimator's start (x_o(0) by default)
            start = self._initial
            if start is None:
                start = est.initial_estimate(t, pin.SE3(R_o, p_o))
                if not isinstance(start, pin.SE3):
                    raise ConfigurationError(
                        f"{type(est).__name__}.initial_estimate must give a pin.SE3 in 6-D,"
                        f" got {type(start).__name__}"
                    )
            error0 = np.concatenate([p_o - start.translation, pin.log3(R_o @ start.rotation.T)])
            est.check_initial(0.0, error0)
            t0 = t
            p_df[:], R_df[:] = start.translation, start.rotation
            aux = est.initial_aux(xd_o.copy()) if est.has_aux else None
        else:  # advance from the last committed step
            t0 = self.t0
            dt = t - t_last
            kern.se3_euler_step(self.p_df, self.R_df, self.xd_df, dt, p_df, R_df)
            aux = None if self._aux_rate is None else self._aux + dt * self._aux_rate
        error = np.empty(6)
        kern.pose_error(p_o, R_o, p_df, R_df, error)
        xd_df, xdd_df, aux_rate = est.rates(t - t0, error, xd_o, aux)
        xd_new[:] = xd_df
        peak = est.last_max_abs_xi if self._xi_max is not None else 0.0
        barrier = self._xi_max is not None and peak >= self._xi_max
        self.proposed = (t, t0, aux, aux_rate, barrier, peak, False)
        return p_df, R_df, xd_df, xdd_df

    def commit(self):
        t, t0, aux, aux_rate, barrier, peak, _ = self.proposed
        if barrier:
            if self.barrier_events == 0:
                warnings.warn(
                    f"follower {self.index}: estimation error at its barrier (|e/rho| = "
                    f"{peak:.3g} at t = {t:.3f} s); the estimator saturates at |e/rho| ="
                    f" {self._xi_max} until it recovers (counted in barrier_events)",
                    stacklevel=4,
                )
            self.barrier_events += 1
        n = kern.ESTIMATE_COMMITTED
        self.buffer[:n] = self.buffer[n : 2 * n]  # the proposal becomes the estimate
        self._clock[_T0] = t0
        self._aux, self._aux_rate = aux, aux_rate
        self.started = True

    def performance_bound(self) -> np.ndarray | None:
        """``rho(t - t0)`` (6,) [m, rad] at the last prepared step (prescribed-performance
        estimators; ``None`` otherwise or before a step)."""
        performance = getattr(self.estimator, "performance", None)
        if self.proposed is None or performance is None:
            return None
        if self.proposed[6]:  # computed by the compiled estimate, as the estimator would
            return self._rho.copy()
        t, t0 = self.proposed[:2]
        return np.broadcast_to(performance.value(t - t0), (6,)).astype(float)

    def normalized_error(self, error: np.ndarray) -> np.ndarray | None:
        """``xi = e/rho`` (6,) of the last prepared step, whose pose error was ``error``
        (prescribed-performance estimators)."""
        if self.proposed is None or not hasattr(self.estimator, "normalized_error"):
            return None
        if self.proposed[6]:  # computed by the compiled estimate, as the estimator would
            return self._xi.copy()
        t, t0 = self.proposed[:2]
        return self.estimator.normalized_error(t - t0, error)
