"""What the master reads of an FMU before it runs it (:class:`FMUInterface`): the FMI version,
the Co-Simulation model identifier, the variables by name (causality, type, unit, start value,
direct dependencies) and the capabilities it declares.

Any FMI 2.0 or 3.0 FMU with a Co-Simulation interface, or an FMI 2.0 one with a Model
Exchange interface (the master then integrates it: :mod:`.model_exchange`), and a binary for
this platform is read; anything else is refused by :func:`read` in one line
(:class:`UnsupportedFMU`) that says which FMU and why: FMI 1.0, FMI 3.0 Model Exchange or
Scheduled Execution only, no binary for this machine.
"""
from __future__ import annotations

import platform
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

from .types import UNSUPPORTED, VarType, from_text, var_type

#: the platform folder of each FMI version for this machine's binaries
PLATFORM_FOLDERS = {"2": {("Linux", "x86_64"): "linux64", ("Linux", "i686"): "linux32",
                          ("Darwin", "x86_64"): "darwin64", ("Windows", "AMD64"): "win64"},
                    "3": {("Linux", "x86_64"): "x86_64-linux",
                          ("Linux", "aarch64"): "aarch64-linux",
                          ("Darwin", "x86_64"): "x86_64-darwin",
                          ("Darwin", "arm64"): "aarch64-darwin",
                          ("Windows", "AMD64"): "x86_64-windows"}}
_LIBRARY_SUFFIX = {"Linux": ".so", "Darwin": ".dylib", "Windows": ".dll"}


class UnsupportedFMU(ValueError):
    """An FMU this master cannot run; the message says which and why, in one line."""


@dataclass(frozen=True)
class Variable:
    name: str
    vr: int
    causality: str
    type: str
    unit: str | None
    description: str
    start: object
    #: for outputs: names of the inputs this output depends on directly (feedthrough)
    depends: tuple = ()
    #: for outputs: False where the model description declares no dependencies (FMI 2.0 then
    #: has the output depend on every input: ``depends`` lists them all)
    declared: bool = True
    #: the type record (None: a type no port, parameter or column can have here)
    vtype: VarType | None = None
    #: the declared type's name (an Enumeration's, say), or ""
    declared_type: str = ""
    #: an FMI 3.0 array's dimensions (``()``: a scalar)
    dimensions: tuple = ()
    variability: str = ""

    def usable_problem(self) -> str | None:
        """Why this variable cannot be a port, a parameter or a recorded column, or None."""
        if self.vtype is None:
            return UNSUPPORTED.get(self.type, f"variables of type {self.type} are not "
                                              "supported")
        if self.dimensions:
            return (f"{self.name} is an array ({self.type}[{len(self.dimensions)} "
                    "dimension(s)]); this master connects, sets and records scalars only")
        return None


