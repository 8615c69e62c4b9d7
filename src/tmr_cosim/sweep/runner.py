"""The sweep's runner on Dask: one task per run (:func:`run_task`), the FMUs sent to the
workers by content, the rows appended to sweep.csv as runs finish (:func:`run_sweep`), and
SIGINT/SIGTERM stopping it in order."""
from __future__ import annotations

import contextlib
import hashlib
import os
import shutil
import signal
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from ..outdir import WORDS, OutputError, RunFolder, write_bytes
from ..scenario import Problem, ScenarioError, check, parse
from .file import Sweep
from .plan import check_workers
from .table import SweepTable, sort_table, table_row

#: what a block's log says when it refused a step because its numbers blew up
DIVERGED = ("overflow", "became inf", "became nan", "the state overflowed")
COMMAND_LINE = "the command line"


def fmu_blobs(sweep: Sweep, fmu_dir) -> tuple[dict, dict]:
    """``({sha256: bytes}, {run index: {block: sha256}})`` of every FMU the runs use."""
    blobs, per_run, by_path = {}, {}, {}
    for run in sweep.runs:
        mine = {}
        base_dir = Path(run.scenario.file).resolve().parent
        for b in run.scenario.blocks:
            p = b.fmu_path(base_dir, fmu_dir).resolve()
            if p not in by_path:
                data = p.read_bytes()
                by_path[p] = hashlib.sha256(data).hexdigest()
                blobs[by_path[p]] = data
            mine[b.name] = by_path[p]
        per_run[run.index] = mine
    return blobs, per_run


def _local_fmus(blobs: dict) -> Path:
    """The worker's copies of the FMUs, by content, in a private cache folder of this user
    (``~/.cache/tmr-cosim/sweep-fmus``, or under ``$TMR_CACHE_DIR``); every entry is checked
    against its hash before it is used (see :func:`tmr_cosim.outdir.cached_blob`)."""
    from .. import locations
    from ..outdir import cached_blob

    where = locations.cache_dir() / "sweep-fmus"
    for sha, data in blobs.items():
        if cached_blob(where, data).name != f"{sha}.fmu":
            raise ValueError(f"an FMU sent to this worker does not have the hash {sha}")
    return where


def run_task(index: int, scenario_toml: str, fmus: dict, blobs: dict, metrics, threshold,
             keep: bool, time_limit: float | None = None) -> dict:
    """One run on a worker: the scenario (TOML), its FMUs by content; returns the row."""
    from ..fmu import FMUCache

    t0 = time.perf_counter()
    row = {"index": index, "status": "done", "error": "", "diverged_at": None,
           "metrics": {}, "files": {}, "host": os.uname().nodename, "pid": os.getpid()}
    cache = FMUCache()
    try:
        local = _local_fmus({sha: blobs[sha] for sha in set(fmus.values())})
        sc = parse(scenario_toml, f"sweep run {index}")
        sc = replace(sc, blocks=tuple(replace(b, fmu=str(local / f"{fmus[b.name]}.fmu"))
                                      for b in sc.blocks))
        checked = check(sc, cache)
        with tempfile.TemporaryDirectory(prefix=f"tmr_sweep_{index}_") as tmp:
            _execute(row, checked, Path(tmp) / "run", cache, metrics, threshold, time_limit,
                     keep)
    except ScenarioError as exc:
        row["status"], row["error"] = "failed", str(exc)
    finally:
        cache.cleanup()
    row["wall_time_s"] = time.perf_counter() - t0
    return row


def _execute(row, checked, out, cache, metrics, threshold, time_limit, keep):
    """The run itself, into ``row``: its metrics, or how it failed or diverged."""
    from ..fmu import FMUCallError
    from ..master import Execution, NonFiniteError, RunError

    try:
        execution = Execution(checked, out, cache=cache, quiet=True, metrics=metrics,
                              threshold=threshold, time_limit=time_limit)
        execution.last_words = _tell_the_sweep(out.parent)
        result = execution.run()
        row["metrics"] = result.metrics
        if execution.terminated is not None:  # an FMU ended it: its metrics cover less
            row["status"], row["error"] = "ended", str(execution.terminated)
    except RunError as exc:
        cause = exc.__cause__
        if isinstance(cause, NonFiniteError):
            row["status"], row["diverged_at"] = "diverged", cause.time
        elif isinstance(cause, FMUCallError) and cause.status == 2 and any(
                word in line for line in cause.log for word in DIVERGED):
            # a block refused its step because its numbers blew up
            row["status"], row["diverged_at"] = "diverged", cause.time
        else:
            row["status"] = "failed"
        row["error"] = exc.message
    if keep:
        for f in ("results.csv", "run.json", "scenario.toml"):
            if (out / f).is_file():
                row["files"][f] = (out / f).read_bytes()


