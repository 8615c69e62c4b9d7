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

:func:`load` reads and checks a scenario and reports *every* problem at once in a
:class:`ScenarioError` (a ``ValueError``), each naming the file, the block and the port.
"""
from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

from tmr_core.params import check_value, relation_problems

from . import locations

ALGORITHMS = ("gauss-seidel", "jacobi")
#: the "file" of a problem caused by --set or --swap
COMMAND_LINE = "command line"
#: the most communication steps a run may have: 10^8 (over an hour at 45 us a step);
#: $TMR_MAX_STEPS raises it
def max_steps() -> int:
    import os

    try:
        return max(1, int(float(os.environ.get("TMR_MAX_STEPS", "1e8"))))
    except ValueError:
        return 10**8


MAX_STEPS = max_steps()
INTERPOLATIONS = ("linear", "none")
_CONNECTION = re.compile(r"^\s*([A-Za-z_]\w*)\.([A-Za-z_][\w.]*)\s*->\s*([A-Za-z_]\w*)\."
                         r"([A-Za-z_][\w.]*)\s*$")


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a scenario; ``where`` is ``block``, ``block.port`` or a section."""

    file: str
    where: str
    message: str
    warning: bool = False

    def __str__(self):
        kind = "warning" if self.warning else "error"
        return f"{self.file}: {self.where}: {kind}: {self.message}"


class ScenarioError(ValueError):
    """A scenario that cannot run; ``problems`` lists every error found (and the warnings)."""

    #: the most problems the message lists (all are in ``problems``)
    SHOWN = 25

    def __init__(self, problems, what: str = "the scenario"):
        self.problems = list(problems)
        errors = [p for p in self.problems if not p.warning]
        head = f"{len(errors)} problem{'s' if len(errors) != 1 else ''} in {what}"
        # the errors only: warnings about what follows from them (an input left unconnected
        # because its source failed) would bury them
        shown = errors or self.problems
        lines = [str(p) for p in shown[:self.SHOWN]]
        if len(shown) > self.SHOWN:
            lines.append(f"... and {len(shown) - self.SHOWN} more")
        super().__init__(head + ":\n  " + "\n  ".join(lines))


@dataclass(frozen=True)
class Connection:
    src: str
    src_port: str
    dst: str
    dst_port: str

    def __str__(self):
        return f"{self.src}.{self.src_port} -> {self.dst}.{self.dst_port}"


@dataclass(frozen=True)
class Override:
    """One change of a scenario: ``kind`` "swap" (``block``'s FMU becomes ``value``), "set"
    (``block``'s parameter ``name`` becomes ``value``) or "experiment" (setting ``name``);
    ``origin`` is ``(file, where)`` for messages: ``("command line", "--set robot.m=-1")``, or
    a sweep file and its key."""

    kind: str
    block: str | None
    name: str | None
    value: object
    origin: tuple


@dataclass(frozen=True)
class Block:
    name: str
    fmu: str
    parameters: dict = field(default_factory=dict)
    #: outputs of the FMU that depend on none of its inputs directly, for an FMU that declares
    #: no output dependencies (FMI 2.0 then has every output depend on every input); "*": all
    no_feedthrough: tuple = ()

    def fmu_path(self, base: Path, fmu_dir: Path | None = None) -> Path:
        """Where the FMU is: a block name means ``fmu_dir/<name>.fmu``, else a path."""
        if self.fmu in locations.block_names():
            return Path(fmu_dir or locations.fmu_dir()) / f"{self.fmu}.fmu"
        path = Path(self.fmu)
        return path if path.is_absolute() else (base / path)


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
    output_interval: float = _setting(1e-2, "recording interval, a multiple of the step",
                                      "output_interval", "outputInterval", "s")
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
        return f"{value!r} is not a finite number"
    try:
        number = float(value)
    except OverflowError:
        return f"{str(value)[:20]}... is too large for a double"
    if not math.isfinite(number):
        return f"{value!r} is not a finite number"
    return None


SETTINGS = fields(Experiment)
BY_API = {f.metadata["api"]: f.name for f in SETTINGS}


