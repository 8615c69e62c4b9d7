"""Bring your own block: a plain-PythonFMU observer and one written in C swapped into the
paper's loop, the declaration of outputs without feedthrough, new-block, and the fourth
observer (HOSMO) against an analytic check."""
from __future__ import annotations

import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"
OBS_IN = ("x", "y", "theta", "tau_l", "tau_r")
OBS_OUT = ("v_hat", "omega_hat", "rho3_hat", "rho4_hat", "iota_v", "iota_omega")


def cli(*args, cwd=None, env=None):
    return subprocess.run([sys.executable, "-m", "tmr_cosim.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd or ROOT, timeout=900, env=env)


@pytest.fixture(scope="module")
def my_observer(tmp_path_factory):
    """tests/data/MyObserver.py built the way PythonFMU's README teaches (its stock binary)."""
    dest = tmp_path_factory.mktemp("myobserver")
    r = subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f",
                        str(DATA / "MyObserver.py"), "-d", str(dest)],
                       capture_output=True, text=True, timeout=300, cwd=dest)
    assert r.returncode == 0, r.stderr
    return dest / "MyObserver.fmu"


@pytest.fixture(scope="module")
def c_observer(tmp_path_factory):
    """tests/data/CObserver.c compiled into an FMU with a model description that declares its
    outputs' (empty) dependencies."""
    from cfmus import c_observer as build

    if not (shutil.which("gcc") or shutil.which("cc")):
        pytest.skip("no C compiler")
    return build(tmp_path_factory.mktemp("cobserver"))


def _results(out):
    from tmr_cosim.results import read_results

    return read_results(Path(out) / "results.csv")


def test_an_fmu_without_declared_dependencies_is_one_clear_error_under_gauss_seidel(
        my_observer, tmp_path):
    r = cli("run", "paper", "--stop-time", "0.01", "--swap", f"observer={my_observer}",
            "--out", tmp_path / "gs", "--no-plots")
    assert r.returncode == 1
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert lines[0] == "error: 1 problem in the scenario:"
    assert len(lines) == 2, r.stderr
    assert lines[1].startswith(
        "  command line: --swap observer=")
    # every output that closes a loop, at once (issue 26: the first message named one, and
    # each retry one more)
    outs = ["v_hat", "omega_hat", "rho3_hat", "rho4_hat", "iota_v", "iota_omega", "psi_hat",
            "theta_hat"]
    for needle in ("error: algebraic loop only because MyObserver (block observer) declares "
                   "no output dependencies (FMI 2.0 then has every output depend on every "
                   "input): ", "; run with --algorithm jacobi, or say which outputs do not "
                   "depend on its inputs directly (these 8 stand in the way of a stepping order): in the "
                   "scenario, "
                   "[blocks.observer] no_feedthrough = ["
                   + ", ".join(f'"{o}"' for o in outs) + "] (or [\"*\"]), or on the command "
                   f"line, --no-feedthrough observer={','.join(outs)}"):
        assert needle in lines[1], lines[1]
    assert "unit mismatch" not in r.stderr  # an FMU without units is not a mismatch
    pasted = lines[1].rsplit("or on the command line, ", 1)[1].split()
    r = cli("validate", "paper", "--swap", f"observer={my_observer}", *pasted)
    assert r.returncode == 0, r.stderr  # the suggestion works when pasted


@pytest.mark.slow
def test_the_plain_pythonfmu_observer_runs_under_jacobi_and_with_the_declaration(
        my_observer, tmp_path):
    r = cli("run", "paper", "--stop-time", "0.05", "--swap", f"observer={my_observer}",
            "--algorithm", "jacobi", "--out", tmp_path / "jacobi", "--no-plots", "--quiet")
    assert r.returncode == 0, r.stderr
    assert r.stderr == ""  # no warnings: no unit mismatch, nothing unconnected
    r = cli("run", "paper", "--stop-time", "0.05", "--swap", f"observer={my_observer}",
            "--no-feedthrough", "observer=*", "--out", tmp_path / "declared", "--no-plots",
            "--quiet")
    assert r.returncode == 0, r.stderr
    resolved = (tmp_path / "declared" / "scenario.toml").read_text()
    assert 'no_feedthrough = ["*"]' in resolved
    res = _results(tmp_path / "declared")
    # its finite-difference speed is the robot's path speed sqrt(v^2 + xi^2) of the step before
    v_path = np.hypot(res["robot.v"], 0.01)
    assert np.all(np.abs(res["observer.v_hat"][2:] - v_path[2:]) < 0.05)


