"""The continuous-time loop: its own accuracy, and the co-simulation converging to it."""
from pathlib import Path

import pytest

from tmr_cosim.continuous import ContinuousLoop
from tmr_cosim.master import Execution
from tmr_cosim.reference_model import LoopConfig
from tmr_cosim.load import read
from tmr_cosim.scenario import check
from tmr_cosim.study import QUANTITIES, _difference

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def continuous():
    sc = read(ROOT / "scenarios" / "paper.toml").with_overrides(stop=0.3)
    res, info = ContinuousLoop(LoopConfig.from_scenario(sc)).run(
        stop=0.3, method="DOP853", rtol=1e-9, atol=1e-11, record_dt=1e-3)
    return res


@pytest.mark.slow
def test_continuous_reference_is_converged_in_its_tolerance(continuous):
    sc = read(ROOT / "scenarios" / "paper.toml").with_overrides(stop=0.3)
    tighter, _ = ContinuousLoop(LoopConfig.from_scenario(sc)).run(
        stop=0.3, method="DOP853", rtol=1e-11, atol=1e-13, record_dt=1e-3)
    for q, cols in QUANTITIES.items():
        assert _difference(continuous, tighter, cols) < 1e-7, q


def _cosim_differences(fmu_dir, fmu_cache, tmp_path, continuous, steps, interpolation):
    diffs = {}
    for h in steps:
        sc = read(ROOT / "scenarios" / "paper.toml").with_overrides(
            stop=0.3, step=h, output_interval=1e-3, input_interpolation=interpolation,
            set_=[f"robot.max_step={min(h, 1e-4)}", f"observer.max_step={min(h, 1e-4)}"])
        checked = check(sc, fmu_cache, fmu_dir)
        res = Execution(checked, tmp_path / f"{interpolation}{h}", cache=fmu_cache,
                        quiet=True).run().load()
        diffs[h] = {q: _difference(res, continuous, cols) for q, cols in QUANTITIES.items()}
    return {q: [diffs[h][q] for h in steps] for q in QUANTITIES}


def test_cosimulation_with_held_inputs_converges_to_the_continuous_loop(fmu_dir, fmu_cache,
                                                                        tmp_path, continuous):
    diffs = _cosim_differences(fmu_dir, fmu_cache, tmp_path, continuous, (2e-4, 1e-4, 5e-5),
                               "none")
    for q, d in diffs.items():
        # halving the step shrinks every difference (first order in the velocities)
        assert d[1] < 0.8 * d[0] and d[2] < 0.8 * d[1], (q, d)


@pytest.mark.slow
def test_cosimulation_with_interpolated_inputs_converges_at_second_order(fmu_dir, fmu_cache,
                                                                         tmp_path, continuous):
    """With input interpolation the coupling is second order: halving the step divides the
    velocities' and estimates' differences by more than 2^1.5 (measured at 0.1 ms, 50 us and
    25 us: 3.7 to 4.1), the position's by more than 2^1.2 (measured: 2.8 and 3.7).  Held
    inputs give 2.0 to 2.6 (first order) on the same grid."""
    diffs = _cosim_differences(fmu_dir, fmu_cache, tmp_path, continuous, (1e-4, 5e-5, 2.5e-5),
                               "linear")
    for q, d in diffs.items():
        ratio = 2 ** -1.2 if q.startswith("position") else 2 ** -1.5
        assert d[1] < ratio * d[0] and d[2] < ratio * d[1], (q, d)


@pytest.mark.slow
def test_quadrature_indices_equal_the_trapezoid_on_a_fine_grid():
    from tmr_cosim.results import integrals

    sc = read(ROOT / "scenarios" / "paper.toml").with_overrides(stop=0.1)
    res, info = ContinuousLoop(LoopConfig.from_scenario(sc)).run(
        stop=0.1, method="DOP853", rtol=1e-10, atol=1e-12, record_dt=1e-6, indices=True)
    for name, col in (("znn_v", res["controller.e_v"]),
                      ("estimation_omega", res["robot.omega"] - res["observer.omega_hat"])):
        iae, itae = integrals(res["time"], col)
        assert info["indices"][name]["IAE"] == pytest.approx(iae, rel=1e-4)
        assert info["indices"][name]["ITAE"] == pytest.approx(itae, rel=1e-4)


#: An independent check of the same equations (issue 11, outside this code), over 2..3 s at
#: h = 0.1 ms: medians of |e_v|, |e_omega|, |v - v_hat|, and the integral of |e_v| over 0..3 s
CHECK_HELD = (4.9e-4, 3.4e-5, 7.6e-5, 1.78e-3)
CHECK_INTERPOLATED = (1.9e-8, 2.8e-5, 7.7e-7, 3.03e-4)  # the measurement interpolated
CHECK_CONTINUOUS = (8.7e-10, 2.8e-5, 7.4e-7, 3.03e-4)


def _three_seconds(fmu_dir, fmu_cache, tmp_path, interpolation):
    import numpy as np

    from tmr_cosim.paper_model import table4_integrals

    sc = read(ROOT / "scenarios" / "paper.toml").with_overrides(
        stop=3.0, output_interval=1e-3, input_interpolation=interpolation)
    run = Execution(check(sc, fmu_cache, fmu_dir), tmp_path / interpolation, cache=fmu_cache,
                    quiet=True, integrals=table4_integrals()).run()
    res = run.load()
    late = res["time"] >= 2.0
    return (float(np.median(np.abs(res["controller.e_v"][late]))),
            float(np.median(np.abs(res["controller.e_omega"][late]))),
            float(np.median(np.abs(res["robot.v"][late] - res["observer.v_hat"][late]))),
            run.integrals["znn_v"]["IAE"])


@pytest.mark.slow
def test_interpolated_cosimulation_over_3_s_comes_near_the_continuous_loop(fmu_dir, fmu_cache,
                                                                           tmp_path):
    """Held inputs reproduce the independent check's held row to its two digits (the same
    loop).  Interpolated inputs come within a factor 1.5 of its interpolated medians (the check
    held the torques, the master extrapolates them: a slightly different loop), and the
    integral of |e_v| within 1 % of this project's continuous loop (ContinuousLoop, the
    integral as an ODE state), and within 15 % of the check's 3.03e-4: the two continuous
    implementations differ by 8 % in this integral, which is made in the first millisecond."""
    held = _three_seconds(fmu_dir, fmu_cache, tmp_path, "none")
    for got, want in zip(held, CHECK_HELD):
        assert got == pytest.approx(want, rel=0.05), (held, CHECK_HELD)
    linear = _three_seconds(fmu_dir, fmu_cache, tmp_path, "linear")
    for got, want in zip(linear[:3], CHECK_INTERPOLATED[:3]):
        assert want / 1.5 < got < 1.5 * want, (linear, CHECK_INTERPOLATED)
    sc = read(ROOT / "scenarios" / "paper.toml").with_overrides(stop=3.0)
    _, info = ContinuousLoop(LoopConfig.from_scenario(sc)).run(
        stop=3.0, method="RK45", rtol=1e-7, atol=1e-9, record_dt=1e-2, indices=True)
    assert linear[3] == pytest.approx(info["indices"]["znn_v"]["IAE"], rel=0.01), linear
    assert linear[3] == pytest.approx(CHECK_CONTINUOUS[3], rel=0.15), linear
    # and the plateau is gone: e_v four orders of magnitude below the held loop's
    assert linear[0] < 1e-4 * held[0]
