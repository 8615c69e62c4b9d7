"""Sweeps and Monte-Carlo studies: many runs of one scenario, on Dask.

A sweep file (TOML, under ``sweeps/``) names a base scenario and what varies::

    name = "observers"
    scenario = "../scenarios/paper.toml"   # relative to the sweep file
    metrics = ["iae_znn_v", "settle_znn_v"] # default: tmr_cosim.metrics.DEFAULT
    threshold = 1e-5                        # of the settling times

    [experiment]                            # for every run: stop, step, output_interval,
    stop = 10.0                             # algorithm, input_interpolation

    [parameters]                            # for every run: BLOCK.PARAM = value
    "motors.mu" = inf

    [grid]                                  # the cartesian product of these lists
    observer = ["FTESO", "LESO", "FESO"]    # a block name alone: the FMU it runs (a swap)
    "noise.kind" = [0, 1, 2]                # BLOCK.PARAM: a parameter
    "experiment.step" = [1e-4, 5e-5]        # experiment.KEY: an experiment setting
    scenario = ["paper", "paper_leso"]      # base scenarios (names or paths): a wiring change

    [zip]                                   # lists of one length, taken together
    "robot.x0" = [0.0, 0.5]
    "robot.y0" = [0.0, 0.5]

    [random]                                # n samples from seeded distributions
    n = 50
    seed = 7
    "robot.x0" = { uniform = [-1.0, 1.0] }
    "robot.theta0" = { normal = [0.0, 0.3], low = -1.0, high = 1.0 }  # resampled in bounds
    "controller.gamma" = { loguniform = [50.0, 500.0] }

A ``scenario`` key in ``[grid]`` or ``[zip]`` varies the base scenario itself (the top-level
``scenario`` is then the first of them, or may be left out): every key must name blocks that
every one of them has.  The runs are every combination of the grid's rows, the zip's rows and the random samples
(each group that is absent counts as one empty row), in that order.  :func:`load` checks a
sweep file as thoroughly as a scenario: every problem at once, naming the file and the key,
and every run's resolved scenario checked against its FMUs.

:func:`run_sweep` runs them on a Dask cluster (a local one by default, or an existing scheduler):
one task per run; the FMUs travel to the workers by content, scattered once, so no shared
filesystem is needed; a run that fails, diverges or crashes its worker is recorded with its
message and the sweep goes on.  ``sweep.csv`` gets one row per run as runs finish; the same
command run again resumes, skipping runs whose resolved scenario (with the metrics) is done.
"""
from __future__ import annotations

import csv
import hashlib
import io
import itertools
import math
import os
import random
import signal
import sys
import tempfile
import time
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

from . import metrics as M
from .outdir import OutputError, RunFolder, write_bytes, write_text
from .scenario import (SETTINGS, Override, Problem, Scenario, ScenarioError, _toml, check,
                       name_problem, parse, setting_problem)


_TOP = {"name", "description", "scenario", "metrics", "threshold", "run_timeout", "experiment",
        "parameters", "grid", "zip", "random"}
#: the grid or zip key that varies the base scenario
SCENARIO_KEY = "scenario"
_DISTRIBUTIONS = ("uniform", "normal", "loguniform", "choice")
MAX_RUNS = 100_000
#: what a ScenarioError of a sweep file says it is in
WHAT = "the sweep file"
#: what a block's log says when it refused a step because its numbers blew up
_DIVERGED = ("overflow", "became inf", "became nan", "the state overflowed")


@dataclass(frozen=True)
class Run:
    """One run of a sweep: its index, what varies (key -> value), its resolved scenario."""

    index: int
    values: dict
    scenario: Scenario
    key: str = ""


@dataclass
class Sweep:
    name: str
    file: str
    base: Scenario
    varied: list               # the varied keys, in order
    runs: list                 # Run
    metrics: tuple = M.DEFAULT
    threshold: float = 1e-5
    description: str = ""
    shape: dict = field(default_factory=dict)  # {"grid": [...], "zip": [...], "random": [...]}
    #: seconds of stepping a run may take before it is stopped and recorded as failed
    run_timeout: float | None = None


