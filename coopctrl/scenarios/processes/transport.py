"""Zenoh for a team: endpoints (TCP on the loopback, TLS off it, a Unix socket), the keys
of each robot's samples and torques, each session's configuration, the server's access
control, and a robot's connection to its server."""

from __future__ import annotations

import json
import time
from pathlib import Path

from ...errors import (
    ConfigurationError,
    _without_source_locations,
)
from .keys import _SERVER, TeamKeys, _check_host, is_loopback
from .protocol import RobotLostError

#: The largest server port (the robot processes listen on none: they connect to the server).
MAX_PORT = 65535


def _zenoh():
    try:
        import zenoh
    except ImportError:
        raise ConfigurationError(
            "one process per robot needs eclipse-zenoh: pip install 'coopctrl[processes]'"
        ) from None
    return zenoh


def endpoint(host: str, port: int, tls: bool) -> str:
    """The server's Zenoh endpoint: ``tcp/<host>:<port>`` on the loopback, ``tls/...`` with
    TLS (which any other interface requires)."""
    host = _check_host(host)
    if not tls and not is_loopback(host):
        raise ConfigurationError(
            f"--listen/--connect {host}: off the loopback a team talks over TLS only (--tls)"
        )
    address = f"[{host}]" if ":" in host else host
    return f"{'tls' if tls else 'tcp'}/{address}:{port}"


#: Zenoh's locator of a Unix socket stream.
UNIX = "unixsock-stream"


def unix_endpoint(path) -> str:
    """The server's Zenoh endpoint on a Unix socket at ``path`` (a one-machine team): only the
    users who can enter the socket's folder can connect at all (``team-processes`` puts it in
    its own ``0700`` folder), so nobody else can hold connections to it or squat it."""
    path = Path(path)
    if not path.is_absolute():
        path = path.resolve()
    if len(str(path).encode()) > 107:  # sun_path
        raise ConfigurationError(f"--socket: {path} is longer than a Unix socket's 107 bytes")
    return f"{UNIX}/{path}"


def state_key(team: str, index: int) -> str:
    """Robot ``index``'s sensor samples."""
    return f"coopctrl/{team}/robot/{index}/state"


def torque_key(team: str, index: int) -> str:
    """Robot ``index``'s torques."""
    return f"coopctrl/{team}/robot/{index}/torque"


def settings_key(team: str, index: int) -> str:
    """Where robot ``index`` answers with what its controller was built from (the handshake)."""
    return f"coopctrl/{team}/robot/{index}/settings"


def _peer_config(listen=(), connect=(), low_latency: bool = False):
    """A plain Zenoh peer on these endpoints, scouting off (no credentials: the benchmark's
    bare ping-pong; :func:`zenoh_config` adds the team's); ``low_latency``: Zenoh's
    low-latency transport (QoS off, which it needs; the team uses no priorities), the team's:
    a bare ping-pong of the team's payloads answered in 107-108 us with it, 122-134 us
    without."""
    config = _zenoh().Config()
    config.insert_json5("mode", '"peer"')
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("scouting/gossip/enabled", "false")
    config.insert_json5("listen/endpoints", json.dumps(list(listen)))
    config.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if low_latency:
        config.insert_json5("transport/unicast/lowlatency", "true")
        config.insert_json5("transport/unicast/qos/enabled", "false")
    return config


def zenoh_config(keys: TeamKeys, who: int | None, listen=(), connect=(), zid: str | None = None):
    """A Zenoh peer configuration for robot ``who`` of the team (``None``: the server) on
    explicit endpoints (:func:`endpoint`: TCP on the loopback, or TLS), multicast scouting off,
    authenticated with the team's keys (a peer connects only with a user and password of the
    team, and over TLS only with a certificate of the team's authority: mutual TLS, the
    server's name checked), the admin space readable; ``zid`` another session id than
    ``who``'s (a second session of the same user).

    Raises:
        ConfigurationError: keys not written to a folder, a TCP endpoint off the loopback, or a
            TLS endpoint with keys that have no certificates.
    """
    if not isinstance(keys, TeamKeys) or keys.folder is None:
        raise ConfigurationError("keys: the team's TeamKeys, read from (or written to) a folder")
    tls = False
    for point in (*listen, *connect):
        kind, _, address = point.partition("/")
        host = address.rpartition(":")[0].strip("[]")
        if kind == "tls":
            tls = True
            keys.tls_files(_SERVER)  # the keys have certificates
        elif kind == UNIX and address.startswith("/"):
            continue
        elif kind != "tcp" or not is_loopback(host):
            raise ConfigurationError(
                f"endpoint {point!r}: {UNIX}/ (an absolute path), tcp/ on the loopback, or tls/"
                " (mutual TLS) elsewhere"
            )
    config = _peer_config(listen, connect, low_latency=True)
    config.insert_json5("adminspace/enabled", "true")
    config.insert_json5("adminspace/permissions", '{"read": true, "write": false}')
    config.insert_json5("id", json.dumps(keys.zid(who) if zid is None else zid))
    user = keys.user(who)
    if user not in keys.passwords:
        raise ConfigurationError(
            f"--keys: these are {', '.join(keys.passwords)}'s keys, not {user}'s"
        )
    usrpwd = {"user": user, "password": keys.passwords[user]}
    if _SERVER in keys.passwords:  # the team's whole keys: a listener checks the others'
        usrpwd["dictionary_file"] = str(keys.folder / "dictionary.txt")
    config.insert_json5("transport/auth/usrpwd", json.dumps(usrpwd))
    if tls:
        ca, cert, key = keys.tls_files(user)
        side = "listen" if who is None and zid is None else "connect"
        config.insert_json5("transport/link/tls", json.dumps({
            "root_ca_certificate": str(ca), f"{side}_certificate": str(cert),
            f"{side}_private_key": str(key), "enable_mtls": True,
            "verify_name_on_connect": True,
        }))  # fmt: skip
    if who is None and zid is None:  # the server authorises what each robot may do
        config.insert_json5("access_control", json.dumps(server_acl(keys, tls)))
    return config


