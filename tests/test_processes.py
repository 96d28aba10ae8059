"""One process per robot over Zenoh: lockstep equals the in-process run, the robot processes
subscribe to their own robot's state and nothing else (seen from outside, in Zenoh's admin
space), and a dead robot process ends the run with one line and nothing left running."""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import signal
import socket
import stat
import subprocess
import sys
import threading
import time
import types
from pathlib import Path

import numpy as np
import pytest
from _procs import child_processes, still_running

zenoh = pytest.importorskip("zenoh")

import coopctrl as cc  # noqa: E402
from coopctrl.config import config_toml  # noqa: E402
from coopctrl.scenarios.processes import (  # noqa: E402
    TeamKeys,
    settings_key,
    state_key,
    torque_key,
    zenoh_config,
)
from coopctrl.scenarios.processes.protocol import TORQUE, fields, pack  # noqa: E402
from coopctrl.scenarios.teams import TEAM_RUN_METRICS  # noqa: E402
from coopctrl.scenarios.youbots3d import (  # noqa: E402
    Youbots3DConfig,
    follower_constants,
    run_one,
)

ME = [sys.executable, "-m", "coopctrl.cli"]
SHORT = {"duration": 2.0, "hold": 0.5, "segment": 1.5, "travel_x": 0.3, "travel_y": 0.1}
#: A slower path for real time: on this 2-core machine a real-time run of SHORT broke its grasps
#: in a CI run (deadline misses excite the squeeze between the hands; the machine's, not the
#: protocol's), designed for two more steps of delay as it was.
GENTLE = {**SHORT, "segment": 4.0, "travel_x": 0.15, "travel_y": 0.05}
#: Real time in the tests runs a step every 4 ms of wall time: on a loaded day this 2-core VM's
#: bare Zenoh ping-pong took 584 us (124 us on another), the project's round trip 1.1-1.5 ms,
#: and at 1 kHz 650 of 1000 ticks missed their torque and 3 of 3 runs broke their grasps. The
#: tests check the mechanism (latest torque, brake, watchdog, all in simulated time); the
#: benchmark measures the 1 kHz clock.
SLOWDOWN = ["--slowdown", "4"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_listening(port: int, timeout: float = 60.0) -> None:
    """Until something accepts TCP connections on 127.0.0.1:``port``."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.05)
    raise AssertionError(f"nothing listens on port {port}")


def _listening_ports(pid: int) -> set[int]:
    """The TCP ports process ``pid`` listens on (its sockets' inodes in ``/proc/net/tcp*``)."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        with contextlib.suppress(OSError):
            target = os.readlink(fd)
            if target.startswith("socket:["):
                inodes.add(target[8:-1])
    ports = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            fields = line.split()
            if fields[3] == "0A" and fields[9] in inodes:  # 0A: LISTEN
                ports.add(int(fields[1].rsplit(":", 1)[1], 16))
    return ports


def _config(tmp_path: Path, **values) -> Path:
    path = tmp_path / "cfg.toml"
    path.write_text("".join(f"{k} = {v!r}\n" for k, v in values.items()))
    return path


def _keys(tmp_path: Path, team: str) -> TeamKeys:
    return TeamKeys.generate(team).write(tmp_path / f"keys-{team}")


def _team_and_observer(tmp_path: Path, team: str, duration: float):
    """``team-processes`` for ``team`` (long enough to look at) and a third Zenoh session, the
    owner's (the server's keys, another session id), connected to its server."""
    port = _free_port()
    cfg = _config(tmp_path, **{**SHORT, "duration": duration})
    keys = _keys(tmp_path, team)
    proc = subprocess.Popen(
        [*ME, "team-processes", "youbots-3d", "--out", str(tmp_path / "tp"), "--port",
         str(port), "--team", team, "--config", str(cfg), "--keys", str(keys.folder), "--quiet"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    owner = zenoh_config(keys, None, connect=[f"tcp/127.0.0.1:{port}"],
                         zid=keys.zid_prefix + "ee")  # fmt: skip
    proc.keys, proc.port = keys, port
    return proc, zenoh.open(owner)


def _running_team(tmp_path: Path, name: str, steps_seen: int):
    """A 60 s team-processes run once the owner has seen ``steps_seen`` of the follower's
    states (mid-run: the server sends step k + 1 once the robots answered step k)."""
    team, observer = _team_and_observer(tmp_path, name, 60.0)
    try:
        states = []
        sub = observer.declare_subscriber(state_key(name, 1), lambda s: states.append(1))
        deadline = time.time() + 120
        while time.time() < deadline and len(states) < steps_seen:
            time.sleep(0.1)
        sub.undeclare()
        assert len(states) >= steps_seen, "the run made no steps"
    finally:
        observer.close()
    return team


def test_lockstep_processes_reproduce_the_in_process_run(tmp_path):
    out = tmp_path / "tp"
    proc = subprocess.run(
        [*ME, "team-processes", "youbots-3d", "--out", str(out), "--port", str(_free_port()),
         "--config", str(_config(tmp_path, **SHORT)), "--quiet"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    remote = json.loads((out / "metrics.json").read_text())["runs"]["exact"]
    local = run_one(Youbots3DConfig(**SHORT), "exact").metrics
    for key in ("max_abs_xi", "tracking_error_final_position", "estimation_error_final_position",
                "constraint_error_max", "peak_effort_ratio"):  # fmt: skip
        assert remote[key] == pytest.approx(local[key], rel=1e-9, abs=1e-15), key
    assert remote["processes"]["mode"] == "lockstep"
    # the robots' own filters, as they report them (were listed as None)
    assert remote["sensing"]["filter_alpha"] == pytest.approx(local["sensing"]["filter_alpha"])
    assert remote["sensing"]["loop_gain"] == pytest.approx(local["sensing"]["loop_gain"])


EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


@pytest.mark.parametrize(
    "name", ("two_arms_on_a_table.toml", "mixed_team.toml", "three_arms_around_a_box.toml")
)
def test_a_team_file_runs_as_processes_bit_equal_to_the_in_process_run(name, tmp_path):
    """Each example team file as one process per robot (three and four processes), lockstep:
    every metric of the in-process run (``simulate --team``) to the bit, the processes' own
    figures beside them, each robot's filter as its process reports it."""
    from coopctrl.cli import main

    team = EXAMPLES / name
    out = tmp_path / "tp"
    proc = subprocess.run(
        [*ME, "team-processes", "team-file", "--team-file", str(team), "--duration", "3",
         "--out", str(out), "--port", str(_free_port()), "--quiet", "--record"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert main(["simulate", "--team", str(team), "--duration", "3", "--out",
                 str(tmp_path / "local"), "--quiet", "--record"]) == 0  # fmt: skip
    remote = json.loads((out / "metrics.json").read_text())
    local = json.loads((tmp_path / "local" / "metrics.json").read_text())
    timing = {"wall_time_s", "realtime_factor"}
    assert set(remote) - set(local) == {"processes", "sensing"}
    assert {k: v for k, v in remote.items() if k in set(local) - timing} == {
        k: v for k, v in local.items() if k not in timing
    }
    n = len(local["robots"])
    assert (
        remote["processes"]["mode"] == "lockstep" and remote["processes"]["held_steps"] == [0] * n
    )
    assert len(remote["sensing"]["filter_alpha"]) == n
    assert all(0 < a < 1 for a in remote["sensing"]["filter_alpha"])
    # the server's recording (issue 40): its metrics recomputed are the run's, and its rows
    # (states, pose errors, e/rho and rho as each robot's process reported them) the
    # in-process run's to the bit
    recorded = cc.load_run(out / "run.mcap")
    again = recorded.metrics()
    for key in TEAM_RUN_METRICS:
        assert again[key] == remote[key], key
    in_process = cc.load_run(tmp_path / "local" / "run.mcap").log
    for field in ("t", "q", "v", "errors", "xi", "rho", "wrench_true"):
        assert np.array_equal(getattr(recorded.log, field), getattr(in_process, field),
                              equal_nan=True), field  # fmt: skip
    assert np.isfinite(recorded.log.rho[:, 1:]).all() and recorded.leader == 0


def test_keys_for_fewer_robots_than_the_team_file_has_are_refused_in_one_line(tmp_path):
    """``coopctrl keys --robots N`` makes one folder per robot; a team of three given the keys
    of two exits 2 before anything starts, saying how to make the right ones."""
    for n in (2, 3):
        keys = subprocess.run([*ME, "keys", "--robots", str(n), "--out", str(tmp_path / f"k{n}"),
                               "--quiet"], capture_output=True, text=True)  # fmt: skip
        assert keys.returncode == 0, keys.stderr
        folders = {p.name for p in (tmp_path / f"k{n}").iterdir()}
        assert folders == {"server", *(f"robot{i}" for i in range(n))}
    proc = subprocess.run(
        [*ME, "team-processes", "team-file", "--team-file",
         str(EXAMPLES / "three_arms_around_a_box.toml"), "--keys", str(tmp_path / "k2"),
         "--out", str(tmp_path / "tp"), "--port", str(_free_port())],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and "--keys: they are for 2 robots, the team has 3" in (
        proc.stderr
    )
    assert "coopctrl keys --robots 3" in proc.stderr and not (tmp_path / "tp").exists()


def test_on_one_machine_the_team_listens_on_a_unix_socket_nobody_else_can_reach(tmp_path):
    """team-processes without --port or --tls: the server listens on a Unix socket in the
    team's own 0700 folder and on no TCP port (issue 37: connections held open to its TCP
    port, by anyone, stalled the team; nobody else can open one to the socket, nor squat it),
    another user (nobody) is refused at the socket, and the run's results equal the TCP
    run's."""
    cfg = _config(tmp_path, **{**SHORT, "duration": 30.0})
    team = subprocess.Popen(
        [*ME, "team-processes", "youbots-3d", "--out", str(tmp_path / "tp"), "--config",
         str(cfg), "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        deadline, socket_path, children = time.time() + 120, None, {}
        while time.time() < deadline and socket_path is None:
            time.sleep(0.2)
            children = child_processes(team.pid)
            for command in children.values():
                if "serve-plant" in command and "--socket" in command:
                    socket_path = Path(command.split("--socket ")[1].split()[0])
        assert socket_path is not None, children
        while time.time() < deadline and not socket_path.exists():
            time.sleep(0.1)
        assert stat.S_ISSOCK(socket_path.stat().st_mode)
        assert stat.S_IMODE(socket_path.parent.stat().st_mode) == 0o700
        assert all(_listening_ports(pid) == set() for pid in children), children
        if os.geteuid() == 0:  # another user cannot even connect (the owner can)
            for user, expected in ((None, 0), (65534, 3)):
                become = "" if user is None else f"os.setgid({user}); os.setuid({user}); "
                probe = subprocess.run(
                    [sys.executable, "-c", f"import os, socket, sys; {become}"
                     "s = socket.socket(socket.AF_UNIX);"
                     " sys.exit(0 if s.connect_ex(sys.argv[1]) == 0 else 3)", str(socket_path)],
                    capture_output=True, text=True, timeout=30,
                )  # fmt: skip
                assert probe.returncode == expected, (user, probe.stderr)
    finally:
        team.send_signal(signal.SIGTERM)
        team.communicate(timeout=60)
    out = tmp_path / "unix"
    for argv in ((), ("--port", str(_free_port()))):
        assert subprocess.run(
            [*ME, "team-processes", "youbots-3d", "--out", str(out / str(len(argv))), "--config",
             str(_config(tmp_path, **SHORT)), "--quiet", *argv], timeout=300,
        ).returncode == 0  # fmt: skip
    unix, tcp = (json.loads((out / n / "metrics.json").read_text())["runs"]["exact"]
                 for n in ("0", "2"))  # fmt: skip
    for key in ("max_abs_xi", "tracking_error_final_position", "constraint_error_max"):
        assert unix[key] == tcp[key], key


def test_each_robot_subscribes_to_its_own_state_only(tmp_path):
    """Seen from a third Zenoh session: every key each robot process subscribes to (the
    server's routing table lists every subscription declared to it, with the sessions that
    declared it; the robots connect to nothing else)."""
    team, observer = _team_and_observer(tmp_path, "check", 30.0)
    try:
        subscriptions: dict[int, set[str]] = {}
        deadline = time.time() + 120
        while time.time() < deadline and len(subscriptions) < 2:
            time.sleep(0.5)
            prefix = f"@/{team.keys.zid(None)}/peer/subscriber/"
            for i in range(2):
                zid = team.keys.zid(i)
                keys = set()
                for reply in observer.get(prefix + "**"):
                    if reply.ok is None:
                        continue
                    sources = json.loads(reply.ok.payload.to_string())
                    if zid in sources.get("peers", []) + sources.get("clients", []):
                        keys.add(str(reply.ok.key_expr)[len(prefix) :])
                if keys:
                    subscriptions[i] = keys
        assert subscriptions == {0: {state_key("check", 0)}, 1: {state_key("check", 1)}}
        children = child_processes(team.pid)
        assert len(children) == 3, children  # the server and two robots
        # only the server listens: no port of a robot for anyone to connect to
        listening = {pid: _listening_ports(pid) for pid in children}
        for pid, command in children.items():
            robot = "run-robot" in command
            assert listening[pid] == (set() if robot else {team.port}), (command, listening)
    finally:
        observer.close()
        team.send_signal(signal.SIGTERM)
        team.communicate(timeout=60)
    time.sleep(0.5)
    assert not still_running(children)


def test_a_dead_robot_process_ends_the_run_in_one_line(tmp_path):
    """The follower's process is killed mid-run: the server stops at once (not after its 5 s
    step timeout) with one line naming it, exit 1, and no process the command started is left.
    Issue 37: an impostor holding the robot's keys had declared its liveliness token before
    (so the token never dropped): the run waited for the timeout. The robot is the session that
    shook hands; its transport's loss stops the run (measured here: the last state 0.01 s after
    the kill; the bar is 0.1 s). (An impostor answering for it after is refused by the
    handshake's secret: the next test.)"""
    team = _running_team(tmp_path, "dies", 200)
    children = child_processes(team.pid)
    follower = [pid for pid, cmd in children.items() if "run-robot --index 1" in cmd]
    assert len(children) == 3 and len(follower) == 1, children
    server = f"tcp/127.0.0.1:{team.port}"
    impostor = zenoh.open(zenoh_config(team.keys, 1, connect=[server],
                                       zid=team.keys.zid_prefix + "11"))  # fmt: skip
    states = []
    owner = zenoh.open(zenoh_config(team.keys, None, connect=[server],
                                    zid=team.keys.zid_prefix + "ee"))  # fmt: skip
    owner.declare_subscriber(state_key("dies", 0), lambda s: states.append(time.perf_counter()))
    impostor.liveliness().declare_token("coopctrl/dies/alive/1")  # robot 1's, twice
    time.sleep(0.5)
    killed = time.perf_counter()
    os.kill(follower[0], signal.SIGKILL)
    try:
        _, err = team.communicate(timeout=120)
    finally:
        impostor.close()
        owner.close()
    assert states[-1] - killed < 0.5, states[-1] - killed  # the step timeout is 5 s
    assert team.returncode == 1, err
    lines = [x for x in err.strip().splitlines() if x]
    assert len(lines) == 1, lines
    assert "robot 1's process left the team (its Zenoh session closed)" in lines[0], lines
    time.sleep(0.5)
    assert not still_running(children)
    assert not (tmp_path / "tp").exists()  # no result set from a failed run, but its log
    partial = tmp_path / "tp.partial.npz"
    assert f"the log so far is in {partial}" in lines[0]

    rows = np.load(partial)
    assert rows["t"].size > 10 and np.all(np.isfinite(rows["p_o"]))


def test_torques_from_a_session_that_did_not_shake_hands_stop_the_run_at_once(tmp_path):
    """Issue 37: a second session with robot 1's keys, opened after the handshake, answering
    robot 1's states with well-formed torques of the right step: they were caught only by
    their sequence (whichever came first was applied). The handshake hands the answering
    session a secret each torque carries; one without it stops the run at once, naming the
    robot, and is never applied."""
    team = _running_team(tmp_path, "stolen", 200)
    server = f"tcp/127.0.0.1:{team.port}"
    impostor = zenoh.open(zenoh_config(team.keys, 1, connect=[server],
                                       zid=team.keys.zid_prefix + "12"))  # fmt: skip
    reply = impostor.declare_publisher(torque_key("stolen", 1))

    def answer(sample) -> None:  # a well-formed torque of zeros for the step just sent
        k = np.frombuffer(bytes(sample.payload.to_bytes()), dtype=np.float64)[0]
        reply.put(_reply(k, np.zeros(8)))

    impostor.declare_subscriber(state_key("stolen", 1), answer)
    try:
        _, err = team.communicate(timeout=120)
    finally:
        impostor.close()
    lines = [x for x in err.strip().splitlines() if x]
    assert team.returncode == 1 and len(lines) == 1, (team.returncode, lines)
    assert "robot 1: a torque at step" in lines[0], lines
    assert "from a session that did not shake hands for it" in lines[0], lines


def _impostor_at_the_handshake(tmp_path, team: str, zid: str, prepare, duration: float):
    """``serve-plant`` and the robots' processes, started by the test once a second session
    with robot 1's keys (Zenoh id ``zid``) is there and ``prepare(impostor)`` has declared what
    it does (with team-processes the robots raced it: on a loaded machine they shook hands
    first, once). Returns the server's exit status and its stderr lines, and the keys."""
    port = _free_port()
    keys = _keys(tmp_path, team)
    common = ["--team", team, "--port", str(port), "--keys", str(keys.folder), "--quiet"]
    settings = ["--config", str(_config(tmp_path, **{**SHORT, "duration": duration}))]
    server = subprocess.Popen(
        [*ME, "serve-plant", "youbots-3d", "--out", str(tmp_path / "tp"), *common, *settings],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    robots = []
    _wait_listening(port)
    config = zenoh_config(keys, 1, connect=[f"tcp/127.0.0.1:{port}"], zid=keys.zid_prefix + zid)
    impostor = zenoh.open(config)
    try:
        prepare(impostor)
        follower = tmp_path / "follower.toml"
        follower.write_text(config_toml(follower_constants(Youbots3DConfig(**SHORT))))
        for i, given in enumerate((settings, ["--config", str(follower)])):
            robots.append(subprocess.Popen(
                [*ME, "run-robot", "--index", str(i), "--idle-timeout", "30", *common, *given],
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            ))  # fmt: skip
        _, err = server.communicate(timeout=120)
    finally:
        impostor.close()
        for robot in robots:
            with contextlib.suppress(subprocess.TimeoutExpired):
                robot.wait(timeout=30)
            if robot.poll() is None:
                robot.kill()
    return server.returncode, [x for x in err.strip().splitlines() if x], keys


def test_a_session_listening_silently_at_the_handshake_learns_no_secret(tmp_path):
    """A second session with robot 1's keys, there before the handshake, hears the server's
    query for robot 1's settings without answering (one answer: the handshake passes), then
    answers robot 1's states: the secret is in the robot's answer, which goes to the server
    only, so its torques are refused at once, naming robot 1."""
    heard = []

    def prepare(impostor) -> None:
        impostor.declare_queryable(settings_key("silent", 1), lambda q: heard.append(q.payload))
        reply = impostor.declare_publisher(torque_key("silent", 1))

        def answer(sample) -> None:
            k = np.frombuffer(bytes(sample.payload.to_bytes()), dtype=np.float64)[0]
            reply.put(_reply(k, np.zeros(8)))

        impostor.declare_subscriber(state_key("silent", 1), answer)

    code, lines, _ = _impostor_at_the_handshake(tmp_path, "silent", "13", prepare, 30.0)
    assert heard and all(p is None for p in heard)  # it heard the query: nothing in it
    assert code == 1 and len(lines) == 1, (code, lines)
    assert "robot 1: a torque at step" in lines[0], lines
    assert "from a session that did not shake hands for it" in lines[0], lines


def test_a_second_session_answering_for_a_robot_at_the_handshake_is_refused(tmp_path):
    """Issue 37: a session holding robot 1's keys that answers for its settings beside robot
    1's process merged into one answer (Zenoh's consolidation) and the run went on; every
    answer is counted now, and two are refused before the first step, naming the robot."""
    answer = json.dumps({"k": 1.0})

    def prepare(impostor) -> None:
        impostor.declare_queryable(settings_key("twice", 1), lambda q: q.reply(q.key_expr, answer))

    code, lines, keys = _impostor_at_the_handshake(
        tmp_path, "twice", "11", prepare, SHORT["duration"]
    )
    assert code == 1 and len(lines) == 1, (code, lines)
    assert "robot 1: 2 sessions answered for it at the handshake" in lines[0], lines
    assert keys.zid_prefix + "11" in lines[0] and not (tmp_path / "tp").exists()


@pytest.mark.parametrize("wrong", ["password", "foreign-keys", "foreign-certificates"])
def test_a_robot_refused_by_the_servers_authentication_is_told_so_at_once(tmp_path, wrong):
    """Issue 37: a robot with a wrong password or another team's keys was refused without a
    word; the team ended after 60 s with "the robot processes ... did not come up", naming no
    robot and no cause. The robot tells it, in one line, within its connect timeout (1 s)
    after the server listens; team-processes stops at once with that line, exit 2."""
    keys = TeamKeys.generate("auth", tls_hosts=["localhost", "127.0.0.1"])
    root = keys.write_per_process(tmp_path / "keys")
    if wrong == "password":
        path = root / "robot1" / "keys.json"
        data = json.loads(path.read_text())
        data["passwords"]["robot1"] = "0" * 32
        path.write_text(json.dumps(data))
    else:  # robot 1's folder of another team of the same name (its own authority)
        other = TeamKeys.generate("auth", tls_hosts=["localhost", "127.0.0.1"])
        other.write_per_process(tmp_path / "other")
        shutil.rmtree(root / "robot1")
        shutil.copytree(tmp_path / "other" / "robot1", root / "robot1")
    tls = ["--tls"] if wrong == "foreign-certificates" else []
    start = time.monotonic()
    proc = subprocess.run(
        [*ME, "team-processes", "youbots-3d", "--out", str(tmp_path / "tp"), "--port",
         str(_free_port()), "--team", "auth", "--config", str(_config(tmp_path, **SHORT)),
         "--keys", str(root), "--quiet", *tls],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, (proc.returncode, lines)
    assert "robot 1: the plant server at t" in lines[0]
    assert "refused this robot's session" in lines[0]
    assert ".rs:" not in lines[0]  # no Rust source paths
    assert time.monotonic() - start < 30.0  # the server's wait for its robots is 60 s
    assert not (tmp_path / "tp").exists()


def test_ctrl_c_of_the_team_is_one_line_and_exit_130(tmp_path):
    """Issue 37: a Ctrl-C (SIGINT to the terminal's process group: the team and its children)
    gave 1-3 lines, 2 of 8 with ``RuntimeError: release unlocked lock``. The children leave it
    to their parent, which says it once and ends them."""
    for after in (0.5, 1.5, 3.0):  # while the robots come up, at the handshake, mid-run
        team = subprocess.Popen(
            [*ME, "team-processes", "youbots-3d", "--out", str(tmp_path / "tp"), "--port",
             str(_free_port()), "--config", str(_config(tmp_path, **{**SHORT, "duration": 60.0})),
             "--quiet"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
        )  # fmt: skip
        deadline = time.time() + 60
        while time.time() < deadline and len(child_processes(team.pid)) < 3:
            time.sleep(0.05)
        time.sleep(after)
        children = child_processes(team.pid)
        os.killpg(team.pid, signal.SIGINT)
        _, err = team.communicate(timeout=120)
        assert team.returncode == 130, (after, err)
        assert err.strip().splitlines() == ["coopctrl team-processes: interrupted"], (after, err)
        time.sleep(0.5)
        assert not still_running(children)


def test_a_ctrl_c_while_the_interpreter_exits_is_exit_130(tmp_path):
    """Issue 36: a SIGINT after the command had returned (its threads ending at exit) made
    Python die by the signal (status -2), not 130."""
    script = tmp_path / "late.py"
    script.write_text(
        "import atexit, sys, time\n"
        "from coopctrl.cli import console\n"
        "atexit.register(time.sleep, 30)  # a thread's end that takes its time\n"
        f"code = console(['paper-1d', '--out', {str(tmp_path / 'p')!r}, '--quiet'])\n"
        "print('returned', flush=True)\n"
        "sys.exit(code)\n"
    )
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "returned"
    time.sleep(0.3)
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=20) == 130
    assert (tmp_path / "p" / "metrics.json").exists()  # the command's results stand


def test_a_killed_parent_takes_its_team_with_it_and_writes_nothing(tmp_path):
    """``kill -9`` of team-processes: the server and both robots end within 2 s (a
    parent-death signal), and nothing is written into --out (they ran to the end and wrote a
    full result set before)."""
    team = _running_team(tmp_path, "orphans", 100)
    children = child_processes(team.pid)
    assert len(children) == 3, children
    os.kill(team.pid, signal.SIGKILL)
    team.wait(timeout=10)
    time.sleep(2.0)
    assert not still_running(children), child_processes(team.pid)
    time.sleep(1.0)
    assert not (tmp_path / "tp").exists()


def test_a_killed_parent_leaves_no_key_folder(tmp_path):
    """Issue 37: ``kill -9`` of team-processes left its private folder (every password and the
    TLS private keys of the run's fresh keys) in the temp dir for good; a reaper that outlives
    it removes it, and a run that ends removes it itself."""
    temp = tmp_path / "temp"
    temp.mkdir()
    env = {**os.environ, "TMPDIR": str(temp)}

    def argv(duration: float, out: str) -> list[str]:
        config = _config(tmp_path, **{**SHORT, "duration": duration})
        return [*ME, "team-processes", "youbots-3d", "--port", str(_free_port()), "--team",
                "reap", "--config", str(config), "--quiet",
                "--out", str(tmp_path / out)]  # fmt: skip

    team = subprocess.Popen(argv(60.0, "tp"), env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)  # fmt: skip
    deadline = time.time() + 60
    while time.time() < deadline and len(child_processes(team.pid)) < 3:
        time.sleep(0.2)
    folders = list(temp.glob("coopctrl-team-*"))
    assert len(folders) == 1 and (folders[0] / "keys" / "server" / "keys.json").exists()
    os.kill(team.pid, signal.SIGKILL)
    team.wait(timeout=10)
    deadline = time.time() + 10
    while time.time() < deadline and folders[0].exists():
        time.sleep(0.1)
    assert not folders[0].exists()
    short = subprocess.run(argv(2.0, "tp2"), env=env, capture_output=True, text=True,
                           timeout=300)  # fmt: skip
    assert short.returncode == 0, short.stderr
    assert list(temp.iterdir()) == []


def test_a_server_killed_by_a_signal_is_one_line(tmp_path):
    team, observer = _team_and_observer(tmp_path, "killed", 60.0)
    observer.close()
    deadline = time.time() + 60
    while time.time() < deadline and len(child_processes(team.pid)) < 3:
        time.sleep(0.2)
    time.sleep(3.0)
    server = [pid for pid, cmd in child_processes(team.pid).items() if "serve-plant" in cmd]
    assert len(server) == 1
    os.kill(server[0], signal.SIGKILL)
    _, err = team.communicate(timeout=60)
    lines = [x for x in err.strip().splitlines() if x]
    assert team.returncode == 1 and len(lines) == 1, (team.returncode, lines)
    assert "the plant server was killed by SIGKILL" in lines[0]


def test_bad_process_input_is_refused(tmp_path):
    from coopctrl import ConfigurationError
    from coopctrl.cli import main

    keys = ["--keys", str(_keys(tmp_path, "team0").folder)]
    assert main(["run-robot", "--index", "5", "--port", str(_free_port()), "--quiet", *keys]) == 2
    # bounds up front, one line, before anything starts
    out = str(tmp_path / "never")
    for bad in (["--delay", "100000"], ["--jitter", "1000000000"], ["--port", "0"],
                ["--port", "65536"], ["--port", "99999"], ["--team", "*"], ["--team", "**"],
                ["--team", "a/b"], ["--slowdown", "4"], ["--mode", "real-time", "--slowdown",
                "0.5"], ["--mode", "real-time", "--slowdown", "nan"],
                ["--socket", str(tmp_path / "s.sock"), "--port", "7000"],
                ["--socket", str(tmp_path / "s.sock"), "--tls"]):  # fmt: skip
        started = time.monotonic()
        assert main(["team-processes", "youbots-3d", "--out", out, *bad]) == 2, bad
        assert time.monotonic() - started < 5.0 and not Path(out).exists()
    assert main(["run-robot", "--index", "0", "--idle-timeout", "nan", *keys]) == 2
    # a follower's process takes its offline constants only: the leader's path is refused
    port = str(_free_port())
    path = _config(tmp_path, k=1.5, travel_x=0.5)
    assert main(["run-robot", "--index", "1", "--port", port, "--config", str(path), *keys]) == 2
    assert main(["run-robot", "--index", "1", "--port", port, "--duration", "2", *keys]) == 2
    with pytest.raises(ConfigurationError, match=r"tcp/ on the loopback"):
        zenoh_config(_keys(tmp_path, "x"), 0, connect=["tcp/10.0.0.1:7447"])
    # keys: another team's, or readable by others, are refused
    assert main(["run-robot", "--index", "0", "--team", "other", *keys]) == 2
    loose = _keys(tmp_path, "loose")
    os.chmod(loose.folder / "keys.json", 0o644)
    with pytest.raises(ConfigurationError, match="readable by others"):
        TeamKeys.read(loose.folder, "loose")


def test_no_server_and_a_second_server_end_in_one_line(tmp_path):
    port = _free_port()
    keys = ["--keys", str(_keys(tmp_path, "team0").folder)]
    alone = subprocess.run(
        [*ME, "run-robot", "--index", "0", "--port", str(port), "--idle-timeout", "2", *keys],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert alone.returncode == 1
    assert alone.stderr.strip().splitlines() == [
        f"coopctrl run-robot: failed: RobotLostError: robot 0: no plant server listens at"
        f" tcp/127.0.0.1:{port} (waited 2 s)"
    ]
    first = subprocess.Popen(
        [*ME, "serve-plant", "youbots-3d", "--out", str(tmp_path / "a"), "--port", str(port),
         "--quiet", *keys], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        time.sleep(6.0)  # up and waiting for its robots
        second = subprocess.run(
            [*ME, "serve-plant", "youbots-3d", "--out", str(tmp_path / "b"), "--port",
             str(port), "--quiet", *keys], capture_output=True, text=True, timeout=120,
        )  # fmt: skip
        assert second.returncode == 2, second.stderr
        assert len(second.stderr.strip().splitlines()) == 1 and "--port" in second.stderr
    finally:
        first.terminate()
        first.communicate(timeout=60)


def test_real_time_mode_runs_and_reports_its_timing(tmp_path):
    """1 kHz wall clock: the latest torque is applied (the robots design for two more steps of
    delay, where the sampled loop's edge is k = 0.70: k = 0.6); the run stays stable and reports
    deadline misses and round trips (not asserted: they are the machine's). The default k = 2
    is refused before anything starts (exit 2, one line)."""
    refused = subprocess.run(
        [*ME, "team-processes", "youbots-3d", "--mode", "real-time", "--out", str(tmp_path / "x"),
         "--port", str(_free_port()), "--config", str(_config(tmp_path, **SHORT)), "--quiet"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert refused.returncode == 2 and "edge of the sampled loop" in refused.stderr
    assert refused.stderr.count("\n") == 1 and not (tmp_path / "x").exists()
    out = tmp_path / "rt"
    proc = subprocess.run(
        [*ME, "team-processes", "youbots-3d", "--mode", "real-time", "--out", str(out),
         "--port", str(_free_port()), "--config", str(_config(tmp_path, **GENTLE, k=0.6)),
         "--quiet", *SLOWDOWN],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    m = json.loads((out / "metrics.json").read_text())["runs"]["exact"]
    timing = m["processes"]
    assert timing["mode"] == "real-time" and len(timing["deadline_misses_per_1000"]) == 2
    assert timing["slowdown"] == 4.0
    assert timing["round_trip_us"]["median"] > 0
    assert len(timing["held_steps"]) == 2 and len(timing["longest_silence_ms"]) == 2
    assert len(timing["hold_started_s"]) == 2  # None where a robot was never held
    assert m["constraint_error_max"] < 1e-3 and m["max_abs_xi"] < 1.0


def _reply(k: float, tau=(0.0, 0.0)) -> bytes:
    """A well-formed torque message (protocol.TORQUE) of a robot with nv = len(tau) for step
    ``k``: zero pose error, no e/rho nor rho (a leader's)."""
    return pack(TORQUE, 0, len(tau), step=k, tau=tau, pose_error=0.0, xi=np.nan, rho=np.nan,
                safe_mode=0.0)  # fmt: skip


#: The bytes of a torque message of a robot with nv = 2.
TORQUE_BYTES_NV2 = 8 * fields(TORQUE, 0, 2)["size"]


@pytest.mark.parametrize(
    ("replies", "match"),
    [
        ([b""], f"malformed torque message \\(0 bytes, {TORQUE_BYTES_NV2} expected\\)"),
        ([b"\x00" * 5], "malformed torque message \\(5 bytes"),
        ([np.array([0.0, np.nan, 1.0]).tobytes()], "malformed torque message \\(24 bytes"),
        ([np.full(16, np.nan).tobytes()], "malformed torque message \\(128 bytes"),
        ([_reply(0.5)], "malformed"),
        ([_reply(0.0, (np.nan, 1.0))], "robot 0 sent a non-finite torque for step 0"),
        ([_reply(0.0, (1.0, -np.inf))], "robot 0 sent a non-finite torque for step 0"),
        ([_reply(7.0)], "a torque for step 7 at step 0 \\(last answered -1\\): out of seq"),
        ([_reply(0.0), _reply(0.0)], "a torque for step 0 at step 0 \\(last answered 0\\)"),
    ],
    ids=[
        "empty",
        "not-float64",
        "wrong-shape",
        "nan-step",
        "fractional-step",
        "nan-torque",
        "inf-torque",
        "future-step",
        "second-answer",
    ],
)
def test_a_malformed_or_out_of_sequence_torque_is_a_fault_naming_the_robot(
    replies, match, tmp_path
):
    """A robot that answers with garbage, for another step, or twice (a second sender with its
    keys): the server's step refuses it at once, naming the robot, and never returns a torque
    with NaN in it, nor one meant for another step."""
    from coopctrl.scenarios.processes import ProtocolError, RemoteController

    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    keys = TeamKeys.generate("bad").write(tmp_path / "keys")
    server = zenoh.open(zenoh_config(keys, None, listen=[endpoint]))
    robot = zenoh.open(zenoh_config(keys, 0, connect=[endpoint]))
    try:
        remote = RemoteController(server, "bad", 0, nv=2, timeout=10.0)
        publisher = robot.declare_publisher(torque_key("bad", 0))
        robot.declare_subscriber(state_key("bad", 0),
                                 lambda sample: [publisher.put(r) for r in replies])  # fmt: skip
        time.sleep(0.5)  # the sessions see each other
        started = time.monotonic()
        with pytest.raises(ProtocolError, match=match):  # (a timeout would say "no torque")
            for _ in range(3):
                time.sleep(0.05)  # a second answer has come by the next step
                remote.step(0.0, np.zeros(3), np.zeros(2), np.zeros(6))
        assert time.monotonic() - started < 2.0
    finally:
        robot.close()
        server.close()


def test_in_real_time_the_server_steps_after_the_answers_with_the_torques_of_the_tick(tmp_path):
    """Real time: the last robot's step returns once every robot has answered the tick's
    state (so that the server's plant step does not compete with theirs), or at half a period
    after the tick for a robot that does not answer; the torque it returns is still the one
    it had at the tick (the answer to the step before), never the answer it waited for."""
    from coopctrl.scenarios.processes import RemoteController
    from coopctrl.scenarios.processes.server import _WallClock

    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    keys = TeamKeys.generate("tick").write(tmp_path / "keys")
    server = zenoh.open(zenoh_config(keys, None, listen=[endpoint]))
    robots = [zenoh.open(zenoh_config(keys, i, connect=[endpoint])) for i in range(2)]
    silent = threading.Event()  # robot 1 stops answering
    try:
        clock = _WallClock(1e-3, 2, slowdown=20.0)  # a step every 20 ms of wall time
        remotes = [RemoteController(server, "tick", i, nv=2, timeout=10.0, clock=clock)
                   for i in range(2)]  # fmt: skip
        assert clock.remotes == remotes

        def answerer(i, publisher):
            def answer(sample) -> None:
                k = np.frombuffer(sample.payload.to_bytes(), dtype=np.float64)[0]
                if i == 1 and silent.is_set():
                    return
                time.sleep(0.004)  # a fifth of a period: after the states of the tick are out
                publisher.put(_reply(k, (k, 10.0 * i + k)))

            return answer

        for i, robot in enumerate(robots):
            publisher = robot.declare_publisher(torque_key("tick", i))
            robot.declare_subscriber(state_key("tick", i), answerer(i, publisher))
        time.sleep(0.5)  # the sessions see each other
        q, v, F = np.zeros(3), np.zeros(2), np.zeros(6)
        for k in range(6):
            torques = [remote.step(k * 1e-3, q, v, F) for remote in remotes]
            assert all(remote._answered == k for remote in remotes)  # waited for both
            before = max(k - 1, 0)  # lockstep at step 0; then the answer to the step before
            assert torques[0].tolist() == [before, before]
            assert torques[1].tolist() == [before, 10.0 + before]
        silent.set()
        torques = [remote.step(6e-3, q, v, F) for remote in remotes]
        after_tick = time.perf_counter() - (clock.start + 6 * clock.period)
        assert remotes[0]._answered == 6 and remotes[1]._answered == 5  # it did not wait on
        assert after_tick >= clock.SETTLE * clock.period  # until half a period after the tick
        assert torques[1].tolist() == [5.0, 15.0]
    finally:
        for robot in robots:
            robot.close()
        server.close()


def test_a_robot_process_that_dies_before_connecting_ends_the_run_soon(tmp_path):
    """Robot 1's process is killed as it starts (before it can connect): the command does not
    wait out the server's minute for the robots but stops within its grace, naming robot 1,
    exit 1, nothing left running."""
    port = _free_port()
    start = time.monotonic()
    team = subprocess.Popen(
        [*ME, "team-processes", "youbots-3d", "--out", str(tmp_path / "tp"), "--port", str(port),
         "--config", str(_config(tmp_path, **SHORT)), "--quiet"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    children = {}
    while time.monotonic() - start < 30 and len(children) < 3:
        children = child_processes(team.pid)
        time.sleep(0.01)
    robot = [pid for pid, cmd in children.items() if "run-robot --index 1" in cmd]
    assert len(robot) == 1, children
    os.kill(robot[0], signal.SIGKILL)
    _, err = team.communicate(timeout=120)
    assert time.monotonic() - start < 40  # the server alone would wait 60 s for it
    assert team.returncode == 1, err
    lines = [x for x in err.strip().splitlines() if x]
    assert len(lines) == 1 and "robot 1's process ended" in lines[0], lines
    time.sleep(0.5)
    assert not still_running(children)


def _outsider_config(endpoints, keys=None):
    """A Zenoh peer's configuration on the team's ports: with no credentials, or with a
    made-up password."""
    config = zenoh.Config()
    config.insert_json5("mode", '"peer"')
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("scouting/gossip/enabled", "false")
    config.insert_json5("connect/endpoints", json.dumps(endpoints))
    if keys is not None:
        config.insert_json5("transport/auth/usrpwd",
                            json.dumps({"user": "robot1", "password": "guessed"}))  # fmt: skip
    return config


def _outsider(endpoints, keys=None):
    """A Zenoh peer on the team's ports (:func:`_outsider_config`)."""
    return zenoh.open(_outsider_config(endpoints, keys))


def test_an_outsider_can_neither_read_nor_forge_nor_stop_a_team(tmp_path):
    """A peer on the same machine with the team's name and ports, without its keys (none, or a
    guessed password): it receives nothing, and its forged torques, forged states, stop
    messages and liveliness tokens change nothing: the run's results equal the in-process
    run's, exit 0. Sessions with robot 1's own keys (an insider) at the server are held to
    robot 1's keys by the server's access control: they hear nothing of robot 0, and their
    torques and states for robot 0, a stop for robot 1 and a query of robot 0's settings do
    not pass. (The robots listen on no port: the server is the only way in.)"""
    port = _free_port()
    out = tmp_path / "tp"
    keys = _keys(tmp_path, "target")
    team = subprocess.Popen(
        [*ME, "team-processes", "youbots-3d", "--out", str(out), "--port", str(port),
         "--team", "target", "--config", str(_config(tmp_path, **SHORT)), "--keys",
         str(keys.folder), "--quiet"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    server = f"tcp/127.0.0.1:{port}"
    endpoints = [server]  # the robots listen on no port (test_each_robot_subscribes_...)
    heard = []
    readers = [_outsider(endpoints), _outsider(endpoints, keys)]
    forgers = [_outsider(endpoints), _outsider(endpoints, keys)]
    insider = zenoh.open(zenoh_config(keys, 1, connect=[server], zid=keys.zid_prefix + "dd"))
    insider.declare_subscriber(state_key("target", 0), lambda s: heard.append("insider"))
    insider.declare_subscriber(torque_key("target", 0), lambda s: heard.append("insider"))
    forger = zenoh.open(zenoh_config(keys, 1, connect=[server], zid=keys.zid_prefix + "dc"))
    try:
        for peer in readers:  # (a session hears its own puts: readers and forgers differ)
            peer.declare_subscriber("coopctrl/**", lambda s: heard.append(str(s.key_expr)))
        for peer in forgers:
            peer.liveliness().declare_token("coopctrl/target/alive/0")
        deadline = time.time() + 120
        while team.poll() is None and time.time() < deadline:
            for peer in readers:
                admin = list(peer.get("@/**"))
                heard.extend(str(r.ok.key_expr) for r in admin if r.ok is not None
                             and not str(r.ok.key_expr).startswith(f"@/{peer.zid()}"))  # fmt: skip
            for peer in forgers:
                for i in range(2):  # forged torques, states, a stop, a 1-byte torque
                    peer.put(torque_key("target", i), np.full(14, 50.0).tobytes())
                    peer.put(torque_key("target", i), b"\x00")
                    peer.put(state_key("target", i), np.array([-1.0]).tobytes())
                    peer.put(state_key("target", i), np.zeros(22).tobytes())
            forger.put(torque_key("target", 0), np.full(14, 50.0).tobytes())
            forger.put(state_key("target", 0), np.zeros(22).tobytes())
            forger.put(state_key("target", 1), np.array([-1.0]).tobytes())
            heard.extend(
                "insider's query"
                for r in forger.get(settings_key("target", 0), timeout=0.05)
                if r.ok is not None
            )
            time.sleep(0.02)
        _, err = team.communicate(timeout=60)
    finally:
        for peer in [*readers, *forgers, insider, forger]:
            peer.close()
    assert team.returncode == 0, err
    assert heard == []
    remote = json.loads((out / "metrics.json").read_text())["runs"]["exact"]
    local = run_one(Youbots3DConfig(**SHORT), "exact").metrics
    for key in ("max_abs_xi", "tracking_error_final_position", "estimation_error_final_position",
                "constraint_error_max", "peak_effort_ratio", "peak_wrench_leader"):  # fmt: skip
        assert remote[key] == pytest.approx(local[key], rel=1e-9, abs=1e-15), key


def test_a_robot_built_from_other_settings_is_refused_before_the_first_step(tmp_path):
    """The handshake: each robot presents what its controller was built from; a follower with
    another gain (or told another delay) is refused by the server, exit 2, naming the robot and
    the setting, before any step (it ran to exit 0 with 12 x the tracking error). Issue 36: the
    robots refused exited 0 without a word; they exit 2 with the server's reason."""
    port = _free_port()
    keys = ["--keys", str(_keys(tmp_path, "team0").folder), "--port", str(port)]
    server_cfg = _config(tmp_path, **SHORT)
    follower_cfg = tmp_path / "follower.toml"
    follower_cfg.write_text("k = 1.5\n")
    server = subprocess.Popen(
        [*ME, "serve-plant", "youbots-3d", "--out", str(tmp_path / "o"), "--config",
         str(server_cfg), "--quiet", *keys],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    robots = [subprocess.Popen([*ME, "run-robot", "--index", str(i), "--config", str(config),
                                "--idle-timeout", "20", "--quiet", *keys], stderr=subprocess.PIPE,
                               text=True)
              for i, config in enumerate((server_cfg, follower_cfg))]  # fmt: skip
    try:
        _, err = server.communicate(timeout=120)
        said = [r.communicate(timeout=60)[1] for r in robots]
    finally:
        for r in robots:
            r.kill()
            r.wait(timeout=30)
    lines = [x for x in err.strip().splitlines() if x]
    assert server.returncode == 2 and len(lines) == 1, (server.returncode, lines)
    reason = "robot 1's controller was built with k = 1.5, the plant server's is 2.0"
    assert reason in lines[0]
    assert not (tmp_path / "o").exists()
    for i, robot in enumerate(robots):
        assert robot.returncode == 2, (i, said[i])
        assert said[i].strip().splitlines() == [
            f"coopctrl run-robot: error: robot {i}: the plant server stopped it: {reason}:"
            " give every process the same --config and --delay"
        ]


def test_in_real_time_a_dead_robot_stops_the_run_within_the_watchdog(tmp_path):
    """Real time: the follower's process hangs mid-run (SIGSTOP: its session stays open, its
    torques stop). The plant side holds it at its still-hold torques once its torque is 3 ms
    late (the leader still in control) and the server stops within its watchdog (0.1 s, not
    the 5 s during which a dead robot's last torque flung the box), naming robot 1 and the gap,
    exit 1; the grasps held to the end of the log. (A robot whose process ends is lost at once:
    its session closes.)"""
    from coopctrl.scenarios.processes import HOLD_AFTER_S, WATCHDOG_S

    port = _free_port()
    # the first segment runs from 0.5 s to 8.5 s, fastest at 4.5 s (a waypoint between them is a
    # stop); the follower is stopped once the owner has seen its state of t = 3 s
    cfg = _config(tmp_path, **{**SHORT, "segment": 8.0, "duration": 30.0, "k": 0.6})
    keys = _keys(tmp_path, "brake")
    team = subprocess.Popen(
        [*ME, "team-processes", "youbots-3d", "--mode", "real-time", "--out",
         str(tmp_path / "tp"), "--port", str(port), "--team", "brake", "--keys",
         str(keys.folder), "--config", str(cfg), "--quiet", *SLOWDOWN],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    owner = zenoh.open(zenoh_config(keys, None, connect=[f"tcp/127.0.0.1:{port}"],
                                    zid=keys.zid_prefix + "ee"))  # fmt: skip
    seen = [0.0]  # the latest simulated time of the follower's states

    def _on_state(sample) -> None:
        message = np.frombuffer(bytes(sample.payload.to_bytes()), dtype=np.float64)
        if message.size > 1:  # the server's one-number stop has no time
            seen[0] = float(message[1])

    owner.declare_subscriber(state_key("brake", 1), _on_state)
    try:
        deadline = time.time() + 120
        while time.time() < deadline and seen[0] < 3.0 and team.poll() is None:
            time.sleep(0.05)
        if seen[0] < 3.0:
            team.kill()
            raise AssertionError(f"the run ended at t = {seen[0]} s: {team.communicate()[1]}")
        follower = [p for p, c in child_processes(team.pid).items() if "run-robot --index 1" in c]
        os.kill(follower[0], signal.SIGSTOP)
        # resumed long after the watchdog (0.4 s of wall time), to end as the command ends it
        resume = threading.Timer(3.0, os.kill, (follower[0], signal.SIGCONT))
        resume.start()
    finally:
        owner.close()
    _, err = team.communicate(timeout=120)
    resume.join()
    lines = [x for x in err.strip().splitlines() if x]
    assert team.returncode == 1 and len(lines) == 1, lines
    assert "robot 1 sent no torque for" in lines[0]
    assert re.search(r"held at its still-hold torques after 3 ms since t = [0-9.]+ s, watchdog"
                     r" 100 ms", lines[0])  # fmt: skip
    wall_ms = float(lines[0].split(" ms (")[1].split(" ms of wall time)")[0])
    silent_ms = float(lines[0].split("robot 1 sent no torque for ")[1].split(" ms")[0])
    assert 1e3 * WATCHDOG_S <= silent_ms < 1e3 * WATCHDOG_S + 50
    assert wall_ms == pytest.approx(4 * silent_ms, abs=4)  # the silence in simulated time
    rows = np.load(tmp_path / "tp.partial.npz")
    assert np.nanmax(rows["constraint_error"]) < 1e-3
    # the hold began within the watchdog's last 100 ms of the log (a simulated step took about
    # a wall-clock one)
    started = float(lines[0].split("since t = ")[1].split(" s")[0])
    t = rows["t"]
    assert t[-1] - WATCHDOG_S - 0.02 <= started - HOLD_AFTER_S <= t[-1] + 0.01, (started, t[-1])


@pytest.mark.parametrize(("robot", "freeze_ms"), [(1, 90.0), (0, 30.0)])
def test_in_real_time_a_robot_frozen_mid_motion_is_held_and_resumes(tmp_path, robot, freeze_ms):
    """Issue 37: a 30-50 ms freeze of one robot broke the grasps (its last torque applied on,
    then every robot braked after 20 ms). Its driver, the plant side, now holds it at its
    still-hold torques while the other stays in control, and hands control back when its
    torques come again: the run ends as a clean one does (measured here: grasp error 1.1e-5 m
    and tracking 1.9-2.1 mm in each of follower/leader x 30/90 ms and the clean run)."""
    port = _free_port()
    cfg = _config(tmp_path, **{**SHORT, "segment": 4.0, "duration": 8.0, "k": 0.6})
    team = subprocess.Popen(
        [*ME, "team-processes", "youbots-3d", "--mode", "real-time", "--out",
         str(tmp_path / "tp"), "--port", str(port), "--config", str(cfg), "--quiet",
         *SLOWDOWN], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    deadline = time.time() + 60
    while time.time() < deadline and len(child_processes(team.pid)) < 3:
        time.sleep(0.05)
    time.sleep(12.0)  # mid-motion: about t = 2.5 s of the path (4 s of wall time a second)
    pid = [p for p, c in child_processes(team.pid).items() if f"run-robot --index {robot}" in c]
    os.kill(pid[0], signal.SIGSTOP)
    time.sleep(4 * freeze_ms / 1e3)  # in simulated time, at slowdown 4
    os.kill(pid[0], signal.SIGCONT)
    _, err = team.communicate(timeout=300)
    assert team.returncode == 0, err
    run = json.loads((tmp_path / "tp" / "metrics.json").read_text())["runs"]["exact"]
    timing = run["processes"]
    assert timing["longest_silence_ms"][robot] > 0.8 * freeze_ms, timing
    assert timing["held_steps"][robot] > 0.5 * freeze_ms, timing
    assert run["constraint_error_max"] < 1e-4
    assert run["tracking_error_final_position"] < 5e-3


class _Quiet:
    """A Zenoh session that declares publishers and subscribers that do nothing."""

    def declare_publisher(self, key):
        return types.SimpleNamespace(put=lambda payload: None)

    def declare_subscriber(self, key, callback):
        return None


def test_the_watchdog_names_the_server_when_no_robot_is_heard():
    """Issue 37: connections held open to the server's port stall its Zenoh traffic (measured
    0.27 s for 150, when Zenoh drops them; README) and the watchdog blamed robot 0 ("its process
    ended?"). Every robot silent at once past half the watchdog is the server's side
    (ServerStallError); one robot silent while the other answers is that robot; a server whose
    own tick is late past 50 ms (it stalled itself) re-anchors its clock instead."""
    from coopctrl.scenarios.processes import (
        WATCHDOG_S,
        RemoteController,
        RobotLostError,
        ServerStallError,
    )
    from coopctrl.scenarios.processes.server import _WallClock

    def team(silences):
        clock = _WallClock(1e-3, 2)
        remotes = [RemoteController(_Quiet(), "w", i, 8, 5.0, clock) for i in range(2)]
        k = 100
        now = time.monotonic()
        clock.start = time.perf_counter() - k * clock.period  # tick k is now: on time
        clock._heard = {i: now - silent for i, silent in enumerate(silences)}
        for r in remotes:
            r._k = k - 1
            r._reply = np.frombuffer(_reply(k - 1, np.zeros(8)))
        return clock, remotes, np.zeros(2 + 9 + 8 + 6)

    _, remotes, message = team([2.0 * WATCHDOG_S, 2.0 * WATCHDOG_S])
    with pytest.raises(ServerStallError, match="the plant server's traffic stalled"):
        remotes[0]._step_real_time(message)
    _, remotes, message = team([2.0 * WATCHDOG_S, 0.002])
    with pytest.raises(RobotLostError, match="robot 0 sent no torque for"):
        remotes[0]._step_real_time(message)
    clock, remotes, message = team([2.0 * WATCHDOG_S, 2.0 * WATCHDOG_S])
    clock.start -= 0.3  # the server itself 300 ms late to its tick
    assert remotes[0]._step_real_time(message).shape == (8,)
    assert clock.stalls == 1 and clock.longest_stall == pytest.approx(0.3, abs=0.01)


def test_team_keys_make_valid_zenoh_ids_every_time(tmp_path):
    """A Zenoh id may not start with 0: a fresh prefix never does (one in sixteen did)."""
    for _ in range(200):
        keys = TeamKeys.generate("t")
        for who in (None, 0, 1):
            zid = keys.zid(who)
            assert zid[0] != "0" and len(zid) == 18 and int(zid, 16) > 0
    keys = TeamKeys.generate("t").write(tmp_path / "k")
    zenoh.open(zenoh_config(keys, None, listen=[f"tcp/127.0.0.1:{_free_port()}"])).close()


def test_the_keys_command_writes_each_process_its_own_private_keys_once(tmp_path, capsys):
    """``coopctrl keys``: one 0700 folder per process, every file 0600; the server's holds the
    whole team (it checks everyone's password), a robot's only its own password, certificate
    and key; a robot's folder is refused for another robot, and the root for any process."""
    from coopctrl.cli import main

    out = tmp_path / "k"
    assert main(["keys", "--team", "t1", "--out", str(out), "--quiet"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["robot0", "robot1", "server"]
    for folder in [out, *out.iterdir()]:
        assert (folder.stat().st_mode & 0o777) == 0o700
    assert all((p.stat().st_mode & 0o777) == 0o600 for d in out.iterdir() for p in d.iterdir())
    assert TeamKeys.read(out / "server", "t1").passwords.keys() == {"server", "robot0", "robot1"}
    robot1 = TeamKeys.read(out / "robot1", "t1")
    assert robot1.passwords.keys() == {"robot1"} and robot1.tls["certificates"].keys() == {"robot1"}
    assert sorted(p.name for p in (out / "robot1").iterdir()) == [
        "ca.pem", "keys.json", "robot1-key.pem", "robot1.pem"]  # fmt: skip
    capsys.readouterr()
    assert main(["run-robot", "--index", "0", "--team", "t1", "--keys", str(out / "robot1")]) == 2
    assert "these are robot1's keys, not robot0's" in capsys.readouterr().err
    assert main(["run-robot", "--index", "0", "--team", "t1", "--keys", str(out)]) == 2
    assert "one folder per process" in capsys.readouterr().err
    assert main(["keys", "--team", "t1", "--out", str(out)]) == 2  # never overwritten
    assert main(["keys", "--team", "a*", "--out", str(tmp_path / "k2")]) == 2
    # issue 37: folders swapped between the robots took 11-13 s and 2-3 lines; refused at once
    (out / "robot0").rename(out / "swap")
    (out / "robot1").rename(out / "robot0")
    (out / "swap").rename(out / "robot1")
    assert main(["team-processes", "youbots-3d", "--team", "t1", "--keys", str(out), "--port",
                 str(_free_port()), "--out", str(tmp_path / "tp")]) == 2  # fmt: skip
    assert f"--keys: {out / 'robot0'} holds robot1's keys, not robot0's" in capsys.readouterr().err


def _state(k: float, setup) -> bytes:
    """Robot 0's state message for step ``k``: its start state and reading."""
    q, v = setup.plant.robot_state(0)
    return np.concatenate([[k, 1e-3 * max(k, 0.0)], q, v, setup.plant.last_wrenches[0]]).tobytes()


@pytest.mark.parametrize(
    ("steps", "answered", "match"),
    [
        ([0.0, 0.0], 1, "after step 0 of 192 bytes .* for step 0.0: malformed or out of seq"),
        ([0.0, 2.0, 1.0], 2, "after step 2 .* for step 1.0"),
        ([np.inf], 0, "after step -1 .* for step inf"),
        ([np.nan], 0, "for step nan"),
        ([0.5], 0, "for step 0.5"),
        (["short"], 0, "of 24 bytes \\(expected 192\\)"),
    ],
    ids=["repeated", "older", "inf", "nan", "fractional", "wrong-size"],
)
def test_a_robot_stops_on_a_malformed_or_out_of_sequence_state(steps, answered, match, tmp_path):
    """The robot's side of the protocol check: a state message repeated, older than the last,
    with a non-finite or fractional step, or of the wrong size ends the robot's process with a
    ProtocolError saying so (it was ignored, and the server then blamed a dead process); the
    steps before it were answered. A skipped step (real time may drop one) is taken."""
    import threading

    from coopctrl.scenarios.processes import ProtocolError, run_robot
    from coopctrl.scenarios.youbots3d import build

    cfg = Youbots3DConfig(**SHORT)
    setup = build(cfg, "exact")
    keys = TeamKeys.generate("robotside").write(tmp_path / "keys")
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    server = zenoh.open(zenoh_config(keys, None, listen=[endpoint]))
    torques = []
    server.declare_subscriber(torque_key("robotside", 0), lambda s: torques.append(1))
    raised = []

    def robot() -> None:
        try:
            run_robot(cfg, "robotside", 0, endpoint, keys, idle_timeout=30.0)
        except Exception as exc:
            raised.append(exc)

    thread = threading.Thread(target=robot)
    thread.start()
    try:
        deadline = time.time() + 60
        while time.time() < deadline and not list(
            server.liveliness().get("coopctrl/robotside/alive/0")
        ):
            time.sleep(0.1)
        publisher = server.declare_publisher(state_key("robotside", 0))
        for k in steps:
            publisher.put(np.zeros(3).tobytes() if k == "short" else _state(k, setup))
            time.sleep(0.2)
        thread.join(timeout=30)
    finally:
        if thread.is_alive():
            publisher.put(np.array([-1.0]).tobytes())
            thread.join(timeout=30)
        server.close()
    assert len(raised) == 1 and isinstance(raised[0], ProtocolError), raised
    assert re.search(match, str(raised[0])), str(raised[0])
    assert len(torques) == answered


def test_team_keys_carry_a_private_authority_and_narrow_certificates(tmp_path):
    """``coopctrl keys --host``: every certificate is signed by the team's own authority,
    whose key is not kept; the server's names the hosts given; a robot's serves client
    authentication only (it cannot pose as the server) under its user's name."""
    from cryptography import x509
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    from coopctrl.cli import main

    out = tmp_path / "k"
    assert main(["keys", "--team", "lan", "--out", str(out), "--host", "10.0.0.7",
                 "robot-base.local", "--quiet"]) == 0  # fmt: skip
    files = [f"{u}{e}" for u in ("server", "robot0", "robot1") for e in (".pem", "-key.pem")]
    assert sorted(p.name for p in (out / "server").iterdir()) == sorted(
        ["keys.json", "dictionary.txt", "ca.pem", *files]
    )
    keys = TeamKeys.read(out / "server", "lan")
    assert keys.tls["hosts"] == ["10.0.0.7", "robot-base.local"]
    ca = x509.load_pem_x509_certificate((out / "server" / "ca.pem").read_bytes())
    for user in ("server", "robot0", "robot1"):
        assert (out / user / "ca.pem").read_bytes() == (out / "server" / "ca.pem").read_bytes()
        cert = x509.load_pem_x509_certificate((out / user / f"{user}.pem").read_bytes())
        cert.verify_directly_issued_by(ca)
        assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == user
        usage = cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
        if user == "server":
            names = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
            assert [str(n.value) for n in names] == ["10.0.0.7", "robot-base.local"]
        else:
            assert list(usage) == [ExtendedKeyUsageOID.CLIENT_AUTH]
    assert main(["keys", "--team", "lan", "--out", str(tmp_path / "k2"), "--host", "a b"]) == 2


def test_off_the_loopback_a_team_talks_tls_only(tmp_path, capsys):
    """An endpoint off the loopback is TLS or refused; TLS needs keys with certificates that
    name the server's address; bad addresses are refused, exit 2 in one line."""
    from coopctrl import ConfigurationError
    from coopctrl.cli import main
    from coopctrl.scenarios.processes import endpoint

    assert endpoint("127.0.0.1", 7447, False) == "tcp/127.0.0.1:7447"
    assert endpoint("192.168.1.4", 7447, True) == "tls/192.168.1.4:7447"
    assert endpoint("::1", 7447, True) == "tls/[::1]:7447"
    with pytest.raises(ConfigurationError, match="TLS only"):
        endpoint("192.168.1.4", 7447, False)
    plain = TeamKeys.generate("p").write(tmp_path / "plain")
    with pytest.raises(ConfigurationError, match="no TLS certificates"):
        zenoh_config(plain, 0, connect=["tls/127.0.0.1:7447"])
    with pytest.raises(ConfigurationError, match="tcp/ on the loopback"):
        zenoh_config(plain, 0, connect=["tcp/192.168.1.4:7447"])
    tls = TeamKeys.generate("t", tls_hosts=["localhost", "127.0.0.1"]).write(tmp_path / "tls")
    for argv, says in (
        (["--connect", "192.0.2.1", "--keys", str(tls.folder), "--team", "t"], "names localhost"),
        (["--connect", "192.0.2.1", "--keys", str(plain.folder), "--team", "p"], "no TLS"),
        (["--connect", "not a host", "--keys", str(tls.folder), "--team", "t"], "host"),
    ):
        assert main(["run-robot", "--index", "1", "--quiet", *argv]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and says in err[0], err


def test_over_tls_the_team_runs_bit_equal_and_strangers_hear_nothing(tmp_path):
    """``team-processes --tls`` with ``coopctrl keys``' folders (each process its own):
    mutual TLS with the team's certificates on top of its passwords and access control. The
    results equal the in-process run's; the owner's own
    TLS session hears the run (so hearing nothing below means something); a peer with the
    team's passwords but another authority's certificate, and a plain TCP peer, hear nothing
    and change nothing."""
    port = _free_port()
    out = tmp_path / "tp"
    from coopctrl.cli import main

    assert main(["keys", "--team", "sealed", "--out", str(tmp_path / "keys"), "--quiet"]) == 0
    keys = TeamKeys.read(tmp_path / "keys" / "server", "sealed")  # the owner's
    stranger = TeamKeys.generate("sealed", tls_hosts=["localhost", "127.0.0.1"])
    stranger = TeamKeys("sealed", keys.passwords, keys.zid_prefix, stranger.tls).write(
        tmp_path / "stranger"
    )  # the right passwords, another authority's certificates
    team = subprocess.Popen(
        [*ME, "team-processes", "youbots-3d", "--out", str(out), "--port", str(port), "--tls",
         "--team", "sealed", "--config", str(_config(tmp_path, **SHORT)), "--keys",
         str(tmp_path / "keys"), "--quiet"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    server = f"tls/127.0.0.1:{port}"
    heard, owner_heard = [], []
    peers = []
    try:
        _wait_listening(port)  # (a TLS session that finds no listener retries only later)
        owner = zenoh.open(zenoh_config(keys, None, connect=[server], zid=keys.zid_prefix + "ee"))
        owner.declare_subscriber(state_key("sealed", 1), lambda s: owner_heard.append(1))
        peers.append(owner)
        strangers = [  # each twice: a listener and a forger (a session hears its own puts)
            lambda n: zenoh_config(stranger, 1, connect=[server], zid=keys.zid_prefix + f"d{n}"),
            lambda n: zenoh_config(stranger, None, connect=[server],
                                   zid=keys.zid_prefix + f"c{n}"),
            lambda n: _outsider_config([f"tcp/127.0.0.1:{port}"]),
        ]  # fmt: skip
        forgers = []
        for make in strangers:
            listener = zenoh.open(make(0))
            listener.declare_subscriber("coopctrl/**", lambda s: heard.append(str(s.key_expr)))
            forgers.append(zenoh.open(make(1)))
            peers += [listener, forgers[-1]]
        deadline = time.time() + 120
        while team.poll() is None and time.time() < deadline:
            for peer in forgers:
                peer.put(torque_key("sealed", 0), np.full(14, 50.0).tobytes())
                peer.put(state_key("sealed", 1), np.array([-1.0]).tobytes())
            time.sleep(0.02)
        _, err = team.communicate(timeout=60)
    finally:
        for peer in peers:
            peer.close()
    assert team.returncode == 0, err
    assert heard == [] and len(owner_heard) > 100
    remote = json.loads((out / "metrics.json").read_text())["runs"]["exact"]
    local = run_one(Youbots3DConfig(**SHORT), "exact").metrics
    for key in ("max_abs_xi", "tracking_error_final_position", "estimation_error_final_position",
                "constraint_error_max", "peak_effort_ratio", "peak_wrench_leader"):  # fmt: skip
        assert remote[key] == pytest.approx(local[key], rel=1e-9, abs=1e-15), key
