#!/usr/bin/env python3
"""Benchmark: ``tmr-cosim sweep FILE --dry-run`` of a large grid (every run resolved and
checked, nothing run): the wall time of the whole command, median of ``--repeats``, per run
and scaled to 100 000 runs, and the largest resident memory of the repeats.  The grid is the paper's scenario over controller.gamma x
controller.g3 (``--runs`` of them, default 5000), written to a temporary folder.

    python benchmarks/bench_dry_run.py [--runs 5000] [--repeats 3]
"""
from __future__ import annotations

import argparse
import math
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def sweep_file(folder: Path, runs: int) -> Path:
    nx = int(math.sqrt(runs))
    ny = runs // nx
    xs = ", ".join(f"{50.0 + i:g}" for i in range(nx))
    ys = ", ".join(f"{1.0 + 0.5 * i:g}" for i in range(ny))
    f = folder / "grid.toml"
    f.write_text(f'name = "grid"\nscenario = "{ROOT / "scenarios" / "paper.toml"}"\n'
                 f'metrics = ["iae_znn_v"]\n[grid]\n"controller.gamma" = [{xs}]\n'
                 f'"controller.g3" = [{ys}]\n')
    return f, nx * ny


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5000)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        f, n = sweep_file(Path(tmp), args.runs)
        walls = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            r = subprocess.run([sys.executable, "-m", "tmr_cosim.cli", "sweep", str(f),
                                "--dry-run"], capture_output=True, text=True, cwd=tmp)
            walls.append(time.perf_counter() - t0)
            if r.returncode != 0:
                sys.exit(f"the dry run failed: {r.stderr.strip()}")
    wall = statistics.median(walls)
    print(f"# sweep --dry-run of a {n}-run grid, {time.strftime('%Y-%m-%d')}, median of "
          f"{args.repeats}")
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024  # kB on Linux
    print(f"wall {wall:.2f} s ({', '.join(f'{w:.2f}' for w in walls)}); {wall / n * 1e3:.2f} ms "
          f"per run; {wall / n * 1e5:.0f} s per 100 000 runs; peak memory {peak:.0f} MB")


if __name__ == "__main__":
    main()
