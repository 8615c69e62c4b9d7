"""Each FMU built into a temporary folder and exercised through fmpy."""
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
from fmpy.validation import validate_fmu

from tmr_core.controllers import KinematicParams, fxznn_control, kinematic_control
from tmr_core.observers import ObserverParams
from tmr_core.reference import figure_eight
from tmr_core.sources import disturbance, noise
from tmr_cosim.build import BLOCKS
from tmr_cosim.fmu import FMUCallError


class Driver:
    """Name-based access to one FMU instance (slow path: fine for tests)."""

    def __init__(self, cache, fmu_dir, block, name=None):
        self.inst = cache.instantiate(name or block.lower(), fmu_dir / f"{block}.fmu")
        self.vars = self.inst.interface.variables

    def set(self, **values):
        self.inst.slave.setReal([self.vars[n].vr for n in values], list(values.values()))

    def get(self, *names):
        return self.inst.slave.getReal([self.vars[n].vr for n in names])

    def start(self, t0=0.0, params=None, **inputs):
        self.inst.setup(t0)
        if params:
            self.inst.set_parameters(params)
        self.inst.enter_initialization()
        if inputs:
            self.set(**inputs)
        self.inst.exit_initialization()


@pytest.mark.parametrize("block", BLOCKS)
def test_validate_fmu_is_clean(fmu_dir, block):
    assert validate_fmu(str(fmu_dir / f"{block}.fmu")) == []


@pytest.mark.parametrize("block", BLOCKS)
def test_model_description_units_descriptions_experiment(fmu_cache, fmu_dir, block):
    from fmpy import read_model_description

    md = read_model_description(str(fmu_dir / f"{block}.fmu"))
    de = md.defaultExperiment  # fmpy keeps the attributes as strings
    assert float(de.startTime) == 0.0 and float(de.stopTime) == 120.0
    defined = {u.name for u in md.unitDefinitions}
    for v in md.modelVariables:
        assert v.description, v.name
        if v.unit:
            assert v.unit in defined
    # the initial unknowns: the outputs, then (Model Exchange) the states' derivatives
    unknowns = [u.variable.name for u in md.initialUnknowns]
    assert unknowns == [u.variable.name for u in md.outputs] + \
        [u.variable.name for u in md.derivatives]
    assert [u.variable.derivative.name for u in md.derivatives] == \
        [n[len("der("):-1] for n in unknowns[len(md.outputs):]]