@dataclass(frozen=True)
class Scenario:
    """A parsed scenario: the records only, no runtime state (that is the master's)."""

    name: str
    file: str
    blocks: tuple
    connections: tuple
    experiment: Experiment
    record: tuple | None = None
    description: str = ""
    #: where overridden values came from, as (file, where): {(block,): ("command line",
    #: "--swap ..."), (block, param): ...}, so that the checks blame the command line (or the
    #: sweep file), not the scenario file
    origins: dict = field(default_factory=dict, compare=False)

    def block(self, name) -> Block:
        for b in self.blocks:
            if b.name == name:
                return b
        raise KeyError(name)

    # ----------------------------------------------------------- overrides
    def apply(self, overrides, note: str = "") -> "Scenario":
        """A copy with the :class:`Override` items applied (the one place that changes a
        scenario: the CLI's and the API's ``swap``/``set``/experiment options and every run
        of a sweep come here).  Every problem at once in a :class:`ScenarioError`, blamed on
        each override's origin; the origins are kept, so that the checks with the FMUs blame
        them too.  ``note`` is appended to the description (the resolved scenario says what
        it runs)."""
        problems = []
        blocks = {b.name: b for b in self.blocks}
        origins = dict(self.origins)
        experiment = {}
        for o in overrides:
            file, where = o.origin
            if o.kind == "experiment":
                message = setting_problem(o.name, o.value)
                if message:
                    problems.append(Problem(file, where, message))
                else:
                    experiment[o.name] = o.value
                    origins[("experiment", o.name)] = o.origin
                continue
            if o.block not in blocks:
                problems.append(Problem(file, where, f"no block named {o.block!r} (blocks: "
                                        f"{', '.join(blocks)})"))
                continue
            if o.kind == "swap":
                blocks[o.block] = replace(blocks[o.block], fmu=str(o.value))
                origins[(o.block,)] = o.origin
            elif o.kind == "no_feedthrough":
                blocks[o.block] = replace(blocks[o.block], no_feedthrough=tuple(o.value))
                origins[(o.block, "no_feedthrough")] = o.origin
            else:
                params = dict(blocks[o.block].parameters)
                params[o.name] = o.value
                blocks[o.block] = replace(blocks[o.block], parameters=params)
                origins[(o.block, o.name)] = o.origin
        if problems:
            raise ScenarioError(problems)
        description = self.description
        if note:
            description = (description + " " if description else "") + note
        return replace(self, blocks=tuple(blocks[b.name] for b in self.blocks),
                       experiment=replace(self.experiment, **experiment),
                       description=description, origins=origins)

    def with_overrides(self, swap=(), set_=(), stop=None, step=None, algorithm=None,
                       output_interval=None, input_interpolation=None,
                       start=None, no_feedthrough=(), **settings) -> "Scenario":
        """A copy with ``--swap INSTANCE=FMU``, ``--set INSTANCE.PARAM=VALUE`` (strings, as
        typed) and experiment changes (``None``: unchanged; ``settings``: the others, by
        their TOML names) applied, blamed on the command line; see :meth:`apply`."""
        unknown = set(settings) - {f.name for f in SETTINGS}
        if unknown:
            raise TypeError(f"unknown experiment settings {', '.join(sorted(unknown))}")
        overrides, problems = [], []
        for item in swap:
            inst, _, fmu = item.partition("=")
            if not fmu:
                problems.append(Problem(COMMAND_LINE, f"--swap {item}", "expected INSTANCE=FMU"))
                continue
            if fmu not in locations.block_names() and _looks_like_path(fmu):
                fmu = str(Path(fmu).expanduser().absolute())  # from where it was typed
            overrides.append(Override("swap", inst, None, fmu, (COMMAND_LINE, f"--swap {item}")))
        for item in set_:
            target, _, text = item.partition("=")
            inst, _, pname = target.partition(".")
            if not text or not pname:
                problems.append(Problem(COMMAND_LINE, f"--set {item}",
                                        "expected INSTANCE.PARAM=VALUE"))
                continue
            overrides.append(Override("set", inst, pname, parse_value(text),
                                      (COMMAND_LINE, f"--set {item}")))
        for item in no_feedthrough:
            inst, _, outputs = item.partition("=")
            names = [o for o in outputs.split(",") if o]
            if not names:
                problems.append(Problem(COMMAND_LINE, f"--no-feedthrough {item}",
                                        "expected INSTANCE=OUTPUT,OUTPUT,... (or INSTANCE=*)"))
                continue
            overrides.append(Override("no_feedthrough", inst, None, names,
                                      (COMMAND_LINE, f"--no-feedthrough {item}")))
        given = dict(settings, start=start, stop=stop, step=step, algorithm=algorithm,
                     output_interval=output_interval, input_interpolation=input_interpolation)
        for spec in SETTINGS:
            value = given.get(spec.name)
            if value is not None:
                option = "--" + spec.metadata["api"].replace("_", "-")
                overrides.append(Override("experiment", None, spec.name, value,
                                          (COMMAND_LINE, f"{option} {value}")))
        if problems:
            raise ScenarioError(problems)
        return self.apply(overrides, f"[run with --swap {' '.join(swap)}]" if swap else "")

    # ------------------------------------------------------------ writing
    def to_toml(self) -> str:
        """The scenario as TOML (round-trips through :func:`parse`)."""
        lines = [f"name = {_toml(self.name)}"]
        if self.description:
            lines.append(f"description = {_toml(self.description)}")
        lines.append("connections = [")
        lines += [f"    {_toml(str(c))}," for c in self.connections]
        lines += ["]", "", "[experiment]"]
        e = self.experiment
        for spec in SETTINGS:
            value = getattr(e, spec.name)
            if not (spec.metadata["optional"] and value == spec.default):
                lines.append(f"{spec.name} = {_toml(value)}")
        for b in self.blocks:
            lines += ["", f"[blocks.{b.name}]", f"fmu = {_toml(b.fmu)}"]
            if b.parameters:
                items = ", ".join(f"{k} = {_toml(v)}" for k, v in b.parameters.items())
                lines.append(f"parameters = {{ {items} }}")
            if b.no_feedthrough:
                lines.append(f"no_feedthrough = [{', '.join(map(_toml, b.no_feedthrough))}]")
        if self.record is not None:
            lines += ["", "[record]", "variables = ["]
            lines += [f"    {_toml(v)}," for v in self.record]
            lines.append("]")
        return "\n".join(lines) + "\n"


