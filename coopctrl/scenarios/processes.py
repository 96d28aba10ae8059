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
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import secrets
import stat
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import (
    ConfigurationError,
    CoopCtrlError,
    SensorFaultError,
    _without_source_locations,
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

#: The scenarios that run as processes (``team-file``: a team file's team).
PROCESS_SCENARIOS = ("youbots-3d", "team-file")
#: The timing modes of the plant server.
MODES = ("lockstep", "real-time")
_STOP = -1.0  # a state message whose step is this ends a robot process
_STOP_MESSAGE = np.array([_STOP]).tobytes()
# ... and one that starts with this ends it with the server's reason: [tag, exit status]
# then the reason's UTF-8 text (the robot's process exits with that status, saying why)
_REFUSED = np.array([-2.0]).tobytes()
_SERVER = "server"  # the server's user name and the last byte of its Zenoh id (ff)
#: The largest readings' age a process team takes, ``--delay`` + ``--jitter`` [steps] (the
#: sampled loop's edge is below 1 from 4 steps on: the bound is for the memory and the design).
MAX_DELAY = 20
#: The most robots a team of processes has (a robot's Zenoh id ends in its index, one byte
#: below the server's ``ff``).
MAX_ROBOTS = 254
#: The largest server port (the robot processes listen on none: they connect to the server).
MAX_PORT = 65535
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
#: A team's name: a plain key chunk, no Zenoh wildcards.
TEAM_NAME = r"[A-Za-z0-9_-]+"
#: Real time applies each robot's latest torque at the next tick (one step late) and, when a
#: torque misses its tick, the one before: the robots design their filters for readings this
#: many steps older than ``--delay`` + ``--jitter`` (:func:`robot_delay`). Measured on this
#: 2-core machine (fast paths of 2 and 5 s): designed for one more step, 2 of 10 and 7 of 11
#: runs broke their grasps (the squeeze between the hands grew from t = 1.2 s); for two more
#: (k = 1, under 0.9 of the edge of the loop without the static load, 1.19; the loop with it
#: puts the edge at 0.70), 0 of 9 and 0 of 3 locally, yet one CI run of the 2 s path broke at
#: 1.0 s: fewer failures, not none.
REAL_TIME_EXTRA_DELAY = 2
#: The names the server's TLS certificate carries unless told others (``coopctrl keys --host``).
LOOPBACK_HOSTS = ("localhost", "127.0.0.1")
#: How long a team's TLS certificates are valid [days].
CERTIFICATE_DAYS = 365


class RobotLostError(CoopCtrlError):
    """A robot process sent no torque in time (it died, or never started): a failure."""


class ServerStallError(CoopCtrlError):
    """Real time: no robot was heard from for the watchdog while the server kept its ticks (its
    Zenoh session stalled: connections held open to its port do that): a failure of the
    server's side, not of a robot. (A server late to its own ticks resumes instead.)"""


class ProtocolError(CoopCtrlError):
    """A message that breaks the team's protocol (malformed, out of sequence, a second answer
    for one step): a failure naming the sender, never a silent substitution."""


def _zenoh():
    try:
        import zenoh
    except ImportError:
        raise ConfigurationError(
            "one process per robot needs eclipse-zenoh: pip install 'coopctrl[processes]'"
        ) from None
    return zenoh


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


def _certificates(team: str, users, hosts) -> dict:
    """A team's TLS material: a certificate authority of its own, whose key is dropped once it
    has signed (nobody can add a member later), a server certificate naming ``hosts`` (which
    also serves the owner's own client sessions) and one client certificate per robot user
    (client authentication only, so a robot cannot pose as the server; its common name the
    user). EC P-256 keys, PEM text."""
    import datetime
    import ipaddress

    try:
        from cryptography import x509
        from cryptography.hazmat.primitives import hashes, serialization
        from cryptography.hazmat.primitives.asymmetric import ec
        from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID
    except ImportError:
        raise ConfigurationError(
            "TLS keys need the cryptography package: pip install 'coopctrl[processes]'"
        ) from None

    def name(text: str):
        return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, text)])

    def pem(key) -> str:
        return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                 serialization.NoEncryption()).decode()  # fmt: skip

    now = datetime.datetime.now(datetime.timezone.utc)
    life = (now - datetime.timedelta(minutes=5), now + datetime.timedelta(days=CERTIFICATE_DAYS))
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = name(f"coopctrl team {team}")

    def builder(subject, public_key):
        return (x509.CertificateBuilder().subject_name(subject).issuer_name(ca_name)
                .public_key(public_key).serial_number(x509.random_serial_number())
                .not_valid_before(life[0]).not_valid_after(life[1]))  # fmt: skip

    def usage(**allowed):
        names = ("digital_signature", "content_commitment", "key_encipherment",
                 "data_encipherment", "key_agreement", "key_cert_sign", "crl_sign",
                 "encipher_only", "decipher_only")  # fmt: skip
        return x509.KeyUsage(**{n: allowed.get(n, False) for n in names})

    ca = (builder(ca_name, ca_key.public_key())
          .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
          .add_extension(usage(key_cert_sign=True, crl_sign=True), critical=True)
          .sign(ca_key, hashes.SHA256()))  # fmt: skip
    out = {"ca": ca.public_bytes(serialization.Encoding.PEM).decode(), "hosts": list(hosts),
           "certificates": {}}  # fmt: skip
    for user in users:
        key = ec.generate_private_key(ec.SECP256R1())
        b = (builder(name(user), key.public_key())
             .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
             .add_extension(usage(digital_signature=True), critical=True))  # fmt: skip
        if user == _SERVER:
            alt = []
            for host in hosts:
                try:
                    alt.append(x509.IPAddress(ipaddress.ip_address(host)))
                except ValueError:
                    alt.append(x509.DNSName(host))
            # it serves the team, and the owner's own sessions connect with it
            b = (b.add_extension(x509.SubjectAlternativeName(alt), critical=False)
                 .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                                       ExtendedKeyUsageOID.CLIENT_AUTH]),
                                critical=False))  # fmt: skip
        else:
            b = b.add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.CLIENT_AUTH]),
                                critical=False)  # fmt: skip
        cert = b.sign(ca_key, hashes.SHA256())
        out["certificates"][user] = [cert.public_bytes(serialization.Encoding.PEM).decode(),
                                     pem(key)]  # fmt: skip
    return out


