"""deploy/README.md's walkthrough, run as written on network-namespace hosts.

The blocks fenced as ```sh hub / robot-a / robot-b run in that host's
namespace, in the README's order: a block of `swarm` process commands
starts each line as a long-running process of its host; any other block
runs to completion in bash. Each host's /etc/swarm and /var/lib/swarm are
its own directory under the test's, and `scp X host:/path` is a copy into
that host's directory (the hosts share this machine's file system, and
have no ssh). Only the system's part (packages, user, systemd, firewall)
is not run; the by-hand commands must be the systemd units' ExecStart lines.
Every copy of a bundle the README makes must then be that bundle's files,
as the keys now have them (a copy nested one level deeper is not).
"""

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import ROOT
from processes import Started

from swarm.tools.faults import hosts

pytestmark = pytest.mark.integration
NO_HOSTS = hosts.unavailable()
README = ROOT / "deploy" / "README.md"
HOSTS = ("hub", "robot-a", "robot-b")
PROCESS_VERBS = ("router", "record", "leader", "world", "robot")


def blocks() -> list[tuple[str, str, str]]:
    """(info string's language, its host or "", body) of every fenced block, in order."""
    return [(lang, tag, body) for lang, tag, body in
            re.findall(r"^```(\w*)[ \t]*([\w-]*)\n(.*?)^```", README.read_text(), re.M | re.S)]


def starts(body: str) -> bool:
    lines = [line for line in body.splitlines() if line.strip()]
    return all(line.split()[:2][0] == "swarm" and line.split()[1] in PROCESS_VERBS for line in lines)


def on_host(text: str, host: str, root: Path, hub_ip: str) -> str:
    """The command as it runs on namespace host `host`."""
    text = text.replace("HUB_ADDRESS", hub_ip)
    text = re.sub(r"^scp ", "cp ", text, flags=re.M)
    text = re.sub(r"\b(hub|robot-a|robot-b):/", lambda m: f"{root}/{m.group(1)}/", text)
    return re.sub(r"(?<![\w-])(/etc/swarm|/var/lib/swarm)", lambda m: f"{root}/{host}{m.group(1)}", text)


def unit_commands() -> set[str]:
    """The units' ExecStart lines as a shell would run them (robot@ for ids 0 and 1)."""
    found = set()
    for unit in (ROOT / "deploy" / "systemd").glob("*.service"):
        line = next(l for l in unit.read_text().splitlines() if l.startswith("ExecStart="))[len("ExecStart="):]
        line = line.replace("/opt/swarm/.venv/bin/swarm", "swarm").replace("%%", "%")
        line = re.sub(r"^/bin/sh -c 'exec (.*)'$", r"\1", line)
        found |= {line.replace("%i", str(i)) for i in (0, 1)}
    return found


def copied_as_described(root: Path) -> None:
    """Each host's /etc/swarm/NAME that copies a bundle holds exactly that bundle's files,
    byte for byte as the keys have them now: not one level deeper, not an older copy."""
    keys = root / "hub" / "etc" / "swarm" / "keys" / "hosts"
    copies = [(host, name) for host in HOSTS for name in os.listdir(keys)
              if (root / host / "etc" / "swarm" / name).is_dir()]
    assert {name for _, name in copies} >= {"router", "world", "leader", "recorder", "robot-0"}, copies
    for host, name in copies:
        copy = root / host / "etc" / "swarm" / name
        assert {p.name: p.read_bytes() if p.is_file() else "a directory" for p in copy.iterdir()} == \
            {p.name: p.read_bytes() for p in (keys / name).iterdir()}, (host, name, sorted(os.listdir(copy)))


def test_the_walkthroughs_copies_make_the_layout_it_describes(tmp_path):
    """The file part of the walkthrough (every block that starts no process and asks no
    running swarm), run as written on one machine: each copy, first and after a
    revocation, lands where the processes read it."""
    root = tmp_path / "hosts"
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}:{os.environ['PATH']}"}
    for lang, tag, body in blocks():
        if lang == "sh" and tag in HOSTS and not starts(body) and not body.startswith("swarm status"):
            text = on_host(body, tag, root, "127.0.0.1")
            done = subprocess.run(["bash", "-euo", "pipefail", "-c", text], capture_output=True, text=True,
                                  env=env, timeout=120, cwd=tmp_path)
            assert done.returncode == 0, (text, done.stderr)
    assert "robot-1" in json.loads((root / "hub/etc/swarm/keys/ca/revoked.json").read_text())
    copied_as_described(root)


def same_shape(expected: str, got: str) -> None:
    """The status table: the header's words and every row's process and presence column."""
    def words(line):
        return [w for w in line.split() if not re.search(r"\d", w)]
    want, have = expected.strip().splitlines(), got.strip().splitlines()
    assert words(want[0]) == words(have[0]), got
    assert [row.split()[:2] for row in want[1:]] == [row.split()[:2] for row in have[1:]], got