def _toml(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)
    text = str(value).replace("\\", "\\\\").replace('"', '\\"')
    return f'"{text}"'


def parse_value(text: str):
    """A ``--set`` value: TOML's literal syntax (``1``, ``2.5``, ``true``, ``"text"``)."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text  # reported as a wrong type by the checks


# ---------------------------------------------------------------- parsing
#: ``[experiment] step_control = {tolerance = .., min_step = .., max_step = ..}``: the keys of
#: the table and the settings they stand for
STEP_CONTROL_KEYS = {"tolerance": "step_tolerance", "min_step": "step_min",
                     "max_step": "step_max"}


def _step_control_table(exp_data: dict, err) -> dict:
    """``exp_data`` with a ``step_control`` table spelled out as the flat settings
    (``step_tolerance``, ``step_min``, ``step_max``); a problem for every unknown key of the
    table and for a setting given both ways."""
    table = exp_data.get("step_control")
    if table is None:
        return exp_data
    out = {k: v for k, v in exp_data.items() if k != "step_control"}
    if not isinstance(table, dict):
        err("experiment.step_control", "must be a table like {tolerance = 1e-3, "
            "min_step = 1e-6, max_step = 5e-4}")
        return out
    for key, value in table.items():
        flat = STEP_CONTROL_KEYS.get(key)
        if flat is None:
            err(f"experiment.step_control.{key}",
                f"unknown key (allowed: {', '.join(STEP_CONTROL_KEYS)})")
        elif flat in exp_data:
            err(f"experiment.step_control.{key}", f"given twice: also as experiment.{flat}")
        else:
            out[flat] = value
    return out


_TOP_KEYS = {"name", "description", "connections", "experiment", "blocks", "record"}


def load_toml(text: str, file: str, what: str = "the scenario") -> dict:
    """TOML to a dict; every failure a :class:`ScenarioError` naming the file (also tables
    nested past Python's recursion limit and integers of thousands of digits)."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError([Problem(file, "TOML", str(exc))], what) from None
    except RecursionError:
        raise ScenarioError([Problem(file, "TOML", "tables or arrays nested too deeply")],
                            what) from None
    except ValueError as exc:  # e.g. an integer of more than 4300 digits
        message = str(exc)
        if "integer string conversion" in message:
            message = ("an integer of more digits than can be read (Python reads up to 4300); "
                       "no parameter needs one")
        raise ScenarioError([Problem(file, "TOML", message)], what) from None


def parse(text: str, file: str = "<scenario>") -> Scenario:
    """Parse scenario TOML into records, checking structure only (not the FMUs)."""
    problems = []

    def err(where, message):
        problems.append(Problem(file, where, message))

    data = load_toml(text, file)

    for key in data:
        if key not in _TOP_KEYS:
            err(key, f"unknown key {key!r} (allowed: {', '.join(sorted(_TOP_KEYS))})")

    exp_data = data.get("experiment", {})
    experiment = Experiment()
    if not isinstance(exp_data, dict):
        err("experiment", "must be a table")
    else:
        exp_data = _step_control_table(exp_data, err)
        try:
            experiment = Experiment.from_values(exp_data, file)
        except ScenarioError as exc:
            problems.extend(exc.problems)

    blocks = []
    blocks_data = data.get("blocks", {})
    if not isinstance(blocks_data, dict) or not blocks_data:
        err("blocks", "no blocks: add [blocks.NAME] tables with an fmu = ... key")
        blocks_data = {}
    for name, spec in blocks_data.items():
        if not isinstance(spec, dict):
            err(name, "a block must be a table with fmu = ... and parameters = {...}")
            continue
        for key in spec:
            if key not in ("fmu", "parameters", "no_feedthrough"):
                err(name, f"unknown key {key!r} (allowed: fmu, parameters, no_feedthrough)")
        fmu = spec.get("fmu")
        if not isinstance(fmu, str) or not fmu:
            err(name, "missing fmu = \"<block name or path to .fmu>\"")
            fmu = ""
        params = spec.get("parameters", {})
        if not isinstance(params, dict):
            err(f"{name}.parameters", "must be a table of NAME = value")
            params = {}
        nof = spec.get("no_feedthrough", [])
        if not isinstance(nof, list) or not all(isinstance(o, str) and o for o in nof):
            err(f"{name}.no_feedthrough", "must be a list of output names (or [\"*\"]: all "
                "outputs), e.g. no_feedthrough = [\"v_hat\", \"omega_hat\"]")
            nof = []
        blocks.append(Block(name, fmu, dict(params), tuple(nof)))

    connections = []
    conn_data = data.get("connections", [])
    if not isinstance(conn_data, list):
        err("connections", "must be a list of \"a.port -> b.port\" strings")
        conn_data = []
    for i, item in enumerate(conn_data):
        m = _CONNECTION.match(item) if isinstance(item, str) else None
        if not m:
            err(f"connections[{i}]", f"{item!r} is not of the form \"a.port -> b.port\"")
            continue
        connections.append(Connection(*m.groups()))

    record = None
    if "record" in data:
        rec = data["record"]
        if not isinstance(rec, dict) or not isinstance(rec.get("variables", []), list):
            err("record", "must be a table with variables = [\"block.port\", ...]")
        else:
            record = tuple(rec.get("variables", []))

    name = data.get("name", Path(file).stem)
    problem = name_problem(name)
    if problem:
        err("name", problem)
    if problems:
        raise ScenarioError(problems)
    return Scenario(str(name), file, tuple(blocks),
                    tuple(connections), experiment, record, str(data.get("description", "")))


_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.+-]{0,99}$")


