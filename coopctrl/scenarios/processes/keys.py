"""A team's credentials: one Zenoh user and password per process, the team's random Zenoh
id prefix, and TLS certificates signed by an authority of its own (:class:`TeamKeys`)."""

from __future__ import annotations

import json
import os
import re
import secrets
import stat
from dataclasses import dataclass
from pathlib import Path

from ...errors import (
    ConfigurationError,
)

_SERVER = "server"  # the server's user name and the last byte of its Zenoh id (ff)


#: The most robots a team of processes has (a robot's Zenoh id ends in its index, one byte
#: below the server's ``ff``).
MAX_ROBOTS = 254


#: A team's name: a plain key chunk, no Zenoh wildcards.
TEAM_NAME = r"[A-Za-z0-9_-]+"


#: The names the server's TLS certificate carries unless told others (``coopctrl keys --host``).
LOOPBACK_HOSTS = ("localhost", "127.0.0.1")
#: How long a team's TLS certificates are valid [days].
CERTIFICATE_DAYS = 365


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
