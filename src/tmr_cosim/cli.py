"""``tmr-cosim``: build the FMUs, check and run scenarios, compare observers, plot results."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import __version__


def _add_swap(p, compare=False):
    _add_no_feedthrough(p)
    if compare:
        p.add_argument("--swap", required=True, metavar="INSTANCE=FMU,FMU,...",
                       help="the block and its variants, e.g. --swap observer=FTESO,LESO,FESO")
    else:
        p.add_argument("--swap", action="append", default=[], metavar="INSTANCE=FMU",
                       help="replace a block's FMU (repeatable), e.g. --swap observer=LESO or "
                            "--swap observer=./MyObserver.fmu")


def _add_no_feedthrough(p):
    p.add_argument("--no-feedthrough", action="append", default=[],
                   metavar="INSTANCE=OUTPUT,...",
                   help="outputs of a block's FMU that depend on none of its inputs directly, "
                        "for an FMU that declares no dependencies (e.g. one built with plain "
                        "PythonFMU): --no-feedthrough observer='*' for all, or the outputs an "
                        "algebraic-loop error lists, e.g. --no-feedthrough observer=v_hat,"
                        "omega_hat,rho3_hat,rho4_hat,iota_v,iota_omega,psi_hat,theta_hat; in a "
                        "comparison it "
                        "applies to the variants that declare nothing; see docs/own-block.md")


def _add_set(p):
    p.add_argument("--set", action="append", default=[], metavar="INSTANCE.PARAM=VALUE",
                   help="set a parameter (repeatable), e.g. --set robot.x0=1.0")


def _add_quiet(p):
    p.add_argument("--quiet", action="store_true",
                   help="print nothing but errors (no progress, no summary)")


def _add_out(p, default: str, what: str = "output folder"):
    p.add_argument("--out", metavar="DIR", help=f"{what} (default: {default}); a folder with "
                   "an earlier run's results is refused unless --force")
    p.add_argument("--force", action="store_true",
                   help="replace the results of an earlier run in the output folder")


def _add_experiment(p, only=None):
    """The experiment options, from the scenario's experiment record (one declaration)."""
    from .scenario import SETTINGS

    for spec in SETTINGS:
        if only is not None and spec.name not in only:
            continue
        meta = spec.metadata
        option = "--" + meta["api"].replace("_", "-")
        unit = f" [{meta['unit']}]" if meta["unit"] else ""
        if meta["choices"]:
            p.add_argument(option, choices=meta["choices"],
                           help=f"{meta['doc']} (default: the scenario's)")
        else:
            p.add_argument(option, type=float, metavar="X",
                           help=f"{meta['doc']}{unit} (default: the scenario's)")


def _add_interpolation(p):
    _add_experiment(p, only=("input_interpolation",))


def _add_run_options(p, out_default="out/<scenario name>"):
    _add_experiment(p)
    _add_set(p)
    _add_out(p, out_default)
    p.add_argument("--no-plots", action="store_true", help="write results only")
    p.add_argument("--metrics", action="store_true",
                   help="sum the per-run metrics at every step (Table 4's IAE and ITAE, Table "
                        "5's settling times, position errors, peak torques) into run.json")
    p.add_argument("--pdf", action="store_true", help="also write the plots as PDF")
    _add_quiet(p)
    p.add_argument("--log", action="store_true", help="print the FMUs' log messages")


class _Formatter(argparse.HelpFormatter):
    """argparse's help, with a long option example (a list of outputs) kept whole so that it
    can be pasted."""

    def _split_lines(self, text, width):
        import textwrap

        return textwrap.wrap(" ".join(text.split()), width, break_long_words=False,
                             break_on_hyphens=False)


