"""Model Exchange both ways (issue 37): the blocks as FMI 2.0 ME FMUs (checked by fmpy, against
an analytic solution, and against their own Co-Simulation path), ME FMUs as blocks of the
master (fmu/model_exchange.py: euler, rk4, cvode; time and state events) with the tests' own
small C ME FMU (tests/data/me_decay.c) against its analytic solution, and the refusals."""
from __future__ import annotations

import contextlib
import ctypes
import dataclasses
import io
import math
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

import tmr_cosim
from tmr_cosim.load import read
from tmr_cosim.scenario import ScenarioError, parse

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"
ME_BLOCKS = ("TrackedRobot", "FTESO", "LESO", "FESO", "HOSMO", "KinematicController", "FXZNN",
             "FigureEight", "Disturbance", "Noise")

pytestmark = pytest.mark.usefixtures("tmr_runtime")


# ------------------------------------------------------------ the blocks as ME FMUs
def test_every_block_but_the_motors_declares_model_exchange(fmu_dir):
    """FMI 2.0 and 3.0 alike: one FMU, both interfaces, the der() variables the derivatives
    of the states they name."""
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    for name in ME_BLOCKS + ("TrackMotors",):
        path = fmu_dir / f"{name}.fmu"
        md = read_model_description(str(path))
        assert validate_fmu(str(path)) == [], name
        if name == "TrackMotors":
            assert md.modelExchange is None
            assert read_model_description(
                str(fmu_dir / "fmi3" / f"{name}.fmu")).modelExchange is None
            continue
        assert md.modelExchange.modelIdentifier == md.coSimulation.modelIdentifier
        states = [d.variable.derivative.name for d in md.derivatives]
        assert [d.variable.name for d in md.derivatives] == [f"der({s})" for s in states]
        assert md.numberOfEventIndicators == 0
        # the FMI 3.0 FMU has both interfaces too: the same states, in the same order, their
        # derivatives at the same value references
        path3 = fmu_dir / "fmi3" / f"{name}.fmu"
        md3 = read_model_description(str(path3))
        assert validate_fmu(str(path3)) == [], name
        assert md3.modelExchange.modelIdentifier == md3.coSimulation.modelIdentifier
        assert md3.modelExchange.needsCompletedIntegratorStep is False
        assert [d.variable.derivative.name for d in md3.derivatives] == states
        assert [d.variable.valueReference for d in md3.derivatives] == \
            [d.variable.valueReference for d in md.derivatives]
        assert md3.numberOfEventIndicators == 0


def _robot_inputs(tau, stop):
    signals = np.array([(0.0, tau, tau), (stop, tau, tau)],
                       dtype=[("time", float), ("tau_l", float), ("tau_r", float)])
    return signals


@pytest.mark.parametrize("solver", ["Euler", "CVode"])
def test_robot_me_in_fmpy_against_the_analytic_solution(fmu_dir, solver):
    """Equal torques tau, no disturbance: omega stays 0, v = a t with a = 2 tau / (r m),
    x = a t^2 / 2, y = xi t (the lateral skid): fmpy's own ME simulation.  Forward Euler at
    h gives x_n = a t_n (t_n - h) / 2 exactly (to round-off); CVODE the solution to its
    tolerance."""
    from fmpy import simulate_fmu

    tau, stop, h = 3.0, 1.0, 1e-3
    m, r, xi = 150.0, 0.1, 0.01
    a = 2 * tau / (r * m)
    with contextlib.redirect_stdout(io.StringIO()):
        res = simulate_fmu(str(fmu_dir / "TrackedRobot.fmu"), fmi_type="ModelExchange",
                           solver=solver, stop_time=stop, output_interval=h,
                           relative_tolerance=1e-10, input=_robot_inputs(tau, stop),
                           output=["x", "y", "v", "omega"], record_events=False)
    t = res["time"]
    assert len(t) == 1001
    expected_x = a * t * (t - h) / 2 if solver == "Euler" else a * t ** 2 / 2
    assert np.max(np.abs(res["v"] - a * t)) < 1e-9
    assert np.max(np.abs(res["x"] - expected_x)) < 1e-9
    assert np.max(np.abs(res["y"] - xi * t)) < 1e-12
    assert np.all(res["omega"] == 0.0)


