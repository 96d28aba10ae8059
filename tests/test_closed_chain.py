"""The closed-chain plant and the two-youBot scenario, against independent checks."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pinocchio as pin
import pytest
from conftest import screenshot
from hypothesis import given
from hypothesis import strategies as st

from coopctrl import ConfigurationError, CoopCtrlError, load_robot
from coopctrl.object import GRAVITY
from coopctrl.scenarios.youbots3d import (
    RUNS,
    Youbots3DConfig,
    build,
    run_one,
    scenario_geometry,
)
from coopctrl.sensing import WrenchLowPass, loop_gain, stable_filter_bound
from coopctrl.sim.closed_chain import ClosedChainPlant, WristSensor, perturbed
from coopctrl.sim.runner import _solve_loop, force_loop_matrix, run_closed_chain

HOLD = Youbots3DConfig(duration=1.0, hold=100.0)  # the box is held still throughout
#: readings 2-3 samples old: the sampled loop's edge is then k = 1.45 and 0.70 (k = 2 is refused)
SLOW_ESTIMATE = dataclasses.replace(HOLD, k=0.6)


def _plant_matrix(setup):
    """The plant's own sampled loop matrix, by finite differences of the constraint dynamics."""
    for i, c in enumerate(setup.controllers):
        c.prepare(0.0, *setup.plant.robot_state(i))
    return force_loop_matrix(setup.plant, setup.controllers)[1]


def test_static_hold_wrenches_balance_the_weight():
    setup = build(HOLD, "ideal")
    plant, ctrls = setup.plant, setup.controllers
    for i, c in enumerate(ctrls):
        c.prepare(0.0, *plant.robot_state(i))
    F = _solve_loop(plant, ctrls, setup.sensors)
    weight = plant.object.mass * GRAVITY  # what the hands feel: the box pulls them down
    assert np.allclose(F[:, :3].sum(axis=0), weight, atol=1e-6)
    assert np.allclose(F[:, :3], 0.5 * weight, atol=1e-6)  # c = 0.5 each, (16)
    # the same balance at every step of a still hold under sampled sensing
    setup = build(HOLD, "exact")
    plant, ctrls = setup.plant, setup.controllers
    log = run_closed_chain(plant, ctrls, 0.5, setup.sensors)
    assert np.allclose(log.wrench_true[-1, :, :3].sum(axis=0), weight, atol=1e-6)
    assert np.max(np.abs(log.xd_o)) < 1e-6


def test_passive_chain_conserves_kinetic_energy():
    """Zero torque, no gravity: the kinetic energy stays within the integrator's error."""
    box, grasps, guesses, traj = scenario_geometry(HOLD)
    robots = [load_robot("youbot", "a/"), load_robot("youbot", "b/")]
    plant = ClosedChainPlant(robots, box, grasps, dt=1e-4, clip_efforts=False)
    plant.model.gravity = pin.Motion.Zero()
    q = plant.initial_state(traj.pose(0.0), guesses)
    pin.computeAllTerms(plant.model, plant.data, q, np.zeros(plant.model.nv))
    Jc = pin.getConstraintsJacobian(
        plant.model, plant.data, plant.constraint_models, plant.constraint_datas
    )
    v = np.random.default_rng(0).normal(size=plant.model.nv) * 0.2
    v -= np.linalg.pinv(Jc) @ (Jc @ v)  # a velocity the grasps allow
    plant.set_state(q, v)

    def energy():
        M = pin.crba(plant.model, plant.data, plant.q)
        M = np.triu(M) + np.triu(M, 1).T
        return 0.5 * plant.v @ M @ plant.v

    e0 = energy()
    zero = [np.zeros(r.nv) for r in robots]
    for _ in range(2000):  # 0.2 s
        plant.step(zero)
    assert abs(energy() - e0) / e0 < 2e-3
    assert plant.grasp_error() < 1e-5


