"""The co-simulation master: steps the FMUs of a checked scenario on one clock.

Vocabulary (after libcosim): an :class:`Execution` holds the FMU instances of a
:class:`~tmr_cosim.scenario.Checked` scenario and steps them with an *algorithm*; a recorder
writes every ``record_every``-th communication point to CSV as it goes.

Algorithms
----------
``gauss-seidel`` (default)
    The blocks step in the scenario's dependency order (``Checked.order``): a topological order
    of the direct-feedthrough graph, ties broken by the order of the blocks in the file.  Every
    loop is broken at inputs that no output depends on directly (the plant's torques).  At each
    communication step k, over ``[t_k, t_k + h]``, for each block in that order: set its inputs
    from the latest outputs of its sources, ``fmi2DoStep``, read its outputs.  An input fed by a
    block earlier in the order therefore sees that block's value at ``t_{k+1}``; an input fed by
    a block later in the order (a loop-breaking input) sees the value at ``t_k``.  Inputs are
    held over the step.
``jacobi``
    All blocks take their inputs from the outputs at ``t_k``, then all step.  Every connection
    then sees the value at ``t_k``: along a chain of n direct-feedthrough blocks this adds a lag
    of up to n steps, which Gauss-Seidel does not have.

Initialization: after ``fmi2EnterInitializationMode`` the master reads every block's outputs
(from start values and parameters), then, in the same order, sets each block's inputs from its
sources and reads its outputs again (FMI 2.0 allows set-then-get in Initialization Mode), so the
first step starts from consistent values.  Time is ``t_k = t_0 + k h`` from an integer counter.

No output is read after an input is set without a ``fmi2DoStep`` in between (outside
Initialization Mode), as FMI 2.0 requires.

Stepping runs in the compiled kernel of :mod:`tmr_cosim.runtime` (``_tmr_stepper``: the same
copies and calls, one C call per communication step) where it can be built, else in the Python
loop below; both give the same bits (tested).  ``run.json`` says which ran.
"""
from __future__ import annotations

import math
import os
import signal
import sys
import threading
import time as _time
from dataclasses import dataclass, field
from pathlib import Path

from tmr_core.mathfn import first_non_finite

from . import runtime
from .fmu import FMUCache, FMUCallError, address, double_array, int_array
from .outdir import (CsvWriter, DiskFull, MemoryWriter, OutputError, RunFolder, write_json,
                     write_text)
from .scenario import Checked

#: what failed, as the stepping kernel numbers it
_KERNEL_CALLS = ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal", None,
                 "fmi2SetRealInputDerivatives")


class RunError(RuntimeError):
    """The run stopped early; ``partial`` is the results file with what was computed (``data``
    the rows themselves, for a run without an output folder)."""

    what = "the failure"

    def __init__(self, message, partial: Path | None = None, rows: int = 0):
        self.message, self.partial, self.rows = message, partial, rows
        self.data = None
        super().__init__(message)

    def __str__(self):
        if self.partial is None:
            return self.message
        return (f"{self.message}\nresults up to {self.what} ({self.rows} rows) are in "
                f"{self.partial}")


class Interrupted(RunError):
    """SIGINT or SIGTERM arrived; the run stopped between two steps."""

    def __init__(self, signum, t, partial, rows=0):
        name = signal.Signals(signum).name
        self.signum = signum
        self.status = "terminated" if signum == signal.SIGTERM else "interrupted"
        self.what = "the interruption"
        super().__init__(f"{self.status} by {name} at t = {t:.9g} s", partial, rows)

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


class _Signals:
    """SIGINT and SIGTERM turned into a flag that the stepping loop reads between steps, so
    that an interrupt never lands inside an FMU's code (main thread only)."""

    def __init__(self):
        self.caught = None
        self.old = {}

    def install(self):
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self.old[sig] = signal.signal(sig, self._handler)
        return self

    def _handler(self, signum, frame):
        self.caught = signum

    def check(self, t, execution):
        if self.caught is not None:
            raise Interrupted(self.caught, t, execution.results_path)

    def restore(self):
        for sig, handler in self.old.items():
            signal.signal(sig, handler)
        self.old.clear()


