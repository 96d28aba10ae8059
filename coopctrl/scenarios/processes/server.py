"""The plant server: it steps the plant and stands in for each robot by a
:class:`RemoteController` (lockstep, or a wall clock's ticks with each robot's driver hold),
checks every robot at the handshake, and writes the results (:func:`serve_plant`)."""

from __future__ import annotations

import contextlib
import json
import math
import secrets
import threading
import time
from pathlib import Path

import numpy as np

from ...errors import (
    ConfigurationError,
    CoopCtrlError,
    _without_source_locations,
)
from .keys import TeamKeys
from .protocol import (
    _REFUSED,
    _RUN_STATE,
    _SECRET_BYTES,
    _STOP_MESSAGE,
    TORQUE,
    ProtocolError,
    RobotLostError,
    ServerStallError,
    fields,
)
from .teams import process_team
from .transport import UNIX, _zenoh, settings_key, state_key, torque_key, zenoh_config

#: The scenarios that run as processes (``team-file``: a team file's team).
PROCESS_SCENARIOS = ("youbots-3d", "team-file")
#: The timing modes of the plant server.
MODES = ("lockstep", "real-time")


#: The largest readings' age a process team takes, ``--delay`` + ``--jitter`` [steps] (the
#: sampled loop's edge is below 1 from 4 steps on: the bound is for the memory and the design).
MAX_DELAY = 20


#: Real time: a robot whose fresh torque has not come for this long [s] (3 periods at 1 kHz)
#: is held by its driver, the plant side, until its torques come again: at its still-hold
#: torques against the wrench the object exerts on it now
#: (:meth:`~coopctrl.sim.plant.Plant.hold_torques`, ``g(q) - J^T F_i``: the arm carries its
#: share and moves with the object), while the other robots stay in control. Measured here
#: (a 4 s path at 1/4 speed, k = 0.6): follower or leader frozen 30 or 90 ms mid-motion, and
#: the follower 30 ms at 1 kHz, end as a clean run does (grasp error 1.1e-5 m, tracking within
#: 0.1 mm of it); the last torque applied on, then every robot braked after 20 ms, broke the
#: grasps or sent the follower into its safe mode in each of those.
HOLD_AFTER_S = 0.003
#: Real time: a robot whose torque has not come for this long [s] is lost and the run stops,
#: naming it and the gap (held since :data:`HOLD_AFTER_S`).
WATCHDOG_S = 0.1
#: Real time may run slowed down up to this many times (a step every ``slowdown`` ms of wall
#: time, for a machine that cannot answer within a millisecond; the hold and the watchdog
#: count simulated time, so they keep their meaning).
MAX_SLOWDOWN = 100.0


#: Real time applies each robot's latest torque at the next tick (one step late) and, when a
#: torque misses its tick, the one before: the robots design their filters for readings this
#: many steps older than ``--delay`` + ``--jitter`` (:func:`robot_delay`). Measured on this
#: 2-core machine (fast paths of 2 and 5 s): designed for one more step, 2 of 10 and 7 of 11
#: runs broke their grasps (the squeeze between the hands grew from t = 1.2 s); for two more
#: (k = 1, under 0.9 of the edge of the loop without the static load, 1.19; the loop with it
#: puts the edge at 0.70), 0 of 9 and 0 of 3 locally, yet one CI run of the 2 s path broke at
#: 1.0 s: fewer failures, not none.
REAL_TIME_EXTRA_DELAY = 2


def robot_delay(delay: int, jitter: int, mode: str) -> int:
    """The readings' age [steps] the robots design for: ``delay + jitter``, and in real time
    :data:`REAL_TIME_EXTRA_DELAY` more; the server and each robot check it alike.

    Raises:
        ConfigurationError: the age exceeds :data:`MAX_DELAY`, naming ``--delay`` and
            ``--jitter`` (real time: with the steps it adds).
    """
    extra = REAL_TIME_EXTRA_DELAY if mode == "real-time" else 0
    if delay + jitter + extra > MAX_DELAY:
        added = f" + {extra} (real time applies the latest torque later)" if extra else ""
        raise ConfigurationError(
            f"--delay, --jitter: the robots design for readings --delay + --jitter{added} ="
            f" {delay + jitter + extra} steps old, at most {MAX_DELAY}"
        )
    return delay + jitter + extra


