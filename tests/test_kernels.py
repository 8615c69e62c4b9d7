"""The blocks' C kernels (issue 36; tmr_core/kernels.py, runtime/tmr_kernel.h): every built-in
block is stepped by one where the core is compiled, and every value of whole runs equals the
blocks' Python path (``TMR_KERNELS=0``) to the bit: FMI 2.0 and 3.0, interpolated and held
inputs, the step control, the metrics, FMU states, the failures' messages."""
from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import tmr_cosim

ROOT = Path(__file__).resolve().parents[1]
#: runs that together hold every built-in block (the first test checks that they do)
RUNS = (("paper", {}), ("paper", {"observer": "LESO"}), ("paper", {"observer": "FESO"}),
        ("paper", {"observer": "HOSMO"}), ("paper_noisy", {}), ("paper_motors", {}))


@pytest.fixture(scope="module")
def compiled(fmu_dir):
    from tmr_cosim import core_build

    if core_build.for_this_python() is None:
        pytest.skip("no compiled core here: the blocks step in Python (no kernels)")
    return fmu_dir


def _run(monkeypatch, kernels: bool, scenario, **kw):
    monkeypatch.setenv("TMR_KERNELS", "1" if kernels else "0")
    return tmr_cosim.simulate(scenario, build=False, **kw)


def _same(a, b, what):
    assert a.dtype == b.dtype and len(a) == len(b), what
    for name in a.dtype.names:
        assert a[name].tobytes() == b[name].tobytes(), (what, name)


def test_every_built_in_block_is_stepped_by_its_kernel(compiled, monkeypatch):
    from tmr_cosim.locations import block_names

    covered = {}
    for scenario, swap in RUNS:
        run = _run(monkeypatch, True, scenario, swap=swap, stop_time=0.001,
                   fmu_dir=compiled)
        for name, f in run.record["provenance"]["fmus"].items():
            covered[f["model"]] = run.record["step"][name]
    assert set(covered) == set(block_names()), sorted(set(block_names()) - set(covered))
    assert all(p.startswith("C kernel (") for p in covered.values()), covered
    python = _run(monkeypatch, False, "paper", stop_time=0.001, fmu_dir=compiled)
    assert set(python.record["step"].values()) == {"Python (TMR_KERNELS=0)"}


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("coupling", ["linear", "none"])
def test_the_kernels_give_the_python_paths_bits(compiled, monkeypatch, fmi, coupling):
    """Every value of every step of every built-in block, 30 ms (300 steps) each."""
    for scenario, swap in RUNS:
        kw = dict(swap=swap, stop_time=0.03, output_interval=0, fmi_version=fmi,
                  input_interpolation=coupling, fmu_dir=compiled)
        _same(_run(monkeypatch, True, scenario, **kw).data,
              _run(monkeypatch, False, scenario, **kw).data, (scenario, swap, fmi, coupling))


def test_the_step_control_and_the_metrics_give_the_same_bits(compiled, monkeypatch):
    kw = dict(stop_time=0.05, output_interval=0, input_interpolation="none",
              step_tolerance=1e-3, metrics=True, fmu_dir=compiled)
    a, b = _run(monkeypatch, True, "paper", **kw), _run(monkeypatch, False, "paper", **kw)
    _same(a.data, b.data, "step control")
    assert a.metrics == b.metrics
    kw = dict(stop_time=0.2, metrics=True, fmu_dir=compiled)
    a, b = _run(monkeypatch, True, "paper", **kw), _run(monkeypatch, False, "paper", **kw)
    _same(a.data, b.data, "metrics")
    assert a.metrics == b.metrics and a.record["stepper"] == "C kernel"


def test_the_c_loop_and_the_python_loop_give_the_same_metrics(compiled, monkeypatch):
    """The kernel's run adds the integrals and peaks in C between the recorded rows; the
    Python loop adds them in Python after each step: the same operations, the same bits."""
    kw = dict(stop_time=0.2, output_interval=0.05, metrics=True, fmu_dir=compiled)
    from tmr_cosim import runtime

    a = _run(monkeypatch, True, "paper", **kw)
    monkeypatch.setattr(runtime, "stepper", lambda: None)  # as without a compiler
    monkeypatch.setattr(runtime, "stepper_reason", lambda: "no kernel in this test")
    b = _run(monkeypatch, True, "paper", **kw)
    assert b.record["stepper"].startswith("Python loop") and a.record["stepper"] == "C kernel"
    _same(a.data, b.data, "loops")
    assert a.metrics == b.metrics


