"""The command line's commands and options, declared once (:data:`COMMANDS`), and the parser
made from them (:func:`make_parser`).  The experiment options come from the scenario's
experiment record (:data:`tmr_cosim.scenario.SETTINGS`: the TOML key, the API keyword, the
option, its help and unit are one declaration); the commands themselves are in
:mod:`tmr_cosim.cli`."""
from __future__ import annotations

import argparse
import os
from dataclasses import dataclass, field
from pathlib import Path

from . import __version__, locations

SCENARIO_HELP = ("scenario: a built-in name (see tmr-cosim scenarios), a TOML file or an SSP "
                 "package (.ssp)")
NO_FEEDTHROUGH_HELP = (
    "outputs of a block's FMU that depend on none of its inputs directly, for an FMU that "
    "declares no dependencies (e.g. one built with plain PythonFMU): --no-feedthrough "
    "observer='*' for all, or the outputs an algebraic-loop error lists, e.g. "
    "--no-feedthrough observer=v_hat,omega_hat,rho3_hat,rho4_hat,iota_v,iota_omega,psi_hat,"
    "theta_hat; in a comparison it applies to the variants that declare nothing; see "
    "docs/own-block.md")


def _experiment(p, only=None):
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


def _out(default: str, what: str = "output folder"):
    return [("--out", dict(metavar="DIR", help=f"{what} (default: {default}); a folder with an "
                           "earlier run's results is refused unless --force")),
            ("--force", dict(action="store_true",
                             help="replace the results of an earlier run in the output folder"))]


QUIET = ("--quiet", dict(action="store_true",
                         help="print nothing but errors (no progress, no summary)"))
SET = ("--set", dict(action="append", default=[], metavar="INSTANCE.PARAM=VALUE",
                     help="set a parameter (repeatable), e.g. --set robot.x0=1.0"))
NO_FEEDTHROUGH = ("--no-feedthrough", dict(action="append", default=[],
                                           metavar="INSTANCE=OUTPUT,...",
                                           help=NO_FEEDTHROUGH_HELP))
SWAP = ("--swap", dict(action="append", default=[], metavar="INSTANCE=FMU",
                       help="replace a block's FMU (repeatable), e.g. --swap observer=LESO or "
                            "--swap observer=./MyObserver.fmu"))
SWAP_VARIANTS = ("--swap", dict(required=True, action="append", metavar="INSTANCE=FMU,FMU,...",
                                help="the block and its variants, e.g. --swap "
                                     "observer=FTESO,LESO,FESO"))
EXPERIMENT = _experiment
FMI_VERSION = ("--fmi-version", dict(choices=["2", "3"], help="the built-in blocks as FMI 2.0 "
                                     "FMUs (fmus/, the default) or FMI 3.0 FMUs (fmus/fmi3/, "
                                     "built where missing); a block's own fmi_version in the "
                                     "scenario stays"))
RUN_OPTIONS = [
    ("--no-plots", dict(action="store_true", help="write results only")),
    ("--metrics", dict(action="store_true",
                       help="sum the per-run metrics at every step (Table 4's IAE and ITAE, "
                            "Table 5's settling times, position errors, peak torques) into "
                            "run.json")),
    ("--pdf", dict(action="store_true", help="also write the plots as PDF")),
    QUIET,
    ("--log", dict(action="store_true", help="print the FMUs' log messages")),
]
def _only(verb: str):
    return ("--input-interpolation", dict(choices=("linear", "none"),
                                          help=f"{verb} only this coupling (default: both, held "
                                               "and interpolated inputs)"))


@dataclass
class Command:
    name: str
    help: str
    description: str
    #: ``(names, add_argument keywords)``, or a function of the parser (a group of options)
    arguments: list = field(default_factory=list)