def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        formatter_class=_Formatter,
        prog="tmr-cosim",
        description="FMI 2.0 co-simulation of a tracked mobile robot with an FTESO-based "
                    "FXZNN controller (block FMUs built with PythonFMU, master on fmpy).")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    parser.add_argument("--fmu-dir", metavar="DIR",
                        help="where the block FMUs are built and found (default: fmus/ of the "
                             "checkout, else $TMR_FMU_DIR or ~/.cache/tmr-cosim/fmus); also "
                             "accepted after the command")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    add_parser = sub.add_parser
    sub.add_parser = lambda *a, **k: add_parser(*a, formatter_class=_Formatter, **k)

    p = sub.add_parser("scenarios", help="list the built-in scenarios and sweeps",
                       description="List the scenarios and sweep files that come with "
                                   "tmr-cosim; run one by name (tmr-cosim run paper).")
    p = sub.add_parser("init", help="copy the built-in scenarios and sweeps into a folder",
                       description="Copy the built-in scenarios and sweep files into "
                                   "DIR/scenarios and DIR/sweeps, to edit and run.")
    p.add_argument("dir", help="the folder to copy into (made if missing)")
    p.add_argument("--force", action="store_true", help="replace files that are there")

    p = sub.add_parser("new-block", help="start a new block with the ports of an existing one",
                       description="Write blocks/NAME.py, a block on this project's adapter "
                                   "with the ports, units, parameter defaults and declared "
                                   "output dependencies of the block (or .fmu) it copies, and a "
                                   "model body to replace. build, info, run --swap, compare, "
                                   "sweep and export-ssp then know it by name. Never overwrites "
                                   "a file or an existing block. See docs/own-block.md.")
    p.add_argument("name", help="the new block's name, a class name (e.g. MyObserver)")
    p.add_argument("--like", required=True, metavar="BLOCK",
                   help="the block (or .fmu file) whose ports to copy, e.g. FTESO")
    p.add_argument("--dir", metavar="DIR", help="where to write it (default: blocks/ of the "
                   "checkout, else ./blocks)")

    p = sub.add_parser("build", help="build the block FMUs",
                       description="Build the block FMUs (the same as python build_fmus.py) "
                                   "into fmus/ of the checkout, else the per-user cache, or "
                                   "--fmu-dir DIR.")
    p.add_argument("names", nargs="*", metavar="BLOCK", help="blocks to build (default: all)")
    p.add_argument("--dest", "--fmu-dir", dest="dest", metavar="DIR",
                   help="output folder (default: fmus/ of the checkout, else $TMR_FMU_DIR or "
                        "~/.cache/tmr-cosim/fmus)")
    p.add_argument("--quiet", action="store_true", help="print nothing on success")
    p.add_argument("--runtime", choices=["auto", "tmr", "stock"],
                   help="the FMI runtime inside the FMUs: tmr (the project's tmr-fmi2), stock "
                        "(PythonFMU's binary) or auto (tmr where a C compiler is found; the "
                        "default, or $TMR_FMI_RUNTIME)")

    p = sub.add_parser("validate", help="check a scenario, print the stepping order",
                       description="Check a scenario against its FMUs and print the stepping "
                                   "order and which value each input sees. Nothing is run.")
    p.add_argument("scenario", help="scenario: a built-in name (see tmr-cosim scenarios), a TOML file or an "
                   "SSP package (.ssp)")
    _add_swap(p)
    _add_set(p)
    _add_experiment(p)

    p = sub.add_parser("run", help="run a scenario: results.csv, the resolved scenario, plots",
                       description="Run a scenario. Writes DIR/results.csv, DIR/scenario.toml "
                                   "(the resolved scenario, to repeat the run exactly), "
                                   "DIR/run.json and the plots. Builds missing or stale FMUs "
                                   "first.")
    p.add_argument("scenario", help="scenario: a built-in name (see tmr-cosim scenarios), a TOML file or an "
                   "SSP package (.ssp)")
    _add_swap(p)
    _add_run_options(p)

    p = sub.add_parser("compare", help="run variants of a scenario and tabulate the indices",
                       description="Run the scenario once per FMU given to --swap and print "
                                   "the paper's Table 4 indices (IAE and ITAE of the ZNN errors "
                                   "and of the velocity estimation errors), with overlay plots.")
    p.add_argument("scenario", help="scenario: a built-in name (see tmr-cosim scenarios), a TOML file or an "
                   "SSP package (.ssp)")
    _add_swap(p, compare=True)
    _add_run_options(p, "out/<scenario name>_compare_<block>, one folder per variant in it")

    p = sub.add_parser("info", help="ports, units, parameters and defaults of one FMU",
                       description="Describe one FMU: a block name (e.g. TrackedRobot) or a "
                                   "path to an .fmu file.")
    p.add_argument("fmu", help="a block name (e.g. FTESO; any case) or a path to an .fmu file")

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
    _add_quiet(p)
    p.add_argument("--input-interpolation", choices=("linear", "none"),
                   help="run only this coupling (default: both, held and interpolated inputs)")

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
    p.add_argument("--input-interpolation", choices=("linear", "none"),
                   help="study only this coupling (default: both, held and interpolated inputs)")
    _add_out(p, "out/<scenario name>_study", "folder for step_study.png and study.txt")

    p = sub.add_parser("sweep", help="many runs of a scenario (grid, zip, Monte-Carlo) on Dask",
                       description="Run a sweep file (sweeps/*.toml): a base scenario and what "
                                   "varies (a grid, lists taken together, seeded random "
                                   "samples), one Dask task per run, on a local cluster or an "
                                   "existing scheduler. Writes DIR/sweep.csv as runs finish "
                                   "(the same command again resumes) and DIR/sweep.png.")
    p.add_argument("sweep", help="a sweep file (TOML), or a built-in sweep's name (observers)")
    p.add_argument("--workers", type=int, metavar="N",
                   help="worker processes of the local cluster, one thread each (default: "
                        "the machine's cores)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="an existing Dask scheduler (nothing local is started)")
    p.add_argument("--out", metavar="DIR", help="output folder (default: out/<sweep name>)")
    p.add_argument("--stop-time", type=float, metavar="T", help="stop time of every run [s]")
    p.add_argument("--keep-runs", action="store_true",
                   help="keep each run's results folder under DIR/runs/")
    p.add_argument("--force", action="store_true",
                   help="replace a sweep.csv of another sweep in DIR (the same sweep resumes "
                        "without it)")
    p.add_argument("--dry-run", action="store_true",
                   help="check the sweep and print its runs, without running anything")
    p.add_argument("--no-plots", action="store_true", help="no sweep.png")
    _add_quiet(p)

    p = sub.add_parser("export-ssp", help="write a scenario as an SSP 1.0 package",
                       description="Write SCENARIO (TOML or SSP) as an SSP 1.0 package: "
                                   "SystemStructure.ssd and the FMUs under resources/, with the "
                                   "annotations libcosim and OMSimulator read.")
    p.add_argument("scenario", help="scenario: a built-in name, a TOML file or an SSP package")
    p.add_argument("output", help="the .ssp file to write (an existing one is refused unless "
                   "--force)")
    p.add_argument("--force", action="store_true", help="replace an existing .ssp file")
    _add_swap(p)
    _add_set(p)

    sub.add_parser("host-env", help="optional settings for FMI hosts (none are needed)",
                   description="No host needs settings for these FMUs: they find a Python "
                               "themselves.  This prints the one optional setting, "
                               "TMR_FMI2_PYTHON, that makes them start the interpreter running "
                               "this command in a host that has no Python of its own.")

    p = sub.add_parser("plot", help="draw the paper's figures from a results file",
                       description="Draw the figures (trajectory, pose, velocities, "
                                   "disturbances, torques, errors) from a results.csv written "
                                   "by run, compare or paper.")
    p.add_argument("results", help="a results.csv of this tool, or the run's folder")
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
                             no_feedthrough=getattr(args, "no_feedthrough", []),
                             start=getattr(args, "start_time", None),
                             stop=getattr(args, "stop_time", None),
                             step=getattr(args, "step_size", None),
                             algorithm=getattr(args, "algorithm", None),
                             output_interval=getattr(args, "output_interval", None),
                             input_interpolation=getattr(args, "input_interpolation", None),
                             **{k: getattr(args, k, None) for k in
                                ("step_tolerance", "step_min", "step_max")})


