"""The paper's own solver, ode45 (RK45) at its relative tolerance 1e-3, against tighter ones:
does the solver explain the gaps between our indices and the paper's Tables 4 and 5?

:func:`tolerance_study` integrates continuous.py's loop (the same equations as the one ODE of
Model Exchange FMUs, scenarios/paper_ode.toml: the two agree to round-off under the same solver,
tests/test_one_ode.py) with RK45 from rtol 1e-3 to 1e-8, the absolute tolerance 1e-3 times the
relative one (1e-6 at the paper's 1e-3: ode45's default AbsTol) and the longest step
``max_step``, and gives each run's Table 4 indices (exact to the solver's tolerance: IAE and ITAE
integrated as extra states) and Table 5's settling of the ZNN errors below
:data:`~tmr_cosim.paper_model.THRESHOLD` (on a 1 ms grid).  The extra states take part in the
step-size control, so the run at 1e-3 takes slightly different steps from the ODE of FMUs,
whose indices the master sums on its communication grid.

    python -m tmr_cosim.ode_study [--stop 120] [--rtols 1e-3,1e-5,1e-7] [--out FILE.json]
"""
from __future__ import annotations

import argparse
import json
import math
import sys


from .paper_model import settle_time

#: the tolerances of the study (the paper's first); 1e-9 takes 26 million right-hand sides
#: over the 120 s (11 minutes, 2026-12-23: the fractional powers' infinite slopes at zero
#: innovation), so the study stops at 1e-8 unless asked (--rtols)
RTOLS = (1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8)


_settle = settle_time


def one_run(cfg, stop, rtol, max_step=2.4, method="RK45") -> dict:
    """continuous.py's loop at ``rtol`` (atol = 1e-3 rtol): indices, settling, cost."""
    from .continuous import ContinuousLoop

    loop = ContinuousLoop(cfg)
    res, info = loop.run(stop=stop, method=method, rtol=rtol, atol=1e-3 * rtol,
                         record_dt=1e-3, indices=True, max_step=max_step)
    settle = {ch: _settle(res["time"], res[f"controller.e_{ch}"]) for ch in ("v", "omega")}
    return {"rtol": rtol, "atol": 1e-3 * rtol, "method": method, "max_step": max_step,
            "stop": stop,
            "rhs_evaluations": info["rhs_evaluations"], "wall_time_s": info["wall_time_s"],
            "indices": info["indices"],
            "settle": {ch: v[0] for ch, v in settle.items()},
            "settle_level": {ch: v[1] for ch, v in settle.items()}}


def tolerance_study(sc, stop=120.0, rtols=RTOLS, max_step=2.4, say=None) -> list:
    """:func:`one_run` for each of ``rtols`` on the scenario ``sc``'s loop."""
    from .reference_model import LoopConfig

    cfg = LoopConfig.from_scenario(sc)
    rows = []
    for rtol in rtols:
        if say:
            say(f"solver study: RK45 at rtol {rtol:g} over {stop:g} s ...")
        rows.append(one_run(cfg, stop, rtol, max_step))
        if say:
            say(format_study(rows[-1:]).splitlines()[-1])
    return rows


def format_study(rows, paper=None) -> str:
    """A markdown table of the study (and the paper's row, where given)."""
    head = ("| rtol (atol = 1e-3 rtol) | IAE e_v | IAE e_ω | ITAE e_v | ITAE e_ω | IAE v−v̂ | "
            "e_v below 1e-5 after | e_ω below 1e-5 after | right-hand sides |")
    lines = [head, "|" + "---|" * 9]

    def when(r, ch):
        s = r["settle"][ch]
        if s is None or s >= r.get("stop", math.inf) - 1e-3:  # below at the last sample only
            return f"never ({r['settle_level'][ch]:.1e})"
        return f"{s:.4g} s"

    for r in rows:
        ix = r["indices"]
        lines.append(f"| {r['rtol']:g} | {ix['znn_v']['IAE']:.3e} | {ix['znn_omega']['IAE']:.3e}"
                     f" | {ix['znn_v']['ITAE']:.3e} | {ix['znn_omega']['ITAE']:.3e} | "
                     f"{ix['estimation_v']['IAE']:.3e} | {when(r, 'v')} | {when(r, 'omega')} | "
                     f"{r['rhs_evaluations']:,} |".replace(",", " "))
    if paper:
        lines.append(paper)
    return "\n".join(lines)


def main(argv=None):
    from . import locations
    from .load import read

    ap = argparse.ArgumentParser(prog="python -m tmr_cosim.ode_study",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--stop", type=float, default=120.0)
    ap.add_argument("--rtols", default=",".join(f"{r:g}" for r in RTOLS))
    ap.add_argument("--max-step", type=float, default=2.4)
    ap.add_argument("--out", help="also write the rows as JSON to this file (not overwritten)")
    args = ap.parse_args(argv)
    rtols = [float(r) for r in args.rtols.split(",")]
    sc = read(locations.scenarios_dir() / "paper.toml")
    rows = tolerance_study(sc, args.stop, rtols, args.max_step,
                           say=lambda m: print(m, file=sys.stderr))
    print(format_study(rows))
    if args.out:
        with open(args.out, "x") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