def _check_host(host: str) -> str:
    """``host`` as a listen or connect address: an IP address or a DNS name."""
    import ipaddress

    try:
        return str(ipaddress.ip_address(host))
    except ValueError:
        pass
    if not re.fullmatch(r"(?=.{1,253}$)[A-Za-z0-9]([A-Za-z0-9-]{0,62}[A-Za-z0-9])?"
                        r"(\.[A-Za-z0-9]([A-Za-z0-9-]{0,62}[A-Za-z0-9])?)*", host):  # fmt: skip
        raise ConfigurationError(f"host: an IP address or a DNS name, got {host!r}")
    return host


def is_loopback(host: str) -> bool:
    """Whether ``host`` is this machine's loopback interface (``localhost``, ``127.x``, ``::1``)."""
    import ipaddress

    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@dataclass(frozen=True)
class TeamKeys:
    """A team's offline credentials: a Zenoh user and password for the server and for each
    robot process, the team's random Zenoh id prefix and, for TLS, a certificate per process
    signed by the team's own authority.

    On disk (:meth:`write`, :meth:`read`) a folder of mode ``0700`` holding ``keys.json``,
    with the server's Zenoh's ``dictionary.txt`` (``user:password`` lines) and with TLS
    ``ca.pem``, ``<user>.pem`` and ``<user>-key.pem``, all ``0600``; :meth:`read` refuses files
    that anyone but their owner can read. A folder holds the whole team (the server's view,
    which any process may use on one machine) or one robot's own (:meth:`member`,
    :meth:`write_per_process`).

    Attributes:
        team: the team's name. passwords: user name -> password (``server``, ``robot0``, ...).
        zid_prefix: 16 hex digits, the first not 0; a session's id is the prefix and two more
            of whose it is.
        tls: the TLS material (:func:`_certificates`: the authority's certificate, the hosts the
            server's names, each user's certificate and key), or ``None`` (loopback TCP only).
        folder: where the keys were read from (``None`` before :meth:`write`).
    """

    team: str
    passwords: dict
    zid_prefix: str
    tls: dict | None = None
    folder: Path | None = None

    @classmethod
    def generate(cls, team: str, n_robots: int = 2, tls_hosts=None) -> TeamKeys:
        """Fresh random credentials for the server and ``n_robots`` robots; with
        ``tls_hosts`` (the names or addresses the server listens on) TLS certificates too."""
        if not 1 <= n_robots <= MAX_ROBOTS:
            raise ConfigurationError(f"n_robots: 1 to {MAX_ROBOTS}, got {n_robots!r}")
        users = [_SERVER] + [f"robot{i}" for i in range(n_robots)]
        # a Zenoh id is a hex number: no leading zero
        prefix = secrets.choice("123456789abcdef") + secrets.token_hex(8)[1:]
        tls = None
        if tls_hosts is not None:
            hosts = list(dict.fromkeys(_check_host(h) for h in tls_hosts))
            if not hosts:
                raise ConfigurationError("tls_hosts: at least one name for the server")
            tls = _certificates(team, users, hosts)
        return cls(team, {u: secrets.token_hex(16) for u in users}, prefix, tls)

    @staticmethod
    def user(index: int | None) -> str:
        """The user name of robot ``index`` (``None``: the server)."""
        return _SERVER if index is None else f"robot{index}"

    def zid(self, index: int | None) -> str:
        """The Zenoh id of robot ``index``'s session (``None``: the server's)."""
        return self.zid_prefix + ("ff" if index is None else f"{index:02x}")

    def member(self, user: str) -> TeamKeys:
        """What the process of ``user`` needs and nothing more: its own password, and with TLS
        the authority's certificate and its own certificate and key (not yet on disk). The
        server's view is the whole team (it checks everyone's password)."""
        if user not in self.passwords:
            raise ConfigurationError(f"user: one of {', '.join(self.passwords)}, got {user!r}")
        if user == _SERVER:
            return TeamKeys(self.team, self.passwords, self.zid_prefix, self.tls)
        tls = None
        if self.tls is not None:
            tls = {**self.tls, "certificates": {user: self.tls["certificates"][user]}}
        return TeamKeys(self.team, {user: self.passwords[user]}, self.zid_prefix, tls)

    def write_per_process(self, folder) -> Path:
        """Write each process's keys into its own subfolder of ``folder`` (:meth:`member`):
        ``server/`` (the whole team) and ``robot<i>/`` (robot ``i``'s own), so that each machine
        is given only its own. Returns ``folder``."""
        folder = Path(folder)
        folder.mkdir(mode=0o700, parents=True, exist_ok=True)
        os.chmod(folder, 0o700)
        for user in self.passwords:
            self.member(user).write(folder / user)
        return folder

    def tls_files(self, user: str) -> tuple[Path, Path, Path]:
        """The authority's certificate, ``user``'s certificate and its key, on disk."""
        if self.tls is None or self.folder is None:
            raise ConfigurationError(
                "--tls: these keys have no TLS certificates; make keys with coopctrl keys"
            )
        return self.folder / "ca.pem", self.folder / f"{user}.pem", self.folder / f"{user}-key.pem"

    def write(self, folder) -> TeamKeys:
        """Write the keys into ``folder`` (created ``0700``; the files ``0600``)."""
        folder = Path(folder)
        folder.mkdir(mode=0o700, parents=True, exist_ok=True)
        os.chmod(folder, 0o700)
        body = {"team": self.team, "zid_prefix": self.zid_prefix, "passwords": self.passwords,
                "tls_hosts": None if self.tls is None else self.tls["hosts"]}  # fmt: skip
        files = {"keys.json": json.dumps(body, indent=1)}
        if _SERVER in self.passwords:  # the listener checks everyone's password
            files["dictionary.txt"] = "".join(f"{u}:{p}\n" for u, p in self.passwords.items())
        if self.tls is not None:
            files["ca.pem"] = self.tls["ca"]
            for user, (cert, key) in self.tls["certificates"].items():
                files[f"{user}.pem"], files[f"{user}-key.pem"] = cert, key
        for name, text in files.items():
            path = folder / name
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
            with os.fdopen(fd, "w") as handle:
                handle.write(text)
            os.chmod(path, 0o600)
        return TeamKeys(self.team, self.passwords, self.zid_prefix, self.tls, folder)

    @classmethod
    def read(cls, folder, team: str) -> TeamKeys:
        """The keys in ``folder`` for ``team``.

        Raises:
            ConfigurationError: missing or malformed, another team's, or readable by anyone
                but their owner.
        """
        folder = Path(folder)
        try:
            body = json.loads((folder / "keys.json").read_text())
            users = list(body["passwords"])
            hosts = body.get("tls_hosts")
            paths = [folder / "keys.json"]
            if _SERVER in users:
                paths.append(folder / "dictionary.txt")
            if hosts is not None:
                paths += [folder / "ca.pem"]
                paths += [folder / f"{u}{ext}" for u in users for ext in (".pem", "-key.pem")]
            for path in paths:
                mode = os.stat(path).st_mode
                if mode & (stat.S_IRWXG | stat.S_IRWXO):
                    raise ConfigurationError(
                        f"--keys: {path} is readable by others (mode {stat.S_IMODE(mode):o});"
                        " chmod 600 it, or make new keys with coopctrl keys"
                    )
            tls = None
            if hosts is not None:
                tls = {"ca": (folder / "ca.pem").read_text(), "hosts": [str(h) for h in hosts],
                       "certificates": {u: [(folder / f"{u}.pem").read_text(),
                                            (folder / f"{u}-key.pem").read_text()]
                                        for u in users}}  # fmt: skip
            keys = cls(str(body["team"]), dict(body["passwords"]), str(body["zid_prefix"]),
                       tls, folder)  # fmt: skip
        except (OSError, ValueError, KeyError, TypeError) as exc:
            if (folder / _SERVER / "keys.json").exists():
                raise ConfigurationError(
                    f"--keys: {folder} holds one folder per process: give this process its"
                    f" own ({folder / _SERVER} or {folder / 'robot<i>'})"
                ) from None
            raise ConfigurationError(f"--keys: no team keys in {folder} ({exc})") from None
        if not (len(keys.zid_prefix) == 16 and keys.zid_prefix[0] in "123456789abcdef"
                and all(ch in "0123456789abcdef" for ch in keys.zid_prefix)):  # fmt: skip
            raise ConfigurationError(f"--keys: a malformed zid_prefix in {folder}")
        if keys.team != team:
            raise ConfigurationError(
                f"--keys: the keys in {folder} are team {keys.team!r}'s, not {team!r}'s"
            )
        return keys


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


