"""Hardening, round four (issue 35), the rest: a build that races, a damaged FMU in another
host, signals early, the watchdog's words, sweeps under load, big tables, strings in the CSV."""
from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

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