def test_derivative_variables_are_the_right_hand_side(fmu_dir):
    """der(v) read as a variable equals fmi2GetDerivatives and the model's formula
    ((tau_l + tau_r)/r + m xi omega)/m at the start."""
    from fmpy import extract
    from fmpy.fmi2 import FMU2Model
    from fmpy import read_model_description

    path = fmu_dir / "TrackedRobot.fmu"
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzip = extract(str(path))
    try:
        fmu = FMU2Model(guid=md.guid, unzipDirectory=unzip,
                        modelIdentifier=md.modelExchange.modelIdentifier, instanceName="r")
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.setReal([vr["omega0"]], [0.5])
        fmu.exitInitializationMode()
        fmu.newDiscreteStates()
        fmu.enterContinuousTimeMode()
        fmu.setReal([vr["tau_l"], vr["tau_r"]], [2.0, 1.0])
        dx = (ctypes.c_double * 5)()
        fmu.getDerivatives(dx, 5)
        ders = fmu.getReal([vr[f"der({n})"] for n in ("x", "y", "theta", "v", "omega")])
        assert list(dx) == ders
        assert ders[3] == ((2.0 + 1.0) / 0.1 + 150.0 * 0.01 * 0.5) / 150.0
        assert ders[2] == 0.5  # der(theta) = omega
        fmu.terminate()
        fmu.freeInstance()
    finally:
        shutil.rmtree(unzip, ignore_errors=True)


def test_a_cs_instance_reads_der_with_its_outputs_at_the_state_of_now(fmu_dir):
    """A Co-Simulation host that reads every variable at once, der() among them (libcosim
    does), gets the values after the steps the C kernel made, and der(x) = v cos(theta),
    der(theta) = omega of them (it read zeros, the values before the first step)."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    path = fmu_dir / "TrackedRobot.fmu"
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzip = extract(str(path))
    try:
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip,
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName="r")
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.setReal([vr["tau_l"], vr["omega0"]], [1.0, 0.5])
        fmu.exitInitializationMode()
        names = ("x", "theta", "v", "omega")
        for k in range(3):
            fmu.doStep(currentCommunicationPoint=k * 0.01, communicationStepSize=0.01)
            alone = fmu.getReal([vr[n] for n in names])
            both = fmu.getReal([vr[n] for n in names] + [vr["der(x)"], vr["der(theta)"]])
            assert both[:4] == alone and alone[2] != 0.0
            x, theta, v, omega = alone
            (xi,) = fmu.getReal([vr["xi"]])
            assert both[4] == v * math.cos(theta) - xi * math.sin(theta)
            assert both[5] == omega
        fmu.terminate()
        fmu.freeInstance()
    finally:
        shutil.rmtree(unzip, ignore_errors=True)


def _logged_model(path, kind, messages=None):
    """An instance of ``path`` (fmpy's FMU2Model or FMU2Slave) whose messages are kept (in
    ``messages``, where given)."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import (FMU2Model, FMU2Slave, fmi2CallbackFunctions,
                           fmi2CallbackLoggerTYPE, defaultCallbacks)

    md = read_model_description(str(path))
    unzip = extract(str(path))
    cls = FMU2Model if kind == "me" else FMU2Slave
    fmu = cls(guid=md.guid, unzipDirectory=unzip,
              modelIdentifier=md.coSimulation.modelIdentifier, instanceName="i")
    messages = [] if messages is None else messages
    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(
        lambda env, name, status, cat, msg: messages.append(msg.decode()))
    cb.allocateMemory, cb.freeMemory = defaultCallbacks.allocateMemory, defaultCallbacks.freeMemory
    fmu._keep = cb
    fmu.instantiate(callbacks=cb)
    return fmu, messages, unzip


