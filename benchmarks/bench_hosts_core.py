#!/usr/bin/env python3
"""Benchmark: the FMUs in third-party hosts, the compiled math core against the pure one.

TrackedRobot and FTESO, each alone, 1 s at h = 0.1 ms (10 000 steps, inputs at their start
values), in

``fmpy``    fmpy's ``simulate_fmu`` (a child process of this Python, the FMU's tmr-fmi2 in the
            host's own CPython)
``fmusim``  Reference-FMUs' fmusim (C, no Python: the FMU starts the CPython it was built
            with), where it is installed (``../shared/hosts/build-fmusim.sh``; ``--fmusim``)

each with the FMU's compiled core and with ``TMR_PURE_PYTHON=1``, in a clean environment
(``PATH=/usr/bin:/bin`` and nothing else, as a user's tool would start).  A run's wall time
includes starting the host and the FMU; the stepping alone is the difference between runs of
1 s and of 0.01 s.  Interleaved, ``--repeats`` times; medians.

    python benchmarks/bench_hosts_core.py [--repeats 5] [--fmusim PATH]
"""
from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

FMPY = ("import sys; from fmpy import simulate_fmu; "
        "simulate_fmu(sys.argv[1], stop_time=float(sys.argv[2]), step_size=1e-4, "
        "output_interval=1e-4, fmi_type='CoSimulation')")


def _command(host: str, fmu: Path, stop: float, out: Path, fmusim: str) -> list:
    if host == "fmpy":
        return [sys.executable, "-c", FMPY, str(fmu), str(stop)]
    return [fmusim, "--interface-type", "cs", "--stop-time", str(stop), "--output-interval",
            "1e-4", "--output-file", str(out), str(fmu)]


def _time(cmd: list, pure: bool) -> float:
    env = {"PATH": "/usr/bin:/bin"}
    if pure:
        env["TMR_PURE_PYTHON"] = "1"
    t = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=900)
    dt = time.perf_counter() - t
    if r.returncode != 0:
        sys.exit(f"bench_hosts_core: {' '.join(cmd[:2])} failed: {r.stderr.strip()[-300:]}")
    return dt


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--fmusim", default=shutil.which("fmusim") or str(
        Path.home() / ".cache" / "tmr-hosts" / "fmusim" / "bin" / "fmusim"))
    args = ap.parse_args()
    from tmr_cosim.build import ensure_built
    from tmr_cosim.locations import fmu_dir

    ensure_built(["TrackedRobot", "FTESO"], quiet=True, runtime="tmr")
    hosts = ["fmpy"] + (["fmusim"] if Path(args.fmusim).is_file() else [])
    if "fmusim" not in hosts:
        print(f"# fmusim not found at {args.fmusim}: fmpy only", file=sys.stderr)
    cases = [(h, b, pure) for h in hosts for b in ("TrackedRobot", "FTESO")
             for pure in (False, True)]
    times = {(c, stop): [] for c in cases for stop in (1.0, 0.01)}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.repeats):
            for host, block, pure in cases:
                for stop in (1.0, 0.01):
                    cmd = _command(host, fmu_dir() / f"{block}.fmu", stop,
                                   Path(tmp) / "out.csv", args.fmusim)
                    times[((host, block, pure), stop)].append(_time(cmd, pure))
    load = os.getloadavg()
    print(f"# 1 s at 0.1 ms of one FMU alone, medians of {args.repeats}, "
          f"{time.strftime('%Y-%m-%d')}, load {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    print(f"{'host':<8}{'FMU':<14}{'core':<10}{'run [s]':>9}{'stepping [s]':>14}"
          f"{'pure / compiled':>17}")
    for host in hosts:
        for block in ("TrackedRobot", "FTESO"):
            med = {}
            for pure in (False, True):
                run = statistics.median(times[((host, block, pure), 1.0)])
                short = statistics.median(times[((host, block, pure), 0.01)])
                med[pure] = (run, run - short * 1.0)
            for pure in (False, True):
                run, step = med[pure]
                ratio = (f"{med[True][0] / med[False][0]:.2f} run, "
                         f"{med[True][1] / med[False][1]:.2f} stepping") if pure else ""
                print(f"{host:<8}{block:<14}{'pure' if pure else 'compiled':<10}{run:>9.3f}"
                      f"{step:>14.3f}   {ratio}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
