"""The Model Exchange blocks of a scenario as one ODE (``[experiment] ode_solver``;
tmr_cosim.fmu.ode_group): against continuous.py's loop (the same equations under the same
scipy solver), analytic solutions of the tests' own ME FMU (time and state events, a chain of
two, a Co-Simulation source around the ODE), and the documented failures."""
from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import tmr_cosim
from tmr_cosim.load import read
from tmr_cosim.scenario import ScenarioError, parse

from test_model_exchange import decay_fmu, _exact, run_failing  # noqa: F401 (the fixture is used by name)

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.usefixtures("tmr_runtime")


def _paper_as_one_ode(tmp_path, method="RK45", stop=0.3) -> Path:
    """scenarios/paper.toml with every block interface = "me", one ODE, a 1 ms grid."""
    text = (ROOT / "scenarios" / "paper.toml").read_text()
    text = re.sub(r'(\[blocks\.\w+\]\nfmu = "\w+")', r'\1\ninterface = "me"', text)
    text = re.sub(r"\nstep = [^\n]*", "\nstep = 1e-3", text, count=1)
    text = text.replace('algorithm = "gauss-seidel"',
                        f'algorithm = "gauss-seidel"\node_solver = "{method}"\n'
                        'ode_rtol = 1e-3\node_atol = 1e-6')
    path = tmp_path / "paper_ode.toml"
    path.write_text(text)
    return path


def test_the_paper_loop_as_one_ode_is_continuous_py_under_the_same_solver(tmp_path, fmu_dir):
    """Seven ME FMUs as one ODE under RK45 (rtol 1e-3, atol 1e-6) against continuous.py's
    plain-Python right-hand side under the same solve_ivp: the same number of right-hand-side
    evaluations (so the same steps) and every recorded value equal to round-off."""
    from tmr_cosim.continuous import COLUMNS, ContinuousLoop
    from tmr_cosim.reference_model import LoopConfig

    stop = 0.3
    sc = read(_paper_as_one_ode(tmp_path)).with_overrides(stop=stop, output_interval=1e-3)
    run = tmr_cosim.simulate(sc, fmu_dir=fmu_dir, build=False)
    ode = run.record["model_exchange"]["ode"]
    assert ode["method"] == "RK45" and ode["blocks"] == [
        "reference", "disturbance", "noise", "robot", "observer", "kinematic", "controller"]
    assert ode["external_inputs"] is False and ode["restarts"] == 1
    loop = ContinuousLoop(LoopConfig.from_scenario(read(ROOT / "scenarios" / "paper.toml")))
    cont, info = loop.run(stop=stop, method="RK45", rtol=1e-3, atol=1e-6, record_dt=1e-3)
    assert ode["derivatives"] == info["rhs_evaluations"]
    assert len(run.data) == len(cont) == 301
    for col in COLUMNS:
        scale = max(1.0, float(np.max(np.abs(cont[col]))))
        assert np.max(np.abs(run.data[col] - cont[col])) <= 1e-13 * scale, col


def _decay_ode(fmu, method="RK45", params="", rtol=1e-10, atol=1e-12, stop=1.0, extra="",
               blocks=None, connections=""):
    blocks = blocks if blocks is not None else (
        f'[blocks.d]\nfmu = "{fmu}"\n' + (f"parameters = {{ {params} }}\n" if params else ""))
    text = (f'name = "decay"\nconnections = [{connections}]\n[experiment]\nstep = 0.01\n'
            f'stop = {stop}\node_solver = "{method}"\node_rtol = {rtol}\node_atol = {atol}\n'
            f"{extra}{blocks}")
    return tmr_cosim.simulate(parse(text, str(fmu.with_suffix(".toml"))), build=False)


@pytest.mark.parametrize("method,tol", [("RK45", 1e-8), ("DOP853", 1e-9), ("Radau", 1e-8),
                                        ("LSODA", 1e-7), ("cvode", 1e-7)])