def test_the_me_state_machine_refuses_by_name(fmu_dir):
    from fmpy.fmi1 import FMICallException

    fmu, messages, unzip = _logged_model(fmu_dir / "TrackedRobot.fmu", "me")
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        x = (ctypes.c_double * 5)()
        with pytest.raises(FMICallException):  # Event Mode: not yet continuous
            fmu.setContinuousStates(x, 5)
        assert "fmi2SetContinuousStates: illegal call sequence: not allowed in state " \
               "EventMode" in messages[-1]
        fmu.enterContinuousTimeMode()
        with pytest.raises(FMICallException):
            fmu.getDerivatives(x, 3)
        assert messages[-1] == ("fmi2GetDerivatives: nx = 3, but this FMU has 5 continuous "
                                "states")
        status = fmu.dll.fmi2DoStep(ctypes.c_void_p(fmu.component), ctypes.c_double(0.0),
                                    ctypes.c_double(1e-3), 1)
        assert status == 3
        assert messages[-1] == ("fmi2DoStep: a Co-Simulation function, and this instance was "
                                "made for Model Exchange")
        fmu.getContinuousStates(x, 5)
        fmu.setTime(0.25)
        fmu.setContinuousStates(x, 5)  # and it goes on
        fmu.terminate()
        fmu.freeInstance()
    finally:
        shutil.rmtree(unzip, ignore_errors=True)
    cs, messages, unzip = _logged_model(fmu_dir / "TrackedRobot.fmu", "cs")
    try:
        status = cs.dll.fmi2SetTime(ctypes.c_void_p(cs.component), ctypes.c_double(0.0))
        assert status == 3
        assert messages[-1] == ("fmi2SetTime: a Model Exchange function, and this instance "
                                "was made for Co-Simulation")
        cs.freeInstance()
    finally:
        shutil.rmtree(unzip, ignore_errors=True)


def test_the_motors_refuse_model_exchange(fmu_dir):
    messages = []
    with pytest.raises(Exception, match="Failed to instantiate"):
        _logged_model(fmu_dir / "TrackMotors.fmu", "me", messages)
    assert messages[-1].startswith("fmi2Instantiate: TypeError: TrackMotors supports "
                                   "Co-Simulation only")


def _all_me(sc, solver):
    return dataclasses.replace(sc, blocks=tuple(
        dataclasses.replace(b, interface="me", solver=dict(solver)) for b in sc.blocks))


def test_paper_loop_of_me_fmus_under_rk4_equals_the_cs_blocks_held(fmu_dir):
    """A second computation path: all eight blocks as ME FMUs, each integrated over the
    communication step by the master's RK4 with held inputs, against the same blocks' own RK4
    (Co-Simulation, held inputs): every value of every row equal."""
    sc = read(ROOT / "scenarios" / "paper.toml").with_overrides(
        stop=0.05, input_interpolation="none", output_interval=1e-3)
    cs = tmr_cosim.simulate(sc, fmu_dir=fmu_dir, build=False)
    me = tmr_cosim.simulate(_all_me(sc, {"method": "rk4"}), fmu_dir=fmu_dir, build=False)
    assert cs.data.dtype.names == me.data.dtype.names
    for name in cs.data.dtype.names:
        assert np.array_equal(cs.data[name], me.data[name]), name
    said = me.record["model_exchange"]
    assert sorted(said) == sorted(b.name for b in sc.blocks)
    assert said["robot"]["method"] == "rk4" and said["robot"]["steps"] == 500
    assert said["robot"]["derivatives"] == 2000  # four stages a step


# ------------------------------------------------------ the tests' own C ME FMU
_DECAY_XML = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Decay" guid="{decay-test-0001}"
  numberOfEventIndicators="1">
  <ModelExchange modelIdentifier="Decay"/>
  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.01"/>
  <ModelVariables>
    <ScalarVariable name="x" valueReference="0" causality="output" variability="continuous"
      initial="calculated"><Real/></ScalarVariable>
    <ScalarVariable name="der(x)" valueReference="1" causality="local"
      variability="continuous" initial="calculated"><Real derivative="1"/></ScalarVariable>
    <ScalarVariable name="k" valueReference="2" causality="parameter" variability="fixed">
      <Real start="1"/></ScalarVariable>
    <ScalarVariable name="x0" valueReference="3" causality="parameter" variability="fixed">
      <Real start="1"/></ScalarVariable>
    <ScalarVariable name="t_event" valueReference="4" causality="parameter"
      variability="fixed"><Real start="0.5"/></ScalarVariable>
    <ScalarVariable name="threshold" valueReference="5" causality="parameter"
      variability="fixed"><Real start="0.7"/></ScalarVariable>
    <ScalarVariable name="crossings" valueReference="6" causality="output"
      variability="discrete" initial="calculated"><Real/></ScalarVariable>
    <ScalarVariable name="mode" valueReference="7" causality="parameter" variability="fixed">
      <Integer start="0"/></ScalarVariable>
    <ScalarVariable name="u" valueReference="8" causality="input" variability="continuous">
      <Real start="0"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs><Unknown index="1" dependencies=""/><Unknown index="7" dependencies=""/></Outputs>
    <Derivatives><Unknown index="2"/></Derivatives>
    <InitialUnknowns><Unknown index="1"/><Unknown index="2"/><Unknown index="7"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""


