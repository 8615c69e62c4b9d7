"""A test-only FMU: passes its input through and misbehaves from ``t_fail`` on.

``mode`` 0: ``do_step`` fails (fmi2Discard) with a logged message; 1: the output becomes NaN.
"""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status

from tmr_core.slave import pin_module_globals

# PythonFMU 0.7.0 drops a reference to this module's globals at every fmi2Instantiate (see
# tmr_core.slave); this line runs at every instantiation and gives one back.  The probe runs
# only in the test process, where tmr_core is importable.
pin_module_globals(globals())


class TmrTestProbe(Fmi2Slave):
    """Pass-through that fails or turns NaN at t_fail (tests only)."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.t_fail = 0.05
        self.mode = 0
        self.u = 0.0
        self.y = 0.0
        self.count = 0
        self.register_variable(Real("t_fail", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed, description="when"))
        self.register_variable(Integer("mode", causality=Fmi2Causality.parameter,
                                       variability=Fmi2Variability.fixed, description="how"))
        self.register_variable(Real("u", causality=Fmi2Causality.input, description="in"))
        self.register_variable(Real("y", causality=Fmi2Causality.output, description="out"))
        self.register_variable(Integer("count", causality=Fmi2Causality.output,
                                       variability=Fmi2Variability.discrete,
                                       description="steps done"))

    def do_step(self, current_time, step_size):
        self.count += 1
        if current_time + step_size > self.t_fail + 1e-12:
            if self.mode == 0:
                self.log(f"probe gives up at t = {current_time:g}", Fmi2Status.error)
                return False
            self.y = float("nan")
            return True
        self.y = self.u
        return True
