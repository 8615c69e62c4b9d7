"""FMI 3.0 Model Exchange both ways (issue 37): the blocks' FMI 3.0 FMUs as ME FMUs (in fmpy,
against their FMI 2.0 twins and an analytic solution; tmr-fmi3's state machine and refusals),
and FMI 3.0 ME FMUs in the master (tmr_cosim.fmu.model_exchange3: on the grid and in the one
ODE; the tests' own C FMU me_decay3.c against its FMI 2.0 twin and its analytic solution; the
failures named with the FMI 3.0 functions)."""
from __future__ import annotations

import contextlib
import ctypes
import dataclasses
import io
import shutil
from pathlib import Path

import numpy as np
import pytest

import tmr_cosim
from tmr_cosim.load import read
from tmr_cosim.scenario import parse

from test_model_exchange import (ME_BLOCKS, _exact, _robot_inputs, build_decay_fmu,  # noqa: F401
                                 decay_fmu, run_failing)

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.usefixtures("tmr_runtime")


# ------------------------------------------------------------ the blocks as FMI 3.0 ME FMUs
def _fmpy_me(path, solver, inputs=None, stop=0.2):
    from fmpy import simulate_fmu

    with contextlib.redirect_stdout(io.StringIO()):
        return simulate_fmu(str(path), fmi_type="ModelExchange", solver=solver,
                            stop_time=stop, output_interval=1e-3, relative_tolerance=1e-8,
                            input=inputs, record_events=False)


@pytest.mark.parametrize("solver", ["Euler", "CVode"])
def test_fmpy_runs_each_block_fmi3_me_to_its_fmi2_me_bits(fmu_dir, solver):
    """fmpy's own ME loop over each block's FMI 3.0 FMU and its FMI 2.0 twin (the robot with
    torques, the others with their inputs at 0): every output at every row the same bits."""
    for name in ME_BLOCKS:
        inputs = _robot_inputs(3.0, 0.2) if name == "TrackedRobot" else None
        two = _fmpy_me(fmu_dir / f"{name}.fmu", solver, inputs)
        three = _fmpy_me(fmu_dir / "fmi3" / f"{name}.fmu", solver, inputs)
        assert two.dtype.names == three.dtype.names and len(two) == len(three) == 201, name
        for col in two.dtype.names:
            assert np.array_equal(two[col], three[col]), (name, col)
    if solver == "Euler":  # and it moves: x = a t (t - h) / 2 under equal torques
        t, x = three["time"], _fmpy_me(fmu_dir / "fmi3" / "TrackedRobot.fmu", solver,
                                       _robot_inputs(3.0, 0.2))["x"]
        a = 2 * 3.0 / (0.1 * 150.0)
        assert np.max(np.abs(x - a * t * (t - 1e-3) / 2)) < 1e-12


def _model3(path):
    """fmpy's FMU3Model of ``path``, instantiated, its messages kept."""
    from fmpy import extract, read_model_description
    from fmpy.fmi3 import FMU3Model

    md = read_model_description(str(path))
    unzip = extract(str(path))
    fmu = FMU3Model(guid=md.guid, unzipDirectory=unzip,
                    modelIdentifier=md.modelExchange.modelIdentifier, instanceName="i")
    messages = []
    fmu.instantiate(loggingOn=True,
                    logMessage=lambda env, status, cat, msg: messages.append(msg.decode()))
    return fmu, md, messages, unzip


