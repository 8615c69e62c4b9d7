"""A test-only FMU: a plain PythonFMU slave (not a tmr_core block) that misbehaves on demand.

- Passes its input ``u`` through to ``y`` (at the end of its ramp where a derivative was set:
  ``y = u + du h``); ``mode`` 0: from ``t_fail`` on, ``do_step`` fails (fmi2Discard) with a
  logged message; 1: the output becomes NaN; 2: the process crashes (SIGSEGV), as a broken
  FMU would.
- Raises ``RuntimeError("probe raises in METHOD")`` in the slave method named after an ``@`` in
  its instance name (``"probe@do_step"``, ``"probe@__init__"``, ``"probe@get_string"``, ...),
  to test how a runtime reports exceptions from every method.
- ``quirk`` 1: each step logs a message with a status that fits no C long (2**70); 2: each
  step logs a 10 000-character message; 3: the String ``label`` becomes a str with a lone
  surrogate, 4: one with a NUL character (what no FMI string can carry).
- Has Integer, Boolean and String variables, so every get/set function of FMI has something to
  do; declares input interpolation (the last derivative set is the output ``du``) and FMU
  states (PythonFMU's own snapshot of the variables is the probe's whole state).
"""
from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status

try:  # only under PythonFMU's stock binary (see tmr_core.slave.pin_module_globals)
    from tmr_core.slave import pin_module_globals

    pin_module_globals(globals())
except ImportError:
    pass


class TmrTestProbe(Fmi2Slave):
    """Pass-through that fails, turns NaN or raises on demand (tests only)."""

    def __init__(self, **kwargs):
        self.raise_in = kwargs["instance_name"].partition("@")[2]
        self._maybe_raise("__init__")
        super().__init__(**kwargs)
        self.t_fail = 0.05
        self.mode = 0
        self.quirk = 0
        self.u = 0.0
        self.y = 0.0
        self.du = 0.0
        self._slope = 0.0  # the derivative of u for the next step
        self.count = 0
        self.label = "probe"
        self.flag = False
        self.echo_flag = False
        self.register_variable(Real("t_fail", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed, description="when"))
        self.register_variable(Integer("mode", causality=Fmi2Causality.parameter,
                                       variability=Fmi2Variability.fixed, description="how"))
        self.register_variable(Integer("quirk", causality=Fmi2Causality.parameter,
                                       variability=Fmi2Variability.fixed,
                                       description="what odd thing to do"))
        self.register_variable(Real("u", causality=Fmi2Causality.input, description="in"))
        self.register_variable(Real("y", causality=Fmi2Causality.output, description="out"))
        self.register_variable(Real("du", causality=Fmi2Causality.output,
                                    description="last input derivative set"))
        self.register_variable(Integer("count", causality=Fmi2Causality.output,
                                       variability=Fmi2Variability.discrete,
                                       description="steps done"))
        self.register_variable(String("label", causality=Fmi2Causality.parameter,
                                      variability=Fmi2Variability.fixed, description="a name"))
        self.register_variable(Boolean("flag", causality=Fmi2Causality.input,
                                       variability=Fmi2Variability.discrete,
                                       description="a Boolean input"))
        self.register_variable(Boolean("echo_flag", causality=Fmi2Causality.output,
                                       variability=Fmi2Variability.discrete,
                                       description="flag after the last step"))

    def _maybe_raise(self, method):
        if self.raise_in == method:
            raise RuntimeError(f"probe raises in {method}")

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._maybe_raise("setup_experiment")

    def enter_initialization_mode(self):
        self._maybe_raise("enter_initialization_mode")

    def exit_initialization_mode(self):
        self._maybe_raise("exit_initialization_mode")

    def terminate(self):
        self._maybe_raise("terminate")

    def do_step(self, current_time, step_size):
        self._maybe_raise("do_step")
        self.count += 1
        self.echo_flag = self.flag
        if self.quirk == 1:
            self.log("a message with a huge status", 2 ** 70, "logAll")
        elif self.quirk == 2:
            self.log("long:" + "x" * 9997 + "end", Fmi2Status.warning)
        elif self.quirk in (3, 4):
            self.label = "x\udcff" if self.quirk == 3 else "a\0b"
        if current_time + step_size > self.t_fail + 1e-12:
            if self.mode == 2:
                import os
                import signal

                os.kill(os.getpid(), signal.SIGSEGV)
            if self.mode == 0:
                self.log(f"probe gives up at t = {current_time:g}", Fmi2Status.error)
                return False
            self.y = float("nan")
            return True
        self.u += self._slope * step_size
        self._slope = 0.0
        self.y = self.u
        return True

    def set_real_input_derivatives(self, vrs, orders, values):
        self._maybe_raise("set_real_input_derivatives")
        for vr, value in zip(vrs, values):
            if self.vars[vr].name == "u":
                self.du = self._slope = float(value)

    def _get_fmu_state(self):
        self._maybe_raise("_get_fmu_state")
        return super()._get_fmu_state()

    def _set_fmu_state(self, state):
        self._maybe_raise("_set_fmu_state")
        super()._set_fmu_state(state)


def _raising(name):
    base = getattr(Fmi2Slave, name)

    def method(self, *args):
        self._maybe_raise(name)
        return base(self, *args)

    method.__name__ = name
    return method


for _name in ("get_real", "set_real", "get_integer", "set_integer", "get_boolean",
              "set_boolean", "get_string", "set_string"):
    setattr(TmrTestProbe, _name, _raising(_name))
