"""One FMU instance as the master sees it: fmpy underneath, every failure one typed error.

:class:`FMUInterface` is what the scenario checks need from a model description (variables by
name, causality, type, unit, direct dependencies).  :class:`FMUInstance` wraps an fmpy
``FMU2Slave``: it keeps the FMU's own log messages, turns a failing FMI call into an
:class:`FMUCallError` naming the instance, the FMI function and the simulation time, and offers
array-based ``set``/``get`` with preallocated buffers (one call per block per step).

The stepping loop calls ``fmi2SetReal``, ``fmi2GetReal`` and ``fmi2DoStep`` through cffi
(:meth:`FMUInstance.raw_functions`), on the library fmpy has loaded: a cffi call into a
PythonFMU slave costs 0.45 us less than fmpy's ctypes ``fmi2GetReal`` with pointers and 0.95 us
less for ``fmi2DoStep`` (ctypes converts and checks each argument in Python-level code), about
12 us of the paper loop's 18 calls per step.

FMUs built by this project carry its runtime, tmr-fmi2 (:mod:`tmr_cosim.runtime`); an instance
of one is freed with fmpy's ``freeInstance``, which also unloads the library.  An FMU that carries
PythonFMU's stock binary (the build's fallback, or an FMU built elsewhere with PythonFMU) keeps
its library loaded until the process ends, and :func:`stock_binary_loaded` tells the console
script and the tests to skip the interpreter's teardown: that binary corrupts the heap when
unloaded and sometimes during teardown (see the README's "Known issues").
"""
from __future__ import annotations

import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from cffi import FFI
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

from .build import runtime_of

STATUS = ["ok", "warning", "discard", "error", "fatal", "pending"]

_STOCK_LOADED = []


def address(cdata) -> int:
    """The address of a cffi array or function, for the stepping kernel."""
    return int(_FFI.cast("uintptr_t", cdata))


def stock_binary_loaded() -> bool:
    """True once this process has instantiated an FMU without tmr-fmi2 inside."""
    return bool(_STOCK_LOADED)

#: the FMI 2.0 functions of the stepping loop (fmi2Status is an int enum, fmi2Boolean an int,
#: fmi2ValueReference an unsigned int; fmi2Component is a pointer)
_FFI = FFI()
_FFI.cdef("""
int fmi2SetReal(void *c, const unsigned int vr[], size_t nvr, const double value[]);
int fmi2GetReal(void *c, const unsigned int vr[], size_t nvr, double value[]);
int fmi2DoStep(void *c, double currentCommunicationPoint, double communicationStepSize,
               int noSetFMUStatePriorToCurrentPoint);
int fmi2SetRealInputDerivatives(void *c, const unsigned int vr[], size_t nvr,
                                const int order[], const double value[]);
""")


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


def _typed(fmi_type: str, start):
    """A start value as the Python value of its type (fmpy keeps the XML's text)."""
    if start is None or not isinstance(start, str):
        return start
    try:
        if fmi_type == "Real":
            return float(start)
        if fmi_type in ("Integer", "Enumeration"):
            return int(start)
        if fmi_type == "Boolean":
            return start in ("true", "1")
    except ValueError:
        pass
    return start


def _declared_checks(path: Path):
    """The parameter checks in the model description's VendorAnnotations (tool "tmr-cosim"):
    ``({parameter: check key}, ((relation, (parameters...)), ...))``; empty for other FMUs
    and for keys this version does not know."""
    import zipfile
    from xml.etree import ElementTree as ET

    from tmr_core.params import CHECKS, RELATIONS

    try:
        with zipfile.ZipFile(path) as zf:
            root = ET.fromstring(zf.read("modelDescription.xml"))
    except (KeyError, OSError, zipfile.BadZipFile, ET.ParseError):
        return {}, ()
    node = root.find("VendorAnnotations/Tool[@name='tmr-cosim']/Checks")
    if node is None:
        return {}, ()
    checks = {p.get("name"): p.get("check") for p in node.findall("Parameter")
              if p.get("check") in CHECKS}
    relations = tuple((r.get("name"), tuple((r.get("parameters") or "").split()))
                      for r in node.findall("Relation") if r.get("name") in RELATIONS)
    return checks, relations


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

    @classmethod
    def read(cls, path) -> "FMUInterface":
        from .build import verify

        path = Path(path)
        verify(path)  # an FMU of this project, damaged since its build, is not loaded
        md = read_model_description(str(path))
        variables = {}
        deps = {}
        for unknown in md.outputs:
            if unknown.dependencies is None:  # not declared: depends on every input
                deps[unknown.variable.name] = None
            else:
                deps[unknown.variable.name] = tuple(d.name for d in unknown.dependencies)
        inputs = tuple(v.name for v in md.modelVariables if v.causality == "input")
        for v in md.modelVariables:
            d = deps.get(v.name, ())
            variables[v.name] = Variable(
                v.name, v.valueReference, v.causality, v.type,
                getattr(v, "unit", None) or (v.declaredType.unit if v.declaredType else None),
                v.description or "", _typed(v.type, v.start), inputs if d is None else d,
                d is not None)
        cs = md.coSimulation
        checks, relations = _declared_checks(path)
        return cls(path, md.modelName, md.guid, md.description or "", variables,
                   md.defaultExperiment, runtime_of(path),
                   bool(cs and cs.canInterpolateInputs),
                   int(cs.maxOutputDerivativeOrder or 0) if cs else 0,
                   bool(cs and cs.canGetAndSetFMUstate), checks, relations)

    @property
    def has_tmr_runtime(self) -> bool:
        return self.runtime.startswith("tmr-fmi2")

    def names(self, causality: str) -> list[str]:
        return [n for n, v in self.variables.items() if v.causality == causality]

    @property
    def feedthrough_inputs(self) -> set:
        """Inputs that at least one output depends on directly."""
        return {d for v in self.variables.values() if v.causality == "output" for d in v.depends}