class TimeLimit(RuntimeError):
    """The stepping took longer than the run's time limit (a sweep's ``run_timeout``)."""

    def __init__(self, t, limit):
        self.t = t
        super().__init__(f"the run took more than its time limit of {limit:g} s of wall time")


class NonFiniteError(RuntimeError):
    """A block produced a non-finite value."""

    def __init__(self, block, port, t, value, step):
        self.block, self.port, self.time, self.value = block, port, t, value
        msg = (f"{block}.{port} = {value} after the step to t = {t:.9g} s; the run is stopped")
        if step > 2e-5:
            msg += (f". With the paper's gains a communication step of {step:g} s may be too "
                    f"large (docs/model.md: 1 ms is unstable); try --step-size {step / 10:g}")
        super().__init__(msg)


@dataclass
class RunResult:
    results: Path
    rows: int
    steps: int
    wall_time: float
    order: list
    algorithm: str
    out_dir: Path
    warnings: list = field(default_factory=list)
    #: wall time of the stepping loop alone (no instantiation, initialization or clean-up), s
    loop_time: float = 0.0
    #: ``{name: {"IAE", "ITAE", "last_above", "final"}}`` for the requested integrals (and
    #: ``{"max", "t_max", "final"}`` for the peaks)
    integrals: dict = field(default_factory=dict)
    #: the requested metrics, by name (see :mod:`tmr_cosim.metrics`)
    metrics: dict = field(default_factory=dict)
    #: the recorded rows, for a run without an output folder (else ``None``: see ``results``)
    data: object = None
    #: the run record (what run.json holds)
    meta: dict = field(default_factory=dict)

    def load(self):
        """The recorded rows as a numpy structured array."""
        if self.data is not None:
            return self.data
        from .results import read_results
        return read_results(self.results)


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


