"""The results' writers: :class:`CsvWriter` (results.csv, whole rows only: a run cut off by a
full disk or a kill leaves a file that ends on a row; never through a symbolic link) and
:class:`MemoryWriter` (the rows of a run kept in memory), and :class:`DiskFull`."""
from __future__ import annotations

import errno
import os
import time
from pathlib import Path

from .outdir import OutputError, _reason


def _mount_of(path: Path) -> str:
    p = path.resolve()
    while not os.path.ismount(p) and p != p.parent:
        p = p.parent
    return str(p)


class DiskFull(OSError):
    """The disk filled up; :attr:`message` says how far the results file goes."""

    def __init__(self, path: Path, rows: int, last_time, cause: OSError):
        self.path, self.rows, self.last_time = path, rows, last_time
        where = _mount_of(path.parent)
        upto = (f"{path} holds the rows up to t = {last_time:.9g} s" if last_time is not None
                else f"{path} holds the header only")
        why = f"no space left on {where}" if cause.errno == errno.ENOSPC else \
            f"{_reason(cause)} ({where})"
        self.message = f"{why} after {rows} rows of results; {upto}"
        super().__init__(cause.errno, self.message)


class MemoryWriter:
    """What :class:`CsvWriter` does, into memory: the rows of a run that writes no files
    (:func:`tmr_cosim.simulate` without ``out``)."""

    def __init__(self):
        self.names, self.data, self.rows, self.last_time = [], [], 0, None
        self.types = []

    def header(self, names, types=None):
        """``types``: the columns' :class:`~tmr_cosim.fmu.types.VarType` (None: Float64)."""
        self.names = list(names)
        self.types = list(types or [None] * len(self.names))

    def row(self, t, values):
        self.data.append(tuple(values))
        self.rows += 1
        self.last_time = t

    def flush(self):
        pass

    def close(self):
        pass

    def array(self):
        """The rows as a numpy structured array, ``time`` then ``block.port`` fields."""
        import numpy as np

        dtypes = [v.dtype if v is not None else "f8" for v in self.types]
        out = np.zeros(len(self.data), dtype=list(zip(self.names, dtypes)))
        if self.data:
            columns = list(zip(*self.data))
            for n, column in zip(self.names, columns):
                out[n] = column
        return out


class CsvWriter:
    """Whole rows to a file, in chunks of about ``chunk`` bytes or every ``every`` s."""

    def __init__(self, path, chunk: int = 1 << 16, every: float = 2.0):
        self.path = Path(path)
        try:  # never through a link (RunFolder refuses one; this covers a planted one)
            fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_NOFOLLOW,
                         0o644)
        except OSError as exc:
            if exc.errno == errno.ELOOP:
                raise OutputError(f"{self.path} is a symbolic link: refusing to write "
                                  "through it") from None
            raise
        self.f = os.fdopen(fd, "wb", buffering=0)
        self.chunk, self.every = chunk, every
        self.cells = None  # per-column formatting, where some column is not a float
        self.pending, self.size = [], 0
        self.pending_rows, self.pending_t = 0, None
        self.good = 0          # bytes of whole rows on disk
        self.rows = 0          # data rows on disk
        self.last_time = None  # the time of the last row on disk
        self.last_flush = time.monotonic()

    def header(self, names, types=None):
        """The header row; ``types``: the columns' :class:`~tmr_cosim.fmu.types.VarType`
        (None: Float64, the default for every column)."""
        self._add(",".join(f'"{c}"' for c in names) + "\n", None, row=False)
        self.flush()
        self.cells = None
        if types and any(v is not None and v.kind != "float" for v in types):
            from .fmu.types import TYPES, csv_cell

            real = TYPES["Float64"]
            self.cells = [(v or real, csv_cell) for v in types]

    def row(self, t, values):
        """One row: ``values`` (the time first) written as ``repr`` of each float, which
        Python reads back to the same bits (other types: :func:`~tmr_cosim.fmu.types.csv_cell`)."""
        if self.cells is None:
            self._add(",".join(map(repr, values)) + "\n", t)
        else:
            self._add(",".join(cell(v, x) for (v, cell), x in zip(self.cells, values)) + "\n",
                      t)
        if self.size >= self.chunk or time.monotonic() - self.last_flush >= self.every:
            self.flush()

    def row_text(self, t, text):
        """One row already written as text (the C kernel's, :meth:`row`'s bytes)."""
        self._add(text, t)
        if self.size >= self.chunk or time.monotonic() - self.last_flush >= self.every:
            self.flush()

    def _add(self, text, t, row=True):
        self.pending.append(text)
        self.size += len(text)
        if row:
            self.pending_rows += 1
            self.pending_t = t

    def flush(self):
        if not self.pending:
            return
        data = memoryview("".join(self.pending).encode())
        written = 0
        try:
            while written < len(data):
                written += self.f.write(data[written:])
        except OSError as exc:
            self.pending, self.size = [], 0
            try:
                self.f.truncate(self.good)  # back to the last whole row
            except OSError:
                pass
            if exc.errno in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG):
                raise DiskFull(self.path, self.rows, self.last_time, exc) from None
            raise
        self.good += len(data)
        self.rows += self.pending_rows
        if self.pending_rows:
            self.last_time = self.pending_t
        self.pending, self.size, self.pending_rows = [], 0, 0
        self.last_flush = time.monotonic()

    def close(self):
        try:
            self.flush()
        finally:
            self.f.close()
