"""``tmr-cosim paper``: recompute the paper's Tables 4 and 5, the step-size study and the figures.

Writes ``DIR/report.md`` with the tables (ours beside the paper's), ``DIR/figures/*.png`` and
``DIR/data.json`` with every number.  Runs: the co-simulation (FMUs + master) at the scenario's
default step with held inputs and with interpolated inputs (the master's input interpolation),
and the continuous-time loop (one ODE, controller inside), for FTESO, LESO and FESO noise-free
and FTESO noisy; the step-size study on the sampled loop, for both couplings.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from tmr_core.controllers import FXZNNParams, fixed_time_bound

from . import locations
from .build import ensure_built
from .continuous import ContinuousLoop
from .fmu import FMUCache
from .master import Execution
from .plot import plot_overlay, plot_overview, plot_results
from .reference_model import LoopConfig
from .paper_model import PAPER_TABLE4, THRESHOLD, settle_time, table4_integrals
from .results import read_results
from .load import read
from .outdir import RunFolder, write_json, write_text
from .scenario import check
from .ode_study import format_study as format_solver_study, tolerance_study
from .study import COUPLINGS, LABEL, format_study, plot_study, step_study

PAPER_TABLE5 = {"noise-free": (1.11, 1.689), "noisy": (1.115, 1.693)}
CONT = dict(method="RK45", rtol=1e-7, atol=1e-9)   # verified in the report
#: the report's solver study: continuous.py under RK45 from the paper's rtol to a tight one
SOLVER_STUDY_RTOLS = (1e-3, 1e-5, 1e-7)
INTEGRALS = table4_integrals()
KEYS = (("IAE", "v", "IAE_v"), ("IAE", "omega", "IAE_omega"), ("ITAE", "v", "ITAE_v"),
        ("ITAE", "omega", "ITAE_omega"))


def _say(quiet, *args):
    if not quiet:
        print(*args, flush=True)


_settle = settle_time


def _run_case(sc, out, folder):
    """One run of a case with the Table 4 integrals (the master's trapezoid rule over every
    step), inside the report's claimed folder: ``(results, run, its summary)``."""
    cache = FMUCache()
    try:
        r = Execution(check(sc, cache), out / "runs" / folder, cache=cache, quiet=True,
                      integrals=INTEGRALS, threshold=THRESHOLD, overwrite=True).run()
    finally:
        cache.cleanup()
    res = read_results(r.results, max_rows=50_000)
    summary = {"step": sc.experiment.step, "wall_time_s": r.wall_time,
               "integrals": r.integrals,
               "settle_level": {ch: float(np.median(np.abs(
                   res[f"controller.e_{ch}"][int(0.9 * len(res)):]))) for ch in ("v", "omega")},
               "last_above": {ch: r.integrals[f"znn_{ch}"]["last_above"] for ch in
                              ("v", "omega")}}
    return res, r, summary


def _cosim(sc, out, label, coupling, quiet):
    """One co-simulation of a case, held or interpolated."""
    sc = sc.with_overrides(input_interpolation=coupling)
    _say(quiet, f"[{label}] co-simulation, {LABEL[coupling]}, h = {sc.experiment.step:g} s, "
                f"{sc.experiment.stop:g} s ...")
    res, _, summary = _run_case(sc, out, f"{label.replace(' ', '_')}_{coupling}")
    return res, summary


def as_one_ode(sc):
    """``sc`` with every block as its Model Exchange FMU, integrated as one ODE with the
    paper's solver (scenarios/paper_ode.toml's settings: RK45 at rtol 1e-3, atol 1e-6, steps
    of at most 2.4 s, on a 1 ms grid)."""
    from dataclasses import replace

    ode = read(locations.scenarios_dir() / "paper_ode.toml").experiment
    sc = replace(sc, blocks=tuple(replace(b, interface="me") for b in sc.blocks))
    return sc.with_overrides(step=ode.step, ode_solver=ode.ode_solver, ode_rtol=ode.ode_rtol,
                             ode_atol=ode.ode_atol, ode_max_step=ode.ode_max_step)


