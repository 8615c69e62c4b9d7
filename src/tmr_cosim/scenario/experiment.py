"""The experiment settings of a scenario, declared once (:class:`Experiment`): the TOML and
sweep keys, the SSP annotation, the CLI options and the API keywords all come from its fields
(:data:`SETTINGS`)."""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, fields

from .problems import Problem, ScenarioError

ALGORITHMS = ("gauss-seidel", "jacobi")
INTERPOLATIONS = ("linear", "none")
#: the one ODE's solvers ("": no ODE; tmr_cosim.fmu.ode_group.ODE_SOLVERS)
ODE_SOLVERS = ("", "RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA", "cvode")


#: the most communication steps a run may have where $TMR_MAX_STEPS does not say
MAX_STEPS = 10**8


def max_steps() -> int:
    """The most communication steps a run may have: 10^8 (over an hour at 45 us a step);
    $TMR_MAX_STEPS, a whole number from 1 to 10^15 (``1e9`` is one), changes it; anything
    else is refused with a :class:`ScenarioError` that names the variable."""
    given = os.environ.get("TMR_MAX_STEPS")
    if given is None:
        return MAX_STEPS
    try:
        value = float(given)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value == int(value) and 1 <= value <= 1e15):
        raise ScenarioError([Problem("environment", "TMR_MAX_STEPS", f"{given!r} is not a "
                                     "whole number of steps from 1 to 1e15")],
                            "the environment")
    return int(value)


def _setting(default, doc, api, ssp, unit="", choices=(), optional=False):
    """One experiment setting: its default and, in ``metadata``, what every path calls it:
    the TOML and sweep key is the field's name, ``api`` the keyword of :func:`tmr_cosim.simulate`
    (the CLI option is ``--`` + ``api`` with dashes), ``ssp`` the attribute of the SSP
    annotation (``org.tmr-cosim``).  ``optional``: left out of a written scenario at its
    default (a feature that is off)."""
    return field(default=default, metadata=dict(doc=doc, api=api, ssp=ssp, unit=unit,
                                                  choices=tuple(choices), optional=optional))


@dataclass(frozen=True)
class Experiment:
    """The experiment settings, declared once: the TOML keys, the sweep keys, the SSP
    annotation, the CLI options and the API keywords all come from these fields
    (:data:`SETTINGS`).  A record checks its own values on construction (also on
    :func:`dataclasses.replace`), so every path gets the same checks and messages; relations
    between the settings (stop after start, whole multiples) are checked with the FMUs by
    :func:`check`."""

    start: float = _setting(0.0, "start time", "start_time", "startTime", "s")
    stop: float = _setting(120.0, "stop time", "stop_time", "stopTime", "s")
    step: float = _setting(1e-4, "communication step", "step_size", "step", "s")
    output_interval: float = _setting(0.0, "recording interval, a multiple of the step (with "
                                      "step control: any; 0: every step)", "output_interval",
                                      "outputInterval", "s")
    algorithm: str = _setting("gauss-seidel", "coupling algorithm", "algorithm", "algorithm",
                              choices=ALGORITHMS)
    #: "linear": inputs of FMUs that declare canInterpolateInputs follow straight lines over a
    #: step (see tmr_cosim.master.coupling); "none": every input is held
    input_interpolation: str = _setting(
        "linear", "inputs of FMUs that can interpolate them: linear (follow the line through "
        "their sources' values) or none (held over a step)", "input_interpolation",
        "inputInterpolation", choices=INTERPOLATIONS)
    #: step control (tmr_cosim.step_control): 0 is the fixed grid of ``step``
    step_tolerance: float = _setting(
        0.0, "step control: the error allowed per step, in the outputs one step of h and two "
        "of h/2 give (0: fixed steps)", "step_tolerance", "stepTolerance", optional=True)
    step_min: float = _setting(0.0, "step control: the smallest step (0: step / 100)",
                               "step_min", "stepMin", "s", optional=True)
    step_max: float = _setting(0.0, "step control: the largest step (0: 5 step)", "step_max",
                               "stepMax", "s", optional=True)

    #: the Model Exchange blocks as one ODE (tmr_cosim.fmu.ode_group): its solver and settings
    ode_solver: str = _setting(
        "", "Model Exchange blocks (interface = \"me\") as one ODE, integrated by this solver: "
        "scipy's RK45 (ode45), RK23, DOP853, Radau, BDF, LSODA, or cvode (empty: each on the "
        "communication grid with its own solver)", "ode_solver", "odeSolver",
        choices=ODE_SOLVERS, optional=True)
    ode_rtol: float = _setting(1e-3, "the one ODE's relative tolerance", "ode_rtol", "odeRtol",
                               optional=True)
    ode_atol: float = _setting(1e-6, "the one ODE's absolute tolerance", "ode_atol", "odeAtol",
                               optional=True)
    ode_max_step: float = _setting(0.0, "the one ODE's longest solver step (0: no limit)",
                                   "ode_max_step", "odeMaxStep", "s", optional=True)

    def __post_init__(self):
        problems = [(k, m) for k, v in vars(self).items() for m in [setting_problem(k, v)] if m]
        if problems:
            raise ScenarioError([Problem("experiment", key, message)
                                 for key, message in problems])
        for f in SETTINGS:  # numbers as floats, whatever numeric type was given
            if not f.metadata["choices"]:
                object.__setattr__(self, f.name, float(getattr(self, f.name)))

    @classmethod
    def from_values(cls, values: dict, file: str, where: str = "experiment") -> "Experiment":
        """An experiment from TOML/SSP/sweep values; every problem at once, named
        ``where.key`` in ``file``."""
        problems = []
        for key, value in values.items():
            message = setting_problem(key, value)
            if message:
                problems.append(Problem(file, f"{where}.{key}", message))
        if problems:
            raise ScenarioError(problems)
        return cls(**values)

    @property
    def n_steps(self) -> int:
        """Steps on the fixed grid (with step control: of the initial step)."""
        return round((self.stop - self.start) / self.step)

    @property
    def step_control(self) -> bool:
        return self.step_tolerance > 0.0

    @property
    def step_bounds(self) -> tuple[float, float]:
        """``(step_min, step_max)`` of the step control, defaults filled in."""
        return (self.step_min or self.step / 100.0, self.step_max or 5.0 * self.step)

    @property
    def record_every(self) -> int:
        if self.output_interval <= 0:  # 0: every step
            return 1
        return max(1, round(self.output_interval / self.step))


#: the experiment settings, in order (``dataclasses.fields`` of :class:`Experiment`)
SETTINGS = ()


def setting_problem(key: str, value) -> str | None:
    """Why ``value`` cannot be the experiment setting ``key``, or ``None`` if it can."""
    spec = next((f for f in SETTINGS if f.name == key), None)
    if spec is None:
        return f"unknown key (allowed: {', '.join(f.name for f in SETTINGS)})"
    choices = spec.metadata["choices"]
    if choices:
        return None if value in choices else f"{value!r} is not one of {', '.join(choices)}"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        # say what it is: "'1' is a str" where a caller passed stop_time="1"
        return f"{value!r} is a {type(value).__name__}, not a number"
    try:
        number = float(value)
    except OverflowError:
        return f"{str(value)[:20]}... is too large for a double"
    if not math.isfinite(number):
        return f"{value!r} is not a finite number"
    return None


SETTINGS = fields(Experiment)
#: the settings a scenario may leave to its FMUs' DefaultExperiment, and its attribute names
FROM_FMUS = {"start": "startTime", "stop": "stopTime", "step": "stepSize"}
BY_API = {f.metadata["api"]: f.name for f in SETTINGS}

