"""Sweeps on Dask: per-run metrics equal to single runs, a real scheduler and worker, failures
that do not stop the sweep, resuming, and sweep files checked like scenarios."""
import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tmr_cosim.scenario import ScenarioError
from tmr_cosim.sweep import load

ROOT = Path(__file__).resolve().parents[1]

TINY = """
name = "tiny"
scenario = "{scenario}"
metrics = ["iae_znn_v", "itae_znn_omega", "settle_znn_v", "max_position_error", "peak_tau_l"]
[experiment]
stop = {stop}
[grid]
observer = ["FTESO", "LESO"]
"noise.kind" = [0, 1]
{extra}
"""


def cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "tmr_cosim.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=ROOT, **kw)


def _sweep_file(tmp_path, name="tiny.toml", stop=0.05, extra=""):
    f = tmp_path / name
    f.write_text(TINY.format(scenario=ROOT / "scenarios" / "paper.toml", stop=stop,
                             extra=extra))
    return f


def _rows(path):
    with open(path, newline="") as f:
        return sorted(csv.DictReader(f), key=lambda r: int(r["index"]))


@pytest.mark.slow
def test_a_sweep_on_two_workers_gives_the_metrics_of_single_runs(tmp_path):
    sweep = _sweep_file(tmp_path)
    out = tmp_path / "out"
    r = cli("sweep", sweep, "--workers", "2", "--out", out, "--keep-runs")
    assert r.returncode == 0, r.stderr
    assert "dask: 2 workers" in r.stdout
    rows = _rows(out / "sweep.csv")
    assert [(x["observer"], x["noise.kind"]) for x in rows] == \
        [("FTESO", "0"), ("FTESO", "1"), ("LESO", "0"), ("LESO", "1")]
    assert all(x["status"] == "done" for x in rows)
    assert (out / "sweep.png").is_file() and (out / "runs" / "0003" / "results.csv").is_file()
    for x in rows:  # the same run by hand, with tmr-cosim run
        single = tmp_path / f"single{x['index']}"
        r = cli("run", ROOT / "scenarios" / "paper.toml", "--stop-time", "0.05",
                "--swap", f"observer={x['observer']}", "--set", f"noise.kind={x['noise.kind']}",
                "--metrics", "--out", single, "--quiet", "--no-plots")
        assert r.returncode == 0, r.stderr
        metrics = json.loads((single / "run.json").read_text())["metrics"]
        for m in ("iae_znn_v", "itae_znn_omega", "settle_znn_v", "max_position_error",
                  "peak_tau_l"):
            want = metrics[m]
            got = float(x[m]) if x[m] else None
            assert got == want, (x["index"], m, got, want)  # to the last bit
        # and the kept results are the single run's, byte for byte
        assert (out / "runs" / f"{int(x['index']):04d}" / "results.csv").read_bytes() == \
            (single / "results.csv").read_bytes()


@pytest.mark.slow
def test_resume_skips_the_runs_already_done(tmp_path):
    sweep = _sweep_file(tmp_path)
    out = tmp_path / "out"
    assert cli("sweep", sweep, "--workers", "2", "--out", out, "--no-plots").returncode == 0
    table = out / "sweep.csv"
    complete = _rows(table)
    lines = table.read_text().splitlines()
    table.write_text("\n".join(lines[:3]) + "\n" + lines[3][:25])  # 2 rows and a torn one
    r = cli("sweep", sweep, "--workers", "2", "--out", out, "--no-plots")
    assert r.returncode == 0, r.stderr
    assert "4 runs, 2 already done, 2 to run" in r.stdout
    again = _rows(table)
    assert [{k: v for k, v in x.items() if k != "wall_time_s"} for x in again] == \
        [{k: v for k, v in x.items() if k != "wall_time_s"} for x in complete]


@pytest.mark.slow
def test_a_diverging_run_is_recorded_and_the_others_complete(tmp_path):
    extra = '"experiment.step" = [1e-4, 1e-3]'
    sweep = _sweep_file(tmp_path, extra=extra)
    out = tmp_path / "out"
    r = cli("sweep", sweep, "--workers", "2", "--out", out, "--no-plots")
    assert r.returncode == 0, r.stderr
    rows = _rows(out / "sweep.csv")
    assert len(rows) == 8
    big = [x for x in rows if x["experiment.step"] == "0.001"]
    small = [x for x in rows if x["experiment.step"] == "0.0001"]
    assert all(x["status"] == "done" for x in small)
    assert all(x["status"] in ("diverged", "failed") for x in big), big
    for x in big:
        assert "run stopped at t = " in x["error"]  # the master's own message
    assert any(x["status"] == "diverged" and float(x["diverged_at"]) < 0.05 for x in big)
    assert "4 failed" in r.stdout