@pytest.mark.slow
def test_rebuild_is_reproducible(fmu_dir, tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    subprocess.run([sys.executable, str(root / "build_fmus.py"), "--quiet", "--dest",
                    str(tmp_path), "Noise", "FXZNN"], check=True)
    for b in ("Noise", "FXZNN"):
        assert (tmp_path / f"{b}.fmu").read_bytes() == (fmu_dir / f"{b}.fmu").read_bytes()


def test_declared_dependencies(fmu_cache, fmu_dir):
    robot = fmu_cache.interface(fmu_dir / "TrackedRobot.fmu").variables
    for n in ("x", "y", "theta", "v", "omega"):
        assert robot[n].depends == ()
    obs = fmu_cache.interface(fmu_dir / "FTESO.fmu").variables
    for n in ("v_hat", "omega_hat", "rho3_hat", "rho4_hat"):
        assert obs[n].depends == ()
    assert set(obs["iota_v"].depends) == {"x", "y", "theta"}
    ctl = fmu_cache.interface(fmu_dir / "FXZNN.fmu").variables
    assert set(ctl["tau_v"].depends) == {"v_c", "dv_c", "v_hat", "rho3_hat", "iota_v", "n_v"}


# --------------------------------------------------------------------- plant
M, I, B, R, XI = 150.0, 35.0, 0.25, 0.1, 0.01


def _analytic_straight_turn(t, x0, y0, th0, v0, w0, tau):
    """tau_l = tau_r = tau, no disturbance: omega = w0, v = v0 + a t with a = 2 tau/(m r) + xi w0."""
    a = 2.0 * tau / (M * R) + XI * w0
    th = th0 + w0 * t
    v = v0 + a * t

    def X(s):
        ths = th0 + w0 * s
        vs = v0 + a * s
        return (vs * math.sin(ths) / w0 + a * math.cos(ths) / w0 ** 2 + XI * math.cos(ths) / w0,
                -vs * math.cos(ths) / w0 + a * math.sin(ths) / w0 ** 2 + XI * math.sin(ths) / w0)

    (x1, y1), (xs, ys) = X(t), X(0.0)
    return x0 + x1 - xs, y0 + y1 - ys, th, v, w0


@pytest.mark.parametrize("h", [0.5, 0.05, 1e-3])
def test_plant_matches_analytic_solution_under_constant_torque(fmu_cache, fmu_dir, h):
    robot = Driver(fmu_cache, fmu_dir, "TrackedRobot", f"robot_{h}")
    init = dict(x0=1.0, y0=-2.0, theta0=0.1, v0=0.5, omega0=0.3)
    robot.start(params=init, tau_l=3.0, tau_r=3.0)
    n = round(2.0 / h)
    for k in range(n):
        robot.inst.do_step(k * h, h)
    got = robot.get("x", "y", "theta", "v", "omega")
    want = _analytic_straight_turn(n * h, 1.0, -2.0, 0.1, 0.5, 0.3, 3.0)
    assert got == pytest.approx(want, abs=1e-9)
    assert robot.get("rho3", "rho4") == pytest.approx([M * XI * 0.3, 0.0], abs=1e-12)


def test_plant_angular_channel_analytic(fmu_cache, fmu_dir):
    # tau_omega = tau_l - tau_r = 2 with d_theta = 1: omega = (b/r * 2 + 1) / I t, theta quadratic;
    # v' = xi omega (the skid's share of rho3), so v is quadratic too
    robot = Driver(fmu_cache, fmu_dir, "TrackedRobot")
    robot.start(tau_l=1.0, tau_r=-1.0, d_theta=1.0)
    h = 0.01
    for k in range(300):
        robot.inst.do_step(k * h, h)
    t = 3.0
    c = (B / R * 2.0 + 1.0) / I
    th, v, w = robot.get("theta", "v", "omega")
    assert w == pytest.approx(c * t, rel=1e-12)
    assert th == pytest.approx(0.5 * c * t * t, rel=1e-12)
    assert v == pytest.approx(XI * 0.5 * c * t * t, rel=1e-12)


def test_plant_outputs_in_initialization_mode_reflect_parameters(fmu_cache, fmu_dir):
    robot = Driver(fmu_cache, fmu_dir, "TrackedRobot")
    robot.inst.setup(0.0)
    robot.inst.set_parameters({"x0": 4.0, "theta0": 0.5, "omega0": 2.0})
    robot.inst.enter_initialization()
    robot.set(d_x=3.0, d_y=0.0)
    x, th, rho3 = robot.get("x", "theta", "rho3")
    assert (x, th) == (4.0, 0.5)
    assert rho3 == pytest.approx(3.0 * math.cos(0.5) + M * XI * 2.0)


# ----------------------------------------------------------------- observers
def _observer_loop(robot, obs, h, n, torques, dist, sample_at=()):
    """Robot then observer each step (the master's Gauss-Seidel order); errors at ``sample_at``."""
    samples = {}
    for k in range(n):
        t = k * h
        tau_l, tau_r = torques(t)
        d = dist(t)
        robot.set(tau_l=tau_l, tau_r=tau_r, d_x=d[0], d_y=d[1], d_theta=d[2])
        robot.inst.do_step(t, h)
        x, y, th = robot.get("x", "y", "theta")
        obs.set(x=x, y=y, theta=th, tau_l=tau_l, tau_r=tau_r)
        obs.inst.do_step(t, h)
        if k + 1 in sample_at or k + 1 == n:
            true = robot.get("v", "omega", "rho3", "rho4")
            est = obs.get("v_hat", "omega_hat", "rho3_hat", "rho4_hat")
            samples[k + 1] = [abs(a - b) for a, b in zip(true, est)]
    return samples


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["FTESO", "LESO", "FESO"])
def test_observer_velocity_estimates_converge_on_a_moving_robot(fmu_cache, fmu_dir, kind):
    robot = Driver(fmu_cache, fmu_dir, "TrackedRobot", f"robot_v_{kind}")
    obs = Driver(fmu_cache, fmu_dir, kind, f"obs_v_{kind}")
    robot.start(params=dict(v0=0.4, omega0=0.2))  # the observer starts from v_hat = omega_hat = 0
    obs.start(x=0.0, y=0.0, theta=0.0)
    h, n = 1e-3, 10000
    errs = _observer_loop(robot, obs, h, n,
                          lambda t: (2.0 + math.sin(t), 1.0 + 0.5 * math.cos(2 * t)), disturbance)
    ev, ew = errs[n][:2]
    # within 10 s both velocity errors are below 5 % of their initial values (0.4 and 0.2)
    assert ev < 0.05 * 0.4 and ew < 0.05 * 0.2, errs[n]


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["FTESO", "LESO", "FESO"])
def test_observer_disturbance_estimates_on_a_robot_held_at_rest(fmu_cache, fmu_dir, kind):
    """Torques balance a constant disturbance (rho3 = 3 N, rho4 = 1 N m), the robot stays put.

    FTESO and FESO reach the disturbance in finite time; LESO's error is linear and must decay
    at the rate of the slowest root of s^3 + mu1 s^2 + mu2 s + mu3 / m (or / I).
    """
    import numpy as np

    robot = Driver(fmu_cache, fmu_dir, "TrackedRobot", f"robot_d_{kind}")
    obs = Driver(fmu_cache, fmu_dir, kind, f"obs_d_{kind}")
    robot.start()
    obs.start(x=0.0, y=0.0, theta=0.0)
    tau_v, tau_w = -R * 3.0, -R / B * 1.0
    h = 1e-3
    errs = _observer_loop(robot, obs, h, 10000, lambda t: ((tau_v + tau_w) / 2, (tau_v - tau_w) / 2),
                          lambda t: (3.0, 0.0, 1.0), sample_at={5000, 10000})
    assert robot.get("v", "omega") == pytest.approx([0.0, 0.0], abs=1e-12)
    e3_5, e4_5 = errs[5000][2:]
    e3_10, e4_10 = errs[10000][2:]
    if kind == "LESO":
        for e5, e10, inertia in ((e3_5, e3_10, M), (e4_5, e4_10, I)):
            slowest = min(-np.roots([1.0, 90.0, 270.0, 2700.0 / inertia]).real)
            assert e10 / e5 == pytest.approx(math.exp(-slowest * 5.0), rel=0.03)
    else:
        assert max(e3_5, e4_5, e3_10, e4_10) < 1e-3, errs