def test_the_walkthrough_blocks_are_the_units_and_complete():
    tagged = [(tag, body) for lang, tag, body in blocks() if lang == "sh" and tag]
    assert {tag for tag, _ in tagged} == set(HOSTS)
    by_hand = {line.strip() for tag, body in tagged if starts(body) for line in body.splitlines() if line.strip()}
    assert by_hand == unit_commands()


@pytest.mark.skipif(NO_HOSTS is not None, reason=f"no network namespaces: {NO_HOSTS}")
def test_the_deploy_walkthrough_runs_as_written_on_three_hosts(tmp_path):
    root = tmp_path / "hosts"
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}:{os.environ['PATH']}"}
    found = blocks()
    with hosts.Hosts(2) as net, Started(tmp_path / "logs") as procs:
        prefix = {"hub": net.run_in_hub(), "robot-a": net.run_in_robot(0), "robot-b": net.run_in_robot(1)}
        started: dict[str, str] = {}
        status_output = None
        for n, (lang, tag, body) in enumerate(found):
            if lang != "sh" or tag not in HOSTS:
                continue
            text = on_host(body, tag, root, net.hub_ip)
            if starts(body):
                for line in filter(str.strip, text.splitlines()):
                    name = f"{tag}-{line.split()[1]}"
                    started[name] = line
                    procs.command(name, [*prefix[tag], "bash", "-c", f"exec {line}"], env=env)
                    time.sleep(0.3)   # the README's order: the router first
            elif body.startswith("swarm status"):
                expected = next(b for lang_, _, b in found[n + 1:] if lang_ == "text")
                deadline = time.monotonic() + 90
                while True:
                    done = subprocess.run([*prefix[tag], "bash", "-c", text], capture_output=True, text=True,
                                          env=env, timeout=60)
                    if "running" in done.stdout and "robot-1     yes" in done.stdout:
                        break
                    assert time.monotonic() < deadline, (done.stdout, done.stderr, procs.log("hub-world"))
                status_output = done.stdout
            else:
                done = subprocess.run([*prefix[tag], "bash", "-euo", "pipefail", "-c", text], capture_output=True,
                                      text=True, env=env, timeout=120, cwd=tmp_path)
                assert done.returncode == 0, (text, done.stderr)
        assert status_output is not None, "the walkthrough ran no `swarm status`"
        same_shape(expected, status_output)

        world, recorder = procs.procs["hub-world"], procs.procs["hub-record"]
        assert world.wait(timeout=90) == 0, procs.log("hub-world")
        assert recorder.wait(timeout=20) == 0, procs.log("hub-record")
        for name in ("hub-leader", "robot-a-robot", "robot-b-robot"):   # --persist: they wait for the next run
            assert procs.procs[name].poll() is None, procs.log(name)
        assert procs.wait_for("robot-a-robot", "waiting for the next", 10)

        # The next run, as systemd does it: the recorder restarts by itself, the operator starts the world.
        time.sleep(1.1)   # the recordings are named by their start second
        for name in ("hub-record", "hub-world"):
            procs.command(name, [*prefix["hub"], "bash", "-c", f"exec {started[name]}"], env=env)
            time.sleep(0.3)
        assert procs.procs["hub-world"].wait(timeout=90) == 0, procs.log("hub-world")
        assert procs.procs["hub-record"].wait(timeout=20) == 0, procs.log("hub-record")
        assert all(procs.procs[name].poll() is None for name in ("hub-leader", "robot-a-robot", "robot-b-robot"))
        for name in ("robot-a-robot", "robot-b-robot"):
            assert procs.log(name).count("the world finished run") == 2 and "Traceback" not in procs.log(name)

        # The README revoked robot 1 and copied the router's bundle; the router's restart applies it.
        copied_as_described(root)
        for name in ("hub-router", "robot-b-robot"):
            os.killpg(procs.procs[name].pid, signal.SIGKILL)
            procs.procs[name].wait()
        procs.command("hub-router", [*prefix["hub"], "bash", "-c", f"exec {started['hub-router']}"], env=env)
        time.sleep(0.3)
        # admitted, it would wait for the next run (--persist) until this times out
        done = subprocess.run([*prefix["robot-b"], "bash", "-c", f"exec {started['robot-b-robot']}"],
                              capture_output=True, text=True, env=env, timeout=60)
        assert done.returncode == 2 and "revoked" in done.stderr, (done.returncode, done.stderr)

    recordings = sorted((root / "hub" / "var" / "lib" / "swarm").glob("run-*.mcap"))
    assert len(recordings) == 2, recordings
    for recording in recordings:
        done = subprocess.run([sys.executable, "-m", "swarm.cli", "analyze", str(recording), "--json"],
                              capture_output=True, text=True, timeout=120)
        assert done.returncode == 0, done.stderr
        assert json.loads(done.stdout)["metrics"]["robots"] == 2
