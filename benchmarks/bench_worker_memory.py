#!/usr/bin/env python3
"""Benchmark: a sweep worker's memory over many short runs.  ``tmr-cosim sweep`` of
``--runs`` runs of the paper's scenario of 1 ms each (a grid over controller.gamma) on one
local worker, the resident memory of the command and of its worker sampled every second;
printed: the worker's memory after the first tenth of the runs and at the end, and the growth
per run between them.  Once as the tool starts its workers (Dask's statistical profiler off),
once with ``DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=true`` (Dask's default), one after
the other on the same machine.

    python benchmarks/bench_worker_memory.py [--runs 600]
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psutil

ROOT = Path(__file__).resolve().parents[1]


def sweep_file(folder: Path, runs: int) -> Path:
    gammas = ", ".join(f"{100.0 + 0.01 * i:.2f}" for i in range(runs))
    f = folder / "many.toml"
    f.write_text(f'name = "many"\nscenario = "{ROOT / "scenarios" / "paper.toml"}"\n'
                 f'metrics = ["iae_znn_v"]\n[experiment]\nstop = 0.001\n[grid]\n'
                 f'"controller.gamma" = [{gammas}]\n')
    return f


def child_rss(proc: psutil.Process) -> dict:
    """The resident memory (MB) of each of the command's child processes, by pid."""
    sizes = {}
    for child in proc.children(recursive=True):
        try:
            sizes[child.pid] = child.memory_info().rss / 1e6
        except psutil.Error:
            pass
    return sizes


def measure(sweep: Path, out: Path, runs: int, profiler: bool) -> dict:
    env = dict(os.environ)
    env.pop("DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED", None)
    if profiler:
        env["DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED"] = "true"
    cmd = [sys.executable, "-m", "tmr_cosim.cli", "sweep", str(sweep), "--workers", "1",
           "--out", str(out)]
    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
    proc, samples = psutil.Process(p.pid), []  # (s, runs done, {pid: MB})
    while p.poll() is None:
        csv = out / "sweep.csv"
        done = max(0, len(csv.read_text().splitlines()) - 1) if csv.is_file() else 0
        samples.append((time.perf_counter() - t0, done, child_rss(proc)))
        time.sleep(1.0)
    err = p.stderr.read().decode(errors="replace")
    if p.returncode != 0:
        sys.exit(f"the sweep failed: {(err.strip().splitlines() or [p.returncode])[-1]}")
    # the worker: the largest child once a tenth of the runs are done (its nanny is
    # smaller), followed to the first sample after its last run (it ends with the sweep)
    first = next(s for s in samples if s[1] >= runs // 10 and s[2])
    worker = max(first[2], key=first[2].get)
    alive = [s for s in samples if worker in s[2]]
    last = next(s for s in alive if s[1] == alive[-1][1])
    first, last = ((s[0], s[1], s[2][worker]) for s in (first, last))
    return {"wall": time.perf_counter() - t0, "first": first, "last": last,
            "per_run_kB": (last[2] - first[2]) * 1e3 / max(1, last[1] - first[1])}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=600)
    args = ap.parse_args()
    print(f"# a sweep of {args.runs} runs of 1 ms on one local worker, "
          f"{time.strftime('%Y-%m-%d')}")
    with tempfile.TemporaryDirectory() as tmp:
        sweep = sweep_file(Path(tmp), args.runs)
        for profiler in (False, True):
            m = measure(sweep, Path(tmp) / f"out{int(profiler)}", args.runs, profiler)
            (_, n0, mb0), (_, n1, mb1) = m["first"], m["last"]
            print(f"Dask's profiler {'on ' if profiler else 'off'}: worker {mb0:.1f} MB after "
                  f"{n0} runs, {mb1:.1f} MB after {n1}; {m['per_run_kB']:.1f} kB a run; "
                  f"sweep {m['wall']:.0f} s")


if __name__ == "__main__":
    main()
