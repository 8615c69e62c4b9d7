"""The run's watchdog: SIGINT, SIGTERM and the time limit end a run whatever an FMU does.

The master notices a signal between two steps (:class:`~tmr_cosim.observers.SignalWatch`) and
the time limit every 256 steps (:class:`~tmr_cosim.observers.TimeLimitWatch`): that is the
normal way a run stops, with its results and run.json.  An FMU whose call never returns (a C
FMU that sleeps in ``fmi2DoStep``, a user block whose ``advance`` loops for ever) would keep
the run from ever getting there.  This thread watches for both:

- a signal: the C-level handler writes its number into a pipe (``signal.set_wakeup_fd``, main
  thread only) at once, whatever the main thread is doing; the watchdog reads it;
- the time limit, from the wall clock.

If the main thread has not stopped the run :data:`GRACE` seconds after either, the watchdog
writes run.json itself (status ``interrupted``, ``terminated`` or ``failed``, and ``stuck``:
which block was in which FMI call in the step from which t), writes out the results recorded
so far, says so on stderr in one line, and ends the process (``os._exit``: a call that does not
return cannot be unwound) with the status the signal gives (128 + its number) or 1.  The
stepping kernel releases the GIL around another tool's ``DoStep`` (tmr_plan.h) so that this
thread can run while such a call sleeps; a Python block gives it up on its own.
"""
from __future__ import annotations

import os
import select
import signal
import sys
import threading
import time as _time

from .observers import Observer

#: seconds the main thread has to stop the run itself after a signal or the time limit
GRACE = 2.0
_CALLS = {0: ("fmi2SetReal", "fmi3SetFloat64"), 1: ("fmi2DoStep", "fmi3DoStep"),
          2: ("fmi2GetReal", "fmi3GetFloat64"), 4: ("fmi2SetRealInputDerivatives", "")}


class Watchdog(Observer):
    """See the module docstring.  ``time_limit``: seconds of wall time the stepping may take
    (None: none)."""

    def __init__(self, time_limit: float | None = None, last_words=None):
        """``last_words``: called with the message, instead of printing it, just before the
        process is ended (a sweep's run tells its scheduler why its worker is about to end)."""
        self.time_limit, self.execution = time_limit, None
        self.last_words = last_words
        self.done = threading.Event()
        self.deadline = None
        self.pipe = self.old_fd = None
        self.thread = None

    def started(self, execution):
        self.execution, self.wall0 = execution, _time.perf_counter()
        if threading.current_thread() is threading.main_thread():
            r, w = os.pipe()
            os.set_blocking(w, False)
            try:
                self.old_fd = signal.set_wakeup_fd(w, warn_on_full_buffer=False)
                self.pipe = (r, w)
            except (ValueError, OSError):
                os.close(r), os.close(w)
        if self.pipe or self.time_limit is not None:
            self.thread = threading.Thread(target=self._watch, name="tmr-cosim watchdog",
                                           daemon=True)
            self.thread.start()

    def initialized(self, execution, t):
        if self.time_limit is not None:
            self.deadline = _time.monotonic() + self.time_limit + GRACE

    def finished(self, execution, status):
        self.done.set()
        if self.pipe:
            try:
                signal.set_wakeup_fd(self.old_fd if self.old_fd is not None else -1)
            except (ValueError, OSError):
                pass
            w = self.pipe[1]
            self.pipe = None
            try:
                os.write(w, b"\0")  # wakes the thread, which closes its end
            except OSError:
                pass
            os.close(w)

    def _watch(self):
        r = self.pipe[0] if self.pipe else None
        signum, due = None, None
        try:
            while not self.done.is_set():
                if r is None:  # the time limit only
                    self.done.wait(0.2)
                elif select.select([r], [], [], 0.2)[0]:
                    got = [b for b in os.read(r, 64) if b in (signal.SIGINT, signal.SIGTERM)]
                    if got and signum is None:
                        signum, due = got[0], _time.monotonic() + GRACE
                now = _time.monotonic()
                if self.done.is_set():
                    return
                if due is not None and now > due:
                    return self._end(signum)
                if self.deadline is not None and now > self.deadline:
                    return self._end(None)
        finally:
            if r is not None:
                os.close(r)

    def _where(self) -> tuple[str, dict]:
        """What the run was doing: a sentence and the record's ``stuck`` entry (the block and
        the FMI call it did not return from, and the step's t; or the phase of the run where
        no FMU call was under way)."""
        ex = self.execution
        phase = getattr(ex, "phase", "starting")
        for name, inst in list(getattr(ex, "instances", {}).items()):
            call = getattr(inst, "in_call", None)  # instantiation, initialization, states
            if call:
                when = "while the run started, before the first step" if phase == "starting" \
                    else f"at t = {ex.t:.9g} s"
                return (f"{name} did not return from {call} {when}",
                        {"block": name, "call": call, "t": float(ex.t), "phase": phase})
        try:
            rec = ex.algorithm.plan.record
            i, call, t = int(rec.at_block), int(rec.at_call), float(rec.at_t)
            block = ex.algorithm.blocks[i] if 0 <= i < len(ex.algorithm.blocks) else None
        except Exception:  # not laid out yet
            block = None
        if block is not None and phase == "stepping":
            name = _CALLS.get(call, ("an FMI call", "an FMI call"))[int(bool(block.inst.fmi3))]
            return (f"{block.name} did not return from {name} in the step from t = {t:.9g} s",
                    {"block": block.name, "call": name, "t": t})
        said = {"starting": "while the run started (no FMU call under way), before the first "
                            "step",
                "stepping": f"between two steps, after t = {ex.t:.9g} s (in the master's own "
                            "work, no FMU call under way)",
                "finishing": "after the last step (writing the results)"}[phase]
        return said, {"t": float(ex.t), "phase": phase}

    def _end(self, signum):
        ex = self.execution
        where, stuck = self._where()
        if signum is not None:
            name = signal.Signals(signum).name
            state = "terminated" if signum == signal.SIGTERM else "interrupted"
            message = f"{state} by {name}: {where} (not within {GRACE:g} s of the signal)"
            code = 128 + signum
        else:
            state, code = "failed", 1
            message = (f"the run took more than its time limit of {self.time_limit:g} s of "
                       f"wall time: {where}")
        try:
            steps = int(ex.algorithm.plan.record.steps)
        except Exception:
            steps = 0
        status = {"status": state, "error": message, "stuck": stuck, "step": steps}
        rows = 0
        try:
            rows = ex.recorder.keep()
            ex.write_record(status, _time.perf_counter() - self.wall0, rows, steps)
        except BaseException:  # the record is what can still be saved; the exit comes first
            pass
        kept = (f"; {rows} row{'' if rows == 1 else 's'} kept in {ex.results_path}"
                if ex.results_path else "")
        try:
            if self.last_words is not None:  # whoever asked says it (a sweep: in its row)
                self.last_words(message)
            else:
                print(f"error: {message}; the run was ended there{kept}", file=sys.stderr,
                      flush=True)
        finally:
            os._exit(code)