def _ode45(sc, out, label, quiet):
    """The case as one ODE of ME FMUs under the paper's solver, its Table 4 integrals summed
    by the master on the 1 ms grid."""
    sc = as_one_ode(sc)
    _say(quiet, f"[{label}] one ODE of ME FMUs, {sc.experiment.ode_solver} rtol "
         f"{sc.experiment.ode_rtol:g} ...")
    _, r, summary = _run_case(sc, out, f"{label.replace(' ', '_')}_ode45")
    ode = r.meta["model_exchange"]["ode"]
    return dict(summary, rhs_evaluations=ode["derivatives"], solver_steps=ode["steps"])


def run_paper(out_dir, stop=120.0, study_stop=1.0, quiet=False, couplings=COUPLINGS,
              force=False) -> Path:
    """The report; ``couplings``: the co-simulations to run (held ``none``, interpolated
    ``linear``, or both); the figures come from the last one.  A folder with an earlier report
    is refused unless ``force``."""
    with RunFolder(out_dir, force=force, markers=("report.md", "data.json"), kind="paper"):
        return _run_paper(Path(out_dir), stop, study_stop, quiet, couplings)


def _run_paper(out, stop, study_stop, quiet, couplings) -> Path:
    figs = out / "figures"
    figs.mkdir(parents=True, exist_ok=True)
    ensure_built(quiet=True)
    cases = {"FTESO": ("paper.toml", None), "LESO": ("paper.toml", "LESO"),
             "FESO": ("paper.toml", "FESO"), "FTESO noisy": ("paper_noisy.toml", None)}
    data = {"stop": stop, "threshold": THRESHOLD, "continuous_solver": CONT,
            "couplings": list(couplings), "cases": {}}
    runs = {}
    for label, (file, swap) in cases.items():
        sc = read(locations.scenarios_dir() / file).with_overrides(
            stop=stop, swap=[f"observer={swap}"] if swap else ())
        case = data["cases"][label] = {}
        by_coupling = {}
        for coupling in couplings:
            res, case[coupling] = _cosim(sc, out, label, coupling, quiet)
            by_coupling[LABEL[coupling]] = res
        case["ode45"] = _ode45(sc, out, label, quiet)
        runs[label] = res
        if label == "FTESO":
            plot_overview(by_coupling, figs / "overview.png",
                          f"FTESO, noise-free, h = {sc.experiment.step:g} s, co-simulation")
        _say(quiet, f"[{label}] continuous loop, solve_ivp {CONT['method']} ...")
        cres, info = ContinuousLoop(LoopConfig.from_scenario(sc)).run(
            stop=stop, record_dt=1e-3, indices=True, **CONT)
        cont_settle = {ch: _settle(cres["time"], cres[f"controller.e_{ch}"]) for ch in
                       ("v", "omega")}
        case["continuous"] = {"wall_time_s": info["wall_time_s"],
                              "rhs_evaluations": info["rhs_evaluations"],
                              "integrals": info["indices"],
                              "settle": {ch: v[0] for ch, v in cont_settle.items()},
                              "settle_level": {ch: v[1] for ch, v in cont_settle.items()}}
        title = f", co-simulation, {LABEL[couplings[-1]]}"
        if label == "FTESO":
            plot_results(res, figs / "noise_free", "FTESO, noise-free" + title)
        if label == "FTESO noisy":
            plot_results(res, figs / "noisy", "FTESO, noisy" + title)
    plot_overlay({k: runs[k] for k in ("FTESO", "LESO", "FESO")}, figs / "observers")
    data["motors"] = _motor_runs(out, stop, couplings[-1], quiet)

    sc = read(locations.scenarios_dir() / "paper.toml")
    data["continuous_check"] = _continuous_check(sc, stop)
    data["solver_study"] = tolerance_study(sc, stop, SOLVER_STUDY_RTOLS,
                                           say=None if quiet else print)

    _say(quiet, f"step-size study over {study_stop:g} s ...")
    steps = [1e-3, 5e-4, 2.5e-4, 1e-4, 5e-5, 2.5e-5]
    rows, sinfo = step_study(sc, steps, stop=study_stop, couplings=couplings)
    data["study"] = {"stop": study_stop, "rows": rows}
    plot_study(rows, figs / "step_study.png")
    study_text = format_study(rows, sinfo)

    bound = fixed_time_bound(FXZNNParams())
    data["fixed_time_bound"] = bound
    write_json(out / "data.json", data)
    write_text(out / "report.md", _report(data, study_text, bound))
    return out / "report.md"