def test_one_ode_with_a_time_and_state_events_against_the_analytic_solution(decay_fmu,
                                                                            method, tol):
    """x' = -x from 1, reset to 1 by the time event at 0.5 s; the state event x = 0.7 comes
    at ln(1/0.7) = 0.3567 s and as long again after the reset: two crossings."""
    run = _decay_ode(decay_fmu, method)
    t, x = run.data["time"], run.data["d.x"]
    assert np.max(np.abs(x - _exact(t))) < tol
    assert x[t == 0.5][0] == 1.0
    crossings = run.data["d.crossings"]
    first = math.log(1 / 0.7)
    assert crossings[t < first - 1e-6].max() == 0 and crossings[(t > first) & (t < 0.5)].min() == 1
    assert crossings[-1] == 2
    ode = run.record["model_exchange"]["ode"]
    assert ode["events"] == 3 and ode["blocks"] == ["d"]


def test_two_blocks_chained_in_one_ode(decay_fmu):
    """a' = -a, b' = -b + a (b.u = a.x), both from 1: b = (1 + t) e^-t."""
    blocks = "".join(f'[blocks.{n}]\nfmu = "{decay_fmu}"\nparameters = {{ t_event = 10.0 }}\n'
                     for n in ("a", "b"))
    run = _decay_ode(decay_fmu, blocks=blocks, connections='"a.x -> b.u"')
    t = run.data["time"]
    assert np.max(np.abs(run.data["a.x"] - np.exp(-t))) < 1e-9
    assert np.max(np.abs(run.data["b.x"] - (1 + t) * np.exp(-t))) < 1e-9
    assert run.record["model_exchange"]["ode"]["blocks"] == ["a", "b"]


def test_a_table_around_the_ode_is_held_and_restarts_it(decay_fmu, tmp_path):
    """u from a table (a Co-Simulation block) into the ODE: held over each step, the solver
    restarted at every grid point; u = t, stepped first (Gauss-Seidel): x' = -x + t_k+1 over
    [t_k, t_k+1]."""
    table = tmp_path / "u.csv"
    table.write_text("time,u\n0,0\n1,1\n")
    blocks = (f'[blocks.src]\ntable = "{table}"\n[blocks.d]\nfmu = "{decay_fmu}"\n'
              "parameters = { t_event = 10.0 }\n")
    run = _decay_ode(decay_fmu, blocks=blocks, connections='"src.u -> d.u"')
    x = 1.0
    expected = [x]
    for k in range(100):  # the exact solution of each step with u held at t_k
        u = 0.01 * (k + 1)  # Gauss-Seidel: the table stepped first, its value at t_k+1
        x = u + (x - u) * math.exp(-0.01)
        expected.append(x)
    assert np.max(np.abs(run.data["d.x"] - np.array(expected))) < 1e-9
    ode = run.record["model_exchange"]["ode"]
    assert ode["external_inputs"] is True and ode["restarts"] == 100 + ode["events"]


@pytest.mark.parametrize("params,method,call,who,words", [
    ("mode = 1", "RK45", "fmi2GetDerivatives", "d", "the derivative of state x is nan"),
    ("mode = 2", "RK45", "fmi2NewDiscreteStates", "the one ODE (d)",
     "the event iteration at t = 0.5 s did not settle"),
    ("mode = 4, t_event = 10.0", "RK45", "fmi2DoStep", "the one ODE (d)",
     "the one ODE's solver (RK45) failed at t = 0.99"),
])
def test_a_failing_ode_ends_the_run_in_one_line_naming_who_and_keeps_the_rows(
        decay_fmu, tmp_path, params, method, call, who, words):
    stderr, first, stopped, rows = run_failing(
        f'name = "decay"\nconnections = []\n[experiment]\nstep = 0.01\nstop = 2\n'
        f'ode_solver = "{method}"\n[blocks.d]\nfmu = "{decay_fmu}"\n'
        f"parameters = {{ {params} }}\n", tmp_path)
    assert re.match(rf"error: run stopped at t = \S+ s: {re.escape(who)}: {call} failed at "
                    r"t = \S+ s with status error; the FMU reported:", first), stderr
    assert words in stderr and "Traceback" not in stderr
    assert len(rows) == round(stopped / 0.01) + 2  # the header and t = 0 .. stopped kept
    assert json.loads((tmp_path / "out" / "run.json").read_text())["status"] == "failed"


