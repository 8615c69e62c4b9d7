"""tmr-fmi2, the project's FMI runtime inside every FMU: statuses, messages, the state machine,
lifetimes (stress runs in child processes with a normal exit), FMU states, input derivatives.

Most tests talk to the FMUs through ``fmi2host`` (ctypes, raw statuses), a path independent of
fmpy's wrappers and of the master; the refused parameter is checked through fmpy as well.
"""
import gc
import math
import os
import shutil
import subprocess
import sys
import tracemalloc
from pathlib import Path

import pytest

import fmi2host as H
from runtime_stress import PROBE_METHODS, probe_sequence

ROOT = Path(__file__).resolve().parent.parent
STRESS = ROOT / "tests" / "runtime_stress.py"
M, R = 150.0, 0.1

pytestmark = pytest.mark.usefixtures("tmr_runtime")


@pytest.fixture(scope="module")
def robot(fmu_dir):
    return H.FMU(fmu_dir / "TrackedRobot.fmu")


@pytest.fixture(scope="module")
def probe(probe_fmu):
    return H.FMU(probe_fmu)


def _stress(*args, runs=1, timeout=600):
    """Runs ``runtime_stress.py ARGS`` ``runs`` times; returns the outputs; every crash counts."""
    outputs, failures = [], []
    for _ in range(runs):
        result = subprocess.run([sys.executable, str(STRESS), *map(str, args)],
                                capture_output=True, text=True, timeout=timeout)
        if result.returncode != 0:
            failures.append(f"exit status {result.returncode}: {result.stderr[-1500:]}")
        outputs.append(result.stdout.strip())
    assert not failures, f"{len(failures)} of {runs} runs crashed or failed:\n" + \
        "\n".join(failures)
    return outputs


# ------------------------------------------------------------------ the library
def test_every_cosimulation_function_is_exported(robot):
    missing = [f for f in H.COSIMULATION_FUNCTIONS if not hasattr(robot.dll, f)]
    assert missing == []
    for name, want in (("fmi2GetVersion", b"2.0"), ("fmi2GetTypesPlatform", b"default")):
        fn = getattr(robot.dll, name)
        fn.restype = H.C.c_char_p
        assert fn() == want


@pytest.mark.slow
def test_the_runtime_compiles_without_warnings_and_reproducibly(tmp_path):
    """Compiled twice in child processes (capturing what the compiler printed)."""
    code = ("import sys; from tmr_cosim import runtime; "
            "runtime.compile_runtime(sys.argv[1])")
    libs = []
    for i in range(2):
        out = tmp_path / f"build{i}"
        result = subprocess.run([sys.executable, "-c", code, str(out)], capture_output=True,
                                text=True, check=True)
        assert result.stderr == ""  # no warnings under -Wall -Wextra
        libs.append({p.name: p.read_bytes() for p in sorted(out.iterdir())})
    assert sorted(libs[0]) == ["tmr_fmi2_core.so", "tmr_fmi2_shim.so", "tmr_fmi3_shim.so"]
    assert libs[0] == libs[1]


def test_the_stepping_kernel_compiles_without_warnings(tmp_path):
    code = "from tmr_cosim import runtime; assert runtime.stepper() is not None"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            env=dict(os.environ, TMR_CACHE_DIR=str(tmp_path)))
    assert result.returncode == 0, result.stderr
    assert result.stderr == ""
    assert len(list((tmp_path / "stepper").glob("_tmr_stepper-*.so"))) == 1  # its folder


def test_a_compile_error_names_its_line_and_warnings_are_shown(tmp_path, capsys):
    """The compile step that the runtime and the stepping kernel share."""
    from tmr_cosim import runtime

    (tmp_path / "bad.c").write_text("int broken(void) { return 1 +; }\n")
    with pytest.raises(runtime.RuntimeUnavailable) as info:
        runtime._compile(tmp_path, "bad.c", "bad.so", "the probe", "probe", [], [])
    message = str(info.value)
    assert message.startswith("compiling the probe failed: bad.c:1:")
    assert "error" in message and "\n" not in message
    assert not (tmp_path / "bad.so").exists()

    (tmp_path / "warn.c").write_text("int warned(int unused) { return 1; }\n")
    out = runtime._compile(tmp_path, "warn.c", "warn.so", "the probe", "probe", [], [])
    assert out == tmp_path / "warn.so" and out.stat().st_size > 0
    err = capsys.readouterr().err
    assert err.startswith("probe: compiler warnings:") and "unused" in err


