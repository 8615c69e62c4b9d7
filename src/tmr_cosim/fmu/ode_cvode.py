"""The one ODE under SUNDIALS' CVODE (tmr_cosim.fmu.ode_group with ``ode_solver = "cvode"``):
fmpy's CVodeSolver over the group's state vector, its callbacks evaluating the group."""
from __future__ import annotations

import math

import numpy as np

from .model_exchange import MEFailure


class CVodeGroup:
    """fmpy's CVodeSolver over the group's state vector (its callbacks evaluate the group)."""

    def __init__(self, group, t, y, bound):
        from fmpy.sundials import CVodeSolver

        self.group, self.t, self.y = group, t, y.copy()
        self._time = t
        st = group.settings
        nominals = st.atol / st.rtol  # CVODE's absolute tolerance = rtol x nominal = atol

        def as_array(ptr, n):
            return np.ctypeslib.as_array(ptr, (n,))

        def get_x(ptr, n):
            as_array(ptr, n)[:] = self.y

        def set_x(ptr, n):
            self.y = as_array(ptr, n).copy()

        def get_dx(ptr, n):
            as_array(ptr, n)[:] = group.evaluate(self._time, self.y)

        def get_z(ptr, n):
            as_array(ptr, n)[:] = group.indicators(self._time, self.y)

        def get_nominals(ptr, n):
            as_array(ptr, n)[:] = nominals

        def set_time(tt):
            self._time = tt

        self.cv = CVodeSolver(nx=group.nx, nz=group.nz, get_x=get_x, set_x=set_x,
                              get_dx=get_dx, get_z=get_z, get_nominals=get_nominals,
                              set_time=set_time, input=_NoInputs(), startTime=t,
                              maxStep=st.max_step or math.inf, relativeTolerance=st.rtol,
                              maxNumSteps=100_000)

    def step(self, target):
        try:
            state_event, _roots, t_new = self.cv.step(self.t, target)
        except MEFailure:
            raise
        except Exception as exc:
            raise MEFailure("fmi2DoStep", f"the one ODE's solver (cvode) failed at t = "
                            f"{self._time:.9g} s: {exc}", block="") from None
        self.t = t_new
        self.y = np.ctypeslib.as_array(self.cv.px, (self.group.nx,)).copy()
        return bool(state_event), t_new


class _NoInputs:
    def apply(self, t, continuous=True, discrete=True, after_event=False):
        pass
