#!/usr/bin/env python3
"""Benchmark: communication-step control (``step_tolerance``) against fixed steps.

On ``scenarios/paper.toml`` over ``--stop`` s (default 3 s): fixed 0.1 ms with held and with
interpolated inputs, fixed 0.5 ms held (the held coupling's largest stable step), and the step
control at several tolerances (held inputs, steps between 1 us and 0.5 ms).  For each: the
steps taken (accepted, rejected), the median wall time of ``--repeats`` runs, and the robot's
position error against the continuous loop (one ODE, RK45 at rtol 1e-7, recorded every
0.1 ms and interpolated onto each run's recorded times): the largest over t >= 10 ms and the
error at the stop time.

    python benchmarks/bench_step_control.py [--stop 3] [--repeats 3]
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from tmr_cosim import api  # noqa: E402
from tmr_cosim.continuous import ContinuousLoop  # noqa: E402
from tmr_cosim.load import read  # noqa: E402
from tmr_cosim.reference_model import LoopConfig  # noqa: E402


def contenders(stop):
    held = dict(input_interpolation="none")
    out = [("fixed 0.1 ms, interpolated", dict(step_size=1e-4, output_interval=1e-4)),
           ("fixed 0.1 ms, held", dict(held, step_size=1e-4, output_interval=1e-4)),
           ("fixed 0.5 ms, held", dict(held, step_size=5e-4, output_interval=5e-4))]
    for tol in (1e-2, 1e-3, 1e-4):
        out.append((f"step control, tol {tol:g}", dict(held, step_size=1e-4, step_tolerance=tol,
                                                       step_min=1e-6, step_max=5e-4,
                                                       output_interval=0)))  # every step
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stop", type=float, default=3.0)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    sc = read(ROOT / "scenarios" / "paper.toml")
    ref, _ = ContinuousLoop(LoopConfig.from_scenario(sc)).run(
        stop=args.stop, record_dt=1e-4, method="RK45", rtol=1e-7, atol=1e-9)
    print(f"# step control, paper.toml over {args.stop:g} s, {time.strftime('%Y-%m-%d')}, "
          f"{args.repeats} runs each (median wall time)")
    print(f"{'contender':<30}{'accepted':>10}{'rejected':>10}{'wall [s]':>10}"
          f"{'max pos err [m]':>17}{'at stop [m]':>13}")
    for label, opts in contenders(args.stop):
        walls = []
        for _ in range(args.repeats):
            t = time.perf_counter()
            r = api.simulate("paper", stop_time=args.stop, **opts)
            walls.append(time.perf_counter() - t)
        d = r.data
        ex = np.interp(d["time"], ref["time"], ref["robot.x"])
        ey = np.interp(d["time"], ref["time"], ref["robot.y"])
        err = np.hypot(d["robot.x"] - ex, d["robot.y"] - ey)
        late = d["time"] >= 0.01
        sc_meta = r.record.get("step_control") or {}
        accepted = sc_meta.get("accepted_steps", r.record["steps_done"])
        rejected = sc_meta.get("rejected_steps", 0)
        print(f"{label:<30}{accepted:>10}{rejected:>10}{statistics.median(walls):>10.2f}"
              f"{err[late].max():>17.2e}{err[-1]:>13.2e}", flush=True)


if __name__ == "__main__":
    main()
