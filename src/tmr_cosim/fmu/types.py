"""The FMI variable types, declared once (:data:`TYPES`): what each is called in FMI 2.0 and
FMI 3.0, how a value of it is checked, written to results.csv and read back, its numpy field
and its SSP type.

A connection joins two variables of the same *kind* (:attr:`VarType.canonical`): FMI 2.0's
Real is FMI 3.0's Float64, its Integer FMI 3.0's Int32; Float32 is not Float64 and Int32 is not
Int64 (a connection between them would round or overflow: refused, as OMSimulator refuses it).
Real and Float values are numbers (floats), the integer types Python ints within their range,
Boolean ``True``/``False``, String text; an Enumeration is an integer of its declared type.
"""
from __future__ import annotations

import math
import numbers
from dataclasses import dataclass


@dataclass(frozen=True)
class VarType:
    #: the name in the model description (``Real``, ``Float64``, ``Int8``, ...)
    name: str
    #: what its values are: "float", "int", "bool" or "str"
    kind: str
    #: the FMI 3.0 name of the same type (a connection joins equal ones)
    canonical: str
    #: for integers: (lowest, highest); for floats: the largest magnitude
    limits: tuple = ()
    #: the numpy field of a recorded column
    dtype: str = "f8"
    #: the SSP (ssc:) type
    ssc: str = "Real"


def _int(name, bits, signed, canonical=None, ssc="Integer"):
    lo, hi = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if signed else (0, (1 << bits) - 1)
    dtype = f"{'i' if signed else 'u'}{bits // 8}"
    return VarType(name, "int", canonical or name, (lo, hi), dtype, ssc)


_F32 = 3.4028234663852886e38
TYPES = {t.name: t for t in (
    VarType("Real", "float", "Float64", (math.inf,)),
    VarType("Float64", "float", "Float64", (math.inf,)),
    VarType("Float32", "float", "Float32", (_F32,), "f4"),
    _int("Integer", 32, True, "Int32"),
    _int("Int8", 8, True), _int("UInt8", 8, False),
    _int("Int16", 16, True), _int("UInt16", 16, False),
    _int("Int32", 32, True), _int("UInt32", 32, False),
    _int("Int64", 64, True), _int("UInt64", 64, False),
    VarType("Boolean", "bool", "Boolean", (), "?", "Boolean"),
    VarType("String", "str", "String", (), "O", "String"),
)}
#: FMI 2.0's Enumeration is an int32, FMI 3.0's an int64 (both named by their declared type)
ENUMERATIONS = {"2": _int("Enumeration", 32, True, "Enumeration", "Enumeration"),
                "3": _int("Enumeration", 64, True, "Enumeration", "Enumeration")}
#: types a port, parameter or recorded column cannot have here, and why
UNSUPPORTED = {"Binary": "Binary variables are not supported (no port, parameter or column "
                         "of this tool carries bytes)",
               "Clock": "Clock variables need Scheduled Execution or Event Mode, which this "
                        "master does not use"}


def var_type(name: str, fmi_version: str = "2") -> VarType | None:
    """The :class:`VarType` of a model description's type name, or None (unsupported)."""
    if name == "Enumeration":
        return ENUMERATIONS[fmi_version[:1] if fmi_version[:1] in ENUMERATIONS else "2"]
    return TYPES.get(name)


def value_problem(t: VarType, value) -> str | None:
    """Why ``value`` cannot be a value of type ``t``, or None.  Numbers are numbers whatever
    their Python type (numpy's, ``Decimal``, ``Fraction``); ``True`` is not a number."""
    what = f"({t.name} parameter)"
    if t.kind == "bool":
        return None if _is_bool(value) else f"is not true or false {what}"
    if t.kind == "str":
        return None if isinstance(value, str) else f"is not a string {what}"
    if _is_bool(value) or not isinstance(value, numbers.Number) or \
            isinstance(value, numbers.Complex) and not isinstance(value, numbers.Real):
        return (f"is not a number {what}" if t.kind == "float"
                else f"is not an integer {what}")
    if t.kind == "int":
        if not isinstance(value, numbers.Integral):
            return f"is not an integer {what}"
        lo, hi = t.limits
        if not lo <= int(value) <= hi:
            bits = {"Integer": "a 32-bit Integer"}.get(t.name, f"an {t.name}")
            return f"is out of the range of {bits} parameter ({lo} to {hi})"
        return None
    try:
        number = float(value)
    except OverflowError:
        return f"is too large for a double {what}"
    if number != number:  # a NaN would make every value computed from it one
        return f"is NaN, not a number {what}"
    if t.canonical == "Float32" and math.isfinite(number) and abs(number) > t.limits[0]:
        return f"is too large for a Float32 {what}"
    return None


def _is_bool(value) -> bool:
    return isinstance(value, bool) or type(value).__name__ == "bool_"


def coerce(t: VarType, value):
    """A value that passed :func:`value_problem` as the Python value FMI calls take."""
    if t.kind == "float":
        return float(value)
    if t.kind == "int":
        return int(value)
    if t.kind == "bool":
        return bool(value)
    return str(value)


def from_text(t: VarType, text: str | None):
    """A start value or a CSV cell (text) as the value of ``t``; None stays None."""
    if text is None or not isinstance(text, str):
        return text
    try:
        if t.kind == "float":
            return float(text)
        if t.kind == "int":
            return int(text)
        if t.kind == "bool":
            return text.strip().lower() in ("true", "1")
    except ValueError:
        pass
    return text


def csv_cell(t: VarType, value) -> str:
    """A value as results.csv holds it: floats as ``repr`` (read back to the same bits),
    integers in digits, Booleans ``true``/``false``, strings quoted where they must be."""
    if t.kind == "float":
        return repr(float(value))
    if t.kind == "int":
        return str(int(value))
    if t.kind == "bool":
        return "true" if value else "false"
    text = str(value)
    if any(ch in text for ch in ',"\n\r') or text != text.strip():
        return '"' + text.replace('"', '""') + '"'
    return text