@pytest.mark.slow
@pytest.mark.parametrize("command", ["run", "compare", "validate"])
def test_the_no_feedthrough_examples_of_the_help_texts_work(my_observer, command):
    import re

    help_text = " ".join(cli(command, "--help").stdout.split())
    examples = re.findall(r"--no-feedthrough (observer=\S+?)(?:[,;]? |$)", help_text)
    assert len(examples) == 2, help_text
    swap = ["--swap", f"observer=FTESO,{my_observer}" if command == "compare"
            else f"observer={my_observer}"]
    for example in examples:
        example = example.replace("'", "")
        if command == "compare":
            r = cli("compare", "paper", *swap, "--no-feedthrough", example, "--stop-time",
                    "0.002", "--no-plots", "--out", my_observer.parent / f"c_{len(example)}",
                    "--force")
        else:
            r = cli("validate", "paper", *swap, "--no-feedthrough", example)
        assert r.returncode == 0, (example, r.stderr)


@pytest.mark.slow
def test_the_scenario_declaration_is_checked_and_survives_the_ssp(my_observer, tmp_path):
    bad = cli("validate", "paper", "--swap", f"observer={my_observer}", "--no-feedthrough",
              "observer=v_hatt")
    assert bad.returncode == 1
    assert "MyObserver has no output 'v_hatt' (outputs: v_hat, omega_hat" in bad.stderr
    ours = cli("validate", "paper", "--no-feedthrough", "observer=iota_v")
    assert ours.returncode == 1
    assert ("FTESO declares that iota_v depends on x, y, theta: no_feedthrough cannot undo "
            "what an FMU declares") in ours.stderr
    ssp = tmp_path / "mine.ssp"
    r = cli("export-ssp", "paper", ssp, "--swap", f"observer={my_observer}",
            "--no-feedthrough", "observer=*")
    assert r.returncode == 0, r.stderr
    from tmr_cosim.load import read

    assert read(ssp).block("observer").no_feedthrough == ("*",)
    r = cli("run", ssp, "--stop-time", "0.01", "--out", tmp_path / "ssp", "--no-plots",
            "--quiet")
    assert r.returncode == 0, r.stderr


@pytest.mark.slow
def test_a_c_observer_swaps_in_under_gauss_seidel_and_agrees_with_the_python_one(
        c_observer, my_observer, tmp_path):
    r = cli("validate", "paper", "--swap", f"observer={c_observer}")
    assert r.returncode == 0, r.stderr
    # 5 inputs and 8 connections from its outputs in paper.toml
    assert "note: 13 connections of CObserver (block observer) have a unit on one side " \
           "only: not compared" in r.stderr
    runs = {}
    for name, fmu in (("c", c_observer), ("py", my_observer)):
        r = cli("run", "paper", "--stop-time", "0.05", "--swap", f"observer={fmu}",
                "--algorithm", "jacobi", "--out", tmp_path / name, "--no-plots", "--quiet")
        assert r.returncode == 0, r.stderr
        runs[name] = _results(tmp_path / name)
    for port in ("v_hat", "omega_hat"):  # two implementations of one formula, one libm
        assert np.array_equal(runs["c"][f"observer.{port}"], runs["py"][f"observer.{port}"])
    r = cli("run", "paper", "--stop-time", "0.05", "--swap", f"observer={c_observer}",
            "--out", tmp_path / "gs", "--no-plots", "--quiet")
    assert r.returncode == 0, r.stderr


