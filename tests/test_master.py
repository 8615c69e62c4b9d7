"""The master: semantics of the two algorithms, the time grid, failures, the paper's loop."""
import json
import math
from pathlib import Path

import numpy as np
import pytest

from tmr_core.reference import figure_eight
from tmr_cosim.master import Execution, RunError
from tmr_cosim.results import read_results
from tmr_cosim.load import read
from tmr_cosim.scenario import check, parse

ROOT = Path(__file__).resolve().parents[1]

CHAIN = """
name = "chain"
connections = ["ref.x_d -> kin.x_d"]
[experiment]
stop = 0.5
step = 0.01
output_interval = 0.05
algorithm = "{algo}"
[blocks.ref]
fmu = "FigureEight"
[blocks.kin]
fmu = "KinematicController"
[record]
variables = ["ref.x_d", "kin.x_e"]
"""


def _run(text, fmu_dir, cache, tmp_path, file="s.toml"):
    checked = check(parse(text, file), cache, fmu_dir)
    return Execution(checked, tmp_path / "out", cache=cache, quiet=True).run()


@pytest.mark.parametrize("algo", ["gauss-seidel", "jacobi"])
def test_which_value_an_input_sees(fmu_dir, fmu_cache, tmp_path, algo):
    """Robot at the origin, heading 0: x_e = x_d.  Gauss-Seidel: x_d(t_k+1); Jacobi: x_d(t_k)."""
    result = _run(CHAIN.format(algo=algo), fmu_dir, fmu_cache, tmp_path)
    res = read_results(result.results)
    t = res["time"]
    lag = 0.0 if algo == "gauss-seidel" else 0.01
    want = [figure_eight(max(tk - lag, 0.0))[0] if tk > 0 else figure_eight(0.0)[0] for tk in t]
    assert res["kin.x_e"] == pytest.approx(want, abs=1e-15)
    assert res["ref.x_d"] == pytest.approx([figure_eight(tk)[0] for tk in t], abs=1e-15)


def test_time_grid_and_files(fmu_dir, fmu_cache, tmp_path):
    result = _run(CHAIN.format(algo="gauss-seidel"), fmu_dir, fmu_cache, tmp_path)
    res = read_results(result.results)
    assert list(res["time"]) == [0.0 + k * 5 * 0.01 for k in range(11)]
    assert res.dtype.names == ("time", "ref.x_d", "kin.x_e")
    meta = json.loads((tmp_path / "out" / "run.json").read_text())
    assert meta["status"] == "done" and meta["order"] == ["ref", "kin"]
    again = parse((tmp_path / "out" / "scenario.toml").read_text(), "again.toml")
    assert again.experiment.stop == 0.5 and [b.name for b in again.blocks] == ["ref", "kin"]
    # fmpy's own reader reads the same file
    from fmpy.util import read_csv

    assert np.array_equal(read_csv(str(result.results))["kin.x_e"], res["kin.x_e"])


PROBE = """
name = "probe"
connections = ["ref.x_d -> probe.u"]
[experiment]
stop = 0.2
step = 0.01
output_interval = 0.01
[blocks.ref]
fmu = "FigureEight"
[blocks.probe]
fmu = "{path}"
parameters = {{ mode = {mode}, t_fail = 0.05 }}
"""


def test_failing_fmu_names_instance_function_time_and_keeps_results(fmu_dir, fmu_cache,
                                                                    tmp_path, probe_fmu):
    with pytest.raises(RunError) as info:
        _run(PROBE.format(path=probe_fmu, mode=0), fmu_dir, fmu_cache, tmp_path)
    msg = str(info.value)
    assert "probe: fmi2DoStep failed at t = 0.05 s with status discard" in msg
    assert "probe gives up at t = 0.05" in msg  # the FMU's own log
    res = read_results(info.value.partial)
    assert len(res) == info.value.rows == 6  # t = 0 .. 0.05, all computed before the failure
    assert res["probe.y"][-1] == pytest.approx(figure_eight(0.05)[0])
    meta = json.loads((tmp_path / "out" / "run.json").read_text())
    assert meta["status"] == "failed" and "fmi2DoStep" in meta["error"]


def test_non_finite_output_stops_the_run_with_block_port_time(fmu_dir, fmu_cache, tmp_path,
                                                              probe_fmu):
    with pytest.raises(RunError) as info:
        _run(PROBE.format(path=probe_fmu, mode=1), fmu_dir, fmu_cache, tmp_path)
    msg = str(info.value)
    assert "probe.y = nan after the step to t = 0.06 s" in msg
    assert "try --step-size 0.001" in msg
    assert len(read_results(info.value.partial)) == 6