def check_slowdown(slowdown: float, mode: str) -> None:
    """Raise :class:`ConfigurationError` (naming ``--slowdown``) unless ``slowdown`` is in
    [1, :data:`MAX_SLOWDOWN`], and 1 in lockstep (which has no clock to slow)."""
    if not (math.isfinite(slowdown) and 1.0 <= slowdown <= MAX_SLOWDOWN):
        raise ConfigurationError(f"--slowdown: 1 to {MAX_SLOWDOWN:g}, got {slowdown!r}")
    if mode != "real-time" and slowdown != 1.0:
        raise ConfigurationError("--slowdown: real time only (lockstep has no clock)")


class RemoteController:
    """The server's stand-in for a robot process: :meth:`step` publishes the robot's sample and
    waits for its torque; it carries what the runner logs (pose error, ``e/rho``, faults)."""

    sensing = "sampled"
    loop_gain = None
    wrench_filter = None

    def __init__(self, session, team: str, index: int, nv: int, timeout: float,
                 clock=None, hold=None) -> None:  # fmt: skip
        from ...safety import Faults

        self.index, self.nv, self.timeout = index, nv, timeout
        self.clock = clock  # real time: the shared wall clock of the server's ticks
        if clock is not None:
            clock.remotes.append(self)
        self.hold = hold  # real time: _TickHold, every robot's still-hold torques of a tick
        self.held_steps = 0
        self.hold_started: float | None = None  # real time: the first held step's time [s]
        self._held_since: float | None = None  # ... and the current hold's [s]
        self.misses = 0
        self.longest_silence = 0.0  # real time: the longest wait for a fresh torque [s]
        self.round_trips: list[float] = []
        self._sent: dict[int, float] = {}
        self.faults = Faults()
        self._pub = session.declare_publisher(state_key(team, index))
        self._reply = None
        self._ready = threading.Condition()
        self._sub = session.declare_subscriber(torque_key(team, index), self._on_torque)
        self._error = np.full(6, np.nan)
        self._xi = self._rho = None
        self._k = -1  # the step last sent
        self._answered = -1  # the step last answered
        self._fault: str | None = None  # the first protocol break heard
        self._left: str | None = None  # why the robot's process is gone (its token dropped)
        self._secret: bytes | None = None  # the handshake's, once bound (bind)
        self._torque = fields(TORQUE, 0, nv)  # the layout of its answers

    def bind(self, secret: bytes) -> None:
        """From now on only torques carrying ``secret`` (what the session that answered for
        this robot at the handshake put in its answer, as their attachment) are the robot's;
        any other is a fault naming the robot (a second process with its keys)."""
        with self._ready:
            self._secret = bytes(secret)

    def _on_torque(self, sample) -> None:
        """Zenoh's callback: a reply is taken only if it is well formed and answers a step
        sent and not yet answered (lockstep: the step pending; real time: any later one than
        the last answer); anything else is a fault the next :meth:`step` raises."""
        now = time.perf_counter()
        raw = bytes(sample.payload.to_bytes())
        size = 8 * self._torque["size"]
        attachment = sample.attachment
        with self._ready:
            if self._fault is not None or self._left is not None:
                return
            if self._secret is not None and (
                attachment is None
                or not secrets.compare_digest(attachment.to_bytes(), self._secret)
            ):
                self._fault = (
                    f"robot {self.index}: a torque at step {self._k} from a session that did"
                    " not shake hands for it (its keys are held by a second process); the run"
                    " stops"
                )
                self._ready.notify()
                return
            data = np.frombuffer(raw, dtype=np.float64) if len(raw) == size else None
            if data is None or not (np.isfinite(data[0]) and data[0] == int(data[0])):
                self._fault = (
                    f"robot {self.index} sent a malformed torque message ({len(raw)} bytes,"
                    f" {size} expected) at step {self._k}"
                )
            else:
                k = int(data[0])
                on_time = k == self._k if self.clock is None else k <= self._k
                if not (on_time and k > self._answered):
                    self._fault = (
                        f"robot {self.index} sent a torque for step {k} at step {self._k}"
                        f" (last answered {self._answered}): out of sequence, or a second"
                        " sender with its keys"
                    )
                else:
                    self._answered = k
                    sent = self._sent.pop(k, None)
                    if sent is not None:
                        self.round_trips.append(now - sent)
                    self._reply = data
                    if self.clock is not None:  # the watchdog hears fresh replies only
                        self.clock.heard(self)
            self._ready.notify()

    def left(self) -> None:
        """The robot's liveliness token is gone, or the transport of the session bound to it at
        the handshake closed: its process ended (or its session closed).
        The next step raises :class:`RobotLostError`, a waiting one at once; whoever answers
        for it after (a process holding its keys) is not heard."""
        with self._ready:
            if self._left is None:
                self._left = (
                    f"robot {self.index}'s process left the team (its Zenoh session closed)"
                    f" at step {self._k}: the run stops"
                )
            self._ready.notify()

    def step(self, t: float, q: np.ndarray, v: np.ndarray, wrench: np.ndarray) -> np.ndarray:
        """Send the sample of step k and return the robot's torque: for step k (lockstep), or
        in real time the latest one received by the tick (for step k-1 when on time; an older
        one is a deadline miss).

        Raises:
            RobotLostError: the robot's process left the team, or sent no torque in time.
            ProtocolError: it sent a malformed or out-of-sequence torque.
        """
        if self._left is not None:
            raise RobotLostError(self._left)
        self._k += 1
        message = np.concatenate([[self._k, t], q, v, wrench]).astype(np.float64)  # STATE
        if self.clock is not None and self._k > 0:
            return self._step_real_time(message)
        deadline = time.monotonic() + self.timeout
        with self._ready:
            self._reply = None
            self._sent[self._k] = time.perf_counter()
            self._pub.put(message.tobytes())
            while self._reply is None and self._fault is None:
                if self._left is not None:
                    raise RobotLostError(self._left)
                left = deadline - time.monotonic()
                if left <= 0:
                    raise RobotLostError(
                        f"robot {self.index} sent no torque for step {self._k} within"
                        f" {self.timeout:g} s (its process ended or never started)"
                    )
                self._ready.wait(left)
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
        silent = self.clock.silence(self.index)
        self.longest_silence = max(self.longest_silence, silent)
        if silent > WATCHDOG_S:
            since = "" if self._held_since is None else f" since t = {self._held_since:.3f} s"
            slowed = self.clock.slowdown
            wall = "" if slowed == 1.0 else f" ({1e3 * silent * slowed:.0f} ms of wall time)"
            # every robot silent at once (a robot that answers is silent for a few ms at most)
            everyone = all(
                self.clock.silence(i) > 0.5 * WATCHDOG_S for i in range(self.clock.n_robots)
            )
            if everyone:  # on time itself, the server heard no robot: its side stalled
                raise ServerStallError(
                    f"no robot's torque came for {1e3 * silent:.0f} ms{wall} at step {self._k}:"
                    " the plant server's traffic stalled (its Zenoh session: connections held"
                    " open to its port stall it; or its machine), not a robot; the run stops"
                )
            raise RobotLostError(
                f"robot {self.index} sent no torque for {1e3 * silent:.0f} ms{wall} at step"
                f" {self._k} (held at its still-hold torques after {1e3 * HOLD_AFTER_S:g}"
                f" ms{since}, watchdog {1e3 * WATCHDOG_S:g} ms): the run stops (its process"
                " ended or hangs?)"
            )
        torque = self._unpack(reply)
        if self.hold is not None and silent > HOLD_AFTER_S:  # late: its driver holds it
            self.held_steps += 1
            if self.hold_started is None:
                self.hold_started = float(message[1])
            if self._held_since is None:
                self._held_since = float(message[1])
            torque = self.hold(self._k)[self.index]
        else:
            self._held_since = None
        if self is self.clock.remotes[-1]:  # the last robot of the tick: its states are out
            self.clock.settle(self._k)
        return torque

    def _wait_answer(self, k: int, deadline: float) -> None:
        """Real time: wait until the robot has answered step ``k`` (or faulted, or left) or
        until ``deadline`` [s, ``time.perf_counter``], whichever comes first."""
        with self._ready:
            while self._answered < k and self._fault is None and self._left is None:
                left = deadline - time.perf_counter()
                if left <= 0:
                    return
                self._ready.wait(left)

    def _unpack(self, reply: np.ndarray) -> np.ndarray:
        # checked on a list of floats: np.all on 8 values costs 5-7 us here, math 0.5 us
        if self._fault is not None:
            raise ProtocolError(self._fault)
        at = self._torque
        values = reply.tolist()
        if not all(map(math.isfinite, values[at["tau"]])):
            raise ProtocolError(f"robot {self.index} sent a non-finite torque for step {self._k}")
        self._error = reply[at["pose_error"]].copy()
        no_xi = all(map(math.isnan, values[at["xi"]]))
        self._xi = None if no_xi else reply[at["xi"]].copy()
        self._rho = None if no_xi else reply[at["rho"]].copy()
        self.faults.safe_mode = bool(values[at["safe_mode"]][0])
        if self.faults.safe_mode:
            self.faults.reason = "the robot process reported its safe mode"
        return reply[at["tau"]].copy()

    @property
    def last_error(self) -> np.ndarray:
        """The robot's pose error ``x_o (-) x_d`` of the last step."""
        return self._error

    def normalized_error(self):
        """The follower's ``e/rho`` of the last step (``None`` for the leader)."""
        return self._xi

    def performance_bound(self):
        """The follower's ``rho(t)`` of the last step (``None`` for the leader)."""
        return self._rho

    def stop(self, failure: CoopCtrlError | None = None) -> None:
        """End the robot process; with the run's ``failure``, tell it why (its process then
        exits 2 for a refused configuration, 1 otherwise, saying so)."""
        message = _STOP_MESSAGE
        if failure is not None:
            status = 2.0 if isinstance(failure, ConfigurationError) else 1.0
            message = _REFUSED + np.array([status]).tobytes() + str(failure).encode()
        with contextlib.suppress(Exception):
            self._pub.put(message)


