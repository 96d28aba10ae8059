"""One process per robot over Eclipse Zenoh: a plant server and robot processes that talk only
to their own robot (``pip install 'coopctrl[processes]'``).

* **The plant server** (:func:`serve_plant`, ``coopctrl serve-plant``) steps the plant and, for
  each robot ``i``, publishes that robot's sensor sample on ``coopctrl/<team>/robot/<i>/state``
  (step, time, ``q_i``, ``v_i``, the wrist wrench ``d`` steps old) and takes its torques from
  ``coopctrl/<team>/robot/<i>/torque``. Lockstep: step k+1 waits for every robot's torque of
  step k, so a run is deterministic (and equals the in-process run to the bit).
* **A robot process** (:func:`run_robot`, ``coopctrl run-robot``) builds its controller from the
  offline constants only, subscribes to its own state key and nothing else, and publishes its
  torques (with its pose error, ``e/rho`` and fault flag, for the server's log).
* ``coopctrl team-processes`` starts the server and one process per robot, and ends them all.

Sessions are Zenoh peers with explicit ``tcp/127.0.0.1`` endpoints and multicast scouting off:
nothing leaves the loopback interface. Each session's Zenoh id says whose it is (robot ``i``:
``c0`` + ``i``, the server ``5e``), and its admin space is readable, so a third session can list
the keys every process subscribes to (the decentralization check of the tests).
"""

from __future__ import annotations

import contextlib
import json
import threading
import time
from pathlib import Path

import numpy as np

from ..errors import ConfigurationError, CoopCtrlError, SensorFaultError

__all__ = [
    "PROCESS_SCENARIOS",
    "MODES",
    "MAX_DELAY",
    "MAX_PORT",
    "TEAM_NAME",
    "RobotLostError",
    "zenoh_config",
    "robot_zid",
    "robot_endpoint",
    "state_key",
    "torque_key",
    "RemoteController",
    "serve_plant",
    "run_robot",
]

#: The scenarios that run as processes.
PROCESS_SCENARIOS = ("youbots-3d",)
#: The timing modes of the plant server.
MODES = ("lockstep", "real-time")
_STOP = -1.0  # a state message whose step is this ends a robot process
#: The largest readings' age a process team takes, ``--delay`` + ``--jitter`` [steps] (the
#: sampled loop's edge is below 1 from 4 steps on: the bound is for the memory and the design).
MAX_DELAY = 20
#: The largest server port: robot ``i`` listens on port + 1 + i.
MAX_PORT = 65533
#: A team's name: a plain key chunk, no Zenoh wildcards.
TEAM_NAME = r"[A-Za-z0-9_-]+"
_SERVER_ZID = "5e"


class RobotLostError(CoopCtrlError):
    """A robot process sent no torque in time (it died, or never started): a failure."""


def _zenoh():
    try:
        import zenoh
    except ImportError:
        raise ConfigurationError(
            "one process per robot needs eclipse-zenoh: pip install 'coopctrl[processes]'"
        ) from None
    return zenoh


def robot_zid(index: int) -> str:
    """The Zenoh id of robot ``index``'s session (hex)."""
    return f"c0{index:02x}"


def state_key(team: str, index: int) -> str:
    """Robot ``index``'s sensor samples."""
    return f"coopctrl/{team}/robot/{index}/state"


def torque_key(team: str, index: int) -> str:
    """Robot ``index``'s torques."""
    return f"coopctrl/{team}/robot/{index}/torque"


def zenoh_config(listen=(), connect=(), zid: str | None = None):
    """A Zenoh peer configuration on explicit loopback endpoints, multicast scouting off, the
    admin space readable."""
    zenoh = _zenoh()
    for endpoint in (*listen, *connect):
        if not endpoint.startswith("tcp/127.0.0.1:"):
            raise ConfigurationError(
                f"endpoint {endpoint!r}: only tcp/127.0.0.1:<port> endpoints are allowed"
            )
    config = zenoh.Config()
    config.insert_json5("mode", '"peer"')
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("scouting/gossip/enabled", "false")
    config.insert_json5("listen/endpoints", json.dumps(list(listen)))
    config.insert_json5("connect/endpoints", json.dumps(list(connect)))
    config.insert_json5("adminspace/enabled", "true")
    config.insert_json5("adminspace/permissions", '{"read": true, "write": false}')
    if zid is not None:
        config.insert_json5("id", json.dumps(zid))
    return config


