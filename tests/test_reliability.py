"""Reliability: sensor faults survived and counted, the estimator at its barrier, near-singular
robots, and a soak of the 3-D scenario."""

from __future__ import annotations

import warnings

import numpy as np
import pinocchio as pin
import pytest

from coopctrl import (
    ExponentialPerformance,
    FollowerController,
    LeaderController,
    MinimumJerkSE3,
    PrescribedPerformanceEstimator,
    RigidObject,
    TeamConstants,
    free_flying_hand,
    load_robot,
)
from coopctrl.scenarios import Paper1DConfig, run_paper_1d
from coopctrl.scenarios.youbots3d import Youbots3DConfig, build
from coopctrl.sim.closed_chain import WristSensor
from coopctrl.sim.ideal import IdealPlant
from coopctrl.sim.runner import run_closed_chain


def test_1d_dropouts_are_survived_and_counted():
    """20 % of the force samples lost: the proposed estimator stays inside its bounds."""
    study = run_paper_1d(Paper1DConfig(force_dropout_rate=0.2, duration=10.0))
    for name, run in study.runs.items():
        faults = run.metrics["sensor_faults"]
        assert 0.18 * 2 * 10_000 < faults < 0.22 * 2 * 10_000, name
        assert np.all(np.isfinite(run.result.U)), name
    for model in ("exact", "deviated"):
        assert study.runs[f"proposed-{model}"].metrics["max_abs_xi"] < 1.0


def test_3d_nan_readings_dropouts_bias_and_spikes_never_give_nan_torques():
    cfg = Youbots3DConfig(duration=1.5, hold=0.2, segment=1.0, travel_x=0.2, travel_y=0.05)
    setup = build(cfg, "exact")
    sensors = [
        WristSensor(bias=[0.05, -0.05, 0.1, 0.0, 0.01, 0.0], dropout_rate=0.2, seed=1),
        WristSensor(noise_std=0.05, saturation=6.0, dropout_rate=0.2, seed=2),
    ]
    log = run_closed_chain(setup.plant, setup.controllers, cfg.duration, sensors)
    assert sensors[0].dropouts > 200 and sensors[1].dropouts > 200
    assert sum(c.faults.dropouts for c in setup.controllers) == sum(s.dropouts for s in sensors)
    assert np.isnan(log.wrench_read).any()  # the controllers did get NaN readings
    assert all(np.all(np.isfinite(t)) for t in log.tau)
    assert np.nanmax(np.abs(log.xi)) < 1.0
    # grasps intact (measured 1.03e-4 m since a lost reading holds the filter: 9.4e-5 m when
    # the stale reading was filtered again, with 10 clipped samples instead of 3)
    assert np.nanmax(log.constraint_error) < 2e-4


def test_estimator_at_its_barrier_saturates_warns_once_and_recovers():
    """A jump of the leader's target faster than the follower's estimate can move (k = 0.05
    allows 0.38 m/s) drives |e/rho| to the barrier: no NaN, one warning, then recovery."""
    box = RigidObject.box(0.8, (0.3, 0.2, 0.1))
    grasps = [
        pin.SE3(np.eye(3), np.array([0.15, 0, 0])),
        pin.SE3(np.eye(3), np.array([-0.15, 0, 0])),
    ]
    team = TeamConstants(box, grasps, 20.0, 100.0, [0.5, 0.5])
    pose0 = pin.SE3(np.eye(3), np.array([0.0, 0.0, 1.0]))
    jump = MinimumJerkSE3([pose0, pose0 * pin.SE3(np.eye(3), np.array([0.2, 0, 0]))], [0.2], 1.0)
    perf = ExponentialPerformance(0.5, 0.002, 5.0)  # a tight bound, reached fast
    hands = [free_flying_hand(2.0, [0.01] * 3, f"{i}/") for i in range(2)]
    leader = LeaderController(hands[0], team, 0, jump, sensing="instantaneous")
    follower = FollowerController(
        hands[1], team, 1, PrescribedPerformanceEstimator(perf, 0.05, 0.5), sensing="instantaneous"
    )
    plant = IdealPlant(box, [free_flying_hand(2.0, [0.01] * 3, f"p{i}/") for i in range(2)], grasps)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        r = plant.simulate([leader, follower], 8.0, 1e-3, pose0)
    barrier = [w for w in caught if "barrier" in str(w.message)]
    assert len(barrier) == 1
    assert follower.barrier_events > 10
    assert np.all(np.isfinite(r.errors)) and np.all(np.isfinite(r.wrenches))
    assert np.max(np.abs(follower.normalized_error())) < 1.0  # recovered inside its bounds
    assert np.max(np.abs(r.xd_o[-1])) < 1e-3


def test_near_singular_robot_gets_a_damped_lambda_and_is_flagged():
    robot = load_robot("youbot")
    q = robot.q_home.copy()
    q[3:] = 0.0  # arm upright: two directions of the grasp Jacobian vanish
    terms = robot.update(q, np.zeros(robot.nv))
    assert terms.singular and robot.singular_steps == 1
    assert np.all(np.isfinite(terms.Lambda)) and np.all(np.isfinite(terms.mu))
    assert not robot.update(robot.q_home, np.zeros(robot.nv)).singular


@pytest.mark.slow
def test_soak_ten_minutes_no_growth_of_drift_or_errors():
    """Ten simulated minutes at 1 kHz with sensor noise (about three minutes of wall time)."""
    cfg = Youbots3DConfig(duration=600.0)
    setup = build(cfg, "deviated")
    log = run_closed_chain(
        setup.plant, setup.controllers, cfg.duration, setup.sensors, record_every=100
    )
    minute = 600  # rows per minute at record_every = 100
    first, last = slice(minute, 2 * minute), slice(-minute, None)  # after the motion ends

    def worst(values, rows):
        return float(np.nanmax(np.abs(values[rows])))

    assert worst(log.constraint_error, last) <= 1.5 * worst(log.constraint_error, first) + 1e-7
    errors = np.linalg.norm(log.errors[:, 0, :3], axis=1)
    assert worst(errors, last) <= 1.5 * worst(errors, first) + 1e-4
    assert np.nanmax(np.abs(log.xi)) < 1.0


def test_the_real_time_factor_leaves_out_the_first_step():
    """The run's wall time (and its real-time factor) is timed after the first step, which
    does one-off work: a first step made 1 s slower is left out of it (whatever the machine's
    speed: the test measures what was left out, not how fast the rest ran)."""
    import time

    from coopctrl.scenarios.youbots3d import Youbots3DConfig, build
    from coopctrl.sim.metrics import run_metrics
    from coopctrl.sim.runner import run_closed_chain

    cfg = Youbots3DConfig(duration=0.2)
    setup = build(cfg, "exact")
    ctrl = setup.controllers[0]
    prepare = ctrl.prepare
    calls = []

    def slow(*args):
        if not calls:
            time.sleep(1.0)
        calls.append(1)
        return prepare(*args)

    ctrl.prepare = slow
    start = time.perf_counter()
    log = run_closed_chain(setup.plant, setup.controllers, cfg.duration, setup.sensors)
    elapsed = time.perf_counter() - start
    # the slow first step was taken, and the others (in the compiled step once it is built)
    assert calls and len(calls) + ctrl.compiled_steps > 100
    assert elapsed - log.wall_time_s >= 1.0  # the first step's second is not in the wall time
    assert run_metrics(log, setup.trajectory)["realtime_factor"] == cfg.duration / log.wall_time_s
