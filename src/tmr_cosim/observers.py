"""Observers of a run (after libcosim's): everything the master does besides stepping.

An :class:`Observer` is told when the run starts (``started``, before the FMUs are
instantiated), when it is initialized (``initialized``, at the start time, every block's
outputs consistent), after steps (``step_complete``: after every ``every``-th step and after
the last one) and at the end (``finished``, with the run's status, also after a failure).
The :class:`~tmr_cosim.master.Execution` calls them in the order they were added; adding one
needs no change to its loop.  Raising from ``step_complete`` stops the run (that is how the
signals and the time limit stop it).

The observers of every run: :class:`RunRecord` (``run.json``), :class:`Recorder`
(``results.csv`` or the rows in memory), :class:`Metrics` (the integrals and peaks, at every
step), :class:`ProgressLine`, :class:`SignalWatch` (SIGINT and SIGTERM between steps) and,
with a limit, :class:`TimeLimitWatch`.
"""
from __future__ import annotations

import math
import signal
import threading
import time as _time

from tmr_core.mathfn import first_non_finite

from .plan import NonFiniteError


class Observer:
    #: ``step_complete`` is called after every ``every``-th step and after the last one
    every = 1
    #: it may be told only now and then (at most every tmr_cosim.master.CHUNK_SECONDS of
    #: wall time), with the steps done: it looks at the clock or a flag, not at each step
    batched = False
    #: what it does after each step the C kernel does itself, where it runs the steps
    in_kernel = False

    def started(self, execution) -> None:
        pass

    def initialized(self, execution, t: float) -> None:
        pass

    def step_complete(self, execution, k: int, t: float) -> None:
        pass

    def finished(self, execution, status: dict) -> None:
        pass


class Recorder(Observer):
    """The recorded variables at the start time and every ``every``-th step (and the last;
    with the step control, the steps its ``record_due`` names),
    into ``results.csv`` at ``path`` (a :class:`~tmr_cosim.writers.CsvWriter`, opened when the
    run starts) or, without a path, into memory (a ``MemoryWriter``: :attr:`writer`)."""

    def __init__(self, path, every: int):
        self.path, self.every = path, every
        self.writer = None
        self.rows = 0
        self.last_t = None  # the time of the last row recorded

    def started(self, execution):
        from .writers import CsvWriter, MemoryWriter

        self.writer = CsvWriter(self.path) if self.path is not None else MemoryWriter()

    def initialized(self, execution, t):
        from .writers import CsvWriter

        self.blocks = execution.algorithm.blocks
        self.step = execution.checked.scenario.experiment.step
        #: the C kernel's row (the values read and written as text in C), where the rows go
        #: to a file and every column is Float64
        kernel = execution.algorithm.kernel
        self.kernel_row = kernel.row if kernel is not None and isinstance(
            self.writer, CsvWriter) and not any(p.rec_typed for p in self.blocks) else None
        # an algorithm that chooses its steps says which of them land on the recording grid
        self.due = getattr(execution.algorithm, "record_due", None)
        self.writer.header(["time"] + execution.columns,
                           [None] + execution.algorithm.column_types)
        execution._record(self.writer, t)

    def step_complete(self, execution, k, t):
        if self.due is not None and not self.due():
            return
        for p in self.blocks:
            p.inst.time = t
        execution._record(self.writer, t)

    def record(self, writer, t) -> int:
        """One row at ``t`` into ``writer`` (the run's recording hook,
        :meth:`tmr_cosim.master.Execution._record`, calls this): read and written in C where
        it can (:attr:`kernel_row`), else here (and here where a value is not finite: this
        says which)."""
        text = self.kernel_row(t) if self.kernel_row is not None and writer is self.writer \
            else None
        if text is not None:
            writer.row_text(t, text)
            self.rows += 1
            self.last_t = t
            return 1
        row = [t]
        for p in self.blocks:
            got = None
            if p.rec_typed:
                got = p.recorded()
                row += got
                values = p.rec_buf.view if p.rec_buf else ()
            elif p.rec_buf:
                values = p.inst.get(p.rec_buf)
                row += values
            else:
                continue
            if not math.isfinite(sum(values)):
                bad = first_non_finite(p.rec_names, values)
                if bad:
                    port, value = bad
                    raise NonFiniteError(p.name, port, t, value, self.step)
            bad = got and p.typed_non_finite(p.rec_columns, got)  # Float32 and the like
            if bad:
                raise NonFiniteError(p.name, bad[0], t, bad[1], self.step)
        writer.row(t, row)
        self.rows += 1
        self.last_t = t
        return 1

    @property
    def rows_written(self) -> int:
        return self.writer.rows if self.writer is not None else 0

    def keep(self) -> int:
        """Write what is pending (after a failure); the rows on disk."""
        if self.writer is None:
            return 0
        try:
            self.writer.flush()
        except OSError:
            pass
        return self.writer.rows

    def data(self):
        """The rows as a numpy structured array, for a run kept in memory (else None)."""
        from .writers import MemoryWriter

        return self.writer.array() if isinstance(self.writer, MemoryWriter) else None

    def finished(self, execution, status):
        if self.writer is None:
            return
        try:
            self.writer.close()
        except OSError:
            pass  # reported by the run's error; the file ends on its last whole row


