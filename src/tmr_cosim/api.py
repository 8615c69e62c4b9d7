"""The Python API: what the command line does, for notebooks and scripts.

The CLI (:mod:`tmr_cosim.cli`) is built on these functions; they print nothing unless asked
(``progress=True``), write files only where ``out`` is given, and raise the same typed
exceptions that the CLI turns into one line (:class:`~tmr_cosim.scenario.ScenarioError`,
:class:`~tmr_cosim.master.RunError`, :class:`~tmr_cosim.fmu.FMUCallError`,
:class:`~tmr_cosim.build.BuildError`)::

    import tmr_cosim
    run = tmr_cosim.simulate("paper", stop_time=5, swap={"observer": "LESO"}, metrics=True)
    run.data["time"], run.data["robot.v"]          # a numpy structured array, as fmpy gives
    run.metrics["iae_znn_v"]

``scenario`` is a built-in scenario's name (``"paper"``: see :func:`scenarios`), a path to a
TOML scenario or an SSP package, or a :class:`~tmr_cosim.scenario.Scenario`.  ``swap`` maps a
block to an FMU (a block name such as ``"LESO"``, or a path to an ``.fmu``), ``set`` maps
``"block.parameter"`` to a value; the experiment keywords are those of
:class:`~tmr_cosim.scenario.Experiment` (``start_time``, ``stop_time``, ``step_size``,
``output_interval``, ``algorithm``, ``input_interpolation``).  All of them go through the one
override applier (:meth:`Scenario.apply`), with the checks and messages a scenario file gets.
"""
from __future__ import annotations

import os

from dataclasses import dataclass, field
from pathlib import Path

from . import locations
from .api_args import _integrals, _mapping, _metric_names, _number
from .scenario import BY_API, SETTINGS, Override, Scenario

#: the ``file`` of a problem caused by an argument of these functions
ARGUMENTS = "arguments"


def said(api: str, cli: str) -> tuple:
    """Where a problem comes from, in the caller's words: ``("arguments", "swap observer=
    'LESOO'")`` for a Python caller, ``("command line", "--swap observer=LESOO")`` where the
    CLI speaks (:func:`tmr_cosim.outdir.speak_as_cli`)."""
    from .outdir import WORDS
    from .scenario import COMMAND_LINE

    return (COMMAND_LINE, cli) if WORDS["cli"] else (ARGUMENTS, api)


@dataclass
class Result:
    """One run: ``data`` (the recorded rows: ``time`` then ``block.port``, a numpy structured
    array; read from ``out/results.csv`` on first use where the run wrote one), ``metrics``
    (with ``metrics=``), ``integrals`` (with ``integrals=``), ``record`` (what run.json holds:
    status, order, rows, wall time, provenance), the resolved ``scenario``, the ``warnings`` of
    its check and the output folder ``out`` (``None`` when nothing was written)."""

    run: object = field(repr=False)
    metrics: dict
    integrals: dict
    record: dict
    scenario: Scenario
    warnings: list = field(default_factory=list)
    out: Path | None = None
    #: the blocks built first (missing or stale), with ``build=True``
    built: list = field(default_factory=list)

    @property
    def data(self):
        if getattr(self, "_data", None) is None:
            self._data = self.run.load()
        return self._data

    @property
    def results(self) -> Path | None:
        """``out/results.csv``, or ``None``."""
        return self.run.results

    @property
    def terminated(self):
        """Where an FMU ended the simulation (``.block``, ``.time``), or ``None``: the run then
        ended there, cleanly, with the rows up to it (``record["status"]`` is ``"ended"``;
        ``"terminated"`` is a SIGTERM's)."""
        return self.run.terminated

    def __getitem__(self, name):
        return self.data[name]

    @property
    def columns(self) -> tuple:
        return self.data.dtype.names

    def to_pandas(self):
        """The rows as a pandas DataFrame indexed by time (needs pandas)."""
        try:
            import pandas as pd
        except ImportError:
            raise ImportError("to_pandas needs pandas (pip install pandas); Result.data is a "
                              "numpy structured array") from None
        return pd.DataFrame(self.data).set_index("time")


