"""The figure of docs/master.md's step-control section: where the step control puts its steps.

    python docs/master/make_step_control.py --out docs/master [--stop 3] [--force]

runs ``paper`` over ``--stop`` s with held inputs under the step control at three tolerances
(steps between 1 us and 0.5 ms, first step 0.1 ms) and at fixed 0.1 ms (held and interpolated),
and writes ``step_control.png``: above, every accepted step's size against time; below, the
robot's position error against the continuous loop (one ODE, RK45 at rtol 1e-7, as in
benchmarks/bench_step_control.py).  A file already in ``--out`` is refused unless ``--force``.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

NAME = "step_control.png"
TOLERANCES = (1e-2, 1e-3, 1e-4)


def position_error(data, ref):
    ex = np.interp(data["time"], ref["time"], ref["robot.x"])
    ey = np.interp(data["time"], ref["time"], ref["robot.y"])
    return np.hypot(data["robot.x"] - ex, data["robot.y"] - ey)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="folder of the figure")
    ap.add_argument("--stop", type=float, default=3.0, help="simulated seconds (default 3)")
    ap.add_argument("--force", action="store_true", help="replace the figure if it is there")
    args = ap.parse_args(argv)
    target = args.out / NAME
    if target.exists() and not args.force:
        sys.exit(f"error: {target} exists; add --force to replace it")

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tmr_cosim import api
    from tmr_cosim.continuous import ContinuousLoop
    from tmr_cosim.load import read
    from tmr_cosim.locations import scenarios_dir
    from tmr_cosim.reference_model import LoopConfig

    sc = read(scenarios_dir() / "paper.toml")
    ref, _ = ContinuousLoop(LoopConfig.from_scenario(sc)).run(
        stop=args.stop, record_dt=1e-4, method="RK45", rtol=1e-7, atol=1e-9)
    held = dict(input_interpolation="none", step_size=1e-4, output_interval=1e-4)
    runs = []
    for tol in TOLERANCES:
        r = api.simulate("paper", stop_time=args.stop, step_tolerance=tol, step_min=1e-6,
                         step_max=5e-4, **dict(held, output_interval=0))  # every step
        runs.append((f"step control, tol {tol:g} ({len(r.data) - 1} steps)", r.data))
    fixed = [("fixed 0.1 ms, held", api.simulate("paper", stop_time=args.stop, **held).data),
             ("fixed 0.1 ms, interpolated",
              api.simulate("paper", stop_time=args.stop, step_size=1e-4,
                           output_interval=1e-4).data)]

    fig, (top, bottom) = plt.subplots(2, 1, figsize=(11.5, 7.5), sharex=True,
                                      constrained_layout=True)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for (label, d), c in zip(runs, colors):
        t = d["time"]
        top.step(t[1:], np.diff(t), where="pre", color=c, lw=0.9, label=label)
    top.axhline(1e-4, color="0.3", ls="--", lw=0.9, label="fixed step 0.1 ms")
    top.axhline(5e-4, color="0.6", ls=":", lw=1.2,
                label="held inputs' stability limit, 0.5 ms (step_max)")
    top.set_yscale("log")
    top.set_ylabel("accepted step [s]")
    top.set_title(f"paper.toml, held inputs, first {args.stop:g} s: the steps the step "
                  "control takes", loc="left")
    top.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    for (label, d), c in zip(runs + fixed, colors[:len(runs)] + ["0.3", "k"]):
        late = d["time"] >= 1e-3
        bottom.plot(d["time"][late], position_error(d, ref)[late], color=c, lw=0.9,
                    ls="--" if label.startswith("fixed 0.1 ms, held") else "-", label=label)
    bottom.set_yscale("log")
    bottom.set_xlabel("t [s]")
    bottom.set_ylabel("position error against the continuous loop [m]")
    bottom.set_xlim(0.0, args.stop)
    bottom.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    args.out.mkdir(parents=True, exist_ok=True)
    fig.savefig(target, dpi=110)
    print(f"wrote {target}")


if __name__ == "__main__":
    main()
