"""The round trip of one process per robot against a bare Zenoh ping-pong of the same payloads,
measured in one run on one machine.

* **bare**: two plain Zenoh peers on loopback (no authentication, no access control, Zenoh's
  defaults); the pong process answers each state-sized message (2 + nq + nv + 6 floats) with a
  torque-sized one (``protocol.TORQUE``: 20 + nv floats) at once. Back to back, and paced at 1 kHz.
* **bare, low latency**: the same with Zenoh's low-latency transport, which the team's
  sessions use (:func:`zenoh_config`).
* **secured**: the same ping-pong with the team's sessions (:func:`zenoh_config`: user and
  password, the server's access control, the low-latency transport).
* **secured over TLS**: the same over mutual TLS with the team's certificates (what a LAN
  takes; here on loopback).
* **secured + law**: the pong answers each message as a robot process does, in the leader's
  one compiled call (``ControlStep.answer``: its own robot's state at the start of the path,
  the step number and time advancing), and times that call: the robot's work, woken by a
  message (``law_us``), and back to back in one process (``law_us``'s ``warm``).
* **project**: ``coopctrl team-processes youbots-3d`` over TCP (``--port``; lockstep: back to
  back, the plant step between; real time: 1 kHz; lockstep over TLS) and over its one-machine
  default, a Unix socket (lockstep and real time), its own ``round_trip_us`` (the robot's
  control law included).

    .venv/bin/python benchmarks/bench_processes.py [--quick] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import zenoh
from _timing import _stats, machine, time_calls, write_json

from coopctrl.robots import load_robot
from coopctrl.scenarios.processes import (
    LOOPBACK_HOSTS,
    TeamKeys,
    state_key,
    torque_key,
    zenoh_config,
)
from coopctrl.scenarios.processes.protocol import STATE, TORQUE, fields
from coopctrl.scenarios.processes.transport import _peer_config

TEAM = "bench"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def pong(endpoint: str, keys_folder: str, reply_floats: int, law: bool, low_latency: bool,
         law_times: str) -> None:  # fmt: skip
    """The answering process: each message on robot 0's state key is answered at once (if
    ``law``, by the leader's compiled step, whose durations [us] go to ``law_times``)."""
    if keys_folder:
        session = zenoh.open(zenoh_config(TeamKeys.read(keys_folder, TEAM), 0, connect=[endpoint]))
    else:
        session = zenoh.open(_peer_config(connect=[endpoint], low_latency=low_latency))
    publisher = session.declare_publisher(torque_key(TEAM, 0))
    reply = np.zeros(reply_floats).tobytes()
    done, durations = [], []
    if law:
        controller, message, dt = _leader_at_start()

    def answer(sample) -> None:
        raw = sample.payload.to_bytes()
        if len(raw) == 8:
            done.append(1)
        elif law:
            message[0] += 1.0
            message[1] += dt
            start = time.perf_counter_ns()
            torque_message, _ = controller._answer_message(message.tobytes(), message[0] - 1.0)
            durations.append(time.perf_counter_ns() - start)
            publisher.put(torque_message)
        else:
            publisher.put(reply)

    session.declare_subscriber(state_key(TEAM, 0), answer)
    token = session.liveliness().declare_token(f"coopctrl/{TEAM}/alive/0")
    while not done:
        time.sleep(0.05)
    token.undeclare()
    session.close()
    if law:
        np.save(law_times, np.array(durations) / 1e3)


def _leader_at_start():
    """The two-youBot leader after its first step (so that the next ones take its compiled
    call), the state message of that step as the plant server packs it, and the period [s]."""
    from coopctrl.scenarios.youbots3d import Youbots3DConfig, build, build_controller

    cfg = Youbots3DConfig()
    controller = build_controller(cfg, "exact", 0)
    plant = build(cfg, "exact").plant
    (q, v), F = plant.robot_state(0), plant.last_wrenches[0]
    controller.step(0.0, q, v, F)
    return controller, np.concatenate([[0.0, 0.0], q, v, F]), cfg.dt