class _TickHold:
    """Every robot's still-hold torques (:meth:`~coopctrl.sim.plant.Plant.hold_torques`) of a
    tick, computed once for all the robots held in it."""

    def __init__(self, plant) -> None:
        self.plant, self._k, self._torques = plant, None, None

    def __call__(self, k: int) -> list[np.ndarray]:
        if k != self._k:
            self._k, self._torques = k, self.plant.hold_torques()
        return self._torques


class _WallClock:
    """The real-time mode's ticks: step k at ``start + k dt slowdown`` of wall time. Silences
    are told in simulated time (wall time over ``slowdown``).

    Once a tick's states are out, the server waits for the robots' answers, up to
    :attr:`SETTLE` of a period, before it steps the plant (:meth:`settle`): the torques it
    applies are still the ones it had at the tick, but its own step no longer competes with
    the robots' for the machine's cores when they share one host."""

    #: The share of a period after a tick the server may wait for the robots' answers.
    SETTLE = 0.5
    #: A tick the server itself comes to this late [simulated s] (its process stalled: a
    #: scheduler, a garbage collection) re-anchors the clock: its plant did not advance during
    #: the stall, so the run resumes where it was, the robots' silence not counted over it.
    STALL_S = 0.05

    def __init__(self, dt: float, n_robots: int, slowdown: float = 1.0) -> None:
        self.period = dt * slowdown  # wall time of a step [s]
        self.n_robots, self.slowdown = n_robots, slowdown
        self.remotes: list[RemoteController] = []  # the robots that tick on this clock
        self.start: float | None = None
        self.stalls, self.longest_stall = 0, 0.0  # the server's own, ridden through [simulated s]
        self._heard: dict[int, float] = {}
        self._ticking = time.monotonic()

    def wait_tick(self, k: int) -> None:
        if self.start is None:  # the first tick: the watchdog counts from here
            self.start = time.perf_counter() - k * self.period
            self._heard.clear()
            self._ticking = time.monotonic()
        delay = self.start + k * self.period - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        late = time.perf_counter() - (self.start + k * self.period)  # [s of wall time]
        if late > self.STALL_S * self.slowdown:  # the server itself stalled (before its tick
            for i in self._heard:  # or in its sleep): its plant did not move meanwhile, so
                self._heard[i] += late  # its clock and the watchdog resume from now
            self.start, self._ticking = self.start + late, self._ticking + late
            self.stalls += 1
            self.longest_stall = max(self.longest_stall, late / self.slowdown)

    def settle(self, k: int) -> None:
        """Wait until every robot has answered step ``k``, at most until :attr:`SETTLE` of a
        period after its tick."""
        deadline = self.start + (k + self.SETTLE) * self.period
        for remote in self.remotes:
            remote._wait_answer(k, deadline)

    def heard(self, remote) -> None:
        self._heard[remote.index] = time.monotonic()

    def silence(self, index: int) -> float:
        """How long robot ``index`` has gone without a fresh torque, now [simulated s]."""
        return (time.monotonic() - self._heard.get(index, self._ticking)) / self.slowdown

    def longest_silence(self) -> float:
        """The longest any robot has gone without a fresh torque, now [simulated s]."""
        return max(self.silence(i) for i in range(self.n_robots))


