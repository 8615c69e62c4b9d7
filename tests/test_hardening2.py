"""The second round of hardening (issue 22): links in an output folder, sweep results that
would be replaced, caches that are trusted by name, runs that cannot be stopped or cost too
much, the time grid, and command-line values that used to end in tracebacks."""
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper.toml"


def cli(*args, cwd=None, env=None, timeout=900):
    return subprocess.run([sys.executable, "-m", "tmr_cosim.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd or ROOT, timeout=timeout,
                          env=env)


def _one_line_error(r, needle=None):
    assert r.returncode == 1, (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr and "internal error" not in r.stderr, r.stderr
    assert r.stderr.startswith("error: "), r.stderr
    if needle:
        assert needle in r.stderr, r.stderr


# ------------------------------------------------------------------ 1. links in --out
@pytest.mark.parametrize("name", ["results.csv", "trajectory.png", "run.json"])
def test_a_link_in_the_output_folder_is_never_written_through(tmp_path, name):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    planted = elsewhere / "planted"
    planted.write_text("the user's file")
    out = tmp_path / "f7"
    out.mkdir()
    (out / name).symlink_to(planted)
    r = cli("run", PAPER, "--stop-time", "0.01", "--out", out)
    _one_line_error(r, f"{out / name} is a symbolic link (to {planted}); this tool writes "
                       "only into its output folder")
    assert planted.read_text() == "the user's file"
    r = cli("run", PAPER, "--stop-time", "0.01", "--out", out, "--force", "--quiet")
    assert r.returncode == 0, r.stderr
    assert planted.read_text() == "the user's file"  # the link went, not its target
    assert not (out / name).is_symlink() and (out / "results.csv").is_file()


def test_a_runs_link_in_a_sweep_folder_is_refused(tmp_path):
    sweep = tmp_path / "s.toml"
    sweep.write_text(f'scenario = "{PAPER}"\nmetrics = ["iae_znn_v"]\n[experiment]\n'
                     'stop = 0.01\n[grid]\n"controller.gamma" = [150.0]\n')
    out = tmp_path / "out"
    out.mkdir()
    (tmp_path / "else").mkdir()
    (out / "runs").symlink_to(tmp_path / "else")
    r = cli("sweep", sweep, "--workers", "1", "--out", out, "--keep-runs", "--no-plots")
    _one_line_error(r, f"{out / 'runs'} is a symbolic link")
    assert list((tmp_path / "else").iterdir()) == []


# ------------------------------------------------------------------ 2. sweep.csv kept
def test_a_different_sweep_never_replaces_an_earlier_sweep_csv(tmp_path):
    out = tmp_path / "out"

    def sweep(metrics):
        f = tmp_path / "s.toml"
        f.write_text(f'scenario = "{PAPER}"\nmetrics = {metrics!r}\n[experiment]\n'
                     'stop = 0.01\n[grid]\n"controller.gamma" = [150.0]\n'.replace("'", '"'))
        return cli("sweep", f, "--workers", "1", "--out", out, "--no-plots", "--quiet")

    assert sweep(["iae_znn_v"]).returncode == 0
    before = (out / "sweep.csv").read_bytes()
    r = sweep(["iae_znn_v", "iae_znn_omega"])
    _one_line_error(r, "holds the results of another sweep (its columns differ: "
                       "iae_znn_omega); nothing was run: choose another --out, or add --force")
    assert (out / "sweep.csv").read_bytes() == before
    f = tmp_path / "s.toml"
    r = cli("sweep", f, "--workers", "1", "--out", out, "--no-plots", "--quiet", "--force")
    assert r.returncode == 0, r.stderr
    assert "iae_znn_omega" in (out / "sweep.csv").read_text().splitlines()[0]


# ------------------------------------------------------------------ 3. caches
def test_a_cache_entry_is_used_only_if_its_bytes_have_its_hash(tmp_path):
    import hashlib

    from tmr_cosim.outdir import cached_blob

    good, wrong = b"the FTESO's bytes", b"LESO's bytes"
    folder = tmp_path / "cache"
    folder.mkdir(mode=0o700)
    digest = hashlib.sha256(good).hexdigest()
    (folder / f"{digest}.fmu").write_bytes(wrong)  # planted under the FTESO's hash
    assert cached_blob(folder, good).read_bytes() == good
    (folder / f"{digest}.fmu").write_bytes(good[:5])  # truncated
    assert cached_blob(folder, good).read_bytes() == good


def test_a_cache_folder_others_may_write_is_refused(tmp_path):
    from tmr_cosim.outdir import OutputError, private_dir

    open_dir = tmp_path / "shared"
    open_dir.mkdir()
    open_dir.chmod(0o777)
    with pytest.raises(OutputError, match="others may write into it"):
        private_dir(open_dir)
    link = tmp_path / "link"
    link.symlink_to(tmp_path)
    with pytest.raises(OutputError, match="not a folder of its own"):
        private_dir(link)
    assert private_dir(tmp_path / "new").stat().st_mode & 0o777 == 0o700


# ------------------------------------------------------------------ 4. what a run may cost
def test_a_run_that_could_not_be_stopped_is_refused_before_it_starts(tmp_path):
    r = cli("validate", PAPER, "--set", "robot.max_step=1e-300")
    _one_line_error(r, "command line: --set robot.max_step=1e-300 (robot.max_step): error: "
                       "max_step = 1e-300 s makes each step of 0.0001 s 1e+296 RK4 sub-steps, "
                       "more than the 100000 one step may take: use a larger max_step")
    r = cli("validate", PAPER, "--step-size", "1e-12", "--stop-time", "0.01")
    _one_line_error(r, "1e-12 s from 0.0 to 0.01 s is 1e+10 steps, more than the 1e+08 a run "
                       "may take (set TMR_MAX_STEPS to allow more)")
    env = dict(os.environ, TMR_MAX_STEPS="1e11")
    r = cli("validate", PAPER, "--step-size", "1e-12", "--stop-time", "0.01", env=env)
    assert "a run may take" not in r.stderr


def test_a_sweep_run_over_its_run_timeout_is_stopped_and_recorded(tmp_path):
    import csv

    sweep = tmp_path / "s.toml"
    sweep.write_text(f'scenario = "{PAPER}"\nmetrics = ["iae_znn_v"]\nrun_timeout = 0.2\n'
                     '[experiment]\nstop = 30.0\n[grid]\n"controller.gamma" = [150.0]\n')
    r = cli("sweep", sweep, "--workers", "1", "--out", tmp_path / "out", "--no-plots",
            "--quiet")
    assert r.returncode == 0, r.stderr
    (row,) = list(csv.DictReader(open(tmp_path / "out" / "sweep.csv")))
    assert row["status"] == "failed"
    assert "the run took more than its time limit of 0.2 s of wall time" in row["error"]
    bad = tmp_path / "bad.toml"
    bad.write_text(sweep.read_text().replace("run_timeout = 0.2", "run_timeout = -1"))
    _one_line_error(cli("sweep", bad, "--dry-run"), "error: 1 problem in the sweep file:")


# ------------------------------------------------------------------ 6. the time grid
def test_a_stop_time_off_the_step_grid_is_refused_whatever_the_run_length():
    r = cli("validate", PAPER, "--stop-time", "100.00009")
    _one_line_error(r, "stop - start = 100.00009 s is not a whole number of steps of 0.0001 s")


# ------------------------------------------------------------------ 7. command-line values
@pytest.mark.parametrize("n", ["0", "-1"])
def test_a_number_of_workers_below_one_is_one_line(tmp_path, n):
    r = cli("sweep", ROOT / "sweeps" / "observers.toml", "--workers", n, "--out",
            tmp_path / "o", "--no-plots", timeout=120)
    _one_line_error(r, f"error: 1 problem in the command line:\n  command line: --workers {n}: "
                       "error: the number of worker processes must be 1 or more")
