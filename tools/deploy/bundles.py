"""A deployment on disk: the CA, one bundle per process and the router's access control.

`write_keys` makes a private CA and, per process, a key and a certificate
whose common name is the process (`world`, `leader`, `recorder`,
`observer`, `viewer`, `robot-0` …; with a ROS 2 side, `--ros-domain`,
also `bridge` and `ros2-peer`, whose rules tools/ros2/acl.py derives from
the ROS 2 topic table), and a router certificate for the router's host.
The router listens on TLS only, requires a client certificate and grants
each common name exactly what its role needs (default: deny): robot i may publish only swarm/robot/i/cmd and its own
liveliness token, and subscribe only to swarm/robot/i/sense and the
leader. Every host gets a bundle, DIR/hosts/<name>/, with its key, its
certificate, the CA certificate and its zenoh config (which embeds them, so
the bundle works wherever it is copied); the CA's key stays in DIR/ca/.
`add` admits more robots, `revoke` refuses one process from the router's
next restart, `rotate` gives one process a new key.

Every argument, and the deployment's own files, are checked before anything
is written; every change is built beside DIR and swapped in whole
(tools/deploy/staging.py), so a failure leaves DIR as it was, and a file in
DIR that the tool did not write is never removed.

Over plain TCP (only with --insecure-plaintext) processes authenticate with
zenoh's user/password instead, and every payload crosses the wire readable.
"""

from __future__ import annotations

import base64
import dataclasses
import datetime as dt
import errno
import ipaddress
import json
import math
import os
import re
import secrets
import stat
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from swarm.keys import ROLES, Keys
from swarm.tools.deploy import staging
from swarm.tools.deploy.certs import ROOT_DAYS, Authority
from swarm.tools.deploy.staging import DeployError
from swarm.transport import LEASE_MS, MAX_MESSAGE_BYTES, RETRY, rate_limits

if TYPE_CHECKING:   # the ROS 2 room is imported only by a deployment with a ROS 2 side
    from swarm.tools.ros2.acl import Grant, Side

__all__ = ["DeployError", "Deployment", "add", "owned", "processes", "revoke", "role_rules", "rotate",
           "write_keys"]

# What each role may do, from the router's point of view: "ingress" is what
# the process sends to the router, "egress" what the router forwards to it.
# A publisher also needs to hear (egress) the subscriber declarations on its
# keys: zenoh publishers send nothing while they believe no one listens.
DATA = ["put", "delete"]
SUBSCRIBE = ["declare_subscriber"]
TOKEN = ["liveliness_token"]
WATCH = ["declare_liveliness_subscriber", "liveliness_query"]


def _rule(flow: str, messages: list[str], keys: list[str]) -> dict[str, Any]:
    return {"flows": [flow], "messages": messages, "key_exprs": keys}


def _publishes(keys: list[str], prefix: str) -> list[dict[str, Any]]:
    """Put on keys, and hear the subscriber declarations a publisher waits for."""
    return [_rule("ingress", DATA, keys), _rule("egress", SUBSCRIBE, [*keys, f"{prefix}/**"])]


def _subscribes(keys: list[str]) -> list[dict[str, Any]]:
    return [_rule("ingress", SUBSCRIBE, keys), _rule("egress", DATA, keys)]


def role_rules(role: str, ident: str, prefix: str, side: Side | None = None) -> list[dict[str, Any]]:
    """A process's rules, from the key table (swarm/keys.py): what its role writes and
    reads, its own liveliness token, and everyone's tokens if it watches them; with a
    ROS 2 side, what the ROS 2 topic table gives it there (tools/ros2/acl.py)."""
    keys, spec = Keys(prefix), ROLES[role]
    rules = []
    writes = keys.writes(role, ident)
    if writes:
        rules += _publishes(writes, keys.prefix)
    reads = keys.reads(role, ident)
    if reads:
        rules += _subscribes(reads)
    if spec.token:
        rules.append(_rule("ingress", TOKEN, [keys.alive(role, ident)]))
    if spec.watches:
        rules += [_rule("ingress", WATCH, [keys.all_alive]), _rule("egress", TOKEN, [keys.all_alive])]
    if side is not None:
        from swarm.tools.ros2.acl import grant
        rules += _ros2_rules(grant(role, ident, side, keys.prefix), side, keys.prefix)
    return rules