def _ensure_fmus(sc, quiet):
    from .api import ensure_fmus

    built = ensure_fmus(sc)
    if built and not quiet:
        print(f"built {', '.join(built)} (missing or stale)")


def _warn(warnings):
    for w in warnings:
        print(w, file=sys.stderr)


def cmd_build(args):
    from .api import build_fmus

    build_fmus(args.names, fmu_dir=args.dest, quiet=args.quiet, runtime=args.runtime)
    return 0


def cmd_validate(args):
    from .api import validate
    from .master import describe_order

    sc = _load(args, args.swap)
    checked = validate(sc)
    _warn(checked.warnings)
    for note in checked.notes:
        print(f"note: {note}", file=sys.stderr)
    exp = checked.scenario.experiment  # with what the FMUs' DefaultExperiment gave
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


#: rows kept for plots and summaries: memory stays bounded whatever the output interval
PLOT_ROWS = 50_000


def _summary(run):
    from .paper_model import position_error_summary
    from .results import read_results

    res = read_results(run.results, max_rows=PLOT_ROWS)
    rec = run.record
    steps = rec.get("steps_done", 0)
    wall = rec.get("wall_time_s", 0.0)
    lines = [f"wrote {run.results} ({rec.get('rows', 0)} rows, {steps} steps in "
             f"{wall:.1f} s, {1e6 * wall / max(steps, 1):.0f} us per step)"]
    extra = position_error_summary(res)
    if extra:
        lines.append(extra)
    return res, lines