def _continuous_check(sc, stop) -> dict:
    """The continuous solver's accuracy on the first second, against a tight DOP853."""
    cfg = LoopConfig.from_scenario(sc)
    horizon = min(1.0, stop)
    a, ia = ContinuousLoop(cfg).run(stop=horizon, record_dt=1e-3, indices=True, **CONT)
    b, ib = ContinuousLoop(cfg).run(stop=horizon, record_dt=1e-3, indices=True,
                                    method="DOP853", rtol=1e-10, atol=1e-12)
    return {
        "horizon": horizon,
        "max_position_difference": float(np.max(np.hypot(a["robot.x"] - b["robot.x"],
                                                         a["robot.y"] - b["robot.y"]))),
        "max_v_difference": float(np.max(np.abs(a["robot.v"] - b["robot.v"]))),
        "IAE_znn_v": [ia["indices"]["znn_v"]["IAE"], ib["indices"]["znn_v"]["IAE"]],
        "cost": {CONT["method"]: [ia["wall_time_s"], ia["rhs_evaluations"]],
                 "DOP853 1e-10": [ib["wall_time_s"], ib["rhs_evaluations"]]},
    }


#: the metrics of the track-motor table (docs/actuators.md)
MOTOR_METRICS = ("iae_znn_v", "iae_znn_omega", "itae_znn_v", "itae_znn_omega",
                 "iae_estimation_v", "iae_estimation_omega", "settle_znn_v",
                 "max_position_error", "final_position_error", "peak_tau_l",
                 "time_saturated", "saturated_until")
MOTOR_RUNS = (("unlimited torque (paper.toml)", "paper.toml"),
              ("default motors, applied torques fed back", "paper_motors.toml"),
              ("default motors, commanded torques fed back", "paper_motors_commanded.toml"))


def _motor_runs(out, stop, coupling, quiet) -> dict:
    """FTESO with unlimited torque and with the default track motors, both wirings."""
    runs = {}
    for label, file in MOTOR_RUNS:
        sc = read(locations.scenarios_dir() / file).with_overrides(
            stop=stop, input_interpolation=coupling)
        wanted = [m for m in MOTOR_METRICS if file != "paper.toml" or "saturated" not in m]
        _say(quiet, f"[motors] {label}, {stop:g} s ...")
        cache = FMUCache()
        try:
            r = Execution(check(sc, cache), out / "runs" / f"motors_{Path(file).stem}",
                          cache=cache, quiet=True, metrics=wanted, threshold=THRESHOLD,
                          overwrite=True).run()
        finally:
            cache.cleanup()
        runs[label] = {"scenario": file, "metrics": r.metrics, "wall_time_s": r.wall_time}
    return runs


