"""``tmr-cosim``: build the FMUs, check and run scenarios, compare observers, plot results.

A thin layer over the API (:mod:`tmr_cosim.api`): the commands and their options are declared
in :mod:`tmr_cosim.cli_options`; each ``cmd_*`` here turns its arguments into one API call and
prints what came back.  Every error the API raises is one line on stderr (:func:`main`).
"""
from __future__ import annotations

import sys
from pathlib import Path

from .cli_options import (compare_variants, make_parser, provenance_of,  # noqa: F401
                          scenario_of)

#: rows kept for plots and summaries: memory stays bounded whatever the output interval
PLOT_ROWS = 50_000


def _say(args, *lines):
    if not getattr(args, "quiet", False):
        for line in lines:
            print(line)


def _warn(warnings, notes=()):
    for w in warnings:
        print(w, file=sys.stderr)
    for note in notes:
        print(f"note: {note}", file=sys.stderr)


def _formats(args):
    return ("png", "pdf") if getattr(args, "pdf", False) else ("png",)


def cmd_build(args):
    from .api import build_fmus

    build_fmus(args.names, fmu_dir=args.dest, quiet=args.quiet, runtime=args.runtime,
               fmi_version=args.fmi_version)
    return 0


def cmd_validate(args):
    from .api import validate
    from .master import describe_order

    sc = scenario_of(args, args.swap)
    checked = validate(sc)
    _warn(checked.warnings, checked.notes)
    exp = checked.scenario.experiment  # with what the FMUs' DefaultExperiment gave
    if exp.step_control:
        steps = (f"steps chosen by the step control (tolerance {exp.step_tolerance:g}, first "
                 f"{exp.step:g} s)")
        every = (f"every {exp.output_interval:g} s" if exp.output_interval > 0
                 else "every accepted step")
    else:
        steps, every = f"{exp.n_steps} steps of {exp.step:g} s", f"every {exp.record_every} steps"
    print(f"{sc.file}: OK: {len(sc.blocks)} blocks, {len(sc.connections)} connections, "
          f"{steps} from {exp.start:g} to {exp.stop:g} s, "
          f"recording {len(checked.record)} variables {every}")
    print(describe_order(checked))
    if exp.ode_solver:
        from .fmu.ode_group import describe_ode

        print(describe_ode(checked))
    return 0


def cmd_run(args):
    from .api import simulate
    from .paper_model import run_summary, run_title
    from .plot import plot_results
    from .results import read_results

    sc = scenario_of(args, args.swap)
    out = Path(args.out or Path("out") / sc.name)
    run = simulate(sc, out=out, force=args.force, metrics=args.metrics,
                   progress=not args.quiet, log=args.log,
                   provenance=provenance_of(args, args.swap))
    _warn(run.warnings)
    if run.terminated is not None:
        print(f"note: {run.terminated}; the run ends there", file=sys.stderr)
    res = read_results(run.results, max_rows=PLOT_ROWS)
    _say(args, *run_summary(run, res))
    if not args.no_plots:
        files = plot_results(res, out, run_title(run.record, sc.name), _formats(args))
        _say(args, f"plots: {', '.join(f.name for f in files)} in {out}")
    return 0


def cmd_compare(args):
    from .api import compare
    from .paper_model import compare_columns
    from .plot import plot_overlay
    from .results import read_results

    base = scenario_of(args)
    inst, variants = compare_variants(args, base)
    out = Path(args.out or Path("out") / f"{base.name}_compare_{inst}")
    result = compare(base, {inst: variants}, out=out, force=args.force,
                     progress=not args.quiet, log=args.log,
                     provenance=provenance_of(args, args.swap))
    for run in result.runs.values():
        _warn(run.warnings)
    _warn((), result.notes)
    _say(args, f"\nobserver indices over {base.experiment.start:g}..{base.experiment.stop:g} s "
               "(znn: e = z_c - z_hat; estimation: e = z - z_hat); paper: over 0..120 s",
         result.table)
    scored = {label: run for label, run in result.runs.items() if label in result.indices}
    if not args.no_plots and scored:
        runs = {label: read_results(run.results, compare_columns(inst), max_rows=PLOT_ROWS)
                for label, run in scored.items()}
        files = plot_overlay(runs, out, _formats(args))
        _say(args, f"plots: {', '.join(f.name for f in files)} in {out}")
    if result.failed:
        print(f"error: {len(result.failed)} of {len(result.failed) + len(scored)} variants "
              f"not scored: {', '.join(result.failed)} (why: above)", file=sys.stderr)
        return 1
    return 0


def cmd_info(args):
    from . import locations
    from .build import ensure_built
    from .fmu.describe import describe, read_any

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
            import difflib

            near = difflib.get_close_matches(args.fmu, names, n=1, cutoff=0.6)
            hint = f"; did you mean {near[0]}?" if near else ""
            raise FileNotFoundError(f"{args.fmu}: not a block ({', '.join(names)}) and no "
                                    f"such file{hint}")
    print("\n".join(describe(read_any(path), path)))
    return 0


