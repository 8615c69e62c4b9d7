"""The master's design (issue 21): observers added without touching the loop, the step plan
checked by the kernel, and the step control, an algorithm, against fine fixed steps."""
import json

import numpy as np
import pytest

from tmr_cosim import api, runtime
from tmr_cosim.load import read
from tmr_cosim.locations import scenarios_dir
from tmr_cosim.master import Execution
from tmr_cosim.observers import Observer
from tmr_cosim.scenario import ScenarioError, check, parse

HELD = dict(input_interpolation="none")


def _paper(**kw):
    return read(scenarios_dir() / "paper.toml").with_overrides(**kw)


def test_an_observer_is_added_without_touching_the_loop(fmu_dir, fmu_cache, tmp_path):
    class Count(Observer):
        every = 7

        def __init__(self):
            self.calls, self.events = [], []

        def initialized(self, execution, t):
            self.events.append(("initialized", t))

        def step_complete(self, execution, k, t):
            self.calls.append(k)

        def finished(self, execution, status):
            self.events.append(("finished", status["status"]))

    sc = _paper(stop=0.005)  # 50 steps
    ex = Execution(check(sc, fmu_cache, fmu_dir), tmp_path / "out", cache=fmu_cache, quiet=True)
    counter = Count()
    ex.add_observer(counter)
    ex.run()
    assert counter.calls == [7, 14, 21, 28, 35, 42, 49, 50]  # every 7th and the last
    assert counter.events == [("initialized", 0.0), ("finished", "done")]


def test_the_kernel_checks_the_plan_it_is_given(fmu_dir, fmu_cache):
    from tmr_cosim.plan import SIZES

    module = runtime.stepper()
    if module is None:
        pytest.skip(f"no stepping kernel here: {runtime.stepper_reason()}")
    checked = check(_paper(stop=0.01), fmu_cache, fmu_dir)
    ex = Execution(checked, None, cache=fmu_cache, quiet=True)
    ex._instantiate()
    try:
        ex.algorithm.setup(ex.instances)
        plan = ex.algorithm.plan
        plan.kernel(module)  # the plan as laid out is accepted
        b = next(b for b in plan.table if b.n_copies)
        b.copies[0].count += 1000  # past its source's outputs
        with pytest.raises(ValueError, match="a copy is out of range"):
            plan.kernel(module)
        b.copies[0].count -= 1000
        with pytest.raises(ValueError, match="the caller's layout differs"):
            module.Kernel(plan.address, (SIZES[0] + 8,) + SIZES[1:], plan)
        kernel = plan.kernel(module)
        kernel.__init__(plan.address, SIZES, plan)  # a second init replaces the first
    finally:
        ex._free()


@pytest.mark.slow
def test_step_control_follows_fine_fixed_steps(fmu_dir):
    """Against fixed steps of 10 us (held inputs): the error shrinks with the tolerance, and
    every accepted step is recorded, the last at the stop time."""
    stop = 0.02
    fine = api.simulate("paper", stop_time=stop, step_size=1e-5, output_interval=1e-5,
                        fmu_dir=fmu_dir, **HELD).data
    errors = []
    for tol in (1e-2, 1e-4):
        r = api.simulate("paper", stop_time=stop, step_size=1e-4, step_tolerance=tol,
                         step_min=1e-6, step_max=5e-4, fmu_dir=fmu_dir, output_interval=0,
                         **HELD)
        d, meta = r.data, r.record["step_control"]
        assert len(d) == meta["accepted_steps"] + 1
        assert np.all(np.diff(d["time"]) > 0) and d["time"][-1] == pytest.approx(stop,
                                                                                  abs=1e-15)
        x = np.interp(d["time"], fine["time"], fine["robot.x"])
        y = np.interp(d["time"], fine["time"], fine["robot.y"])
        errors.append(np.max(np.hypot(d["robot.x"] - x, d["robot.y"] - y)))
    assert errors[1] < errors[0] / 3, errors


def test_step_control_says_what_it_needs(fmu_dir, fmu_cache):
    with pytest.raises(ScenarioError) as info:
        check(_paper(step_tolerance=1e-3, algorithm="jacobi"), fmu_cache, fmu_dir)
    text = str(info.value)
    assert "the step control steps Gauss-Seidel" in text
    assert "it needs input_interpolation = \"none\"" in text
    with pytest.raises(ScenarioError, match="step_min <= step <= step_max"):
        check(_paper(step_tolerance=1e-3, step_max=1e-5, **HELD), fmu_cache, fmu_dir)
    with pytest.raises(ScenarioError, match="must not be negative"):
        check(_paper(step_tolerance=-1.0), fmu_cache, fmu_dir)


def test_the_step_control_keys_stay_out_of_a_scenario_that_does_not_use_them(tmp_path):
    text = _paper().to_toml()
    assert "step_tolerance" not in text and "step_min" not in text
    on = _paper(step_tolerance=1e-3, **HELD).to_toml()
    assert "step_tolerance = 0.001" in on


