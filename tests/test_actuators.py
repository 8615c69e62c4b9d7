"""Track motors (issue 19): the motor law against analytic responses and a second integration,
the FMU against the same law, the unlimited motors giving the paper's loop bit for bit, the
default motors limiting the applied torque, and the sweep file's scenario axis."""
import math
from pathlib import Path

import numpy as np
import pytest

from tmr_core.actuators import MotorParams, clip, motor_step, traction_limit
from tmr_core.params import check_value
from tmr_cosim import api
from tmr_cosim.scenario import ScenarioError
from tmr_cosim.sweep import load

from test_fmus import Driver

ROOT = Path(__file__).resolve().parents[1]
INF = math.inf
OFF = {"motors.tau_max": INF, "motors.rate_max": INF, "motors.T_m": 0.0, "motors.mu": INF}


def _run(m, u, h, n, p):
    out = []
    for _ in range(n):
        m, _ = motor_step(m, u, h, p)
        out.append(m)
    return np.array(out)


@pytest.mark.slow
def test_a_step_through_the_lag_is_the_exponential():
    p = MotorParams(INF, INF, 0.01, INF)
    h, n = 1e-3, 100
    t = h * np.arange(1, n + 1)
    assert np.allclose(_run(0.0, 10.0, h, n, p), 10.0 * (1 - np.exp(-t / 0.01)),
                       rtol=1e-12, atol=1e-12)
    # one long step is the same as many short ones (the step is solved exactly)
    assert motor_step(0.0, 10.0, 0.1, p)[0] == pytest.approx(_run(0.0, 10.0, h, n, p)[-1],
                                                              rel=1e-12)


def test_a_ramp_against_the_rate_limit():
    p = MotorParams(INF, 2000.0, 0.0, INF)
    h = 1e-4
    m = _run(0.0, 100.0, h, 1000, p)  # 2000 N m/s reaches 100 N m at 50 ms, then holds
    t = h * np.arange(1, 1001)
    assert np.allclose(m, np.minimum(2000.0 * t, 100.0), atol=1e-9)
    assert motor_step(100.0, -100.0, h, p) == (pytest.approx(99.8), True)


def test_the_rate_limited_lag_matches_a_fine_integration():
    """Ramp, then exponential, both exact: against forward Euler of dm/dt = clip((s - m)/T,
    +-R) at 1 us (a second computation path; Euler's error here is below 1e-3 N m)."""
    p = MotorParams(40.0, 2000.0, 0.005, INF)
    exact = _run(0.0, 100.0, 1e-3, 60, p)  # the command is clipped to 40 N m
    m, dt, fine = 0.0, 1e-6, []
    for k in range(60_000):
        m += dt * max(-2000.0, min(2000.0, (40.0 - m) / 0.005))
        if (k + 1) % 1000 == 0:
            fine.append(m)
    assert np.max(np.abs(exact - np.array(fine))) < 1e-3
    # the ramp lasts until |s - m| = R T = 10 N m, i.e. 15 ms
    assert exact[14] == pytest.approx(30.0, abs=1e-9)
    assert exact[15] == pytest.approx(40.0 - 10.0 * math.exp(-1e-3 / 0.005), rel=1e-12)


def test_the_clip_and_the_traction_limit():
    p = MotorParams(50.0, INF, 0.0, INF)
    assert motor_step(0.0, 1e5, 1e-4, p) == (50.0, True)
    assert motor_step(0.0, -1e5, 1e-4, p) == (-50.0, True)
    assert motor_step(0.0, 12.5, 1e-4, p) == (12.5, False)
    assert traction_limit(0.7, 150.0, 9.81, 0.1) == pytest.approx(51.5025)
    assert traction_limit(INF, 150.0, 9.81, 0.1) == INF
    assert clip(-60.0, 51.5) == -51.5 and clip(3.0, INF) == 3.0


