#!/usr/bin/env python3
"""Benchmark: an FMI 3.0 step against an FMI 2.0 step, the same blocks, the same master.

``scenarios/paper.toml`` (h = 0.1 ms) over ``--stop`` s, in this process, with the blocks'
FMI 2.0 FMUs (``fmus/``) and their FMI 3.0 FMUs (``fmus/fmi3/``, both built first where
missing), with held inputs and with interpolated ones (FMI 2.0: input derivatives; FMI 3.0:
the robot and the observer ask for theirs by intermediate update, two per RK4 sub-step and
block, answered by the C kernel). Interleaved, ``--repeats`` times; medians of the stepping
loop, and the FMI 3.0 / FMI 2.0 ratio of each coupling.

    python benchmarks/bench_fmi3.py [--stop 1] [--repeats 5]
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from tmr_cosim.build import ensure_built  # noqa: E402
from tmr_cosim.fmu import FMUCache  # noqa: E402
from tmr_cosim.load import read  # noqa: E402
from tmr_cosim.master import Execution  # noqa: E402
from tmr_cosim.scenario import check  # noqa: E402


def run(sc, out) -> float:
    cache = FMUCache()
    try:
        return Execution(check(sc, cache), out, cache=cache, quiet=True).run().loop_time
    finally:
        cache.cleanup()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--stop", type=float, default=1.0, help="simulated seconds per run")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    ensure_built(quiet=True, runtime="tmr", fmi_version="both")
    base = read(ROOT / "scenarios" / "paper.toml").with_overrides(stop=args.stop)
    cases = {(v, ip): base.with_fmi_version(v).with_overrides(input_interpolation=ip)
             for ip in ("none", "linear") for v in ("2", "3")}
    times = {k: [] for k in cases}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeats):
            for k, sc in cases.items():
                times[k].append(run(sc, Path(tmp) / f"{k[0]}-{k[1]}-{i}"))
    steps = base.experiment.n_steps
    load = os.getloadavg()
    print(f"# FMI 3.0 against FMI 2.0, paper.toml, {args.stop:g} s = {steps} steps, medians of "
          f"{args.repeats}, {time.strftime('%Y-%m-%d')}, load {load[0]:.2f} {load[1]:.2f} "
          f"{load[2]:.2f}")
    for ip, label in (("none", "held"), ("linear", "interpolated")):
        two, three = (statistics.median(times[(v, ip)]) for v in ("2", "3"))
        per_run = statistics.median(b / a for a, b in zip(times[("2", ip)], times[("3", ip)]))
        print(f"{label:<13} FMI 2.0 {1e6 * two / steps:6.1f} us/step   FMI 3.0 "
              f"{1e6 * three / steps:6.1f} us/step   FMI 3.0 / FMI 2.0 = {three / two:.2f} "
              f"(per-run ratios' median {per_run:.2f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