def test_the_fmi3_me_state_machine_serves_and_refuses_by_name(fmu_dir):
    from fmpy.fmi1 import FMICallException

    fmu, md, messages, unzip = _model3(fmu_dir / "fmi3" / "TrackedRobot.fmu")
    vr = {v.name: v.valueReference for v in md.modelVariables}
    try:
        assert fmu.getNumberOfContinuousStates() == 5
        assert fmu.getNumberOfEventIndicators() == 0
        fmu.enterInitializationMode(startTime=0.0)
        fmu.setFloat64([vr["x0"], vr["omega0"]], [2.0, 0.5])
        x = (ctypes.c_double * 5)()
        fmu.getContinuousStates(x, 5)  # FMI 3.0: the states also in Initialization Mode
        assert list(x)[0] == 2.0 and list(x)[4] == 0.5
        fmu.exitInitializationMode()   # now in Event Mode
        with pytest.raises(FMICallException):
            fmu.enterEventMode()       # FMI 3.0: from Continuous-Time Mode only
        assert messages[-1] == ("fmi3EnterEventMode: illegal call sequence: not allowed in "
                                "state EventMode")
        with pytest.raises(FMICallException):
            fmu.setContinuousStates(x, 5)
        assert messages[-1] == ("fmi3SetContinuousStates: illegal call sequence: not allowed "
                                "in state EventMode")
        fmu.fmi3EvaluateDiscreteStates(fmu.component)
        assert fmu.updateDiscreteStates() == (False, False, False, False, False, 0.0)
        fmu.enterContinuousTimeMode()
        fmu.setFloat64([vr["tau_l"], vr["tau_r"]], [2.0, 1.0])
        dx = (ctypes.c_double * 5)()
        fmu.getContinuousStateDerivatives(dx, 5)
        assert dx[3] == ((2.0 + 1.0) / 0.1 + 150.0 * 0.01 * 0.5) / 150.0 and dx[2] == 0.5
        assert list(dx) == fmu.getFloat64([vr[f"der({n})"]
                                           for n in ("x", "y", "theta", "v", "omega")])
        with pytest.raises(FMICallException):
            fmu.getContinuousStateDerivatives(dx, 3)
        assert messages[-1] == ("fmi3GetContinuousStateDerivatives: nx = 3, but this FMU "
                                "has 5 continuous states")
        assert fmu.completedIntegratorStep() == (False, False)
        rc = fmu.dll.fmi3DoStep(ctypes.c_void_p(fmu.component), ctypes.c_double(0.0),
                                ctypes.c_double(1e-3), True, None, None, None, None)
        assert rc == 3 and messages[-1] == ("fmi3DoStep: a Co-Simulation function, and this "
                                            "instance was made for Model Exchange")
        fmu.setTime(0.25)
        fmu.setContinuousStates(x, 5)  # and it goes on
        fmu.enterEventMode()
        fmu.terminate()
        fmu.freeInstance()
    finally:
        shutil.rmtree(unzip, ignore_errors=True)


def test_an_fmi3_cs_instance_refuses_the_me_calls_by_name(fmu_dir):
    from fmpy import extract, read_model_description
    from fmpy.fmi3 import FMU3Slave

    path = fmu_dir / "fmi3" / "TrackedRobot.fmu"
    md = read_model_description(str(path))
    unzip = extract(str(path))
    messages = []
    cs = FMU3Slave(guid=md.guid, unzipDirectory=unzip,
                   modelIdentifier=md.coSimulation.modelIdentifier, instanceName="c")
    try:
        cs.instantiate(loggingOn=True,
                       logMessage=lambda env, status, cat, msg: messages.append(msg.decode()))
        c = ctypes.c_void_p(cs.component)
        n = ctypes.c_size_t()
        calls = [
            (lambda: cs.dll.fmi3EnterEventMode(c), "fmi3EnterEventMode: this FMU has no "
             "Event Mode in Co-Simulation (hasEventMode is false)"),
            (lambda: cs.dll.fmi3SetTime(c, ctypes.c_double(0.0)), "fmi3SetTime: a Model "
             "Exchange function, and this instance was made for Co-Simulation"),
            (lambda: cs.dll.fmi3GetNumberOfContinuousStates(c, ctypes.byref(n)),
             "fmi3GetNumberOfContinuousStates: a Model Exchange function, and this instance "
             "was made for Co-Simulation"),
            (lambda: cs.dll.fmi3EvaluateDiscreteStates(c), "fmi3EvaluateDiscreteStates: this "
             "FMU has no Event Mode in Co-Simulation (hasEventMode is false)"),
        ]
        for call, words in calls:
            assert call() == 3
            assert messages[-1] == words
        cs.freeInstance()
    finally:
        shutil.rmtree(unzip, ignore_errors=True)


# ------------------------------------------------------------ FMI 3.0 ME FMUs in the master
def _versions(sc, version, interface="me", solver=None):
    return dataclasses.replace(sc, blocks=tuple(
        dataclasses.replace(b, interface=interface, fmi_version=version,
                            solver=dict(solver) if solver else b.solver)
        for b in sc.blocks))