def serve_plant(cfg, team: str, listen: str, out_dir, keys: TeamKeys,
                robots_timeout: float = 60.0, step_timeout: float = 5.0, delay: int = 1,
                mode: str = "lockstep", jitter: int = 0, slowdown: float = 1.0):  # fmt: skip
    """Run a team with the controllers in robot processes: the exact two-youBot run (as
    ``coopctrl youbots-3d`` writes one run) or a team file's team (as ``coopctrl simulate
    --team`` writes it).

    Args:
        cfg: the scenario's settings (:class:`~coopctrl.scenarios.youbots3d.Youbots3DConfig`),
            or a team file (:class:`~coopctrl.scenarios.team_file.TeamFile`).
        team: the team's name in the keys.
        listen: the server's endpoint, ``tcp/127.0.0.1:<port>``.
        out_dir: where the results go.
        keys: the team's credentials (:class:`TeamKeys`).
        robots_timeout: how long to wait for the robot processes to come up [s].
        step_timeout: how long a robot may take to answer a step [s] (lockstep; in real time
            the watchdog :data:`WATCHDOG_S`).
        delay: the readings' age in steps (the robots must be told the same).
        mode: ``"lockstep"`` (deterministic) or ``"real-time"`` (1 kHz wall clock, the latest
            torque applied: tell the robots :func:`robot_delay`).
        jitter: each reading up to this many steps older still (random, seeded).
        slowdown: real time only: a step every ``slowdown * dt`` of wall time (1 to
            :data:`MAX_SLOWDOWN`; 1 is the 1 kHz wall clock), for a machine whose round trips
            do not fit in a period. The hold and the watchdog count simulated time.

    Returns:
        The study (one run, ``exact``), or the team file's
        :class:`~coopctrl.scenarios.teams.TeamRun`.

    Raises:
        RobotLostError: a robot process did not come up or stopped answering.
    """
    from ...sim.runner import run_closed_chain

    if mode not in MODES:
        raise ConfigurationError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
    check_slowdown(slowdown, mode)
    zenoh = _zenoh()
    served = process_team(cfg)
    plant, sensors = served.setup()
    try:
        session = zenoh.open(zenoh_config(keys, None, listen=[listen]))
    except Exception as exc:  # zenoh raises its own ZError
        raise ConfigurationError(
            f"{'--socket' if listen.startswith(UNIX) else '--port'}: cannot listen on {listen}:"
            f" {_without_source_locations(exc)}"
        ) from None
    remotes = []
    token = failure = None
    try:
        if list(session.liveliness().get(f"coopctrl/{team}/server")):
            raise ConfigurationError(f"--team: a plant server for team {team!r} already runs")
        token = session.liveliness().declare_token(f"coopctrl/{team}/server")
        n = len(plant.robots)
        clock = _WallClock(served.dt, n, slowdown) if mode == "real-time" else None
        hold = _TickHold(plant)
        remotes = [RemoteController(session, team, i, r.nv, step_timeout, clock, hold)
                   for i, r in enumerate(plant.robots)]  # fmt: skip
        # each robot is the session that shook hands for it: the loss of that session's
        # transport stops the run at once, whatever tokens other sessions with its keys hold
        bound: dict[str, int] = {}
        closed: set[str] = set()

        def on_transport(event) -> None:
            if event.kind == zenoh.SampleKind.DELETE:
                zid = str(event.transport.zid)
                closed.add(zid)
                if zid in bound:
                    remotes[bound[zid]].left()

        transports = session.info.declare_transport_events_listener(on_transport)
        _wait_for_robots(session, team, len(remotes), robots_timeout)
        zids, handed = _handshake(session, team, served, robot_delay(delay, jitter, mode))
        for remote, secret in zip(remotes, handed):
            remote.bind(secret)
        bound.update({zid: i for i, zid in enumerate(zids)})
        for zid in closed & set(bound):  # gone between its answer and the binding
            remotes[bound[zid]].left()

        def on_alive(sample) -> None:  # a robot's token dropped: its process is gone
            if sample.kind == zenoh.SampleKind.DELETE:
                i = str(sample.key_expr).rsplit("/", 1)[1]
                if i.isdigit() and int(i) < len(remotes):
                    remotes[int(i)].left()

        watch = session.liveliness().declare_subscriber(f"coopctrl/{team}/alive/*", on_alive)
        start = time.perf_counter()
        try:
            log = run_closed_chain(
                plant,
                remotes,
                served.duration,
                sensors,
                delays=[delay] * len(remotes),
                jitter=jitter,
                record_every=served.log_every,
            )
        except CoopCtrlError as exc:
            partial = getattr(exc, "partial_log", None)
            if partial is not None:  # the log so far is kept
                path = _save_partial_log(Path(out_dir), partial)
                exc.args = (f"{exc}; the log so far is in {path}",)
            raise
        # the filters are the robots' own: as they report them
        filters, alphas, gains = _robots_filters(session, team, len(remotes))
        trips = np.concatenate([r.round_trips for r in remotes]) * 1e6
        steps = max(1, round(served.duration / served.dt))
        processes = {
            "team": team,
            "mode": mode,
            "delay": delay,
            "jitter": jitter,
            "slowdown": slowdown,
            "round_trip_us": {
                "median": float(np.median(trips)),
                "p99": float(np.percentile(trips, 99)),
            },
            "deadline_misses_per_1000": [1000.0 * r.misses / steps for r in remotes],
            "longest_silence_ms": [1e3 * r.longest_silence for r in remotes],
            "held_steps": [r.held_steps for r in remotes],
            "hold_started_s": [r.hold_started for r in remotes],
            "server_stalls": 0 if clock is None else clock.stalls,
            "longest_server_stall_ms": 0.0 if clock is None else 1e3 * clock.longest_stall,
        }
        watch.undeclare()
        transports.undeclare()
        sensing = {"filters": filters, "filter_alpha": alphas, "loop_gain": gains}
        return served.result(log, plant, sensing, processes, time.perf_counter() - start)
    except CoopCtrlError as exc:
        failure = exc
        raise
    finally:
        for r in remotes:
            r.stop(failure)
        time.sleep(0.05)
        if token is not None:
            token.undeclare()
        session.close()


