"""`swarm up SCENARIO`: a zenoh router, the world, the leader and N robots,
each its own OS process on this machine, supervised until the run ends.

On the end of the run, Ctrl-C or SIGTERM every child is stopped
(tools/run/children.py). A robot, the leader, the recorder, the view or the
router that leaves before the world's finish fails the run, by name.
"""

from __future__ import annotations

import argparse
import json
import shutil
import signal
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING

from swarm.config import ConfigError
from swarm.keys import Keys
from swarm.laws import LAWS
from swarm.messages import Run, WorldState
from swarm.tools.progress import Progress
from swarm.tools.run.children import Children, describe_exit, free_port, port_taken, router_argv, taken
from swarm.tools.run.preflight import check_outputs, check_view
from swarm.tools.run.registry import entry_for, registered
from swarm.transport import Drops, Latest, client_args, decoding_callback, open_session
from swarm.world.scenario import Scenario, add_scenario_overrides, check_history, load_with_overrides

if TYPE_CHECKING:
    from swarm.tools.ros2.acl import Side


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", help="scenario file or built-in name (`swarm scenarios`)")
    parser.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep",
                        help="lockstep (default: every tick waits for every command; equals `swarm sim`) or "
                             "realtime (ticks on the wall clock; late commands counted)")
    parser.add_argument("--json", action="store_true", help="print the metrics object on stdout")
    parser.add_argument("--out", metavar="FILE.npz", help="write t, q, p, q_gamma, p_gamma")
    parser.add_argument("--metrics", metavar="FILE.json", help="also write metrics and runtime counts")
    parser.add_argument("--record", metavar="FILE.mcap", help="record every message into an MCAP file")
    parser.add_argument("--secure", action="store_true",
                        help="mutual TLS with a certificate per process and per-process access control "
                             "(`swarm deploy keys`, written into the log directory's keys/)")
    parser.add_argument("--open", action="store_true",
                        help="no credentials: any local process may join the run and write any key (by default "
                             "each process gets a password made for this run and --secure's access control; "
                             "docs/reliability.md, \"Choices\")")
    parser.add_argument("--credentials", action="store_true", help=argparse.SUPPRESS)   # the default now
    parser.add_argument("--timeout", type=float, default=2.0, metavar="S",
                        help="lockstep: how long the world waits for a tick's γ, and then for its commands")
    parser.add_argument("--port", type=int, default=0, help="router port on 127.0.0.1 (default: a free one)")
    parser.add_argument("--logs", metavar="DIR", help="keep each process's log here")
    parser.add_argument("--view", type=int, nargs="?", const=8765, metavar="PORT",
                        help="also serve the run live to Foxglove on ws://VIEW_HOST:PORT (`swarm view`; default 8765)")
    parser.add_argument("--view-host", default="127.0.0.1", metavar="HOST",
                        help="--view: the address its WebSocket server binds (default 127.0.0.1; 0.0.0.0: every "
                             "interface)")
    add_scenario_overrides(parser)
    from swarm.tools.ros2 import launch  # --ros2's flags; the room is imported only by the verbs that use it
    launch.add_arguments(parser)


MAX_PORT = 65535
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
    view_host: str = "127.0.0.1"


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
    stop: dict[str, int | None] = {"signal": None, "count": 0}

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        stop["signal"], stop["count"] = signum, (stop["count"] or 0) + 1

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    log_dir = Path(logs) if logs else Path(tempfile.mkdtemp(prefix=prefix))
    log_dir.mkdir(parents=True, exist_ok=True)
    path = log_dir / "scenario.toml"
    path.write_text(scenario.text)
    return stop, log_dir, path


