"""Team files (``coopctrl simulate --team``): the two example teams on both engines, and bad
files refused in one line naming the robot and the key."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from coopctrl.cli import main
from coopctrl.errors import ConfigurationError
from coopctrl.scenarios.team_file import TEAM_FILE_KEYS, describe_team_file, read_team_file

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
TEAMS = ("two_arms_on_a_table.toml", "mixed_team.toml", "three_arms_around_a_box.toml")


@pytest.mark.parametrize("name", TEAMS)
def test_an_example_team_runs_alike_on_both_engines_within_its_bounds(name, tmp_path):
    """Each example team (two fixed xArm 7; an xArm 7 and a panda on its base) on Pinocchio
    and MuJoCo: load shares, peak effort and the follower's peak |e/rho| agree within 1 %, no
    joint is clipped, the follower's error stays inside rho(t) and the box ends on its path
    (Corollary 2's (c_f + 1)/3 rho_inf)."""
    pytest.importorskip("mujoco")
    metrics = {}
    for plant in ("pinocchio", "mujoco"):
        out = tmp_path / plant
        assert main(["simulate", "--team", str(EXAMPLES / name), "--plant", plant,
                     "--out", str(out), "--quiet"]) == 0  # fmt: skip
        metrics[plant] = json.loads((out / "metrics.json").read_text())
        assert {p.name for p in out.iterdir()} >= {
            "metrics.json",
            "errors.png",
            "load_sharing.png",
            "animation.html",
        }
    a, b = metrics["pinocchio"], metrics["mujoco"]
    assert np.allclose(a["load_share_measured"], b["load_share_measured"], rtol=0.01)
    assert a["peak_effort_ratio"] == pytest.approx(b["peak_effort_ratio"], rel=0.01)
    for fa, fb in zip(a["followers"], b["followers"]):
        assert fa["max_abs_xi"] == pytest.approx(fb["max_abs_xi"], rel=0.01)
        assert fa["max_abs_xi"] < 1.0
    team = read_team_file(EXAMPLES / name)
    assert np.allclose(a["load_share_measured"], team.c, atol=1e-3)
    bound = (team.c[1] + 1) / 3 * team.estimator["rho_inf"][0]
    for m in (a, b):
        assert m["saturated_samples"] == 0 and m["joint_limit_samples"] == 0
        assert m["tracking_error_final_position"] < bound
        assert m["constraint_error_max"] < 1e-4
    assert [r["name"] for r in a["robots"]] == [r.name for r in team.robots]


XARM = """
[[robot]]
name = "{name}"
robot = "xarm7"
tool_frame = "link_eef"
base_pose = {{ position = [{x}, 0.0, 0.0], rpy = [0.0, 0.0, {yaw}] }}
q_home = {{ joint2 = 0.3, joint4 = 1.2, joint6 = 0.9 }}
grasp = {{ position = [{gx}, 0.0, 0.0], rpy = [0.0, -1.5707963, {roll}] }}
role = "{role}"
visuals = "none"
"""
HEAD = """
[object]
mass = 1.0
size = [0.3, 0.15, 0.1]
start = { position = [0.0, 0.0, 0.35] }
[path]
waypoints = [{ position = [0.0, 0.1, 0.45], duration = 4.0 }]
"""


def _team(
    left: str = "", right: str = "", head: str = HEAD, roles=("leader", "follower"), replace=()
) -> str:
    """A good two-xArm team file, with ``left``/``right`` lines added to each robot's table and
    each ``(old, new)`` of ``replace`` done once."""
    lf = XARM.format(name="left", x=-0.55, yaw=0.0, gx=-0.15, roll=3.1415927, role=roles[0])
    rt = XARM.format(name="right", x=0.55, yaw=3.14159265, gx=0.15, roll=0.0, role=roles[1])
    text = head + lf + left + rt + right
    for old, new in replace:
        assert old in text, old
        text = text.replace(old, new, 1)
    return text


def test_a_good_team_file_is_read_the_leader_first(tmp_path):
    path = tmp_path / "team.toml"
    path.write_text(_team(roles=("follower", "leader")))
    team = read_team_file(path)
    assert [r.name for r in team.robots] == ["right", "left"]  # the leader first
    assert np.allclose(team.c, [0.5, 0.5]) and team.trajectory.start_time == 1.0
    assert "[[robot]]" in describe_team_file() and "tool_frame" in describe_team_file()
    assert set(TEAM_FILE_KEYS) == {"run", "object", "path", "gains", "estimator", "robot"}


def test_the_estimators_rho0_is_one_number_or_one_per_axis_group(tmp_path):
    """``[estimator] rho0``: a number on every axis (as before) or ``[position, orientation]``
    (what a design writes); the follower's performance bound starts there on each group."""
    path = tmp_path / "team.toml"
    for given, expected in (("0.3", (0.3, 0.3)), ("[0.3, 0.4]", (0.3, 0.4))):
        path.write_text(_team(right=f"\n[estimator]\nrho0 = {given}\n"))
        team = read_team_file(path)
        assert team.estimator["rho0"] == expected
        believed, constants, _ = team.offline_constants()
        follower = team.controller(1, believed[1], constants)
        rho0 = follower.estimator.performance.rho0
        assert np.allclose(rho0, [expected[0]] * 3 + [expected[1]] * 3)


BAD = {
    "an unknown key": (dict(left='tool = "x"\n'), "robot 'left': unknown key 'tool'"),
    "a missing frame": (dict(replace=[("link_eef", "link_hand")]),
                        "robot 'left': tool_frame 'link_hand' is not in xarm7.urdf"),
    "an unknown joint locked": (dict(left='locked_joints = ["joint9"]\n'),
                                "robot 'left': locked_joints: no joint 'joint9'"),
    "an unreachable grasp": (dict(replace=[("[0.55, 0.0, 0.0]", "[2.55, 0.0, 0.0]")]),
                             "robot 'right'.grasp: not reached"),
    "two leaders": (dict(roles=("leader", "leader")), "robot.role: exactly one leader"),
    "shares not summing to one": (dict(left="c = 0.7\n", right="c = 0.4\n"),
                                  "robot.c: the load shares must sum to 1"),
    "one share missing": (dict(left="c = 0.7\n"), "robot 'right'.c: all robots' c or none"),
    "a bad pose": (dict(replace=[("0.0, 0.0, 0.35", "0.0, 0.35")]),
                   "object.start.position: 3 numbers expected"),
    "a fixed base with a start": (dict(left="base_start = [0.0, 0.0, 0.0]\n"),
                                  "robot 'left'.base_start: only a holonomic base has one"),
    "an unknown robot": (dict(replace=[('robot = "xarm7"', 'robot = "xarm9"')]),
                         "robot 'left'.robot: 'xarm9' is not an example-robot-data robot"),
    "an inertia that is a number": (dict(replace=[("size = [0.3, 0.15, 0.1]", "inertia = 3.0")]),
                                    "object.inertia: 3 numbers expected, got 3.0"),
    "a rho0 under an orientation's rho_inf": (
        dict(right="\n[estimator]\nrho0 = [0.3, 0.01]\n"),
        "estimator.rho_inf: below rho0 = [0.3, 0.01] (each group's) expected"),
    "a rho0 of three numbers": (dict(right="\n[estimator]\nrho0 = [0.3, 0.3, 0.3]\n"),
                                "estimator.rho0: 2 numbers expected"),
    "an inertia not positive definite": (
        dict(replace=[("size = [0.3, 0.15, 0.1]", "inertia = [[1, 2, 0], [2, 1, 0], [0, 0, 1]]")]),
        "team.toml: object: inertia must be symmetric positive definite"),
}  # fmt: skip


@pytest.mark.parametrize("case", list(BAD))
def test_a_bad_team_file_exits_2_with_one_line_naming_robot_and_key(case, tmp_path, capsys):
    changes, message = BAD[case]
    path = tmp_path / "team.toml"
    path.write_text(_team(**changes))
    assert main(["simulate", "--team", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert err[0].startswith("coopctrl simulate: error: team.toml: ")
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


HOME = "q_home = { joint2 = 0.3, joint4 = 1.2, joint6 = 0.9 }\n"


def test_wheels_missing_limits_and_overlapping_bases_are_refused(tmp_path, capsys):
    """A URDF robot with wheels, a joint without effort limits, two bases on one spot."""
    urdf = tmp_path / "arm.urdf"
    urdf.write_text("""<robot name="arm"><link name="root"/>
  <link name="upper"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01"
    ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="shoulder" type="revolute"><parent link="root"/><child link="upper"/>
    <axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="0" velocity="2"/></joint></robot>""")
    cases = {
        "wheels": (dict(replace=[('robot = "xarm7"\ntool_frame = "link_eef"',
                                  'robot = "tiago_no_hand"\ntool_frame = "arm_tool_link"'),
                                 (HOME, "")]),
                   "robot 'left': joints 'head_1_joint', 'head_2_joint', 'wheel_left_joint'"),
        "limits": (dict(replace=[('robot = "xarm7"\ntool_frame = "link_eef"',
                                  f'urdf = "{urdf.name}"\ntool_frame = "upper"'), (HOME, "")]),
                   "robot 'left': effort_limits: joint 'shoulder' of arm.urdf has none"),
    }  # fmt: skip
    for case, (changes, message) in cases.items():
        path = tmp_path / f"{case}.toml"
        path.write_text(_team(**changes))
        assert main(["simulate", "--team", str(path), "--out", str(tmp_path / "o")]) == 2, case
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], err
    panda = """
[[robot]]
name = "{name}"
robot = "panda"
base_start = [{x}, 0.0, 3.1415927]
grasp = {{ position = [0.15, {y}, 0.0], rpy = [0.0, 1.5707963, 3.1415927] }}
"""
    head = HEAD.replace("size = [0.3, 0.15, 0.1]", "size = [0.3, 0.5, 0.1]")
    text = _team(head=head).split('[[robot]]\nname = "right"')[0]
    path = tmp_path / "overlap.toml"
    path.write_text(text + panda.format(name="p1", x=0.75, y=0.2) +
                    panda.format(name="p2", x=0.8, y=-0.2))  # fmt: skip
    assert main(["simulate", "--team", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "robot 'p2'.base_start: its base overlaps robot 'p1''s" in err[0], err


def test_the_command_line_says_a_bad_file_in_one_line_and_documents_every_key(tmp_path):
    """As a user runs it: the console script, its exit status and its --help."""
    path = tmp_path / "team.toml"
    path.write_text(_team(left="colour = 1\n"))
    proc = subprocess.run([sys.executable, "-m", "coopctrl.cli", "simulate", "--team", str(path),
                           "--out", str(tmp_path / "o")], capture_output=True, text=True,
                          check=False)  # fmt: skip
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "robot 'left': unknown key 'colour'" in proc.stderr
    helped = subprocess.run([sys.executable, "-m", "coopctrl.cli", "simulate", "--help"],
                            capture_output=True, text=True, check=True).stdout  # fmt: skip
    for table, keys in TEAM_FILE_KEYS.items():
        assert table in helped and all(f"  {key}: " in helped for key in keys)


def test_a_fixed_arm_holds_its_posture_in_the_compiled_step_and_a_base_stands_at_its_start():
    """On the loop that runs (the mixed team, 1.5 s of its path): the fixed xArm's posture
    reference stays its first configuration through every compiled step while the box moves
    (the compiled posture must not write a base reference into its joints), and the panda's base
    stands exactly where base_start puts it."""
    from coopctrl.sim.runner import run_closed_chain

    team_file = read_team_file(EXAMPLES / "mixed_team.toml")
    plant, believed, team = team_file.setup()
    q_panda = plant.robot_state(1)[0]
    assert np.array_equal(q_panda[:3], team_file.robots[1].base_start)
    controllers = team_file.controllers(believed, team)
    q0 = plant.robot_state(0)[0].copy()
    run_closed_chain(plant, controllers, 2.5)
    leader = controllers[0]
    assert leader.compiled_steps > 2000 and not believed[0].has_planar_base
    assert np.array_equal(leader.null_space._q_ref, q0)
    assert np.linalg.norm(plant.object_pose().translation - team_file.start.translation) > 0.01
    assert believed[1].has_planar_base  # the panda's base reference moves with the box
    assert not np.array_equal(controllers[1].null_space._q_ref[:3], q_panda[:3])


def test_a_follower_is_handed_its_offline_constants_without_the_path(tmp_path, capsys):
    """What a follower's process is given (:meth:`TeamFile.constants_values`): the file without
    [path] or run.duration, URDFs as absolute paths; read back (``follower=True``) it presents
    the same settings at the handshake and builds the same controller; a file with the path is
    refused to a follower's process, and a bad index, --config or --duration in one line."""
    from coopctrl.config import tables_toml

    team = read_team_file(EXAMPLES / "mixed_team.toml")
    leader, follower = team.settings(0), team.settings(1)
    assert any(k.startswith("path.") for k in leader)
    assert not any(k.startswith("path.") for k in follower) and "run.duration" not in follower
    assert {k: v for k, v in leader.items() if not k.startswith("path.")} == follower
    handed = tmp_path / "follower.toml"
    handed.write_text(tables_toml(team.constants_values(1)))
    given = read_team_file(handed, follower=True)
    assert given.trajectory is None and given.settings(1) == follower
    believed, constants, q_start = given.offline_constants()
    ours = team.offline_constants()
    for a, b in zip(q_start, ours[2]):
        assert np.array_equal(a, b)
    for a, b in zip(constants.task_inertias, ours[1].task_inertias):
        assert np.array_equal(a, b)
    assert type(given.controller(1, believed[1], constants)).__name__ == "FollowerController"
    with pytest.raises(ConfigurationError, match="path: the leader's controller needs the path"):
        given.controller(0, believed[0], constants)
    cases = {
        ("--index", "1", "--team-file", str(EXAMPLES / "mixed_team.toml")): "path: a follower",
        ("--index", "2", "--team-file", str(handed)): "--index: the team file's robots are 0 to 1",
        ("--index", "1", "--team-file", str(handed), "--duration", "2"): "--duration: a follower",
        ("--index", "0", "--team-file", str(EXAMPLES / "mixed_team.toml"), "--config",
         str(handed)): "--config: a team file's team",
    }  # fmt: skip
    for argv, said in cases.items():
        code = main(["run-robot", *argv, "--keys", str(tmp_path), "--quiet"])
        err = capsys.readouterr().err
        assert code == 2 and said in err and err.count("\n") == 1, (argv, err)
    out = str(tmp_path / "out")
    ideal = tmp_path / "ideal.toml"
    text = (EXAMPLES / "two_arms_on_a_table.toml").read_text()
    ideal.write_text(text.replace("[run]\n", '[run]\nsensing = "ideal"\n', 1))
    for argv, said in {
        ("team-file",): "--team-file: required by the team-file scenario",
        ("youbots-3d", "--team-file", str(handed)): "--team-file: for the team-file scenario",
        ("team-file", "--team-file", str(ideal)): "run.sensing: a process team's readings",
    }.items():
        code = main(["team-processes", *argv, "--out", out, "--quiet"])
        err = capsys.readouterr().err
        assert code == 2 and said in err and err.count("\n") == 1, (argv, err)


def test_a_team_file_is_crosschecked_on_both_engines(tmp_path):
    """``coopctrl crosscheck --team-file``: the three arms on both engines, every metric with a
    bar within it, a row per robot's peak wrench, the file's values (the duration run) in
    crosscheck.json."""
    pytest.importorskip("mujoco")
    out = tmp_path / "cc"
    team = EXAMPLES / "three_arms_around_a_box.toml"
    assert main(["crosscheck", "--team-file", str(team), "--duration", "3", "--out", str(out),
                 "--quiet"]) == 0  # fmt: skip
    check = json.loads((out / "crosscheck.json").read_text())
    metrics = {r["metric"] for r in check["rows"]}
    assert {"peak_wrench_left", "peak_wrench_right", "peak_wrench_front"} <= metrics
    assert {"max_abs_xi", "tracking_error_final_position", "peak_effort_ratio"} <= metrics
    assert all(r["within_bar"] for r in check["rows"] if r["bar"] is not None), check["rows"]
    assert check["config"] == read_team_file(team).replaced(run={"duration": 3.0}).values
    assert {p.name for p in out.iterdir()} == {"crosscheck.json", "crosscheck.md", "crosscheck.png"}


def test_a_team_file_is_swept_resumed_and_a_changed_file_refused(tmp_path, capsys):
    """``coopctrl sweep team-file --team-file``: a column per robot (sensor scale, peak
    force), every run within its bounds; a rerun resumes (nothing to do), the same folder with
    the file changed is refused naming it, and --team-file with another scenario (or none with
    team-file) is one line."""
    team = tmp_path / "table.toml"
    team.write_text((EXAMPLES / "two_arms_on_a_table.toml").read_text())
    out = tmp_path / "sweep"
    argv = ["sweep", "team-file", "--team-file", str(team), "--runs", "2", "--deviation",
            "0.05", "--duration", "2", "--out", str(out), "--quiet", "--workers", "1"]  # fmt: skip
    assert main(argv) == 0
    rows = (out / "sweep.csv").read_text().splitlines()
    header = rows[0].split(",")
    assert {"dev_force_scale_left", "dev_force_scale_right", "peak_force_left",
            "peak_force_right"} <= set(header) and len(rows) == 3  # fmt: skip
    summary = json.loads((out / "summary.json").read_text())
    assert summary["bounds_held"] == 2 and summary["failed"] == 0
    assert summary["max_abs_xi"]["max"] < 1.0
    assert main(argv) == 0 and (out / "sweep.csv").read_text().splitlines() == rows
    team.write_text(team.read_text().replace("mass = 1.0 ", "mass = 1.2 "))
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "team_file_sha256" in err, err
    for bad in (["youbots-3d", "--team-file", str(team)], ["team-file"]):
        assert main(["sweep", *bad, "--runs", "1", "--deviation", "0.05", "--out",
                     str(tmp_path / "bad"), "--quiet"]) == 2  # fmt: skip
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "team_file: the team-file scenario's file" in err, err


def test_a_grasp_is_found_from_the_start_configuration(tmp_path, capsys):
    """A robot given ``q_start`` (its joints at the start, its hand on the object) instead of a
    grasp: the grasp found is the grasp frame there in the object's start frame (the table's
    right arm at the configuration the example's grasp gives: the same grasp to 1e-9), and the
    team starts at exactly that configuration; a joint it does not have, a position outside its
    limits, or both or neither of grasp and q_start is one line naming the key."""
    example = EXAMPLES / "two_arms_on_a_table.toml"
    team = read_team_file(example)
    _, _, q_start = team.offline_constants()
    right = team.robots[1]
    model = right.build().model
    joints = {model.names[j].split("/", 1)[1]: float(q_start[1][model.idx_qs[j]])
              for j in range(1, model.njoints)}  # fmt: skip
    grasp_line = "grasp = { position = [0.15, 0.0, 0.0], rpy = [0.0, -1.5707963, 0.0] }"
    text = example.read_text()
    assert grasp_line in text
    start_line = "q_start = { " + ", ".join(f"{k} = {v!r}" for k, v in joints.items()) + " }"
    path = tmp_path / "found.toml"
    path.write_text(text.replace(grasp_line, start_line))
    found = read_team_file(path)
    assert np.allclose(found.robots[1].grasp.homogeneous, right.grasp.homogeneous, atol=1e-9)
    assert np.array_equal(found.offline_constants()[2][1], q_start[1])
    out_of_limits = start_line.replace(f"joint4 = {joints['joint4']!r}", "joint4 = 9.0")
    cases = {
        start_line.replace("joint3", "joint9"): "robot 'right'.q_start.joint9: no such joint",
        out_of_limits: "robot 'right'.q_start.joint4: 9.0 outside its limits",
        f"{grasp_line}\n{start_line}": "robot 'right': give grasp (a pose) or q_start",
        "": "robot 'right': give grasp (a pose) or q_start",
    }
    for line, said in cases.items():
        bad = tmp_path / "bad.toml"
        bad.write_text(text.replace(grasp_line, line))
        assert main(["simulate", "--team", str(bad), "--out", str(tmp_path / "o"), "--quiet"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and said in err, (line, err)


def test_fixed_bases_with_footprints_that_overlap_are_refused(tmp_path, capsys):
    """Two fixed arms' footprints (boxes at their base poses, turned with them): the table's
    arms 1.1 m apart pass with 0.4 m boxes, and are refused with 1.2 m ones naming the second
    robot's base_pose."""
    text = (EXAMPLES / "two_arms_on_a_table.toml").read_text().rstrip("\n") + "\n"
    for size, refused in ((0.4, False), (1.2, True)):
        line = f"footprint = [{size}, 0.3]"
        path = tmp_path / f"fp{size}.toml"  # the leader's table, and the last one's (right)
        path.write_text(text.replace('role = "leader"', f'role = "leader"\n{line}') + line)
        team = read_team_file(path)
        assert [r.footprint for r in team.robots] == [(size, 0.3)] * 2
        code = main(["simulate", "--team", str(path), "--duration", "0.05", "--out",
                     str(tmp_path / f"o{size}"), "--quiet"])  # fmt: skip
        err = capsys.readouterr().err
        if refused:
            assert code == 2 and err.count("\n") == 1, err
            assert "robot 'right'.base_pose: its base overlaps robot 'left''s" in err
        else:
            assert code == 0, err
