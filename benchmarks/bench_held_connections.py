"""What TCP connections held open to a team's server port do to its traffic: the round trip of
the team's sessions (a server and a robot-like pong in another process, the project's
:func:`zenoh_config`) at 1 kHz, while ``n`` silent connections are opened to the server's port
and left until Zenoh drops them at its accept timeout.

For each ``n`` the JSON gives the round trips' statistics and the longest stall (the largest
round trip) with when it came after the connections were opened: Zenoh drops them
``accept_timeout`` later, and the stall comes then. Nobody authenticates on the held
connections: this is what anyone who can reach the port can do.

    .venv/bin/python benchmarks/bench_held_connections.py [--quick] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import zenoh
from _timing import _stats, machine, write_json

from coopctrl.scenarios.processes import TeamKeys, zenoh_config

TEAM = "held"
STATE, TORQUE = f"coopctrl/{TEAM}/robot/0/state", f"coopctrl/{TEAM}/robot/0/torque"

# the pong: robot 0's session, answering each state with its payload
_PONG = """
import sys, time
import zenoh
from coopctrl.scenarios.processes import TeamKeys, zenoh_config
keys = TeamKeys.read(sys.argv[1], "held")
session = zenoh.open(zenoh_config(keys, 0, connect=[sys.argv[2]]))
answer = session.declare_publisher("coopctrl/held/robot/0/torque")
session.declare_subscriber("coopctrl/held/robot/0/state", lambda s: answer.put(s.payload))
print("up", flush=True)
sys.stdin.read()
session.close()
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def measure(n_held: int, accept_timeout_ms: int, seconds: float) -> dict:
    """Round trips at 1 kHz for ``seconds``, ``n_held`` connections opened after 1 s."""
    with tempfile.TemporaryDirectory(prefix="coopctrl-bench-held-") as folder:
        return _measure(TeamKeys.generate(TEAM).write(Path(folder) / "keys"), n_held,
                        accept_timeout_ms, seconds)  # fmt: skip


def _measure(keys: TeamKeys, n_held: int, accept_timeout_ms: int, seconds: float) -> dict:
    port = _free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    config = zenoh_config(keys, None, listen=[endpoint])
    config.insert_json5("transport/unicast/accept_timeout", json.dumps(accept_timeout_ms))
    server = zenoh.open(config)
    pong = subprocess.Popen([sys.executable, "-c", _PONG, str(keys.folder), endpoint],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)  # fmt: skip
    try:
        if pong.stdout.readline().strip() != "up":
            raise RuntimeError("the pong process did not come up")
        answered = threading.Event()
        server.declare_subscriber(TORQUE, lambda s: answered.set())
        state = server.declare_publisher(STATE)
        payload = np.zeros(24).tobytes()
        time.sleep(0.5)
        held: list[socket.socket] = []
        trips, times = [], []
        start = time.perf_counter()
        opened = None
        while time.perf_counter() - start < seconds:
            now = time.perf_counter()
            if opened is None and now - start > 1.0:
                held = [socket.create_connection(("127.0.0.1", port)) for _ in range(n_held)]
                opened = time.perf_counter()
            answered.clear()
            state.put(payload)
            late = not answered.wait(2.0)
            trips.append(2.0 if late else time.perf_counter() - now)
            times.append(now)
            time.sleep(max(0.0, 1e-3 - (time.perf_counter() - now)))
        for connection in held:
            connection.close()
    finally:
        try:
            pong.communicate(input="", timeout=30)
        finally:
            pong.kill()
            server.close()
    trips_us = np.array(trips) * 1e6
    worst = int(np.argmax(trips_us))
    return {
        "held": n_held,
        "accept_timeout_ms": accept_timeout_ms,
        "round_trip_us": _stats(trips_us),
        "longest_stall_ms": float(trips_us[worst] / 1e3),
        "stall_after_opening_s": None if opened is None else float(times[worst] - opened),
        "round_trips_over_10_ms": int(np.sum(trips_us > 1e4)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="a 1 s accept timeout, 0 and 20")
    parser.add_argument("--json", default="results/bench_held_connections.json")
    args = parser.parse_args()
    if args.quick:
        rows = [measure(n, 1000, 3.5) for n in (0, 20)]
    else:
        rows = [measure(n, 10000, 13.0) for n in (0, 10, 50, 150)]
    write_json(args.json, {**machine(), "rows": rows})
    for row in rows:
        print(f"{row['held']:4d} held: longest stall {row['longest_stall_ms']:7.1f} ms"
              f" ({row['stall_after_opening_s']} s after opening), median round trip"
              f" {row['round_trip_us']['median']:.0f} us")  # fmt: skip


if __name__ == "__main__":
    main()
