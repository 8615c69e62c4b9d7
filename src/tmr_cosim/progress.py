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
        #: (wall time, count) of the first update: the rate is measured from there, so that
        #: the start-up (instantiating the FMUs, starting a cluster) is not spread over the rest
        self.base = None

    def _to_go(self, now: float, k: int) -> float | None:
        """Seconds to go at the rate since the first update; None until that rate means
        something (a second of it, and 1 % of the work)."""
        t_base, k_base = self.base
        spent, done = now - t_base, k - k_base
        if spent < 1.0 or done <= 0 or done < 0.01 * self.total:
            return None
        return spent / done * (self.total - k)

    def update(self, k: int, t: float):
        if not self.enabled:
            return
        now = _time.perf_counter()
        if self.base is None:
            self.base = (now, k)
        elapsed = now - self.t0
        if elapsed < self.delay or now - self.last < (0.25 if self.tty else self.every):
            return
        self.last = now
        frac = k / self.total
        eta = self._to_go(now, k)
        if self.tty:
            bar = "#" * int(30 * frac)
            where = f"{t} of {self.total} {self.unit}" if self.unit else f"t = {t:9.4f} s"
            to_go = f"{eta:6.1f} s to go" if eta is not None else "estimating"
            self.stream.write(f"\r[{bar:<30}] {100 * frac:5.1f}%  {where}  "
                              f"{elapsed:6.1f} s elapsed, {to_go} ")
            self.shown = True
        else:
            where = f"{t} of {self.total} {self.unit}" if self.unit else f"t = {t:.4f} s"
            to_go = f"about {eta:.0f} s to go" if eta is not None else "estimating the time to go"
            self.stream.write(f"progress: {100 * frac:5.1f}% ({where}), {elapsed:.0f} s "
                              f"elapsed, {to_go}\n")
        self.stream.flush()

    def close(self):
        if self.shown:
            self.stream.write("\n")
            self.stream.flush()