def _is_number(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _draw(rng: random.Random, spec: dict):
    kind = next(k for k in spec if k in _DISTRIBUTIONS)
    args = spec[kind]
    low, high = spec.get("low", -math.inf), spec.get("high", math.inf)
    if kind == "choice":
        return rng.choice(list(args))
    for _ in range(10_000):
        if kind == "uniform":
            x = rng.uniform(args[0], args[1])
        elif kind == "loguniform":
            x = math.exp(rng.uniform(math.log(args[0]), math.log(args[1])))
        else:
            x = rng.gauss(args[0], args[1])
        if low <= x <= high:
            return x
    raise ValueError("no sample within low..high in 10000 draws")


def _check_distribution(where, spec, err):
    if not isinstance(spec, dict):
        err(where, "a distribution is a table: { uniform = [low, high] }, { normal = [mean, "
                   "std], low = ..., high = ... }, { loguniform = [low, high] } or "
                   "{ choice = [values] }")
        return False
    kinds = [k for k in spec if k in _DISTRIBUTIONS]
    unknown = [k for k in spec if k not in _DISTRIBUTIONS + ("low", "high")]
    if len(kinds) != 1 or unknown:
        err(where, f"needs exactly one of {', '.join(_DISTRIBUTIONS)}"
            + (f" (unknown: {', '.join(unknown)})" if unknown else ""))
        return False
    kind, args = kinds[0], spec[kinds[0]]
    if kind == "choice":
        if not isinstance(args, list) or not args:
            err(where, "choice needs a non-empty list of values")
            return False
        return True
    if not (isinstance(args, list) and len(args) == 2 and all(_is_number(a) for a in args)):
        err(where, f"{kind} needs two numbers, e.g. {kind} = [0.0, 1.0]")
        return False
    for bound in ("low", "high"):
        if bound in spec and not _is_number(spec[bound]):
            err(where, f"{bound} must be a number")
            return False
    if kind in ("uniform", "loguniform") and not args[0] < args[1]:
        err(where, f"{kind} = {args}: the first must be below the second")
        return False
    if kind == "loguniform" and args[0] <= 0:
        err(where, "loguniform needs positive bounds")
        return False
    if kind == "normal" and not args[1] > 0:
        err(where, "normal = [mean, std] needs std > 0")
        return False
    if spec.get("low", -math.inf) >= spec.get("high", math.inf):
        err(where, "low must be below high")
        return False
    return True


def _kind_of(key: str):
    """``("swap", block, None)``, ``("set", block, param)``, ``("experiment", None, k)`` or
    ``("scenario", None, None)``."""
    if key == SCENARIO_KEY:
        return "scenario", None, None
    head, _, tail = key.partition(".")
    if head == "experiment" and tail:
        return "experiment", None, tail
    if not tail:
        return "swap", head, None
    return "set", head, tail


def apply(base: Scenario, values: dict, file: str, where: str, experiment: dict,
          parameters: dict | None = None) -> Scenario:
    """``base`` with the sweep's experiment settings and fixed parameters and one run's
    ``values`` applied (through :meth:`Scenario.apply`, as the command line's are); the origins
    name the sweep file and key, so that the checks blame them.  A ``scenario`` value has
    chosen ``base`` already."""
    overrides = [Override("experiment", None, k, v, (file, f"experiment.{k}"))
                 for k, v in experiment.items()]
    for key, value in (parameters or {}).items():
        _, block, name = _kind_of(key)
        overrides.append(Override("set", block, name, value,
                                  (file, f"parameters.{key} = {_toml(value)}")))
    for key, value in values.items():
        kind, block, name = _kind_of(key)
        if kind == "scenario":
            continue
        origin = (file, f"{where} {key} = {_toml(value)}")
        overrides.append(Override(kind, block, name, str(value) if kind == "swap" else value,
                                  origin))
    varied = ", ".join(f"{k} = {_toml(v)}" for k, v in values.items())
    return base.apply(overrides, f"[sweep: {varied}]" if values else "")


def run_key(scenario: Scenario, metrics, threshold) -> str:
    """What a run is, for resuming: its resolved scenario, metrics and threshold."""
    h = hashlib.sha256(scenario.to_toml().encode())
    h.update(repr((tuple(metrics), threshold)).encode())
    return h.hexdigest()[:16]


def load(path, cache=None, fmu_dir=None, stop=None, check_runs=True) -> Sweep:
    """Read and check a sweep file; raise :class:`ScenarioError` with every problem."""
    from . import locations
    from .fmu import FMUCache
    from .load import read, resolve

    path = resolve(path, "sweeps")
    file = str(path)
    problems = []

    def err(where, message):
        problems.append(Problem(file, where, message))

    from .load import read_text_file
    from .scenario import load_toml

    data = load_toml(read_text_file(path, WHAT), file, WHAT)
    for key in data:
        if key not in _TOP:
            err(key, f"unknown key (allowed: {', '.join(sorted(_TOP))})")
    name = data.get("name", path.stem)
    bad = name_problem(name)
    if bad:
        err("name", bad)
    # the base scenarios: the top-level one, and those a grid or zip "scenario" key lists
    varied_bases = [(f"{section}.{SCENARIO_KEY}", data[section][SCENARIO_KEY])
                    for section in ("grid", "zip") if isinstance(data.get(section), dict)
                    and SCENARIO_KEY in data[section]]
    for where, values in varied_bases:
        if not isinstance(values, list) or not values or not all(
                isinstance(v, str) and v for v in values):
            raise ScenarioError(problems + [Problem(file, where, "must be a non-empty list of "
                                                    "scenario names or paths")], WHAT)
    names = ([data["scenario"]] if "scenario" in data else []) + [
        v for _, values in varied_bases for v in values]
    if not isinstance(data.get("scenario", ""), str) or not names:
        raise ScenarioError(problems + [Problem(file, "scenario", "missing: the base scenario, "
                                                "e.g. scenario = \"../scenarios/paper.toml\"")],
                            WHAT)
    bases = {}  # name as written -> (Scenario, its path)
    for given_name in names:
        if given_name in bases:
            continue
        given = path.parent / given_name
        try:
            scenario_path = (given if given.exists() else resolve(given_name)).resolve()
            bases[given_name] = (read(scenario_path), scenario_path)
        except ScenarioError as exc:
            raise ScenarioError(problems + [Problem(file, "scenario", f"the base scenario "
                                                    f"{given_name}: {p}") for p in
                                            exc.problems], WHAT) from None
    base, scenario_path = bases[names[0]]

    metrics = data.get("metrics", list(M.DEFAULT))
    if not isinstance(metrics, list) or not all(isinstance(m, str) for m in metrics):
        err("metrics", "must be a list of metric names")
        metrics = list(M.DEFAULT)
    unknown = [m for m in metrics if m not in M.METRICS]
    if unknown:
        err("metrics", f"unknown {', '.join(map(repr, unknown))} (known: "
                       f"{', '.join(M.METRICS)})")
        metrics = [m for m in metrics if m in M.METRICS]
    run_timeout = data.get("run_timeout")
    if run_timeout is not None and not (_is_number(run_timeout) and run_timeout > 0
                                        and math.isfinite(run_timeout)):
        err("run_timeout", f"{run_timeout!r} must be a positive number of seconds")
        run_timeout = None
    threshold = data.get("threshold", 1e-5)
    if not _is_number(threshold) or not threshold > 0:
        err("threshold", f"{threshold!r} must be a positive number")
        threshold = 1e-5

    experiment = {}
    exp_data = data.get("experiment", {})
    if not isinstance(exp_data, dict):
        err("experiment", "must be a table")
        exp_data = {}
    for key, value in exp_data.items():
        _check_experiment(f"experiment.{key}", key, value, err)
        experiment[key] = value
    if stop is not None:
        experiment["stop"] = float(stop)

    fixed = data.get("parameters", {})
    if not isinstance(fixed, dict):
        err("parameters", "must be a table of \"BLOCK.PARAM\" = value")
        fixed = {}
    for key in fixed:
        if _kind_of(key)[0] != "set":
            err(f"parameters.{key}", "must be BLOCK.PARAM (e.g. \"motors.mu\")")
    fixed = {k: v for k, v in fixed.items() if _kind_of(k)[0] == "set"}
    cache = cache or FMUCache()
    fmu_dir = fmu_dir or locations.fmu_dir()

    def check_key(where, key, values):
        """Problems of one varied key and its values (the values may be None: random), in
        every base scenario."""
        kind = _kind_of(key)[0]
        if kind == "scenario":
            if where.startswith("random"):
                err(where, "the base scenario cannot be random")
            return
        for one, one_path in {str(p): (sc, p) for sc, p in bases.values()}.values():
            check_in(where, key, values, one, one_path)

    def check_in(where, key, values, base, scenario_path):
        kind, block, name = _kind_of(key)
        blocks = {b.name: b for b in base.blocks}
        if kind == "experiment":
            if name not in {f.name for f in SETTINGS}:
                err(where, f"unknown experiment key {name!r} (allowed: "
                           f"{', '.join(f.name for f in SETTINGS)})")
            for v in values or ():
                _check_experiment(where, name, v, err)
            return
        if block not in blocks:
            err(where, f"no block named {block!r} in {base.file} (blocks: "
                       f"{', '.join(blocks)})")
            return
        if kind == "swap":
            for v in values or ():
                if not isinstance(v, str) or not v:
                    err(where, f"{v!r}: a swap takes FMU names (e.g. \"LESO\") or .fmu paths")
            return
        # a parameter: of the block's FMU (of every FMU a swap gives it)
        variants = {blocks[block].fmu}
        for other in swap_values.get(block, ()):
            variants.add(other)
        for fmu in variants:
            fpath = replace(blocks[block], fmu=fmu).fmu_path(scenario_path.parent, fmu_dir)
            try:
                iface = cache.interface(fpath)
            except Exception:  # reported with the run's check below
                continue
            var = iface.variables.get(name)
            if var is None or var.causality != "parameter":
                err(where, f"{iface.model_name} (block {block}) has no parameter {name!r} "
                           f"(parameters: {', '.join(iface.names('parameter'))})")

    sections = {}
    for section in ("grid", "zip"):
        table = data.get(section, {})
        if not isinstance(table, dict):
            err(section, "must be a table of KEY = [values, ...]")
            table = {}
        for key, values in table.items():
            if not isinstance(values, list) or not values:
                err(f"{section}.{key}", "must be a non-empty list of values")
                table = {k: v for k, v in table.items() if k != key}
        sections[section] = table
    zip_lengths = {len(v) for v in sections["zip"].values()}
    if len(zip_lengths) > 1:
        err("zip", "its lists must have one length (got "
                   + ", ".join(f"{k}: {len(v)}" for k, v in sections["zip"].items()) + ")")
    rand = data.get("random", {})
    if not isinstance(rand, dict):
        err("random", "must be a table with n, seed and KEY = { distribution }")
        rand = {}
    n_random = rand.get("n", 0) if rand else 0
    if rand and (not isinstance(n_random, int) or isinstance(n_random, bool) or
                 not 1 <= n_random <= MAX_RUNS):
        err("random.n", f"{n_random!r} must be a whole number of samples from 1 to {MAX_RUNS}")
        n_random = 0
    seed = rand.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool):
        err("random.seed", f"{seed!r} must be a whole number")
        seed = 0
    distributions = {}
    for key, spec in rand.items():
        if key in ("n", "seed"):
            continue
        if _kind_of(key)[0] != "set":
            err(f"random.{key}", "random values are for parameters (BLOCK.PARAM)")
            continue
        if _check_distribution(f"random.{key}", spec, err):
            distributions[key] = spec
    if rand and not distributions:
        err("random", "no parameter to draw")
    seen = {}
    for section, table in (("grid", sections["grid"]), ("zip", sections["zip"]),
                           ("random", distributions)):
        for key in table:
            if key in seen:
                err(f"{section}.{key}", f"varied twice (also in [{seen[key]}])")
            seen[key] = section
    swap_values = {}
    for table in (sections["grid"], sections["zip"]):
        for key, values in table.items():
            if _kind_of(key)[0] == "swap":
                swap_values.setdefault(_kind_of(key)[1], []).extend(
                    v for v in values if isinstance(v, str))
    for section, table in (("grid", sections["grid"]), ("zip", sections["zip"])):
        for key, values in table.items():
            check_key(f"{section}.{key}", key, values)
    for key in distributions:
        check_key(f"random.{key}", key, None)
    for key, value in fixed.items():
        if key in seen:
            err(f"parameters.{key}", f"also varied in [{seen[key]}]")
        check_key(f"parameters.{key}", key, [value])
    needed = {v.partition(".")[0] for v in M.needed_variables(metrics)}
    for one, _ in {str(p): (sc, p) for sc, p in bases.values()}.values():
        missing = sorted(needed - {b.name for b in one.blocks})
        if missing:
            err("metrics", f"the metrics read blocks {', '.join(missing)}, which {one.file} "
                           "does not have")
    # one problem once, though several base scenarios share it
    problems[:] = list(dict.fromkeys(problems))

    grid_rows = [dict(zip(sections["grid"], combo))
                 for combo in itertools.product(*sections["grid"].values())] or [{}]
    zip_rows = [dict(zip(sections["zip"], combo)) for combo in zip(*sections["zip"].values())] \
        if sections["zip"] and len(zip_lengths) == 1 else [{}]
    rng = random.Random(seed)
    random_rows = [{}]
    if distributions and n_random:
        try:
            random_rows = [{k: _draw(rng, spec) for k, spec in distributions.items()}
                           for _ in range(n_random)]
        except ValueError as exc:
            err("random", str(exc))
    n_runs = len(grid_rows) * len(zip_rows) * len(random_rows)
    if n_runs > MAX_RUNS:
        err("grid", f"{n_runs} runs, more than {MAX_RUNS}")
    if problems:
        raise ScenarioError(problems, WHAT)

    varied = list(sections["grid"]) + list(sections["zip"]) + list(distributions)
    runs = []
    for index, (g, z, r) in enumerate(itertools.product(grid_rows, zip_rows, random_rows)):
        values = {**g, **z, **r}
        run_base = bases[values[SCENARIO_KEY]][0] if SCENARIO_KEY in values else base
        sc = apply(run_base, values, file, f"run {index}:", experiment, fixed)
        runs.append(Run(index, values, sc, run_key(sc, metrics, threshold)))
    if check_runs:
        for run in runs:
            try:
                check(run.scenario, cache, fmu_dir)
            except ScenarioError as exc:
                problems += [p for p in exc.problems if not p.warning]
        if problems:
            raise ScenarioError(problems, WHAT)
    return Sweep(str(name), file, base, varied, runs, tuple(metrics), float(threshold),
                 str(data.get("description", "")),
                 {"grid": list(sections["grid"]), "zip": list(sections["zip"]),
                  "random": list(distributions)},
                 float(run_timeout) if run_timeout is not None else None)


