"""The third round of hardening (issue 30): compiled code loaded from caches only when it is
what its build recorded, in a private folder; bad numbers and arguments refused in one line."""
import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper.toml"


def cli(*args, env=None, timeout=900):
    return subprocess.run([sys.executable, "-m", "tmr_cosim.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=ROOT, timeout=timeout, env=env)


def _one_line_error(r, needle):
    assert r.returncode == 1, (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr and "internal error" not in r.stderr, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if not ln.startswith("progress: ")]
    assert lines and lines[0].startswith("error: ") and needle in lines[0], r.stderr


def _kernel_of(cache: Path) -> Path:
    (found,) = (cache / "stepper").glob("_tmr_stepper-*.so")
    return found


def _stepper(cache: Path) -> str:
    r = subprocess.run([sys.executable, "-c", "from tmr_cosim import runtime; "
                        "m = runtime.stepper(); print(m.__file__ if m else runtime."
                        "stepper_reason())"], capture_output=True, text=True,
                       env=dict(os.environ, TMR_CACHE_DIR=str(cache)), timeout=300)
    assert r.returncode == 0, r.stderr
    return r.stdout.strip()


# ------------------------------------------------------------------ 1. the kernel's cache
@pytest.mark.slow
def test_a_truncated_or_foreign_stepping_kernel_is_compiled_again_not_loaded(tmp_path):
    cache = tmp_path / "cache"
    first = _stepper(cache)
    kernel = _kernel_of(cache)
    assert first == str(kernel)
    good = kernel.read_bytes()
    kernel.write_bytes(good[:5000])  # truncated: loading it would SIGBUS
    assert _stepper(cache) == str(kernel) and kernel.read_bytes() == good
    # a library of another's compiled to that name: not what the build recorded
    (tmp_path / "evil.c").write_text("void *PyInit__tmr_stepper(void) { return 0; }\n")
    subprocess.run(["gcc", "-shared", "-fPIC", "-o", str(kernel), str(tmp_path / "evil.c")],
                   check=True)
    assert _stepper(cache) == str(kernel) and kernel.read_bytes() == good
    r = cli("run", PAPER, "--stop-time", "0.01", "--no-plots", "--quiet", "--out",
            tmp_path / "run", env=dict(os.environ, TMR_CACHE_DIR=str(cache)))
    assert r.returncode == 0, r.stderr


def test_a_cache_folder_others_may_write_is_not_trusted(tmp_path):
    cache = tmp_path / "cache"
    (cache / "stepper").mkdir(parents=True)
    os.chmod(cache / "stepper", 0o777)
    reason = _stepper(cache)
    assert "others may write into it" in reason and str(cache / "stepper") in reason
    assert not list((cache / "stepper").glob("*.so"))
    os.chmod(cache / "stepper", stat.S_IRWXU)
    assert _stepper(cache).endswith(".so")