def test_the_compiled_plant_step_is_the_python_bindings_step():
    """The plant's step runs Pinocchio in C++ on its own model, data and constraints; the same
    step through Pinocchio's Python bindings (constraintDynamics on a second data, the
    constraint's force carried to world axes, v += dt a, q = q (+) dt v) gives the same state
    and wrenches, bit for bit, from a moving state."""
    setup = build(Youbots3DConfig(duration=0.3), "exact")
    plant = setup.plant
    rng = np.random.default_rng(3)
    torques = [0.3 * rng.normal(size=r.nv) for r in plant.robots]  # within the effort limits
    plant.set_state(plant.q, rng.uniform(-0.05, 0.05, plant.model.nv))
    q, v, tau = plant.q.copy(), plant.v.copy(), plant.full_torque(torques)
    model, data = plant.model, plant.model.createData()
    datas = pin.StdVec_RigidConstraintData()
    for cm in plant.constraint_models:
        datas.append(cm.createData())
    pin.initConstraintDynamics(model, data, plant.constraint_models, datas)
    prox = pin.ProximalSettings(1e-12, 1e-12, 1e-8, 20)
    a = pin.constraintDynamics(model, data, q, v, tau, plant.constraint_models, datas, prox)
    wrenches = []
    for i, cm in enumerate(plant.constraint_models):
        R = data.oMi[cm.joint1_id].rotation @ cm.joint1_placement.rotation
        lam = data.lambda_c[6 * i : 6 * i + 6]
        wrenches.append(np.concatenate([R @ lam[:3], R @ lam[3:]]))
    v_next = v + plant.dt * a
    q_next = pin.integrate(model, q, plant.dt * v_next)
    F = plant.step(torques)
    assert plant.saturated == 0
    assert np.array_equal(plant.v, v_next) and np.array_equal(plant.q, q_next)
    assert np.allclose(F, wrenches, rtol=1e-13, atol=1e-12)


def test_constraint_wrench_matches_robot_alone_inverse_dynamics():
    """F_i from lambda_c equals what robot i's own dynamics say: J^T F = M a + h - tau."""
    setup = build(Youbots3DConfig(duration=0.3), "exact")
    plant = setup.plant
    rng = np.random.default_rng(1)
    torques = [rng.normal(size=r.nv) for r in plant.robots]
    plant.set_state(plant.q, np.zeros(plant.model.nv) + 0.01)
    a = plant.accelerations(plant.full_torque(torques))
    F = plant.wrenches()
    for i, robot in enumerate(plant.robots):
        q_i, v_i = plant.robot_state(i)
        a_i = a[plant.velocity_slice(i)]
        data = robot.model.createData()
        rhs = pin.rnea(robot.model, data, q_i, v_i, a_i) - torques[i]
        pin.computeJointJacobians(robot.model, data, q_i)
        J = pin.getFrameJacobian(robot.model, data, robot.grasp_frame, pin.LOCAL_WORLD_ALIGNED)
        F_alone = np.linalg.lstsq(J.T, rhs, rcond=None)[0]
        assert np.allclose(F[i], F_alone, atol=1e-6)
        assert np.allclose(J.T @ F[i], rhs, atol=1e-6)


def test_estimated_loop_matrix_is_the_plants():
    """Each robot's own estimate of the sampled force loop equals the plant's (two youBots)."""
    setup = build(HOLD, "exact")
    K_plant = _plant_matrix(setup)
    for c in setup.controllers:
        assert np.allclose(c.estimated_loop_matrix(), K_plant, atol=1e-6 * np.abs(K_plant).max())
    assert loop_gain(K_plant) > 5.0  # the unfiltered sampled loop is unstable


@pytest.mark.parametrize(("fraction", "stable"), [(0.9, True), (1.1, False)])
def test_filter_window_edge_agrees_with_the_simulation(fraction, stable):
    setup = build(HOLD, "exact")
    plant, ctrls = setup.plant, setup.controllers
    for i, c in enumerate(ctrls):
        c.prepare(0.0, *plant.robot_state(i))
    bound = stable_filter_bound(ctrls[0].estimated_loop_matrix())
    for c in ctrls:
        c.wrench_filter = WrenchLowPass(fraction * bound)  # unchecked on purpose
    try:
        log = run_closed_chain(plant, ctrls, 0.4, setup.sensors)
        spread = np.max(np.abs(log.wrench_true[-50:] - log.wrench_true[-1]))
    except CoopCtrlError:
        spread = np.inf
    assert (spread < 1e-3) == stable, spread
    with pytest.raises(ConfigurationError, match="outside the stable window"):
        WrenchLowPass(
            fraction * bound if not stable else 1.0, loop_gain(ctrls[0].estimated_loop_matrix())
        )


@pytest.fixture(scope="module")
def runs():
    cfg = Youbots3DConfig(duration=8.0, segment=2.5, hold=1.5, travel_x=1.0)
    return cfg, {name: run_one(cfg, name) for name in ("exact", "deviated", "ideal")}