class RemoteController:
    """The server's stand-in for a robot process: :meth:`step` publishes the robot's sample and
    waits for its torque; it carries what the runner logs (pose error, ``e/rho``, faults)."""

    sensing = "sampled"
    loop_gain = None
    wrench_filter = None

    def __init__(self, session, team: str, index: int, nv: int, timeout: float,
                 clock=None) -> None:  # fmt: skip
        from ..safety import Faults

        self.index, self.nv, self.timeout = index, nv, timeout
        self.clock = clock  # real time: the shared wall clock of the server's ticks
        self.misses = 0
        self.round_trips: list[float] = []
        self._sent: dict[int, float] = {}
        self.faults = Faults()
        self._pub = session.declare_publisher(state_key(team, index))
        self._reply = None
        self._ready = threading.Condition()
        self._sub = session.declare_subscriber(torque_key(team, index), self._on_torque)
        self._error = np.full(6, np.nan)
        self._xi = None
        self._k = -1

    def _on_torque(self, sample) -> None:
        raw = bytes(sample.payload.to_bytes())
        data = np.frombuffer(raw, dtype=np.float64) if len(raw) % 8 == 0 else np.empty(0)
        if data.size == 0 or not np.isfinite(data[0]):
            data = np.array([np.nan])  # malformed, for no known step: the step refuses it
        now = time.perf_counter()
        with self._ready:
            sent = self._sent.pop(int(data[0]), None) if np.isfinite(data[0]) else None
            if sent is not None:
                self.round_trips.append(now - sent)
            self._reply = data
            self._ready.notify()

    def step(self, t: float, q: np.ndarray, v: np.ndarray, wrench: np.ndarray) -> np.ndarray:
        """Send the sample of step k and return the robot's torque: for step k (lockstep), or
        in real time the latest one received by the tick (for step k-1 when on time; an older
        one is a deadline miss)."""
        self._k += 1
        message = np.concatenate([[self._k, t], q, v, wrench]).astype(np.float64)
        if self.clock is not None and self._k > 0:
            return self._step_real_time(message)
        deadline = time.monotonic() + self.timeout
        with self._ready:
            self._reply = None
            self._sent[self._k] = time.perf_counter()
            self._pub.put(message.tobytes())
            while not self._answers(self._k):
                left = deadline - time.monotonic()
                if left <= 0 or not self._ready.wait(left):
                    if self._answers(self._k):
                        break
                    raise RobotLostError(
                        f"robot {self.index} sent no torque for step {self._k} within"
                        f" {self.timeout:g} s (its process ended or never started)"
                    )
            reply = self._reply
        return self._unpack(reply)

    def _step_real_time(self, message: np.ndarray) -> np.ndarray:
        self.clock.wait_tick(self._k)
        with self._ready:
            reply = self._reply
            self._sent[self._k] = time.perf_counter()
            self._pub.put(message.tobytes())
        if reply[0] != self._k - 1:
            self.misses += 1
        if time.monotonic() - self.clock.last_reply(self) > self.timeout:
            raise RobotLostError(
                f"robot {self.index} sent no torque for {self.timeout:g} s (its process ended?)"
            )
        return self._unpack(reply)

    def _answers(self, k: int) -> bool:
        """Whether the last reply is the torque of step ``k`` or a malformed one."""
        return self._reply is not None and (np.isnan(self._reply[0]) or self._reply[0] == k)

    def _unpack(self, reply: np.ndarray) -> np.ndarray:
        n = self.nv
        if reply.shape != (1 + n + 6 + 6 + 1,) or not np.all(np.isfinite(reply[1 : 1 + n])):
            raise RobotLostError(f"robot {self.index} sent a malformed torque for step {self._k}")
        if self.clock is not None:
            self.clock.heard(self)
        self._error = reply[1 + n : 7 + n].copy()
        xi = reply[7 + n : 13 + n]
        self._xi = None if np.all(np.isnan(xi)) else xi.copy()
        self.faults.safe_mode = bool(reply[-1])
        if self.faults.safe_mode:
            self.faults.reason = "the robot process reported its safe mode"
        return reply[1 : 1 + n].copy()

    @property
    def last_error(self) -> np.ndarray:
        """The robot's pose error ``x_o (-) x_d`` of the last step."""
        return self._error

    def normalized_error(self):
        """The follower's ``e/rho`` of the last step (``None`` for the leader)."""
        return self._xi

    def stop(self) -> None:
        """End the robot process."""
        with contextlib.suppress(Exception):
            self._pub.put(np.array([_STOP]).tobytes())