def _check_experiment(where, key, value, err):
    message = setting_problem(key, value)
    if message:
        err(where, message)


# ------------------------------------------------------------------ running one run (a task)
def _fmu_blobs(sweep: Sweep, fmu_dir) -> tuple[dict, dict]:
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
    from . import locations
    from .outdir import cached_blob

    where = locations.cache_dir() / "sweep-fmus"
    for sha, data in blobs.items():
        if cached_blob(where, data).name != f"{sha}.fmu":
            raise ValueError(f"an FMU sent to this worker does not have the hash {sha}")
    return where


def run_task(index: int, scenario_toml: str, fmus: dict, blobs: dict, metrics, threshold,
             keep: bool, time_limit: float | None = None) -> dict:
    """One run on a worker: the scenario (TOML), its FMUs by content; returns the row."""
    from .fmu import FMUCache, FMUCallError
    from .master import Execution, NonFiniteError, RunError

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
            out = Path(tmp) / "run"
            try:
                result = Execution(checked, out, cache=cache, quiet=True, metrics=metrics,
                                   threshold=threshold, time_limit=time_limit).run()
                row["metrics"] = result.metrics
            except RunError as exc:
                cause = exc.__cause__
                if isinstance(cause, NonFiniteError):
                    row["status"], row["diverged_at"] = "diverged", cause.time
                elif isinstance(cause, FMUCallError) and cause.status == 2 and any(
                        word in line for line in cause.log for word in _DIVERGED):
                    # a block refused its step because its numbers blew up
                    row["status"], row["diverged_at"] = "diverged", cause.time
                else:
                    row["status"] = "failed"
                row["error"] = exc.message
            if keep:
                for f in ("results.csv", "run.json", "scenario.toml"):
                    if (out / f).is_file():
                        row["files"][f] = (out / f).read_bytes()
    except ScenarioError as exc:
        row["status"], row["error"] = "failed", str(exc)
    finally:
        cache.cleanup()
    row["wall_time_s"] = time.perf_counter() - t0
    return row


