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

import bisect
import csv
import math
import re
from dataclasses import replace
from pathlib import Path

from .fmu.interface import FMUInterface, Variable
from .fmu.instance import _FFI, RealBuffers
from .fmu.types import TYPES, value_problem

#: the largest table read (a recorded log of a few hundred thousand rows is a few MB)
MAX_TABLE_BYTES = 256 << 20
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
    """A table file's contents: the times, each column's cells and what they can be."""

    def __init__(self, times, columns: dict, kinds: dict):
        self.times, self.columns, self.kinds = times, columns, kinds
        #: columns whose type an input they feed has fixed
        self.narrowed: set = set()


def read_table(path) -> FMUInterface:
    """The table at ``path`` as the interface of a block with one output per column (their
    types as the cells allow; :func:`typed_for` narrows them to the inputs they feed)."""
    path = Path(path)
    try:
        if path.stat().st_size > MAX_TABLE_BYTES:
            raise TableError(f"{path}: more than {MAX_TABLE_BYTES >> 20} MiB")
        with open(path, newline="", encoding="utf-8-sig") as f:
            rows = list(csv.reader(f))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise TableError(f"{path}: cannot be read as a CSV table ({exc})") from None
    header = [h.strip() for h in rows[0]] if rows else []
    if not header or header[0] != "time" or len(header) < 2:
        raise TableError(f"{path}: the first row must name the columns, time first "
                         "(time,name,...)")
    for name in header[1:]:
        if not _NAME.match(name) or header.count(name) > 1:
            raise TableError(f"{path}: column {name!r} is not a port name (letters, digits, "
                             "_ and ., not starting with a digit, each name once)")
    data = [r for r in rows[1:] if any(c.strip() for c in r)]
    times = _times(path, data, len(header))
    cells = dict(zip(header[1:], list(zip(*data))[1:]))
    kinds = {name: _kind(column) for name, column in cells.items()}
    variables = {}
    for j, name in enumerate(header[1:], start=1):
        vtype = TYPES[{"str": "String", "bool": "Boolean"}.get(kinds[name], "Float64")]
        variables[name] = Variable(name, j, "output", vtype.name, None,
                                   f"column {j + 1} of {path.name}", None, (), True, vtype)
    iface = FMUInterface(path, path.name, "", f"table {path.name}", variables, None, RUNTIME,
                         fmi_version="table", model_identifier=path.stem)
    iface.table = TableData(times, cells, kinds)
    return iface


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
    for i, cell in enumerate(data.columns[column], start=2):
        value = _parse(want, cell)
        if want.kind == "bool" and cell.strip().lower() not in ("true", "false", "0", "1"):
            return f"{where}, row {i}: {cell!r} is not true, false, 0 or 1 ({want.name})"
        problem = None if want.kind in ("bool", "str") else value_problem(want, value)
        if problem:
            return f"{where}, row {i}: {cell} {problem.replace(' parameter', '')}"
    data.narrowed.add(column)
    iface.variables[column] = replace(var, type=want.name, vtype=want)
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
        for column, cells in data.columns.items():
            var = interface.variables[column]
            self.values[var.vr] = (var.vtype, [_parse(var.vtype, c) for c in cells])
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
        i = bisect.bisect_right(times, t + eps) - 1
        if i < 0:
            return values[0]
        if i >= len(times) - 1 or vtype.kind != "float" or abs(t - times[i]) <= eps:
            return values[i]
        t0, t1 = times[i], times[i + 1]
        return values[i] + (values[i + 1] - values[i]) * (t - t0) / (t1 - t0)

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
