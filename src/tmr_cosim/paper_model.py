"""What the paper's model means, in one place: the names of its signals and indices, its
Table 4, its settling threshold, and how a run of the paper's loop is summarized.

The CLI, the API, the plots, the paper report and the sweeps take the vocabulary from here, so
that Table 4's indices have one spelling (``IAE_v``, ``IAE_omega``, ``ITAE_v``, ``ITAE_omega``
in two readings, ``znn`` and ``estimation``) and the threshold one value.
"""
from __future__ import annotations

import numpy as np

from .results import integrals

#: the figures of one run of the paper's loop (``tmr_cosim.plot.plot_results``), and of a
#: comparison (``plot_overlay``)
FIGURES = ("trajectory", "pose", "velocities", "disturbances", "torques", "errors")
COMPARE_FIGURES = ("compare_trajectory", "compare_errors")

#: the paper's settling threshold for |e| (its Table 5)
THRESHOLD = 1e-5
THRESHOLD_TEXT = "1e-5"

#: Table 4's indices: key -> how it is written in text tables
INDICES = {"IAE_v": "int |e_v| dt", "IAE_omega": "int |e_w| dt", "ITAE_v": "int t|e_v| dt",
           "ITAE_omega": "int t|e_w| dt"}
#: the two readings of the paper's e_c: the ZNN error z_c - z_hat, and the estimation error
READINGS = ("znn", "estimation")

#: The paper's Table 4 (docs/model.md), "e_c1" as the linear, "e_c2" as the angular channel.
PAPER_TABLE4 = {
    "FTESO": {"IAE_v": 5.2872e-4, "IAE_omega": 5.39e-3, "ITAE_v": 2.61e-3, "ITAE_omega": 1.4131e-4},
    "LESO": {"IAE_v": 0.02994, "IAE_omega": 0.05634, "ITAE_v": 1.4943, "ITAE_omega": 0.03808},
    "FESO": {"IAE_v": 0.13891, "IAE_omega": 0.60107, "ITAE_v": 5.17001, "ITAE_omega": 39.38684},
}


#: what each per-run metric (tmr_cosim.metrics) is, with its unit, for figures and tables
_ERR_TEXT = {"znn_v": ("e_v", "ZNN error", "m/s"), "znn_omega": ("e_ω", "ZNN error", "rad/s"),
             "estimation_v": ("v − v̂", "estimation error", "m/s"),
             "estimation_omega": ("ω − ω̂", "estimation error", "rad/s")}
_TIMES_S = {"m/s": "m", "rad/s": "rad"}


def metric_label(metric: str) -> str:
    """``"∫|e_v| dt, ZNN error [m]"`` for ``iae_znn_v``, and so on for every metric."""
    kind, _, err = metric.partition("_")
    if err in _ERR_TEXT:
        sym, what, unit = _ERR_TEXT[err]
        if kind == "iae":
            return f"∫|{sym}| dt, {what} [{_TIMES_S[unit]}]"
        if kind == "itae":
            return f"∫t|{sym}| dt, {what} [{_TIMES_S[unit]}·s]"
        if kind == "settle":
            return f"|{sym}| below {THRESHOLD_TEXT} from [s]"
    return {"max_position_error": "largest position error [m]",
            "final_position_error": "final position error [m]",
            "peak_tau_l": "largest commanded |τ_l| [N·m]",
            "peak_tau_r": "largest commanded |τ_r| [N·m]",
            "time_saturated": "time a motor limit acted [s]",
            "saturated_until": "motor limits act until [s]"}.get(
        metric, metric.replace("_", " "))


#: names of the values of categorical parameters, for axis labels
CATEGORY_NAMES = {"noise.kind": ("none", "the paper's", "constant", "periodic", "vanishing")}


def run_title(record: dict, fallback: str = "") -> str:
    """What a run is, for its figures' titles, from its record (run.json): the scenario, the
    swaps and parameters set on the command line, and the coupling where it is not the
    default, and the step control where it ran: ``"paper, observer = LESO, held inputs"``."""
    if not record:
        return fallback
    parts = [str(record.get("scenario") or fallback)]
    over = (record.get("provenance") or {}).get("overrides") or {}
    parts += [s.replace("=", " = ", 1) for s in over.get("swap", [])]
    parts += [s.replace("=", " = ", 1) for s in over.get("set", [])]
    if record.get("input_interpolation") == "none":
        parts.append("held inputs")
    if record.get("algorithm") == "jacobi":
        parts.append("Jacobi")
    control = record.get("step_control")
    if isinstance(control, dict) and control.get("tolerance"):
        parts.append(f"step control, tolerance {control['tolerance']:g}")
    return ", ".join(p for p in parts if p)


def compare_columns(observer: str = "observer") -> list[str]:
    """The columns a comparison of variants of ``observer`` keeps of each run."""
    return ["robot.x", "robot.y", "robot.v", "robot.omega", f"{observer}.v_hat",
            f"{observer}.omega_hat", "controller.e_v", "controller.e_omega",
            "reference.x_d", "reference.y_d"]


