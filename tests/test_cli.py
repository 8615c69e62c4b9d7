"""The command line, through subprocess, as people use it."""
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest


ROOT = Path(__file__).resolve().parents[1]


def cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "tmr_cosim.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd or ROOT, timeout=600)


@pytest.mark.slow
def test_help_on_every_command():
    for cmd in ("build", "validate", "run", "compare", "info", "plot"):
        r = cli(cmd, "--help")
        assert r.returncode == 0 and "usage: tmr-cosim " + cmd in r.stdout


def test_validate_prints_the_order():
    r = cli("validate", "scenarios/paper.toml")
    assert r.returncode == 0, r.stderr
    assert "stepping order: reference -> disturbance -> noise -> robot -> observer -> " \
           "kinematic -> controller" in r.stdout
    assert "input interpolation: linear" in r.stdout
    assert re.search(r"tau_l +<- controller.tau_l +extrapolated from its values at t_k-1 and t_k",
                     r.stdout), r.stdout
    assert re.search(r"theta +<- robot.theta +interpolated from its values at t_k and t_k\+1",
                     r.stdout), r.stdout
    r = cli("validate", "scenarios/paper.toml", "--input-interpolation", "none")
    assert re.search(r"tau_l +<- controller.tau_l +held at its value at t_k +", r.stdout)
    assert re.search(r"theta +<- robot.theta +held at its value at t_k\+1", r.stdout)


def test_validate_says_what_the_step_control_records():
    """Issue 30, item 17: with the step control, validate named 10^6 steps of the first step
    and "every 100 steps", neither of which the run does."""
    held = ("--step-tolerance", "1e-3", "--input-interpolation", "none", "--step-min", "1e-5")
    r = cli("validate", "scenarios/paper.toml", *held)
    assert r.returncode == 0, r.stderr
    assert "steps chosen by the step control (tolerance 0.001, first 0.0001 s) from 0 to " \
           "120 s, recording 40 variables every 0.01 s" in r.stdout
    r = cli("validate", "scenarios/paper.toml", *held, "--output-interval", "0")
    assert "recording 40 variables every accepted step" in r.stdout


