"""The continuous-time loop: its own accuracy, and the co-simulation converging to it."""
from pathlib import Path

import pytest

from tmr_cosim.continuous import ContinuousLoop
from tmr_cosim.master import Execution
from tmr_cosim.reference_model import LoopConfig
from tmr_cosim.scenario import check, read
from tmr_cosim.study import QUANTITIES, _difference

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def continuous():
    sc = read(ROOT / "scenarios" / "paper.toml").with_overrides(stop=0.3)
    res, info = ContinuousLoop(LoopConfig.from_scenario(sc)).run(
        stop=0.3, method="DOP853", rtol=1e-9, atol=1e-11, record_dt=1e-3)
    return res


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
