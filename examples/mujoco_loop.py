"""Your own MuJoCo loop: a plain ``mujoco.MjData``, ``mj_step`` and the project's controllers.

coopctrl builds the MuJoCo model (the two youBots from their description, the box, a weld per
grasp, a force/torque sensor at each wrist); everything after that is plain MuJoCo: read each
robot's joints and its wrist sensor (one step old, as on hardware), call ``controller.step``,
write the torques to ``qfrc_applied``, ``mj_step``. Run by the tests.
"""

import mujoco
import numpy as np

import coopctrl as cc
from coopctrl.scenarios.youbots3d import Youbots3DConfig, scenario_geometry
from coopctrl.sim.mujoco_plant import MujocoPlant

box, grasps, q_guesses, path = scenario_geometry(Youbots3DConfig())
robots = [cc.load_robot("youbot", p) for p in ("l/", "f/")]
built = MujocoPlant(robots, box, grasps)  # only to build the model and the start pose
built.initial_state(path.pose(0.0), q_guesses)
model = built.model
data = mujoco.MjData(model)  # from here on: plain MuJoCo
data.qpos[:] = built.data.qpos
mujoco.mj_forward(model, data)

team = cc.TeamConstants(
    box, grasps, D=[20.0] * 3 + [40.0] * 3, K=[100.0] * 3 + [400.0] * 3, c=[0.5, 0.5]
)
rho = cc.ExponentialPerformance(rho0=0.5, rho_inf=[0.01] * 3 + [0.02] * 3, s=1.0)
controllers = [
    cc.LeaderController(cc.load_robot("youbot", "l/"), team, 0, path, cc.ObjectFollowingPosture()),
    cc.FollowerController(
        cc.load_robot("youbot", "f/"), team, 1,
        cc.PrescribedPerformanceEstimator(rho, k=2.0, c=0.5), cc.ObjectFollowingPosture(),
    ),
]  # fmt: skip


def joints(prefix):
    """qpos and qvel addresses of a robot's joints, in its model's order (all scalar here)."""
    names = [robots[0].model.names[j].split("/", 1)[1] for j in range(1, robots[0].model.njoints)]
    ids = [model.joint(prefix + n).id for n in names]
    return model.jnt_qposadr[ids], model.jnt_dofadr[ids]


def wrist_wrench(site):
    """F_i from the wrist F/T sensor (site axes, what the hand exerts) in world axes."""
    R = data.site_xmat[model.site(site).id].reshape(3, 3)
    force = data.sensor(f"{site}_force").data
    torque = data.sensor(f"{site}_torque").data
    return -np.concatenate([R @ force, R @ torque])


addresses = [joints("l/"), joints("f/")]
sites = ["l/grasp", "f/grasp"]
box_id = model.body("object").id
worst = 0.0
for k in range(round(20.0 / model.opt.timestep) + 1):
    t = k * model.opt.timestep
    wrenches = [wrist_wrench(s) for s in sites]  # computed by the last mj_step: one step old
    if k == 0:
        wrenches = list(built.hold_wrenches())  # before the first step: the still hold
    for ctrl, (qadr, vadr), F in zip(controllers, addresses, wrenches):
        tau = ctrl.step(t, data.qpos[qadr].copy(), data.qvel[vadr].copy(), F)
        data.qfrc_applied[vadr] = tau
    mujoco.mj_step(model, data)
    if t >= 15.0:  # after the motion: the tracking error of the box
        error = data.xpos[box_id] - path.pose(t).translation
        worst = max(worst, float(np.linalg.norm(error)))

bound = (1 + 0.5) / 3 * 0.01  # Corollary 2: (c_f + 1)/3 rho_inf
print(f"MuJoCo {mujoco.__version__}: tracking error after the motion {worst * 1e3:.2f} mm"
      f" (bound {bound * 1e3:.1f} mm)")  # fmt: skip
print(f"faults: {[c.faults.replaced for c in controllers]} readings replaced")
assert worst < bound and not any(c.faults.safe_mode for c in controllers)
