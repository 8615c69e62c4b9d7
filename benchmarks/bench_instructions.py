#!/usr/bin/env python3
"""Benchmark: instructions per communication step, counted by valgrind (noise-free).

Wall times on a shared machine vary by 10 % and more between runs; the number of instructions a
step executes does not.  This runs ``scenarios/paper.toml`` under ``valgrind --tool=callgrind``
twice, over ``--short`` and ``--long`` simulated seconds, for the co-simulation (the master and
the FMUs in ``--fmu-dir``, recording to a temporary folder, as ``bench_master.py``'s ``cosim``)
and for the plain-Python reference (``reference``), each on the compiled math core (where the
build made one) and on the pure-Python core (``*_pure``: ``TMR_PURE_PYTHON=1``, the FMUs' core
too), and divides the difference by the steps in
between: what start-up and loading cost cancels out.  Printed: instructions per step of each,
their ratio, and the C functions whose count per step differs most between the two (the
interpreter's own loop, ``_PyEval_EvalFrameDefault``, is where the blocks' and the master's
Python runs).  Needs valgrind (Debian: ``apt-get install valgrind``); the numbers are for the
code of ``--root`` (default: this checkout).

With ``--fmi3`` the co-simulation is also counted on the FMI 3.0 FMUs (``cosim_fmi3``) and its
ratio to FMI 2.0 printed.  Every child runs with ``PYTHONHASHSEED=0`` and one BLAS thread, so a
count is the same from run to run to a few instructions a step.

    python benchmarks/bench_instructions.py [--short 0.02] [--long 0.22] [--top 25]
                                            [--algorithm jacobi] [--fmi3] [--no-pure]
"""
from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = """
import sys, tempfile
from pathlib import Path
root, what, stop = Path(sys.argv[1]), sys.argv[2], float(sys.argv[3])
fmu_dir, algorithm, fmi = Path(sys.argv[4]), sys.argv[5], sys.argv[6]
sys.path.insert(0, str(root / "src"))
from tmr_cosim.load import read
sc = read(root / "scenarios" / "paper.toml").with_overrides(stop=stop)
if what == "reference":  # its semantics are Gauss-Seidel's
    from tmr_cosim.reference_model import LoopConfig, SampledLoop
    SampledLoop(LoopConfig.from_scenario(sc)).run()
else:
    from tmr_cosim.fmu import FMUCache
    from tmr_cosim.master import Execution
    from tmr_cosim.scenario import check
    cache = FMUCache()
    sc = sc.with_overrides(algorithm=algorithm).with_fmi_version(fmi)
    with tempfile.TemporaryDirectory() as tmp:
        Execution(check(sc, cache, fmu_dir), Path(tmp) / "r", cache=cache, quiet=True).run()
    cache.cleanup()
"""


