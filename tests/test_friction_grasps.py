"""MuJoCo's frictional grasps (``MujocoPlant(grasp="contact")``) and the grasp-friction study,
on the loop that runs: the exact controllers at 1 kHz, sampled and filtered readings."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from collections import Counter

import numpy as np
import pytest

from coopctrl import ConfigurationError
from coopctrl.friction import FrictionPads, pad_axes
from coopctrl.scenarios.grasp_friction import design_friction_setpoint
from coopctrl.scenarios.youbots3d import Youbots3DConfig, build, run_one
from coopctrl.sim.runner import run_closed_chain

mujoco = pytest.importorskip("mujoco")

#: A short path: a still hold, then a small motion.
SHORT = {"duration": 2.0, "hold": 1.0, "segment": 1.5, "travel_x": 0.2, "travel_y": 0.05,
         "turn": 0.1, "lift": 0.01, "box_mass": 0.15}  # fmt: skip


def _with_setpoint(cfg: Youbots3DConfig, mu: float) -> Youbots3DConfig:
    sp = design_friction_setpoint(cfg, FrictionPads(mu=mu))
    return dataclasses.replace(cfg, internal_wrench=tuple(sp.internal_wrench))


def _pad_contacts(plant):
    """``(hand, contact, sign)`` of every contact on a pad: ``sign`` turns the force MuJoCo
    reports (geom1 on geom2) into the force on the pad."""
    m, d = plant.model, plant.data
    hands = {m.site(s).name: i for i, s in enumerate(plant._grasp_sites)}
    for c in range(d.ncon):
        con = d.contact[c]
        for geom, sign in ((con.geom1, -1.0), (con.geom2, 1.0)):
            prefix, _, part = m.geom(geom).name.rpartition("_")
            if part.startswith(("pad", "finger")):
                yield hands[prefix], c, sign


def _contact_wrench_on_hands(plant) -> np.ndarray:
    """``F_i`` (N, 6) summed from MuJoCo's contacts (``mj_contactForce``): the force the tab
    exerts on each pad point, world axes, torque about the grasp point."""
    d = plant.data
    out = np.zeros((plant.n_robots, 6))
    f = np.zeros(6)
    for i, c, sign in _pad_contacts(plant):
        mujoco.mj_contactForce(plant.model, d, c, f)
        force = sign * d.contact[c].frame.reshape(3, 3).T @ f[:3]  # rows: normal, tangents
        arm = d.contact[c].pos - d.site_xpos[plant._grasp_sites[i]]
        out[i] += np.r_[force, np.cross(arm, force)]
    return out


def test_the_wrist_readings_are_the_pads_contact_forces_at_four_corners():
    """The still hold under the exact controllers with the friction QP's setpoint: every pad
    touches at its four corners; the wrist F/T readings equal the contact forces summed from
    ``mj_contactForce`` (an independent path), and their normal parts are the squeeze."""
    cfg = _with_setpoint(Youbots3DConfig(**SHORT), 0.6)
    pads = FrictionPads(mu=0.6)
    setup = build(cfg, "exact", plant="mujoco", grasp="contact", pads=pads)
    plant = setup.plant
    run_closed_chain(plant, setup.controllers, 0.3, setup.sensors, delays=[1, 1])
    F = plant.last_wrenches
    np.testing.assert_allclose(F, _contact_wrench_on_hands(plant), atol=1e-8)
    R = plant.object_pose().rotation
    corners = {i: [] for i in range(plant.n_robots)}
    for i, c, _ in _pad_contacts(plant):
        _, t1, t2 = (R @ pad_axes(plant._normals_object[i])).T
        arm = plant.data.contact[c].pos - plant.data.site_xpos[plant._grasp_sites[i]]
        corners[i].append(tuple(np.round([arm @ t1, arm @ t2], 4) / pads.half_size))
    for i in corners:
        assert sorted(corners[i]) == [(-1, -1), (-1, 1), (1, -1), (1, 1)], corners[i]
        u = R @ plant._normals_object[i]
        squeeze = np.asarray(cfg.internal_wrench)[6 * i : 6 * i + 3] @ plant._normals_object[i]
        np.testing.assert_allclose(F[i, :3] @ u, squeeze, rtol=0.02)  # pushed outwards


def test_the_friction_setpoint_holds_and_carries_the_box_without_slip():
    """The exact controllers on the contact plant: the box held still then moved; the pads
    settle by about 0.1 mm in the first 20 ms as they compress (they start untouched), then
    slip by less than 0.02 mm more; the same run with no internal force drops it at once."""
    cfg = Youbots3DConfig(**SHORT)
    slips, times = [], []

    def watch(plant, t, q):
        slips.append(plant.slips().max(axis=0))
        times.append(t)

    run = run_one(_with_setpoint(cfg, 0.6), "exact", plant="mujoco", observer=watch,
                  grasp="contact", pads=FrictionPads(mu=0.6))  # fmt: skip
    slips, times = np.array(slips), np.array(times)
    assert slips[:, 0].max() < 2e-4 and slips[:, 1].max() < 5e-3, slips.max(axis=0)
    settled = slips[np.searchsorted(times, 0.1), 0]
    assert slips[:, 0].max() - settled < 2e-5, (settled, slips[:, 0].max())
    assert np.linalg.norm(run.tracking_errors()[:, :3], axis=1).max() < 0.02
    with pytest.raises(Exception, match=r"grasps broke at t = 0\.0"):
        run_one(cfg, "exact", plant="mujoco", grasp="contact", pads=FrictionPads(mu=0.6))


def test_a_gripper_closes_with_its_grip_and_its_wrist_reads_both_pads():
    """Grippers (``FrictionPads(grip=...)``) under the exact controllers, held still with the
    QP's setpoint: each hand's two pads touch the tab at four corners each; at the start the
    fingers press with the grip asked for (the calibrated closing); during the hold the two
    pads' normal forces still sum to twice the grip (what the QP's rows assume) and differ by
    the push along ``u`` the wrist reads; the wrist readings equal the contact forces summed
    from ``mj_contactForce``; the box does not slip."""
    cfg = Youbots3DConfig(**SHORT)
    sp = design_friction_setpoint(cfg, FrictionPads(mu=0.4, grip=10.0))
    pads = FrictionPads(mu=0.4, grip=sp.grip)
    run_cfg = dataclasses.replace(cfg, internal_wrench=tuple(sp.internal_wrench))
    setup = build(run_cfg, "exact", plant="mujoco", grasp="contact", pads=pads)
    plant = setup.plant
    np.testing.assert_allclose(plant.pad_normal_forces().mean(axis=1), sp.grip, rtol=1e-6)
    run_closed_chain(plant, setup.controllers, 0.3, setup.sensors, delays=[1, 1])
    F = plant.last_wrenches
    np.testing.assert_allclose(F, _contact_wrench_on_hands(plant), atol=1e-8)
    touching = Counter(i for i, _, _ in _pad_contacts(plant))  # one contact per sphere
    assert touching == {0: 8, 1: 8}
    normal = plant.pad_normal_forces()
    R = plant.object_pose().rotation
    for i in range(plant.n_robots):
        np.testing.assert_allclose(normal[i].sum(), 2 * sp.grip, rtol=0.05)
        u = R @ plant._normals_object[i]
        # F is the object on the hand: the hand's push on the object along u is -F . u
        np.testing.assert_allclose(normal[i, 1] - normal[i, 0], -F[i, :3] @ u, atol=1e-4)
    assert plant.slips()[:, 0].max() < 2e-4


def test_slips_are_zero_on_welds_and_the_contact_options_are_checked():
    cfg = Youbots3DConfig(**SHORT)
    setup = build(cfg, "exact", plant="mujoco")
    run_closed_chain(setup.plant, setup.controllers, 0.05, setup.sensors, delays=[1, 1])
    assert setup.plant.slips().max() < 1e-6
    with pytest.raises(ConfigurationError, match="grasp must be one of weld, contact"):
        build(cfg, "exact", plant="mujoco", grasp="glue")
    with pytest.raises(ConfigurationError, match="pads must be FrictionPads"):
        build(cfg, "exact", plant="mujoco", grasp="contact", pads=0.6)
    # issue 36: the study's claims hold only on the contact settings the plant ships; a model
    # changed after its build is refused when the team is placed
    import mujoco

    setup = build(cfg, "exact", plant="mujoco", grasp="contact", pads=FrictionPads(mu=0.6))
    q = [setup.plant.robot_state(i)[0] for i in range(2)]
    pose = setup.plant.object_pose()
    for name, value in (("cone", int(mujoco.mjtCone.mjCONE_PYRAMIDAL)), ("impratio", 1.0),
                        ("noslip_iterations", 0)):  # fmt: skip
        shipped = getattr(setup.plant.model.opt, name)
        setattr(setup.plant.model.opt, name, value)
        with pytest.raises(ConfigurationError, match=f"model.opt.{name} = .*validated"):
            setup.plant.set_configuration(q, pose)
        setattr(setup.plant.model.opt, name, shipped)
    setup.plant.set_configuration(q, pose)


def test_the_study_runs_from_the_cli_and_meets_its_bars(tmp_path):
    """``coopctrl grasp-friction`` (grippers) on a short path at the grid's ends: where the QP
    has a setpoint the box is carried with under 1 mm of slip and a tracking error within 2 x
    the weld's; without a setpoint it drops at the lowest mu; the set is written whole."""
    config = tmp_path / "short.toml"
    config.write_text("duration = 5.0\nhold = 1.0\nsegment = 2.0\ntravel_x = 0.3\n"
                      "travel_y = 0.05\nturn = 0.2\nlift = 0.02\n")  # fmt: skip
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "coopctrl.cli", "grasp-friction", "--mu", "0.1", "1.0",
         "--config", str(config), "--out", str(out), "--quiet"],
        capture_output=True, text=True, check=False, timeout=600,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in out.iterdir()) == [
        "grasp_friction.md", "grasp_friction.png", "metrics.json"]  # fmt: skip
    metrics = json.loads((out / "metrics.json").read_text())
    rows, weld = metrics["runs"], metrics["weld"]
    assert [(r["mu"], r["setpoint"]) for r in rows] == [
        (mu, s) for mu in (0.1, 1.0) for s in ("none", "rule of thumb", "friction QP")]  # fmt: skip
    for r in rows:
        assert {"mu", "setpoint", "grip_N", "squeeze_N", "slip_max_m", "held",
                "tracking_error_max_position_m", "estimation_error_max_position_m",
                "peak_effort_ratio"} <= set(r)  # fmt: skip
    assert metrics["config"]["box_mass"] == 0.15  # the study's own default
    assert metrics["hands"] == "gripper"
    none_low = rows[0]
    assert none_low["grip_N"] == 0.0
    assert not none_low["held"] and none_low["broke_at_s"] < 0.2
    qp = [r for r in rows if r["setpoint"] == "friction QP"]
    for r in qp:
        assert 0 < r["grip_N"] <= 10.0
        assert r["held"] and r["slip_max_m"] < 1e-3, r
        assert r["tracking_error_max_position_m"] < 2 * weld["tracking_error_max_position_m"]
    assert weld["held"] and weld["slip_max_m"] < 1e-6