def run_sweep(sweep: Sweep, out_dir, workers: int | None = None, scheduler: str | None = None,
              keep_runs: bool = False, quiet: bool = False, fmu_dir=None,
              force: bool = False) -> dict:
    """Run the sweep's runs that are not done yet; return a summary."""
    from .. import locations

    out = Path(out_dir)
    check_workers(workers)
    say = (lambda *a: None) if quiet else (lambda *a: print(*a, flush=True))
    with RunFolder(out, force=True, markers=(), links=False, kind="sweep"):  # a lock; resuming is the point
        table = SweepTable(out / "sweep.csv", sweep)
        done = table.done_rows(force)
        kept = [done[r.key] for r in sweep.runs if r.key in done]
        table.start(kept)
        todo = [r for r in sweep.runs if r.key not in done]
        say(f"sweep {sweep.name}: {len(sweep.runs)} runs, {len(kept)} already done, "
            f"{len(todo)} to run")
        summary = {"runs": len(sweep.runs), "skipped": len(kept), "ran": 0, "failed": 0,
                   "ended": 0, "wall_time_s": 0.0}
        if todo:
            blobs = fmu_blobs(sweep, fmu_dir or locations.fmu_dir())  # before any cluster
            t0 = time.perf_counter()
            client, cluster = _client(scheduler, workers)
            _Batch(sweep, table, out, keep_runs, quiet, summary, len(kept)).run(
                client, cluster, todo, blobs, say)
            summary["wall_time_s"] = time.perf_counter() - t0
        sort_table(out / "sweep.csv")
    return summary


def _client(scheduler, workers):
    """``(client, cluster)``: of the scheduler given, or of a local cluster (cluster None
    where the scheduler is someone else's)."""
    from distributed import Client, LocalCluster

    if scheduler:
        return _remote_client(Client, scheduler), None
    n = workers or os.cpu_count() or 1
    # the workers start with SIGINT blocked (a child inherits the signal mask): Ctrl-C in the
    # terminal stops this process only, which stops the sweep in order, instead of every worker
    # printing its traceback.  Here it is blocked, not ignored, while the cluster starts: a
    # Ctrl-C then waits and is taken when it is unblocked (ignored, it was lost, and the whole
    # sweep ran); a SIGTERM meanwhile is noted by the handler.  multiprocessing's resource
    # tracker is started first, here: started by the first worker's spawn, it unblocks SIGINT
    # in the thread that spawns (Dask's loop thread, which then spawns every worker), and
    # every worker took a terminal's Ctrl-C (a KeyboardInterrupt traceback each, or "Nanny
    # failed to start")
    from multiprocessing import resource_tracker

    resource_tracker.ensure_running()
    caught = []
    handlers = {sig: signal.signal(sig, lambda signum, frame: caught.append(signum))
                for sig in (signal.SIGINT, signal.SIGTERM)} if threading_main() else {}
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        # the workers log nothing below CRITICAL: a run's failure comes back with its future
        # (and a dead worker is said so), while a worker whose heartbeat meets the closed
        # scheduler after SIGTERM logged a traceback at ERROR
        cluster = _local_cluster(LocalCluster, n)
    finally:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
        for sig, handler in handlers.items():
            signal.signal(sig, handler)
    if isinstance(cluster, Exception):
        _end_leftover_workers()  # one stopped while starting: exit would wait for it for ever
    if caught:
        if not isinstance(cluster, Exception):
            close_cluster(cluster)
        name = "terminated" if caught[0] == signal.SIGTERM else "interrupted"
        raise SweepInterrupted(f"{name} while the local cluster started: no run was started",
                               128 + caught[0])
    if isinstance(cluster, Exception):
        raise ClusterError(f"the local Dask cluster did not start ({type(cluster).__name__}"
                           f": {cluster}): a worker process ended, or did not start within "
                           f"{START_TIMEOUT} s; nothing was run: run the command again") \
            from None
    return Client(cluster), cluster


#: seconds a local worker may take to start (Dask's death_timeout): a worker stopped or stuck
#: while starting fails the start then, and a Ctrl-C meanwhile is taken (it waits till then)
START_TIMEOUT = 60


def _remote_client(Client, scheduler):
    """A client of someone else's scheduler, once it has a worker (120 s at most)."""
    try:
        client = Client(scheduler, timeout="30s")
    except OSError as exc:
        raise ScenarioError([Problem("command line", f"--scheduler {scheduler}",
                                     f"cannot reach the Dask scheduler: {exc}")],
                            COMMAND_LINE) from None
    try:
        client.wait_for_workers(1, timeout=120)
    except Exception:  # dask raises TimeoutError of its own
        client.close()
        raise ScenarioError([Problem("command line", f"--scheduler {scheduler}",
                                     "the scheduler has no workers after 120 s; start "
                                     f"some with 'dask worker {scheduler}'")],
                            COMMAND_LINE) from None
    return client