def _run_rows(results):
    """The results file given (or a run's folder), its rows; a note where its run is not done."""
    from .outdir import read_run

    path, res, note = read_run(results, PLOT_ROWS)
    if note:
        print(f"note: {note}", file=sys.stderr)
    return path, res


def cmd_plot(args):
    import json

    from .paper_model import run_title
    from .plot import plot_results

    path, res = _run_rows(args.results)
    out = Path(args.out) if args.out else path.parent
    try:  # the run's own record says what it was
        record = json.loads((path.parent / "run.json").read_text())
    except (OSError, ValueError):
        record = {}
    title = run_title(record if isinstance(record, dict) else {}, path.parent.name)
    files = plot_results(res, out, title, _formats(args))
    if not files:
        raise ValueError(f"{path}: no figure drawn: the file has none of the paper scenarios' "
                         "columns (robot.x, controller.e_v, ...)")
    print(f"plots: {', '.join(f.name for f in files)} in {out}")
    return 0


def cmd_animate(args):
    from .animation import animate

    path, res = _run_rows(args.results)
    out = Path(args.out) if args.out else path.parent / "animation.gif"
    animate(res, out, fps=args.fps, duration=args.duration, scale=args.scale,
            force=args.force)
    print(f"wrote {out}")
    return 0


def cmd_paper(args):
    from .paper import run_paper
    from .study import COUPLINGS

    couplings = (args.input_interpolation,) if args.input_interpolation else COUPLINGS
    report = run_paper(args.out, stop=args.stop, study_stop=args.study_stop, quiet=args.quiet,
                       couplings=couplings, force=args.force)
    _say(args, f"report: {report}")
    return 0


def cmd_study(args):
    from .load import read
    from .study import COUPLINGS, check_steps, run_study

    try:
        steps = [float(x) for x in args.steps.split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"--steps {args.steps}: not a comma-separated list of numbers "
                         "(e.g. 1e-3,1e-4)") from None
    check_steps(steps, args.stop_time)
    couplings = (args.input_interpolation,) if args.input_interpolation else COUPLINGS
    sc = read(args.scenario)
    out = Path(args.out or Path("out") / f"{sc.name}_study")
    text, figure = run_study(sc, steps, args.stop_time, couplings, out, args.force)
    print(text)
    print(f"wrote {out / 'study.txt'} and {figure}")
    return 0


def cmd_sweep(args):
    from .api import run_sweep
    from .sweep.plan import check_workers

    check_workers(args.workers)
    import logging  # a cluster cut short by Ctrl-C leaves asyncio tasks that log at exit

    logging.getLogger("asyncio").setLevel(logging.CRITICAL)
    if args.dry_run:
        from .api import load_sweep
        from .sweep import dry_run_text

        print(dry_run_text(load_sweep(args.sweep, stop_time=args.stop_time,
                                      fmi_version=args.fmi_version)))
        return 0
    result = run_sweep(args.sweep, out=args.out, workers=args.workers,
                       scheduler=args.scheduler, stop_time=args.stop_time,
                       keep_runs=args.keep_runs, progress=not args.quiet, force=args.force,
                       plots=not args.no_plots, fmi_version=args.fmi_version)
    s = result.summary
    _say(args, f"wrote {result.table}: {_count(len(result), 'row')} (ran {s['ran']} in "
               f"{s['wall_time_s']:.1f} s, {s['skipped']} done before, {s['failed']} failed"
               + (f", {s['ended']} ended early by an FMU" if s.get("ended") else "") + ")"
               + (f"; plot {result.figures[0]}" if result.figures else ""))
    return 0


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}{'' if n == 1 else 's'}"


def cmd_export_ssp(args):
    from .api import validate
    from .ssp import export_ssp

    sc = scenario_of(args, args.swap)
    checked = validate(sc)
    _warn(checked.warnings)
    path = export_ssp(checked, args.output, force=args.force)
    print(f"wrote {path} ({len(sc.blocks)} components, {len(sc.connections)} connections)")
    return 0


def cmd_host_env(args):
    from .runtime import PYTHONS, host_settings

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


def cmd_scenarios(args):
    from . import locations

    for kind, run in (("scenarios", "run"), ("sweeps", "sweep")):
        folder = locations.builtin_dir(kind)
        print(f"built-in {kind} (tmr-cosim {run} NAME; in {folder}):")
        described = locations.builtin_descriptions(kind)
        width = max(len(n) for n in described) + 2
        for name, text in described.items():
            print(f"  {name:<{width}}{text}")
    print("copy them into a folder to edit: tmr-cosim init DIR")
    return 0


def cmd_init(args):
    from . import locations

    dest = Path(args.dir)
    copied = locations.copy_builtins(dest, force=args.force)
    print(f"copied {copied} files into {dest}/scenarios and {dest}/sweeps; run one with "
          f"tmr-cosim run {dest}/scenarios/paper.toml")
    return 0