class _WallClock:
    """The real-time mode's ticks: step k at ``start + k dt`` of wall time."""

    def __init__(self, dt: float) -> None:
        self.dt, self.start = dt, None
        self._heard: dict[int, float] = {}

    def wait_tick(self, k: int) -> None:
        if self.start is None:
            self.start = time.perf_counter() - k * self.dt
        delay = self.start + k * self.dt - time.perf_counter()
        if delay > 0:
            time.sleep(delay)

    def heard(self, remote) -> None:
        self._heard[remote.index] = time.monotonic()

    def last_reply(self, remote) -> float:
        return self._heard.get(remote.index, time.monotonic())


def serve_plant(cfg, team: str, listen: str, out_dir, robots_timeout: float = 60.0,
                step_timeout: float = 5.0, delay: int = 1, mode: str = "lockstep",
                jitter: int = 0):  # fmt: skip
    """Run the exact two-youBot run with the controllers in robot processes and
    write its results into ``out_dir`` (as ``coopctrl youbots-3d`` does, one run).

    Args:
        cfg: the scenario's settings (:class:`~coopctrl.scenarios.youbots3d.Youbots3DConfig`).
        team: the team's name in the keys.
        listen: the server's endpoint, ``tcp/127.0.0.1:<port>``.
        out_dir: where the results go.
        robots_timeout: how long to wait for the robot processes to come up [s].
        step_timeout: how long a robot may take to answer a step [s].
        delay: the readings' age in steps (the robots must be told the same).
        mode: ``"lockstep"`` (deterministic) or ``"real-time"`` (1 kHz wall clock, the latest
            torque applied: one more step of delay, so tell the robots ``delay + 1``).
        jitter: each reading up to this many steps older still (random, seeded): tell the
            robots ``delay + jitter`` (+1 in real time).

    Returns:
        The study (one run, ``exact``).

    Raises:
        RobotLostError: a robot process did not come up or stopped answering.
    """
    from ..sim.runner import run_closed_chain
    from .youbots3d import Youbots3DRun, Youbots3DStudy, _metrics, build

    if mode not in MODES:
        raise ConfigurationError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
    zenoh = _zenoh()
    setup = build(cfg, "exact")
    try:
        session = zenoh.open(zenoh_config(listen=[listen], zid=_SERVER_ZID))
    except Exception as exc:  # zenoh raises its own ZError
        raise ConfigurationError(f"--port: cannot listen on {listen}: {exc}") from None
    remotes = []
    token = None
    try:
        if list(session.liveliness().get(f"coopctrl/{team}/server")):
            raise ConfigurationError(f"--team: a plant server for team {team!r} already runs")
        token = session.liveliness().declare_token(f"coopctrl/{team}/server")
        clock = _WallClock(cfg.dt) if mode == "real-time" else None
        remotes = [
            RemoteController(session, team, i, r.nv, step_timeout, clock)
            for i, r in enumerate(setup.plant.robots)
        ]
        _wait_for_robots(session, team, len(remotes), robots_timeout)
        start = time.perf_counter()
        try:
            log = run_closed_chain(
                setup.plant,
                remotes,
                cfg.duration,
                setup.sensors,
                delays=[delay] * len(remotes),
                jitter=jitter,
                record_every=cfg.log_every,
            )
        except CoopCtrlError as exc:
            partial = getattr(exc, "partial_log", None)
            if partial is not None:  # the log so far is kept
                path = _save_partial_log(Path(out_dir), partial)
                exc.args = (f"{exc}; the log so far is in {path}",)
            raise
        run = Youbots3DRun("exact", log, setup.plant, setup.trajectory, {})
        run.metrics = _metrics(cfg, run, "sampled")
        trips = np.concatenate([r.round_trips for r in remotes]) * 1e6
        steps = max(1, round(cfg.duration / cfg.dt))
        run.metrics["processes"] = {
            "team": team,
            "mode": mode,
            "delay": delay,
            "jitter": jitter,
            "round_trip_us": {
                "median": float(np.median(trips)),
                "p99": float(np.percentile(trips, 99)),
            },
            "deadline_misses_per_1000": [1000.0 * r.misses / steps for r in remotes],
        }
        return Youbots3DStudy(cfg, {"exact": run}, time.perf_counter() - start)
    finally:
        for r in remotes:
            r.stop()
        time.sleep(0.05)
        if token is not None:
            token.undeclare()
        session.close()


