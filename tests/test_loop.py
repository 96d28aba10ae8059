"""The sampled loop model against independent computations: the per-axis idealised loop of
the estimator (instantaneous readings) and the force loop of coopctrl.sensing (no impedance)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from coopctrl import ConfigurationError, RigidObject, grasp_jacobian
from coopctrl.estimation import estimator_loop_radius
from coopctrl.loop import SampledLoop
from coopctrl.sensing import loop_matrix, stable_filter_bound


def _team(rng, n=2):
    box = RigidObject.box(0.8, (0.3, 0.15, 0.1))
    R = pin.exp3(rng.normal(size=3))
    M_o = np.zeros((6, 6))
    M_o[:3, :3] = box.mass * np.eye(3)
    M_o[3:, 3:] = R @ box.inertia_body @ R.T
    Lambdas, J_ois = [], []
    for _ in range(n):
        A = rng.normal(size=(6, 6))
        Lambdas.append(A @ A.T + 5.0 * np.eye(6))  # a heavy hand: a strong force loop
        J_ois.append(grasp_jacobian(rng.uniform(-0.2, 0.2, 3)))
    return tuple(Lambdas), tuple(J_ois), M_o


D = np.array([20.0] * 3 + [40.0] * 3)
K = np.array([100.0] * 3 + [400.0] * 3)
RHO = np.array([0.01] * 3 + [0.02] * 3)


@pytest.mark.parametrize("k", [0.5, 2.0, 3.9, 4.5])
def test_instantaneous_readings_give_the_per_axis_estimator_loop(k):
    """With the paper's readings the loop is (19) axis by axis: its spectral radius is the
    worst axis of estimation.estimator_loop_radius, whatever the hands' inertias."""
    Lambdas, J_ois, M_o = _team(np.random.default_rng(1))
    loop = SampledLoop(Lambdas, J_ois, M_o, np.array([0.5, 0.5]), D, K, 1e-3, (1,), RHO)
    per_axis = max(estimator_loop_radius(k, RHO[j], 0.5, D[j], K[j], 1e-3) for j in range(6))
    assert loop.radius(k) == pytest.approx(per_axis, abs=1e-9)


@pytest.mark.parametrize("delay", [1, 2, 3])
def test_without_impedance_the_force_loop_is_sensing_loop_matrix(delay):
    """With D = K = 0 and no follower the loop is the filtered force recursion: each eigenvalue
    lambda of sensing.loop_matrix gives roots of z^d - (1 - a) z^(d-1) - a lambda."""
    Lambdas, J_ois, M_o = _team(np.random.default_rng(2))
    a = 0.02
    loop = SampledLoop(Lambdas, J_ois, M_o, np.array([0.4, 0.6]), np.zeros(6), np.zeros(6),
                       1e-3, (), RHO, np.array([a, a]), delay)  # fmt: skip
    eig = np.linalg.eigvals(loop.matrix(1.0))
    K_loop = loop_matrix(Lambdas, J_ois, np.linalg.inv(M_o))
    for lam in np.linalg.eigvals(K_loop):
        coeffs = np.zeros(delay + 1, dtype=complex)
        coeffs[0], coeffs[1] = 1.0, -(1.0 - a)
        coeffs[-1] -= a * lam  # for d = 1 the same coefficient as (1 - a)
        for root in np.roots(coeffs):
            assert np.min(np.abs(eig - root)) < 1e-6 * max(1.0, abs(root))


def test_edge_and_errors():
    Lambdas, J_ois, M_o = _team(np.random.default_rng(3))
    a = 0.8 * stable_filter_bound(loop_matrix(Lambdas, J_ois, np.linalg.inv(M_o)))
    loop = SampledLoop(Lambdas, J_ois, M_o, np.array([0.5, 0.5]), D, K, 1e-3, (1,), RHO,
                       np.array([a, a]))  # fmt: skip
    edge = loop.gain_edge(np.ones(6))
    assert loop.radius(0.99 * edge) < 1.0 < loop.radius(1.01 * edge)
    with pytest.raises(ConfigurationError, match="k must be > 0"):
        loop.gain_edge(np.zeros(6))
    with pytest.raises(ConfigurationError, match="alpha"):
        SampledLoop(Lambdas, J_ois, M_o, np.array([0.5, 0.5]), D, K, 1e-3, (1,), RHO,
                    np.array([0.02]))  # fmt: skip
    with pytest.raises(ConfigurationError, match="rho_inf must be 6 finite values > 0"):
        SampledLoop(Lambdas, J_ois, M_o, np.array([0.5, 0.5]), D, K, 1e-3, (1,), 0 * RHO)
    with pytest.raises(ConfigurationError, match="dt must be"):
        SampledLoop(Lambdas, J_ois, M_o, np.array([0.5, 0.5]), D, K, float("nan"), (1,), RHO)
    with pytest.raises(ConfigurationError, match="delay"):
        SampledLoop(Lambdas, J_ois, M_o, np.array([0.5, 0.5]), D, K, 1e-3, (1,), RHO, None, 0)


