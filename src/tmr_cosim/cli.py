"""``tmr-cosim``: build the FMUs, check and run scenarios, compare observers, plot results."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import __version__


def _add_run_options(p):
    p.add_argument("--start-time", type=float, metavar="T", help="start time [s] (default: "
                   "the scenario's)")
    p.add_argument("--stop-time", type=float, metavar="T", help="stop time [s] (default: the "
                   "scenario's)")
    p.add_argument("--step-size", type=float, metavar="H", help="communication step [s]")
    p.add_argument("--output-interval", type=float, metavar="DT",
                   help="recording interval [s], a multiple of the step")
    p.add_argument("--set", action="append", default=[], metavar="INSTANCE.PARAM=VALUE",
                   help="set a parameter (repeatable), e.g. --set robot.x0=1.0")
    p.add_argument("--algorithm", choices=["gauss-seidel", "jacobi"],
                   help="coupling algorithm (default: the scenario's, normally gauss-seidel)")
    _add_interpolation(p)
    p.add_argument("--out", metavar="DIR", help="output folder (default: out/<scenario name>); "
                   "a folder with an earlier run's results is refused unless --force")
    p.add_argument("--force", action="store_true",
                   help="replace the results of an earlier run in the output folder")
    p.add_argument("--no-plots", action="store_true", help="write results only")
    p.add_argument("--metrics", action="store_true",
                   help="sum the per-run metrics at every step (Table 4's IAE and ITAE, Table "
                        "5's settling times, position errors, peak torques) into run.json")
    p.add_argument("--pdf", action="store_true", help="also write the plots as PDF")
    p.add_argument("--quiet", action="store_true",
                   help="print nothing but errors (no progress, no summary)")
    p.add_argument("--log", action="store_true", help="print the FMUs' log messages")


def _add_interpolation(p):
    p.add_argument("--input-interpolation", choices=["linear", "none"],
                   help="inputs of FMUs that can interpolate them: linear (follow the line "
                        "through their sources' values; the default) or none (held over a step)")


def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="tmr-cosim",
        description="FMI 2.0 co-simulation of a tracked mobile robot with an FTESO-based "
                    "FXZNN controller (block FMUs built with PythonFMU, master on fmpy).")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("build", help="build the block FMUs into fmus/",
                       description="Build the block FMUs (the same as python build_fmus.py).")
    p.add_argument("names", nargs="*", metavar="BLOCK", help="blocks to build (default: all)")
    p.add_argument("--dest", help="output folder (default: fmus/)")
    p.add_argument("--quiet", action="store_true", help="print nothing on success")
    p.add_argument("--runtime", choices=["auto", "tmr", "stock"],
                   help="the FMI runtime inside the FMUs: tmr (the project's tmr-fmi2), stock "
                        "(PythonFMU's binary) or auto (tmr where a C compiler is found; the "
                        "default, or $TMR_FMI_RUNTIME)")

    p = sub.add_parser("validate", help="check a scenario, print the stepping order",
                       description="Check a scenario against its FMUs and print the stepping "
                                   "order and which value each input sees. Nothing is run.")
    p.add_argument("scenario", help="scenario: a TOML file or an SSP package (.ssp)")
    p.add_argument("--swap", action="append", default=[], metavar="INSTANCE=FMU",
                   help="replace a block's FMU (repeatable), e.g. --swap observer=LESO")
    p.add_argument("--set", action="append", default=[], metavar="INSTANCE.PARAM=VALUE",
                   help="set a parameter (repeatable), e.g. --set robot.x0=1.0")
    p.add_argument("--algorithm", choices=["gauss-seidel", "jacobi"],
                   help="coupling algorithm (default: the scenario's)")
    _add_interpolation(p)

    p = sub.add_parser("run", help="run a scenario: results.csv, the resolved scenario, plots",
                       description="Run a scenario. Writes DIR/results.csv, DIR/scenario.toml "
                                   "(the resolved scenario, to repeat the run exactly), "
                                   "DIR/run.json and the plots. Builds missing or stale FMUs "
                                   "first.")
    p.add_argument("scenario", help="scenario: a TOML file or an SSP package (.ssp)")
    p.add_argument("--swap", action="append", default=[], metavar="INSTANCE=FMU",
                   help="replace a block's FMU (repeatable), e.g. --swap observer=LESO")
    _add_run_options(p)

    p = sub.add_parser("compare", help="run variants of a scenario and tabulate the indices",
                       description="Run the scenario once per FMU given to --swap and print "
                                   "the paper's Table 4 indices (IAE and ITAE of the ZNN errors "
                                   "and of the velocity estimation errors), with overlay plots.")
    p.add_argument("scenario", help="scenario: a TOML file or an SSP package (.ssp)")
    p.add_argument("--swap", required=True, metavar="INSTANCE=FMU,FMU,...",
                   help="e.g. --swap observer=FTESO,LESO,FESO")
    _add_run_options(p)

    p = sub.add_parser("info", help="ports, units, parameters and defaults of one FMU",
                       description="Describe one FMU: a block name (e.g. TrackedRobot) or a "
                                   "path to an .fmu file.")
    p.add_argument("fmu")

    p = sub.add_parser("paper", help="recompute the paper's Tables 4 and 5, a step-size study "
                       "and the figures into a report folder",
                       description="Run the co-simulation and the continuous-time loop for "
                                   "FTESO, LESO, FESO (noise-free) and FTESO (noisy), the "
                                   "step-size study, and write DIR/report.md with the tables "
                                   "beside the paper's, DIR/figures and DIR/data.json. The full "
                                   "120 s runs take about an hour on two cores.")
    p.add_argument("--stop-time", "--stop", dest="stop", type=float, default=120.0,
                   metavar="T", help="simulated seconds of each run (default 120, the paper's)")
    p.add_argument("--study-stop", type=float, default=1.0, metavar="S",
                   help="simulated seconds of the step-size study runs (default 1)")
    p.add_argument("--out", default="out/paper_report", metavar="DIR",
                   help="report folder (default out/paper_report)")
    p.add_argument("--force", action="store_true", help="replace an earlier report there")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    _add_interpolation(p)

    p = sub.add_parser("study", help="step-size study: sampled loop against the continuous loop",
                       description="Run the sampled loop (the co-simulation's exact semantics, "
                                   "without FMI) at each communication step, with held and "
                                   "with interpolated inputs, against the continuous-time loop: "
                                   "the largest difference per signal, the observed order of "
                                   "convergence and the largest stable step of each coupling.")
    p.add_argument("scenario", help="a paper-shaped scenario TOML file (the paper's instance "
                                    "names)")
    p.add_argument("--steps", default="1e-3,5e-4,2.5e-4,1e-4,5e-5,2.5e-5",
                   help="comma-separated communication steps [s] (each must divide 1 ms)")
    p.add_argument("--stop-time", type=float, default=1.0, metavar="T",
                   help="simulated seconds of each run (default 1)")
    _add_interpolation(p)

    p = sub.add_parser("sweep", help="many runs of a scenario (grid, zip, Monte-Carlo) on Dask",
                       description="Run a sweep file (sweeps/*.toml): a base scenario and what "
                                   "varies (a grid, lists taken together, seeded random "
                                   "samples), one Dask task per run, on a local cluster or an "
                                   "existing scheduler. Writes DIR/sweep.csv as runs finish "
                                   "(the same command again resumes) and DIR/sweep.png.")
    p.add_argument("sweep", help="a sweep file (TOML)")
    p.add_argument("--workers", type=int, metavar="N",
                   help="worker processes of the local cluster, one thread each (default: "
                        "the machine's cores)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="an existing Dask scheduler (nothing local is started)")
    p.add_argument("--out", metavar="DIR", help="output folder (default: out/<sweep name>)")
    p.add_argument("--stop-time", type=float, metavar="T", help="stop time of every run [s]")
    p.add_argument("--keep-runs", action="store_true",
                   help="keep each run's results folder under DIR/runs/")
    p.add_argument("--dry-run", action="store_true",
                   help="check the sweep and print its runs, without running anything")
    p.add_argument("--no-plots", action="store_true", help="no sweep.png")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")

    p = sub.add_parser("export-ssp", help="write a scenario as an SSP 1.0 package",
                       description="Write SCENARIO (TOML or SSP) as an SSP 1.0 package: "
                                   "SystemStructure.ssd and the FMUs under resources/, with the "
                                   "annotations libcosim and OMSimulator read.")
    p.add_argument("scenario")
    p.add_argument("output", help="the .ssp file to write")
    p.add_argument("--swap", action="append", default=[], metavar="INSTANCE=FMU")
    p.add_argument("--set", action="append", default=[], metavar="INSTANCE.PARAM=VALUE")

    sub.add_parser("host-env", help="optional settings for FMI hosts (none are needed)",
                   description="No host needs settings for these FMUs: they find a Python "
                               "themselves.  This prints the one optional setting, "
                               "TMR_FMI2_PYTHON, that makes them start the interpreter running "
                               "this command in a host that has no Python of its own.")

    p = sub.add_parser("plot", help="draw the paper's figures from a results file",
                       description="Draw the figures (trajectory, pose, velocities, "
                                   "disturbances, torques, errors) from a results.csv written "
                                   "by run, compare or paper.")
    p.add_argument("results", help="a results.csv of this tool")
    p.add_argument("--out", metavar="DIR", help="folder for the figures (default: beside it)")
    p.add_argument("--pdf", action="store_true", help="also write PDF")

    p = sub.add_parser("animate", help="a GIF (or MP4) of the robot following the figure eight",
                       description="Write an animation of the robot (its body between two "
                                   "tracks) following the figure eight, with the reference "
                                   "point it chases, from a results.csv.")
    p.add_argument("results", help="a results.csv of this tool")
    p.add_argument("--out", metavar="FILE",
                   help="the .gif or .mp4 to write (default: animation.gif beside the results)")
    p.add_argument("--fps", type=int, default=20, help="frames per second (default 20)")
    p.add_argument("--duration", type=float, default=10.0, metavar="S",
                   help="seconds of animation covering the whole run (default 10)")
    p.add_argument("--scale", type=float, default=4.0,
                   help="how many times its size the robot is drawn (default 4)")
    return parser


# ----------------------------------------------------------------- commands
def _load(args, swap=()):
    from .load import read

    sc = read(args.scenario)
    return sc.with_overrides(swap=swap, set_=getattr(args, "set", []),
                             start=getattr(args, "start_time", None),
                             stop=getattr(args, "stop_time", None),
                             step=getattr(args, "step_size", None),
                             algorithm=getattr(args, "algorithm", None),
                             output_interval=getattr(args, "output_interval", None),
                             input_interpolation=getattr(args, "input_interpolation", None))


def _ensure_fmus(sc, quiet):
    from .build import BLOCKS, ensure_built

    names = sorted({b.fmu for b in sc.blocks if b.fmu in BLOCKS})
    built = ensure_built(names, quiet=True)
    if built and not quiet:
        print(f"built {', '.join(built)} (missing or stale)")


def _check(sc, cache):
    from .scenario import check

    checked = check(sc, cache)
    for w in checked.warnings:
        print(w, file=sys.stderr)
    return checked


def cmd_build(args):
    from .build import FMU_DIR, build

    build(args.names, Path(args.dest) if args.dest else FMU_DIR, quiet=args.quiet,
          runtime=args.runtime)
    return 0


def cmd_validate(args):
    from .fmu import FMUCache
    from .master import describe_order

    sc = _load(args, args.swap)
    _ensure_fmus(sc, quiet=True)
    cache = FMUCache()
    checked = _check(sc, cache)
    exp = sc.experiment
    print(f"{sc.file}: OK: {len(sc.blocks)} blocks, {len(sc.connections)} connections, "
          f"{exp.n_steps} steps of {exp.step:g} s from {exp.start:g} to {exp.stop:g} s, "
          f"recording {len(checked.record)} variables every {exp.record_every} steps")
    print(describe_order(checked))
    return 0


def _provenance(args, swap=()) -> dict:
    """The command line and its overrides, for run.json."""
    overrides = {key: value for key, value in (
        ("swap", list(swap)), ("set", list(getattr(args, "set", []))),
        ("stop_time", getattr(args, "stop_time", None)),
        ("step_size", getattr(args, "step_size", None)),
        ("output_interval", getattr(args, "output_interval", None)),
        ("algorithm", getattr(args, "algorithm", None)),
        ("input_interpolation", getattr(args, "input_interpolation", None)))
        if value not in (None, [])}
    return {"command": ["tmr-cosim"] + sys.argv[1:], "cwd": str(Path.cwd()),
            "overrides": overrides}


def _run_one(sc, out_dir, args, cache, integrals=None, swap=()):
    from .master import Execution
    from .metrics import DEFAULT

    checked = _check(sc, cache)
    result = Execution(checked, out_dir, cache=cache, quiet=args.quiet,
                       echo_log=args.log, integrals=integrals,
                       provenance=_provenance(args, swap),
                       overwrite=getattr(args, "force", False),
                       metrics=DEFAULT if getattr(args, "metrics", False) else None).run()
    return result


#: rows kept for plots and summaries: memory stays bounded whatever the output interval
PLOT_ROWS = 50_000


def _summary(result):
    from .results import read_results

    res = read_results(result.results, max_rows=PLOT_ROWS)
    lines = [f"wrote {result.results} ({result.rows} rows, {result.steps} steps in "
             f"{result.wall_time:.1f} s, {1e6 * result.wall_time / max(result.steps, 1):.0f} "
             "us per step)"]
    names = res.dtype.names
    if "robot.x" in names and "reference.x_d" in names and len(res):
        import numpy as np

        dist = np.hypot(res["robot.x"] - res["reference.x_d"],
                        res["robot.y"] - res["reference.y_d"])
        lines.append(f"final position error {dist[-1]:.3e} m (max over the last 10 % of the "
                     f"run {dist[int(0.9 * len(dist)):].max():.3e} m)")
    return res, lines


def cmd_run(args):
    from .fmu import FMUCache
    from .plot import plot_results

    sc = _load(args, args.swap)
    _ensure_fmus(sc, args.quiet)
    out = Path(args.out or Path("out") / sc.name)
    cache = FMUCache()
    try:
        result = _run_one(sc, out, args, cache, swap=args.swap)
    finally:
        cache.cleanup()
    res, lines = _summary(result)
    for line in lines if not args.quiet else ():
        print(line)
    if not args.no_plots:
        files = plot_results(res, out, sc.name, ("png", "pdf") if args.pdf else ("png",))
        if not args.quiet:
            print(f"plots: {', '.join(f.name for f in files)} in {out}")
    return 0


def format_indices_table(rows: dict, reference: dict | None = None) -> str:
    """A text table of ``{label: error_indices(...)}``; ``reference`` adds the paper's values."""
    keys = [("znn", "IAE_v"), ("znn", "IAE_omega"), ("znn", "ITAE_v"), ("znn", "ITAE_omega"),
            ("estimation", "IAE_v"), ("estimation", "IAE_omega"), ("estimation", "ITAE_v"),
            ("estimation", "ITAE_omega")]
    names = {"IAE_v": "int |e_v| dt", "IAE_omega": "int |e_w| dt", "ITAE_v": "int t|e_v| dt",
             "ITAE_omega": "int t|e_w| dt"}
    labels = list(rows)
    head = f"{'reading':<11} {'index':<14}" + "".join(f"{lab:>13}" for lab in labels)
    if reference:
        head += "".join(f"{'paper ' + lab:>15}" for lab in labels if lab in reference)
    out = [head, "-" * len(head)]
    for reading, key in keys:
        line = f"{reading:<11} {names[key]:<14}" + "".join(
            f"{rows[lab][reading][key]:>13.4g}" for lab in labels)
        if reference:
            line += "".join(f"{reference[lab].get(key, float('nan')):>15.4g}" for lab in labels
                            if lab in reference)
        out.append(line)
    return "\n".join(out)