@dataclass
class FMUInterface:
    """The parts of a model description that wiring and stepping depend on."""

    path: Path
    model_name: str
    guid: str
    description: str
    variables: dict = field(default_factory=dict)
    default_experiment: object = None
    #: the FMI runtime inside (``tmr-fmi2 1.0``, ``pythonfmu-stock 0.7.0``; "" if unknown)
    runtime: str = ""
    #: co-simulation capabilities the model description declares
    can_interpolate_inputs: bool = False
    max_output_derivative_order: int = 0
    can_get_and_set_fmu_state: bool = False
    #: parameter checks the FMU declares (VendorAnnotations, tool "tmr-cosim"): name -> key
    #: of tmr_core.params.CHECKS, and the relations as (name, parameter names)
    checks: dict = field(default_factory=dict)
    relations: tuple = ()
    #: "2.0" or "3.0"
    fmi_version: str = "2.0"
    #: the Co-Simulation modelIdentifier: the library's name (often not the modelName)
    model_identifier: str = ""
    can_handle_variable_step: bool = False
    #: FMI 3.0: the FMU calls the importer's intermediateUpdate during fmi3DoStep, and the
    #: inputs it may ask for there (intermediateUpdate="true"): the ones a master can ramp
    provides_intermediate_update: bool = False
    intermediate_inputs: frozenset = frozenset()
    #: FMI 3.0: the inputs one of this project's blocks follows on lines over a step where its
    #: FMI 2.0 FMU interpolates (the annotation tmr-cosim-interpolation): what
    #: :attr:`interpolated_inputs` says for FMI 3.0
    declared_interpolated: frozenset = frozenset()
    #: the interface the master runs: "cs" (Co-Simulation) or "me" (Model Exchange, the master
    #: integrating it: tmr_cosim.fmu.model_exchange)
    kind: str = "cs"
    #: Model Exchange: the continuous states (their names, in the order of the derivatives),
    #: the event indicators, and whether fmi2CompletedIntegratorStep is needed
    state_names: tuple = ()
    n_event_indicators: int = 0
    needs_completed_integrator_step: bool = False
    #: the interfaces the FMU has ("cs", "me")
    kinds: tuple = ("cs",)

    @property
    def n_states(self) -> int:
        return len(self.state_names)

    @property
    def has_inputs(self) -> bool:
        return any(v.causality == "input" for v in self.variables.values())

    @classmethod
    def read(cls, path) -> "FMUInterface":
        return read(path)

    @property
    def has_tmr_runtime(self) -> bool:
        return self.runtime.startswith(("tmr-fmi2", "tmr-fmi3"))

    @property
    def fmi3(self) -> bool:
        return self.fmi_version.startswith("3")

    @property
    def interpolated_inputs(self) -> frozenset:
        """The inputs the FMU asks to follow on lines over a step: FMI 2.0, every Real input
        where it declares ``canInterpolateInputs``; FMI 3.0, those its annotation names (this
        project's blocks) and those it declares ``intermediateUpdate``.  A run with input
        interpolation refuses an FMI 3.0 FMU that names one it does not ask for
        (scenario.checks)."""
        if self.fmi3:
            return self.declared_interpolated | self.intermediate_inputs
        if not self.can_interpolate_inputs:
            return frozenset()
        return frozenset(n for n, v in self.variables.items()
                         if v.causality == "input" and v.vtype is not None
                         and v.vtype.canonical == "Float64")

    def names(self, causality: str) -> list[str]:
        return [n for n, v in self.variables.items() if v.causality == causality]

    @property
    def feedthrough_inputs(self) -> set:
        """Inputs that at least one output depends on directly."""
        return {d for v in self.variables.values() if v.causality == "output" for d in v.depends}

    @property
    def label(self) -> str:
        """The model's name for messages, with its identifier where the two differ."""
        if self.model_identifier and self.model_identifier != self.model_name:
            return f"{self.model_name} ({self.model_identifier})"
        return self.model_name


def read(path, kind: str | None = None) -> FMUInterface:
    """The interface of the FMU at ``path``; :class:`UnsupportedFMU` for one this master
    cannot run, :class:`~tmr_cosim.build.DamagedFMU` for one of this project's damaged since
    its build.  ``kind``: "cs" or "me" to run that interface (None: Co-Simulation where the
    FMU has it, else Model Exchange)."""
    from fmpy import read_model_description

    from ..build import runtime_of, verify

    path = Path(path)
    verify(path)  # an FMU of this project, damaged since its build, is not loaded
    md = read_model_description(str(path))
    version = str(md.fmiVersion or "")
    kinds = tuple(k for k, i in (("cs", md.coSimulation), ("me", md.modelExchange))
                  if i is not None)
    if kind is None:
        kind = "me" if "cs" not in kinds and "me" in kinds else "cs"
    if kind == "me":
        return _model_exchange(path, md, version, kinds)
    cs = _co_simulation(path, md, version)
    variables = _variables(md, version[:1])
    checks, relations = _declared_checks(path)
    state = getattr(cs, "canGetAndSetFMUstate", None) or getattr(cs, "canGetAndSetFMUState",
                                                                 None)
    return FMUInterface(
        path, md.modelName, md.guid, md.description or "", variables, md.defaultExperiment,
        runtime_of(path), bool(cs.canInterpolateInputs) and version.startswith("2"),
        int(cs.maxOutputDerivativeOrder or 0), bool(state), checks, relations, version,
        cs.modelIdentifier, bool(cs.canHandleVariableCommunicationStepSize),
        bool(getattr(cs, "providesIntermediateUpdate", False)) and version.startswith("3"),
        _intermediate_inputs(path) if getattr(cs, "providesIntermediateUpdate", False) and
        version.startswith("3") else frozenset(),
        _declared_interpolated(path) if version.startswith("3") else frozenset(),
        kinds=kinds)


