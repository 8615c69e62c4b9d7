"""A block's variables, declared: :class:`Var` records (``param``, ``inp``, ``out``) with
their units (:data:`UNITS`, the SI base-unit exponents the model description writes), their
checks and their output dependencies.  :mod:`tmr_core.slave` registers them with PythonFMU."""
from __future__ import annotations

from dataclasses import dataclass

from .params import CHECKS

#: SI base-unit exponents of every unit the blocks use (FMI 2.0 ``BaseUnit`` attributes).
UNITS = {
    "m": {"m": 1},
    "s": {"s": 1},
    "rad": {"rad": 1},
    "kg": {"kg": 1},
    "m/s": {"m": 1, "s": -1},
    "rad/s": {"rad": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "rad/s2": {"rad": 1, "s": -2},
    "m/s3": {"m": 1, "s": -3},
    "rad/s3": {"rad": 1, "s": -3},
    "kg.m2": {"kg": 1, "m": 2},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "N.m/s": {"kg": 1, "m": 2, "s": -3},
    "N/s": {"kg": 1, "m": 1, "s": -3},
    "1/s": {"s": -1},
    "1/m": {"m": -1},
    "1/m2": {"m": -2},
}

PARAMETER, INPUT, OUTPUT = "parameter", "input", "output"


@dataclass(frozen=True)
class Var:
    """One FMI variable of a block.

    ``depends``: for an output, the inputs it depends on directly (feedthrough); empty for an
    output of the state.  ``init_depends``: further parameters and inputs it depends on in
    Initialization Mode (for ``InitialUnknowns``).  ``check``: for a parameter, a key of
    :data:`tmr_core.params.CHECKS`.
    """

    name: str
    causality: str
    unit: str = ""
    description: str = ""
    start: float = 0.0
    type: str = "Real"
    check: str = "finite"
    depends: tuple = ()
    init_depends: tuple = ()

    def __post_init__(self):
        if self.unit and self.unit not in UNITS:
            raise ValueError(f"variable {self.name}: unit {self.unit!r} is not in UNITS")
        if self.check not in CHECKS:
            raise ValueError(f"variable {self.name}: check {self.check!r} is not in CHECKS")
        if not self.description:
            raise ValueError(f"variable {self.name} has no description")


def param(name, start, unit, description, check="finite", type="Real"):
    return Var(name, PARAMETER, unit, description, start, type, check)


def inp(name, unit, description, start=0.0):
    return Var(name, INPUT, unit, description, start)


def out(name, unit, description, depends=(), init_depends=()):
    return Var(name, OUTPUT, unit, description, 0.0, depends=tuple(depends),
               init_depends=tuple(init_depends))
