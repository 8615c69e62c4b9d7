"""The third round of hardening (issue 30): compiled code loaded from caches only when it is
what its build recorded, in a private folder; bad numbers and arguments refused in one line."""
import json
import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper.toml"


def cli(*args, env=None, timeout=900):
    return subprocess.run([sys.executable, "-m", "tmr_cosim.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=ROOT, timeout=timeout, env=env)


def _one_line_error(r, needle):
    assert r.returncode == 1, (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr and "internal error" not in r.stderr, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if not ln.startswith("progress: ")]
    assert lines and lines[0].startswith("error: ") and needle in lines[0], r.stderr


def _kernel_of(cache: Path) -> Path:
    (found,) = (cache / "stepper").glob("_tmr_stepper-*.so")
    return found


def _stepper(cache: Path) -> str:
    r = subprocess.run([sys.executable, "-c", "from tmr_cosim import runtime; "
                        "m = runtime.stepper(); print(m.__file__ if m else runtime."
                        "stepper_reason())"], capture_output=True, text=True,
                       env=dict(os.environ, TMR_CACHE_DIR=str(cache)), timeout=300)
    assert r.returncode == 0, r.stderr
    return r.stdout.strip()


# ------------------------------------------------------------------ 1. the kernel's cache
@pytest.mark.slow
def test_a_truncated_or_foreign_stepping_kernel_is_compiled_again_not_loaded(tmp_path):
    cache = tmp_path / "cache"
    first = _stepper(cache)
    kernel = _kernel_of(cache)
    assert first == str(kernel)
    good = kernel.read_bytes()
    kernel.write_bytes(good[:5000])  # truncated: loading it would SIGBUS
    assert _stepper(cache) == str(kernel) and kernel.read_bytes() == good
    # a library of another's compiled to that name: not what the build recorded
    (tmp_path / "evil.c").write_text("void *PyInit__tmr_stepper(void) { return 0; }\n")
    subprocess.run(["gcc", "-shared", "-fPIC", "-o", str(kernel), str(tmp_path / "evil.c")],
                   check=True)
    assert _stepper(cache) == str(kernel) and kernel.read_bytes() == good
    r = cli("run", PAPER, "--stop-time", "0.01", "--no-plots", "--quiet", "--out",
            tmp_path / "run", env=dict(os.environ, TMR_CACHE_DIR=str(cache)))
    assert r.returncode == 0, r.stderr


def test_a_cache_folder_others_may_write_is_not_trusted(tmp_path):
    cache = tmp_path / "cache"
    (cache / "stepper").mkdir(parents=True)
    os.chmod(cache / "stepper", 0o777)
    reason = _stepper(cache)
    assert "others may write into it" in reason and str(cache / "stepper") in reason
    assert not list((cache / "stepper").glob("*.so"))
    os.chmod(cache / "stepper", stat.S_IRWXU)
    assert _stepper(cache).endswith(".so")


# ------------------------------------------------------------------ 3, 4, 14. numbers that bound a run
@pytest.mark.parametrize("value", ["inf", "1e400", "abc", "nan", "", "2.5", "0"])
def test_tmr_max_steps_that_is_no_whole_number_is_refused_in_one_line(value, tmp_path):
    r = cli("validate", PAPER, env=dict(os.environ, TMR_MAX_STEPS=value))
    assert r.returncode == 1, r.stderr
    assert "Traceback" not in r.stderr and "OverflowError" not in r.stderr, r.stderr
    assert f"TMR_MAX_STEPS: error: {value!r} is not a whole number" in r.stderr, r.stderr


def test_tmr_max_steps_written_as_a_float_still_counts(tmp_path):
    from tmr_cosim.scenario import max_steps

    os.environ["TMR_MAX_STEPS"] = "1e9"
    try:
        assert max_steps() == 10**9
    finally:
        del os.environ["TMR_MAX_STEPS"]
    assert max_steps() == 10**8


@pytest.mark.parametrize("step_min, needle", [
    ("1e-300", "below the resolution of the time near 120.0 s"),
    ("5e-324", "below the resolution of the time near 120.0 s"),
    ("1e-12", "would be 1.2e+14 steps, more than the 1e+08 a run may take"),
])
def test_a_step_control_that_could_walk_below_any_bound_is_refused(step_min, needle):
    r = cli("validate", PAPER, "--step-tolerance", "1e-3", "--step-min", step_min,
            "--input-interpolation", "none")
    assert r.returncode == 1, r.stderr
    assert f"command line: --step-min {step_min} (experiment.step_min): error:" in r.stderr
    assert needle in r.stderr, r.stderr


def test_step_min_counted_against_tmr_max_steps():
    r = cli("validate", PAPER, "--stop-time", "0.1", "--step-tolerance", "1e-3",
            "--step-min", "1e-9", "--input-interpolation", "none",
            env=dict(os.environ, TMR_MAX_STEPS="1000000"))
    assert r.returncode == 1 and "would be 1e+08 steps, more than the 1e+06" in r.stderr, \
        r.stderr


@pytest.mark.parametrize("steps, needle", [
    ("1e-12", "--steps: 1e-12 s over 0.01 s is 1e+10 steps, more than the 1e+08"),
    ("0", "--steps: 0.0 is not a positive number of seconds"),
    ("1e-3,abc", "--steps 1e-3,abc: not a comma-separated list of numbers"),
    ("3e-4", "--steps: 0.0003 s does not divide the 0.001 s recording grid"),
])
def test_a_study_checks_its_steps_before_it_runs(steps, needle, tmp_path):
    r = cli("study", PAPER, "--steps", steps, "--stop-time", "0.01", "--out", tmp_path / "s")
    _one_line_error(r, needle)
    assert not (tmp_path / "s").exists()  # refused before the folder (and the 23 s loop)


@pytest.mark.slow
def test_a_study_where_no_step_is_stable_plots_and_says_so(tmp_path):
    """Issue 35, item 14: every interpolated step of these diverges in 0.02 s; the study ended
    in an IndexError in plot_study, and now writes its table and figure."""
    out = tmp_path / "s"
    r = cli("study", PAPER, "--steps", "1e-3,5e-4", "--stop-time", "0.02", "--out", out)
    assert r.returncode == 0, r.stderr
    assert "internal error" not in r.stderr
    text = (out / "study.txt").read_text()
    assert text.count("largest stable step of these: none") == 1
    assert (out / "step_study.png").stat().st_size > 10_000


@pytest.mark.parametrize("stop", ["nan", "-1", "0"])
def test_a_study_checks_its_stop_time_before_it_runs(stop, tmp_path):
    r = cli("study", PAPER, "--steps", "1e-3", "--stop-time", stop, "--out", tmp_path / "s")
    _one_line_error(r, f"--stop-time {float(stop)!r}: the study needs a positive time")
    assert not (tmp_path / "s").exists()


def test_plot_refuses_a_device_and_a_header_only_file(tmp_path):
    r = cli("plot", "/dev/zero", timeout=60)
    _one_line_error(r, "/dev/zero: not a regular file")
    (tmp_path / "results.csv").write_text('"time","robot.x"\n')
    for command in ("plot", "animate"):
        r = cli(command, tmp_path / "results.csv", timeout=60)
        _one_line_error(r, "no rows, only a header")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results.csv"]


@pytest.mark.parametrize("redirect", [">&-", "2>&-", ">&- 2>&-"])
def test_a_closed_stdout_or_stderr_is_no_traceback(redirect, tmp_path):
    out = tmp_path / "run"
    script = (f"exec 3>{tmp_path / 'rc'}; {sys.executable} -m tmr_cosim.cli run {PAPER} "
              f"--stop-time 0.01 --no-plots --out {out} {redirect}; echo $? >&3")
    subprocess.run(["bash", "-c", script], cwd=ROOT, timeout=300, capture_output=True)
    assert (tmp_path / "rc").read_text().strip() == "0"
    assert (out / "results.csv").is_file()
    assert json.loads((out / "run.json").read_text())["status"] == "done"


# ------------------------------------------------------------------ 15. the API's arguments
@pytest.mark.parametrize("kwargs, error, needle", [
    (dict(swap="observer=LESO"), TypeError, "swap= takes a dict such as {'observer': 'LESO'}"),
    (dict(swap=["observer=LESO"]), TypeError, "swap= takes a dict"),
    (dict(no_feedthrough="observer=*"), TypeError, "no_feedthrough= takes a dict"),
    (dict(set=[("controller.gamma", 1)]), TypeError, "set= takes a dict"),
    (dict(metrics="iae_znn_v"), TypeError, "metrics= takes True or a list of names"),
    (dict(metrics=["nope"]), ValueError, "metrics=: no metric 'nope' (the metrics are"),
    (dict(integrals={"e": ("robot.v", 3)}), TypeError, "integrals={'e': ...}: expected"),
])
def test_the_apis_wrong_arguments_are_named(kwargs, error, needle):
    import tmr_cosim

    with pytest.raises(error) as info:
        tmr_cosim.simulate("paper", stop_time=0.01, **kwargs)
    assert needle in str(info.value)


def test_the_api_refuses_no_scenario_in_its_own_words():
    import tmr_cosim

    with pytest.raises(TypeError, match=r"the scenario is a built-in name \('paper'\), a path"):
        tmr_cosim.simulate(None)


@pytest.mark.slow
def test_numbers_of_numpy_and_decimal_are_numbers_and_one_variable_is_an_integral():
    from decimal import Decimal

    import numpy as np

    import tmr_cosim

    def final(value, **kw):
        r = tmr_cosim.simulate("paper", stop_time=0.01, set={"controller.gamma": value}, **kw)
        return r.data[-1].tolist(), r

    plain, _ = final(150.0)
    changed, _ = final(100.0)
    assert plain != changed  # the parameter matters, so equal rows below mean it was read
    for value in (np.float32(150), np.int64(150), Decimal("150"), 150):
        assert final(value)[0] == plain, value
    _, one = final(150.0, integrals={"v": "robot.v"})
    _, pair = final(150.0, integrals={"v": ("robot.v", None)})
    assert one.integrals == pair.integrals and one.integrals["v"]["IAE"] > 0


def test_run_sweep_says_workers_must_be_a_whole_number():
    import tmr_cosim
    from tmr_cosim.scenario import ScenarioError

    with pytest.raises(ScenarioError, match="must be a whole number .1 or more., not str '2'") \
            as raised:
        tmr_cosim.run_sweep("observers", workers="2", stop_time=0.01)
    # in the caller's words, not the command line's (found by rerunning the probes)
    assert str(raised.value).splitlines()[1].strip().startswith("arguments: workers='2': "), \
        str(raised.value)


# ------------------------------------------------------------------ 6. resume and changed FMUs
@pytest.mark.slow
def test_resume_runs_again_the_rows_of_an_fmu_that_changed(tmp_path, fmu_dir):
    import csv
    import shutil

    obs = tmp_path / "Obs.fmu"
    shutil.copyfile(fmu_dir / "LESO.fmu", obs)
    sweep = tmp_path / "s.toml"
    sweep.write_text(f'name = "s"\nscenario = "{PAPER}"\nmetrics = ["iae_estimation_v"]\n'
                     f'[experiment]\nstop = 0.02\n[grid]\nobserver = ["{obs}"]\n'
                     '"noise.kind" = [0, 1]\n')

    def sweep_into(out):
        r = cli("sweep", sweep, "--workers", "1", "--out", out, "--no-plots")
        assert r.returncode == 0, r.stderr
        with open(out / "sweep.csv", newline="") as f:
            return r.stdout, [row["iae_estimation_v"] for row in csv.DictReader(f)]

    _, leso = sweep_into(tmp_path / "a")
    said, again = sweep_into(tmp_path / "a")
    assert "2 runs, 2 already done, 0 to run" in said and again == leso
    shutil.copyfile(fmu_dir / "FESO.fmu", obs)  # the same path, another observer
    said, changed = sweep_into(tmp_path / "a")
    assert "2 runs, 0 already done, 2 to run" in said, said
    _, fresh = sweep_into(tmp_path / "fresh")
    assert changed == fresh and changed != leso


# ------------------------------------------------------------------ 9. comparison labels
def test_a_comparison_gives_clashing_variants_their_own_labels_and_folders(tmp_path, fmu_dir):
    import shutil

    import tmr_cosim
    from tmr_cosim.scenario import ScenarioError

    (tmp_path / "other").mkdir()
    shutil.copyfile(fmu_dir / "LESO.fmu", tmp_path / "other" / "LESO.fmu")
    out = tmp_path / "c"
    c = tmr_cosim.compare("paper", {"observer": ["LESO", str(tmp_path / "other" / "LESO.fmu")]},
                          out=out, stop_time=0.01)
    assert list(c.indices) == ["LESO", "other-LESO"]
    assert (out / "LESO" / "results.csv").read_bytes() == \
        (out / "other-LESO" / "results.csv").read_bytes()  # the same FMU's bytes
    header = (out / "indices.txt").read_text().splitlines()[0]
    assert "LESO" in header and "other-LESO" in header
    with pytest.raises(ScenarioError, match="FTESO is given twice"):
        tmr_cosim.compare("paper", {"observer": ["FTESO", "FTESO"]}, out=tmp_path / "d",
                          stop_time=0.01)
    assert not (tmp_path / "d").exists()


# ------------------------------------------------------------------ issue 31, item 9
def test_the_default_metrics_of_a_run_with_motors_include_the_saturation(tmp_path):
    import tmr_cosim

    motors = tmr_cosim.simulate("paper_motors", stop_time=0.02, metrics=True).metrics
    plain = tmr_cosim.simulate("paper", stop_time=0.02, metrics=True).metrics
    assert {"time_saturated", "saturated_until"} <= set(motors)
    assert not {"time_saturated", "saturated_until"} & set(plain)
    assert motors["time_saturated"] >= 0 and set(plain) <= set(motors)


def test_sweep_help_names_every_built_in_sweep_and_workers_are_checked_in_a_dry_run():
    from tmr_cosim import locations

    r = cli("sweep", "--help")
    text = " ".join(r.stdout.split())
    assert "a built-in sweep's name (" + ", ".join(locations.builtin_names("sweeps")) + ")" \
        in text, text
    assert len(locations.builtin_names("sweeps")) >= 4
    r = cli("sweep", "observers", "--workers", "0", "--dry-run")
    _one_line_error(r, "1 problem in the command line")
    assert "--workers 0: error: the number of worker processes must be 1 or more" in r.stderr


# ------------------------------------------------------------------ 8. --force and others' files
@pytest.mark.slow
def test_force_replaces_a_runs_own_files_and_refuses_another_commands_folder(tmp_path):
    sweep_dir, report_dir = tmp_path / "s", tmp_path / "p"
    for folder, files in ((sweep_dir, {"sweep.csv": "index,key\n0,abc\n"}),
                          (report_dir, {"report.md": "# report\n", "data.json": "{}\n"})):
        folder.mkdir()
        for name, text in files.items():
            (folder / name).write_text(text)
        for extra in ((), ("--force",)):
            r = cli("run", PAPER, "--stop-time", "0.01", "--no-plots", "--out", folder, *extra)
            _one_line_error(r, "holds the results of another command")
            assert "a run does not replace them, with --force neither" in r.stderr
        assert {p.name: p.read_text() for p in folder.iterdir() if p.is_file()} == files
    run_dir = tmp_path / "r"
    assert cli("run", PAPER, "--stop-time", "0.01", "--no-plots", "--out", run_dir).returncode \
        == 0
    (run_dir / "notes.txt").write_text("mine\n")
    first = (run_dir / "results.csv").read_bytes()
    r = cli("run", PAPER, "--stop-time", "0.02", "--no-plots", "--out", run_dir, "--force")
    assert r.returncode == 0, r.stderr
    assert (run_dir / "results.csv").read_bytes() != first  # replaced: 0.02 s this time
    assert (run_dir / "notes.txt").read_text() == "mine\n"
    r = cli("sweep", "observers", "--stop-time", "0.01", "--out", run_dir, "--no-plots")
    _one_line_error(r, "holds the results of another command (results.csv: a run's); a sweep")


# ------------------------------------------------------------------ 2. a step that never returns
@pytest.fixture(scope="module")
def sleeping_observer(tmp_path_factory):
    """tests/data/CObserver.c with an fmi2DoStep that never returns after 50 steps."""
    sys.path.insert(0, str(ROOT / "tests"))
    from cfmus import c_observer, compiler

    if not compiler():
        pytest.skip("no C compiler")
    return c_observer(tmp_path_factory.mktemp("sleeper"), defines=("SLEEP_AFTER=50",))


@pytest.mark.slow
@pytest.mark.parametrize("sig, status", [("SIGTERM", "terminated"), ("SIGINT", "interrupted")])
def test_a_signal_ends_a_run_whose_fmu_never_returns(sleeping_observer, tmp_path, sig, status):
    import signal
    import time

    import procs

    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "tmr_cosim.cli", "run", PAPER, "--swap",
                             f"observer={sleeping_observer}", "--stop-time", "0.05",
                             "--output-interval", "0.001", "--no-plots", "--out", str(out)],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=dict(os.environ,
                                                COBSERVER_STARTING=str(tmp_path / "in")))
    procs.wait_for(tmp_path / "in", proc)  # in the 51st step, which never ends
    assert proc.poll() is None
    t0 = time.monotonic()
    proc.send_signal(getattr(signal, sig))
    _, err = proc.communicate(timeout=30)
    took = time.monotonic() - t0
    assert proc.returncode == 128 + getattr(signal, sig), err
    assert took < 20, took  # the grace of 2 s, not for ever
    record = json.loads((out / "run.json").read_text())
    assert record["status"] == status
    assert record["stuck"] == {"block": "observer", "call": "fmi2DoStep", "t": 50 * 1e-4}
    assert f"{status} by {sig}: observer did not return from fmi2DoStep" in err, err
    rows = (out / "results.csv").read_text().splitlines()
    assert len(rows) == 1 + 6  # the header, t = 0 and the 1 ms rows up to 5 ms: kept
    assert rows[-1].startswith("0.005")


