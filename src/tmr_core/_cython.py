"""The names of Cython's pure-Python mode, doing nothing: what ``import cython`` gives the core
where Cython is not installed (every FMU in a host, the pure-Python fallback).

The core's modules are plain Python.  Their annotations (``cython.double``, the ``State5``
typedefs) and decorators (``@cython.cfunc``, ``@cython.ccall``, ``@cython.cclass``) tell
Cython, which compiles the same files into extension modules (:mod:`tmr_cosim.core_build`),
where the floats may stay unboxed; here, and under Cython's own pure-Python ``cython`` module,
they are no-ops, so the source runs unchanged.
"""
from __future__ import annotations

import dataclasses as _dataclasses


def _identity(f=None, *args, **kwargs):
    if f is None or not callable(f):  # used with arguments: @cython.exceptval(-1)
        return _identity
    return f


class _Namespace:
    dataclass = staticmethod(_dataclasses.dataclass)
    field = staticmethod(_dataclasses.field)


class _Cython:
    """The subset of Cython's ``cython`` module the core uses."""

    compiled = False
    double = float
    int = int
    bint = bool
    dataclasses = _Namespace()
    cfunc = ccall = inline = cclass = final = nogil = staticmethod(_identity)
    exceptval = locals = cdivision = staticmethod(_identity)

    @staticmethod
    def typedef(t):
        return t

    @staticmethod
    def cast(t, value):
        return t(value)

    @staticmethod
    def declare(t, value=None):  # a C variable compiled; the value itself here
        return value

    @staticmethod
    def pointer(t):  # a C array of records compiled; a tuple of them here
        return tuple


cython = _Cython()
