"""Frictional grasps: a pad's contact wrench cone and the friction-cone setpoint QP, each
against something independent (the cone's generators by non-negative least squares, Coulomb's
law and the centre of pressure in closed form, the QP's optimality conditions outside the
solver, finite differences of the path, brute force over the disagreement's corners)."""

from __future__ import annotations

import itertools

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.optimize import nnls

from coopctrl import ConfigurationError, FrictionConeError, InfeasibleQPError, grasp_matrix
from coopctrl.friction import (
    ContactWrenchCone,
    FrictionPads,
    disagreement_bound,
    friction_setpoint,
    object_wrenches,
    pad_axes,
    pad_normals,
)
from coopctrl.scenarios.youbots3d import Youbots3DConfig, scenario_geometry

seeds = st.integers(0, 2**31 - 1)


def _inside_by_generators(cone: ContactWrenchCone, w: np.ndarray) -> bool:
    """``w`` is a non-negative combination of the generators (residual of NNLS ~ 0)."""
    _, residual = nnls(cone.generators, w)
    return residual <= 1e-7 * (1.0 + np.linalg.norm(w))


@given(seed=seeds)
def test_the_faces_bound_exactly_the_cone_the_generators_span(seed):
    """Random wrenches: the faces say "inside" exactly when NNLS writes the wrench as a
    non-negative combination of the corners' pyramid edges; every generator is inside."""
    rng = np.random.default_rng(seed)
    u = rng.normal(size=3)
    cone = ContactWrenchCone(u / np.linalg.norm(u), rng.uniform(0.2, 1.5), rng.uniform(0.005, 0.05))
    assert np.max(cone.faces @ cone.generators) <= 1e-9
    np.testing.assert_allclose(np.linalg.norm(cone.faces, axis=1), 1.0)
    inside = cone.generators @ rng.uniform(0, 1, (16, 20))
    assert all(cone.contains(w) for w in inside.T)
    for w in rng.normal(size=(60, 6)) * np.r_[1, 1, 1, 0.05, 0.05, 0.05]:
        margin = np.max(cone.faces @ w)
        if abs(margin) > 1e-6:  # not on a face, where both tests are a rounding apart
            assert (margin < 0) == _inside_by_generators(cone, w)


def test_the_cone_is_coulombs_law_and_the_centre_of_pressure():
    """Closed forms: a push of f_n with tangential force up to mu f_n along a tangent is in,
    just beyond is out; a push off the pad's centre by up to its half size is in, beyond is
    out; the pad pulls nothing."""
    mu, h, f_n = 0.6, 0.02, 3.0
    u = np.array([-1.0, 0.0, 0.0])  # a hand on the -x side of the object
    cone = ContactWrenchCone(u, mu, h)
    n, t1, t2 = pad_axes(u).T
    push = -f_n * n  # the hand pushes the object along -u
    for t in (t1, t2, -t1, -t2):
        assert cone.contains(np.r_[push + 0.999 * mu * f_n * t, 0, 0, 0])
        assert not cone.contains(np.r_[push + 1.001 * mu * f_n * t, 0, 0, 0])
    for t in (t1, t2):  # the push applied at a point p of the pad: moment p x f
        for s in (0.999, 1.001):
            w = np.r_[push, np.cross(s * h * t, push)]
            assert cone.contains(w) == (s < 1)
    assert not cone.contains(np.r_[f_n * n, 0, 0, 0])  # pulling
    assert cone.contains(np.zeros(6))


def _youbots(mass=0.2, **kw):
    cfg = Youbots3DConfig(box_mass=mass, **kw)
    box, grasps, _, trajectory = scenario_geometry(cfg)
    K = [cfg.K_position] * 3 + [cfg.K_orientation] * 3
    rho = [cfg.rho_inf_position] * 3 + [cfg.rho_inf_orientation] * 3
    spread = disagreement_bound(box, grasps, [cfg.c_leader, cfg.c_follower], K, rho)
    return box, grasps, trajectory, spread