# ------------------------------------------------------------------ the sweep
class SweepTable:
    """``sweep.csv``: one row per run, appended as runs finish; read back to resume."""

    def __init__(self, path: Path, sweep: Sweep):
        self.path = path
        self.columns = (["index", "key"] + sweep.varied + list(sweep.metrics)
                        + ["status", "error", "diverged_at", "wall_time_s"])

    def done_rows(self, force: bool = False) -> dict:
        """The rows of finished runs already in the file, by key (a torn last line skipped).
        A file of another sweep (other columns: other varied keys or metrics) is refused,
        never replaced, unless ``force``: hours of runs may be in it."""
        if not self.path.is_file():
            return {}
        with open(self.path, newline="") as f:
            reader = csv.DictReader(f)
            if reader.fieldnames != self.columns:
                if force:
                    return {}
                theirs = set(reader.fieldnames or ())
                diff = sorted(theirs ^ set(self.columns))
                raise OutputError(
                    f"{self.path} holds the results of another sweep (its columns differ: "
                    f"{', '.join(diff[:6])}{', ...' if len(diff) > 6 else ''}); nothing was "
                    "run: choose another --out, or add --force to replace that file")
            rows = [r for r in reader if r.get("status") == "done" and r.get("key")]
        return {r["key"]: r for r in rows}

    def start(self, kept: list):
        buf = io.StringIO()
        w = csv.DictWriter(buf, self.columns, lineterminator="\n")
        w.writeheader()
        for r in kept:
            w.writerow(r)
        write_text(self.path, buf.getvalue())

    def append(self, row: dict):
        buf = io.StringIO()
        csv.DictWriter(buf, self.columns, lineterminator="\n").writerow(row)
        with open(self.path, "a") as f:
            f.write(buf.getvalue())
            f.flush()