def test_the_lag_behind_the_weighted_references_against_the_closed_chain():
    """Driven by the leader's path, the loop's ``x_o - sum_i w_i x_di`` (the Delta x_bar of (20))
    is what the two-youBot closed chain measures (position within 20 %); with instantaneous
    readings and a small gain it is only the integration's one-step shift."""
    from dataclasses import replace

    from coopctrl.design import _reference_samples
    from coopctrl.scenarios.youbots3d import Youbots3DConfig, follower_sampled_loop, run_one
    from coopctrl.sharing import impedance_weights

    cfg = Youbots3DConfig(duration=9.0, hold=1.0, segment=3.5, travel_x=1.0, travel_y=0.3,
                          log_every=1)  # fmt: skip
    loop = follower_sampled_loop(cfg)
    run = run_one(cfg, "exact")
    w = impedance_weights([cfg.c_leader, cfg.c_follower])
    measured = np.linalg.norm(np.einsum("i,kij->kj", w, run.log.errors)[:, :3], axis=1).max()
    reference = _reference_samples(run.trajectory, cfg.dt)

    def lag(loop, k):
        x_o, x_df = loop.reference_response(k, reference)
        dev = x_o - w[1] * x_df[:, 0] - w[0] * reference[:, :6]
        return np.linalg.norm(dev[:, :3], axis=1).max()

    predicted = lag(loop, cfg.k)
    assert measured > 1e-4  # the loop as run does lag
    assert predicted == pytest.approx(measured, rel=0.2)
    # with instantaneous readings what is left is the estimate's explicit update (Gamma dt =
    # 0.8 here), which goes with k, and the one-step shift of the integration, O(dt |v|)
    instantaneous = replace(loop, alpha=None)
    speed = np.linalg.norm(reference[:, 6:9], axis=1).max()
    assert lag(instantaneous, 0.02) < cfg.dt * speed < 0.3 * lag(instantaneous, cfg.k)


def test_the_static_load_terms_against_finite_differences():
    """S_i is the derivative of the hold forces' moment J_oi^T F_h,i about the centre of mass as
    the grasp points turn with the object (F_h fixed in the world); Q_i is minus that of the
    internal setpoint's, which turns with the object; both by central differences of the
    rotated geometry, with the hold wrenches of (15) at rest and a squeeze in the null space."""
    from coopctrl.grasp import grasp_matrix, internal_force_projector
    from coopctrl.loop import hold_wrenches

    rng = np.random.default_rng(4)
    Lambdas, J_ois, M_o = _team(rng, n=3)
    c = np.array([0.5, 0.3, 0.2])
    arms = [-np.array([J[2, 4], J[0, 5], J[1, 3]]) for J in J_ois]  # l from J_oi's -[l]x
    F_int = (internal_force_projector(grasp_matrix(arms)) @ rng.normal(size=18)).reshape(3, 6)
    F_h = hold_wrenches(J_ois, c, 0.8, F_int)
    loop = SampledLoop(Lambdas, J_ois, M_o, c, D, K, 1e-3, (1, 2), RHO, np.full(3, 0.02), 1, F_h)
    S, Q = loop.static_load_terms()
    h = 1e-6
    for i, l in enumerate(arms):
        for j in range(3):
            moments = []
            for sign in (1.0, -1.0):
                R = pin.exp3(sign * h * np.eye(3)[j])
                J = grasp_jacobian(R @ l)
                F_turned = np.concatenate([R @ F_int[i, :3], R @ F_int[i, 3:]])
                moments.append((J.T @ F_h[i], J.T @ F_turned))
            dS = (moments[0][0] - moments[1][0]) / (2 * h)
            dQ = -(moments[0][1] - moments[1][1]) / (2 * h)
            assert np.allclose(S[i][:, j], dS, atol=1e-6)
            assert np.allclose(Q[i][:, j], dQ, atol=1e-6)
    # the hold: the wrenches carry the weight, the squeeze cancels (sum J_oi^T F_h,i = -G_o)
    total = sum(J.T @ F for J, F in zip(J_ois, F_h))
    assert np.allclose(total, [0, 0, -0.8 * 9.81, 0, 0, 0], atol=1e-9)
    with pytest.raises(ConfigurationError, match="hold_wrenches must be 3 finite wrenches"):
        SampledLoop(Lambdas, J_ois, M_o, c, D, K, 1e-3, (1,), RHO, None, 1, F_h[:2])


