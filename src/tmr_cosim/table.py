"""A table of values as a block: ``[blocks.log] table = "inputs.csv"``.

The CSV file's first column is ``time`` (s, not decreasing; two rows at one time are a step
change: from that time on the second row holds), every other column an output of the block,
named as in the header.  A column's type is that of the inputs it feeds: into a Float64 (FMI
2.0 Real) input it is a float, **interpolated linearly** between rows; into an integer,
Boolean or String input it is of that type and **held** from its row to the next, as fmpy's
``Input`` does.  Unconnected columns are floats where every cell is a number, else held text.
Before the first row the first is held, after the last row the last one (``validate`` says so
where the run is longer than the table).

At run time a table block is an instance like an FMU's (:class:`TableInstance`): the stepping
kernel calls its ``fmi2DoStep`` and ``fmi2GetReal`` as cffi callbacks, so a table feeds FMI
2.0 and 3.0 FMUs under every algorithm.  Under Gauss-Seidel it steps first, so an input it
feeds sees its value at the end of each step (t_k+1), or, into an FMU that interpolates its
inputs, the line from t_k to t_k+1; under Jacobi its value at t_k, which is what fmpy's
``simulate_fmu(input=...)`` sets before each ``doStep``.
"""
from __future__ import annotations

import csv
import math
import re
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np

from .fmu.interface import FMUInterface, Variable
from .fmu.instance import _FFI, RealBuffers
from .fmu.types import TYPES, value_problem

#: the largest table read: 500 MiB of numbers validate in 12 s and 0.5 GB, run in 0.8 GB
#: (benchmarks/bench_table.py); a log of a few hundred thousand rows is a few MB
MAX_TABLE_BYTES = 512 << 20
#: the longest header line read by numpy's path (a longer one: the csv path)
MAX_HEADER = 1 << 20
_NAME = re.compile(r"^[A-Za-z_][\w.]*$")
RUNTIME = "table"


class TableError(ValueError):
    """A table file that cannot be a block; the message names the file, the row and the
    column."""


def _kind(cells) -> str:
    """What every cell of a column can be: "int" (digits: a float or an integer), "float",
    "bool" (true/false: a Boolean) or "str"."""
    low = [c.strip().lower() for c in cells]
    if all(c in ("true", "false") for c in low):
        return "bool"
    if all(c.lstrip("+-").isdigit() for c in low):
        return "int"
    try:
        for c in low:
            float(c)
    except ValueError:
        return "str"
    return "float"


class TableData:
    """A table file's contents: the times, each column's cells (``cells``: text, read by the
    csv module) or numbers (``numbers``: float64 arrays, for a table of plain numbers, read by
    numpy) and what they can be."""

    def __init__(self, path, times, columns: dict, kinds: dict, numbers: dict | None = None):
        self.path, self.times, self.kinds = path, np.asarray(times, dtype=float), kinds
        self.columns, self.numbers = columns, numbers or {}
        #: columns whose type an input they feed has fixed
        self.narrowed: set = set()

    def cells(self, name: str):
        """Column ``name``'s cells as text (a table read as numbers is read again as text,
        for the few uses that need its cells as written: a String input, a message)."""
        if name not in self.columns:
            self.columns = _read_cells(self.path)[2]
        return self.columns[name]


def read_table(path) -> FMUInterface:
    """The table at ``path`` as the interface of a block with one output per column (their
    types as the cells allow; :func:`typed_for` narrows them to the inputs they feed).  A
    table of plain numbers (no quotes, every cell a number) is read by numpy into arrays; any
    other, or one numpy does not take, by the csv module, which also names what is wrong."""
    path = Path(path)
    try:
        if path.stat().st_size > MAX_TABLE_BYTES:
            raise TableError(f"{path}: more than {MAX_TABLE_BYTES >> 20} MiB")
        header, offset = _header(path)
        data = _read_numbers(path, header, offset) if header else None
        if data is None:
            header, times, cells = _read_cells(path)
            data = TableData(path, times, cells,
                             {name: _kind(column) for name, column in cells.items()})
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise TableError(f"{path}: cannot be read as a CSV table ({exc})") from None
    variables = {}
    for j, name in enumerate(header[1:], start=1):
        vtype = TYPES[{"str": "String", "bool": "Boolean"}.get(data.kinds[name], "Float64")]
        variables[name] = Variable(name, j, "output", vtype.name, None,
                                   f"column {j + 1} of {path.name}", None, (), True, vtype)
    iface = FMUInterface(path, path.name, "", f"table {path.name}", variables, None, RUNTIME,
                         fmi_version="table", model_identifier=path.stem)
    iface.table = data
    return iface