@pytest.mark.slow
def test_the_time_limit_ends_a_run_whose_fmu_never_returns(sleeping_observer, tmp_path):
    import time

    out = tmp_path / "run"
    code = ("import sys; from tmr_cosim import api; from tmr_cosim.fmu import FMUCache; "
            "from tmr_cosim.master import Execution; from tmr_cosim.scenario import check; "
            "sc = api.load_scenario(sys.argv[1], swap={'observer': sys.argv[2]}, "
            "stop_time=0.05); c = FMUCache(); "
            "Execution(check(sc, c), sys.argv[3], cache=c, quiet=True, time_limit=1.0).run()")
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-c", code, str(PAPER), str(sleeping_observer),
                        str(out)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 1, r.stderr
    assert time.monotonic() - t0 < 50  # 1 s of limit and 2 s of grace, not for ever
    record = json.loads((out / "run.json").read_text())
    assert record["status"] == "failed" and record["stuck"]["call"] == "fmi2DoStep"
    assert "more than its time limit of 1 s of wall time: observer did not return" in \
        record["error"]


@pytest.mark.slow
def test_a_sweep_row_says_its_run_passed_its_time_limit_in_a_call_that_never_returned(
        sleeping_observer, tmp_path):
    """Issue 30, item 2: a sweep's run past its run_timeout inside an FMU call that never
    returns ends its worker; its row said only "its worker died (... a crash or a kill)" and
    the run's temporary folder was left behind.  The row says the time limit and the call;
    the folder is removed."""
    import csv

    sweep = tmp_path / "stuck.toml"
    sweep.write_text(f'name = "stuck"\nscenario = "{PAPER}"\nmetrics = ["iae_znn_v"]\n'
                     f'run_timeout = 2\n[experiment]\nstop = 0.05\n[grid]\n'
                     f'observer = ["{sleeping_observer}"]\n')
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    r = cli("sweep", sweep, "--workers", "1", "--out", tmp_path / "sw", "--no-plots",
            env=dict(os.environ, TMPDIR=str(tmp)), timeout=120)
    assert r.returncode == 0, r.stderr
    (row,) = list(csv.DictReader((tmp_path / "sw" / "sweep.csv").open()))
    assert row["status"] == "failed"
    assert row["error"] == ("the run took more than its time limit of 2 s of wall time: "
                            "observer did not return from fmi2DoStep in the step from "
                            "t = 0.005 s; its worker was ended (a call that does not return "
                            "cannot be unwound)"), row["error"]
    assert "row kept in" not in r.stderr, r.stderr  # the row says it, not a stale path
    assert not list(tmp.glob("tmr_sweep_*")), list(tmp.iterdir())