def _contact_wrenches(box, grasps, trajectory, times, F_hat, c):
    """Each hand's wrench on the object about its grasp point, object axes: its share (15)
    of the wrench the path needs, written out here, minus the setpoint (K, N, 6)."""
    out = np.empty((len(times), len(grasps), 6))
    for k, t in enumerate(times):
        _, R, xd, xdd = trajectory.evaluate(t)
        w = np.r_[box.mass * (xdd[:3] + np.array([0, 0, 9.81])),
                  R @ box.inertia_body @ R.T @ xdd[3:]
                  + np.cross(xd[3:], R @ box.inertia_body @ R.T @ xd[3:])]  # fmt: skip
        f, m = R.T @ w[:3], R.T @ w[3:]
        for i, g in enumerate(grasps):
            share = c[i] * np.r_[f, m - np.cross(g.translation, f)]
            out[k, i] = share - F_hat[6 * i : 6 * i + 6]
    return out


@pytest.mark.parametrize("mu", [0.3, 0.6, 1.0])
def test_the_setpoint_keeps_every_hand_in_its_narrowed_cone_along_the_path(mu):
    """The youbots-3d path: the setpoint is internal (G F_hat = 0), and at every sample each
    hand's contact wrench, at every corner of the disagreement box, lies inside the cone of a
    pad narrowed by the margin; a cone a little narrower is broken somewhere (it is tight)."""
    box, grasps, trajectory, spread = _youbots()
    pads = FrictionPads(mu=mu)
    sp = friction_setpoint(box, grasps, trajectory, [0.5, 0.5], pads, margin=0.2, spread=spread)
    G = grasp_matrix([g.translation for g in grasps])
    assert np.abs(G @ sp.internal_wrench).max() < 1e-9
    assert np.all(sp.squeeze > 0)
    W = _contact_wrenches(box, grasps, trajectory, sp.times, sp.internal_wrench, [0.5, 0.5])
    normals = pad_normals(grasps)
    worst = -np.inf
    for scale, must_hold in ((0.8, True), (0.79, False)):
        cones = [ContactWrenchCone(u, scale * mu, scale * pads.half_size) for u in normals]
        worst = -np.inf
        for i, cone in enumerate(cones):
            for signs in itertools.product((-1, 1), repeat=6):
                worst = max(worst, np.max(cone.faces @ (W[:, i] + np.array(signs) * spread[i]).T))
        assert (worst <= 1e-7) == must_hold, (scale, worst)


def test_the_setpoint_is_the_smallest_by_its_optimality_conditions():
    """KKT, checked outside the solver: the setpoint meets every face, and ``2 F_hat`` is a
    non-negative combination of the binding faces plus a multiple of ``G``'s rows (NNLS), so
    no smaller internal wrench meets them."""
    box, grasps, trajectory, spread = _youbots(travel_x=0.6, travel_y=0.2, segment=3.0)
    sp = friction_setpoint(box, grasps, trajectory, [0.5, 0.5], FrictionPads(mu=0.6),
                           spread=spread, samples=40)  # fmt: skip
    x = sp.internal_wrench
    W0 = _contact_wrenches(box, grasps, trajectory, sp.times, np.zeros(12), [0.5, 0.5])
    rows, need = [], []
    for i, u in enumerate(pad_normals(grasps)):
        cone = ContactWrenchCone(u, 0.8 * 0.6, 0.8 * 0.02)
        block = np.zeros((cone.faces.shape[0], 12))
        block[:, 6 * i : 6 * i + 6] = cone.faces
        rows.append(block)
        need.append((W0[:, i] @ cone.faces.T).max(axis=0) + np.abs(cone.faces) @ spread[i])
    A, b = np.vstack(rows), np.concatenate(need)
    slack = A @ x - b
    assert slack.min() > -1e-7
    active = A[slack < 1e-6]
    assert active.shape[0] > 0
    G = grasp_matrix([g.translation for g in grasps])
    basis = np.hstack([active.T, G.T, -G.T])  # lambda >= 0 on the faces, nu free
    _, residual = nnls(basis, 2 * x)
    assert residual < 1e-6 * np.linalg.norm(x), residual
    # and a setpoint scaled down breaks a face: it is not slack
    assert (A @ (0.99 * x) - b).min() < 0


