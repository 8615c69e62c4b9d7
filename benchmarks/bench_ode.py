#!/usr/bin/env python3
"""Benchmark: the paper's loop as one ODE of Model Exchange FMUs (scenarios/paper_ode.toml:
seven FMUs, RK45 at rtol 1e-3) against continuous.py's plain-Python right-hand side under the
same solve_ivp settings (issue 37's target: at most 1.5 times).

Both integrate the same equations with the same steps (tests/test_one_ode.py: the same number
of right-hand sides, the values equal to round-off).  Printed, for ``--stop`` seconds of the
paper (median of ``--repeats`` interleaved runs): the wall time of each, its right-hand-side
evaluations and the cost of one, and the ratios.  The ODE's time is the master's stepping
(run.json ``stepping_time_s``: the solver, the right-hand sides through the FMUs, the grid
points' evaluations, the recording), the target's measure; its ``wall_time_s`` (that and the
FMUs' instantiation and initialization, a fixed cost continuous.py has not) is printed too.

    python benchmarks/bench_ode.py [--stop 2] [--repeats 5] [--method RK45] [--rtol 1e-3]
"""
from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stop", type=float, default=2.0, help="simulated seconds")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--method", default="RK45", help="the solver of both (scipy's)")
    ap.add_argument("--rtol", type=float, default=1e-3)
    args = ap.parse_args()

    import tmr_cosim
    from tmr_cosim.continuous import ContinuousLoop
    from tmr_cosim.load import read
    from tmr_cosim.reference_model import LoopConfig

    sc = read(ROOT / "scenarios" / "paper_ode.toml").with_overrides(
        stop=args.stop, ode_solver=args.method, ode_rtol=args.rtol)
    exp = sc.experiment
    cfg = LoopConfig.from_scenario(read(ROOT / "scenarios" / "paper.toml"))
    tmr_cosim.build_fmus(quiet=True)
    ode_t, cont_t, wall_t = [], [], []
    for _ in range(args.repeats):
        run = tmr_cosim.simulate(sc, build=False)
        ode_t.append(run.record["stepping_time_s"])
        wall_t.append(run.record["wall_time_s"])
        ode = run.record["model_exchange"]["ode"]
        loop = ContinuousLoop(cfg)
        _, info = loop.run(stop=args.stop, method=args.method, rtol=exp.ode_rtol,
                           atol=exp.ode_atol, record_dt=exp.step * exp.record_every)
        cont_t.append(info["wall_time_s"])
    a, b = statistics.median(ode_t), statistics.median(cont_t)
    n_ode, n_cont = ode["derivatives"], info["rhs_evaluations"]
    print(f"{args.stop:g} s of the paper, {args.method} rtol {exp.ode_rtol:g} atol "
          f"{exp.ode_atol:g}, medians of {args.repeats}")
    w = statistics.median(wall_t)
    print(f"{'contender':<44} {'time s':>8} {'RHS':>7} {'us/RHS':>8}")
    print(f"{'one ODE of seven ME FMUs (paper_ode.toml)':<44} {a:8.3f} {n_ode:7d} "
          f"{1e6 * a / n_ode:8.1f}")
    print(f"{'continuous.py (plain Python)':<44} {b:8.3f} {n_cont:7d} {1e6 * b / n_cont:8.1f}")
    print(f"ratio ODE / continuous.py: {a / b:.2f} (target <= 1.5)")
    print(f"the ODE run's wall time with the FMUs' instantiation and initialization: {w:.3f} s "
          f"({w / b:.2f} times continuous.py)")


if __name__ == "__main__":
    sys.exit(main())