def test_diverging_paper_run_at_a_large_step_is_reported(fmu_dir, fmu_cache, tmp_path):
    sc = read(ROOT / "scenarios" / "paper.toml").with_overrides(stop=0.5, step=1e-3,
                                                                 output_interval=1e-3)
    checked = check(sc, fmu_cache, fmu_dir)
    with pytest.raises(RunError) as info:
        Execution(checked, tmp_path / "out", cache=fmu_cache, quiet=True).run()
    msg = str(info.value)
    assert "run stopped at t = " in msg and "smaller communication step" in msg
    rows = read_results(info.value.partial)
    assert 1 <= len(rows) < 500 and np.all(np.isfinite(rows["robot.x"]))


@pytest.mark.slow
def test_paper_scenario_tracks_the_reference(fmu_dir, fmu_cache, tmp_path):
    sc = read(ROOT / "scenarios" / "paper.toml").with_overrides(stop=3.0, output_interval=0.05)
    checked = check(sc, fmu_cache, fmu_dir)
    res = Execution(checked, tmp_path / "out", cache=fmu_cache, quiet=True).run().load()
    dist = np.hypot(res["robot.x"] - res["reference.x_d"], res["robot.y"] - res["reference.y_d"])
    assert dist[0] == 0.0  # both start at the origin; the heading differs by atan2(1, 0.5)
    heading = np.abs(np.angle(np.exp(1j * (res["reference.theta_d"] - res["robot.theta"]))))
    assert heading[0] == pytest.approx(math.atan2(1.0, 0.5))
    assert heading[-1] < 0.05 and dist[-1] < 0.05
    # the ZNN errors fall from the initial command mismatch to small values within 0.5 s
    late = res["time"] >= 0.5
    assert np.max(np.abs(res["controller.e_v"][late])) < 1e-2
    assert np.max(np.abs(res["controller.e_omega"][late])) < 1e-2
    # and the observer's velocity estimates follow the true velocities
    assert np.max(np.abs(res["robot.v"] - res["observer.v_hat"])[late]) < 1e-2


def test_integrals_on_the_fly_equal_the_trapezoid_of_the_recorded_run(fmu_dir, fmu_cache,
                                                                       tmp_path):
    from tmr_cosim.results import integrals

    sc = read(ROOT / "scenarios" / "paper.toml").with_overrides(stop=0.1, output_interval=1e-4)
    checked = check(sc, fmu_cache, fmu_dir)
    r = Execution(checked, tmp_path / "out", cache=fmu_cache, quiet=True,
                  integrals={"e_v": ("controller.e_v", None),
                             "est_w": ("robot.omega", "observer.omega_hat")},
                  threshold=1e-3).run()
    res = r.load()  # every step recorded: a second computation path over the same grid
    iae, itae = integrals(res["time"], res["controller.e_v"])
    assert r.integrals["e_v"]["IAE"] == pytest.approx(iae, rel=1e-12)
    assert r.integrals["e_v"]["ITAE"] == pytest.approx(itae, rel=1e-12)
    iae, itae = integrals(res["time"], res["robot.omega"] - res["observer.omega_hat"])
    assert r.integrals["est_w"]["IAE"] == pytest.approx(iae, rel=1e-12)
    from tmr_cosim.paper_model import error_indices

    idx = error_indices(res)  # the post-hoc helper agrees on an every-step record
    assert idx["znn"]["IAE_v"] == pytest.approx(r.integrals["e_v"]["IAE"], rel=1e-12)
    assert idx["estimation"]["IAE_omega"] == pytest.approx(r.integrals["est_w"]["IAE"],
                                                           rel=1e-12)
    above = res["time"][np.abs(res["controller.e_v"]) >= 1e-3]
    assert r.integrals["e_v"]["last_above"] == (above[-1] if len(above) else None)


def test_an_unexpected_error_mid_run_is_kept_and_run_json_says_so(fmu_dir, fmu_cache, tmp_path,
                                                                  monkeypatch):
    checked = check(parse(CHAIN.format(algo="gauss-seidel"), "s.toml"), fmu_cache, fmu_dir)
    ex = Execution(checked, tmp_path / "out", cache=fmu_cache, quiet=True)
    calls = []
    record = Execution._record

    def failing_record(self, csv, t):
        calls.append(t)
        if len(calls) == 3:  # inside the stepping loop
            raise RuntimeError("boom")
        return record(self, csv, t)

    monkeypatch.setattr(Execution, "_record", failing_record)
    with pytest.raises(RuntimeError, match="boom"):
        ex.run()
    meta = json.loads((tmp_path / "out" / "run.json").read_text())
    assert meta["status"] == "failed" and meta["error"] == "RuntimeError: boom"
    assert len(read_results(tmp_path / "out" / "results.csv")) == 2


