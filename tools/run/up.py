"""`swarm up SCENARIO`: a zenoh router, the world, the leader and N robots,
each its own OS process on this machine, supervised until the run ends.

On the end of the run, Ctrl-C or SIGTERM every child is stopped
(swarm/tools/run/children.py).
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from swarm.config import ConfigError
from swarm.keys import Keys
from swarm.laws import LAWS
from swarm.messages import WorldState
from swarm.transport import RATE_FACTOR, Drops, Latest, client_args, decoding_callback, open_session
from swarm.tools.progress import Progress
from swarm.tools.run.children import Children, free_port, wait_for_port
from swarm.world.scenario import Scenario, add_scenario_overrides, check_history, load_with_overrides


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", help="scenario file or built-in name (`swarm scenarios`)")
    parser.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    parser.add_argument("--json", action="store_true", help="print the metrics object on stdout")
    parser.add_argument("--out", metavar="FILE.npz", help="write t, q, p, q_gamma, p_gamma")
    parser.add_argument("--metrics", metavar="FILE.json", help="also write metrics and runtime counts")
    parser.add_argument("--record", metavar="FILE.mcap", help="record every message into an MCAP file")
    parser.add_argument("--secure", action="store_true",
                        help="mutual TLS with a certificate per process and per-process access control "
                             "(`swarm deploy keys`, written into the log directory's keys/)")
    parser.add_argument("--credentials", action="store_true",
                        help="plain TCP, but a password per process generated for this run and the same access "
                             "control as --secure, so a local process that is not part of the run cannot join it "
                             "(docs/reliability.md, \"Hostile peers\")")
    parser.add_argument("--timeout", type=float, default=2.0, metavar="S",
                        help="lockstep: how long the world waits for a tick's commands")
    parser.add_argument("--port", type=int, default=0, help="router port on 127.0.0.1 (default: a free one)")
    parser.add_argument("--logs", metavar="DIR", help="keep each process's log here")
    parser.add_argument("--view", type=int, nargs="?", const=8765, metavar="PORT",
                        help="also serve the run live to Foxglove on ws://127.0.0.1:PORT (`swarm view`; default 8765)")
    add_scenario_overrides(parser)


# One OS process per robot: more than this on one machine is a typo (or a fork bomb).
MAX_LOCAL_ROBOTS = 1000


@dataclass(frozen=True)
class RunSpec:
    """What every process of one run is told: the scenario file that ran (overrides
    applied), the run mode, and where the world writes its outputs."""

    scenario: Path
    robots: int
    metrics: Path
    mode: str = "lockstep"
    timeout: float = 2.0
    record: str | None = None
    out: str | None = None
    view: int | None = None   # `swarm view`'s WebSocket port, if one is to run


def prepare(scenario: Scenario, logs: str | None, prefix: str) -> tuple[dict, Path, Path]:
    """What a run of processes sets up first: refuse a law robot processes
    cannot run, note SIGTERM / SIGINT in stop["signal"] instead of dying,
    make the log directory and write the scenario that runs into it (every
    process reads that file, so overrides reach them all)."""
    if scenario.robots.count > MAX_LOCAL_ROBOTS:
        raise ConfigError(f"{scenario.path}: robots.count: {scenario.robots.count} robot processes are more than "
                          f"one machine runs (at most {MAX_LOCAL_ROBOTS}); start robots on their own hosts")
    if not LAWS[scenario.controller.law].robot_process:
        raise ConfigError(f"{scenario.path}: controller.law: {scenario.controller.law!r} needs neighbours' "
                          "velocities, which robot processes cannot sense; use `swarm sim`")
    stop = {"signal": None}

    def on_signal(signum, _frame):
        stop["signal"] = signum

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    log_dir = Path(logs) if logs else Path(tempfile.mkdtemp(prefix=prefix))
    log_dir.mkdir(parents=True, exist_ok=True)
    path = log_dir / "scenario.toml"
    path.write_text(scenario.text)
    return stop, log_dir, path


def run(args: argparse.Namespace) -> int:
    scenario = load_with_overrides(args)  # fail here, in one line, on a bad file
    if args.out:
        check_history(scenario.world, scenario.robots.count, scenario.path)
    stop, log_dir, scenario_file = prepare(scenario, args.logs, "swarm-up-")
    port = args.port or free_port()
    endpoint = f"{'tls' if args.secure else 'tcp'}/127.0.0.1:{port}"
    if args.secure or args.credentials:   # --credentials: a password per process, made for this run
        from swarm.tools.deploy.keys import write_keys
        configs = write_keys(scenario.robots.count, endpoint, log_dir / "keys", plaintext=not args.secure)

        def client(stem: str) -> list[str]:
            return ["--zenoh-config", str(configs[stem])]
        router_argv = ["router", "--zenoh-config", str(configs["router"])]
        observer = configs["observer"]
    else:
        def client(stem: str) -> list[str]:
            return ["--connect", endpoint]
        router_argv = ["router", "--listen", endpoint]
        observer = None
    # the router drops a flood before it reaches anyone: every key limited, tick keys at the tick rate in realtime
    router_argv += ["--robots", str(scenario.robots.count)]
    if args.mode == "realtime":
        router_argv += ["--rate-limit", str(RATE_FACTOR / scenario.world.dt)]
    metrics_path = Path(args.metrics) if args.metrics else log_dir / "metrics.json"
    spec = RunSpec(scenario_file, scenario.robots.count, metrics_path, args.mode, args.timeout, args.record, args.out,
                   args.view)
    argvs = role_argvs(spec, client)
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
    if stop["signal"] is not None and not scenario.world.open_ended:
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
    if recorder is not None and recorder.returncode not in (0, -signal.SIGTERM):
        print(f"swarm up: error: the recorder failed (exit {recorder.returncode}): {children.tail('recorder', 1)}; "
              f"logs in {log_dir}", file=sys.stderr)
        return 1
    return 0


def role_argvs(spec: RunSpec, client) -> dict[str, list[str]]:
    """The `swarm` argv of every process but the router, by name, in start order;
    client(name) gives the zenoh options of that process."""
    scenario = str(spec.scenario)
    argvs = {}
    world = ["world", scenario, "--mode", spec.mode, "--timeout", str(spec.timeout),
             "--metrics", str(spec.metrics), *client("world")]
    if spec.out:
        world += ["--out", spec.out]
    if spec.record:
        argvs["recorder"] = ["record", "--out", spec.record, "--scenario", scenario, "--until-finished",
                             *client("recorder")]
        world += ["--wait-for-recorder"]
    argvs["world"] = world
    argvs["leader"] = ["leader", scenario, *client("leader")]
    robot = ["--scenario", scenario]   # robots follow the mode the world announces
    for i in range(spec.robots):
        argvs[f"robot-{i}"] = ["robot", "--id", str(i), *robot, *client(f"robot-{i}")]
    if spec.view is not None:
        argvs["viewer"] = ["view", "--scenario", scenario, "--port", str(spec.view), *client("viewer")]
    return argvs


def supervise(world: subprocess.Popen, scenario, endpoint: str, stop: dict, config: Path | None = None) -> int:
    """Show progress until the world exits or a signal arrives; the world's exit code.
    A signal ends an open-ended run the way its end would: the world finishes it."""
    open_ended = scenario.world.open_ended
    latest = Latest()
    options = client_args(endpoint)
    if config is not None:  # --secure: the observer's credentials and rights
        options.connect, options.zenoh_config = [], str(config)
    session = open_session(options)
    try:
        session.declare_subscriber(Keys().state, decoding_callback(WorldState, Drops("up"), latest.put))
        bar = Progress(None if scenario.world.open_ended else scenario.world.ticks, "tick", "up")
        ending = False
        while world.poll() is None and (stop["signal"] is None or open_ended):
            if stop["signal"] is not None and not ending:  # an open-ended run: the world finishes it
                world.send_signal(signal.SIGTERM)
                ending = True
            time.sleep(0.1)
            state = latest.get()
            if state is not None:
                bar.postfix(f"t={state.time:.1f}s min_dist={state.min_distance:.3f}m")
                bar.set(state.tick)
        bar.close()
    finally:
        session.close()
    return world.wait() if stop["signal"] is None or open_ended else -1