@dataclass
class Comparison:
    """Variants of one block: ``indices[label]`` are the paper's Table 4 indices of each run
    (``{"znn": {"IAE_v", ...}, "estimation": {...}}``), ``runs[label]`` its :class:`Result`,
    ``table`` the text table the CLI prints (with the paper's values where it has them)."""

    block: str
    indices: dict
    runs: dict
    table: str
    out: Path | None = None
    #: what the checks of the variants say once (a no_feedthrough a variant ignores)
    notes: list = field(default_factory=list)
    #: the blocks built first (missing or stale)
    built: list = field(default_factory=list)
    #: the variants not in the table, each with why: ``{label: "failed: ..."}`` (the run
    #: stopped; its rows so far are in its folder) or ``"not scored: ..."`` (an FMU ended the
    #: simulation early); the CLI then exits with status 1
    failed: dict = field(default_factory=dict)


def scenarios() -> list[str]:
    """The names of the built-in scenarios."""
    return locations.builtin_names("scenarios")


def _overrides(swap, set, settings, no_feedthrough=None) -> list:
    out = []
    swap = _mapping(swap, "swap", "{'observer': 'LESO'}")
    set = _mapping(set, "set", "{'controller.gamma': 150}")
    no_feedthrough = _mapping(no_feedthrough, "no_feedthrough", "{'observer': '*'}")
    for block, outputs in no_feedthrough.items():
        outputs = [outputs] if isinstance(outputs, str) else list(outputs)
        out.append(Override("no_feedthrough", block, None, outputs,
                            said(f"no_feedthrough {block}={outputs!r}",
                                 f"--no-feedthrough {block}={','.join(outputs)}")))
    for block, fmu in swap.items():
        fmu = str(fmu)
        if fmu.lower().endswith(".fmu"):  # a path: from the current folder
            fmu = str(Path(fmu).expanduser().absolute())
        out.append(Override("swap", block, None, fmu,
                            said(f"swap {block}={fmu!r}", f"--swap {block}={fmu}")))
    for target, value in set.items():
        value = _number(value)
        block, _, name = str(target).partition(".")
        out.append(Override("set", block, name or None, value,
                            said(f"set {target}={value!r}", f"--set {target}={value}")))
    for key, value in settings.items():
        if value is None:
            continue
        if key not in BY_API:
            raise TypeError(f"unknown keyword {key!r} (the experiment keywords are "
                            f"{', '.join(f.metadata['api'] for f in SETTINGS)})")
        out.append(Override("experiment", None, BY_API[key], value,
                            (ARGUMENTS, f"{key}={value!r}")))
    return out


def load_scenario(scenario, *, swap=None, set=None, no_feedthrough=None, fmi_version=None,
                  **settings) -> Scenario:
    """The scenario (see the module docstring) with ``swap``, ``set``, ``no_feedthrough``
    (``{"observer": ["v_hat", ...]}``: outputs of an FMU that declares no dependencies that
    depend on none of its inputs, see docs/own-block.md), ``fmi_version`` (2 or 3: the
    built-in blocks' FMUs of that standard, unless a block says) and the experiment keywords
    applied; nothing is checked against the FMUs yet (see :func:`validate`)."""
    from .load import read

    from .scenario import Problem, ScenarioError

    if not isinstance(scenario, (Scenario, str, os.PathLike)):
        raise TypeError("the scenario is a built-in name ('paper'), a path to a .toml or .ssp "
                        f"file, or a Scenario, not {type(scenario).__name__} {scenario!r}")
    sc = scenario if isinstance(scenario, Scenario) else read(scenario)
    sc = sc.with_fmi_version(fmi_version, said(f"fmi_version={fmi_version!r}",
                                               f"--fmi-version {fmi_version}"))
    overrides = _overrides(swap, set, settings, no_feedthrough)
    bad = [o for o in overrides if o.kind == "set" and not o.name]
    if bad:
        raise ScenarioError([Problem(*o.origin, "expected 'block.parameter'") for o in bad])
    note = ""
    if swap:
        note = "[swapped: " + ", ".join(f"{b} = {f}" for b, f in swap.items()) + "]"
    return sc.apply(overrides, note)


def build_fmus(names=None, *, fmu_dir=None, runtime=None, quiet=True, fmi_version="2") -> list:
    """Build the named block FMUs (default: all) into ``fmu_dir`` (default: fmus/ of the
    checkout, else ``$TMR_FMU_DIR`` or the per-user cache); return their paths.
    ``fmi_version``: ``"2"`` (FMI 2.0), ``"3"`` (FMI 3.0, into ``fmu_dir/fmi3/``) or
    ``"both"``."""
    from .build import build

    return build(names, Path(fmu_dir) if fmu_dir else None, quiet=quiet, runtime=runtime,
                 fmi_version=str(fmi_version))