def test_observer_kinds_run_their_own_code_in_one_process(fmu_cache, fmu_dir):
    """All nine FMUs loaded together; each gives its own core function's answer."""
    from tmr_core.observers import injections

    drivers = {b: Driver(fmu_cache, fmu_dir, b, f"all_{b}") for b in BLOCKS}
    e = 0.3  # same innovation on theta for the three observers
    iotas = {}
    for kind in ("FTESO", "LESO", "FESO"):
        d = drivers[kind]
        d.start(x=0.0, y=0.0, theta=0.0)
        d.set(x=0.0, y=0.0, theta=e, tau_l=0.0, tau_r=0.0)
        d.inst.do_step(0.0, 1e-9)  # negligible state change, iota from the new measurement
        iotas[kind] = d.get("iota_omega")[0]
        assert iotas[kind] == pytest.approx(injections(e, ObserverParams(kind))[1], rel=1e-5)
    assert len({round(v, 6) for v in iotas.values()}) == 3
    ref = drivers["FigureEight"]
    ref.start()
    ref.inst.do_step(0.0, 2.0)
    assert ref.get("x_d", "v_d") == pytest.approx([figure_eight(2.0)[0], figure_eight(2.0)[3]])
    dist = drivers["Disturbance"]
    dist.start()
    dist.inst.do_step(0.0, 1.5)
    assert dist.get("d_x", "d_y", "d_theta") == pytest.approx(disturbance(1.5))
    nz = drivers["Noise"]
    nz.start(params={"kind": 3})
    nz.inst.do_step(0.0, 0.25)
    assert nz.get("n_v", "n_omega") == pytest.approx(noise(0.25, 3))


# ------------------------------------------------------- algebraic blocks
KIN_IN = dict(x=0.3, y=-0.2, theta=0.1, x_d=1.0, y_d=0.5, theta_d=0.9, v_d=1.1, omega_d=0.2,
              dv_d=-0.05, domega_d=0.01, v_hat=0.4, omega_hat=-0.1)
