"""The Reference-FMUs compatibility table of docs/other-tools.md.

    TMR_REFERENCE_FMUS=DIR python docs/other_tools/make_reference_table.py [COMMIT] > docs/other_tools/reference_fmus.md

DIR as ../shared/hosts/build-reference-fmus.sh leaves it.  Each FMU runs through this master
alone (tests/reference_fmus.py, the same code the tests run), compared with its published
``_out.csv``; Feedthrough is also fed by its ``_in.csv`` through a table block, against fmpy.
"""
from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "src"))

import reference_fmus as ref  # noqa: E402


def main() -> int:
    root = ref.folder()
    if root is None:
        print("set TMR_REFERENCE_FMUS to the folder of built Reference-FMUs", file=sys.stderr)
        return 1
    commit = sys.argv[1] if len(sys.argv) > 1 else ""  # the sources' commit, if known
    rows = []
    for version, model, fmu in ref.fmus(root):
        rows.append(ref.compare(version, model, fmu, root))
        extra = ref.compare_with_inputs(version, model, fmu, root)
        if extra is not None:
            rows.append(extra)
    print("| FMU | FMI | result | columns | rows | largest difference | note |")
    print("|---|---|---|---:|---:|---:|---|")
    for o in rows:
        big = f"{o.largest:.3g}" if o.result in ("equal", "differs") else ""
        cols = str(o.columns) if o.result in ("equal", "differs") else ""
        n = str(o.rows) if o.result in ("equal", "differs") else ""
        print(f"| {o.model} | {o.version}.0 | {o.result} | {cols} | {n} | {big} | {o.note} |")
    print(f"\nReference-FMUs {commit or '(source commit unknown)'}; "
          f"{sum(o.result == 'equal' for o in rows)} of {len(rows)} equal.")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
