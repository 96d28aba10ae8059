"""A controller's own clock: the times it accepts and the period it runs at.

A :class:`~coopctrl.controllers.CooperativeController` is stepped with the robot's own clock.
:class:`ControlClock` holds what that clock has taught it, in one buffer the compiled step
reads and advances (``kern.CLOCK_LAYOUT``: the last accepted time, NaN before the first; the
offset of :meth:`ControlClock.resume`; the longest step allowed; a follower's estimate start
and its last ``max |xi|``), and the nominal period: given at construction, or learned from the
first accepted intervals (:data:`PERIOD_AGREEMENT`, :data:`PERIOD_INTERVALS`). Its checks are
the clock guards of :class:`~coopctrl.safety.SafetyLimits` (``max_step_ratio``,
``min_period``, ``max_period``); a refused time raises :class:`~coopctrl.errors.ClockError`,
is counted in the controller's :class:`~coopctrl.safety.Faults` and changes nothing else.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable

import numpy as np

from . import _kernels as kern
from .errors import ClockError
from .safety import Faults, SafetyLimits

__all__ = ["ControlClock", "PERIOD_AGREEMENT", "PERIOD_INTERVALS"]

#: A period is learned from two consecutive accepted intervals that agree within this
#: fraction, or from the median of this many intervals when none agree (a missed tick or a
#: glitch at the start of the clock teaches nothing).
PERIOD_AGREEMENT, PERIOD_INTERVALS = 0.25, 5

_T_LAST, _OFFSET, _LONGEST = (
    kern.CLOCK_LAYOUT[name][0] for name in ("t_last", "offset", "longest")
)


class ControlClock:
    """The clock of one controller (module docstring).

    Args:
        safety: the clock guards' limits.
        faults: the controller's fault counts (a refused time adds one to ``clock``).
        check_period: refuses (raises) a period the controller cannot run at; called with every
            period given or learned, after the limits' own checks.
        check_first_time: refuses (raises, counting its own fault) a first step time the
            controller cannot start at, given on the controller's own time.
        period_known: told the period once it is given or learned.
    """

    def __init__(
        self,
        safety: SafetyLimits,
        faults: Faults,
        check_period: Callable[[float], None],
        check_first_time: Callable[[float], None],
        period_known: Callable[[float], None],
    ) -> None:
        self.safety, self.faults = safety, faults
        self._check_period, self._check_first_time = check_period, check_first_time
        self._period_known = period_known
        #: The buffer the compiled step reads and advances (``kern.CLOCK_LAYOUT``).
        self.buffer = np.full(kern.CLOCK_SIZE, np.nan)
        self.buffer[_OFFSET] = 0.0
        #: The nominal period [s], ``None`` while it is still to learn.
        self.period: float | None = None
        self.given = False  # a period given at construction is never learned again
        self._intervals: list[float] = []  # accepted intervals while the period is learned

    def give(self, period: float) -> None:
        """Set the nominal period given at construction [s] (checked as a learned one)."""
        self.given = True
        self._set_period(period)

    @property
    def t_last(self) -> float | None:
        """The last accepted step time (the controller's own clock), or ``None``."""
        t = self.buffer[_T_LAST]
        return None if t != t else float(t)

    def _set_period(self, period: float | None) -> None:
        if period is not None:
            self._validate_period(period)
            self._period_known(period)
        self.period = period
        self._intervals = []
        self.buffer[_LONGEST] = np.nan if period is None else self.safety.max_step_ratio * period

    def _validate_period(self, period: float) -> None:
        if period > self.safety.max_period:
            raise ClockError(
                f"t: the period {period:.6g} s is longer than max_period ="
                f" {self.safety.max_period:g} s (SafetyLimits)"
            )
        if period < self.safety.min_period:
            raise ClockError(
                f"t: two steps {period:.3g} s apart are not a control period (min_period ="
                f" {self.safety.min_period:g} s, SafetyLimits); the step is refused and the"
                " period still to learn: step again one period after the last accepted time,"
                " or give period= at construction"
            )
        self._check_period(period)

    def _learned_period(self, dt: float) -> float | None:
        """The period an accepted interval ``dt`` [s] teaches while the period is unknown: ``dt``
        when it agrees with the previous accepted interval within :data:`PERIOD_AGREEMENT`, the
        median of the last :data:`PERIOD_INTERVALS` when it is the last of them, else ``None``
        (the period still to learn; a first interval that missed a tick teaches nothing)."""
        intervals = self._intervals
        if intervals and abs(dt - intervals[-1]) <= PERIOD_AGREEMENT * intervals[-1]:
            return dt
        if len(intervals) + 1 >= PERIOD_INTERVALS:
            return float(np.median([*intervals[1 - PERIOD_INTERVALS :], dt]))
        return None

    def check(self, t) -> float:
        """``t`` [s] as the controller's own time, or :class:`ClockError`; changes nothing but
        the count of refused times."""
        if isinstance(t, bool) or not isinstance(t, numbers.Real):
            self.faults.clock += 1
            raise ClockError(f"t must be a real number [s], got {t!r}")
        t = float(t)
        last, offset = self.t_last, float(self.buffer[_OFFSET])
        if last is None:
            if not math.isfinite(t):
                self.faults.clock += 1
                raise ClockError(f"t must be finite, got {t!r}")
            if np.spacing(abs(t)) > 0.01 * self.safety.min_period:
                self.faults.clock += 1
                raise ClockError(
                    f"t = {t!r} s is too large for its float to resolve a period of"
                    f" min_period = {self.safety.min_period:g} s; count time from the task's start"
                )
            self._check_first_time(t - offset)
            return t - offset
        dt = t - offset - last
        longest = None if self.period is None else self.safety.max_step_ratio * self.period
        if not (math.isfinite(t) and dt > 0.0 and (longest is None or dt <= longest)):
            self.faults.clock += 1
            now = last + offset
            upper = (
                f"{now + longest:.9g} ({self.safety.max_step_ratio:g} periods of"
                f" {self.period:.6g} s)"
                if longest is not None
                else f"{now + self.safety.max_period:.9g} (max_period)"
            )
            raise ClockError(
                f"t = {t!r} s is refused: the last step was at {now:.9g} s, allowed is"
                f" {now:.9g} < t <= {upper}; the controller is unchanged (retry with a good"
                " time, or call resume(t) after a real jump of the clock)"
            )
        if self.period is None:  # an interval while the period is learned
            try:
                if dt > self.safety.max_period or dt < self.safety.min_period:
                    self._validate_period(dt)  # refused by its bounds, naming them
                learned = self._learned_period(dt)
                if learned is not None:  # the step that teaches it: checked as a given one
                    self._validate_period(learned)
            except ClockError:
                self.faults.clock += 1
                raise
        return t - offset

    def accept(self, t_own: float) -> None:
        """Accept a step at the controller's time ``t_own`` (checked by :meth:`check`): the
        last time advances and, while the period is learned, the interval teaches it."""
        last = self.t_last
        if self.period is None and last is not None:
            dt = t_own - last
            learned = self._learned_period(dt)
            if learned is None:
                self._intervals.append(dt)
            else:
                self._set_period(learned)
        self.buffer[_T_LAST] = t_own

    def resume(self, t: float) -> None:
        """The clock jumped to ``t`` [s]: the controller's own time continues from its last
        accepted step; a learned period (not a given one) is learned again.

        Raises:
            ClockError: ``t`` is not a finite real number, or no step has been accepted yet.
        """
        if self.t_last is None:
            raise ClockError("resume(t) needs an accepted step first")
        if isinstance(t, bool) or not isinstance(t, numbers.Real) or not math.isfinite(t):
            raise ClockError(f"t must be a finite real number [s], got {t!r}")
        self.buffer[_OFFSET] = float(t) - self.t_last
        if not self.given:
            self._set_period(None)