def test_scenario_keeps_bounds_grasps_limits(runs):
    cfg, out = runs
    for name, run in out.items():
        m = run.metrics
        assert m["max_abs_xi"] < 1.0, name
        assert m["constraint_error_max"] < 1e-4, name
        assert m["peak_effort_ratio"] < 1.0 and m["saturated_samples"] == 0, name
        assert m["joint_limit_samples"] == 0, name
        assert m["tracking_error_final_position"] < m["tracking_bound_position"] + 5e-3, name
    # under ideal sensing and an exact model the object follows sum_i w_i x_di closely (to the
    # first-order error of the 1 kHz integration: a 1 m move in 2.5 s)
    ideal = out["ideal"].log
    w = np.array([1 + cfg.c_leader, 1 + cfg.c_follower]) / 3
    mean_error = np.einsum("i,kij->kj", w, ideal.errors)
    assert np.max(np.abs(mean_error[:, :3])) < 3e-3
    assert np.max(np.abs(mean_error[ideal.t > cfg.duration - 0.5])) < 1e-5  # settles at the end
    # the self-motion stays put: once the box stops, the arms are back in their posture
    exact = out["exact"].log
    assert np.max(np.abs(exact.q[-1, 3:8] - exact.q[0, 3:8])) < 1e-2


def test_bad_run_arguments():
    setup = build(HOLD, "exact")
    with pytest.raises(ConfigurationError, match="duration"):
        run_closed_chain(setup.plant, setup.controllers, -1.0)
    mixed = [setup.controllers[0], build(HOLD, "ideal").controllers[1]]
    with pytest.raises(ConfigurationError, match="sense the same way"):
        run_closed_chain(setup.plant, mixed, 0.1)
    with pytest.raises(ConfigurationError, match="record_every"):
        run_closed_chain(setup.plant, setup.controllers, 0.1, record_every=0)


def test_wrist_sensor_model():
    s = WristSensor(scale=1.1, bias=np.arange(6.0), noise_std=0.0, saturation=5.0, seed=3)
    F = np.array([1.0, -2.0, 10.0, 0.0, 0.0, 0.0])
    read = s.read(F)
    assert np.allclose(read, np.clip(1.1 * F + np.arange(6.0), -5, 5))
    assert s.saturations == 1
    drop = WristSensor(dropout_rate=0.5, seed=0)
    reads = np.array([drop.read(F) for _ in range(1000)])
    lost = np.isnan(reads).all(axis=1)
    assert drop.dropouts == lost.sum() and 400 < lost.sum() < 600
    again = WristSensor(dropout_rate=0.5, seed=0)
    assert np.array_equal(np.isnan([again.read(F)[0] for _ in range(1000)]), lost)
    with pytest.raises(ConfigurationError, match="dropout_rate"):
        WristSensor(dropout_rate=1.0)


def test_perturbed_plant_differs_within_the_deviation():
    robot = load_robot("youbot")
    other = perturbed(robot, 0.05, np.random.default_rng(0))
    for a, b in zip(robot.model.inertias[1:], other.model.inertias[1:]):
        if a.mass > 0:
            assert 0.95 <= b.mass / a.mass <= 1.05
            assert b.mass != a.mass


def test_animation_page_renders_in_headless_chromium(tmp_path):
    from coopctrl.viz.meshcat_view import write_animation_html

    run = run_one(Youbots3DConfig(duration=0.4), "exact")
    page = write_animation_html(
        tmp_path / "animation.html", run.plant.model, run.plant.visual_model, run.log.t, run.log.q
    )
    assert page.stat().st_size < 20e6
    text = page.read_text()
    assert "<html" in text.lower() and "three" in text.lower()
    img = screenshot(page, tmp_path / "shot.png", "800,600")
    orange = (img[..., 0] > 0.8) & (img[..., 1] > 0.4) & (img[..., 1] < 0.7) & (img[..., 2] < 0.3)
    blue_box = (img[..., 2] > 0.7) & (img[..., 0] < 0.35) & (img[..., 1] > 0.35)
    assert orange.sum() > 50, "the youBots' orange links are not on the page"
    assert blue_box.sum() > 50, "the box is not on the page"