def _label(fmu: str) -> str:
    """A folder name for a variant: the block name, or an FMU file's stem."""
    return Path(fmu).stem if fmu.lower().endswith(".fmu") else Path(fmu).name


def cmd_compare(args):
    from .fmu import FMUCache
    from .plot import plot_overlay
    from .results import PAPER_TABLE4, indices_from_integrals, table4_integrals
    from .scenario import Problem, ScenarioError

    inst, _, fmus = args.swap.partition("=")
    variants = [f for f in fmus.split(",") if f]
    if not inst or not variants:
        raise ScenarioError([Problem(args.scenario, "--swap", f"{args.swap!r}: expected "
                                     "INSTANCE=FMU,FMU,...")])
    scenarios = {f: _load(args, [f"{inst}={f}"]) for f in variants}
    base = next(iter(scenarios.values()))
    out = Path(args.out or Path("out") / f"{base.name}_compare_{inst}")
    from .outdir import RunFolder

    with RunFolder(out, force=args.force, markers=("indices.txt",)):
        return _compare(args, inst, scenarios, base, out)


def _compare(args, inst, scenarios, base, out):
    from .fmu import FMUCache
    from .outdir import write_text
    from .plot import plot_overlay
    from .results import PAPER_TABLE4, indices_from_integrals, table4_integrals

    rows, runs = {}, {}
    for fmu, sc in scenarios.items():
        _ensure_fmus(sc, args.quiet)
        cache = FMUCache()
        try:
            if not args.quiet:
                print(f"running {sc.name} with {inst} = {fmu} ...")
            # the indices are summed at every communication step: the transient of e_v lasts
            # 1/(gamma g3) = 0.67 ms, far shorter than a recording interval
            result = _run_one(sc, out / _label(fmu), args, cache, table4_integrals(inst),
                              swap=[f"{inst}={fmu}"])
        finally:
            cache.cleanup()
        from .results import read_results

        cols = ["robot.x", "robot.y", "robot.v", "robot.omega", f"{inst}.v_hat",
                f"{inst}.omega_hat", "controller.e_v", "controller.e_omega",
                "reference.x_d", "reference.y_d"]
        rows[fmu] = indices_from_integrals(result.integrals)
        runs[fmu] = read_results(result.results, cols, max_rows=PLOT_ROWS)
    t_end = base.experiment.stop
    print(f"\nobserver indices over {base.experiment.start:g}..{t_end:g} s "
          f"(znn: e = z_c - z_hat; estimation: e = z - z_hat); paper: over 0..120 s")
    print(format_indices_table(rows, {k: v for k, v in PAPER_TABLE4.items() if k in rows}))
    write_text(out / "indices.txt", format_indices_table(rows) + "\n")
    if not args.no_plots:
        files = plot_overlay(runs, out, ("png", "pdf") if args.pdf else ("png",))
        print(f"plots: {', '.join(f.name for f in files)} in {out}")
    return 0


