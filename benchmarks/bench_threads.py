#!/usr/bin/env python3
"""Benchmark: two robot + observer pairs stepped on two threads of one C host against one
thread (issue 36: with the blocks' steps in C, no GIL is taken on the step, so different
instances step at once).

A C host (tests/data/c_hosts.c, ``pairs``: dlopen, no Python of its own) loads
TrackedRobot.fmu and an observer's FMU, instantiates two pairs, and steps each ``--steps``
times (0.1 ms, the robot's pose into the observer): both pairs in one thread one after the
other, or each in a thread of its own.  Printed: the stepping's wall time of each (median of
``--repeats``, interleaved), the steps per second of both pairs together, their ratio, and
whether both ways ended on the same bits (they must).

    python benchmarks/bench_threads.py [--steps 200000] [--repeats 5] [--observer FTESO]
                                       [--fmu-dir DIR]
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
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

#: the value references the host couples: the robot's torques and pose, the observer's
#: measurement, torques and v_hat (cmd_pairs's order)
PORTS = (("robot", "tau_l"), ("robot", "tau_r"), ("robot", "x"), ("robot", "y"),
         ("robot", "theta"), ("obs", "x"), ("obs", "y"), ("obs", "theta"), ("obs", "tau_l"),
         ("obs", "tau_r"), ("obs", "v_hat"))


#: the machine's own ceiling: a plain-C loop of pow and sin (no FMU, no memory shared) run
#: twice on one thread and once on each of two threads
CEILING = r"""
#include <math.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
static long n;
static double now(void) { struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t);
                          return t.tv_sec + 1e-9 * t.tv_nsec; }
static void *work(void *p) { double s = 0; for (long i = 0; i < n; i++)
                                 s += pow(1.0 + i * 1e-9, 0.6) + sin(s * 1e-3);
                             *(double *)p = s; return NULL; }
int main(int argc, char **argv) {
    n = atol(argv[1]); double a, b, t0 = now(); work(&a); work(&b); double one = now() - t0;
    pthread_t th[2]; t0 = now(); pthread_create(&th[0], 0, work, &a);
    pthread_create(&th[1], 0, work, &b); pthread_join(th[0], 0); pthread_join(th[1], 0);
    printf("%.6f %.6f\n", one, now() - t0); return a == b ? 0 : 1; }
"""


def ceiling(tmp: Path, n: int) -> tuple[float, float]:
    src, exe = tmp / "ceiling.c", tmp / "ceiling"
    src.write_text(CEILING)
    subprocess.run([os.environ.get("CC", "gcc"), "-O2", "-o", str(exe), str(src), "-lm",
                    "-lpthread"], check=True)
    one, two = subprocess.run([str(exe), str(n)], capture_output=True, text=True,
                              check=True).stdout.split()
    return float(one), float(two)


def host(tmp: Path) -> Path:
    exe = tmp / "c_hosts"
    subprocess.run([os.environ.get("CC", "gcc"), "-O2", "-o", str(exe),
                    str(ROOT / "tests" / "data" / "c_hosts.c"), "-ldl", "-lpthread"], check=True)
    return exe


def ports(fmus: dict) -> list[str]:
    from tmr_cosim.fmu.interface import read

    ifaces = {k: read(p) for k, p in fmus.items()}
    return [str(ifaces[k].variables[name].vr) for k, name in PORTS]


def pairs(exe, dirs, observer, steps, threads, vrs, env=None) -> tuple[float, str]:
    r = subprocess.run([str(exe), "pairs", str(dirs["robot"]), str(dirs["obs"]), observer,
                        str(steps), str(threads), *vrs], capture_output=True, text=True,
                       env=env, timeout=3600)
    if r.returncode != 0:
        raise SystemExit(f"error: the host failed ({r.returncode}): {r.stderr[-500:]}")
    words = r.stdout.split()
    return float(words[1]), " ".join(words[2:])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=200_000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--observer", default="FTESO")
    ap.add_argument("--fmu-dir", type=Path, help="the block FMUs (default: fmus/, built)")
    args = ap.parse_args()
    fmu_dir = args.fmu_dir or ROOT / "fmus"
    if args.fmu_dir is None:
        from tmr_cosim.build import ensure_built

        ensure_built(["TrackedRobot", args.observer], quiet=True, runtime="tmr")
    fmus = {"robot": fmu_dir / "TrackedRobot.fmu", "obs": fmu_dir / f"{args.observer}.fmu"}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        dirs = {}
        for key, path in fmus.items():
            dirs[key] = tmp / key
            with zipfile.ZipFile(path) as zf:
                zf.extractall(dirs[key])
            for so in (dirs[key] / "binaries" / "linux64").iterdir():
                so.chmod(0o755)
        exe = host(tmp)
        vrs = ports(fmus)
        times = {1: [], 2: []}
        ends, plain = {}, []
        for _ in range(args.repeats):
            for threads in (1, 2):
                seconds, end = pairs(exe, dirs, args.observer, args.steps, threads, vrs)
                times[threads].append(seconds)
                ends.setdefault(threads, set()).add(end)
            one, two = ceiling(tmp, 20 * args.steps)
            plain.append(one / two)
        shutil.rmtree(tmp, ignore_errors=True)
    one, two = (statistics.median(times[n]) for n in (1, 2))
    rate = {n: 2 * args.steps / statistics.median(times[n]) for n in (1, 2)}
    print(f"# two {args.observer} pairs x {args.steps} steps of 0.1 ms, C host, "
          f"{time.strftime('%Y-%m-%d')}, {os.cpu_count()} cores, medians of {args.repeats}")
    print(f"one thread   {one:8.3f} s  {rate[1]:10.0f} pair-steps/s")
    print(f"two threads  {two:8.3f} s  {rate[2]:10.0f} pair-steps/s")
    print(f"two threads / one thread = {rate[2] / rate[1]:.2f} (target >= 1.7)")
    print(f"the machine's own ceiling, a plain-C loop of pow and sin on two threads against "
          f"one: {statistics.median(plain):.2f}")
    same = len(ends[1] | ends[2]) == 1
    print(f"the same bits both ways: {'yes' if same else 'NO: ' + str(ends)}")


if __name__ == "__main__":
    main()