def _ros2_rules(grant: Grant, side: Side, prefix: str) -> list[dict[str, Any]]:
    rules = []
    if grant.writes:
        rules += _publishes(grant.writes, str(side.domain))
    if grant.commands:
        rules += _publishes(grant.commands, prefix)
    if grant.reads:
        rules += _subscribes(grant.reads)
    if grant.tokens:
        rules.append(_rule("ingress", TOKEN, grant.tokens))
    if grant.watches:
        rules += [_rule("ingress", WATCH, grant.watches), _rule("egress", TOKEN, grant.watches)]
    return rules


def processes(robots: int, ros2: bool = False) -> list[tuple[str, str, str]]:
    """(name, role, id) of every process that gets credentials; the name is its
    certificate's common name, its ACL subject and its bundle's directory. The ros2
    roles (the bridge, a ROS 2 machine's nodes) only in a deployment with a ROS 2 side."""
    fixed = [(role, role, "0") for role, spec in ROLES.items() if role != "robot" and (ros2 or not spec.ros2)]
    return fixed + [(f"robot-{i}", "robot", str(i)) for i in range(robots)]


# ---- what a deployment may be ----

DAYS = 365.0
# Shorter than this, a certificate expires before it can be copied to its host;
# longer than the root CA (which signs every issuer), it outlives its chain.
MIN_DAYS, MAX_DAYS = 1 / 24, float(ROOT_DAYS)
# Every robot costs three key pairs to make and nine rules in the router's ACL,
# which the router walks for each message; a swarm beyond this is not one router's.
MAX_ROBOTS = 10_000
MAX_RATE_HZ = 1e6          # zenoh's downsampling takes a frequency; above this it limits nothing
MAX_ENDPOINT = 300
PLAINTEXT_FLAG = "--insecure-plaintext"
_LABEL = re.compile(r"[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}[A-Za-z0-9])?")
_PORT = re.compile(r"[0-9]{1,5}")
_PREFIX = re.compile(r"[A-Za-z0-9_.~-]{1,64}(?:/[A-Za-z0-9_.~-]{1,64}){0,7}")
_PASSWORD = re.compile(r"[A-Za-z0-9_-]{16,128}")


def check_days(days: object) -> float:
    """A certificate lifetime, in days."""
    if isinstance(days, bool) or not isinstance(days, (int, float)) \
            or not (math.isfinite(days) and MIN_DAYS <= days <= MAX_DAYS):
        raise DeployError(f"--days {days!r}: a certificate must be valid from an hour (0.0417) to {MAX_DAYS:g} "
                          f"days (the root CA's lifetime)")
    return float(days)


def _host_ok(host: str) -> bool:
    """An IPv4 address, an IPv6 address in brackets, or an ASCII DNS name (RFC 1123)."""
    if host.startswith("[") and host.endswith("]"):
        try:
            ipaddress.IPv6Address(host[1:-1])
            return True
        except ValueError:
            return False
    try:
        ipaddress.IPv4Address(host)
        return True
    except ValueError:
        pass
    labels = host.split(".")
    return (len(host) <= 253 and all(_LABEL.fullmatch(label) for label in labels)
            and not labels[-1].isdigit())   # 999.1.1.1 is a mistyped address, not a name


def check_endpoint(endpoint: object, flag: str) -> None:
    """SCHEME/HOST:PORT, scheme tls or tcp, a host a certificate can name, a port."""
    if not isinstance(endpoint, str) or len(endpoint) > MAX_ENDPOINT:
        raise DeployError(f"{flag}: an endpoint SCHEME/HOST:PORT of at most {MAX_ENDPOINT} characters")
    scheme, slash, address = endpoint.partition("/")
    host, colon, port = address.rpartition(":")
    if not slash or not colon or not host:
        raise DeployError(f"{flag} {endpoint!r} is not SCHEME/HOST:PORT (e.g. tls/192.0.2.10:7447)")
    if scheme not in ("tls", "tcp"):
        raise DeployError(f"{flag} {endpoint!r}: the scheme must be tls (or tcp with {PLAINTEXT_FLAG})")
    if not _PORT.fullmatch(port) or not 1 <= int(port) <= 65535:
        raise DeployError(f"{flag} {endpoint!r}: the port must be a number from 1 to 65535")
    if not _host_ok(host):
        raise DeployError(f"{flag} {endpoint!r}: {host!r} is neither an IP address ([...] for IPv6) nor a DNS "
                          f"name of letters, digits, '-' and '.' (a name outside ASCII in its xn-- form)")