class RemoteController:
    """The server's stand-in for a robot process: :meth:`step` publishes the robot's sample and
    waits for its torque; it carries what the runner logs (pose error, ``e/rho``, faults)."""

    sensing = "sampled"
    loop_gain = None
    wrench_filter = None

    def __init__(self, session, team: str, index: int, nv: int, timeout: float,
                 clock=None, hold=None) -> None:  # fmt: skip
        from ..safety import Faults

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
        self._xi = None
        self._k = -1  # the step last sent
        self._answered = -1  # the step last answered
        self._fault: str | None = None  # the first protocol break heard
        self._left: str | None = None  # why the robot's process is gone (its token dropped)
        self._secret: bytes | None = None  # the handshake's, once bound (bind)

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
        size = 8 * (14 + self.nv)  # step, torques, pose error (6), e/rho (6), safe mode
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
        message = np.concatenate([[self._k, t], q, v, wrench]).astype(np.float64)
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
        n = self.nv
        values = reply.tolist()
        if not all(map(math.isfinite, values[1 : 1 + n])):
            raise ProtocolError(f"robot {self.index} sent a non-finite torque for step {self._k}")
        self._error = reply[1 + n : 7 + n].copy()
        no_xi = all(map(math.isnan, values[7 + n : 13 + n]))
        self._xi = None if no_xi else reply[7 + n : 13 + n].copy()
        self.faults.safe_mode = bool(values[-1])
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


