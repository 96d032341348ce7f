"""Hosts on one machine: a Linux network namespace per robot.

Each robot namespace has one interface, the end of a veth pair whose other
end is a port of a bridge in the hub namespace; the hub holds the router
(and the world, leader and recorder: the "server host"). One more veth pair
gives the calling process's own namespace an address on the same bridge, so
an operator here can reach the router. Traffic between a robot and the
router crosses a real (virtual) link that `set_link(i, up=False)` can cut.

Needs root and `ip` (iproute2). `unavailable()` says why not, for a skip.
"""

from __future__ import annotations

import os
import shutil
import subprocess

from swarm.tools.run.children import pid_alive

PREFIX = "swh"


def _ip(*args: str) -> None:
    result = subprocess.run(["ip", *args], capture_output=True, text=True)
    if result.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {result.stderr.strip()}")


def unavailable() -> str | None:
    """Why namespaces cannot be made here, or None."""
    if shutil.which("ip") is None:
        return "no `ip` command (iproute2)"
    if os.geteuid() != 0:
        return "network namespaces need root"
    probe = f"{PREFIX}probe{os.getpid()}"
    try:
        _ip("netns", "add", probe)
        _ip("netns", "del", probe)
    except RuntimeError as e:
        return f"cannot make a network namespace: {e}"
    return None


def sweep_stale() -> list[str]:
    """Delete namespaces left by runs whose process is gone (their names carry its pid)."""
    listing = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    removed = []
    for line in listing.splitlines():
        name = line.split()[0] if line.strip() else ""
        tag = name[len(PREFIX):].split("-")[0]
        if name.startswith(PREFIX) and tag.isdigit() and not pid_alive(int(tag)):
            subprocess.run(["ip", "netns", "del", name], capture_output=True)
            removed.append(name)
    return removed


class Hosts:
    """`robots` robot namespaces and a hub, on 10.250.<pid % 250>.0/24."""

    def __init__(self, robots: int) -> None:
        if robots > 200:
            raise ValueError("at most 200 robot hosts")
        sweep_stale()
        self.tag = str(os.getpid())
        self.net = f"10.250.{os.getpid() % 250}"
        self.robots = robots
        self.hub = f"{PREFIX}{self.tag}-hub"
        self.hub_ip = f"{self.net}.1"
        self.local_ip = f"{self.net}.2"
        self._made: list[str] = []
        self._local, self._made_local = f"{PREFIX}{self.tag}o", False
        try:
            self._build()
        except BaseException:
            self.close()
            raise

    def robot_ns(self, i: int) -> str:
        return f"{PREFIX}{self.tag}-r{i}"

    def robot_ip(self, i: int) -> str:
        return f"{self.net}.{10 + i}"

    def run_in_hub(self) -> list[str]:
        return ["ip", "netns", "exec", self.hub]

    def run_in_robot(self, i: int) -> list[str]:
        return ["ip", "netns", "exec", self.robot_ns(i)]

    def _netns(self, name: str) -> None:
        _ip("netns", "add", name)
        self._made.append(name)
        _ip("-n", name, "link", "set", "lo", "up")

    def _port(self, name: str) -> None:
        """Enslave interface `name` (already in the hub) to the bridge and bring it up."""
        _ip("-n", self.hub, "link", "set", name, "master", "br0")
        _ip("-n", self.hub, "link", "set", name, "up")

    def _build(self) -> None:
        self._netns(self.hub)
        _ip("-n", self.hub, "link", "add", "br0", "type", "bridge")
        _ip("-n", self.hub, "addr", "add", f"{self.hub_ip}/24", "dev", "br0")
        _ip("-n", self.hub, "link", "set", "br0", "up")
        # this namespace's own address on the bridge
        local, port = self._local, f"{PREFIX}{self.tag}p"
        _ip("link", "add", local, "type", "veth", "peer", "name", port, "netns", self.hub)
        self._made_local = True
        self._port(port)
        _ip("addr", "add", f"{self.local_ip}/24", "dev", local)
        _ip("link", "set", local, "up")
        for i in range(self.robots):
            ns, port = self.robot_ns(i), f"{PREFIX}{self.tag}r{i}"
            self._netns(ns)
            _ip("-n", self.hub, "link", "add", port, "type", "veth", "peer", "name", "eth0", "netns", ns)
            self._port(port)
            _ip("-n", ns, "addr", "add", f"{self.robot_ip(i)}/24", "dev", "eth0")
            _ip("-n", ns, "link", "set", "eth0", "up")

    def set_link(self, i: int, up: bool) -> None:
        """Plug or pull robot i's cable."""
        _ip("-n", self.robot_ns(i), "link", "set", "eth0", "up" if up else "down")

    def close(self) -> None:
        """Delete every namespace (the veth pairs go with them). Stop their processes first."""
        if self._made_local:  # at once, not when the kernel gets round to the hub
            subprocess.run(["ip", "link", "del", self._local], capture_output=True)
            self._made_local = False
        for name in reversed(self._made):
            subprocess.run(["ip", "netns", "del", name], capture_output=True)
        self._made = []

    def __enter__(self) -> Hosts:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