def _motor_table(motors: dict) -> list:
    from .paper_model import metric_label

    labels = list(motors)
    lines = ["## With track motors (beyond the paper: docs/actuators.md)", "",
             "FTESO, the paper's gains unchanged, with the TrackMotors block between the FXZNN "
             "and the robot at its defaults: τ_max = 50 N·m, 2000 N·m/s, a 5 ms lag, traction "
             "μ = 0.7 (51.5 N·m per track). The largest |τ_l| is the *commanded* torque.", "",
             "| metric | " + " | ".join(labels) + " |", "|---|" + "---|" * len(labels)]
    for m in MOTOR_METRICS:
        cells = []
        for label in labels:
            ms = motors[label]["metrics"]
            if m not in ms:
                cells.append("–")
            elif ms[m] is None and m == "saturated_until":
                cells.append("the end")  # a limit still acts at the last step
            else:
                cells.append(_fmt(ms[m]))
        lines.append(f"| {metric_label(m).replace('|', chr(92) + '|')} | "
                     + " | ".join(cells) + " |")
    return lines + [""]


def _fmt(x):
    if x is None:
        return "never"
    if isinstance(x, float) and (x == 0 or 1e-3 <= abs(x) < 1e4):
        return f"{x:.4g}"
    return f"{x:.3e}"


def _cosim_label(coupling):
    return {"none": "co-sim held", "linear": "co-sim interp."}[coupling]


def _settle_text(run, stop):
    last = run["last_above"]
    out = {}
    for ch in ("v", "omega"):
        if last[ch] is None:
            out[ch] = "below from the start"
        elif last[ch] >= stop - 1e-9:
            out[ch] = f"never (settles at {run['settle_level'][ch]:.2e})"
        else:  # the first communication point after the last one at or above threshold
            out[ch] = _fmt(last[ch] + run["step"])
    return out


#: the report's last section: where the results differ from the paper's, and why
DIFFERENCES = [
    "- **The gap between the co-simulation and the continuous loop was the coupling, "
    "not co-simulation as such.** With held inputs the co-simulated e_v never goes below "
    "1e-5 at h = 0.1 ms: the observer sees its measurement as a staircase, and the "
    "fractional powers of its injections (sig^0.6 of the innovation) rectify the "
    "staircase into a bias, a plateau that shrinks only as about h^0.6. With the "
    "master's input interpolation the observer sees the measurement move on a straight "
    "line over each step, the plateau is gone, and the co-simulation comes to the "
    "continuous loop's numbers (IAE within about 10 %, the errors' medians within a "
    "factor of a few of the continuous loop's); the coupling is then of second order "
    "in h (step-size study). The price: extrapolating the torques makes 0.5 ms "
    "unstable, where held inputs were stable up to 0.5 ms.",
    "- **e_omega does not settle, even in continuous time**: the kinematic controller's "
    "ω̇_c uses ẏ_e = −ω̂ x_e + v_d sin θ_e, without the skid term −ξ it cannot know, so "
    "the ZNN is fed an ω̇_c that is off by k₂ v_d(t) ξ (0.044 rad/s² at the largest "
    "v_d ≈ 1.1 m/s), and ė = −γΦ(e) + k₂ v_d ξ keeps |e| ≈ k₂ v_d(t) ξ / (γ g₃), which "
    "follows the path speed: after 10 s between 8.8e-6 and 2.9e-5 rad/s (median 1.86e-5, "
    "the FTESO co-simulation). e_v has no such term.",
    "- **With the paper's noise no error can stay below 1e-5**: the design formula is "
    "ė = −γΦ(e) + n(t) and the noise n_v = 0.5 cos(2πt) + 0.5 does not vanish, so |e| "
    "oscillates at about |n|/(γ g₃) ≤ 1/1500 ≈ 7e-4. The paper's 1.115 s and 1.693 s "
    "cannot come from the equations it prints.",
    "- **IAE is dominated by the first milliseconds**: e_v(0) = v_c(0) - 0 = 0.5 m/s and "
    "e_omega(0) = 4 rad/s decay with the time constant 1/(γ g₃) = 0.67 ms. The paper's "
    "figures are therefore mostly the transient's area, which depends on the (unstated) "
    "kinematic gains k₁, k₂, k₃ through v_c(0), ω_c(0): we use docs/model.md's choice.",
    "- LESO and FESO are the paper's references [41], [26] implemented as docs/model.md "
    "chooses (same gains); their indices depend on that choice. Here FESO comes out "
    "almost equal to FTESO: the FTESO's extra ε sig^β terms act on large innovations, "
    "and the observers start on the first measurement, so innovations stay small. The "
    "paper's FESO is far worse, so its FESO must differ from this one.",
    "- With held inputs LESO has the smaller ZNN error (its linear injections do not "
    "rectify the held measurement's staircase), while its estimation error is by far "
    "the largest, as in the paper: ρ̂₃ follows ρ₃ with the slow root of "
    "s³ + μ₁s² + μ₂s + μ₃/m.",
    "- The paper ran Simulink's ode45 at rtol 1e-3, loose for errors of 1e-5; our "
    "continuous reference is far tighter.",
]


