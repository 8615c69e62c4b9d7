"""The one ODE's evaluation in C: the stepping kernel's ``ode_evaluate`` (runtime/tmr_ode.c)
over a ``tmr_ode`` record (runtime/tmr_plan.h) of the group's members, in place of
:meth:`~.ode_group.ODEGroup.evaluate`'s Python loop, which stays as its oracle (the same bits:
tests/test_one_ode.py) and as the path where the kernel is not built (``TMR_STEPPER=0``, no
compiler).  The record holds, per member, the FMI functions the group calls through (the
same cffi pointers), its state slice, and where each input comes from; a failure comes back
as (member, what, status) and is raised here as the Python loop raises it.  Also here: the
dense output of RK45's and RK23's steps at one grid point (:func:`dense_at`).
"""
from __future__ import annotations

import numpy as np

from ..runtime import plan_declarations
from .instance import _FFI
from .model_exchange import call_failed, check_finite

_FFI.cdef(plan_declarations("ODE"))
_WHAT = _FFI.typeof("enum tmr_ode_failure").relements
SET_TIME, SET_X, SET_REAL, GET_REAL, GET_DX, NON_FINITE = (
    _WHAT[f"TMR_ODE_{n}"] for n in ("SET_TIME", "SET_X", "SET_REAL", "GET_REAL", "GET_DX",
                                    "NON_FINITE"))
#: the FMI function of a failed call of the group's own (the Python loop's names)
_CALLS = {SET_TIME: "fmi2SetTime", SET_X: "fmi2SetContinuousStates",
          GET_DX: "fmi2GetDerivatives"}


def _sizes(values):
    return _FFI.new("size_t[]", list(values) or [0])


class CEvaluation:
    """The record of a group's members (``ODEGroup.members``, with their buffers and calls
    set up) and the call that evaluates them in C."""

    def __init__(self, module, members, nx: int):
        self._evaluate = module.ode_evaluate
        self.members = members
        self.record = _FFI.new("tmr_ode *")
        self.table = _FFI.new("tmr_ode_member[]", max(1, len(members)))
        self._keep = [self.table]
        self.record.members, self.record.n_members, self.record.nx = (
            self.table, len(members), nx)
        for c, m in zip(self.table, members):
            self._fill(c, m)
        self.address = int(_FFI.cast("uintptr_t", self.record))

    def _fill(self, c, m):
        inst = m.inst
        c.component, c.fmi3 = m.c, int(inst.fmi3)
        c.set_time, c.set_x, c.get_dx = m.set_time, m.set_x, m.get_dx
        if inst.fmi3:
            c.set_f64, c.get_f64 = inst._set_real, inst._get_real
        else:
            c.set_real, c.get_real = inst._set_real, inst._get_real
        c.offset, c.nx, c.x, c.dx = m.offset, m.nx, m.x_c, m.dx_c
        if m.outputs is not None:
            c.out_vrs, c.out_vals, c.n_out = m.outputs.vrs, m.outputs.values, m.outputs.n
        if m.inputs is not None:
            members, positions = (_sizes(s for s, _ in m.sources),
                                  _sizes(p for _, p in m.sources))
            late = _sizes(m.late)
            self._keep += [members, positions, late]
            c.in_vrs, c.in_vals, c.n_in = m.inputs.vrs, m.inputs.values, m.inputs.n
            c.src_member, c.src_pos, c.late, c.n_late = members, positions, late, len(m.late)

    def __call__(self, t: float, y, dy) -> None:
        """Every member at ``(t, y)``, the values propagated; ``dy`` (an array of nx floats,
        or None: the outputs only) their derivatives.  A failure raised as the Python loop
        raises it."""
        failed = self._evaluate(self.address, t, np.ascontiguousarray(y, dtype=float), dy)
        if failed is not None:
            self._raise(failed, t)

    def _raise(self, failed, t):
        i, what, status = failed
        m = self.members[i]
        if what == NON_FINITE:
            check_finite(m.dx, "derivative", t, m.inst.interface.state_names, m.name)
        if what in (SET_REAL, GET_REAL):  # as the instance's own set and get raise it
            m.inst.check(m.inst.F["set" if what == SET_REAL else "get"], m.inst.time, status)
        raise call_failed(_CALLS[what], status, m.name)


_RK_DENSE = []


def _rk_dense_output():
    """scipy's RkDenseOutput class, imported once (scipy is imported by the first solver)."""
    if not _RK_DENSE:
        from scipy.integrate._ivp.rk import RkDenseOutput

        _RK_DENSE.append(RkDenseOutput)
    return _RK_DENSE[0]


def dense_at(dense, t: float):
    """``dense(t)`` of a scipy solver step's dense output; RK45's and RK23's
    (``RkDenseOutput``) computed here as scipy computes them, the same operations in the same
    order (so the same bits), without its array set-up for one point (a third of the time of
    a grid point of the paper's one ODE)."""
    if type(dense) is not _rk_dense_output():
        return dense(t)
    x = (t - dense.t_old) / dense.h
    p = [x]
    for _ in range(dense.order):
        p.append(p[-1] * x)
    y = dense.h * np.dot(dense.Q, np.array(p))
    y += dense.y_old
    return y


def c_evaluation(members, nx):
    """The group's evaluation in C where the stepping kernel is built (None: the Python
    loop of :meth:`ODEGroup.evaluate`)."""
    from .. import runtime

    module = runtime.stepper()
    return None if module is None else CEvaluation(module, members, nx)