@dataclass(frozen=True)
class Deployment:
    """What `keys` was asked for, kept in DIR/deploy.json so that `add`, `revoke` and
    `rotate` rebuild the router's config the same way. Checked when made: a
    Deployment that exists is one every command can carry out."""

    robots: int
    router: str
    prefix: str = "swarm"
    rate_limit: float | None = None
    days: float = DAYS
    listen: str | None = None   # where the router binds, if not the address clients use (e.g. tls/0.0.0.0:7447)
    ros_domain: int | None = None   # a ROS 2 side (tools/ros2/acl.py): its ROS_DOMAIN_ID
    ros2_drive: tuple[int, ...] = ()   # robots the bridge drives from ROS 2's cmd_vel

    def __post_init__(self) -> None:
        if not isinstance(self.robots, int) or isinstance(self.robots, bool) \
                or not 0 <= self.robots <= MAX_ROBOTS:
            raise DeployError(f"--robots {self.robots!r}: a number of robots from 0 to {MAX_ROBOTS}")
        check_endpoint(self.router, "--router")
        if self.listen is not None:
            check_endpoint(self.listen, "--listen")
            if self.listen.partition("/")[0] != self.scheme:
                raise DeployError(f"--listen {self.listen} and --router {self.router} must use the same scheme")
        if not isinstance(self.prefix, str) or not _PREFIX.fullmatch(self.prefix):
            raise DeployError(f"--prefix {self.prefix!r}: key-expression chunks of letters, digits and _.~- "
                              f"joined by '/' (no wildcards)")
        rate = self.rate_limit
        if rate is not None and (isinstance(rate, bool) or not isinstance(rate, (int, float))
                                 or not (math.isfinite(rate) and 0 < rate <= MAX_RATE_HZ)):
            raise DeployError(f"--rate-limit {self.rate_limit!r}: a rate in Hz above 0 and at most "
                              f"{MAX_RATE_HZ:g} (omit it for no limit)")
        check_days(self.days)
        self._check_ros2()

    def _check_ros2(self) -> None:
        domain, drive = self.ros_domain, self.ros2_drive
        from swarm.tools.ros2.rmw import MAX_DOMAIN
        if domain is not None and (isinstance(domain, bool) or not isinstance(domain, int)
                                   or not 0 <= domain <= MAX_DOMAIN):
            raise DeployError(f"--ros-domain {domain!r}: a ROS domain id from 0 to {MAX_DOMAIN}")
        if not isinstance(drive, (list, tuple)) or len(drive) > self.robots \
                or not all(isinstance(i, int) and not isinstance(i, bool) and 0 <= i < self.robots for i in drive) \
                or len(set(drive)) != len(drive):
            raise DeployError(f"--ros2-drive: distinct robot ids from 0 to {self.robots - 1}")
        if drive and domain is None:
            raise DeployError("--ros2-drive needs --ros-domain (the ROS 2 side the bridge drives robots from)")
        object.__setattr__(self, "ros2_drive", tuple(sorted(drive)))   # a JSON list read back, in order

    @property
    def side(self) -> Side | None:
        """The ROS 2 side, or None for a deployment without one."""
        if self.ros_domain is None:
            return None
        from swarm.tools.ros2.acl import Side
        return Side(self.ros_domain, self.robots, self.ros2_drive)

    @classmethod
    def from_json(cls, text: bytes, where: Path) -> Deployment:
        """A deploy.json, every field checked; anything else is refused in one line."""
        try:
            data = json.loads(text)
        except (ValueError, RecursionError) as e:   # also bad UTF-8 and integers of thousands of digits
            raise DeployError(f"{where} is not JSON: {e}") from None
        fields = {f.name for f in dataclasses.fields(cls)}
        if not isinstance(data, dict) or not {"robots", "router"} <= set(data) <= fields:
            raise DeployError(f"{where} is not a deployment: an object with robots, router and only "
                              f"{', '.join(sorted(fields - {'robots', 'router'}))} besides")
        try:
            return cls(**data)
        except DeployError as e:
            raise DeployError(f"{where}: {e}") from None

    def to_json(self) -> bytes:
        return (json.dumps(asdict(self), indent=2) + "\n").encode()

    @property
    def scheme(self) -> str:
        return self.router.split("/", 1)[0]

    @property
    def host(self) -> str:
        address = self.router.split("/", 1)[1]
        return address.rsplit(":", 1)[0]

    def names(self) -> list[str]:
        return [name for name, _, _ in processes(self.robots, self.side is not None)]

    def role_of(self, name: str) -> tuple[str, str]:
        for stem, role, ident in processes(self.robots, self.side is not None):
            if stem == name:
                return role, ident
        raise DeployError(f"no process called {name!r} in this deployment (one of: router, "
                          f"{', '.join(self.names())})")