@given(seed=seeds)
def test_a_grippers_rows_are_its_two_pads_sharing_the_hands_wrench(seed):
    """A gripper's rows ``A w <= g b`` against the two pads written out: the outer pad (normal
    u, on the tab's face through the grasp point) and the inner one (normal -u, a thickness
    inward) take ``f/2 -+ g u`` and equal moments about their centres, the inner pad's moment
    from the hand's by its lever's cross product; the rows say "held" exactly when NNLS finds
    both pads' wrenches in their own cones (the generators, not the faces)."""
    rng = np.random.default_rng(seed)
    u = rng.normal(size=3)
    u /= np.linalg.norm(u)
    pads = FrictionPads(mu=rng.uniform(0.2, 1.2), half_size=rng.uniform(0.01, 0.03),
                        thickness=rng.uniform(0.005, 0.02), grip=rng.uniform(0.5, 5.0))  # fmt: skip
    A, b = pads.hand_faces(u)
    outer = ContactWrenchCone(u, pads.mu, pads.half_size)
    inner = ContactWrenchCone(-u, pads.mu, pads.half_size)
    p_inner = -pads.thickness * u  # the inner pad's centre from the grasp point
    agreed = 0
    for _ in range(40):
        g = rng.uniform(0.0, 4.0)
        w = rng.normal(size=6) * np.r_[1.0, 1.0, 1.0, 0.02, 0.02, 0.02] * g
        f, m = w[:3], w[3:]
        f_o, f_i = f / 2 - g * u, f / 2 + g * u
        m_pad = 0.5 * (m - np.cross(p_inner, f_i))  # each pad's moment about its centre
        rows = A @ w - g * b
        if abs(rows.max()) < 1e-6:  # on a face: a rounding apart
            continue
        by_pads = _inside_by_generators(outer, np.r_[f_o, m_pad]) and _inside_by_generators(
            inner, np.r_[f_i, m_pad]
        )
        assert (rows.max() < 0) == by_pads
        agreed += 1
    assert agreed > 20
    A1, b1 = FrictionPads(mu=pads.mu, half_size=pads.half_size).hand_faces(u)  # one pad
    np.testing.assert_array_equal(A1, outer.faces)
    assert not b1.any()


def test_a_grippers_setpoint_keeps_both_pads_in_their_cones_with_its_grip():
    """The 0.2 kg box on the youbots-3d path held by grippers: the QP gives a grip within the
    fingers' strongest and an internal wrench; every sample's wrench split between the two
    pads (at every corner of the disagreement box) lies in the narrowed cones of both; the
    same grip 2 % weaker breaks a face (the grip is not slack); fingers weaker than it are
    refused, naming them."""
    box, grasps, trajectory, spread = _youbots()
    args = (box, grasps, trajectory, [0.5, 0.5])
    pads = FrictionPads(mu=0.3, grip=10.0)
    sp = friction_setpoint(*args, pads, spread=spread, samples=60)
    assert 0.5 < sp.grip < 10.0
    G = grasp_matrix([g.translation for g in grasps])
    assert np.abs(G @ sp.internal_wrench).max() < 1e-9
    W = _contact_wrenches(box, grasps, trajectory, sp.times, sp.internal_wrench, [0.5, 0.5])
    for grip, must_hold in ((sp.grip, True), (0.98 * sp.grip, False)):
        worst = -np.inf
        for i, u in enumerate(pad_normals(grasps)):
            A, b = pads.hand_faces(u, scale=0.8)
            for signs in itertools.product((-1, 1), repeat=6):
                worst = max(worst, np.max(A @ (W[:, i] + np.array(signs) * spread[i]).T
                                          - grip * b[:, None]))  # fmt: skip
        assert (worst <= 1e-7) == must_hold, (grip, worst)
    with pytest.raises(FrictionConeError, match=r"press harder than their strongest grip \(1 N\)"):
        friction_setpoint(*args, FrictionPads(mu=0.3, grip=1.0), spread=spread, samples=60)


def _start_efforts(cfg):
    from coopctrl.scenarios.youbots3d import build

    return build(cfg, "exact").plant.hold_joint_efforts([cfg.c_leader, cfg.c_follower])


