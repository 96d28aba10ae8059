"""Two youBots of the youbots-3d scenario at its start, for the tests of the loop and its
oracle (tests/test_loop.py, tests/test_oracle.py)."""

from __future__ import annotations

import numpy as np

from coopctrl import load_robot
from coopctrl.design import DesignSpec, _follower
from coopctrl.ik import solve_grasp_ik
from coopctrl.scenarios.youbots3d import Youbots3DConfig, scenario_geometry, team_constants


def youbots_at_start(dt: float, delay: int, rho_inf, robots=None):
    """The robots (default the two youBots), the team's constants, their grasp IK at the path's
    first pose, that pose, a spec at ``dt`` and ``delay``, and the follower (``rho_inf``, a
    vanishing gain) prepared there with its wrench filter designed.

    Returns:
        ``(robots, team, q, pose, spec, follower, alpha)``.
    """
    cfg = Youbots3DConfig(dt=dt)
    _box, grasps, guesses, trajectory = scenario_geometry(cfg)
    if robots is None:
        robots = [load_robot("youbot", "leader/"), load_robot("youbot", "follower/")]
    team = team_constants(cfg)
    pose = trajectory.pose(0.0)
    q = [solve_grasp_ik(r, pose * g, x) for r, g, x in zip(robots, grasps, guesses)]
    spec = DesignSpec(dt=dt, tracking_tolerance=0.02, convergence_time=3.0, delay=delay)
    follower = _follower(robots[1], team, 1, np.full(6, 0.5), rho_inf, 1.0, np.full(6, 1e-9),
                         team.c, spec)  # fmt: skip
    follower.prepare(0.0, q[1], np.zeros(robots[1].nv))
    alpha = follower.design_wrench_filter().alpha
    return robots, team, q, pose, spec, follower, alpha