def cmd_info(args):
    from .build import BLOCKS, FMU_DIR, ensure_built
    from .fmu import FMUInterface

    if args.fmu in BLOCKS:
        ensure_built([args.fmu], quiet=True)
        path = FMU_DIR / f"{args.fmu}.fmu"
    else:
        path = Path(args.fmu)
        if not path.is_file():
            raise FileNotFoundError(f"{args.fmu}: not a block ({', '.join(BLOCKS)}) and no "
                                    "such file")
    try:
        iface = FMUInterface.read(path)
    except Exception as exc:  # fmpy raises many kinds on what is not an FMU
        raise ValueError(f"{path}: not an FMI 2.0 FMU ({type(exc).__name__}: {exc})") from None
    print(f"{iface.model_name}: {iface.description}")
    print(f"file: {path}")
    print(f"runtime: {iface.runtime or 'not built by tmr-cosim'}; inputs "
          + ("interpolated when a master sets their derivatives (canInterpolateInputs)"
             if iface.can_interpolate_inputs else "held over a step")
          + ("; FMU states can be saved and restored" if iface.can_get_and_set_fmu_state
             else ""))
    if iface.has_tmr_runtime:
        from .build import python_record_of
        from .runtime import PYTHONS

        built = python_record_of(path).get("version")
        print(f"runs on: {PYTHONS}, in any FMI host" + (f"; built with Python {built}"
                                                         if built else ""))
    de = iface.default_experiment
    if de is not None:
        print(f"default experiment: {de.startTime} .. {de.stopTime} s, step {de.stepSize} s")
    for causality in ("parameter", "input", "output"):
        names = iface.names(causality)
        if not names:
            continue
        print(f"\n{causality}s:")
        for n in names:
            v = iface.variables[n]
            unit = f"[{v.unit}]" if v.unit else ""
            extra = f" = {v.start}" if causality == "parameter" else ""
            if causality == "output":
                extra = (f"  (depends on {', '.join(v.depends)})" if v.depends
                         else "  (state: no direct feedthrough)")
            print(f"  {n:<12}{unit:<9}{v.type:<8}{v.description}{extra}")
    return 0


