"""Per-run metrics of the paper's loop, integrated (trapezoid rule) or watched by the master at
every communication step (the recorded grid is too coarse for the first millisecond's
transient).

A metric is named by a key of :data:`METRICS`; it refers to the paper scenarios' instance
names (``controller``, ``robot``, ``observer``, ``reference``).  :func:`specs` turns a list of
metrics into the master's ``integrals`` and ``peaks``; :func:`values` reads a finished run's
numbers back out.

- Table 4: ``iae_*`` and ``itae_*`` of the ZNN errors (``znn_v``: ``controller.e_v``,
  ``znn_omega``: ``controller.e_omega``) and of the estimation errors (``estimation_v``:
  ``robot.v - observer.v_hat``, ``estimation_omega``).
- Table 5: ``settle_*``: the time from which ``|e|`` stays below the threshold (None if it
  never does within the run).
- ``max_position_error`` and ``final_position_error``: ``|robot - reference|`` in the plane;
  ``peak_tau_l``, ``peak_tau_r``: the largest commanded ``|torque|`` (``controller.tau_*``).
- With track motors (a ``motors`` block, TrackMotors): ``time_saturated``, the time during which
  a limit held either track's torque back (the integral of ``motors.saturated``, 0 or 1), and
  ``saturated_until``, the time from which no limit acts any more (None if one still acts at the
  end).
"""
from __future__ import annotations

ERRORS = {"znn_v": ("controller.e_v", None), "znn_omega": ("controller.e_omega", None),
          "estimation_v": ("robot.v", "observer.v_hat"),
          "estimation_omega": ("robot.omega", "observer.omega_hat")}
PEAKS = {"position": ("hypot", ["robot.x", "reference.x_d", "robot.y", "reference.y_d"]),
         "tau_l": ("abs", ["controller.tau_l"]), "tau_r": ("abs", ["controller.tau_r"])}

#: every integral a metric reads: the errors, and the motors' saturation flag
INTEGRALS = {**ERRORS, "saturated": ("motors.saturated", None)}
#: metric -> (integral or peak name, what to read)
METRICS = {}
for _err in ERRORS:
    METRICS[f"iae_{_err}"] = (_err, "IAE")
    METRICS[f"itae_{_err}"] = (_err, "ITAE")
    METRICS[f"settle_{_err}"] = (_err, "settle")
METRICS.update({"max_position_error": ("position", "max"),
                "final_position_error": ("position", "final"),
                "peak_tau_l": ("tau_l", "max"), "peak_tau_r": ("tau_r", "max"),
                "time_saturated": ("saturated", "IAE"),
                "saturated_until": ("saturated", "settle")})
#: what a sweep records when it does not say
DEFAULT = ("iae_znn_v", "iae_znn_omega", "itae_znn_v", "itae_znn_omega", "iae_estimation_v",
           "iae_estimation_omega", "settle_znn_v", "settle_znn_omega", "max_position_error",
           "final_position_error", "peak_tau_l", "peak_tau_r")


#: what a run with track motors (a block named ``motors``) records besides
WITH_MOTORS = ("time_saturated", "saturated_until")


def defaults_for(block_names) -> tuple:
    """The default metrics of a run of these blocks: :data:`DEFAULT`, and the saturation
    metrics where there is a ``motors`` block."""
    return DEFAULT + (WITH_MOTORS if "motors" in set(block_names) else ())


def needed_variables(metrics) -> set:
    """The ``block.port`` names the metrics read."""
    out = set()
    for m in metrics:
        source, _ = METRICS[m]
        if source in INTEGRALS:
            out.update(v for v in INTEGRALS[source] if v)
        else:
            out.update(PEAKS[source][1])
    return out


def specs(metrics) -> tuple[dict, dict]:
    """``(integrals, peaks)`` for :class:`~tmr_cosim.master.Execution`."""
    integrals, peaks = {}, {}
    for m in metrics:
        source, _ = METRICS[m]
        if source in INTEGRALS:
            integrals[source] = INTEGRALS[source]
        else:
            peaks[source] = PEAKS[source]
    return integrals, peaks


def values(metrics, integrals: dict, step: float, stop: float) -> dict:
    """The metrics of a finished run from its integral values (``RunResult.integrals``)."""
    out = {}
    for m in metrics:
        source, what = METRICS[m]
        entry = integrals[source]
        if what == "settle":
            last = entry["last_above"]
            if last is None:
                out[m] = 0.0
            elif last >= stop - 1e-9 * max(1.0, abs(stop)):
                out[m] = None  # never below the threshold for good
            else:  # the first communication point after the last one at or above it
                out[m] = last + step
        else:
            out[m] = entry[what]
    return out
