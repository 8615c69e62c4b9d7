"""The co-simulation (FMUs + master) against the monolithic sampled model: same numbers."""
from pathlib import Path

import numpy as np
import pytest

from tmr_cosim.master import Execution
from tmr_cosim.reference_model import COLUMNS, LoopConfig, SampledLoop
from tmr_cosim.load import read
from tmr_cosim.scenario import check

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name,overrides", [
    ("paper", {}),
    ("paper", {"input_interpolation": "none"}),
    ("paper_leso", {"input_interpolation": "none", "algorithm": "gauss-seidel"}),
    ("paper_noisy", {"set_": ["robot.theta0=0.3", "controller.gamma=120"]}),
    ("paper_leso", {}),
    ("paper_feso", {"step": 2e-4, "set_": ["observer.max_step=5e-5"]}),
])
@pytest.mark.slow
def test_cosimulation_equals_sampled_reference(fmu_dir, fmu_cache, tmp_path, name, overrides):
    sc = read(ROOT / "scenarios" / f"{name}.toml").with_overrides(
        stop=0.4, output_interval=overrides.get("step", 1e-4) * 10, **overrides)
    checked = check(sc, fmu_cache, fmu_dir)
    cosim = Execution(checked, tmp_path / "out", cache=fmu_cache, quiet=True).run().load()
    ref = SampledLoop(LoopConfig.from_scenario(sc)).run()
    assert len(cosim) == len(ref)
    assert np.array_equal(cosim["time"], ref["time"])
    for col in COLUMNS:
        # same equations, same order of operations, doubles passed exactly through FMI:
        # the two paths agree to the last bit
        np.testing.assert_array_equal(cosim[col], ref[col], err_msg=col)