def _equal(a, b):
    assert a.data.dtype.names == b.data.dtype.names and len(a.data) == len(b.data)
    for name in a.data.dtype.names:
        assert np.array_equal(a.data[name], b.data[name]), name


def test_the_paper_loop_of_fmi3_me_fmus_equals_fmi2_on_the_grid_and_as_one_ode(fmu_dir):
    """The paper's eight blocks as FMI 3.0 ME FMUs: under the master's RK4 on the grid, and
    seven of them as one ODE under RK45, every value of every row equal to the FMI 2.0 ME
    FMUs' (the same right-hand sides through another interface); a scenario that mixes the
    two standards in one ODE too."""
    sc = read(ROOT / "scenarios" / "paper.toml").with_overrides(
        stop=0.05, input_interpolation="none", output_interval=1e-3)
    rk4 = {"method": "rk4"}
    two = tmr_cosim.simulate(_versions(sc, "2", solver=rk4), fmu_dir=fmu_dir, build=False)
    three = tmr_cosim.simulate(_versions(sc, "3", solver=rk4), fmu_dir=fmu_dir, build=False)
    _equal(two, three)
    assert three.record["model_exchange"]["robot"]["derivatives"] == 2000
    ode = read(ROOT / "scenarios" / "paper_ode.toml").with_overrides(stop=0.3)
    two = tmr_cosim.simulate(_versions(ode, "2"), fmu_dir=fmu_dir, build=False)
    three = tmr_cosim.simulate(_versions(ode, "3"), fmu_dir=fmu_dir, build=False)
    _equal(two, three)
    mixed = dataclasses.replace(ode, blocks=tuple(
        dataclasses.replace(b, fmi_version="3" if i % 2 else "2")
        for i, b in enumerate(ode.blocks)))
    _equal(two, tmr_cosim.simulate(mixed, fmu_dir=fmu_dir, build=False))
    said = three.record["model_exchange"]["ode"]
    assert said["method"] == "RK45" and len(said["blocks"]) == 7


_DECAY3_XML = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="Decay" instantiationToken="{decay-test-0003}">
  <ModelExchange modelIdentifier="Decay" needsCompletedIntegratorStep="false"/>
  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.01"/>
  <ModelVariables>
    <Float64 name="x" valueReference="0" causality="output" variability="continuous"
      initial="calculated"/>
    <Float64 name="der(x)" valueReference="1" causality="local" variability="continuous"
      initial="calculated" derivative="0"/>
    <Float64 name="k" valueReference="2" causality="parameter" variability="fixed" start="1"/>
    <Float64 name="x0" valueReference="3" causality="parameter" variability="fixed" start="1"/>
    <Float64 name="t_event" valueReference="4" causality="parameter" variability="fixed"
      start="0.5"/>
    <Float64 name="threshold" valueReference="5" causality="parameter" variability="fixed"
      start="0.7"/>
    <Float64 name="crossings" valueReference="6" causality="output" variability="discrete"
      initial="calculated"/>
    <Int32 name="mode" valueReference="7" causality="parameter" variability="fixed" start="0"/>
    <Float64 name="u" valueReference="8" causality="input" variability="continuous" start="0"/>
    <Float64 name="time" valueReference="9" causality="independent" variability="continuous"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="0" dependencies=""/>
    <Output valueReference="6" dependencies=""/>
    <ContinuousStateDerivative valueReference="1"/>
    <InitialUnknown valueReference="0"/>
    <InitialUnknown valueReference="1"/>
    <InitialUnknown valueReference="6"/>
    <EventIndicator valueReference="0"/>
  </ModelStructure>