def _check_plaintext(deployment: Deployment, plaintext: bool) -> None:
    if deployment.scheme == "tcp" and not plaintext:
        address = deployment.router.split("/", 1)[1]
        raise DeployError(f"refusing {deployment.router}: plain TCP carries every command, scan and the leader "
                          f"readable and alterable by anyone on the path; use tls/{address}, or pass "
                          f"{PLAINTEXT_FLAG} to accept that risk")


# ---- files ----

SECRET, PUBLIC = 0o600, 0o644
# The largest file a command reads back (passwords.json of MAX_ROBOTS processes is ~0.5 MB).
MAX_READ = 4 * 1024 * 1024
TLS_BUNDLE = ("key.pem", "cert.pem", "ca.pem", "zenoh.json5")


def _bundle(name: str, file: str = "") -> str:
    return f"hosts/{name}/{file}" if file else f"hosts/{name}"


def _issuer(name: str) -> str:
    return f"ca/issuers/{name}.pem"


def owned(deployment: Deployment, revoked: set[str]) -> set[str]:
    """Every file swarm deploy writes for this deployment, relative to DIR: what a
    later command may replace, and the only files it ever removes."""
    members = [name for name in deployment.names() if name not in revoked]
    files = {"deploy.json", "ca/revoked.json", _bundle("router", "zenoh.json5")}
    if deployment.scheme == "tls":
        files |= {"ca/ca-key.pem", "ca/ca.pem", _issuer("router"),
                  *(_bundle("router", f) for f in ("key.pem", "cert.pem", "ca.pem", "clients.pem"))}
        for name in members:
            files |= {_issuer(name), *(_bundle(name, f) for f in TLS_BUNDLE)}
    else:
        files |= {"ca/passwords.json", _bundle("router", "credentials.txt"),
                  *(_bundle(name, "zenoh.json5") for name in members)}
    return files


