"""The FMUs in any host with no setup, on any CPython 3.10-3.13 (tmr-fmi2's shim and core).

C hosts of the test suite (tests/data/c_hosts.c) run the FMUs in an empty environment
(``env -i``: no LD_PRELOAD, no PYTHONHOME, no HOME): the shim finds and starts a Python itself.
Every CPython 3.10-3.13 on the machine runs every FMU through fmpy in a venv of its own, to the
same bits as this interpreter.  The faults found by probing the first runtime each have a test:
threads starting Python at once, other Pythons in the process, FMU states, nvr overflow, the
log drain, leaks per thread, per reload and per extraction, a step that never ends, messages
and strings, OMSimulator's error path, fixed parameters after initialization.
"""
from __future__ import annotations

import glob
import json
import math
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

import cfmus

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "tests" / "data"
BLOCKS = ("TrackedRobot", "FTESO", "LESO", "FESO", "KinematicController", "FXZNN",
          "FigureEight", "Disturbance", "Noise")
EMPTY_ENV = {"PATH": "/usr/bin:/bin"}

pytestmark = pytest.mark.usefixtures("tmr_runtime")


def _gcc():
    gcc = shutil.which("gcc") or shutil.which("cc")
    if not gcc:
        pytest.skip("no C compiler for the C hosts")
    return gcc


@pytest.fixture(scope="module")
def hosts(tmp_path_factory):
    exe = tmp_path_factory.mktemp("hosts") / "c_hosts"
    subprocess.run([_gcc(), "-O1", "-Wall", "-o", str(exe), str(DATA / "c_hosts.c"), "-ldl",
                    "-lpthread"], check=True)
    return exe


@pytest.fixture(scope="module")
def unzipped(fmu_dir, tmp_path_factory):
    """Every FMU extracted once: name -> folder."""
    base = tmp_path_factory.mktemp("unzipped")
    out = {}
    for name in BLOCKS:
        zipfile.ZipFile(fmu_dir / f"{name}.fmu").extractall(base / name)
        out[name] = base / name
    return out


def host(exe, *args, env=None, timeout=300):
    return subprocess.run([str(exe), *map(str, args)], capture_output=True, text=True,
                          env=EMPTY_ENV if env is None else env, timeout=timeout)


def vr_of(folder, name):
    from fmpy import read_model_description

    md = read_model_description(str(folder))
    return next(v.valueReference for v in md.modelVariables if v.name == name)


def first_output(folder):
    from fmpy import read_model_description

    md = read_model_description(str(folder))
    return next(v for v in md.modelVariables if v.causality == "output")


# ------------------------------------------------------------------ no setup in a C host
def _initialized(inst):
    import fmi2host as H

    assert inst.setup() == H.OK
    assert inst.call("fmi2EnterInitializationMode") == H.OK
    assert inst.call("fmi2ExitInitializationMode") == H.OK
    return inst


@pytest.mark.slow
def test_every_fmu_runs_1000_steps_in_an_empty_environment(hosts, unzipped, fmu_dir):
    """And gives the same bits as this Python process stepping it through ctypes."""
    import fmi2host as H

    for name, folder in unzipped.items():
        out = first_output(folder)
        r = host(hosts, "run", folder, name, out.valueReference, 1000)
        assert r.returncode == 0, (name, r.stderr)
        assert r.stderr.count("libpython ") == 1  # one interpreter, started by the shim
        inst = _initialized(H.FMU(fmu_dir / f"{name}.fmu").instantiate("c_host", guid=""))
        for k in range(1000):
            assert inst.step(k * 0.01, 0.01) == H.OK
        status, (value,) = inst.get("Real", out.name)
        assert status == H.OK and float(r.stdout) == value, name
        inst.free()