def server_acl(keys: TeamKeys, tls: bool = False) -> dict:
    """The plant server's access control (Zenoh's ``access_control``), denying by default:
    robot ``i`` may publish its own torques, subscribe to its own state, declare its own
    liveliness token and answer for its own settings; the server sends it its state and asks
    it for its settings. Nothing else passes, whoever asks (another robot of the team included).
    The server's own user (the team's owner: whoever holds the server's key) may observe the
    team's keys and the admin space. Over TLS a subject is a user *and* its certificate's
    common name (``tls``).
    """
    rules, subjects, policies = [], [], []
    robots = sorted(u for u in keys.passwords if u != _SERVER)
    for user in robots:
        i = int(user[len("robot") :])
        mine = {"state": state_key(keys.team, i), "torque": torque_key(keys.team, i),
                "settings": settings_key(keys.team, i),
                "alive": f"coopctrl/{keys.team}/alive/{i}"}  # fmt: skip
        rules += [
            {"id": f"{user}_in", "permission": "allow", "flows": ["ingress"],
             "messages": ["put"], "key_exprs": [mine["torque"]]},
            {"id": f"{user}_declares", "permission": "allow", "flows": ["ingress"],
             "messages": ["declare_subscriber", "declare_queryable", "liveliness_token", "reply"],
             "key_exprs": [mine["state"], mine["settings"], mine["alive"]]},
            {"id": f"{user}_out", "permission": "allow", "flows": ["egress"],
             "messages": ["put", "query", "declare_subscriber", "liveliness_query",
                          "declare_liveliness_subscriber"],
             "key_exprs": list(mine.values())},
        ]  # fmt: skip
        subjects.append({"id": user, "usernames": [user],
                         **({"cert_common_names": [user]} if tls else {})})  # fmt: skip
        policies.append({"id": f"{user}_policy", "subjects": [user],
                         "rules": [f"{user}_in", f"{user}_declares", f"{user}_out"]})  # fmt: skip
    rules.append({"id": "owner", "permission": "allow", "flows": ["ingress", "egress"],
                  "messages": ["put", "query", "reply", "declare_subscriber", "declare_queryable",
                               "liveliness_token", "liveliness_query",
                               "declare_liveliness_subscriber"],
                  "key_exprs": [f"coopctrl/{keys.team}/**", "@/**"]})  # fmt: skip
    subjects.append({"id": _SERVER, "usernames": [_SERVER],
                     **({"cert_common_names": [_SERVER]} if tls else {})})  # fmt: skip
    policies.append({"id": "owner_policy", "subjects": [_SERVER], "rules": ["owner"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}  # fmt: skip


#: How long a robot's session may take to open once the server's port accepts connections
#: [s]; on the loopback one opens in 3 ms, and a refused authentication is told by this timeout.
CONNECT_TIMEOUT_S = 1.0


def _listening(connect: str) -> bool:
    """Whether something accepts connections at the endpoint (``tcp/``, ``tls/`` or a Unix
    socket's)."""
    import socket

    kind, _, address = connect.partition("/")
    try:
        if kind == UNIX:
            with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as probe:
                probe.settimeout(0.5)
                probe.connect(address)
                return True
        host, _, port = address.rpartition(":")
        with socket.create_connection((host.strip("[]"), int(port)), timeout=0.5):
            return True
    except OSError:
        return False


def _connect(zenoh, config, connect: str, index: int, wait: float):
    """Robot ``index``'s session to the server at ``connect``, waiting up to ``wait`` [s] for
    the server to listen; once it does, a session that does not open within
    :data:`CONNECT_TIMEOUT_S` was refused by the server's authentication (Zenoh says only
    "Timeout"), and is told so at once.

    Raises:
        RobotLostError: nothing listens at ``connect`` for ``wait`` seconds.
        ConfigurationError: the server refused this robot's credentials.
    """
    deadline = time.monotonic() + wait
    while not _listening(connect):
        if time.monotonic() > deadline:
            raise RobotLostError(
                f"robot {index}: no plant server listens at {connect} (waited {wait:g} s)"
            )
        time.sleep(0.1)
    config.insert_json5("connect/timeout_ms", json.dumps(int(1e3 * CONNECT_TIMEOUT_S)))
    config.insert_json5("connect/exit_on_failure", "true")
    try:
        return zenoh.open(config)
    except Exception as exc:  # zenoh's ZError: the handshake did not complete
        tls = connect.startswith("tls/")
        certificates = (
            ", certificates of another authority, expired or not yet valid" if tls else ""
        )
        said = _without_source_locations(exc)
        raise ConfigurationError(
            f"robot {index}: the plant server at {connect} refused this robot's session"
            f" ({said}): its keys are not the team's (a wrong password, another"
            f" team's keys{certificates}), a session with its id is connected already (a"
            " second process for it), or the port is not a coopctrl plant server's; --keys must"
            " be this robot's folder of the team's `coopctrl keys`"
        ) from None
