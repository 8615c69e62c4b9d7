"""FMI 3.0 Model Exchange FMUs in the master: :class:`ME3Instance` on the communication grid,
:class:`GroupMember3` in the one ODE.

The integration is :class:`~.model_exchange.MEInstance`'s and :class:`~.ode_group.ODEGroup`'s,
over fmpy's ``FMU3Model`` seen through :class:`_AsFMI2` (the FMI 2.0 names of the same calls:
``fmi3GetContinuousStateDerivatives`` is ``fmi2GetDerivatives``, ``fmi3UpdateDiscreteStates``
is ``fmi2NewDiscreteStates`` with the same six results).  What is FMI 3.0's own: the life
cycle (``fmi3InstantiateModelExchange``, ``fmi3EnterInitializationMode`` with the start and
stop times), the values (``fmi3GetFloat64``/``fmi3SetFloat64`` and the typed ones,
:class:`~.instance.FMU3Instance`'s), the step the master calls (``fmi3DoStep``'s signature: a
block that ends the simulation sets ``terminateSimulation`` and ``lastSuccessfulTime``, as an
FMI 3.0 Co-Simulation block does), and every message, which names the FMI 3.0 functions
(:data:`RENAMED`).
"""
from __future__ import annotations

from .instance import _FFI, FMU3Instance
from .model_exchange import MEFailure, MEInstance
from .ode_group import GroupMember

#: the FMI 2.0 Model Exchange functions and the FMI 3.0 ones of the same meaning
RENAMED = {
    "fmi2ExitInitializationMode": "fmi3ExitInitializationMode",
    "fmi2EnterEventMode": "fmi3EnterEventMode",
    "fmi2NewDiscreteStates": "fmi3UpdateDiscreteStates",
    "fmi2EnterContinuousTimeMode": "fmi3EnterContinuousTimeMode",
    "fmi2CompletedIntegratorStep": "fmi3CompletedIntegratorStep",
    "fmi2SetTime": "fmi3SetTime",
    "fmi2SetContinuousStates": "fmi3SetContinuousStates",
    "fmi2GetDerivatives": "fmi3GetContinuousStateDerivatives",
    "fmi2GetEventIndicators": "fmi3GetEventIndicators",
    "fmi2GetContinuousStates": "fmi3GetContinuousStates",
    "fmi2GetNominalsOfContinuousStates": "fmi3GetNominalsOfContinuousStates",
    "fmi2DoStep": "fmi3DoStep",
}


class _AsFMI2:
    """fmpy's FMU3Model under the FMI 2.0 names the integration calls (every other attribute
    is the model's own)."""

    def __init__(self, model):
        self._model = model

    def __getattr__(self, name):
        return getattr(self._model, name)

    def getDerivatives(self, dx, nx):
        return self._model.getContinuousStateDerivatives(dx, nx)

    def newDiscreteStates(self):
        return self._model.updateDiscreteStates()


class _FMI3ModelExchange:
    """What an FMI 3.0 Model Exchange instance does differently (a mixin before
    :class:`MEInstance` or :class:`GroupMember`)."""

    F = {"set": "fmi3SetFloat64", "get": "fmi3GetFloat64", "step": "fmi3DoStep",
         "instantiate": "fmi3InstantiateModelExchange"}
    RENAMED = RENAMED

    def _slave(self, unzip_dir):
        from fmpy.fmi3 import FMU3Model

        iface = self.interface
        return _AsFMI2(FMU3Model(guid=iface.guid, unzipDirectory=unzip_dir,
                                 modelIdentifier=iface.model_identifier,
                                 instanceName=self.name))

    def _instantiate(self):
        self._flags = _FFI.new("_Bool[3]")
        self._last = _FFI.new("double *")
        self._call("fmi3InstantiateModelExchange", self.slave.instantiate, loggingOn=True,
                   logMessage=self._on_log3)

    def _make_step(self):
        self._step_cb = _FFI.callback(
            "int(void *, double, double, _Bool, _Bool *, _Bool *, _Bool *, double *)",
            self._c_do_step3, error=3)
        self._do_step = self._step_cb

    def _c_do_step3(self, c, t, h, no_set_state, event, terminate, early, last):
        status = self._c_do_step(c, t, h, 1)
        ended = self.terminated_at()
        if status == 2 and ended is not None:  # the FMU ended the simulation: FMI 3.0 says so
            status = 0                          # with terminateSimulation, not with a discard
        event[0], terminate[0], early[0] = False, ended is not None, False
        last[0] = ended if ended is not None else (t + h if status <= 1 else t)
        return status

    @property
    def fmi3(self) -> bool:
        return True

    def raw_functions(self):
        set_real, get_real, _, _ = FMU3Instance.raw_functions(self)
        return set_real, get_real, None, None

    _on_log3 = FMU3Instance._on_log3
    setup = FMU3Instance.setup
    enter_initialization = FMU3Instance.enter_initialization
    get_state = FMU3Instance.get_state
    set_state = FMU3Instance.set_state
    free_state = FMU3Instance.free_state
    get = FMU3Instance.get
    set = FMU3Instance.set
    do_step = FMU3Instance.do_step
    set_values = FMU3Instance.set_values
    get_values = FMU3Instance.get_values

    def free(self):
        self._solver = None
        FMU3Instance.free(self)


class ME3Instance(_FMI3ModelExchange, MEInstance):
    """An FMI 3.0 Model Exchange FMU on the communication grid (see the module's text)."""


class GroupMember3(_FMI3ModelExchange, GroupMember):
    """An FMI 3.0 Model Exchange FMU of the one ODE."""


__all__ = ["ME3Instance", "GroupMember3", "MEFailure", "RENAMED"]