class FMUCallError(RuntimeError):
    """A failing FMI call: names the instance, the function, the time, and the FMU's log."""

    def __init__(self, instance: str, function: str, time: float | None, status, log):
        self.instance, self.function, self.time = instance, function, time
        self.status, self.log = status, list(log)
        when = f" at t = {time:.9g} s" if time is not None else ""
        label = STATUS[status] if isinstance(status, int) and 0 <= status < 6 else status
        text = f"{instance}: {function} failed{when} with status {label}"
        if self.log:
            text += "; the FMU reported:\n  " + "\n  ".join(self.log)
        super().__init__(text)


class FMUInstance:
    """An instantiated co-simulation FMU, named by its scenario instance name."""

    def __init__(self, name: str, interface: FMUInterface, unzip_dir: str, echo_log=False):
        self.name = name
        self.interface = interface
        self.log: list[str] = []
        self.time: float | None = None
        self._echo = echo_log
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(self._on_log)
        self._callbacks.allocateMemory = defaultCallbacks.allocateMemory
        self._callbacks.freeMemory = defaultCallbacks.freeMemory
        self.slave = FMU2Slave(guid=interface.guid, unzipDirectory=unzip_dir,
                               modelIdentifier=interface.model_name, instanceName=name)
        if not interface.has_tmr_runtime:
            _STOCK_LOADED.append(interface.path)
        self._call("fmi2Instantiate", self.slave.instantiate, callbacks=self._callbacks,
                   loggingOn=True)
        self._component = _FFI.cast("void *", self.slave.component)
        self._set_real, self._get_real, self._do_step, self._set_derivs = self.raw_functions()

    # ----------------------------------------------------------------- logging
    def _on_log(self, env, instance, status, category, message):
        # the message is a printf format; this logger has no varargs: FMUs pass finished text,
        # tmr-fmi2 with every '%' doubled
        text = message.decode("utf-8", "replace").replace("%%", "%") if message else ""
        label = STATUS[status] if 0 <= status < 6 else str(status)
        self.log.append(f"[{label}] {text}")
        del self.log[:-50]  # keep the latest messages only
        if self._echo:
            print(f"{self.name} [{label}] {text}")

    def _call(self, function, fn, *args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except FMICallException as exc:
            raise FMUCallError(self.name, function, self.time, exc.status, self.log) from None
        except Exception as exc:  # fmpy raises a bare Exception when instantiation fails
            raise FMUCallError(self.name, function, self.time, str(exc), self.log) from None

    # ------------------------------------------------------------- life cycle
    def setup(self, start: float, stop: float | None = None):
        self.time = start
        self._call("fmi2SetupExperiment", self.slave.setupExperiment, startTime=start,
                   stopTime=stop)

    def set_parameters(self, values: dict):
        for pname, value in values.items():
            var = self.interface.variables[pname]
            if var.type == "Integer":
                self._call("fmi2SetInteger", self.slave.setInteger, [var.vr], [int(value)])
            elif var.type == "Boolean":
                self._call("fmi2SetBoolean", self.slave.setBoolean, [var.vr], [bool(value)])
            else:
                self._call("fmi2SetReal", self.slave.setReal, [var.vr], [float(value)])

    def enter_initialization(self):
        self._call("fmi2EnterInitializationMode", self.slave.enterInitializationMode)

    def exit_initialization(self):
        self._call("fmi2ExitInitializationMode", self.slave.exitInitializationMode)

    def get_state(self):
        """``fmi2GetFMUstate``: a saved state (free it with :meth:`free_state`)."""
        return self._call("fmi2GetFMUstate", self.slave.getFMUState)

    def set_state(self, state):
        """``fmi2SetFMUstate``: back to a state :meth:`get_state` saved."""
        self._call("fmi2SetFMUstate", self.slave.setFMUState, state)

    def free_state(self, state):
        self._call("fmi2FreeFMUstate", self.slave.freeFMUState, state)

    def terminate(self):
        """``fmi2Terminate``; an instance that failed may refuse it (an FMI error status, kept
        in its log), and freeing it is what matters then."""
        try:
            self.slave.terminate()
        except FMICallException as exc:
            self.log.append(f"[{STATUS[exc.status] if 0 <= exc.status < 6 else exc.status}] "
                            "fmi2Terminate refused")

    def free(self):
        """``fmi2FreeInstance``; then the library is unloaded, if it is tmr-fmi2.

        With PythonFMU 0.7.0's stock binary, unloading a library whose slaves ran Python code
        and loading other copies later corrupts the heap at process exit ("corrupted
        double-linked list", seen in about half of the ``tmr-cosim paper`` runs): such a library
        stays mapped until the process ends (a few hundred KB per FMU extraction).
        """
        self._set_real = self._get_real = self._do_step = self._set_derivs = None
        try:
            if self.interface.has_tmr_runtime:
                _FFI.dlclose(self._cffi_lib)  # cffi's reference first, then fmpy's
                self.slave.freeInstance()
            else:
                self.slave.fmi2FreeInstance(self.slave.component)
        except Exception:
            pass

    # ----------------------------------------------------------- array access
    def raw_functions(self):
        """``(fmi2SetReal, fmi2GetReal, fmi2DoStep, fmi2SetRealInputDerivatives)`` for the hot
        path, returning the status.

        The same exported functions fmpy calls, opened with cffi from the library fmpy has
        loaded (``dlopen`` of a loaded library returns it, it is not loaded twice).  They take
        the component as :attr:`component` and the arrays of :class:`RealBuffers`; status codes
        are checked by the callers (``> 1`` is a failure).
        """
        lib = _FFI.dlopen(self.slave.dll._name)
        self._cffi_lib = lib  # keeps the functions' library open as long as this instance
        return lib.fmi2SetReal, lib.fmi2GetReal, lib.fmi2DoStep, lib.fmi2SetRealInputDerivatives

    @property
    def component(self):
        """The ``fmi2Component`` as the :meth:`raw_functions` take it."""
        return self._component

    def real_buffers(self, names) -> "RealBuffers":
        """Preallocated buffers for repeated get/set of the Real variables ``names``."""
        return RealBuffers([self.interface.variables[p].vr for p in names])

    def check(self, function: str, t, status: int):
        """The one status check of the raw calls: above ``fmi2Warning`` is a failure."""
        if status > 1:
            self.failed(function, t, status)

    def get(self, buffers: "RealBuffers"):
        self.check("fmi2GetReal", self.time,
                   self._get_real(self._component, buffers.vrs, buffers.n, buffers.values))
        return buffers.view

    def set(self, buffers: "RealBuffers"):
        self.check("fmi2SetReal", self.time,
                   self._set_real(self._component, buffers.vrs, buffers.n, buffers.values))

    def failed(self, function: str, t: float, status: int):
        """Raise the :class:`FMUCallError` of a failed call made through the raw functions
        (here, in the stepping kernel or in the Python stepping loop)."""
        self.time = t
        raise FMUCallError(self.name, function, t, status, self.log)

    def do_step(self, t: float, h: float):
        self.time = t
        self.check("fmi2DoStep", t, self._do_step(self._component, t, h, 1))


def int_array(values):
    """A cffi ``int[]`` (the orders of ``fmi2SetRealInputDerivatives``)."""
    return _FFI.new("int[]", list(values))


def double_array(n: int):
    """A cffi ``double[n]`` and a memoryview of it, zeroed."""
    arr = _FFI.new("double[]", n)
    return arr, memoryview(_FFI.buffer(arr)).cast("B").cast("d")


class RealBuffers:
    """A value-reference array and a value array of the same length, for the raw functions.

    ``vrs`` and ``values`` are cffi arrays (what the FMU reads and writes); ``view`` is a
    memoryview of ``values``, which is what Python code should index, slice, copy and ``sum``
    (0.3 us to sum seven values, where a ctypes array, which has no iterator, takes 1.9 us).
    """

    __slots__ = ("vrs", "values", "view", "n")

    def __init__(self, vrs):
        self.n = len(vrs)
        self.vrs = _FFI.new("unsigned int[]", list(vrs))
        self.values, self.view = double_array(self.n)


class FMUCache:
    """Extracts each FMU once and reads its interface once per master run."""

    def __init__(self):
        self._dirs: dict[Path, str] = {}
        self._interfaces: dict[Path, FMUInterface] = {}

    def interface(self, path) -> FMUInterface:
        path = Path(path).resolve()
        if path not in self._interfaces:
            self._interfaces[path] = FMUInterface.read(path)
        return self._interfaces[path]

    def unzip_dir(self, path) -> str:
        path = Path(path).resolve()
        if path not in self._dirs:
            self._dirs[path] = extract(str(path), tempfile.mkdtemp(prefix=f"tmr_{path.stem}_"))
        return self._dirs[path]

    def instantiate(self, name: str, path, echo_log=False) -> FMUInstance:
        return FMUInstance(name, self.interface(path), self.unzip_dir(path), echo_log)

    def cleanup(self):
        for d in self._dirs.values():
            shutil.rmtree(d, ignore_errors=True)
        self._dirs.clear()