@pytest.mark.parametrize("algo", ["gauss-seidel", "jacobi"])
def test_the_compiled_kernel_and_the_python_loop_give_the_same_bits(fmu_dir, fmu_cache,
                                                                    tmp_path, monkeypatch,
                                                                    algo):
    """The master steps in the C kernel where it is built; its Python loop must agree to the
    last bit (results file byte for byte), and so must the failures it reports."""
    from tmr_cosim import runtime

    if runtime.stepper() is None:
        pytest.skip(f"no stepping kernel here: {runtime.stepper_reason()}")
    sc = read(ROOT / "scenarios" / "paper.toml").with_overrides(stop=0.05, algorithm=algo)
    files = []
    for path in ("kernel", "python"):
        if path == "python":
            monkeypatch.setattr(runtime, "_STEPPER", [None, "forced by the test"])
        result = Execution(check(sc, fmu_cache, fmu_dir), tmp_path / path, cache=fmu_cache,
                           quiet=True).run()
        meta = json.loads((tmp_path / path / "run.json").read_text())
        assert meta["stepper"].startswith("C kernel" if path == "kernel" else "Python loop")
        files.append(result.results.read_bytes())
    assert files[0] == files[1]


@pytest.mark.parametrize("mode", [0, 1])
def test_the_kernel_reports_failures_as_the_python_loop_does(fmu_dir, fmu_cache, tmp_path,
                                                            probe_fmu, monkeypatch, mode):
    from tmr_cosim import runtime

    if runtime.stepper() is None:
        pytest.skip(f"no stepping kernel here: {runtime.stepper_reason()}")
    messages = []
    for path in ("kernel", "python"):
        if path == "python":
            monkeypatch.setattr(runtime, "_STEPPER", [None, "forced by the test"])
        with pytest.raises(RunError) as info:
            _run(PROBE.format(path=probe_fmu, mode=mode), fmu_dir, fmu_cache, tmp_path / path)
        messages.append(str(info.value).replace(str(tmp_path / path), "OUT"))
    assert messages[0] == messages[1]


RAMP = """
name = "ramp"
connections = ["ref.x_d -> probe.u"]
[experiment]
stop = 0.05
step = 0.01
output_interval = 0.01
algorithm = "{algo}"
input_interpolation = "{interp}"
[blocks.ref]
fmu = "FigureEight"
[blocks.probe]
fmu = "{path}"
parameters = {{ t_fail = 10.0 }}
[record]
variables = ["probe.y", "probe.du"]
"""


@pytest.mark.parametrize("algo", ["gauss-seidel", "jacobi"])
def test_input_derivatives_by_hand_in_both_orders(fmu_dir, fmu_cache, tmp_path, probe_fmu,
                                                  algo):
    """The probe (canInterpolateInputs) records the derivative it was given, du, and ends each
    step at the end of its ramp, y = u(t_k) + du h.  Gauss-Seidel (the source steps first):
    u(t_k) = x_d(t_k), du = (x_d(t_k+1) - x_d(t_k)) / h, so y lands on x_d(t_k+1).  Jacobi:
    du = (x_d(t_k) - x_d(t_k-1)) / h, 0 in the first step (no t_k-1), y = 2 x_d(t_k) -
    x_d(t_k-1).  With input_interpolation = "none": du stays 0 and y = x_d as each master
    holds it."""
    h = 0.01
    x = [figure_eight(k * h)[0] for k in range(7)]
    for interp in ("linear", "none"):
        text = RAMP.format(path=probe_fmu, algo=algo, interp=interp)
        res = _run(text, fmu_dir, fmu_cache, tmp_path / interp).load()
        y, du = list(res["probe.y"][1:]), list(res["probe.du"][1:])  # after steps 0..4
        if interp == "none":
            want_du = [0.0] * 5
            want_y = x[1:6] if algo == "gauss-seidel" else x[0:5]
        elif algo == "gauss-seidel":
            want_du = [(x[k + 1] - x[k]) / h for k in range(5)]
            want_y = [x[k] + want_du[k] * h for k in range(5)]
        else:
            want_du = [0.0] + [(x[k] - x[k - 1]) / h for k in range(1, 5)]
            want_y = [x[k] + want_du[k] * h for k in range(5)]
        assert du == want_du, (interp, du, want_du)  # the same arithmetic: exact
        assert y == want_y, (interp, y, want_y)
        if interp == "linear" and algo == "gauss-seidel":
            assert y == pytest.approx(x[1:6], rel=1e-14)  # on x_d(t_k+1) up to rounding
