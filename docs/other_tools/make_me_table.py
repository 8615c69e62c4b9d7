"""The Reference-FMUs' Model Exchange table of docs/other-tools.md.

    TMR_REFERENCE_FMUS=DIR python docs/other_tools/make_me_table.py > docs/other_tools/reference_fmus_me.md

DIR as ../shared/hosts/build-reference-fmus.sh leaves it.  Each FMI 2.0 and 3.0 FMU with a
Model Exchange interface runs through this master alone (tests/reference_fmus.py's
``compare_me``, the code the tests run) three ways: Euler on the model's step, CVODE at rtol
1e-6 on the communication grid, and as one ODE under cvode, each against fmpy's
``simulate_fmu(fmi_type="ModelExchange")`` with the same solver, step and stop; the largest
difference of any output at any row, and the Euler run's to the published ``_out.csv``.
"""
from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "src"))

import reference_fmus as ref  # noqa: E402

WAYS = ("euler", "cvode", "one ODE (cvode)")


def _cell(o) -> str:
    if o.result == "equal":
        return "equal" if o.largest == 0 else f"equal ({o.largest:.3g})"
    if o.result == "differs":
        return f"{o.largest:.3g}"
    return f"{o.result}: {o.note.split('error: ')[-1]}" if o.note else o.result


def main() -> int:
    root = ref.folder()
    if root is None:
        print("set TMR_REFERENCE_FMUS to the folder of built Reference-FMUs", file=sys.stderr)
        return 1
    print("| FMU | FMI | Euler (vs fmpy's Euler) | CVODE rtol 1e-6 on the grid (vs fmpy's "
          "CVode) | one ODE, cvode rtol 1e-6 | Euler vs the published results |")
    print("|---|---|---|---|---|---|")
    for version, model, fmu in ref.fmus(root):
        outcomes = [ref.compare_me(model, fmu, root, way, version) for way in WAYS]
        if outcomes[0] is None:
            continue
        published = outcomes[0].note.split("published results ")[-1] \
            if "published results" in outcomes[0].note else ""
        print(f"| {model} | {version}.0 | " + " | ".join(_cell(o) for o in outcomes)
              + f" | {published} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
