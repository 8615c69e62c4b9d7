"""The FMI project's Reference-FMUs through this master, against their published results.

``TMR_REFERENCE_FMUS`` names a folder as ../shared/hosts/build-reference-fmus.sh leaves it:
``fmi2/*.fmu``, ``fmi3/*.fmu`` and ``src/<Model>/<Model>_out.csv`` (the results fmpy's
``simulate_fmu`` gives at the model's default step, with ``<Model>_in.csv`` where the model
takes inputs).  :func:`compare` runs one FMU as the only block of a scenario (its
DefaultExperiment; where that has no step, the step of the published results), every
output recorded at every step, and compares each column the published file has.
:func:`compare_with_inputs` runs an FMU fed by its ``_in.csv`` as a table block under Jacobi
(the inputs at t_k, as fmpy's ``Input`` sets them) against fmpy's own run.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np


def folder() -> Path | None:
    text = os.environ.get("TMR_REFERENCE_FMUS")
    return Path(text) if text else None


def fmus(root: Path) -> list[tuple[int, str, Path]]:
    """``(FMI version, model, path)`` of every Reference-FMU in the folder."""
    return [(v, p.stem, p) for v in (2, 3) for p in sorted((root / f"fmi{v}").glob("*.fmu"))]


@dataclass
class Outcome:
    version: int
    model: str
    result: str          # "equal", "differs", "refused", "failed", "no reference"
    columns: int = 0     # columns compared
    rows: int = 0
    largest: float = 0.0  # the largest difference of a numeric column
    note: str = ""


def _scenario(fmu: Path, step: float | None, table: Path | None = None, inputs=(),
              algorithm: str = "gauss-seidel"):
    from tmr_cosim.scenario import parse

    conns = ", ".join(f'"log.{n} -> m.{n}"' for n in inputs)
    text = (f'name = "ref"\nconnections = [{conns}]\n[experiment]\nalgorithm = "{algorithm}"\n'
            + (f"step = {step!r}\n" if step else "")
            + (f'[blocks.log]\ntable = "{table}"\n' if table else "")
            + f'[blocks.m]\nfmu = "{fmu}"\n')
    return parse(text, str(fmu.with_suffix(".toml")))


def _published_step(times) -> float | None:
    return float(times[1] - times[0]) if len(times) > 1 else None


def _compare_columns(ours, theirs, prefix="m.") -> tuple[int, float, list]:
    columns, largest, bad = 0, 0.0, []
    for name in theirs.dtype.names[1:]:
        col = prefix + name
        if col not in ours.dtype.names:
            continue
        columns += 1
        a, b = ours[col], theirs[name]
        if a.dtype.kind in "fiub" and b.dtype.kind in "fiub":
            diff = np.abs(a.astype(float) - b.astype(float))
            exact = np.array_equal(a.astype(object), b.astype(object))
            largest = max(largest, float(diff.max()) if len(diff) else 0.0)
            if not exact:
                bad.append(name)
        elif [str(x) for x in a] != [str(x) for x in b]:
            bad.append(name)
    return columns, largest, bad


def compare(version: int, model: str, fmu: Path, root: Path) -> Outcome:
    """One Reference-FMU against its published ``_out.csv``."""
    import tmr_cosim
    from tmr_cosim.fmu import FMUCache, UnsupportedFMU
    from tmr_cosim.results import read_results
    from tmr_cosim.scenario import ScenarioError

    published = root / "src" / model / f"{model}_out.csv"
    try:
        FMUCache().interface(fmu)
    except UnsupportedFMU as exc:
        return Outcome(version, model, "refused", note=str(exc))
    theirs = read_results(published)
    iface = FMUCache().interface(fmu)
    if not set(theirs.dtype.names[1:]) & set(iface.names("output")):
        return Outcome(version, model, "no reference",
                       note=f"its published {published.name} holds none of its outputs "
                            f"({', '.join(theirs.dtype.names[1:])})")
    de = iface.default_experiment
    step = None if de is not None and de.stepSize else _published_step(theirs["time"])
    try:
        run = tmr_cosim.simulate(_scenario(fmu, step), build=False)
    except ScenarioError as exc:  # refused by the check, before a step (arrays)
        why = str(exc).splitlines()[-1].split("error: ", 1)[-1]
        return Outcome(version, model, "refused" if "records scalars only" in why else
                       "failed", note=why)
    except tmr_cosim.RunError as exc:
        return Outcome(version, model, "failed", note=str(exc).splitlines()[-1])
    ours = run.data
    arrays = [v.name for v in iface.variables.values()
              if v.causality == "output" and v.dimensions]
    columns, largest, bad = _compare_columns(ours, theirs)
    note = f"array outputs not recorded: {', '.join(arrays)}" if arrays else ""
    if run.terminated is not None:
        note = f"ends the run at t = {run.terminated.time:g} s"
    if len(ours) != len(theirs) or not np.array_equal(ours["time"], theirs["time"]):
        return Outcome(version, model, "differs", columns, len(ours), largest,
                       f"{len(ours)} rows, published {len(theirs)}")
    return Outcome(version, model, "differs" if bad else "equal", columns, len(ours), largest,
                   note if not bad else f"differs in {', '.join(bad)}")


def compare_with_inputs(version: int, model: str, fmu: Path, root: Path) -> Outcome | None:
    """An FMU fed by its ``_in.csv`` (a table block, Jacobi) against fmpy's ``simulate_fmu``
    with the same inputs; None where the model has no input file."""
    import tmr_cosim
    from fmpy import simulate_fmu
    from fmpy.util import read_csv

    table = root / "src" / model / f"{model}_in.csv"
    if not table.is_file():
        return None
    names = table.read_text().splitlines()[0].split(",")[1:]
    from tmr_cosim.fmu import FMUCache

    iface = FMUCache().interface(fmu)
    names = [n for n in names if n in iface.variables]
    theirs_in = read_csv(str(table))
    published = tmr_cosim.results.read_results(root / "src" / model / f"{model}_out.csv")
    step = _published_step(published["time"])
    run = tmr_cosim.simulate(_scenario(fmu, step, table, names, "jacobi"), build=False)
    import warnings

    import contextlib
    import io

    with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
        warnings.simplefilter("ignore")  # fmpy prints its inputs' warnings to stdout
        theirs = simulate_fmu(str(fmu), input=theirs_in, output_interval=step)
    columns, largest, bad = _compare_columns(run.data, theirs)
    note = "fed by its _in.csv as a table block, Jacobi, against fmpy with the same input"
    if bad:
        note += f"; differs in {', '.join(bad)}"
    return Outcome(version, f"{model} (with {model}_in.csv)", "differs" if bad else "equal",
                   columns, len(run.data), largest, note)


#: how the master integrates a Reference-FMU's Model Exchange interface, and fmpy's twin
ME_WAYS = {
    "euler": ('solver = { method = "euler" }', dict(solver="Euler")),
    "cvode": ('solver = { method = "cvode", rtol = 1e-6 }', dict(solver="CVode",
                                                                 relative_tolerance=1e-6)),
    "one ODE (cvode)": (None, dict(solver="CVode", relative_tolerance=1e-6)),
}


def _me_scenario(fmu: Path, step: float, stop: float, way: str):
    from tmr_cosim.scenario import parse

    block, _ = ME_WAYS[way]
    ode = 'ode_solver = "cvode"\node_rtol = 1e-6\node_atol = 1e-6\n' if block is None else ""
    text = (f'name = "ref_me"\nconnections = []\n[experiment]\nstep = {step!r}\n'
            f"stop = {stop!r}\n{ode}"
            f'[blocks.m]\nfmu = "{fmu}"\ninterface = "me"\n' + (f"{block}\n" if block else ""))
    return parse(text, str(fmu.with_suffix(".toml")))


def compare_me(model: str, fmu: Path, root: Path, way: str, version: int = 2) -> Outcome | None:
    """An FMI ``version`` Reference-FMU's Model Exchange interface through the master (``way``: a
    key of :data:`ME_WAYS`) against fmpy's ``simulate_fmu(fmi_type="ModelExchange")`` with the
    same solver, step and stop (events not recorded apart); None where it has no ME
    interface.  The note gives the largest difference to the published ``_out.csv`` too."""
    import contextlib
    import io
    import warnings

    import tmr_cosim
    from fmpy import simulate_fmu
    from tmr_cosim.fmu import FMUCache, UnsupportedFMU
    from tmr_cosim.results import read_results
    from tmr_cosim.scenario import ScenarioError

    try:
        iface = FMUCache().interface(fmu, "me")
    except UnsupportedFMU:
        return None
    published = read_results(root / "src" / model / f"{model}_out.csv")
    if not set(published.dtype.names[1:]) & set(iface.names("output")):
        return Outcome(version, model, "no reference")
    de = iface.default_experiment
    step = float(de.stepSize) if de is not None and de.stepSize else \
        _published_step(published["time"])
    stop = float(published["time"][-1])
    try:
        run = tmr_cosim.simulate(_me_scenario(fmu, step, stop, way), build=False)
    except ScenarioError as exc:
        return Outcome(version, model, "refused", note=str(exc).splitlines()[-1])
    except tmr_cosim.RunError as exc:
        return Outcome(version, model, "failed", note=str(exc).splitlines()[0])
    _, options = ME_WAYS[way]
    with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
        warnings.simplefilter("ignore")
        theirs = simulate_fmu(str(fmu), fmi_type="ModelExchange", step_size=step,
                              stop_time=stop, output_interval=step, record_events=False,
                              **options)
    ours = run.data
    n = min(len(ours), len(theirs))
    columns, largest, bad = _compare_columns(ours[:n], theirs[:n])
    _, to_published, _ = _compare_columns(ours[:min(n, len(published))],
                                          published[:min(n, len(published))])
    note = f"largest difference to the published results {to_published:.3g}"
    if len(ours) != len(theirs):
        note += f"; {len(ours)} rows, fmpy {len(theirs)}"
    return Outcome(version, model, "equal" if not bad else "differs", columns, n, largest,
                   note)
