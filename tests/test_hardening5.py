"""Hardening, round four (issue 35): no silently wrong coupling, no lost data."""
from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def cli(*args, timeout=600, env=None, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "tmr_cosim.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd, timeout=timeout, env=env)


def _one_line_error(r, needle):
    assert r.returncode != 0, (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr and "internal error" not in r.stderr, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("error")]
    assert len(lines) == 1 and needle in lines[0], r.stderr


# ------------------------------------------------------- item 1: FMI 3.0 interpolates alike
#: runs that together hold every built-in block (the test checks that they do)
_RUNS = (("paper", {}), ("paper", {"observer": "LESO"}), ("paper", {"observer": "FESO"}),
         ("paper", {"observer": "HOSMO"}), ("paper_noisy", {}), ("paper_motors", {}))


def test_every_built_in_block_runs_under_fmi3_as_under_fmi2_interpolated(fmu_dir):
    """Each built-in block, its inputs interpolated, gives under FMI 3.0 (intermediate
    updates at its RK4 stages) what it gives under FMI 2.0 (input derivatives), to round-off:
    the two lines are the same, only the inputs' end-of-step values are rounded differently.
    HOSMO's FMI 3.0 FMU held its inputs (rho3_hat 0.011 against 0.00275 at 0.1 ms)."""
    import tmr_cosim
    from tmr_cosim.locations import block_names

    covered = set()
    for scenario, swap in _RUNS:
        runs = {v: tmr_cosim.simulate(scenario, swap=swap, stop_time=0.02, output_interval=1e-4,
                                      fmi_version=v, fmu_dir=fmu_dir) for v in (2, 3)}
        for v, run in runs.items():
            models = {f["model"] for f in run.record["provenance"]["fmus"].values()}
            covered |= models
            coupling = run.record["coupling"]
            assert coupling["observer"]["x"] == "interpolated", (v, coupling)
            assert coupling["robot"]["tau_l"] in ("interpolated", "extrapolated"), coupling
        a, b = runs[2].data, runs[3].data
        assert a.dtype.names == b.dtype.names and len(a) == len(b) == 201
        for name in a.dtype.names:
            scale = max(1.0, float(np.max(np.abs(a[name]))))
            diff = float(np.max(np.abs(a[name] - b[name])))
            assert diff <= 1e-12 * scale, (scenario, swap, name, diff, scale)
    assert covered == set(block_names()), sorted(set(block_names()) - covered)


def test_run_json_records_how_each_input_moved(fmu_dir, tmp_path):
    import json

    r = cli("run", "paper", "--stop-time", "0.001", "--no-plots", "--out", tmp_path / "o",
            "--input-interpolation", "none")
    assert r.returncode == 0, r.stderr
    coupling = json.loads((tmp_path / "o" / "run.json").read_text())["coupling"]
    assert coupling["observer"] == {"x": "held-next", "y": "held-next", "theta": "held-next",
                                    "tau_l": "held", "tau_r": "held"}


def test_a_block_that_interpolates_must_ask_for_every_input_under_fmi3(tmp_path):
    """The build refuses an FMI 3.0 FMU that would hold an input its FMI 2.0 twin interpolates
    (what HOSMO's did: INTERPOLATES without ASKED_INPUTS)."""
    src = (ROOT / "blocks" / "HOSMO.py").read_text()
    script = tmp_path / "HalfAsked.py"
    script.write_text(src.replace("class HOSMO(", "class HalfAsked(")
                      .replace("ASKED_INPUTS = _INPUTS", "ASKED_INPUTS = ('x', 'y')"))
    code = ("import sys; from pathlib import Path; from tmr_cosim import build; "
            "plan, lib = build.prepare_runtime(); "
            "build.build_script(Path(sys.argv[1]), Path(sys.argv[2]), plan, lib, "
            "'HalfAsked', versions=('2', '3'))")
    r = subprocess.run([sys.executable, "-c", code, str(script), str(tmp_path)],
                       capture_output=True, text=True)
    assert r.returncode != 0
    assert "would hold theta, tau_l, tau_r under FMI 3.0" in r.stderr, r.stderr
    assert not (tmp_path / "fmi3" / "HalfAsked.fmu").exists()


def _without_intermediate(fmu: Path, dest: Path, names) -> Path:
    """``fmu`` (FMI 3.0, ours) with ``names`` no longer intermediateUpdate, its checksums
    written again (as a build from before the check would have made it)."""
    from tmr_cosim.build import _write

    with zipfile.ZipFile(fmu) as zf:
        entries = {i.filename: zf.read(i) for i in zf.infolist()
                   if i.filename != "resources/tmr_checksums.txt"}
    xml = entries["modelDescription.xml"].decode()
    for name in names:
        head = f'name="{name}"'
        i = xml.index(head)
        j = xml.index(">", i)
        xml = xml[:i] + xml[i:j].replace(' intermediateUpdate="true"', "") + xml[j:]
    entries["modelDescription.xml"] = xml.encode()
    return _write(dest / fmu.name, entries)


def test_an_fmi3_fmu_that_would_hold_what_it_interpolates_is_refused(fmu_dir, tmp_path):
    stale = _without_intermediate(fmu_dir / "fmi3" / "HOSMO.fmu", tmp_path, ["x", "y", "theta"])
    r = cli("validate", "paper", "--fmi-version", "3", "--swap", f"observer={stale}")
    assert r.returncode == 1 and "Traceback" not in r.stderr, r.stderr
    assert "observer: error: HOSMO follows x, y, theta on lines under FMI 2.0" in r.stderr
    assert "they would be held" in r.stderr and "rebuild it" in r.stderr, r.stderr
    r = cli("validate", "paper", "--fmi-version", "3", "--swap", f"observer={stale}",
            "--input-interpolation", "none")
    assert r.returncode == 0, r.stderr


def test_a_block_that_only_ramps_interpolates_under_fmi3_too(tmp_path):
    """A block whose advance() reads slopes() and never asks for stage inputs (as a new
    block may) follows under FMI 3.0 the line to the inputs the host gives for the step's end:
    to round-off what it does under FMI 2.0's input derivatives (held before: no ramps)."""
    import tmr_cosim

    src = (ROOT / "blocks" / "HOSMO.py").read_text()
    script = tmp_path / "RampOnly.py"
    script.write_text(src.replace("class HOSMO(", "class RampOnly(")
                      .replace("asked = self.stage_inputs(_INPUTS, t, h, self._substeps[1])",
                               "asked = None"))
    code = ("import sys; from pathlib import Path; from tmr_cosim import build; "
            "plan, lib = build.prepare_runtime(); "
            "build.build_script(Path(sys.argv[1]), Path(sys.argv[2]), plan, lib, "
            "'RampOnly', versions=('2', '3'))")
    subprocess.run([sys.executable, "-c", code, str(script), str(tmp_path)], check=True,
                   capture_output=True)
    runs = {v: tmr_cosim.simulate("paper", swap={"observer": str(path)}, stop_time=0.01,
                                  output_interval=1e-4, fmi_version=v).data
            for v, path in ((2, tmp_path / "RampOnly.fmu"),
                            (3, tmp_path / "fmi3" / "RampOnly.fmu"))}
    held = tmr_cosim.simulate("paper", swap={"observer": str(tmp_path / "RampOnly.fmu")},
                              stop_time=0.01, output_interval=1e-4,
                              input_interpolation="none").data
    for name in runs[2].dtype.names:
        scale = max(1.0, float(np.max(np.abs(runs[2][name]))))
        assert float(np.max(np.abs(runs[2][name] - runs[3][name]))) <= 1e-12 * scale, name
    assert float(np.max(np.abs(runs[3]["observer.rho3_hat"] - held["observer.rho3_hat"]))) > 1e-6


# ----------------------------------------------- item 2: the FMU's own standard is checked
def _fmu_copy(fmu_dir, dest):
    import shutil

    shutil.copytree(fmu_dir, dest, ignore=shutil.ignore_patterns(".built"))
    return dest


def _strip_build_record(fmu: Path, dest: Path) -> Path:
    """``fmu`` as another tool's: without this project's build record and checksums."""
    with zipfile.ZipFile(fmu) as zf, zipfile.ZipFile(dest, "w") as out:
        for info in zf.infolist():
            if info.filename not in ("resources/tmr_source_hash.txt",
                                     "resources/tmr_checksums.txt"):
                out.writestr(info, zf.read(info))
    return dest


def test_an_fmi2_fmu_in_the_fmi3_folder_is_rebuilt_or_refused(fmu_dir, tmp_path):
    """An FMI 2.0 FTESO.fmu in fmus/fmi3/ ran as the FMI 3.0 block (run.json: tmr-fmi2).
    Ours is rebuilt; with build=False, or another tool's, refused in one line."""
    import json
    import shutil

    import tmr_cosim
    from tmr_cosim.scenario import ScenarioError

    fmus = _fmu_copy(fmu_dir, tmp_path / "fmus")
    shutil.copy(fmus / "FTESO.fmu", fmus / "fmi3" / "FTESO.fmu")
    with pytest.raises(ScenarioError, match=r"arguments: fmi_version=3 \(observer\): "
                       r"error: fmi_version = 3, but .*FTESO.fmu is an FMI 2.0 FMU; rebuild it"):
        tmr_cosim.validate("paper", fmi_version=3, fmu_dir=fmus, build=False)
    env = dict(os.environ, TMR_FMU_DIR=str(fmus))
    r = cli("run", "paper", "--fmi-version", "3", "--stop-time", "0.001", "--no-plots",
            "--out", tmp_path / "o", env=env)
    assert r.returncode == 0, r.stderr
    record = json.loads((tmp_path / "o" / "run.json").read_text())
    assert record["provenance"]["fmus"]["observer"]["runtime"].startswith("tmr-fmi3"), record
    foreign = _strip_build_record(fmus / "FTESO.fmu", tmp_path / "FTESO.fmu")
    shutil.copy(foreign, fmus / "fmi3" / "FTESO.fmu")
    r = cli("run", "paper", "--fmi-version", "3", "--stop-time", "0.001", "--no-plots",
            "--out", tmp_path / "o2", env=env)
    _one_line_error(r, "is not an FMU this project built")
    assert foreign.read_bytes() == (fmus / "fmi3" / "FTESO.fmu").read_bytes()  # not replaced
    assert not (tmp_path / "o2" / "results.csv").exists()


def test_the_api_blames_its_own_argument_for_a_bad_fmi_version():
    """Item 16: a Python caller was told 'command line: --fmi-version 4'."""
    import tmr_cosim
    from tmr_cosim.scenario import ScenarioError

    with pytest.raises(ScenarioError, match=r"arguments: fmi_version=4: error: must be 2 or 3") as e:
        tmr_cosim.simulate("paper", fmi_version=4, stop_time=0.001)
    assert "command line" not in str(e.value)
    r = cli("validate", "paper", "--fmi-version", "4")
    assert r.returncode != 0 and "--fmi-version" in r.stderr, r.stderr


# ------------------------------------------- item 3: every floating type is checked finite
def _chain_scenario(tmp_path, fmu, stop=0.5, extra=""):
    path = tmp_path / "chain.toml"
    path.write_text(f'name = "chain"\nconnections = []\n[experiment]\nstop = {stop}\n'
                    f'step = 0.1\n[blocks.c]\nfmu = "{fmu}"\n{extra}')
    return path


def test_a_non_finite_float32_output_stops_the_run_as_a_float64_one(tmp_path):
    """TypedChain's Float32 output f32 = (float) y overflows to inf for u = 1e300 (y itself,
    Float64, is finite): the run stops at t = 0 naming c.f32 (it ran to the end, inf in
    every row), as an inf in a Float64 output does."""
    import cfmus

    if cfmus.compiler() is None:
        pytest.skip("no C compiler")
    fmu = cfmus.typed_chain(tmp_path / "f", 3)
    sc = _chain_scenario(tmp_path, fmu)
    r = cli("run", sc, "--set", "c.u=1e300", "--no-plots", "--out", tmp_path / "o")
    _one_line_error(r, "run stopped at t = 0 s: c.f32 = inf")
    r = cli("run", sc, "--set", "c.u=1e300", "--set", "c.gain=1", "--no-plots", "--out",
            tmp_path / "o2")
    _one_line_error(r, "c.f32 = inf")
    r = cli("run", sc, "--set", "c.u=inf", "--no-plots", "--out", tmp_path / "o3")
    _one_line_error(r, "c.y = inf")


@pytest.mark.parametrize("value", ["nan", "-nan"])
def test_a_nan_for_any_floating_variable_is_refused_before_the_run(tmp_path, value):
    """A NaN given to a Float64 or Float32 input or parameter is refused by the check, named
    (a NaN into a Float32 input ran to the end, NaN in every row)."""
    import cfmus

    if cfmus.compiler() is None:
        pytest.skip("no C compiler")
    fmu = cfmus.typed_chain(tmp_path / "f", 3)
    sc = _chain_scenario(tmp_path, fmu)
    for name in ("u", "t_end"):
        r = cli("validate", sc, "--set", f"c.{name}={value}")
        assert r.returncode == 1 and f"c.{name}" in r.stderr and "is NaN" in r.stderr, r.stderr


# ------------------------------------ item 4: a variant that ended early is not scored
@pytest.fixture(scope="module")
def c_observers(tmp_path_factory):
    """CObserver ending the simulation at its first step and after 50, and failing after 50."""
    import cfmus

    if cfmus.compiler() is None:
        pytest.skip("no C compiler")
    out = {}
    for key, define in (("end0", "END_AFTER=0"), ("end50", "END_AFTER=50"),
                        ("fail50", "FAIL_AFTER=50")):
        base = tmp_path_factory.mktemp(key)
        out[key] = cfmus.c_observer(base, [define])
    return out


def _index_lines(stdout):
    return [ln for ln in stdout.splitlines() if ln.startswith(("znn", "estimation"))]


def test_compare_does_not_score_a_variant_that_ended_at_the_start(c_observers, tmp_path):
    r = cli("compare", "paper", "--swap", f"observer={c_observers['end0']}", "--stop-time",
            "0.05", "--no-plots", "--out", tmp_path / "c")
    assert r.returncode == 1, (r.stdout, r.stderr)
    assert "CObserver: not scored: observer ended the simulation at t = 0 s (fmi2Terminated)" \
        in r.stdout, r.stdout
    assert _index_lines(r.stdout) == [], r.stdout  # no zeros scored as the best
    assert "1 of 1 variants not scored" in r.stderr and "internal error" not in r.stderr


@pytest.mark.parametrize("which, why", [
    ("end0", "not scored: observer ended the simulation at t = 0 s"),
    ("end50", "not scored: observer ended the simulation at t = 0.005 s"),
    ("fail50", "failed: run stopped at t = 0.005 s: observer: fmi2DoStep failed")])
def test_compare_gives_the_table_of_the_variants_that_finished(c_observers, tmp_path, which,
                                                              why):
    """FTESO first, then a variant that ends or fails: FTESO's table, the other marked with
    its reason, exit 1 (an IndexError after an ended variant; no table at all after a failed
    one, issue 38 item 7)."""
    r = cli("compare", "paper", "--swap", f"observer=FTESO,{c_observers[which]}",
            "--stop-time", "0.05", "--out", tmp_path / "c")
    assert r.returncode == 1 and "internal error" not in r.stderr, (r.stdout, r.stderr)
    assert f"CObserver: {why}" in r.stdout, r.stdout
    lines = _index_lines(r.stdout)
    assert len(lines) == 8 and all(len(ln.split()) >= 4 for ln in lines), r.stdout
    znn, estimation = lines[0].split(), lines[4].split()
    assert len(znn) == 6 and len(estimation) == 5, lines  # the paper's values: znn rows only
    assert (tmp_path / "c" / "compare_errors.png").is_file()


def test_a_sweep_row_of_a_run_an_fmu_ended_says_so(c_observers, tmp_path, fmu_dir):
    from tmr_cosim.fmu import FMUCache
    from tmr_cosim.load import read
    from tmr_cosim.scenario import check
    from tmr_cosim.sweep.runner import _execute

    sc = read("paper").with_overrides(swap=[f"observer={c_observers['end50']}"], stop=0.05)
    cache = FMUCache()
    try:
        checked = check(sc, cache, fmu_dir)
        row = {"status": "done", "error": "", "diverged_at": None, "metrics": {}, "files": {}}
        _execute(row, checked, tmp_path / "run", cache, ["iae_znn_v"], 1e-5, None, False)
    finally:
        cache.cleanup()
    assert row["status"] == "ended", row
    assert "observer ended the simulation at t = 0.005 s" in row["error"], row


# --------------------------------------------- item 5: FMI 3.0 arrays refused before a step
def test_a_block_whose_outputs_are_all_arrays_is_refused_before_the_run(tmp_path):
    """The Reference-FMUs' StateSpace ran to the end, then its own results.csv (a time column
    only) was rejected; now the check refuses it in docs/other-tools.md's words."""
    import cfmus

    fmu = cfmus.arrays3(tmp_path / "a")
    sc = _chain_scenario(tmp_path, fmu)
    r = cli("run", sc, "--no-plots", "--out", tmp_path / "o")
    assert r.returncode == 1, r.stderr
    assert "c: error: its outputs are arrays (y): this master records scalars only" in r.stderr
    assert not (tmp_path / "o").exists()
    fmu = cfmus.arrays3(tmp_path / "b", scalar_too=True)
    r = cli("validate", _chain_scenario(tmp_path, fmu))
    assert r.returncode == 0 and "c: y not recorded (arrays" in r.stdout + r.stderr, r.stderr


# ------------------------------------------ item 6: a stale lock is taken over by one run
_CLAIM = """
import sys, time
from tmr_cosim.outdir import RunFolder, OutputError
go = float(sys.argv[2])
while time.time() < go:
    pass
try:
    folder = RunFolder(sys.argv[1]).claim()
except OutputError as exc:
    print("refused", exc, flush=True)
    sys.exit(1)
print("won", flush=True)
time.sleep(1.5)
folder.release()
"""


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_a_stale_lock_is_taken_over_by_one_of_several_runs_at_once(tmp_path):
    """Four claims started together on a folder whose lock names a dead process: exactly one
    wins, every time, and the others are refused as by a live run (3 of 15 tries let more
    than one win: each read the dead pid, unlinked the lock and made its own)."""
    import time

    from tmr_cosim.outdir import LOCK

    for attempt in range(10):
        out = tmp_path / f"o{attempt}"
        out.mkdir()
        (out / LOCK).write_text(f"{_dead_pid()}\n")
        go = time.time() + 1.0
        procs = [subprocess.Popen([sys.executable, "-c", _CLAIM, str(out), str(go)],
                                  stdout=subprocess.PIPE, text=True) for _ in range(4)]
        said = [p.communicate(timeout=120)[0].split()[0] for p in procs]
        assert sorted(said) == ["refused"] * 3 + ["won"], (attempt, said)
        assert not (out / LOCK).exists()  # released by the winner


def test_a_lock_is_released_with_its_process_even_when_killed(tmp_path):
    import signal

    from tmr_cosim.outdir import OutputError, RunFolder

    out = tmp_path / "o"
    p = subprocess.Popen([sys.executable, "-c", _CLAIM, str(out), "0"], stdout=subprocess.PIPE,
                         text=True)
    assert p.stdout.readline().strip() == "won"
    with pytest.raises(OutputError, match=rf"in use by another run \(process {p.pid}\)"):
        RunFolder(out).claim()
    p.send_signal(signal.SIGKILL)
    p.wait()
    RunFolder(out).claim().release()  # the dead run's lock is taken over


FREED = """
import sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave
path, version, what = sys.argv[1], sys.argv[2], sys.argv[3]
md = read_model_description(path)
kind = FMU2Slave if version == "2" else FMU3Slave
s = kind(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=md.coSimulation.modelIdentifier,
         instanceName="o")
s.instantiate()
if version == "2":
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
else:
    s.enterInitializationMode(startTime=0.0)
s.exitInitializationMode()
s.doStep(0.0, 1e-3)
s.terminate()
component = s.component
s.freeLibrary = lambda: None  # fmpy unloads the library after freeInstance; a C host may not
s.freeInstance()
s.component = component
try:
    {"free": s.freeInstance, "step": lambda: s.doStep(1e-3, 1e-3),
     "get": lambda: (s.getReal if version == "2" else s.getFloat64)([0])}[what]()
except Exception as exc:
    print(f"raised {type(exc).__name__}: {exc}")
print("survived")
"""


@pytest.mark.parametrize("version", ["2", "3"])
@pytest.mark.parametrize("what, call", [("free", "FreeInstance"), ("step", "DoStep"),
                                        ("get", "GetReal")])
def test_a_freed_instance_used_again_is_refused_not_followed(fmu_dir, version, what, call):
    """Issue 35, item 8: fmi2FreeInstance twice, or a DoStep or GetReal after it, crashed
    the host (SIGSEGV, freed memory); the core knows its live instances and refuses any other
    pointer with one line on stderr.  (fmpy's own freeInstance also unloads the library, so
    that any later call through it jumps into unmapped code whatever the FMU does: the test
    keeps the library loaded, as a C host that frees an instance does.)"""
    path = fmu_dir / ("FTESO.fmu" if version == "2" else "fmi3/FTESO.fmu")
    r = subprocess.run([sys.executable, "-c", FREED, str(path), version, what],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    name = {"GetReal": "GetFloat64"}.get(call, call) if version == "3" else call
    assert (f"fmi{version}{name}: 0x" in r.stderr and "is not a live instance of this FMU "
            f"(freed by fmi{version}FreeInstance, or never made by it): the call is refused"
            in r.stderr), r.stderr
    assert r.stdout.rstrip().endswith("survived")
    if what != "free":
        assert "failed with status 3 (error)" in r.stdout


def test_a_setting_of_the_wrong_type_says_what_it_is():
    """Issue 38, item 9: simulate("paper", stop_time="1") said "'1' is not a finite number"."""
    import tmr_cosim

    with pytest.raises(tmr_cosim.ScenarioError) as info:
        tmr_cosim.simulate("paper", stop_time="1")
    assert str(info.value).splitlines()[-1].strip() == (
        "arguments: stop_time='1': error: '1' is a str, not a number")