def name_problem(name) -> str | None:
    """Why ``name`` cannot be a scenario's name (it is the default output folder's), or None."""
    if not isinstance(name, str):
        return f"{name!r} is not a string"
    if not _NAME.match(name) or name in (".", ".."):
        return (f"{name!r} is not a folder name: use letters, digits and _ . + - (at most 100, "
                "not starting with . or -); it names the default output folder out/<name>")
    return None


# --------------------------------------------------------------- checking
@dataclass
class Checked:
    """A scenario with its FMUs' interfaces and the derived stepping plan."""

    scenario: Scenario
    interfaces: dict        # block name -> FMUInterface
    paths: dict             # block name -> FMU path
    order: list             # block names in Gauss-Seidel order
    record: list            # "block.port" names to record
    warnings: list
    #: things worth saying once (``validate`` prints them), not warnings
    notes: list = field(default_factory=list)


def check(scenario: Scenario, cache, fmu_dir: Path | None = None) -> Checked:
    """Check the scenario against its FMUs; raise :class:`ScenarioError` with every problem."""
    file = scenario.file
    base = Path(file).resolve().parent if Path(file).exists() else Path.cwd()
    problems: list[Problem] = []

    def err(where, message, warning=False, origin=None):
        if origin:  # a value from the command line or a sweep: blame it, not the file
            problems.append(Problem(origin[0], f"{origin[1]} ({where})", message, warning))
        else:
            problems.append(Problem(file, where, message, warning))

    origins = scenario.origins

    exp = scenario.experiment
    step_ok = math.isfinite(exp.step) and exp.step > 0
    if not step_ok:
        err("experiment.step", f"{exp.step!r} must be a positive number of seconds")
    span_ok = math.isfinite(exp.stop) and math.isfinite(exp.start) and exp.stop > exp.start
    if not span_ok:
        err("experiment.stop", f"stop = {exp.stop!r} must be after start = {exp.start!r}")
    n = (exp.stop - exp.start) / exp.step if step_ok and span_ok else None
    limit = max_steps()
    if n is not None and not (math.isfinite(n) and n <= limit):
        err("experiment.step", f"{exp.step!r} s from {exp.start!r} to {exp.stop!r} s is "
            f"{n:.3g} steps, more than the {limit:.0e} a run may take (set TMR_MAX_STEPS to "
            "allow more)", origin=origins.get(("experiment", "step")))
        n = None
    if not (math.isfinite(exp.output_interval) and exp.output_interval > 0):
        err("experiment.output_interval", f"{exp.output_interval!r} must be positive")
    elif step_ok and exp.output_interval >= exp.step:
        ratio = exp.output_interval / exp.step
        if not math.isfinite(ratio) or ratio > MAX_STEPS:
            err("experiment.output_interval", f"{exp.output_interval!r} s is more than "
                f"{MAX_STEPS:.0e} steps of {exp.step!r} s")
        elif abs(ratio - round(ratio)) > 1e-6 * ratio:
            err("experiment.output_interval", f"{exp.output_interval!r} s is not a whole "
                f"multiple of the step {exp.step!r} s")
    elif step_ok:
        err("experiment.output_interval", f"{exp.output_interval!r} s is shorter than the step "
            f"{exp.step!r} s")
    # within a millionth of one step (not of the whole span: 100.00009 s is not 10^6 steps
    # of 0.1 ms), so that the run ends at its stop time
    if n is not None and abs(n - round(n)) > 1e-6 and not exp.step_control:
        err("experiment.stop", f"stop - start = {exp.stop - exp.start!r} s is not a whole "
            f"number of steps of {exp.step!r} s")
    for key in ("step_tolerance", "step_min", "step_max"):
        if getattr(exp, key) < 0:
            err(f"experiment.{key}", f"{getattr(exp, key)!r} must not be negative")
    if exp.step_control and step_ok:
        lo, hi = exp.step_bounds
        if not 0 < lo <= exp.step <= hi:
            err("experiment.step", f"the step control needs step_min <= step <= step_max "
                f"(here {lo!r} <= {exp.step!r} <= {hi!r})")
        if exp.algorithm != "gauss-seidel":
            err("experiment.algorithm", "the step control steps Gauss-Seidel; it needs "
                "algorithm = \"gauss-seidel\"")
        if exp.input_interpolation != "none":
            err("experiment.input_interpolation", "the step control holds the inputs over a "
                "step (a line through t_k-1 needs equal steps); it needs "
                "input_interpolation = \"none\"")

    interfaces, paths = {}, {}
    seen = set()
    for b in scenario.blocks:
        if b.name in seen:
            err(b.name, "block defined twice")
        seen.add(b.name)
        swapped = origins.get((b.name,))
        path = b.fmu_path(base, fmu_dir)
        try:
            exists = path.is_file()
        except OSError as exc:  # a name too long, a path through a file
            err(b.name, f"fmu = {b.fmu[:60]!r}{'...' if len(b.fmu) > 60 else ''}: not a "
                f"usable path ({exc.strerror})", origin=swapped)
            continue
        if b.fmu not in locations.block_names() and not exists and \
                not _looks_like_path(b.fmu):
            import difflib

            names = locations.block_names()
            close = difflib.get_close_matches(b.fmu, names, n=1, cutoff=0.6) or \
                [n for n in names if n.lower() == b.fmu.lower()]
            err(b.name, f"unknown block {b.fmu!r}" + (f": did you mean {close[0]}?" if close
                                                       else "") + f" (the blocks: "
                f"{', '.join(names)}; or give a path to an .fmu file)", origin=swapped)
            continue
        if b.fmu not in locations.block_names() and not exists:
            err(b.name, f"unknown FMU {b.fmu!r}: not one of the blocks "
                f"({', '.join(locations.block_names())}) "
                f"and no file {path}", origin=swapped)
            continue
        if not exists:
            err(b.name, f"FMU {b.fmu} is not built ({path} missing): run 'tmr-cosim build'")
            continue
        try:
            iface = cache.interface(path)
        except Exception as exc:  # fmpy raises many kinds on a broken FMU
            err(b.name, f"cannot read the FMU {path}: {exc}", origin=swapped)
            continue
        if b.no_feedthrough:
            iface, problem = _without_feedthrough(iface, b.no_feedthrough)
            if problem:
                err(f"{b.name}.no_feedthrough", problem,
                    origin=origins.get((b.name, "no_feedthrough")))
        interfaces[b.name], paths[b.name] = iface, path
        max_step = iface.variables.get("max_step")
        if max_step is not None and max_step.causality == "parameter" and step_ok:
            value = b.parameters.get("max_step", max_step.start)
            if isinstance(value, (int, float)) and value > 0:
                from tmr_core.mathfn import MAX_SUBSTEPS

                need = exp.step / value
                if not need <= MAX_SUBSTEPS:
                    err(f"{b.name}.max_step", f"max_step = {value!r} s makes each step of "
                        f"{exp.step!r} s {need:.3g} RK4 sub-steps, more than the "
                        f"{MAX_SUBSTEPS} one step may take: use a larger max_step",
                        origin=origins.get((b.name, "max_step")))
        typed_ok = True
        for pname, value in b.parameters.items():
            var = iface.variables.get(pname)
            origin = origins.get((b.name, pname))
            if var is None:
                err(f"{b.name}.{pname}", f"{iface.model_name} has no parameter {pname!r} "
                    f"(parameters: {', '.join(iface.names('parameter'))})", origin=origin)
                typed_ok = False
            elif var.causality != "parameter":
                err(f"{b.name}.{pname}", f"{pname!r} is an {var.causality} of "
                    f"{iface.model_name}, not a parameter", origin=origin)
                typed_ok = False
            else:
                problem = _type_problem(var.type, value)
                if problem:
                    err(f"{b.name}.{pname}", f"parameter value {_short(value)} {problem}",
                        origin=origin)
                    typed_ok = False
                elif pname in iface.checks:
                    problem = check_value(pname, value, iface.checks[pname])
                    if problem:
                        err(f"{b.name}.{pname}", problem + f" (the range {iface.model_name} "
                            "declares)", origin=origin)
                        typed_ok = False
        if typed_ok:
            for relation, pnames in iface.relations:
                values = {p: b.parameters.get(p, iface.variables[p].start)
                          for p in pnames if p in iface.variables}
                if len(values) != len(pnames):
                    continue
                origin = next((origins[(b.name, p)] for p in pnames
                               if (b.name, p) in origins), None)
                for problem in relation_problems(relation, values):
                    err(b.name, problem, origin=origin)

    fed: dict[tuple, Connection] = {}
    missing: dict[str, list] = {}  # block -> [(connection, port, "output" or "input")]
    unitless: dict[str, int] = {}  # block -> connections with a unit on one side only
    for c in scenario.connections:
        ok = True
        for inst, port, role in ((c.src, c.src_port, "source"), (c.dst, c.dst_port, "target")):
            if inst not in interfaces:
                if inst not in seen:
                    err(f"{inst}.{port}", f"connection {c}: no block named {inst!r}")
                ok = False
            elif port not in interfaces[inst].variables:
                missing.setdefault(inst, []).append(
                    (c, port, "output" if role == "source" else "input"))
                ok = False
        if not ok:
            continue
        sv = interfaces[c.src].variables[c.src_port]
        dv = interfaces[c.dst].variables[c.dst_port]
        if sv.causality != "output":
            err(f"{c.src}.{c.src_port}", f"connection {c}: causality mismatch, the start "
                f"{c.src}.{c.src_port} is an {sv.causality}, not an output")
            ok = False
        if dv.causality != "input":
            err(f"{c.dst}.{c.dst_port}", f"connection {c}: causality mismatch, "
                f"{c.dst}.{c.dst_port} is an {dv.causality}"
                + (" (output wired to output)" if dv.causality == "output" else "")
                + ", not an input")
            ok = False
        if sv.type != dv.type:
            err(f"{c.dst}.{c.dst_port}", f"connection {c}: type mismatch, {sv.type} -> {dv.type}")
            ok = False
        elif sv.type != "Real" and ok:
            err(f"{c.dst}.{c.dst_port}", f"connection {c}: only Real connections are supported")
            ok = False
        if ok and sv.unit and dv.unit and sv.unit != dv.unit:
            err(f"{c.dst}.{c.dst_port}", f"connection {c}: unit mismatch, {sv.unit} -> "
                f"{dv.unit}", warning=True)
        elif ok and bool(sv.unit) != bool(dv.unit):  # not a mismatch: one side says nothing
            side = c.dst if sv.unit else c.src
            unitless[side] = unitless.get(side, 0) + 1
        key = (c.dst, c.dst_port)
        if key in fed:
            err(f"{c.dst}.{c.dst_port}", f"input fed twice: by {fed[key].src}."
                f"{fed[key].src_port} and by {c.src}.{c.src_port}")
        elif ok:
            fed[key] = c

    for inst, items in missing.items():
        iface = interfaces[inst]
        if len(items) == 1:
            c, port, kind = items[0]
            err(f"{inst}.{port}", f"connection {c}: {iface.model_name} has no port {port!r} "
                f"({kind}s: {', '.join(iface.names(kind))})", origin=origins.get((inst,)))
            continue
        wanted = {kind: sorted({p for _, p, k in items if k == kind})
                  for kind in ("input", "output")}
        what = "; ".join(f"{kind}s {', '.join(ps)}" for kind, ps in wanted.items() if ps)
        err(inst, f"{iface.model_name} lacks {len(items)} ports the scenario's connections use "
            f"({what}); it has inputs {', '.join(iface.names('input')) or 'none'} and outputs "
            f"{', '.join(iface.names('output')) or 'none'}", origin=origins.get((inst,)))

    notes = [f"{n} connection{'s' if k > 1 else ''} of {interfaces[b].model_name} (block {b}) "
             f"{'have' if k > 1 else 'has'} a unit on one side only: not compared"
             for b, k in unitless.items() for n in [k]]

    for name, iface in interfaces.items():
        for port in iface.names("input"):
            if (name, port) not in fed:
                start = iface.variables[port].start
                err(f"{name}.{port}", f"input not connected; it keeps its start value "
                    f"({start if start is not None else 0})", warning=True)

    record = []
    if scenario.record is None:
        record = [f"{n}.{p}" for n, i in interfaces.items() for p in i.names("output")
                  if i.variables[p].type == "Real"]
    else:
        for item in scenario.record:
            inst, _, port = str(item).partition(".")
            if inst not in interfaces:
                if inst not in seen:
                    err(f"record.{item}", f"no block named {inst!r}")
            elif port not in interfaces[inst].variables:
                err(f"record.{item}", f"{interfaces[inst].model_name} has no variable {port!r}")
            elif interfaces[inst].variables[port].type != "Real":
                err(f"record.{item}", "only Real variables can be recorded")
            else:
                record.append(item)

    if exp.step_control:  # a rejected step goes back to saved FMU states
        for name, iface in interfaces.items():
            if not iface.can_get_and_set_fmu_state:
                err(name, f"{iface.model_name} cannot save and restore its state "
                    "(canGetAndSetFMUstate), which the step control needs")
    order = []
    if not [p for p in problems if not p.warning]:
        order = _order(scenario, interfaces, list(fed.values()), err)

    errors = [p for p in problems if not p.warning]
    if errors:
        raise ScenarioError(problems)
    return Checked(scenario, interfaces, paths, order, record,
                   [p for p in problems if p.warning], notes)