def count(root: Path, what: str, stop: float, fmu_dir: Path, tmp: Path,
          algorithm: str) -> tuple[int, dict]:
    """Instructions of one child under callgrind, and per C function (self cost);
    ``what``: cosim, cosim_fmi3 or reference, ``_pure`` appended for the pure-Python core."""
    out = tmp / f"{what}_{stop:g}.out"
    script = tmp / "child.py"
    script.write_text(CHILD)
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1",  # no spinning pool
               PYTHONHASHSEED="0")  # the same dict probes in every run
    env.pop("TMR_PURE_PYTHON", None)
    env.pop("TMR_KERNELS", None)
    if what.endswith("_pure"):
        what, env["TMR_PURE_PYTHON"] = what[:-len("_pure")], "1"
    fmi = "2"
    if what.endswith("_fmi3"):
        what, fmi = what[:-len("_fmi3")], "3"
    subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}",
                    sys.executable, str(script), str(root), what, str(stop), str(fmu_dir),
                    algorithm, fmi],
                   check=True, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    text = subprocess.run(["callgrind_annotate", "--threshold=100", str(out)], check=True,
                          capture_output=True, text=True).stdout
    total, by = 0, {}
    for line in text.splitlines():
        m = re.match(r"\s*([\d,]+) \([\s\d.]+%\)\s+(.*)$", line)
        if not m:
            continue
        n = int(m.group(1).replace(",", ""))
        if "PROGRAM TOTALS" in m.group(2):
            total = n
            continue
        name = re.sub(r" \[.*\]$", "", m.group(2))
        name = re.sub(r"^.*?/(Python|Objects|Modules|Parser|Include)/", r"\1/", name)
        name = re.sub(r"'\d+$", "", name)
        by[name] = by.get(name, 0) + n
    return total, by


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--short", type=float, default=0.02, help="simulated s of the short run")
    ap.add_argument("--long", type=float, default=0.22, help="simulated s of the long run")
    ap.add_argument("--top", type=int, default=25, help="C functions listed")
    ap.add_argument("--root", type=Path, default=ROOT, help="the checkout whose code is counted")
    ap.add_argument("--algorithm", choices=["gauss-seidel", "jacobi"], default="gauss-seidel",
                    help="the co-simulation's coupling (the reference is Gauss-Seidel's)")
    ap.add_argument("--fmu-dir", type=Path, help="its FMUs (default: ROOT/fmus, built if stale)")
    ap.add_argument("--fmi3", action="store_true",
                    help="count the co-simulation on the FMI 3.0 FMUs too")
    ap.add_argument("--no-pure", action="store_true",
                    help="skip the pure-Python core's counts (the slowest two; the ratio to "
                         "the pure reference is then not printed)")
    args = ap.parse_args()
    if not shutil.which("valgrind") or not shutil.which("callgrind_annotate"):
        sys.exit("error: valgrind is not installed (Debian: apt-get install valgrind)")
    fmu_dir = args.fmu_dir or args.root / "fmus"
    if args.fmu_dir is None and args.root == ROOT:
        sys.path.insert(0, str(ROOT / "src"))
        from tmr_cosim.build import ensure_built
        ensure_built(quiet=True, runtime="tmr", fmi_version="both" if args.fmi3 else "2")
    steps = round((args.long - args.short) / 1e-4)
    per_step, funcs = {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        whats = ["cosim", "reference"] + ["cosim_fmi3"] * args.fmi3
        whats += [] if args.no_pure else ["cosim_pure", "reference_pure"]
        for what in whats:
            short, by_short = count(args.root, what, args.short, fmu_dir, Path(tmp),
                                    args.algorithm)
            long, by_long = count(args.root, what, args.long, fmu_dir, Path(tmp), args.algorithm)
            per_step[what] = (long - short) / steps
            funcs[what] = {k: (by_long.get(k, 0) - by_short.get(k, 0)) / steps
                           for k in set(by_short) | set(by_long)}
    print(f"# instructions per step (callgrind), paper.toml, {args.algorithm}, {args.root}, "
          f"{time.strftime('%Y-%m-%d')}: runs of {args.short:g} s and {args.long:g} s, "
          f"the difference over {steps} steps")
    for what, n in per_step.items():
        print(f"{what:<15}{n:>10.0f}")
    for a, b, note in (("cosim", "reference_pure", "target <= 0.25"),
                       ("cosim_pure", "reference_pure", "both pure"),
                       ("cosim", "reference", "both compiled"),
                       ("reference", "reference_pure", "what compiling the core saves"),
                       ("cosim_fmi3", "cosim", "target <= 1.1")):
        if a not in per_step or b not in per_step:
            continue
        print(f"{a} / {b} = {per_step[a] / per_step[b]:.3f} ({note})")
    c, r = funcs["cosim"], funcs["reference"]
    keys = sorted(set(c) | set(r), key=lambda k: -abs(c.get(k, 0) - r.get(k, 0)))
    print(f"# the C functions whose count per step differs most{'':>8}"
          f"{'cosim':>9}{'reference':>10}{'difference':>11}")
    for k in keys[:args.top]:
        print(f"{k[:66]:<66}{c.get(k, 0):>9.0f}{r.get(k, 0):>10.0f}"
              f"{c.get(k, 0) - r.get(k, 0):>11.0f}")


if __name__ == "__main__":
    main()