def test_bad_scenario_is_one_clear_message_and_exit_1(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('connections = ["a.y -> b.u"]\n[blocks.a]\nfmu = "Nope"\n')
    r = cli("validate", bad)
    assert r.returncode == 1
    assert "Traceback" not in r.stderr
    assert f"{bad}: a: error: unknown block 'Nope'" in r.stderr
    assert f"{bad}: b: error: no block named 'b', which 1 connection names (a.y -> b.u)" \
        in r.stderr
    r = cli("--debug", "validate", bad)
    assert "Traceback" in r.stderr


def test_the_runs_summary_costs_a_step_from_the_stepping_alone(tmp_path):
    """Issue 38, item 10: '100 steps in 7.3 s, 73010 us per step' spread the start-up over the
    steps; the per-step figure is now run.json's stepping_time_s over the steps."""
    import re

    out = tmp_path / "run"
    r = cli("run", "scenarios/paper.toml", "--stop-time", "0.01", "--no-plots", "--out", out)
    assert r.returncode == 0, r.stderr
    m = re.search(r"\((\d+) rows, 100 steps in ([\d.]+) s, of it ([\d.e-]+) s stepping, "
                  r"([\d.]+) us per step\)", r.stdout)
    assert m, r.stdout
    record = json.loads((out / "run.json").read_text())
    stepping, wall = record["stepping_time_s"], record["wall_time_s"]
    assert 0 < stepping < wall
    assert float(m.group(4)) == round(1e6 * stepping / 100, 1)


@pytest.mark.slow
def test_run_writes_results_resolved_scenario_and_plots(tmp_path):
    out = tmp_path / "run"
    r = cli("run", "scenarios/paper.toml", "--stop-time", "0.05", "--set", "robot.x0=0.5",
            "--swap", "observer=LESO", "--out", out, "--quiet")
    assert r.returncode == 0, r.stderr
    assert r.stdout == "" and r.stderr == ""  # --quiet: nothing but errors
    assert (out / "results.csv").is_file() and (out / "run.json").is_file()
    resolved = (out / "scenario.toml").read_text()
    assert 'fmu = "LESO"' in resolved and "x0 = 0.5" in resolved and "stop = 0.05" in resolved
    assert "[run with --swap observer=LESO]" in resolved  # the description says what runs
    for fig in ("trajectory", "pose", "velocities", "disturbances", "torques", "errors"):
        assert (out / f"{fig}.png").stat().st_size > 1000
    # the resolved scenario repeats the run exactly
    out2 = tmp_path / "again"
    r = cli("run", out / "scenario.toml", "--out", out2, "--quiet", "--no-plots")
    assert r.returncode == 0, r.stderr
    assert (out2 / "results.csv").read_text() == (out / "results.csv").read_text()
    # plot from a results file
    r = cli("plot", out / "results.csv", "--out", tmp_path / "figs", "--pdf")
    assert r.returncode == 0 and (tmp_path / "figs" / "errors.pdf").is_file()


def test_run_failure_exits_1_and_keeps_partial_results(tmp_path):
    out = tmp_path / "div"
    r = cli("run", "scenarios/paper.toml", "--stop-time", "0.5", "--step-size", "0.001",
            "--output-interval", "0.001", "--out", out, "--quiet")
    assert r.returncode == 1 and "Traceback" not in r.stderr
    assert "error: run stopped at t = " in r.stderr and "observer" in r.stderr
    assert "results up to the failure" in r.stderr
    assert len((out / "results.csv").read_text().splitlines()) >= 2


@pytest.mark.slow
def test_compare_prints_both_readings(tmp_path):
    r = cli("compare", "scenarios/paper.toml", "--swap", "observer=FTESO,LESO",
            "--stop-time", "0.02", "--out", tmp_path / "cmp")
    assert r.returncode == 0, r.stderr
    for needle in ("znn", "estimation", "int |e_v| dt", "int t|e_w| dt", "FTESO", "LESO",
                   "paper FTESO"):
        assert needle in r.stdout
    assert (tmp_path / "cmp" / "compare_errors.png").is_file()
    # --quiet: "print nothing but errors", as its help says (issue 31 #8)
    r = cli("compare", "scenarios/paper.toml", "--swap", "observer=FTESO,LESO",
            "--stop-time", "0.02", "--out", tmp_path / "cmp", "--force", "--quiet")
    assert (r.returncode, r.stdout, r.stderr) == (0, "", "")
    # a second --swap is refused, not silently dropped (issue 31 #7)
    r = cli("compare", "scenarios/paper.toml", "--swap", "observer=FTESO,LESO", "--swap",
            "robot=TrackedRobot", "--stop-time", "0.02", "--out", tmp_path / "cmp2")
    assert r.returncode == 1 and "compare varies one block: give --swap once" in r.stderr


def test_info_lists_ports_units_defaults():
    r = cli("info", "TrackedRobot")
    assert r.returncode == 0, r.stderr
    # the default apart from the description, which no longer reads as part of a formula
    assert "m           [kg]     Real    150      Mass; allowed: > 0" in r.stdout
    assert "rho3" in r.stdout and "depends on d_x, d_y" in r.stdout
    r = cli("info", "NoSuchThing")
    assert r.returncode == 1 and "not a block" in r.stderr and "did you mean" not in r.stderr
    r = cli("info", "FTSEO")  # a typo of a block's name gets the block (issue 38, item 8)
    assert r.returncode == 1 and r.stderr.rstrip().endswith("no such file; did you mean FTESO?")
    r = cli("validate", "paper", "--swap", "observr=LESO")  # and of a scenario's block
    assert r.returncode == 1 and ("command line: --swap observr=LESO: error: no block named "
                                  "'observr'; did you mean 'observer'? (blocks: ") in r.stderr


@pytest.mark.slow
def test_build_named_block_into_a_folder(tmp_path):
    r = subprocess.run([sys.executable, str(ROOT / "build_fmus.py"), "--dest", tmp_path, "Noise"],
                       capture_output=True, text=True)
    assert r.returncode == 0 and "built" in r.stdout and (tmp_path / "Noise.fmu").is_file()
    r = subprocess.run([sys.executable, str(ROOT / "build_fmus.py"), "--dest", tmp_path, "Nope"],
                       capture_output=True, text=True)
    assert r.returncode == 1 and "unknown block(s) Nope" in r.stderr


@pytest.mark.slow
def test_paper_report_on_a_short_horizon(tmp_path):
    out = tmp_path / "report"
    r = cli("paper", "--stop", "0.05", "--study-stop", "0.02", "--out", out, "--quiet")
    assert r.returncode == 0, r.stderr
    text = (out / "report.md").read_text()
    for needle in ("Table 4", "Table 5", "2.003 s", "znn", "estimation", "Step-size study",
                   "These runs stop at 0.05 s", "With track motors",
                   "| time a motor limit acted [s] | – | ", "| FTESO ode45 |",
                   "## The paper's solver against tighter tolerances",
                   "| paper (ode45, rtol 1e-3) | 5.287e-04 |"):
        assert needle in text
    # the unlimited-torque column is the FTESO run of Table 4 (two paths to one number)
    data = json.loads((out / "data.json").read_text())
    last = data["couplings"][-1]
    unlimited = data["motors"]["unlimited torque (paper.toml)"]["metrics"]
    assert unlimited["iae_znn_v"] == data["cases"]["FTESO"][last]["integrals"]["znn_v"]["IAE"]
    motors = data["motors"]["default motors, applied torques fed back"]["metrics"]
    assert 0 < motors["time_saturated"] <= 0.05
    # the ode45 column: every block a Model Exchange FMU, one ODE under RK45 at rtol 1e-3
    ode = data["cases"]["FTESO"]["ode45"]
    assert ode["rhs_evaluations"] > 0 and ode["step"] == 1e-3
    assert [r["rtol"] for r in data["solver_study"]] == [1e-3, 1e-5, 1e-7]
    assert (out / "figures" / "step_study.png").is_file()
    assert (out / "figures" / "noise_free" / "errors.png").is_file()


def test_host_env_says_nothing_is_needed_and_offers_this_python():
    from tmr_cosim.runtime import building_libpython

    r = cli("host-env")
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("# nothing is needed: the FMUs run in any FMI host as they are")
    lib = building_libpython()
    if lib:
        assert f"export TMR_FMI2_PYTHON={lib}" in r.stdout
    else:
        assert "links libpython statically" in r.stdout


def test_run_json_says_where_the_run_came_from(tmp_path):
    import hashlib
    import json

    from fmpy import read_model_description

    out = tmp_path / "run"
    r = cli("run", "scenarios/paper.toml", "--stop-time", "0.02", "--set", "robot.x0=0.5",
            "--swap", "observer=FESO", "--input-interpolation", "none", "--out", out,
            "--quiet", "--no-plots")
    assert r.returncode == 0, r.stderr
    meta = json.loads((out / "run.json").read_text())
    prov = meta["provenance"]
    assert prov["command"][:3] == ["tmr-cosim", "run", "scenarios/paper.toml"]
    assert prov["overrides"] == {"swap": ["observer=FESO"], "set": ["robot.x0=0.5"],
                                 "stop_time": 0.02, "input_interpolation": "none"}
    assert meta["input_interpolation"] == "none"
    assert prov["date"].startswith("20") and prov["tmr_cosim"] and prov["python"]
    observer = prov["fmus"]["observer"]
    assert observer["model"] == "FESO"
    path = Path(observer["path"])
    assert observer["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
    assert observer["guid"] == read_model_description(str(path)).guid
    assert observer["runtime"].startswith(("tmr-fmi2", "pythonfmu-stock"))


@pytest.mark.slow
def test_animate_writes_a_gif_of_the_requested_length(tmp_path):
    from PIL import Image

    out = tmp_path / "run"
    assert cli("run", "scenarios/paper.toml", "--stop-time", "1", "--out", out, "--quiet",
               "--no-plots").returncode == 0
    r = cli("animate", out / "results.csv", "--fps", "10", "--duration", "2")
    assert r.returncode == 0, r.stderr
    gif = Image.open(out / "animation.gif")
    assert gif.format == "GIF" and gif.n_frames == 20
    r = cli("animate", out / "results.csv", "--out", tmp_path / "a.avi")
    assert r.returncode == 1 and "written as .gif or .mp4" in r.stderr


@pytest.mark.slow
def test_a_negative_number_reaches_the_checks_and_start_time_is_taken(tmp_path):
    r = cli("run", "scenarios/paper.toml", "--stop-time", "0.01", "--step-size", "-1e-4",
            "--out", tmp_path / "neg")
    assert r.returncode == 1
    # blamed on the option that gave it (issue 31 #5), not on the scenario file
    assert ("command line: --step-size -0.0001 (experiment.step): error: -0.0001 must be a "
            "positive number of seconds") in r.stderr
    r = cli("run", "scenarios/paper.toml", "--start-time", "1.0", "--stop-time", "1.02",
            "--out", tmp_path / "late", "--quiet", "--no-plots")
    assert r.returncode == 0, r.stderr
    first = (tmp_path / "late" / "results.csv").read_text().splitlines()[1]
    assert first.startswith("1.0,")


def test_progress_on_a_non_terminal_is_a_line_every_few_seconds():
    import io

    from tmr_cosim.master import Progress

    stream = io.StringIO()
    p = Progress(100, True, delay=0.0, every=0.0, stream=stream)
    p.update(50, 0.5)
    p.close()
    assert stream.getvalue().startswith("progress:  50.0% (t = 0.5000 s)")
    quiet = io.StringIO()
    Progress(100, False, delay=0.0, every=0.0, stream=quiet).update(50, 0.5)
    assert quiet.getvalue() == ""