def cmd_run(args):
    from .api import simulate
    from .plot import plot_results

    sc = _load(args, args.swap)
    _ensure_fmus(sc, args.quiet)
    out = Path(args.out or Path("out") / sc.name)
    run = simulate(sc, out=out, force=args.force, metrics=args.metrics,
                   progress=not args.quiet, log=args.log, build=False,
                   provenance=_provenance(args, args.swap))
    _warn(run.warnings)
    if run.terminated is not None:
        print(f"note: {run.terminated}; the run ends there", file=sys.stderr)
    res, lines = _summary(run)
    for line in lines if not args.quiet else ():
        print(line)
    if not args.no_plots:
        from .paper_model import run_title

        files = plot_results(res, out, run_title(run.record, sc.name),
                             ("png", "pdf") if args.pdf else ("png",))
        if not args.quiet:
            print(f"plots: {', '.join(f.name for f in files)} in {out}")
    return 0


def cmd_compare(args):
    from .api import compare
    from .paper_model import compare_columns
    from .plot import plot_overlay
    from .results import read_results
    from .scenario import Problem, ScenarioError

    inst, _, fmus = args.swap.partition("=")
    variants = [f for f in fmus.split(",") if f]
    if not inst or not variants:
        raise ScenarioError([Problem(args.scenario, "--swap", f"{args.swap!r}: expected "
                                     "INSTANCE=FMU,FMU,...")])
    base = _load(args)
    if inst not in {b.name for b in base.blocks}:
        base.with_overrides(swap=[f"{inst}={variants[0]}"])  # raises, blaming --swap
    for fmu in variants:
        _ensure_fmus(base.with_overrides(swap=[f"{inst}={fmu}"]), args.quiet)
    out = Path(args.out or Path("out") / f"{base.name}_compare_{inst}")
    paths = [f if f.lower().endswith(".fmu") is False else str(Path(f).absolute())
             for f in variants]
    result = compare(base, {inst: paths}, out=out, force=args.force, progress=not args.quiet,
                     log=args.log, build=False, provenance=_provenance(args, [args.swap]))
    for run in result.runs.values():
        _warn(run.warnings)
    for note in result.notes:
        print(f"note: {note}", file=sys.stderr)
    print(f"\nobserver indices over {base.experiment.start:g}..{base.experiment.stop:g} s "
          f"(znn: e = z_c - z_hat; estimation: e = z - z_hat); paper: over 0..120 s")
    print(result.table)
    if not args.no_plots:
        runs = {label: read_results(run.results, compare_columns(inst), max_rows=PLOT_ROWS)
                for label, run in result.runs.items()}
        files = plot_overlay(runs, out, ("png", "pdf") if args.pdf else ("png",))
        print(f"plots: {', '.join(f.name for f in files)} in {out}")
    return 0


