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
@pytest.mark.slow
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
@pytest.mark.slow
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
@pytest.mark.slow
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


@pytest.mark.slow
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
@pytest.mark.slow
@pytest.mark.parametrize("n", ["0", "-1"])
def test_a_number_of_workers_below_one_is_one_line(tmp_path, n):
    r = cli("sweep", ROOT / "sweeps" / "observers.toml", "--workers", n, "--out",
            tmp_path / "o", "--no-plots", timeout=120)
    _one_line_error(r, f"error: 1 problem in the command line:\n  command line: --workers {n}: "
                       "error: the number of worker processes must be 1 or more")


# ------------------------------------------------------------------ 5. damaged FMUs, deaths
@pytest.mark.slow
def test_a_damaged_fmu_is_refused_by_validate_info_and_run(tmp_path, fmu_dir):
    import zipfile

    damaged = tmp_path / "FTESO.fmu"
    with zipfile.ZipFile(fmu_dir / "FTESO.fmu") as zin, zipfile.ZipFile(damaged, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item)
            if item.filename == "binaries/linux64/FTESO.so":
                data = data[:10000]  # the zip is whole, the library truncated
            zout.writestr(item, data)
    want = (f"{damaged} is damaged: binaries/linux64/FTESO.so does not match the checksum its "
            "build recorded; rebuild it (tmr-cosim build)")
    for args in (("validate", PAPER, "--swap", f"observer={damaged}"), ("info", damaged),
                 ("run", PAPER, "--stop-time", "0.01", "--swap", f"observer={damaged}",
                  "--out", tmp_path / "o")):
        r = cli(*args)
        _one_line_error(r, want)
        assert "warning" not in r.stderr  # no follow-on warnings after the error
    assert not (tmp_path / "o" / "run.json").exists()


def test_a_run_whose_process_died_is_recognized_by_the_next_command(tmp_path):
    import json
    import signal
    import time

    out = tmp_path / "died"
    p = subprocess.Popen([sys.executable, "-m", "tmr_cosim.cli", "run", str(PAPER),
                          "--stop-time", "30", "--out", str(out), "--no-plots", "--quiet"],
                         cwd=ROOT)
    for _ in range(600):
        if (out / "run.json").is_file() and json.loads((out / "run.json").read_text())[
                "status"] == "running":
            break
        time.sleep(0.05)
    meta = json.loads((out / "run.json").read_text())
    assert meta["pid"] == p.pid and meta["status"] == "running"
    p.send_signal(signal.SIGKILL)
    p.wait()
    r = cli("run", PAPER, "--stop-time", "0.01", "--out", out)
    _one_line_error(r, f"status 'running, but its process {p.pid} is gone: it died (killed, or "
                       "crashed) after the last rows in results.csv'")


# ------------------------------------------------------------------ 6. the review's defects
def test_an_export_keeps_two_different_fmus_of_one_file_name_and_no_empty_connections(
        tmp_path, fmu_dir, fmu_cache):
    import shutil
    import zipfile

    from lxml import etree
    import fmpy.ssp

    from tmr_cosim.load import read
    from tmr_cosim.scenario import check, parse
    from tmr_cosim.ssp import export_ssp

    for name, block in (("a", "Noise"), ("b", "Disturbance")):
        (tmp_path / name).mkdir()
        shutil.copyfile(fmu_dir / f"{block}.fmu", tmp_path / name / "src.fmu")
    sc = parse(f'[blocks.n]\nfmu = "{tmp_path}/a/src.fmu"\n[blocks.d]\n'
               f'fmu = "{tmp_path}/b/src.fmu"\n[experiment]\nstop = 0.01\n',
               str(tmp_path / "two.toml"))
    ssp = export_ssp(check(sc, fmu_cache, fmu_dir), tmp_path / "two.ssp")
    with zipfile.ZipFile(ssp) as zf:
        assert sorted(n for n in zf.namelist() if n.endswith(".fmu")) == [
            "resources/d/src.fmu", "resources/n/src.fmu"]
        doc = etree.fromstring(zf.read("SystemStructure.ssd"))
    xsd = Path(fmpy.ssp.__file__).parent / "schema" / "SystemStructureDescription.xsd"
    schema = etree.XMLSchema(etree.parse(str(xsd)))
    assert schema.validate(doc), schema.error_log  # no empty <ssd:Connections/>
    back = read(ssp)
    assert {b.name: read_model(b.fmu) for b in back.blocks} == {"n": "Noise",
                                                               "d": "Disturbance"}
    r = cli("export-ssp", PAPER, ssp)
    _one_line_error(r, f"{ssp} exists; choose another name, or add --force to replace it")
    r = cli("export-ssp", PAPER, tmp_path / "paper.toml.bad")
    _one_line_error(r, "an SSP package's name ends in .ssp")