def _checked_header(path, row) -> list:
    header = [h.strip() for h in row]
    if not header or header[0] != "time" or len(header) < 2:
        raise TableError(f"{path}: the first row must name the columns, time first "
                         "(time,name,...)")
    for name in header[1:]:
        if not _NAME.match(name) or header.count(name) > 1:
            raise TableError(f"{path}: column {name!r} is not a port name (letters, digits, "
                             "_ and ., not starting with a digit, each name once)")
    return header


def _header(path) -> tuple[list, int]:
    """The checked header and the byte offset of the first row under it; ``(None, -1)`` where
    only the csv module can read the header (one that spans lines)."""
    with open(path, "rb") as f:
        first = f.readline(MAX_HEADER + 1)
    text = first.decode("utf-8-sig")
    row = next(csv.reader([text]), []) if len(first) <= MAX_HEADER and \
        first.endswith(b"\n") else None
    if row is None or "\n" in "".join(row):  # a header over lines: the csv path reads it
        return None, -1
    return _checked_header(path, row), len(first)


def _read_cells(path) -> tuple[list, list, dict]:
    """``(header, times, {column: cells})`` by the csv module: any table, its errors named by
    row and column."""
    with open(path, newline="", encoding="utf-8-sig") as f:
        rows = list(csv.reader(f))
    header = _checked_header(path, rows[0] if rows else [])
    data = [r for r in rows[1:] if any(c.strip() for c in r)]
    times = _times(path, data, len(header))
    return header, times, dict(zip(header[1:], list(zip(*data))[1:]))


def _read_numbers(path, header: list, offset: int) -> TableData | None:
    """The table by numpy where every cell is a plain number and the times are finite and
    do not decrease; None where not (the csv path then reads it and says what is wrong)."""
    with open(path, encoding="utf-8-sig", newline="") as f:  # text: numpy reads a binary
        f.readline()                                           # file whole, at 10x its size
        start = f.tell()
        if '"' in f.read(1 << 16):  # quoted cells (a cheap first look; numpy refuses the rest)
            return None
        f.seek(start)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("error")  # numpy's "Empty input file": the csv path
                values = np.loadtxt(f, delimiter=",", comments=None, dtype=np.float64, ndmin=2)
        except (ValueError, UserWarning):
            return None
    if values.shape[0] == 0 or values.shape[1] != len(header):
        return None
    times = values[:, 0]
    if not np.isfinite(times).all() or (np.diff(times) < 0).any():
        return None
    integer = _integer_columns(path, offset, len(header))
    if any(integer[j] and np.abs(values[:, j]).max() >= 2**53 for j in range(len(header))):
        return None  # integers a double does not hold exactly: read as text
    names = header[1:]
    return TableData(path, times.copy(), {},
                     {n: "int" if integer[j] else "float" for j, n in enumerate(names, 1)},
                     {n: np.ascontiguousarray(values[:, j]) for j, n in enumerate(names, 1)})


#: the bytes of a cell of digits (with a sign and blanks), and the separators
_INTEGER_BYTES = np.zeros(256, dtype=bool)
_INTEGER_BYTES[list(b"0123456789+- \t\r,\n")] = True


def _integer_columns(path, offset: int, width: int) -> np.ndarray:
    """Which columns hold digits only in every cell (what :func:`_kind` calls "int"), read in
    chunks of whole lines."""
    integer = np.ones(width, dtype=bool)
    with open(path, "rb") as f:
        f.seek(offset)
        rest = b""
        while integer.any():
            chunk = f.read(1 << 20)
            if not chunk:
                _mark_non_integers(rest + b"\n", integer)
                break
            chunk = rest + chunk
            cut = chunk.rfind(b"\n") + 1
            _mark_non_integers(chunk[:cut], integer)
            rest = chunk[cut:]
    return integer