def law_warm(n: int) -> dict:
    """The leader's compiled call [us] back to back in this process (warm caches)."""
    controller, message, dt = _leader_at_start()

    def call() -> None:
        message[0] += 1.0
        message[1] += dt
        controller._answer_message(message.tobytes(), message[0] - 1.0)

    return time_calls(call, n=n, warmup=n // 10)


def ping_pong(
    keys: TeamKeys | None, state_floats: int, reply_floats: int, n: int, law: bool = False,
    tls: bool = False, low_latency: bool = False,
) -> dict:  # fmt: skip
    """Round trips [us] back to back and paced at 1 kHz, the answering process in another
    process; ``keys``: the team's secured sessions (over mutual TLS with ``tls``), ``None``:
    plain ones (with Zenoh's low-latency transport if ``low_latency``); with ``law``, also
    ``"law_us"``: the durations of the pong's control steps [us], both ways paced."""
    endpoint = f"{'tls' if tls else 'tcp'}/127.0.0.1:{_free_port()}"
    if keys is None:
        session = zenoh.open(_peer_config(listen=[endpoint], low_latency=low_latency))
    else:
        session = zenoh.open(zenoh_config(keys, None, listen=[endpoint]))
    folder = "" if keys is None else str(keys.folder)
    law_times = Path(tempfile.mkdtemp()) / "law_us.npy"
    child = subprocess.Popen([sys.executable, __file__, "--pong", endpoint, folder,
                              str(reply_floats), str(int(law)), str(int(low_latency)),
                              str(law_times)])  # fmt: skip
    try:
        while not list(session.liveliness().get(f"coopctrl/{TEAM}/alive/0")):
            time.sleep(0.05)
        subscriber = session.declare_subscriber(torque_key(TEAM, 0))  # a FIFO channel
        publisher = session.declare_publisher(state_key(TEAM, 0))
        message = np.zeros(state_floats)
        out = {}
        for name, period in (("back_to_back", 0.0), ("at_1khz", 1e-3)):
            samples = np.empty(n)
            start = time.perf_counter()
            for i in range(-n // 10, n):  # a tenth for warm-up
                if period:
                    while time.perf_counter() < start + (i + n // 10) * period:
                        pass
                message[0] = i
                sent = time.perf_counter_ns()
                publisher.put(message.tobytes())
                subscriber.recv()
                if i >= 0:
                    samples[i] = (time.perf_counter_ns() - sent) / 1e3
            out[name] = _stats(samples)
        publisher.put(np.zeros(1).tobytes())
    finally:
        child.wait(timeout=30)
        session.close()
    try:
        if law:  # each pace's warm-up (a tenth), then its n round trips
            durations = np.load(law_times).reshape(2, -1)[:, -n:]
            out["law_us"] = {"back_to_back": _stats(durations[0]), "at_1khz": _stats(durations[1])}
    finally:
        shutil.rmtree(law_times.parent)
    return out


def project(mode: str, duration: float, tls: bool = False, unix: bool = False) -> dict:
    """``coopctrl team-processes`` on a shortened path (over TLS with ``tls``, over its Unix
    socket with ``unix``, else over TCP): its metrics' round trip [us]. A real-time run that
    fails (a machine that cannot answer within the millisecond breaks the grasps) is reported
    as ``{"failed": its line}``; lockstep must pass."""
    with tempfile.TemporaryDirectory() as tmp:
        cfg = Path(tmp) / "cfg.toml"
        # the real-time loop needs k under 0.9 of its edge, 0.70 (README: processes)
        # real time on a slower path (its deadline misses can break a fast one's grasps here)
        path = ("segment = 4.0\ntravel_x = 0.15\ntravel_y = 0.05\nk = 0.6\n" if mode == "real-time"
                else "segment = 1.5\ntravel_x = 0.3\ntravel_y = 0.1\n")  # fmt: skip
        cfg.write_text(f"duration = {duration}\nhold = 0.5\n" + path)
        run = subprocess.run(
            [sys.executable, "-m", "coopctrl.cli", "team-processes", "youbots-3d", "--mode",
             mode, "--out", f"{tmp}/out", *([] if unix else ["--port", str(_free_port())]),
             "--config", str(cfg), "--quiet", *(["--tls"] if tls else [])],
            capture_output=True, text=True, check=mode != "real-time",
        )  # fmt: skip
        if run.returncode != 0:
            return {"failed": run.stderr.strip().splitlines()[-1]}
        metrics = json.loads(Path(f"{tmp}/out/metrics.json").read_text())["runs"]["exact"]
    return metrics["processes"]["round_trip_us"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer round trips, a shorter run")
    parser.add_argument("--json", default="results/bench_processes.json", help="where to write")
    parser.add_argument("--pong", nargs=6, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.pong:
        endpoint, folder, floats, law, low_latency, law_times = args.pong
        pong(endpoint, folder, int(floats), law == "1", low_latency == "1", law_times)
        return
    robot = load_robot("youbot")
    state_floats = fields(STATE, robot.nq, robot.nv)["size"]
    reply_floats = fields(TORQUE, robot.nq, robot.nv)["size"]
    n = 500 if args.quick else 5000
    with tempfile.TemporaryDirectory() as tmp:
        keys = TeamKeys.generate(TEAM, tls_hosts=LOOPBACK_HOSTS).write(Path(tmp) / "keys")
        bare = ping_pong(None, state_floats, reply_floats, n)
        bare_low_latency = ping_pong(None, state_floats, reply_floats, n, low_latency=True)
        secured = ping_pong(keys, state_floats, reply_floats, n)
        secured_tls = ping_pong(keys, state_floats, reply_floats, n, tls=True)
        with_law = ping_pong(keys, state_floats, reply_floats, n, law=True)
    law = {**with_law.pop("law_us"), "warm": law_warm(n)}
    duration = 2.0 if args.quick else 5.0
    lockstep, real_time = project("lockstep", duration), project("real-time", duration)
    lockstep_tls = project("lockstep", duration, tls=True)
    lockstep_unix = project("lockstep", duration, unix=True)
    real_time_unix = project("real-time", duration, unix=True)
    result = {
        **machine(),
        "payload_floats": {"state": state_floats, "torque": reply_floats},
        "bare_us": bare,
        "bare_low_latency_us": bare_low_latency,
        "secured_us": secured,
        "secured_tls_us": secured_tls,
        "secured_with_law_us": with_law,
        "law_us": law,
        "project_us": {
            "lockstep": lockstep,
            "real_time": real_time,
            "lockstep_tls": lockstep_tls,
            "lockstep_unix": lockstep_unix,
            "real_time_unix": real_time_unix,
        },
        "project_over_bare": {
            "lockstep": lockstep["median"] / bare["back_to_back"]["median"],
            "real_time": _ratio(real_time, bare["at_1khz"]),
        },
        "project_unix_over_bare": {  # the bare ping-pong over TCP: a Unix socket is no slower
            "lockstep": lockstep_unix["median"] / bare["back_to_back"]["median"],
            "real_time": _ratio(real_time_unix, bare["at_1khz"]),
        },
        "project_over_bare_low_latency": {
            "lockstep": lockstep["median"] / bare_low_latency["back_to_back"]["median"],
            "real_time": _ratio(real_time, bare_low_latency["at_1khz"]),
        },
        "project_over_secured_with_law": {
            "lockstep": lockstep["median"] / with_law["back_to_back"]["median"],
            "real_time": _ratio(real_time, with_law["at_1khz"]),
        },
        "secured_over_bare": secured["back_to_back"]["median"] / bare["back_to_back"]["median"],
    }
    write_json(args.json, result)
    for name, value in (("bare back to back", bare["back_to_back"]),
                        ("bare at 1 kHz", bare["at_1khz"]),
                        ("bare low latency b2b", bare_low_latency["back_to_back"]),
                        ("bare low latency 1 kHz", bare_low_latency["at_1khz"]),
                        ("secured back to back", secured["back_to_back"]),
                        ("secured at 1 kHz", secured["at_1khz"]),
                        ("secured TLS b2b", secured_tls["back_to_back"]),
                        ("secured TLS 1 kHz", secured_tls["at_1khz"]),
                        ("secured + law b2b", with_law["back_to_back"]),
                        ("secured + law 1 kHz", with_law["at_1khz"]),
                        ("its law, b2b", law["back_to_back"]),
                        ("its law, 1 kHz", law["at_1khz"]),
                        ("the law, warm", law["warm"]),
                        ("project lockstep", lockstep),
                        ("project real time", real_time),
                        ("project lockstep TLS", lockstep_tls),
                        ("project lockstep Unix", lockstep_unix),
                        ("project real time Unix", real_time_unix)):  # fmt: skip
        if "failed" in value:
            print(f"{name:>22}: failed: {value['failed']}")
        else:
            print(f"{name:>22}: {value['median']:7.1f} us median, {value['p99']:7.1f} us p99")
    for name in (
        "project_over_bare",
        "project_unix_over_bare",
        "project_over_bare_low_latency",
        "project_over_secured_with_law",
    ):
        r = result[name]
        rt = "failed" if r["real_time"] is None else f"{r['real_time']:.2f} x"
        print(f"{name}: lockstep {r['lockstep']:.2f} x, real time {rt}")


def _ratio(project_us: dict, reference_us: dict) -> float | None:
    """The project's median over the reference's, ``None`` for a failed run."""
    return None if "failed" in project_us else project_us["median"] / reference_us["median"]


if __name__ == "__main__":
    main()
