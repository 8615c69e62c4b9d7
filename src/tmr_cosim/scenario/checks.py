"""A scenario checked against its FMUs (:func:`check`): every problem at once, each naming the
file (or the command line, or the sweep file), the block and the port.  One function per check:
the experiment (:func:`~.experiment_checks.check_experiment`), each block's FMU and parameters,
the connections, the unconnected inputs, the recorded variables, the step control; then the
stepping order (:mod:`.order`)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

from tmr_core.params import check_value, relation_problems

from .. import locations
from .experiment import FROM_FMUS
from .experiment_checks import check_experiment
from .order import stepping_order, without_feedthrough
from .names import unknown_blocks
from .problems import Problem, ScenarioError
from ..built import DamagedFMU
from ..fmu.interface import UnsupportedFMU
from .me_checks import check_ode_members, solver_table_problem
from ..fmu.types import value_problem
from ..table import TableError, typed_for
from .records import Connection, Scenario, looks_like_path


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
    c = _Checker(scenario, cache)
    c.blocks(cache, fmu_dir)
    scenario = c.scenario = c.experiment_from_fmus()
    check_experiment(scenario.experiment, c.err, scenario.origins)
    for b in scenario.blocks:
        if b.name in c.interfaces:
            c.max_step(b, c.interfaces[b.name])
    c.connections()
    c.interpolation()
    c.unconnected()
    record = c.record()
    c.step_control()
    check_ode_members(c)
    order = []
    if not c.errors():
        order = _order(c, scenario, cache)
    if c.errors():
        raise ScenarioError(c.problems)
    return Checked(scenario, c.interfaces, c.paths, order, record,
                   [p for p in c.problems if p.warning], c.notes)


def _order(c, scenario, cache) -> list:
    """The stepping order, once per structure for a cache (a sweep's runs that differ in
    parameters only share theirs): keyed by the blocks, their FMUs and feedthrough
    settings, the connections fed and the algorithm; an order that reported a problem is
    not kept."""
    fed = list(c.fed.values())
    memo = getattr(cache, "orders", None)
    key = (tuple((b.name, str(c.paths.get(b.name)), b.no_feedthrough, b.no_feedthrough_lenient)
                 for b in scenario.blocks), tuple(fed), scenario.experiment.algorithm)
    if memo is not None and key in memo:
        return list(memo[key])
    before = len(c.problems)
    order = stepping_order(scenario, c.interfaces, fed, c.err)
    if memo is not None and len(c.problems) == before:
        memo[key] = list(order)
    return order


def _folder_of(file) -> Path:
    """The folder relative paths in the scenario ``file`` start from (the current folder for
    a scenario made in code)."""
    return Path(file).resolve().parent if Path(file).exists() else Path.cwd()


class _Checker:
    """The state the checks share: the problems found, the FMUs' interfaces, the inputs fed."""

    def __init__(self, scenario: Scenario, cache):
        self.scenario = scenario
        self.file = scenario.file
        self.base = cache.folder_of(self.file)  # a sweep's runs share their file's
        self.names = locations.block_names()  # once a check, not once a block
        self.origins = scenario.origins
        self.problems: list[Problem] = []
        self.interfaces, self.paths, self.seen = {}, {}, set()
        self.fed: dict[tuple, Connection] = {}
        self.notes: list = []

    def err(self, where, message, warning=False, origin=None):
        if origin:  # a value from the command line or a sweep: blame it, not the file
            self.problems.append(Problem(origin[0], f"{origin[1]} ({where})", message, warning))
        else:
            self.problems.append(Problem(self.file, where, message, warning))

    def errors(self) -> list:
        return [p for p in self.problems if not p.warning]

    # ------------------------------------------------------------- blocks
    def blocks(self, cache, fmu_dir):
        for b in self.scenario.blocks:
            if b.name in self.seen:
                self.err(b.name, "block defined twice")
            self.seen.add(b.name)
            path = self._fmu_path(b, fmu_dir)
            if path is None:
                continue
            swapped = self.origins.get((b.name,))
            try:
                iface = cache.interface(path, b.interface or None) if not b.table else \
                    cache.interface(path)
            except (UnsupportedFMU, TableError, DamagedFMU) as exc:  # one line says why
                self.err(b.name, str(exc), origin=swapped)
                continue
            except Exception as exc:  # fmpy raises many kinds on a broken FMU
                self.err(b.name, f"cannot read the FMU {path}: {exc}", origin=swapped)
                continue
            if b.fmi_version and not iface.fmi_version.startswith(b.fmi_version):
                self.err(b.name, f"fmi_version = {b.fmi_version}, but {path} is an FMI "
                         f"{iface.fmi_version} FMU" + (
                             "; rebuild it (tmr-cosim build --fmi-version "
                             f"{b.fmi_version} {b.fmu})" if iface.has_tmr_runtime else ""),
                         origin=self.origins.get((b.name, "fmi_version")) or swapped)
                continue
            problem = solver_table_problem(self.scenario, b, iface, path)
            if problem:
                self.err(f"{b.name}.solver", problem)
            if b.no_feedthrough:
                iface, problem, note = without_feedthrough(iface, b.no_feedthrough,
                                                           b.no_feedthrough_lenient)
                if problem:
                    self.err(f"{b.name}.no_feedthrough", problem,
                             origin=self.origins.get((b.name, "no_feedthrough")))
                if note:
                    self.notes.append(f"{b.name}: {note}")
            self.interfaces[b.name], self.paths[b.name] = iface, path
            if self._parameters(b, iface):
                self._relations(b, iface)

    def _fmu_path(self, b, fmu_dir) -> Path | None:
        """The block's FMU file, or None (the problem reported)."""
        swapped = self.origins.get((b.name,))
        path = b.fmu_path(self.base, fmu_dir, self.names)
        if b.table:
            try:
                if path.is_file():
                    return path
                problem = "no such file" if not path.exists() else "not a regular file"
            except OSError as exc:
                problem = exc.strerror or str(exc)
            self.err(b.name, f"table = {b.table!r}: {problem} ({path})", origin=swapped)
            return None
        try:
            exists = path.is_file()
        except OSError as exc:  # a name too long, a path through a file
            self.err(b.name, f"fmu = {b.fmu[:60]!r}{'...' if len(b.fmu) > 60 else ''}: not a "
                     f"usable path ({exc.strerror})", origin=swapped)
            return None
        if exists:
            return path
        names = self.names
        if b.fmu not in names and not looks_like_path(b.fmu):
            import difflib

            close = difflib.get_close_matches(b.fmu, names, n=1, cutoff=0.6) or \
                [n for n in names if n.lower() == b.fmu.lower()]
            self.err(b.name, f"unknown block {b.fmu!r}" + (f": did you mean {close[0]}?"
                                                            if close else "")
                     + f" (the blocks: {', '.join(names)}; or give a path to an .fmu file)",
                     origin=swapped)
            return None
        if b.fmu not in names:
            self.err(b.name, f"unknown FMU {b.fmu!r}: not one of the blocks "
                     f"({', '.join(names)}) and no file {path}", origin=swapped)
            return None
        self.err(b.name, f"FMU {b.fmu} is not built ({path} missing): run 'tmr-cosim build'")
        return None

    def max_step(self, b, iface):
        """A block's RK4 sub-step bound against the communication step."""
        exp = self.scenario.experiment
        max_step = iface.variables.get("max_step")
        step_ok = math.isfinite(exp.step) and exp.step > 0
        if max_step is None or max_step.causality != "parameter" or not step_ok:
            return
        value = b.parameters.get("max_step", max_step.start)
        if isinstance(value, (int, float)) and value > 0:
            from tmr_core.mathfn import MAX_SUBSTEPS

            need = exp.step / value
            if not need <= MAX_SUBSTEPS:
                self.err(f"{b.name}.max_step", f"max_step = {value!r} s makes each step of "
                         f"{exp.step!r} s {need:.3g} RK4 sub-steps, more than the "
                         f"{MAX_SUBSTEPS} one step may take: use a larger max_step",
                         origin=self.origins.get((b.name, "max_step")))

    def _parameters(self, b, iface) -> bool:
        """Each parameter value against its variable, its type and its declared range; True
        when every value is of its type (the relations between them are then checked)."""
        typed_ok = True
        for pname, value in b.parameters.items():
            var = iface.variables.get(pname)
            origin = self.origins.get((b.name, pname))
            where = f"{b.name}.{pname}"
            if var is None:
                problem = (f"{iface.model_name} has no parameter {pname!r} (parameters: "
                           f"{', '.join(iface.names('parameter'))})")
            elif var.causality not in ("parameter", "input"):
                problem = (f"{pname!r} is an {var.causality} of {iface.model_name}, not a "
                           "parameter")
            elif var.usable_problem():
                problem = var.usable_problem()
            else:
                problem = value_problem(var.vtype, value)
                if problem:
                    problem = f"parameter value {_short(value)} {problem}"
                elif pname in iface.checks:
                    problem = check_value(pname, value, iface.checks[pname])
                    if problem:
                        problem += f" (the range {iface.model_name} declares)"
            if problem:
                self.err(where, problem, origin=origin)
                typed_ok = False
        return typed_ok

    def _relations(self, b, iface):
        for relation, pnames in iface.relations:
            values = {p: b.parameters.get(p, iface.variables[p].start)
                      for p in pnames if p in iface.variables}
            if len(values) != len(pnames):
                continue
            origin = next((self.origins[(b.name, p)] for p in pnames
                           if (b.name, p) in self.origins), None)
            for problem in relation_problems(relation, values):
                self.err(b.name, problem, origin=origin)

    def experiment_from_fmus(self) -> Scenario:
        """The scenario with the experiment settings it leaves out (start, stop, step) taken
        from its FMUs' DefaultExperiment where those that declare one agree (a note says so);
        where they disagree, or none declares stop or step, a problem names the key.  Without
        either, start is 0."""
        sc = self.scenario
        if sc.given is None:
            return sc
        values = {}
        for key, attribute in FROM_FMUS.items():
            if key in sc.given:
                continue
            declared = self._declared(attribute)
            found = sorted(set(declared.values()))
            where = f"experiment.{key}"
            if len(found) == 1:
                values[key] = found[0]
                self.notes.append(f"{where} = {found[0]!r} s: not in the scenario; the "
                                  f"DefaultExperiment of {', '.join(declared)}")
            elif found:
                self.err(where, "not in the scenario, and the FMUs' DefaultExperiment "
                         f"disagree ({', '.join(f'{n} {v!r}' for n, v in declared.items())}): "
                         f"give {key} = ...")
            elif key != "start":
                self.err(where, f"not in the scenario, and no FMU declares a DefaultExperiment "
                         f"{attribute}: give {key} = ... (s)")
        if not values:
            return sc
        try:
            experiment = replace(sc.experiment, **values)
        except ScenarioError as exc:
            self.problems.extend(exc.problems)
            return sc
        return replace(sc, experiment=experiment, given=sc.given | set(values))

    def _declared(self, attribute) -> dict:
        """``{block: value}`` of one DefaultExperiment attribute, for the FMUs that declare
        it."""
        declared = {}
        for name, iface in self.interfaces.items():
            text = getattr(iface.default_experiment, attribute, None)
            try:
                value = float(text) if text not in (None, "") else None
            except (TypeError, ValueError):
                value = None
            if value is not None and math.isfinite(value):
                declared[name] = value
        return declared

    # -------------------------------------------------------- connections
    def connections(self):
        missing, unknown = {}, {}  # block -> [(connection, port, role)]; -> [connection text]
        unitless: dict[str, int] = {}  # block -> connections with a unit on one side only
        for c in self.scenario.connections:
            if not self._ends_exist(c, missing, unknown):
                continue
            ok = self._connection(c, unitless)
            key = (c.dst, c.dst_port)
            if key in self.fed:
                self.err(f"{c.dst}.{c.dst_port}", f"input fed twice: by {self.fed[key].src}."
                         f"{self.fed[key].src_port} and by {c.src}.{c.src_port}")
            elif ok:
                self.fed[key] = c
        for inst, message in unknown_blocks(unknown, self.seen, self.scenario.connections):
            self.err(inst, message)
        self._missing_ports(missing)
        self.notes += [f"{k} connection{'s' if k > 1 else ''} of "
                       f"{self.interfaces[b].model_name} (block {b}) "
                       f"{'have' if k > 1 else 'has'} a unit on one side only: not compared"
                       for b, k in unitless.items()]

    def interpolation(self):
        """With input interpolation, every input a block asks to follow on a line gets one:
        an FMI 3.0 FMU of this project's whose FMI 2.0 twin interpolates an input but which
        does not ask for it by intermediate update would hold it over each step, silently,
        beside ramped ones (a build from before the check of tmr_cosim.fmi3_export): refused,
        by name."""
        if self.scenario.experiment.input_interpolation != "linear":
            return
        held = {}
        for c in self.fed.values():
            iface = self.interfaces[c.dst]
            src = self.interfaces[c.src].variables.get(c.src_port)
            if iface.fmi3 and c.dst_port in iface.interpolated_inputs and \
                    c.dst_port not in iface.intermediate_inputs and src is not None and \
                    src.vtype is not None and src.vtype.canonical == "Float64":
                held.setdefault(c.dst, []).append(c.dst_port)
        for name, ports in held.items():
            them, they = ("them", "they") if len(ports) > 1 else ("it", "it")
            self.err(name, f"{self.interfaces[name].label} follows {', '.join(ports)} on "
                     f"lines under FMI 2.0, but this FMI 3.0 FMU does not ask for {them} by "
                     f"intermediate update: {they} would be held over each step while the "
                     "other blocks' inputs are interpolated; rebuild it (tmr-cosim build "
                     "--fmi-version 3)")

    def _ends_exist(self, c, missing, unknown) -> bool:
        ok = True
        for inst, port, role in ((c.src, c.src_port, "source"), (c.dst, c.dst_port, "target")):
            if inst not in self.interfaces:
                if inst not in self.seen:  # one problem per block (names.unknown_block)
                    unknown.setdefault(inst, []).append(str(c))
                ok = False
            elif port not in self.interfaces[inst].variables:
                missing.setdefault(inst, []).append(
                    (c, port, "output" if role == "source" else "input"))
                ok = False
        return ok

    def _connection(self, c, unitless) -> bool:
        """Causality, type and unit of one connection whose ends exist."""
        src_iface = self.interfaces[c.src]
        dv = self.interfaces[c.dst].variables[c.dst_port]
        if src_iface.fmi_version == "table" and dv.causality == "input":
            problem = typed_for(src_iface, c.src_port, dv)
            if problem:
                self.err(f"{c.dst}.{c.dst_port}", f"connection {c}: {problem}")
                return False
        sv = src_iface.variables[c.src_port]
        ok = True
        if sv.causality != "output":
            self.err(f"{c.src}.{c.src_port}", f"connection {c}: causality mismatch, the start "
                     f"{c.src}.{c.src_port} is an {sv.causality}, not an output")
            ok = False
        if dv.causality != "input":
            self.err(f"{c.dst}.{c.dst_port}", f"connection {c}: causality mismatch, "
                     f"{c.dst}.{c.dst_port} is an {dv.causality}"
                     + (" (output wired to output)" if dv.causality == "output" else "")
                     + ", not an input")
            ok = False
        unusable = [(f"{b}.{p}", v) for b, p, v in ((c.src, c.src_port, sv),
                                                  (c.dst, c.dst_port, dv)) if v.usable_problem()]
        for where, v in unusable:
            self.err(where, f"connection {c}: {v.usable_problem()}")
            ok = False
        if not unusable and not _same_type(sv, dv):
            self.err(f"{c.dst}.{c.dst_port}", f"connection {c}: type mismatch, {sv.type} -> "
                     f"{dv.type}" + _mismatch_note(sv, dv))
            ok = False
        if ok and sv.unit and dv.unit and sv.unit != dv.unit:
            self.err(f"{c.dst}.{c.dst_port}", f"connection {c}: unit mismatch, {sv.unit} -> "
                     f"{dv.unit}", warning=True)
        elif ok and bool(sv.unit) != bool(dv.unit):  # not a mismatch: one side says nothing
            side = c.dst if sv.unit else c.src
            unitless[side] = unitless.get(side, 0) + 1
        return ok

    def _missing_ports(self, missing):
        for inst, items in missing.items():
            iface = self.interfaces[inst]
            origin = self.origins.get((inst,))
            if len(items) == 1:
                c, port, kind = items[0]
                self.err(f"{inst}.{port}", f"connection {c}: {iface.model_name} has no port "
                         f"{port!r} ({kind}s: {', '.join(iface.names(kind))})", origin=origin)
                continue
            wanted = {kind: sorted({p for _, p, k in items if k == kind})
                      for kind in ("input", "output")}
            what = "; ".join(f"{kind}s {', '.join(ps)}" for kind, ps in wanted.items() if ps)
            self.err(inst, f"{iface.model_name} lacks {len(items)} ports the scenario's "
                     f"connections use ({what}); it has inputs "
                     f"{', '.join(iface.names('input')) or 'none'} and outputs "
                     f"{', '.join(iface.names('output')) or 'none'}", origin=origin)

    def unconnected(self):
        """Inputs no connection feeds keep their start values (a warning) or the value the
        scenario gives them (``parameters``, ``--set``); a fed input cannot also be given one."""
        for name, iface in self.interfaces.items():
            given = self.scenario.block(name).parameters
            for port in iface.names("input"):
                if (name, port) in self.fed and port in given:
                    self.err(f"{name}.{port}", f"{port} is an input fed by the connection "
                             f"{self.fed[(name, port)]}: it cannot also be given a value",
                             origin=self.origins.get((name, port)))
                elif port in given:
                    continue
                elif (name, port) not in self.fed:
                    start = iface.variables[port].start
                    self.err(f"{name}.{port}", f"input not connected; it keeps its start value "
                             f"({start if start is not None else 0})", warning=True)

    # ------------------------------------------------ records, step control
    def record(self) -> list:
        interfaces = self.interfaces
        if self.scenario.record is None:  # every output a column can hold
            return self._every_output()
        record = []
        for item in self.scenario.record:
            inst, _, port = str(item).partition(".")
            if inst not in interfaces:
                if inst not in self.seen:
                    self.err(f"record.{item}", f"no block named {inst!r}")
            elif port not in interfaces[inst].variables:
                self.err(f"record.{item}", f"{interfaces[inst].model_name} has no variable "
                         f"{port!r}")
            elif interfaces[inst].variables[port].usable_problem():
                self.err(f"record.{item}", interfaces[inst].variables[port].usable_problem())
            else:
                record.append(item)
        return record

    def _every_output(self) -> list:
        """Every output a column can hold; a block whose outputs are all arrays is refused
        (there would be nothing of it to record), one with some arrays has a note."""
        record = []
        for name, iface in self.interfaces.items():
            outputs = iface.names("output")
            arrays = [p for p in outputs if iface.variables[p].dimensions]
            record += [f"{name}.{p}" for p in outputs
                       if not iface.variables[p].usable_problem()]
            if arrays and len(arrays) == len(outputs):
                self.err(name, f"its outputs are arrays ({', '.join(arrays)}): this master "
                         "records scalars only")
            elif arrays:
                self.notes.append(f"{name}: {', '.join(arrays)} not recorded (arrays: this "
                                  "master records scalars only)")
        return record

    def step_control(self):
        if not self.scenario.experiment.step_control:
            return
        for name, iface in self.interfaces.items():  # a rejected step goes back to states
            if iface.fmi_version == "table":
                continue
            if not iface.can_get_and_set_fmu_state:
                self.err(name, f"{iface.model_name} cannot save and restore its state "
                         "(canGetAndSetFMUstate), which the step control needs")
            if not iface.can_handle_variable_step:
                self.err(name, f"{iface.model_name} does not declare "
                         "canHandleVariableCommunicationStepSize: the step control changes "
                         "the step")


# ------------------------------------------------------------ experiment
def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _same_type(a, b) -> bool:
    """Whether a connection may join variables ``a`` and ``b``: the same kind of value (FMI 2.0
    Real is FMI 3.0 Float64, Integer is Int32), and an Enumeration's declared type on both."""
    if a.vtype.canonical != b.vtype.canonical:
        return False
    return a.vtype.canonical != "Enumeration" or a.declared_type == b.declared_type


def _mismatch_note(a, b) -> str:
    if a.vtype.canonical == b.vtype.canonical:  # two Enumerations of other declared types
        return f" (enumeration {a.declared_type} -> {b.declared_type})"
    return ""