def _row(sweep: Sweep, run: Run, result: dict) -> dict:
    row = {"index": run.index, "key": run.key, "status": result["status"],
           "error": result["error"].replace("\n", " | ")[:2000],
           "diverged_at": "" if result["diverged_at"] is None else repr(result["diverged_at"]),
           "wall_time_s": f"{result['wall_time_s']:.3f}"}
    for k in sweep.varied:
        row[k] = run.values.get(k, "")
    for m in sweep.metrics:
        v = result["metrics"].get(m)
        row[m] = "" if v is None else repr(v)
    return row


def dry_run_text(sweep: Sweep) -> str:
    files = list(dict.fromkeys(r.scenario.file for r in sweep.runs)) or [sweep.base.file]
    lines = [f"sweep {sweep.name}: {len(sweep.runs)} runs of {', '.join(files)}, metrics "
             f"{', '.join(sweep.metrics)}"]
    cols = ["index"] + sweep.varied
    widths = {c: max(len(c), *(len(_toml(r.values.get(c, ""))) if c != "index" else
                               len(str(r.index)) for r in sweep.runs)) for c in cols}
    lines.append("  ".join(f"{c:>{widths[c]}}" for c in cols))
    for r in sweep.runs:
        cells = [str(r.index)] + [_toml(r.values.get(c, "")) for c in sweep.varied]
        lines.append("  ".join(f"{v:>{widths[c]}}" for v, c in zip(cells, cols)))
    return "\n".join(lines)