def _save_partial_log(out: Path, log) -> Path:
    """The rows a failed run logged, as ``<out>.partial.npz`` beside its results folder."""
    import io

    from ... import _io

    buffer = io.BytesIO()
    np.savez(buffer, t=log.t, q=log.q, p_o=log.p_o, errors=log.errors, xi=log.xi,
             wrench_true=log.wrench_true, constraint_error=log.constraint_error)  # fmt: skip
    return _io.write_bytes(out.with_name(out.name + ".partial.npz"), buffer.getvalue())


def _handshake(session, team: str, served, robot_delay: int,
               timeout: float = 10.0) -> tuple[list[str], list[bytes]]:  # fmt: skip
    """Before the first step: every robot answers with the settings its controller was built
    from and the readings' age it was told; they must be the server's. Each answer carries the
    robot process's own fresh secret: a reply goes to the querier only, and a robot's keys can
    neither subscribe to its torques nor ask its settings, so nobody else learns it (a second
    session listening silently at the handshake hears the query, not the answer). The robot
    attaches it to every torque, and the run takes torques with it only
    (:meth:`RemoteController.bind`). Returns the Zenoh id of the session that answered for each
    robot (the one the run binds it to) and its secret.

    Raises:
        ConfigurationError: a robot built from other settings, naming the robot and the first
            setting that differs. RobotLostError: a robot that does not answer.
        ProtocolError: more than one session answered for a robot (its keys are held twice).
    """
    zenoh = _zenoh()
    zids, handed = [], []
    for i in range(served.n_robots):
        # as the robot's JSON answer carries them (a tuple arrives as a list)
        expected = json.loads(json.dumps({**served.settings(i), "delay": robot_delay}))
        # every answer (Zenoh's default consolidation keeps one per key: a second responder
        # would merge into the first)
        replies = [r for r in session.get(settings_key(team, i), timeout=timeout,
                                          consolidation=zenoh.ConsolidationMode.NONE)
                   if r.ok is not None]  # fmt: skip
        if len(replies) > 1:
            who = ", ".join(sorted({str(r.replier_id.zid) for r in replies}))
            raise ProtocolError(
                f"robot {i}: {len(replies)} sessions answered for it at the handshake ({who}):"
                " its keys are held by a second process; the run does not start"
            )
        if not replies:
            raise RobotLostError(f"robot {i} did not present its settings (no answer)")
        zids.append(str(replies[0].replier_id.zid))
        try:
            given = json.loads(replies[0].ok.payload.to_string())
        except ValueError:
            given = {}
        secret = given.get("secret")
        try:
            secret = bytes.fromhex(secret) if isinstance(secret, str) else b""
        except ValueError:
            secret = b""
        if len(secret) != _SECRET_BYTES:
            raise ProtocolError(
                f"robot {i}: its answer at the handshake carries no secret of {_SECRET_BYTES}"
                " bytes (not a coopctrl robot process of this version)"
            )
        handed.append(secret)
        for name in sorted(set(expected) | (set(given) - set(_RUN_STATE))):
            if given.get(name) != expected.get(name):
                raise ConfigurationError(
                    f"robot {i}'s controller was built with {name} = {given.get(name)!r}, the"
                    f" plant server's is {expected.get(name)!r}: give every process the same"
                    " --config and --delay"
                )
    return zids, handed