def _without_feedthrough(iface, outputs):
    """``iface`` with ``outputs`` (``"*"``: all) depending on no input, where the FMU declares
    no dependencies for them; ``(iface, problem or None)``."""
    names = iface.names("output")
    chosen = names if "*" in outputs else list(outputs)
    unknown = [o for o in chosen if o not in names]
    if unknown:
        return iface, (f"{iface.model_name} has no output {', '.join(map(repr, unknown))} "
                       f"(outputs: {', '.join(names)})")
    variables = dict(iface.variables)
    for o in chosen:
        var = variables[o]
        if var.declared and var.depends:
            return iface, (f"{iface.model_name} declares that {o} depends on "
                           f"{', '.join(var.depends)}: no_feedthrough cannot undo what an FMU "
                           "declares")
        variables[o] = replace(var, depends=(), declared=True)
    return replace(iface, variables=variables), None


def _looks_like_path(fmu: str) -> bool:
    """A block's ``fmu`` that names a file (has a folder part or ends in .fmu), not a block."""
    return "/" in fmu or fmu.lower().endswith(".fmu") or fmu.startswith("~")


def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _type_problem(fmi_type: str, value) -> str | None:
    if fmi_type == "Real":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return "is not a number (Real parameter)"
        try:
            float(value)
        except OverflowError:
            return "is too large for a double (Real parameter)"
    elif fmi_type == "Integer":
        if isinstance(value, bool) or not isinstance(value, int):
            return "is not an integer (Integer parameter)"
        if not -2**31 <= value < 2**31:
            return "is out of the range of a 32-bit Integer parameter"
    elif fmi_type == "Boolean":
        if not isinstance(value, bool):
            return "is not true or false (Boolean parameter)"
    elif fmi_type == "String" and not isinstance(value, str):
        return "is not a string (String parameter)"
    return None