COMMANDS = [
    Command("scenarios", "list the built-in scenarios and sweeps",
            "List the scenarios and sweep files that come with tmr-cosim; run one by name "
            "(tmr-cosim run paper)."),
    Command("init", "copy the built-in scenarios and sweeps into a folder",
            "Copy the built-in scenarios and sweep files into DIR/scenarios and DIR/sweeps, to "
            "edit and run.",
            [("dir", dict(help="the folder to copy into (made if missing)")),
             ("--force", dict(action="store_true", help="replace files that are there"))]),
    Command("new-block", "start a new block with the ports of an existing one",
            "Write blocks/NAME.py, a block on this project's adapter with the ports, units, "
            "parameter defaults and declared output dependencies of the block (or .fmu) it "
            "copies, and a model body to replace. build, info, run --swap, compare, sweep and "
            "export-ssp then know it by name. Never overwrites a file or an existing block. See "
            "docs/own-block.md.",
            [("name", dict(help="the new block's name, a class name (e.g. MyObserver)")),
             ("--like", dict(required=True, metavar="BLOCK",
                             help="the block (or .fmu file) whose ports to copy, e.g. FTESO")),
             ("--dir", dict(metavar="DIR", help="where to write it (default: blocks/ of the "
                                                "checkout, else ./blocks)"))]),
    Command("build", "build the block FMUs",
            "Build the block FMUs (the same as python build_fmus.py) into fmus/ of the "
            "checkout, else the per-user cache, or --fmu-dir DIR.",
            [("names", dict(nargs="*", metavar="BLOCK", help="blocks to build (default: all)")),
             (("--dest", "--fmu-dir"), dict(dest="dest", metavar="DIR", help="output folder "
                                            "(default: fmus/ of the checkout, else "
                                            "$TMR_FMU_DIR or ~/.cache/tmr-cosim/fmus)")),
             ("--quiet", dict(action="store_true", help="print nothing on success")),
             ("--runtime", dict(choices=["auto", "tmr", "stock"],
                                help="the FMI runtime inside the FMUs: tmr (the project's "
                                     "tmr-fmi2), stock (PythonFMU's binary) or auto (tmr where "
                                     "a C compiler is found; the default, or "
                                     "$TMR_FMI_RUNTIME)")),
             ("--fmi-version", dict(choices=["2", "3", "both"], default="2",
                                    help="FMI 2.0 FMUs (2, the default, into DIR), FMI 3.0 "
                                         "FMUs (3, into DIR/fmi3/) or both"))]),
    Command("validate", "check a scenario, print the stepping order",
            "Check a scenario against its FMUs and print the stepping order and which value "
            "each input sees. Nothing is run.",
            [("scenario", dict(help=SCENARIO_HELP)), NO_FEEDTHROUGH, SWAP, SET, EXPERIMENT,
             FMI_VERSION]),
    Command("run", "run a scenario: results.csv, the resolved scenario, plots",
            "Run a scenario. Writes DIR/results.csv, DIR/scenario.toml (the resolved scenario, "
            "to repeat the run exactly), DIR/run.json and the plots. Builds missing or stale "
            "FMUs first.",
            [("scenario", dict(help=SCENARIO_HELP)), NO_FEEDTHROUGH, SWAP, EXPERIMENT, SET,
             FMI_VERSION, *_out("out/<scenario name>"), *RUN_OPTIONS]),
    Command("compare", "run variants of a scenario and tabulate the indices",
            "Run the scenario once per FMU given to --swap and print the paper's Table 4 "
            "indices (IAE and ITAE of the ZNN errors and of the velocity estimation errors), "
            "with overlay plots.",
            [("scenario", dict(help=SCENARIO_HELP)), NO_FEEDTHROUGH, SWAP_VARIANTS, EXPERIMENT,
             SET, FMI_VERSION,
             *_out("out/<scenario name>_compare_<block>, one folder per variant in it"),
             *RUN_OPTIONS]),
    Command("info", "ports, units, parameters and defaults of one FMU",
            "Describe one FMU: a block name (e.g. TrackedRobot) or a path to an .fmu file.",
            [("fmu", dict(help="a block name (e.g. FTESO; any case) or a path to an .fmu "
                               "file"))]),
    Command("paper", "recompute the paper's Tables 4 and 5, a step-size study and the figures "
                     "into a report folder",
            "Run the co-simulation and the continuous-time loop for FTESO, LESO, FESO "
            "(noise-free) and FTESO (noisy), the step-size study, and write DIR/report.md with "
            "the tables beside the paper's, DIR/figures and DIR/data.json. The full 120 s runs "
            "take 20 minutes to an hour on two cores.",
            [(("--stop-time", "--stop"), dict(dest="stop", type=float, default=120.0,
                                              metavar="T", help="simulated seconds of each run "
                                                                "(default 120, the paper's)")),
             ("--study-stop", dict(type=float, default=1.0, metavar="S",
                                   help="simulated seconds of the step-size study runs "
                                        "(default 1)")),
             ("--out", dict(default="out/paper_report", metavar="DIR",
                            help="report folder (default out/paper_report)")),
             ("--force", dict(action="store_true", help="replace an earlier report there")),
             QUIET, _only("run")]),
    Command("study", "step-size study: sampled loop against the continuous loop",
            "Run the sampled loop (the co-simulation's exact semantics, without FMI) at each "
            "communication step, with held and with interpolated inputs, against the "
            "continuous-time loop: the largest difference per signal, the observed order of "
            "convergence and the largest stable step of each coupling.",
            [("scenario", dict(help="a paper-shaped scenario TOML file (the paper's instance "
                                    "names)")),
             ("--steps", dict(default="1e-3,5e-4,2.5e-4,1e-4,5e-5,2.5e-5",
                              help="comma-separated communication steps [s] (each must divide "
                                   "1 ms)")),
             ("--stop-time", dict(type=float, default=1.0, metavar="T",
                                  help="simulated seconds of each run (default 1)")),
             _only("study"),
             *_out("out/<scenario name>_study", "folder for step_study.png and study.txt")]),
    Command("sweep", "many runs of a scenario (grid, zip, Monte-Carlo) on Dask",
            "Run a sweep file (sweeps/*.toml): a base scenario and what varies (a grid, lists "
            "taken together, seeded random samples), one Dask task per run, on a local cluster "
            "or an existing scheduler. Writes DIR/sweep.csv as runs finish (the same command "
            "again resumes) and DIR/sweep.png.",
            [("sweep", dict(help="a sweep file (TOML), or a built-in sweep's name ("
                                 f"{', '.join(locations.builtin_names('sweeps'))})")),
             ("--workers", dict(type=int, metavar="N",
                                help="worker processes of the local cluster, one thread each "
                                     "(default: the machine's cores)")),
             ("--scheduler", dict(metavar="tcp://HOST:PORT",
                                  help="an existing Dask scheduler (nothing local is started)")),
             ("--out", dict(metavar="DIR", help="output folder (default: out/<sweep name>)")),
             ("--stop-time", dict(type=float, metavar="T", help="stop time of every run [s]")),
             ("--keep-runs", dict(action="store_true",
                                  help="keep each run's results folder under DIR/runs/")),
             ("--force", dict(action="store_true",
                              help="replace a sweep.csv of another sweep in DIR (the same "
                                   "sweep resumes without it)")),
             ("--dry-run", dict(action="store_true", help="check the sweep and print its "
                                                          "runs, without running anything")),
             ("--no-plots", dict(action="store_true", help="no sweep.png")), FMI_VERSION,
             QUIET]),
    Command("export-ssp", "write a scenario as an SSP 1.0 package",
            "Write SCENARIO (TOML or SSP) as an SSP 1.0 package: SystemStructure.ssd and the "
            "FMUs under resources/, with the annotations libcosim and OMSimulator read.",
            [("scenario", dict(help="scenario: a built-in name, a TOML file or an SSP "
                                    "package")),
             ("output", dict(help="the .ssp file to write (an existing one is refused unless "
                                  "--force)")),
             ("--force", dict(action="store_true", help="replace an existing .ssp file")),
             NO_FEEDTHROUGH, SWAP, SET, FMI_VERSION]),
    Command("host-env", "optional settings for FMI hosts (none are needed)",
            "No host needs settings for these FMUs: they find a Python themselves.  This prints "
            "the one optional setting, TMR_FMI2_PYTHON, that makes them start the interpreter "
            "running this command in a host that has no Python of its own."),
    Command("plot", "draw the paper's figures from a results file",
            "Draw the figures (trajectory, pose, velocities, disturbances, torques, errors) "
            "from a results.csv written by run, compare or paper.",
            [("results", dict(help="a results.csv of this tool, or the run's folder")),
             ("--out", dict(metavar="DIR", help="folder for the figures (default: beside it)")),
             ("--pdf", dict(action="store_true", help="also write PDF"))]),
    Command("animate", "a GIF (or MP4) of the robot following the figure eight",
            "Write an animation of the robot (its body between two tracks) following the "
            "figure eight, with the reference point it chases, from a results.csv.",
            [("results", dict(help="a results.csv of this tool")),
             ("--out", dict(metavar="FILE", help="the .gif or .mp4 to write (default: "
                                                 "animation.gif beside the results)")),
             ("--fps", dict(type=int, default=20, help="frames per second (default 20)")),
             ("--duration", dict(type=float, default=10.0, metavar="S",
                                 help="seconds of animation covering the whole run (default "
                                      "10)")),
             ("--scale", dict(type=float, default=4.0,
                              help="how many times its size the robot is drawn (default 4)")),
             ("--force", dict(action="store_true", help="replace the file if it is there"))]),
]