class Store:
    """A deployment's files in root (a new tree being built), as they will be found
    at home (DIR): DIR/deploy.json, ca/ (the CA key, every issuer, the revoked
    names, passwords over plain TCP) and hosts/<name>/ bundles. Every file is
    written anew (O_EXCL | O_NOFOLLOW), never through a link, and read only if it
    is a regular file of bounded size."""

    def __init__(self, root: Path, home: Path | None = None) -> None:
        self.root = root
        self.home = home or root

    def exists(self, rel: str) -> bool:
        return os.path.lexists(self.root / rel)

    def read(self, rel: str) -> bytes:
        try:
            fd = os.open(self.root / rel, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC)
        except FileNotFoundError:
            raise DeployError(f"{self.home / rel} is missing: not a deployment swarm deploy can change") from None
        except OSError as e:
            why = "a symbolic link, not a file swarm deploy wrote" if e.errno == errno.ELOOP else e.strerror
            raise DeployError(f"{self.home / rel}: {why}") from None
        with os.fdopen(fd, "rb") as f:
            st = os.fstat(f.fileno())
            if not stat.S_ISREG(st.st_mode) or st.st_size > MAX_READ:
                raise DeployError(f"{self.home / rel} is not a file swarm deploy wrote (not a regular file "
                                  f"of at most {MAX_READ} bytes)")
            return f.read(MAX_READ + 1)

    def directory(self, rel: str) -> None:
        """rel and every directory above it: real directories, 0700 (their keys are in them)."""
        path = self.root
        for part in Path(rel).parts:
            path = path / part
            try:
                os.mkdir(path, 0o700)
            except FileExistsError:
                if not stat.S_ISDIR(os.lstat(path).st_mode):
                    raise DeployError(f"{self.home / path.relative_to(self.root)} is not a directory, and "
                                      f"swarm deploy keeps its files there: move it away first") from None
            os.chmod(path, 0o700)

    def write(self, rel: str, data: bytes | str, mode: int) -> None:
        """rel created anew, with mode whatever the umask, so that no one else may ever
        read a secret; what was there (a link into the tree being replaced) is unlinked."""
        path = self.root / rel
        self.directory(str(Path(rel).parent))
        try:
            os.unlink(path)
        except FileNotFoundError:
            pass
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, mode)
        with os.fdopen(fd, "wb") as f:
            os.fchmod(f.fileno(), mode)
            f.write(data.encode() if isinstance(data, str) else data)

    def remove(self, rel: str) -> None:
        try:
            os.unlink(self.root / rel)
        except FileNotFoundError:
            pass

    def remove_directory(self, rel: str) -> None:
        """rel, if it is empty: a file put there by someone else stays, and so does it."""
        try:
            os.rmdir(self.root / rel)
        except OSError:
            pass

    def json(self, rel: str) -> Any:
        try:
            return json.loads(self.read(rel))
        except (ValueError, RecursionError) as e:
            raise DeployError(f"{self.home / rel} is not JSON: {e}") from None

    def authority(self) -> Authority:
        try:
            return Authority.from_pem(self.read("ca/ca-key.pem"), self.read("ca/ca.pem"))
        except (ValueError, TypeError) as e:
            raise DeployError(f"{self.home / 'ca'}: not the CA swarm deploy made ({e})") from None

    def config(self, name: str) -> Path:
        """Where a process's zenoh config will be, once the tree is in place."""
        return self.home / _bundle(name, "zenoh.json5")


def _revoked(store: Store, deployment: Deployment) -> set[str]:
    names, known = store.json("ca/revoked.json"), set(deployment.names())
    if not isinstance(names, list) or not all(isinstance(n, str) and n in known for n in names):
        raise DeployError(f"{store.home / 'ca/revoked.json'} is not a list of this deployment's process names")
    return set(names)


def _passwords(store: Store, deployment: Deployment, revoked: set[str]) -> dict[str, str]:
    """Over plain TCP, each process's password; each goes into a line of the router's
    dictionary, so nothing but the characters the tool itself draws is accepted."""
    passwords = store.json("ca/passwords.json")
    needed = {"router"} | {name for name in deployment.names() if name not in revoked}
    if not isinstance(passwords, dict) or not needed <= set(passwords) \
            or not all(isinstance(p, str) and _PASSWORD.fullmatch(p) for p in passwords.values()):
        raise DeployError(f"{store.home / 'ca/passwords.json'} does not hold a password for every process")
    return passwords


def _b64(pem: bytes) -> str:
    return base64.b64encode(pem).decode()


def _link(tls: dict[str, Any] | None, auth: dict[str, Any] | None) -> dict[str, Any]:
    link: dict[str, Any] = {"tx": {"lease": LEASE_MS}, "rx": {"max_message_size": MAX_MESSAGE_BYTES}}
    transport: dict[str, Any] = {"link": link}
    if tls is not None:
        link["protocols"] = ["tls"]  # never fall back to a plain link
        link["tls"] = {"enable_mtls": True, "close_link_on_expiration": True, **tls}
    if auth is not None:
        transport["auth"] = auth
    return transport