def _report(data, study_text, bound) -> str:
    L = _intro(data) + _table4(data) + _table5(data, bound)
    if data.get("motors"):
        L += [""] + _motor_table(data["motors"])
    L += _continuous_and_study(data, study_text)
    L += ["## Differences from the paper, and why", ""] + DIFFERENCES + [""]
    return "\n".join(L)


def _intro(data) -> list:
    stop = data["stop"]
    L = [f"# The paper's tables, recomputed ({stop:g} s runs)", "",
         "Co-simulation: the FMUs and the master at h = 0.1 ms (Gauss-Seidel), with the "
         "inputs held over each step (`input_interpolation = \"none\"`) and with the master's "
         "input interpolation (`\"linear\"`: the observer's measurement and the robot's "
         "disturbance on the line between their sources' values at t_k and t_k+1, the torques "
         "on the line through t_k-1 and t_k). Continuous: the loop as one ODE, solve_ivp "
         f"{CONT['method']} rtol {CONT['rtol']:g}. ode45: the paper's own numerical setup, "
         "every block as its Model Exchange FMU and the loop one ODE that the master hands to "
         "RK45 (Dormand-Prince, ode45's method) at the paper's rtol 1e-3 (atol 1e-6 and steps "
         "of at most 2.4 s, which the paper does not give: ode45's and Simulink's defaults; "
         "scenarios/paper_ode.toml), its indices summed on the 1 ms grid. Indices integrated "
         f"over 0..{stop:g} s; the paper's over 0..120 s.", ""]
    if stop < 120:
        L += [f"**These runs stop at {stop:g} s**, the paper's at 120 s: ITAE grows with the "
              "horizon, so compare orders of magnitude and the ranking, not values. "
              "`tmr-cosim paper --stop 120` gives the full runs.", ""]
    return L


def _columns(data) -> list:
    return [_cosim_label(c) for c in data["couplings"]] + ["ode45", "continuous", "paper"]


def _runs(data) -> list:
    """The cases' runs shown before the continuous loop: the co-simulations, the one ODE."""
    return list(data["couplings"]) + ["ode45"]


def _table4(data) -> list:
    couplings, cols = _runs(data), _columns(data)
    L = ["## Table 4: observer indices", "",
         "Two readings of the paper's e_c: the ZNN error z_c - z_hat (`znn`) and the "
         "estimation error z - z_hat (`estimation`).", "",
         "| index | reading | " + " | ".join(f"{o} {c}" for o in ("FTESO", "LESO", "FESO")
                                             for c in cols) + " |",
         "|---|---|" + "---|" * (3 * len(cols))]
    for kind, ch, pkey in KEYS:
        for reading in ("znn", "estimation"):
            cells = []
            for o in ("FTESO", "LESO", "FESO"):
                case = data["cases"][o]
                name = f"{reading}_{ch}"
                cells += [_fmt(case[c]["integrals"][name][kind]) for c in couplings]
                cells += [_fmt(case["continuous"]["integrals"][name][kind]),
                          _fmt(PAPER_TABLE4[o][pkey])]
            sym = "IAE ∫\\|e\\|dt" if kind == "IAE" else "ITAE ∫t\\|e\\|dt"
            L.append(f"| {sym} {ch} | {reading} | " + " | ".join(cells) + " |")
    return L


