"""One FMU instance as the master sees it (:class:`FMUInstance`), FMI 2.0 or 3.0
(:class:`FMU3Instance`), fmpy underneath, every failure one typed error.

An instance keeps the FMU's own log messages, turns a failing FMI call into an
:class:`FMUCallError` naming the instance, the FMI function and the simulation time, and offers
array-based ``set``/``get`` of Float64 values with preallocated buffers (one call per block per
step) and typed ``set_values``/``get_values`` for the other types.

The stepping loop calls the Float64 setter and getter and the step function through cffi
(:meth:`FMUInstance.raw_functions`), on the library fmpy has loaded: a cffi call into a
PythonFMU slave costs 0.45 us less than fmpy's ctypes ``fmi2GetReal`` with pointers and 0.95 us
less for ``fmi2DoStep`` (ctypes converts and checks each argument in Python-level code).

FMUs built by this project carry its runtime, tmr-fmi2 (:mod:`tmr_cosim.runtime`); an instance
of one is freed with fmpy's ``freeInstance``, which also unloads the library, as is every FMU
built elsewhere that is not PythonFMU's.  An FMU that carries PythonFMU's stock binary (the
build's fallback, or an FMU built elsewhere with PythonFMU) keeps its library loaded until the
process ends, and :func:`stock_binary_loaded` tells the console script and the tests to skip the
interpreter's teardown: that binary corrupts the heap when unloaded and sometimes during
teardown (see the README's "Known issues").
"""
from __future__ import annotations

import ctypes

from cffi import FFI
from fmpy.fmi1 import FMICallException

from .interface import FMUInterface
from .types import coerce

STATUS = ["ok", "warning", "discard", "error", "fatal", "pending"]

_STOCK_LOADED = []


def address(cdata) -> int:
    """The address of a cffi array or function, for the stepping kernel."""
    return int(_FFI.cast("uintptr_t", cdata))


def stock_binary_loaded() -> bool:
    """True once this process has instantiated an FMU with PythonFMU's stock binary inside."""
    return bool(_STOCK_LOADED)


#: the FMI functions of the stepping loop (fmi2Status and fmi3Status are int enums,
#: fmi2Boolean an int, fmi3Boolean a C bool, value references unsigned ints; instances are
#: pointers)
_FFI = FFI()

#: the C types of the exported functions the hot path calls (as the plan's table holds them)
FUNCTION_TYPES = {
    "fmi2SetReal": "int(*)(void *, unsigned int *, size_t, double *)",
    "fmi2GetReal": "int(*)(void *, unsigned int *, size_t, double *)",
    "fmi2DoStep": "int(*)(void *, double, double, int)",
    "fmi2SetRealInputDerivatives": "int(*)(void *, unsigned int *, size_t, int *, double *)",
    "fmi3SetFloat64": "int(*)(void *, unsigned int *, size_t, double *, size_t)",
    "fmi3GetFloat64": "int(*)(void *, unsigned int *, size_t, double *, size_t)",
    "fmi3DoStep": "int(*)(void *, double, double, _Bool, _Bool *, _Bool *, _Bool *, double *)",
    # the one ODE's right-hand side (tmr_cosim.fmu.ode_group)
    "fmi2SetTime": "int(*)(void *, double)",
    "fmi2SetContinuousStates": "int(*)(void *, double *, size_t)",
    "fmi2GetDerivatives": "int(*)(void *, double *, size_t)",
    "fmi2GetEventIndicators": "int(*)(void *, double *, size_t)",
    "fmi3SetTime": "int(*)(void *, double)",
    "fmi3SetContinuousStates": "int(*)(void *, double *, size_t)",
    "fmi3GetContinuousStateDerivatives": "int(*)(void *, double *, size_t)",
    "fmi3GetEventIndicators": "int(*)(void *, double *, size_t)",
}