def ensure_fmus(sc: Scenario, fmu_dir=None) -> list[str]:
    """Build, in a child process, the blocks of ``sc`` that are missing or stale; their
    names."""
    from .build import ensure_built

    known = set(locations.block_names())
    built = []
    for version in ("2", "3"):  # fmus/ and fmus/fmi3/ (a block's fmi_version)
        names = sorted({b.fmu for b in sc.blocks if b.fmu in known and
                        (b.fmi_version or "2") == version})
        if names:
            built += ensure_built(names, dest=fmu_dir, quiet=True, fmi_version=version)
    return built


def validate(scenario, *, swap=None, set=None, no_feedthrough=None, fmu_dir=None, build=True,
             **settings):
    """Check the scenario against its FMUs (building missing blocks first, unless
    ``build=False``); return the :class:`~tmr_cosim.scenario.Checked` record (stepping
    order, interfaces, warnings) or raise a :class:`ScenarioError` with every problem."""
    from .fmu import FMUCache
    from .scenario import check

    sc = load_scenario(scenario, swap=swap, set=set, no_feedthrough=no_feedthrough, **settings)
    if build:
        ensure_fmus(sc, fmu_dir)
    cache = FMUCache()
    try:
        return check(sc, cache, fmu_dir)
    finally:
        cache.cleanup()


def simulate(scenario, *, swap=None, set=None, no_feedthrough=None, start_time=None,
             stop_time=None,
             step_size=None, output_interval=None, algorithm=None, input_interpolation=None,
             metrics=False, integrals=None, out=None, force=False, fmu_dir=None,
             progress=False, log=False, build=True, provenance=None, step_tolerance=None,
             step_min=None, step_max=None, fmi_version=None, ode_solver=None, ode_rtol=None,
             ode_atol=None, ode_max_step=None) -> Result:
    """Run a scenario once and return its :class:`Result`.

    ``metrics``: ``True`` for the default per-run metrics (Table 4's IAE and ITAE, Table 5's
    settling times, position errors, peak torques: see :mod:`tmr_cosim.metrics`), or a list of
    their names.  ``integrals``: ``{name: ("block.port", "block.port" or None)}``, errors
    integrated at every step.  ``out``: a folder for results.csv, scenario.toml and run.json
    (an earlier run's results there are refused unless ``force``); without it nothing is
    written and the rows are kept in memory.  ``progress`` prints a progress line, ``log`` the
    FMUs' messages.  The data are the same bits as the CLI's results.csv.  ``step_tolerance``
    (with ``step_min``, ``step_max``) turns on the step control (docs/master.md).
    ``fmi_version``: 2 or 3, the built-in blocks' FMUs of that standard.  ``ode_solver``
    (with ``ode_rtol``, ``ode_atol``, ``ode_max_step``): the blocks that run as Model Exchange
    as one ODE under that solver ("RK45", ..., "cvode"; docs/master.md, "Model Exchange
    blocks").
    """
    from .fmu import FMUCache
    from .master import Execution
    from .metrics import defaults_for
    from .scenario import check

    sc = load_scenario(scenario, swap=swap, set=set, no_feedthrough=no_feedthrough,
                       fmi_version=fmi_version, start_time=start_time,
                       stop_time=stop_time, step_size=step_size,
                       output_interval=output_interval, algorithm=algorithm,
                       input_interpolation=input_interpolation, step_tolerance=step_tolerance,
                       step_min=step_min, step_max=step_max, ode_solver=ode_solver,
                       ode_rtol=ode_rtol, ode_atol=ode_atol, ode_max_step=ode_max_step)
    built = ensure_fmus(sc, fmu_dir) if build else []
    names = _metric_names(metrics, defaults_for(b.name for b in sc.blocks))
    integrals = _integrals(integrals)
    cache = FMUCache()
    try:
        checked = check(sc, cache, fmu_dir)
        run = Execution(checked, out, cache=cache, quiet=not progress, echo_log=log,
                        integrals=integrals, provenance=provenance, overwrite=force,
                        metrics=names or None).run()
    finally:
        cache.cleanup()
    return Result(run, run.metrics, run.integrals, run.meta, checked.scenario,
                  [str(w) for w in checked.warnings], Path(out) if out is not None else None,
                  built)


