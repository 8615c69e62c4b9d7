"""Step-size study: the sampled loop (the co-simulation's exact semantics) against the
continuous-time loop, over a range of communication steps, for both couplings of the inputs.

For each coupling (``none``: every input held over a step; ``linear``: the master's input
interpolation) and each step h, the sampled reference model runs the scenario (bit-identical to
the FMUs and the master, see the tests), recording every 1 ms; the continuous loop is solved
once at tight tolerances on the same grid.  The difference (max over the grid) is reported for
the position, the true velocities and the estimates; the observed order between neighbouring
steps is ``log(d1/d2) / log(h1/h2)``; the largest stable step of the list is named for each
coupling.
"""
from __future__ import annotations

import math
from pathlib import Path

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
COUPLINGS = ("none", "linear")
LABEL = {"none": "held inputs", "linear": "interpolated inputs"}


def _difference(a, b, cols):
    if len(cols) == 2:
        return float(np.max(np.hypot(a[cols[0]] - b[cols[0]], a[cols[1]] - b[cols[1]])))
    return float(np.max(np.abs(a[cols[0]] - b[cols[0]])))


def _why(exc) -> str:
    """A readable reason for a diverged run (an OverflowError's args are a tuple)."""
    if isinstance(exc, OverflowError):
        return "overflow: " + (exc.args[-1] if exc.args else "numerical result out of range")
    return str(exc)


def check_steps(steps, stop, grid=1e-3) -> None:
    """Every step of a study checked before anything runs (the continuous loop alone takes
    tens of seconds): positive, a divisor of the recording grid, and not more steps over
    ``stop`` than a run may take (:func:`tmr_cosim.scenario.max_steps`); ``ValueError`` naming
    the step otherwise."""
    from .scenario import max_steps

    if not steps:
        raise ValueError("--steps: no step given (e.g. --steps 1e-3,1e-4)")
    if not (math.isfinite(stop) and stop > 0):
        raise ValueError(f"--stop-time {stop!r}: the study needs a positive time")
    limit = max_steps()
    for h in steps:
        if not (math.isfinite(h) and h > 0):
            raise ValueError(f"--steps: {h!r} is not a positive number of seconds")
        if h > grid or abs(round(grid / h) * h - grid) > 1e-9 * grid:
            raise ValueError(f"--steps: {h:g} s does not divide the {grid:g} s recording grid")
        if stop / h > limit:
            raise ValueError(f"--steps: {h:g} s over {stop:g} s is {stop / h:.3g} steps, more "
                             f"than the {limit:.0e} a run may take (set TMR_MAX_STEPS to "
                             "allow more)")


def step_study(scenario, steps, stop=1.0, grid=1e-3, rtol=1e-9, method="DOP853",
               couplings=COUPLINGS):
    """Rows ``{"coupling", "h", "status", quantity: difference, ...}`` and the continuous
    solver's info."""
    check_steps(steps, stop, grid)
    base = scenario.with_overrides(stop=stop)
    cont, info = ContinuousLoop(LoopConfig.from_scenario(base)).run(
        stop=stop, method=method, rtol=rtol, atol=rtol * 1e-2, record_dt=grid)
    rows = []
    for coupling in couplings:
        for h in steps:
            every = round(grid / h)
            if abs(every * h - grid) > 1e-9 * grid:
                raise ValueError(f"step {h:g} s does not divide the {grid:g} s grid")
            sc = base.with_overrides(step=h, output_interval=grid, input_interpolation=coupling,
                                     set_=[f"robot.max_step={min(h, 1e-4)}",
                                           f"observer.max_step={min(h, 1e-4)}"])
            row = {"coupling": coupling, "h": h}
            try:
                res = SampledLoop(LoopConfig.from_scenario(sc)).run()
            except (FloatingPointError, OverflowError, ValueError, ZeroDivisionError) as exc:
                row["status"] = f"unstable ({_why(exc)})"
                rows.append(row)
                continue
            row["status"] = "ok"
            for q, cols in QUANTITIES.items():
                row[q] = _difference(res, cont, cols)
            rows.append(row)
    return rows, info


def observed_orders(rows):
    """Order between neighbouring stable rows of one coupling, per quantity."""
    ok = [r for r in rows if r["status"] == "ok"]
    out = []
    for r1, r2 in zip(ok, ok[1:]):
        out.append({q: math.log(r1[q] / r2[q]) / math.log(r1["h"] / r2["h"])
                    if r1[q] > 0 and r2[q] > 0 else float("nan") for q in QUANTITIES})
    return out