def _local_cluster(LocalCluster, n):
    """The local cluster of ``n`` worker processes, or the exception it failed with (a
    worker killed while starting: "Nanny failed to start"; one not started in
    :data:`START_TIMEOUT` s)."""
    try:
        with _main_script_hidden(), _no_worker_profiler():
            return LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                dashboard_address=":0", silence_logs=50,
                                death_timeout=START_TIMEOUT)
    except Exception as exc:  # Dask's own: RuntimeError, or AssertionError at the timeout
        return exc


class ClusterError(RuntimeError):
    """The local cluster could not be started; one line, nothing was run."""


#: the environment variable that turns the local workers' statistical profiler back on
PROFILE_ENV = "DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED"


@contextlib.contextmanager
def _no_worker_profiler():
    """The local cluster's workers start without Dask's statistical profiler, unless
    ``$DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED`` asks for it: sampling every 10 ms, it
    keeps a call tree a second, and one per task, for the last 1000 s; a sweep of 1-ms runs
    grew its worker by 150 kB a run (docs/sweeps.md).  The workers take the configuration
    in force when their nannies are made."""
    import dask

    if os.environ.get(PROFILE_ENV):
        yield
        return
    with dask.config.set({"distributed.worker.profile.enabled": False}):
        yield


@contextlib.contextmanager
def _main_script_hidden():
    """The calling script hidden from the workers while they start: multiprocessing's spawn
    runs the ``__main__`` file again in every new process (to find what it defines), so a
    script calling :func:`tmr_cosim.run_sweep` without an ``if __name__ == "__main__":``
    guard started sweeps from its workers.  The runs need nothing of it (tasks are this
    package's functions)."""
    main = sys.modules.get("__main__")
    saved = {k: main.__dict__[k] for k in ("__file__", "__spec__") if main and k in
             main.__dict__}
    try:
        if main is not None and saved.get("__file__"):
            del main.__file__
            main.__spec__ = None
        yield
    finally:
        if main is not None:
            main.__dict__.update(saved)


class _Batch:
    """The runs still to do, on one client: submitted, collected into sweep.csv, and
    stopped in order by SIGINT or SIGTERM."""

    def __init__(self, sweep, table, out, keep_runs, quiet, summary, n_kept):
        self.sweep, self.table, self.out, self.keep_runs = sweep, table, out, keep_runs
        self.quiet, self.summary, self.n_kept = quiet, summary, n_kept
        self.futures = {}

    def run(self, client, cluster, todo, blobs, say):
        from ..progress import Progress

        stop = _SweepSignals().install()
        progress = Progress(len(todo), not self.quiet, delay=0.0, unit="runs")
        try:
            try:  # the dashboard needs bokeh: no link where it cannot work
                import bokeh  # noqa: F401
                board = f", dashboard {client.dashboard_link}"
            except ImportError:
                board = ""
            say(f"dask: {len(client.scheduler_info()['workers'])} workers, scheduler "
                f"{client.scheduler.address}{board}")
            self.submit(client, todo, *blobs)
            self.collect(progress)
            progress.close()
        except KeyboardInterrupt:
            progress.close()
            for fut in self.futures:
                fut.cancel()
            done_now = self.n_kept + self.summary["ran"]
            raise SweepInterrupted(
                f"{stop.name or 'interrupted'}: {done_now} of {len(self.sweep.runs)} runs are "
                f"in {self.out / 'sweep.csv'}; the same "
                f"{'command' if WORDS['cli'] else 'call (run_sweep with this out)'} resumes "
                "the others",
                stop.code) from None
        finally:
            stop.restore()
            import logging

            logging.getLogger("distributed").setLevel(logging.CRITICAL)  # quiet teardown
            try:
                client.close()
            except Exception:  # as close_cluster: a slow close loses nothing
                pass
            if cluster is not None:
                close_cluster(cluster)

    def submit(self, client, todo, blobs, per_run):
        sweep = self.sweep
        shared = client.scatter(blobs, broadcast=True)
        for run in todo:
            mine = per_run[run.index]
            fut = client.submit(run_task, run.index, run.scenario.to_toml(), mine,
                                {sha: shared[sha] for sha in set(mine.values())},
                                list(sweep.metrics), sweep.threshold, self.keep_runs,
                                sweep.run_timeout,
                                key=f"tmr-run-{sweep.name}-{run.index}-{run.key}", pure=False)
            self.futures[fut] = run

    def collect(self, progress):
        from distributed import as_completed

        finished = 0
        for fut in as_completed(list(self.futures)):
            run = self.futures.pop(fut)  # a future held keeps its result on the worker
            try:
                result = fut.result()
            except Exception as exc:  # the worker died (a crash, its watchdog), or was lost
                result = _lost(exc, _last_words(fut))
            fut.release()
            self.table.append(table_row(self.sweep, run, result))
            if self.keep_runs and result.get("files"):
                self.keep(run, result["files"])
            self.summary["ran"] += 1
            self.summary["failed"] += result["status"] not in ("done", "ended")
            self.summary["ended"] += result["status"] == "ended"
            finished += 1
            progress.update(finished, finished)

    def keep(self, run, files):
        where = self.out / "runs" / f"{run.index:04d}"
        if where.is_symlink():
            raise OutputError(f"{where} is a symbolic link (to {os.readlink(where)}); this "
                              "tool writes only into its output folder: remove the link")
        where.mkdir(parents=True, exist_ok=True)
        for name, data in files.items():
            write_bytes(where / name, data)