# ---- bundles ----

def _client_config(deployment: Deployment, auth: dict[str, Any] | None, tls: dict[str, Any] | None) -> str:
    return json.dumps({"mode": "client", "connect": {"endpoints": [deployment.router], "retry": RETRY},
                       "scouting": {"multicast": {"enabled": False}}, "transport": _link(tls, auth)}, indent=2)


def _write_tls_bundle(store: Store, deployment: Deployment, name: str, key: bytes, cert: bytes) -> None:
    """A process's bundle: its key and certificate, and the router's issuer (the one
    certificate it trusts) as ca.pem, all three also embedded in its zenoh config."""
    trust = store.read(_issuer("router"))
    store.write(_bundle(name, "key.pem"), key, SECRET)
    store.write(_bundle(name, "cert.pem"), cert, PUBLIC)
    store.write(_bundle(name, "ca.pem"), trust, PUBLIC)
    tls = {"root_ca_certificate_base64": _b64(trust), "connect_private_key_base64": _b64(key),
           "connect_certificate_base64": _b64(cert)}
    store.write(_bundle(name, "zenoh.json5"), _client_config(deployment, None, tls), SECRET)


def _issue(store: Store, deployment: Deployment, authority: Authority, name: str, days: float,
           members: list[str], now: dt.datetime | None = None) -> None:
    """A new key and certificate, under a new issuer, for one process (or the router),
    and its bundle; valid from now (default: this moment) for days. A new router
    issuer is what every client trusts, so the members' bundles are rewritten with it."""
    if name == "router":
        issued = authority.issue_server(deployment.host, days, now)
        store.write(_issuer("router"), issued.issuer, PUBLIC)
        store.write(_bundle("router", "key.pem"), issued.key, SECRET)
        store.write(_bundle("router", "cert.pem"), issued.cert, PUBLIC)
        store.write(_bundle("router", "ca.pem"), issued.issuer, PUBLIC)
        for client in members:
            if store.exists(_bundle(client, "key.pem")):   # a bundle without its key cannot be rewritten
                _write_tls_bundle(store, deployment, client, store.read(_bundle(client, "key.pem")),
                                  store.read(_bundle(client, "cert.pem")))
        return
    issued = authority.issue_client(name, days, now)
    store.write(_issuer(name), issued.issuer, PUBLIC)
    _write_tls_bundle(store, deployment, name, issued.key, issued.cert)


def _write_password_bundle(store: Store, deployment: Deployment, name: str, password: str) -> None:
    auth = {"usrpwd": {"user": name, "password": password}}
    store.write(_bundle(name, "zenoh.json5"), _client_config(deployment, auth, None), SECRET)


def _members(deployment: Deployment, revoked: set[str]) -> list[tuple[str, str, str]]:
    return [p for p in processes(deployment.robots, deployment.side is not None) if p[0] not in revoked]


def _write_router(store: Store, deployment: Deployment, revoked: set[str]) -> Path:
    """The router's config: its listener, the ACL of every process not revoked, and who
    may connect at all (trusted issuers over TLS, the password file over TCP)."""
    members = _members(deployment, revoked)
    rules, subjects, policies = [], [], []
    for name, role, ident in members:
        ids = []
        for k, rule in enumerate(role_rules(role, ident, deployment.prefix, deployment.side)):
            ids.append(f"{name}-{k}")
            rules.append({"id": ids[-1], "permission": "allow", **rule})
        subject = {"cert_common_names": [name]} if deployment.scheme == "tls" else {"usernames": [name]}
        subjects.append({"id": name, **subject})
        policies.append({"id": f"{name}-policy", "rules": ids, "subjects": [name]})
    if deployment.scheme == "tls":
        trusted = b"".join(store.read(_issuer(name)) for name, _, _ in members)
        store.write(_bundle("router", "clients.pem"), trusted, PUBLIC)
        transport = _link({"root_ca_certificate_base64": _b64(trusted),
                           "listen_private_key_base64": _b64(store.read(_bundle("router", "key.pem"))),
                           "listen_certificate_base64": _b64(store.read(_bundle("router", "cert.pem")))}, None)
    else:
        passwords = _passwords(store, deployment, revoked)
        dictionary = _bundle("router", "credentials.txt")
        store.write(dictionary, "".join(f"{name}:{passwords[name]}\n" for name, _, _ in members), SECRET)
        # the router reads the dictionary by name: where it will be, not where it is being made
        transport = _link(None, {"usrpwd": {"user": "router", "password": passwords["router"],
                                            "dictionary_file": str((store.home / dictionary).resolve())}})
    config: dict[str, Any] = {"mode": "router", "listen": {"endpoints": [deployment.listen or deployment.router]},
                              "scouting": {"multicast": {"enabled": False}}, "transport": transport,
                              "access_control": {"enabled": True, "default_permission": "deny",
                                                 "rules": rules, "subjects": subjects, "policies": policies}}
    if deployment.rate_limit:
        config["downsampling"] = rate_limits(Keys(deployment.prefix), deployment.robots, deployment.rate_limit)
    store.write(_bundle("router", "zenoh.json5"), json.dumps(config, indent=2), SECRET)
    return store.config("router")


