"""The MuJoCo plant against Pinocchio and against itself: the models, the wrenches three ways, a
static hold, the grasp drift, the compliance's stiffness, and the scenarios on both engines."""

from __future__ import annotations

import sys

import numpy as np
import pinocchio as pin
import pytest

import coopctrl as cc
from coopctrl import ConfigurationError
from coopctrl.object import GRAVITY

mujoco = pytest.importorskip("mujoco")

from _own_robots import OWN_ROBOTS  # noqa: E402

from coopctrl.scenarios.crosscheck import COMPARED, run_crosscheck  # noqa: E402
from coopctrl.scenarios.teams import TeamConfig, run_heterogeneous  # noqa: E402
from coopctrl.scenarios.youbots3d import Youbots3DConfig, build, run_one  # noqa: E402
from coopctrl.sim.mujoco_plant import GraspCompliance, MujocoPlant, robot_spec  # noqa: E402
from coopctrl.sim.runner import run_closed_chain  # noqa: E402

HOLD = Youbots3DConfig(duration=0.5, hold=100.0)
MOVING = Youbots3DConfig(duration=6.0, hold=1.0, segment=2.5, travel_x=0.6, travel_y=0.2)


@pytest.mark.parametrize("name", [*cc.ROBOT_NAMES, *OWN_ROBOTS])
def test_model_agrees_with_pinocchio_for_every_robot(name):
    """mj_fullM, the bias forces and the grasp-site Jacobian against MobileManipulator.update at
    random states, nominal and perturbed masses (continuous joints mapped (cos, sin) <-> angle),
    for the shipped robots and two of robot_from_urdf (a tilted fixed base, a holonomic one)."""
    rng = np.random.default_rng(7)
    nominal = OWN_ROBOTS[name]("r/") if name in OWN_ROBOTS else cc.load_robot(name, "r/")
    for robot in (nominal, cc.sim.perturbed(nominal, 0.2, rng)):
        spec = mujoco.MjSpec()
        spec.option.gravity = list(GRAVITY)
        spec.option.disableflags = int(mujoco.mjtDisableBit.mjDSBL_LIMIT)
        layout = robot_spec(mujoco, spec, robot)
        m = spec.compile()
        d = mujoco.MjData(m)
        site = m.site(layout["site"]).id
        pin.seed(0)  # randomConfiguration draws from Pinocchio's own generator
        for _ in range(5):
            q = pin.randomConfiguration(robot.model)
            q[:2] = rng.uniform(-2, 2, 2)
            v = rng.normal(size=robot.nv)
            k = 0
            for joint, kind in layout["joints"]:
                adr = m.jnt_qposadr[m.joint(joint).id]
                d.qpos[adr] = q[k] if kind == "scalar" else np.arctan2(q[k + 1], q[k])
                k += 1 if kind == "scalar" else 2
            d.qvel[:] = v
            mujoco.mj_forward(m, d)
            M = np.zeros((m.nv, m.nv))
            mujoco.mj_fullM(m, d, M)
            jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
            mujoco.mj_jacSite(m, d, jp, jr, site)
            terms = robot.update(q, v)
            assert np.abs(M - terms.M).max() < 1e-9
            assert np.abs(d.qfrc_bias - terms.h).max() < 1e-9
            assert np.abs(np.vstack([jp, jr]) - terms.J).max() < 1e-9
            assert np.allclose(d.site_xpos[site], terms.translation, atol=1e-12)


def _inertia_in_body_axes(m, b) -> np.ndarray:
    """A MuJoCo body's inertia about its centre of mass in body axes, ``R diag(I) R^T`` with
    ``R`` from ``body_iquat``: what the engine simulates, whatever the axis order it stores."""
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, m.body_iquat[b])
    R = R.reshape(3, 3)
    return R @ np.diag(m.body_inertia[b]) @ R.T


def test_every_body_has_the_pinocchio_mass_com_and_inertia():
    """Every moving body of a compiled plant, each robot link and the object, against the
    Pinocchio models it was written from: mass, centre of mass and the full inertia rebuilt from
    MuJoCo's principal moments and ``body_iquat`` (a swapped Ixx/Izz of the box, left by MuJoCo
    on a diagonal ``fullinertia``, moved every rotation metric by 6-9 %)."""
    rng = np.random.default_rng(3)
    robots = [cc.sim.perturbed(cc.load_robot(name, f"r{i}/"), 0.2, rng)
              for i, name in enumerate(cc.ROBOT_NAMES)]  # fmt: skip
    box = cc.RigidObject.box(0.8, (0.3, 0.15, 0.1))
    grasps = [pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(size=3) * 0.1) for _ in robots]
    plant = MujocoPlant(robots, box, grasps)
    m = plant.model
    checked = 0
    for robot in robots:
        model = robot.model
        for j in range(1, model.njoints):
            b = m.body(f"{model.names[j]}_body").id
            inertia = model.inertias[j]
            if inertia.mass == 0.0:  # the planar base's massless links (MASSLESS in MuJoCo)
                assert m.body_mass[b] < 1e-9
                continue
            assert m.body_mass[b] == pytest.approx(inertia.mass, rel=1e-12)
            assert np.allclose(m.body_ipos[b], inertia.lever, atol=1e-12)
            assert np.allclose(_inertia_in_body_axes(m, b), inertia.inertia, atol=1e-12)
            checked += 1
    b = m.body("object").id
    assert m.body_mass[b] == pytest.approx(box.mass, rel=1e-12)
    assert np.allclose(m.body_ipos[b], 0.0, atol=1e-12)
    assert np.allclose(_inertia_in_body_axes(m, b), box.inertia_body, rtol=1e-9, atol=1e-14)
    assert checked >= 5 * len(robots)