class _Integral:
    """Trapezoidal IAE/ITAE of ``a - b`` (or ``a``) over the communication grid, and the last
    time ``|a - b|`` was at or above the threshold.  The sums live in the plan's record
    (``tmr_integral``, runtime/tmr_plan.h): the C kernel's run adds to them after each step
    with the same operations as :meth:`add`."""

    def __init__(self, name, a, b, c):
        """``a``, ``b``: ``(block plan, index into its outputs read)``; ``b`` may be None;
        ``c``: the record's ``tmr_integral``."""
        self.name, self.c = name, c
        self.a_src, self.a_i = a[0].links, a[1]
        self.b_src, self.b_i = (b[0].links, b[1]) if b else (None, 0)
        c.a_block, c.a_off = a[0].index, a[1]
        c.b_block, c.b_off = (b[0].index, b[1]) if b else (-1, 0)
        c.iae = c.itae = c.prev = c.t_prev = 0.0
        c.above = 0

    def value(self):
        e = self.a_src[self.a_i]
        if self.b_src is not None:
            e -= self.b_src[self.b_i]
        return abs(e)

    def start(self, t, threshold):
        c = self.c
        c.t_prev, c.prev = t, self.value()
        if c.prev >= threshold:
            c.last_above, c.above = t, 1

    def add(self, t, threshold):
        c = self.c
        e = self.value()
        dt = t - c.t_prev
        c.iae += 0.5 * dt * (c.prev + e)
        c.itae += 0.5 * dt * (c.t_prev * c.prev + t * e)
        if e >= threshold:
            c.last_above, c.above = t, 1
        c.t_prev, c.prev = t, e

    def values(self) -> dict:
        c = self.c
        return {"IAE": c.iae, "ITAE": c.itae, "last_above": c.last_above if c.above else None,
                "final": c.prev}


class _Peak:
    """The largest and the final value of ``|a|`` or of the distance ``sqrt((a - b)^2 + (c -
    d)^2)`` over the communication grid (every step, as the integrals; in the plan's
    ``tmr_peak``, which the C kernel's run updates with the same operations)."""

    def __init__(self, name, kind, terms, c):
        self.name, self.kind, self.c = name, kind, c
        self.terms = [(p.links, i) for p, i in terms]
        c.hypot = int(kind == "hypot")
        for j, (p, i) in enumerate(terms):
            c.block[j], c.off[j] = p.index, i

    def value(self):
        v = [src[i] for src, i in self.terms]
        if self.kind == "hypot":
            dx, dy = v[0] - v[1], v[2] - v[3]
            return math.sqrt(dx * dx + dy * dy)
        return abs(v[0])

    def start(self, t):
        c = self.c
        c.max = c.final = self.value()
        c.t_max = t

    def add(self, t):
        c = self.c
        v = c.final = self.value()
        if v > c.max:
            c.max, c.t_max = v, t

    def values(self) -> dict:
        return {"max": self.c.max, "t_max": self.c.t_max, "final": self.c.final}