def run(args: argparse.Namespace) -> int:
    if not 0 <= args.port <= MAX_PORT:
        raise ConfigError(f"--port {args.port}: a TCP port is 1 … {MAX_PORT} (0: a free one)")
    if args.open and (args.secure or args.credentials):
        raise ConfigError("--open runs without credentials; it excludes --secure and --credentials")
    if args.port and port_taken(args.port):   # at once, not after the seconds the checks and keys take
        raise ConfigError(taken(args.port))
    scenario = load_with_overrides(args)  # fail here, in one line, on a bad file
    if args.out:
        check_history(scenario.world, scenario.robots.count, scenario.path)
    preflight(args, scenario)
    from swarm.tools.ros2 import launch
    side = launch.side_of(args, scenario.robots.count)   # --ros2: the ROS 2 side the credentials grant
    stop, log_dir, scenario_file = prepare(scenario, args.logs, "swarm-up-")
    port = args.port or free_port()
    endpoint = f"{'tls' if args.secure else 'tcp'}/127.0.0.1:{port}"
    # a password per process made for this run (--secure: a certificate)
    if not args.open:
        configs = run_keys(scenario.robots.count, endpoint, log_dir, args.secure, side=side)

        def client(stem: str) -> list[str]:
            return ["--zenoh-config", str(configs[stem])]
        router = router_argv(zenoh_config=configs["router"], realtime=args.mode == "realtime",
                             dt=scenario.world.dt, robots=scenario.robots.count)
        observer = configs["observer"]
    else:
        configs = {}

        def client(stem: str) -> list[str]:
            return ["--connect", endpoint]
        router = router_argv(listen=endpoint, realtime=args.mode == "realtime", dt=scenario.world.dt,
                             robots=scenario.robots.count)
        observer = None
    metrics_path = Path(args.metrics) if args.metrics else log_dir / "metrics.json"
    metrics_path.unlink(missing_ok=True)   # its appearance is the world's finish (see supervise)
    spec = RunSpec(scenario_file, scenario.robots.count, metrics_path, args.mode, args.timeout, args.record, args.out,
                   args.view, args.view_host)
    argvs = role_argvs(spec, client)
    launch.extend(argvs, side, str(scenario_file), client)
    view_url = f"ws://{args.view_host}:{args.view}" if args.view is not None else None
    entry = entry_for(endpoint=endpoint, log_dir=log_dir, scenario=args.scenario, mode=args.mode, view=view_url,
                      configs=configs)
    with Children(log_dir) as children, registered(entry):   # findable by `swarm status` & co. while it runs
        children.start_router(router, port)
        view = f"; view {view_url}" if view_url is not None else ""
        print(f"swarm up: router {endpoint}{view}; logs in {log_dir}", file=sys.stderr, flush=True)
        for name, argv in argvs.items():
            children.start(name, argv)
        recorder = children.procs.get("recorder")
        children.write_pids()
        code, early = supervise(children, scenario, endpoint, stop, observer, metrics_path)
        if recorder is not None and code == 0:
            deadline = time.monotonic() + 10.0   # it leaves by itself once the 'finished' event is in the file
            while recorder.poll() is None and time.monotonic() < deadline and (stop["count"] or 0) < 2:
                time.sleep(0.05)
    signum = stop["signal"]
    # a finite run the operator stopped: its metrics are of the ticks it ran, and its exit says so
    interrupted = signum is not None and not scenario.world.open_ended
    if signum is not None and (code == -1 or (code in (0, 1) and not metrics_path.exists())):
        # a second signal that did not wait for the world's finish, or a stop before the first tick
        print(f"swarm up: stopped by signal {signum}; logs in {log_dir}", file=sys.stderr)
        return 128 + signum
    if code != 0:
        if early is not None:   # the cause, rather than what the world made of it
            return _left(early, children, log_dir)
        print(f"swarm up: error: the world exited with {code}; logs in {log_dir}\n{children.tail('world')}",
              file=sys.stderr)
        return 1
    report = json.loads(metrics_path.read_text())
    if args.json:
        print(json.dumps(report["metrics"]))
    else:
        for key, value in report["metrics"].items():
            print(f"{key:>22}: {value}")
    if signum is not None and interrupted:
        print(f"swarm up: stopped by signal {signum} after {report['metrics']['ticks']} of {scenario.world.ticks} "
              "ticks; the metrics are of the ticks run", file=sys.stderr)
    if early is not None and not (early[0] == "recorder" and early[1] != 0):   # that one is said below
        print(f"swarm up: runtime {json.dumps(report['runtime'])}; logs in {log_dir}", file=sys.stderr)
        return _left(early, children, log_dir)
    if recorder is not None and recorder.returncode not in (0, -signal.SIGTERM):
        print(f"swarm up: runtime {json.dumps(report['runtime'])}; logs in {log_dir}", file=sys.stderr)
        print(f"swarm up: error: the recorder failed (exit {recorder.returncode}): {children.tail('recorder', 1)}; "
              f"logs in {log_dir}", file=sys.stderr)
        return 1
    if args.logs or interrupted:
        print(f"swarm up: runtime {json.dumps(report['runtime'])}; logs in {log_dir}", file=sys.stderr)
        return 128 + signum if signum is not None and interrupted else 0
    # a run that went well leaves nothing behind in the temp dir: not its logs, not its per-run
    # credentials (keys/); a failed one keeps them for diagnosis, and --logs DIR keeps them always
    shutil.rmtree(log_dir, ignore_errors=True)
    print(f"swarm up: runtime {json.dumps(report['runtime'])}; logs removed (--logs DIR keeps them)", file=sys.stderr)
    return 0


def run_keys(robots: int, endpoint: str, log_dir: Path, secure: bool, listen: str | None = None,
             side: Side | None = None) -> dict[str, Path]:
    """Every process's zenoh config for one local run, in log_dir's keys/ (`swarm deploy
    keys`; plain TCP with a password each unless secure), with a ROS 2 side's (--ros2: its
    domain, the robots the bridge drives). A --logs reused gets new keys."""
    from swarm.tools.deploy.bundles import write_keys
    return write_keys(robots, endpoint, log_dir / "keys", plaintext=not secure, listen=listen, force=True,
                      ros_domain=None if side is None else side.domain, ros2_drive=() if side is None else side.drive)


