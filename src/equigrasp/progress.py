"""A small progress printer for long evaluations (stderr; no dependency).

On a terminal it redraws one line (``\\r``); otherwise (logs, CI) it prints a line at every
10 % step, so log files stay short. ``enabled=False`` prints nothing.
"""

from __future__ import annotations

import math
import sys
import time
from typing import Self, TextIO


def _clock(seconds: float) -> str:
    seconds = round(seconds)
    return f"{seconds // 60:d}:{seconds % 60:02d}"


class Progress:
    """Count ``total`` units of work: ``progress(k)`` advances by k; use as a context manager.

    Args:
        total: units expected (grasps, objects, transforms).
        description: printed before the count.
        stream: where to print (default stderr).
        enabled: None prints when ``total`` > 1.
    """

    def __init__(self, total: int, description: str = "", *, stream: TextIO | None = None,
                 enabled: bool | None = None, clock=time.monotonic) -> None:
        self.total = max(int(total), 0)
        self.description = description
        self.stream = sys.stderr if stream is None else stream
        self.enabled = self.total > 1 if enabled is None else enabled
        self.done = 0
        self._clock = clock
        self._start = clock()
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._last_decile = -1

    def line(self) -> str:
        """The current status text, e.g. ``judge 30/120 (25%) 0:12 elapsed, 0:36 left``."""
        elapsed = self._clock() - self._start
        share = self.done / self.total if self.total else 1.0
        left = elapsed / share - elapsed if share > 0 else float("nan")
        eta = "?" if math.isnan(left) else _clock(left)
        return (f"{self.description} {self.done}/{self.total} ({100 * share:.0f}%) "
                f"{_clock(elapsed)} elapsed, {eta} left").strip()

    def __call__(self, k: int = 1) -> None:
        self.done = min(self.done + k, self.total)
        if not self.enabled:
            return
        if self._tty:
            self.stream.write("\r" + self.line())
            self.stream.flush()
            return
        decile = int(10 * self.done / self.total) if self.total else 10
        if decile > self._last_decile:
            self._last_decile = decile
            self.stream.write(self.line() + "\n")
            self.stream.flush()

    def close(self) -> None:
        if self.enabled and self._tty:
            self.stream.write("\n")
            self.stream.flush()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