def test_cli_youbots_3d_end_to_end(tmp_path):
    from coopctrl.cli import main

    out = tmp_path / "y"
    assert main(["youbots-3d", "--out", str(out), "--duration", "0.5", "--quiet"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics["runs"]) == set(RUNS)
    assert metrics["runs"]["baseline-exact"]["max_abs_xi"] is None  # no bounds: JSON null
    for key in (
        "max_abs_xi",
        "estimation_error_final_position",
        "estimation_error_final_orientation",
        "tracking_error_final_position",
        "tracking_error_final_orientation",
        "tracking_bound_position",
        "constraint_error_max",
        "peak_wrench_leader",
        "peak_wrench_follower",
        "peak_effort_ratio",
        "sensing",
        "realtime_factor",
    ):
        assert key in metrics["runs"]["exact"], key
    assert (out / "animation.html").exists()
    assert {p.name for p in out.glob("*.png")} == {
        "estimation_errors.png",
        "tracking_errors.png",
        "wrenches.png",
        "joint_efforts.png",
        "estimators.png",
    }
    assert main(["youbots-3d", "--out", str(tmp_path / "z"), "--duration", "-1"]) == 2
    assert not (tmp_path / "z").exists()


@given(g=st.floats(2.0, 60.0), delay=st.integers(1, 5))
def test_delayed_window_is_the_edge_of_the_recursion(g, delay):
    """stable_filter_bound(K, d) against the recursion it analyses, run directly: the scalar
    mode Ff_k = (1 - a) Ff_{k-1} + a lambda Ff_{k-d}, lambda = -g, decays just inside the edge
    and grows just outside it; d = 1 is 2/(1 + g) and d = 2 is 1/g (Jury's test)."""
    K = np.diag([-g, 0.3])
    edge = stable_filter_bound(K, delay)
    if delay == 1:
        assert edge == pytest.approx(2.0 / (1.0 + g))
    if delay == 2:
        assert edge == pytest.approx(1.0 / g, rel=1e-5)

    def peak_late(a, steps=20000):
        x = [1.0] + [0.0] * (delay - 1)  # newest first
        with np.errstate(over="ignore", invalid="ignore"):
            for _ in range(steps):
                x.insert(0, (1.0 - a) * x[0] + a * (-g) * x[delay - 1])
                x.pop()
        return float(np.nanmax(np.abs(x))) if np.all(np.isfinite(x)) else np.inf

    assert peak_late(0.98 * edge) < 1e-3
    assert not peak_late(1.02 * edge) < 1e3  # grows (to inf, where it overflows)


@pytest.mark.parametrize("delay", [2, 3])
@pytest.mark.parametrize(("fraction", "stable"), [(0.9, True), (1.25, False)])
def test_delayed_readings_window_edge_on_the_closed_chain(delay, fraction, stable):
    setup = build(HOLD, "exact")
    plant, ctrls = setup.plant, setup.controllers
    ctrls[0].prepare(0.0, *plant.robot_state(0))
    bound = stable_filter_bound(ctrls[0].estimated_loop_matrix(), delay)
    for c in ctrls:
        c.wrench_filter = WrenchLowPass(fraction * bound)  # unchecked on purpose
    try:
        log = run_closed_chain(plant, ctrls, 1.0, setup.sensors, delays=[delay] * 2)
        spread = np.max(np.abs(log.wrench_true[-100:] - log.wrench_true[-1]))
    except CoopCtrlError:
        spread = np.inf
    assert (spread < 1e-3) == stable, spread


def test_a_controller_designs_its_filter_for_its_delay():
    """Readings two samples old: a controller told its delay holds the box still; one designed
    for a single sample (0.8 of 0.0751) sits outside the two-sample window (0.0390): the
    wrenches oscillate at the effort limits."""
    for delay, stable in ((2, True), (1, False)):
        setup = build(SLOW_ESTIMATE, "exact")
        for c in setup.controllers:
            c.delay = delay
        try:
            log = run_closed_chain(
                setup.plant, setup.controllers, 1.0, setup.sensors, delays=[2, 2]
            )
            spread = np.max(np.abs(log.wrench_true[-100:] - log.wrench_true[-1]))
        except CoopCtrlError:
            spread = np.inf
        assert (spread < 1e-3) == stable, (delay, spread)
        if stable:
            assert setup.controllers[0].wrench_filter.alpha == pytest.approx(0.8 * 0.0390, 1e-2)


def test_jittered_readings_stay_within_the_designed_age():
    """Readings 1 to 3 steps old at random: controllers designed for the oldest (3) hold the
    box still, and every reading is the true wrench of one of the last three steps."""
    setup = build(SLOW_ESTIMATE, "exact")
    for c in setup.controllers:
        c.delay = 3
    log = run_closed_chain(
        setup.plant, setup.controllers, 0.3, setup.sensors, delays=[1, 1], jitter=2
    )
    assert np.max(np.abs(log.wrench_true[-100:] - log.wrench_true[-1])) < 1e-3
    # the log's true wrench at row k is the one of step k-1: reading k is rows k, k-1 or k-2
    ages = []
    for k in range(3, len(log.t)):
        gaps = [np.max(np.abs(log.wrench_read[k] - log.wrench_true[k - a])) for a in range(3)]
        assert min(gaps) < 1e-9, (k, gaps)
        ages.append(int(np.argmin(gaps)))
    assert len(set(ages[:200])) > 1  # the age does vary (in the transient, where it shows)


def test_jitter_is_checked():
    setup = build(HOLD, "exact")
    with pytest.raises(ConfigurationError, match="jitter"):
        run_closed_chain(setup.plant, setup.controllers, 0.01, setup.sensors, jitter=-1)
    ideal = build(HOLD, "ideal")
    with pytest.raises(ConfigurationError, match="jitter apply to sampled sensing only"):
        run_closed_chain(ideal.plant, ideal.controllers, 0.01, ideal.sensors, jitter=1)