def _model_exchange(path: Path, md, version: str, kinds) -> FMUInterface:
    """The Model Exchange interface of an FMU (FMI 2.0 or 3.0), its binary present for this
    machine; else the refusal."""
    from ..build import runtime_of

    name = path.name
    me = md.modelExchange
    if me is None:
        raise UnsupportedFMU(f"{name} has no Model Exchange interface (only Co-Simulation): "
                             "run it as Co-Simulation (interface = \"cs\")")
    if not version.startswith(("2", "3")):
        raise UnsupportedFMU(f"{name} is an FMI {version or '(unknown version)'} Model "
                             "Exchange FMU; this master integrates FMI 2.0 and 3.0 Model "
                             "Exchange FMUs")
    _binary(path, version, me.modelIdentifier)
    variables = _variables(md, version[:1])
    states = tuple(d.variable.derivative.name if d.variable.derivative is not None
                   else d.variable.name for d in md.derivatives)
    checks, relations = _declared_checks(path)
    return FMUInterface(
        path, md.modelName, md.guid, md.description or "", variables, md.defaultExperiment,
        runtime_of(path), False, 0, bool(me.canGetAndSetFMUstate), checks, relations,
        version, me.modelIdentifier, True, kind="me", state_names=states,
        n_event_indicators=int(md.numberOfEventIndicators or 0),
        needs_completed_integrator_step=bool(me.needsCompletedIntegratorStep), kinds=kinds)


def _raw_description(path: Path):
    """The model description's XML root, for the attributes and annotations fmpy does not
    read; None where it cannot be read (fmpy's reader has said why by then)."""
    from xml.etree import ElementTree as ET

    try:
        with zipfile.ZipFile(path) as zf:
            return ET.fromstring(zf.read("modelDescription.xml"))
    except (KeyError, OSError, zipfile.BadZipFile, ET.ParseError):
        return None


def _intermediate_inputs(path: Path) -> frozenset:
    """The Float64 inputs an FMI 3.0 FMU declares intermediateUpdate="true" (fmpy does not
    read the attribute)."""
    root = _raw_description(path)
    if root is None:
        return frozenset()
    return frozenset(v.get("name") for v in root.iterfind("ModelVariables/Float64")
                     if v.get("intermediateUpdate") == "true" and v.get("causality") == "input")


def _declared_interpolated(path: Path) -> frozenset:
    """The inputs an FMI 3.0 FMU of this project's follows on lines (its annotation
    ``tmr-cosim-interpolation``, tmr_cosim.fmi3_export); empty for other FMUs."""
    root = _raw_description(path)
    if root is None:
        return frozenset()
    node = root.find("Annotations/Annotation[@type='tmr-cosim-interpolation']/Interpolates")
    return frozenset((node.get("inputs") or "").split()) if node is not None else frozenset()


def _co_simulation(path: Path, md, version: str):
    """The Co-Simulation interface, its binary present for this machine; else the refusal."""
    name = path.name
    if not version.startswith(("2", "3")):
        raise UnsupportedFMU(f"{name} is an FMI {version or '(unknown version)'} FMU; this "
                             "master runs FMI 2.0 and 3.0 Co-Simulation FMUs")
    cs = md.coSimulation
    if cs is None:
        others = [kind for kind, iface in (("Model Exchange", md.modelExchange),
                                           ("Scheduled Execution",
                                            getattr(md, "scheduledExecution", None)))
                  if iface is not None]
        raise UnsupportedFMU(f"{name} has no Co-Simulation interface (only "
                             f"{' and '.join(others) or 'none'}); this master steps "
                             "Co-Simulation FMUs: export it for Co-Simulation")
    _binary(path, version, cs.modelIdentifier)
    return cs