def test_fmu_states_through_the_kernel(compiled, monkeypatch):
    """A state saved and restored mid-run (fmpy's FMU2Slave) continues as the original did,
    to the bit, with the kernel stepping."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    monkeypatch.setenv("TMR_KERNELS", "1")
    path = compiled / "TrackedRobot.fmu"
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzipped = extract(str(path))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier="TrackedRobot",
                    instanceName="robot")
    fmu.instantiate()
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        outs = [vr[n] for n in ("x", "y", "theta", "v", "omega")]
        for k in range(10):
            fmu.setReal([vr["tau_l"], vr["tau_r"]], [3.0 + k, 2.0])
            fmu.setRealInputDerivatives([vr["tau_l"]], [1], [5.0])
            fmu.doStep(k * 1e-3, 1e-3)
        state = fmu.getFMUstate()
        first = []
        for k in range(10, 20):
            fmu.setReal([vr["tau_l"]], [1.0 * k])
            fmu.doStep(k * 1e-3, 1e-3)
            first.append(fmu.getReal(outs))
        fmu.setFMUstate(state)
        again = []
        for k in range(10, 20):
            fmu.setReal([vr["tau_l"]], [1.0 * k])
            fmu.doStep(k * 1e-3, 1e-3)
            again.append(fmu.getReal(outs))
        assert first == again
        fmu.freeFMUstate(state)
        fmu.terminate()
    finally:
        fmu.freeInstance()


@pytest.mark.parametrize("case", ["too_long", "non_finite"])
def test_a_failing_kernel_step_says_what_the_python_path_says(compiled, case):
    """The step fails in C; the slave words the message as its Python path does."""
    args = (["--set", "robot.max_step=1e-10"] if case == "too_long" else
            ["--set", "robot.v0=1e308", "--set", "robot.omega0=1e308"])
    said = {}
    for kernels in ("1", "0"):
        env = dict(os.environ, TMR_KERNELS=kernels)
        r = subprocess.run([sys.executable, "-m", "tmr_cosim.cli", "run", "paper",
                            "--stop-time", "0.01", "--no-plots", "--out",
                            str(compiled.parent / f"fail_{case}_{kernels}"), "--force", *args],
                           capture_output=True, text=True, env=env, cwd=ROOT, timeout=300)
        assert r.returncode == 1 and "Traceback" not in r.stderr, r.stderr
        said[kernels] = r.stderr.replace(f"fail_{case}_{kernels}", "X")
    assert said["1"] == said["0"], said
    assert ("RK4 sub-steps" if case == "too_long" else "became") in said["1"], said["1"]


def test_a_block_that_redefines_a_hook_steps_in_python(tmp_path, compiled):
    """A new block made from FTESO with its own compute_outputs inherits the kernel's name
    but not the kernel: the Python path steps it, and run.json says why."""
    script = tmp_path / "MyFTESO.py"
    script.write_text(
        '"""My FTESO: the paper\'s, with its estimates halved."""\n'
        "from tmr_core.observer_block import ObserverSlave as Fmi2Slave, observer_variables\n\n\n"
        "class MyFTESO(Fmi2Slave):\n"
        '    """FTESO with the estimates halved."""\n\n'
        '    KIND = "FTESO"\n'
        '    VARIABLES = observer_variables("FTESO")\n\n'
        "    def compute_outputs(self):\n"
        "        super().compute_outputs()\n"
        "        self.v_hat *= 0.5\n")
    code = ("import sys; from pathlib import Path; from tmr_cosim import build; "
            "plan, lib = build.prepare_runtime(); "
            "build.build_script(Path(sys.argv[1]), Path(sys.argv[2]), plan, lib, 'MyFTESO')")
    subprocess.run([sys.executable, "-c", code, str(script), str(tmp_path)], check=True,
                   capture_output=True)
    run = tmr_cosim.simulate("paper", swap={"observer": str(tmp_path / "MyFTESO.fmu")},
                             stop_time=0.002)
    assert run.record["step"]["observer"] == \
        "Python (MyFTESO redefines compute_outputs of ObserverSlave)", run.record["step"]
    assert run.record["step"]["robot"].startswith("C kernel")


