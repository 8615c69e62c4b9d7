#!/usr/bin/env python3
"""Benchmark: a sweep of 8 runs on one worker against two, and the per-run overhead.

- ``serial`` and ``parallel``: ``sweeps/observers.toml``'s first 8 runs (FTESO and LESO under
  noise kinds 0-3) at ``--stop`` s each (default 3 s = 30 000 steps), through
  :func:`tmr_cosim.sweep.run_sweep` on a local Dask cluster of 1 and of 2 worker processes
  (cluster start included: it is part of what a user waits for), ``--repeats`` times
  interleaved; medians and the speed-up.
- ``overhead``: the same 8 runs of a single step (0.1 ms) on 2 workers: what is left is
  scheduling, shipping the FMUs, loading them, initializing and the metrics, per run; the
  cluster's start-up is given apart.

    python benchmarks/bench_sweep.py [--stop 3] [--repeats 3]
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from tmr_cosim.build import ensure_built  # noqa: E402
from tmr_cosim.sweep import load, run_sweep  # noqa: E402


def eight(stop: float):
    sweep = load(ROOT / "sweeps" / "observers.toml", stop=stop)
    runs = [r for r in sweep.runs if r.values["observer"] in ("FTESO", "LESO")
            and r.values["noise.kind"] < 4]
    return replace(sweep, runs=runs)


def timed(sweep, workers: int) -> tuple[float, dict]:
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        summary = run_sweep(sweep, Path(tmp) / "out", workers=workers, quiet=True)
        wall = time.perf_counter() - t0
    assert summary["ran"] == len(sweep.runs) and summary["failed"] == 0, summary
    return wall, summary


def cluster_start() -> float:
    from distributed import Client, LocalCluster

    t0 = time.perf_counter()
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=":0", silence_logs=40) as cluster, Client(cluster):
        started = time.perf_counter() - t0
    return started


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stop", type=float, default=3.0, help="simulated seconds per run")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    ensure_built(quiet=True)
    sweep = eight(args.stop)
    tiny = eight(1e-4)
    times = {"serial": [], "parallel": [], "overhead": [], "start": []}
    for _ in range(args.repeats):
        times["serial"].append(timed(sweep, 1)[0])
        times["parallel"].append(timed(sweep, 2)[0])
        times["overhead"].append(timed(tiny, 2)[0])
        times["start"].append(cluster_start())
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"# sweep benchmark, {time.strftime('%Y-%m-%d')}: 8 runs of {args.stop:g} s "
          f"(h = 0.1 ms), {args.repeats} repeats, medians, cluster start included")
    for k in ("serial", "parallel"):
        print(f"{k:<9} ({1 if k == 'serial' else 2} worker{'s' if k != 'serial' else ''}) "
              f"{med[k]:7.2f} s   ({min(times[k]):.2f}..{max(times[k]):.2f})")
    speedups = [s / p for s, p in zip(times["serial"], times["parallel"])]
    print(f"speed-up with 2 workers: {med['serial'] / med['parallel']:.2f} (per-repeat median "
          f"{statistics.median(speedups):.2f}; goal >= 1.7)")
    per_run = (med["overhead"] - med["start"]) * 2 / len(tiny.runs)
    print(f"8 runs of one step on 2 workers: {med['overhead']:.2f} s, of which the cluster's "
          f"start {med['start']:.2f} s; per run and worker {per_run:.3f} s (scheduling, the "
          "FMUs shipped and loaded, initialization, metrics; goal <= 0.5 s)")


if __name__ == "__main__":
    main()