def test_the_fmu_says_which_runtime_it_carries(fmu_dir):
    from fmpy import read_model_description

    from tmr_cosim import runtime
    from tmr_cosim.build import runtime_of

    md = read_model_description(str(fmu_dir / "FTESO.fmu"))
    assert md.generationTool.endswith(f"with {runtime.NAME}")
    assert runtime_of(fmu_dir / "FTESO.fmu") == runtime.NAME


# ------------------------------------------------------------------ statuses and messages
def test_a_refused_parameter_is_an_error_with_its_message_through_fmpy(fmu_dir):
    """fmi2Error (not fmi2Fatal), the slave's message in the log, and the instance goes on:
    fmi2Terminate, then fmi2Reset and a valid run on the same instance."""
    from fmpy import extract, read_model_description
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

    path = fmu_dir / "TrackedRobot.fmu"
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    log = []
    slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)),
                      modelIdentifier="TrackedRobot", instanceName="robot")
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(lambda *a: log.append((a[2], a[4].decode())))
    slave.instantiate(loggingOn=True, callbacks=callbacks)
    slave.setupExperiment(startTime=0.0)
    slave.setReal([vr["m"]], [-1.0])
    slave.enterInitializationMode()
    with pytest.raises(FMICallException) as info:
        slave.exitInitializationMode()
    assert info.value.status == H.ERROR
    assert any(status == H.ERROR and "ValueError: TrackedRobot 'robot': parameter m = -1.0 is "
               "outside its allowed range: > 0" in text for status, text in log), log
    slave.terminate()
    slave.reset()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.setReal([vr["tau_l"], vr["tau_r"]], [3.0, 3.0])
    slave.exitInitializationMode()
    slave.doStep(0.0, 1.0)
    # v = 2 tau / (m r) t with no disturbance and no turn
    assert slave.getReal([vr["v"]])[0] == pytest.approx(2 * 3.0 / (M * R), rel=1e-12)
    slave.terminate()
    slave.freeInstance()


@pytest.mark.parametrize("method", PROBE_METHODS)
def test_an_exception_in_any_slave_method_is_an_error_with_its_text(probe, method):
    report = probe_sequence(probe, method)
    assert report["failed_at"] == method
    texts = [t for _, t in report["messages"]]
    assert any(f"RuntimeError: probe raises in {method}" in t for t in texts), texts
    if method == "__init__":  # no instance
        assert any(t.startswith("fmi2Instantiate: RuntimeError") for t in texts), texts
        return
    status = dict(report["statuses"])[method]
    assert status == H.ERROR
    line = next(t for t in texts if "probe raises" in t)
    assert f"raised RuntimeError: probe raises in {method} (at TmrTestProbe.py:" in line
    after = report["after"]
    assert after["doStep"] == H.ERROR  # the instance is in the error state now
    assert any("fmi2DoStep: illegal call sequence" in t for t in texts), texts
    assert after["fmi2Terminate"] == (H.ERROR if method == "terminate" else H.OK)
    assert after["fmi2Reset"] == H.OK  # a fresh slave, back to Instantiated
    assert after["setup after reset"] == (H.ERROR if method == "setup_experiment" else H.OK)


def test_the_probe_runs_every_function_cleanly_without_a_fault(probe):
    report = probe_sequence(probe)
    assert report["failed_at"] is None
    assert [s for _, s in report["statuses"]] == [H.OK] * len(report["statuses"])


def test_values_of_every_type_reach_the_slave_and_come_back(probe):
    inst = probe.instantiate("values")
    assert inst.setup() == H.OK
    assert inst.set("String", label="Grüße, 100 %") == H.OK
    assert inst.set("Integer", mode=1) == H.OK
    assert inst.call("fmi2EnterInitializationMode") == H.OK
    assert inst.set("Boolean", flag=1) == H.OK
    assert inst.set("Real", u=0.25) == H.OK
    assert inst.call("fmi2ExitInitializationMode") == H.OK
    assert inst.step(0.0, 0.01) == H.OK
    assert inst.get("String", "label") == (H.OK, ["Grüße, 100 %"])
    assert inst.get("Integer", "count", "mode") == (H.OK, [1, 1])
    assert inst.get("Boolean", "echo_flag") == (H.OK, [1])
    assert inst.get("Real", "y") == (H.OK, [0.25])
    inst.free()