def test_a_block_that_terminates_ends_the_ode_at_that_time(decay_fmu):
    run = _decay_ode(decay_fmu, params="mode = 3")
    assert run.terminated is not None and abs(run.terminated.time - 0.5) < 1e-12
    assert run.data["time"][-1] <= 0.5 + 1e-12


# ------------------------------------------------------------------ settings
@pytest.mark.parametrize("extra,where,words", [
    ('ode_solver = "ode45"', "experiment.ode_solver", "'ode45' is not one of"),
    ('ode_solver = "RK45"\node_rtol = 0', "experiment.ode_rtol", "must be a positive number"),
    ('ode_solver = "RK45"\node_atol = -1', "experiment.ode_atol", "must be a positive number"),
    ('ode_solver = "RK45"\node_max_step = -1', "experiment.ode_max_step",
     "must not be negative"),
    ('ode_solver = "RK45"\nalgorithm = "jacobi"', "experiment.ode_solver",
     'it needs algorithm = "gauss-seidel"'),
    ('ode_solver = "RK45"\nstep_tolerance = 1e-3\ninput_interpolation = "none"',
     "experiment.ode_solver", "cannot be combined with the step control"),
])
def test_bad_ode_settings_are_named(extra, where, words, decay_fmu):
    text = (f'name = "x"\nconnections = []\n[experiment]\nstop = 1\nstep = 0.01\n{extra}\n'
            f'[blocks.d]\nfmu = "{decay_fmu}"\n')
    with pytest.raises(ScenarioError) as info:
        tmr_cosim.validate(parse(text, "x.toml"))
    assert any(p.where == where and words in p.message for p in info.value.problems), \
        [str(p) for p in info.value.problems]


def test_an_ode_without_me_blocks_and_a_block_solver_inside_it_are_refused(fmu_dir,
                                                                          decay_fmu):
    text = ('name = "x"\nconnections = []\n[experiment]\nstop = 1\node_solver = "RK45"\n'
            '[blocks.r]\nfmu = "TrackedRobot"\n')
    with pytest.raises(ScenarioError, match='no block runs as Model Exchange: give the blocks '
                       'of the ODE interface = "me"'):
        tmr_cosim.validate(parse(text, "x.toml"), fmu_dir=fmu_dir)
    text = ('name = "x"\nconnections = []\n[experiment]\nstop = 1\nstep = 0.01\n'
            f'ode_solver = "RK45"\n[blocks.d]\nfmu = "{decay_fmu}"\n'
            'solver = { method = "rk4" }\n')
    with pytest.raises(ScenarioError, match=r"d\.solver.*one ODE \(experiment\.ode_solver = "
                       r"\"RK45\"\): its own solver table does not apply"):
        tmr_cosim.validate(parse(text, "x.toml"))


