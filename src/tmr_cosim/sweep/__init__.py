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

The package, by what a reader looks for: the sweep file (:mod:`.file`), the plan of its runs
(:mod:`.plan`: keys, distributions, rows, run keys), the runner on Dask (:mod:`.runner`), the
table (:mod:`.table`, sweep.csv) and the figure (:mod:`.figures`).
"""
from __future__ import annotations

from .figures import plot_sweep
from .file import MAX_RUNS, WHAT, Run, Sweep, load
from .plan import SCENARIO_KEY, apply, run_key
from .runner import ClusterError, SweepInterrupted, run_sweep, run_task, threading_main
from .table import SweepTable, dry_run_text, read_table

__all__ = ["MAX_RUNS", "SCENARIO_KEY", "WHAT", "ClusterError", "Run", "Sweep",
           "SweepInterrupted",
           "SweepTable", "apply", "dry_run_text", "load", "plot_sweep", "read_table",
           "run_key", "run_sweep", "run_task", "threading_main"]