def test_a_logged_percent_sign_reaches_a_c_host_as_one(robot):
    """The logger's message is a printf format: formatted by libc as a C host would, a '%' in
    the text (here in a wrong GUID) must come out as one '%', not as a conversion."""
    libc = H.C.CDLL(None)
    formatted = []

    def log(env, name, status, category, message):
        buf = H.C.create_string_buffer(4096)
        libc.snprintf(buf, 4096, message)
        formatted.append(buf.value.decode())

    callbacks = H.Callbacks(H.LOGGER(log), None, None, None, None)
    uri = (robot.dir / "resources").as_uri().encode()
    assert not robot.dll.fmi2Instantiate(b"robot", 1, b"{50% of 100%d}", uri,
                                         H.C.byref(callbacks), 0, 1)
    assert any("the GUID {50% of 100%d} given at instantiation" in t for t in formatted), \
        formatted


def test_a_wrong_guid_is_refused_naming_both(robot):
    inst = robot.instantiate("robot", guid="{00000000-0000-0000-0000-000000000000}")
    assert not inst.c
    text = " ".join(inst.texts())
    assert "{00000000-0000-0000-0000-000000000000}" in text and robot.md.guid in text


# ------------------------------------------------------------------ the state machine
def test_illegal_call_sequences_are_refused_and_change_nothing(robot):
    inst = robot.instantiate("robot")
    assert inst.step(0.0, 0.1) == H.ERROR  # before initialization
    assert inst.get("Real", "x")[0] == H.ERROR  # getters are not allowed in Instantiated
    assert inst.call("fmi2ExitInitializationMode") == H.ERROR
    assert inst.setup() == H.OK  # still Instantiated: the refusals changed nothing
    assert inst.call("fmi2EnterInitializationMode") == H.OK
    assert inst.setup() == H.ERROR  # not in Initialization Mode
    assert inst.call("fmi2ExitInitializationMode") == H.OK
    assert inst.call("fmi2CancelStep") == H.ERROR
    assert inst.step(0.0, -1.0) == H.ERROR  # a negative step
    assert inst.step(0.0, 0.5) == H.OK and inst.step(0.5, 0.25) == H.OK
    t = H.C.c_double()
    assert inst.call("fmi2GetRealStatus", 2, H.C.byref(t)) == H.OK  # fmi2LastSuccessfulTime
    assert t.value == 0.75
    flag = H.C.c_int(7)
    assert inst.call("fmi2GetBooleanStatus", 3, H.C.byref(flag)) == H.OK  # fmi2Terminated
    assert flag.value == 0
    status = H.C.c_int()
    assert inst.call("fmi2GetStatus", 0, H.C.byref(status)) == H.DISCARD  # nothing pending
    size = H.C.c_size_t()
    assert inst.call("fmi2SerializedFMUstateSize", None, H.C.byref(size)) == H.ERROR
    assert inst.call("fmi2Terminate") == H.OK
    assert inst.step(0.75, 0.25) == H.ERROR  # terminated
    texts = inst.texts()
    for needle in ("fmi2DoStep: illegal call sequence: not allowed in state Instantiated",
                   "fmi2SetupExperiment: illegal call sequence: not allowed in state "
                   "InitializationMode",
                   "fmi2CancelStep: no step is in progress",
                   "communicationStepSize = -1: both must be finite and the step > 0",
                   "fmi2SerializedFMUstateSize: not supported by this FMU "
                   "(canSerializeFMUstate = false)",
                   "fmi2DoStep: illegal call sequence: not allowed in state Terminated"):
        assert any(needle in t for t in texts), (needle, texts)
    inst.free()


