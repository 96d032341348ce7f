"""Run pytest beside busy-loop processes, K times in a row: a test that passes here does not
depend on how busy the machine is.

    python tests/beside_load.py --loops 4 --repeat 10 -- tests/test_hostile.py tests/test_view.py
    python tests/beside_load.py --loops 4 --repeat 10 --sensitive     # the tests that once depended on it

Each busy loop is a plain Python process spinning on one core. They are stopped however this
script ends (a test failure, Ctrl-C, SIGTERM) and, should it be SIGKILLed, each loop notices its
parent is gone and exits by itself. Exit status 0 when every repetition passed, 1 when one failed,
2 on bad arguments.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time

# the loop checks its parent every few milliseconds of spinning, so it outlives no harness
BUSY_LOOP = ("import os\n"
             "parent = os.getppid()\n"
             "while os.getppid() == parent:\n"
             "    for _ in range(100_000):\n"
             "        pass\n")


# The tests that once asserted a rate, a latency or a count that a busy machine could miss
# (the review behind docs/reliability.md "The tests beside a busy machine"); each now asserts
# behaviour, or a margin from the run's own measured tick period. The lockstep == sim tests of
# test_runtime.py are not among them: in lockstep the world waits, whatever the load.
SENSITIVE = (
    "tests/test_hostile.py",
    "tests/test_view.py",
    "tests/test_runtime.py::test_a_killed_robot_stays_as_a_body_and_the_others_avoid_it",
    "tests/test_runtime.py::test_bad_input_is_dropped_and_counted_and_nothing_else_is_lost",
    "tests/test_runtime.py::test_every_subscriber_drops_and_counts_garbage_and_the_run_is_unchanged",
    "tests/test_runtime.py::test_sigterm_stops_every_child",
    "tests/test_runtime.py::test_when_the_leader_dies_the_robots_come_to_rest",
    "tests/test_runtime.py::test_a_hung_robot_is_reported_lost_and_no_other",
    "tests/test_lifecycle.py",
    "tests/test_world_restart.py",
    "tests/test_open_ended.py",
    "tests/test_fault_tools.py",
    "tests/test_scenario_mutations.py",
)


def start_loops(count: int) -> list[subprocess.Popen]:
    return [subprocess.Popen([sys.executable, "-c", BUSY_LOOP], stdin=subprocess.DEVNULL,
                             start_new_session=True) for _ in range(count)]


def stop_loops(loops: list[subprocess.Popen]) -> None:
    for loop in loops:
        if loop.poll() is None:
            loop.kill()
    for loop in loops:
        loop.wait()


def _terminate(signum: int, _frame: object) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="beside_load.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("--loops", type=int, default=4, help="busy-loop processes beside the tests (default 4)")
    parser.add_argument("--repeat", type=int, default=1, help="run the tests this many times in a row (default 1)")
    parser.add_argument("--keep-going", action="store_true", help="go on repeating after a failed repetition")
    parser.add_argument("--sensitive", action="store_true",
                        help="run the formerly timing-sensitive tests (SENSITIVE), after any pytest arguments")
    parser.add_argument("pytest_args", nargs="*", help="after --: the arguments for pytest")
    args = parser.parse_args(argv)
    if args.sensitive:
        root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        args.pytest_args = [*args.pytest_args, *(os.path.join(root, test) for test in SENSITIVE)]
    if args.loops < 0 or args.repeat < 1:
        parser.error("--loops must be >= 0 and --repeat >= 1")
    signal.signal(signal.SIGTERM, _terminate)
    loops = start_loops(args.loops)
    results: list[tuple[int, float]] = []
    tests: subprocess.Popen | None = None
    try:
        for k in range(1, args.repeat + 1):
            started = time.monotonic()
            # SIGINT as by default even when this script was started with it ignored (a background job)
            tests = subprocess.Popen([sys.executable, "-m", "pytest", "-p", "no:cacheprovider", *args.pytest_args],
                                     preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
            code = tests.wait()
            results.append((code, time.monotonic() - started))
            print(f"beside_load: repetition {k} of {args.repeat}: {'passed' if code == 0 else f'FAILED (exit {code})'} "
                  f"in {results[-1][1]:.0f} s, {args.loops} busy loops, load average "
                  f"{os.getloadavg()[0]:.1f}", flush=True)
            if code != 0 and not args.keep_going:
                break
    except KeyboardInterrupt:
        print("beside_load: interrupted", file=sys.stderr)
        if tests is not None and tests.poll() is None:
            # SIGINT, not SIGKILL: pytest then runs the tests' own cleanup of the processes they started
            tests.send_signal(signal.SIGINT)
            try:
                tests.wait(timeout=120)
            except subprocess.TimeoutExpired:
                tests.kill()
                tests.wait()
        return 1
    finally:
        stop_loops(loops)
    passed = sum(code == 0 for code, _ in results)
    print(f"beside_load: {passed} of {len(results)} repetitions passed beside {args.loops} busy loops "
          f"({sum(t for _, t in results):.0f} s)")
    return 0 if passed == len(results) == args.repeat else 1


if __name__ == "__main__":
    sys.exit(main())