</fmiModelDescription>
"""


@pytest.fixture(scope="module")
def decay3_fmu(tmp_path_factory) -> Path:
    return build_decay_fmu(tmp_path_factory.mktemp("decay3"), "me_decay3.c", _DECAY3_XML,
                           "x86_64-linux")


def _decay(fmu, solver=None, ode=None, params="", stop=1.0):
    text = (f'name = "decay"\nconnections = []\n[experiment]\nstep = 0.01\nstop = {stop}\n'
            + (f'ode_solver = "{ode}"\node_rtol = 1e-8\node_atol = 1e-10\n' if ode else "")
            + f'[blocks.d]\nfmu = "{fmu}"\n' + (f"solver = {solver}\n" if solver else "")
            + (f"parameters = {{ {params} }}\n" if params else ""))
    return tmr_cosim.simulate(parse(text, str(fmu.with_suffix(".toml"))), build=False)


@pytest.mark.parametrize("solver,ode,tol", [
    ('{ method = "euler", step = 1e-4 }', None, 2e-5),
    ('{ method = "rk4" }', None, 1e-9),
    ('{ method = "cvode", rtol = 1e-9 }', None, 1e-7),
    (None, "RK45", 1e-6),
    (None, "cvode", 1e-6),
])
def test_an_fmi3_me_fmu_with_events_equals_its_fmi2_twin_and_the_analytic_solution(
        decay_fmu, decay3_fmu, solver, ode, tol):
    """The tests' own ME FMU as FMI 3.0 (me_decay3.c: the same model behind the FMI 3.0
    functions): its time event at 0.5 s and its two state events at x = 0.7, on the grid
    under each solver and as one ODE, the same bits as the FMI 2.0 FMU and the analytic
    solution to each solver's accuracy."""
    three = _decay(decay3_fmu, solver, ode)
    _equal(_decay(decay_fmu, solver, ode), three)
    t, x = three.data["time"], three.data["d.x"]
    assert np.max(np.abs(x - _exact(t))) < tol
    assert x[t == 0.5][0] == 1.0 and three.data["d.crossings"][-1] == 2


@pytest.mark.parametrize("mode,ode,call,words", [
    (1, None, "fmi3GetContinuousStateDerivatives", "the derivative of state x is nan"),
    (2, None, "fmi3UpdateDiscreteStates", "newDiscreteStatesNeeded after 100 calls of "
     "fmi3UpdateDiscreteStates"),
    (1, "RK45", "fmi3GetContinuousStateDerivatives", "the derivative of state x is nan"),
    (2, "RK45", "fmi3UpdateDiscreteStates", "the event iteration at t = 0.5 s did not settle"),
])
def test_a_failing_fmi3_me_fmu_is_named_with_the_fmi3_functions_and_the_rows_kept(
        decay3_fmu, tmp_path, mode, ode, call, words):
    stderr, first, stopped, rows = run_failing(
        f'name = "decay"\nconnections = []\n[experiment]\nstep = 0.01\nstop = 1\n'
        + (f'ode_solver = "{ode}"\n' if ode else "")
        + f'[blocks.d]\nfmu = "{decay3_fmu}"\n'
        + ("" if ode else 'solver = { method = "rk4" }\n')
        + f"parameters = {{ mode = {mode} }}\n", tmp_path)
    assert f": {call} failed at t = " in first and "fmi2" not in stderr, stderr
    assert words in stderr and "Traceback" not in stderr
    assert len(rows) == round(stopped / 0.01) + 2  # the header and t = 0 .. stopped kept


@pytest.mark.parametrize("ode", [None, "RK45"])
def test_an_fmi3_me_fmu_that_terminates_ends_the_run_at_that_time(decay3_fmu, ode):
    run = _decay(decay3_fmu, None if ode else '{ method = "rk4" }', ode, params="mode = 3")
    assert run.terminated is not None and abs(run.terminated.time - 0.5) < 1e-12
    assert run.data["time"][-1] <= 0.5 + 1e-12


def test_the_step_control_steps_fmi3_me_blocks_as_fmi2_ones(fmu_dir):
    """The robot and the observer as ME blocks under the master's RK4 with the step control
    (their FMU states got and set at every rejected step): FMI 3.0 and FMI 2.0, the same
    steps accepted and rejected and every value equal."""
    sc = read(ROOT / "scenarios" / "paper.toml").with_overrides(stop=0.05,
                                                                input_interpolation="none")
    runs = []
    for version in ("2", "3"):
        blocks = tuple(dataclasses.replace(b, fmi_version=version, **(
            {"interface": "me", "solver": {"method": "rk4"}}
            if b.name in ("robot", "observer") else {})) for b in sc.blocks)
        runs.append(tmr_cosim.simulate(dataclasses.replace(sc, blocks=blocks), fmu_dir=fmu_dir,
                                       build=False, step_tolerance=1e-3, step_max=5e-4))
    _equal(*runs)
    control = runs[1].record["step_control"]
    assert control == runs[0].record["step_control"] and control["rejected_steps"] > 0