def test_limits_take_inf_and_nothing_else_that_is_not_finite():
    assert check_value("tau_max", INF, "limit") is None
    assert "outside its allowed range: > 0, or inf" in check_value("tau_max", 0.0, "limit")
    assert "not finite" in check_value("tau_max", math.nan, "limit")
    assert "not finite" in check_value("tau_max", -INF, "limit")
    assert "not finite" in check_value("gamma", INF, "positive")


def test_the_fmu_follows_the_law_and_reports_saturation(fmu_cache, fmu_dir):
    params = {"tau_max": 40.0, "rate_max": 2000.0, "T_m": 0.005, "mu": INF}
    d = Driver(fmu_cache, fmu_dir, "TrackMotors")
    d.start(params=params, tau_l_cmd=100.0, tau_r_cmd=-5.0)
    assert d.get("tau_l", "tau_r") == [0.0, 0.0]  # the motors start at rest
    p = MotorParams(40.0, 2000.0, 0.005, INF)
    ml = mr = 0.0
    for k in range(40):
        d.inst.slave.doStep(k * 1e-3, 1e-3)
        ml, lim_l = motor_step(ml, 100.0, 1e-3, p)
        mr, lim_r = motor_step(mr, -5.0, 1e-3, p)
        tau_l, tau_r, sat_l, sat_r, sat = d.get("tau_l", "tau_r", "sat_l", "sat_r", "saturated")
        assert (tau_l, tau_r) == (ml, mr)
        assert (sat_l, sat_r, sat) == (1.0, float(lim_r), 1.0)
    # the traction limit caps the applied torque: mu m g r / 2 with mu = 0.5 is 36.8 N m
    d = Driver(fmu_cache, fmu_dir, "TrackMotors", "traction")
    d.start(params={"tau_max": INF, "rate_max": INF, "T_m": 0.0, "mu": 0.5},
            tau_l_cmd=100.0, tau_r_cmd=20.0)
    assert d.get("tau_l", "tau_r", "sat_l", "sat_r") == [0.5 * 150 * 9.81 * 0.1 / 2, 20.0,
                                                         1.0, 0.0]


@pytest.mark.slow
def test_unlimited_motors_are_the_paper_loop_bit_for_bit():
    paper = api.simulate("paper", stop_time=0.3, output_interval=1e-4).data
    for scenario in ("paper_motors", "paper_motors_commanded"):
        motors = api.simulate(scenario, stop_time=0.3, output_interval=1e-4, set=OFF).data
        for name in paper.dtype.names:
            assert np.array_equal(paper[name], motors[name]), (scenario, name)
        assert np.array_equal(motors["motors.tau_l"], motors["controller.tau_l"])
        assert not motors["motors.saturated"].any()


def test_the_default_motors_limit_the_applied_torque():
    r = api.simulate("paper_motors", stop_time=0.5, output_interval=1e-3,
                     metrics=["time_saturated", "saturated_until", "peak_tau_l"])
    d = r.data
    assert np.abs(d["motors.tau_l"]).max() <= 50.0 and np.abs(d["motors.tau_r"]).max() <= 50.0
    assert r.metrics["peak_tau_l"] > 1e4  # the FXZNN still commands the paper's torques
    # every recorded point where the command exceeds 50 N m is flagged saturated
    over = np.abs(d["controller.tau_l"]) > 50.0
    assert over.any() and d["motors.saturated"][over].all()
    # the integral of the flag is the time saturated, to a step per switch (the recorded grid
    # is 1 ms, the integral is over the 0.1 ms steps)
    assert r.metrics["time_saturated"] == pytest.approx(d["motors.saturated"].mean() * 0.5,
                                                        abs=5e-3)


def test_the_commanded_wiring_differs_from_the_applied_in_two_connections_only():
    from tmr_cosim.load import read

    a = read(ROOT / "scenarios" / "paper_motors.toml")
    b = read(ROOT / "scenarios" / "paper_motors_commanded.toml")
    assert [str(c) for c in a.connections if c not in b.connections] == [
        "motors.tau_l -> observer.tau_l", "motors.tau_r -> observer.tau_r"]
    assert [str(c) for c in b.connections if c not in a.connections] == [
        "controller.tau_l -> observer.tau_l", "controller.tau_r -> observer.tau_r"]
    assert a.blocks == b.blocks


