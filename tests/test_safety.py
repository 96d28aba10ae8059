"""A controller is safe on its own: its clock, its input checks, its sensor-fault detection and
safe mode, its estimator's stability check, and the runner's divergence detection."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given
from hypothesis import strategies as st

from coopctrl import (
    ClockError,
    ConfigurationError,
    CoopCtrlError,
    DimensionError,
    ExponentialPerformance,
    FollowerController,
    LeaderController,
    NonFiniteInputError,
    PrescribedPerformanceEstimator,
    SafetyLimits,
    SensorFaultError,
    SimulationDivergedError,
    TeamConstants,
    free_flying_hand,
    largest_stable_gain,
)
from coopctrl.estimation import STABLE_GAIN_MARGIN, estimator_loop_radius
from coopctrl.scenarios.youbots3d import Youbots3DConfig, build, run_one
from coopctrl.sim.closed_chain import WristSensor
from coopctrl.sim.ideal import IdealPlant
from coopctrl.sim.runner import DivergenceLimits, run_closed_chain

MOVING = Youbots3DConfig(duration=2.5, hold=0.3, segment=2.0, travel_x=0.4, travel_y=0.1)
HOLD = Youbots3DConfig(duration=1.0, hold=100.0)


def _twin_steps(n=30, cfg=MOVING):
    """Two fresh two-youBot setups and the states, readings and times of the first n steps of a
    third (sampled sensing): the calls to replay on the first and its twin."""
    setup, twin = build(cfg, "exact"), build(cfg, "exact").controllers
    recorder = build(cfg, "exact")
    plant, ctrls = recorder.plant, recorder.controllers
    calls = []
    F = plant.last_wrenches
    for k in range(n):
        t = k * plant.dt
        states = [plant.robot_state(i) for i in range(2)]
        calls.append((t, states, F.copy()))
        F = plant.step([c.step(t, *s, F[i]) for i, (c, s) in enumerate(zip(ctrls, states))])
    return setup, twin, calls


def _same_future(a, b, calls):
    """Both controller pairs give identical torques on the same calls."""
    for t, states, F in calls:
        for i in range(2):
            ta = a[i].step(t, *states[i], F[i])
            tb = b[i].step(t, *states[i], F[i])
            assert np.array_equal(ta, tb), (t, i)


# -- the clock ------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "bad_t", [np.nan, np.inf, 1e300, 1e6, -1e6, "soon", 0.004, 0.005 - 1e-12, 0.0049]
)
def test_a_refused_time_changes_nothing(bad_t):
    """Non-finite, repeated, backwards, too large (over 5 periods) or not a number: refused
    with a ClockError naming t and the allowed range; later steps as if it never came."""
    setup, twin, calls = _twin_steps(12)
    ctrls = setup.controllers
    # replay the first 6 calls on both, then a bad time on one of them only
    _same_future(ctrls, twin, calls[:6])
    t_last = calls[5][0]
    t = bad_t if isinstance(bad_t, str) or not 0.004 <= bad_t < 0.005 else t_last - (0.005 - bad_t)
    for ctrl in ctrls:
        _, states, F = calls[6]
        with pytest.raises(ClockError, match="t"):
            ctrl.step(t, *states[ctrl.index], F[ctrl.index])
        assert ctrl.faults.clock == 1
    _same_future(ctrls, twin, calls[6:])


def test_clock_allows_up_to_the_ratio_and_learns_its_period():
    setup, _, calls = _twin_steps(3)
    leader = setup.controllers[0]
    assert leader.period == pytest.approx(1e-3)  # given by the scenario
    t, states, F = calls[-1]
    leader.step(t + 5e-3, *states[0], F[0])  # 5 periods: allowed
    with pytest.raises(ClockError, match=r"allowed is .* < t <= "):
        leader.step(t + 5e-3 + 5.001e-3, *states[0], F[0])
    # a controller told no period learns it from its first two steps, within max_period
    hand = free_flying_hand(2.0, [0.01] * 3)
    team = setup.controllers[0]._team_grasps  # the scenario's grasps
    box = setup.plant.object
    ctrl = LeaderController(
        hand, TeamConstants(box, team, 20.0, 100.0, [0.5, 0.5]), 0, setup.trajectory
    )
    q, v = pin.neutral(hand.model), np.zeros(6)
    F = np.array([0, 0, -3.9, 0, 0, 0.0])
    ctrl.step(1.0, q, v, F)
    with pytest.raises(ClockError, match="max_period"):
        ctrl.step(1.5, q, v, F)
    ctrl.step(1.002, q, v, F)
    assert ctrl.period is None  # one interval teaches nothing yet
    ctrl.step(1.004, q, v, F)
    assert ctrl.period == pytest.approx(2e-3)
    with pytest.raises(ConfigurationError, match="max_step_ratio"):
        SafetyLimits(max_step_ratio=1.0)
    with pytest.raises(ConfigurationError, match="min_period must be < max_period"):
        SafetyLimits(min_period=0.2)


def _unclocked_pair():
    """A leader and a follower built without a period (as in the README's snippet), and what
    they read at a still hold of the two-youBot scenario."""
    from coopctrl import ExponentialPerformance
    from coopctrl.scenarios.youbots3d import team_constants

    setup = build(MOVING, "exact")
    constants = team_constants(MOVING)
    robots = [c.robot for c in setup.controllers]
    perf = ExponentialPerformance([0.5] * 6, [0.01] * 3 + [0.02] * 3, 1.0)
    estimator = PrescribedPerformanceEstimator(perf, 1.5, c=0.5, n_robots=2)
    ctrls = [LeaderController(robots[0], constants, 0, setup.trajectory),
             FollowerController(robots[1], constants, 1, estimator)]  # fmt: skip
    states = [setup.plant.robot_state(i) for i in range(2)]
    return ctrls, states, setup.plant.last_wrenches


def test_clocks_that_would_brick_or_jump_a_controller_are_refused():
    """Issue 23: a second call 1 us after the first no longer teaches a 1 us period (the
    1 kHz steps after it run); a first time of 1e300 is refused; a leader on an epoch clock
    is refused at its first step instead of jumping to the goal; a string time is refused;
    resume() learns a learned period again."""
    ctrls, states, F = _unclocked_pair()
    leader, follower = ctrls
    for c in ctrls:
        with pytest.raises(ClockError, match="too large for its float"):
            c.step(1e300, *states[c.index], F[c.index])
        with pytest.raises(ClockError, match="real number"):
            c.step("0.004", *states[c.index], F[c.index])
    with pytest.raises(ClockError, match="past the end of the leader's trajectory"):
        leader.step(1.8e9, *states[0], F[0])
    follower.step(1.8e9, *states[1], F[1])  # a follower has no trajectory: its clock is its own
    ctrls, states, F = _unclocked_pair()
    for c in ctrls:
        i = c.index
        c.step(0.0, *states[i], F[i])
        with pytest.raises(ClockError, match="min_period"):
            c.step(1e-6, *states[i], F[i])
        for k in range(1, 200):  # the 1 kHz loop runs: nothing bricked
            assert np.all(np.isfinite(c.step(k * 1e-3, *states[i], F[i])))
        assert c.period == pytest.approx(1e-3) and c.faults.clock == 1
        c.resume(10.0)
        c.step(10.0008, *states[i], F[i])
        c.step(10.0016, *states[i], F[i])
        assert c.period == pytest.approx(8e-4)  # learned again after the jump


def _glitched_pair(k: float):
    """The unclocked pair with a follower of gain ``k`` (2 is unstable at 2 ms, stable at 1)."""
    from coopctrl import ExponentialPerformance
    from coopctrl.scenarios.youbots3d import team_constants

    ctrls, states, F = _unclocked_pair()
    perf = ExponentialPerformance([0.5] * 6, [0.01] * 3 + [0.02] * 3, 1.0)
    estimator = PrescribedPerformanceEstimator(perf, k, c=0.5, n_robots=2)
    follower = FollowerController(ctrls[1].robot, team_constants(MOVING), 1, estimator)
    return [ctrls[0], follower], states, F


def test_a_glitch_and_a_missed_tick_at_the_start_teach_no_period():
    """Issue 36: a second call 1 us after the first, then the 1 kHz loop one tick late (2 ms
    after the first step): the period was learned from that 2 ms, at which the follower's
    k = 2 is unstable, and every later step was refused with gain advice (the leader learned
    2 ms for a 1 ms loop). The period is learned from two accepted intervals that agree: both
    learn 1 ms and run; a loop that really runs at 2 ms is refused, with the gain advice, at
    the step that confirms it; jittered intervals that never agree give their median."""
    ctrls, states, F = _glitched_pair(2.0)
    for c in ctrls:
        i = c.index
        c.step(0.0, *states[i], F[i])
        with pytest.raises(ClockError, match="min_period"):
            c.step(1e-6, *states[i], F[i])
        for k in range(2, 200):
            assert np.all(np.isfinite(c.step(k * 1e-3, *states[i], F[i])))
        assert c.period == pytest.approx(1e-3) and c.faults.clock == 1
    ctrls, states, F = _glitched_pair(2.0)
    leader, follower = ctrls
    for t in (0.0, 0.002, 0.004):
        leader.step(t, *states[0], F[0])
    assert leader.period == pytest.approx(2e-3)
    follower.step(0.0, *states[1], F[1])
    follower.step(0.002, *states[1], F[1])  # one interval: not yet a period
    with pytest.raises(ConfigurationError, match=r"k = 2 .* period 0.002 s.*use k <= 1.76"):
        follower.step(0.004, *states[1], F[1])
    assert follower.period is None and follower.faults.clock == 0
    ctrls, states, F = _glitched_pair(1.0)
    for c in ctrls:
        t = 0.0
        c.step(t, *states[c.index], F[c.index])
        for dt in (1.0e-3, 1.5e-3, 0.8e-3, 1.3e-3):  # no two consecutive agree within 25 %
            t += dt
            c.step(t, *states[c.index], F[c.index])
            assert c.period is None
        c.step(t + 0.9e-3, *states[c.index], F[c.index])
        assert c.period == pytest.approx(1.0e-3)  # median of the five


def test_resume_after_a_real_jump_pauses_the_task():
    """After resume(t) the controller continues as if the gap had not happened."""
    setup, twin, calls = _twin_steps(10)
    ctrls = setup.controllers
    _same_future(ctrls, twin, calls[:5])
    gap = 1000.0
    shifted = [(t + gap, s, F) for t, s, F in calls[5:]]
    for c in ctrls:
        c.resume(calls[4][0] + gap)
    for (t, states, F), (ts, _, _) in zip(calls[5:], shifted):
        for i in range(2):  # equal to the rounding of t + 1000 s
            a, b = ctrls[i].step(ts, *states[i], F[i]), twin[i].step(t, *states[i], F[i])
            assert np.allclose(a, b, rtol=1e-9, atol=1e-9)
    fresh = build(HOLD, "exact").controllers[0]
    with pytest.raises(ClockError, match="accepted step"):
        fresh.resume(1.0)


# -- inputs ---------------------------------------------------------------------------------------
def test_bad_shapes_types_and_magnitudes_name_the_argument():
    setup, twin, calls = _twin_steps(8)
    leader = setup.controllers[0]
    _same_future(setup.controllers, twin, calls[:4])
    t, states, F = calls[4]
    q, v = states[0]
    cases = [
        ((t, q.reshape(-1, 1), v, F[0]), DimensionError, r"q must be .* shape \(8,\)"),
        ((t, q.tolist(), v, F[0]), DimensionError, "q must be .* got list"),
        ((t, q, v.reshape(-1, 1), F[0]), DimensionError, r"v must be .* shape \(8,\)"),
        ((t, q, v.astype(np.complex128), F[0]), DimensionError, "v must be .* dtype complex128"),
        ((t, q, v, F[0].reshape(6, 1)), DimensionError, r"wrench must be .* shape \(6,\)"),
        ((t, q, v, list(F[0])), DimensionError, "wrench must be .* got list"),
        ((t, q, np.full(8, 1e160), F[0]), NonFiniteInputError, "beyond 100 x its velocity"),
        ((t, q, v, np.full(6, 1e300)), None, None),  # a spike: held, not an error
    ]
    for args, error, match in cases:
        if error is None:
            assert np.all(np.isfinite(leader.step(*args)))
            twin[0].step(*args)
            continue
        with pytest.raises(error, match=match):
            leader.step(*args)
    assert leader.faults.nonfinite == 1 and leader.faults.spikes == 1
    _same_future(setup.controllers, twin, calls[5:])


_garbage_float = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, 1e-300, 1e160, -1e160, 1e300]),
)


@st.composite
def _garbage_call(draw, nq, nv):
    def vector(n):
        kind = draw(st.sampled_from(["good", "scaled", "garbage", "shape", "list"]))
        if kind == "good":
            return None
        if kind == "scaled":
            return draw(st.sampled_from([1e3, 1e80, 1e160, -1e200]))
        if kind == "garbage":
            return np.array(draw(st.lists(_garbage_float, min_size=n, max_size=n)))
        if kind == "shape":
            return np.zeros((n, 1))
        return [0.0] * n

    dt = draw(st.one_of(st.sampled_from([1e-3, 0.0, -1e-3, 1e6]), _garbage_float))
    return dt, vector(nq), vector(nv), vector(6)


@given(calls=st.lists(_garbage_call(8, 8), min_size=1, max_size=6))
def test_garbage_never_gives_a_nan_torque_nor_corrupts_later_steps(calls):
    """Random garbage in every argument: each call returns a finite torque or raises a
    CoopCtrlError, and a twin that saw only the accepted calls gives the same later torques."""
    setup, twin, good = _twin_steps(12)
    ctrls = setup.controllers
    _same_future(ctrls, twin, good[:4])
    t_prev = good[3][0]
    for dt, dq, dv, dF in calls:
        _, states, F = good[4]
        for i, ctrl in enumerate(ctrls):
            q, v = states[i]
            args = [
                t_prev + dt,
                q if dq is None else (q * dq if isinstance(dq, float) else dq),
                v if dv is None else (v * dv if isinstance(dv, float) else dv),
                F[i] if dF is None else (F[i] * dF if isinstance(dF, float) else dF),
            ]
            try:
                tau = ctrl.step(*args)
            except CoopCtrlError:
                continue
            assert np.all(np.isfinite(tau))
            twin[i].step(*args)  # accepted: the twin sees it too
        t_prev = max(ctrls[0]._t_last, ctrls[1]._t_last)
    future = [(t_prev + 1e-3 * (k + 1), s, F) for k, (_, s, F) in enumerate(good[4:8])]
    for t, states, F in future:
        for i in range(2):
            try:
                ta = ctrls[i].step(t, *states[i], F[i])
            except ClockError:  # the two robots' clocks may differ after garbage: skip
                continue
            tb = twin[i].step(t, *states[i], F[i])
            assert np.array_equal(ta, tb)


# -- sensor faults on the two-youBot closed chain -------------------------------------------------
class FaultySensor(WristSensor):
    """An exact sensor that, from read number ``start`` on, misbehaves as told."""

    def __init__(self, fault: str, start: int, value=None, **kw):
        super().__init__(**kw)
        self.fault, self.start, self.value, self.count = fault, start, value, 0
        self._frozen = None

    def read(self, wrench):
        F = super().read(wrench)
        self.count += 1
        if self.count <= self.start:
            self._frozen = F.copy()
            return F
        if self.fault == "spike":
            return self.value if self.count == self.start + 1 else F
        if self.fault == "zero":
            return np.zeros(6)
        if self.fault == "frozen":
            return self._frozen.copy()
        return np.full(6, np.nan)  # "nan": permanently lost


@pytest.mark.parametrize("robot", [0, 1])
@pytest.mark.parametrize("axis", [2, 4])
def test_a_single_huge_spike_keeps_the_grasp(robot, axis):
    """One 1e6 N (or N m) sample: rejected as implausible, held, counted; the run is the
    same as a clean one to the micrometre."""
    clean = build(MOVING, "exact")
    log_clean = run_closed_chain(clean.plant, clean.controllers, MOVING.duration)
    setup = build(MOVING, "exact")
    spike = np.zeros(6)
    spike[axis] = 1e6
    sensors = [WristSensor(), WristSensor()]
    sensors[robot] = FaultySensor("spike", 1200, spike)  # at t = 1.2 s, in motion
    log = run_closed_chain(setup.plant, setup.controllers, MOVING.duration, sensors)
    assert setup.controllers[robot].faults.spikes == 1
    assert np.nanmax(log.constraint_error) < 1e-3
    assert np.max(np.abs(log.p_o - log_clean.p_o)) < 1e-4  # tracking never left the clean run


@pytest.mark.parametrize("robot", [0, 1])
@pytest.mark.parametrize("fault", ["zero", "frozen", "nan"])
def test_a_dead_sensor_is_detected_and_stops_the_run(robot, fault):
    """Stuck at zero, frozen at its last value or permanently NaN, on either robot: the robot's
    own checks find it, its controller holds and brakes, and the runner stops the run."""
    setup = build(MOVING, "exact")
    sensors = [WristSensor(), WristSensor()]
    sensors[robot] = FaultySensor(fault, 800)  # at t = 0.8 s, in motion
    with pytest.raises(SensorFaultError, match=f"robot {robot} stopped the run") as info:
        run_closed_chain(setup.plant, setup.controllers, MOVING.duration, sensors)
    ctrl = setup.controllers[robot]
    kind = {"zero": "stuck", "frozen": "stuck", "nan": "no finite reading"}[fault]
    assert kind in str(info.value) and ctrl.faults.safe_mode
    if fault == "nan":
        assert ctrl.faults.dropouts == 51  # hold_time = 50 ms at 1 kHz, then the safe mode
    else:
        assert ctrl.faults.stuck == 1
    # the run stopped before anything broke
    assert setup.plant.grasp_error() < 1e-3
    other = setup.controllers[1 - robot]
    assert not other.faults.safe_mode and other.faults.replaced == 0


def test_safe_mode_torque_holds_the_still_share_and_brakes():
    """At a still hold the safe-mode torque equals the law's torque on the exact reading
    (both hold the share c of the weight), and moving joints are braked."""
    setup = build(HOLD, "ideal")
    plant, ctrls = setup.plant, setup.controllers
    from coopctrl.sim.runner import _solve_loop

    for i, c in enumerate(ctrls):
        c.prepare(0.0, *plant.robot_state(i))
    F = _solve_loop(plant, ctrls, setup.sensors)
    for i, c in enumerate(ctrls):
        law = c.torque(F[i]).copy()
        hold = np.empty_like(law)
        c._safe_hold.torque(c.robot.terms, c._R_o, c._l, hold)
        assert np.allclose(hold, law, rtol=1e-9, atol=1e-8)
        q, v = plant.robot_state(i)
        v = v + 0.1
        c.prepare(0.0, q, v)
        moving = np.empty_like(law)
        c._safe_hold.torque(c.robot.terms, c._R_o, c._l, moving)
        terms = c.robot.terms
        assert np.allclose(moving - hold, -c.safety.brake_rate * terms.M @ v, atol=1e-8)
    ctrl = ctrls[0]
    ctrl.faults.safe_mode, ctrl.faults.reason = True, "test"
    ctrl.clear_faults()
    assert not ctrl.faults.safe_mode and ctrl.faults.reason == ""


def test_dropouts_within_the_hold_window_are_ridden_through():
    setup = build(MOVING, "exact")
    sensors = [WristSensor(dropout_rate=0.2, seed=3), WristSensor(dropout_rate=0.2, seed=4)]
    log = run_closed_chain(setup.plant, setup.controllers, MOVING.duration, sensors)
    assert all(not c.faults.safe_mode for c in setup.controllers)
    assert sum(c.faults.dropouts for c in setup.controllers) == sum(s.dropouts for s in sensors)
    assert np.nanmax(log.constraint_error) < 1e-4


class _EveryOtherLost(WristSensor):
    """An exact sensor that loses every other reading."""

    def __init__(self, **kw):
        super().__init__(**kw)
        self.count = 0

    def read(self, wrench):
        self.count += 1
        return np.full(6, np.nan) if self.count % 2 == 0 else super().read(wrench)


@pytest.mark.parametrize("robot", [0, 1])
def test_every_other_reading_lost_is_ridden_through_without_clipping(robot):
    """Issue 23: with every other reading lost the leader clipped 292-660 joint samples: the
    2-sample-old substitute fed its filter a reading older than it was designed for. A lost or
    implausible reading now leaves the low-pass filter where it was: no clipped sample, the peak
    effort of a clean run."""
    cfg = Youbots3DConfig(duration=8.0, hold=1.0, segment=3.0, travel_x=0.6, travel_y=0.2)
    clean = build(cfg, "exact")
    peak = run_closed_chain(clean.plant, clean.controllers, cfg.duration).peak_effort_ratio
    setup = build(cfg, "exact")
    sensors = [WristSensor(), WristSensor()]
    sensors[robot] = _EveryOtherLost()
    log = run_closed_chain(setup.plant, setup.controllers, cfg.duration, sensors)
    assert setup.controllers[robot].faults.dropouts == 4000
    assert log.saturated == 0 and log.peak_effort_ratio < 1.05 * peak


# -- the estimator's discretisation ---------------------------------------------------------------
def test_largest_stable_gain_is_the_edge_of_the_radius_and_tighter_than_euler():
    k_max = largest_stable_gain(0.01, 0.5, 20.0, 100.0, 1e-3)
    assert estimator_loop_radius(0.99 * k_max, 0.01, 0.5, 20.0, 100.0, 1e-3) < 1.0
    assert estimator_loop_radius(1.01 * k_max, 0.01, 0.5, 20.0, 100.0, 1e-3) > 1.0
    assert k_max < (1 - 0.5) * 0.01 / 1e-3  # the Euler-alone bound k < (1-w) rho_inf/dt = 5
    # halving the period about doubles it (the fast mode is gamma dt)
    assert largest_stable_gain(0.01, 0.5, 20.0, 100.0, 0.5e-3) == pytest.approx(2 * k_max, 0.05)


class _Unchecked(PrescribedPerformanceEstimator):
    """The same estimator without the period check: to show what the check prevents."""

    def check_period(self, period, D, K):
        pass


def _ideal_pair(k, estimator_cls, dt=1e-3):
    box_grasps = [
        pin.SE3(np.eye(3), np.array([0.15, 0.0, 0.0])),
        pin.SE3(np.eye(3), np.array([-0.15, 0.0, 0.0])),
    ]
    from coopctrl import MinimumJerkSE3, RigidObject

    box = RigidObject.box(0.8, (0.3, 0.2, 0.1))
    team = TeamConstants(box, box_grasps, 20.0, 100.0, [0.5, 0.5])
    pose0 = pin.SE3(np.eye(3), np.array([0.0, 0.0, 1.0]))
    step = MinimumJerkSE3([pose0, pose0 * pin.SE3(np.eye(3), np.array([1e-3, 0, 0]))], [0.1])
    perf = ExponentialPerformance(0.5, 0.01, 20.0)  # at rho_inf after a fraction of a second
    hands = [free_flying_hand(2.0, [0.01] * 3, f"{i}/") for i in range(2)]
    ideal = {"sensing": "instantaneous", "period": dt}
    est = estimator_cls(perf, k, c=0.5)
    leader = LeaderController(hands[0], team, 0, step, **ideal)
    follower = FollowerController(hands[1], team, 1, est, **ideal)
    plant = IdealPlant(box, [free_flying_hand(2.0, [0.01] * 3, f"p{i}/") for i in range(2)],
                       box_grasps)  # fmt: skip
    return plant, [leader, follower], pose0


@pytest.mark.filterwarnings("ignore:follower 1. estimation error at its barrier")
@pytest.mark.parametrize(("fraction", "stable"), [(0.95, True), (1.05, False)])
def test_estimator_edge_on_the_ideal_plant(fraction, stable):
    """The ideal plant is the linearised loop's premise (exact model, instantaneous
    readings, semi-implicit object): just inside the edge the loop's fast mode (the second
    difference of the error) dies out, just outside it grows until the estimator's barrier
    holds it, and it never dies."""
    k_max = largest_stable_gain(0.01, 0.5, 20.0, 100.0, 1e-3)
    plant, ctrls, pose0 = _ideal_pair(fraction * k_max, _Unchecked)
    r = plant.simulate(ctrls, 2.0, 1e-3, pose0)
    e = r.errors[:, 1, 0]
    fast = np.abs(e[2:] - 2.0 * e[1:-1] + e[:-2])[-500:].max()  # [m] per sample^2
    assert (fast < 1e-9) == stable, fast
    if not stable:
        assert fast > 1e-3
    if fraction > STABLE_GAIN_MARGIN:  # and the checked estimator refuses it
        with pytest.raises(ConfigurationError, match="the edge is k ="):
            _ideal_pair(fraction * k_max, PrescribedPerformanceEstimator)


class _UncheckedLoop(_Unchecked):
    """Neither the period check nor the sampled-loop check."""

    def check_loop(self, loop):
        pass


def _ringing(log) -> float:
    """The largest RMS second difference of any joint torque after the first second [N m]:
    a 500 Hz ring of a lightly damped sampled loop shows here, smooth motion does not."""
    return max(
        float(np.sqrt(np.mean((tau[2:] - 2 * tau[1:-1] + tau[:-2])[1000:] ** 2, axis=0)).max())
        for tau in log.tau
    )


def _sampled_edge(cfg) -> float:
    """The edge of the sampled loop, as the follower computes it at its first step."""
    setup = build(cfg, "exact")
    follower = setup.controllers[1]
    follower.prepare(0.0, *setup.plant.robot_state(1))
    follower.design_wrench_filter()
    return follower.sampled_loop().gain_edge(np.ones(6))


@pytest.mark.filterwarnings("ignore:follower 1. estimation error at its barrier")
def test_the_largest_accepted_gain_is_clean_on_the_two_youbots(monkeypatch):
    """The follower refuses k above STABLE_GAIN_MARGIN of its sampled loop's edge (readings one
    sample late through its filter; 3.65 here, against 3.91 for instantaneous readings). The
    largest gain it accepts is clean on the closed chain, on both engines: no clipped joint
    sample, peak effort under the limit and no more ringing than the default k = 2. Just above
    the margin it is refused at the first step; run anyway, with the sensor's jump check off too
    (it holds the ring's samples), 0.965 of the edge rings at 500 Hz and saturates."""
    cfg = Youbots3DConfig(log_every=1)
    edge = _sampled_edge(cfg)
    assert 3.5 < edge < largest_stable_gain(0.01, 0.5, 20.0, 100.0, 1e-3)
    reference = _ringing(run_one(cfg, "exact").log)
    largest = dataclasses.replace(cfg, k=0.999 * STABLE_GAIN_MARGIN * edge)
    for engine in ("pinocchio", "mujoco"):
        run = run_one(largest, "exact", plant=engine)
        assert run.metrics["saturated_samples"] == 0, engine
        assert run.metrics["peak_effort_ratio"] < 0.8, engine
        assert _ringing(run.log) < 10 * reference, engine
    refused = build(dataclasses.replace(cfg, k=0.93 * edge), "exact")
    with pytest.raises(ConfigurationError, match="edge of the sampled loop"):
        refused.controllers[1].step(0.0, *refused.plant.robot_state(1),
                                    refused.plant.last_wrenches[1].copy())  # fmt: skip
    from coopctrl.scenarios import youbots3d

    monkeypatch.setattr(youbots3d, "PrescribedPerformanceEstimator", _UncheckedLoop)
    # nothing stops it (the sensor's jump check, which holds the ring's samples, off too)
    setup = build(dataclasses.replace(cfg, k=0.965 * edge), "exact",
                  safety=SafetyLimits(jump_factor=1e12))  # fmt: skip
    log = run_closed_chain(setup.plant, setup.controllers, cfg.duration, setup.sensors)
    assert log.saturated > 100
    assert _ringing(log) > 100 * reference


@pytest.mark.filterwarnings("ignore:follower 1. estimation error at its barrier")
def test_estimator_gain_above_the_idealised_edge_is_refused_at_construction():
    """Before any reading, with the period given, the instantaneous-readings edge (3.91) bounds
    k already: 1.05 of it is refused when the controller is built."""
    k_max = largest_stable_gain(0.01, 0.5, 20.0, 100.0, 1e-3)
    cfg = Youbots3DConfig(duration=5.0, hold=2.0, segment=2.0, travel_x=0.3, travel_y=0.1,
                          k=1.05 * k_max)  # fmt: skip
    with pytest.raises(ConfigurationError, match=r"k = .* axis 0 .* the edge is k = 3\.9"):
        build(cfg, "exact")


# -- divergence detection -------------------------------------------------------------------------
@pytest.mark.filterwarnings("ignore:follower 1. estimation error at its barrier:UserWarning")
def test_a_run_that_breaks_its_grasps_ends_with_an_error():
    """The reading used unfiltered, one sample late (what a controller without its own filter
    design did): the run stops with SimulationDivergedError, never a log with metres of
    error; the limits are the run's to set."""
    from coopctrl.sensing import WrenchLowPass

    setup = build(HOLD, "exact")
    for c in setup.controllers:
        c.wrench_filter = WrenchLowPass(1.0)  # unchecked on purpose: no filter
    # it ends at the grasps (0.62 s) or, the growing readings held by the jump check and the
    # filter, at the exact readings no joint can balance (0.74 s): divergence either way
    ended = r"(grasps broke|the run diverged) at t = 0\.[67]"
    with pytest.raises(SimulationDivergedError, match=ended) as info:
        run_closed_chain(setup.plant, setup.controllers, 1.0)
    partial = info.value.partial_log  # the rows logged until it broke
    assert 0.6 <= partial.t[-1] < 0.8 and partial.t.size == partial.p_o.shape[0]
    assert np.nanmax(partial.constraint_error) < 0.05  # not metres
    with pytest.raises(ConfigurationError, match="grasp_error"):
        DivergenceLimits(grasp_error=0.0)


def test_a_refused_second_step_teaches_no_period():
    """The period is learned from *accepted* intervals: a refused second call (its torque would
    not be finite) leaves it unknown."""
    setup = build(HOLD, "exact")
    hand = free_flying_hand(2.0, [0.01] * 3)
    team = TeamConstants(setup.plant.object, setup.plant.grasps, 20.0, 100.0, [0.5, 0.5])
    ctrl = LeaderController(hand, team, 0, setup.trajectory)
    q, v = pin.neutral(hand.model), np.zeros(6)
    F = np.array([0, 0, -3.9, 0, 0, 0.0])
    ctrl.step(0.0, q, v, F)
    with pytest.raises(NonFiniteInputError):
        ctrl.step(0.004, q, np.full(6, 1e160), F)
    assert ctrl.period is None
    ctrl.step(0.001, q, v, F)
    ctrl.step(0.002, q, v, F)
    assert ctrl.period == pytest.approx(1e-3)


def test_a_safe_mode_on_exact_readings_is_named_divergence():
    """Issue 23: where the wrist readings are exact (the plant's true wrenches, no sensor
    model), readings the robot's model cannot balance are the physics diverging, not a sensor
    fault; with a sensor model the same stop is a sensor fault."""
    strict = SafetyLimits(spike_factor=1e-3)  # every true reading is 'implausible'
    setup = build(MOVING, "exact", safety=strict)
    with pytest.raises(SimulationDivergedError, match=r"the run diverged at t = .* exact wrist"):
        run_closed_chain(setup.plant, setup.controllers, MOVING.duration)
    setup = build(MOVING, "exact", safety=strict)
    noisy = [WristSensor(noise_std=1e-9, seed=i) for i in range(2)]
    with pytest.raises(SensorFaultError, match="stopped the run"):
        run_closed_chain(setup.plant, setup.controllers, MOVING.duration, noisy)


def test_a_joint_velocity_no_robot_reaches_is_refused():
    """Issue 23: v = 1e100 gave a 'finite' torque of 6e199 N m. A joint velocity beyond
    max_speed_factor (100) times the model's velocity limit is refused, naming the joint, and
    changes nothing; 90 x the limit still steps (a wild simulation is physics: the baseline
    reaches 10 x)."""
    setup, twin, calls = _twin_steps(8)
    ctrls = setup.controllers
    _same_future(ctrls, twin, calls[:4])
    t, states, F = calls[4]
    for c in ctrls:
        q, v = states[c.index]
        fast = v.copy()
        fast[3] = 101.0 * c.robot.model.velocityLimit[3]
        with pytest.raises(NonFiniteInputError, match=r"v: joint \w+/arm_joint_1 at .* beyond 100"):
            c.step(t, q, fast, F[c.index])
    _same_future(ctrls, twin, calls[4:])
    c = build(MOVING, "exact").controllers[0]
    plant = build(MOVING, "exact").plant
    q, v = plant.robot_state(0)
    v[3] = 90.0 * c.robot.model.velocityLimit[3]
    assert np.all(np.isfinite(c.step(0.0, q, v, plant.last_wrenches[0])))


@pytest.mark.parametrize("robot", [0, 1])
def test_a_lone_plausible_sample_is_held_and_a_true_step_passes_one_sample_late(robot):
    """Issue 23: one 100 N vertical sample passed the spike check (a joint could balance it)
    and saturated joints for 24-32 samples (peak effort 2.2). A reading that jumps from both
    the last reading and the last good one by more than twice the object's weight is held for
    that sample: on the closed chain no clipped sample; on the controller alone the torques are
    bit-equal to a twin's that never saw it. A lasting step of 20 N is held once, then passes."""
    setup = build(MOVING, "exact")
    sensors = [WristSensor(), WristSensor()]
    sensors[robot] = FaultySensor("spike", 1200, np.array([0.0, 0.0, 100.0, 0.0, 0.0, 0.0]))
    log = run_closed_chain(setup.plant, setup.controllers, MOVING.duration, sensors)
    assert setup.controllers[robot].faults.spikes == 1
    assert log.saturated == 0 and log.peak_effort_ratio < 1.0
    # the controller alone at a still hold, against a twin fed the clean reading
    hold = build(HOLD, "exact")
    ctrl, twin = hold.controllers[robot], build(HOLD, "exact").controllers[robot]
    q, v = hold.plant.robot_state(robot)
    F0 = hold.plant.last_wrenches[robot].copy()
    up = F0 + np.array([0.0, 0.0, 100.0, 0.0, 0.0, 0.0])
    for k, F in enumerate([F0] * 5 + [up] + [F0] * 5):
        assert np.array_equal(ctrl.step(k * 1e-3, q, v, F), twin.step(k * 1e-3, q, v, F0)), k
    assert ctrl.faults.spikes == 1 and twin.faults.spikes == 0
    stepped = F0 + np.array([0.0, 0.0, 20.0, 0.0, 0.0, 0.0])
    torques = [ctrl.step((11 + k) * 1e-3, q, v, stepped) for k in range(3)]
    held = twin.step(11e-3, q, v, F0)
    assert np.array_equal(torques[0], held)  # held one sample
    assert not np.allclose(torques[1], twin.step(12e-3, q, v, F0))  # then it passes
    assert ctrl.faults.spikes == 2 and not ctrl.faults.safe_mode
