"""``sweep.csv``: one row per run, appended as runs finish, read back to resume
(:class:`SweepTable`), sorted in the sweep's order at the end; and the dry run's table."""
from __future__ import annotations

import csv
import io
from pathlib import Path

from ..outdir import OutputError, add_force, another_out, write_text
from ..scenario import toml_literal
from .file import Run, Sweep


class SweepTable:
    """``sweep.csv``: one row per run, appended as runs finish; read back to resume."""

    def __init__(self, path: Path, sweep: Sweep):
        self.path = path
        self.columns = (["index", "key"] + sweep.varied + list(sweep.metrics)
                        + ["status", "error", "diverged_at", "wall_time_s"])

    def done_rows(self, force: bool = False) -> dict:
        """The rows of finished runs already in the file, by key (a torn last line skipped).
        A file of another sweep (other columns: other varied keys or metrics) is refused,
        never replaced, unless ``force``: hours of runs may be in it."""
        if not self.path.is_file():
            return {}
        with open(self.path, newline="") as f:
            reader = csv.DictReader(f)
            if reader.fieldnames != self.columns:
                if force:
                    return {}
                theirs = set(reader.fieldnames or ())
                diff = sorted(theirs ^ set(self.columns))
                raise OutputError(
                    f"{self.path} holds the results of another sweep (its columns differ: "
                    f"{', '.join(diff[:6])}{', ...' if len(diff) > 6 else ''}); nothing was "
                    f"run: {another_out()}, or {add_force()} to replace that file")
            rows = [r for r in reader if r.get("status") in ("done", "ended") and r.get("key")]
        return {r["key"]: r for r in rows}

    def start(self, kept: list):
        buf = io.StringIO()
        w = csv.DictWriter(buf, self.columns, lineterminator="\n")
        w.writeheader()
        for r in kept:
            w.writerow(r)
        write_text(self.path, buf.getvalue())

    def append(self, row: dict):
        buf = io.StringIO()
        csv.DictWriter(buf, self.columns, lineterminator="\n").writerow(row)
        with open(self.path, "a") as f:
            f.write(buf.getvalue())
            f.flush()


def table_row(sweep: Sweep, run: Run, result: dict) -> dict:
    """A run's row of sweep.csv from its result (what :func:`~.runner.run_task` returns)."""
    row = {"index": run.index, "key": run.key, "status": result["status"],
           "error": result["error"].replace("\n", " | ")[:2000],
           "diverged_at": "" if result["diverged_at"] is None else repr(result["diverged_at"]),
           "wall_time_s": f"{result['wall_time_s']:.3f}"}
    for k in sweep.varied:
        row[k] = run.values.get(k, "")
    for m in sweep.metrics:
        v = result["metrics"].get(m)
        row[m] = "" if v is None else repr(v)
    return row


def dry_run_text(sweep: Sweep) -> str:
    files = list(dict.fromkeys(r.scenario.file for r in sweep.runs)) or [sweep.base.file]
    lines = [f"sweep {sweep.name}: {len(sweep.runs)} runs of {', '.join(files)}, metrics "
             f"{', '.join(sweep.metrics)}"]
    cols = ["index"] + sweep.varied
    widths = {c: max(len(c), *(len(toml_literal(r.values.get(c, ""))) if c != "index" else
                               len(str(r.index)) for r in sweep.runs)) for c in cols}
    lines.append("  ".join(f"{c:>{widths[c]}}" for c in cols))
    for r in sweep.runs:
        cells = [str(r.index)] + [toml_literal(r.values.get(c, "")) for c in sweep.varied]
        lines.append("  ".join(f"{v:>{widths[c]}}" for v, c in zip(cells, cols)))
    return "\n".join(lines)


def sort_table(path):
    """``sweep.csv`` in the sweep's order (rows are appended as runs finish), rewritten in one
    atomic write; a torn last line stays out, as on reading."""
    try:
        with open(path, newline="") as f:
            reader = csv.DictReader(f)
            fields, rows = reader.fieldnames, [r for r in reader if r.get("index", "").isdigit()]
    except OSError:
        return
    if not fields or rows == sorted(rows, key=lambda r: int(r["index"])):
        return
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n")
    writer.writeheader()
    writer.writerows(sorted(rows, key=lambda r: int(r["index"])))
    write_text(path, buf.getvalue())


def read_table(path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))