def _mark_non_integers(chunk: bytes, integer: np.ndarray) -> None:
    """Clear ``integer`` for the columns of ``chunk`` (whole lines) with a byte that is not
    a digit, a sign or a blank: its column is the number of commas before it on its line."""
    b = np.frombuffer(chunk, dtype=np.uint8)
    bad = np.flatnonzero(~_INTEGER_BYTES[b])
    if bad.size == 0:
        return
    commas = np.cumsum(b == ord(","), dtype=np.int32)
    newlines = np.flatnonzero(b == ord("\n"))
    before_line = np.concatenate(([0], commas[newlines]))[np.searchsorted(newlines, bad)]
    integer[np.unique(commas[bad] - before_line)] = False


def _times(path, data, width) -> list:
    times = []
    for i, row in enumerate(data, start=2):
        if len(row) != width:
            raise TableError(f"{path}: row {i} has {len(row)} cells, the header {width}")
        try:
            t = float(row[0])
        except ValueError:
            raise TableError(f"{path}: row {i}: time {row[0]!r} is not a number") from None
        if not math.isfinite(t):
            raise TableError(f"{path}: row {i}: time {row[0]!r} is not finite")
        if times and t < times[-1]:
            raise TableError(f"{path}: row {i}: time {t!r} is before the row above "
                             f"({times[-1]!r}): the time column must not decrease")
        times.append(t)
    if not times:
        raise TableError(f"{path}: no rows under the header")
    return times


#: the column kinds each kind of input takes
_TAKES = {"float": ("int", "float"), "int": ("int",), "bool": ("bool", "int"),
          "str": ("int", "float", "bool", "str")}


def typed_for(iface: FMUInterface, column: str, target: Variable) -> str | None:
    """Narrow a table column to the type of the input ``target`` it feeds (in place); None, or
    why it cannot feed it."""
    data = iface.table
    var, want, kind = iface.variables[column], target.vtype, data.kinds[column]
    where = f"column {column} of {iface.path.name}"
    if want is None:
        return None  # the connection check says why
    if kind not in _TAKES[want.kind]:
        return f"{where} holds {kind} values; it cannot feed the {want.name} input"
    if column in data.narrowed and var.vtype.canonical != want.canonical:
        return f"{where} feeds inputs of two types ({var.vtype.name} and {want.name})"
    if not _numbers_fit(data.numbers.get(column), want):
        problem = _cell_problem(data.cells(column), want, where)
        if problem:
            return problem
    data.narrowed.add(column)
    iface.variables[column] = replace(var, type=want.name, vtype=want)
    return None


def _numbers_fit(numbers, want) -> bool:
    """Whether a column read as numbers fits a ``want`` input as a whole (a float input: no
    NaN, within a Float32's range; an integer one: within its range); False where that
    cannot be told from the numbers (then each cell is checked, and the first that does not
    fit named)."""
    if numbers is None or want.kind not in ("float", "int"):
        return False
    if want.kind == "int":
        lo, hi = want.limits
        return bool(lo <= numbers.min() and numbers.max() <= hi)
    if np.isnan(numbers).any():
        return False
    finite = numbers[np.isfinite(numbers)]
    return want.canonical != "Float32" or not finite.size or \
        bool(np.abs(finite).max() <= want.limits[0])


def _cell_problem(cells, want, where) -> str | None:
    """The first cell of a column that cannot be a value of ``want``, said by its row."""
    for i, cell in enumerate(cells, start=2):
        value = _parse(want, cell)
        if want.kind == "bool" and cell.strip().lower() not in ("true", "false", "0", "1"):
            return f"{where}, row {i}: {cell!r} is not true, false, 0 or 1 ({want.name})"
        problem = None if want.kind in ("bool", "str") else value_problem(want, value)
        if problem:
            return f"{where}, row {i}: {cell} {problem.replace(' parameter', '')}"
    return None