def cmd_plot(args):
    from .plot import plot_results
    from .results import read_results

    path = Path(args.results)
    res = read_results(path, max_rows=PLOT_ROWS)
    out = Path(args.out) if args.out else path.parent
    files = plot_results(res, out, path.parent.name, ("png", "pdf") if args.pdf else ("png",))
    if not files:
        raise ValueError(f"{path}: no figure drawn: the file has none of the paper scenarios' "
                         "columns (robot.x, controller.e_v, ...)")
    print(f"plots: {', '.join(f.name for f in files)} in {out}")
    return 0


def cmd_animate(args):
    from .plot import animate
    from .results import read_results

    path = Path(args.results)
    res = read_results(path, max_rows=PLOT_ROWS)
    out = Path(args.out) if args.out else path.parent / "animation.gif"
    animate(res, out, fps=args.fps, duration=args.duration, scale=args.scale)
    print(f"wrote {out}")
    return 0


def cmd_paper(args):
    from .paper import run_paper

    from .study import COUPLINGS

    couplings = (args.input_interpolation,) if args.input_interpolation else COUPLINGS
    report = run_paper(args.out, stop=args.stop, study_stop=args.study_stop, quiet=args.quiet,
                       couplings=couplings, force=args.force)
    if not args.quiet:
        print(f"report: {report}")
    return 0