class _Formatter(argparse.HelpFormatter):
    """argparse's help, with a long option example (a list of outputs) kept whole so that it
    can be pasted."""

    def _split_lines(self, text, width):
        import textwrap

        return textwrap.wrap(" ".join(text.split()), width, break_long_words=False,
                             break_on_hyphens=False)


def make_parser() -> argparse.ArgumentParser:
    """The parser of every command in :data:`COMMANDS`."""
    parser = argparse.ArgumentParser(
        formatter_class=_Formatter, prog="tmr-cosim",
        description="FMI 2.0 and 3.0 co-simulation of a tracked mobile robot with an "
                    "FTESO-based FXZNN controller (block FMUs built with PythonFMU, master on "
                    "fmpy).")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    parser.add_argument("--fmu-dir", metavar="DIR",
                        help="where the block FMUs are built and found (default: fmus/ of the "
                             "checkout, else $TMR_FMU_DIR or ~/.cache/tmr-cosim/fmus); also "
                             "accepted after the command")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for cmd in COMMANDS:
        p = sub.add_parser(cmd.name, help=cmd.help, description=cmd.description,
                           formatter_class=_Formatter)
        for arg in cmd.arguments:
            if callable(arg):
                arg(p)
            else:
                names, kwargs = arg
                p.add_argument(*((names,) if isinstance(names, str) else names), **kwargs)
    return parser