def test_run_json_counts_the_steps_of_the_step_control(fmu_dir, tmp_path):
    out = tmp_path / "run"
    api.simulate("paper", stop_time=0.005, step_tolerance=1e-3, step_min=1e-6, step_max=5e-4,
                 out=out, fmu_dir=fmu_dir, output_interval=0, **HELD)
    meta = json.loads((out / "run.json").read_text())
    sc = meta["step_control"]
    assert meta["status"] == "done" and sc["accepted_steps"] == meta["steps_done"]
    assert meta["rows"] == sc["accepted_steps"] + 1
    assert 1e-6 <= sc["smallest_step"] <= sc["median_step"] <= sc["largest_step"] <= 5e-4


def test_the_step_control_table_spells_out_the_three_settings():
    base = (scenarios_dir() / "paper.toml").read_text()
    text = base.replace("[experiment]", "[experiment]\nstep_control = { tolerance = 1e-3, "
                        "min_step = 1e-6, max_step = 5e-4 }", 1)
    exp = parse(text, "t.toml").experiment
    assert (exp.step_tolerance, exp.step_min, exp.step_max) == (1e-3, 1e-6, 5e-4)
    bad = base.replace("[experiment]", "[experiment]\nstep_tolerance = 1e-3\n"
                       "step_control = { tolerance = 1e-3, max = 1 }", 1)
    with pytest.raises(ScenarioError) as info:
        parse(bad, "t.toml")
    message = str(info.value)
    assert "t.toml: experiment.step_control.max: error: unknown key" in message
    assert "experiment.step_control.tolerance: error: given twice" in message
    with pytest.raises(ScenarioError, match="step_control: error: must be a table"):
        parse(base.replace("[experiment]", "[experiment]\nstep_control = 1e-3", 1), "t.toml")


def test_the_step_control_lands_on_the_output_instants(fmu_dir):
    """Issue 30, item 17: the recording follows output_interval (it recorded every accepted
    step whatever the interval said), and the steps that land on an output instant do not
    hold the controller back: the run takes at most two steps more per output instant than
    one that records every step (measured: 779 against 777)."""
    opts = dict(stop_time=0.0205, step_size=1e-4, step_tolerance=1e-3, step_min=1e-6,
                step_max=5e-4, fmu_dir=fmu_dir, **HELD)
    every = api.simulate("paper", output_interval=0, **opts)
    grid = api.simulate("paper", output_interval=2.5e-3, **opts)
    t = grid.data["time"]
    assert list(t) == [0.0] + [pytest.approx(n * 2.5e-3, abs=1e-15) for n in range(1, 9)] + [
        0.0205]
    steps_every = every.record["step_control"]["accepted_steps"]
    steps_grid = grid.record["step_control"]["accepted_steps"]
    assert len(every.data) == steps_every + 1
    assert steps_every <= steps_grid <= steps_every + 8 + 8  # at most one landing and one more
    # the values at the output instants: those of the every-step run there (interpolated
    # between its steps of 5-30 us: landing changed the steps, not the accuracy; measured
    # 3.3e-9 m), and those of fixed held steps of 10 us (an independent path; 2.9e-6 m, the
    # held coupling's own error at 10 us is of that order)
    x = np.interp(t, every.data["time"], every.data["robot.x"])
    assert np.max(np.abs(grid.data["robot.x"] - x)) < 1e-7
    fine = api.simulate("paper", stop_time=0.0205, step_size=1e-5, output_interval=1e-5,
                        fmu_dir=fmu_dir, **HELD).data
    x = np.interp(t, fine["time"], fine["robot.x"])
    assert np.max(np.abs(grid.data["robot.x"] - x)) < 1e-5


def test_the_steps_do_not_depend_on_whether_the_metrics_are_on(fmu_dir, monkeypatch):
    """Issue 31, item 13: the error estimate took in the robot's velocities only where the
    metrics watched them (no block reads them), so --metrics could change the steps (on this
    loop the observer's estimates dominate the estimate: the steps were the same)."""
    from tmr_cosim.step_control import StepControl

    compared, setup = [], StepControl.setup

    def spy(self, instances, watched=()):
        setup(self, instances, watched)
        compared.append({p.name: [p.link_names[i] for i in idx] for p, idx in self.compared})

    monkeypatch.setattr(StepControl, "setup", spy)
    opts = dict(stop_time=0.02, step_size=1e-4, step_tolerance=1e-3, step_min=1e-6,
                step_max=5e-4, output_interval=0, fmu_dir=fmu_dir, **HELD)
    plain = api.simulate("paper", **opts)
    watched = api.simulate("paper", metrics=True, **opts)
    assert watched.metrics["iae_znn_v"] > 0  # the metrics were on
    assert compared[0] == compared[1] and compared[0]["robot"] == ["x", "y", "theta"]
    assert plain.record["step_control"] == watched.record["step_control"]
    for name in ("time", "robot.x", "robot.v", "observer.v_hat"):
        assert np.array_equal(plain.data[name], watched.data[name]), name