def cmd_study(args):
    from .load import read
    from .study import COUPLINGS, format_study, step_study

    steps = [float(x) for x in args.steps.split(",") if x]
    couplings = (args.input_interpolation,) if args.input_interpolation else COUPLINGS
    rows, info = step_study(read(args.scenario), steps, stop=args.stop_time,
                            couplings=couplings)
    print(format_study(rows, info))
    return 0


def cmd_sweep(args):
    from .build import BLOCKS, ensure_built
    from .sweep import dry_run_text, load, plot_sweep, read_table, run_sweep

    ensure_built(list(BLOCKS), quiet=True)
    sweep = load(args.sweep, stop=args.stop_time)
    if args.dry_run:
        print(dry_run_text(sweep))
        return 0
    out = Path(args.out or Path("out") / sweep.name)
    summary = run_sweep(sweep, out, workers=args.workers, scheduler=args.scheduler,
                        keep_runs=args.keep_runs, quiet=args.quiet)
    rows = read_table(out / "sweep.csv")
    files = [] if args.no_plots else plot_sweep(sweep, rows, out)
    if not args.quiet:
        print(f"wrote {out / 'sweep.csv'}: {len(rows)} rows ({summary['ran']} run now in "
              f"{summary['wall_time_s']:.1f} s, {summary['skipped']} done before, "
              f"{summary['failed']} failed)"
              + (f"; plot {files[0]}" if files else ""))
    return 0