def test_the_effort_map_is_the_plants_hold_with_that_internal_wrench():
    """``hold_joint_efforts``: its affine torques at an internal wrench equal the plant's
    still-hold torques after an ``initial_state`` holding that wrench (a second code path)."""
    from coopctrl.scenarios.youbots3d import build, squeeze_setpoint

    cfg = Youbots3DConfig(squeeze=2.0)
    setup = build(cfg, "exact")  # holds the squeeze's internal wrench from the start
    F_hat = squeeze_setpoint(setup.plant.grasps, 2.0)
    efforts = _start_efforts(Youbots3DConfig())
    for i, (e, tau) in enumerate(zip(efforts, setup.plant.hold_torques())):
        np.testing.assert_allclose(e.offset + e.per_wrench @ F_hat[6 * i : 6 * i + 6], tau,
                                   atol=1e-10)  # fmt: skip
        np.testing.assert_array_equal(e.limit, setup.plant.robots[i].effort_limit)


def test_no_setpoint_names_the_hands_and_how_much_wider_their_cones_must_be():
    """Opposed pads reach any friction by squeezing harder: the arms' effort limits are what
    bound a setpoint. At mu 0.3 the 0.2 kg box needs a squeeze joint 4 cannot give: refused,
    naming both hands and the effort limit; the factor it states is right (cones that much
    wider have a setpoint within the limits, 3 % less wide none)."""
    box, grasps, trajectory, spread = _youbots()
    efforts = _start_efforts(Youbots3DConfig(box_mass=0.2))
    args = (box, grasps, trajectory, [0.5, 0.5])
    friction_setpoint(*args, FrictionPads(mu=0.3), spread=spread, samples=30)  # no limits: one
    with pytest.raises(FrictionConeError, match=r"hands 0, 1 inside.*effort limit") as exc:
        friction_setpoint(*args, FrictionPads(mu=0.3), spread=spread, efforts=efforts, samples=30)
    assert isinstance(exc.value, InfeasibleQPError)
    need = float(str(exc.value).split("needs cones ")[1].split(" x wider")[0])
    assert need > 1
    for factor, ok in ((need * 1.01, True), (need * 0.97, False)):
        wider = FrictionPads(mu=0.3 * factor, half_size=0.02 * factor)
        try:
            sp = friction_setpoint(*args, wider, spread=spread, efforts=efforts, samples=30)
        except FrictionConeError:
            sp = None
        assert (sp is not None) == ok, factor
        if sp is not None:  # and its torques are within the limits
            for i, e in enumerate(efforts):
                tau = e.offset + e.per_wrench @ sp.internal_wrench[6 * i : 6 * i + 6]
                assert np.all(np.abs(tau) <= e.limit * (1 + 1e-7))


def test_the_path_wrench_is_newton_euler_of_the_path_by_finite_differences():
    """``object_wrenches``: at rest the weight; in motion ``m a`` and ``I alpha + w x I w``
    with the acceleration and angular acceleration from central differences of the poses."""
    box, _, trajectory, _ = _youbots(hold=0.5)
    np.testing.assert_allclose(object_wrenches(box, trajectory, [0.2])[0],
                               [0, 0, box.mass * 9.81, 0, 0, 0], atol=1e-12)  # fmt: skip
    h = 1e-4
    for t in (1.3, 4.0, 9.7):
        poses = [trajectory.pose(t + k * h) for k in (-1, 0, 1)]
        a = (poses[2].translation - 2 * poses[1].translation + poses[0].translation) / h**2
        w_m = pin.log3(poses[1].rotation @ poses[0].rotation.T) / h
        w_p = pin.log3(poses[2].rotation @ poses[1].rotation.T) / h
        omega, alpha = 0.5 * (w_m + w_p), (w_p - w_m) / h
        R = poses[1].rotation
        I_w = R @ box.inertia_body @ R.T
        expected = np.r_[R.T @ (box.mass * (a + np.array([0, 0, 9.81]))),
                         R.T @ (I_w @ alpha + np.cross(omega, I_w @ omega))]  # fmt: skip
        np.testing.assert_allclose(object_wrenches(box, trajectory, [t])[0], expected,
                                   rtol=1e-4, atol=1e-6)  # fmt: skip


