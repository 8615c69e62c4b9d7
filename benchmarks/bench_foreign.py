"""Another tool's FMU in this master against fmpy's ``simulate_fmu``, per communication step.

    python benchmarks/bench_foreign.py --fmus DIR [--stop 300] [--step 0.01] [--repeats 5]

DIR holds ``fmi2/BouncingBall.fmu`` and ``fmi3/BouncingBall.fmu`` (the Reference-FMUs, as
../shared/hosts/build-reference-fmus.sh leaves them; ``$TMR_REFERENCE_FMUS`` by default).
Each contender runs the FMU alone from 0 to ``--stop`` s at ``--step`` s, recording both
outputs at every step into memory: fmpy with ``simulate_fmu(fmu, stop_time, output_interval=
step)`` (its Co-Simulation step is the output interval), this master with
``tmr_cosim.simulate`` of a one-block scenario.  Runs are interleaved; the medians are printed
with their ratio (this master / fmpy), and the two results are compared (they must be equal).
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))


def _ours(fmu: Path, stop: float, step: float):
    import tmr_cosim
    from tmr_cosim.scenario import parse

    text = (f'name = "bench"\n[experiment]\nstop = {stop!r}\nstep = {step!r}\n'
            f'[blocks.m]\nfmu = "{fmu}"\n[record]\nvariables = ["m.h", "m.v"]\n')
    t0 = time.perf_counter()
    run = tmr_cosim.simulate(parse(text, "bench.toml"), build=False)
    return time.perf_counter() - t0, run.data


def _fmpy(fmu: Path, stop: float, step: float):
    from fmpy import simulate_fmu

    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = simulate_fmu(str(fmu), stop_time=stop, output_interval=step, output=["h", "v"])
    return time.perf_counter() - t0, res


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--fmus", default=os.environ.get("TMR_REFERENCE_FMUS"),
                   help="folder of the built Reference-FMUs (default $TMR_REFERENCE_FMUS)")
    p.add_argument("--stop", type=float, default=300.0)
    p.add_argument("--step", type=float, default=0.01)
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args(argv)
    if not args.fmus:
        p.error("--fmus DIR (or TMR_REFERENCE_FMUS) is needed")
    steps = round(args.stop / args.step)
    print(f"BouncingBall, 0..{args.stop:g} s at {args.step:g} s ({steps} steps), "
          f"{args.repeats} interleaved runs, medians")
    print(f"{'FMI':<5} {'fmpy simulate_fmu':>20} {'tmr-cosim':>12} {'ratio':>7}  results")
    for version in (2, 3):
        fmu = Path(args.fmus) / f"fmi{version}" / "BouncingBall.fmu"
        mine, theirs = [], []
        for _ in range(args.repeats):
            t, ours = _ours(fmu, args.stop, args.step)
            mine.append(t)
            t, ref = _fmpy(fmu, args.stop, args.step)
            theirs.append(t)
        same = all(np.array_equal(ours[f"m.{n}"], ref[n]) for n in ("h", "v")) and \
            np.array_equal(ours["time"], ref["time"])
        a, b = statistics.median(theirs) / steps * 1e6, statistics.median(mine) / steps * 1e6
        print(f"{version}.0   {a:14.2f} us/step {b:7.2f} us/step {b / a:7.3f}  "
              f"{'equal' if same else 'DIFFER'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
