"""Sweep files: TOML to a checked :class:`Sweep` (:func:`load`), as thoroughly as a scenario:
every problem at once, naming the file and the key, and every run's resolved scenario checked
against its FMUs.  The format is the package's docstring."""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field, replace

from .. import metrics as M
from ..scenario import SETTINGS, Problem, Scenario, ScenarioError, check, name_problem, \
    setting_problem
from .plan import (SCENARIO_KEY, FileHashes, apply, distribution_problem, is_number, kind_of,
                   rows, run_key)

TOP_KEYS = {"name", "description", "scenario", "metrics", "threshold", "run_timeout",
            "experiment", "parameters", "grid", "zip", "random"}
MAX_RUNS = 100_000
#: what a ScenarioError of a sweep file says it is in
WHAT = "the sweep file"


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


def load(path, cache=None, fmu_dir=None, stop=None, check_runs=True,
         fmi_version=None, prepare=None) -> Sweep:
    """Read and check a sweep file; raise :class:`ScenarioError` with every problem.
    ``fmi_version`` (2 or 3): the base scenarios' built-in blocks as FMUs of that standard.
    ``prepare``: called with every run's scenario once they are made, before the runs are
    keyed (with their FMUs' hashes) and checked (load_sweep builds the FMUs they use)."""
    from .. import locations
    from ..fmu import FMUCache
    from ..load import read_text_file, resolve
    from ..scenario import load_toml

    path = resolve(path, "sweeps")
    loader = _Loader(path, cache or FMUCache(), fmu_dir or locations.fmu_dir())
    loader.fmi_version, loader.prepare = fmi_version, prepare
    data = load_toml(read_text_file(path, WHAT), loader.file, WHAT)
    return loader.sweep(data, stop, check_runs)


