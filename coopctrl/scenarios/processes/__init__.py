"""One process per robot over Eclipse Zenoh: a plant server and robot processes that talk only
to their own robot (``pip install 'coopctrl[processes]'``).

* **The plant server** (:func:`serve_plant`, ``coopctrl serve-plant``) steps the plant and, for
  each robot ``i``, publishes that robot's sensor sample on ``coopctrl/<team>/robot/<i>/state``
  (step, time, ``q_i``, ``v_i``, the wrist wrench ``d`` steps old) and takes its torques from
  ``coopctrl/<team>/robot/<i>/torque``. Lockstep: step k+1 waits for every robot's torque of
  step k, so a run is deterministic (and equals the in-process run to the bit). Real time: a
  wall clock's ticks, each robot's latest torque applied (:class:`_WallClock`).
* **A robot process** (:func:`run_robot`, ``coopctrl run-robot``) builds its controller from the
  offline constants only, subscribes to its own state key and nothing else, and publishes its
  torques (with its pose error, ``e/rho`` and fault flag, for the server's log).
* ``coopctrl team-processes`` starts the server and one process per robot, and ends them all.

Sessions are Zenoh peers with explicit endpoints and multicast scouting off: by default
``tcp/127.0.0.1``, so nothing leaves the loopback interface; any other address only over mutual
TLS with the team's certificates (:func:`endpoint`, :meth:`TeamKeys.generate` with
``tls_hosts``; ``--tls`` on the loopback too). **Every session authenticates** with the team's
offline credentials (:class:`TeamKeys`: one Zenoh user and password per process, in a folder
only its owner can read; ``coopctrl keys`` makes them, ``team-processes`` makes fresh ones for
each run): a peer without them cannot connect, so it can neither read the team's samples nor
forge, stop or impersonate anything. Only the server listens; the robots connect to it, and its
access control (:func:`server_acl`) holds each robot's user to that robot's own keys. Each
session's Zenoh id is the team's random prefix and whose it is (robot ``i``: ``... + i``, the
server ``... + ff``); the owner (the server's user) can read the server's admin space, which
lists the keys every robot subscribes to (the decentralization check of the tests).

The package, one concept per module: :mod:`.keys` (credentials), :mod:`.transport` (Zenoh:
endpoints, key names, configuration, access control), :mod:`.protocol` (the messages and what
breaks them), :mod:`.teams` (the teams that run as processes), :mod:`.server` (the plant
server), :mod:`.robot` (a robot's process).
"""

from __future__ import annotations

from .keys import LOOPBACK_HOSTS, MAX_ROBOTS, TEAM_NAME, TeamKeys, is_loopback
from .protocol import ProtocolError, RobotLostError, ServerStallError
from .robot import run_robot
from .server import (
    HOLD_AFTER_S,
    MAX_DELAY,
    MAX_SLOWDOWN,
    MODES,
    PROCESS_SCENARIOS,
    REAL_TIME_EXTRA_DELAY,
    WATCHDOG_S,
    RemoteController,
    check_slowdown,
    robot_delay,
    serve_plant,
)
from .teams import process_team
from .transport import (
    MAX_PORT,
    endpoint,
    server_acl,
    settings_key,
    state_key,
    torque_key,
    unix_endpoint,
    zenoh_config,
)

__all__ = [
    "PROCESS_SCENARIOS",
    "MODES",
    "MAX_SLOWDOWN",
    "MAX_DELAY",
    "MAX_ROBOTS",
    "REAL_TIME_EXTRA_DELAY",
    "robot_delay",
    "check_slowdown",
    "HOLD_AFTER_S",
    "WATCHDOG_S",
    "MAX_PORT",
    "TEAM_NAME",
    "LOOPBACK_HOSTS",
    "RobotLostError",
    "ServerStallError",
    "ProtocolError",
    "TeamKeys",
    "endpoint",
    "unix_endpoint",
    "is_loopback",
    "zenoh_config",
    "server_acl",
    "state_key",
    "torque_key",
    "settings_key",
    "RemoteController",
    "process_team",
    "serve_plant",
    "run_robot",
]