@pytest.mark.parametrize(
    ("dt", "delay", "k"), [(2e-3, 2, 0.4), (1e-3, 3, 0.9), (1e-3, 2, 1.0), (1e-3, 1, 2.0)]
)
def test_the_loop_with_the_static_load_predicts_the_closed_chain(monkeypatch, dt, delay, k):
    """Two youBots held still: the Jacobian of the closed-loop step as the code runs it (the
    design's oracle, by central differences) has the static-load loop's slowest mode within
    1e-4/s and its spectral radius within 1e-7; excited, then left alone, the slowest mode
    fitted from the closed chain's box motion is the same within 0.02/s and 5 % in frequency,
    growing or decaying. The first two gains are above the static-load loop's edge and below
    the edge of the loop without it (0.30 and 0.55 at 500 Hz, readings two samples old; 0.70
    and 1.19 at 1 kHz, three samples): they grow where that loop said they decay."""
    from dataclasses import replace

    from _youbots import youbots_at_start

    from coopctrl import FollowerController
    from coopctrl.design import Design
    from coopctrl.sim.modes import dominant_modes
    from coopctrl.sim.oracle import closed_chain_modes, closed_loop_jacobian

    robots, team, q, pose, spec, follower, alpha = youbots_at_start(dt, delay, RHO)
    rho0, rho_inf = np.full(6, 0.5), RHO
    loop = follower.sampled_loop(dt, alpha)
    predicted = loop.modes(k)[0]
    without = replace(loop, hold_wrenches=None).modes(k)[0]
    # let the follower take a gain its own (static-load) loop would refuse
    monkeypatch.setattr(FollowerController, "_hold_wrenches", lambda self, J_ois: None)
    design = Design(team, np.full(6, k), rho0, rho_inf, 1.0, alpha, 0.0, {}, (), ())
    step = closed_loop_jacobian(robots, team, q, pose, design, spec, delay, [alpha] * 2)
    assert step.modes[0].rate == pytest.approx(predicted.rate, abs=1e-4)
    assert step.modes[0].frequency == pytest.approx(predicted.frequency, abs=1e-4)
    assert step.radius == pytest.approx(loop.radius(k), abs=1e-7)
    assert step.residual < 1e-9  # the hold is at rest
    # a growing loop leaves the linear range: 10 s of it
    duration = 10.0 if predicted.rate > 0 else 25.0
    fitted = closed_chain_modes(robots, team, q, pose, design, spec, delay, [alpha] * 2,
                                duration)  # fmt: skip
    measured = dominant_modes(fitted)[0]
    assert measured.rate == pytest.approx(predicted.rate, abs=0.02)
    assert measured.frequency == pytest.approx(predicted.frequency, rel=0.05)
    if predicted.rate > 0:
        assert without.rate < 0  # what the certificate said before


def test_a_constant_wrench_on_the_object_moves_it_by_the_impedance_closed_form():
    """No follower estimating, every reference fixed: a constant wrench d_o on the object (a
    payload error's weight) settles at x_o = (M_o K)^-1 d_o/(N + 1), since every robot's V_i is
    zero at rest and sum_i Q_i = 0, the static load included; a wrench on one robot's hand
    (a gravity-compensation error) leaves the sum of the hands' (1 + c_i) K x_o balancing it."""
    from coopctrl.grasp import grasp_matrix, internal_force_projector
    from coopctrl.loop import hold_wrenches

    rng = np.random.default_rng(5)
    Lambdas, J_ois, M_o = _team(rng, n=3)
    c = np.array([0.5, 0.3, 0.2])
    arms = [-np.array([J[2, 4], J[0, 5], J[1, 3]]) for J in J_ois]
    F_int = (internal_force_projector(grasp_matrix(arms)) @ rng.normal(size=18)).reshape(3, 6)
    a = 0.5 * stable_filter_bound(loop_matrix(Lambdas, J_ois, np.linalg.inv(M_o)))
    loop = SampledLoop(Lambdas, J_ois, M_o, c, D, K, 1e-3, (), RHO, np.full(3, a), 2,
                       hold_wrenches(J_ois, c, 0.8, F_int))  # fmt: skip
    d = np.zeros(24)
    d[18:] = [0.0, 0.0, -0.4, 0.01, -0.02, 0.005]
    A, E = loop.matrix(1.0), loop.disturbance_matrix(1.0)
    rest = np.linalg.solve(np.eye(A.shape[0]) - A, E @ d)  # the loop's fixed point
    expected = np.linalg.solve(M_o * K, d[18:]) / 4.0
    assert np.allclose(rest[:6], expected, rtol=1e-9, atol=1e-15)
    assert np.allclose(rest[6:12], 0.0, atol=1e-12)  # at rest
    # and the response from rest heads there (the loop's slowest mode here: about 9 s)
    x_o, _ = loop.reference_response(1.0, np.zeros((5_000, 18)), np.tile(d, (5_000, 1)))
    assert np.linalg.norm(x_o[-1] - expected) < 0.5 * np.linalg.norm(expected)


