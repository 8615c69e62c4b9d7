"""The progress line of a run or a sweep (:class:`Progress`)."""
from __future__ import annotations

import sys
import time as _time


class Progress:
    """Progress on stderr after ``delay`` s: a one-line bar on a terminal, and elsewhere (a log
    file, CI) a plain line every ``every`` s of wall time."""

    def __init__(self, total: int, enabled: bool, delay: float = 2.0, every: float = 10.0,
                 stream=None, unit: str | None = None):
        """``unit``: count ``update``'s second argument in these (``"runs"``); else it is the
        simulated time."""
        self.stream = stream or sys.stderr
        self.unit = unit
        self.total, self.delay, self.every = total, delay, every
        self.enabled = enabled
        self.tty = self.stream.isatty()
        self.t0 = _time.perf_counter()
        self.last = 0.0
        self.shown = False

    def update(self, k: int, t: float):
        if not self.enabled:
            return
        now = _time.perf_counter()
        elapsed = now - self.t0
        if elapsed < self.delay or now - self.last < (0.25 if self.tty else self.every):
            return
        self.last = now
        frac = k / self.total
        eta = elapsed / frac - elapsed if frac > 0 else 0.0
        if self.tty:
            bar = "#" * int(30 * frac)
            where = f"{t} of {self.total} {self.unit}" if self.unit else f"t = {t:9.4f} s"
            self.stream.write(f"\r[{bar:<30}] {100 * frac:5.1f}%  {where}  "
                              f"{elapsed:6.1f} s elapsed, {eta:6.1f} s to go ")
            self.shown = True
        else:
            where = f"{t} of {self.total} {self.unit}" if self.unit else f"t = {t:.4f} s"
            self.stream.write(f"progress: {100 * frac:5.1f}% ({where}), {elapsed:.0f} s "
                              f"elapsed, about {eta:.0f} s to go\n")
        self.stream.flush()

    def close(self):
        if self.shown:
            self.stream.write("\n")
            self.stream.flush()