def build_decay_fmu(work: Path, source: str, xml: str, platform: str) -> Path:
    """The tests' ME FMU Decay.fmu in ``work``: tests/data/``source`` compiled, with the model
    description ``xml``, its library in ``binaries/<platform>/``."""
    if not shutil.which("gcc"):
        pytest.skip("no gcc to build the test's ME FMU")
    lib = work / "Decay.so"
    subprocess.run(["gcc", "-shared", "-fPIC", "-O2", "-fvisibility=hidden", "-I", str(DATA),
                    "-o", str(lib), str(DATA / source), "-lm"], check=True)
    fmu = work / "Decay.fmu"
    with zipfile.ZipFile(fmu, "w") as zf:
        zf.writestr("modelDescription.xml", xml)
        zf.write(lib, f"binaries/{platform}/Decay.so")
    return fmu


def run_failing(text: str, tmp_path: Path):
    """The scenario ``text`` run by the CLI into tmp_path/out, which must fail: (its stderr,
    its error line, the time it stopped at, the rows of its results.csv)."""
    out = tmp_path / "out"
    scenario = tmp_path / "decay.toml"
    scenario.write_text(text)
    proc = subprocess.run([sys.executable, "-m", "tmr_cosim", "run", str(scenario),
                           "--no-plots", "--out", str(out)], capture_output=True, text=True)
    assert proc.returncode != 0
    # the error line (a progress line may come first on a busy machine)
    first = next(ln for ln in proc.stderr.splitlines() if ln.startswith("error:"))
    stopped = float(re.search(r"run stopped at t = (\S+) s", first).group(1))
    return proc.stderr, first, stopped, (out / "results.csv").read_text().splitlines()


@pytest.fixture(scope="module")
def decay_fmu(tmp_path_factory) -> Path:
    return build_decay_fmu(tmp_path_factory.mktemp("decay"), "me_decay.c", _DECAY_XML,
                           "linux64")


def _decay(fmu, solver, stop=1.0, step=0.01, params="", table=None):
    conns = '"src.u -> d.u"' if table else ""
    text = (f'name = "decay"\nconnections = [{conns}]\n[experiment]\nstep = {step}\n'
            f'stop = {stop}\n'
            + (f'[blocks.src]\ntable = "{table}"\n' if table else "")
            + f'[blocks.d]\nfmu = "{fmu}"\nsolver = {solver}\n'
            + (f"parameters = {{ {params} }}\n" if params else ""))
    return tmr_cosim.simulate(parse(text, str(fmu.with_suffix(".toml"))), build=False)


def _exact(t, t_event=0.5):
    return np.where(t < t_event - 1e-12, np.exp(-t), np.exp(-(t - t_event)))


def test_an_me_only_fmu_runs_as_me_and_says_so(decay_fmu, fmu_cache):
    iface = fmu_cache.interface(decay_fmu)
    assert (iface.kind, iface.kinds, iface.state_names) == ("me", ("me",), ("x",))
    with pytest.raises(tmr_cosim.fmu.UnsupportedFMU, match="no Co-Simulation interface"):
        fmu_cache.interface(decay_fmu, "cs")


