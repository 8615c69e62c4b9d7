#!/usr/bin/env python3
"""The step control's step sequences on the paper's loop (docs/master.md, "Step control"):
for each tolerance, over ``--stop`` s (held inputs, steps between 1 us and 0.5 ms, every
accepted step recorded), the share of consecutive steps that differ by less than 5 %, how
often the change of step reverses its sign, the steps between cuts (a step more than 5 %
smaller than the one before), the median step after 1 s and the range in the first
millisecond; last, the ratio of the median steps of neighbouring tolerances (a local error of
order 2 would give sqrt(10) = 3.2).

    python docs/master/step_statistics.py [--stop 3]
"""
import argparse
import time

import numpy as np

from tmr_cosim import api

TOLERANCES = (1e-2, 1e-3, 1e-4)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stop", type=float, default=3.0, help="simulated seconds (default 3)")
    args = ap.parse_args()
    print(f"# step sequences, paper over {args.stop:g} s, {time.strftime('%Y-%m-%d')}")
    medians = {}
    for tol in TOLERANCES:
        r = api.simulate("paper", stop_time=args.stop, step_size=1e-4, step_tolerance=tol,
                         step_min=1e-6, step_max=5e-4, output_interval=0,
                         input_interpolation="none")
        h = np.diff(r.data["time"])[:-1]  # the last step is cut to the stop time
        t = r.data["time"][1:-1]
        ratio = h[1:] / h[:-1]
        turns = np.sign(np.diff(h))
        turns = turns[turns != 0]
        cuts = np.diff(np.flatnonzero(ratio < 0.95))
        medians[tol] = float(np.median(h[t > 1.0]))
        first = h[t < 1e-3]
        print(f"tol {tol:g}: {len(h) + 1} accepted, {r.record['step_control']['rejected_steps']}"
              f" rejected; within 5 % of the step before: {np.mean(np.abs(ratio - 1) < 0.05):.1%};"
              f" the change reverses: {np.mean(turns[1:] != turns[:-1]):.1%}; steps between "
              f"cuts: median {np.median(cuts):.0f} (10-90 %: {np.percentile(cuts, 10):.0f}-"
              f"{np.percentile(cuts, 90):.0f}); median step after 1 s {medians[tol] * 1e6:.1f} us;"
              f" first ms {first.min() * 1e6:.1f}-{first.max() * 1e6:.1f} us", flush=True)
    for a, b in zip(TOLERANCES, TOLERANCES[1:]):
        print(f"median step ratio tol {a:g} / tol {b:g}: {medians[a] / medians[b]:.2f}")


if __name__ == "__main__":
    main()