def test_on_a_heavier_plant_the_hold_wrenches_carry_its_weight():
    from coopctrl.loop import hold_wrenches

    Lambdas, J_ois, M_o = _team(np.random.default_rng(6))
    c = np.array([0.4, 0.6])
    F_int = np.array([[1.0, 0, 0, 0, 0, 0], [-1.0, 0, 0, 0, 0, 0]])  # a squeeze along x
    J_ois = (grasp_jacobian(np.array([-0.1, 0, 0])), grasp_jacobian(np.array([0.1, 0, 0])))
    loop = SampledLoop(Lambdas, J_ois, M_o, c, D, K, 1e-3, (1,), RHO, np.full(2, 0.02), 1,
                       hold_wrenches(J_ois, c, 0.8, F_int))  # fmt: skip
    heavier = M_o.copy()
    heavier[:3, :3] *= 1.25
    on = loop.on_plant([1.1 * L for L in Lambdas], heavier)
    assert np.allclose(on.hold_wrenches, hold_wrenches(J_ois, c, 1.0, F_int))
    assert on.plant_Lambdas[0] == pytest.approx(1.1 * Lambdas[0])
    assert on.radius(1.0) != loop.radius(1.0)  # the plant's inertia is in the chain


def test_without_gravity_the_closed_chain_is_the_loop_without_the_static_load(monkeypatch):
    """Gravity off in the plant and in every model (no squeeze): the hands hold no load, and the
    closed chain's slowest mode (the step's Jacobian and the fitted free response) is the
    loop's without the static load's terms (-0.34/s at 500 Hz, readings two samples old), not
    the loop's with the weight's (-0.08/s): the terms are the static load's, and nothing else
    the plant does."""
    from dataclasses import replace

    from coopctrl import MobileManipulator, load_robot
    from coopctrl.design import Design, DesignSpec, _follower
    from coopctrl.ik import solve_grasp_ik
    from coopctrl.scenarios.youbots3d import Youbots3DConfig, scenario_geometry, team_constants
    from coopctrl.sim import oracle
    from coopctrl.sim.modes import dominant_modes

    def weightless(robot):
        model = pin.Model(robot.model)
        model.gravity = pin.Motion.Zero()
        return MobileManipulator(model, robot.model.frames[robot.grasp_frame].name,
                                 name=robot.name, visual_model=robot.visual_model,
                                 q_home=robot.q_home)  # fmt: skip

    class WeightlessPlant(oracle.ClosedChainPlant):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self.model.gravity = pin.Motion.Zero()

    monkeypatch.setattr(oracle, "ClosedChainPlant", WeightlessPlant)
    dt, delay, k = 2e-3, 2, 0.25
    cfg = Youbots3DConfig(dt=dt)
    _box, grasps, guesses, trajectory = scenario_geometry(cfg)
    robots = [weightless(load_robot("youbot", "leader/")),
              weightless(load_robot("youbot", "follower/"))]  # fmt: skip
    team = team_constants(cfg)
    monkeypatch.setattr(team.object, "_weight", np.zeros(3))  # the controllers' G_o
    pose = trajectory.pose(0.0)
    q = [solve_grasp_ik(r, pose * g, x) for r, g, x in zip(robots, grasps, guesses)]
    spec = DesignSpec(dt=dt, tracking_tolerance=0.02, convergence_time=3.0, delay=delay)
    rho0 = np.full(6, 0.5)
    follower = _follower(robots[1], team, 1, rho0, RHO, 1.0, np.full(6, 1e-9), team.c, spec)
    follower.prepare(0.0, q[1], np.zeros(robots[1].nv))
    alpha = follower.design_wrench_filter().alpha
    loop = follower.sampled_loop(dt, alpha)  # its hold wrenches carry the (nominal) weight
    weighted, unloaded = loop.modes(k)[0], replace(loop, hold_wrenches=None).modes(k)[0]
    design = Design(team, np.full(6, k), rho0, RHO, 1.0, alpha, 0.0, {}, (), ())
    step = oracle.closed_loop_jacobian(robots, team, q, pose, design, spec, delay, [alpha] * 2)
    assert step.modes[0].rate == pytest.approx(unloaded.rate, abs=1e-4)
    fitted = oracle.closed_chain_modes(robots, team, q, pose, design, spec, delay, [alpha] * 2)
    measured = dominant_modes(fitted)[0]
    assert measured.rate == pytest.approx(unloaded.rate, abs=0.02)
    assert measured.frequency == pytest.approx(unloaded.frequency, rel=0.05)
    assert abs(measured.rate - weighted.rate) > 0.1
