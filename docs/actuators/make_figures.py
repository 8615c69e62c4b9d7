"""The figures and the table of docs/actuators.md, from a torque_limits sweep and three short runs.

    tmr-cosim sweep sweeps/torque_limits.toml --out out/torque_limits
    python docs/actuators/make_figures.py out/torque_limits/sweep.csv --out docs/actuators

writes ``indices.png`` and ``indices_smooth.png`` (the indices against the torque limit, with the
paper's reference and with its 2 s smooth start), ``transients.png`` (the first 2 s of e_v and
of the applied torques for three limits, FTESO with the applied torques fed back), ``table.md``
(the sweep's table) and ``default_motors.txt`` (the default motors, every limit on, against no
motors, with and without the smooth start, 20 s).  Files already in ``--out`` are refused
unless ``--force``.
"""
from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

INF = math.inf
OFF = {"motors.tau_max": INF, "motors.rate_max": INF, "motors.T_m": 0.0, "motors.mu": INF}
WIRINGS = {"paper_motors": "applied torques fed back", "paper_motors_commanded":
           "commanded torques fed back"}
PANELS = [("iae_znn_v", "∫|e_v| dt [m]"), ("iae_znn_omega", "∫|e_ω| dt [rad]"),
          ("iae_estimation_v", "∫|v − v̂| dt [m]"), ("max_position_error",
                                                     "largest position error [m]"),
          ("final_position_error", "position error at 20 s [m]"),
          ("time_saturated", "time the torque limit acted [s]")]


def number(text):
    try:
        return float(text)
    except (TypeError, ValueError):
        return None