def test_wrenches_three_ways():
    """F_i from the welds' constraint forces equals the wrist F/T sensors' reading and, from the
    robot side, J_i^T F_i is the welds' generalized force on robot i's joints."""
    setup = build(HOLD, "exact", plant="mujoco")
    plant = setup.plant
    rng = np.random.default_rng(3)
    taus = [rng.normal(size=r.nv) for r in plant.robots]
    F = plant.wrenches_for(taus)
    assert np.allclose(plant.sensor_wrenches(), F, atol=1e-9)
    nv = plant.model.nv
    efc_J = plant.data.efc_J.reshape(-1, nv)
    qfrc_weld = efc_J.T @ plant.data.efc_force
    for i, robot in enumerate(plant.robots):
        q, v = plant.robot_state(i)
        terms = robot.update(q, v)
        assert np.allclose(terms.J.T @ F[i], qfrc_weld[plant._v_slices[i]], atol=1e-9)


def test_static_hold_balances_the_weight_and_holds_the_grasps():
    setup = build(HOLD, "exact", plant="mujoco")
    log = run_closed_chain(setup.plant, setup.controllers, HOLD.duration, setup.sensors)
    weight = setup.plant.object.mass * GRAVITY
    assert np.allclose(log.wrench_true[-1, :, :3].sum(axis=0), weight, atol=1e-5)
    assert np.allclose(log.wrench_true[-1, :, :3], 0.5 * weight, atol=1e-3)  # c = 0.5 each
    # still to micrometres per second (the welds' regulariser makes the squeeze between the
    # hands slightly softer than the rigid hold the first readings describe)
    assert np.max(np.abs(log.xd_o)) < 1e-5


def test_grasp_drift_in_motion_and_the_deflection_of_a_soft_weld():
    """The most rigid weld drifts below a micrometre in motion; a soft one deflects at the still
    hold by what its stiffness predicts (F/k_eff, within 1 %)."""
    rigid = run_one(MOVING, "exact", plant="mujoco")
    assert rigid.metrics["constraint_error_max"] < 1e-6
    for weld in (GraspCompliance.mujoco_default(), GraspCompliance(0.01, 0.7, 0.99)):
        _check_deflection(weld)


def _check_deflection(weld):
    setup = build(HOLD, "exact", plant="mujoco", compliance=weld)
    run_closed_chain(setup.plant, setup.controllers, HOLD.duration, setup.sensors)
    plant = setup.plant
    d = plant.data
    for i in range(2):
        rows = slice(6 * i, 6 * i + 3)  # the weld's translational rows
        m_eff = 1.0 / d.efc_diagA[rows][2]  # along z, the weight's direction
        k_eff = weld.stiffness(m_eff)
        deflection = abs(d.site_xpos[plant._grasp_sites[i]][2] - d.site_xpos[
            plant._object_sites[i]][2])  # fmt: skip
        assert deflection == pytest.approx(abs(plant.last_wrenches[i, 2]) / k_eff, rel=0.01)


def test_both_engines_agree_on_the_two_youbots():
    """The cross-check: every metric with a bar agrees within it (exact and deviated runs)."""
    check = run_crosscheck(MOVING)
    rows = check.rows()
    assert {r["metric"] for r in rows} == set(COMPARED)
    for r in rows:
        if r["bar"] is not None:
            assert r["within_bar"], r
    diffs = check.differences("exact")
    assert diffs["position"].max() < 5e-4  # the boxes' paths within a tenth of the bound


def test_heterogeneous_team_on_mujoco():
    cfg = TeamConfig(duration=3.0, hold=1.0, segment=1.5, box_mass=1.0, box_size=0.5, lift=0.02)
    run = run_heterogeneous(cfg, plant="mujoco")
    assert run.metrics["plant"] == "mujoco"
    assert np.allclose(run.load_shares_measured(), run.c, atol=1e-4)
    assert run.metrics["followers"][0]["max_abs_xi"] < 1.0


def test_bad_input_and_a_missing_mujoco(monkeypatch, tmp_path, capsys):
    from coopctrl.cli import main
    from coopctrl.sim.engines import make_plant

    with pytest.raises(ConfigurationError, match="plant must be one of pinocchio, mujoco"):
        make_plant("bullet", [], None, [])
    with pytest.raises(ConfigurationError, match="impedance"):
        GraspCompliance(impedance=1.0)
    setup = build(HOLD, "exact")
    with pytest.raises(ConfigurationError, match="compliance"):
        MujocoPlant(setup.plant.robots, setup.plant.object, setup.plant.grasps, compliance=0.1)
    with pytest.raises(SystemExit) as exit_:  # argparse: one line naming the choices
        main(["youbots-3d", "--out", str(tmp_path / "a"), "--plant", "bullet"])
    assert exit_.value.code == 2 and "choose from 'pinocchio', 'mujoco'" in capsys.readouterr().err
    monkeypatch.setitem(sys.modules, "mujoco", None)  # as if the extra were not installed
    capsys.readouterr()
    assert main(["crosscheck", "--out", str(tmp_path / "b"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pip install 'coopctrl[mujoco]'" in err[0]
    assert not (tmp_path / "b").exists()


def test_cli_plant_option_and_metrics(tmp_path):
    import json

    from coopctrl.cli import main

    out = tmp_path / "y"
    assert main(["youbots-3d", "--plant", "mujoco", "--out", str(out), "--duration", "0.3",
                 "--quiet"]) == 0  # fmt: skip
    metrics = json.loads((out / "metrics.json").read_text())
    assert {m["plant"] for m in metrics["runs"].values()} == {"mujoco"}
    assert (out / "animation.html").exists()