def cmd_info(args):
    from . import locations
    from .build import ensure_built
    from .fmu import FMUInterface

    names = locations.block_names()
    by_lower = {n.lower(): n for n in names}
    if args.fmu not in names and args.fmu.lower() in by_lower and not Path(args.fmu).exists():
        args.fmu = by_lower[args.fmu.lower()]  # "info fteso" means FTESO
    if args.fmu in names:
        ensure_built([args.fmu], quiet=True)
        path = locations.fmu_dir() / f"{args.fmu}.fmu"
    else:
        path = Path(args.fmu)
        if not path.is_file():
            raise FileNotFoundError(f"{args.fmu}: not a block ({', '.join(names)}) and no "
                                    "such file")
    from .build import DamagedFMU
    from .fmu import UnsupportedFMU

    try:
        iface = FMUInterface.read(path)
    except (DamagedFMU, UnsupportedFMU):
        raise
    except Exception as exc:  # fmpy raises many kinds on what is not an FMU
        raise ValueError(f"{path}: not an FMI 2.0 FMU, nor 3.0 ({type(exc).__name__}: {exc})") \
            from None
    print(f"{iface.model_name}: {iface.description}")
    print(f"file: {path}")
    print(f"FMI {iface.fmi_version} Co-Simulation, model identifier {iface.model_identifier}")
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
        print(f"default experiment: {de.startTime or 0} .. {de.stopTime or '(no stop)'} s, "
              + (f"step {de.stepSize} s" if de.stepSize else "no step given"))
    from tmr_core.params import CHECKS

    width = max([12] + [len(n) + 1 for n in iface.variables])
    for causality in ("parameter", "input", "output"):
        names = iface.names(causality)
        if not names:
            continue
        print(f"\n{causality}s:" + ("  (name, unit, type, default; what it is, and the "
                                    "values it takes)" if causality == "parameter" else ""))
        for n in names:
            v = iface.variables[n]
            unit = f"[{v.unit}]" if v.unit else ""
            extra = ""
            if causality == "parameter":
                allowed = CHECKS.get(iface.checks.get(n, ""), (None, ""))[1]
                default = f"{v.start:g}" if isinstance(v.start, float) else str(v.start)
                if v.usable_problem():
                    default = "(not settable)"
                print(f"  {n:<{width}}{unit:<9}{v.type:<8}{default:<9}{v.description}"
                      + (f"; allowed: {allowed}" if allowed else ""))
                continue
            if causality == "output":
                extra = (f"  (depends on {', '.join(v.depends)})" if v.depends
                         else "  (state: no direct feedthrough)")
            print(f"  {n:<{width}}{unit:<9}{v.type:<8}{v.description}{extra}")
    return 0


def cmd_plot(args):
    from .plot import plot_results
    from .results import read_results

    import json

    from .paper_model import run_title

    path = Path(args.results)
    if path.is_dir():  # a run's folder: its results.csv
        if not (path / "results.csv").is_file():
            raise ValueError(f"{path} is a folder without a results.csv")
        path = path / "results.csv"
    res = read_results(path, max_rows=PLOT_ROWS)
    out = Path(args.out) if args.out else path.parent
    try:  # the run's own record says what it was
        record = json.loads((path.parent / "run.json").read_text())
    except (OSError, ValueError):
        record = {}
    title = run_title(record if isinstance(record, dict) else {}, path.parent.name)
    files = plot_results(res, out, title, ("png", "pdf") if args.pdf else ("png",))
    if not files:
        raise ValueError(f"{path}: no figure drawn: the file has none of the paper scenarios' "
                         "columns (robot.x, controller.e_v, ...)")
    print(f"plots: {', '.join(f.name for f in files)} in {out}")
    return 0


def cmd_animate(args):
    from .plot import animate
    from .results import read_results

    path = Path(args.results)
    if path.is_dir():  # a run's folder: its results.csv
        if not (path / "results.csv").is_file():
            raise ValueError(f"{path} is a folder without a results.csv")
        path = path / "results.csv"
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
    from .outdir import RunFolder, write_text
    from .study import plot_study

    sc = read(args.scenario)
    out = Path(args.out or Path("out") / f"{sc.name}_study")
    with RunFolder(out, force=args.force, markers=("study.txt", "step_study.png")):
        rows, info = step_study(sc, steps, stop=args.stop_time, couplings=couplings)
        text = format_study(rows, info)
        write_text(out / "study.txt", text + "\n")
        figure = plot_study(rows, out / "step_study.png")
    print(text)
    print(f"wrote {out / 'study.txt'} and {figure}")
    return 0


def cmd_sweep(args):
    from . import locations
    from .build import ensure_built
    from .sweep import dry_run_text, load, plot_sweep, read_table, run_sweep

    ensure_built(locations.block_names(), quiet=True)
    sweep = load(args.sweep, stop=args.stop_time)
    if args.dry_run:
        print(dry_run_text(sweep))
        return 0
    out = Path(args.out or Path("out") / sweep.name)
    summary = run_sweep(sweep, out, workers=args.workers, scheduler=args.scheduler,
                        keep_runs=args.keep_runs, quiet=args.quiet, force=args.force)
    rows = read_table(out / "sweep.csv")
    files = [] if args.no_plots else plot_sweep(sweep, rows, out)
    if not args.quiet:
        print(f"wrote {out / 'sweep.csv'}: {len(rows)} rows ({summary['ran']} run now in "
              f"{summary['wall_time_s']:.1f} s, {summary['skipped']} done before, "
              f"{summary['failed']} failed)"
              + (f"; plot {files[0]}" if files else ""))
    return 0


def cmd_export_ssp(args):
    from .api import validate
    from .ssp import export_ssp

    sc = _load(args, args.swap)
    checked = validate(sc)
    _warn(checked.warnings)
    path = export_ssp(checked, args.output, force=args.force)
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


