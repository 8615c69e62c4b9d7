"""The runs of a sweep, planned: what each key of a sweep file varies (:func:`kind_of`), the
distributions of its Monte-Carlo samples, the rows of its grid, zip and random groups
(:func:`rows`), one run's scenario (:func:`apply`) and the key a run is resumed by
(:func:`run_key`)."""
from __future__ import annotations

import itertools
import math
import random
from pathlib import Path

from ..scenario import Override, Scenario, toml_literal

#: the grid or zip key that varies the base scenario
SCENARIO_KEY = "scenario"
DISTRIBUTIONS = ("uniform", "normal", "loguniform", "choice")


def is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def kind_of(key: str):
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


def draw(rng: random.Random, spec: dict):
    """One sample of a checked distribution (resampled until it is within low..high)."""
    kind = next(k for k in spec if k in DISTRIBUTIONS)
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


def distribution_problem(spec) -> str | None:
    """Why ``spec`` is not a distribution of a random key, or None."""
    if not isinstance(spec, dict):
        return ("a distribution is a table: { uniform = [low, high] }, { normal = [mean, std], "
                "low = ..., high = ... }, { loguniform = [low, high] } or { choice = [values] }")
    kinds = [k for k in spec if k in DISTRIBUTIONS]
    unknown = [k for k in spec if k not in DISTRIBUTIONS + ("low", "high")]
    if len(kinds) != 1 or unknown:
        return (f"needs exactly one of {', '.join(DISTRIBUTIONS)}"
                + (f" (unknown: {', '.join(unknown)})" if unknown else ""))
    kind, args = kinds[0], spec[kinds[0]]
    if kind == "choice":
        return None if isinstance(args, list) and args else \
            "choice needs a non-empty list of values"
    if not (isinstance(args, list) and len(args) == 2 and all(is_number(a) for a in args)):
        return f"{kind} needs two numbers, e.g. {kind} = [0.0, 1.0]"
    for bound in ("low", "high"):
        if bound in spec and not is_number(spec[bound]):
            return f"{bound} must be a number"
    if kind in ("uniform", "loguniform") and not args[0] < args[1]:
        return f"{kind} = {args}: the first must be below the second"
    if kind == "loguniform" and args[0] <= 0:
        return "loguniform needs positive bounds"
    if kind == "normal" and not args[1] > 0:
        return "normal = [mean, std] needs std > 0"
    if spec.get("low", -math.inf) >= spec.get("high", math.inf):
        return "low must be below high"
    return None


def rows(grid: dict, zipped: dict, distributions: dict, n_random: int, seed: int):
    """The grid's rows (every combination), the zip's (taken together) and the random
    samples, each ``[{}]`` where that group is absent: the runs are their product."""
    grid_rows = [dict(zip(grid, combo)) for combo in itertools.product(*grid.values())] or [{}]
    lengths = {len(v) for v in zipped.values()}
    zip_rows = [dict(zip(zipped, combo)) for combo in zip(*zipped.values())] \
        if zipped and len(lengths) == 1 else [{}]
    rng = random.Random(seed)
    random_rows = [{}]
    if distributions and n_random:
        random_rows = [{k: draw(rng, spec) for k, spec in distributions.items()}
                       for _ in range(n_random)]
    return grid_rows, zip_rows, random_rows


def apply(base: Scenario, values: dict, file: str, where: str, experiment: dict,
          parameters: dict | None = None) -> Scenario:
    """``base`` with the sweep's experiment settings and fixed parameters and one run's
    ``values`` applied (through :meth:`Scenario.apply`, as the command line's are); the origins
    name the sweep file and key, so that the checks blame them.  A ``scenario`` value has
    chosen ``base`` already."""
    overrides = [Override("experiment", None, k, v, (file, f"experiment.{k}"))
                 for k, v in experiment.items()]
    for key, value in (parameters or {}).items():
        _, block, name = kind_of(key)
        overrides.append(Override("set", block, name, value,
                                  (file, f"parameters.{key} = {toml_literal(value)}")))
    for key, value in values.items():
        kind, block, name = kind_of(key)
        if kind == "scenario":
            continue
        origin = (file, f"{where} {key} = {toml_literal(value)}")
        overrides.append(Override(kind, block, name, str(value) if kind == "swap" else value,
                                  origin))
    varied = ", ".join(f"{k} = {toml_literal(v)}" for k, v in values.items())
    return base.apply(overrides, f"[sweep: {varied}]" if values else "")


def run_key(scenario: Scenario, metrics, threshold, fmu_hashes=()) -> str:
    """What a run is, for resuming: its resolved scenario, metrics and threshold, and the
    SHA-256 of every FMU (or table file) it loads (``fmu_hashes``: ``(block, sha256)``
    pairs, see :class:`FileHashes`), so that a row of an FMU that changed since is run
    again."""
    import hashlib

    h = hashlib.sha256(scenario.to_toml().encode())
    h.update(repr((tuple(metrics), threshold)).encode())
    h.update(repr(tuple(fmu_hashes)).encode())
    return h.hexdigest()[:16]


class FileHashes:
    """The SHA-256 of the files a sweep's runs load, each file read once (a 100 000-run grid
    names the same few FMUs); a file that cannot be read hashes as its error, and the run's
    check says what is wrong with it."""

    def __init__(self, fmu_dir, cache):
        """``cache``: the FMUCache the runs are checked with (its folder_of: the folder each
        scenario file's relative paths start from, the same the checks use)."""
        self.fmu_dir, self.cache, self.by_block, self.by_path = fmu_dir, cache, {}, {}

    def of(self, scenario: Scenario) -> tuple:
        base = self.cache.folder_of(scenario.file)
        return tuple((b.name, self._block(b, base)) for b in scenario.blocks)

    def _block(self, block, base) -> str:
        key = (block.fmu, block.table, block.fmi_version, base)
        if key not in self.by_block:
            self.by_block[key] = self._file(block.fmu_path(base, self.fmu_dir).resolve())
        return self.by_block[key]

    def _file(self, path: Path) -> str:
        import hashlib

        if path not in self.by_path:
            try:
                self.by_path[path] = hashlib.sha256(path.read_bytes()).hexdigest()
            except OSError as exc:
                self.by_path[path] = f"unreadable: {type(exc).__name__}"
        return self.by_path[path]


def check_workers(workers) -> None:
    """The number of worker processes of a local cluster: None (the machine's cores) or a
    whole number from 1; a :class:`~tmr_cosim.scenario.ScenarioError` otherwise (before a
    dry run too)."""
    from ..scenario import Problem, ScenarioError

    if workers is None or (isinstance(workers, int) and not isinstance(workers, bool)
                           and workers >= 1):
        return
    what = "must be 1 or more" if isinstance(workers, int) else \
        f"must be a whole number (1 or more), not {type(workers).__name__} {workers!r}"
    from ..outdir import WORDS

    where = ("command line", f"--workers {workers}") if WORDS["cli"] else \
        ("arguments", f"workers={workers!r}")  # in the caller's words, as api.said
    raise ScenarioError([Problem(*where, f"the number of worker processes {what}")],
                        f"the {where[0]}")
