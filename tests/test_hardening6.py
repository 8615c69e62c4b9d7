"""Hardening, round four (issue 35), the rest: a build that races, a damaged FMU in another
host, signals early, the watchdog's words, sweeps under load, big tables, strings in the CSV."""
from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

import procs

ROOT = Path(__file__).resolve().parents[1]


def cli(*args, timeout=600, env=None, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "tmr_cosim.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd, timeout=timeout, env=env)


# ------------------------------------- item 9: builds started together, one builds, all run
_ENSURE = ("import sys; from pathlib import Path; from tmr_cosim.build import ensure_built; "
           "print('built', ensure_built(['Noise'], dest=Path(sys.argv[1]), quiet=True))")


def test_builds_started_together_build_once_and_all_succeed(tmp_path):
    dest = tmp_path / "fmus"
    procs = [subprocess.Popen([sys.executable, "-c", _ENSURE, str(dest)], cwd=ROOT,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(4)]
    outs = [p.communicate(timeout=600) for p in procs]
    assert [p.returncode for p in procs] == [0] * 4, outs
    said = sorted(out.strip() for out, _ in outs)
    assert said == sorted(["built []"] * 3 + ["built ['Noise']"]), outs  # one built, three reused
    assert sorted(p.name for p in dest.iterdir()) == [".tmr-build.lock", "Noise.fmu"]
    from tmr_cosim.build import stale

    assert not stale("Noise", dest)
    with zipfile.ZipFile(dest / "Noise.fmu") as zf:
        assert zf.testzip() is None


def test_an_fmu_is_written_under_a_name_of_its_own_process(tmp_path, monkeypatch):
    """Two processes writing one FMU never share a temporary file (the race's cause)."""
    from tmr_cosim import build, locking

    seen = []
    real = locking.temporary_name
    monkeypatch.setattr(locking, "temporary_name", lambda p: seen.append(real(p)) or seen[-1])
    build._write(tmp_path / "X.fmu", {"a.txt": b"a"})
    assert seen and str(os.getpid()) in seen[0].name and not seen[0].exists()
    with zipfile.ZipFile(tmp_path / "X.fmu") as zf:
        assert zf.read("a.txt") == b"a"



# ----------------------------- item 7: a damaged FMU fails in one line, in any host, no crash
def _repacked(src: Path, dest: Path, change) -> Path:
    """``src`` copied to ``dest`` with ``change(name, data)`` applied to each entry (None:
    left out)."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            data = change(info.filename, zin.read(info))
            if data is not None:
                zout.writestr(info, data)
    return dest


_FMPY = """
import sys
from fmpy import simulate_fmu
said = []
try:
    simulate_fmu(sys.argv[1], stop_time=0.01, output_interval=1e-3,
                 logger=lambda *a: said.append(a[-1].decode()))
    print("RAN")
except Exception as exc:
    print("FAILED", exc)
print("\\n".join(said))
"""


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("damage", ["cut", "missing"])
def test_fmpy_gets_one_log_line_for_a_damaged_module_not_a_crash(fmu_dir, tmp_path, version,
                                                                  damage):
    """FTESO with its compiled observers module for this Python cut to 3 000 bytes (or left
    out of the archive), its checksum record intact, in fmpy: fmi2Instantiate (fmi3...) fails
    with a log line naming the file (it was SIGBUS, every time)."""
    src = fmu_dir / ("fmi3" if version == 3 else "") / "FTESO.fmu"
    tag = f"cpython-{sys.version_info[0]}{sys.version_info[1]}-"

    def change(name, data):
        if "observers." in name and tag in name:
            return data[:3000] if damage == "cut" else None
        return data

    bad = _repacked(src, tmp_path / "FTESO.fmu", change)
    r = subprocess.run([sys.executable, "-c", _FMPY, str(bad)], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, (r.returncode, r.stderr)  # no signal
    assert "FAILED" in r.stdout and "RAN" not in r.stdout, r.stdout
    word = "is damaged" if damage == "cut" else "is missing"
    assert f"the FMU's file resources/tmr_core/observers.{tag}" in r.stdout and word in r.stdout
    assert "rebuild it (tmr-cosim build)" in r.stdout, r.stdout


def test_the_fmu_checks_its_files_with_the_hashes_its_build_recorded(fmu_dir, tmp_path):
    """A whole FMU runs in fmpy (the runtime's SHA-256 agrees with hashlib's for every code
    file); one changed byte in a .py module of its resources is caught too."""
    src = fmu_dir / "FTESO.fmu"
    r = subprocess.run([sys.executable, "-c", _FMPY, str(src)], capture_output=True,
                       text=True, timeout=300)
    assert "RAN" in r.stdout, r.stdout
    bad = _repacked(src, tmp_path / "FTESO.fmu", lambda name, data: data.replace(
        b"def ", b"def  ", 1) if name == "resources/tmr_core/observers.py" else data)
    r = subprocess.run([sys.executable, "-c", _FMPY, str(bad)], capture_output=True,
                       text=True, timeout=300)
    assert "FAILED" in r.stdout and "resources/tmr_core/observers.py is damaged" in r.stdout


@pytest.mark.parametrize("which", ["ours", "foreign"])
def test_the_master_refuses_a_library_cut_short_without_a_checksum_record(fmu_dir, tmp_path,
                                                                          which):
    """A library cut to 3 000 bytes and no checksum record to catch it: the master read its
    ELF headers and refuses it in one line, naming the file (it was SIGBUS, or 'internal
    error: Exception: Failed to load shared library ... file too short')."""
    import cfmus

    if which == "ours":
        src, lib = fmu_dir / "FTESO.fmu", "binaries/linux64/FTESO.so"
        advice = "rebuild it (tmr-cosim build)"
    else:
        if cfmus.compiler() is None:
            pytest.skip("no C compiler")
        (tmp_path / "c").mkdir()
        src, lib = cfmus.c_observer(tmp_path / "c"), "binaries/linux64/CObserver.so"
        advice = "get the FMU again"
    bad = _repacked(src, tmp_path / "bad.fmu", lambda name, data: None if name.endswith(
        "tmr_checksums.txt") else data[:3000] if name == lib else data)
    for cmd in (["validate", "paper"], ["run", "paper", "--stop-time", "0.01", "--no-plots",
                                        "--out", tmp_path / "o"]):
        r = cli(*cmd, "--swap", f"observer={bad}")
        assert r.returncode == 1, (r.returncode, r.stderr)
        lines = [ln for ln in r.stderr.splitlines() if "error" in ln]
        assert any(f"{lib} is cut short (3000 of the" in ln and advice in ln for ln in lines), \
            r.stderr
        assert "Traceback" not in r.stderr and "internal error" not in r.stderr


def test_an_elf_file_is_whole_only_at_its_full_size(fmu_dir, tmp_path):
    """elf.cut_short against the libraries of a built FMU: whole, they pass; one byte short,
    or cut anywhere past their headers, they do not."""
    from tmr_cosim.fmu.elf import cut_short

    with zipfile.ZipFile(fmu_dir / "FTESO.fmu") as zf:
        libraries = [zf.read(n) for n in zf.namelist() if n.endswith(".so")]
    assert len(libraries) > 4
    for data in libraries:
        assert cut_short(data) is None
        for size in (len(data) - 1, len(data) // 2, 3000, 200):
            assert cut_short(data[:size]) == len(data), size
    assert cut_short(b"not a library at all") is None


# ---------------------------- item 15: strings with commas, quotes and line breaks round-trip
NASTY = [' a,b "q" ', "line1\nline2", 'x\r\ny, "', "tab\there", ""]


@pytest.mark.parametrize("version", [2, 3])
def test_a_string_port_round_trips_through_results_csv(tmp_path, version):
    """TypedChain's label = s_in + ":" + count: a String input of commas, quotes, line breaks,
    a carriage return and outer blanks comes back from results.csv unchanged, read by the
    project's reader and by the csv module (the run ended in an internal error reading its
    own results.csv: a row spanning lines was taken for a torn one)."""
    import csv

    import cfmus
    from tmr_cosim.results import read_results

    if cfmus.compiler() is None:
        pytest.skip("no C compiler")
    fmu = cfmus.typed_chain(tmp_path / "f", version)
    for k, text in enumerate(NASTY):
        sc = tmp_path / f"chain{k}.toml"
        sc.write_text(f'name = "chain"\nconnections = []\n[experiment]\nstop = 0.3\nstep = 0.1\n'
                      f'[blocks.c]\nfmu = "{fmu}"\n')
        out = tmp_path / f"o{k}"
        r = cli("run", sc, "--set", f"c.s_in={text}", "--no-plots", "--out", out)
        assert r.returncode == 0 and "internal error" not in r.stderr, r.stderr
        got = read_results(out / "results.csv")
        assert len(got) == 4 and list(got["time"]) == pytest.approx([0, 0.1, 0.2, 0.3])
        assert list(got["c.label"]) == [f"{text}:{n}" for n in range(4)], got["c.label"]
        with open(out / "results.csv", newline="") as f:
            rows = list(csv.reader(f))
        col = rows[0].index("c.label")
        assert [row[col] for row in rows[1:]] == [f"{text}:{n}" for n in range(4)]


def test_a_row_torn_inside_a_quoted_string_is_skipped_with_a_warning(tmp_path):
    from tmr_cosim.results import read_results

    path = tmp_path / "results.csv"
    path.write_text('"time","c.s"\n0.0,"a\nb"\n0.1,"a\nb')  # the last row cut inside the string
    with pytest.warns(UserWarning, match="the last line is incomplete"):
        got = read_results(path)
    assert list(got["c.s"]) == ["a\nb"]


# ------------------------------------------------ item 13: a big table is read into arrays
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_CELLS = st.one_of(
    st.integers(-2**40, 2**40).map(str),
    st.integers(-999, 999).map(lambda n: f" {n:+d} "),
    st.floats(allow_nan=False, allow_infinity=False, width=64).map(repr),
    st.floats(-1e6, 1e6).map(lambda x: f"{x:.3e}"),
    st.sampled_from(["inf", "-inf", "nan", "1e400", "0.5"]))


@st.composite
def _numeric_tables(draw):
    width = draw(st.integers(1, 4))
    kinds = [draw(st.sampled_from(["int", "any"])) for _ in range(width)]
    rows = draw(st.integers(1, 30))
    lines, t = ["time," + ",".join(f"c{j}" for j in range(width))], 0.0
    for _ in range(rows):
        t += draw(st.sampled_from([0.0, 0.25, 1e-3]))
        cells = [draw(st.integers(-50, 50).map(str) if k == "int" else _CELLS) for k in kinds]
        lines.append(",".join([repr(t)] + cells))
    ending = draw(st.sampled_from(["\n", "\r\n"]))
    return ending.join(lines) + draw(st.sampled_from(["", ending]))


@settings(max_examples=150, deadline=None)
@given(_numeric_tables())
def test_a_table_of_numbers_reads_as_the_csv_module_reads_it(tmp_path_factory, text):
    """numpy's path (typed arrays) against the csv module's (every cell as text, parsed by
    Python's float and the kinds by _kind): the same times, kinds and doubles."""
    from tmr_cosim import table

    path = tmp_path_factory.mktemp("t") / "t.csv"
    path.write_bytes(text.encode())
    data = table.read_table(path).table
    header, times, cells = table._read_cells(path)
    assert data.numbers, "a table of numbers takes numpy's path"
    assert data.times.tolist() == [float(t) for t in times]
    for name, column in cells.items():
        assert data.kinds[name] == table._kind(column), (name, column)
        expect = [float(c) for c in column]
        got = data.numbers[name].tolist()
        assert [repr(x) for x in got] == [repr(x) for x in expect], name


@pytest.mark.parametrize("text, path_taken", [
    ('time,s\n0,"a,b"\n', "csv"),          # quotes
    ("time,b\n0,true\n1,false\n", "csv"),  # Booleans
    ("time,u\n0,1\n   \n1,2\n", "csv"),    # a blank-only line (skipped by the csv path)
    ("time,u\n0,1_0\n", "csv"),            # Python's float reads 1_0, numpy does not
    ("time,u\n0,9007199254740993\n", "csv"),  # an integer a double does not hold
    ("time,u\n0,1\n\n1,2\n", "numbers"),
])
def test_a_table_numpy_does_not_take_is_read_by_the_csv_module(tmp_path, text, path_taken):
    from tmr_cosim import table

    (tmp_path / "t.csv").write_text(text)
    data = table.read_table(tmp_path / "t.csv").table
    assert ("numbers" if data.numbers else "csv") == path_taken
    _, times, cells = table._read_cells(tmp_path / "t.csv")
    assert data.times.tolist() == [float(t) for t in times]
    assert {n: data.cells(n) for n in cells} == cells


def test_a_numeric_column_into_a_string_input_gives_its_cells_as_written(tmp_path):
    """A table read as numbers keeps no text; an input that needs the text (a String) gets
    the cells as written (1.50, not 1.5), and a bad cell is named by its row as before."""
    import cfmus
    from tmr_cosim.results import read_results

    if cfmus.compiler() is None:
        pytest.skip("no C compiler")
    fmu = cfmus.typed_chain(tmp_path / "f", 3)
    (tmp_path / "t.csv").write_text("time,s,n\n0,1.50,7\n0.2,2e0,8\n")
    sc = tmp_path / "t.toml"
    sc.write_text('name = "t"\nconnections = ["log.s -> c.s_in", "log.n -> c.n_in"]\n'
                  '[experiment]\nstop = 0.3\nstep = 0.1\n[blocks.log]\ntable = "t.csv"\n'
                  f'[blocks.c]\nfmu = "{fmu}"\n')
    r = cli("run", sc, "--no-plots", "--out", tmp_path / "o")
    assert r.returncode == 0, r.stderr
    got = read_results(tmp_path / "o" / "results.csv")
    assert [label.split(":")[0] for label in got["c.label"]] == ["1.50", "1.50", "2e0", "2e0"]
    (tmp_path / "t.csv").write_text("time,s,n\n0,1.50,7\n0.2,2e0,3000000000\n")
    r = cli("validate", sc)
    assert r.returncode == 1 and "column n of t.csv, row 3: 3000000000 is out of the range" \
        in r.stderr, r.stderr


# ------------------------------------------ item 10: a signal from the entry point's first line
_REPLACED = """
import builtins, os, signal, sys
import tmr_cosim_launch
real = builtins.__import__
def replacing(name, *args, **kwargs):  # a C extension's import that replaces the exception
    if name == "tmr_cosim.cli":
        try:
            os.kill(os.getpid(), getattr(signal, sys.argv[1]))
            while True:
                pass
        except BaseException:
            raise ImportError("could not import module datetime") from None
    return real(name, *args, **kwargs)
builtins.__import__ = replacing
tmr_cosim_launch.main()
"""


@pytest.mark.parametrize("signame,word,code", [("SIGTERM", "terminated", 143),
                                               ("SIGINT", "interrupted", 130)])
def test_a_signal_that_an_import_turns_into_another_error_is_still_the_signal(signame, word,
                                                                            code):
    """numpy's C import turned a SIGTERM at 0.1 s into an ImportError (PyCapsule_Import could
    not import module "datetime"): a traceback and status 1 on the clean clone (the test
    below, once). Whatever the import raises once a signal came, the launcher says the
    signal's word and exits with its status."""
    r = subprocess.run([sys.executable, "-c", _REPLACED, signame], capture_output=True,
                       text=True, timeout=120)
    assert (r.returncode, r.stderr.strip()) == (code, word), r.stderr


@pytest.mark.slow
@pytest.mark.parametrize("command", ["run", "sweep", "validate"])
@pytest.mark.parametrize("signame", ["SIGINT", "SIGTERM"])
def test_a_signal_while_the_command_still_imports_is_one_word_and_its_status(
        command, signame, tmp_path):
    """The console script's first line (tmr_cosim_launch) takes SIGTERM; from the moment it
    has (its handler shows in /proc/PID/status, a state, not a time), a signal at any delay
    gives "interrupted" and 130 or "terminated" and 143, never a traceback or a bare -15 (a
    KeyboardInterrupt traceback from `from tmr_core import COMPILED` before)."""
    import signal
    import time

    script = Path(sys.executable).with_name("tmr-cosim")
    if not script.is_file():
        pytest.skip("the console script is not installed beside this Python")
    sig = getattr(signal, signame)
    args = {"run": ["run", "paper", "--stop-time", "60", "--no-plots"],  # not done by then
            "sweep": ["sweep", "observers", "--stop-time", "1", "--workers", "2", "--no-plots"],
            "validate": ["validate", "paper"]}[command]
    word, code = ("terminated", 143) if signame == "SIGTERM" else ("interrupted", 130)
    for k, delay in enumerate((0.0, 0.02, 0.05, 0.1, 0.2, 0.4)):
        out = ["--out", str(tmp_path / f"o{k}")] if command != "validate" else []
        proc = subprocess.Popen([str(script), *args, *out], cwd=ROOT, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True,
                                preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        while not procs.caught(proc.pid) & (1 << (signal.SIGTERM - 1)) and proc.poll() is None:
            time.sleep(0.001)
        time.sleep(delay)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=300)
        if proc.returncode == 0 and command == "validate":
            continue  # done before the signal came
        assert proc.returncode == code, (delay, proc.returncode, err)
        assert "Traceback" not in err and err.strip().splitlines()[-1].endswith(word), \
            (delay, err)


# ------------------------------------ item 11: the watchdog's words, a run that did not finish
@pytest.fixture(scope="module")
def starting_observers(tmp_path_factory):
    """CObserver whose fmi2EnterInitializationMode never returns, and one whose
    fmi2Instantiate takes 1 s (and says when it began, in $COBSERVER_STARTING)."""
    import cfmus

    if cfmus.compiler() is None:
        pytest.skip("no C compiler")
    return {d: cfmus.c_observer(tmp_path_factory.mktemp(d.split("=")[0]), defines=(d,))
            for d in ("SLEEP_IN_INIT", "SLOW_START=1")}


@pytest.mark.slow
def test_the_watchdog_names_the_call_a_run_is_stuck_in_while_it_starts(starting_observers,
                                                                       tmp_path):
    """An FMU whose initialization never returns, ended by SIGINT: run.json's "stuck" names
    the block and the call, and the message says the run was starting (it said "{}" or "in
    the step from t = 0 s")."""
    import json
    import signal

    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "tmr_cosim.cli", "run", "paper", "--swap",
                             f"observer={starting_observers['SLEEP_IN_INIT']}", "--stop-time",
                             "0.01", "--no-plots", "--out", str(out)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, COBSERVER_STARTING=str(tmp_path / "in")))
    procs.wait_for(tmp_path / "in", proc)  # in fmi2EnterInitializationMode, for ever
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    record = json.loads((out / "run.json").read_text())
    assert record["status"] == "interrupted"
    assert record["stuck"] == {"block": "observer", "call": "fmi2EnterInitializationMode",
                               "t": 0.0, "phase": "starting"}, record["stuck"]
    assert "interrupted by SIGINT: observer did not return from fmi2EnterInitializationMode " \
        "while the run started, before the first step (not within 2 s of the signal)" in err


@pytest.mark.slow
def test_a_signal_while_the_run_starts_ends_it_there_not_at_the_first_step(starting_observers,
                                                                          tmp_path):
    """SIGINT while an FMU is being instantiated (slowly, 1 s): the run ends after that call,
    before the others start and before the t = 0 row, in its own words ("while the run
    started"), not by the watchdog's hand."""
    import json
    import signal

    out, marker = tmp_path / "run", tmp_path / "starting"
    proc = subprocess.Popen([sys.executable, "-m", "tmr_cosim.cli", "run", "paper", "--swap",
                             f"observer={starting_observers['SLOW_START=1']}", "--stop-time",
                             "0.01", "--no-plots", "--out", str(out)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, COBSERVER_STARTING=str(marker)))
    procs.wait_for(marker, proc)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "interrupted by SIGINT while the run started, before the first step" in err, err
    record = json.loads((out / "run.json").read_text())
    assert record["status"] == "interrupted" and "stuck" not in record, record
    assert (out / "results.csv").read_text().count("\n") <= 1  # the header at most


def test_a_run_that_died_running_is_said_so_by_the_commands_that_read_it(tmp_path):
    """run.json left "running" by a process that is gone (a full disk at the end): plot says
    what it is, and so does a run into the folder."""
    import json

    from tmr_cosim.outdir import unfinished

    run = tmr_cosim_run(tmp_path / "r")
    record = json.loads((run / "run.json").read_text())
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (run / "run.json").write_text(json.dumps(dict(record, status="running", pid=dead.pid)))
    said = unfinished(run)
    assert said and "did not finish" in said and f"process {dead.pid} is gone" in said
    r = cli("plot", run)
    assert r.returncode == 0 and f"note: the run in {run} did not finish" in r.stderr, r.stderr
    r = cli("run", "paper", "--stop-time", "0.01", "--no-plots", "--out", run)
    assert r.returncode == 1 and f"process {dead.pid} is gone" in r.stderr, r.stderr
    (run / "run.json").write_text(json.dumps(dict(record, status="running", pid=os.getpid())))
    assert "is still running" in unfinished(run)
    (run / "run.json").write_text(json.dumps(record))
    assert unfinished(run) is None


def tmr_cosim_run(out: Path) -> Path:
    r = cli("run", "paper", "--stop-time", "0.05", "--no-plots", "--out", out)
    assert r.returncode == 0, r.stderr
    return out


# ------------------------------------------------ item 12: a sweep's slow teardown loses nothing
@pytest.mark.slow
def test_a_cluster_that_closes_slowly_ends_the_sweep_with_its_rows(tmp_path, monkeypatch):
    """On a busy machine Dask's close of the local cluster timed out after 10 s, after every
    run had its row: `internal error: TimeoutError: timed out after 10 s.`, exit 2.  The
    close's timeout is Dask's business: the sweep ends with its rows, and the workers are
    ended all the same."""
    import multiprocessing

    import distributed

    import tmr_cosim

    sweep = tmp_path / "one.toml"
    sweep.write_text(f'name = "one"\nscenario = "{ROOT / "scenarios" / "paper.toml"}"\n'
                     'metrics = ["iae_znn_v"]\n[experiment]\nstop = 0.01\n[grid]\n'
                     '"noise.kind" = [0, 1]\n')
    real = distributed.LocalCluster.close
    closed = []

    def slow_close(self, *args, **kwargs):
        closed.append(real(self, *args, **kwargs))
        raise TimeoutError("timed out after 10 s.")

    monkeypatch.setattr(distributed.LocalCluster, "close", slow_close)
    result = tmr_cosim.run_sweep(sweep, out=tmp_path / "out", workers=1)
    assert closed and len(result) == 2 and all(r["status"] == "done" for r in result)
    assert not [p for p in multiprocessing.active_children()
                if p.name.startswith("Dask Worker process")]
