"""`swarm up SCENARIO`: a zenoh router, the world, the leader and N robots,
each its own OS process on this machine, supervised until the run ends.

On the end of the run, Ctrl-C or SIGTERM every child gets SIGTERM, and
SIGKILL if it has not gone within the grace period; children also get
PR_SET_PDEATHSIG so none outlives a launcher that is itself killed.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from tqdm import tqdm

from swarm.messages import WorldState
from swarm.transport import Drops, Keys, Latest, client_args, decoding_callback, open_session

# Every child must be gone this long after the run ends (the issue asks 5 s).
GRACE_S = 3.0
PR_SET_PDEATHSIG = 1


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from world.scenario import add_scenario_overrides
    parser.add_argument("scenario", help="scenario TOML file")
    parser.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    parser.add_argument("--json", action="store_true", help="print the metrics object on stdout")
    parser.add_argument("--out", metavar="FILE.npz", help="write t, q, p, q_gamma, p_gamma")
    parser.add_argument("--metrics", metavar="FILE.json", help="also write metrics and runtime counts")
    parser.add_argument("--record", metavar="FILE.mcap", help="record every message into an MCAP file")
    parser.add_argument("--secure", action="store_true",
                        help="user/password authentication and per-process access control "
                             "(`swarm deploy keys`, written into the log directory)")
    parser.add_argument("--timeout", type=float, default=2.0, metavar="S",
                        help="lockstep: how long the world waits for a tick's commands")
    parser.add_argument("--port", type=int, default=0, help="router port on 127.0.0.1 (default: a free one)")
    parser.add_argument("--logs", metavar="DIR", help="keep each process's log here")
    add_scenario_overrides(parser)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _die_with_parent() -> None:
    libc = ctypes.CDLL("libc.so.6", use_errno=True)
    libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


def wait_for_port(port: int, timeout: float, host: str = "127.0.0.1") -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex((host, port)) == 0:
                return True
        time.sleep(0.05)
    return False


class Children:
    """The processes of one run, with their logs."""

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = log_dir
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self, name: str, argv: list[str], host: list[str] = ()) -> subprocess.Popen:
        """Start `swarm ARGV` as `name` (again, if it was started before: its log goes on).
        host: a command prefix that runs it elsewhere, e.g. ["ip", "netns", "exec", NS]."""
        log = open(self.log_dir / f"{name}.log", "ab")
        proc = subprocess.Popen([*host, sys.executable, "-m", "swarm.cli", *argv], stdout=log,
                                stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                preexec_fn=_die_with_parent if sys.platform == "linux" else None)
        log.close()
        self.procs[name] = proc
        return proc

    def write_pids(self) -> None:
        """pids.json in the log directory: who is who, for operators and fault tests."""
        pids = self.log_dir / "pids.json.tmp"
        pids.write_text(json.dumps({name: proc.pid for name, proc in self.procs.items()}))
        pids.rename(self.log_dir / "pids.json")  # atomic: a reader never sees half a file

    def stop_all(self) -> None:
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + GRACE_S
        for proc in self.procs.values():
            try:
                proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()

    def tail(self, name: str, lines: int = 15) -> str:
        text = (self.log_dir / f"{name}.log").read_text(errors="replace").splitlines()
        return "\n".join(text[-lines:])


def prepare(scenario, logs: str | None, prefix: str) -> tuple[dict, Path]:
    """What a run of processes sets up first: refuse a law robot processes
    cannot run, note SIGTERM / SIGINT in stop["signal"] instead of dying,
    and make the log directory."""
    if scenario.controller.law == "olfati-saber":
        from swarm.config import ConfigError
        raise ConfigError(f"{scenario.path}: controller.law: 'olfati-saber' needs neighbours' velocities, "
                          "which robot processes cannot sense; use `swarm sim`")
    stop = {"signal": None}

    def on_signal(signum, _frame):
        stop["signal"] = signum

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    log_dir = Path(logs) if logs else Path(tempfile.mkdtemp(prefix=prefix))
    log_dir.mkdir(parents=True, exist_ok=True)
    return stop, log_dir


def run(args: argparse.Namespace) -> int:
    from world.scenario import load_with_overrides
    scenario = load_with_overrides(args)  # fail here, in one line, on a bad file
    stop, log_dir = prepare(scenario, args.logs, "swarm-up-")
    port = args.port or free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    if args.secure:
        from tools.deploy import write_keys
        configs = write_keys(scenario.robots.count, endpoint, log_dir / "keys")

        def client(stem: str) -> list[str]:
            return ["--zenoh-config", str(configs[stem])]
        router_argv = ["router", "--zenoh-config", str(configs["router"])]
        observer = configs["observer"]
    else:
        def client(stem: str) -> list[str]:
            return ["--connect", endpoint]
        router_argv = ["router", "--listen", endpoint]
        observer = None
    metrics_path = Path(args.metrics) if args.metrics else log_dir / "metrics.json"
    argvs = role_argvs(args, scenario, client, metrics_path)
    children = Children(log_dir)
    try:
        children.start("router", router_argv)
        if not wait_for_port(port, 20.0):
            print(f"swarm up: error: the router did not open {endpoint}\n{children.tail('router')}",
                  file=sys.stderr)
            return 1
        for name, argv in argvs.items():
            children.start(name, argv)
        world, recorder = children.procs["world"], children.procs.get("recorder")
        children.write_pids()
        code = supervise(world, scenario, endpoint, stop, observer)
        if recorder is not None and code == 0:
            try:  # it leaves by itself once the 'finished' event is in the file
                recorder.wait(timeout=10.0)
            except subprocess.TimeoutExpired:
                pass
    finally:
        children.stop_all()
    if stop["signal"] is not None:
        print(f"swarm up: stopped by signal {stop['signal']}; logs in {log_dir}", file=sys.stderr)
        return 128 + stop["signal"]
    if code != 0:
        print(f"swarm up: error: the world exited with {code}; logs in {log_dir}\n{children.tail('world')}",
              file=sys.stderr)
        return 1
    report = json.loads(metrics_path.read_text())
    if args.json:
        print(json.dumps(report["metrics"]))
    else:
        for key, value in report["metrics"].items():
            print(f"{key:>22}: {value}")
    print(f"swarm up: runtime {json.dumps(report['runtime'])}; logs in {log_dir}", file=sys.stderr)
    return 0


def role_argvs(args: argparse.Namespace, scenario, client, metrics_path: Path) -> dict[str, list[str]]:
    """The `swarm` argv of every process but the router, by name, in start order.

    client(name) gives the zenoh options of that process; args carries the
    run options of `swarm up` (scenario, mode, timeout, record, out, overrides).
    """
    overrides = [flag for key, flag in (("seed", "--seed"), ("duration", "--duration"), ("robots", "--robots"))
                 for flag in ([flag, str(getattr(args, key))] if getattr(args, key) is not None else [])]
    argvs = {}
    world = ["world", args.scenario, "--mode", args.mode, "--timeout", str(args.timeout),
             "--metrics", str(metrics_path), *overrides, *client("world")]
    if args.out:
        world += ["--out", args.out]
    if args.record:
        argvs["recorder"] = ["record", "--out", args.record, "--scenario", args.scenario, "--until-finished",
                             *client("recorder")]
        world += ["--wait-for-recorder"]
    argvs["world"] = world
    argvs["leader"] = ["leader", args.scenario, *client("leader")]
    robot = ["--scenario", args.scenario]
    if args.mode == "lockstep":
        robot += ["--lockstep", "--sense-timeout", str(3 * args.timeout)]
    for i in range(scenario.robots.count):
        argvs[f"robot-{i}"] = ["robot", "--id", str(i), *robot, *client(f"robot-{i}")]
    return argvs


def supervise(world: subprocess.Popen, scenario, endpoint: str, stop: dict, config: Path | None = None) -> int:
    """Show progress until the world exits or a signal arrives; the world's exit code."""
    latest = Latest()
    options = client_args(endpoint)
    if config is not None:  # --secure: the observer's credentials and rights
        options.connect, options.zenoh_config = [], str(config)
    session = open_session(options)
    try:
        session.declare_subscriber(Keys().state, decoding_callback(WorldState, Drops("up"), latest.put))
        bar = tqdm(total=scenario.world.ticks, unit="tick", disable=not sys.stderr.isatty(), desc="up")
        while world.poll() is None and stop["signal"] is None:
            time.sleep(0.1)
            state = latest.get()
            if state is not None:
                bar.n = state.tick
                bar.set_postfix_str(f"t={state.time:.1f}s min_dist={state.min_distance:.3f}m", refresh=True)
        bar.close()
    finally:
        session.close()
    return world.wait() if stop["signal"] is None else -1