def read_rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def plot_indices(rows, path, t_ramp):
    import matplotlib.pyplot as plt

    rows = [r for r in rows if number(r["reference.t_ramp"]) == t_ramp]

    limits = sorted({number(r["motors.tau_max"]) for r in rows})
    finite = [v for v in limits if math.isfinite(v)]
    far = finite[-1] * 10

    def at(v):
        return far if v == INF else v

    fig, axes = plt.subplots(2, 3, figsize=(14, 7.6))
    observers = list(dict.fromkeys(r["observer"] for r in rows))
    # FTESO's and FESO's numbers agree to about three digits: FTESO wide and pale underneath
    look = {"FTESO": dict(lw=3.5, alpha=0.45, ms=8), "LESO": dict(lw=1.3, ms=5),
            "FESO": dict(lw=1.1, ms=4)}
    diverged = False
    for ax, (metric, label) in zip(axes.flat, PANELS):
        for i, obs in enumerate(observers):
            for wiring, ls, marker in (("paper_motors", "-", "o"),
                                       ("paper_motors_commanded", "--", "s")):
                pts = sorted((at(number(r["motors.tau_max"])), number(r[metric]))
                             for r in rows if r["observer"] == obs and r["scenario"] == wiring
                             and r["status"] == "done" and number(r[metric]) is not None)
                if pts:
                    ax.plot(*zip(*pts), ls=ls, marker=marker, color=f"C{i}",
                            label=f"{obs}, {WIRINGS[wiring]}",
                            **look.get(obs, dict(lw=1.2, ms=5)))
                bad = [at(number(r["motors.tau_max"])) for r in rows if r["observer"] == obs
                       and r["scenario"] == wiring and r["status"] != "done"]
                if bad:
                    diverged = True
                    ax.plot(bad, [0.98] * len(bad), ls="none", marker="x", ms=8,
                            color=f"C{i}", transform=ax.get_xaxis_transform())
        ax.set_xscale("log")
        ax.set_xticks(finite + [far], [f"{v:g}" for v in finite] + ["∞"], fontsize=8,
                      rotation=45)
        ax.minorticks_off()
        values = [number(r[metric]) for r in rows if number(r[metric]) is not None]
        if values and min(values) > 0 and max(values) >= 10 * min(values):
            ax.set_yscale("log")
        ax.set_title(label, fontsize=10)
        ax.set_xlabel("torque limit τ_max [N·m]")
        ax.grid(alpha=0.3, which="both")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=3, fontsize=9, frameon=False)
    start = ("the paper's reference" if t_ramp == 0 else
             f"the reference's smooth start over {t_ramp:g} s (not in the paper)")
    fig.suptitle(f"Torque limit, 20 s runs, {start} (sweeps/torque_limits.toml"
                 + ("; × at the top: the run diverged)" if diverged else
                    "; no run diverged)"), fontsize=11)
    fig.tight_layout(rect=(0, 0.08, 1, 0.97))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_transients(path, limits=(15.0, 50.0, INF)):
    import matplotlib.pyplot as plt
    import numpy as np

    from tmr_cosim import api

    fig, axes = plt.subplots(1, 2, figsize=(13, 4.6))
    for i, limit in enumerate(limits):
        d = api.simulate("paper_motors", stop_time=2.0, output_interval=1e-3,
                         set={**OFF, "motors.tau_max": limit}).data
        label = "no limit" if limit == INF else f"τ_max = {limit:g} N·m"
        axes[0].semilogy(d["time"], np.abs(d["controller.e_v"]), color=f"C{i}", label=label)
        axes[1].plot(d["time"], d["motors.tau_l"], color=f"C{i}", label=f"τ_l, {label}")
        axes[1].plot(d["time"], d["motors.tau_r"], color=f"C{i}", ls=":",
                     label=f"τ_r, {label}")
    axes[0].set(xlabel="t [s]", ylabel="|e_v| [m/s]",
                title="ZNN linear velocity error |v_c − v̂|")
    axes[1].set_yscale("symlog", linthresh=10.0)
    axes[1].set(xlabel="t [s]", ylabel="applied torque [N·m] (linear within ±10)",
                title="applied track torques")
    for ax in axes:
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8, loc="best")
    fig.suptitle("The first 2 s, FTESO fed the applied torques (paper_motors, only the torque "
                 "limit on)", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def table(rows) -> str:
    def cell(r, m, fmt="{:.3g}"):
        if r["status"] != "done":
            return r["status"]
        v = number(r[m])
        return "never" if v is None else fmt.format(v)

    lines = ["| wiring | observer | start | τ_max [N·m] | ∫\\|e_v\\| dt | ∫\\|e_ω\\| dt | ∫\\|v − v̂\\| dt "
             "| e_v below 1e-5 from [s] | largest position error [m] | at 20 s [m] "
             "| saturated for [s] |", "|" + "---|" * 11]
    for r in sorted(rows, key=lambda r: int(r["index"])):
        lim = number(r["motors.tau_max"])
        lines.append("| " + " | ".join([
            "applied" if r["scenario"] == "paper_motors" else "commanded", r["observer"],
            "paper" if number(r["reference.t_ramp"]) == 0 else f"smooth {r['reference.t_ramp']} s",
            "none" if lim == INF else f"{lim:g}", cell(r, "iae_znn_v"),
            cell(r, "iae_znn_omega"), cell(r, "iae_estimation_v"), cell(r, "settle_znn_v"),
            cell(r, "max_position_error"), cell(r, "final_position_error"),
            cell(r, "time_saturated")]) + " |")
    return "\n".join(lines) + "\n"


def default_motors() -> str:
    from tmr_cosim import api
    from tmr_cosim.paper_model import metric_label

    metrics = ["iae_znn_v", "iae_znn_omega", "iae_estimation_v", "iae_estimation_omega",
               "settle_znn_v", "max_position_error", "final_position_error", "time_saturated",
               "saturated_until"]
    smooth = {"reference.t_ramp": 2.0}
    runs = [("no motors (paper)", "paper", {}),
            ("motors, applied fed back", "paper_motors", {}),
            ("motors, commanded fed back", "paper_motors_commanded", {}),
            ("motors, applied, smooth start", "paper_motors", smooth),
            ("motors, commanded, smooth start", "paper_motors_commanded", smooth)]
    results = []
    for _, scenario, values in runs:
        ms = metrics if scenario != "paper" else metrics[:-2]
        results.append(api.simulate(scenario, stop_time=20.0, metrics=ms, set=values).metrics)
    width = max(len(metric_label(m)) for m in metrics)
    lines = ["FTESO, 20 s; default motors: tau_max 50 N m, rate_max 2000 N m/s, T_m 5 ms, "
             "mu 0.7 (traction 51.5 N m); smooth start: reference.t_ramp = 2 s",
             " " * width + "".join(f"  {n[:31]:>31}" for n, _, _ in runs)]
    for m in metrics:
        cells = []
        for res in results:
            v = res.get(m, "-")
            text = ("the end" if v is None and m == "saturated_until" else "never" if v is None
                    else v if isinstance(v, str) else f"{v:.4g}")
            cells.append(f"{text:>31}")
        lines.append(f"{metric_label(m):<{width}}" + "".join(f"  {c}" for c in cells))
    return "\n".join(lines) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sweep_csv", type=Path, help="sweep.csv of sweeps/torque_limits.toml")
    ap.add_argument("--out", type=Path, default=Path("out/actuators"),
                    help="folder for the figures and tables (default: out/actuators)")
    ap.add_argument("--force", action="store_true", help="replace files already there")
    args = ap.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    names = ("indices.png", "indices_smooth.png", "transients.png", "table.md",
             "default_motors.txt")
    there = [n for n in names if (args.out / n).exists()]
    if there and not args.force:
        sys.exit(f"error: {args.out} already has {', '.join(there)}; add --force to replace")
    rows = read_rows(args.sweep_csv)
    if not rows or "motors.tau_max" not in rows[0]:
        sys.exit(f"error: {args.sweep_csv} is not the sweep.csv of sweeps/torque_limits.toml")
    args.out.mkdir(parents=True, exist_ok=True)
    plot_indices(rows, args.out / "indices.png", 0.0)
    plot_indices(rows, args.out / "indices_smooth.png", 2.0)
    (args.out / "table.md").write_text(table(rows))
    plot_transients(args.out / "transients.png")
    (args.out / "default_motors.txt").write_text(default_motors())
    print(f"wrote {', '.join(str(args.out / n) for n in names)}")


if __name__ == "__main__":
    main()
