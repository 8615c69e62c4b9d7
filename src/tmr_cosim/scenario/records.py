"""The records of a scenario: its blocks, connections and experiment (:class:`Scenario`), and
the one place that changes them (:meth:`Scenario.apply`, for every ``--swap``, ``--set``,
experiment option and sweep run).  No FMU is read here: that is :mod:`.checks`."""
from __future__ import annotations

import difflib
from dataclasses import dataclass, field, replace
from pathlib import Path

from .. import locations
from .experiment import SETTINGS, Experiment, setting_problem
from .problems import COMMAND_LINE, Problem, ScenarioError
from .values import parse_value, toml_literal as _toml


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
    #: no_feedthrough of a comparison: it applies to the variants that declare no
    #: dependencies, and is ignored (with a note) for outputs whose dependencies are declared
    no_feedthrough_lenient: bool = False
    #: a table block's CSV file (its columns are its outputs; see tmr_cosim.table); "" for an
    #: FMU
    table: str = ""
    #: a built-in block's FMU: the FMI 2.0 one ("2", fmus/<name>.fmu) or the FMI 3.0 one
    #: ("3", fmus/fmi3/<name>.fmu); "" for a path (its file says which standard it is)
    fmi_version: str = ""
    #: the FMU's interface to run: "cs", "me" (Model Exchange, integrated by the master), or
    #: "" (Co-Simulation where the FMU has it, else Model Exchange)
    interface: str = ""
    #: a Model Exchange block's solver (tmr_cosim.fmu.model_exchange.SolverSettings' keys)
    solver: dict = field(default_factory=dict)

    def fmu_path(self, base: Path, fmu_dir: Path | None = None, names=None) -> Path:
        """Where the FMU (or a table block's CSV file) is: a block name means
        ``fmu_dir/<name>.fmu``, else a path (relative ones from the scenario's folder).
        ``names``: the block names, where the caller has them (else looked up)."""
        if self.table:
            path = Path(self.table).expanduser()
            return path if path.is_absolute() else (base / path)
        if self.fmu in (locations.block_names() if names is None else names):
            folder = Path(fmu_dir or locations.fmu_dir())
            return (folder / "fmi3" if self.fmi_version == "3" else folder) / f"{self.fmu}.fmu"
        path = Path(self.fmu)
        return path if path.is_absolute() else (base / path)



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
    #: the experiment settings the scenario gives (its file, or an override); the others are
    #: the FMUs' DefaultExperiment's where it has them (see tmr_cosim.scenario.checks).
    #: ``None``: every setting is given (a scenario made in code, or resolved)
    given: frozenset | None = field(default=None, compare=False)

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
                near = difflib.get_close_matches(o.block, list(blocks), n=1, cutoff=0.6)
                problems.append(Problem(file, where, f"no block named {o.block!r}" + (
                    f"; did you mean {near[0]!r}?" if near else "") +
                    f" (blocks: {', '.join(blocks)})"))
                continue
            if o.kind == "swap":
                value = str(o.value)
                table = value if value.lower().endswith(".csv") else ""
                builtin = value in locations.block_names()
                blocks[o.block] = replace(blocks[o.block], fmu="" if table else value,
                                          table=table,
                                          parameters={} if table else blocks[o.block].parameters,
                                          fmi_version=blocks[o.block].fmi_version if builtin
                                          else "")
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
        given = self.given if self.given is None else self.given | set(experiment)
        return replace(self, blocks=tuple(blocks[b.name] for b in self.blocks),
                       experiment=replace(self.experiment, **experiment),
                       description=description, origins=origins, given=given)

    def with_fmi_version(self, version, origin=None) -> "Scenario":
        """A copy whose built-in blocks without a ``fmi_version`` of their own run the FMUs
        of FMI ``version`` (2 or 3: ``run --fmi-version``); None: unchanged.  ``origin``: where
        the version was said (default: the command line's ``--fmi-version``)."""
        if version is None:
            return self
        origin = origin or (COMMAND_LINE, f"--fmi-version {version}")
        if str(version) not in ("2", "3") or isinstance(version, bool):
            raise ScenarioError([Problem(*origin, "must be 2 or 3")])
        version = str(version)
        names = locations.block_names()
        blocks = tuple(replace(b, fmi_version=version) if b.fmu in names and not b.fmi_version
                       else b for b in self.blocks)
        origins = dict(self.origins)
        for old, new in zip(self.blocks, blocks):
            if old is not new:
                origins[(new.name, "fmi_version")] = origin
        return replace(self, blocks=blocks, origins=origins)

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
            if fmu not in locations.block_names() and looks_like_path(fmu):
                fmu = str(Path(fmu).expanduser().absolute())  # from where it was typed
            overrides.append(Override("swap", inst, None, fmu, (COMMAND_LINE, f"--swap {item}")))
        for item in set_:
            target, sep, text = item.partition("=")
            inst, _, pname = target.partition(".")
            if not sep or not pname:  # an empty VALUE is a String's empty string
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
            if b.table:
                lines += ["", f"[blocks.{b.name}]", f"table = {_toml(b.table)}"]
                continue
            lines += ["", f"[blocks.{b.name}]", f"fmu = {_toml(b.fmu)}"]
            if b.parameters:
                items = ", ".join(f"{k} = {_toml(v)}" for k, v in b.parameters.items())
                lines.append(f"parameters = {{ {items} }}")
            if b.no_feedthrough:
                lines.append(f"no_feedthrough = [{', '.join(map(_toml, b.no_feedthrough))}]")
            if b.fmi_version == "3":
                lines.append("fmi_version = 3")
            if b.interface:
                lines.append(f"interface = {_toml(b.interface)}")
            if b.solver:
                items = ", ".join(f"{k} = {_toml(v)}" for k, v in b.solver.items())
                lines.append(f"solver = {{ {items} }}")
        if self.record is not None:
            lines += ["", "[record]", "variables = ["]
            lines += [f"    {_toml(v)}," for v in self.record]
            lines.append("]")
        return "\n".join(lines) + "\n"


def looks_like_path(fmu: str) -> bool:
    """A block's ``fmu`` that names a file (has a folder part or ends in .fmu), not a block."""
    return "/" in fmu or fmu.lower().endswith((".fmu", ".csv")) or fmu.startswith("~")
