"""Decentralized 6-D leader and follower controllers (Sec. IV) on real robot models.

Each robot runs its own controller, built from *offline constants only* (:class:`TeamConstants`:
the object model, every grasp transform, the common gains ``D, K``, the load shares ``c``, the
internal-force setpoint; Remark 3), plus the leader's desired trajectory or the follower's
estimator. Its :meth:`CooperativeController.step` takes only the robot's own measurements: the
time, its joint state ``q, v`` and its wrist wrench, and returns joint torques.

One step of robot ``i`` (docs/design.md Sec. 3, in world axes):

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
from abc import ABC, abstractmethod

import numpy as np
import pinocchio as pin

from . import _kernels as kern
from ._buffers import BufferViews
from ._clock import ControlClock
from ._compiled_step import CompiledStep, step_constants
from ._reference import NO_TABLE, EstimatedReference, Reference, TrajectoryReference
from ._validation import positive
from .control import (
    ImpedanceLaw,
    _default_null_space_torque,
    wrench_to_torque,
)
from .errors import ConfigurationError, DimensionError, NonFiniteInputError
from .estimation import (
    TrajectoryEstimator,
    check_follower_estimator,
)
from .loop import SampledLoop, hold_wrenches
from .null_space import DampedNullSpace, NullSpaceTask
from .object import grasp_jacobian
from .robot import MobileManipulator
from .safety import Faults, SafeHold, SafetyLimits, SpeedGuard, WristMonitor
from .sensing import WrenchFilter, WrenchLowPass, loop_gain, loop_matrix, stable_filter_bound
from .sharing import impedance_weight
from .team import TeamConstants
from .trajectory import SE3Trajectory

__all__ = [
    "SENSING_MODES",
    "CooperativeController",
    "LeaderController",
    "FollowerController",
]


SENSING_MODES = ("sampled", "instantaneous")
# the clock buffer's fields (kern.CLOCK_LAYOUT) a controller reads itself
_T_LAST, _T0 = (kern.CLOCK_LAYOUT[name][0] for name in ("t_last", "t0"))


class CooperativeController(BufferViews, ABC):
    """The part of (13)-(17) that leader and follower share, with the guards that make a
    controller safe in any loop (:mod:`coopctrl.safety`).

    A controller is complete on its own: give it the robot's own clock, joint state and wrist
    reading at every control step (:meth:`step`) and it returns joint torques. It needs nothing
    from a simulator or a runner:

    * **sampled sensing** (the default): the reading of a real loop is at least one sample old,
      and through the force loop (13)-(14) an old reading is unstable when the hand looks much
      heavier than the object (:mod:`coopctrl.sensing`). At its first step the controller
      computes its own loop gain from its model and the offline constants
      (:meth:`estimated_loop_matrix`) and designs a :class:`~coopctrl.sensing.WrenchLowPass` at
      ``filter_margin`` of the stable window; the first reading starts the filter.
      :meth:`design_wrench_filter` designs it again (after a large change of posture, a new
      rate or a new margin).
    * ``sensing="instantaneous"``: the paper's law on the reading as it is, for plants that solve
      the algebraic loop of readings and torques exactly (the ideal runs).
    * **clock, sensor and output guards** (:class:`~coopctrl.safety.SafetyLimits`): a refused
      call raises and leaves the controller as it was; sensor faults are ridden through or end
      in the safe mode; a returned torque is always finite.

    ``copy.deepcopy`` and pickle give a controller that steps bit-equal to this one from then
    on. A controller is not thread-safe: one thread steps it (two threads stepping one
    controller can both be accepted at the same time ``t``).

    Args:
        robot: this robot's model (its controller believes these parameters).
        team: the offline constants.
        index: this robot's index in ``team.grasps`` (0 is the leader by convention).
        null_space: the self-motion task; default :class:`DampedNullSpace`.
        sensing: ``"sampled"`` or ``"instantaneous"`` (above).
        period: the nominal control period [s]; ``None`` learns it from the first two
            consecutive accepted intervals that agree within
            :data:`~coopctrl._clock.PERIOD_AGREEMENT` (or the median of
            :data:`~coopctrl._clock.PERIOD_INTERVALS` that do not), checked as a given one.
        wrench_filter: sampled sensing: a :class:`~coopctrl.sensing.WrenchFilter` to use as it
            is, or a float ``alpha`` for a :class:`~coopctrl.sensing.WrenchLowPass` checked
            against the loop gain at the first step; ``None`` designs one.
        filter_margin: fraction of the stable edge used when designing, in (0, 1).
        delay: sampled sensing: the reading's age in samples, >= 1 (1: the previous sample, what
            a plain loop gives; more through a middleware or a slow sensor bus). The filter is
            designed for it (:func:`~coopctrl.sensing.stable_filter_bound`).
        safety: the guards' limits; default :class:`~coopctrl.safety.SafetyLimits()`.
    """

    def __init__(
        self,
        robot: MobileManipulator,
        team: TeamConstants,
        index: int,
        null_space: NullSpaceTask | None = None,
        *,
        sensing: str = "sampled",
        period: float | None = None,
        wrench_filter: WrenchFilter | float | None = None,
        filter_margin: float = 0.8,
        delay: int = 1,
        safety: SafetyLimits | None = None,
    ) -> None:
        if not isinstance(robot, MobileManipulator):
            raise ConfigurationError(f"robot must be a MobileManipulator, got {type(robot)}")
        if not isinstance(team, TeamConstants):
            raise ConfigurationError(f"team must be TeamConstants, got {type(team).__name__}")
        if not (isinstance(index, int) and 0 <= index < team.n_robots):
            raise ConfigurationError(f"index must be in [0, {team.n_robots}), got {index!r}")
        if sensing not in SENSING_MODES:
            raise ConfigurationError(f"sensing must be one of {SENSING_MODES}, got {sensing!r}")
        if not 0.0 < filter_margin < 1.0:
            raise ConfigurationError(f"filter_margin must be in (0, 1), got {filter_margin!r}")
        if not (wrench_filter is None or isinstance(wrench_filter, (WrenchFilter, float, int))):
            raise ConfigurationError(
                "wrench_filter must be a WrenchFilter, a float alpha or None, got"
                f" {type(wrench_filter).__name__}"
            )
        if sensing == "instantaneous" and (wrench_filter is not None or delay != 1):
            raise ConfigurationError("wrench_filter and delay apply to sampled sensing only")
        if isinstance(delay, bool) or not isinstance(delay, int) or delay < 1:
            raise ConfigurationError(f"delay must be an integer >= 1 (samples), got {delay!r}")
        safety = SafetyLimits() if safety is None else safety
        if not isinstance(safety, SafetyLimits):
            raise ConfigurationError(f"safety must be SafetyLimits, got {type(safety).__name__}")
        self.robot = robot
        self.object = team.object
        self.index = index
        self.law = ImpedanceLaw(team.D, team.K, float(team.c[index]))
        self._null_space = null_space or DampedNullSpace()
        self.sensing = sensing
        self.safety = safety
        self.filter_margin = float(filter_margin)
        self.delay = delay
        grasp = team.grasps[index]
        self._team_grasps = team.grasps  # every grasp: offline constants (Remark 3)
        self._team_inertias = team.task_inertias
        self._team_c = np.array(team.c, dtype=float)
        self._R_oi_T = grasp.rotation.T.copy()  # object axes in grasp axes
        self._l_body = grasp.translation.copy()  # grasp origin from the CoM, object axes
        # J_oi^T F_int is constant in object axes: [f; tau + l_b x f] of the object-frame block
        self._team_f_int = team.internal_wrench_object_frame().reshape(-1, 6)  # object axes
        f_int = self._team_f_int[index]
        self._f_int_obj_body = grasp_jacobian(self._l_body).T @ f_int
        # the constants of the compiled step in one buffer, and the step's arrays in another
        # (views of both below; overwritten at every prepare)
        self._constants, jump = step_constants(self.law, team.object, grasp,
                                               self._f_int_obj_body, safety)  # fmt: skip
        self._step = np.zeros(kern.STEP_SIZE)
        v = kern.buffer_views(self._step, kern.STEP_LAYOUT)
        self._R_o, self._p_o, self._xd_o, self._l = v["R_o"], v["p_o"], v["xd_o"], v["l"]
        self._reference_views = (v["p_d"], v["R_d"], v["xd_d"], v["xdd_d"])
        self._error, self._inv_M_o, self._U0 = v["error"], v["inv_M_o"], v["U0"]
        self._alpha, self._reading = v["alpha"], v["reading"]
        self._tau_in = np.zeros(robot.nv)
        self._nv = robot.nv
        self._pending = None
        self._tau = None
        #: What the guards have seen (:class:`~coopctrl.safety.Faults`).
        self.faults = Faults()
        self._monitor = WristMonitor(safety, robot.effort_limit, team.object.weight(), jump)
        self._speed_guard = SpeedGuard(safety, robot)
        self._safe_hold = SafeHold(safety, team.object, self.law.c, self._f_int_obj_body)
        self._wrench_filter = wrench_filter if isinstance(wrench_filter, WrenchFilter) else None
        self._alpha_asked = None if isinstance(wrench_filter, WrenchFilter) else wrench_filter
        self._filter_proposed: WrenchFilter | None = None
        #: Sampled sensing: the force-loop gain ``g`` the filter was designed for.
        self.loop_gain: float | None = None
        # the clock (coopctrl._clock), its buffer read and advanced by the compiled step; a
        # period given here is checked like a learned one
        self._timing = ControlClock(safety, self.faults, self._check_period,
                                    self._check_first_time, self._monitor.period_known)  # fmt: skip
        self._clock = self._timing.buffer
        #: the compiled regular step (coopctrl._compiled_step), refreshed at every commit
        self._compiled = self._compiled_driver()
        #: Steps taken in one compiled call (:meth:`step` on a regular step of a built-in
        #: configuration); the others went through the Python path.
        self.compiled_steps = 0
        #: what this controller tracks (coopctrl._reference): the leader's trajectory or a
        #: follower's estimate
        self._reference = self._start_reference()
        if period is not None:
            self._timing.give(positive("period", period))

    #: The buffers the compiled kernels read and write; many attributes are views of them
    #: (:class:`~coopctrl._buffers.BufferViews`); the compiled step is not copied but built
    #: again.
    _BUFFERS = ("_step", "_constants", "_clock")
    _NOT_COPIED = ("_compiled",)

    def _compiled_driver(self) -> CompiledStep:
        buffers = (self._step, self._constants, self._clock)
        return CompiledStep(self.robot._core, buffers, self._speed_guard.plausible, self._tau_in,
                            self._monitor)  # fmt: skip

    def _restored(self) -> None:
        self._compiled = self._compiled_driver()
        self._refresh_compiled_step()

    @property
    def null_space(self) -> NullSpaceTask:
        """The self-motion task (:class:`NullSpaceTask`)."""
        return self._null_space

    @null_space.setter
    def null_space(self, task: NullSpaceTask) -> None:
        self._null_space = task
        self._compiled.invalidate()

    @property
    def wrench_filter(self) -> WrenchFilter | None:
        """Sampled sensing: the filter of the reading (designed at the first step unless given);
        ``None`` for instantaneous sensing."""
        return self._wrench_filter

    @wrench_filter.setter
    def wrench_filter(self, flt: WrenchFilter | None) -> None:
        self._wrench_filter = flt
        self._compiled.invalidate()

    # -- the clock (coopctrl._clock) ------------------------------------------------------------
    @property
    def period(self) -> float | None:
        """The nominal control period [s] (given, or learned from the first accepted intervals
        that agree), ``None`` while it is still to learn."""
        return self._timing.period

    @property
    def _t_last(self) -> float | None:
        """The last accepted step time (the controller's own clock), or ``None``."""
        return self._timing.t_last

    def _check_period(self, period: float) -> None:
        """Refuse a period at which this controller's own discretisation is unstable."""

    def _check_first_time(self, t: float) -> None:
        """Refuse a first step time this controller's reference cannot start at."""
        self._reference.check_first_time(t, self.faults)

    def _check_loop(self, flt: WrenchFilter, period: float) -> None:
        """Refuse a design whose sampled loop (filter ``flt``, ``period``) is unstable."""

    def resume(self, t: float) -> None:
        """Declare that the clock jumped to ``t`` [s]: the next step comes one period after ``t``
        and the task resumes where it stopped (the leader's trajectory and a follower's
        performance bound are paused over the gap; the estimate is kept). A period learned from
        the steps (not given at construction) is learned again from the next intervals.

        Raises:
            ClockError: ``t`` is not a finite real number, or no step has been accepted yet.
        """
        self._timing.resume(t)
        self._compiled.invalidate()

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
    def _start_reference(self) -> Reference:
        """What this controller tracks (:mod:`coopctrl._reference`), built at the end of its
        construction."""

    def _compiled_reference(self, t: float):
        """``(path, estimate, t, dt)`` for :func:`~coopctrl._kernels.cooperative_prepare` at the
        controller's time ``t`` (a path at ``t``; an estimate ``t - t0`` after its start,
        ``t - t_last`` after the last step), or ``None``: the reference is evaluated in
        Python."""
        tables = self._reference.tables()
        if tables is None:
            return None
        path, estimate = tables
        if estimate.size == 0:
            return path, estimate, t, 0.0
        return path, estimate, t - self._clock.item(_T0), t - self._clock.item(_T_LAST)

    # -- the step -----------------------------------------------------------------------------
    def prepare(self, t: float, q: np.ndarray, v: np.ndarray) -> None:
        """Everything of the step that does not depend on the wrench reading.

        Args:
            t: time [s], on the controller's clock (see :class:`~coopctrl.safety.SafetyLimits`).
            q: this robot's configuration (nq,), a float64 numpy array.
            v: this robot's velocity (nv,), likewise.

        Raises:
            ClockError, DimensionError, NonFiniteInputError: the call is refused and changes
                nothing.
        """
        t_own = self._timing.check(t)
        native = v.__class__ is np.ndarray and v.dtype == np.float64 and v.dtype.isnative
        if native and v.shape == (self._nv,):  # before the terms, which v = 1e160 overflows
            self._speed_guard.check(v, self.faults)
        terms = self.robot.update(q, v)
        if not native:
            self._speed_guard.check(terms.v, self.faults)  # the robot's own, converted copy
        compiled = self._compiled_reference(t_own)
        reference = compiled
        if compiled is None:  # the reference from Python: a trajectory's or an estimator's
            p_o, R_o, xd_o, _ = self.object_state(terms)
            desired = self._reference.evaluate(t_own, self._t_last, p_o, R_o, xd_o)
            for view, value in zip(self._reference_views, desired):
                view[:] = value
            reference = (NO_TABLE, NO_TABLE, t_own, 0.0)  # the one now in the step buffer
        peak = kern.cooperative_prepare(
            self._step, self._constants, *reference, terms.rotation, terms.translation,
            terms.twist, terms.Lambda, terms.mu, terms.p,
        )  # fmt: skip
        if compiled is not None:
            self._reference.computed(t_own, peak)
        tau_in = self.null_space.torque(self.robot, self._p_o, self._R_o, self._xd_o)
        if tau_in is None:
            tau_in = _default_null_space_torque(terms, self._tau_in)
        self._pending = (t_own, terms, tau_in)  # the prepared step; its arrays are in _step
        self._tau = None

    def wrench_feedthrough(self) -> np.ndarray:
        """``dU/dF = Lambda J_oi M_o^-1 J_oi^T - I`` (6, 6) at the prepared state: the
        force-loop gain of :mod:`coopctrl.sensing`."""
        self._prepared()
        return self._alpha

    def estimated_loop_matrix(self) -> np.ndarray:
        """This robot's estimate of the sampled force loop ``K`` (:mod:`coopctrl.sensing`) at
        the prepared state, from its own model and the offline constants only.

        Each robot's task-space inertia is taken in its grasp frame's axes and carried to world
        axes with the grasp's rotation ``R_o R_oj`` (``R_o`` as this robot measures it): the
        shared :attr:`TeamConstants.task_inertias` when the team agreed on them, else this
        robot's own ``Lambda_i`` for every robot (exact for identical robots holding the object
        alike).
        """
        return loop_matrix(*self._team_model(), self._inv_M_o)

    def _team_model(self) -> tuple[list, list]:
        """Every robot's ``Lambda_j`` and ``J_oj`` in world axes at the prepared state, as this
        robot sees them (:meth:`estimated_loop_matrix`)."""
        terms = self._prepared()[1]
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
        return Lambdas, J_ois

    def design_wrench_filter(self, margin: float | None = None) -> WrenchLowPass:
        """Design the sampled-sensing filter at the prepared state and use it from the next
        reading on: a :class:`~coopctrl.sensing.WrenchLowPass` at ``margin`` (default
        :attr:`filter_margin`) of the stable edge of this robot's loop
        (:meth:`estimated_loop_matrix`) read :attr:`delay` samples late; ``2/(1 + g)`` for one
        sample. The filter keeps the filtered wrench it had, so the step after a re-design is
        smooth.

        Raises:
            ConfigurationError: instantaneous sensing, no prepared step, or a bad margin.
        """
        if self.sensing != "sampled":
            raise ConfigurationError("design_wrench_filter: the controller senses instantaneously")
        margin = self.filter_margin if margin is None else margin
        flt = self._design_filter(margin, None)
        if self.wrench_filter is not None and self.wrench_filter.state is not None:
            flt.reset(self.wrench_filter.state)
        self.wrench_filter, self.filter_margin = flt, float(margin)
        return flt

    def _design_filter(self, margin: float, alpha) -> WrenchLowPass:
        K = self.estimated_loop_matrix()
        if alpha is None:
            flt = WrenchLowPass.design_for_loop(K, margin, self.delay)
        else:  # a user's alpha, checked against the edge
            flt = WrenchLowPass(alpha, loop_gain(K), bound=stable_filter_bound(K, self.delay))
        self.loop_gain = flt.gain
        return flt

    def _prepared(self):
        if self._pending is None:
            raise ConfigurationError("call prepare(t, q, v) before this")
        return self._pending

    def torque_affine(self) -> tuple[np.ndarray, np.ndarray]:
        """``(tau0, T)`` with ``tau = tau0 + T F`` at the prepared state, for a plant that
        solves the algebraic force loop exactly (the paper's instantaneous sensing).

        ``tau0`` (nv,) is the torque for a zero reading, ``T = J^T dU/dF`` (nv, 6).
        """
        _, terms, tau_in = self._prepared()
        return wrench_to_torque(terms, self._U0, tau_in), terms.J.T @ self._alpha

    def torque(self, wrench: np.ndarray) -> np.ndarray:
        """Joint torques (nv,) for the wrench reading at the prepared state.

        The reading goes through the sensor checks (:mod:`coopctrl.safety`: a non-finite or
        implausible reading is replaced by the last good one, or before any good one gives the
        safe mode's hold torque for this step; a persistent fault switches to the safe mode)
        and, with sampled sensing, the filter.

        Args:
            wrench: ``F_i``, the wrench the object exerts on this end effector, ``[force;
                torque about the grasp origin]`` in world axes (6,) [N, N m].

        Raises:
            DimensionError: the reading is not a float array of shape (6,).
            NonFiniteInputError: the torque would not be finite (a state or reading too large).
        """
        t, terms, tau_in = self._prepared()
        monitor, flt = self._monitor, None
        if self.sensing == "sampled":
            flt = self.wrench_filter
            if flt is None:  # the first step: design from this robot's own loop
                flt = self._design_filter(self.filter_margin, self._alpha_asked)
                if self.period is not None:
                    self._check_loop(flt, self.period)
        F = monitor.validated(wrench)
        tau = np.empty(terms.J.shape[1])
        good = monitor.last_good
        if flt is None or type(flt) is WrenchLowPass:  # check, filter and (9) in one call
            lowpass = flt is not None and flt.state is not None
            filtered = self._reading if flt is None else flt._proposal_buffer()
            code = kern.sensed_torque(
                F, self._step, self._constants, monitor.previous,
                self._reading if good is None else good, good is not None, terms.J, terms.g,
                monitor.effort_limit, terms.JbarT, tau_in, flt.state if lowpass else F,
                flt.alpha if lowpass else 0.0, filtered, tau,
            )  # fmt: skip
            reading, reason = monitor.classified(F, code % kern.TORQUE_NONFINITE, t)
            if flt is not None and reading is not None:
                flt._set_proposal(filtered)
            finite = code < kern.TORQUE_NONFINITE
        else:  # a user's filter, between the same kernels
            reading, reason = monitor.check(F, terms, self._l, self._xd_o, t)
            if reading is not None:
                reading = flt.propose(reading, self._alpha)
                kern.reading_torque(terms.J, terms.JbarT, self._U0, self._alpha, reading,
                                    tau_in, tau)  # fmt: skip
            finite = math.isfinite(tau.dot(tau))
        if reading is None or self.faults.safe_mode or reason:
            self._safe_hold.torque(terms, self._R_o, self._l, tau)
            finite = math.isfinite(tau.dot(tau))
        if not finite:
            self.faults.nonfinite += 1
            raise NonFiniteInputError(
                f"the torque at t = {t:.6g} s would not be finite (q, v or the reading too large:"
                f" max |v| = {np.max(np.abs(terms.v)):.3g}); the step is refused"
            )
        self._filter_proposed, self._tau = flt if reading is not None else None, tau
        return tau

    def commit(self) -> None:
        """Accept the prepared step: the clock, the sensor checks, the filter and (followers)
        the estimate advance from it.

        Raises:
            ConfigurationError: no torque was computed for the prepared step.
        """
        if self._tau is None:
            raise ConfigurationError("call prepare(t, q, v) and torque(wrench) before commit()")
        self._timing.accept(self._pending[0])
        self._monitor.commit(self.faults)
        if self._filter_proposed is not None:
            self._filter_proposed.commit()
            self.wrench_filter = self._filter_proposed
        self._reference.commit()
        self._tau = None
        self._refresh_compiled_step()

    def _refresh_compiled_step(self) -> None:
        """Build (or keep) the compiled regular step for the state after a committed step
        (:class:`~coopctrl._compiled_step.CompiledStep`: when it applies)."""
        self._compiled.refresh(
            ready=self.period is not None and not self.faults.safe_mode,
            reference=self._reference.tables(),
            wrench_filter=self.wrench_filter,
            reading=None if self.sensing == "sampled" else self._reading,
            null_space=self.null_space,
        )

    def _compiled_step_taken(self, t: float) -> None:
        """After the compiled step took a step at the controller's time ``t``."""
        self._pending = (t, self.robot.terms, self._tau_in)
        self.compiled_steps += 1
        self._reference.step_taken(t)

    def _answer_message(self, message: bytes, after_step: float):
        """A robot process's answer to the plant server's state message of a step after
        ``after_step`` in one compiled call (``ControlStep.answer``, which reads and writes the
        process protocol's layouts), or ``None``: the process then takes the message through
        :meth:`step` and its own checks."""
        answer = self._compiled.answer(message, after_step)
        if answer is not None:
            self._compiled_step_taken(self._clock.item(_T_LAST))
        return answer

    def step(self, t: float, q: np.ndarray, v: np.ndarray, wrench: np.ndarray) -> np.ndarray:
        """One control step on this robot's own measurements.

        Args:
            t: time [s]: finite, after the last step, by at most ``max_step_ratio`` periods.
            q: configuration (nq,); v: velocity (nv,): float64 numpy arrays.
            wrench: wrist reading ``F_i`` (6,) [N, N m], world axes, about the grasp origin.

        Returns:
            Joint torques (nv,) [N, N m], always finite.

        Raises:
            ClockError, DimensionError, NonFiniteInputError: the step is refused and the
                controller is left as it was before the call.
        """
        if self._compiled.current is not None:  # a regular step in one call (else Python's)
            tau = np.empty(self._nv)
            try:
                taken = self._compiled.step(t, q, v, wrench, tau)
            except ValueError as exc:  # the core's check: the model or data changed under it
                raise ConfigurationError(f"{self.robot.name}: {exc}") from None
            if taken:
                self._compiled_step_taken(self._clock.item(_T_LAST))
                return tau
        self.prepare(t, q, v)
        tau = self.torque(wrench)
        self.commit()
        return tau

    def clear_faults(self) -> None:
        """Leave the safe mode (once its cause is mended); the counts are kept."""
        self.faults.safe_mode, self.faults.reason = False, ""
        self._monitor.clear()
        self._refresh_compiled_step()

    @property
    def last_error(self) -> np.ndarray:
        """Pose error ``x_o (-) x_d`` (6,) of the last prepared step (the controller's array,
        overwritten at the next prepare: copy what you keep)."""
        self._prepared()
        return self._error


class LeaderController(CooperativeController):
    """The leader: it knows the desired trajectory of the object's centre of mass.

    Args:
        robot, team, index, null_space: as :class:`CooperativeController`.
        trajectory: the desired object pose ``x_dl(t)`` (an :class:`~coopctrl.trajectory.
            SE3Trajectory`).
        **options: the keyword options of :class:`CooperativeController` (``sensing``,
            ``period``, ``wrench_filter``, ``filter_margin``, ``safety``).
    """

    def __init__(
        self, robot, team, index, trajectory: SE3Trajectory, null_space=None, **options
    ) -> None:
        self._trajectory = trajectory
        super().__init__(robot, team, index, null_space, **options)

    def _start_reference(self) -> TrajectoryReference:
        return TrajectoryReference(self._trajectory)  # checks it

    @property
    def trajectory(self) -> SE3Trajectory:
        """The desired object pose ``x_dl(t)`` the leader tracks (fixed at construction: the
        compiled step evaluates a minimum-jerk path's table made then)."""
        return self._reference.trajectory


class FollowerController(CooperativeController):
    """A follower: it estimates the leader's desired trajectory from the object's motion.

    Its constructor takes no trajectory and its step no leader data: only offline constants and
    its own measurements. The estimate starts at the object's pose at the first step
    (``x_df(0) = x_o(0)``) and advances by explicit Euler on SE(3) between steps:
    ``p_df += dt v_df``, ``R_df = exp3(dt w_df) R_df``; (23) gives ``xdd_df`` analytically from
    the measured object velocity (docs/design.md). The orientation error rate is taken as
    ``w_o - w_df``, exact to first order in the error. Once the period is known (given, or at
    the second step) the estimator checks that this explicit update is stable
    (:meth:`~coopctrl.estimation.TrajectoryEstimator.check_period`).

    Args:
        robot, team, index, null_space: as :class:`CooperativeController`.
        estimator: the estimator law, e.g. a
            :class:`~coopctrl.estimation.PrescribedPerformanceEstimator` with six axes.
        allow_communication: must be ``True`` to accept an estimator that is told the
            leader's trajectory (:class:`~coopctrl.estimation.ExplicitReference`), which is a
            comparison, not a decentralized method.
        initial_estimate: where the estimate starts; default the estimator's
            :meth:`~coopctrl.estimation.TrajectoryEstimator.initial_estimate` at the first step
            (the object's pose, the paper's choice, which makes ``e(0) = 0``; the leader's
            desired pose for :class:`~coopctrl.estimation.ExplicitReference`). A start with
            ``|e_j(0)| >= rho_j(0)`` is refused at the first step (Theorem 2 needs it strict).
        **options: the keyword options of :class:`CooperativeController`.

    Raises:
        ConfigurationError: also when the estimator's update is unstable at the given period.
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
        **options,
    ) -> None:
        self.estimator = check_follower_estimator(estimator, allow_communication)
        performance = getattr(estimator, "performance", None)
        for owner, name in ((estimator, "k"), (performance, "rho0"), (performance, "rho_inf")):
            shape = np.shape(getattr(owner, name, 0.0))
            if shape not in ((), (6,)):
                raise DimensionError(
                    f"estimator: its {name} has shape {shape}; a follower of a 6-D team needs"
                    " one value for every axis (a scalar) or six"
                )
        self._initial = None if initial_estimate is None else pin.SE3(initial_estimate)
        super().__init__(robot, team, index, null_space, **options)
        weight = getattr(estimator, "weight", None)  # an estimator normalised by 1/(1 - w_i)
        if weight is not None:
            expected = impedance_weight(float(team.c[index]), team.n_robots)
            if abs(weight - expected) > 1e-12:
                raise ConfigurationError(
                    f"estimator: built for the weight w = {weight:.6g}, but the team gives robot"
                    f" {index} c = {team.c[index]:.6g} of N = {team.n_robots}, w ="
                    f" {expected:.6g}; build it with c=team.c[{index}],"
                    f" n_robots=team.n_robots"
                )

    def _start_reference(self) -> EstimatedReference:
        return EstimatedReference(self.estimator, self.index, self._clock, self._initial)

    @property
    def compiled_estimator(self) -> bool:
        """Whether the compiled step evaluates the estimator (a prescribed-performance estimator
        with an exponential performance function, six axes); else it is called from Python
        through its interface."""
        return self._reference.compiled

    @property
    def barrier_events(self) -> int:
        """Steps at which the estimator met its barrier (``|e_j/rho_j| >= xi_max``, clipped)."""
        return self._reference.barrier_events

    def _check_period(self, period: float) -> None:
        self.estimator.check_period(period, self.law.D, self.law.K)
        if self.wrench_filter is not None and self._pending is not None:  # a learned period
            self._check_loop(self.wrench_filter, period)

    def _check_loop(self, flt: WrenchFilter, period: float) -> None:
        has_bounds = getattr(self.estimator, "performance", None) is not None
        if isinstance(flt, WrenchLowPass) and has_bounds:  # a user's own filter: not modelled
            self.estimator.check_loop(self.sampled_loop(period, flt.alpha))

    def sampled_loop(self, period: float | None = None, alpha: float | None = None) -> SampledLoop:
        """The team's sampled loop as this follower sees it at the prepared state
        (:class:`~coopctrl.loop.SampledLoop`): every robot's ``Lambda_j`` as in
        :meth:`estimated_loop_matrix`, every robot's filter equal to this one's (``alpha``,
        default this controller's; the paper's instantaneous readings when it senses so), its
        :attr:`delay`, this follower estimating with its estimator's ``rho_inf`` and the other
        robots on fixed references.

        Raises:
            ConfigurationError: no prepared step, no period, or an estimator without
                ``rho_inf`` (``performance.final``).
        """
        period = self.period if period is None else period
        if period is None:
            raise ConfigurationError("sampled_loop: the period is not known yet")
        performance = getattr(self.estimator, "performance", None)
        if performance is None:
            raise ConfigurationError("sampled_loop: the estimator has no performance function")
        Lambdas, J_ois = self._team_model()
        n = len(Lambdas)
        if self.sensing == "sampled":
            if alpha is None:
                if not isinstance(self.wrench_filter, WrenchLowPass):
                    raise ConfigurationError("sampled_loop: no low-pass filter designed yet")
                alpha = self.wrench_filter.alpha
            alphas = np.full(n, float(alpha))
        else:
            alphas = None
        rho_inf = np.broadcast_to(np.asarray(performance.final, dtype=float), (6,))
        return SampledLoop(
            tuple(Lambdas), tuple(J_ois), np.linalg.inv(self._inv_M_o), np.asarray(self._team_c),
            np.broadcast_to(self.law.D, (6,)), np.broadcast_to(self.law.K, (6,)), float(period),
            (self.index,), rho_inf, alphas, self.delay, self._hold_wrenches(J_ois),
        )  # fmt: skip

    def _hold_wrenches(self, J_ois) -> np.ndarray:
        """Every hand's wrench at a still hold (world axes) as this robot sees the object at
        the prepared state, from the offline constants: (15) at rest
        (:func:`~coopctrl.loop.hold_wrenches`)."""
        R_o = self._prepared()[1].pose.rotation @ self._R_oi_T
        F_int = np.hstack([self._team_f_int[:, :3] @ R_o.T, self._team_f_int[:, 3:] @ R_o.T])
        return hold_wrenches(J_ois, self._team_c, self.object.mass, F_int)

    @property
    def estimate(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The current estimate ``(p_df, R_df)`` of the leader's desired pose, or ``None``."""
        ref = self._reference
        return (ref.p_df.copy(), ref.R_df.copy()) if ref.started else None

    def performance_bound(self) -> np.ndarray | None:
        """``rho(t - t0)`` (6,) [m, rad] at the last prepared step, the bound ``|e| < rho`` of
        (1) (prescribed-performance estimators; ``None`` otherwise or before a step)."""
        return self._reference.performance_bound()

    def normalized_error(self) -> np.ndarray | None:
        """``xi = e/rho`` (6,) of the last prepared step (prescribed-performance estimators)."""
        if self._reference.proposed is None:
            return None
        return self._reference.normalized_error(self.last_error)