def compare(scenario, swap: dict, *, out=None, force=False, progress=False, **options) -> Comparison:
    """Run the scenario once per variant of one block, ``swap={"observer": ["FTESO", "LESO",
    "FESO"]}``, and return the paper's Table 4 indices of each (trapezoid rule over every
    communication step) in a :class:`Comparison`.  ``options``: those of :func:`simulate`.  With ``out``,
    each run goes to ``out/<variant>`` and the table to ``out/indices.txt`` (an earlier
    comparison there is refused unless ``force``)."""
    from .master import RunError
    from .outdir import RunFolder, write_text
    from .paper_model import (PAPER_TABLE4, format_indices_table, indices_from_integrals,
                              table4_integrals)

    block, variants = _variants(swap)
    set_ = options.pop("set", None)
    say = print if progress else (lambda *a, **k: None)
    base = _lenient(load_scenario(scenario, no_feedthrough=options.pop("no_feedthrough", None),
                                  fmi_version=options.pop("fmi_version", None)),
                    block)
    notes, built = _check_variants(base, block, variants, set_, options)
    options["build"] = False  # built by the checks

    labels = variant_labels(block, variants)

    def run_all():
        indices, runs, failed = {}, {}, {}
        for fmu, label in zip(variants, labels):
            say(f"running with {block} = {fmu} ...")
            try:
                run = simulate(base, swap={block: fmu}, set=set_,
                               integrals=table4_integrals(block),
                               out=Path(out) / label if out is not None else None,
                               force=force, progress=progress, **options)
            except RunError as exc:  # the others still run, and are scored
                failed[label] = "failed: " + exc.message.splitlines()[0]
                continue
            runs[label] = run
            if run.run.terminated is not None:  # not scored over a span the others passed
                failed[label] = f"not scored: {run.run.terminated}"
                continue
            indices[label] = indices_from_integrals(run.integrals)
        table = format_indices_table(indices, {k: v for k, v in PAPER_TABLE4.items()
                                               if k in indices}, failed)
        if out is not None:
            write_text(Path(out) / "indices.txt", format_indices_table(indices, None, failed)
                       + "\n")
        return Comparison(block, indices, runs, table, Path(out) if out is not None else None,
                          notes, built, failed)

    if out is None:
        return run_all()
    with RunFolder(Path(out), force=force, markers=("indices.txt",), kind="compare"):
        return run_all()


def variant_labels(block: str, variants) -> list:
    """A distinct label for each variant of a comparison (its table column and its folder):
    a block name as it is, an FMU path its file's stem, the stem with its folder's name where
    two stems clash (``LESO`` and ``other-LESO``), a number after that where they still do.
    A variant given twice is refused (``ScenarioError``) before anything runs."""
    from .scenario import Problem, ScenarioError

    # an FMU path as the file it names; a block name as it is
    files = [Path(str(v)).expanduser().resolve() if str(v).lower().endswith(".fmu") else None
             for v in variants]
    seen = set()
    for v, f in zip(variants, files):
        if (f or str(v)) in seen:
            raise ScenarioError([Problem(*said(f"swap {block}", f"--swap {block}"),
                                         f"{v} is given twice "
                                         "(each variant once)")])
        seen.add(f or str(v))
    stems = [Path(str(v)).stem if f else str(v) for v, f in zip(variants, files)]
    labels = []
    for f, stem in zip(files, stems):
        label = stem
        if stems.count(stem) > 1 and f:
            label = f"{f.parent.name}-{stem}"
        n = 2
        while label in labels:
            label, n = f"{stem}-{n}", n + 1
        labels.append(label)
    return labels


def _lenient(sc: Scenario, block: str) -> Scenario:
    """The scenario with ``block``'s no_feedthrough as a comparison means it: for the variants
    that declare no dependencies (ignored, with a note, where a variant declares them)."""
    from dataclasses import replace

    if block not in {b.name for b in sc.blocks}:
        return sc
    b = sc.block(block)
    if not b.no_feedthrough:
        return sc
    return replace(sc, blocks=tuple(replace(x, no_feedthrough_lenient=True) if x is b else x
                                    for x in sc.blocks))


def _check_variants(base, block, variants, set_, options):
    """Every variant of a comparison checked against its FMUs before any runs: all their
    problems in one :class:`ScenarioError`."""
    from .scenario import ScenarioError

    settings = {k: v for k, v in options.items() if k in BY_API}
    problems, notes, built = [], [], []
    for fmu in variants:
        try:
            sc = load_scenario(base, swap={block: fmu}, set=set_, **settings)
            if options.get("build", True):
                built += [n for n in ensure_fmus(sc, options.get("fmu_dir")) if n not in built]
            checked = validate(sc, fmu_dir=options.get("fmu_dir"), build=False)
        except ScenarioError as exc:
            problems += [p for p in exc.problems if p not in problems]
            continue
        notes += [n for n in checked.notes if "no_feedthrough" in n and n not in notes]
    if [p for p in problems if not p.warning]:
        raise ScenarioError(problems, f"the comparison of {len(variants)} variants of {block}")
    return notes, built


