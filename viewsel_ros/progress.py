"""Progress reporting: the callback type the core accepts, and the CLI's one-line display.

Long steps of the core (reading bags, features, cross-validation, simulation) take an optional
``progress(done, total, text)`` callback (:data:`Progress`); they never print. :class:`ProgressBar`
is such a callback that draws on stderr.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable

#: ``progress(done, total, text)``: ``total`` 0 when unknown.
Progress = Callable[[int, int, str], None]


class ProgressBar:
    """A one-line progress display on stderr (a bar on a terminal, sparse lines otherwise)."""

    def __init__(self, label: str, stream=None) -> None:
        self.label = label
        self.stream = stream or sys.stderr
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.t0 = time.perf_counter()
        self._last_pct = -1
        self._last_t = 0.0
        # a step made of several passes (one per view, then one per fold, ...) restarts its count:
        # the remaining time is estimated from the current pass only
        self._pass = (0, 0, self.t0)  # (total, last done, start time) of the current pass
        self._prev = self.t0  # time of the previous call

    def __call__(self, done: int, total: int, text: str = "") -> None:
        now = time.perf_counter()
        elapsed = now - self.t0
        if total:
            p_total, p_done, p_t0 = self._pass
            if total != p_total or done < p_done:
                p_t0 = self._prev
            self._pass = (total, done, p_t0)
            pct = int(100 * done / total)
            eta = (now - p_t0) / max(done, 1) * (total - done)
            bar = "#" * (pct // 4) + "." * (25 - pct // 4)
            line = f"{self.label} [{bar}] {done}/{total} {elapsed:5.1f}s eta {eta:4.0f}s {text}"
        else:
            pct = -1
            line = f"{self.label} {done} {elapsed:5.1f}s {text}"
        if self.tty:
            if now - self._last_t > 0.1 or done == total:
                self.stream.write("\r" + line[:110].ljust(110))
                self.stream.flush()
                self._last_t = now
        elif (total and pct // 10 != self._last_pct // 10) or (not total and now - self._last_t > 5):
            self.stream.write(line + "\n")
            self.stream.flush()
            self._last_t = now
        self._last_pct = pct
        self._prev = now

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()