KIN_OUT = ("v_c", "omega_c", "dv_c", "domega_c", "x_e", "y_e", "theta_e")
ZNN_IN = dict(v_c=1.2, omega_c=0.4, dv_c=0.3, domega_c=-0.2, v_hat=1.0, omega_hat=0.5,
              rho3_hat=5.0, rho4_hat=1.0, iota_v=0.01, iota_omega=-0.02, n_v=0.5, n_omega=0.7)
ZNN_OUT = ("tau_l", "tau_r", "tau_v", "tau_omega", "e_v", "e_omega")


def test_kinematic_controller_outputs_equal_core(fmu_cache, fmu_dir):
    kin = Driver(fmu_cache, fmu_dir, "KinematicController")
    kin.inst.setup(0.0)
    kin.inst.set_parameters({"k1": 3.0})
    kin.inst.enter_initialization()
    kin.set(**KIN_IN)
    want = kinematic_control(*KIN_IN.values(), KinematicParams(k1=3.0))
    assert kin.get(*KIN_OUT) == pytest.approx(want, rel=1e-15)  # init mode: right after set
    kin.inst.exit_initialization()
    changed = dict(KIN_IN, x=0.9, omega_hat=0.3)
    kin.set(**changed)
    kin.inst.do_step(0.0, 1e-4)
    assert kin.get(*KIN_OUT) == pytest.approx(
        kinematic_control(*changed.values(), KinematicParams(k1=3.0)), rel=1e-15)


def test_fxznn_outputs_equal_core(fmu_cache, fmu_dir):
    znn = Driver(fmu_cache, fmu_dir, "FXZNN")
    znn.inst.setup(0.0)
    znn.inst.enter_initialization()
    znn.set(**ZNN_IN)
    assert znn.get(*ZNN_OUT) == pytest.approx(fxznn_control(*ZNN_IN.values()), rel=1e-15)
    znn.inst.exit_initialization()
    changed = dict(ZNN_IN, v_c=2.0, n_omega=0.0)
    znn.set(**changed)
    znn.inst.do_step(0.0, 1e-4)
    assert znn.get(*ZNN_OUT) == pytest.approx(fxznn_control(*changed.values()), rel=1e-15)


# ------------------------------------------------------------ bad parameters
@pytest.mark.parametrize("block,params,needle", [
    ("TrackedRobot", {"m": -1.0}, "parameter m = -1.0"),
    ("TrackedRobot", {"b": 0.0}, "parameter b = 0.0"),
    ("TrackedRobot", {"x0": float("inf")}, "parameter x0 = inf is not finite"),
    ("FTESO", {"alpha2": 1.2}, "parameter alpha2 = 1.2 is outside its allowed range: in (0, 1)"),
    ("FTESO", {"beta3": 0.9}, "parameter beta3 = 0.9 is outside its allowed range: > 1"),
    ("FESO", {"I": float("nan")}, "parameter I = nan is not finite"),
    ("FXZNN", {"l1": 3.0, "l2": 2.0}, "l2 (1 - 1/l1)"),
    ("FXZNN", {"l1": 1.2, "l2": 0.5}, "l1 l2"),
    ("FXZNN", {"r": -0.1}, "parameter r = -0.1"),
    ("Noise", {"kind": 9}, "parameter kind = 9"),
])
def test_bad_parameter_is_refused_with_its_name_in_the_log(fmu_cache, fmu_dir, block, params,
                                                           needle):
    d = Driver(fmu_cache, fmu_dir, block, f"bad_{block}")
    with pytest.raises(FMUCallError) as info:
        d.start(params=params)
    err = info.value
    assert err.function == "fmi2ExitInitializationMode"
    assert err.status >= 3  # fmi2Error or worse (PythonFMU maps exceptions to fmi2Fatal)
    assert any(needle in line for line in err.log), err.log
    assert needle in str(err)