#: options that take a number: "--step-size -1e-4" must reach the checks, not argparse's
NUMERIC = ("--start-time", "--stop-time", "--stop", "--step-size", "--output-interval",
           "--study-stop", "--fps", "--duration", "--scale", "--workers")


def negative_numbers(argv: list) -> list:
    """``--opt -1e-4`` becomes ``--opt=-1e-4``: argparse takes ``-1e-4`` for an option."""
    out, i = [], 0
    while i < len(argv):
        arg = argv[i]
        if arg in NUMERIC and i + 1 < len(argv) and argv[i + 1].startswith("-"):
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


def take_fmu_dir(argv: list) -> list:
    """``--fmu-dir DIR`` (or ``--fmu-dir=DIR``), before or after the subcommand: where the
    block FMUs are built and found, for this command and the processes it starts."""
    out, i = [], 0
    while i < len(argv):
        a = argv[i]
        if a == "--fmu-dir" and i + 1 < len(argv) and argv[0] != "build":
            os.environ["TMR_FMU_DIR"] = _fmu_dir(argv[i + 1])
            i += 2
            continue
        if a.startswith("--fmu-dir=") and argv[0] != "build":
            os.environ["TMR_FMU_DIR"] = _fmu_dir(a.split("=", 1)[1])
        else:
            out.append(a)
        i += 1
    return out


def _fmu_dir(text: str) -> str:
    if not text.strip():  # Path("") is the current folder: seven FMUs written there
        raise SystemExit("error: --fmu-dir '': give a folder (e.g. --fmu-dir fmus)")
    return str(Path(text).expanduser().absolute())


# ------------------------------------------------ the arguments, for the API
def scenario_of(args, swap=()):
    """The scenario the command line names, with its ``--swap``, ``--set``,
    ``--no-feedthrough`` and experiment options applied (blamed on the command line)."""
    from .load import read
    from .scenario import SETTINGS

    settings = {f.name: getattr(args, f.metadata["api"], None) for f in SETTINGS}
    sc = read(args.scenario).with_fmi_version(getattr(args, "fmi_version", None))
    return sc.with_overrides(
        swap=swap, set_=getattr(args, "set", []),
        no_feedthrough=getattr(args, "no_feedthrough", []), **settings)


def provenance_of(args, swap=()) -> dict:
    """The command line and its overrides, for run.json."""
    import sys

    from .scenario import SETTINGS

    given = [("swap", list(swap)), ("set", list(getattr(args, "set", []))),
             ("fmi_version", getattr(args, "fmi_version", None))] + [
        (f.metadata["api"], getattr(args, f.metadata["api"], None)) for f in SETTINGS]
    return {"command": ["tmr-cosim"] + sys.argv[1:], "cwd": str(Path.cwd()),
            "overrides": {k: v for k, v in given if v not in (None, [])}}


def compare_variants(args, base):
    """``(block, [FMU, ...])`` of compare's ``--swap BLOCK=FMU,FMU,...`` (one, and only one)."""
    from .scenario import COMMAND_LINE, Problem, ScenarioError

    if len(args.swap) != 1:
        raise ScenarioError([Problem(COMMAND_LINE, " ".join(f"--swap {s}" for s in args.swap),
                                     "compare varies one block: give --swap once, "
                                     "BLOCK=FMU,FMU,...")], "the command line")
    (swap,) = args.swap
    inst, _, fmus = swap.partition("=")
    variants = [f for f in fmus.split(",") if f]
    if not inst or not variants:
        raise ScenarioError([Problem(COMMAND_LINE, f"--swap {swap}",
                                     "expected INSTANCE=FMU,FMU,...")], "the command line")
    if inst not in {b.name for b in base.blocks}:
        base.with_overrides(swap=[f"{inst}={variants[0]}"])  # raises, blaming --swap
    return inst, [str(Path(f).absolute()) if f.lower().endswith(".fmu") else f
                  for f in variants]