class _Plan:
    """Per-block buffers: inputs to set, outputs that other blocks read, outputs to record.

    After :meth:`allocate` and :meth:`wire` it also holds what the stepping loop calls: the raw
    (cffi) functions of the FMU, its component, and preallocated value-reference and value arrays
    (one ``fmi2SetReal`` and one ``fmi2GetReal`` per block per step, none where nothing is set
    or read).
    """

    def __init__(self, name, inst):
        self.name, self.inst = name, inst
        self.in_names: list = []
        self.in_src: list = []     # (source plan, index into its link buffer)
        self.link_names: list = []
        self.rec_names: list = []
        #: interpolated inputs: (input index, source plan, index into its links, extrapolate)
        self.ramp_spec: list = []
        self.keeps_snapshots = False  # some ramp reads this block's outputs at t_k, t_k-1

    def allocate(self):
        inst = self.inst
        self.in_buf = inst.real_buffers(self.in_names) if self.in_names else None
        self.link_buf = inst.real_buffers(self.link_names) if self.link_names else None
        self.rec_buf = inst.real_buffers(self.rec_names) if self.rec_names else None
        self.links = self.link_buf.view if self.link_buf else None
        self.in_vals = self.in_buf.view if self.in_buf else None
        self.comp = comp = inst.component
        self.set_real, self.get_real, self.do_step = inst._set_real, inst._get_real, inst._do_step
        # the arguments of the per-step fmi2SetReal / fmi2GetReal calls, ready to unpack
        self.n_in = self.in_buf.n if self.in_buf else 0
        self.n_link = self.link_buf.n if self.link_buf else 0
        self.set_args = ((comp, self.in_buf.vrs, self.n_in, self.in_buf.values)
                         if self.in_buf else None)
        self.get_args = ((comp, self.link_buf.vrs, self.n_link, self.link_buf.values)
                         if self.link_buf else None)
        self.set_derivs = inst._set_derivs
        self.snap = self.prev = self.snap_view = self.prev_view = None
        if self.keeps_snapshots:
            self.snap, self.snap_view = double_array(self.n_link)
            self.prev, self.prev_view = double_array(self.n_link)
        self.deriv_buf = self.orders = None
        if self.ramp_spec:
            self.deriv_buf = inst.real_buffers([self.in_names[i] for i, *_ in self.ramp_spec])
            self.orders = int_array([1] * len(self.ramp_spec))

    def wire(self):
        """After every plan has allocated: where each input's value comes from, as runs of
        consecutive inputs fed by consecutive outputs of one source (one slice copy each)."""
        runs = []
        for i, (p, j) in enumerate(self.in_src):
            if runs and runs[-1][5] is p and runs[-1][1] == i and runs[-1][4] == j:
                start, _, src, src_start, _, _ = runs[-1]
                runs[-1] = (start, i + 1, src, src_start, j + 1, p)
            else:
                runs.append((i, i + 1, p.links, j, j + 1, p))
        self.sources = runs

    def step_row(self) -> tuple:
        """What the stepping loop needs of this block, as one tuple to unpack per step:
        ``(plan, gather, fmi2SetReal, its arguments or None, fmi2DoStep, component,
        fmi2GetReal, its arguments or None, link values)``."""
        return (self, self.gather, self.set_real, self.set_args, self.do_step, self.comp,
                self.get_real, self.get_args, self.links)

    def gather(self):
        values = self.in_vals
        for a, b, src, c, d, _ in self.sources:
            values[a:b] = src[c:d]

    def snapshot(self):
        """At the start of a step: the outputs at t_k become ``snap``, the old ``snap`` (at
        t_k-1) ``prev``."""
        self.prev_view[:] = self.snap_view
        self.snap_view[:] = self.links

    def ramp(self, h, have_prev):
        """The interpolated inputs' values at t_k and their slopes, as the kernel computes
        them (see ``stepper.c``)."""
        values, derivs = self.in_vals, self.deriv_buf.view
        for r, (i, src, j, extrapolate) in enumerate(self.ramp_spec):
            snap = src.snap_view[j]
            values[i] = snap
            if not extrapolate:
                derivs[r] = (src.links[j] - snap) / h
            elif have_prev:
                derivs[r] = (snap - src.prev_view[j]) / h
            else:
                derivs[r] = 0.0

    def set_derivatives(self, t):
        d = self.deriv_buf
        rc = self.set_derivs(self.comp, d.vrs, d.n, self.orders, d.values)
        if rc > 1:
            self.inst.failed("fmi2SetRealInputDerivatives", t, rc)

    def kernel_row(self, index) -> tuple:
        """This block as the stepping kernel takes it (addresses into the buffers above);
        ``index``: the plans' positions, for the ramps' sources."""
        inb, link, d = self.in_buf, self.link_buf, self.deriv_buf
        copies = [(a, address(p.link_buf.values), c, b - a) for a, b, _, c, _, p in self.sources]
        ramps = [(i, index[src.name], j, extrapolate) for i, src, j, extrapolate in
                 self.ramp_spec]
        return (address(self.set_real), address(self.get_real), address(self.do_step),
                address(self.comp), address(inb.vrs) if inb else None,
                address(inb.values) if inb else None, self.n_in,
                address(link.vrs) if link else None, address(link.values) if link else None,
                self.n_link, copies,
                address(self.snap) if self.snap else None,
                address(self.prev) if self.prev else None,
                address(self.set_derivs) if d else None, address(d.vrs) if d else None,
                address(self.orders) if d else None, address(d.values) if d else None, ramps)

    def check_links(self, t, step):
        values = self.links
        if values is not None and not math.isfinite(sum(values)):
            # no non-finite value among finite ones: the sum overflowed
            port, value = first_non_finite(self.link_names, values) or ("outputs", float("inf"))
            raise NonFiniteError(self.name, port, t, value, step)


class _Integral:
    """Trapezoidal IAE/ITAE of ``a - b`` (or ``a``) over the communication grid."""

    def __init__(self, name, a, b):
        """``a``, ``b``: ``(plan, index into its link buffer)``; ``b`` may be ``None``."""
        self.name = name
        self.a_src, self.a_i = a[0].links, a[1]
        self.b_src, self.b_i = (b[0].links, b[1]) if b else (None, 0)
        self.iae = self.itae = 0.0
        self.prev = self.t_prev = 0.0
        self.last_above = None

    def value(self):
        e = self.a_src[self.a_i]
        if self.b_src is not None:
            e -= self.b_src[self.b_i]
        return abs(e)

    def start(self, t, threshold):
        self.t_prev, self.prev = t, self.value()
        if self.prev >= threshold:
            self.last_above = t

    def add(self, t, threshold):
        e = self.value()
        dt = t - self.t_prev
        self.iae += 0.5 * dt * (self.prev + e)
        self.itae += 0.5 * dt * (self.t_prev * self.prev + t * e)
        if e >= threshold:
            self.last_above = t
        self.t_prev, self.prev = t, e


