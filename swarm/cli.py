"""The `swarm` console script: one verb per process or tool (docs/contract.md).

Each verb's module is imported only when the verb runs, so a robot process
never loads the world, scipy or matplotlib.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from swarm.config import ConfigError
from swarm.connection import ConnectionFailed, Stopped

# verb -> module with add_arguments(parser) and run(args) -> int
VERBS = {
    "sim": ("swarm.tools.run.sim", "in-process run of a scenario"),
    "scenarios": ("swarm.tools.run.scenarios", "list the built-in scenarios and fault plans"),
    "up": ("swarm.tools.run.up", "start a router, the world, the leader and N robots on this machine"),
    "world": ("swarm.world.server", "the world server process"),
    "robot": ("swarm.robot", "one robot process"),
    "leader": ("swarm.leader", "the leader (gamma agent) process"),
    "router": ("swarm.tools.run.router", "a zenoh router"),
    "status": ("swarm.tools.run.status", "who is present: world, leader, recorder, robots, and the run"),
    "logs": ("swarm.tools.run.logs", "the logs of a run's processes as one stream, a prefix per process"),
    "echo": ("swarm.tools.run.echo", "print every message on a swarm key, decoded"),
    "hz": ("swarm.tools.run.hz", "how often messages arrive on a swarm key, and how many are refused"),
    "record": ("swarm.tools.record.recorder", "record the swarm's key space into an MCAP file"),
    "analyze": ("swarm.tools.record.analyze", "metrics, Hamiltonian, message statistics and figures from an MCAP file"),
    "replay": ("swarm.tools.record.replay", "republish an MCAP recording into zenoh"),
    "deploy": ("swarm.tools.deploy.cli",
               "certificates (mutual TLS), per-host bundles and access control for real hosts"),
    "export": ("swarm.tools.record.foxglove_export",
               "convert a recording to Foxglove's well-known schemas, or to a ROS 2 bag"),
    "view": ("swarm.tools.record.view", "serve a running swarm live to Foxglove over its WebSocket protocol"),
    "ros2": ("swarm.tools.ros2.bridge", "a running swarm as ROS 2 robots over rmw_zenoh (the [ros2] extra)"),
    "experiment": ("swarm.tools.studies.experiment",
                   "Monte-Carlo experiments of the paper's Sec. VI (Fig. 7-10) and of the escape layer's traps"),
    "sweep": ("swarm.tools.studies.sweep",
              "any scenario key swept over a product of values and seeds: a tidy table, resumable, local or on Dask"),
    "faults": ("swarm.tools.faults.run", "run a scenario under a fault plan and report what each fault did"),
    "bench": ("swarm.tools.studies.bench", "benchmarks quoted in docs/benchmarks.md"),
    "contract": ("swarm.tools.contract", "the key space and every message's fields (docs/contract.md)"),
}

# `swarm robot`'s --ros2 flags; with --ros2 it runs the module this one names instead of swarm.robot
ROBOT_ROS2_FLAGS = "swarm.tools.ros2.flags"


# An error line quotes what it was given: a 5000-digit argument is not worth printing whole.
MAX_ERROR_CHARS = 400


class OneLineParser(argparse.ArgumentParser):
    """argparse, except that a bad command line is one line on stderr (and exit 2),
    not the usage block: `swarm VERB --help` shows the usage."""

    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"{self.prog}: error: {_clip(message)} (see {self.prog} --help)\n")
        sys.exit(2)


def _clip(text: object) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= MAX_ERROR_CHARS else text[:MAX_ERROR_CHARS] + "…"


def main(argv: list[str] | None = None) -> int:
    parser = OneLineParser(prog="swarm", description=__doc__.splitlines()[0])
    verbs = parser.add_subparsers(dest="verb", required=True, metavar="VERB")
    modules = {}
    for verb, (module_name, help_text) in VERBS.items():
        sub = verbs.add_parser(verb, help=help_text, description=help_text)
        try:
            module = importlib.import_module(module_name) if _wanted(verb, argv) else None
        except ModuleNotFoundError as e:   # a robot host's light install has only what robots need
            print(f"swarm {verb}: error: needs {e.name}, which this install lacks; install the full "
                  "package: pip install 'swarm-flocking[full]'", file=sys.stderr)
            return 2
        if module is not None:
            module.add_arguments(sub)
            modules[verb] = module
            if verb == "robot":   # `swarm robot --ros2` (tools/ros2/robot.py): its flags, nothing more loaded
                importlib.import_module(ROBOT_ROS2_FLAGS).add_robot_arguments(sub)
    args = parser.parse_args(argv)
    try:
        if args.verb == "robot":
            flags = importlib.import_module(ROBOT_ROS2_FLAGS)
            flags.check_flags(args)
            if args.ros2:
                modules["robot"] = importlib.import_module(flags.ROBOT_MODULE)
        code = int(modules[args.verb].run(args) or 0)
        sys.stdout.flush()   # inside the try: a reader that left shows up here, not at exit
        return code
    except Stopped:
        return 0
    except (ConfigError, ConnectionFailed) as e:
        print(f"swarm {args.verb}: error: {_clip(e)}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # `swarm status | head`: the reader left; nothing is wrong with us
        _quiet_stdout()
        return 0
    except OSError as e:  # a file that is not there, not readable, not writable
        where = f"{e.filename}: " if e.filename else ""
        print(f"swarm {args.verb}: error: {_clip(where + (e.strerror or str(e)))}", file=sys.stderr)
        return 2
    except (RecursionError, OverflowError) as e:  # an input nested or sized past what Python computes with
        print(f"swarm {args.verb}: error: input too deep or too large: {_clip(e)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


def _quiet_stdout() -> None:
    """Point stdout at /dev/null so the interpreter's final flush into the closed pipe is silent."""
    try:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    except (OSError, ValueError):
        pass


def _wanted(verb: str, argv: list[str] | None) -> bool:
    """Import a verb's module only if it is the verb being run (or for --help)."""
    args = sys.argv[1:] if argv is None else argv
    first = next((a for a in args if not a.startswith("-")), None)
    return first == verb


if __name__ == "__main__":
    sys.exit(main())
