"""What keeps a controller correct on its own: its clock, its wrist-sensor checks, its fault state.

A :class:`~coopctrl.controllers.CooperativeController` runs in a user's loop, another simulator
or a robot driver, where nothing checks its inputs for it. It therefore owns:

* **its clock** (:class:`SafetyLimits` ``max_step_ratio``, ``min_period``, ``max_period``): a
  step time must be a real number (not a string), finite, fine enough to resolve a period,
  and later than the last accepted one, by at most ``max_step_ratio`` nominal periods. The
  period is given to the controller or learned from two of its accepted intervals that agree,
  and must lie in ``[min_period, max_period]``; ``resume(t)`` re-learns a learned one. A
  refused time raises :class:`~coopctrl.errors.ClockError` and changes nothing.
* **its sensor checks** (:class:`WristMonitor`), from its own readings and model only:

  - a *non-finite* reading (a dropout) or an *implausible* one (a spike: a wrench that some
    joint could not balance with ``spike_factor`` times its effort limit plus its gravity torque
    plus the whole object's weight, or beyond an explicit ``wrench_bound``) is replaced by the
    last good reading (before the first good one, the step returns the hold torque below);
  - a reading that has not changed by more than ``stuck_tolerance`` for ``stuck_time`` while the
    object moves is *stuck* (a frozen or dead sensor: a live sensor is never that still);
  - bad readings in a row for longer than ``hold_time``, or a stuck sensor, put the controller in
    its **safe mode**: from then on it ignores the sensor and returns the hold torque
    ``tau = g - J^T F_hold - b M v``, which holds its share ``c_i`` of the still object's weight
    (``F_hold``, from (15) at rest) and brakes the robot's own motion at rate ``b`` =
    ``brake_rate``. The mode latches until
    :meth:`~coopctrl.controllers.CooperativeController.clear_faults`.

Every event is counted in :class:`Faults` (``controller.faults``); runners stop a run with
:class:`~coopctrl.errors.SensorFaultError` once a controller is in its safe mode.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import _kernels as kern
from ._validation import measurement, nonnegative, positive
from .errors import ConfigurationError, NonFiniteInputError

__all__ = ["SafetyLimits", "Faults", "WristMonitor", "SpeedGuard", "SafeHold"]


@dataclass(frozen=True)
class SafetyLimits:
    """The limits a controller enforces on its own inputs (see the module docstring).

    Attributes:
        max_step_ratio: largest accepted time step, in nominal periods (> 1).
        min_period: smallest nominal period a controller is given or learns [s] (two calls
            closer than this are not a control loop: the second is refused).
        max_period: largest nominal period a controller is given or learns [s].
        spike_factor: a reading is implausible when some joint ``j`` would need more than
            ``spike_factor (tau_max_j + |g_j| + |(J^T W)_j|)`` to balance it (> 0).
        wrench_bound: optional per-axis bound on ``|F|`` (6,) or a scalar [N, N m], checked in
            addition.
        hold_time: how long bad readings in a row are replaced by the last good one before the
            safe mode [s].
        stuck_time: how long a reading may stay within ``stuck_tolerance`` of the previous one
            while the object moves before the sensor counts as stuck [s].
        stuck_tolerance: the change [N, N m] below which consecutive readings count as equal;
            set it below your sensor's noise (a real sensor's readings always differ).
        moving_speed: the object moves when its speed exceeds this [m/s] or its rate this
            [rad/s].
        brake_rate: damping of the safe mode, per unit inertia [1/s].
        jump_factor: a reading that jumps, on some axis, by more than this many times the
            object's weight [N] (force axes) or its weight times the grasp's lever [N m]
            (torque axes; at least 1 N and 0.1 N m) from both the last reading and the last
            good one is implausible:
            a lone wrong sample is held, a step of the true wrench passes one sample late.
        max_speed_factor: a joint velocity beyond this many times the joint's velocity limit
            (the model's, where it has one) is not a measurement: the step is refused.
    """

    max_step_ratio: float = 5.0
    min_period: float = 1e-4
    max_period: float = 0.1
    spike_factor: float = 3.0
    wrench_bound: float | np.ndarray | None = None
    hold_time: float = 0.05
    stuck_time: float = 0.25
    stuck_tolerance: float = 1e-9
    moving_speed: float = 0.01
    brake_rate: float = 10.0
    jump_factor: float = 2.0
    max_speed_factor: float = 100.0

    def __post_init__(self) -> None:
        if positive("max_step_ratio", self.max_step_ratio) <= 1.0:
            raise ConfigurationError(f"max_step_ratio must be > 1, got {self.max_step_ratio!r}")
        for name in ("min_period", "max_period", "spike_factor", "hold_time", "stuck_time",
                     "brake_rate", "jump_factor", "max_speed_factor"):  # fmt: skip
            object.__setattr__(self, name, positive(name, getattr(self, name)))
        if self.min_period >= self.max_period:
            raise ConfigurationError(
                f"min_period must be < max_period = {self.max_period!r}, got {self.min_period!r}"
            )
        for name in ("stuck_tolerance", "moving_speed"):
            object.__setattr__(self, name, nonnegative(name, getattr(self, name)))
        object.__setattr__(self, "max_step_ratio", float(self.max_step_ratio))
        if self.wrench_bound is None:
            bound = np.full(6, np.inf)
        else:
            bound = np.broadcast_to(np.asarray(self.wrench_bound, dtype=float), (6,)).copy()
            if np.any(~(bound > 0)):
                raise ConfigurationError(f"wrench_bound must be > 0, got {self.wrench_bound!r}")
        object.__setattr__(self, "wrench_bound", bound)


@dataclass
class Faults:
    """What a controller's guards have seen (``controller.faults``).

    Attributes:
        dropouts: non-finite readings, replaced by the last good one.
        spikes: implausible readings, replaced by the last good one.
        stuck: times the sensor was found stuck.
        clock: step times refused (:class:`~coopctrl.errors.ClockError`).
        nonfinite: steps refused because their torque would not be finite.
        safe_mode: whether the controller is in its safe mode (it then ignores its sensor).
        reason: why it entered the safe mode, with the time; ``""`` otherwise.
    """

    dropouts: int = 0
    spikes: int = 0
    stuck: int = 0
    clock: int = 0
    nonfinite: int = 0
    safe_mode: bool = False
    reason: str = ""

    @property
    def replaced(self) -> int:
        """Readings replaced by the last good one (dropouts and spikes)."""
        return self.dropouts + self.spikes


@dataclass
class _MonitorState:
    good: np.ndarray | None = None  # last good reading
    previous: np.ndarray = field(default_factory=lambda: np.full(6, np.nan))  # last raw reading
    bad_run: int = 0  # bad readings in a row
    unchanged_run: int = 0  # unchanged readings in a row while moving


class WristMonitor:
    """The wrist-sensor checks of one controller (module docstring), two-phase like its step:
    :meth:`check` proposes, :meth:`commit` accepts.

    Args:
        limits: the thresholds.
        effort_limit: the robot's joint effort limits (nv,) [N, N m].
        weight: the object's holding force ``-m g`` (3,) [N].
    """

    def __init__(
        self, limits: SafetyLimits, effort_limit: np.ndarray, weight: np.ndarray, jump=np.inf
    ) -> None:
        self.limits = limits
        self.jump = np.broadcast_to(np.asarray(jump, dtype=float), (6,)).copy()
        #: The robot's joint effort limits (nv,) [N, N m].
        self.effort_limit = np.array(effort_limit, dtype=float)
        self._weight = np.array(weight, dtype=float)
        self._state = _MonitorState()
        self._proposal: tuple | None = None
        self._hold_samples = 1
        self._stuck_samples = 1
        self.period_known(None)

    def period_known(self, period: float | None) -> None:
        """Convert the time windows to samples of ``period`` [s] (before it is known, the
        windows count one sample each)."""
        if period is None:
            self._hold_samples = self._stuck_samples = 1 << 30
            return
        self._hold_samples = max(1, math.floor(self.limits.hold_time / period + 1e-9))
        self._stuck_samples = max(2, math.ceil(self.limits.stuck_time / period - 1e-9))

    @property
    def last_good(self) -> np.ndarray | None:
        """The last accepted good reading (6,), or ``None``."""
        return self._state.good

    @property
    def steady(self) -> bool:
        """Whether the last reading was good and no run of bad or unchanged ones is under way
        (the compiled regular step then takes the checks on)."""
        s = self._state
        return s.good is not None and not s.bad_run and not s.unchanged_run

    @property
    def previous(self) -> np.ndarray:
        """The last finite raw reading (6,) (NaN before the first); the stuck check's reference."""
        return self._state.previous

    def check(self, wrench, terms, l: np.ndarray, xd_o: np.ndarray, t: float):
        """The reading the law should use, and the safe-mode reason if the sensor has failed.

        Args:
            wrench: the raw reading ``F_i`` (6,) [N, N m], world axes.
            terms: the robot's task-space terms at this step (``J``, ``g``).
            l: grasp offset ``p_i - p_o`` (3,) [m], world axes.
            xd_o: the object's twist (6,) as this robot measures it.
            t: the step time [s], for the reason's text.

        Returns:
            ``(reading, reason)``: the reading to use (6,), or ``None`` for a bad reading before
            any good one (the controller then holds without it), and ``""`` or why the sensor
            failed.

        Raises:
            DimensionError: ``wrench`` is not a float array of shape (6,).
        """
        F = self.validated(wrench)
        lim, s = self.limits, self._state
        good = s.previous if s.good is None else s.good
        code = kern.check_reading(
            F, s.previous, good, s.good is not None, self.jump, terms.J, terms.g,
            self.effort_limit, l, self._weight, lim.spike_factor, lim.wrench_bound,
            lim.stuck_tolerance, xd_o, lim.moving_speed,
        )  # fmt: skip
        return self.classified(F, code, t)

    @staticmethod
    def validated(wrench) -> np.ndarray:
        """``wrench`` as a native float64 array (6,) (the input policy of
        :func:`coopctrl._validation.measurement`), or :class:`~coopctrl.errors.DimensionError`."""
        return measurement("wrench", wrench, 6)

    def classified(self, F: np.ndarray, code: int, t: float):
        """What :meth:`check` returns for the reading ``F`` (validated) whose
        :func:`~coopctrl._kernels.check_reading` code is ``code``; proposes it for
        :meth:`commit`."""
        s, lim = self._state, self.limits
        bad = code >= kern.READING_NONFINITE
        reason = ""
        bad_run = s.bad_run + 1 if bad else 0
        unchanged_run = s.unchanged_run + 1 if code == kern.READING_UNCHANGED else 0
        if bad_run > self._hold_samples:
            kind = "no finite reading" if code == kern.READING_NONFINITE else "implausible readings"
            reason = f"wrist sensor: {kind} for {bad_run} samples in a row (at t = {t:.4f} s)"
        elif unchanged_run >= self._stuck_samples:
            reason = (
                f"wrist sensor stuck: the reading did not change by more than"
                f" {lim.stuck_tolerance:g} over {unchanged_run} samples while the object moved"
                f" (at t = {t:.4f} s)"
            )
        self._proposal = (F, code, bad_run, unchanged_run, reason)
        return (s.good if bad else F), reason

    def commit(self, faults: Faults) -> None:
        """Accept the last checked reading and count what it was."""
        if self._proposal is None:
            return
        F, code, bad_run, unchanged_run, reason = self._proposal
        s = self._state
        if code == kern.READING_NONFINITE:
            faults.dropouts += 1
        elif code == kern.READING_IMPLAUSIBLE:
            faults.spikes += 1
        elif s.good is None:
            s.good = F.copy()
            s.previous[:] = F
        else:  # a good reading is the last good one and the stuck check's reference
            kern.copy_reading(F, s.good, s.previous)
        if code == kern.READING_IMPLAUSIBLE:
            s.previous[:] = F
        s.bad_run, s.unchanged_run = bad_run, unchanged_run
        if reason and not faults.safe_mode:
            faults.safe_mode, faults.reason = True, reason
            faults.stuck += reason.startswith("wrist sensor stuck")
        self._proposal = None

    def clear(self) -> None:
        """Forget the runs of bad and unchanged readings (after the safe mode is cleared)."""
        self._state.bad_run = self._state.unchanged_run = 0


class SpeedGuard:
    """The joint-velocity check of one controller: a velocity beyond
    :attr:`SafetyLimits.max_speed_factor` times a joint's limit (the model's, where it has one)
    is not a measurement, and the step is refused.

    Args:
        limits: the thresholds.
        robot: the robot's model (its velocity limits and joint names).
    """

    def __init__(self, limits: SafetyLimits, robot) -> None:
        self.limits = limits
        self._robot = robot
        limit = np.asarray(robot.model.velocityLimit, dtype=float)
        with np.errstate(over="ignore"):  # a huge limit (a model's "none") bounds nothing
            #: The largest plausible speed of each joint (nv,) [m/s, rad/s], ``inf`` where
            #: none is bounded (the compiled step reads it).
            self.plausible = np.where(
                np.isfinite(limit) & (limit > 0.0), limits.max_speed_factor * limit, np.inf
            )

    def check(self, v: np.ndarray, faults: Faults) -> None:
        """Refuse (and count in ``faults``) a joint velocity ``v`` (nv,) no robot has.

        Raises:
            NonFiniteInputError: naming the joint, its speed and the factor.
        """
        j = kern.first_beyond(v, self.plausible)
        if j >= 0:
            faults.nonfinite += 1
            raise NonFiniteInputError(
                f"v: joint {self._robot.joint_name(j)} at {v[j]:.3g} is beyond"
                f" {self.limits.max_speed_factor:g} x its velocity limit (SafetyLimits."
                "max_speed_factor): not a measurement; the step is refused"
            )


class SafeHold:
    """The safe mode's torque of one controller (module docstring): hold its share ``c`` of the
    still object, from (15) at rest ``J_oi^T F_hold = F_int - c G_o``, and brake its own
    motion: ``tau = g - J^T F_hold - b M v``, ``b`` = :attr:`SafetyLimits.brake_rate`.

    Args:
        limits: the thresholds (``brake_rate``).
        object: the object's model (its inertia and weight).
        c: this robot's load share ``c_i``.
        f_int_obj_body: ``J_oi^T F_int`` in object axes (6,) [N, N m]: the internal
            setpoint's wrench at the object's centre (zero without a squeeze).
    """

    def __init__(self, limits: SafetyLimits, object, c: float, f_int_obj_body) -> None:
        self.limits = limits
        self._inertia_body = np.array(object.inertia_body, dtype=float)
        self._weight = np.array(object.weight(), dtype=float)
        self._c = float(c)
        self._f_int = np.array(f_int_obj_body, dtype=float)
        self._has_f_int = bool(np.any(self._f_int))

    def torque(self, terms, R_o: np.ndarray, l: np.ndarray, out: np.ndarray) -> None:
        """Write the hold torque (nv,) [N, N m] into ``out``.

        Args:
            terms: the robot's task-space terms at this step (``J``, ``M``, ``g``, ``v``).
            R_o: the object's rotation as this robot measures it.
            l: the grasp offset ``p_i - p_o`` (3,) [m], world axes.
            out: the torque's array (nv,).
        """
        f_o = np.empty(6)
        kern.object_bias(R_o, np.zeros(3), self._inertia_body, self._weight, f_o)
        f_o *= -self._c
        if self._has_f_int:
            f_o[:3] += R_o @ self._f_int[:3]
            f_o[3:] += R_o @ self._f_int[3:]
        kern.hold_torque(terms.J, terms.M, terms.g, terms.v, l, f_o, self.limits.brake_rate, out)
