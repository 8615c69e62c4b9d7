"""Small numerical helpers shared by every block: ``sig`` and fixed-step RK4.

The generic :func:`rk4` integrates any state (a tuple) with any right-hand side; the robot and
the observers step with RK4 written out for their five and six states
(:func:`tmr_core.plant.robot_step`, :func:`tmr_core.observers.observer_step`), over
fixed-size records (``State5``, ``State6``: tuples in Python, C structs of doubles when the
core is compiled), and give the same bits as :func:`rk4` (tested).  ``mathfn.pxd`` tells Cython
that the compiled modules call :func:`sig` as a C function.
"""
from __future__ import annotations

import math
from typing import Callable, Sequence, Tuple

try:
    import cython
except ImportError:  # no Cython here: its annotations and decorators do nothing
    from ._cython import cython

if cython.compiled:
    from cython.cimports.libc.math import ceil
else:
    from math import ceil

State = Tuple[float, ...]


if not cython.compiled:  # compiled: mathfn.pxd declares them, for every module
    State2 = cython.typedef(tuple[cython.double, cython.double])
    State3 = cython.typedef(tuple[cython.double, cython.double, cython.double])
    State5 = cython.typedef(tuple[cython.double, cython.double, cython.double, cython.double,
                                  cython.double])
    State6 = cython.typedef(tuple[cython.double, cython.double, cython.double, cython.double,
                                  cython.double, cython.double])
    State7 = cython.typedef(tuple[cython.double, cython.double, cython.double, cython.double,
                                  cython.double, cython.double, cython.double])


@cython.ccall
@cython.nogil
@cython.exceptval(check=False)  # cannot raise (noexcept nogil in mathfn.pxd)
def sig(x: cython.double, a: cython.double) -> cython.double:
    """Signed power ``sig^a(x) = sign(x) |x|^a`` (0 at x = 0 for every a > 0)."""
    if x > 0.0:
        return x ** a
    if x < 0.0:
        return -((-x) ** a)
    return 0.0


#: the most RK4 sub-steps one communication step may take (about a second of a block's time):
#: a longer step is refused, so that no single fmi2DoStep runs for ever
MAX_SUBSTEPS = 100_000
#: the same bound as a C constant compiled (for substeps_c, which runs without the GIL)
_MAX_SUBSTEPS = cython.declare(cython.double, MAX_SUBSTEPS)


class StepTooLong(ValueError):
    """A communication step that would need more than :data:`MAX_SUBSTEPS` sub-steps."""


def substeps(h: float, max_step: float) -> int:
    """Number of equal RK4 sub-steps that splits ``h`` into steps no longer than ``max_step``.

    A relative slack of 1e-9 keeps ``h == k * max_step`` from rounding up to ``k + 1``.
    Raises :class:`StepTooLong` where that is more than :data:`MAX_SUBSTEPS`.
    """
    if h <= 0.0:
        return 0
    n = h / max_step - 1e-9
    if not n <= MAX_SUBSTEPS:  # also catches nan
        raise StepTooLong(f"a step of {h:.6g} s needs {n:.3g} RK4 sub-steps of at most "
                         f"max_step = {max_step:.3g} s, more than the {MAX_SUBSTEPS} that one "
                         "communication step may take; use a shorter communication step or a "
                         "larger max_step")
    return max(1, math.ceil(n))


@cython.cfunc
@cython.nogil
@cython.exceptval(check=False)
def substeps_c(h: cython.double, max_step: cython.double) -> cython.int:
    """:func:`substeps`, -1 where it raises (for the blocks' C kernels, which cannot)."""
    if h <= 0.0:
        return 0
    n = h / max_step - 1e-9
    if not n <= _MAX_SUBSTEPS:
        return -1
    return max(1, cython.cast(cython.int, ceil(n)))


def ramp(u: Sequence[float], du: Sequence[float], dt: float) -> State:
    """Inputs ``u`` ramped by their derivatives ``du`` over ``dt``: ``u + du dt``."""
    return tuple(a + b * dt for a, b in zip(u, du))


def ramped(rhs, u: Sequence[float], du, t: float, p):
    """``f(ti, s)`` for :func:`rk4`: ``rhs(s, *u, p)`` with the five inputs ``u`` held
    (``du`` None) or on their ramps ``u + du (ti - t)`` from the communication point ``t``,
    written out (the same operations as :func:`ramp`: the same bits, at less cost)."""
    if du is None:
        return lambda _t, s: rhs(s, *u, p)
    (a, b, c, d, e), (sa, sb, sc, sd, se) = u, du

    def f(ti, s):
        dt = ti - t
        return rhs(s, a + sa * dt, b + sb * dt, c + sc * dt, d + sd * dt, e + se * dt, p)
    return f


def rk4(f: Callable[[float, Sequence[float]], Sequence[float]], t: float, x: Sequence[float],
        h: float, n: int) -> State:
    """Advance ``x' = f(t, x)`` from ``t`` over ``h`` with ``n`` equal classical RK4 steps."""
    dt = h / n
    x = tuple(x)
    for i in range(n):
        ti = t + i * dt
        k1 = f(ti, x)
        k2 = f(ti + 0.5 * dt, tuple(a + 0.5 * dt * b for a, b in zip(x, k1)))
        k3 = f(ti + 0.5 * dt, tuple(a + 0.5 * dt * b for a, b in zip(x, k2)))
        k4 = f(ti + dt, tuple(a + dt * b for a, b in zip(x, k3)))
        x = tuple(a + dt / 6.0 * (b + 2.0 * c + 2.0 * d + e)
                  for a, b, c, d, e in zip(x, k1, k2, k3, k4))
    return x


def first_non_finite(names: Sequence[str], values: Sequence[float]):
    """Name and value of the first non-finite entry of ``values``, or ``None``."""
    for name, value in zip(names, values):
        if not math.isfinite(value):
            return name, value
    return None
