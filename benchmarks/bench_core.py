#!/usr/bin/env python3
"""Benchmark: the math core, pure Python against compiled, on the same loop in the same run.

The loop is the master's plain-Python reference model (:class:`SampledLoop`) of
``scenarios/paper.toml`` (noise-free, FTESO, h = 0.1 ms, linear input interpolation): the
equations of every block, no FMI.  Each contender runs it in a child process of its own,
``--repeats`` times, interleaved; printed are the medians (µs a communication step) and the
ratios to the pure core of this source.

``pure``       this checkout's core as Python source (``TMR_PURE_PYTHON=1``)
``cython``     the same files compiled by Cython (tmr_cosim.core_build; compiled first where
               the cache has none, into ``$TMR_CACHE_DIR``)
``--mypyc-tree DIR`` adds two contenders from another checkout's ``src`` folder whose
               ``tmr_core`` mypyc compiled in place (the core as it was before it was
               restructured for a compiler: mypyc reads mypy's types, not Cython's):
               ``DIR-pure`` (its Python source, from a copy without the compiled files) and
               ``DIR-mypyc``.  To make one (mypy in a venv of its own, not a dependency)::

                   git worktree add /tmp/old c93274e
                   python -m venv /tmp/mypyc && /tmp/mypyc/bin/pip install mypy
                   cd /tmp/old/src && /tmp/mypyc/bin/mypyc tmr_core/{mathfn,plant,observers,\\
                       controllers,reference,sources,actuators}.py

    python benchmarks/bench_core.py [--stop 1] [--repeats 5] [--mypyc-tree DIR]
"""
from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

LOOP = """
import sys, time
import tmr_cosim
import tmr_core.observers
from tmr_cosim.load import read
from tmr_cosim.reference_model import LoopConfig, SampledLoop
sc = read(sys.argv[1]).with_overrides(stop=float(sys.argv[2]))
loop = SampledLoop(LoopConfig.from_scenario(sc))
t = time.perf_counter()
loop.run()
print(time.perf_counter() - t, tmr_core.observers.__file__)
"""


def _one(env: dict, stop: float) -> tuple[float, str]:
    r = subprocess.run([sys.executable, "-c", LOOP, str(ROOT / "scenarios" / "paper.toml"),
                        str(stop)], capture_output=True, text=True, env=env, timeout=1800)
    if r.returncode != 0:
        sys.exit(f"bench_core: a contender failed: {r.stderr.strip().splitlines()[-1]}")
    seconds, origin = r.stdout.split()
    return float(seconds), origin


def contenders(mypyc_tree: str | None, scratch: Path) -> dict:
    base = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "TMR_PURE_PYTHON")}
    out = {"pure": dict(base, TMR_PURE_PYTHON="1", PYTHONPATH=str(ROOT / "src")),
           "cython": dict(base, PYTHONPATH=str(ROOT / "src"))}
    if mypyc_tree:
        tree = Path(mypyc_tree).resolve()
        if not list((tree / "tmr_core").glob("*.so")):
            sys.exit(f"bench_core: {tree}/tmr_core holds no compiled modules (see --help)")
        plain = scratch / "plain"
        shutil.copytree(tree, plain, ignore=shutil.ignore_patterns("*.so", "build",
                                                                   "__pycache__"))
        out[f"{tree.parent.name}-pure"] = dict(base, TMR_PURE_PYTHON="1", PYTHONPATH=str(plain))
        out[f"{tree.parent.name}-mypyc"] = dict(base, TMR_PURE_PYTHON="1", PYTHONPATH=str(tree))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--stop", type=float, default=1.0, help="seconds simulated per run")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--mypyc-tree", help="a src folder whose tmr_core mypyc compiled")
    args = ap.parse_args()
    from tmr_cosim import core_build

    os.environ.setdefault("TMR_CORE_PYTHONS", "this")
    core_build.compiled_core(log=lambda text: print(text, file=sys.stderr))
    steps = args.stop / 1e-4
    with tempfile.TemporaryDirectory() as tmp:
        runs = contenders(args.mypyc_tree, Path(tmp))
        times = {name: [] for name in runs}
        origin = {}
        for _ in range(args.repeats):
            for name, env in runs.items():
                seconds, origin[name] = _one(env, args.stop)
                times[name].append(seconds)
    load = os.getloadavg()
    print(f"the reference loop of paper.toml, {args.stop:g} s ({steps:.0f} steps), median of "
          f"{args.repeats}; load {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on "
          f"{os.cpu_count()} CPUs")
    pure = statistics.median(times["pure"])
    for name, t in times.items():
        med = statistics.median(t)
        print(f"  {name:<16} {med / steps * 1e6:7.1f} us/step   x{pure / med:5.2f} against pure"
              f"   (min {min(t) / steps * 1e6:.1f}; observers from {Path(origin[name]).name})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