class _Peak:
    """The largest and the final value of ``|a|`` or ``hypot(a - b, c - d)`` over the
    communication grid (every step, as the integrals)."""

    def __init__(self, name, kind, terms):
        self.name, self.kind = name, kind
        self.terms = [(p.links, i) for p, i in terms]
        self.max = self.final = 0.0
        self.t_max = None

    def value(self):
        v = [src[i] for src, i in self.terms]
        if self.kind == "hypot":
            return math.hypot(v[0] - v[1], v[2] - v[3])
        return abs(v[0])

    def start(self, t):
        self.max = self.final = self.value()
        self.t_max = t

    def add(self, t):
        v = self.final = self.value()
        if v > self.max:
            self.max, self.t_max = v, t


class Execution:
    """One run of a checked scenario; use :meth:`run` once."""

    def __init__(self, checked: Checked, out_dir, cache: FMUCache | None = None,
                 quiet: bool = False, echo_log: bool = False, integrals=None,
                 threshold: float = 1e-5, provenance: dict | None = None,
                 overwrite: bool = False, peaks=None, metrics=None,
                 time_limit: float | None = None):
        """``integrals``: ``{name: ("block.port", "block.port" or None)}``: for each, the error
        ``e = a - b`` (or ``a``) is integrated at every communication step, by the trapezoidal
        rule on the exact time grid, into ``IAE = int |e| dt`` and ``ITAE = int t |e| dt``; the
        last time ``|e| >= threshold`` is kept too (see :attr:`RunResult.integrals`)."""
        self.checked = checked
        self.integral_spec = dict(integrals or {})
        #: ``{name: ("abs", ["block.port"]) or ("hypot", [a, b, c, d])}``: the largest and
        #: final values at every communication step (see :class:`_Peak`)
        self.peak_spec = dict(peaks or {})
        #: names of tmr_cosim.metrics.METRICS to compute (their integrals and peaks are added)
        self.metric_names = list(metrics or [])
        if self.metric_names:
            from .metrics import specs

            extra_integrals, extra_peaks = specs(self.metric_names)
            self.integral_spec = {**extra_integrals, **self.integral_spec}
            self.peak_spec = {**extra_peaks, **self.peak_spec}
        self.threshold = threshold
        #: ``None``: a run that writes no files (its rows are kept in memory: ``RunResult.data``)
        self.out_dir = Path(out_dir) if out_dir is not None else None
        self.results_path = self.out_dir / "results.csv" if self.out_dir else None
        #: the run record (what run.json holds), also without an output folder
        self.meta = {}
        self.cache = cache or FMUCache()
        self._own_cache = cache is None
        self.quiet = quiet
        self.echo_log = echo_log
        self.instances = {}
        self.loop_time = 0.0
        #: what run.json records of where the run came from (the CLI adds the command line
        #: and the overrides); the date, versions and FMUs are added here
        self.provenance = dict(provenance or {})
        #: replace an earlier run's results in ``out_dir`` (``--force``); else refuse
        self.overwrite = overwrite
        #: seconds of wall time the stepping may take (a sweep's run_timeout); None: no limit
        self.time_limit = time_limit

    # --------------------------------------------------------------- setup
    def _instantiate(self):
        sc = self.checked.scenario
        exp = sc.experiment
        for name in self.checked.order:
            inst = self.cache.instantiate(name, self.checked.paths[name], self.echo_log)
            self.instances[name] = inst
            inst.setup(exp.start, exp.stop)
            inst.set_parameters(sc.block(name).parameters)

        plans = {n: _Plan(n, self.instances[n]) for n in self.checked.order}
        for c in sc.connections:
            src = plans[c.src]
            if c.src_port not in src.link_names:
                src.link_names.append(c.src_port)
        terms = {}
        watched = [item for pair in self.integral_spec.values() for item in pair] + \
            [item for _, items in self.peak_spec.values() for item in items]
        for item in watched:  # integrated and watched values are read every step
            if item is None:
                continue
            block, _, port = item.partition(".")
            if block not in plans or port not in self.checked.interfaces[block].variables:
                raise ValueError(f"no variable {item} to integrate or watch")
            if port not in plans[block].link_names:
                plans[block].link_names.append(port)
            terms[item] = (plans[block], plans[block].link_names.index(port))
        kinds = coupling(self.checked)
        for c in sc.connections:
            dst, src = plans[c.dst], plans[c.src]
            dst.in_names.append(c.dst_port)
            dst.in_src.append((src, src.link_names.index(c.src_port)))
            if kinds[c] != HELD:
                dst.ramp_spec.append((len(dst.in_names) - 1, src,
                                      src.link_names.index(c.src_port),
                                      kinds[c] == EXTRAPOLATED))
                src.keeps_snapshots = True
        self.columns = []
        for item in self.checked.record:
            block, _, port = item.partition(".")
            plans[block].rec_names.append(port)
        for n in self.checked.order:  # columns grouped by block, in stepping order
            self.columns += [f"{n}.{p}" for p in plans[n].rec_names]
        for p in plans.values():
            p.allocate()
        for p in plans.values():
            p.wire()
        self._integrals = [_Integral(name, *(terms.get(i) if i else None for i in pair))
                           for name, pair in self.integral_spec.items()]
        self._peaks = [_Peak(name, kind, [terms[i] for i in items])
                       for name, (kind, items) in self.peak_spec.items()]
        self.plans = [plans[n] for n in self.checked.order]

    def _initialize(self):
        for p in self.plans:
            p.inst.enter_initialization()
        for p in self.plans:            # outputs from start values and parameters
            if p.link_buf:
                p.inst.get(p.link_buf)
        for p in self.plans:            # then propagate in dependency order
            if p.n_in:
                p.gather()
                p.inst.set(p.in_buf)
            if p.link_buf:
                p.inst.get(p.link_buf)
        for p in self.plans:
            p.inst.exit_initialization()
        for p in self.plans:
            if p.link_buf:
                p.inst.get(p.link_buf)
                p.check_links(self.checked.scenario.experiment.start, 0.0)

    # ----------------------------------------------------------------- run
    def run(self) -> RunResult:
        """Run once: claims the output folder (see :class:`~tmr_cosim.outdir.RunFolder`),
        writes ``scenario.toml``, ``run.json`` (status "running" before the first step, the
        final status at the end, each written atomically) and ``results.csv`` (whole rows as
        the run goes).  SIGINT and SIGTERM are noticed between steps: the run ends there with
        status "interrupted" or "terminated", and nothing is blamed on an FMU."""
        if self.out_dir is None:
            return self._run()
        folder = RunFolder(self.out_dir, force=self.overwrite).claim()
        try:
            return self._run()
        finally:
            folder.release()

    def _run(self) -> RunResult:
        sc = self.checked.scenario
        exp = sc.experiment
        if self.out_dir is not None:
            write_text(self.out_dir / "scenario.toml", sc.to_toml())
        results = self.results_path
        n, every, h, t0 = exp.n_steps, exp.record_every, exp.step, exp.start
        rows = 0
        k = 0
        wall0 = _time.perf_counter()
        progress = Progress(n, not self.quiet)
        status = {"status": "running"}
        self._write_meta(status, 0.0, 0, 0)
        signals = _Signals().install()
        csv = None
        try:
            try:
                csv = CsvWriter(results) if results is not None else MemoryWriter()
                self._instantiate()
                csv.header(["time"] + self.columns)
                self._initialize()
                rows += self._record(csv, t0)
                integrals, threshold = self._integrals, self.threshold
                for acc in integrals:
                    acc.start(t0, threshold)
                peaks = self._peaks
                for acc in peaks:
                    acc.start(t0)
                signals.check(t0, self)
                loop0 = _time.perf_counter()
                jacobi = exp.algorithm == "jacobi"
                plans = self.plans
                kernel = self._kernel(jacobi)
                steps = [p.step_row() for p in plans] if kernel is None else []
                snapshots = [p for p in plans if p.keeps_snapshots]
                isfinite = math.isfinite
                limit = self.time_limit
                for k in range(n):
                    t = t0 + k * h
                    if kernel is not None:
                        failed = kernel(t, h)
                        if failed is not None:
                            self._kernel_failed(failed, t, t0 + (k + 1) * h, h)
                    else:
                        for p in snapshots:  # outputs at t_k and t_k-1, for the ramps
                            p.snapshot()
                        if jacobi:  # every block reads the outputs at t_k
                            for p in plans:
                                if p.n_in:
                                    p.gather()
                        for (p, gather, set_real, set_args, do_step, comp, get_real,
                             get_args, links) in steps:
                            if set_args:
                                if not jacobi:  # the latest outputs, some already at t_k+1
                                    gather()
                                if p.ramp_spec:
                                    p.ramp(h, k > 0)
                                rc = set_real(*set_args)
                                if rc > 1:
                                    p.inst.failed("fmi2SetReal", t, rc)
                                if p.ramp_spec:
                                    p.set_derivatives(t)
                            rc = do_step(comp, t, h, 1)
                            if rc > 1:
                                p.inst.failed("fmi2DoStep", t, rc)
                            if get_args:
                                rc = get_real(*get_args)
                                if rc > 1:
                                    p.inst.failed("fmi2GetReal", t, rc)
                                if not isfinite(sum(links)):
                                    p.check_links(t0 + (k + 1) * h, h)
                    if integrals or peaks:
                        t_now = t0 + (k + 1) * h
                        for acc in integrals:
                            acc.add(t_now, threshold)
                        for acc in peaks:
                            acc.add(t_now)
                    if (k + 1) % every == 0 or k + 1 == n:
                        t_next = t0 + (k + 1) * h
                        for p in plans:
                            p.inst.time = t_next
                        rows += self._record(csv, t_next)
                        progress.update(k + 1, t_next)
                    if signals.caught is not None:
                        signals.check(t0 + (k + 1) * h, self)
                    if limit is not None and not k & 255 and \
                            _time.perf_counter() - loop0 > limit:
                        raise TimeLimit(t0 + (k + 1) * h, limit)
                k = n
                self.loop_time = _time.perf_counter() - loop0
                csv.flush()
            except (FMUCallError, NonFiniteError) as exc:
                status = {"status": "failed", "error": str(exc), "step": k}
                kept = self._keep(csv)
                error = RunError(f"run stopped at t = {t0 + k * h:.9g} s: {exc}", results, kept)
                if isinstance(csv, MemoryWriter):
                    error.data = csv.array()  # what was recorded up to the failure
                raise error from exc
            except TimeLimit as exc:
                status = {"status": "failed", "error": str(exc), "step": k}
                kept = self._keep(csv)
                raise RunError(f"run stopped at t = {exc.t:.9g} s: {exc}", results, kept) \
                    from None
            except DiskFull as exc:
                status = {"status": "failed", "error": exc.message, "step": k}
                raise RunError(f"run stopped at t = {t0 + k * h:.9g} s: {exc.message}") \
                    from None
            except Interrupted as exc:
                exc.rows = self._keep(csv)  # first: the message says how many rows are kept
                status = {"status": exc.status, "error": str(exc), "step": k}
                raise
            except BaseException as exc:  # a bug (or Ctrl-C outside the run's own handler)
                status = {"status": "interrupted" if isinstance(exc, KeyboardInterrupt)
                          else "failed", "error": f"{type(exc).__name__}: {exc}", "step": k}
                self._keep(csv)
                raise
            finally:
                if csv is not None:
                    try:
                        csv.close()
                    except OSError:
                        pass  # reported above; the file ends on its last whole row
            status = {"status": "done"}
        finally:
            signals.restore()
            progress.close()
            wall = _time.perf_counter() - wall0
            self._write_meta(status, wall, csv.rows if csv else rows, k)
            self._free()
        return RunResult(results, rows, n, wall, list(self.checked.order), exp.algorithm,
                         self.out_dir, [str(w) for w in self.checked.warnings], self.loop_time,
                         self._integral_values(),
                         self.metric_values() if self.metric_names else {},
                         csv.array() if isinstance(csv, MemoryWriter) else None, self.meta)

    @staticmethod
    def _keep(csv) -> int:
        """Write what is pending of the results (after a failure); the rows on disk."""
        if csv is None:
            return 0
        try:
            csv.flush()
        except OSError:
            pass
        return csv.rows

    def _kernel(self, jacobi):
        """``Kernel.step`` of the compiled stepping kernel for this run, or ``None``."""
        module = runtime.stepper()
        self.stepper = "C kernel" if module else f"Python loop ({runtime.stepper_reason()})"
        if module is None:
            return None
        index = {p.name: i for i, p in enumerate(self.plans)}
        self._kernel_obj = module.Kernel([p.kernel_row(index) for p in self.plans], jacobi)
        return self._kernel_obj.step

    def _kernel_failed(self, failed, t, t_next, h):
        block, what, status = failed
        p = self.plans[block]
        if what == 3:
            p.check_links(t_next, h)  # raises NonFiniteError naming the port
            raise NonFiniteError(p.name, "outputs", t_next, float("inf"), h)
        p.inst.failed(_KERNEL_CALLS[what], t, status)

    def _record(self, csv, t) -> int:
        row = [t]
        step = self.checked.scenario.experiment.step
        for p in self.plans:
            if p.rec_buf:
                values = p.inst.get(p.rec_buf)
                if not math.isfinite(sum(values)):
                    bad = first_non_finite(p.rec_names, values)
                    if bad:
                        port, value = bad
                        raise NonFiniteError(p.name, port, t, value, step)
                row += values
        csv.row(t, row)
        return 1

    def metric_values(self) -> dict:
        """The requested metrics (:mod:`tmr_cosim.metrics`) of the finished run."""
        from .metrics import values

        exp = self.checked.scenario.experiment
        return values(self.metric_names, self._integral_values(), exp.step, exp.stop)

    def _integral_values(self) -> dict:
        values = {a.name: {"IAE": a.iae, "ITAE": a.itae, "last_above": a.last_above,
                           "final": a.prev} for a in getattr(self, "_integrals", [])}
        values.update({p.name: {"max": p.max, "t_max": p.t_max, "final": p.final}
                       for p in getattr(self, "_peaks", [])})
        return values

    def _provenance(self) -> dict:
        import datetime
        import hashlib
        import platform

        from . import __version__

        fmus = {}
        for name in self.checked.order:
            iface = self.checked.interfaces[name]
            path = Path(self.checked.paths[name])
            try:
                digest = hashlib.sha256(path.read_bytes()).hexdigest()
            except OSError:
                digest = None
            fmus[name] = {"model": iface.model_name, "path": str(path.resolve()),
                          "guid": iface.guid, "sha256": digest,
                          "runtime": iface.runtime or None}
        return dict(self.provenance,
                    date=datetime.datetime.now(datetime.timezone.utc).isoformat(
                        timespec="seconds"),
                    tmr_cosim=__version__, python=platform.python_version(),
                    machine=f"{platform.system()} {platform.machine()}", fmus=fmus)

    def _write_meta(self, status, wall, rows, steps):
        import socket

        meta = dict(status, scenario=self.checked.scenario.name,
                    pid=os.getpid(), host=socket.gethostname(),
                    algorithm=self.checked.scenario.experiment.algorithm,
                    input_interpolation=self.checked.scenario.experiment.input_interpolation,
                    order=list(self.checked.order), steps_done=steps, rows=rows,
                    wall_time_s=round(wall, 3), stepper=getattr(self, "stepper", None))
        if self.integral_spec or self.peak_spec:
            meta["integrals"] = self._integral_values()
            meta["threshold"] = self.threshold
        if self.metric_names and status.get("status") == "done":
            meta["metrics"] = self.metric_values()
        meta["provenance"] = self._provenance()
        self.meta = meta
        if self.out_dir is None:
            return
        try:
            write_json(self.out_dir / "run.json", meta)
        except OSError as exc:
            self.meta_error = (f"{self.out_dir / 'run.json'} could not be written: "
                               f"{exc.strerror or exc}")
            if status.get("status") == "done":  # else the run's own error is what matters
                raise OutputError(self.meta_error + " (the results are in "
                                  f"{self.results_path})") from None

    def _free(self):
        self._kernel_obj = None  # its pointers die with the instances
        for inst in self.instances.values():
            inst.terminate()
            inst.free()
        self.instances.clear()
        if self._own_cache:
            self.cache.cleanup()


