"""Your own 1 kHz loop: two youBots carry a box with nothing but ``controller.step(...)``.

No coopctrl runner: the loop below is what a robot driver or another simulator does. Each
controller reads its own robot's joints and wrist sensor, one sample late as on hardware (the
wrench of the previous plant step), and returns torques. Its wrench filter, clock and sensor
guards are its own: it designs the filter from its model at the first step. Run by the tests.
"""

import numpy as np

import coopctrl as cc
from coopctrl.scenarios.youbots3d import Youbots3DConfig, scenario_geometry
from coopctrl.sim import ClosedChainPlant, WristSensor

cfg = Youbots3DConfig()  # the youbots-3d scenario's box, grasps and trajectory
box, grasps, q_guesses, path = scenario_geometry(cfg)
team = cc.TeamConstants(
    box, grasps, D=[20.0] * 3 + [40.0] * 3, K=[100.0] * 3 + [400.0] * 3, c=[0.5, 0.5]
)
rho = cc.ExponentialPerformance(rho0=0.5, rho_inf=[0.01] * 3 + [0.02] * 3, s=1.0)
leader = cc.LeaderController(
    cc.load_robot("youbot", "l/"), team, 0, path, cc.ObjectFollowingPosture()
)
follower = cc.FollowerController(
    cc.load_robot("youbot", "f/"), team, 1,
    cc.PrescribedPerformanceEstimator(rho, k=2.0, c=0.5), cc.ObjectFollowingPosture(),
)  # fmt: skip

# the "robots": a simulated closed chain, its own copies of the models, noisy wrist sensors
plant = ClosedChainPlant([cc.load_robot("youbot", p) for p in ("l/", "f/")], box, grasps)
plant.initial_state(path.pose(0.0), q_guesses)  # at rest, the box held
sensors = [WristSensor(noise_std=[0.05] * 3 + [0.005] * 3, seed=i) for i in range(2)]

dt, worst = plant.dt, 0.0
wrenches = plant.last_wrenches  # what the wrist sensors read before the first step
for k in range(round(20.0 / dt) + 1):
    t = k * dt
    torques = [
        ctrl.step(t, *plant.robot_state(i), sensors[i].read(wrenches[i]))
        for i, ctrl in enumerate((leader, follower))
    ]
    wrenches = plant.step(torques)  # read at the next step: one sample late
    if t >= 15.0:  # after the motion: the tracking error of the object
        error = plant.object_pose().translation - path.pose(t + dt).translation
        worst = max(worst, float(np.linalg.norm(error)))

bound = (1 + 0.5) / 3 * 0.01  # Corollary 2: (c_f + 1)/3 rho_inf
print(f"leader filter {leader.wrench_filter}, follower filter {follower.wrench_filter}")
print(f"tracking error after the motion {worst * 1e3:.2f} mm (bound {bound * 1e3:.1f} mm)")
print(f"faults: leader {leader.faults}, follower {follower.faults}")
assert worst < bound and not (leader.faults.safe_mode or follower.faults.safe_mode)
