"""The checks of a scenario's experiment settings among themselves (the FMUs are not needed):
stop after start, whole multiples of the step, the most steps a run may take, the step
control's bounds.  Each problem is blamed on the option or key that gave the setting."""
from __future__ import annotations

import math

from .experiment import max_steps


def check_experiment(exp, err, origins):
    """The settings' relations: stop after start, whole multiples, the step bound.  A problem
    is blamed on the option or sweep key that gave the setting (the first of ``keys`` that has
    an origin), else on the scenario file."""
    def blame(where, message, *keys):
        origin = next((origins[("experiment", k)] for k in keys if ("experiment", k) in origins),
                      None)
        err(where, message, origin=origin)

    step_ok = math.isfinite(exp.step) and exp.step > 0
    if not step_ok:
        blame("experiment.step", f"{exp.step!r} must be a positive number of seconds", "step")
    span_ok = math.isfinite(exp.stop) and math.isfinite(exp.start) and exp.stop > exp.start
    if not span_ok:
        blame("experiment.stop", f"stop = {exp.stop!r} must be after start = {exp.start!r}",
              "stop", "start")
    n = (exp.stop - exp.start) / exp.step if step_ok and span_ok else None
    limit = max_steps()
    if n is not None and not (math.isfinite(n) and n <= limit):
        blame("experiment.step", f"{exp.step!r} s from {exp.start!r} to {exp.stop!r} s is "
              f"{n:.3g} steps, more than the {limit:.0e} a run may take (set TMR_MAX_STEPS to "
              "allow more)", "step", "stop", "start")
        n = None
    _output_interval(exp, blame, step_ok)
    # within a millionth of one step (not of the whole span: 100.00009 s is not 10^6 steps
    # of 0.1 ms), so that the run ends at its stop time
    if n is not None and abs(n - round(n)) > 1e-6 and not exp.step_control:
        blame("experiment.stop", f"stop - start = {exp.stop - exp.start!r} s is not a whole "
              f"number of steps of {exp.step!r} s", "stop", "step", "start")
    _step_control_settings(exp, blame, step_ok)
    _ode_settings(exp, blame)


def _ode_settings(exp, blame):
    """The one ODE's tolerances, and what it cannot be combined with."""
    for key in ("ode_rtol", "ode_atol"):
        if not getattr(exp, key) > 0:
            blame(f"experiment.{key}", f"{getattr(exp, key)!r} must be a positive number", key)
    if exp.ode_max_step < 0:
        blame("experiment.ode_max_step", f"{exp.ode_max_step!r} must not be negative (0: no "
              "limit)", "ode_max_step")
    if not exp.ode_solver:
        return
    if exp.step_control:
        blame("experiment.ode_solver", "the one ODE runs on the fixed communication grid; it "
              "cannot be combined with the step control (step_tolerance)", "ode_solver",
              "step_tolerance")
    if exp.algorithm != "gauss-seidel":
        blame("experiment.ode_solver", "the one ODE evaluates its blocks in the Gauss-Seidel "
              "order (a topological order of the direct feedthrough); it needs algorithm = "
              "\"gauss-seidel\"", "ode_solver", "algorithm")


def _output_interval(exp, blame, step_ok):
    where, keys = "experiment.output_interval", ("output_interval", "step")
    if exp.output_interval == 0:  # every step
        return
    if not (math.isfinite(exp.output_interval) and exp.output_interval > 0):
        blame(where, f"{exp.output_interval!r} must be positive (or 0: every step)", *keys)
    elif not step_ok or exp.step_control:
        return  # the step control ends a step on every output instant: any interval will do
    elif exp.output_interval >= exp.step:
        ratio, limit = exp.output_interval / exp.step, max_steps()
        if not math.isfinite(ratio) or ratio > limit:
            blame(where, f"{exp.output_interval!r} s is more than {limit:.0e} steps of "
                  f"{exp.step!r} s", *keys)
        elif abs(ratio - round(ratio)) > 1e-6 * ratio:
            blame(where, f"{exp.output_interval!r} s is not a whole multiple of the step "
                  f"{exp.step!r} s", *keys)
    else:
        blame(where, f"{exp.output_interval!r} s is shorter than the step {exp.step!r} s",
              *keys)


def _step_control_settings(exp, blame, step_ok):
    for key in ("step_tolerance", "step_min", "step_max"):
        if getattr(exp, key) < 0:
            blame(f"experiment.{key}", f"{getattr(exp, key)!r} must not be negative", key)
    if not (exp.step_control and step_ok):
        return
    lo, hi = exp.step_bounds
    if not 0 < lo <= exp.step <= hi:
        blame("experiment.step", f"the step control needs step_min <= step <= step_max "
              f"(here {lo!r} <= {exp.step!r} <= {hi!r})", "step", "step_min", "step_max")
    _smallest_step(exp, lo, blame)
    if exp.algorithm != "gauss-seidel":
        blame("experiment.algorithm", "the step control steps Gauss-Seidel; it needs "
              "algorithm = \"gauss-seidel\" (on the command line: --algorithm gauss-seidel)",
              "algorithm", "step_tolerance")
    if exp.input_interpolation != "none":
        blame("experiment.input_interpolation", "the step control holds the inputs over a "
              "step (a line through t_k-1 needs equal steps); it needs input_interpolation = "
              "\"none\" (on the command line: --input-interpolation none)",
              "input_interpolation", "step_tolerance")


def _smallest_step(exp, lo, blame):
    """The step control may shrink the step to ``lo``: as many steps of it as the span holds
    must stay within the steps a run may take, and t + lo must differ from t (a step below
    the resolution of t never ends the run)."""
    if not (lo > 0 and math.isfinite(exp.stop) and math.isfinite(exp.start)):
        return
    resolution = 2 * math.ulp(max(abs(exp.start), abs(exp.stop)))
    n, limit = (exp.stop - exp.start) / lo, max_steps()
    # a step_min nobody gave is the default, step / 100: say so, and blame what set it going
    what = f"{lo!r} s" if exp.step_min else f"the default step_min, step / 100 = {lo!r} s,"
    if lo <= resolution:
        blame("experiment.step_min", f"{what} is below the resolution of the time near "
              f"{max(abs(exp.start), abs(exp.stop))!r} s ({resolution:.3g} s): t + step_min "
              "would not move", "step_min", "step_tolerance")
    elif not n <= limit:
        blame("experiment.step_min", f"steps of {what} from {exp.start!r} to {exp.stop!r} s "
              f"would be {n:.3g} steps, more than the {limit:.0e} a run may take (give a "
              "larger step_min, --step-min on the command line, or set TMR_MAX_STEPS to allow "
              "more)", "step_min", "step_tolerance")
