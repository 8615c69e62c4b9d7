"""The figure-eight reference trajectory (eq. 42, docs/model.md "FigureEight").

``x_d = A_x sin(t / T_x)``, ``y_d = A_y sin(t / T_y)``; the desired heading, speed and turn rate
follow from the derivatives (**fix**: the paper prints ``x_d^2 + y_d^2`` where the squared speed
``x_d'^2 + y_d'^2`` belongs).  ``dv_d`` and ``domega_d`` are analytic.

**Smooth start** (not in the paper; ``t_ramp > 0``, docs/actuators.md): the figure eight is
followed on a warped clock ``s(t)`` whose rate ``s' = 3u^2 - 2u^3``, ``u = t / t_ramp``, rises
from 0 to 1 over ``t_ramp`` and stays 1 after (``s = t - t_ramp / 2`` from there on).  The
reference then starts at rest; the clock's share of its acceleration, ``s'' V(s)``, is at most
``1.5 V / t_ramp``.  The positions
and the heading are those of the figure eight at ``s``; ``v_d = s' V(s)``,
``omega_d = s' W(s)``, ``dv_d = s'' V(s) + s'^2 V'(s)``, ``domega_d = s'' W(s) + s'^2 W'(s)``
with ``V, W, V', W'`` the figure eight's own speed, turn rate and their derivatives.
``t_ramp = 0`` is the paper's reference, bit for bit.
"""
import math

try:
    import cython
except ImportError:  # no Cython here: its annotations and decorators do nothing
    from ._cython import cython

if cython.compiled:  # the C library's functions, which Python's math calls too; the
    #                  records as C structs (mathfn.pxd)
    from cython.cimports.libc.math import atan2, cos, rint, sin, sqrt
else:
    from math import atan2, cos, sin, sqrt

    from .mathfn import State3, State7  # noqa: F401

TWO_PI = 2.0 * math.pi
#: the reference is a State7 (mathfn.pxd): ``(x_d, y_d, theta_d, v_d, omega_d, dv_d,
#: domega_d)``


@cython.dataclasses.dataclass(frozen=True)
@cython.cclass
class FigureEightParams:
    A_x: cython.double = 10.0  # m
    A_y: cython.double = 10.0  # m
    T_x: cython.double = 20.0  # s
    T_y: cython.double = 10.0  # s
    t_ramp: cython.double = 0.0  # s, the smooth start's duration (0: none, the paper's)


_PAPER = FigureEightParams()


@cython.ccall
@cython.nogil
@cython.exceptval(check=False)
def smooth_clock(t: cython.double, t_ramp: cython.double) -> State3:
    """``(s, s', s'')`` of the smooth start's clock (``(t, 1, 0)`` once ``t >= t_ramp``)."""
    if t >= t_ramp:
        return t - 0.5 * t_ramp, 1.0, 0.0
    u = max(t, 0.0) / t_ramp
    return t_ramp * (u ** 3 - 0.5 * u ** 4), u * u * (3.0 - 2.0 * u), 6.0 * u * (1.0 - u) / t_ramp


@cython.ccall
def figure_eight(t: cython.double, p: FigureEightParams = _PAPER) -> State7:
    """``(x_d, y_d, theta_d, v_d, omega_d, dv_d, domega_d)`` at time ``t``.

    ``theta_d`` is ``atan2(y_d', x_d')`` in (-pi, pi]; use :func:`unwrap_near` for a continuous one.
    With ``p.t_ramp > 0``, the smooth start (module docstring).
    """
    return figure_eight_c(t, p)


@cython.cfunc
@cython.nogil
@cython.exceptval(check=False)
def figure_eight_c(t: cython.double, p: FigureEightParams) -> State7:
    """:func:`figure_eight` (no GIL needed: the blocks' C kernels call it)."""
    if p.t_ramp > 0.0:
        clock: State3 = smooth_clock(t, p.t_ramp)
        ds, dds = clock[1], clock[2]
        f: State7 = _figure_eight(clock[0], p)
        return (f[0], f[1], f[2], ds * f[3], ds * f[4], dds * f[3] + ds * ds * f[5],
                dds * f[4] + ds * ds * f[6])
    return _figure_eight(t, p)


@cython.cfunc
@cython.nogil
@cython.exceptval(check=False)
def _figure_eight(t: cython.double, p: FigureEightParams) -> State7:
    sx, cx = sin(t / p.T_x), cos(t / p.T_x)
    sy, cy = sin(t / p.T_y), cos(t / p.T_y)
    x1, y1 = p.A_x / p.T_x * cx, p.A_y / p.T_y * cy              # first derivatives
    x2, y2 = -p.A_x / p.T_x ** 2 * sx, -p.A_y / p.T_y ** 2 * sy  # second
    x3, y3 = -p.A_x / p.T_x ** 3 * cx, -p.A_y / p.T_y ** 3 * cy  # third
    speed2 = x1 * x1 + y1 * y1
    v_d = sqrt(speed2)
    num = y2 * x1 - x2 * y1
    omega_d = num / speed2
    dspeed2 = 2.0 * (x1 * x2 + y1 * y2)
    dv_d = 0.5 * dspeed2 / v_d
    dnum = y3 * x1 - x3 * y1
    domega_d = (dnum * speed2 - num * dspeed2) / (speed2 * speed2)
    return (p.A_x * sx, p.A_y * sy, atan2(y1, x1), v_d, omega_d, dv_d, domega_d)


@cython.ccall
@cython.nogil
@cython.exceptval(check=False)
def unwrap_near(angle: cython.double, previous: cython.double) -> cython.double:
    """``angle + 2 pi k`` closest to ``previous`` (a continuous heading from a wrapped one):
    ``k`` rounded half to even, as Python's ``round`` (C's ``rint`` compiled)."""
    if cython.compiled:
        return angle + TWO_PI * rint((previous - angle) / TWO_PI)
    return angle + TWO_PI * round((previous - angle) / TWO_PI)