class _Youbots3DTeam:
    """The youbots-3d run ``exact`` as a process team: what the server and each robot's
    process build from a :class:`~coopctrl.scenarios.youbots3d.Youbots3DConfig`."""

    n_robots = 2

    def __init__(self, cfg) -> None:
        self.cfg = cfg
        self.dt, self.duration, self.log_every = cfg.dt, cfg.duration, cfg.log_every

    def setup(self):
        """The plant at the start and its wrist sensors."""
        from .youbots3d import build

        setup = build(self.cfg, "exact")
        return setup.plant, setup.sensors

    def settings(self, index: int) -> dict:
        from .youbots3d import controller_settings

        return controller_settings(self.cfg, index)

    def controller(self, index: int, delay: int):
        from .youbots3d import build_controller

        return build_controller(self.cfg, "exact", index, delay=delay)

    def result(self, log, plant, sensing: dict, processes: dict, wall_time_s: float):
        """The study written as ``coopctrl youbots-3d`` writes one run."""
        from .youbots3d import Youbots3DRun, Youbots3DStudy, _metrics, scenario_geometry

        trajectory = scenario_geometry(self.cfg)[3]  # the leader's path, as build() makes it
        run = Youbots3DRun("exact", log, plant, trajectory, {})
        run.metrics = _metrics(self.cfg, run, "sampled")
        run.metrics["sensing"].update(sensing)
        run.metrics["processes"] = processes
        return Youbots3DStudy(self.cfg, {"exact": run}, wall_time_s)