@pytest.mark.parametrize(
    ("args", "key"),
    [(["--mu", "0"], "--mu"), (["--margin", "1"], "--margin"),
     (["--pad-half-size", "0.5"], "--pad-half-size"), (["--hands", "glue"], "--hands")],
)  # fmt: skip
def test_bad_study_arguments_exit_2_with_one_line(tmp_path, args, key):
    out = tmp_path / "out"
    command = [sys.executable, "-m", "coopctrl.cli", "grasp-friction", "--out", str(out), *args]
    proc = subprocess.run(command, capture_output=True, text=True, check=False)
    assert proc.returncode == 2 and key in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and not out.exists()


def test_the_study_refuses_steps_it_was_not_validated_at(tmp_path):
    """Issue 36: at a 0.5 ms step the simple pads dropped the box; the study was measured at 1-2
    ms and refuses other steps before anything runs."""
    config = tmp_path / "c.toml"
    for dt in ("0.0005", "0.004"):
        config.write_text(f"dt = {dt}\n")
        proc = subprocess.run([sys.executable, "-m", "coopctrl.cli", "grasp-friction", "--out",
                               str(tmp_path / "o"), "--config", str(config)],
                              capture_output=True, text=True, check=False)  # fmt: skip
        assert proc.returncode == 2, proc.stderr
        assert "dt: the friction study is validated at steps of 1 to 2 ms" in proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1 and not (tmp_path / "o").exists()


def test_the_study_sets_the_setpoint_itself(tmp_path):
    config = tmp_path / "c.toml"
    config.write_text("squeeze = 2.0\n")
    proc = subprocess.run([sys.executable, "-m", "coopctrl.cli", "grasp-friction", "--out",
                           str(tmp_path / "o"), "--config", str(config)],
                          capture_output=True, text=True, check=False)  # fmt: skip
    assert proc.returncode == 2 and "error: squeeze, internal_wrench" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
