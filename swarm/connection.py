"""Opening a zenoh session, with failures told in one line.

zenoh says "Unable to connect to any of [...]" whatever went wrong. What
went wrong is found out here by asking the network: if no endpoint answers
on TCP the router is unreachable (a client keeps trying, and says so once);
if one answers but refused the session, the router turned this session away
(its certificate or credentials, or their absence; for a `tls/` endpoint a
handshake of our own says which side's certificate is at fault,
swarm/tls_probe.py). Each case is a `Cause` in `CAUSES`, tried in order.
"""

from __future__ import annotations

import atexit
import json
import logging
import os
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import zenoh

from swarm.tls_probe import tls_problem

log = logging.getLogger("swarm")

# How long a TCP probe of an endpoint may take, s: a router on the same LAN
# answers in well under a millisecond.
PROBE_TIMEOUT_S = 1.0
# How often a client retries an unreachable router, s.
RETRY_S = 1.0
# A refusal is believed only once it repeats: a router that is (re)starting answers on
# TCP before it takes sessions, and one that was not there at the attempt may be there
# at the probe. This many attempts, CONFIRM_S apart, all refused.
CONFIRM_ATTEMPTS = 3
CONFIRM_S = 0.5


class ConnectionFailed(zenoh.ZError):  # type: ignore[misc]  # final in zenoh's stubs only; it subclasses at run time
    """A session could not be opened; the message is one line saying why.
    A zenoh.ZError, so callers that caught zenoh's own error still catch it."""

    def __init__(self, message: str, retry: bool) -> None:
        super().__init__(message)
        self.retry = retry


class Stopped(ConnectionFailed):  # type: ignore[misc]  # as above
    """SIGTERM / SIGINT while waiting for the router: not a failure."""

    def __init__(self) -> None:
        super().__init__("stopped before the router answered", retry=False)


@dataclass(frozen=True)
class Attempt:
    """What is known about a failed attempt: the endpoints, which of them answer on TCP, the user."""

    endpoints: tuple[str, ...]
    answering: tuple[str, ...]
    user: str | None
    error: str
    tls: str | None = None   # what a handshake of our own found (swarm/tls_probe.py)


@dataclass(frozen=True)
class Cause:
    name: str
    applies: Callable[[Attempt], bool]
    message: Callable[[Attempt], str]
    retry: bool


def _where(endpoints: tuple[str, ...]) -> str:
    return ", ".join(endpoints) or "no endpoint (give --connect or a --zenoh-config with connect/endpoints)"


CAUSES = (
    Cause("unreachable", lambda a: not a.answering,
          lambda a: f"the router at {_where(a.endpoints)} is unreachable; retrying every {RETRY_S:g} s", True),
    Cause("certificate", lambda a: a.tls is not None,
          lambda a: f"the router at {_where(a.answering)}: {a.tls}", False),
    Cause("refused credentials", lambda a: a.user is not None,
          lambda a: f"the router at {_where(a.answering)} refused user {a.user!r}: wrong user or password "
                    "for this router (swarm deploy keys writes both)", False),
    Cause("credentials needed", lambda a: a.user is None,
          lambda a: f"the router at {_where(a.answering)} refused a session without credentials: it requires "
                    "authentication (give the process its --zenoh-config from swarm deploy keys)", False),
)


def _host_port(endpoint: str) -> tuple[str, int] | None:
    """(host, port) of a tcp/ or tls/ endpoint, else None."""
    proto, _, rest = endpoint.partition("/")
    if proto not in ("tcp", "tls"):
        return None
    address = rest.split("#")[0].split("?")[0]
    host, _, port = address.rpartition(":")
    if not port.isdigit():
        return None
    return host.strip("[]"), int(port)


def answers(endpoint: str, timeout: float = PROBE_TIMEOUT_S) -> bool:
    """Whether anything accepts a TCP connection at the endpoint (non-TCP endpoints: assumed so)."""
    where = _host_port(endpoint)
    if where is None:
        return True
    try:
        with socket.create_connection(where, timeout=timeout):
            return True
    except OSError:
        return False


def _json(config: zenoh.Config, key: str) -> Any:
    try:
        return json.loads(config.get_json(key))
    except Exception:   # a key the configuration does not have
        return None


def _tls_problem(config: zenoh.Config, answering: tuple[str, ...], tls: dict | None) -> str | None:
    for endpoint in answering:
        where = _host_port(endpoint)
        if endpoint.startswith("tls/") and where is not None:
            problem = tls_problem(tls if tls is not None else _json(config, "transport/link/tls") or {}, *where)
            if problem:
                return problem
    return None