def _robots_filters(session, team: str, n: int) -> tuple[list, list, list]:
    """Each robot's wrench filter as it reports it (``repr``, ``alpha``, the force-loop gain it
    was designed for), after the run."""
    names, alphas, gains = [], [], []
    for i in range(n):
        replies = [r.ok for r in session.get(settings_key(team, i), timeout=5.0)
                   if r.ok is not None]  # fmt: skip
        answer = json.loads(replies[0].payload.to_string()) if replies else {}
        names.append(answer.get("filter"))
        alphas.append(answer.get("filter_alpha"))
        gains.append(answer.get("loop_gain"))
    return names, alphas, gains


def _wait_for_robots(session, team: str, n: int, timeout: float) -> None:
    """Until every robot has declared its liveliness token (its subscriber is up)."""
    deadline = time.monotonic() + timeout
    expected = {f"coopctrl/{team}/alive/{i}": i for i in range(n)}
    while True:
        alive = {str(r.ok.key_expr) for r in session.liveliness().get(f"coopctrl/{team}/alive/*")
                 if r.ok is not None}  # fmt: skip
        missing = sorted(i for key, i in expected.items() if key not in alive)
        if not missing:
            return
        if time.monotonic() > deadline:
            break
        time.sleep(0.1)
    names = " and ".join(f"robot {i}" for i in missing)
    raise RobotLostError(
        f"{names} of team {team!r} did not come up in {timeout:g} s: not started, or refused by"
        " this server's authentication (a wrong password, another team's keys or"
        " certificates: the robot's process says which)"
    )