def _description(path) -> str:
    import tomllib

    try:
        return str(tomllib.loads(Path(path).read_text()).get("description", ""))
    except (OSError, ValueError):
        return ""


def cmd_scenarios(args):
    from . import locations

    for kind, folder, run in (("scenarios", locations.scenarios_dir(), "run"),
                              ("sweeps", locations.sweeps_dir(), "sweep")):
        print(f"built-in {kind} (tmr-cosim {run} NAME; in {folder}):")
        for name in locations.builtin_names(kind):
            print(f"  {name:<14}{_description(folder / f'{name}.toml')}")
    print("copy them into a folder to edit: tmr-cosim init DIR")
    return 0


def cmd_init(args):
    import shutil

    from . import locations
    from .outdir import OutputError

    dest = Path(args.dir)
    pairs = [(folder / f"{name}.toml", dest / kind / f"{name}.toml")
             for kind, folder in (("scenarios", locations.scenarios_dir()),
                                  ("sweeps", locations.sweeps_dir()))
             for name in locations.builtin_names(kind)]
    there = [str(d) for _, d in pairs if d.exists() or d.is_symlink()]
    if there and not args.force:
        raise OutputError(f"{dest}: {len(there)} of the files are there already ("
                          f"{', '.join(there[:3])}{', ...' if len(there) > 3 else ''}); "
                          "nothing was copied; --force replaces them")
    for src, dst in pairs:
        dst.parent.mkdir(parents=True, exist_ok=True)
        if dst.is_symlink():
            dst.unlink()
        shutil.copyfile(src, dst)
    print(f"copied {len(pairs)} files into {dest}/scenarios and {dest}/sweeps; run one with "
          f"tmr-cosim run {dest}/scenarios/paper.toml")
    return 0


def cmd_new_block(args):
    from .newblock import new_block

    path = new_block(args.name, args.like, args.dir)
    print(f"wrote {path}: replace its model (reset_state, advance, compute_outputs), then "
          f"tmr-cosim run scenarios/paper.toml --swap observer={args.name}"
          if "observer" in args.like.lower() or args.like in ("FTESO", "LESO", "FESO")
          else f"wrote {path}: replace its model, then tmr-cosim build {args.name}")
    return 0


COMMANDS = {"new-block": cmd_new_block, "scenarios": cmd_scenarios, "init": cmd_init, "export-ssp": cmd_export_ssp, "host-env": cmd_host_env, "paper": cmd_paper, "study": cmd_study, "build": cmd_build, "validate": cmd_validate, "run": cmd_run,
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


def _take_fmu_dir(argv: list) -> list:
    """``--fmu-dir DIR`` (or ``--fmu-dir=DIR``), before or after the subcommand: where the
    block FMUs are built and found, for this command and the processes it starts."""
    import os

    out, i = [], 0
    while i < len(argv):
        a = argv[i]
        if a == "--fmu-dir" and i + 1 < len(argv) and argv[0] != "build":
            os.environ["TMR_FMU_DIR"] = str(Path(argv[i + 1]).expanduser().absolute())
            i += 2
            continue
        if a.startswith("--fmu-dir=") and argv[0] != "build":
            os.environ["TMR_FMU_DIR"] = str(Path(a.split("=", 1)[1]).expanduser().absolute())
        else:
            out.append(a)
        i += 1
    return out


def main(argv=None) -> int:
    from .build import BuildError
    from .fmu import FMUCallError
    from .master import Interrupted, RunError
    from .outdir import OutputError
    from .scenario import ScenarioError

    import matplotlib

    matplotlib.use("Agg")  # the CLI draws into files only; a library user keeps their backend
    parser = make_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    argv = _take_fmu_dir(argv)
    debug = "--debug" in argv  # accepted before or after the subcommand
    args, extra = parser.parse_known_args(_negative_numbers([a for a in argv if a != "--debug"]))
    if extra:  # the subcommand's usage, not the top level's
        sub = parser._subparsers._group_actions[0].choices.get(args.command) \
            if args.command else None
        (sub or parser).error(f"unrecognized arguments: {' '.join(extra)}")
    args.debug = debug
    if not args.command:
        parser.print_help()
        return 2
    from .sweep import SweepInterrupted

    try:
        return COMMANDS[args.command](args)
    except (Interrupted, SweepInterrupted) as exc:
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