def exported(dll, names) -> list:
    """The functions ``names`` of the library fmpy loaded (``dll``, a ctypes library), as cffi
    function pointers to the same code (None where one is not exported).  A cast of each
    address: no second ``dlopen``, which cffi would keep in its FFI object for ever (a leak
    of about 50 kB a run in a long sweep); the library stays loaded as long as fmpy's."""
    out = []
    for name in names:
        try:
            address = ctypes.cast(getattr(dll, name), ctypes.c_void_p).value
        except AttributeError:
            out.append(None)
            continue
        out.append(_FFI.cast(FUNCTION_TYPES[name], address))
    return out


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
    """An instantiated FMI 2.0 co-simulation FMU, named by its scenario instance name."""

    #: the FMI function names, for messages (FMU3Instance has its own)
    F = {"set": "fmi2SetReal", "get": "fmi2GetReal", "step": "fmi2DoStep",
         "instantiate": "fmi2Instantiate"}

    def __init__(self, name: str, interface: FMUInterface, unzip_dir: str, echo_log=False,
                 asked=(), callback: int | None = None):
        self.name = name
        self.interface = interface
        #: FMI 3.0: the inputs this run answers by intermediate update, and the address of
        #: the C function that answers (tmr_cosim.plan.intermediate_update_address)
        self.asked, self._callback = tuple(asked), callback
        self.log: list[str] = []
        self.time: float | None = None
        #: which math core the FMU runs, and which path steps it (its C kernel or Python),
        #: where it says (this project's blocks do), else None
        self.core = self.step_path = None
        self._echo = echo_log
        self.slave = self._slave(unzip_dir)
        if interface.runtime.startswith("pythonfmu-stock") or \
                not interface.runtime and _has_pythonfmu_binary(unzip_dir, interface):
            _STOCK_LOADED.append(interface.path)
        self._instantiate()
        self._component = _FFI.cast("void *", self.slave.component)
        self._set_real, self._get_real, self._do_step, self._set_derivs = self.raw_functions()

    def _slave(self, unzip_dir):
        from fmpy.fmi2 import FMU2Slave

        iface = self.interface
        return FMU2Slave(guid=iface.guid, unzipDirectory=unzip_dir,
                         modelIdentifier=iface.model_identifier, instanceName=self.name)

    def _instantiate(self):
        from fmpy.fmi2 import defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(self._on_log2)
        self._callbacks.allocateMemory = defaultCallbacks.allocateMemory
        self._callbacks.freeMemory = defaultCallbacks.freeMemory
        self._call("fmi2Instantiate", self.slave.instantiate, callbacks=self._callbacks,
                   loggingOn=True)

    # ----------------------------------------------------------------- logging
    def _on_log2(self, env, instance, status, category, message):
        # the message is a printf format; this logger has no varargs: FMUs pass finished text,
        # tmr-fmi2 with every '%' doubled
        text = message.decode("utf-8", "replace").replace("%%", "%") if message else ""
        self._logged(status, text)

    def _logged(self, status, text):
        if status == 0 and text.startswith("math core: "):  # a block of this project says
            self.core = text[len("math core: "):]           # which core runs: run.json's
            return
        if status == 0 and text.startswith("step: "):  # and which path steps it
            self.step_path = text[len("step: "):]
            return
        label = STATUS[status] if 0 <= status < 6 else str(status)
        self.log.append(f"[{label}] {text}")
        del self.log[:-50]  # keep the latest messages only
        if self._echo:
            print(f"{self.name} [{label}] {text}")

    #: the FMI function this instance is in, called through :meth:`_call` (instantiation,
    #: initialization, states, typed values), else None: the watchdog names it
    in_call = None

    def _call(self, function, fn, *args, **kwargs):
        self.in_call = function
        try:
            return fn(*args, **kwargs)
        except FMICallException as exc:
            raise FMUCallError(self.name, function, self.time, exc.status, self.log) from None
        except Exception as exc:  # fmpy raises a bare Exception when instantiation fails
            raise FMUCallError(self.name, function, self.time, str(exc), self.log) from None
        finally:
            self.in_call = None

    # ------------------------------------------------------------- life cycle
    def setup(self, start: float, stop: float | None = None):
        self.time, self._stop = start, stop
        self._call("fmi2SetupExperiment", self.slave.setupExperiment, startTime=start,
                   stopTime=stop)

    def set_parameters(self, values: dict):
        """Parameter values (checked against their types by the scenario checks)."""
        for pname, value in values.items():
            var = self.interface.variables[pname]
            self.set_values(var.vtype, [var.vr], [coerce(var.vtype, value)])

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

    def terminated_at(self) -> float | None:
        """After a step that returned fmi2Discard: the time the FMU ended the simulation at
        (``fmi2Terminated`` set: ``fmi2LastSuccessfulTime``), or None (a discarded step)."""
        from fmpy.fmi2 import fmi2LastSuccessfulTime, fmi2Terminated

        try:
            if not self.slave.getBooleanStatus(fmi2Terminated):
                return None
            return float(self.slave.getRealStatus(fmi2LastSuccessfulTime))
        except Exception:  # an FMU without the status functions: a plain discard
            return None

    def terminate(self):
        """``fmi2Terminate``; an instance that failed may refuse it (an FMI error status, kept
        in its log), and freeing it is what matters then."""
        try:
            self.slave.terminate()
        except FMICallException as exc:
            self.log.append(f"[{STATUS[exc.status] if 0 <= exc.status < 6 else exc.status}] "
                            f"{self.F['instantiate'][:4]}Terminate refused")

    def free(self):
        """Free the instance; then the library is unloaded, unless it is PythonFMU's stock
        binary.

        With PythonFMU 0.7.0's stock binary, unloading a library whose slaves ran Python code
        and loading other copies later corrupts the heap at process exit ("corrupted
        double-linked list", seen in about half of the ``tmr-cosim paper`` runs): such a library
        stays mapped until the process ends (a few hundred KB per FMU extraction).
        """
        self._set_real = self._get_real = self._do_step = self._set_derivs = None
        try:
            if self.interface.path in _STOCK_LOADED:
                self.slave.fmi2FreeInstance(self.slave.component)
            else:
                self.slave.freeInstance()  # and fmpy unloads the library
        except Exception:
            pass

    # ----------------------------------------------------------- array access
    def raw_functions(self):
        """``(fmi2SetReal, fmi2GetReal, fmi2DoStep, fmi2SetRealInputDerivatives)`` for the hot
        path, returning the status.

        The same exported functions fmpy calls, their addresses in the library fmpy loaded
        as cffi function pointers (:func:`exported`).  They take
        the component as :attr:`component` and the arrays of :class:`RealBuffers`; status codes
        are checked by the callers (``> 1`` is a failure).
        """
        return tuple(exported(self.slave.dll, ("fmi2SetReal", "fmi2GetReal", "fmi2DoStep",
                                               "fmi2SetRealInputDerivatives")))

    @property
    def component(self):
        """The instance pointer as the :meth:`raw_functions` take it."""
        return self._component

    @property
    def fmi3(self) -> bool:
        return False

    def real_buffers(self, names) -> "RealBuffers":
        """Preallocated buffers for repeated get/set of the Float64 variables ``names``."""
        return RealBuffers([self.interface.variables[p].vr for p in names])

    def check(self, function: str, t, status: int):
        """The one status check of the raw calls: above ``Warning`` is a failure."""
        if status > 1:
            self.failed(function, t, status)

    def get(self, buffers: "RealBuffers"):
        self.check(self.F["get"], self.time,
                   self._get_real(self._component, buffers.vrs, buffers.n, buffers.values))
        return buffers.view

    def set(self, buffers: "RealBuffers"):
        self.check(self.F["set"], self.time,
                   self._set_real(self._component, buffers.vrs, buffers.n, buffers.values))

    def failed(self, function: str, t: float, status: int):
        """Raise the :class:`FMUCallError` of a failed call made through the raw functions
        (here, in the stepping kernel or in the Python stepping loop)."""
        self.time = t
        raise FMUCallError(self.name, function, t, status, self.log)

    def do_step(self, t: float, h: float):
        self.time = t
        self.check("fmi2DoStep", t, self._do_step(self._component, t, h, 1))

    # ------------------------------------------------------------ other types
    def set_values(self, vtype, vrs, values):
        """Set values of one type (a :class:`~.types.VarType`) by value reference."""
        name = _SETTERS2[vtype.kind]
        self._call(f"fmi2{name}", getattr(self.slave, name), list(vrs), list(values))

    def get_values(self, vtype, vrs) -> list:
        """Values of one type (a :class:`~.types.VarType`) by value reference, as Python
        values (floats, ints, bools, strs)."""
        name = "g" + _SETTERS2[vtype.kind][1:]
        values = self._call(f"fmi2{name}", getattr(self.slave, name), list(vrs))
        if vtype.kind == "bool":
            return [bool(v) for v in values]
        if vtype.kind == "str":
            return [v.decode("utf-8", "replace") if isinstance(v, bytes) else (v or "")
                    for v in values]
        return list(values)


