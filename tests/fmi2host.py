"""A minimal FMI 2.0 co-simulation host on ctypes, for the runtime tests.

Independent of fmpy's wrappers and of the master: every FMI function is called as the standard
declares it, its raw status is returned, every log message is kept per instance, and the
library can be unloaded (``dlclose``) on demand.  Only the extraction of the archive and the
model description come from fmpy.
"""
from __future__ import annotations

import ctypes as C
import _ctypes
from pathlib import Path

from fmpy import extract, read_model_description

OK, WARNING, DISCARD, ERROR, FATAL, PENDING = range(6)
LOGGER = C.CFUNCTYPE(None, C.c_void_p, C.c_char_p, C.c_int, C.c_char_p, C.c_char_p)


class Callbacks(C.Structure):
    _fields_ = [("logger", LOGGER), ("allocateMemory", C.c_void_p), ("freeMemory", C.c_void_p),
                ("stepFinished", C.c_void_p), ("componentEnvironment", C.c_void_p)]


_VR = C.POINTER(C.c_uint)
_SIG = {
    "fmi2Instantiate": (C.c_void_p, [C.c_char_p, C.c_int, C.c_char_p, C.c_char_p,
                                     C.POINTER(Callbacks), C.c_int, C.c_int]),
    "fmi2FreeInstance": (None, [C.c_void_p]),
    "fmi2SetDebugLogging": (C.c_int, [C.c_void_p, C.c_int, C.c_size_t,
                                      C.POINTER(C.c_char_p)]),
    "fmi2SetupExperiment": (C.c_int, [C.c_void_p, C.c_int, C.c_double, C.c_double, C.c_int,
                                      C.c_double]),
    "fmi2EnterInitializationMode": (C.c_int, [C.c_void_p]),
    "fmi2ExitInitializationMode": (C.c_int, [C.c_void_p]),
    "fmi2Terminate": (C.c_int, [C.c_void_p]),
    "fmi2Reset": (C.c_int, [C.c_void_p]),
    "fmi2GetReal": (C.c_int, [C.c_void_p, _VR, C.c_size_t, C.POINTER(C.c_double)]),
    "fmi2GetInteger": (C.c_int, [C.c_void_p, _VR, C.c_size_t, C.POINTER(C.c_int)]),
    "fmi2GetBoolean": (C.c_int, [C.c_void_p, _VR, C.c_size_t, C.POINTER(C.c_int)]),
    "fmi2GetString": (C.c_int, [C.c_void_p, _VR, C.c_size_t, C.POINTER(C.c_char_p)]),
    "fmi2SetReal": (C.c_int, [C.c_void_p, _VR, C.c_size_t, C.POINTER(C.c_double)]),
    "fmi2SetInteger": (C.c_int, [C.c_void_p, _VR, C.c_size_t, C.POINTER(C.c_int)]),
    "fmi2SetBoolean": (C.c_int, [C.c_void_p, _VR, C.c_size_t, C.POINTER(C.c_int)]),
    "fmi2SetString": (C.c_int, [C.c_void_p, _VR, C.c_size_t, C.POINTER(C.c_char_p)]),
    "fmi2GetFMUstate": (C.c_int, [C.c_void_p, C.POINTER(C.c_void_p)]),
    "fmi2SetFMUstate": (C.c_int, [C.c_void_p, C.c_void_p]),
    "fmi2FreeFMUstate": (C.c_int, [C.c_void_p, C.POINTER(C.c_void_p)]),
    "fmi2SerializedFMUstateSize": (C.c_int, [C.c_void_p, C.c_void_p, C.POINTER(C.c_size_t)]),
    "fmi2GetDirectionalDerivative": (C.c_int, [C.c_void_p, _VR, C.c_size_t, _VR, C.c_size_t,
                                               C.POINTER(C.c_double), C.POINTER(C.c_double)]),
    "fmi2SetRealInputDerivatives": (C.c_int, [C.c_void_p, _VR, C.c_size_t,
                                              C.POINTER(C.c_int), C.POINTER(C.c_double)]),
    "fmi2GetRealOutputDerivatives": (C.c_int, [C.c_void_p, _VR, C.c_size_t,
                                               C.POINTER(C.c_int), C.POINTER(C.c_double)]),
    "fmi2DoStep": (C.c_int, [C.c_void_p, C.c_double, C.c_double, C.c_int]),
    "fmi2CancelStep": (C.c_int, [C.c_void_p]),
    "fmi2GetStatus": (C.c_int, [C.c_void_p, C.c_int, C.POINTER(C.c_int)]),
    "fmi2GetRealStatus": (C.c_int, [C.c_void_p, C.c_int, C.POINTER(C.c_double)]),
    "fmi2GetBooleanStatus": (C.c_int, [C.c_void_p, C.c_int, C.POINTER(C.c_int)]),
}