def cmd_new_block(args):
    from .newblock import new_block

    path = new_block(args.name, args.like, args.dir)
    print(f"wrote {path}: replace its model (reset_state, advance, compute_outputs), then "
          f"tmr-cosim run paper --swap observer={args.name}"
          if "observer" in args.like.lower() or args.like in ("FTESO", "LESO", "FESO")
          else f"wrote {path}: replace its model, then tmr-cosim build {args.name}")
    return 0


COMMANDS = {"new-block": cmd_new_block, "scenarios": cmd_scenarios, "init": cmd_init,
            "export-ssp": cmd_export_ssp, "host-env": cmd_host_env, "paper": cmd_paper,
            "study": cmd_study, "build": cmd_build, "validate": cmd_validate, "run": cmd_run,
            "compare": cmd_compare, "info": cmd_info, "plot": cmd_plot,
            "animate": cmd_animate, "sweep": cmd_sweep}


#: the errors that are one line on stderr and exit status 1 (besides ValueError, which
#: ScenarioError, UnsupportedFMU, TableError and DamagedFMU are, and FileNotFoundError):
#: (module, class), looked up only where the module was imported (else none was raised)
ONE_LINE = (("tmr_cosim.master", "RunError"), ("tmr_cosim.fmu.instance", "FMUCallError"),
            ("tmr_cosim.build", "BuildError"), ("tmr_cosim.outdir", "OutputError"),
            ("tmr_cosim.sweep.runner", "ClusterError"))
#: the interruptions, with their own exit status (``exit_code``)
STOPPED = (("tmr_cosim.master", "Interrupted"), ("tmr_cosim.sweep.runner", "SweepInterrupted"))


def _is(exc, names) -> bool:
    return any(isinstance(exc, cls) for mod, name in names
               if (cls := getattr(sys.modules.get(mod), name, None)) is not None)


def main(argv=None) -> int:
    import os

    from .cli_options import negative_numbers, take_fmu_dir
    from .outdir import speak_as_cli, unwind_on_sigterm

    speak_as_cli()  # remedies name --out and --force, not the API's out= and force=True
    unwind_on_sigterm()  # a SIGTERM before a command's own handler releases what it holds

    # the CLI draws into files only (a library user keeps their backend); matplotlib itself
    # is imported only by the commands that draw
    os.environ["MPLBACKEND"] = "Agg"
    try:
        os.getcwd()
    except FileNotFoundError:  # every relative path would fail, each with a bare errno
        print("error: the current folder no longer exists (deleted since this shell entered "
              "it): cd to a folder that does", file=sys.stderr)
        return 1
    parser = make_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    argv = take_fmu_dir(argv)
    debug = "--debug" in argv  # accepted before or after the subcommand
    args, extra = parser.parse_known_args(negative_numbers([a for a in argv if a != "--debug"]))
    if extra:  # the subcommand's usage, not the top level's
        sub = parser._subparsers._group_actions[0].choices.get(args.command) \
            if args.command else None
        (sub or parser).error(f"unrecognized arguments: {' '.join(extra)}")
    args.debug = debug
    if not args.command:
        parser.print_help()
        return 2
    try:
        return COMMANDS[args.command](args)
    except KeyboardInterrupt as exc:  # Ctrl-C, SIGTERM (outdir.Terminated), a run's or a
        if _is(exc, STOPPED):         # sweep's own interruption (its message)
            print(f"error: {exc}", file=sys.stderr)
        else:
            print(getattr(exc, "word", "interrupted"), file=sys.stderr)
        return getattr(exc, "exit_code", 130)
    except BrokenPipeError:  # the reader went away (`tmr-cosim info FTESO | head`)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except Exception as exc:
        return _failed(exc, debug)


def _failed(exc, debug) -> int:
    """One line on stderr and the exit status: an interruption's own, 1 for an expected
    error, 2 for a bug (with the way to its traceback)."""
    if debug:
        raise exc
    if isinstance(exc, (ValueError, FileNotFoundError)) or _is(exc, ONE_LINE):
        print(f"error: {exc}", file=sys.stderr)
        return 1
    from .outdir import FILE_ERRORS, file_error

    if isinstance(exc, OSError) and exc.errno in FILE_ERRORS:  # a full disk, a read-only one
        print(f"error: {file_error(exc)}", file=sys.stderr)
        return 1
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

    for name in ("stdout", "stderr"):  # closed by the caller (`>&-`): written to nowhere
        if getattr(sys, name) is None:
            setattr(sys, name, open(os.devnull, "w"))
    try:
        try:
            code = main()
        except KeyboardInterrupt as exc:  # Ctrl-C or SIGTERM before main's own handler
            print(getattr(exc, "word", "interrupted"), file=sys.stderr)
            code = getattr(exc, "exit_code", 130)
        sys.stdout.flush()
        sys.stderr.flush()
    except KeyboardInterrupt as exc:  # a second signal while the first was said
        code = getattr(exc, "exit_code", 130)
    instance = sys.modules.get("tmr_cosim.fmu.instance")  # no FMU loaded where not imported
    if instance is not None and instance.stock_binary_loaded():
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":
    entry_point()
