"""Hardening, round three continued (issue 30): what init writes stays in its folders and
leaves nothing half-written."""
import os
import subprocess
import sys
from pathlib import Path

import pytest
from disks import tmpfs

ROOT = Path(__file__).resolve().parents[1]


def cli(*args, timeout=300, env=None):
    return subprocess.run([sys.executable, "-m", "tmr_cosim.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=ROOT, timeout=timeout, env=env)


def _one_line_error(r, needle):
    assert r.returncode == 1, (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr and "internal error" not in r.stderr, r.stderr
    lines = r.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and needle in lines[0], r.stderr


@pytest.fixture()
def tiny_disk():
    """A 16 kB tmpfs: room for a few of init's ten files, not all."""
    yield from tmpfs("16k")


def test_init_does_not_write_through_a_linked_folder(tmp_path):
    """Issue 30, item 11: init D with D/scenarios a link wrote the files where it pointed."""
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "scenarios").symlink_to(elsewhere)
    r = cli("init", tmp_path / "d")
    _one_line_error(r, f"{tmp_path / 'd' / 'scenarios'}: is a symbolic link; nothing was "
                       "copied")
    assert list(elsewhere.iterdir()) == [] and not (tmp_path / "d" / "sweeps").exists()
    (tmp_path / "f").mkdir()
    (tmp_path / "f" / "sweeps").write_text("a file")
    _one_line_error(cli("init", tmp_path / "f"), "sweeps: is not a folder")


def test_init_replaces_a_linked_file_with_force_and_does_not_follow_it(tmp_path):
    target = tmp_path / "precious.txt"
    target.write_text("keep")
    assert cli("init", tmp_path / "d").returncode == 0
    planted = tmp_path / "d" / "scenarios" / "paper.toml"
    planted.unlink()
    planted.symlink_to(target)
    r = cli("init", tmp_path / "d", "--force")
    assert r.returncode == 0, r.stderr
    assert target.read_text() == "keep" and not planted.is_symlink()
    assert planted.read_bytes() == (ROOT / "scenarios" / "paper.toml").read_bytes()


def test_init_on_a_full_disk_leaves_no_empty_file(tiny_disk):
    """Issue 30, item 12: init on a full disk left 0-byte files that then blocked the name."""
    r = cli("init", tiny_disk / "d")
    _one_line_error(r, "no space left")
    written = [p for p in (tiny_disk / "d").rglob("*") if p.is_file()]
    assert written, "the disk took none of the files: the test shows nothing"
    for p in written:  # each whole, as built in; no temporary left
        kind = p.parent.name
        assert not p.name.startswith("."), p
        assert p.read_bytes() == (ROOT / kind / p.name).read_bytes(), p


def test_new_block_on_a_full_disk_leaves_no_empty_file(tiny_disk):
    """Issue 30, item 12: new-block on a full disk left a 0-byte X.py that then blocked the
    name ("exists: nothing was written")."""
    filler = tiny_disk / "filler"
    with open(filler, "wb") as f:  # leave less room than the block's source takes
        try:
            f.write(b"x" * (15 * 1024))
        except OSError:
            pass
    r = cli("new-block", "MyObserver", "--like", "FTESO", "--dir", tiny_disk / "blocks")
    _one_line_error(r, "no space left")
    assert list((tiny_disk / "blocks").iterdir()) == []  # nothing, not an empty file
    filler.unlink()
    r = cli("new-block", "MyObserver", "--like", "FTESO", "--dir", tiny_disk / "blocks")
    assert r.returncode == 0, r.stderr
    assert "class MyObserver" in (tiny_disk / "blocks" / "MyObserver.py").read_text()


def test_plot_of_values_near_the_largest_float_draws_without_noise(tmp_path):
    """Issue 30, item 17: a results file with a time of 1e308 (it said "arange: cannot compute
    length"; then matplotlib's overflow warnings on stderr)."""
    run = tmp_path / "run"
    assert cli("run", ROOT / "scenarios" / "paper.toml", "--stop-time", "0.02", "--no-plots",
               "--quiet", "--out", run).returncode == 0
    lines = (run / "results.csv").read_text().splitlines()
    lines[2] = ",".join(["1e308"] + lines[2].split(",")[1:])
    big = tmp_path / "big.csv"
    big.write_text("\n".join(lines[:3]) + "\n")
    r = cli("plot", big, "--out", tmp_path / "figures")
    assert r.returncode == 0 and r.stderr == "", r.stderr
    assert (tmp_path / "figures" / "errors.png").stat().st_size > 0


def test_a_run_leaves_nothing_behind_in_the_ffi(fmu_dir):
    """Issue 30, item 16: every FMU instance opened its library a second time with cffi's
    dlopen, which keeps each library object in its FFI for ever (about 50 kB a run in a long
    sweep; 64 kB/run measured in one process over 200 runs).  The functions are now cast from
    fmpy's own library: nothing accumulates."""
    from tmr_cosim import api
    from tmr_cosim.fmu.instance import _FFI

    api.simulate("paper", stop_time=0.001, fmu_dir=fmu_dir)
    before = (len(_FFI._libraries), len(_FFI._function_caches))
    for _ in range(3):
        r = api.simulate("paper", stop_time=0.001, fmu_dir=fmu_dir)
    assert r.record["steps_done"] == 10  # the runs ran
    assert (len(_FFI._libraries), len(_FFI._function_caches)) == before


def test_a_full_temporary_folder_is_named_and_left_tidy(tiny_disk, tmp_path):
    """Issue 30, item 12: a full TMPDIR (where the FMUs are unpacked)."""
    r = cli("run", ROOT / "scenarios" / "paper.toml", "--stop-time", "0.01", "--no-plots",
            "--out", tmp_path / "run", env=dict(os.environ, TMPDIR=str(tiny_disk)))
    _one_line_error(r, f"error: {tiny_disk}: no space left on the device (unpacking ")
    assert "TMPDIR chooses another" in r.stderr  # the hint was dropped by the one-line form
    assert list(tiny_disk.iterdir()) == []  # the half-unpacked FMU removed


def _children(pid) -> list:
    out = subprocess.run(["pgrep", "-P", str(pid), "-f", "spawn_main"], capture_output=True,
                         text=True).stdout.split()
    return [int(p) for p in out]


def _gone(pid) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] == "Z"
    except OSError:
        return True


@pytest.mark.slow
def test_a_stopped_worker_is_not_left_behind(tmp_path):
    """Issue 30, item 5: a SIGSTOPped sweep worker was left behind, stopped, after the sweep
    ended.  Ended here by Ctrl-C, the code before the change (Dask's own close) also ended
    it: this test holds the behaviour, it did not reproduce the report; close_cluster now
    kills whatever worker is left once the cluster has closed."""
    import signal
    import time

    p = subprocess.Popen([sys.executable, "-m", "tmr_cosim.cli", "sweep", "observers",
                          "--stop-time", "3", "--workers", "2", "--out", str(tmp_path / "s"),
                          "--no-plots"], cwd=ROOT, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 120
        while len(_children(p.pid)) < 2 and time.monotonic() < deadline:
            time.sleep(0.5)
        workers = _children(p.pid)
        assert len(workers) == 2, "the sweep's workers did not start"
        time.sleep(3)  # the runs under way
        os.kill(workers[0], signal.SIGSTOP)
        time.sleep(2)
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130 and "interrupted" in err, err
    assert all(_gone(w) for w in workers), [w for w in workers if not _gone(w)]


def test_export_ssp_and_animate_on_a_full_disk_name_the_file(tiny_disk, tmp_path):
    """Issue 30, item 12: "error: no space left on the device", naming no file."""
    _one_line_error(cli("export-ssp", "paper", tiny_disk / "x.ssp"),
                    f"error: {tiny_disk / 'x.ssp'}: no space left on the device")
    run = tmp_path / "run"
    assert cli("run", ROOT / "scenarios" / "paper.toml", "--stop-time", "0.02", "--no-plots",
               "--quiet", "--out", run).returncode == 0
    _one_line_error(cli("animate", run / "results.csv", "--out", tiny_disk / "a.gif"),
                    f"error: {tiny_disk / 'a.gif'}: no space left on the device")
    assert list(tiny_disk.iterdir()) == []  # no temporary left


def test_a_dry_run_makes_keys_and_checks_each_run_once(fmu_dir, tmp_path, monkeypatch):
    """Issue 30, item 4: load_sweep loaded the whole sweep twice (once to learn which FMUs
    to build), keying every run twice; and each run's check looked the block names up once a
    block (each lookup stats the blocks folders)."""
    from tmr_cosim import api, locations
    from tmr_cosim.sweep import file

    sweep = tmp_path / "g.toml"
    sweep.write_text(f'scenario = "{ROOT / "scenarios" / "paper.toml"}"\nmetrics = ["iae_znn_v"]'
                     '\n[grid]\n"controller.gamma" = [100.0, 150.0, 200.0]\n'
                     'observer = ["FTESO", "LESO"]\n')
    calls = {"key": 0, "check": 0, "names": 0}

    def counted(name, function):
        def wrapper(*args, **kwargs):
            calls[name] += 1
            return function(*args, **kwargs)
        return wrapper

    monkeypatch.setattr(file, "run_key", counted("key", file.run_key))
    monkeypatch.setattr(file, "check", counted("check", file.check))
    monkeypatch.setattr(locations, "block_names", counted("names", locations.block_names))
    spec = api.load_sweep(sweep, fmu_dir=fmu_dir)
    assert len(spec.runs) == 6 and len({r.key for r in spec.runs}) == 6
    assert calls["key"] == 6 and calls["check"] == 6, calls
    blocks = len(spec.runs[0].scenario.blocks)
    assert calls["names"] < blocks * len(spec.runs), calls  # was one a block per run and more


@pytest.mark.slow
def test_the_local_workers_keep_no_profile_of_every_run(monkeypatch):
    """Issue 30, item 16: a sweep worker grew 150 kB a run (600 runs of 1 ms: 111 to 213 MB):
    Dask's statistical profiler kept a call tree a second and one per task for 1000 s.  The
    local cluster's workers start without it; the environment variable turns it back on."""
    from tmr_cosim.sweep import runner

    def sampled(seconds):  # a task long enough for the profiler to sample it
        import time

        time.sleep(seconds)
        return seconds

    def history(dask_worker):
        import dask

        return (dask.config.get("distributed.worker.profile.enabled"),
                len(dask_worker.profile_history), len(dask_worker.profile_keys_history))

    name = "DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED"
    monkeypatch.delenv(name, raising=False)
    for asked, enabled in ((None, False), ("true", True)):
        if asked:
            monkeypatch.setenv(name, asked)
        client, cluster = runner._client(None, 1)
        try:
            assert client.submit(sampled, 2.5, pure=False).result() == 2.5
            (on, kept, per_task), = client.run(history).values()
        finally:
            client.close()
            runner.close_cluster(cluster)
        assert on is enabled, asked
        assert (kept > 0 and per_task > 0) if enabled else (kept == 0 and per_task == 0), \
            (asked, kept, per_task)


def test_the_local_workers_start_with_sigint_blocked():
    """Issue 30, item 5 (found by tests/probes.py): the workers took a terminal's Ctrl-C (a
    KeyboardInterrupt traceback each, or "Nanny failed to start"): multiprocessing's resource
    tracker, started by the first spawn, unblocked SIGINT in Dask's loop thread, which then
    spawned every worker with it unblocked."""
    from tmr_cosim.sweep import runner

    def blocked():
        with open("/proc/self/status") as f:
            mask = next(int(line.split()[1], 16) for line in f if line.startswith("SigBlk"))
        return bool(mask & (1 << (2 - 1)))  # SIGINT is signal 2

    client, cluster = runner._client(None, 2)
    try:
        assert list(client.run(blocked).values()) == [True, True]
    finally:
        client.close()
        runner.close_cluster(cluster)


@pytest.mark.slow
@pytest.mark.parametrize("after", [1.5, 4.0])
def test_a_terminals_ctrl_c_stops_a_sweep_in_one_line(tmp_path, after):
    """Ctrl-C in a terminal goes to the whole process group, the workers too."""
    import signal
    import time

    import procs

    proc = procs.launched("sweep", "observers", "--workers", "2", "--no-plots", "--out",
                          tmp_path / "sw", start_new_session=True)
    time.sleep(after)  # after the launcher's first line (the interpreter's start before it)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    lines = [ln for ln in err.splitlines() if not ln.startswith("progress: ")]
    assert proc.returncode == 130, err
    assert "Traceback" not in err, err
    # "interrupted" alone where the Ctrl-C came before the command began (a loaded machine)
    assert lines == ["interrupted"] or (len(lines) == 1 and
                                        lines[0].startswith("error: interrupted")), err


def test_a_sigterm_before_a_runs_own_handler_releases_its_folder(tmp_path):
    """Found by rerunning the probes (issue 22, item 7): SIGTERM in the moment between taking
    an output folder and the run's own handler (0.7 s into a sweep) ended the process at once
    (Python's default), leaving the folder's lock.  The CLI unwinds it like Ctrl-C."""
    script = tmp_path / "term.py"
    script.write_text(
        "import os, signal, sys\nfrom tmr_cosim import cli, master\n"
        "observers = master.Execution._observers\n"
        "def made(self, *a, **k):\n"
        "    os.kill(os.getpid(), signal.SIGTERM)  # the folder held, no handler of the run's\n"
        "    return observers(self, *a, **k)\n"
        "master.Execution._observers = made\n"
        "sys.argv = ['tmr-cosim', 'run', 'paper', '--stop-time', '0.01', '--no-plots', "
        "'--out', sys.argv[1]]\ncli.entry_point()\n")
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, str(script), str(out)], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 143 and r.stderr.strip() == "terminated", (r.returncode, r.stderr)
    assert not (out / ".tmr-cosim.lock").exists()


def test_a_local_cluster_that_cannot_start_is_one_line(tmp_path):
    """Found by rerunning the probes (issue 30, item 14's SIGKILLed worker, killed while the
    cluster started): "internal error: RuntimeError: Nanny failed to start."  (A child
    process: the CLI sets the process's backend, words and SIGTERM handler.)"""
    script = tmp_path / "failing.py"
    script.write_text(
        "import sys, distributed\n"
        "def failing(**kwargs):\n    raise RuntimeError('Nanny failed to start.')\n"
        "distributed.LocalCluster = failing\nfrom tmr_cosim import cli\n"
        "sys.argv = ['tmr-cosim', 'sweep', 'observers', '--stop-time', '0.01', '--workers', "
        f"'1', '--no-plots', '--out', {str(tmp_path / 'sw')!r}]\ncli.entry_point()\n")
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                       cwd=ROOT, timeout=120)
    err = r.stderr.strip()
    assert r.returncode == 1, err
    assert err == (
        "error: the local Dask cluster did not start (RuntimeError: Nanny failed to start.): a "
        "worker process ended, or did not start within 60 s; nothing was run: run the command "
        "again"), err
    assert not (tmp_path / "sw" / ".tmr-cosim.lock").exists()