def observer_config(log_dir: Path) -> Path | None:
    """The observer's zenoh config of the local run whose logs are in log_dir (its
    credentials and read rights), or None for an `--open` run: what a test or bench
    that watches a run connects with."""
    path = log_dir / "keys" / "hosts" / "observer" / "zenoh.json5"
    return path if path.is_file() else None


def observer_args(log_dir: Path, endpoint: str) -> argparse.Namespace:
    """open_session's options for an observer of the local run in log_dir on endpoint."""
    options = client_args(endpoint)
    config = observer_config(log_dir)
    if config is not None:
        options.connect, options.zenoh_config = [], str(config)
    return options


def preflight(args: argparse.Namespace, scenario: Scenario) -> None:
    """What would fail a helper only once the run goes, refused in one line before anything
    starts: output files that cannot be written, a view port that is taken, an announced
    number robots would drop."""
    from swarm.world.server import check_announcement  # the world's own check; its imports only here
    check_announcement(scenario, args.mode, args.timeout)
    check_outputs({"--out": args.out, "--metrics": args.metrics, "--record": args.record})
    if args.view is not None:
        check_view(args.view_host, args.view)


def _left(early: tuple[str, int], children: Children, log_dir: Path) -> int:
    """The verdict on a run that a process left before the world's finish: one line, exit 1."""
    name, code = early
    said = f": {children.tail(name, 1)}" if code > 0 and children.tail(name, 1) else ""
    print(f"swarm up: error: {name} left before the world's finish ({describe_exit(code)}){said}; logs in {log_dir}",
          file=sys.stderr)
    return 1


def role_argvs(spec: RunSpec, client: Callable[[str], list[str]]) -> dict[str, list[str]]:
    """The `swarm` argv of every process but the router, by name, in start order;
    client(name) gives the zenoh options of that process."""
    scenario = str(spec.scenario)
    argvs: dict[str, list[str]] = {}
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
        argvs["viewer"] = ["view", "--scenario", scenario, "--host", spec.view_host, "--port", str(spec.view),
                           *client("viewer")]
    return argvs


def supervise(children: Children, scenario: Scenario, endpoint: str, stop: dict, config: Path | None,
              metrics: Path) -> tuple[int, tuple[str, int] | None]:
    """Show progress until the world exits or a signal arrives: (the world's exit code, or
    -1 if it did not exit by itself; the first process that left before the world's
    finish and its exit code, or None). A signal ends a run the way its end would: the world
    finishes it, with the metrics of the ticks it ran; a second signal does not wait for that.

    One that leaves before the first tick ends the run at once (the world would wait for
    it to its start timeout); one that leaves later is said at once, and the run goes on
    to its end, so that what it measures and writes is not lost, and then fails.

    The world's finish is its metrics file appearing: the world writes it before it
    announces the end that robots, the leader and the recorder leave on, and no peer on
    the network can forge a file (a forged announcement can make them leave early)."""
    world = children.procs["world"]
    latest: Latest[WorldState] = Latest()
    options = client_args(endpoint)
    if config is not None:  # the observer's credentials and rights (all but --open)
        options.connect, options.zenoh_config = [], str(config)
    session = open_session(options)
    early = None
    try:
        drops, runs = Drops("up"), Latest[Run]()
        session.declare_subscriber(Keys().state, decoding_callback(WorldState, drops, latest.put))
        session.declare_subscriber(Keys().run, decoding_callback(Run, drops, runs.put))
        bar = Progress(None if scenario.world.open_ended else scenario.world.ticks, "tick", "up")
        ending, announced = False, False
        while world.poll() is None and (stop["count"] or 0) < 2:
            if stop["signal"] is not None and not ending:  # the world finishes the run
                world.send_signal(signal.SIGTERM)
                ending = True
            time.sleep(0.1)
            state, run = latest.get(), runs.get()
            if not announced and run is not None and run.pid == world.pid:   # our world's, not another's
                bar.write(f"swarm up: run {run.run} ({run.mode}, {run.robots} robots)")
                announced = True
            if early is None:
                early = _left_early(children, metrics)
                if early is not None and state is None:
                    break
                if early is not None:
                    bar.write(f"swarm up: {early[0]} left before the world's finish ({describe_exit(early[1])}); "
                              "the run goes on, and will fail")
            if state is not None:
                bar.postfix(f"t={state.time:.1f}s min_dist={state.min_distance:.3f}m")
                bar.set(state.tick)
        bar.close()
    finally:
        session.close()
    if early is None and world.poll() is not None:  # one that left in the world's last 0.1 s
        early = _left_early(children, metrics)
    if world.poll() is None and (early is not None or (stop["count"] or 0) >= 2):
        return -1, early
    return world.wait(), early


def _left_early(children: Children, metrics: Path) -> tuple[str, int] | None:
    """A process other than the world that has exited while the world has not finished."""
    gone = children.exited(lambda name: name != "world")
    return gone if gone is not None and not metrics.exists() else None