def diagnose(config: zenoh.Config, error: Exception, tls: dict | None = None) -> ConnectionFailed:
    """Why a session failed; tls: the config's transport/link/tls with its secrets,
    which zenoh.Config does not show."""
    endpoints = tuple(_json(config, "connect/endpoints") or ())
    answering = tuple(e for e in endpoints if answers(e))
    attempt = Attempt(endpoints, answering, _json(config, "transport/auth/usrpwd/user"),
                      str(error).split(" at /")[0], _tls_problem(config, answering, tls))
    cause = next((c for c in CAUSES if c.applies(attempt)), None)
    if cause is None:
        return ConnectionFailed(f"zenoh could not open a session: {attempt.error}", False)
    return ConnectionFailed(cause.message(attempt), cause.retry)


def open_with_retry(config: zenoh.Config, stop: threading.Event | None = None,
                    tls: dict | None = None) -> zenoh.Session:
    """zenoh.open; on failure a ConnectionFailed with one line. With `stop`, an
    unreachable router is tried again every RETRY_S (logged once) until it
    answers or stop is set. A refusal is tried again CONFIRM_ATTEMPTS times
    before it is one (a router starting or restarting is not refusing)."""
    said = False
    refused = 0
    while True:
        try:
            session = zenoh.open(config)
            if said:
                log.info("connected")
            if _admission_checked(config):
                AdmissionWatch(session, config, tls).start()
            return session
        except zenoh.ZError as e:
            failure = diagnose(config, e, tls)
        refused = 0 if failure.retry else refused + 1
        if not failure.retry and refused < CONFIRM_ATTEMPTS:
            if stop is not None and stop.wait(CONFIRM_S):
                raise Stopped()
            if stop is None:
                time.sleep(CONFIRM_S)
            continue
        if not failure.retry or stop is None:
            raise failure
        if not said:
            log.warning("%s", failure)
            said = True
        if stop.wait(RETRY_S):
            raise Stopped()


def _admission_checked(config: zenoh.Config) -> bool:
    """A client whose router may stop admitting it: one with credentials or a certificate."""
    endpoints = _json(config, "connect/endpoints") or ()
    return _json(config, "mode") == "client" and (_json(config, "transport/auth/usrpwd/user") is not None
                                                  or any(str(e).startswith("tls/") for e in endpoints))


class AdmissionWatch(threading.Thread):
    """A client that lost its router and is refused by the one that came back (its
    certificate or password revoked meanwhile) would wait forever, silent: zenoh retries
    the link without a word. Once the session has had no router for LOST_S, this opens a
    session of its own with the same config; if that is refused CONFIRM_ATTEMPTS times
    in a row, the process says why in one line and exits 2, as a refused start does."""

    LOST_S = 2.0
    # While connected it looks this seldom (s): each look wakes a thread and asks zenoh,
    # 0.013 ms of a robot's tick at once a second (docs/benchmarks.md); a lost router is
    # then noticed within WATCH_S + LOST_S, and watched every RETRY_S.
    WATCH_S = 5.0

    def __init__(self, session: zenoh.Session, config: zenoh.Config, tls: dict | None) -> None:
        super().__init__(name="admission-watch", daemon=True)
        self.session, self.config, self.tls = session, config, tls
        self.ended = threading.Event()
        atexit.register(self.end)   # out of zenoh before the interpreter finalizes (swarm/transport.py SlowLane)

    def end(self) -> None:
        self.ended.set()
        if self.is_alive() and self is not threading.current_thread():
            self.join(timeout=10.0)

    def _connected(self) -> bool:
        return bool(list(self.session.info.routers_zid()))

    def run(self) -> None:
        try:
            self._watch()
        finally:
            self.session = None   # type: ignore[assignment]  # atexit keeps this thread, not the session

    def _watch(self) -> None:
        lost_since: float | None = None
        refused = 0
        while not self.ended.wait(self.WATCH_S if lost_since is None else RETRY_S):
            try:
                if self.session.is_closed():
                    return
                if self._connected():
                    lost_since, refused = None, 0
                    continue
            except zenoh.ZError:   # the session was closed meanwhile
                return
            now = time.monotonic()
            lost_since = now if lost_since is None else lost_since
            if now - lost_since < self.LOST_S:
                continue
            try:
                zenoh.open(self.config).close()   # admitted: the session's own link will follow
                refused = 0
                continue
            except zenoh.ZError as e:
                failure = diagnose(self.config, e, self.tls)
            refused = 0 if failure.retry else refused + 1
            if refused >= CONFIRM_ATTEMPTS and not self.ended.is_set():
                log.error("the router no longer admits this process: %s", failure)
                logging.shutdown()
                os._exit(2)