def test_no_python_found_is_one_line_naming_versions_tried_and_the_way_out(hosts, unzipped):
    missing = "/nonexistent/libpython3.12.so.1.0"
    r = host(hosts, "run", unzipped["FigureEight"], "FigureEight", 4, 10,
             env=dict(EMPTY_ENV, TMR_FMI2_PYTHON=missing))
    assert r.returncode == 4  # fmi2Instantiate returned NULL
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("[c_host")]
    assert lines == [
        "[c_host 3] fmi2Instantiate: no usable Python: this FMU runs its code on CPython 3.10 "
        "or later (tested with 3.10 to 3.13) through its shared library libpython3.X.so; tried "
        "TMR_FMI2_PYTHON=/nonexistent/libpython3.12.so.1.0 (no such file); a Python without "
        "its shared library cannot run it: install that library (Debian, Ubuntu: apt install "
        "libpython3.X; pyenv: PYTHON_CONFIGURE_OPTS=--enable-shared pyenv install 3.X), or set "
        "TMR_FMI2_PYTHON to a Python's libpython3.X.so.1.0, python3.X executable or "
        "installation folder"]


# ------------------------------------------------------------------ other Pythons
def _pythons():
    """(minor, executable) of every CPython 3.10-3.13 found (pyenv's, then PATH)."""
    root = Path(os.environ.get("PYENV_ROOT", Path.home() / ".pyenv"))
    found = {}
    for minor in (10, 11, 12, 13):
        hits = sorted(glob.glob(str(root / "versions" / f"3.{minor}.*" / "bin" / f"python3.{minor}")))
        exe = hits[-1] if hits else shutil.which(f"python3.{minor}", path="/usr/bin:/bin")
        if exe:
            found[minor] = exe
    return found


PYTHONS = _pythons()


def _libpython(exe):
    code = ("import sysconfig, os; d = sysconfig.get_config_var('LIBDIR'); "
            "n = sysconfig.get_config_var('INSTSONAME') or ''; p = os.path.join(d, n); "
            "print(p if sysconfig.get_config_var('Py_ENABLE_SHARED') and os.path.isfile(p) "
            "else '')")
    return subprocess.run([exe, "-c", code], capture_output=True, text=True).stdout.strip()


@pytest.mark.slow
@pytest.mark.parametrize("minor", [10, 12, 13])
def test_a_c_host_runs_on_any_python_it_is_pointed_at(hosts, unzipped, minor):
    exe = PYTHONS.get(minor)
    lib = exe and _libpython(exe)
    if not lib:
        pytest.skip(f"no shared CPython 3.{minor} on this machine")
    folder = unzipped["FigureEight"]
    base = host(hosts, "run", folder, "FigureEight", 4, 100)
    for given in (lib, exe, str(Path(lib).parent.parent)):  # library, executable, folder
        r = host(hosts, "run", folder, "FigureEight", 4, 100,
                 env=dict(EMPTY_ENV, TMR_FMI2_PYTHON=given))
        assert r.returncode == 0, r.stderr
        assert r.stdout == base.stdout
        assert f"libpython3.{minor}.so" in r.stderr and r.stderr.count("libpython ") == 1


@pytest.mark.parametrize("minor", [10, 12, 13])
def test_a_libpython_already_in_the_process_is_the_one_used(hosts, unzipped, minor):
    """A host that loaded libpython 3.x (here by LD_PRELOAD, not started): the shim starts
    that one (no PyConfig of another version's layout, no second libpython)."""
    exe = PYTHONS.get(minor)
    lib = exe and _libpython(exe)
    if not lib:
        pytest.skip(f"no shared CPython 3.{minor} on this machine")
    r = host(hosts, "run", unzipped["FigureEight"], "FigureEight", 4, 100,
             env=dict(EMPTY_ENV, LD_PRELOAD=lib))
    assert r.returncode == 0, r.stderr
    assert float(r.stdout) == 10.0 * math.sin(1.0 / 20.0)
    assert r.stderr.count("libpython ") == 1 and f"libpython3.{minor}.so" in r.stderr


@pytest.fixture(scope="session")
def wiring(tmp_path_factory):
    from tmr_cosim.load import read

    sc = read(ROOT / "scenarios" / "paper.toml")
    path = tmp_path_factory.mktemp("wiring") / "paper.json"
    path.write_text(json.dumps({"blocks": {b.name: b.fmu for b in sc.blocks},
                                "connections": [str(c) for c in sc.connections],
                                "all": list(BLOCKS)}))
    return path