def _order(scenario, interfaces, connections, err) -> list:
    """Gauss-Seidel order: a topological order of the direct-feedthrough graph, ties broken
    by the order of the blocks in the file.  Reports algebraic loops with the cycle spelled out;
    a loop that exists only because an FMU declares no output dependencies names that FMU and
    the ways out.  Under Jacobi every input reads the previous step's outputs, so a loop is no
    obstacle: the order (the blocks' initialization order) is then the file's, where the graph
    has one.
    """
    names = [b.name for b in scenario.blocks if b.name in interfaces]
    jacobi = scenario.experiment.algorithm == "jacobi"
    # port-level graph: source output -> target input -> target outputs depending on it
    feeds = {}
    for c in connections:
        feeds.setdefault((c.src, c.src_port), []).append((c.dst, c.dst_port))
    affected = {}  # (block, input) -> outputs depending on it directly
    for name in names:
        for port, var in interfaces[name].variables.items():
            if var.causality == "output":
                for d in var.depends:
                    affected.setdefault((name, d), []).append((name, port))

    def successors(node):
        block, port = node
        var = interfaces[block].variables[port]
        if var.causality == "output":
            return feeds.get(node, [])
        return affected.get(node, [])

    cycle = _find_cycle([(n, p) for n in names for p in interfaces[n].variables
                         if interfaces[n].variables[p].causality in ("input", "output")],
                        successors)
    if cycle and jacobi:
        return names
    if cycle:
        text = " -> ".join(f"{b}.{p}" for b, p in cycle)
        assumed = sorted({b for b, p in cycle if interfaces[b].variables[p].causality ==
                          "output" and not interfaces[b].variables[p].declared})
        if assumed:
            who = ", ".join(f"{interfaces[b].model_name} (block {b})" for b in assumed)
            outs = {b: [p for bb, p in cycle if bb == b and
                        interfaces[b].variables[p].causality == "output"] for b in assumed}
            example = assumed[0]
            err(example, f"algebraic loop only because {who} declares no output dependencies "
                "(FMI 2.0 then has every output depend on every input): " + text + "; run with "
                f"--algorithm jacobi, or say which outputs do not depend on its inputs "
                f"directly: in the scenario, [blocks.{example}] no_feedthrough = "
                f"[{', '.join(repr(o).replace(chr(39), chr(34)) for o in outs[example])}] (or "
                f"[\"*\"]), or on the command line, --no-feedthrough "
                f"{example}={','.join(outs[example])}",
                origin=scenario.origins.get((example,)))
        else:
            err(cycle[0][0], f"algebraic loop (every step of it is direct feedthrough): {text}")
        return []

    # block-level: a must step before b if a output feeds a direct-feedthrough input of b
    before = {n: set() for n in names}
    via = {}
    for c in connections:
        if affected.get((c.dst, c.dst_port)) and c.src != c.dst:
            before[c.dst].add(c.src)
            via.setdefault((c.src, c.dst), c)
    order, done = [], set()
    while len(order) < len(names):
        ready = [n for n in names if n not in done and before[n] <= done]
        if not ready:
            if jacobi:
                return names
            rest = [n for n in names if n not in done]
            cyc = _find_cycle(rest, lambda n: [m for m in rest if n in before[m]])
            text = " -> ".join(f"{a} ({via[(a, b)]})" for a, b in zip(cyc, cyc[1:]))
            err(cyc[0], "no Gauss-Seidel order exists: these blocks feed each other's "
                f"direct-feedthrough inputs: {text}")
            return []
        order.append(ready[0])
        done.add(ready[0])
    return order


def _find_cycle(nodes, successors):
    """A cycle (first node repeated at the end) in the graph, or ``None``; iterative DFS."""
    color = {n: 0 for n in nodes}
    for root in nodes:
        if color[root]:
            continue
        stack = [(root, iter(successors(root)))]
        path = [root]
        color[root] = 1
        while stack:
            node, it = stack[-1]
            nxt = next(it, None)
            if nxt is None:
                stack.pop()
                path.pop()
                color[node] = 2
            elif color.get(nxt, 2) == 1:
                return path[path.index(nxt):] + [nxt]
            elif color.get(nxt) == 0:
                color[nxt] = 1
                path.append(nxt)
                stack.append((nxt, iter(successors(nxt))))
    return None