_SETTERS2 = {"float": "setReal", "int": "setInteger", "bool": "setBoolean", "str": "setString"}


def _has_pythonfmu_binary(unzip_dir, iface) -> bool:
    """An FMU built elsewhere with PythonFMU (its stock binary): a resources/slavemodule.txt."""
    from pathlib import Path

    return (Path(unzip_dir) / "resources" / "slavemodule.txt").is_file()


class FMU3Instance(FMUInstance):
    """An instantiated FMI 3.0 co-simulation FMU: the same interface as :class:`FMUInstance`
    over fmpy's ``FMU3Slave``.  ``fmi3DoStep``'s ``terminateSimulation`` ends the run
    (:attr:`last_time` is when); Event Mode and early return are not asked for."""

    F = {"set": "fmi3SetFloat64", "get": "fmi3GetFloat64", "step": "fmi3DoStep",
         "instantiate": "fmi3InstantiateCoSimulation"}

    def _slave(self, unzip_dir):
        from fmpy.fmi3 import FMU3Slave

        iface = self.interface
        return FMU3Slave(guid=iface.guid, unzipDirectory=unzip_dir,
                         modelIdentifier=iface.model_identifier, instanceName=self.name)

    def _instantiate(self):
        self._flags = _FFI.new("_Bool[3]")  # event handling needed, terminate, early return
        self._last = _FFI.new("double *")
        #: the instanceEnvironment where the run answers intermediate updates: one pointer,
        #: the plan's block (tmr_plan.h's tmr_iu_env), set when the plan is laid out
        self.iu_env = _FFI.new("void *[1]") if self.asked else None
        if self.asked:
            self._call("fmi3InstantiateCoSimulation", self._instantiate_asked)
        else:
            self._call("fmi3InstantiateCoSimulation", self.slave.instantiate, loggingOn=True,
                       logMessage=self._on_log3)

    def _instantiate_asked(self):
        """fmi3InstantiateCoSimulation with ``self.asked`` as requiredIntermediateVariables,
        the C callback of :mod:`tmr_cosim.plan` as intermediateUpdate and :attr:`iu_env` as
        the instanceEnvironment (fmpy's instantiate passes neither)."""
        import os

        from fmpy.fmi3 import (fmi3Boolean, fmi3InstanceEnvironment,
                               fmi3IntermediateUpdateCallback, fmi3LogMessageCallback,
                               fmi3ValueReference)

        s = self.slave
        vrs = [self.interface.variables[n].vr for n in self.asked]
        # kept on the slave, alive as long as the instance
        s.logMessage = fmi3LogMessageCallback(self._on_log3)
        s.intermediateUpdate = fmi3IntermediateUpdateCallback(self._callback)
        s.required_vrs = (fmi3ValueReference * len(vrs))(*vrs)
        resources = os.path.join(s.unzipDirectory, "resources") + os.path.sep
        s.component = s.fmi3InstantiateCoSimulation(
            s.instanceName.encode("utf-8"), s.guid.encode("utf-8"), resources.encode("utf-8"),
            fmi3Boolean(False), fmi3Boolean(True), fmi3Boolean(False), fmi3Boolean(False),
            s.required_vrs, len(vrs), fmi3InstanceEnvironment(address(self.iu_env)),
            s.logMessage, s.intermediateUpdate)
        if not s.component:
            raise RuntimeError("fmi3InstantiateCoSimulation returned NULL")

    def _on_log3(self, env, status, category, message):
        self._logged(status, message.decode("utf-8", "replace") if message else "")

    @property
    def fmi3(self) -> bool:
        return True

    def raw_functions(self):
        """``(fmi3SetFloat64, fmi3GetFloat64, fmi3DoStep, None)``: see the FMI 2.0 one."""
        return tuple(exported(self.slave.dll, ("fmi3SetFloat64", "fmi3GetFloat64",
                                               "fmi3DoStep"))) + (None,)

    def setup(self, start, stop=None):
        self.time, self._stop = start, stop  # given with fmi3EnterInitializationMode

    def enter_initialization(self):
        self._call("fmi3EnterInitializationMode", self.slave.enterInitializationMode,
                   startTime=self.time, stopTime=self._stop)

    def exit_initialization(self):
        self._call("fmi3ExitInitializationMode", self.slave.exitInitializationMode)

    def get_state(self):
        return self._call("fmi3GetFMUState", self.slave.getFMUState)

    def set_state(self, state):
        self._call("fmi3SetFMUState", self.slave.setFMUState, state)

    def free_state(self, state):
        self._call("fmi3FreeFMUState", self.slave.freeFMUState, state)

    def terminated_at(self):
        return None  # FMI 3.0 says so in fmi3DoStep's terminateSimulation

    def free(self):
        self._set_real = self._get_real = self._do_step = self._set_derivs = None
        try:
            self.slave.freeInstance()
        except Exception:
            pass

    def get(self, buffers):
        self.check(self.F["get"], self.time,
                   self._get_real(self._component, buffers.vrs, buffers.n, buffers.values,
                                  buffers.n))
        return buffers.view

    def set(self, buffers):
        self.check(self.F["set"], self.time,
                   self._set_real(self._component, buffers.vrs, buffers.n, buffers.values,
                                  buffers.n))

    def do_step(self, t, h):
        """One ``fmi3DoStep``; :class:`~tmr_cosim.plan.Terminated` where the FMU ends the
        simulation."""
        self.time = t
        f = self._flags
        self.check("fmi3DoStep", t, self._do_step(self._component, t, h, True, f, f + 1, f + 2,
                                                  self._last))

    def set_values(self, vtype, vrs, values):
        name = _SETTERS3.get(vtype.canonical, "set" + vtype.canonical)
        self._call(f"fmi3{name[0].upper()}{name[1:]}", getattr(self.slave, name), list(vrs),
                   list(values))

    def get_values(self, vtype, vrs):
        name = "g" + _SETTERS3.get(vtype.canonical, "set" + vtype.canonical)[1:]
        values = self._call(f"fmi3{name[0].upper()}{name[1:]}", getattr(self.slave, name),
                            list(vrs))
        if vtype.kind == "bool":
            return [bool(v) for v in values]
        return list(values)


_SETTERS3 = {"Enumeration": "setInt64", "Boolean": "setBoolean", "String": "setString"}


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