class TableInstance:
    """A table block at run time: the protocol of :class:`~tmr_cosim.fmu.FMUInstance`, with
    fmi2DoStep, fmi2GetReal and fmi2SetReal as cffi callbacks for the stepping kernel."""

    fmi3 = False
    F = {"set": "fmi2SetReal", "get": "fmi2GetReal", "step": "fmi2DoStep",
         "instantiate": "table"}

    def __init__(self, name: str, interface: FMUInterface):
        self.name, self.interface = name, interface
        self.log: list = []
        self.time = 0.0
        data = interface.table
        self.times = data.times
        self.values = {}  # value reference -> (VarType, the column's values)
        for column in data.kinds:
            var = interface.variables[column]
            self.values[var.vr] = (var.vtype, _values(data, column, var.vtype))
        # a failure inside a callback returns fmi2Error (3) to the kernel
        self._get_cb = _FFI.callback("int(void *, const unsigned int *, size_t, double *)",
                                     self._c_get_real, error=3)
        self._step_cb = _FFI.callback("int(void *, double, double, int)", self._c_do_step,
                                      error=3)
        self._set_cb = _FFI.callback("int(void *, const unsigned int *, size_t, "
                                     "const double *)", lambda *a: 3, error=3)
        self._set_real, self._get_real, self._do_step, self._set_derivs = \
            self._set_cb, self._get_cb, self._step_cb, None
        self.component = _FFI.NULL

    # ------------------------------------------------------------- values
    def value(self, vr: int, t: float):
        """Column ``vr`` at time ``t``: linear between rows for floats, else held.  A time
        within 1e-12 (relative) of a row's is that row's (``t + h`` is not always the next
        grid point ``t_0 + (k+1) h`` to the last bit): its values exactly."""
        vtype, values = self.values[vr]
        times = self.times
        eps = 1e-12 * max(1.0, abs(t))
        i = int(np.searchsorted(times, t + eps, side="right")) - 1
        if i < 0 or i >= len(times) - 1 or vtype.kind != "float" or abs(t - times[i]) <= eps:
            i = max(i, 0)  # before the first row: the first one
            return values[i] if vtype.kind != "float" else float(values[i])
        t0, t1, v0, v1 = float(times[i]), float(times[i + 1]), float(values[i]), \
            float(values[i + 1])
        return v0 + (v1 - v0) * (t - t0) / (t1 - t0)

    def _c_get_real(self, c, vrs, n, out):
        for j in range(n):
            out[j] = self.value(vrs[j], self.time)
        return 0

    def _c_do_step(self, c, t, h, flag):
        self.time = t + h
        return 0

    # ---------------------------------------------------- the FMU protocol
    def setup(self, start, stop=None):
        self.time = start

    def set_parameters(self, values):
        pass

    def enter_initialization(self):
        pass

    def exit_initialization(self):
        pass

    def real_buffers(self, names) -> RealBuffers:
        return RealBuffers([self.interface.variables[p].vr for p in names])

    def get(self, buffers):
        for j in range(buffers.n):
            buffers.view[j] = self.value(buffers.vrs[j], self.time)
        return buffers.view

    def set(self, buffers):
        raise RuntimeError(f"{self.name}: a table block has no inputs")

    def get_values(self, vtype, vrs) -> list:
        return [self.value(vr, self.time) for vr in vrs]

    def set_values(self, vtype, vrs, values):
        raise RuntimeError(f"{self.name}: a table block has no inputs")

    def do_step(self, t, h):
        self.time = t + h

    def check(self, function, t, status):
        pass

    def get_state(self):
        return self.time

    def set_state(self, state):
        self.time = state

    def free_state(self, state):
        pass

    def terminated_at(self):
        return None

    def terminate(self):
        pass

    def free(self):
        self._set_real = self._get_real = self._do_step = None


def _values(data: TableData, column: str, vtype):
    """A column's values for an output of ``vtype``: floats (numpy's array of a table read as
    numbers: the same doubles as ``float`` of its cells), integers, Booleans or text."""
    numbers = data.numbers.get(column)
    if numbers is not None and vtype.kind == "float":
        return numbers
    if numbers is not None and vtype.kind == "int":
        return numbers.astype(np.int64).tolist()
    return [_parse(vtype, c) for c in data.cells(column)]


def _parse(vtype, cell: str):
    text = cell.strip()
    if vtype.kind == "float":
        return float(text)
    if vtype.kind == "int":
        return int(text)
    if vtype.kind == "bool":
        return text.lower() in ("true", "1")
    return cell  # text as it is


__all__ = ["TableError", "TableInstance", "read_table", "typed_for"]
