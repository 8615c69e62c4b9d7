"""Shared fixtures: the FMUs built once per test session, in a child process."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory) -> Path:
    """All nine FMUs built into a temporary folder by a child process (never build and load
    in one process: PythonFMU's builder leaves the slave modules imported)."""
    dest = tmp_path_factory.mktemp("fmus")
    subprocess.run([sys.executable, str(ROOT / "build_fmus.py"), "--quiet", "--dest", str(dest)],
                   check=True)
    return dest


@pytest.fixture()
def fmu_cache():
    from tmr_cosim.fmu import FMUCache

    cache = FMUCache()
    yield cache
    cache.cleanup()


@pytest.fixture(scope="session")
def probe_fmu(tmp_path_factory) -> Path:
    """A test-only FMU (tests/data/TmrTestProbe.py) that fails or turns NaN on demand and has
    an Integer output, built by PythonFMU's own command line in a child process."""
    dest = tmp_path_factory.mktemp("probe")
    subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f",
                    str(ROOT / "tests" / "data" / "TmrTestProbe.py"), "-d", str(dest)],
                   check=True, capture_output=True)
    return dest / "TmrTestProbe.fmu"


# ---------------------------------------------------------------- process exit
# PythonFMU 0.7.0 binaries sometimes abort the process while Python tears itself down after the
# last test ("corrupted double-linked list", inside the FMUs' shared libraries, after every
# result has been reported): measured in 3 of 10 runs of test_fmus, test_master,
# test_reference_model and test_core in one session, and in 1 of 6 with the blocks' code before
# the adapters' fast paths.  The console script skips the teardown for the same reason (see
# tmr_cosim.cli.entry_point).  The test process does too: after pytest has written its summary
# it flushes and ends with pytest's own exit status.  TMR_PYTEST_TEARDOWN=1 keeps the normal
# teardown, to look for the crash.
_EXIT_STATUS = []


def pytest_sessionfinish(session, exitstatus):
    _EXIT_STATUS.append(int(exitstatus))


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    if _EXIT_STATUS and os.environ.get("TMR_PYTEST_TEARDOWN") != "1":
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(_EXIT_STATUS[-1])