# ------------------------------------------------------------------ 10. one folder, one run
def test_threads_of_one_process_cannot_share_an_output_folder(tmp_path):
    import threading

    import tmr_cosim
    from tmr_cosim.outdir import OutputError, RunFolder

    out, outcomes = tmp_path / "d", []

    def one():
        try:
            outcomes.append(tmr_cosim.simulate("paper", stop_time=0.01, out=out, force=True))
        except OutputError as exc:
            outcomes.append(exc)

    held = RunFolder(out).claim()  # this thread's run holds it (its lock has this pid)
    try:
        threads = [threading.Thread(target=one) for _ in range(3)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(300)
    finally:
        held.release()
    assert len(outcomes) == 3 and all(isinstance(o, OutputError) for o in outcomes), outcomes
    assert all("in use by another run of this process" in str(e) for e in outcomes)
    assert not (out / "results.csv").exists() and not (out / ".tmr-cosim.lock").exists()
    again = tmr_cosim.simulate("paper", stop_time=0.01, out=out, force=True)  # free again
    assert len(again.data) == 2


# ------------------------------------------------------------------ 7. only the blocks a command needs
def test_scripts_in_the_current_blocks_folder_run_only_where_a_command_needs_them(tmp_path):
    (tmp_path / "blocks").mkdir()
    (tmp_path / "blocks" / "Widget.py").write_text('raise SystemExit("Widget ran")\n')
    (tmp_path / "blocks" / "Gadget.py").write_text(
        'raise SystemExit("Gadget ran")\nclass Gadget(object):\n    pass\n')
    for args in (("sweep", "observers", "--dry-run", "--stop-time", "0.01"),
                 ("info", "FTESO")):
        r = subprocess.run([sys.executable, "-m", "tmr_cosim.cli", *args], cwd=tmp_path,
                           capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, r.stderr
        assert "ran" not in r.stderr, r.stderr
    from tmr_cosim import locations

    old = os.getcwd()
    os.chdir(tmp_path)
    try:  # a script that declares its class is a block; one that does not, not
        names = locations.block_sources()
    finally:
        os.chdir(old)
    assert "Gadget" in names and "Widget" not in names


# ------------------------------------------------------------------ 12. a file-size limit
def test_a_file_size_limit_on_the_results_is_one_line_and_keeps_whole_rows(tmp_path):
    import resource

    def limit():  # above the FMUs' largest file (extracted), below the results of every step
        resource.setrlimit(resource.RLIMIT_FSIZE, (400_000, 400_000))

    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "tmr_cosim.cli", "run", PAPER, "--stop-time",
                        "0.5", "--output-interval", "0", "--no-plots", "--out", str(out)],
                       cwd=ROOT, capture_output=True, text=True, timeout=600, preexec_fn=limit)
    _one_line_error(r, "the file is larger than the limit on file sizes (ulimit -f)")
    assert "rows of results;" in r.stderr and "holds the rows up to t = " in r.stderr, r.stderr
    record = json.loads((out / "run.json").read_text())
    assert record["status"] == "failed"
    text = (out / "results.csv").read_text()
    assert text.endswith("\n") and 0 < len(text) <= 400_000
    assert len({line.count(",") for line in text.splitlines()}) == 1  # whole rows only


