"""Scenario graphs: TOML files under ``scenarios/``, parsed into typed records and checked.

A scenario maps one to one onto SSP's System Structure Description (SSD)::

    name = "paper"                       # SSD System name
    description = "..."
    connections = [                      # SSD Connections: startElement.startConnector ->
        "robot.x -> observer.x",         #                  endElement.endConnector
    ]

    [experiment]                         # SSD DefaultExperiment (+ the master's settings)
    start = 0.0                          # s
    stop = 120.0                         # s
    step = 1e-4                          # communication step h, s
    output_interval = 1e-2               # recording interval, a multiple of step, s
    algorithm = "gauss-seidel"           # or "jacobi"
    input_interpolation = "linear"       # or "none": inputs of FMUs that canInterpolateInputs

    [blocks.robot]                       # SSD Component name="robot"
    fmu = "TrackedRobot"                 # source: a block of fmus/ or a path to an .fmu
    parameters = { x0 = 0.0 }            # SSD ParameterBindings

    [record]
    variables = ["robot.x", "robot.y"]   # default: every Real output of every block

Connectors are the FMUs' variables (inputs and outputs), as in SSP.  The order of the
``[blocks.*]`` tables is the tie-break of the stepping order.

:func:`check` checks a scenario against its FMUs and reports *every* problem at once in a
:class:`ScenarioError` (a ``ValueError``), each naming the file, the block and the port.

The package, by what a reader looks for: the records (:mod:`.records`, :mod:`.experiment`,
:mod:`.problems`), the file format (:mod:`.toml_file`, :mod:`.values`; SSP is
:mod:`tmr_cosim.ssp`), the checks against the FMUs (:mod:`.checks`) and the stepping order
(:mod:`.order`).
"""
from __future__ import annotations

from .checks import Checked, check
from .experiment import (ALGORITHMS, BY_API, INTERPOLATIONS, MAX_STEPS, SETTINGS, Experiment,
                         max_steps, setting_problem)
from .problems import COMMAND_LINE, Problem, ScenarioError
from .records import Block, Connection, Override, Scenario, looks_like_path
from .toml_file import STEP_CONTROL_KEYS, name_problem, parse
from .values import load_toml, parse_value, toml_literal

_toml = toml_literal  # the name the sweep files' writer knows

__all__ = ["ALGORITHMS", "BY_API", "COMMAND_LINE", "INTERPOLATIONS", "MAX_STEPS", "SETTINGS",
           "STEP_CONTROL_KEYS", "Block", "Checked", "Connection", "Experiment", "Override",
           "Problem", "Scenario", "ScenarioError", "check", "load_toml", "looks_like_path",
           "max_steps", "name_problem", "parse", "parse_value", "setting_problem",
           "toml_literal"]
