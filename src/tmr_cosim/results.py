"""Results files: CSV with a quoted header (``"time","robot.x",...``), as fmpy writes them.

:func:`read_results` gives a structured numpy array with ``time`` first; fmpy's
``fmpy.util.read_csv`` reads the same files.  Float64 columns are floats (``f8``); a column of
integers is ``i8`` (``u8`` past int64), of ``true``/``false`` bool, of text an object column
of str (results.csv quotes a string where it holds a comma, a quote, a line break or
leading or trailing blanks, with a quote inside written twice, as the csv module reads it; a
row may then span lines).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np


def read_results(path, columns=None, max_rows: int | None = None) -> np.ndarray:
    """The results file at ``path`` as a structured array (``time``, then ``block.port``).

    ``columns``: read only these (``time`` is always read).  ``max_rows``: keep every n-th row
    (and the last) so that at most about ``max_rows`` are held: memory stays bounded whatever
    the output interval of the run.
    """
    path = Path(path)
    names, n_rows, last = _scan(path)
    if n_rows and (not last.endswith("\n") or last.count('"') % 2 or
                   _fields(last) != len(names)):
        import warnings

        warnings.warn(f"{path}: the last line is incomplete ({_fields(last)} of "
                      f"{len(names)} fields; the run was cut short) and is skipped",
                      stacklevel=2)
        n_rows -= 1
    if columns is not None:
        missing = [c for c in columns if c not in names]
        if missing:
            raise ValueError(f"{path}: no column(s) {', '.join(missing)}")
        wanted = ["time"] + [c for c in columns if c != "time"]
    else:
        wanted = names
    use = [names.index(c) for c in wanted]
    stride = max(1, -(-n_rows // max_rows)) if max_rows else 1

    def lines():
        with open(path, newline="") as f:
            f.readline()
            for i, line in enumerate(records(f)):
                if i >= n_rows:  # the torn last line
                    break
                if i % stride == 0 or i == n_rows - 1:
                    yield line

    if n_rows and not _all_floats(first_line(path), use):
        return _typed(lines(), wanted, use)
    data = np.loadtxt(lines(), delimiter=",", usecols=use, ndmin=2) if n_rows else \
        np.empty((0, len(use)))
    out = np.empty(len(data), dtype=[(n, "f8") for n in wanted])
    for i, n in enumerate(wanted):
        out[n] = data[:, i]
    return out


def _scan(path: Path) -> tuple[list, int, str]:
    """``(the column names, the number of data lines, the last line)`` of a results file, or
    a one-line ``ValueError`` where it is none."""
    _regular(path)
    try:
        with open(path, newline="") as f:
            header = f.readline(MAX_HEADER + 1)
            if len(header) > MAX_HEADER:
                raise ValueError(f"{path}: not a results file of this tool (a first line of "
                                 f"more than {MAX_HEADER} characters)")
            header = header.strip()
            n_rows = 0
            last = ""
            for last in records(f):
                n_rows += 1
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a results file of this tool (not text)") from None
    if not header:
        raise ValueError(f"{path}: empty results file")
    names = [n.strip().strip('"') for n in header.split(",")]
    if names[0] != "time" or len(names) < 2:
        raise ValueError(f"{path}: not a results file of this tool (its header does not start "
                         "with \"time\" and block.port columns)")
    return names, n_rows, last


#: the longest header a results file may have (10 000 columns of long names)
MAX_HEADER = 10**6


def _regular(path: Path) -> None:
    """A results file is a regular file: a FIFO or a device (``/dev/zero``) would be read for
    ever."""
    import os
    import stat

    st = os.stat(path)  # FileNotFoundError: one line in the CLI
    if not stat.S_ISREG(st.st_mode):
        raise ValueError(f"{path}: not a regular file (a folder, a FIFO or a device); give a "
                         "results.csv")


def first_line(path) -> str:
    """The first data row of a results file."""
    with open(path, newline="") as f:
        f.readline()
        return next(records(f), "")


def records(f):
    """The rows of an open results file from where it is: a row is one line, or several
    where a quoted string holds a line break (the quotes of a row are balanced: a quote
    inside a string is written twice); a last row with a string left open is given as it is
    (a torn row)."""
    pending = ""
    for line in f:
        if pending or '"' in line:
            pending += line
            if pending.count('"') % 2:  # within a quoted string: the row goes on
                continue
            line, pending = pending, ""
        yield line
    if pending:
        yield pending


def _fields(row: str) -> int:
    """The number of cells in a row, quoted commas not counted."""
    if '"' not in row:
        return row.count(",") + 1
    import csv

    return len(next(csv.reader([row]), []))


def _all_floats(line: str, use) -> bool:
    """Whether the row's cells at ``use`` are all floats as this tool writes them (``repr`` of
    a float: a point, an exponent, inf or nan); an Integer, Boolean or String column (or a
    foreign file's integers) takes the typed reader."""
    if '"' in line:
        return False
    cells = line.rstrip("\n").split(",")
    for i in use:
        cell = cells[i].strip().lower() if i < len(cells) else ""
        if not any(ch in cell for ch in ".en") or cell in ("true", "false"):
            return False
        try:
            float(cell)
        except ValueError:
            return False
    return True


def _typed(lines, wanted, use) -> np.ndarray:
    """The typed reader: each column's type from all its cells (Boolean: true/false; integer:
    digits only; float: any number; else text), with the csv module's quoting."""
    import csv

    rows = [[row[i] for i in use] for row in csv.reader(lines)]
    columns = list(zip(*rows)) if rows else [()] * len(use)
    fields, values = [], []
    for name, cells in zip(wanted, columns):
        dtype, parsed = _column(cells)
        fields.append((name, dtype))
        values.append(parsed)
    out = np.empty(len(rows), dtype=fields)
    for (name, _), parsed in zip(fields, values):
        out[name] = parsed
    return out


def _column(cells):
    low = [c.strip().lower() for c in cells]
    if low and all(c in ("true", "false") for c in low):
        return "?", [c == "true" for c in low]
    try:
        if low and all(c.lstrip("+-").isdigit() for c in low):
            numbers = [int(c) for c in low]
            if all(-2**63 <= n < 2**63 for n in numbers):
                return "i8", numbers
            if all(0 <= n < 2**64 for n in numbers):
                return "u8", numbers
        return "f8", [float(c) for c in low]
    except ValueError:
        return "O", list(cells)


def integrals(t: np.ndarray, e: np.ndarray) -> tuple[float, float]:
    """``(int |e| dt, int t |e| dt)`` by the trapezoidal rule on the recorded grid."""
    a = np.abs(e)
    return float(np.trapezoid(a, t)), float(np.trapezoid(t * a, t))