def _set_revoked(store: Store, names: set[str]) -> None:
    store.write("ca/revoked.json", json.dumps(sorted(names)) + "\n", PUBLIC)


def _configs(out: Path, deployment: Deployment, revoked: set[str]) -> dict[str, Path]:
    store = Store(out)
    return {"router": store.config("router"),
            **{name: store.config(name) for name, _, _ in _members(deployment, revoked)}}


# ---- the commands ----

def _current(out: Path) -> tuple[Deployment, set[str]]:
    """The deployment in out, every file a later step reads checked first."""
    if not staging.inspect(out) or not os.path.lexists(out / "deploy.json"):
        raise DeployError(f"{out} holds no deployment (no deploy.json): run `swarm deploy keys` first")
    store = Store(out)
    deployment = Deployment.from_json(store.read("deploy.json"), out / "deploy.json")
    revoked = _revoked(store, deployment)
    if deployment.scheme == "tcp":
        _passwords(store, deployment, revoked)
    else:
        store.authority()
    return deployment, revoked


@contextmanager
def _changing(out: Path, deployment: Deployment, revoked: set[str]) -> Iterator[Store]:
    """A copy of the deployment to change; it replaces out if the block succeeds."""
    with staging.replacing(out, owned(deployment, revoked), keep_owned=True) as root:
        yield Store(root, out)


def write_keys(robots: int, router: str, out: Path, prefix: str = "swarm", rate_limit: float | None = None,
               days: float = DAYS, plaintext: bool = False, listen: str | None = None,
               force: bool = False, ros_domain: int | None = None,
               ros2_drive: tuple[int, ...] = ()) -> dict[str, Path]:
    """Everything a deployment needs, from scratch, into out: a new directory or an
    empty one, or (force) one that holds a deployment, whose CA and bundles are
    replaced while every file the tool did not write stays. With ros_domain, a ROS 2
    side (the bridge driving ros2_drive). Returns each process's zenoh config
    ("router" and every process name)."""
    deployment = Deployment(robots, router, prefix, rate_limit, days, listen, ros_domain, tuple(ros2_drive))
    _check_plaintext(deployment, plaintext)
    previous: set[str] = set()
    if staging.inspect(out) and any(out.iterdir()):
        if not force:
            what = "a deployment" if os.path.lexists(out / "deploy.json") else "files"
            raise DeployError(f"{out} already holds {what}; pass --force to replace its CA and every bundle "
                              f"(files swarm deploy did not write stay), or `swarm deploy add` to extend it")
        if os.path.lexists(out / "deploy.json"):   # which files the tool wrote, and may replace
            try:
                previous = owned(*_current(out))
            except DeployError as e:
                raise DeployError(f"{e}; so which files in {out} swarm deploy wrote is unknown: move them away "
                                  f"by hand") from None
    with staging.replacing(out, previous, keep_owned=False) as root:
        store = Store(root, out)
        store.write("deploy.json", deployment.to_json(), PUBLIC)
        _set_revoked(store, set())
        if deployment.scheme == "tls":
            authority = Authority.create()
            store.write("ca/ca-key.pem", authority.key_pem(), SECRET)
            store.write("ca/ca.pem", authority.cert_pem(), PUBLIC)
            for name in ["router", *deployment.names()]:
                _issue(store, deployment, authority, name, deployment.days, [])
        else:
            passwords = {name: secrets.token_urlsafe(18) for name in ["router", *deployment.names()]}
            store.write("ca/passwords.json", json.dumps(passwords), SECRET)
            for name in deployment.names():
                _write_password_bundle(store, deployment, name, passwords[name])
        store.directory("hosts")
        _write_router(store, deployment, set())
    return _configs(out, deployment, set())