@given(seed=seeds, n=st.integers(2, 4))
def test_the_disagreement_bound_is_the_worst_corner(seed, n):
    """Brute force over the corners of each follower's error box: the largest deviation
    ``(1 + c_i) M_o sum_j w_j K (x_dj - x_di)`` of each hand, moved to its grasp point, reaches
    the bound and never passes it."""
    from coopctrl import RigidObject, impedance_weights

    rng = np.random.default_rng(seed)
    box = RigidObject(rng.uniform(0.1, 2.0), rng.uniform(0.001, 0.05, 3))
    grasps = [pin.SE3(np.eye(3), rng.uniform(-0.3, 0.3, 3)) for _ in range(n)]
    c = rng.dirichlet(np.ones(n)) * 0.98 + 0.02 / n
    K, rho = rng.uniform(10, 500, 6), rng.uniform(0.001, 0.05, 6)
    bound = disagreement_bound(box, grasps, c, K, rho)
    w = impedance_weights(c)
    M = box.inertia_world(np.eye(3))
    worst = np.zeros((n, 6))
    for _ in range(300):  # each follower's error at a random corner of its box
        errors = [np.zeros(6)] + [rng.choice((-1, 1), 6) * rho for _ in range(n - 1)]
        for i, g in enumerate(grasps):
            dev = (1 + c[i]) * M @ sum(w[j] * K * (errors[j] - errors[i]) for j in range(n))
            at_grasp = np.r_[dev[:3], dev[3:] - np.cross(g.translation, dev[:3])]
            worst[i] = np.maximum(worst[i], np.abs(at_grasp))
    assert np.all(worst <= bound * (1 + 1e-12))
    # the force part is reached at a corner (every follower's sign against the hand's own)
    assert np.all(worst[:, :3] >= 0.5 * bound[:, :3])


def test_bad_arguments_name_what_is_allowed():
    box, grasps, trajectory, spread = _youbots()
    pads = FrictionPads()
    for kwargs, key in (({"margin": 1.0}, "margin"), ({"samples": 1}, "samples"),
                        ({"spread": -spread}, "spread"), ({"spread": spread[:1]}, "spread"),
                        ({"duration": -1.0}, "duration")):  # fmt: skip
        with pytest.raises(ConfigurationError, match=rf"^{key}"):
            friction_setpoint(box, grasps, trajectory, [0.5, 0.5], pads, **kwargs)
    with pytest.raises(ConfigurationError, match=r"^pads"):
        friction_setpoint(box, grasps, trajectory, [0.5, 0.5], "pads")
    with pytest.raises(ConfigurationError, match=r"^shares"):
        friction_setpoint(box, grasps, trajectory, [0.2, 0.3, 0.5], pads)
    with pytest.raises(ConfigurationError, match=r"^mu"):
        FrictionPads(mu=0.0)
    for grip in (-1.0, float("nan"), "strong"):
        with pytest.raises(ConfigurationError, match=r"^grip"):
            FrictionPads(grip=grip)
    with pytest.raises(ConfigurationError, match="centroid"):
        pad_normals([pin.SE3.Identity(), pin.SE3.Identity()])


def test_a_cone_too_narrow_to_resolve_is_refused_not_a_zero_setpoint(tmp_path):
    """mu = 1e-12: the facet search found no face and the QP returned a zero setpoint (grip 0 N)
    as a solution; the cone, the pads and the command now refuse it, naming the bound."""
    import subprocess
    import sys

    from coopctrl import ContactWrenchCone, FrictionPads
    from coopctrl.friction import MIN_FRICTION

    for mu in (1e-12, 0.5 * MIN_FRICTION):
        with pytest.raises(ConfigurationError, match="mu must be >= 1e-06"):
            ContactWrenchCone(np.array([1.0, 0.0, 0.0]), mu, 0.02)
        with pytest.raises(ConfigurationError, match="mu must be >= 1e-06"):
            FrictionPads(mu=mu)
    assert ContactWrenchCone(np.array([1.0, 0.0, 0.0]), MIN_FRICTION, 0.02).faces.shape[0] >= 6
    command = [sys.executable, "-m", "coopctrl.cli", "grasp-friction", "--out",
               str(tmp_path / "out"), "--mu", "1e-12"]  # fmt: skip
    run = subprocess.run(command, capture_output=True, text=True, timeout=120)
    assert run.returncode == 2 and run.stderr.count("\n") == 1 and "--mu" in run.stderr
    assert not (tmp_path / "out").exists()