def largest_stable(rows):
    """``(largest stable h, smallest unstable h above it or None)`` of one coupling's rows."""
    ok = sorted(r["h"] for r in rows if r["status"] == "ok")
    if not ok:
        return None, None
    above = sorted(r["h"] for r in rows if r["status"] != "ok" and r["h"] > ok[-1])
    return ok[-1], (above[0] if above else None)


def format_study(rows, info) -> str:
    qs = list(QUANTITIES)
    head = f"{'h [s]':>10}  " + "".join(f"{q:>18}" for q in qs)
    lines = []
    for coupling in [c for c in COUPLINGS if any(r["coupling"] == c for r in rows)]:
        mine = [r for r in rows if r["coupling"] == coupling]
        lines += [f"{LABEL[coupling]} (input_interpolation = \"{coupling}\"): max difference "
                  "from the continuous loop", head, "-" * len(head)]
        for r in mine:
            if r["status"] != "ok":
                lines.append(f"{r['h']:>10.3g}  {r['status']}")
            else:
                lines.append(f"{r['h']:>10.3g}  " + "".join(f"{r[q]:>18.3e}" for q in qs))
        ok = [r for r in mine if r["status"] == "ok"]
        for (r1, r2), o in zip(zip(ok, ok[1:]), observed_orders(mine)):
            label = f"{r1['h']:.3g}->{r2['h']:.3g}"
            lines.append(f"{'order':>10}  " + "".join(f"{o[q]:>18.2f}" for q in qs)
                         + f"   ({label} s)")
        best, bad = largest_stable(mine)
        lines.append("largest stable step of these: "
                     + (f"{best:g} s" if best else "none")
                     + (f" (unstable at {bad:g} s)" if bad else "") + "")
        lines.append("")
    lines.append(f"continuous reference: solve_ivp {info['method']}, rtol {info['rtol']:g}, "
                 f"{info['rhs_evaluations']} evaluations, {info['wall_time_s']:.1f} s")
    return "\n".join(lines)


def plot_study(rows, path):
    """``step_study.png``: each quantity's largest difference from the continuous loop
    against the step, per coupling, with orders 1 and 2 and the unstable steps marked."""
    import numpy as np

    from .plot import _plt, _save

    plt = _plt()
    couplings = [c for c in COUPLINGS if any(r["coupling"] == c for r in rows)]
    fig, axes = plt.subplots(1, len(couplings), figsize=(6.5 * len(couplings), 5), sharey=True,
                             squeeze=False)
    for ax, coupling in zip(axes[0], couplings):
        mine = [r for r in rows if r["coupling"] == coupling]
        ok = [r for r in mine if r["status"] == "ok"]
        h = np.array([r["h"] for r in ok])
        for q, marker in zip(QUANTITIES, "osd^v"):
            ax.loglog(h, [r[q] for r in ok], marker + "-", label=q)
        for order, style in ((1, "k:"), (2, "k--")) if ok else ():
            ax.loglog(h, 0.8 * ok[0]["v [m/s]"] * (h / h[0]) ** order, style,
                      label=f"order {order}")
        if not ok:  # every step diverged: the panel says so instead of plotting nothing
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.text(0.5, 0.5, "no stable step of these", transform=ax.transAxes,
                    ha="center", va="center", color="r")
        bad = [r["h"] for r in mine if r["status"] != "ok"]
        for b in bad:
            ax.axvline(b, color="r", ls="--", lw=0.8)
        ax.set(xlabel="communication step h [s]",
               title=LABEL[coupling] + (" (red: unstable)" if bad else ""))
        ax.grid(alpha=0.3, which="both")
    axes[0][0].set_ylabel("max difference from the continuous loop (units in the legend)")
    axes[0][-1].legend(fontsize=8)
    fig.suptitle("Sampled (co-simulated) loop against the continuous loop")
    path = Path(path)
    return _save(fig, path.parent, path.stem, (path.suffix.lstrip(".") or "png",))[0]


def run_study(scenario, steps, stop, couplings, out, force=False):
    """The study into the folder ``out`` (claimed like every output folder): study.txt and
    step_study.png; ``(the text, the figure's path)``."""
    from .outdir import RunFolder, write_text

    with RunFolder(out, force=force, markers=("study.txt", "step_study.png"), kind="study"):
        rows, info = step_study(scenario, steps, stop=stop, couplings=couplings)
        text = format_study(rows, info)
        write_text(out / "study.txt", text + "\n")
        figure = plot_study(rows, out / "step_study.png")
    return text, figure
