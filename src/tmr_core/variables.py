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

#: the symbols a block's own unit may be made of: FMI's base units, and the derived SI units
#: of a tracked robot's world, in them
SYMBOLS = {"m": {"m": 1}, "s": {"s": 1}, "kg": {"kg": 1}, "rad": {"rad": 1}, "A": {"A": 1},
           "K": {"K": 1}, "mol": {"mol": 1}, "cd": {"cd": 1},
           "N": {"kg": 1, "m": 1, "s": -2}, "J": {"kg": 1, "m": 2, "s": -2},
           "W": {"kg": 1, "m": 2, "s": -3}, "V": {"kg": 1, "m": 2, "s": -3, "A": -1},
           "Hz": {"s": -1}}
UNIT_SYNTAX = ("symbols joined by '.', each with an integer exponent, over at most one '/' "
               "('kg.m2/s3', '1/s2', 'N.m/rad'); symbols: " + ", ".join(SYMBOLS))


def unit_exponents(unit: str) -> dict:
    """The SI base-unit exponents of ``unit`` (FMI's ``BaseUnit`` attributes), read from its
    symbols (:data:`UNIT_SYNTAX`); ValueError saying what cannot be read.  A block may so
    declare any unit, not only those of :data:`UNITS` (FMI's UnitDefinitions allow any)."""
    return dict(UNITS[unit]) if unit in UNITS else read_unit(unit)


def read_unit(unit: str) -> dict:
    """:func:`unit_exponents` from the symbols alone (the table not looked at)."""
    import re

    top, _, bottom = unit.partition("/")
    if "/" in bottom or not top:
        raise ValueError(f"{unit!r} has more than one '/' or nothing before it")
    out: dict = {}
    for part, sign in ((top, 1), (bottom, -1)):
        for factor in part.split(".") if part and part != "1" else []:
            m = re.fullmatch(r"([A-Za-z]+)(-?\d+)?", factor)
            if not m or m.group(1) not in SYMBOLS:
                raise ValueError(f"{unit!r}: {factor!r} is not a symbol with an exponent")
            for base, k in SYMBOLS[m.group(1)].items():
                out[base] = out.get(base, 0) + sign * k * int(m.group(2) or 1)
    return {b: k for b, k in out.items() if k}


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
            try:  # a unit of the block's own: read from its symbols, and defined from then on
                UNITS[self.unit] = unit_exponents(self.unit)
            except ValueError as exc:
                raise ValueError(f"variable {self.name}: unit {self.unit!r} cannot be read "
                                 f"({exc}): a unit is {UNIT_SYNTAX}; or add it to UNITS in "
                                 "tmr_core/variables.py") from None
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
