"""The FMI project's Reference-FMUs (FMI 2.0 and 3.0) through the master, against their
published results (tests/reference_fmus.py).  CI has no network to fetch their sources: the
test runs where ``TMR_REFERENCE_FMUS`` names a folder built by
../shared/hosts/build-reference-fmus.sh, and skips otherwise."""
from __future__ import annotations

import pytest

import reference_fmus as ref

ROOT = ref.folder()
pytestmark = [pytest.mark.slow, pytest.mark.skipif(
    ROOT is None or not (ROOT / "fmi2").is_dir(),
    reason="TMR_REFERENCE_FMUS does not name a folder of built Reference-FMUs "
           "(../shared/hosts/build-reference-fmus.sh)")]
CASES = ref.fmus(ROOT) if ROOT is not None and (ROOT / "fmi2").is_dir() else []
#: what this master does with each, where it is not "equal to the published results"
EXPECTED = {(3, "Clocks"): "refused", (3, "StateSpace"): "refused", (3, "Roberts"): "no reference"}


@pytest.mark.parametrize("version, model, fmu", CASES, ids=[f"fmi{v}-{m}" for v, m, _ in CASES])
def test_each_reference_fmu_gives_its_published_results(version, model, fmu):
    outcome = ref.compare(version, model, fmu, ROOT)
    assert outcome.result == EXPECTED.get((version, model), "equal"), outcome
    if outcome.result == "equal":
        assert outcome.columns >= 1 and outcome.largest == 0.0


@pytest.mark.parametrize("version", [2, 3])
def test_feedthrough_fed_by_its_input_table_matches_fmpy(version):
    outcome = ref.compare_with_inputs(version, "Feedthrough", ROOT / f"fmi{version}" /
                                      "Feedthrough.fmu", ROOT)
    # fmpy's Input casts Int64 and UInt64 columns through a double: its 2^63 - 1 and 2^64 - 1
    # overflow (a RuntimeWarning in fmpy); the master's table keeps them exact
    differs = {2: set(), 3: {"Int64_output", "UInt64_output"}}[version]
    got = set(outcome.note.split("differs in ")[1].split(", ")) if "differs in" in \
        outcome.note else set()
    assert got == differs, outcome


@pytest.mark.parametrize("version, model, fmu", CASES, ids=[f"fmi{v}-{m}" for v, m, _ in CASES])
def test_each_me_reference_fmu_through_the_master_as_fmpy_runs_it(version, model, fmu):
    """Model Exchange, FMI 2.0 and 3.0: fixed-step Euler on the model's step equals fmpy's Euler bit
    for bit; CVODE at rtol 1e-6, on the communication grid and as one ODE, agrees with fmpy's
    CVode to 1e-4 (the tolerance; BouncingBall's bounce times are located by each run's own
    root finding); the master's two paths (a block on the grid, one ODE) are as far from
    fmpy as each other (both restart CVODE at every event)."""
    euler = ref.compare_me(model, fmu, ROOT, "euler", version)
    if euler is None:
        pytest.skip(f"{model} has no Model Exchange interface")
    if (version, model) in EXPECTED:  # as its Co-Simulation interface
        assert euler.result == EXPECTED[version, model], euler
        return
    assert euler.result == "equal" and euler.largest == 0.0 and euler.columns >= 1, euler
    cvode = ref.compare_me(model, fmu, ROOT, "cvode", version)
    one = ref.compare_me(model, fmu, ROOT, "one ODE (cvode)", version)
    for outcome in (cvode, one):
        assert outcome.result in ("equal", "differs") and outcome.largest <= 1e-4, outcome
    assert one.largest == cvode.largest, (one, cvode)