def add(out: Path, robots: int, days: float | None = None) -> dict[str, Path]:
    """robots more robots (ids after the last one's), each with its key, certificate and
    bundle, and the router's config admitting them; every other bundle stays the same
    file. Returns the new robots' zenoh configs, and the router's."""
    if not isinstance(robots, int) or isinstance(robots, bool) or robots < 1:
        raise DeployError(f"--robots {robots!r}: add at least one robot")
    deployment, revoked = _current(out)
    if deployment.robots + robots > MAX_ROBOTS:
        raise DeployError(f"--robots {robots}: {deployment.robots} + {robots} robots is more than {MAX_ROBOTS}")
    grown = dataclasses.replace(deployment, robots=deployment.robots + robots)
    days = deployment.days if days is None else check_days(days)
    new = grown.names()[len(deployment.names()):]
    with _changing(out, deployment, revoked) as store:
        store.write("deploy.json", grown.to_json(), PUBLIC)
        if grown.scheme == "tls":
            authority = store.authority()
            for name in new:
                _issue(store, grown, authority, name, days, [])
        else:
            passwords = {**_passwords(store, deployment, revoked), **{n: secrets.token_urlsafe(18) for n in new}}
            store.write("ca/passwords.json", json.dumps(passwords), SECRET)
            for name in new:
                _write_password_bundle(store, grown, name, passwords[name])
        router = _write_router(store, grown, revoked)
    return {"router": router, **{name: Store(out).config(name) for name in new}}


def revoke(out: Path, name: str) -> Path:
    """Refuse one process from the router's next restart; nobody else is re-issued.
    Its bundle is removed (so that nobody ships it again), but not a file in it that
    the tool did not write. Returns the router's new config."""
    deployment, revoked = _current(out)
    if name == "router":
        raise DeployError("the router cannot be revoked; rotate it instead")
    deployment.role_of(name)
    with _changing(out, deployment, revoked) as store:
        _set_revoked(store, revoked | {name})
        for file in TLS_BUNDLE:
            store.remove(_bundle(name, file))
        store.remove_directory(_bundle(name))
        store.remove(_issuer(name))
        router = _write_router(store, deployment, revoked | {name})
    return router


def rotate(out: Path, name: str, days: float | None = None, now: dt.datetime | None = None) -> Path:
    """A fresh key (or password) for one process, re-admitting it if it was revoked;
    its old certificate no longer chains to anything the router trusts. For the
    router: a new key and issuer, and every client bundle trusts the new issuer
    only. Returns the new bundle's zenoh config (the router's, for the router)."""
    deployment, revoked = _current(out)
    days = deployment.days if days is None else check_days(days)
    if name != "router":
        deployment.role_of(name)
    admitted = revoked - {name}
    with _changing(out, deployment, revoked) as store:
        _set_revoked(store, admitted)
        if deployment.scheme == "tls":
            members = [member for member, _, _ in _members(deployment, admitted)]
            _issue(store, deployment, store.authority(), name, days, members, now)
        else:
            passwords = {**_passwords(store, deployment, revoked), name: secrets.token_urlsafe(18)}
            store.write("ca/passwords.json", json.dumps(passwords), SECRET)
            if name != "router":
                _write_password_bundle(store, deployment, name, passwords[name])
        router = _write_router(store, deployment, admitted)
    return router if name == "router" else Store(out).config(name)
