"""`swarm faults SCENARIO --plan PLAN.toml`: a run under a fault plan, and what each fault did.

It starts the processes of `swarm up` (router, world, leader, robots, and a
recorder with --record), carries out the plan (tools/faults/plan.py) while an
observer session watches the world's states and events, and prints one row
per fault (tools/faults/report.py): when, robots affected, min distance,
collisions, time to recover velocity consensus, commands lost.

Links: a robot whose link the plan degrades or cuts connects through its own
FaultProxy (tools/faults/proxy.py). With --hosts every robot is its own host,
a network namespace (tools/faults/hosts.py), and a partition pulls its cable with
`ip link set down` instead.

The exit code is 0 if the world finished and no process the plan did not
kill for good had died; collisions are measured, not judged.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path

import zenoh

from swarm.config import ConfigError
from swarm.keys import Keys
from swarm.messages import Event, WorldState
from swarm.tools.faults import hosts as hosts_module
from swarm.tools.faults.plan import LINK_KINDS, Fault, FaultPlan, load_plan
from swarm.tools.faults.proxy import FaultProxy, LinkFaults
from swarm.tools.faults.report import Injected, Sample, report, table
from swarm.tools.progress import Progress
from swarm.tools.run.children import Children, free_port, router_argv
from swarm.tools.run.up import RunSpec, observer_args, prepare, role_argvs, run_keys
from swarm.transport import Drops, decoding_callback, open_session
from swarm.world.scenario import Scenario, add_scenario_overrides, load_with_overrides


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", help="scenario file or built-in name (`swarm scenarios`)")
    parser.add_argument("--plan", required=True, metavar="PLAN",
                        help="fault plan file, or a built-in plan's name (partition, degrade, router, world, suite)")
    parser.add_argument("--json", action="store_true", help="print the report as JSON instead of a table")
    parser.add_argument("--mode", choices=("lockstep", "realtime"), default="realtime",
                        help="realtime (default: ticks on the wall clock; late commands counted) or "
                             "lockstep (every tick waits for every command)")
    parser.add_argument("--timeout", type=float, default=2.0, metavar="S",
                        help="lockstep: how long the world waits for a tick's γ, and then for its commands")
    parser.add_argument("--record", metavar="FILE.mcap", help="also record the run")
    parser.add_argument("--hosts", action="store_true",
                        help="each robot on its own network namespace host (needs root and iproute2)")
    parser.add_argument("--report", metavar="FILE.json", help="also write the report as JSON here")
    parser.add_argument("--logs", metavar="DIR", help="keep each process's log here")
    parser.add_argument("--open", action="store_true",
                        help="no per-run credentials (as `swarm up --open`): any process may join the run")
    add_scenario_overrides(parser)


class Links:
    """How each process reaches the router, and the robots' links that the plan touches."""

    def __init__(self, plan: FaultPlan, hosts: hosts_module.Hosts | None) -> None:
        self.hosts = hosts
        self.port = free_port()
        self.router = (hosts.hub_ip if hosts else "127.0.0.1", self.port)
        self.proxies: dict[int, FaultProxy] = {}
        for f in plan.faults:
            needs_proxy = f.kind == "degrade" or (f.kind == "partition" and hosts is None)
            if f.kind in LINK_KINDS and needs_proxy and f.link_robot not in self.proxies:
                self.proxies[f.link_robot] = FaultProxy(self.router, host=hosts.local_ip if hosts else "127.0.0.1",
                                                        seed=f.link_robot)

    @property
    def listen(self) -> str:
        return f"tcp/0.0.0.0:{self.port}" if self.hosts else f"tcp/127.0.0.1:{self.port}"

    @property
    def observer(self) -> str:
        return f"tcp/{self.router[0]}:{self.port}"

    def endpoint(self, name: str) -> str:
        robot = _robot(name)
        if robot in self.proxies:
            return self.proxies[robot].endpoint
        if self.hosts and robot is not None:
            return self.observer
        return f"tcp/127.0.0.1:{self.port}"  # on this machine, or on the hub host

    def host(self, name: str) -> list[str]:
        if self.hosts is None:
            return []
        robot = _robot(name)
        return self.hosts.run_in_hub() if robot is None else self.hosts.run_in_robot(robot)

    def cut(self, robot: int, cut: bool) -> None:
        if self.hosts is not None:
            self.hosts.set_link(robot, up=not cut)
        else:
            self.proxies[robot].set_faults(LinkFaults(cut=cut))

    def dropped(self, robot: int | None) -> int:
        return self.proxies[robot].stats["dropped"] if robot in self.proxies else 0

    def close(self) -> None:
        for proxy in self.proxies.values():
            proxy.close()