def test_the_ode_settings_on_the_command_line_in_validate_and_in_the_scenario_written(
        tmp_path, fmu_dir):
    path = _paper_as_one_ode(tmp_path)
    proc = subprocess.run([sys.executable, "-m", "tmr_cosim", "validate", str(path),
                           "--ode-solver", "DOP853", "--ode-rtol", "1e-6"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert ("one ODE: DOP853, rtol 1e-06, atol 1e-06, no step limit, of reference, "
            "disturbance, noise, robot, observer, kinematic, controller") in proc.stdout
    out = tmp_path / "o"
    proc = subprocess.run([sys.executable, "-m", "tmr_cosim", "run", str(path), "--stop-time",
                           "0.01", "--ode-solver", "DOP853", "--ode-rtol", "1e-6",
                           "--no-plots", "--out", str(out)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    written = (out / "scenario.toml").read_text()
    assert 'ode_solver = "DOP853"' in written and "ode_rtol = 1e-06" in written
    ode = json.loads((out / "run.json").read_text())["model_exchange"]["ode"]
    assert (ode["method"], ode["rtol"], ode["atol"]) == ("DOP853", 1e-6, 1e-6)


@pytest.mark.slow
def test_a_sweep_over_the_ode_tolerance_gives_each_runs_own_numbers(tmp_path):
    """The one ODE's settings as sweep keys: two runs of paper_ode.toml at rtol 1e-3 and
    1e-5 on one Dask worker, each row equal to the same run made by simulate()."""
    import csv

    sweep = tmp_path / "ode.toml"
    sweep.write_text(f'name = "ode_rtol"\nscenario = "{ROOT / "scenarios" / "paper_ode.toml"}"\n'
                     'metrics = ["iae_znn_v", "iae_znn_omega"]\n[experiment]\nstop = 0.1\n'
                     '[grid]\n"experiment.ode_rtol" = [1e-3, 1e-5]\n')
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "tmr_cosim", "sweep", str(sweep), "--workers", "1",
                        "--out", str(out), "--quiet"], capture_output=True, text=True,
                       timeout=900)
    assert r.returncode == 0, r.stderr
    with open(out / "sweep.csv") as f:
        rows = list(csv.DictReader(f))
    assert [row["status"] for row in rows] == ["done", "done"]
    for row in rows:
        rtol = float(row["experiment.ode_rtol"])
        run = tmr_cosim.simulate("paper_ode", stop_time=0.1, ode_rtol=rtol,
                                 metrics=["iae_znn_v", "iae_znn_omega"])
        assert run.record["model_exchange"]["ode"]["rtol"] == rtol
        for name in ("iae_znn_v", "iae_znn_omega"):
            assert float(row[name]) == run.metrics[name], (rtol, name)
    assert rows[0]["iae_znn_v"] != rows[1]["iae_znn_v"]


def test_the_evaluation_in_c_gives_the_python_loops_bits(tmp_path, fmu_dir, monkeypatch):
    """The one ODE's right-hand side and grid evaluations in C (the stepping kernel's
    ode_evaluate, fmu/ode_fast.py) against ODEGroup.evaluate's Python loop: every value of
    the paper's loop as one ODE under RK45, the same right-hand sides."""
    from tmr_cosim import runtime
    from tmr_cosim.fmu import ode_group

    if runtime.stepper() is None:
        pytest.skip(f"no stepping kernel here: {runtime.stepper_reason()}")
    sc = read(_paper_as_one_ode(tmp_path)).with_overrides(stop=0.3, output_interval=1e-3)
    fast = tmr_cosim.simulate(sc, fmu_dir=fmu_dir, build=False)
    monkeypatch.setattr(ode_group, "c_evaluation", lambda members, nx: None)
    slow = tmr_cosim.simulate(sc, fmu_dir=fmu_dir, build=False)
    assert fast.data.dtype == slow.data.dtype and len(fast.data) == 301
    for name in fast.data.dtype.names:
        assert fast.data[name].tobytes() == slow.data[name].tobytes(), name
    assert fast.record["model_exchange"] == slow.record["model_exchange"]


@pytest.mark.parametrize("method", ["RK45", "RK23", "DOP853"])
def test_the_grid_points_dense_output_is_scipys_to_the_bit(method):
    """ode_fast.dense_at (RK45's and RK23's interpolant computed without scipy's set-up for
    one point) against the solver step's own dense output, at points across a step."""
    import scipy.integrate as si

    from tmr_cosim.fmu.ode_fast import dense_at

    solver = getattr(si, method)(lambda t, y: np.array([y[1], -np.sin(y[0]) - 0.1 * y[1]]),
                                 0.0, np.array([1.0, 0.0]), 10.0, rtol=1e-3, atol=1e-6)
    for _ in range(5):
        solver.step()
        dense = solver.dense_output()
        for x in (0.0, 0.1, 1 / 3, 0.5, 0.999, 1.0):
            t = dense.t_old + x * (dense.t - dense.t_old)
            assert dense_at(dense, t).tobytes() == dense(t).tobytes(), (method, x)