def cmd_export_ssp(args):
    from .fmu import FMUCache
    from .ssp import export_ssp

    sc = _load(args, args.swap)
    _ensure_fmus(sc, quiet=True)
    cache = FMUCache()
    path = export_ssp(_check(sc, cache), args.output)
    print(f"wrote {path} ({len(sc.blocks)} components, {len(sc.connections)} connections)")
    return 0


def host_settings() -> dict:
    """What a host *may* set for these FMUs: ``TMR_FMI2_PYTHON``, this interpreter's shared
    libpython, to make FMUs run on this Python in a process that has none (without it they take
    the Python they were built with, else one they find).  Empty where this Python has no
    shared libpython.  Nothing is needed: the FMUs find a Python themselves."""
    from .runtime import building_libpython

    lib = building_libpython()
    return {"TMR_FMI2_PYTHON": lib} if lib else {}


def cmd_host_env(args):
    from .runtime import PYTHONS

    print("# nothing is needed: the FMUs run in any FMI host as they are, on "
          f"{PYTHONS};")
    print("# in a host without Python they start the Python they were built with, else one "
          "they find (python3.X on PATH, libpython3.X known to the dynamic linker).")
    settings = host_settings()
    if settings:
        print(f"# optional: make them use this Python ({sys.version.split()[0]}) there:")
        for key, value in settings.items():
            print(f"export {key}={value}")
    else:
        print(f"# this Python ({sys.version.split()[0]}) links libpython statically, so FMUs "
              "cannot start it; point TMR_FMI2_PYTHON at a Python built with --enable-shared")
    return 0