def read_model(path):
    from fmpy import read_model_description

    return read_model_description(path).modelName


# ------------------------------------------------------------------ 7. input files
@pytest.mark.parametrize("content,needle", [
    (b"\xff\xfe" + "name = 'x'".encode("utf-16-le"), "is UTF-16 text; scenario and sweep "
                                                     "files are UTF-8: save it as UTF-8"),
    (b"a = " + b"[" * 100000 + b"]" * 100000, "tables or arrays nested too deeply"),
    (b"[experiment]\nstop = " + b"9" * 5000, "an integer of more digits than can be read "
                                            "at line 2 (stop)"),
    (b"\xff\xfe\x00\x00" + "name = 'x'".encode("utf-32-le"), "is UTF-32 text; scenario"),
    ("name = 'x'".encode("utf-16-be"), "is UTF-16 text without a byte-order mark; scenario"),
    ("name = 'x'".encode("utf-16-le"), "is UTF-16 text without a byte-order mark; scenario"),
    ("name = 'x'".encode("utf-32-be"), "is UTF-32 text without a byte-order mark; scenario"),
    (b"name = 'caf\xe9'", "not UTF-8 text (byte 11 is 0xe9)"),
])
@pytest.mark.slow
def test_odd_scenario_files_are_one_line_errors(tmp_path, content, needle):
    f = tmp_path / "s.toml"
    f.write_bytes(content)
    _one_line_error(cli("validate", f, timeout=60), needle)


def test_a_utf8_byte_order_mark_is_accepted(tmp_path):
    f = tmp_path / "bom.toml"
    f.write_bytes(b"\xef\xbb\xbf" + PAPER.read_bytes())
    r = cli("validate", f, timeout=120)
    assert r.returncode == 0, r.stderr


@pytest.mark.parametrize("target", ["/dev/zero", "fifo"])
def test_a_device_or_a_fifo_is_not_read(tmp_path, target):
    if target == "fifo":
        target = tmp_path / "fifo.toml"
        os.mkfifo(target)
    _one_line_error(cli("validate", target, timeout=30),
                    "not a regular file (a folder, a FIFO or a device)")


def test_a_dangling_link_as_out_and_a_flood_of_problems_are_one_clear_error(tmp_path):
    link = tmp_path / "out"
    link.symlink_to(tmp_path / "nowhere")
    _one_line_error(cli("run", PAPER, "--stop-time", "0.01", "--out", link),
                    f"the output folder {link} is a symbolic link to {tmp_path / 'nowhere'}, "
                    "which does not exist")
    f = tmp_path / "many.toml"
    f.write_text("".join(f"k{i} = 1\n" for i in range(5000)) + '[blocks.a]\nfmu = "Noise"\n')
    r = cli("validate", f, timeout=120)
    _one_line_error(r, "error: 5000 problems in the scenario:")
    assert r.stderr.endswith("  ... and 4975 more\n")  # 5000 unknown keys, 25 listed
    assert len(r.stderr.splitlines()) == 27  # the head line, 25 problems, the rest counted


@pytest.mark.slow
@pytest.mark.parametrize("sig,code,word", [("SIGINT", 130, "interrupted"),
                                           ("SIGTERM", 143, "terminated")])
@pytest.mark.slow
def test_a_signal_stops_a_sweep_in_one_line_and_the_same_command_resumes(tmp_path, sig, code,
                                                                         word):
    import signal
    import time

    f = tmp_path / "s.toml"
    f.write_text(f'scenario = "{PAPER}"\nmetrics = ["iae_znn_v"]\n[experiment]\nstop = 1.0\n'
                 '[grid]\n"controller.gamma" = [50.0, 75.0, 100.0, 125.0, 150.0, 175.0, '
                 '200.0, 225.0]\n')
    out = tmp_path / "out"
    args = [sys.executable, "-m", "tmr_cosim.cli", "sweep", str(f), "--workers", "2", "--out",
            str(out), "--no-plots"]
    p = subprocess.Popen(args, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    for _ in range(1200):  # until a run is done
        if (out / "sweep.csv").is_file() and len((out / "sweep.csv").read_text()
                                                 .splitlines()) >= 2:
            break
        time.sleep(0.05)
    p.send_signal(getattr(signal, sig))
    _, err = p.communicate(timeout=120)
    assert p.returncode == code, err
    lines = [ln for ln in err.splitlines() if not ln.startswith("progress:")]
    assert len(lines) == 1, err
    assert lines[0].startswith(f"error: {word}: ") and lines[0].endswith(
        "runs are in " + str(out / "sweep.csv") + "; the same command resumes the others")
    assert not (out / ".tmr-cosim.lock").exists()
    r = subprocess.run(args + ["--quiet"], cwd=ROOT, capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr
    assert len((out / "sweep.csv").read_text().splitlines()) == 9  # header and 8 runs