class _FileTeam:
    """A team file's team as a process team (:class:`~coopctrl.scenarios.team_file.TeamFile`;
    a follower's process reads the follower's file, its offline constants only)."""

    log_every = 1

    def __init__(self, team_file) -> None:
        if team_file.run["sensing"] != "sampled":
            raise ConfigurationError(
                f"{team_file.path.name}: run.sensing: a process team's readings are sampled"
                f" ('ideal' solves the loop in one process), got {team_file.run['sensing']!r}"
            )
        self.team_file = team_file
        self.n_robots = len(team_file.robots)
        self.dt, self.duration = team_file.run["dt"], team_file.run["duration"]

    def setup(self):
        plant, _, _ = self.team_file.setup()
        return plant, None

    def settings(self, index: int) -> dict:
        return self.team_file.settings(index)

    def controller(self, index: int, delay: int):
        believed, team, _ = self.team_file.offline_constants()
        return self.team_file.controller(index, believed[index], team, delay)

    def result(self, log, plant, sensing: dict, processes: dict, wall_time_s: float):
        """The run written as ``coopctrl simulate --team`` writes it."""
        from .team_file import team_run

        run = team_run(self.team_file, plant, log, self.duration, wall_time_s)
        run.metrics["sensing"] = sensing
        run.metrics["processes"] = processes
        return run


def process_team(cfg):
    """The process team of the youbots-3d settings, or of a team file: what the server and each
    robot's process build from it.

    Raises:
        ConfigurationError: a team file that cannot run as processes (instantaneous sensing).
    """
    from .team_file import TeamFile

    return _FileTeam(cfg) if isinstance(cfg, TeamFile) else _Youbots3DTeam(cfg)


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
    from ..sim.runner import run_closed_chain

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

    from .. import _io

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


#: What a robot's settings answer adds (not compared by the handshake): its secret (hex) and,
#: once it runs, its filter.
_RUN_STATE = ("secret", "filter", "filter_alpha", "loop_gain")
#: The size of a robot process's secret [bytes].
_SECRET_BYTES = 16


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