#: every function an FMI 2.0 Co-Simulation FMU exports (FMI 2.0, sections 2.1 and 4.2)
COSIMULATION_FUNCTIONS = (
    "fmi2GetTypesPlatform", "fmi2GetVersion", "fmi2SetDebugLogging", "fmi2Instantiate",
    "fmi2FreeInstance", "fmi2SetupExperiment", "fmi2EnterInitializationMode",
    "fmi2ExitInitializationMode", "fmi2Terminate", "fmi2Reset", "fmi2GetReal",
    "fmi2GetInteger", "fmi2GetBoolean", "fmi2GetString", "fmi2SetReal", "fmi2SetInteger",
    "fmi2SetBoolean", "fmi2SetString", "fmi2GetFMUstate", "fmi2SetFMUstate",
    "fmi2FreeFMUstate", "fmi2SerializedFMUstateSize", "fmi2SerializeFMUstate",
    "fmi2DeSerializeFMUstate", "fmi2GetDirectionalDerivative", "fmi2SetRealInputDerivatives",
    "fmi2GetRealOutputDerivatives", "fmi2DoStep", "fmi2CancelStep", "fmi2GetStatus",
    "fmi2GetRealStatus", "fmi2GetIntegerStatus", "fmi2GetBooleanStatus", "fmi2GetStringStatus",
)


class FMU:
    """An extracted FMU and its loaded binary."""

    def __init__(self, path, unzip_dir=None):
        self.path = Path(path)
        self.md = read_model_description(str(path))
        self.dir = Path(unzip_dir or extract(str(path)))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.library = self.dir / "binaries" / "linux64" / f"{self.md.coSimulation.modelIdentifier}.so"
        self.dll = C.CDLL(str(self.library))
        for name, (restype, argtypes) in _SIG.items():
            fn = getattr(self.dll, name)
            fn.restype, fn.argtypes = restype, argtypes

    def instantiate(self, name="probe", guid=None, logging_on=True) -> "Instance":
        return Instance(self, name, self.md.guid if guid is None else guid, logging_on)

    def unload(self):
        _ctypes.dlclose(self.dll._handle)
        self.dll = None


class Instance:
    """One instance: ``call`` returns raw statuses; ``messages`` holds ``(status, text)``."""

    def __init__(self, fmu: FMU, name, guid, logging_on):
        self.fmu, self.dll = fmu, fmu.dll
        self.messages = []
        self._logger = LOGGER(self._log)
        self._callbacks = Callbacks(self._logger, None, None, None, None)
        uri = (fmu.dir / "resources").as_uri().encode()
        self.c = self.dll.fmi2Instantiate(name.encode(), 1, guid.encode(), uri,
                                          C.byref(self._callbacks), 0, int(logging_on))

    def _log(self, env, name, status, category, message):
        # the message is a printf format with no arguments: '%%' stands for '%'
        self.messages.append((status, message.decode().replace("%%", "%")))

    def texts(self):
        return [text for _, text in self.messages]

    def call(self, name, *args):
        return getattr(self.dll, name)(self.c, *args)

    def free(self):
        self.dll.fmi2FreeInstance(self.c)
        self.c = None

    # ---------------------------------------------------------------- values
    def _vrs(self, names):
        return (C.c_uint * len(names))(*[self.fmu.vr[n] for n in names])

    def get(self, kind, *names):
        ctype = {"Real": C.c_double, "Integer": C.c_int, "Boolean": C.c_int,
                 "String": C.c_char_p}[kind]
        values = (ctype * len(names))()
        status = self.call(f"fmi2Get{kind}", self._vrs(names), len(names), values)
        out = [v.decode() if isinstance(v, bytes) else v for v in values]
        return status, out

    def set(self, kind, **values):
        ctype = {"Real": C.c_double, "Integer": C.c_int, "Boolean": C.c_int,
                 "String": C.c_char_p}[kind]
        data = [v.encode() if isinstance(v, str) else v for v in values.values()]
        return self.call(f"fmi2Set{kind}", self._vrs(list(values)), len(values),
                         (ctype * len(values))(*data))

    def set_derivatives(self, order=1, **values):
        n = len(values)
        return self.call("fmi2SetRealInputDerivatives", self._vrs(list(values)), n,
                         (C.c_int * n)(*[order] * n), (C.c_double * n)(*values.values()))

    def setup(self, start=0.0):
        return self.call("fmi2SetupExperiment", 0, 0.0, start, 0, 0.0)

    def step(self, t, h):
        return self.call("fmi2DoStep", t, h, 1)
