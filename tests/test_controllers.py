"""The decentralized 6-D leader and follower: closed-loop properties on the ideal plant,
the follower's independence from the leader, and bad input."""

from __future__ import annotations

import inspect

import numpy as np
import pinocchio as pin
import pytest

from coopctrl import (
    ConfigurationError,
    CoopCtrlError,
    DimensionError,
    EstimatorBoundsError,
    ExplicitReference,
    ExponentialPerformance,
    FollowerController,
    LeaderController,
    MinimumJerkSE3,
    NonFiniteInputError,
    PrescribedPerformanceEstimator,
    RigidObject,
    SE3Sinusoid,
    SingularGraspError,
    Sinusoid,
    TeamConstants,
    Trajectory,
    free_flying_hand,
    grasp_matrix,
    load_robot,
)
from coopctrl.object import GRAVITY
from coopctrl.sim.ideal import IdealPlant
from coopctrl.trajectory import SE3Trajectory

OBJ = RigidObject.box(0.8, (0.3, 0.2, 0.1))
POSE0 = pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.8]))


def _grasps(n):
    """n grasps around the box, each with its own orientation."""
    out = []
    for i in range(n):
        yaw = 2 * np.pi * i / n
        R = pin.exp3(np.array([0.0, 0.0, yaw])) @ pin.exp3(np.array([0.0, np.pi / 2, 0.0]))
        out.append(pin.SE3(R, 0.15 * np.array([np.cos(yaw), np.sin(yaw), 0.1 * i])))
    return out


def _hands(n, prefix="", scale=1.0):
    return [
        free_flying_hand(scale * (2.0 + i), scale * np.array([0.01, 0.012, 0.015]), f"{prefix}{i}/")
        for i in range(n)
    ]


def _perf():
    return ExponentialPerformance([0.5] * 6, [0.01] * 3 + [0.02] * 3, 1.0)


def _team_run(c, traj, duration, dt, F_hat=None, estimator_k=2.0):
    n = len(c)
    grasps = _grasps(n)
    team = TeamConstants(OBJ, grasps, D=20.0, K=100.0, c=c, internal_wrench=F_hat)
    hands = _hands(n)
    ctrls = [LeaderController(hands[0], team, 0, traj, sensing="instantaneous")]
    for i in range(1, n):
        est = PrescribedPerformanceEstimator(_perf(), estimator_k, c=c[i], n_robots=n)
        ctrls.append(FollowerController(hands[i], team, i, est, sensing="instantaneous"))
    plant = IdealPlant(OBJ, _hands(n, "plant"), grasps)
    return plant.simulate(ctrls, duration, dt, POSE0), ctrls


MOVING = SE3Sinusoid(POSE0, (0.2, 0.1, 0.05), (1.0, 1.5, 2.0), (0.2, 0.1, 0.3), (0.8, 1.1, 0.7))


