"""Shared fixtures: the FMUs built once per test session, in a child process."""
from __future__ import annotations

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
