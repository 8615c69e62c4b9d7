"""The co-simulation master: steps the FMUs of a checked scenario on one clock.

Vocabulary (after libcosim): an :class:`Execution` owns a run's life cycle (the output folder,
instantiating and freeing the FMUs, the step counter and the loop, the run's status); an
*algorithm* (:mod:`tmr_cosim.algorithm`: Gauss-Seidel, Jacobi, step control) owns the coupling
and the step plan and advances every block by one communication step; *observers*
(:mod:`tmr_cosim.observers`) do everything else (the results, the metrics, the progress line,
the signals, the time limit, run.json), told when the run is initialized, after steps and at
the end.  The step, whole::

    k, t = 0, start
    while not algorithm.finished(k, t):
        t = algorithm.do_step(k, t)
        k += 1
        for every, observer in observers:   # after every `every`-th step and the last
            observer.step_complete(execution, k, t)

Initialization: after ``fmi2EnterInitializationMode`` the algorithm reads every block's
outputs (from start values and parameters), then, in stepping order, sets each block's inputs
from its sources and reads its outputs again (FMI 2.0 allows set-then-get in Initialization
Mode), so the first step starts from consistent values.  No output is read after an input is
set without a ``fmi2DoStep`` in between (outside Initialization Mode), as FMI 2.0 requires.

Stepping runs in the compiled kernel of :mod:`tmr_cosim.runtime` (``_tmr_stepper``: the same
copies and calls) where it can be built, else in :func:`tmr_cosim.plan.python_step`; both read
one plan record and give the same bits (tested).  ``run.json`` says which ran.  On a fixed grid
the kernel takes the steps up to the next recorded row (or the stop, or
:data:`CHUNK_SECONDS` of wall time) in one call (:meth:`Execution._run_in_chunks`), adding the
metrics after each step itself; the observers that look only at the clock or a flag (the
signals, the progress line, the time limit) are told between those runs.
"""
from __future__ import annotations

import os
import signal
import time as _time
from dataclasses import dataclass, field
from pathlib import Path

from .algorithm import (EXTRAPOLATED, HELD, HELD_NEXT, INTERPOLATED, Algorithm,  # noqa: F401
                        FixedStep, asked_inputs, coupling, coupling_record, describe_order)
from .fmu import FMUCache, FMUCallError
from .fmu.model_exchange import solver_settings
from .fmu.ode_group import ODEGroup, ODESettings
from .progress import Progress  # noqa: F401 (the progress line, for the runs and sweeps)
from .observers import (Metrics, Observer, ProgressLine, Recorder, RunRecord, SignalWatch,
                        TimeLimit, TimeLimitWatch)
from .outdir import OutputError, RunFolder, write_json, write_text
from .writers import DiskFull
from .plan import NonFiniteError, Terminated, intermediate_update_address, swap_hint
from .scenario import Checked
from .step_control import StepControl
from .watchdog import Watchdog

#: the longest the C kernel steps before the master looks at signals, the time limit and the
#: progress line (tmr_cosim.algorithm.FixedStep.run_to)
CHUNK_SECONDS = 0.2

__all__ = ["Execution", "RunError", "Interrupted", "NonFiniteError", "TimeLimit", "RunResult",
           "Progress", "coupling", "describe_order"]


def for_scenario(checked) -> Algorithm:
    """The algorithm a scenario asks for: the step control where it gives a tolerance, else
    the fixed grid."""
    if checked.scenario.experiment.step_control:
        return StepControl(checked)
    return FixedStep(checked)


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


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM: the run stopped between two steps; no ``Exception``, as Ctrl-C is
    none (``except Exception`` lets it through); ``partial``, ``rows``, ``data``: RunError's."""

    what, __str__ = "the interruption", RunError.__str__

    def __init__(self, signum, t, partial, rows=0, when=None):
        self.signum, self.partial, self.rows, self.data = signum, partial, rows, None
        self.status = "terminated" if signum == signal.SIGTERM else "interrupted"
        self.message = (f"{self.status} by {signal.Signals(signum).name} "
                        f"{when or f'at t = {t:.9g} s'}")
        super().__init__(self.message)

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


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
    #: where an FMU ended the simulation: the :class:`~tmr_cosim.plan.Terminated` (block,
    #: time); else None
    terminated: object = None

    def load(self):
        """The recorded rows as a numpy structured array."""
        if self.data is not None:
            return self.data
        from .results import read_results
        return read_results(self.results)