def error_indices(res: np.ndarray, observer="observer", controller="controller",
                  robot="robot", kinematic="kinematic") -> dict:
    """The paper's Table 4 indices in both readings of its ``e_c``, from a results file.

    The sums run over the *recorded* grid: with the paper's gains the first transient lasts
    about 0.7 ms, so record every step, or let the master sum at every communication step
    (``Execution(..., integrals=table4_integrals())``, as ``compare`` and ``paper`` do).

    ``znn``: the ZNN error ``z_c - z_hat`` (``controller.e_v``, ``controller.e_omega``);
    ``estimation``: ``z - z_hat`` (``robot.v - observer.v_hat``, ``robot.omega - observer.omega_hat``).
    Returns ``{reading: {"IAE_v", "IAE_omega", "ITAE_v", "ITAE_omega"}}``.
    """
    t = res["time"]
    pairs = {
        "znn": (res[f"{controller}.e_v"], res[f"{controller}.e_omega"]),
        "estimation": (res[f"{robot}.v"] - res[f"{observer}.v_hat"],
                       res[f"{robot}.omega"] - res[f"{observer}.omega_hat"]),
    }
    out = {}
    for reading, (ev, ew) in pairs.items():
        iae_v, itae_v = integrals(t, ev)
        iae_w, itae_w = integrals(t, ew)
        out[reading] = {"IAE_v": iae_v, "IAE_omega": iae_w, "ITAE_v": itae_v,
                        "ITAE_omega": itae_w}
    return out


#: The paper's Table 4 (docs/model.md), "e_c1" as the linear, "e_c2" as the angular channel.
PAPER_TABLE4 = {
    "FTESO": {"IAE_v": 5.2872e-4, "IAE_omega": 5.39e-3, "ITAE_v": 2.61e-3, "ITAE_omega": 1.4131e-4},
    "LESO": {"IAE_v": 0.02994, "IAE_omega": 0.05634, "ITAE_v": 1.4943, "ITAE_omega": 0.03808},
    "FESO": {"IAE_v": 0.13891, "IAE_omega": 0.60107, "ITAE_v": 5.17001, "ITAE_omega": 39.38684},
}


def settle_time(t, e, threshold=THRESHOLD):
    """``(the time after which |e| stays below threshold, or None; the level it settles at,
    the median of |e| over the last tenth)``."""
    import numpy as np

    above = np.nonzero(np.abs(e) >= threshold)[0]
    level = float(np.median(np.abs(e[int(0.9 * len(e)):])))
    if len(above) == 0:
        return float(t[0]), level
    if above[-1] == len(e) - 1:
        return None, level
    return float(t[above[-1] + 1]), level


def table4_integrals(observer="observer") -> dict:
    """The integrals of the paper's Table 4, both readings, for the master's on-the-fly sums."""
    return {"znn_v": ("controller.e_v", None), "znn_omega": ("controller.e_omega", None),
            "estimation_v": ("robot.v", f"{observer}.v_hat"),
            "estimation_omega": ("robot.omega", f"{observer}.omega_hat")}


def indices_from_integrals(integrals: dict) -> dict:
    """``{reading: {IAE_v, IAE_omega, ITAE_v, ITAE_omega}}`` from a run's integrals."""
    return {reading: {f"{kind}_{ch}": integrals[f"{reading}_{ch}"][kind]
                      for kind in ("IAE", "ITAE") for ch in ("v", "omega")}
            for reading in ("znn", "estimation")}


def format_indices_table(rows: dict, reference: dict | None = None,
                         failed: dict | None = None) -> str:
    """A text table of ``{label: indices}`` (as :func:`indices_from_integrals` gives them);
    ``reference`` adds the paper's values (:data:`PAPER_TABLE4`: of the ZNN error, so in the
    ``znn`` rows only); ``failed`` (``{label: why}``) lists the variants left out, under it."""
    labels = list(rows)
    out = []
    if labels:
        head = f"{'reading':<11} {'index':<14}" + "".join(f"{lab:>13}" for lab in labels)
        if reference:
            head += "".join(f"{'paper ' + lab:>15}" for lab in labels if lab in reference)
        out = [head, "-" * len(head)]
    for reading in READINGS if labels else ():
        for key, name in INDICES.items():
            line = f"{reading:<11} {name:<14}" + "".join(
                f"{rows[lab][reading][key]:>13.4g}" for lab in labels)
            if reference:
                line += "".join((f"{reference[lab].get(key, float('nan')):>15.4g}"
                                 if reading == "znn" else f"{'':>15}")
                                for lab in labels if lab in reference)
            out.append(line.rstrip())
    out += [f"{label}: {why}" for label, why in (failed or {}).items()]
    return "\n".join(out)


def position_error_summary(res) -> str | None:
    """One line on how far the robot ended from the reference, or ``None`` where the results
    are not of the paper's loop."""
    names = res.dtype.names
    if "robot.x" not in names or "reference.x_d" not in names or not len(res):
        return None
    dist = np.hypot(res["robot.x"] - res["reference.x_d"], res["robot.y"] - res["reference.y_d"])
    return (f"final position error {dist[-1]:.3e} m (max over the last 10 % of the run "
            f"{dist[int(0.9 * len(dist)):].max():.3e} m)")


def run_summary(run, res) -> list[str]:
    """What ``tmr-cosim run`` prints after a run: the file, its rows and steps and their cost,
    and (for the paper's loop) how far the robot ended from the reference."""
    rec = run.record
    steps = rec.get("steps_done", 0)
    wall = rec.get("wall_time_s", 0.0)
    # the cost of a step from the stepping alone: the start-up (loading the FMUs, Python in
    # them, initialization) is not spread over the steps (issue 38, item 10)
    stepping = rec.get("stepping_time_s", wall)
    lines = [f"wrote {run.results} ({rec.get('rows', 0)} rows, {steps} steps in "
             f"{wall:.1f} s, of it {stepping:.3g} s stepping, "
             f"{1e6 * stepping / max(steps, 1):.1f} us per step)"]
    extra = position_error_summary(res)
    return lines + ([extra] if extra else [])