HELD, INTERPOLATED, EXTRAPOLATED = "held", "interpolated", "extrapolated"


def coupling(checked: Checked) -> dict:
    """How each connection's input moves over a step: ``{connection: kind}``.

    ``held``: set once per step to the source's latest value (``input_interpolation = "none"``,
    or an FMU that does not declare ``canInterpolateInputs``).  With ``"linear"``, into an FMU
    that does: ``interpolated`` where the source steps earlier in the Gauss-Seidel order (the
    input follows the line from the source's value at t_k to its value at t_k+1),
    ``extrapolated`` where it steps later, or under Jacobi (the line through t_k-1 and t_k).

    The FMI calls, before the block's ``fmi2DoStep(t_k, h)``: ``fmi2SetReal`` gives the input
    its value at t_k (the source's output at t_k), and ``fmi2SetRealInputDerivatives`` (order
    1) the slope of that line: ``(y(t_k+1) - y(t_k)) / h`` interpolated, ``(y(t_k) -
    y(t_k-1)) / h`` extrapolated (0 in the first step, where there is no t_k-1).  FMI 2.0 sets
    inputs and their derivatives "with respect to the beginning of a communication time step".
    """
    sc = checked.scenario
    exp = sc.experiment
    pos = {n: i for i, n in enumerate(checked.order)}
    kinds = {}
    for c in sc.connections:
        if exp.input_interpolation != "linear" or \
                not checked.interfaces[c.dst].can_interpolate_inputs:
            kinds[c] = HELD
        elif exp.algorithm == "jacobi" or pos[c.src] >= pos[c.dst]:
            kinds[c] = EXTRAPOLATED
        else:
            kinds[c] = INTERPOLATED
    return kinds


