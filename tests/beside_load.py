"""Run pytest beside busy-loop processes, K times in a row: a test that passes here does not
depend on how busy the machine is.

    python tests/beside_load.py --loops 4 --repeat 10 -- tests/test_hostile.py tests/test_view.py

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
    parser.add_argument("pytest_args", nargs="*", help="after --: the arguments for pytest")
    args = parser.parse_args(argv)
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