#: the Dask event topic of a run whose worker its watchdog is about to end
ENDED_TOPIC = "tmr-cosim-run-ended"


def _tell_the_sweep(folder: Path):
    """On a Dask worker, the watchdog's last words for the run of the current task: the
    message, logged to the scheduler as an event under the task's key, so that its row says
    why the worker ended rather than only that it died; the run's temporary ``folder``
    removed (the process ends without unwinding).  None elsewhere."""
    try:
        from distributed import get_worker

        worker = get_worker()
        key = worker.get_current_task()
    except (ImportError, ValueError, AttributeError):  # not in a Dask task
        return None

    def tell(message):
        worker.log_event(ENDED_TOPIC, {"key": str(key), "error": message})
        shutil.rmtree(folder, ignore_errors=True)
        time.sleep(0.5)  # the worker's batched stream sends every few milliseconds

    return tell


def _last_words(fut) -> str | None:
    """What the watchdog of the run of ``fut`` said before it ended the worker, if it did."""
    try:
        events = fut.client.get_events(ENDED_TOPIC)
    except Exception:  # the scheduler is gone: no more to learn
        return None
    said = [msg.get("error") for _, msg in events
            if isinstance(msg, dict) and msg.get("key") == str(fut.key)]
    return said[-1] if said else None


def close_cluster(cluster) -> None:
    """Close a local cluster, then end any of its worker processes still there: a worker
    stopped by SIGSTOP (or stuck) ignores the polite way and was left behind, stopped."""
    try:
        cluster.close(timeout=10)
    except Exception:  # a slow close (a busy machine: Dask's TimeoutError after 10 s) ends
        pass           # the same way: every run has its row, the workers are ended below
    finally:
        _end_leftover_workers()


def _end_leftover_workers() -> None:
    """SIGKILL (which also ends a stopped process) to any Dask worker process of this
    process's still alive: after a cluster's close, or a start that failed (one stopped while
    the cluster started is in no cluster to close, and multiprocessing's exit joins it:
    SIGTERM does not reach a stopped process, so the command never ended)."""
    import multiprocessing

    for proc in multiprocessing.active_children():
        if proc.name.startswith("Dask Worker process"):
            proc.kill()
            proc.join(5)


def _lost(exc, last_words=None) -> dict:
    """The result of a run whose worker died or failed; ``last_words``: what the run's
    watchdog said before it ended the worker (a call that never returned)."""
    name = type(exc).__name__
    why = ("its worker died (the process running it ended: a crash or a kill)"
           if "Cancelled" in name or "forgotten" in str(exc) or "KilledWorker" in name else
           f"the worker running it failed ({name}: {exc})")
    if last_words:
        why = (f"{last_words}; its worker was ended (a call that does not return cannot be "
               "unwound)")
    return {"status": "failed", "error": why, "diverged_at": None, "metrics": {}, "files": {},
            "wall_time_s": float("nan")}


class SweepInterrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM stopped a sweep; the finished runs are kept and the same command (or
    call) resumes.  ``exit_code`` is 130 or 143.  Like Ctrl-C itself it is no ``Exception``:
    a script's broad ``except Exception`` lets it through."""

    def __init__(self, message, exit_code):
        super().__init__(message)
        self.exit_code = exit_code


class _SweepSignals:
    """SIGINT and SIGTERM as KeyboardInterrupt in the sweep's loop, so that the cluster, its
    semaphores and the folder's lock are released in order."""

    def __init__(self):
        self.name, self.code, self._saved = None, 130, {}

    def install(self):
        if threading_main():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._saved[sig] = signal.signal(sig, self._handler)
        return self

    def _handler(self, signum, frame):
        self.name = "terminated" if signum == signal.SIGTERM else "interrupted"
        self.code = 128 + signum
        raise KeyboardInterrupt

    def restore(self):
        for sig, handler in self._saved.items():
            signal.signal(sig, handler)
        self._saved.clear()


def threading_main() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()