def describe_order(checked: Checked) -> str:
    """What ``validate`` prints: the stepping order and how each input moves over a step."""
    sc = checked.scenario
    exp = sc.experiment
    pos = {n: i for i, n in enumerate(checked.order)}
    kinds = coupling(checked)
    lines = [f"algorithm: {exp.algorithm}; input interpolation: {exp.input_interpolation}",
             "stepping order: " + " -> ".join(checked.order),
             "over the step from t_k to t_k+1, each input:"]
    rows = []
    for name in checked.order:
        iface = checked.interfaces[name]
        ft = iface.feedthrough_inputs
        ins = [c for c in sc.connections if c.dst == name]
        if not ins:
            continue
        rows.append((f"  {name} ({iface.model_name}):",))
        for c in ins:
            kind = kinds[c]
            if kind == INTERPOLATED:
                when = "interpolated from its values at t_k and t_k+1"
            elif kind == EXTRAPOLATED:
                when = "extrapolated from its values at t_k-1 and t_k"
            elif exp.algorithm == "jacobi" or pos[c.src] >= pos[name]:
                when = "held at its value at t_k"
            else:
                when = "held at its value at t_k+1 (the source stepped first)"
            feed = "direct feedthrough" if c.dst_port in ft else "no direct feedthrough"
            rows.append((f"    {c.dst_port}", f"<- {c.src}.{c.src_port}", when, feed))
    widths = [max((len(r[i]) for r in rows if len(r) > 1), default=0) for i in range(3)]
    for r in rows:
        if len(r) == 1:
            lines.append(r[0])
        else:
            lines.append(f"{r[0]:<{widths[0]}} {r[1]:<{widths[1]}}  {r[2]:<{widths[2]}}  {r[3]}")
    return "\n".join(lines)