def run_robot(
    cfg, team: str, index: int, connect: str, keys: TeamKeys, delay: int = 1,
    idle_timeout: float = 60.0,
) -> int:  # fmt: skip
    """Robot ``index``'s process: its controller from the offline constants, subscribed to its
    own state key only, until the server says stop; it answers on :func:`settings_key` with
    what its controller was built from (the server's handshake). It listens on no port: it
    connects to the server, whose access control is the only way in. Returns the steps it answered.

    Args:
        cfg: the settings (a follower's: its offline constants only). team: the team's name.
        index: 0 (the leader) or 1. connect: the server's endpoint. keys: the team's
            :class:`TeamKeys`. delay: its readings' age in steps. idle_timeout: [s].

    Raises:
        RobotLostError: no sample from the server for ``idle_timeout`` seconds (it is not
            there, or it died).
    """
    zenoh = _zenoh()
    served = process_team(cfg)
    controller = served.controller(index, delay)
    nq, nv = controller.robot.nq, controller.robot.nv
    session = _connect(zenoh, zenoh_config(keys, index, connect=[connect]), connect, index,
                       idle_timeout)  # fmt: skip
    done = threading.Event()
    answered = [0]
    last_step = [-1.0]  # the steps grow (by one in lockstep; real time may drop a state)
    failure: list[CoopCtrlError] = []
    last = [time.monotonic()]
    publisher = session.declare_publisher(torque_key(team, index))
    secret = secrets.token_bytes(_SECRET_BYTES)  # told the server only, attached to each torque
    size = 2 + nq + nv + 6  # step, time, q, v, the wrist wrench
    has_xi = hasattr(controller, "normalized_error")

    def on_state(sample) -> None:
        raw = sample.payload.to_bytes()
        last[0] = time.monotonic()
        if done.is_set():
            return
        if raw == _STOP_MESSAGE:
            done.set()
            return
        if raw[:8] == _REFUSED and len(raw) >= 16:  # stopped by the server, which says why
            status = np.frombuffer(raw[8:16], dtype=np.float64)[0]
            why = bytes(raw[16:]).decode("utf-8", "replace")
            kind = ConfigurationError if status == 2.0 else ProtocolError
            failure.append(kind(f"robot {index}: the plant server stopped it: {why}"))
            done.set()
            return
        answer = controller._answer_message(raw, last_step[0])  # a regular step, in one call
        if answer is not None:
            reply, last_step[0] = answer
        else:  # anything else, through the controller's step and the checks below
            reply = python_answer(raw)
            if reply is None:
                return
        try:
            publisher.put(reply, attachment=secret)
        except Exception:  # zenoh's ZError: the session closed under a late callback
            if done.is_set():
                return
            raise
        answered[0] += 1

    def python_answer(raw: bytes) -> bytes | None:
        """The answer to a state message through the controller's step, or ``None`` after a
        failure (recorded; the process stops)."""
        k = math.nan
        if len(raw) == 8 * size:  # one copy, which q, v and F are views of
            data = np.frombuffer(raw, dtype=np.float64).copy()
            k = data.item(0)
        if not (math.isfinite(k) and k > last_step[0] and k == int(k)):
            whole = len(raw) % 8 == 0 and len(raw) > 0
            first = np.frombuffer(raw[:8], dtype=np.float64)[0] if whole else "none"
            failure.append(ProtocolError(
                f"robot {index}: a state message from the plant server after step"
                f" {int(last_step[0])} of {len(raw)} bytes (expected {8 * size}) for step"
                f" {first}: malformed or out of sequence, the process stops"
            ))  # fmt: skip
            done.set()
            return
        last_step[0] = k
        q, v, F = data[2 : 2 + nq], data[2 + nq : 2 + nq + nv], data[-6:]
        try:
            tau = controller.step(data.item(1), q, v, F)
        except CoopCtrlError as exc:  # refused: the process stops and says why
            exc.args = (f"robot {index} at step {int(k)}: {exc}",)
            failure.append(exc)
            done.set()
            return
        reply = np.empty(14 + nv)  # step, torques, pose error, e/rho (NaN: none), safe mode
        reply[0] = k
        reply[1 : 1 + nv] = tau
        reply[1 + nv : 7 + nv] = controller.last_error
        xi = controller.normalized_error() if has_xi else None
        reply[7 + nv : 13 + nv] = np.nan if xi is None else xi
        reply[-1] = float(controller.faults.safe_mode)
        return reply.tobytes()

    settings = {**served.settings(index), "delay": delay}

    def on_settings(query) -> None:  # the handshake, and after the run its filter
        flt = controller.wrench_filter
        gain = controller.loop_gain
        answer = {**settings, "secret": secret.hex(), "filter": None if flt is None else repr(flt),
                  "filter_alpha": getattr(flt, "alpha", None),
                  "loop_gain": None if gain is None else float(gain)}  # fmt: skip
        query.reply(query.key_expr, json.dumps(answer))

    session.declare_queryable(settings_key(team, index), on_settings)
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
        done.set()  # callbacks still running under the closing session answer no more
        token.undeclare()
        session.close()
    if failure:
        raise failure[0]
    if controller.faults.safe_mode:
        raise SensorFaultError(f"robot {index}: {controller.faults.reason}")
    return answered[0]