@pytest.mark.parametrize("c", [[0.6, 0.4], [0.2, 0.3, 0.5]])
def test_object_follows_the_weighted_references_at_first_order_in_dt(c):
    """sum_i w_i (x_o (-) x_di) -> 0 in 6-D (docs/design.md Sec. 3), the sampled error O(dt)."""
    w = (1 + np.array(c)) / (len(c) + 1)
    worst = {}
    for dt in (2e-3, 1e-3):  # k = 1.5: k = 2 is refused at 2 ms (edge 2.1, estimation.py)
        r, ctrls = _team_run(c, MOVING, 4.0, dt, estimator_k=1.5)
        mean_error = np.einsum("i,kij->kj", w, r.errors)
        worst[dt] = np.max(np.abs(mean_error[len(r.t) // 2 :]))
        for f in ctrls[1:]:
            assert np.max(np.abs(f.normalized_error())) < 1.0
    assert worst[1e-3] < 1.5e-3
    assert worst[2e-3] / worst[1e-3] == pytest.approx(2.0, rel=0.35)  # first order


def test_constant_desired_pose_is_reached_and_estimated():
    target = pin.SE3(pin.exp3(np.array([0.1, -0.2, 0.3])), np.array([0.1, 0.05, 0.9]))
    traj = MinimumJerkSE3([POSE0, target], [1.5])
    r, ctrls = _team_run([0.5, 0.5], traj, 6.0, 1e-3)
    assert np.allclose(r.p_o[-1], target.translation, atol=1e-5)
    assert np.allclose(pin.log3(r.R_o[-1] @ target.rotation.T), 0.0, atol=1e-5)
    p_df, _R_df = ctrls[1].estimate
    assert np.allclose(p_df, target.translation, atol=1e-5)
    assert np.allclose(r.errors[-1], 0.0, atol=1e-5)


def test_load_sharing_at_a_still_hold():
    """Holding still, robot i carries c_i of the object's weight (16)."""
    c = [0.2, 0.3, 0.5]
    traj = MinimumJerkSE3([POSE0, POSE0], [1.0])
    r, _ = _team_run(c, traj, 0.5, 1e-3)
    weight = OBJ.mass * GRAVITY  # the hands hold it: they feel -c_i m g... as F_i = c_i m g
    for i, ci in enumerate(c):
        assert np.allclose(r.wrenches[-1, i, :3], ci * weight, atol=1e-9)
    assert np.allclose(r.xd_o[-1], 0.0, atol=1e-12)


def test_internal_forces_squeeze_without_moving_the_object():
    n = 2
    F_hat = np.zeros(12)
    # a squeeze along the object's x axis in the F_i convention (the wrench ON each hand): the
    # box pushes hand 0 (at +x) towards +x and hand 1 (at -x) towards -x
    F_hat[0], F_hat[6] = 5.0, -5.0
    F_hat[4] = 0.7  # and some torque, partly not internal: it is projected
    base, _ = _team_run([0.5, 0.5], MOVING, 1.0, 1e-3)
    squeezed, _ctrls = _team_run([0.5, 0.5], MOVING, 1.0, 1e-3, F_hat=F_hat)
    assert np.allclose(base.p_o, squeezed.p_o, atol=1e-9)
    assert np.allclose(base.xd_o, squeezed.xd_o, atol=1e-8)
    # the squeeze shows in the wrenches, and it is internal: G F_int = 0
    diff = squeezed.wrenches - base.wrenches
    assert np.max(np.abs(diff)) > 1.0
    assert np.all(diff[:, 0, 0] > 3.0) and np.all(diff[:, 1, 0] < -3.0)  # outwards: a squeeze
    team = TeamConstants(OBJ, _grasps(n), 20.0, 100.0, [0.5, 0.5], internal_wrench=F_hat)
    G = grasp_matrix([g.translation for g in _grasps(n)])
    assert np.allclose(G @ team.internal_wrench_object_frame(), 0.0, atol=1e-12)


def _contains(obj, kind, seen=None) -> bool:
    seen = set() if seen is None else seen
    if id(obj) in seen:
        return False
    seen.add(id(obj))
    if isinstance(obj, kind):
        return True
    children = []
    if isinstance(obj, dict):
        children = list(obj.values())
    elif isinstance(obj, (list, tuple)):
        children = list(obj)
    elif hasattr(obj, "__dict__") and type(obj).__module__.startswith("coopctrl"):
        children = list(vars(obj).values())
    return any(_contains(ch, kind, seen) for ch in children)


def test_follower_holds_nothing_of_the_leaders_trajectory():
    _r, ctrls = _team_run([0.5, 0.5], MOVING, 0.2, 1e-3)
    follower = ctrls[1]
    assert not _contains(follower, (Trajectory, SE3Trajectory))
    assert _contains(ctrls[0], SE3Trajectory)
    params = inspect.signature(FollowerController).parameters
    assert "trajectory" not in params
    assert list(inspect.signature(follower.step).parameters) == ["t", "q", "v", "wrench"]
    # an estimator that is told x_dl is refused unless asked for
    team = TeamConstants(OBJ, _grasps(2), 20.0, 100.0, [0.5, 0.5])
    told = ExplicitReference(Sinusoid(np.zeros(6), np.zeros(6), np.zeros(6)))
    with pytest.raises(ConfigurationError, match="allow_communication"):
        FollowerController(_hands(2)[1], team, 1, told)


def test_a_youbots_follower_is_built_from_its_offline_constants_only():
    """What a follower's process is handed, listed; building it reads nothing else of the
    settings (a proxy refuses every other key), and a follower built for another path steps
    bit-equal."""
    from coopctrl.scenarios.youbots3d import (
        FOLLOWER_CONSTANTS,
        Youbots3DConfig,
        build,
        build_controller,
        follower_constants,
    )

    assert set(FOLLOWER_CONSTANTS) == {
        "dt", "box_mass", "box_x", "box_y", "box_z", "c_leader",
        "D_position", "K_position", "D_orientation", "K_orientation",
        "k", "rho0_position", "rho_inf_position", "rho0_orientation", "rho_inf_orientation", "s",
        "baseline_a", "baseline_b", "squeeze", "internal_wrench", "filter_margin", "posture_kp",
        "posture_kd",
    }  # fmt: skip
    cfg = Youbots3DConfig(squeeze=1.0)
    read = []

    class OfflineOnly:
        def __getattr__(self, name):
            if name not in FOLLOWER_CONSTANTS:
                raise AssertionError(f"the follower read {name!r}")
            read.append(name)
            return getattr(cfg, name)

        c_follower = property(lambda self: 1.0 - self.c_leader)

    for run in ("exact", "deviated", "ideal", "baseline-exact"):
        build_controller(OfflineOnly(), run, 1)
    assert set(read) <= set(FOLLOWER_CONSTANTS) and "box_x" in read
    assert follower_constants(cfg) == {k: getattr(cfg, k) for k in FOLLOWER_CONSTANTS}
    other_path = Youbots3DConfig(squeeze=1.0, travel_x=0.5, travel_y=-0.2, turn=-0.3, hold=1.0)
    setup = build(cfg, "exact")
    q, v = setup.plant.robot_state(1)
    mine, theirs = build_controller(cfg, "exact", 1), build_controller(other_path, "exact", 1)
    wrench = np.array([0.3, -0.2, 4.0, 0.01, 0.02, -0.01])
    for n in range(5):
        t = n * cfg.dt
        np.testing.assert_array_equal(mine.step(t, q, v, wrench), theirs.step(t, q, v, wrench))


def test_on_a_youbot_the_step_is_finite_and_affine_in_the_wrench():
    robot = load_robot("youbot")
    grasp = pin.SE3(np.eye(3), np.array([0.0, 0.1, 0.0]))
    team = TeamConstants(OBJ, [grasp, grasp.inverse()], 20.0, 100.0, [0.5, 0.5])
    leader = LeaderController(robot, team, 0, MOVING)
    q = robot.q_home.copy()
    v = np.zeros(robot.nv)
    rng = np.random.default_rng(0)
    F = rng.normal(size=6)
    leader = LeaderController(robot, team, 0, MOVING, sensing="instantaneous")
    leader.prepare(0.0, q, v)
    tau = leader.torque(F)
    tau0, T = leader.torque_affine()
    assert np.allclose(tau, tau0 + T @ F)
    assert tau.shape == (robot.nv,) and np.all(np.isfinite(tau))
    dF = rng.normal(size=6)
    assert np.allclose(leader.torque(F + dF) - tau, T @ dF, atol=1e-9)
    # force-loop gain of a youBot hand holding a 0.8 kg box: large (docs/design.md Sec. 4)
    assert np.max(np.abs(np.linalg.eigvals(leader.wrench_feedthrough()))) > 5.0


def test_sensor_dropout_holds_the_last_reading():
    robot = free_flying_hand(2.0, [0.01, 0.01, 0.01])
    team = TeamConstants(OBJ, _grasps(2), 20.0, 100.0, [0.5, 0.5])
    leader = LeaderController(robot, team, 0, MOVING, sensing="instantaneous")
    q, v = pin.neutral(robot.model), np.zeros(6)
    # no good reading yet: the hold torque of the safe mode for this step, not an error
    hold = leader.step(0.0, q, v, np.full(6, np.nan))
    assert np.all(np.isfinite(hold)) and leader.faults.dropouts == 1
    good = np.arange(6.0)
    leader.prepare(0.5e-3, q, v)
    tau_good = leader.torque(good)
    leader.commit()
    leader.prepare(1e-3, q, v)
    tau_expected = leader.torque(good).copy()
    tau_held = leader.torque(np.array([np.nan, 0, 0, 0, 0, np.inf]))  # the last one counts
    assert np.allclose(tau_held, tau_expected)  # the held reading is the good one
    leader.commit()
    assert leader.faults.dropouts == 2 and not leader.faults.safe_mode
    assert np.all(np.isfinite(tau_good))


def test_bad_input():
    hands = _hands(2)
    with pytest.raises(ConfigurationError, match="D must"):
        TeamConstants(OBJ, _grasps(2), D=[20.0] * 5 + [0.0], K=100.0, c=[0.5, 0.5])
    with pytest.raises(ConfigurationError, match="K must"):
        TeamConstants(OBJ, _grasps(2), D=20.0, K=-1.0, c=[0.5, 0.5])
    with pytest.raises(ConfigurationError, match="sum to 1"):
        TeamConstants(OBJ, _grasps(2), D=20.0, K=100.0, c=[0.5, 0.6])
    bad = pin.SE3.Identity()
    bad.rotation = np.diag([1.0, 1.0, -1.0])  # a reflection, not a rotation
    with pytest.raises(SingularGraspError, match="grasps"):
        TeamConstants(OBJ, [bad, pin.SE3.Identity()], D=20.0, K=100.0, c=[0.5, 0.5])
    team = TeamConstants(OBJ, _grasps(2), D=20.0, K=100.0, c=[0.5, 0.5])
    leader = LeaderController(hands[0], team, 0, MOVING)
    q, v = pin.neutral(hands[0].model), np.zeros(6)
    with pytest.raises(DimensionError):
        leader.step(0.0, q[:6], v, np.zeros(6))
    with pytest.raises(NonFiniteInputError):
        leader.step(0.0, q, np.full(6, np.nan), np.zeros(6))
    with pytest.raises(ConfigurationError, match="index"):
        LeaderController(hands[0], team, 2, MOVING)
    # |e(0)| >= rho(0) at the first step
    far = pin.SE3(np.eye(3), np.array([2.0, 0.0, 0.0]))
    est = PrescribedPerformanceEstimator(_perf(), 2.0, c=0.5)
    follower = FollowerController(hands[1], team, 1, est, initial_estimate=far)
    with pytest.raises(EstimatorBoundsError):
        follower.step(0.0, q, v, np.zeros(6))
    assert issubclass(EstimatorBoundsError, CoopCtrlError)


class _ConstantTwist(SE3Trajectory):
    """A screw motion at a constant world twist: the constant-velocity premise of [14]."""

    def __init__(self, start: pin.SE3, twist):
        self.start, self.twist = pin.SE3(start), np.asarray(twist, dtype=float)

    def evaluate(self, t):
        R = pin.exp3(t * self.twist[3:]) @ self.start.rotation
        return self.start.translation + t * self.twist[:3], R, self.twist.copy(), np.zeros(6)


def _follower_run(estimator, traj, duration, **follower_options):
    team = TeamConstants(OBJ, _grasps(2), D=20.0, K=100.0, c=[0.5, 0.5])
    hands = _hands(2)
    ideal = {"sensing": "instantaneous"}
    leader = LeaderController(hands[0], team, 0, traj, **ideal)
    follower = FollowerController(hands[1], team, 1, estimator, **ideal, **follower_options)
    r = IdealPlant(OBJ, _hands(2, "plant"), _grasps(2)).simulate(
        [leader, follower], duration, 1e-3, traj.pose(0.0)
    )
    # x_dl (-) x_df from the follower's logged error x_o (-) x_df
    out = np.empty((r.t.size, 6))
    for k, t in enumerate(r.t):
        p_dl, R_dl, _, _ = traj.evaluate(t)
        p_df = r.p_o[k] - r.errors[k, 1, :3]
        R_df = pin.exp3(r.errors[k, 1, 3:]).T @ r.R_o[k]
        out[k] = np.concatenate([p_dl - p_df, pin.log3(R_dl @ R_df.T)])
    return follower, out


def test_explicit_reference_in_6d_starts_on_the_leaders_pose_and_follows_it():
    """Told x_dl (an SE3Trajectory), the follower starts on the leader's desired pose, not on
    the object, and follows it to the Euler error of the period."""
    offset = pin.SE3(pin.exp3(np.array([0.0, 0.0, 0.05])), np.array([0.02, 0.0, 0.0]))
    traj = _ConstantTwist(POSE0 * offset, [0.1, 0.05, 0.0, 0.0, 0.0, 0.2])
    _, est = _follower_run(ExplicitReference(traj), traj, 2.0, allow_communication=True)
    assert np.abs(est[0]).max() < 1e-12  # the first estimate is x_dl(0) itself
    assert np.abs(est).max() < 1e-3
    with pytest.raises(ConfigurationError, match="Trajectory or an SE3Trajectory"):
        ExplicitReference(POSE0)


@pytest.mark.filterwarnings("ignore:follower 1. estimation error at its barrier")
def test_baseline_in_6d_converges_on_a_constant_twist_and_misses_a_curve():
    """The reconstructed baseline on SE(3): its constant-velocity premise holds for a screw
    motion (the estimate converges), not for the sinusoid (it stays centimetres off)."""
    from coopctrl import KosugeBaseline

    screw = _ConstantTwist(POSE0, [0.05, 0.02, 0.0, 0.0, 0.0, 0.1])
    _, est = _follower_run(KosugeBaseline(2.0, 1.0), screw, 15.0)  # the paper's a, b
    assert np.abs(est[-500:]).max() < 1e-3
    _, est = _follower_run(KosugeBaseline(2.0, 1.0), MOVING, 8.0)
    assert np.abs(est[-2000:, :3]).max() > 1e-2


class _Rotated(SE3Trajectory):
    """``T x(t)``: a trajectory carried by a fixed rotation of the whole scene."""

    def __init__(self, trajectory: SE3Trajectory, T: pin.SE3):
        self.trajectory, self.T = trajectory, T

    def evaluate(self, t):
        p, R, xd, xdd = self.trajectory.evaluate(t)
        Rt = self.T.rotation
        out = [Rt @ p + self.T.translation, Rt @ R]
        for twist in (xd, xdd):
            out.append(np.concatenate([Rt @ twist[:3], Rt @ twist[3:]]))
        return tuple(out)


def _rotated_paths(perf, k, T):
    team = TeamConstants(OBJ, _grasps(2), D=20.0, K=100.0, c=[0.5, 0.5])
    paths = []
    for transform in (pin.SE3.Identity(), T):
        traj = _Rotated(MOVING, transform)
        hands = _hands(2)
        ideal = {"sensing": "instantaneous"}
        est = PrescribedPerformanceEstimator(perf, k, c=0.5)
        ctrls = [
            LeaderController(hands[0], team, 0, traj, **ideal),
            FollowerController(hands[1], team, 1, est, **ideal),
        ]
        r = IdealPlant(OBJ, _hands(2, "plant"), _grasps(2)).simulate(
            ctrls, 2.0, 1e-3, traj.pose(0.0)
        )
        paths.append(r.p_o @ transform.rotation)  # back in the unrotated frame
    return np.abs(paths[1] - paths[0]).max()


def test_world_axis_bounds_make_a_run_nearly_but_not_exactly_rotation_invariant():
    """(21) bounds each world axis, so rotating the whole scene 1.1 rad about z moves the
    object's path by micrometres when the bounds are tight (the per-axis logarithm of (22) is
    then far from linear); with loose bounds, where (22) is nearly linear, the run is invariant
    to the round-off. A documented departure; everything else is rotation invariant."""
    T = pin.SE3(pin.exp3(np.array([0.0, 0.0, 1.1])), np.zeros(3))
    tight = ExponentialPerformance([0.05] * 6, [0.002] * 3 + [0.004] * 3, 2.0)
    loose = ExponentialPerformance([50.0] * 6, [10.0] * 6, 2.0)
    moved_tight = _rotated_paths(tight, 0.5, T)
    moved_loose = _rotated_paths(loose, 1000.0, T)  # the same linear gain 2k/rho_inf
    assert 1e-6 < moved_tight < 1e-4, moved_tight
    assert moved_loose < 1e-3 * moved_tight, moved_loose


def test_a_follower_refuses_an_estimator_built_for_another_share():
    """c is given to the team and to the estimator: a mismatch (0.3 vs 0.9) is refused."""
    team = TeamConstants(OBJ, _grasps(2), 20.0, 100.0, [0.1, 0.9])
    wrong = PrescribedPerformanceEstimator(_perf(), 1.0, c=0.3)
    with pytest.raises(ConfigurationError, match=r"w = 0.433333.*c = 0.9 of N = 2, w = 0.633333"):
        FollowerController(_hands(2)[1], team, 1, wrong)
    FollowerController(_hands(2)[1], team, 1, PrescribedPerformanceEstimator(_perf(), 1.0, c=0.9))


def test_the_compiled_step_equals_the_step_through_the_public_interfaces():
    """The built-in trajectory, estimator and filter are evaluated inside the compiled step; a
    subclass of each (a user's own) goes through its Python interface, which calls the same
    kernels. Fed the same inputs (the states and readings of a closed-loop run, the path in
    motion), both controllers return the same torques to rounding."""
    from coopctrl import (
        ExponentialPerformance,
        MinimumJerkSE3,
        ObjectFollowingPosture,
        PrescribedPerformanceEstimator,
    )
    from coopctrl.scenarios.youbots3d import Youbots3DConfig, build, scenario_geometry
    from coopctrl.sensing import WrenchLowPass

    class Path(MinimumJerkSE3):
        pass

    class Estimator(PrescribedPerformanceEstimator):
        pass

    class Performance(ExponentialPerformance):
        pass

    class LowPass(WrenchLowPass):
        pass

    cfg = Youbots3DConfig(duration=0.6, hold=0.05, segment=1.5, travel_x=0.3, travel_y=0.1)
    setup = build(cfg, "exact")
    plant, compiled = setup.plant, setup.controllers
    box, grasps, _, path = scenario_geometry(cfg)
    D = [cfg.D_position] * 3 + [cfg.D_orientation] * 3
    K = [cfg.K_position] * 3 + [cfg.K_orientation] * 3
    team = TeamConstants(box, grasps, D=D, K=K, c=[cfg.c_leader, cfg.c_follower])
    rho = compiled[1].estimator.performance

    def twins():  # after the first step, with the filters the compiled controllers designed
        options = [{"period": cfg.dt, "wrench_filter": LowPass(c.wrench_filter.alpha)}
                   for c in compiled]  # fmt: skip
        posture = [ObjectFollowingPosture(cfg.posture_kp, cfg.posture_kd) for _ in range(2)]
        leader = LeaderController(compiled[0].robot, team, 0, Path(path.waypoints, path.durations,
                                  path.start_time), posture[0], **options[0])  # fmt: skip
        estimator = Estimator(Performance(rho.rho0, rho.rho_inf, rho.s), cfg.k, c=cfg.c_follower)
        follower = FollowerController(load_robot("youbot", "f/"), team, 1, estimator,
                                      posture[1], **options[1])  # fmt: skip
        assert compiled[1].compiled_estimator and not follower.compiled_estimator
        return leader, follower

    F = plant.last_wrenches.copy()
    worst, python = 0.0, None
    for k in range(round(cfg.duration / cfg.dt)):
        t, states = k * cfg.dt, [plant.robot_state(i) for i in range(2)]
        taus = [c.step(t, *states[i], F[i]) for i, c in enumerate(compiled)]
        python = python or twins()
        for i, c in enumerate(python):
            tau = c.step(t, *states[i], F[i])
            worst = max(worst, np.max(np.abs(tau - taus[i])) / (1.0 + np.max(np.abs(taus[i]))))
        F = plant.step(taus)
    assert np.linalg.norm(plant.object_twist()[:3]) > 1e-3  # in motion
    assert worst < 1e-9, worst
    n = round(cfg.duration / cfg.dt)
    assert [c.compiled_steps for c in compiled] == [n - 1] * 2  # all but the first
    assert [c.compiled_steps for c in python] == [0, 0]
    for c in (*compiled, *python):
        assert not c.faults.safe_mode and not c.faults.replaced
    assert np.allclose(compiled[1].estimate[0], python[1].estimate[0], atol=1e-12)


def test_constructors_refuse_a_negative_box_two_hands_at_one_point_and_a_one_axis_estimator():
    """Issue 23: each of these was accepted and gave a team that ran on nonsense."""
    from coopctrl import DimensionError, ExponentialPerformance, PrescribedPerformanceEstimator

    with pytest.raises(ConfigurationError, match="size: three finite sides > 0"):
        RigidObject.box(1.0, (-0.3, 0.15, 0.1))
    with pytest.raises(ConfigurationError, match="box_size: three finite sides > 0"):
        RigidObject(1.0, [0.1, 0.1, 0.1], box_size=(0.3, 0.0, 0.1))
    same = [pin.SE3(np.eye(3), np.array([0.1, 0.0, 0.0]))] * 2
    with pytest.raises(ConfigurationError, match=r"grasps\[1\]: at the point of grasps\[0\]"):
        TeamConstants(OBJ, same, 20.0, 100.0, [0.5, 0.5])
    team = TeamConstants(OBJ, _grasps(2), 20.0, 100.0, [0.5, 0.5])
    one_axis = PrescribedPerformanceEstimator(
        ExponentialPerformance([0.5], [0.01], 1.0), [1.0], c=0.5, n_robots=2
    )
    with pytest.raises(DimensionError, match=r"estimator: its k has shape \(1,\)"):
        FollowerController(_hands(2)[1], team, 1, one_axis)
    scalar = PrescribedPerformanceEstimator(ExponentialPerformance(0.5, 0.01, 1.0), 1.0, c=0.5)
    FollowerController(_hands(2)[1], team, 1, scalar)  # one value for every axis: fine


def test_the_one_call_step_equals_the_three_phase_step_through_faults():
    """``step`` takes a regular step in one compiled call and hands any other to the Python
    path before changing anything; ``prepare``, ``torque``, ``commit`` always take the Python
    path. Fed the same closed-loop inputs with a dropout, a spike, a run of stuck readings, a
    refused time and a state beyond the velocity limits, both give the same torques bit for
    bit, the same faults and the same estimate, and the one-call step is taken on the regular
    steps between the faults."""
    from coopctrl.errors import ClockError
    from coopctrl.scenarios.youbots3d import Youbots3DConfig, build

    cfg = Youbots3DConfig(duration=0.5, hold=0.05, segment=1.5, travel_x=0.3, travel_y=0.1)
    one, three = build(cfg, "exact"), build(cfg, "exact")
    plant, n = one.plant, round(cfg.duration / cfg.dt)

    def three_phase(c, t, q, v, F):
        c.prepare(t, q, v)
        tau = c.torque(F)
        c.commit()
        return tau

    F, stuck = plant.last_wrenches.copy(), None
    for k in range(n):
        t, states = k * cfg.dt, [plant.robot_state(i) for i in range(2)]
        reads = F.copy()
        if k == 100:
            reads[1][:] = np.nan  # a dropout
        if k == 150:
            reads[0] *= 40.0  # a spike
        if k == 200:
            stuck = reads[1].copy()
        if 200 < k < 205:
            reads[1] = stuck  # the same reading while the object moves
        if k == 250:  # a refused time and an impossible velocity change nothing
            for c3, c1 in zip(three.controllers, one.controllers):
                for step in (c1.step, lambda *a, c=c3: three_phase(c, *a)):
                    with pytest.raises(ClockError):
                        step(t - 0.5, *states[0], reads[0])
            fast = states[1][1] * 0.0 + 1e3
            with pytest.raises(NonFiniteInputError):
                one.controllers[1].step(t, states[1][0], fast, reads[1])
            with pytest.raises(NonFiniteInputError):
                three_phase(three.controllers[1], t, states[1][0], fast, reads[1])
        taus = [c.step(t, *states[i], reads[i]) for i, c in enumerate(one.controllers)]
        for i, c in enumerate(three.controllers):
            assert np.array_equal(three_phase(c, t, *states[i], reads[i]), taus[i]), (k, i)
        F = plant.step(taus)
    for c1, c3 in zip(one.controllers, three.controllers):
        assert c1.faults == c3.faults
        assert c3.compiled_steps == 0 and c1.compiled_steps > 0.9 * n
        # the first step and each fault (and the step after it) went through Python
        assert c1.compiled_steps <= n - 3
    assert one.controllers[1].faults.dropouts == 1 and one.controllers[0].faults.spikes == 1
    assert one.controllers[1].faults.nonfinite == 1 and one.controllers[0].faults.clock == 1
    assert np.array_equal(one.controllers[1].estimate[0], three.controllers[1].estimate[0])


def test_the_compiled_estimates_normalized_error_is_the_estimators():
    """A follower whose estimate the compiled step computes reports the ``e/rho`` that step
    computed; it is what the estimator's own ``normalized_error`` gives at that step, to the
    bit, on a run in motion."""
    from coopctrl.scenarios.youbots3d import Youbots3DConfig, build

    cfg = Youbots3DConfig(duration=0.4, hold=0.05, segment=1.5, travel_x=0.3, travel_y=0.1)
    setup = build(cfg, "exact")
    plant, follower = setup.plant, setup.controllers[1]
    F, peak = plant.last_wrenches.copy(), 0.0
    for k in range(round(cfg.duration / cfg.dt)):
        states = [plant.robot_state(i) for i in range(2)]
        taus = [c.step(k * cfg.dt, *states[i], F[i]) for i, c in enumerate(setup.controllers)]
        t, t0 = follower._reference.proposed[:2]
        expected = follower.estimator.normalized_error(t - t0, follower.last_error)
        assert np.array_equal(follower.normalized_error(), expected), k
        peak = max(peak, np.max(np.abs(expected)))
        F = plant.step(taus)
    assert follower.compiled_steps > 300 and peak > 1e-3


def test_a_robot_processs_compiled_answer_is_its_step_packed_as_the_protocol_says():
    """A robot process answers the state message of a regular step in one compiled call; the
    bytes are the controller's step packed by the protocol's table (``protocol.TORQUE``: step,
    torques, pose error, e/rho and rho or NaN for the leader, safe mode), for the leader and the
    follower along a closed-loop run, and a twin stepped through ``step`` gives the same. A
    message it does not take (not after the last step, or of another size) is left to Python
    and changes nothing."""
    from coopctrl.scenarios.processes.protocol import STATE, TORQUE, pack
    from coopctrl.scenarios.youbots3d import Youbots3DConfig, build

    cfg = Youbots3DConfig(duration=0.3, hold=0.05, segment=1.5, travel_x=0.3, travel_y=0.1)
    one, two = build(cfg, "exact"), build(cfg, "exact")
    plant, n = one.plant, round(cfg.duration / cfg.dt)
    F, taken = plant.last_wrenches.copy(), [0, 0]
    for k in range(n):
        t, taus = k * cfg.dt, []
        for i, (c1, c2) in enumerate(zip(one.controllers, two.controllers)):
            q, v = plant.robot_state(i)
            nq, nv = q.size, v.size
            message = pack(STATE, nq, nv, step=k, time=t, q=q, v=v, wrench=F[i])
            answer = c1._answer_message(message, k - 1.0)
            tau = c2.step(t, q, v, F[i])
            xi = c2.normalized_error() if i == 1 else None
            rho = c2.performance_bound() if i == 1 else None
            xi, rho = (np.nan, np.nan) if xi is None else (xi, rho)
            error = c2.last_error
            expected = pack(TORQUE, nq, nv, step=k, tau=tau, pose_error=error, xi=xi, rho=rho,
                            safe_mode=0)  # fmt: skip
            if answer is None:  # the first step: through Python
                assert np.array_equal(c1.step(t, q, v, F[i]), tau)
            else:
                reply, step = answer
                assert reply == expected and step == k, (k, i)
                taken[i] += 1
            taus.append(tau)
        F = plant.step(taus)
    assert taken == [n - 1, n - 1]
    leader = one.controllers[0]
    q, v = plant.robot_state(0)
    message = pack(STATE, q.size, v.size, step=n, time=n * cfg.dt, q=q, v=v, wrench=F[0])
    before = leader._clock.copy()
    assert leader._answer_message(message, float(n)) is None  # not after the last step
    assert leader._answer_message(message[:-8], n - 1.0) is None  # another size
    assert np.array_equal(leader._clock, before, equal_nan=True) and leader.compiled_steps == n - 1


@pytest.mark.parametrize("at", [0, 1, 2, 9, 120])
def test_a_copied_or_pickled_controller_steps_bit_equal_to_its_original(at):
    """deepcopy and pickle at any point of a controller's life (before its first step, after
    one, two, during a dropout, mid-run): from then on, with the same inputs, both copies give
    the original's torques to the bit, compiled steps included (the views of the kernels'
    buffers rebuilt; before, a copy made before the first step failed with LinAlgError and one
    made later differed by 7e-7 N m or could not be pickled)."""
    import copy
    import pickle

    from coopctrl.scenarios.youbots3d import Youbots3DConfig, build

    cfg = Youbots3DConfig(duration=2.0, hold=0.3, segment=1.5, travel_x=0.3)
    setup = build(cfg, "exact")
    plant, originals = setup.plant, setup.controllers
    F = plant.last_wrenches.copy()
    copies = None
    for k in range(at + 120):
        if k == at:
            copies = [copy.deepcopy(originals), [pickle.loads(pickle.dumps(c)) for c in originals]]
        reading = F.copy()
        if 8 <= k <= 10:
            reading[1] = np.nan  # a dropout on the follower's sensor
        taus = []
        for i, c in enumerate(originals):
            q, v = plant.robot_state(i)
            taus.append(c.step(k * cfg.dt, q, v, reading[i]))
            for twins in copies or ():
                assert np.array_equal(twins[i].step(k * cfg.dt, q, v, reading[i]), taus[i]), k
        F = plant.step(taus)
    assert all(c.compiled_steps > 0 for twins in copies for c in twins)
    # the copies carry the counts they were made with, and count the same from then on
    assert all(twins[1].faults == originals[1].faults for twins in copies)
    assert originals[1].faults.dropouts == 3