@pytest.mark.slow
def test_a_real_scheduler_and_worker_run_a_sweep(tmp_path):
    info = tmp_path / "scheduler.json"
    env = dict(os.environ, DASK_DISTRIBUTED__WORKER__DAEMON="False")
    dask = Path(sys.executable).parent / "dask"
    scheduler = subprocess.Popen([str(dask), "scheduler", "--host", "127.0.0.1", "--port", "0",
                                  "--no-dashboard", "--scheduler-file", str(info)],
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    worker = None
    try:
        for _ in range(300):
            if info.is_file() and info.stat().st_size:
                break
            time.sleep(0.1)
        address = json.loads(info.read_text())["address"]
        worker = subprocess.Popen([str(dask), "worker", "--scheduler-file", str(info),
                                   "--nworkers", "1", "--nthreads", "1", "--no-dashboard"],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
        sweep = _sweep_file(tmp_path, stop=0.02)
        out = tmp_path / "out"
        r = cli("sweep", sweep, "--scheduler", address, "--out", out, "--no-plots",
                timeout=600)
        assert r.returncode == 0, r.stderr
        assert f"scheduler {address}" in r.stdout and "dask: 1 workers" in r.stdout
        assert [x["status"] for x in _rows(out / "sweep.csv")] == ["done"] * 4
    finally:
        for proc in (worker, scheduler):
            if proc is not None:
                proc.send_signal(signal.SIGTERM)
                try:
                    proc.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    proc.kill()


def test_dry_run_lists_the_runs_without_running(tmp_path):
    sweep = _sweep_file(tmp_path)
    r = cli("sweep", sweep, "--dry-run", "--out", tmp_path / "never")
    assert r.returncode == 0, r.stderr
    assert "sweep tiny: 4 runs" in r.stdout and '"LESO"' in r.stdout
    assert not (tmp_path / "never").exists()


def test_random_samples_are_seeded_and_bounded():
    a = load(ROOT / "sweeps" / "initial_pose.toml")
    b = load(ROOT / "sweeps" / "initial_pose.toml")
    assert len(a.runs) == 50
    assert [r.values for r in a.runs] == [r.values for r in b.runs]
    for r in a.runs:
        assert -1 <= r.values["robot.x0"] <= 1 and -1.5 <= r.values["robot.theta0"] <= 1.5
    assert len({r.key for r in a.runs}) == 50


def test_the_example_sweeps_check_clean():
    shapes = {"observers": 20, "gains": 16, "initial_pose": 50}  # observers: 4 x 5 kinds
    for name, n in shapes.items():
        assert len(load(ROOT / "sweeps" / f"{name}.toml").runs) == n


def test_a_bad_sweep_file_lists_every_problem(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text(f"""
name = "bad"
scenario = "{ROOT / 'scenarios' / 'paper.toml'}"
metrics = ["iae_znn_v", "nonsense"]
colour = "blue"
[experiment]
stop = "long"
[grid]
nobody = ["x"]
"robot.nothing" = [1.0]
"controller.gamma" = []
[zip]
"robot.x0" = [0.0, 1.0]
"robot.y0" = [0.0]
[random]
n = 0
"robot.theta0" = {{ gauss = [0, 1] }}
""")
    with pytest.raises(ScenarioError) as info:
        load(f)
    text = str(info.value)
    for needle in (f"{f}: colour: error: unknown key",
                   f"{f}: metrics: error: unknown 'nonsense'",
                   f"{f}: experiment.stop: error: 'long' is a str, not a number",
                   f"{f}: grid.nobody: error: no block named 'nobody'",
                   f"{f}: grid.robot.nothing: error: TrackedRobot (block robot) has no parameter",
                   f"{f}: grid.controller.gamma: error: must be a non-empty list",
                   f"{f}: zip: error: its lists must have one length",
                   f"{f}: random.n: error: 0 must be a whole number of samples",
                   f"{f}: random.robot.theta0: error: needs exactly one of uniform"):
        assert needle in text, (needle, text)


def test_a_run_with_a_bad_value_is_blamed_on_the_sweep_file(tmp_path):
    f = _sweep_file(tmp_path, extra='"robot.m" = [150.0, -1.0]')
    with pytest.raises(ScenarioError) as info:
        load(f)
    assert f"{f}: run " in str(info.value) and "robot.m = -1.0" in str(info.value)
    assert "parameter m = -1.0 is outside its allowed range: > 0" in str(info.value)


@pytest.mark.slow
def test_an_fmu_that_crashes_its_worker_fails_its_run_only(tmp_path, probe_fmu):
    """A probe that kills its process (SIGSEGV) in one run: Dask restarts the worker, gives up
    on that task, and the sweep records it and finishes the other run."""
    scenario = tmp_path / "probe.toml"
    scenario.write_text(f"""
name = "probe"
connections = ["ref.x_d -> probe.u"]
[experiment]
stop = 0.1
step = 0.01
output_interval = 0.01
[blocks.ref]
fmu = "FigureEight"
[blocks.probe]
fmu = "{probe_fmu}"
parameters = {{ t_fail = 0.05 }}
""")
    sweep = tmp_path / "crash.toml"
    sweep.write_text(f"""
name = "crash"
scenario = "{scenario}"
metrics = []
[zip]
"probe.mode" = [0, 2]
"probe.t_fail" = [10.0, 0.05]
""")
    out = tmp_path / "out"
    r = cli("sweep", sweep, "--workers", "2", "--out", out, "--no-plots", timeout=900)
    assert r.returncode == 0, r.stderr
    rows = _rows(out / "sweep.csv")
    assert [x["status"] for x in rows] == ["done", "failed"], rows
    assert rows[1]["error"] == "its worker died (the process running it ended: a crash or a kill)"