class SweepResult(list):
    """The rows of ``sweep.csv``, one dict per run, numbers as numbers (the index an int,
    metrics and numeric values floats, a metric that has no value ``None``), with the run's
    ``summary`` (runs, skipped, ran, failed, wall_time_s), ``table`` (the path of sweep.csv)
    and ``figures`` (sweep.png, where drawn)."""

    def __init__(self, rows, summary=None, table=None, figures=()):
        super().__init__(rows)
        self.summary, self.table, self.figures = dict(summary or {}), table, list(figures)

    @property
    def rows(self) -> list:
        return list(self)


def _variants(swap) -> tuple:
    """compare's ``(block, [variants])``, or the one-line refusal of what it was given."""
    from .scenario import Problem, ScenarioError

    if not isinstance(swap, dict) or len(swap) != 1:
        given = (f"a dict of {len(swap)} blocks" if isinstance(swap, dict) else
                 f"the {type(swap).__name__} {_short(swap)}")
        raise ScenarioError([Problem(ARGUMENTS, "swap", "compare varies one block: give it "
                                     "and its variants as a dict of one entry, such as "
                                     f"{{'observer': ['FTESO', 'LESO']}}, not {given}")])
    (block, variants), = swap.items()
    variants = [variants] if isinstance(variants, (str, Path)) else list(variants)
    if not variants:
        raise ScenarioError([Problem(*said(f"swap {block}", f"--swap {block}="),
                                     "no variants given")])
    return block, variants


def _short(value, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _typed_cell(key: str, text):
    if text is None or text == "":
        return None
    if key in ("key", "status", "error"):
        return text
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def load_sweep(sweep, *, stop_time=None, fmu_dir=None, build=True, fmi_version=None):
    """The checked sweep file (a built-in sweep's name, or a path), every run's scenario
    checked against its FMUs (built first, unless ``build=False``; FMI 2.0 and 3.0 ones);
    nothing is run.  ``fmi_version`` (2 or 3): the built-in blocks as FMUs of that
    standard."""
    from .build import ensure_built
    from .sweep import load

    def build_blocks(scenarios):  # the built-in blocks the runs use, of their standard
        known, wanted = set(locations.block_names()), {"2": set(), "3": set()}
        for scenario in scenarios:
            for b in scenario.blocks:
                if b.fmu in known:
                    wanted[b.fmi_version or "2"].add(b.fmu)
        for version, names in wanted.items():
            if names:
                ensure_built(sorted(names), dest=fmu_dir, quiet=True, fmi_version=version)

    return load(sweep, stop=stop_time, fmu_dir=fmu_dir, fmi_version=fmi_version,
                prepare=build_blocks if build else None)


def run_sweep(sweep, *, out=None, workers=None, scheduler=None, stop_time=None,
              keep_runs=False, fmu_dir=None, progress=False, force=False,
              plots=False, fmi_version=None) -> SweepResult:
    """Run a sweep file (a built-in sweep's name such as ``"observers"``, or a path) on Dask,
    writing ``out/sweep.csv`` (default ``out/<sweep name>``) as runs finish (the same call
    again resumes), and ``sweep.png`` with ``plots=True``; return its rows
    (:class:`SweepResult`).  Run from a script, the call needs no ``if __name__ ==
    "__main__":`` guard: the workers do not import the script."""
    from .sweep import plot_sweep, read_table
    from .sweep import run_sweep as _run

    spec = load_sweep(sweep, stop_time=stop_time, fmu_dir=fmu_dir, fmi_version=fmi_version)
    out = Path(out) if out is not None else Path("out") / spec.name
    summary = _run(spec, out, workers=workers, scheduler=scheduler, keep_runs=keep_runs,
                   quiet=not progress, fmu_dir=fmu_dir, force=force)
    rows = read_table(out / "sweep.csv")
    figures = plot_sweep(spec, rows, out) if plots else []
    return SweepResult([{k: _typed_cell(k, v) for k, v in r.items()} for r in rows], summary,
                       out / "sweep.csv", figures)