# ------------------------------------------------------------------ Model Exchange
@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("observer", ["FTESO", "HOSMO"])
def test_model_exchange_through_the_kernels_gives_the_python_paths_bits(compiled, monkeypatch,
                                                                        fmi, observer):
    """The kernels serve Model Exchange too (the time, states, inputs, outputs and
    derivatives in C: tmr_kernel.h ABI 2): the paper's loop of ME FMUs as one ODE under
    RK45, and on the grid under CVODE, every value equal to the blocks' Python ME path."""
    from tmr_cosim.load import read

    ode = read(ROOT / "scenarios" / "paper_ode.toml")
    grid = read(ROOT / "scenarios" / "paper.toml").with_overrides(input_interpolation="none")
    grid = grid.__class__(**{**grid.__dict__, "blocks": tuple(
        b.__class__(**{**b.__dict__, "interface": "me",
                       "solver": {"method": "cvode", "rtol": 1e-8}}) for b in grid.blocks)})
    for sc, stop in ((ode, 0.3), (grid, 0.02)):
        kw = dict(stop_time=stop, fmi_version=fmi, swap={"observer": observer},
                  fmu_dir=compiled)
        fast = _run(monkeypatch, True, sc, **kw)
        assert fast.record["step"]["robot"] == "Model Exchange (C kernel (RobotKernel))"
        slow = _run(monkeypatch, False, sc, **kw)
        assert slow.record["step"]["robot"] == "Model Exchange (Python (TMR_KERNELS=0))"
        _same(fast.data, slow.data, (sc.name, fmi, observer))
        assert fast.record["model_exchange"] == slow.record["model_exchange"]


def test_an_me_kernel_serves_der_and_a_nan_derivative_is_named(compiled, monkeypatch):
    """fmi2SetContinuousStates into the kernel, then der() read as variables (the Python path,
    which reads the kernel first) equal fmi2GetDerivatives (the kernel's right-hand side);
    a torque of NaN makes the derivative NaN, which the slave names."""
    import ctypes
    import shutil

    from fmpy import read_model_description
    from fmpy.fmi1 import FMICallException
    from test_model_exchange import _logged_model

    monkeypatch.setenv("TMR_KERNELS", "1")
    path = compiled / "TrackedRobot.fmu"
    vr = {v.name: v.valueReference for v in read_model_description(str(path)).modelVariables}
    fmu, messages, unzip = _logged_model(path, "me")
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        fmu.enterContinuousTimeMode()
        x = (ctypes.c_double * 5)(1.0, 2.0, 0.3, 0.5, -0.2)
        fmu.setContinuousStates(x, 5)
        fmu.setReal([vr["tau_l"], vr["tau_r"]], [2.0, 1.0])
        dx = (ctypes.c_double * 5)()
        fmu.getDerivatives(dx, 5)
        names = ("x", "y", "theta", "v", "omega")
        assert fmu.getReal([vr[f"der({n})"] for n in names]) == list(dx)
        assert fmu.getReal([vr[n] for n in names]) == list(x)  # the outputs of the states set
        assert dx[2] == -0.2 and dx[0] == 0.5 * math.cos(0.3) - 0.01 * math.sin(0.3)
        assert dx[3] == ((2.0 + 1.0) / 0.1 + 150.0 * 0.01 * -0.2) / 150.0
        fmu.setReal([vr["tau_l"]], [float("nan")])
        with pytest.raises(FMICallException):
            fmu.getDerivatives(dx, 5)
        assert "the derivative of state v is nan at t = 0 s" in messages[-1], messages[-1]
        fmu.freeInstance()
    finally:
        shutil.rmtree(unzip, ignore_errors=True)


def test_me_blocks_under_the_step_control_give_the_python_paths_bits(compiled, monkeypatch):
    """ME blocks on the grid whose FMU states the step control gets and sets at every rejected
    step (the kernel's outputs computed again after fmi2SetFMUstate): the Python path's
    bits."""
    import dataclasses

    from tmr_cosim.load import read

    sc = read(ROOT / "scenarios" / "paper.toml").with_overrides(stop=0.03,
                                                                input_interpolation="none")
    sc = dataclasses.replace(sc, blocks=tuple(
        dataclasses.replace(b, interface="me", solver={"method": "rk4"})
        if b.name in ("robot", "observer") else b for b in sc.blocks))
    kw = dict(step_tolerance=1e-3, step_max=5e-4, output_interval=0, fmu_dir=compiled)
    fast, slow = (_run(monkeypatch, k, sc, **kw) for k in (True, False))
    assert fast.record["step"]["robot"] == "Model Exchange (C kernel (RobotKernel))"
    assert fast.record["step_control"] == slow.record["step_control"]
    assert fast.record["step_control"]["rejected_steps"] > 0
    _same(fast.data, slow.data, "step control")