def _save_partial_log(out: Path, log) -> Path:
    """The rows a failed run logged, as ``<out>.partial.npz`` beside its results folder."""
    import io

    from .. import _io

    buffer = io.BytesIO()
    np.savez(buffer, t=log.t, q=log.q, p_o=log.p_o, errors=log.errors, xi=log.xi,
             wrench_true=log.wrench_true, constraint_error=log.constraint_error)  # fmt: skip
    return _io.write_bytes(out.with_name(out.name + ".partial.npz"), buffer.getvalue())


def _wait_for_robots(session, team: str, n: int, timeout: float) -> None:
    """Until every robot has declared its liveliness token (its subscriber is up)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        alive = {str(r.ok.key_expr) for r in session.liveliness().get(f"coopctrl/{team}/alive/*")
                 if r.ok is not None}  # fmt: skip
        if len(alive) >= n:
            return
        time.sleep(0.1)
    raise RobotLostError(f"the robot processes of team {team!r} did not come up in {timeout:g} s")


def robot_endpoint(server: str, index: int) -> str:
    """Where robot ``index``'s process listens (the server's port + 1 + index): an observer
    connects there to read the robot's own admin space (Zenoh does not route admin queries)."""
    host, port = server.rsplit(":", 1)
    return f"{host}:{int(port) + 1 + index}"


def run_robot(
    cfg, team: str, index: int, connect: str, delay: int = 1, idle_timeout: float = 60.0
) -> int:
    """Robot ``index``'s process: its controller from the offline constants, subscribed to its
    own state key only, until the server says stop; it also listens on
    :func:`robot_endpoint`. Returns the steps it answered.

    Raises:
        RobotLostError: no sample from the server for ``idle_timeout`` seconds (it is not
            there, or it died).
    """
    from .youbots3d import build_controller

    zenoh = _zenoh()
    controller = build_controller(cfg, "exact", index, delay=delay)
    nq, nv = controller.robot.nq, controller.robot.nv
    session = zenoh.open(
        zenoh_config(listen=[robot_endpoint(connect, index)], connect=[connect],
                     zid=robot_zid(index))
    )  # fmt: skip
    done = threading.Event()
    answered = [0]
    last = [time.monotonic()]
    publisher = session.declare_publisher(torque_key(team, index))

    def on_state(sample) -> None:
        data = np.frombuffer(bytes(sample.payload.to_bytes()), dtype=np.float64)
        last[0] = time.monotonic()
        if data.size == 1 and data[0] == _STOP:
            done.set()
            return
        if data.shape != (2 + nq + nv + 6,):
            return  # not a sample of this robot: ignored
        k, t = data[0], float(data[1])
        q, v, F = data[2 : 2 + nq].copy(), data[2 + nq : 2 + nq + nv].copy(), data[-6:].copy()
        try:
            tau = controller.step(t, q, v, F)
        except CoopCtrlError:
            return  # refused: the server times out on this step and says so
        xi = controller.normalized_error() if hasattr(controller, "normalized_error") else None
        reply = np.concatenate([[k], tau, controller.last_error,
                                np.full(6, np.nan) if xi is None else xi,
                                [float(controller.faults.safe_mode)]])  # fmt: skip
        publisher.put(reply.astype(np.float64).tobytes())
        answered[0] += 1

    session.declare_subscriber(state_key(team, index), on_state)
    token = session.liveliness().declare_token(f"coopctrl/{team}/alive/{index}")
    try:
        while not done.wait(0.5):
            if time.monotonic() - last[0] > idle_timeout:
                raise RobotLostError(
                    f"robot {index}: no sample from the plant server at {connect} for"
                    f" {idle_timeout:g} s (it is not running, or it died)"
                )
    finally:
        token.undeclare()
        session.close()
    if controller.faults.safe_mode:
        raise SensorFaultError(f"robot {index}: {controller.faults.reason}")
    return answered[0]