def test_a_figure_that_cannot_be_written_is_named_in_one_line(tmp_path, monkeypatch, capsys):
    import errno

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tmr_cosim import cli, plot

    def full(self, *a, **k):
        raise OSError(errno.EFBIG, "File too large")

    monkeypatch.setattr(plt.Figure, "savefig", full)
    fig = plt.figure()
    with pytest.raises(OSError) as info:
        plot._save(fig, tmp_path, "trajectory", ("png",))
    assert cli._failed(info.value, debug=False) == 1
    err = capsys.readouterr().err
    assert err == (f"error: {tmp_path / 'trajectory.png'}: the file is larger than the limit on "
                   "file sizes (ulimit -f)\n")
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------ issue 31, item 6
def test_compare_checks_every_variant_first_and_blames_the_command_line(tmp_path):
    r = cli("compare", PAPER, "--swap", "observer=FTESO,LESOO", "--stop-time", "5",
            "--out", tmp_path / "c")
    _one_line_error(r, "1 problem in the comparison of 2 variants of observer")
    assert "command line: --swap observer=LESOO (observer): error: unknown block 'LESOO'" \
        in r.stderr and "arguments:" not in r.stderr, r.stderr
    r = cli("compare", PAPER, "--swap", "observer=FTESO,LESO", "--set", "observer.Y=0.2",
            "--stop-time", "5", "--out", tmp_path / "d")
    assert "command line: --set observer.Y=0.2 (observer.Y): error: LESO has no parameter 'Y'" \
        in r.stderr, r.stderr
    # neither ran FTESO's 5 s first: no folder of its run
    assert not (tmp_path / "c" / "FTESO").exists() and not (tmp_path / "d" / "FTESO").exists()