@pytest.mark.parametrize("solver,tol", [
    ('{ method = "euler", step = 1e-4 }', 2e-5),
    ('{ method = "rk4" }', 1e-9),
    ('{ method = "cvode", rtol = 1e-9 }', 1e-7),
])
def test_decay_with_time_and_state_events_against_the_analytic_solution(decay_fmu, solver, tol):
    run = _decay(decay_fmu, solver)
    t, x = run.data["time"], run.data["d.x"]
    assert np.max(np.abs(x - _exact(t))) < tol
    # the time event at 0.5 s set x back to 1 exactly; the state event (x = 0.7, downward) came
    # at ln(1/0.7) = 0.357 s and again 0.357 s after the reset
    assert x[t == 0.5][0] == 1.0
    crossings = run.data["d.crossings"]
    assert crossings[t < math.log(1 / 0.7) - 0.011].max() == 0
    assert crossings[(t > math.log(1 / 0.7) + 0.011) & (t < 0.5)].min() == 1
    assert crossings[-1] == 2


def test_rk4_is_fourth_order(decay_fmu):
    """Halving the sub-step divides RK4's error by about 16 (before the event)."""
    errs = []
    for step in (0.05, 0.025):
        run = _decay(decay_fmu, f'{{ method = "rk4", step = {step} }}', stop=0.4, step=0.1)
        errs.append(np.max(np.abs(run.data["d.x"] - _exact(run.data["time"]))))
    assert 14 < errs[0] / errs[1] < 18


def test_held_inputs_reach_the_me_fmu(decay_fmu, tmp_path):
    """u = 1 from a table: x' = -x + 1 held over each step; from x0 = 1 the state stays 1."""
    table = tmp_path / "u.csv"
    table.write_text("time,u\n0,1\n1,1\n")
    run = _decay(decay_fmu, '{ method = "cvode", rtol = 1e-10 }', table=table,
                 params="t_event = 10.0")
    assert np.max(np.abs(run.data["d.x"] - 1.0)) < 1e-9


@pytest.mark.parametrize("mode,call,words", [
    (1, "fmi2GetDerivatives", "the derivative of state x is nan at t = 0.5 s"),
    (2, "fmi2NewDiscreteStates", "the event iteration at t = 0.5 s did not settle: "
        "newDiscreteStatesNeeded after 100 calls of fmi2NewDiscreteStates"),
])
def test_a_failing_me_fmu_ends_the_run_naming_it_and_keeps_the_rows(decay_fmu, tmp_path,
                                                                     mode, call, words):
    stderr, _, _, rows = run_failing(
        f'name = "decay"\nconnections = []\n[experiment]\nstep = 0.01\nstop = 1\n'
        f'[blocks.d]\nfmu = "{decay_fmu}"\nsolver = {{ method = "rk4" }}\n'
        f"parameters = {{ mode = {mode} }}\n", tmp_path)
    assert (f"error: run stopped at t = 0.49 s: d: {call} failed at t = 0.49 s with status "
            "error; the FMU reported:" in stderr), stderr
    assert f"[error] {words}" in stderr
    assert len(rows) == 51  # the header and the rows of t = 0 .. 0.49 s are kept


def test_an_fmu_that_terminates_ends_the_run_at_that_time(decay_fmu):
    run = _decay(decay_fmu, '{ method = "rk4" }', params="mode = 3")
    assert run.terminated is not None
    assert abs(run.terminated.time - 0.5) < 1e-12
    assert run.data["time"][-1] <= 0.5 + 1e-12


# ------------------------------------------------------------------ the scenario file
@pytest.mark.parametrize("spec,words", [
    ('interface = "modelexchange"', 'must be "cs" (Co-Simulation) or "me"'),
    ('solver = { method = "ode45" }', "method = 'ode45' is not a solver of this master"),
    ('solver = { rtol = 0 }', "rtol = 0 must be a positive number"),
    ('solver = { tol = 1e-3 }', "unknown key 'tol'"),
    ('solver = "cvode"', "must be a table"),
])
def test_bad_me_settings_are_named(spec, words):
    text = f'name = "x"\nconnections = []\n[experiment]\n[blocks.r]\nfmu = "TrackedRobot"\n{spec}\n'
    with pytest.raises(ScenarioError, match="r\\.(interface|solver)") as info:
        parse(text, "x.toml")
    assert words in str(info.value)