def test_calls_of_no_variables_are_ok_and_null_arrays_are_refused(robot):
    inst = robot.instantiate("robot")
    inst.setup()
    inst.call("fmi2EnterInitializationMode")
    assert inst.call("fmi2GetReal", None, 0, None) == H.OK
    assert inst.call("fmi2SetReal", None, 0, None) == H.OK
    assert inst.call("fmi2GetReal", None, 1, None) == H.ERROR
    assert any("fmi2GetReal: vr[] is NULL" in t for t in inst.texts())
    inst.free()


# ------------------------------------------------------------------ FMU states
def test_an_fmu_state_restores_robot_and_observer_bit_for_bit(fmu_dir):
    """A robot and an FTESO in a loop under sinusoidal torques: save both at step 50, run to
    100, restore, run to 100 again: the same bits."""
    robot = H.FMU(fmu_dir / "TrackedRobot.fmu").instantiate("robot")
    obs = H.FMU(fmu_dir / "FTESO.fmu").instantiate("observer")
    for inst in (robot, obs):
        inst.setup()
        inst.call("fmi2EnterInitializationMode")
        inst.call("fmi2ExitInitializationMode")
    h = 1e-3

    def run(k0, k1):
        for k in range(k0, k1):
            t = k * h
            tau = dict(tau_l=2.0 + math.sin(5 * t), tau_r=1.0 + math.cos(3 * t))
            robot.set("Real", **tau)
            robot.step(t, h)
            _, (x, y, th) = robot.get("Real", "x", "y", "theta")
            obs.set("Real", x=x, y=y, theta=th, **tau)
            assert obs.step(t, h) == H.OK
        return robot.get("Real", "x", "v", "omega")[1] + \
            obs.get("Real", "v_hat", "rho3_hat", "iota_v")[1]

    run(0, 50)
    states = [H.C.c_void_p(), H.C.c_void_p()]
    for inst, state in zip((robot, obs), states):
        assert inst.call("fmi2GetFMUstate", H.C.byref(state)) == H.OK
    first = run(50, 100)
    for inst, state in zip((robot, obs), states):
        assert inst.call("fmi2SetFMUstate", state) == H.OK
    second = run(50, 100)
    assert first == second
    assert first != run(100, 101)  # the loop moves
    for inst, state in zip((robot, obs), states):
        assert inst.call("fmi2FreeFMUstate", H.C.byref(state)) == H.OK and not state.value
        inst.free()


def test_a_foreign_pointer_is_not_taken_for_an_fmu_state(robot):
    inst = robot.instantiate("robot")
    inst.setup()
    bogus = (H.C.c_char * 64)()
    assert inst.call("fmi2SetFMUstate", H.C.cast(bogus, H.C.c_void_p)) == H.ERROR
    assert any("is not one made by fmi2GetFMUstate" in t for t in inst.texts())
    inst.free()


# ------------------------------------------------------------------ input derivatives
def _torque_ramp(robot, h, interpolate, n):
    """tau_l = tau_r = a + b t from rest at the origin, heading 0: no turn, so v = 2/(m r)
    (a t + b t^2/2) and x = 2/(m r)(a t^2/2 + b t^3/6), a cubic that RK4 integrates exactly."""
    a, b = 1.0, 3.0
    inst = robot.instantiate("ramp")
    inst.setup()
    inst.call("fmi2EnterInitializationMode")
    inst.call("fmi2ExitInitializationMode")
    for k in range(n):
        t = k * h
        assert inst.set("Real", tau_l=a + b * t, tau_r=a + b * t) == H.OK
        if interpolate:
            assert inst.set_derivatives(tau_l=b, tau_r=b) == H.OK
        assert inst.step(t, h) == H.OK
    _, (x, v, tau_l) = inst.get("Real", "x", "v", "tau_l")
    inst.free()
    t = n * h
    c = 2.0 / (M * R)
    return x - c * (a * t * t / 2 + b * t ** 3 / 6), v - c * (a * t + b * t * t / 2), \
        tau_l - (a + b * t)