# ------------------------------------------------------------------ 13, 17. names and folders
@pytest.mark.parametrize("args, needle", [
    (("new-block", "None", "--like", "FTESO"), "'None' is a name of Python's own"),
    (("new-block", "A" * 300, "--like", "FTESO"), "a block name of 300 characters: at most 100"),
    (("validate", PAPER, "--fmu-dir", ""), "--fmu-dir '': give a folder"),
])
def test_names_and_folders_that_cannot_be_are_one_line(args, needle, tmp_path):
    r = cli(*args, "--dir", tmp_path / "b") if args[0] == "new-block" else cli(*args)
    _one_line_error(r, needle)
    assert not (tmp_path / "b").exists() and not (ROOT / "TrackedRobot.fmu").exists()


def test_a_file_where_a_folder_should_be_is_one_line(tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("mine\n")
    r = cli("new-block", "Xyz", "--like", "FTESO", "--dir", afile)
    _one_line_error(r, f"{afile}: there is a file of that name already")
    r = cli("validate", PAPER, env=dict(os.environ, TMR_FMU_DIR=str(afile)))
    _one_line_error(r, f"the FMU folder {afile} is a file, not a folder")
    assert afile.read_text() == "mine\n"


# ------------------------------------------------------------------ issue 31, item 18
def test_a_step_controlled_runs_title_says_so():
    from tmr_cosim.paper_model import run_title

    record = {"scenario": "paper", "input_interpolation": "none", "algorithm": "gauss-seidel",
              "step_control": {"tolerance": 0.001, "accepted_steps": 371}}
    assert run_title(record) == "paper, held inputs, step control, tolerance 0.001"
    assert run_title(dict(record, step_control=None)) == "paper, held inputs"


# ------------------------------------------------------------------ 5. Ctrl-C while the cluster starts
@pytest.mark.slow
@pytest.mark.parametrize("delay", [0.5, 1.5, 2.5, 3.5])
def test_ctrl_c_in_the_first_seconds_of_a_sweep_stops_it(delay, tmp_path):
    import signal
    import time

    import procs

    out = tmp_path / "s"
    # started as from a terminal: SIGINT at its default (a pytest-xdist worker ignores it, and
    # an ignored signal stays ignored in a child, which would lose every early Ctrl-C); the
    # delay counts from the launcher's first line (before it, the interpreter's own start,
    # which takes seconds on a busy machine)
    proc = procs.launched("sweep", "observers", "--stop-time", "2", "--workers", "2", "--out",
                          out, "--no-plots",
                          preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    time.sleep(delay)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err  # lost, the sweep ran to its end with status 0
    assert "Traceback" not in err, err
    rows = (out / "sweep.csv").read_text().splitlines()[1:] if (out / "sweep.csv").exists() \
        else []
    assert len(rows) < 20


# ------------------------------------------------------------------ 17. step_control = {}
@pytest.mark.parametrize("table", ["{}", "{min_step = 1e-6}"])
def test_a_step_control_table_without_its_tolerance_is_refused(table, tmp_path):
    text = PAPER.read_text().replace("[experiment]", f"[experiment]\nstep_control = {table}", 1)
    assert text != PAPER.read_text()
    f = tmp_path / "s.toml"
    f.write_text(text)
    r = cli("validate", f)
    assert r.returncode == 1 and "experiment.step_control: error: needs its tolerance" in \
        r.stderr, r.stderr


def test_a_deleted_current_folder_is_said_in_one_line(tmp_path):
    gone = tmp_path / "gone"
    gone.mkdir()
    r = subprocess.run(f"cd {gone} && rmdir {gone} && {sys.executable} -m tmr_cosim.cli run "
                       "paper --stop-time 0.01", shell=True, capture_output=True, text=True,
                       timeout=120, env=dict(os.environ, PYTHONPATH=str(ROOT / "src")))
    _one_line_error(r, "the current folder no longer exists")


# ------------------------------------------------------------------ issue 31, item 3
@pytest.mark.slow
def test_run_sweep_from_a_script_without_a_main_guard(tmp_path):
    script = tmp_path / "s.py"
    script.write_text('import tmr_cosim\nprint("script body ran")\n'
                      'r = tmr_cosim.run_sweep("observers", out="out/api_sweep", '
                      'stop_time=0.01, workers=2)\n'
                      'print(len(r.rows), type(r.rows[0]["iae_znn_v"]).__name__)\n')
    r = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert r.stdout.count("script body ran") == 1, r.stdout  # the workers did not run it
    assert r.stdout.splitlines()[-1] == "20 float"
