"""Disturbance and noise sources (paper Sect. 4 and Table 2)."""
import math

try:
    import cython
except ImportError:  # no Cython here: its annotations and decorators do nothing
    from ._cython import cython

if cython.compiled:  # the C library's functions, which Python's math calls too; the
    #                  records as C structs (mathfn.pxd)
    from cython.cimports.libc.math import cos, exp, sin
else:
    from math import cos, exp, sin

    from .mathfn import State2, State3  # noqa: F401

#: Noise kinds of the Noise block's integer parameter ``kind``.
NOISE_KINDS = ("none", "paper", "constant", "periodic", "vanishing")
PI = math.pi


@cython.ccall
@cython.nogil
@cython.exceptval(check=False)
def disturbance(t: cython.double, scale: cython.double = 1.0) -> State3:
    """``(d_x, d_y, d_theta) = scale [2 + cos(t/10) + cos(t/3), 1 + 2 sin(t/5) + cos(t), 1]``."""
    return (scale * (2.0 + cos(t / 10.0) + cos(t / 3.0)),
            scale * (1.0 + 2.0 * sin(t / 5.0) + cos(t)),
            scale * 1.0)


@cython.ccall
def noise(t: cython.double, kind: cython.int = 1) -> State2:
    """``(n_v, n_omega)`` of kind ``NOISE_KINDS[kind]``.

    - 0 none: 0
    - 1 paper: ``[0.5 cos(2 pi t) + 0.5, 0.5 exp(-t) + 0.5]``
    - 2 constant: 0.5 on both channels (Table 2, no. 1)
    - 3 periodic: ``0.5 cos(pi t)`` on both (Table 2, no. 2)
    - 4 vanishing: ``0.5 exp(-t)`` on both (Table 2, no. 3)
    """
    if not 0 <= kind < len(NOISE_KINDS):
        raise ValueError(f"noise kind {kind} is not one of 0..{len(NOISE_KINDS) - 1} "
                         f"({', '.join(NOISE_KINDS)})")
    return noise_c(t, kind)


@cython.cfunc
@cython.nogil
@cython.exceptval(check=False)
def noise_c(t: cython.double, kind: cython.int) -> State2:
    """:func:`noise` of a valid kind (no GIL needed: the blocks' C kernels call it)."""
    if kind == 1:
        return 0.5 * cos(2.0 * PI * t) + 0.5, 0.5 * exp(-t) + 0.5
    if kind == 2:
        return 0.5, 0.5
    if kind == 3:
        n = 0.5 * cos(PI * t)
        return n, n
    if kind == 4:
        n = 0.5 * exp(-t)
        return n, n
    return 0.0, 0.0
