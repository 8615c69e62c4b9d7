"""Step-size study: the sampled loop (the co-simulation's exact semantics) against the
continuous-time loop, over a range of communication steps.

For each step h the sampled reference model runs the scenario (bit-identical to the FMUs and
the master, see the tests), recording every 1 ms; the continuous loop is solved once at tight
tolerances on the same grid.  The difference (max over the grid) is reported for the position,
the true velocities and the estimates; the observed order between neighbouring steps is
``log(d1/d2) / log(h1/h2)``.
"""
from __future__ import annotations

import math

import numpy as np

from .continuous import ContinuousLoop
from .reference_model import LoopConfig, SampledLoop

QUANTITIES = {
    "position [m]": ("robot.x", "robot.y"),
    "v [m/s]": ("robot.v",),
    "omega [rad/s]": ("robot.omega",),
    "v_hat [m/s]": ("observer.v_hat",),
    "omega_hat [rad/s]": ("observer.omega_hat",),
}


def _difference(a, b, cols):
    if len(cols) == 2:
        return float(np.max(np.hypot(a[cols[0]] - b[cols[0]], a[cols[1]] - b[cols[1]])))
    return float(np.max(np.abs(a[cols[0]] - b[cols[0]])))


def step_study(scenario, steps, stop=1.0, grid=1e-3, rtol=1e-9, method="DOP853"):
    """Rows ``{"h", "status", quantity: difference, ...}`` and the continuous solver's info."""
    base = scenario.with_overrides(stop=stop)
    cont, info = ContinuousLoop(LoopConfig.from_scenario(base)).run(
        stop=stop, method=method, rtol=rtol, atol=rtol * 1e-2, record_dt=grid)
    rows = []
    for h in steps:
        every = round(grid / h)
        if abs(every * h - grid) > 1e-9 * grid:
            raise ValueError(f"step {h:g} s does not divide the {grid:g} s grid")
        sc = base.with_overrides(step=h, output_interval=grid,
                                 set_=[f"robot.max_step={min(h, 1e-4)}",
                                       f"observer.max_step={min(h, 1e-4)}"])
        row = {"h": h}
        try:
            res = SampledLoop(LoopConfig.from_scenario(sc)).run()
        except (FloatingPointError, OverflowError, ValueError, ZeroDivisionError) as exc:
            row["status"] = f"unstable ({exc})"
            rows.append(row)
            continue
        row["status"] = "ok"
        for q, cols in QUANTITIES.items():
            row[q] = _difference(res, cont, cols)
        rows.append(row)
    return rows, info


def observed_orders(rows):
    """Order between neighbouring stable rows, per quantity."""
    ok = [r for r in rows if r["status"] == "ok"]
    out = []
    for r1, r2 in zip(ok, ok[1:]):
        out.append({q: math.log(r1[q] / r2[q]) / math.log(r1["h"] / r2["h"])
                    if r1[q] > 0 and r2[q] > 0 else float("nan") for q in QUANTITIES})
    return out


def format_study(rows, info) -> str:
    qs = list(QUANTITIES)
    head = f"{'h [s]':>9}  " + "".join(f"{q:>18}" for q in qs)
    lines = [head, "-" * len(head)]
    for r in rows:
        if r["status"] != "ok":
            lines.append(f"{r['h']:>9.2e}  {r['status']}")
        else:
            lines.append(f"{r['h']:>9.2e}  " + "".join(f"{r[q]:>18.3e}" for q in qs))
    orders = observed_orders(rows)
    ok = [r for r in rows if r["status"] == "ok"]
    for (r1, r2), o in zip(zip(ok, ok[1:]), orders):
        lines.append(f"order {r1['h']:.0e}->{r2['h']:.0e}: " +
                     "".join(f"{o[q]:>18.2f}" for q in qs))
    lines.append(f"continuous reference: solve_ivp {info['method']}, rtol {info['rtol']:g}, "
                 f"{info['rhs_evaluations']} evaluations, {info['wall_time_s']:.1f} s")
    return "\n".join(lines)