def test_non_finite_state_fails_the_step_with_name_and_time(fmu_cache, fmu_dir):
    robot = Driver(fmu_cache, fmu_dir, "TrackedRobot")
    robot.start()
    robot.inst.do_step(0.0, 0.1)
    robot.set(tau_l=float("inf"))
    with pytest.raises(FMUCallError) as info:
        robot.inst.do_step(0.1, 0.1)
    err = info.value
    assert err.function == "fmi2DoStep" and err.time == 0.1
    assert any("t = 0.1 s" in line and "tau_l = inf" in line for line in err.log), err.log


def test_diverging_state_is_named_in_the_failed_step(fmu_cache, fmu_dir):
    # a finite but huge torque overflows v within one step: the message names the state
    robot = Driver(fmu_cache, fmu_dir, "TrackedRobot", "robot_overflow")
    robot.start()
    robot.set(tau_l=1e307, tau_r=1e307)
    with pytest.raises(FMUCallError) as info:
        robot.inst.do_step(0.0, 1.0)  # 10 000 sub-steps: within MAX_SUBSTEPS
    import re

    assert any(re.search(r"state (x|y|v) became (inf|nan) in the step from t = 0 s", line)
               for line in info.value.log), info.value.log


def test_raw_functions_agree_with_fmpy_and_accept_zero_variables(fmu_cache, fmu_dir):
    """The master's cffi set/get (addresses of preallocated arrays, memoryview results) against
    fmpy's own setReal/getReal on the same instance, in both directions; FMI calls with no
    variables (nvr = 0) are allowed by FMI 2.0 and must return fmi2OK (they once raised inside
    the slave, which PythonFMU turned into fmi2Fatal)."""
    robot = Driver(fmu_cache, fmu_dir, "TrackedRobot")
    robot.start(params={"x0": 1.5, "theta0": 0.3})
    inst = robot.inst
    inputs = inst.real_buffers(["tau_l", "tau_r", "d_x", "d_y", "d_theta"])
    inputs.view[:] = memoryview(bytes(8 * 5)).cast("d")  # zero the buffer through the view
    inputs.view[0], inputs.view[1], inputs.view[4] = 2.0, -1.0, 0.25
    inst.set(inputs)
    assert inst.slave.getReal([robot.vars[n].vr for n in ("tau_l", "tau_r", "d_theta")]) == \
        [2.0, -1.0, 0.25]
    inst.do_step(0.0, 1e-3)
    outputs = inst.real_buffers(["x", "theta", "v", "omega", "rho4"])
    got = list(inst.get(outputs))
    assert got == robot.get("x", "theta", "v", "omega", "rho4")  # bit for bit
    assert got[2] != 0.0  # the step did something: net torque 1 N m accelerates the robot
    empty = inst.real_buffers([])
    assert inst._get_real(inst.component, empty.vrs, 0, empty.values) == 0
    assert inst._set_real(inst.component, empty.vrs, 0, empty.values) == 0
    assert list(inst.get(empty)) == []


# ------------------------------------------------------------------ the fallback
def test_without_a_compiler_the_build_says_so_in_one_line_and_uses_the_stock_binary(tmp_path):
    """PATH without any compiler and no $CC: the build notes why in one line, and the FMU
    carries PythonFMU's binary and declares only what that binary can do."""
    from fmpy import read_model_description

    from tmr_cosim.build import runtime_of

    env = {k: v for k, v in os.environ.items() if k not in ("CC", "TMR_FMI_RUNTIME")}
    env["PATH"] = str(Path(sys.executable).parent)
    result = subprocess.run([sys.executable, str(Path(__file__).resolve().parents[1] / "build_fmus.py"), "--quiet", "--dest",
                             str(tmp_path), "TrackedRobot"], capture_output=True, text=True,
                            env=env)
    assert result.returncode == 0, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "PythonFMU's stock binary, not tmr-fmi2: no C compiler found" \
        in lines[0], lines
    fmu = tmp_path / "TrackedRobot.fmu"
    assert runtime_of(fmu).startswith("pythonfmu-stock")
    cs = read_model_description(str(fmu)).coSimulation
    assert not cs.canInterpolateInputs and not cs.canGetAndSetFMUstate
    result = subprocess.run([sys.executable, str(Path(__file__).resolve().parents[1] / "build_fmus.py"), "--quiet", "--dest",
                             str(tmp_path), "--runtime", "tmr", "Noise"], capture_output=True,
                            text=True, env=env)
    assert result.returncode == 1 and "error: no C compiler found" in result.stderr