def _table5(data, bound) -> list:
    couplings, cols, stop = _runs(data), _columns(data), data["stop"]
    L = ["", f"## Table 5: time for the velocity tracking error to reach and stay below "
         f"{THRESHOLD:g}", "",
         f"Theoretical bound (eq. 27, computed from γ, g₁, g₂, l₁, l₂): **{bound:.4g} s**. "
         "The co-simulated times are read at every communication step by the master, the "
         "continuous loop's on its 1 ms recording grid.", "",
         "| case | channel | " + " | ".join(cols) + " |",
         "|---|---|" + "---|" * len(cols)]
    for label, key in (("FTESO", "noise-free"), ("FTESO noisy", "noisy")):
        case = data["cases"][label]
        texts = {c: _settle_text(case[c], stop) for c in couplings}
        for i, ch in enumerate(("v", "omega")):
            cs = case["continuous"]["settle"][ch]
            cont = (_fmt(cs) if cs is not None else
                    f"never (settles at {case['continuous']['settle_level'][ch]:.2e})")
            L.append(f"| {key} | {ch} | " + " | ".join(texts[c][ch] for c in couplings)
                     + f" | {cont} | {PAPER_TABLE5[key][i]:g} |")
    return L


def _paper_study_row() -> str:
    t4, t5 = PAPER_TABLE4["FTESO"], PAPER_TABLE5["noise-free"]
    return (f"| paper (ode45, rtol 1e-3) | {t4['IAE_v']:.3e} | {t4['IAE_omega']:.3e} | "
            f"{t4['ITAE_v']:.3e} | {t4['ITAE_omega']:.3e} | – | {t5[0]:g} s | {t5[1]:g} s | – |")


def _continuous_and_study(data, study_text) -> list:
    cc = data["continuous_check"]
    return [
        "", "## The continuous reference's accuracy", "",
        f"Over the first {cc['horizon']:g} s, {CONT['method']} at rtol {CONT['rtol']:g} "
        f"against DOP853 at rtol 1e-10: max position difference "
        f"{cc['max_position_difference']:.1e} m, max v difference "
        f"{cc['max_v_difference']:.1e} m/s, IAE of e_v {cc['IAE_znn_v'][0]:.6e} vs "
        f"{cc['IAE_znn_v'][1]:.6e}. Cost (s, right-hand-side evaluations): "
        + ", ".join(f"{k}: {v[0]:.1f} s, {v[1]}" for k, v in cc["cost"].items())
        + ". The fractional powers make the right-hand side non-Lipschitz at zero "
          "innovation, so every method needs many small steps; RK45 at the stated "
          "tolerance was the fastest that agreed with the tight run.", "",
        "## The paper's solver against tighter tolerances", "",
        "continuous.py's loop (the same equations as the one ODE of FMUs, equal to it to "
        "round-off under the same solver) under RK45 from the paper's rtol 1e-3 down, atol "
        "1e-3 rtol, steps of at most 2.4 s, the indices integrated as extra states, FTESO "
        f"noise-free, 0..{data['stop']:g} s (`python -m tmr_cosim.ode_study`):", "",
        format_solver_study(data["solver_study"], _paper_study_row()), "",
        f"## Step-size study (sampled loop against the continuous loop, "
        f"{data['study']['stop']:g} s)",
        "", "```", study_text, "```", "", "![step study](figures/step_study.png)", "",
        "## Figures", "",
        "Noise-free (Figures 4-7 of the paper): `figures/noise_free/`; noisy (Figures 8-10): "
        "`figures/noisy/`; the observers compared (Figure 3): `figures/observers/`.", "",
        "![trajectory](figures/noise_free/trajectory.png)",
        "![errors](figures/noise_free/errors.png)",
        "![observers](figures/observers/compare_errors.png)", ""]