def test_a_solver_for_a_cs_block_is_refused(fmu_dir):
    text = ('name = "x"\nconnections = []\n[experiment]\n[blocks.r]\nfmu = "TrackedRobot"\n'
            'solver = { method = "rk4" }\n')
    from tmr_cosim.fmu import FMUCache
    from tmr_cosim.scenario import check

    with pytest.raises(ScenarioError) as info:
        check(parse(text, "x.toml"), FMUCache(), fmu_dir)
    assert ('r.solver: error: is for a Model Exchange block, and TrackedRobot.fmu runs as '
            'Co-Simulation (interface = "me" chooses its Model Exchange interface)'
            in str(info.value))


def test_the_scenario_file_keeps_the_me_settings():
    text = ('name = "x"\nconnections = []\n[experiment]\n[blocks.r]\nfmu = "TrackedRobot"\n'
            'interface = "me"\nsolver = { method = "cvode", rtol = 1e-08 }\n')
    sc = parse(text, "x.toml")
    again = parse(sc.to_toml(), "x.toml")
    assert again.block("r").interface == "me"
    assert again.block("r").solver == {"method": "cvode", "rtol": 1e-08}


# ------------------------------------------------------------------ third-party ME hosts
HOSTS = Path.home() / ".cache" / "tmr-hosts"
FMUSIM = HOSTS / "fmusim" / "bin" / "fmusim"
FMUCHECK = HOSTS / "fmucheck" / "fmuCheck.linux64"


@pytest.mark.slow
@pytest.mark.skipif(not FMUSIM.is_file(), reason="fmusim is not built "
                    "(../shared/hosts/build-fmusim.sh)")
@pytest.mark.parametrize("version", ["2", "3"])
@pytest.mark.parametrize("block", ME_BLOCKS)
def test_fmusim_runs_each_block_as_me_like_fmpy(fmu_dir, tmp_path, block, version):
    """Reference-FMUs' fmusim --interface-type me (Euler, 1 ms, PATH only) against fmpy's
    simulate_fmu(fmi_type="ModelExchange", solver="Euler") with the same step: the same
    values to round-off; both with the FMU's start values and zero inputs; FMI 2.0 and 3.0."""
    import csv

    from fmpy import simulate_fmu

    path = fmu_dir / ("fmi3" if version == "3" else "") / f"{block}.fmu"
    out = tmp_path / "fmusim.csv"
    r = subprocess.run([str(FMUSIM), "--interface-type", "me", "--solver", "euler",
                        "--stop-time", "0.1", "--output-interval", "1e-3", "--output-file",
                        str(out), str(path)], capture_output=True, text=True,
                       env={"PATH": "/usr/bin:/bin"}, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    with open(out) as f:
        rows = list(csv.reader(f))
    ours = simulate_fmu(str(path), fmi_type="ModelExchange", solver="Euler", step_size=1e-3,
                        stop_time=0.1, output_interval=1e-3, record_events=False)
    header = [h.strip('"') for h in rows[0]]
    assert len(rows) - 1 == len(ours) == 101
    for j, name in enumerate(header[1:], 1):
        theirs = np.array([float(row[j]) for row in rows[1:]])
        assert np.allclose(theirs, ours[name], rtol=1e-12, atol=1e-14), name
    if block == "TrackedRobot":  # zero torques from rest: only the offset xi moves it
        assert np.allclose(ours["y"], 0.01 * ours["time"], rtol=1e-12, atol=1e-15)


@pytest.mark.slow
@pytest.mark.skipif(not FMUCHECK.is_file(), reason="fmuCheck is not built "
                    "(../shared/hosts/build-fmucheck.sh)")
@pytest.mark.parametrize("block", ME_BLOCKS)
def test_the_compliance_checker_runs_each_block_as_me_clean(fmu_dir, tmp_path, block):
    r = subprocess.run([str(FMUCHECK), "-k", "me", "-s", "0.5", "-h", "0.01", "-o",
                        str(tmp_path / "out.csv"), str(fmu_dir / f"{block}.fmu")],
                       capture_output=True, text=True, env={"PATH": "/usr/bin:/bin"},
                       timeout=300)
    text = r.stdout + r.stderr
    assert r.returncode == 0, text
    assert "Simulation finished successfully at time 0.5" in text
    assert "\t0 Warning(s)\n\t0 Error(s)" in text, text[-2000:]