def _robot(name: str) -> int | None:
    return int(name.split("-")[1]) if name.startswith("robot-") else None


class Observer:
    """Every world state and event, stamped on arrival; t0 is the first state's arrival."""

    def __init__(self, session: zenoh.Session, keys: Keys) -> None:
        self.samples: list[tuple[float, WorldState]] = []
        self.events: list[tuple[float, Event]] = []
        self.lock = threading.Lock()
        drops = Drops("faults")
        session.declare_subscriber(keys.state, decoding_callback(WorldState, drops, self._state))
        session.declare_subscriber(keys.events, decoding_callback(Event, drops, self._event))

    def _state(self, state: WorldState, _key: str) -> None:
        with self.lock:
            self.samples.append((time.monotonic(), state))

    def _event(self, event: Event, _key: str) -> None:
        with self.lock:
            self.events.append((time.monotonic(), event))

    @property
    def t0(self) -> float | None:
        with self.lock:
            return self.samples[0][0] if self.samples else None


class Faults:
    """Carries out a plan on a running swarm."""

    def __init__(self, children: Children, argvs: dict[str, list[str]], links: Links, stop: dict) -> None:
        self.children, self.argvs, self.links, self.stop = children, argvs, links, stop
        self.restarts = 0

    def sleep_until(self, when: float) -> bool:
        while time.monotonic() < when:
            if self.stop["signal"] is not None:
                return False
            time.sleep(min(0.05, max(0.0, when - time.monotonic())))
        return self.stop["signal"] is None

    def carry_out(self, f: Fault, t0: float) -> Injected | None:
        if not self.sleep_until(t0 + f.at):
            return None
        start = time.monotonic()
        dropped = self.links.dropped(f.robot)
        if f.kind == "partition":
            self.links.cut(f.link_robot, True)
            self.sleep_until(start + f.duration)
            self.links.cut(f.link_robot, False)
        elif f.kind == "degrade":
            proxy = self.links.proxies[f.link_robot]
            proxy.set_faults(LinkFaults(loss=f.loss, delay_s=f.delay_s, jitter_s=f.jitter_s))
            self.sleep_until(start + f.duration)
            proxy.set_faults(LinkFaults())
        elif f.kind == "pause":
            pid = self.children.procs[f.target].pid
            os.kill(pid, signal.SIGSTOP)
            self.sleep_until(start + f.duration)
            os.kill(pid, signal.SIGCONT)
        else:
            proc = self.children.procs[f.target]
            proc.kill()
            proc.wait()
            if f.restart_after is not None:
                self.sleep_until(start + f.restart_after)
                self.restart(f.target)
        return Injected(f, start - t0, time.monotonic() - t0, self.links.dropped(f.robot) - dropped)

    def restart(self, name: str) -> None:
        argv = list(self.argvs[name])
        if name == "recorder":  # a new file: the killed one keeps what it had
            self.restarts += 1
            out = argv.index("--out") + 1
            argv[out] = str(Path(argv[out]).with_suffix(f".restart-{self.restarts}.mcap"))
        if name == "router":   # its port is its own again: nothing else may have taken it meanwhile
            self.children.start_router(argv, self.links.port, self.links.router[0], self.links.host(name),
                                       check_free=self.links.hosts is None)
        else:
            self.children.start(name, argv, self.links.host(name))
        self.children.write_pids()