def test_interpolated_torque_ramp_is_exact_and_held_is_not(robot):
    ex, ev, etau = _torque_ramp(robot, 0.1, True, 20)
    assert abs(ex) < 1e-13 and abs(ev) < 1e-13
    assert abs(etau) < 1e-13  # the input ends the step at the end of its ramp
    hx, hv, _ = _torque_ramp(robot, 0.1, False, 20)
    # held: each step lags the ramp by b h, v by c b h t / 2 = 0.04 m/s at t = 2 s
    assert hv == pytest.approx(-2.0 / (M * R) * 3.0 * 0.1 * 2.0 / 2, rel=1e-9)
    assert abs(hx) > 1e-2


def test_derivatives_are_refused_where_they_mean_nothing(fmu_dir, robot):
    inst = robot.instantiate("robot")
    inst.setup()
    assert inst.set_derivatives(order=2, tau_l=1.0) == H.ERROR
    assert any("takes first derivatives (order 1) only" in t for t in inst.texts())
    inst.free()
    inst = robot.instantiate("robot")
    inst.setup()
    assert inst.set_derivatives(m=1.0) == H.ERROR  # a parameter
    assert any("is not a Real input" in t for t in inst.texts())
    inst.free()
    znn = H.FMU(fmu_dir / "FXZNN.fmu").instantiate("controller")
    znn.setup()
    assert znn.set_derivatives(v_c=1.0) == H.ERROR
    assert any("not supported by this FMU (canInterpolateInputs = false)" in t
               for t in znn.texts())
    znn.free()


def test_capabilities_are_declared_as_the_blocks_have_them(fmu_dir):
    from fmpy import read_model_description

    from tmr_cosim.build import BLOCKS

    interpolating = {"TrackedRobot", "FTESO", "LESO", "FESO"}
    for block in BLOCKS:
        cs = read_model_description(str(fmu_dir / f"{block}.fmu")).coSimulation
        assert cs.canInterpolateInputs == (block in interpolating), block
        assert cs.maxOutputDerivativeOrder == 0 and cs.canGetAndSetFMUstate
        assert not cs.canSerializeFMUstate


# ------------------------------------------------------------------ lifetimes
@pytest.mark.slow
def test_no_python_memory_is_kept_per_call_or_per_instance(robot, probe):
    """tracemalloc sees every Python allocation, the runtime's own included: 20 000 more
    set/step/get cycles and 200 more instances must not grow what is held."""
    inst = robot.instantiate("leak")
    inst.setup()
    inst.call("fmi2EnterInitializationMode")
    inst.call("fmi2ExitInitializationMode")

    def cycles(k0, n):
        for k in range(k0, k0 + n):
            inst.set("Real", tau_l=1.0, tau_r=0.5)
            inst.step(k * 1e-4, 1e-4)
            inst.get("Real", "x", "y", "theta", "v")

    def instances(n):
        for _ in range(n):
            p = probe.instantiate("leak")
            p.setup()
            p.free()

    cycles(0, 2000)
    instances(20)
    gc.collect()
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        cycles(2000, 20000)
        instances(200)
        gc.collect()
        grown = tracemalloc.get_traced_memory()[0] - before
    finally:
        tracemalloc.stop()
    inst.free()
    # one leaked float per call would be 24 B x 60 000 = 1.4 MB; one probe object ~ 10 kB each
    assert grown < 64 * 1024, grown
    probes = [o for o in gc.get_objects() if type(o).__name__ == "TmrTestProbe"]
    assert probes == []


@pytest.mark.slow
def test_stress_refused_instances_then_a_normal_run(fmu_dir):
    """PythonFMU's stock binary: a segmentation fault at exit in every run of this (issue 10)."""
    outputs = _stress("refused", fmu_dir, 30, runs=4)
    assert outputs == ["ok refused 30 6 status=3"] * 4


def test_stress_an_exception_in_every_slave_method(probe_fmu):
    outputs = _stress("every-method", probe_fmu, runs=3)
    assert outputs == [f"ok every-method {len(PROBE_METHODS)}"] * 3


@pytest.mark.slow
def test_stress_instantiate_and_free_with_unloading(fmu_dir):
    outputs = _stress("cycles", fmu_dir, 10, runs=2)
    assert outputs == ["ok cycles 90"] * 2


@pytest.mark.slow
def test_stress_many_instances_of_every_fmu(fmu_dir):
    outputs = _stress("instances", fmu_dir, 12, runs=2)
    assert outputs == ["ok instances 108"] * 2