def _fmpy_run(python, fmu_dir, wiring, fmi3=False):
    """fmpy_run.py's results under ``python``, in an environment of PATH=/usr/bin:/bin only
    (``fmi3``: the FMI 3.0 FMUs)."""
    r = subprocess.run([python, str(DATA / "fmpy_run.py"), str(fmu_dir), str(wiring), "300",
                        *(["3"] if fmi3 else [])],
                       capture_output=True, text=True, timeout=900, env=EMPTY_ENV)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout)


@pytest.fixture(scope="session")
def reference_run(fmu_dir, wiring):
    return _fmpy_run(sys.executable, fmu_dir, wiring)


@pytest.mark.slow
@pytest.mark.parametrize("minor", [10, 12, 13])
def test_fmpy_on_another_python_runs_every_fmu_to_the_same_bits(minor, fmu_dir, wiring,
                                                                reference_run,
                                                                tmp_path_factory):
    """A venv of CPython 3.x with fmpy: simulate_fmu of every FMU for 0.1 s (Co-Simulation,
    and Model Exchange with Euler and CVode) and the paper's loop through fmpy's API, equal to
    this Python's results to the last bit; the FMI 3.0 FMUs too, both interfaces (equal to the
    FMI 2.0 ones' results)."""
    exe = PYTHONS.get(minor)
    if not exe:
        pytest.skip(f"CPython 3.{minor} is not on this machine")
    if f"{sys.version_info[0]}.{sys.version_info[1]}" == f"3.{minor}":
        pytest.skip("this is the reference Python")
    venv = tmp_path_factory.mktemp(f"venv3{minor}")
    subprocess.run([exe, "-m", "venv", str(venv)], check=True)
    pip = subprocess.run([str(venv / "bin" / "python"), "-m", "pip", "install", "-q", "fmpy"],
                         capture_output=True, text=True, timeout=900)
    if pip.returncode != 0:
        pytest.skip(f"fmpy could not be installed for CPython 3.{minor}: "
                    f"{pip.stderr.strip().splitlines()[-1:]}")
    got = _fmpy_run(str(venv / "bin" / "python"), fmu_dir, wiring)
    assert got["python"].startswith(f"3.{minor}.")
    assert got["simulate_fmu"] == reference_run["simulate_fmu"]
    # every block but the motors as Model Exchange, fmpy's Euler and CVode: the same bits
    assert set(reference_run["model_exchange"]) == {
        f"{b} {solver}" for b in BLOCKS if b != "TrackMotors" for solver in ("Euler", "CVode")}
    assert got["model_exchange"] == reference_run["model_exchange"]
    assert got["loop"] == reference_run["loop"]
    # the FMI 3.0 FMUs in the same venv: the FMI 2.0 ones' bits (held inputs)
    got3 = _fmpy_run(str(venv / "bin" / "python"), fmu_dir, wiring, fmi3=True)
    assert got3["simulate_fmu"] == reference_run["simulate_fmu"]
    assert got3["loop"] == reference_run["loop"]
    # and as Model Exchange FMUs, FMI 3.0's ME loop in fmpy: the FMI 2.0 ones' bits
    assert got3["model_exchange"] == reference_run["model_exchange"]


