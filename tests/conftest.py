"""Shared fixtures: the FMUs built once per test run (whatever the number of pytest-xdist
workers), in a child process; per-worker caches."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


# the compiled math core for the Python running the tests only (tmr_cosim.core_build): a
# build for every CPython on the machine takes a minute; tests/test_core_compiled.py compiles
# for another one where it checks that
os.environ.setdefault("TMR_CORE_PYTHONS", "this")


def _worker() -> str:
    return os.environ.get("PYTEST_XDIST_WORKER", "main")


# One temporary folder for the whole test run, made by the controlling process when it loads
# this file (with pytest-xdist, before the workers start: they inherit it): the block FMUs are
# built there once, by the first worker that needs them (:func:`fmu_dir`); every process's
# cache is a folder of it, from the start (the package looks for its compiled core there when
# it is imported), never the user's.
_OWN_RUN_DIR = "TMR_TEST_RUN_DIR" not in os.environ
if _OWN_RUN_DIR:
    os.environ["TMR_TEST_RUN_DIR"] = tempfile.mkdtemp(prefix="tmr-tests-")
_RUN_DIR = Path(os.environ["TMR_TEST_RUN_DIR"])
os.environ["TMR_CACHE_DIR"] = str(_RUN_DIR / f"tmr-cache-{_worker()}")


def pytest_configure(config):
    if _OWN_RUN_DIR and not hasattr(config, "workerinput"):
        config._tmr_run_dir = str(_RUN_DIR)


@pytest.fixture(scope="session")
def fmu_dir() -> Path:
    """All the block FMUs (FMI 2.0, and FMI 3.0 in its fmi3/ folder), built once per test run
    into the run's temporary folder by a child
    process (never build and load in one process: PythonFMU's builder leaves the slave modules
    imported); the other workers wait for the first one's build (a file lock)."""
    import fcntl

    base = Path(os.environ["TMR_TEST_RUN_DIR"])
    dest = base / "fmus"
    with open(base / "fmus.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (dest / ".built").is_file():
            dest.mkdir(exist_ok=True)
            env = dict(os.environ, TMR_CACHE_DIR=str(base / "build-cache"))
            subprocess.run([sys.executable, str(ROOT / "build_fmus.py"), "--quiet", "--dest",
                            str(dest), "--fmi-version", "both"], check=True, env=env)
            (dest / ".built").write_text("")
    return dest


@pytest.fixture(scope="session", autouse=True)
def _fmus_outside_the_checkout(fmu_dir):
    """Every command the tests start (the CLI in subprocesses too) builds and finds the FMUs
    in the run's temporary folder, never in the checkout's fmus/; caches likewise go to a
    temporary TMR_CACHE_DIR of this worker's own."""
    saved = {k: os.environ.get(k) for k in ("TMR_FMU_DIR",)}
    os.environ["TMR_FMU_DIR"] = str(fmu_dir)
    # a cache of this worker's own; the compiled core the build made is copied (each of its
    # files is checked against its hash before it is used)
    cache = Path(os.environ["TMR_CACHE_DIR"])
    cache.mkdir(exist_ok=True)
    # (a copy, not a link: a cache folder that is a link is not trusted, see tmr_cosim.private)
    if (fmu_dir.parent / "build-cache" / "core").is_dir() and not (cache / "core").exists():
        import shutil

        shutil.copytree(fmu_dir.parent / "build-cache" / "core", cache / "core")
    yield
    for k, v in saved.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


@pytest.fixture()
def fmu_cache():
    from tmr_cosim.fmu import FMUCache

    cache = FMUCache()
    yield cache
    cache.cleanup()


@pytest.fixture(scope="session")
def probe_fmu(tmp_path_factory) -> Path:
    """A test-only FMU (tests/data/TmrTestProbe.py, a plain PythonFMU slave) that fails, turns
    NaN or raises on demand, with Integer, Boolean and String variables, built like the blocks
    (same runtime) in a child process."""
    dest = tmp_path_factory.mktemp("probe")
    code = ("import sys; from pathlib import Path; from tmr_cosim import build; "
            "plan, lib = build.prepare_runtime(); "
            "build.build_script(Path(sys.argv[1]), Path(sys.argv[2]), plan, lib, "
            "'TmrTestProbe', canInterpolateInputs=True, canGetAndSetFMUstate=True)")
    subprocess.run([sys.executable, "-c", code, str(ROOT / "tests" / "data" / "TmrTestProbe.py"),
                    str(dest)], check=True, capture_output=True)
    return dest / "TmrTestProbe.fmu"


def runtime_skip_reason(fmu) -> str:
    """Why a test that needs tmr-fmi2 inside ``fmu`` must skip ("" if it need not)."""
    from tmr_cosim.build import runtime_of

    inside = runtime_of(fmu)
    if inside.startswith("tmr-fmi2"):
        return ""
    return (f"the FMU carries {inside or 'an unknown runtime'}, not tmr-fmi2 (the build fell "
            "back to PythonFMU's stock binary: see its note on stderr)")


@pytest.fixture(scope="session")
def tmr_runtime(fmu_dir):
    """Skips a test where the FMUs were built without tmr-fmi2 (no C compiler)."""
    reason = runtime_skip_reason(fmu_dir / "TrackedRobot.fmu")
    if reason:
        pytest.skip(reason)


# ---------------------------------------------------------------- process exit
# With the project's runtime (tmr-fmi2) in the FMUs, the test process tears down normally.  Only
# where an FMU with PythonFMU 0.7.0's stock binary was loaded (the build's fallback on a machine
# without a C compiler) does the process end with os._exit after pytest's summary, with pytest's
# own exit status: that binary aborted the teardown in 3 of 10 runs of four of the test files
# ("corrupted double-linked list"), after every result was reported.  TMR_PYTEST_TEARDOWN=1
# keeps the teardown in that case too.
_EXIT_STATUS = []


def pytest_sessionfinish(session, exitstatus):
    _EXIT_STATUS.append(int(exitstatus))
    run_dir = getattr(session.config, "_tmr_run_dir", None)
    if run_dir:  # the controlling process made it: the workers are done with it
        shutil.rmtree(run_dir, ignore_errors=True)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    from tmr_cosim.fmu import stock_binary_loaded

    if _EXIT_STATUS and stock_binary_loaded() and os.environ.get("TMR_PYTEST_TEARDOWN") != "1":
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(_EXIT_STATUS[-1])