def run_sweep(sweep: Sweep, out_dir, workers: int | None = None, scheduler: str | None = None,
              keep_runs: bool = False, quiet: bool = False, fmu_dir=None,
              force: bool = False) -> dict:
    """Run the sweep's runs that are not done yet; return a summary."""
    from distributed import Client, LocalCluster, as_completed

    from . import locations
    from .master import Progress

    out = Path(out_dir)
    if workers is not None and (not isinstance(workers, int) or workers < 1):
        raise ScenarioError([Problem("command line", f"--workers {workers}",
                                     "the number of worker processes must be 1 or more")],
                            "the command line")
    say = (lambda *a: None) if quiet else (lambda *a: print(*a, flush=True))
    with RunFolder(out, force=True, markers=(), links=False):  # a lock; resuming is the point
        table = SweepTable(out / "sweep.csv", sweep)
        done = table.done_rows(force)
        kept = [done[r.key] for r in sweep.runs if r.key in done]
        table.start(kept)
        todo = [r for r in sweep.runs if r.key not in done]
        say(f"sweep {sweep.name}: {len(sweep.runs)} runs, {len(kept)} already done, "
            f"{len(todo)} to run")
        summary = {"runs": len(sweep.runs), "skipped": len(kept), "ran": 0, "failed": 0,
                   "wall_time_s": 0.0}
        if todo:
            blobs, per_run = _fmu_blobs(sweep, fmu_dir or locations.fmu_dir())
            t0 = time.perf_counter()
            cluster = None
            if scheduler:
                try:
                    client = Client(scheduler, timeout="30s")
                except OSError as exc:
                    raise ScenarioError([Problem("command line", f"--scheduler {scheduler}",
                                                 f"cannot reach the Dask scheduler: {exc}")],
                                        "the command line") from None
                try:
                    client.wait_for_workers(1, timeout=120)
                except Exception:  # dask raises TimeoutError of its own
                    client.close()
                    raise ScenarioError([Problem("command line", f"--scheduler {scheduler}",
                                                 "the scheduler has no workers after 120 s; "
                                                 f"start some with 'dask worker {scheduler}'")],
                                        "the command line") from None
            else:
                n = workers or os.cpu_count() or 1
                # the workers start with SIGINT ignored (an ignored signal stays ignored in a
                # child): Ctrl-C in the terminal reaches this process only, which stops the
                # sweep in order, instead of every worker printing its traceback
                previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
                try:
                    # the workers log nothing below CRITICAL: a run's failure comes back with
                    # its future (and a dead worker is said so), while a worker whose heartbeat
                    # meets the closed scheduler after SIGTERM logged a traceback at ERROR
                    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                           dashboard_address=":0", silence_logs=50)
                finally:
                    signal.signal(signal.SIGINT, previous)
                client = Client(cluster)
            stop = _SweepSignals().install()
            try:
                try:  # the dashboard needs bokeh: no link where it cannot work
                    import bokeh  # noqa: F401
                    board = f", dashboard {client.dashboard_link}"
                except ImportError:
                    board = ""
                say(f"dask: {len(client.scheduler_info()['workers'])} workers, scheduler "
                    f"{client.scheduler.address}{board}")
                shared = client.scatter(blobs, broadcast=True)
                futures = {}
                for run in todo:
                    fut = client.submit(run_task, run.index, run.scenario.to_toml(),
                                        per_run[run.index],
                                        {sha: shared[sha] for sha in set(per_run[run.index]
                                                                         .values())},
                                        list(sweep.metrics), sweep.threshold, keep_runs,
                                        sweep.run_timeout,
                                        key=f"tmr-run-{sweep.name}-{run.index}-{run.key}",
                                        pure=False)
                    futures[fut] = run
                progress = Progress(len(todo), not quiet, delay=0.0, unit="runs")
                finished = 0
                for fut in as_completed(futures):
                    run = futures[fut]
                    try:
                        result = fut.result()
                    except Exception as exc:  # the worker died (a crash), or was lost
                        name = type(exc).__name__
                        why = ("its worker died (the process running it ended: a crash or a "
                               "kill)" if "Cancelled" in name or "forgotten" in str(exc) or
                               "KilledWorker" in name else
                               f"the worker running it failed ({name}: {exc})")
                        result = {"status": "failed", "error": why, "diverged_at": None,
                                  "metrics": {}, "files": {}, "wall_time_s": float("nan")}
                    table.append(_row(sweep, run, result))
                    if keep_runs and result.get("files"):
                        where = out / "runs" / f"{run.index:04d}"
                        if where.is_symlink():
                            raise OutputError(f"{where} is a symbolic link (to "
                                              f"{os.readlink(where)}); this tool writes only "
                                              "into its output folder: remove the link")
                        where.mkdir(parents=True, exist_ok=True)
                        for name, data in result["files"].items():
                            write_bytes(where / name, data)
                    summary["ran"] += 1
                    summary["failed"] += result["status"] != "done"
                    finished += 1
                    progress.update(finished, finished)
                progress.close()
            except KeyboardInterrupt:
                progress.close()
                for fut in futures:
                    fut.cancel()
                done_now = len(kept) + summary["ran"]
                raise SweepInterrupted(
                    f"{stop.name or 'interrupted'}: {done_now} of {len(sweep.runs)} runs are "
                    f"in {out / 'sweep.csv'}; the same command resumes the others",
                    stop.code) from None
            finally:
                stop.restore()
                import logging

                logging.getLogger("distributed").setLevel(logging.CRITICAL)  # quiet teardown
                client.close()
                if cluster is not None:
                    cluster.close()
            summary["wall_time_s"] = time.perf_counter() - t0
        _sort_table(out / "sweep.csv")
    return summary