# ------------------------------------------------------------------ one process, many FMUs
@pytest.mark.slow
def test_every_fmu_after_every_other_in_one_fmpy_process(fmu_dir):
    """81 ordered pairs through fmpy's simulate_fmu (which deletes each extraction): each FMU
    runs its own code, whatever ran before it."""
    code = f"""
import itertools, sys
from fmpy import simulate_fmu
names = {list(BLOCKS)!r}
first = {{}}
for a, b in itertools.product(names, names):
    for n in (a, b):
        row = tuple(simulate_fmu(sys.argv[1] + "/" + n + ".fmu", stop_time=0.02)[-1])
        if first.setdefault(n, row) != row:
            raise SystemExit(f"{{n}} after {{a}} gave {{row}}, first {{first[n]}}")
print("ok", len(names) ** 2)
"""
    r = subprocess.run([sys.executable, "-c", code, str(fmu_dir)], capture_output=True,
                       text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stdout.strip() == "ok 81"


@pytest.mark.slow
def test_an_fmu_rebuilt_from_changed_sources_runs_its_own_code(tmp_path):
    """FigureEight built twice, the second time with another formula for x_d, in one process
    after the first: each gives its own x_d."""
    from tmr_cosim.build import BLOCKS_DIR

    changed = tmp_path / "changed"
    changed.mkdir()
    source = (BLOCKS_DIR / "FigureEight.py").read_text()
    (changed / "FigureEight.py").write_text(source.replace(
        '"""', '"""Changed for a test: x_d doubled.\n', 1) + "\n_original = FigureEight.compute_outputs\n"
        "def _doubled(self):\n    _original(self)\n    self.x_d *= 2.0\nFigureEight.compute_outputs = _doubled\n")
    code = ("import sys; from pathlib import Path; from tmr_cosim import build; "
            "plan, lib = build.prepare_runtime(); "
            "build.build_script(Path(sys.argv[1]), Path(sys.argv[2]), plan, lib, 'FigureEight')")
    for src, dest in ((BLOCKS_DIR / "FigureEight.py", tmp_path / "a"),
                      (changed / "FigureEight.py", tmp_path / "b")):
        dest.mkdir()
        subprocess.run([sys.executable, "-c", code, str(src), str(dest)], check=True,
                       capture_output=True)
    run = ("import sys; from fmpy import simulate_fmu\n"
           "for p in sys.argv[1:]:\n"
           "    print(simulate_fmu(p, stop_time=1.0, output=['x_d'])[-1][1])\n")
    r = subprocess.run([sys.executable, "-c", run, str(tmp_path / "a" / "FigureEight.fmu"),
                        str(tmp_path / "b" / "FigureEight.fmu"),
                        str(tmp_path / "a" / "FigureEight.fmu")],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    a, b, again = map(float, r.stdout.split())
    assert a == again and b == 2.0 * a and a != 0.0


# ------------------------------------------------------------------ the numbered faults
@pytest.mark.slow
def test_1_fmus_starting_python_from_threads_at_once(hosts, unzipped):
    """Two different FMUs instantiated at the same moment from two threads, 6 runs; then all
    nine at once from nine threads."""
    pair = [unzipped["TrackedRobot"], "TrackedRobot", unzipped["FTESO"], "FTESO"]
    for _ in range(6):
        r = host(hosts, "threads", *pair)
        assert r.returncode == 0 and r.stdout.strip() == "ok 2 of 2", (r.returncode, r.stderr)
    every = [x for name in BLOCKS for x in (unzipped[name], name)]
    for _ in range(3):
        r = host(hosts, "threads", *every)
        assert r.returncode == 0 and r.stdout.strip() == "ok 9 of 9", (r.returncode, r.stderr)


def _asan_runtime():
    """libasan's path, or None."""
    out = subprocess.run([_gcc(), "-print-file-name=libasan.so"], capture_output=True,
                         text=True).stdout.strip()
    return out if out and os.path.isfile(out) else None


def _sanitized(base, unzipped, sanitizer, names=("TrackedRobot", "FTESO")):
    """The runtime (shim and core) and a C host built with ``-fsanitize=sanitizer``, and the
    FMUs ``names`` with that runtime inside: ``(host, {name: folder})``."""
    from tmr_cosim import runtime as rt

    gcc = _gcc()
    flags = ["-std=gnu11", "-O1", "-g", "-fPIC", "-shared", f"-fsanitize={sanitizer}",
             "-fno-omit-frame-pointer"]
    src = base / "src"
    src.mkdir()
    for name in rt.SOURCES:
        shutil.copyfile(rt.HERE / name, src / name)
    rt.write_loader_header(src)
    subprocess.run([gcc, *flags, f"-I{src}", "-o", str(base / "shim.so"),
                    str(src / "tmr_fmi2_shim.c"), "-ldl", "-lpthread"], check=True)
    subprocess.run([gcc, *flags, f"-I{src}", f"-I{sysconfig.get_paths()['include']}",
                    f'-DTMR_RUNTIME_VERSION="{rt.VERSION}"', "-o", str(base / "core.so"),
                    str(src / "tmr_fmi2_core.c"), "-ldl", "-lpthread", "-lm"], check=True)
    fmus = {}
    for name in names:
        folder = base / name
        shutil.copytree(unzipped[name], folder)
        shutil.copyfile(base / "shim.so", folder / "binaries" / "linux64" / f"{name}.so")
        shutil.copyfile(base / "core.so", folder / "binaries" / "linux64" / rt.CORE_FILE)
        cfmus.record_checksums(folder, [f"binaries/linux64/{name}.so",
                                        f"binaries/linux64/{rt.CORE_FILE}"])
        fmus[name] = folder
    exe = base / "c_hosts"
    subprocess.run([gcc, "-O1", "-g", f"-fsanitize={sanitizer}", "-o", str(exe),
                    str(DATA / "c_hosts.c"), "-ldl", "-lpthread"], check=True)
    return exe, fmus


@pytest.fixture(scope="module")
def asan(tmp_path_factory, unzipped):
    """The runtime and a C host built with AddressSanitizer and UBSan; the robot and the
    FTESO with that runtime inside."""
    if not _asan_runtime():
        pytest.skip("libasan is not installed")
    exe, fmus = _sanitized(tmp_path_factory.mktemp("asan"), unzipped, "address,undefined")
    env = dict(EMPTY_ENV, ASAN_OPTIONS="detect_leaks=0:abort_on_error=0",
               UBSAN_OPTIONS="print_stacktrace=1")
    return exe, fmus, env


def _assert_no_sanitizer_report(r):
    """Neither AddressSanitizer nor UBSan reported anything on the host's stderr."""
    assert "ERROR: AddressSanitizer" not in r.stderr and "runtime error" not in r.stderr, \
        r.stderr[-3000:]


@pytest.mark.slow
def test_3_a_freed_or_foreign_fmu_state_is_refused_under_asan(asan):
    exe, fmus, env = asan
    r = host(exe, "states", fmus["TrackedRobot"], "TrackedRobot", fmus["FTESO"], "FTESO",
             env=env)
    _assert_no_sanitizer_report(r)
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stdout.strip() == "get 0 free 0 set-freed 3 get-other 0 set-other 3 step 0"
    assert r.stderr.count("fmi2SetFMUstate: the FMU state is not one made by fmi2GetFMUstate "
                          "of this instance and not yet freed") == 2


def test_4_an_nvr_that_overflows_is_refused_under_asan(asan):
    exe, fmus, env = asan
    r = host(exe, "nvr", fmus["TrackedRobot"], "TrackedRobot", env=env)
    _assert_no_sanitizer_report(r)
    assert r.stdout.strip() == "set 3 get 3 step 0"
    huge = (2 ** 64 - 1) // 4 + 2
    for fn in ("fmi2SetReal", "fmi2GetReal"):
        assert f"{fn}: nvr = {huge} is more than one call takes (16777216)" in r.stderr


def test_the_whole_paper_loop_of_threads_runs_clean_under_asan(asan):
    exe, fmus, env = asan
    r = host(exe, "threads", fmus["TrackedRobot"], "TrackedRobot", fmus["FTESO"], "FTESO",
             env=env)
    _assert_no_sanitizer_report(r)
    assert r.stdout.strip() == "ok 2 of 2"


@pytest.mark.slow
def test_5_a_log_status_that_fits_no_c_long_leaves_no_exception_behind(probe_fmu):
    import fmi2host as H

    inst = H.FMU(probe_fmu).instantiate("probe")
    assert inst.set("Integer", quirk=1) == H.OK
    _initialized(inst)
    assert inst.step(0.0, 0.01) == H.OK
    assert inst.step(0.01, 0.01) == H.OK  # no SystemError from a pending exception
    assert (H.ERROR, "a message with a huge status") in inst.messages
    inst.free()


def test_6_thread_states_are_freed_with_their_threads(hosts, unzipped):
    r = host(hosts, "threadstorm", unzipped["TrackedRobot"], "TrackedRobot", 2200)
    assert r.returncode == 0, r.stderr
    before, after = map(int, r.stdout.split())
    assert (after - before) / 1980 < 1.0, (before, after)  # kB per thread


@pytest.mark.slow
def test_6_unloading_and_reloading_the_library_keeps_nothing(hosts, unzipped):
    r = host(hosts, "reload", unzipped["TrackedRobot"], "TrackedRobot", 1000)
    assert r.returncode == 0, r.stderr
    before, after = map(int, r.stdout.split())
    assert (after - before) / 900 < 2.0, (before, after)  # kB per unload and reload


@pytest.mark.slow
def test_6_a_python_host_extracting_again_and_again_stays_flat(fmu_dir):
    """A sweep worker's pattern: 400 runs, each with a fresh extraction of the FMU, freed and
    deleted: Python's memory grows by less than 1 kB per run (the median of the growth over
    runs 100-200, 200-300 and 300-400, so that one resize of an interpreter table, about 1 MB
    once, is not taken for a leak)."""
    code = """
import shutil, sys, tracemalloc, gc
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
path = sys.argv[1]
md = read_model_description(path)
sizes = []
for run in range(401):
    folder = extract(path)
    s = FMU2Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier=md.modelName,
                  instanceName="run")
    s.instantiate(); s.setupExperiment(startTime=0); s.enterInitializationMode()
    s.exitInitializationMode()
    for k in range(10):
        s.doStep(currentCommunicationPoint=k * 1e-4, communicationStepSize=1e-4)
    s.terminate(); s.freeInstance(); s.freeLibrary()
    shutil.rmtree(folder)
    if run == 20:
        tracemalloc.start()
    if run in (100, 200, 300, 400):
        gc.collect()
        sizes.append(tracemalloc.get_traced_memory()[0])
print(*sizes)
"""
    r = subprocess.run([sys.executable, "-c", code, str(fmu_dir / "TrackedRobot.fmu")],
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    sizes = list(map(int, r.stdout.split()))
    growth = sorted(b - a for a, b in zip(sizes, sizes[1:]))
    assert growth[1] / 100 < 1024, sizes  # bytes per run


def test_7_a_step_that_would_never_end_is_refused_at_once(hosts, unzipped):
    r = host(hosts, "bigstep", unzipped["TrackedRobot"], "TrackedRobot", 1e6, timeout=60)
    assert r.returncode == 0 and r.stdout.strip() == "step 2", r.stderr  # fmi2Discard
    assert ("a step of 1e+06 s needs 1e+10 RK4 sub-steps of at most max_step = 0.0001 s, more "
            "than the 100000 that one communication step may take; use a shorter "
            "communication step or a larger max_step") in r.stderr
    for bad in ("0", "-1", "nan", "inf"):
        r = host(hosts, "bigstep", unzipped["TrackedRobot"], "TrackedRobot", bad)
        assert r.stdout.strip() == "step 3", (bad, r.stderr)
        assert "both must be finite and the step > 0" in r.stderr


def test_8_long_messages_arrive_whole_and_strings_are_checked(probe_fmu):
    import fmi2host as H

    fmu = H.FMU(probe_fmu)
    inst = fmu.instantiate("probe")
    assert inst.set("Integer", quirk=2) == H.OK
    _initialized(inst)
    assert inst.step(0.0, 0.01) == H.OK
    long = [t for t in inst.texts() if t.startswith("long:")]
    assert len(long) == 1 and len(long[0]) == len("long:") + 10_000 and long[0].endswith("end")
    inst.free()
    for quirk, why in ((3, "is a str that has no UTF-8 form (a lone surrogate)"),
                       (4, "holds a NUL character at index 1, which an FMI string cannot "
                           "carry")):
        inst = fmu.instantiate(f"probe{quirk}")
        assert inst.set("Integer", quirk=quirk) == H.OK
        _initialized(inst)
        assert inst.step(0.0, 0.01) == H.OK
        status, _ = inst.get("String", "label")
        assert status == H.ERROR
        assert any(f"value 0 {why}" in t for t in inst.texts()), inst.texts()
        inst.free()


def test_8_the_logger_is_never_called_with_the_gil_held(hosts, unzipped):
    vr = vr_of(unzipped["TrackedRobot"], "m")
    r = host(hosts, "gil", unzipped["TrackedRobot"], "TrackedRobot", vr)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "exit 3 held 0 messages 1"
    assert "parameter m = -1.0 is outside its allowed range" in r.stderr


@pytest.mark.slow
def test_omsimulators_error_path_terminates_and_frees_cleanly(hosts, unzipped):
    """A refused parameter at fmi2ExitInitializationMode, the others terminated while still in
    Initialization Mode, everything freed: 10 of 10 runs without a crash."""
    vr = vr_of(unzipped["TrackedRobot"], "m")
    args = [vr] + [x for n in ("TrackedRobot", "FTESO", "FXZNN", "KinematicController")
                   for x in (unzipped[n], n)]
    for _ in range(10):
        r = host(hosts, "omsim", *args)
        assert r.returncode == 0, r.stderr
        assert r.stdout.strip() == "exit 3 terminated 4 of 4"


def test_a_fixed_parameter_set_after_initialization_is_refused(hosts, unzipped):
    vr = vr_of(unzipped["TrackedRobot"], "m")
    r = host(hosts, "fixed", unzipped["TrackedRobot"], "TrackedRobot", vr)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "set 3 get 0 value 150 step 0"  # refused, unchanged, goes on
    assert (f"fmi2SetReal: m (value reference {vr}) is a fixed Real variable: it can be set "
            "only before fmi2ExitInitializationMode") in r.stderr


def test_inputs_stay_settable_after_initialization(fmu_dir):
    import fmi2host as H

    inst = _initialized(H.FMU(fmu_dir / "TrackedRobot.fmu").instantiate("robot"))
    assert inst.set("Real", tau_l=1.0) == H.OK
    assert inst.step(0.0, 0.01) == H.OK
    inst.free()


# ------------------------------------------- the step in C: instances on threads at once
def _pairs_ports(fmu_dir):
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import bench_threads

    return bench_threads.ports({"robot": fmu_dir / "TrackedRobot.fmu",
                                "obs": fmu_dir / "FTESO.fmu"})


def _pairs(exe, fmus, threads, ports, steps=3000, env=None):
    r = host(exe, "pairs", fmus["TrackedRobot"], fmus["FTESO"], "FTESO", steps, threads,
             *ports, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    return r


def test_two_pairs_on_two_threads_give_one_threads_bits(hosts, unzipped, fmu_dir):
    """Two robot + observer pairs of one C host (no Python of its own), stepped by their C
    kernels: on two threads at once as on one, to the bit (benchmarks/bench_threads.py
    measures the throughput)."""
    ports = _pairs_ports(fmu_dir)
    one = _pairs(hosts, unzipped, 1, ports).stdout.split()[2:]
    two = _pairs(hosts, unzipped, 2, ports).stdout.split()[2:]
    assert one == two and one[0] == "x", (one, two)


def _tsan_runtime():
    out = subprocess.run([_gcc(), "-print-file-name=libtsan.so"], capture_output=True,
                         text=True).stdout.strip()
    return out if out and os.path.isfile(out) else None


@pytest.mark.slow
def test_two_pairs_on_two_threads_run_clean_under_tsan(tmp_path, unzipped, fmu_dir):
    """The runtime built with ThreadSanitizer: two instances of each block stepped on two
    threads at once (their kernels' calls: set, step, get) race on nothing."""
    if not _tsan_runtime():
        pytest.skip("libtsan is not installed")
    exe, fmus = _sanitized(tmp_path, unzipped, "thread")
    r = _pairs(exe, fmus, 2, _pairs_ports(fmu_dir), steps=2000,
               env=dict(EMPTY_ENV, TSAN_OPTIONS="halt_on_error=0"))
    assert "ThreadSanitizer" not in r.stderr, r.stderr[-3000:]
    assert r.stdout.startswith("seconds "), r.stdout


@pytest.mark.slow
def test_two_pairs_on_two_threads_run_clean_under_asan(asan, fmu_dir):
    exe, fmus, env = asan
    r = _pairs(exe, fmus, 2, _pairs_ports(fmu_dir), steps=2000, env=env)
    _assert_no_sanitizer_report(r)