def _binary(path: Path, version: str, identifier: str):
    """Refuse, in one line, an FMU without a binary for this machine."""
    name = path.name
    system = (platform.system(), platform.machine())
    folder = PLATFORM_FOLDERS[version[:1]].get(system)
    library = f"binaries/{folder}/{identifier}{_LIBRARY_SUFFIX.get(system[0], '.so')}"
    with zipfile.ZipFile(path) as zf:
        names = zf.namelist()
    if folder is None or library not in names:
        have = sorted({n.split("/")[1] for n in names
                       if n.startswith("binaries/") and n.count("/") >= 2 and n.split("/")[1]})
        what = (f"binaries for {', '.join(have)} only" if have else
                "no binaries" + (" (source code only: compile it for this platform first)"
                                 if any(n.startswith("sources/") for n in names) else ""))
        raise UnsupportedFMU(f"{name} cannot run on this machine ({system[0]} {system[1]}): it "
                             f"has no {library} ({what})")
    _whole_libraries(path, names, f"binaries/{folder}/")


def _whole_libraries(path: Path, names, folder: str) -> None:
    """Refuse an FMU whose shared library for this machine (or one in its resources) is cut
    short (:mod:`.elf`): loading it would kill this process with SIGBUS."""
    from ..build import DamagedFMU, runtime_of
    from .elf import cut_short

    libraries = [n for n in names if n.endswith(".so") and n.startswith((folder, "resources/"))]
    with zipfile.ZipFile(path) as zf:
        for entry in libraries:
            data = zf.read(entry)
            need = cut_short(data)
            if need is None:
                continue
            short = f"{entry} is cut short ({len(data)} of the {need} bytes its headers give)"
            if runtime_of(path):
                raise DamagedFMU(f"{path} is damaged: {short}; rebuild it (tmr-cosim build)")
            raise UnsupportedFMU(f"{path.name} is damaged: {short}; get the FMU again from the "
                                 "tool that exported it")


def _variables(md, major: str) -> dict:
    deps = {}
    for unknown in md.outputs:
        if unknown.dependencies is None:  # not declared: depends on every input
            deps[unknown.variable.name] = None
        else:
            deps[unknown.variable.name] = tuple(d.name for d in unknown.dependencies)
    inputs = tuple(v.name for v in md.modelVariables if v.causality == "input")
    variables = {}
    for v in md.modelVariables:
        d = deps.get(v.name, ())
        vtype = var_type(v.type, major)
        declared = v.declaredType
        variables[v.name] = Variable(
            v.name, v.valueReference, v.causality, v.type,
            getattr(v, "unit", None) or (declared.unit if declared else None),
            v.description or "", from_text(vtype, v.start) if vtype else v.start,
            inputs if d is None else d, d is not None, vtype,
            declared.name if declared else "", tuple(getattr(v, "dimensions", None) or ()),
            v.variability or "")
    return variables


def _declared_checks(path: Path):
    """The parameter checks in the model description's VendorAnnotations (tool "tmr-cosim"):
    ``({parameter: check key}, ((relation, (parameters...)), ...))``; empty for other FMUs
    and for keys this version does not know."""
    from tmr_core.params import CHECKS, RELATIONS

    root = _raw_description(path)
    if root is None:
        return {}, ()
    node = root.find("VendorAnnotations/Tool[@name='tmr-cosim']/Checks")
    if node is None:  # FMI 3.0
        node = root.find("Annotations/Annotation[@type='tmr-cosim']/Checks")
    if node is None:
        return {}, ()
    checks = {p.get("name"): p.get("check") for p in node.findall("Parameter")
              if p.get("check") in CHECKS}
    relations = tuple((r.get("name"), tuple((r.get("parameters") or "").split()))
                      for r in node.findall("Relation") if r.get("name") in RELATIONS)
    return checks, relations