def run(args: argparse.Namespace) -> int:
    scenario = load_with_overrides(args)
    if scenario.world.open_ended:   # it would run on with nothing to report, and a tick count of 2**63
        raise ConfigError(f"{scenario.path}: world.duration: swarm faults reports what each fault did at the run's "
                          "end; an open-ended run (inf) is for swarm up or swarm world, ended by Ctrl-C")
    plan = load_plan(args.plan)
    plan.validate_for(scenario.robots.count, scenario.world.duration, bool(args.record))
    if args.hosts:
        reason = hosts_module.unavailable()
        if reason:
            raise ConfigError(f"--hosts: {reason}")
    stop, log_dir, scenario_file = prepare(scenario, args.logs, "swarm-faults-")
    spec = RunSpec(scenario_file, scenario.robots.count, log_dir / "metrics.json", args.mode, args.timeout,
                   args.record)
    children = Children(log_dir)
    with ExitStack() as stack:
        hosts = stack.enter_context(hosts_module.Hosts(scenario.robots.count)) if args.hosts else None
        links = Links(plan, hosts)
        stack.callback(links.close)
        stack.enter_context(children)  # leaves first: processes go before their namespaces
        # as swarm up: a password per process made for the run, each connecting on its own link
        configs = {} if args.open else run_keys(scenario.robots.count, links.observer, log_dir, False, links.listen)
        config = {name: ["--zenoh-config", str(path)] for name, path in configs.items()}
        rules = {"realtime": args.mode == "realtime", "dt": scenario.world.dt, "robots": scenario.robots.count}
        argvs = {"router": router_argv(zenoh_config=configs["router"], **rules) if configs else
                 router_argv(listen=links.listen, **rules),
                 **role_argvs(spec, lambda name: [*config.get(name, []), "--connect", links.endpoint(name)])}
        # in its own namespace the hub's port is not this process's to check
        children.start_router(argvs["router"], links.port, links.router[0], links.host("router"),
                              check_free=hosts is None)
        for name, argv in argvs.items():
            if name != "router":
                children.start(name, argv, links.host(name))
        children.write_pids()
        session = stack.enter_context(open_session(observer_args(log_dir, links.observer)))
        observer = Observer(session, Keys())
        with _progress(observer, scenario.world.ticks):
            outcome = _carry_out(plan, scenario, children, argvs, links, observer, stop)
        if outcome is None:
            print(f"swarm faults: stopped; logs in {log_dir}", file=sys.stderr)
            return 128 + stop["signal"] if stop["signal"] else 1
        injected, world_code = outcome
        killed = {f.target for f in plan.faults if f.kind == "kill" and f.restart_after is None}
        # The leader and robots exit 0 by themselves at the world's finish; any other exit is a crash.
        crashed = sorted(name for name, proc in children.procs.items()
                         if proc.poll() not in (None, 0) and name not in killed | {"world", "recorder"})
    t0 = observer.t0
    assert t0 is not None  # _carry_out returns an outcome only once the first state has arrived
    samples = [Sample(t - t0, s) for t, s in observer.samples]
    events = [(t - t0, e) for t, e in observer.events]
    rows = report(samples, events, injected, samples[-1].t if samples else 0.0, scenario,
                  plan.tolerance, plan.hold)
    result = {"scenario": str(args.scenario), "plan": str(args.plan), "hosts": bool(args.hosts),
              "mode": args.mode, "tolerance": plan.tolerance, "hold": plan.hold, "rows": rows,
              "crashed": crashed, "world_exit": world_code}
    if args.report:
        Path(args.report).write_text(json.dumps(result, indent=1))
    if args.json:
        print(json.dumps(result))
    else:
        print(table(rows))
        print(f"crashed: {', '.join(crashed) or 'none'}; world exit {world_code}")
    print(f"swarm faults: logs in {log_dir}", file=sys.stderr)
    return 0 if world_code == 0 and not crashed else 1


@contextmanager
def _progress(observer: Observer, ticks: int) -> Iterator[None]:
    """The world's tick as the run's progress, read from the observer twice a second."""
    bar, done = Progress(ticks, "tick", "faults"), threading.Event()

    def follow() -> None:
        while not done.wait(0.5):
            with observer.lock:
                tick = observer.samples[-1][1].tick if observer.samples else 0
            bar.set(tick)

    thread = threading.Thread(target=follow, daemon=True)
    thread.start()
    try:
        yield
    finally:
        done.set()
        thread.join()
        bar.close()


def _carry_out(plan: FaultPlan, scenario: Scenario, children: Children, argvs: dict[str, list[str]], links: Links,
               observer: Observer, stop: dict) -> tuple[list[Injected], int] | None:
    """Wait for the first state, carry out every fault, wait for the world to finish.
    (the Injected list, the world's exit code), or None if stopped or the world never started."""
    faults = Faults(children, argvs, links, stop)
    deadline = time.monotonic() + 120.0
    while observer.t0 is None:
        if time.monotonic() > deadline or children.procs["world"].poll() is not None or stop["signal"]:
            print(f"swarm faults: error: no world state arrived\n{children.tail('world')}", file=sys.stderr)
            return None
        time.sleep(0.05)
    t0 = observer.t0
    injected = [Injected(None, 0.0, 0.0)]
    for f in plan.faults:
        done = faults.carry_out(f, t0)
        if done is None:
            return None
        injected.append(done)
    # A restarted world runs its whole duration again.
    deadline = time.monotonic() + scenario.world.duration * 2 + 60.0
    while children.procs["world"].poll() is None:
        if time.monotonic() > deadline or stop["signal"] is not None:
            return None
        time.sleep(0.1)
    time.sleep(0.5)  # the last states and the finished event
    return injected, children.procs["world"].wait()
