"""Heterogeneous robots and teams of N (beyond the paper): the N-robot algebra on the ideal
plant, load sharing and bounds in the closed chain, and the commands."""

from __future__ import annotations

import json

import numpy as np
import pinocchio as pin
import pytest

from coopctrl import (
    ConfigurationError,
    ExponentialPerformance,
    FollowerController,
    LeaderController,
    PrescribedPerformanceEstimator,
    RigidObject,
    SE3Sinusoid,
    TeamConstants,
    free_flying_hand,
)
from coopctrl.cli import main
from coopctrl.scenarios.teams import TeamConfig, _run, run_heterogeneous, run_team, team_kinds
from coopctrl.sim.ideal import IdealPlant
from coopctrl.sim.runner import force_loop_matrix


@pytest.mark.parametrize("n", [3, 4, 5, 6])
def test_ideal_plant_weighted_mean_for_n_robots(n):
    """x_o -> sum_i w_i x_di, w_i = (1 + c_i)/(N + 1), for N = 3..6 (ideal plant)."""
    rng = np.random.default_rng(n)
    c = rng.uniform(0.5, 1.5, n)
    c /= c.sum()
    box = RigidObject.box(1.5, (0.5, 0.5, 0.1))
    grasps = [
        pin.SE3(pin.exp3(np.array([0.0, 0.0, 2 * np.pi * i / n])), 0.2 * np.array(
            [np.cos(2 * np.pi * i / n), np.sin(2 * np.pi * i / n), 0.0]))
        for i in range(n)
    ]  # fmt: skip
    team = TeamConstants(box, grasps, D=20.0, K=100.0, c=c)
    pose0 = pin.SE3(np.eye(3), np.array([0.0, 0.0, 1.0]))
    traj = SE3Sinusoid(pose0, (0.2, 0.1, 0.05), (1.0, 1.3, 0.7), (0.1, 0.1, 0.2), (0.6, 0.9, 0.5))
    perf = ExponentialPerformance(0.5, [0.01] * 3 + [0.02] * 3, 1.0)

    def hands(prefix):
        return [free_flying_hand(2.0 + i, [0.01, 0.012, 0.014], f"{prefix}{i}/") for i in range(n)]

    h = hands("c")
    ideal = {"sensing": "instantaneous"}
    ctrls = [LeaderController(h[0], team, 0, traj, **ideal)] + [
        FollowerController(
            h[i], team, i, PrescribedPerformanceEstimator(perf, 2.0, c[i], n), **ideal
        )
        for i in range(1, n)
    ]
    r = IdealPlant(box, hands("p"), grasps).simulate(ctrls, 3.0, 1e-3, pose0)
    w = (1 + c) / (n + 1)
    mean_error = np.einsum("i,kij->kj", w, r.errors)
    assert np.max(np.abs(mean_error[1500:])) < 2e-3
    for f in ctrls[1:]:
        assert np.max(np.abs(f.normalized_error())) < 1.0


@pytest.mark.parametrize(("n", "sensing"), [(3, "sampled"), (4, "sampled"), (4, "ideal")])
def test_closed_chain_team_bounds_and_load_split(n, sensing):
    cfg = TeamConfig(
        duration=4.0, hold=1.0, segment=2.5, travel_x=0.3, travel_y=0.1, sensing=sensing
    )
    run = _run(team_kinds(n), cfg)
    m = run.metrics
    assert len(m["followers"]) == n - 1
    for f in m["followers"]:
        assert f["max_abs_xi"] < 1.0
    assert np.allclose(m["load_share_measured"], run.c, atol=1e-6)  # (16) at the still hold
    assert m["constraint_error_max"] < 1e-4
    assert m["peak_effort_ratio"] < 1.0


def test_heterogeneous_load_split_follows_payloads():
    cfg = TeamConfig(
        duration=3.0,
        hold=1.0,
        segment=1.5,
        box_mass=1.0,
        box_size=0.5,
        lift=0.02,
        sensing="sampled",
    )
    run = run_heterogeneous(cfg)
    assert run.kinds == ("panda", "youbot")
    assert run.c[0] == pytest.approx(3.0 / 3.5) and run.c[1] == pytest.approx(0.5 / 3.5)
    assert np.allclose(run.load_shares_measured(), run.c, atol=1e-6)
    assert run.metrics["followers"][0]["max_abs_xi"] < 1.0


def test_team_commands(tmp_path):
    out = tmp_path / "team"
    assert main(["team", "--robots", "3", "--out", str(out), "--duration", "0.5", "--quiet"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    for key in ("followers", "tracking_error_final_position", "load_share_measured", "c",
                "realtime_factor"):  # fmt: skip
        assert key in metrics
    assert {"name", "robot", "c", "max_abs_xi", "estimation_error_final_position"} <= set(
        metrics["followers"][0]
    )
    assert (out / "animation.html").exists() and (out / "load_sharing.png").exists()
    assert main(["team", "--robots", "9", "--out", str(tmp_path / "bad"), "--quiet"]) == 2
    assert not (tmp_path / "bad").exists()
    with pytest.raises(ConfigurationError, match="robots"):
        run_team(1)


def test_shared_inertias_give_each_robot_the_plants_force_loop():
    """With the team's nominal task-space inertias shared offline, every robot's estimate of the
    sampled force loop equals the plant's (finite differences of the constraint dynamics)."""
    from coopctrl.scenarios.teams import build_team

    plant, ctrls, _, _ = build_team(team_kinds(3), TeamConfig())
    for i, c in enumerate(ctrls):
        c.prepare(0.0, *plant.robot_state(i))
    _, K = force_loop_matrix(plant, ctrls)
    for c in ctrls:
        assert np.allclose(c.estimated_loop_matrix(), K, atol=1e-6 * np.abs(K).max())


@pytest.mark.parametrize("n", [2, 3, 4, 5, 6])
def test_ring_bases_stand_on_the_ring_apart_facing_the_box(n):
    """Each arm's base stands at its ring angle facing the box's centre, its joints 0.2 rad or
    more from their limits, and no two bases closer than the sum of their footprints'
    circumradii (0.7 x 0.5 m boxes: 0.86 m), so no two overlap (the inverse kinematics left
    free had a team of four 0.42 m apart)."""
    from coopctrl.robots import ARM_BASE
    from coopctrl.scenarios.teams import team_setup

    plant, believed, _team, _trajectory = team_setup(team_kinds(n), TeamConfig())
    centres = []
    for i, robot in enumerate(believed):
        q = plant.robot_state(i)[0]
        theta = np.pi + 2 * np.pi * i / n
        outward = np.array([np.cos(theta), np.sin(theta)])
        assert q[:2] / np.linalg.norm(q[:2]) == pytest.approx(outward, abs=1e-9)  # its angle
        assert np.array([np.cos(q[2]), np.sin(q[2])]) == pytest.approx(-outward, abs=1e-9)
        lo, hi = robot.model.lowerPositionLimit, robot.model.upperPositionLimit
        for joint in robot.model.joints[1:]:
            j = joint.idx_q
            if joint.nq == 1 and j >= 3 and np.isfinite(hi[j]):
                assert lo[j] + 0.2 <= q[j] <= hi[j] - 0.2
        centres.append(q[:2])
    circumradius = 0.5 * np.hypot(*ARM_BASE.size[:2])
    gaps = [np.linalg.norm(a - b) for i, a in enumerate(centres) for b in centres[:i]]
    assert min(gaps) > 2 * circumradius