@pytest.mark.slow
def test_a_worker_stopped_while_the_cluster_starts_neither_hangs_nor_stays(tmp_path):
    """Found by rerunning the probes (issue 30, item 5): a worker SIGSTOPped while the local
    cluster started, then Ctrl-C: the start never ended (Dask waits for the worker), and once
    bounded, Dask's AssertionError was an internal error and the command then waited at exit
    for the stopped worker for ever.  The start is bounded (START_TIMEOUT, 5 s here) and the
    worker ended."""
    import signal
    import time

    script = tmp_path / "sweep.py"
    script.write_text(
        "import sys\nfrom tmr_cosim.sweep import runner\nrunner.START_TIMEOUT = 5\n"
        "from tmr_cosim import cli\nsys.argv = ['tmr-cosim', 'sweep', 'observers', "
        f"'--workers', '1', '--no-plots', '--out', {str(tmp_path / 'sw')!r}]\n"
        "cli.entry_point()\n")
    proc = subprocess.Popen([sys.executable, str(script)], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        t0, workers = time.monotonic(), []
        while not workers and time.monotonic() - t0 < 60:
            workers = _children(proc.pid)
            time.sleep(0.05)
        assert workers, "no worker started"
        os.kill(workers[0], signal.SIGSTOP)
        time.sleep(1)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)  # hung for ever before
    finally:
        if proc.poll() is None:
            proc.kill()
        for pid in workers:
            if not _gone(pid):
                os.kill(pid, signal.SIGKILL)
    assert proc.returncode == 130, err
    assert err.strip().splitlines()[-1] == ("error: interrupted while the local cluster "
                                            "started: no run was started"), err
    time.sleep(1)
    assert all(_gone(pid) for pid in workers)