COMMANDS = {"export-ssp": cmd_export_ssp, "host-env": cmd_host_env, "paper": cmd_paper, "study": cmd_study, "build": cmd_build, "validate": cmd_validate, "run": cmd_run,
            "compare": cmd_compare, "info": cmd_info, "plot": cmd_plot,
            "animate": cmd_animate, "sweep": cmd_sweep}


#: options that take a number: "--step-size -1e-4" must reach the checks, not argparse's
_NUMERIC = ("--start-time", "--stop-time", "--stop", "--step-size", "--output-interval",
            "--study-stop", "--fps", "--duration", "--scale", "--workers")


def _negative_numbers(argv: list) -> list:
    """``--opt -1e-4`` becomes ``--opt=-1e-4``: argparse takes ``-1e-4`` for an option."""
    out, i = [], 0
    while i < len(argv):
        arg = argv[i]
        if arg in _NUMERIC and i + 1 < len(argv) and argv[i + 1].startswith("-"):
            try:
                float(argv[i + 1])
            except ValueError:
                out.append(arg)
            else:
                out.append(f"{arg}={argv[i + 1]}")
                i += 1
        else:
            out.append(arg)
        i += 1
    return out


def main(argv=None) -> int:
    from .build import BuildError
    from .fmu import FMUCallError
    from .master import Interrupted, RunError
    from .outdir import OutputError
    from .scenario import ScenarioError

    parser = make_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    debug = "--debug" in argv  # accepted before or after the subcommand
    args = parser.parse_args(_negative_numbers([a for a in argv if a != "--debug"]))
    args.debug = debug
    if not args.command:
        parser.print_help()
        return 2
    try:
        return COMMANDS[args.command](args)
    except Interrupted as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.exit_code
    except (ScenarioError, RunError, BuildError, FMUCallError, OutputError, FileNotFoundError,
            ValueError) as exc:
        if debug:
            raise
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader went away (`tmr-cosim info FTESO | head`)
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except Exception as exc:  # a bug: one line, and the way to the traceback
        if debug:
            raise
        print(f"internal error: {type(exc).__name__}: {exc}; rerun with --debug for the "
              "traceback", file=sys.stderr)
        return 2


def entry_point():
    """The console script: run :func:`main` and exit with its status.

    With the project's runtime (tmr-fmi2) inside the FMUs the interpreter tears down normally.
    Where an FMU with PythonFMU 0.7.0's stock binary was loaded (the build's fallback, or a
    foreign PythonFMU FMU), the process ends with ``os._exit`` after flushing instead: that
    binary occasionally aborts the process during teardown ("corrupted double-linked list",
    about one ``tmr-cosim paper`` run in five), after every result is written.
    """
    import os

    from .fmu import stock_binary_loaded

    code = main()
    sys.stdout.flush()
    sys.stderr.flush()
    if stock_binary_loaded():
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":
    entry_point()