class Metrics(Observer):
    """The integrals (IAE, ITAE, the last time at or above ``threshold``) and the peaks, at
    every step, from the outputs the plan reads (``terms``: ``{"block.port": (block plan,
    index)}``), kept in the plan's record (its ``integrals`` and ``peaks``).  Where the C
    kernel runs the steps (:meth:`tmr_cosim.algorithm.FixedStep.run_to`) it adds them itself:
    :attr:`in_kernel`."""

    in_kernel = True

    def __init__(self, integral_spec: dict, peak_spec: dict, threshold: float):
        self.integral_spec, self.peak_spec, self.threshold = integral_spec, peak_spec, threshold
        self.integrals, self.peaks = [], []

    def watched(self) -> list:
        """The ``block.port`` values the plan must read after every step."""
        return [item for pair in self.integral_spec.values() for item in pair if item] + \
            [item for _, items in self.peak_spec.values() for item in items]

    def initialized(self, execution, t):
        terms = execution.algorithm.terms
        ints, peaks = execution.algorithm.plan.metrics(len(self.integral_spec),
                                                       len(self.peak_spec), self.threshold)
        self.integrals = [_Integral(name, *(terms.get(i) if i else None for i in pair), c)
                          for (name, pair), c in zip(self.integral_spec.items(), ints)]
        self.peaks = [_Peak(name, kind, [terms[i] for i in items], c)
                      for (name, (kind, items)), c in zip(self.peak_spec.items(), peaks)]
        for acc in self.integrals:
            acc.start(t, self.threshold)
        for acc in self.peaks:
            acc.start(t)

    def step_complete(self, execution, k, t):
        threshold = self.threshold
        for acc in self.integrals:
            acc.add(t, threshold)
        for acc in self.peaks:
            acc.add(t)

    def values(self) -> dict:
        values = {a.name: a.values() for a in self.integrals}
        values.update({p.name: p.values() for p in self.peaks})
        return values


class ProgressLine(Observer):
    """:class:`~tmr_cosim.progress.Progress` at the recorded steps."""

    batched = True

    def __init__(self, progress, every: int):
        self.progress, self.every = progress, every

    def step_complete(self, execution, k, t):
        self.progress.update(execution.algorithm.progress(k, t), t)

    def finished(self, execution, status):
        self.progress.close()


class SignalWatch(Observer):
    """SIGINT and SIGTERM turned into a flag read between steps (main thread only), so that an
    interrupt never lands inside an FMU's code; the run stops at the next step with
    ``interrupted`` (``terminated``) and nothing is blamed on an FMU."""

    batched = True

    def __init__(self, raise_interrupted):
        self.caught = None
        self.old = {}
        self._raise = raise_interrupted  # (signum, t) -> raises

    def install(self):
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self.old[sig] = signal.signal(sig, self._handler)
        return self

    def _handler(self, signum, frame):
        self.caught = signum

    def started(self, execution):
        self.install()

    def initialized(self, execution, t):
        if self.caught is not None:
            self._raise(self.caught, t)

    def step_complete(self, execution, k, t):
        if self.caught is not None:
            self._raise(self.caught, t)

    def finished(self, execution, status):
        for sig, handler in self.old.items():
            signal.signal(sig, handler)
        self.old.clear()


class TimeLimit(RuntimeError):
    """The stepping took longer than the run's time limit (a sweep's ``run_timeout``)."""

    def __init__(self, limit):
        super().__init__(f"the run took more than its time limit of {limit:g} s of wall time")


class TimeLimitWatch(Observer):
    """Stops the run (:class:`TimeLimit`) once the stepping took ``limit`` s of wall time,
    checked every 256 steps."""

    batched = True

    every = 256

    def __init__(self, limit: float):
        self.limit = limit

    def initialized(self, execution, t):
        self.t0 = _time.perf_counter()

    def step_complete(self, execution, k, t):
        if _time.perf_counter() - self.t0 > self.limit:
            raise TimeLimit(self.limit)


class RunRecord(Observer):
    """``run.json``: written as "running" when the run starts and with the final status at the
    end (see :meth:`tmr_cosim.master.Execution.record`)."""

    def started(self, execution):
        execution.write_record({"status": "running"}, 0.0, 0, 0)

    def finished(self, execution, status):
        execution.write_record(status, execution.wall_time, execution.recorder.rows_written,
                               execution.steps_done)