class _Loader:
    """The state of one sweep file's checks: the problems found, its base scenarios."""

    def __init__(self, path, cache, fmu_dir):
        self.path, self.file = path, str(path)
        self.cache, self.fmu_dir = cache, fmu_dir
        self.problems: list = []
        self.bases: dict = {}  # name as written -> (Scenario, its path)
        self.fmi_version = self.prepare = None  # load()'s

    def err(self, where, message):
        self.problems.append(Problem(self.file, where, message))

    def fail(self, extra=()):
        raise ScenarioError(self.problems + list(extra), WHAT)

    def sweep(self, data: dict, stop, check_runs) -> Sweep:
        for key in data:
            if key not in TOP_KEYS:
                self.err(key, f"unknown key (allowed: {', '.join(sorted(TOP_KEYS))})")
        name = data.get("name", self.path.stem)
        bad = name_problem(name)
        if bad:
            self.err("name", bad)
        base = self.read_bases(data)
        metrics, threshold, run_timeout = self.settings(data)
        experiment, fixed = self.experiment(data, stop), self.fixed(data)
        sections, distributions, n_random, seed = self.sections(data), *self.random(data)
        self.check_keys(sections, distributions, fixed, metrics)
        self.problems[:] = list(dict.fromkeys(self.problems))  # once, whatever the bases
        try:
            groups = rows(sections["grid"], sections["zip"], distributions, n_random, seed)
        except ValueError as exc:
            self.err("random", str(exc))
            groups = ([{}], [{}], [{}])
        n_runs = math.prod(len(g) for g in groups)
        if n_runs > MAX_RUNS:
            self.err("grid", f"{n_runs} runs, more than {MAX_RUNS}")
        if self.problems:
            self.fail()
        runs = self.runs(base, groups, experiment, fixed, metrics, threshold)
        if check_runs:
            self.check_runs(runs)
        return Sweep(str(name), self.file, base, list(sections["grid"]) + list(sections["zip"])
                     + list(distributions), runs, tuple(metrics), float(threshold),
                     str(data.get("description", "")),
                     {"grid": list(sections["grid"]), "zip": list(sections["zip"]),
                      "random": list(distributions)},
                     float(run_timeout) if run_timeout is not None else None)

    # ------------------------------------------------------ the base scenarios
    def read_bases(self, data) -> Scenario:
        """The base scenarios: the top-level one, and those a grid or zip ``scenario`` key
        lists; returns the first."""
        from ..load import read, resolve

        varied = [(f"{section}.{SCENARIO_KEY}", data[section][SCENARIO_KEY])
                  for section in ("grid", "zip") if isinstance(data.get(section), dict)
                  and SCENARIO_KEY in data[section]]
        for where, values in varied:
            if not isinstance(values, list) or not values or not all(
                    isinstance(v, str) and v for v in values):
                self.fail([Problem(self.file, where, "must be a non-empty list of scenario "
                                   "names or paths")])
        names = ([data["scenario"]] if "scenario" in data else []) + [
            v for _, values in varied for v in values]
        if not isinstance(data.get("scenario", ""), str) or not names:
            self.fail([Problem(self.file, "scenario", "missing: the base scenario, e.g. "
                               "scenario = \"../scenarios/paper.toml\"")])
        for given_name in names:
            if given_name in self.bases:
                continue
            given = self.path.parent / given_name
            try:
                scenario_path = (given if given.exists() else resolve(given_name)).resolve()
                self.bases[given_name] = (read(scenario_path).with_fmi_version(
                    self.fmi_version), scenario_path)
            except ScenarioError as exc:
                self.fail([Problem(self.file, "scenario", f"the base scenario {given_name}: "
                                   f"{p}") for p in exc.problems])
        return self.bases[names[0]][0]

    def distinct_bases(self) -> list:
        """``[(scenario, path)]``, each file once."""
        return list({str(p): (sc, p) for sc, p in self.bases.values()}.values())

    # ---------------------------------------------------------- the settings
    def settings(self, data):
        """``(metrics, threshold, run_timeout)``."""
        metrics = data.get("metrics", list(M.DEFAULT))
        if not isinstance(metrics, list) or not all(isinstance(m, str) for m in metrics):
            self.err("metrics", "must be a list of metric names")
            metrics = list(M.DEFAULT)
        unknown = [m for m in metrics if m not in M.METRICS]
        if unknown:
            self.err("metrics", f"unknown {', '.join(map(repr, unknown))} (known: "
                                f"{', '.join(M.METRICS)})")
            metrics = [m for m in metrics if m in M.METRICS]
        run_timeout = data.get("run_timeout")
        if run_timeout is not None and not (is_number(run_timeout) and run_timeout > 0
                                            and math.isfinite(run_timeout)):
            self.err("run_timeout", f"{run_timeout!r} must be a positive number of seconds")
            run_timeout = None
        threshold = data.get("threshold", 1e-5)
        if not is_number(threshold) or not threshold > 0:
            self.err("threshold", f"{threshold!r} must be a positive number")
            threshold = 1e-5
        return metrics, threshold, run_timeout

    def experiment(self, data, stop) -> dict:
        experiment = {}
        exp_data = data.get("experiment", {})
        if not isinstance(exp_data, dict):
            self.err("experiment", "must be a table")
            exp_data = {}
        for key, value in exp_data.items():
            self.check_setting(f"experiment.{key}", key, value)
            experiment[key] = value
        if stop is not None:
            experiment["stop"] = float(stop)
        return experiment

    def check_setting(self, where, key, value):
        message = setting_problem(key, value)
        if message:
            self.err(where, message)

    def fixed(self, data) -> dict:
        fixed = data.get("parameters", {})
        if not isinstance(fixed, dict):
            self.err("parameters", "must be a table of \"BLOCK.PARAM\" = value")
            fixed = {}
        for key in fixed:
            if kind_of(key)[0] != "set":
                self.err(f"parameters.{key}", "must be BLOCK.PARAM (e.g. \"motors.mu\")")
        return {k: v for k, v in fixed.items() if kind_of(k)[0] == "set"}

    # --------------------------------------------------------- what varies
    def sections(self, data) -> dict:
        sections = {}
        for section in ("grid", "zip"):
            table = data.get(section, {})
            if not isinstance(table, dict):
                self.err(section, "must be a table of KEY = [values, ...]")
                table = {}
            for key, values in table.items():
                if not isinstance(values, list) or not values:
                    self.err(f"{section}.{key}", "must be a non-empty list of values")
                    table = {k: v for k, v in table.items() if k != key}
            sections[section] = table
        if len({len(v) for v in sections["zip"].values()}) > 1:
            self.err("zip", "its lists must have one length (got " + ", ".join(
                f"{k}: {len(v)}" for k, v in sections["zip"].items()) + ")")
        return sections

    def random(self, data):
        """``(distributions, n, seed)`` of the ``[random]`` table."""
        rand = data.get("random", {})
        if not isinstance(rand, dict):
            self.err("random", "must be a table with n, seed and KEY = { distribution }")
            rand = {}
        n_random = rand.get("n", 0) if rand else 0
        if rand and (not isinstance(n_random, int) or isinstance(n_random, bool) or
                     not 1 <= n_random <= MAX_RUNS):
            self.err("random.n", f"{n_random!r} must be a whole number of samples from 1 to "
                                 f"{MAX_RUNS}")
            n_random = 0
        seed = rand.get("seed", 0)
        if not isinstance(seed, int) or isinstance(seed, bool):
            self.err("random.seed", f"{seed!r} must be a whole number")
            seed = 0
        distributions = {}
        for key, spec in rand.items():
            if key in ("n", "seed"):
                continue
            problem = "random values are for parameters (BLOCK.PARAM)" \
                if kind_of(key)[0] != "set" else distribution_problem(spec)
            if problem:
                self.err(f"random.{key}", problem)
            else:
                distributions[key] = spec
        if rand and not distributions:
            self.err("random", "no parameter to draw")
        return distributions, n_random, seed

    # ---------------------------------------------------- the keys, checked
    def check_keys(self, sections, distributions, fixed, metrics):
        seen = {}
        for section, table in (("grid", sections["grid"]), ("zip", sections["zip"]),
                               ("random", distributions)):
            for key in table:
                if key in seen:
                    self.err(f"{section}.{key}", f"varied twice (also in [{seen[key]}])")
                seen[key] = section
        self.swaps = {}
        for table in (sections["grid"], sections["zip"]):
            for key, values in table.items():
                if kind_of(key)[0] == "swap":
                    self.swaps.setdefault(kind_of(key)[1], []).extend(
                        v for v in values if isinstance(v, str))
        for section in ("grid", "zip"):
            for key, values in sections[section].items():
                self.check_key(f"{section}.{key}", key, values)
        for key in distributions:
            self.check_key(f"random.{key}", key, None)
        for key, value in fixed.items():
            if key in seen:
                self.err(f"parameters.{key}", f"also varied in [{seen[key]}]")
            self.check_key(f"parameters.{key}", key, [value])
        needed = {v.partition(".")[0] for v in M.needed_variables(metrics)}
        for one, _ in self.distinct_bases():
            missing = sorted(needed - {b.name for b in one.blocks})
            if missing:
                self.err("metrics", f"the metrics read blocks {', '.join(missing)}, which "
                                    f"{one.file} does not have")

    def check_key(self, where, key, values):
        """Problems of one varied key and its values (None: random), in every base."""
        if kind_of(key)[0] == "scenario":
            if where.startswith("random"):
                self.err(where, "the base scenario cannot be random")
            return
        for one, one_path in self.distinct_bases():
            self.check_in(where, key, values, one, one_path)

    def check_in(self, where, key, values, base, scenario_path):
        kind, block, name = kind_of(key)
        blocks = {b.name: b for b in base.blocks}
        if kind == "experiment":
            if name not in {f.name for f in SETTINGS}:
                self.err(where, f"unknown experiment key {name!r} (allowed: "
                                f"{', '.join(f.name for f in SETTINGS)})")
            for v in values or ():
                self.check_setting(where, name, v)
        elif block not in blocks:
            self.err(where, f"no block named {block!r} in {base.file} (blocks: "
                            f"{', '.join(blocks)})")
        elif kind == "swap":
            for v in values or ():
                if not isinstance(v, str) or not v:
                    self.err(where, f"{v!r}: a swap takes FMU names (e.g. \"LESO\") or .fmu "
                                    "paths")
        else:  # a parameter: of the block's FMU (of every FMU a swap gives it)
            for fmu in {blocks[block].fmu, *self.swaps.get(block, ())}:
                self.check_parameter(where, blocks[block], fmu, name, scenario_path)

    def check_parameter(self, where, block, fmu, name, scenario_path):
        fpath = replace(block, fmu=fmu).fmu_path(scenario_path.parent, self.fmu_dir)
        try:
            iface = self.cache.interface(fpath)
        except Exception:  # reported with the run's check
            return
        var = iface.variables.get(name)
        if var is None or var.causality != "parameter":
            self.err(where, f"{iface.model_name} (block {block.name}) has no parameter "
                            f"{name!r} (parameters: {', '.join(iface.names('parameter'))})")

    # --------------------------------------------------------------- runs
    def runs(self, base, groups, experiment, fixed, metrics, threshold) -> list:
        made = []
        for index, (g, z, r) in enumerate(itertools.product(*groups)):
            values = {**g, **z, **r}
            run_base = self.bases[values[SCENARIO_KEY]][0] if SCENARIO_KEY in values else base
            made.append((values, apply(run_base, values, self.file, f"run {index}:",
                                       experiment, fixed)))
        if self.prepare is not None:
            self.prepare([sc for _, sc in made])
        hashes = FileHashes(self.fmu_dir, self.cache)
        return [Run(index, values, sc, run_key(sc, metrics, threshold, hashes.of(sc)))
                for index, (values, sc) in enumerate(made)]

    def check_runs(self, runs):
        for run in runs:
            try:
                check(run.scenario, self.cache, self.fmu_dir)
            except ScenarioError as exc:
                self.problems += [p for p in exc.problems if not p.warning]
        if self.problems:
            self.fail()
