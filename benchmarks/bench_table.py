"""A big table block: the time and memory ``validate`` and ``run`` take for it.

    python benchmarks/bench_table.py [--mib 250] [--stop 0.01] [--keep DIR]

Writes a recorded robot log (time, x, y, theta, tau_l, tau_r; floats as ``repr``, a row every
0.1 ms) of about ``--mib`` MiB into a temporary folder, and a scenario that replays it into a
lone FTESO (docs/master.md's replay), then times ``tmr-cosim validate`` and ``tmr-cosim run
--stop-time STOP --no-plots`` on it, each in a child process: the wall time and the child's
peak resident memory (``ru_maxrss``) are printed, for each of ``--repeats`` rounds, and their
medians.
"""
from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
COLUMNS = ("x", "y", "theta", "tau_l", "tau_r")


def write_log(path: Path, mib: float) -> int:
    """The log of about ``mib`` MiB at ``path``; its number of rows."""
    rng = np.random.default_rng(1)
    rows_per_chunk, written, n = 100_000, 0, 0
    with open(path, "w") as f:
        f.write("time," + ",".join(COLUMNS) + "\n")
        while written < mib * 2**20:
            t = (n + np.arange(rows_per_chunk)) * 1e-4
            values = rng.standard_normal((rows_per_chunk, len(COLUMNS)))
            text = "".join(",".join(map(repr, (float(ti), *map(float, row)))) + "\n"
                           for ti, row in zip(t, values))
            f.write(text)
            written += len(text)
            n += rows_per_chunk
    return n


def timed(args: list[str]) -> tuple[float, float]:
    """``(wall s, peak RSS MiB)`` of ``tmr-cosim ARGS`` in a child (a child of its own, so
    that ru_maxrss is its own)."""
    probe = ("import resource, subprocess, sys, time; t0 = time.perf_counter(); "
             "r = subprocess.run(sys.argv[1:]); dt = time.perf_counter() - t0; "
             "print(dt, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024); "
             "sys.exit(r.returncode)")
    out = subprocess.run([sys.executable, "-c", probe, sys.executable, "-m", "tmr_cosim.cli",
                          *args], capture_output=True, text=True, cwd=ROOT)
    if out.returncode != 0:
        sys.exit(f"tmr-cosim {' '.join(args)} failed:\n{out.stderr}")
    wall, rss = out.stdout.split()[-2:]
    return float(wall), float(rss)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mib", type=float, default=250)
    ap.add_argument("--stop", type=float, default=0.01)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--keep", help="write the table and scenario here (else a temporary folder)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench_table_") as tmp:
        folder = Path(args.keep or tmp)
        folder.mkdir(parents=True, exist_ok=True)
        log = folder / "robot_log.csv"
        t0 = time.perf_counter()
        rows = write_log(log, args.mib)
        print(f"table: {log.stat().st_size / 2**20:.0f} MiB, {rows} rows, {len(COLUMNS) + 1} "
              f"columns (written in {time.perf_counter() - t0:.0f} s)")
        scenario = folder / "replay.toml"
        scenario.write_text(
            'name = "replay"\nconnections = [' + ", ".join(
                f'"log.{c} -> observer.{c}"' for c in COLUMNS) + ']\n[experiment]\nstop = '
            f'{args.stop}\nstep = 1e-4\n[blocks.log]\ntable = "robot_log.csv"\n'
            '[blocks.observer]\nfmu = "FTESO"\n')
        results = {"validate": [], "run": []}
        for k in range(args.repeats):
            for what, cmd in (("validate", ["validate", scenario]),
                              ("run", ["run", scenario, "--no-plots", "--force", "--out",
                                       folder / "out"])):
                wall, rss = timed([str(c) for c in cmd])
                results[what].append((wall, rss))
                print(f"round {k + 1}: {what:8s} {wall:7.1f} s  {rss:7.0f} MiB peak")
        for what, got in results.items():
            print(f"median {what:8s} {statistics.median(w for w, _ in got):7.1f} s  "
                  f"{statistics.median(r for _, r in got):7.0f} MiB peak")


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    main()