def test_the_torque_limits_sweep_varies_the_base_scenario():
    sweep = load(ROOT / "sweeps" / "torque_limits.toml")
    assert len(sweep.runs) == 120
    files = {Path(r.scenario.file).name for r in sweep.runs}
    assert files == {"paper_motors.toml", "paper_motors_commanded.toml"}
    for run in sweep.runs:
        motors = next(b for b in run.scenario.blocks if b.name == "motors")
        assert motors.parameters["rate_max"] == INF and motors.parameters["mu"] == INF
        assert motors.parameters["tau_max"] == run.values["motors.tau_max"]
        assert Path(run.scenario.file).stem == run.values["scenario"]
    assert len({r.key for r in sweep.runs}) == 120


def test_a_scenario_axis_checks_every_base(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text("""
name = "bad"
[parameters]
"motors.mu" = 0.5
"nothing" = 1
[grid]
scenario = ["paper_motors", "paper"]
"motors.tau_max" = [10.0]
""")
    with pytest.raises(ScenarioError) as info:
        load(f)
    text = str(info.value)
    assert f"{f}: grid.motors.tau_max: error: no block named 'motors' in" in text
    assert f"{f}: parameters.motors.mu: error: no block named 'motors' in" in text
    assert f"{f}: parameters.nothing: error: must be BLOCK.PARAM" in text
    assert text.count("grid.motors.tau_max") == 1
    f.write_text('name = "x"\n[grid]\nscenario = ["no_such_scenario"]\n')
    with pytest.raises(ScenarioError, match="the base scenario no_such_scenario"):
        load(f)


def test_the_smooth_start_is_the_figure_eight_on_a_warped_clock():
    """Against finite differences of its own positions and speeds (central, 1e-6 s), and the
    figure eight itself: bit for bit at t_ramp = 0, shifted by t_ramp / 2 after the ramp."""
    from tmr_core.reference import FigureEightParams, figure_eight

    paper, smooth = FigureEightParams(), FigureEightParams(t_ramp=2.0)
    assert figure_eight(0.7, FigureEightParams(t_ramp=0.0)) == figure_eight(0.7, paper)
    x, y, theta, v, w, dv, dw = figure_eight(0.0, smooth)
    assert (x, y, v, w) == (0.0, 0.0, 0.0, 0.0)
    assert theta == figure_eight(0.0, paper)[2]  # the path's tangent, though at rest
    d = 1e-6
    for t in (0.3, 1.0, 1.7, 1.999999, 2.5):
        a, b, c = (figure_eight(t + k * d, smooth) for k in (-1, 0, 1))
        speed = math.hypot(c[0] - a[0], c[1] - a[1]) / (2 * d)
        assert b[3] == pytest.approx(speed, rel=1e-6)
        heading = math.atan2(c[1] - a[1], c[0] - a[0])
        assert b[2] == pytest.approx(heading, abs=1e-6)
        assert b[4] == pytest.approx((c[2] - a[2]) / (2 * d), rel=1e-5, abs=1e-9)
        assert b[5] == pytest.approx((c[3] - a[3]) / (2 * d), rel=1e-5, abs=1e-9)
        assert b[6] == pytest.approx((c[4] - a[4]) / (2 * d), rel=1e-5, abs=1e-9)
    for t in (2.0, 5.0, 30.0):
        assert figure_eight(t, smooth) == pytest.approx(figure_eight(t - 1.0, paper), rel=1e-12)
    # the largest acceleration is 1.5 v_d / t_ramp at the ramp's middle, v_d taken there
    peak = max(figure_eight(k * 1e-3, smooth)[5] for k in range(2001))
    assert peak <= 1.5 * figure_eight(0.0, paper)[3] / 2.0 + 1e-9