# ------------------------------------------------------------------ a non-Python host
@pytest.mark.skipif(not shutil.which("strace"), reason="strace is not installed")
def test_a_c_host_keeps_one_thread_state(fmu_dir, tmp_path):
    """In a C host, PythonFMU's binary made and destroyed a Python thread state at every call
    (an mmap/munmap pair each); tmr-fmi2 keeps one per host thread: 4000 more steps must not
    add memory mappings."""
    from fmpy import extract

    exe = tmp_path / "c_hosts"
    subprocess.run([shutil.which("gcc") or "cc", "-O1", "-o", str(exe),
                    str(ROOT / "tests" / "data" / "c_hosts.c"), "-ldl", "-lpthread"], check=True)
    unzipped = extract(str(fmu_dir / "FigureEight.fmu"))
    counts = []
    for steps in (1000, 5000):
        trace = tmp_path / f"trace{steps}"
        subprocess.run(["strace", "-f", "-e", "trace=mmap,munmap", "-o", str(trace), str(exe),
                        "run", unzipped, "FigureEight", "4", str(steps)],
                       env={"PATH": "/usr/bin:/bin"}, check=True, capture_output=True)
        counts.append(len(trace.read_text().splitlines()))
    assert counts[1] - counts[0] < 50, counts


def test_fmpys_simulate_fmu_sets_no_derivatives_and_gets_held_inputs(robot):
    """fmpy's simulate_fmu drives an FMU that declares canInterpolateInputs without input
    derivatives: the robot holds each torque over the step, exactly as when driven by hand
    with the same values and no derivatives (a second host, bit for bit)."""
    import numpy as np
    from fmpy import simulate_fmu

    h, n = 0.01, 50
    signal = np.array([(0.0, 1.0, 1.0), (1.0, 4.0, 2.0)],
                      dtype=[("time", "f8"), ("tau_l", "f8"), ("tau_r", "f8")])
    res = simulate_fmu(str(robot.path), stop_time=n * h, step_size=h, output_interval=h,
                       input=signal, output=["x", "v", "omega", "tau_l", "tau_r"])
    # the torques fmpy set for each step (an input holds, unramped, the value it was set to)
    tl, tr = res["tau_l"][1:], res["tau_r"][1:]
    assert tl[-1] == pytest.approx(1.0 + 3.0 * (n - 1) * h, rel=1e-12)  # fmpy's own ramp
    inst = robot.instantiate("by_hand")
    inst.setup()
    inst.call("fmi2EnterInitializationMode")
    inst.call("fmi2ExitInitializationMode")
    times = res["time"]
    for k in range(n):  # fmpy's own communication points and step sizes
        inst.set("Real", tau_l=float(tl[k]), tau_r=float(tr[k]))
        assert inst.step(float(times[k]), float(times[k + 1] - times[k])) == H.OK
    _, (x, v, w) = inst.get("Real", "x", "v", "omega")
    inst.free()
    assert (res["x"][-1], res["v"][-1], res["omega"][-1]) == (x, v, w)


def test_derivatives_set_in_two_calls_equal_one_call(robot):
    """The compiled setter (one call per step) and the general path (several calls merged)
    ramp the inputs alike, to the last bit."""
    finals = []
    for split in (False, True):
        inst = robot.instantiate(f"split{split}")
        inst.setup()
        inst.call("fmi2EnterInitializationMode")
        inst.call("fmi2ExitInitializationMode")
        for k in range(20):
            t = k * 0.01
            inst.set("Real", tau_l=1.0 + t, tau_r=2.0 - t, d_x=0.5)
            if split:
                assert inst.set_derivatives(tau_l=1.0) == H.OK
                assert inst.set_derivatives(tau_r=-1.0, d_x=0.25) == H.OK
            else:
                assert inst.set_derivatives(tau_l=1.0, tau_r=-1.0, d_x=0.25) == H.OK
            assert inst.step(t, 0.01) == H.OK
        finals.append(inst.get("Real", "x", "y", "theta", "v", "omega", "rho3")[1])
        inst.free()
    assert finals[0] == finals[1]
    assert finals[0][3] != 0.0