class SweepInterrupted(RuntimeError):
    """SIGINT or SIGTERM stopped a sweep; the finished runs are kept and the same command
    resumes.  ``exit_code`` is 130 or 143."""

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


def _sort_table(path):
    """``sweep.csv`` in the sweep's order (rows are appended as runs finish), rewritten in one
    atomic write; a torn last line stays out, as on reading."""
    try:
        with open(path, newline="") as f:
            reader = csv.DictReader(f)
            fields, rows = reader.fieldnames, [r for r in reader if r.get("index", "").isdigit()]
    except OSError:
        return
    if not fields or rows == sorted(rows, key=lambda r: int(r["index"])):
        return
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n")
    writer.writeheader()
    writer.writerows(sorted(rows, key=lambda r: int(r["index"])))
    write_text(path, buf.getvalue())


def read_table(path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


# ------------------------------------------------------------------ plots
def _number(text):
    try:
        v = float(text)
    except (TypeError, ValueError):
        return None
    return v


def _x_axis(values: set):
    """``(position of a value, ticks)`` of a numeric sweep axis: a log axis where the values
    are positive and span a decade or more, and ``inf`` (no limit) drawn at the right end, one
    step beyond the largest finite value, labelled ``∞``; ``ticks`` is ``(scale, positions,
    labels)``, or ``None`` where matplotlib's own axis does."""
    finite = sorted(v for v in values if math.isfinite(v))
    log = bool(finite) and finite[0] > 0 and finite[-1] >= 10 * finite[0]
    if math.inf not in values or not finite:
        if not log:
            return (lambda v: v), None
        return (lambda v: v), ("log", finite, [f"{v:g}" for v in finite])
    far = finite[-1] * 10 if log else finite[-1] + max(1.0, finite[-1] - finite[0]) * 0.2

    def at(v):
        return far if v == math.inf else v
    return at, ("log" if log else "linear", finite + [far], [f"{v:g}" for v in finite] + ["∞"])


def plot_sweep(sweep: Sweep, rows: list, out_dir) -> list[Path]:
    """``sweep.png``, chosen by the sweep's shape: box plots for Monte-Carlo studies, a heat
    map for a grid of two continuous numbers, the metric against the parameter for one, and
    for categories (a swap, an integer parameter such as ``noise.kind``) markers at one
    category axis, one series per combination of the others, offset so that none hides
    another, or bars on a linear axis from zero where one category is all there is.  One panel
    per metric, every metric, titled with its unit; categories in the sweep's order."""
    import numpy as np

    from .paper_model import CATEGORY_NAMES, metric_label
    from .plot import STYLES, _plt

    plt = _plt()
    out = Path(out_dir)
    done = [r for r in rows if r.get("status") == "done"]
    if not done:
        return []
    first_values = sweep.runs[0].values if sweep.runs else {}

    def is_category(k):
        v = first_values.get(k)
        return _kind_of(k)[0] == "swap" or isinstance(v, (str, bool)) or (
            isinstance(v, int) and not isinstance(v, bool))

    # a number with two values (on and off, say) reads better as two series than as an axis
    numeric = [k for k in sweep.varied if not is_category(k)
               and all(_number(r[k]) is not None for r in done)
               and (len({r[k] for r in done}) > 2 or sweep.shape["random"])]
    categorical = [k for k in sweep.varied if k not in numeric]
    metrics = [m for m in sweep.metrics if any(_number(r.get(m)) is not None for r in done)]
    if not metrics:
        return []
    order = {k: [] for k in sweep.varied}  # each key's values in the sweep's order
    for run in sweep.runs:
        for k, v in run.values.items():
            if str(v) not in order[k]:
                order[k].append(str(v))

    def shown(k, v):
        names = CATEGORY_NAMES.get(k)
        try:
            return names[int(v)] if names else str(v)
        except (ValueError, IndexError):
            return str(v)

    if sweep.shape["random"]:
        kind = "boxes"
    elif len(numeric) == 2 and all(k in sweep.shape["grid"] for k in numeric):
        kind = "heatmap"
    elif len(numeric) == 1:
        kind = "lines"
    elif len(categorical) == 1:
        kind = "bars"
    else:
        kind = "points"
    # the category on the x axis (the one with most values); the others make the series
    axis_key = max(categorical, key=lambda k: len(order[k])) if kind == "points" else None
    series_keys = [k for k in categorical if k != axis_key]

    def group(r, keys=None):
        keys = categorical if keys is None else keys
        return ", ".join(f"{k} = {shown(k, r[k])}" for k in keys) or "all runs"

    groups = []
    for r in sorted(done, key=lambda r: int(r["index"])):
        if group(r, series_keys if kind == "points" else None) not in groups:
            groups.append(group(r, series_keys if kind == "points" else None))
    ncols = min(4, len(metrics))
    nrows = -(-len(metrics) // ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.6 * ncols, 3.8 * nrows), squeeze=False)
    for ax, m in zip(axes.flat, metrics):
        label = metric_label(m)
        values = [v for r in done if (v := _number(r.get(m))) is not None]
        # a log axis only where the values span a decade or more (else its labels say little)
        positive = bool(values) and min(values) > 0 and max(values) >= 10 * min(values)
        if len(values) < len(done) and m.startswith("settle_"):
            label += " (missing: never below)"
        if kind == "boxes":
            data = [[v for r in done if group(r) == g if (v := _number(r[m])) is not None]
                    for g in groups]
            ax.boxplot(data, showfliers=True)
            ax.set_xticks(range(1, len(groups) + 1), groups, fontsize=8)
            ax.set_yscale("log" if positive else "linear")
        elif kind == "heatmap":
            kx, ky = numeric
            first = [r for r in done if group(r) == groups[0]]
            xs = sorted({_number(r[kx]) for r in first})
            ys = sorted({_number(r[ky]) for r in first})
            grid = np.full((len(ys), len(xs)), np.nan)
            for r in first:
                v = _number(r[m])
                if v is not None:
                    grid[ys.index(_number(r[ky])), xs.index(_number(r[kx]))] = v
            pos = np.nanmin(grid) > 0 if np.isfinite(grid).any() else False
            im = ax.imshow(np.log10(grid) if pos else grid, origin="lower", aspect="auto",
                           cmap="viridis")
            ax.set_xticks(range(len(xs)), [f"{x:g}" for x in xs], fontsize=8)
            ax.set_yticks(range(len(ys)), [f"{y:g}" for y in ys], fontsize=8)
            ax.set(xlabel=kx, ylabel=ky)
            fig.colorbar(im, ax=ax, label="log10 of the value" if pos else "value")
            if len(groups) > 1:
                label += f" ({groups[0]})"
        elif kind == "lines":
            (k,) = numeric
            at, ticks = _x_axis({_number(r[k]) for r in done})
            for i, g in enumerate(groups):
                pts = sorted((at(_number(r[k])), _number(r[m])) for r in done if group(r) == g)
                pts = [(x, y) for x, y in pts if y is not None]
                if pts:
                    st = STYLES[i % len(STYLES)]
                    ax.plot(*zip(*pts), marker=st["marker"] or "o", ls=st["ls"], ms=5,
                            color=f"C{i}", label=g)
            ax.set_xlabel(k)
            if ticks:
                ax.set_xscale(ticks[0])
                ax.set_xticks(*ticks[1:], fontsize=8)
                ax.minorticks_off()
            if positive:
                ax.set_yscale("log")
        elif kind == "points":
            cats = order[axis_key]
            width = 0.7 / max(1, len(groups))
            for i, g in enumerate(groups):
                xs, ys = [], []
                for r in done:
                    v = _number(r[m])
                    if group(r, series_keys) == g and v is not None:
                        xs.append(cats.index(str(r[axis_key])) + (i - (len(groups) - 1) / 2)
                                  * width)
                        ys.append(v)
                st = STYLES[i % len(STYLES)]
                ax.plot(xs, ys, ls="none", marker=st["marker"] or "o", ms=6, color=f"C{i}",
                        label=g)
            ax.set_xticks(range(len(cats)), [shown(axis_key, c) for c in cats], fontsize=8)
            ax.set_xlabel(axis_key)
            if positive:
                ax.set_yscale("log")
        else:  # bars: one category, a linear axis from zero
            (k,) = categorical
            cats = order[k]
            heights = []
            for c in cats:
                v = next((_number(r[m]) for r in done if str(r[k]) == c), None)
                heights.append(np.nan if v is None else v)
            ax.bar(range(len(cats)), heights, color=[f"C{i}" for i in range(len(cats))])
            ax.set_xticks(range(len(cats)), [shown(k, c) for c in cats], fontsize=9)
            ax.set_ylim(0, None)
            ax.ticklabel_format(axis="y", style="sci", scilimits=(-3, 4))
        if not positive and kind in ("lines", "points", "boxes"):
            ax.ticklabel_format(axis="y", style="sci", scilimits=(-3, 4), useOffset=False)
        ax.set_title(label, fontsize=10)
        ax.grid(alpha=0.3, which="both")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    for ax in list(axes.flat)[len(metrics):]:
        ax.set_visible(False)
    failed = len(rows) - len(done)
    fig.suptitle(f"sweep {sweep.name}: {len(done)} runs done"
                 + (f", {failed} failed (not shown)" if failed else ""))
    if handles and len(groups) > 1 and kind in ("lines", "points"):
        # as many columns as the figure's width holds (about 13 characters per inch at 9 pt)
        width = fig.get_size_inches()[0] * 13
        ncol = max(1, min(len(labels), 5, int(width // (max(map(len, labels)) + 6))))
        legend_rows = -(-len(labels) // ncol)
        fig.legend(handles, labels, loc="lower center", ncol=ncol, fontsize=9, frameon=False)
        fig.tight_layout(rect=(0, min(0.4, 0.03 + 0.2 * legend_rows / fig.get_size_inches()[1]),
                               1, 1))
    else:
        fig.tight_layout()
    path = out / "sweep.png"
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return [path]