class Execution:
    """One run of a checked scenario; use :meth:`run` once (the module docstring)."""

    def __init__(self, checked: Checked, out_dir, cache: FMUCache | None = None,
                 quiet: bool = False, echo_log: bool = False, integrals=None,
                 threshold: float = 1e-5, provenance: dict | None = None,
                 overwrite: bool = False, peaks=None, metrics=None,
                 time_limit: float | None = None):
        """``integrals``: ``{name: ("block.port", "block.port" or None)}``: for each, the error
        ``e = a - b`` (or ``a``) is integrated at every communication step, by the trapezoidal
        rule on the exact time grid, into ``IAE = int |e| dt`` and ``ITAE = int t |e| dt``; the
        last time ``|e| >= threshold`` is kept too (see :attr:`RunResult.integrals`).
        ``peaks``: ``{name: ("abs", ["block.port"]) or ("hypot", [a, b, c, d])}``: the largest
        and final values at every step.  ``metrics``: names of
        :data:`tmr_cosim.metrics.METRICS` (their integrals and peaks are added)."""
        self.checked = checked
        integral_spec, peak_spec = dict(integrals or {}), dict(peaks or {})
        self.metric_names = list(metrics or [])
        if self.metric_names:
            from .metrics import specs

            extra_integrals, extra_peaks = specs(self.metric_names)
            integral_spec = {**extra_integrals, **integral_spec}
            peak_spec = {**extra_peaks, **peak_spec}
        self.integral_spec, self.peak_spec = integral_spec, peak_spec
        self.threshold = threshold
        #: ``None``: a run that writes no files (its rows are kept in memory: ``RunResult.data``)
        self.out_dir = Path(out_dir) if out_dir is not None else None
        self.results_path = self.out_dir / "results.csv" if self.out_dir else None
        self.cache = cache or FMUCache()
        self._own_cache = cache is None
        self.quiet = quiet
        self.echo_log = echo_log
        #: what run.json records of where the run came from (the CLI adds the command line
        #: and the overrides); the date, versions and FMUs are added here
        self.provenance = dict(provenance or {})
        #: replace an earlier run's results in ``out_dir`` (``--force``); else refuse
        self.overwrite = overwrite
        #: seconds of wall time the stepping may take (a sweep's run_timeout); None: no limit
        self.time_limit = time_limit
        #: the watchdog's message goes here, not to stderr, before it ends the process (sweeps)
        self.last_words = None
        #: the algorithm stepping the run (see tmr_cosim.algorithm)
        self.algorithm = for_scenario(checked)
        #: the FMU instances by block name while the run lasts; the one ODE (fmu.ode_group)
        self.instances, self.ode = {}, None
        #: the recorded columns (``block.port``), known once the plan is laid out
        self.columns: list = []
        #: the run record (what run.json holds), also without an output folder
        self.meta = {}
        #: why run.json could not be written, if it could not
        self.meta_error = None
        #: wall times of the whole run and of the stepping loop alone, s
        self.wall_time = self.loop_time = 0.0
        #: result rows kept and steps done, as the run ended
        self.rows_kept = self.steps_done = 0
        self.metrics = Metrics(integral_spec, peak_spec, threshold)
        self._extra_observers: list = []
        self._writer = None
        #: the step and time the run came to
        self.k, self.t = 0, checked.scenario.experiment.start
        #: where an FMU ended the simulation (a Terminated), else None
        self.terminated = None

    def add_observer(self, observer: Observer) -> None:
        """Another observer of the run (after the built-in ones; see tmr_cosim.observers)."""
        self._extra_observers.append(observer)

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

    def _observers(self, writer) -> list:
        exp = self.checked.scenario.experiment
        every = self.algorithm.record_every
        self.recorder = Recorder(writer, every)  # writer: the results' path
        obs = [RunRecord()]
        if self.integral_spec or self.peak_spec:
            obs.append(self.metrics)
        self.signals = SignalWatch(self._interrupted)
        obs += [self.recorder, ProgressLine(Progress(exp.n_steps, not self.quiet), every),
                self.signals]
        if self.time_limit is not None:
            obs.append(TimeLimitWatch(self.time_limit))
        # last, so that its finished() comes first: a run that ends itself is not ended again
        return obs + self._extra_observers + [Watchdog(self.time_limit, self.last_words)]

    def _interrupted(self, signum, t):
        raise Interrupted(signum, t, self.results_path)

    def _signal_while_starting(self):
        """A signal while the run starts (seconds, on a busy machine) ends it between FMUs."""
        if getattr(self, "signals", None) is not None and self.signals.caught is not None:
            raise Interrupted(self.signals.caught, self.t, self.results_path,
                              when="while the run started, before the first step")

    def _run(self) -> RunResult:
        sc = self.checked.scenario
        if self.out_dir is not None:
            write_text(self.out_dir / "scenario.toml", sc.to_toml())
        self.k, self.t = 0, sc.experiment.start
        wall0 = _time.perf_counter()
        observers = []
        status = {"status": "running"}
        try:
            try:
                observers = self._observers(self.results_path)
                self._start(observers)
                self._loop(observers)
                self.phase = "finishing"
                status = {"status": "done"}
            except Terminated as exc:
                status = self._ended(exc)
            except (FMUCallError, NonFiniteError, TimeLimit) as exc:
                status = {"status": "failed", "error": str(exc), "step": self.k}
                kept = self.recorder.keep()
                error = RunError(f"run stopped at t = {self.t:.9g} s: {exc}{swap_hint(exc, sc)}",
                                 self.results_path, kept)
                error.data = self.recorder.data()  # in memory: what was recorded so far
                raise error from exc
            except DiskFull as exc:
                status = {"status": "failed", "error": exc.message, "step": self.k}
                raise RunError(f"run stopped at t = {self.t:.9g} s: {exc.message}") from None
            except Interrupted as exc:
                exc.rows = self.recorder.keep()  # first: the message says how many rows
                status = {"status": exc.status, "error": str(exc), "step": self.k}
                raise
            except BaseException as exc:  # a bug (or Ctrl-C outside the run's own handler)
                status = {"status": "interrupted" if isinstance(exc, KeyboardInterrupt)
                          else "failed", "error": f"{type(exc).__name__}: {exc}",
                          "step": self.k}
                if observers:
                    self.recorder.keep()
                raise
        finally:
            self._finish(observers, status, wall0)
        return self._result()

    def _start(self, observers):
        """The observers started, the FMUs instantiated and initialized, the plan laid out."""
        self.phase = "starting"  # then "stepping" and "finishing" (what the watchdog says)
        for obs in observers:
            obs.started(self)
        self._instantiate()
        alg = self.algorithm
        alg.setup(self.instances, self.metrics.watched())
        self.columns = alg.columns
        self._signal_while_starting()
        alg.initialize()
        for obs in observers:
            obs.initialized(self, self.t)
        self.phase = "stepping"

    def _loop(self, observers):
        """The steps (the module docstring); ``self.k`` and ``self.t`` say how far it came."""
        due = [(o.every, o) for o in observers
               if type(o).step_complete is not Observer.step_complete]
        loop0 = _time.perf_counter()
        if self.algorithm.runs and all(o.batched or o.in_kernel or o.every > 1
                                       for _, o in due):
            try:
                self._run_in_chunks([(e, o) for e, o in due if not o.in_kernel])
            finally:
                self.loop_time = _time.perf_counter() - loop0
            self.recorder.writer.flush()
            return
        finished, do_step = self.algorithm.finished, self.algorithm.do_step
        k, t = self.k, self.t
        try:
            last = finished(k, t)
            while not last:
                t = do_step(k, t)
                k += 1
                last = finished(k, t)
                for every, obs in due:
                    if every == 1 or last or not k % every:
                        obs.step_complete(self, k, t)
        finally:
            self.k, self.t = k, t
            self.loop_time = _time.perf_counter() - loop0
        self.recorder.writer.flush()

    def _ended(self, exc: Terminated) -> dict:
        """An FMU ended the simulation at ``exc.time``: a last row then (the values as the
        blocks hold them: those after it in the stepping order did not step), the run's end."""
        self.t = exc.time
        try:
            if self.recorder.last_t is None or exc.time > self.recorder.last_t:
                for p in self.algorithm.blocks:
                    p.inst.time = exc.time
                self._record(self.recorder.writer, exc.time)
        except (FMUCallError, NonFiniteError):
            pass  # the FMU refuses to be read now: the rows up to the last step stand
        self.recorder.keep()
        self.terminated = exc
        return {"status": "ended", "by": exc.block, "t": exc.time, "how": exc.how,
                "message": str(exc), "step": self.k}

    def _finish(self, observers, status, wall0):
        self.wall_time = _time.perf_counter() - wall0
        self.steps_done = self.k
        try:
            for obs in reversed(observers):  # the record last, with the final rows
                obs.finished(self, status)
        finally:
            self.rows_kept = self.recorder.rows_written if observers else 0
            self._free()

    def _result(self) -> RunResult:
        exp = self.checked.scenario.experiment
        return RunResult(self.results_path, self.recorder.rows, exp.n_steps, self.wall_time,
                         list(self.checked.order), exp.algorithm, self.out_dir,
                         [str(w) for w in self.checked.warnings], self.loop_time,
                         self.metrics.values(),
                         self.metric_values() if self.metric_names else {},
                         self.recorder.data(), self.meta, self.terminated)

    # --------------------------------------------------------- life cycle
    def _instantiate(self):
        sc = self.checked.scenario
        exp = sc.experiment
        settings = ODESettings.of(exp)
        self.ode = ODEGroup(settings, exp.stop) if settings else None
        for name in self.checked.order:
            iface = self.checked.interfaces[name]
            asked = asked_inputs(self.checked, name) if iface.fmi3 else []
            solver = self.ode if self.ode is not None and iface.kind == "me" else \
                solver_settings(sc.block(name))
            inst = self.cache.instantiate(name, self.checked.paths[name], self.echo_log, iface,
                                          asked, intermediate_update_address() if asked else None,
                                          solver)
            self.instances[name] = inst
            inst.setup(exp.start, exp.stop)
            inst.set_parameters(sc.block(name).parameters)
            self._signal_while_starting()
        if self.ode is not None:
            self.ode.wire(sc.connections)

    def _free(self):
        self.algorithm.release()  # its pointers die with the instances
        for inst in self.instances.values():
            inst.terminate()
            inst.free()
        self.instances.clear()
        if self._own_cache:
            self.cache.cleanup()

    def _run_in_chunks(self, due):
        """The steps in the C kernel, in runs up to the next step an observer is due at (the
        recorder's rows, the end), or :data:`CHUNK_SECONDS` of wall time; the observers that
        take no fixed step (``batched``: the signals, the progress line, the time limit) are
        told at the end of every run."""
        alg = self.algorithm
        strides = [every for every, obs in due if not obs.batched]
        k, t = self.k, self.t
        try:
            while not alg.finished(k, t):
                k_end = min([alg.n] + [(k // every + 1) * every for every in strides])
                k, t, failed = alg.run_to(k, t, k_end, CHUNK_SECONDS)
                if failed is not None:
                    alg.raise_failure(failed, t, alg.t0 + (k + 1) * alg.h, alg.h)
                last = alg.finished(k, t)
                for every, obs in due:
                    if obs.batched or last or not k % every:
                        obs.step_complete(self, k, t)
        finally:
            self.k, self.t = k, t

    # ------------------------------------------------------------ results
    def _record(self, writer, t) -> int:
        """The recording of one row (the Recorder's, through this hook)."""
        return self.recorder.record(writer, t)

    def metric_values(self) -> dict:
        """The requested metrics (:mod:`tmr_cosim.metrics`) of the finished run."""
        from .metrics import values

        exp = self.checked.scenario.experiment
        return values(self.metric_names, self.metrics.values(), exp.step, exp.stop)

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

    def write_record(self, status, wall, rows, steps):
        """``run.json`` (and :attr:`meta`): the status, the run's shape and its provenance.
        A record that cannot be written at the end of a finished run is an
        :class:`~tmr_cosim.outdir.OutputError`; after a failure the failure is what the user
        sees, and :attr:`meta_error` says why the record is missing."""
        import socket

        exp = self.checked.scenario.experiment
        meta = dict(status, scenario=self.checked.scenario.name,
                    pid=os.getpid(), host=socket.gethostname(),
                    algorithm=exp.algorithm, input_interpolation=exp.input_interpolation,
                    coupling=coupling_record(self.checked),
                    order=list(self.checked.order), steps_done=steps, rows=rows,
                    wall_time_s=round(wall, 3), stepping_time_s=round(self.loop_time, 6),
                    stepper=self.algorithm.stepper,
                    **self.algorithm.summary())
        for key, attr in (("core", "core"), ("step", "step_path")):
            said = {n: getattr(i, attr) for n, i in self.instances.items()
                    if getattr(i, attr, None)}
            if said:  # which math core the blocks ran, and which path stepped each
                meta[key] = said if key == "step" or len(set(said.values())) > 1 else \
                    next(iter(said.values()))
        me = {n: dict(i.settings.describe(), **i.counts) for n, i in self.instances.items()
              if getattr(i, "settings", None) is not None}
        if self.ode is not None:  # the one ODE: its solver, blocks, work
            me["ode"] = dict(self.ode.settings.describe(), blocks=self.ode.names,
                             external_inputs=self.ode.external, **self.ode.counts)
        if me:  # the Model Exchange blocks: their solver and its work
            meta["model_exchange"] = me
        if self.integral_spec or self.peak_spec:
            meta["integrals"] = self.metrics.values()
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