def test_ports_that_do_not_match_are_one_message_naming_what_the_scenario_expects(
        c_observer, tmp_path):
    r = cli("validate", "paper", "--swap", f"kinematic={c_observer}")
    assert r.returncode == 1
    errors = [ln for ln in r.stderr.splitlines() if "CObserver lacks" in ln]
    assert len(errors) == 1, r.stderr
    # the KinematicController's inputs that CObserver lacks (it has x, y, theta, and v_hat,
    # omega_hat as outputs: those are causality mismatches, reported as such), and the four
    # outputs of it that paper.toml wires
    assert ("lacks 11 ports the scenario's connections use (inputs domega_d, dv_d, omega_d, "
            "theta_d, v_d, x_d, y_d; outputs domega_c, dv_c, omega_c, v_c)") in errors[0]
    assert errors[0].startswith("  command line: --swap kinematic=")
    assert "it has inputs x, y, theta, tau_l, tau_r and outputs v_hat" in errors[0]


# ------------------------------------------------------------------ new-block
@pytest.mark.slow
def test_new_block_writes_a_block_that_builds_and_runs_and_refuses_to_overwrite(tmp_path):
    import os

    env = dict(os.environ, TMR_FMU_DIR=str(tmp_path / "fmus"))
    work = tmp_path / "work"
    work.mkdir()
    r = cli("new-block", "MyBlock", "--like", "FTESO", cwd=work, env=env)
    assert r.returncode == 0, r.stderr
    script = work / "blocks" / "MyBlock.py"
    text = script.read_text()
    assert "class MyBlock(Fmi2Slave):" in text
    assert "depends=('x', 'y', 'theta')" in text and "out('v_hat', 'm/s'" in text
    before = script.read_bytes()
    r = cli("new-block", "MyBlock", "--like", "LESO", cwd=work, env=env)
    assert r.returncode == 1 and "there is a block of that name already" in r.stderr
    assert script.read_bytes() == before
    r = cli("new-block", "FTESO", "--like", "LESO", cwd=work, env=env)
    assert r.returncode == 1 and "FTESO: there is a block of that name already" in r.stderr
    (work / "blocks" / "Other.py").write_text("# mine\n")
    r = cli("new-block", "Other", "--like", "LESO", cwd=work, env=env)
    assert r.returncode == 1 and (work / "blocks" / "Other.py").read_text() == "# mine\n"
    # known by name: info, run --swap (built first), compare
    r = cli("info", "MyBlock", cwd=work, env=env)
    assert r.returncode == 0, r.stderr
    assert "iota_v" in r.stdout and "(depends on x, y, theta)" in r.stdout
    r = cli("run", "paper", "--stop-time", "0.01", "--swap", "observer=MyBlock", "--out",
            "o", "--no-plots", "--quiet", cwd=work, env=env)
    assert r.returncode == 0, r.stderr
    res = _results(work / "o")
    assert np.all(res["observer.v_hat"] == 0.0)  # the template holds its outputs at 0


# ------------------------------------------------------------------ the fourth observer
def _hosmo(fmu_dir, **params):
    import fmi2host as H

    inst = H.FMU(fmu_dir / "HOSMO.fmu").instantiate("hosmo")
    if params:
        assert inst.set("Real", **params) == H.OK
    return H, inst


