"""A small tmpfs for the full-disk tests (root can mount one; elsewhere they skip)."""
import subprocess
import tempfile
from pathlib import Path

import pytest


def tmpfs(size: str):
    """A fresh tmpfs of ``size`` (e.g. "2m", "16k") mounted on a temporary folder, for the
    full-disk tests: a generator for a fixture (skips where mounting is not allowed)."""
    where = Path(tempfile.mkdtemp(prefix=f"tmr_tmpfs_{size}_"))
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        where.rmdir()
        pytest.skip(f"cannot mount a small tmpfs here: {r.stderr.strip() or r.returncode}")
    yield where
    subprocess.run(["umount", str(where)], capture_output=True)
    where.rmdir()
