"""Two youBots carry a box: the README's API example, runnable (and run by the tests)."""

import numpy as np
import pinocchio as pin

import coopctrl as cc
from coopctrl.sim import ClosedChainPlant, run_closed_chain

box = cc.RigidObject.box(0.8, (0.3, 0.15, 0.1))  # 0.8 kg, 30 x 15 x 10 cm
down = pin.exp3(np.array([0.0, np.pi - 0.4, 0.0]))  # gripper tilted 0.4 rad towards the box
grasps = [  # each grasp frame in the box frame: top edges, robots facing each other
    pin.SE3(down, np.array([-0.12, 0.0, 0.05])),
    pin.SE3(pin.exp3(np.array([0.0, 0.0, np.pi])) @ down, np.array([0.12, 0.0, 0.05])),
]
team = cc.TeamConstants(box, grasps, D=20.0, K=100.0, c=[0.5, 0.5])  # agreed offline
start = pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.12]))
goal = pin.SE3(pin.exp3(np.array([0.0, 0.0, 0.4])), np.array([1.0, 0.3, 0.12]))
path = cc.MinimumJerkSE3([start, goal], durations=[6.0], start_time=2.0)
rho = cc.ExponentialPerformance(rho0=0.5, rho_inf=[0.01] * 3 + [0.02] * 3, s=1.0)

leader = cc.LeaderController(
    cc.load_robot("youbot", "l/"), team, 0, path, cc.ObjectFollowingPosture()
)
follower = cc.FollowerController(  # knows no trajectory: it estimates one
    cc.load_robot("youbot", "f/"), team, 1,
    cc.PrescribedPerformanceEstimator(rho, k=2.0, c=0.5), cc.ObjectFollowingPosture(),
)  # fmt: skip

plant = ClosedChainPlant(
    [cc.load_robot("youbot", "l/"), cc.load_robot("youbot", "f/")], box, grasps
)
arm = [0.0, 0.45, 1.25, 1.04, 0.0]  # a posture that reaches the grasp; IK finishes the job
plant.initial_state(start, [[-0.6, 0.0, 0.0, *arm], [0.6, 0.0, np.pi, *arm]])
log = run_closed_chain(plant, [leader, follower], duration=10.0)

xi = np.nanmax(np.abs(log.xi))
print(f"box at {log.p_o[-1].round(4)} (goal {goal.translation}), max |e/rho| = {xi:.3f}")
print(f"largest grasp error {log.constraint_error.max():.1e} m")