@pytest.mark.slow
def test_hosmo_is_exact_in_finite_time_for_a_measurement_of_bounded_third_derivative(
        fmu_dir):
    """theta(t) = 0.3 t + 0.2 t^2 with no torque: the angular channel's unknown part is
    rho4/I = 0.4 rad/s^2 (a constant: third derivative 0 < L), so omega_hat -> 0.3 + 0.4 t and
    rho4_hat / I -> 0.4 exactly, but for the sign term's chattering of about lambda3 L h per
    step (Levant's accuracy for a sampled measurement)."""
    H, inst = _hosmo(fmu_dir)
    h = 1e-4
    inst.setup()
    inst.call("fmi2EnterInitializationMode")
    inst.call("fmi2ExitInitializationMode")
    errs = []
    for k in range(40000):  # 4 s
        t = k * h
        theta = 0.3 * t + 0.2 * t * t
        assert inst.set("Real", theta=theta, x=0.0, y=0.0, tau_l=0.0, tau_r=0.0) == H.OK
        assert inst.set_derivatives(theta=0.3 + 0.4 * t) == H.OK  # the exact slope at t_k
        assert inst.step(t, h) == H.OK
        if k >= 30000:
            status, (w, r4) = inst.get("Real", "omega_hat", "rho4_hat")
            errs.append((abs(w - (0.3 + 0.4 * (t + h))), abs(r4 / 35.0 - 0.4)))
    w_err, r_err = np.max(errs, axis=0)
    assert r_err < 2 * 1.1 * 1.0 * h, r_err  # the sign term's step lambda3 L h, twice
    assert w_err < 1e-6, w_err
    inst.free()


def test_hosmo_injections_against_their_definition(fmu_dir):
    """iota_omega = lambda2 L^(2/3) sig^(1/3)(theta - theta_hat), read at t = 0 where
    theta_hat is the first measurement: a measurement moved after initialization gives the
    formula's value."""
    H, inst = _hosmo(fmu_dir, L_theta=8.0)
    inst.setup()
    inst.call("fmi2EnterInitializationMode")
    assert inst.set("Real", theta=0.1) == H.OK
    inst.call("fmi2ExitInitializationMode")
    assert inst.set("Real", theta=0.1 + 0.027) == H.OK
    assert inst.step(0.0, 1e-6) == H.OK  # a tiny step: theta_hat barely moves
    status, (iota, th_h) = inst.get("Real", "iota_omega", "theta_hat")
    e = 0.1 + 0.027 - th_h
    assert iota == pytest.approx(2.12 * 8.0 ** (2 / 3) * math.copysign(abs(e) ** (1 / 3), e),
                                 rel=1e-12)
    inst.free()


# ------------------------------------------------------------------ the tutorial
def _bash_blocks(text: str) -> list[str]:
    import re

    lines = []
    for block in re.findall(r"```bash\n(.*?)```", text, re.S):
        for line in block.splitlines():
            line = line.split("  #")[0].strip()
            if line and not line.startswith("#"):
                lines.append(line)
    return lines


@pytest.mark.slow
def test_every_command_of_the_own_block_tutorial_runs_as_written(tmp_path):
    """docs/own-block.md's commands in order, in an empty folder outside the checkout (the
    FMUs into a temporary folder), stop times cut to 0.05 s; the plain-PythonFMU file is the
    one the page shows (tests/data/MyObserver.py, checked to be the same text)."""
    import os
    import re
    import shlex

    page = (ROOT / "docs" / "own-block.md").read_text()
    shown = re.search(r"```python\n(.*?)```", page, re.S).group(1)
    assert shown == (DATA / "MyObserver.py").read_text()
    work = tmp_path / "work"
    work.mkdir()
    (work / "MyObserver.py").write_text(shown)
    env = dict(os.environ, TMR_FMU_DIR=str(tmp_path / "fmus"), MPLBACKEND="Agg")
    lines = _bash_blocks(page.split("## Four observers")[0])
    assert lines[0] == "tmr-cosim new-block MyObserver --like FTESO"
    for line in lines:
        words = shlex.split(line)
        for i, w in enumerate(words[:-1]):
            if w == "--stop-time":
                words[i + 1] = "0.05"
        prog = {"tmr-cosim": "tmr_cosim.cli", "pythonfmu": "pythonfmu"}[words[0]]
        r = subprocess.run([sys.executable, "-m", prog, *words[1:]], cwd=work,
                           capture_output=True, text=True, timeout=900, env=env)
        assert r.returncode == 0, f"{line}\n{r.stderr[-2000:]}"
    for out in ("mine", "mine_vs_fteso", "fd_jacobi", "fd_gs", "fd_listed", "fd_compare"):
        assert (work / "out" / out).is_dir(), out
    assert (work / "out" / "mine_vs_fteso" / "indices.txt").is_file()
