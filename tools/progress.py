"""Progress of long work: a tqdm bar on a terminal, else one line every LINE_S seconds.

A bar drawn into a log file is a stream of carriage returns that no one
reads; a line every ten seconds says the job is alive and how far it got.
Work made of a few long steps (a bench's runs) says each step as it begins
(step()), at once, whatever the interval; with beat=S, a step still running
after S seconds says so again every S seconds (a thread of its own).

The rate behind "about N s left" is counted from when the work began: the
first step() or, for work that only counts, the first time the count moves
(from then on, the units done since over the time since).
Counted from the start of the clock it would include what came before the
first unit (processes starting, a pool forking, trials resumed from a file)
and put the first estimates far too high (a 4 s start-up before a 10 s line:
67 % too high) or too low.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable
from types import TracebackType
from typing import TextIO

# A non-terminal stderr gets a progress line this often, s.
LINE_S = 10.0
# A long step (a bench's run) is said again this often while it runs, s.
BEAT_S = 60.0


class Progress:
    """update(n) / set(n) / postfix(text) / step(text) / close(), like the part of tqdm we use;
    a context manager that closes."""

    def __init__(self, total: int | None, unit: str, desc: str, stream: TextIO | None = None,
                 clock: Callable[[], float] = time.monotonic, every: float = LINE_S,
                 terminal: bool | None = None, initial: int = 0, beat: float | None = None) -> None:
        self.stream = stream or sys.stderr
        self.terminal = self.stream.isatty() if terminal is None else terminal
        self.total, self.unit, self.desc = total, unit, desc
        self.clock, self.every = clock, every
        self.n = initial
        self.text = self.doing = ""   # postfix(): a figure of the work; step(): what it does now
        self.started = self.said = clock()
        self.began: tuple[float, int] | None = None   # (time, count) the rate is counted from
        self.lines = 0
        self.lock = threading.Lock()   # the beat's thread and the caller's both write lines
        self.beat, self.closed = beat, threading.Event()
        self.beating: threading.Thread | None = None
        self.in_step = False   # between a step() and the count moving: what the beat says
        self.bar = None
        if self.terminal:
            from tqdm import tqdm  # only where a bar is drawn (the light install has no tqdm)
            self.bar = tqdm(total=total, unit=unit, desc=desc, file=self.stream, leave=False, initial=initial)

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None,
                 trace: TracebackType | None) -> None:
        self.close()

    def update(self, n: int = 1) -> None:
        self.set(self.n + n)

    def set(self, n: int) -> None:
        if self.began is None and n != self.n:
            self._begin(n)   # the units done by now were done before the rate's first instant
        self.n, self.in_step = n, False
        if self.bar is not None:
            self.bar.n = n
            self.bar.refresh()
        elif not self.doing and self.clock() - self.said >= self.every:   # a step says itself
            self._line()

    def begin(self) -> None:
        """The work starts now: its rate counts from here. For work whose first units arrive
        together (a pool's workers all finishing their first task at once), not from the first
        of them, which would count them all as done in no time."""
        if self.began is None:
            self._begin(self.n)

    def _begin(self, n: int) -> None:
        self.began = (self.clock(), n)
        if self.bar is not None:   # tqdm's own rate: (n - initial) / (now - start_t), on its clock (time.time)
            self.bar.initial, self.bar.start_t = n, time.time()

    def postfix(self, text: str) -> None:
        self.text = text
        self._show()

    def step(self, text: str) -> None:
        """What the work does now (n of total already done): a line at once off a terminal."""
        if self.began is None:
            self._begin(self.n)
        self.doing, self.in_step = text, True
        self._show()
        if self.bar is None:
            self._line()
            if self.beat is not None and self.beating is None:
                self.beating = threading.Thread(target=self._beat, name="progress-beat", daemon=True)
                self.beating.start()

    def _beat(self) -> None:
        """While a step runs, its line again every beat seconds without a new line."""
        assert self.beat is not None   # started only with one
        while not self.closed.wait(min(self.beat, 1.0)):
            if self.in_step and self.clock() - self.said >= self.beat:
                self._line()

    def _suffix(self) -> str:
        return "; ".join(t for t in (self.doing, self.text) if t)

    def _show(self) -> None:
        if self.bar is not None:
            self.bar.set_postfix_str(self._suffix(), refresh=True)

    def left_s(self) -> float | None:
        """Seconds to the end at the rate since the work began; None before a rate is known."""
        if not self.total or self.began is None:
            return None
        since, done = self.clock() - self.began[0], self.n - self.began[1]
        return (self.total - self.n) * since / done if done > 0 and since > 0 else None

    def _line(self) -> None:
        with self.lock:
            self._say()

    def _say(self) -> None:
        self.said = self.clock()
        elapsed = self.said - self.started
        if self.total:
            done = f"{self.n}/{self.total} {self.unit}s ({100.0 * self.n / self.total:.0f}%)"
            left_s = self.left_s()
            left = "" if left_s is None or self.n >= self.total else f", about {left_s:.0f} s left"
        else:
            done, left = f"{self.n} {self.unit}s", ""
        suffix = self._suffix()
        print(f"{self.desc}: {done} after {elapsed:.0f} s{left}{'; ' + suffix if suffix else ''}",
              file=self.stream, flush=True)
        self.lines += 1

    def write(self, line: str) -> None:
        """A line of its own on the stream, above the bar (which stays drawn)."""
        if self.bar is not None:
            self.bar.write(line, file=self.stream)
        else:
            print(line, file=self.stream, flush=True)

    def close(self) -> None:
        self.closed.set()
        if self.beating is not None:
            self.beating.join()
            self.beating = None
        if self.bar is not None:
            self.bar.close()
            self.bar = None
        elif self.lines:   # a job long enough to have said something says that it ended
            self.doing = ""   # the last step is over
            self._line()
            self.lines = 0
