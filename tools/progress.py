"""Progress of long work: a tqdm bar on a terminal, else one line every LINE_S seconds.

A bar drawn into a log file is a stream of carriage returns that no one
reads; a line every ten seconds says the job is alive and how far it got.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import TextIO

# A non-terminal stderr gets a progress line this often, s.
LINE_S = 10.0


class Progress:
    """update(n) / set(n) / postfix(text) / close(), like the part of tqdm we use."""

    def __init__(self, total: int | None, unit: str, desc: str, stream: TextIO | None = None,
                 clock: Callable[[], float] = time.monotonic, every: float = LINE_S,
                 terminal: bool | None = None) -> None:
        self.stream = stream or sys.stderr
        self.terminal = self.stream.isatty() if terminal is None else terminal
        self.total, self.unit, self.desc = total, unit, desc
        self.clock, self.every = clock, every
        self.n = 0
        self.text = ""
        self.started = self.said = clock()
        self.lines = 0
        self.bar = None
        if self.terminal:
            from tqdm import tqdm  # only where a bar is drawn (the light install has no tqdm)
            self.bar = tqdm(total=total, unit=unit, desc=desc, file=self.stream, leave=False)

    def update(self, n: int = 1) -> None:
        self.set(self.n + n)

    def set(self, n: int) -> None:
        self.n = n
        if self.bar is not None:
            self.bar.n = n
            self.bar.refresh()
        elif self.clock() - self.said >= self.every:
            self._line()

    def postfix(self, text: str) -> None:
        self.text = text
        if self.bar is not None:
            self.bar.set_postfix_str(text, refresh=True)

    def _line(self) -> None:
        self.said = self.clock()
        elapsed = self.said - self.started
        if self.total:
            done = f"{self.n}/{self.total} {self.unit}s ({100.0 * self.n / self.total:.0f}%)"
            rate = self.n / elapsed if elapsed > 0 else 0.0
            left = f", about {(self.total - self.n) / rate:.0f} s left" if rate > 0 else ""
        else:
            done, left = f"{self.n} {self.unit}s", ""
        print(f"{self.desc}: {done} after {elapsed:.0f} s{left}{'; ' + self.text if self.text else ''}",
              file=self.stream, flush=True)
        self.lines += 1

    def write(self, line: str) -> None:
        """A line of its own on the stream, above the bar (which stays drawn)."""
        if self.bar is not None:
            self.bar.write(line, file=self.stream)
        else:
            print(line, file=self.stream, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        elif self.lines:   # a job long enough to have said something says that it ended
            self._line()
