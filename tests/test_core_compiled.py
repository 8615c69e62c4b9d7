"""The compiled math core (tmr_cosim.core_build) against the pure one it is compiled from:
the same bits on every function over seeded random arguments (tests/data/core_battery.py),
on this Python and on another; a build with FMA contraction is caught by the same comparison
(so the comparison can fail); whole co-simulations equal to the bit with the FMUs' compiled
core and with ``TMR_PURE_PYTHON=1``; the build without Cython says so in one line."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from tmr_cosim import core_build, locations

ROOT = Path(__file__).resolve().parents[1]
BATTERY = ROOT / "tests" / "data" / "core_battery.py"


def _battery(python: str, env: dict, n: int = 300, via_package: bool = True) -> dict:
    """core_battery's output under ``python``: through ``import tmr_cosim`` (which finds the
    compiled core in the cache) where ``via_package``, else with tmr_core from ``env``'s
    PYTHONPATH."""
    code = ("import runpy, sys; sys.argv = ['core_battery', %r]; " % str(n)
            + ("import tmr_cosim; " if via_package else "")
            + f"runpy.run_path({str(BATTERY)!r}, run_name='__main__')")
    r = subprocess.run([python, "-c", code], capture_output=True, text=True, env=env,
                       timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(r.stdout)


def _package(tmp: Path, compiled: list[Path]) -> Path:
    """A folder holding tmr_core's Python source and the given extension modules beside it
    (the import system takes an extension module before a .py of the same name)."""
    package = tmp / "tmr_core"
    shutil.copytree(locations.core_dir(), package,
                    ignore=shutil.ignore_patterns("__pycache__", "*.so"))
    for f in compiled:
        shutil.copyfile(f, package / f.name)
    return tmp


def _compiled_here(fmu_dir) -> Path:
    found = core_build.for_this_python()
    if found is None:
        pytest.skip("no compiled core in the cache (no Cython or no C compiler here)")
    return found


def _differences(a: dict, b: dict) -> list[str]:
    return [f"{name}[{i}]" for name in a for i, (x, y) in enumerate(zip(a[name], b[name]))
            if x != y] + [name for name in a if len(a[name]) != len(b[name])]


def test_the_compiled_core_gives_the_pure_cores_bits(fmu_dir):
    _compiled_here(fmu_dir)
    env = dict(os.environ)
    compiled = _battery(sys.executable, env)
    pure = _battery(sys.executable, dict(env, TMR_PURE_PYTHON="1"))
    assert compiled["core"] == f"compiled (Cython, cp{sys.version_info[0]}{sys.version_info[1]})"
    assert pure["core"] == "pure Python"
    assert len(pure["results"]["observer"]) == 900
    assert _differences(compiled["results"], pure["results"]) == []


def test_the_build_flags_keep_every_rounding():
    """No fast-math and no FMA contraction, whatever gcc's defaults (gcc contracts a*b+c into
    an FMA by default where the target has one, which changes the last bit)."""
    assert "-ffp-contract=off" in core_build.FLAGS and "-fno-fast-math" in core_build.FLAGS
    assert not {"-Ofast", "-ffast-math", "-funsafe-math-optimizations"} & set(core_build.FLAGS)


def _has_fma() -> bool:
    try:
        return " fma " in Path("/proc/cpuinfo").read_text().split("\n\n")[0].replace("\n", " ")
    except OSError:
        return False


@pytest.mark.slow
@pytest.mark.skipif(not _has_fma(), reason="this CPU has no FMA instructions")
def test_a_core_compiled_with_fma_contraction_is_caught(tmp_path, monkeypatch, fmu_dir):
    """The power of the comparison above: the same core compiled with FMA contraction (one
    rounding instead of two in every a*b+c) differs from the pure core in the last bits."""
    monkeypatch.setenv("TMR_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("TMR_CORE_PYTHONS", "this")
    monkeypatch.setenv("TMR_CORE_EXTRA_CFLAGS", "-march=haswell -ffp-contract=fast")
    [files] = core_build.compiled_core().values()
    folder = _package(tmp_path / "pkg", files)
    env = dict(os.environ, PYTHONPATH=str(folder))
    env.pop("TMR_CORE_EXTRA_CFLAGS")
    fma = _battery(sys.executable, env, via_package=False)
    pure = _battery(sys.executable, dict(env, TMR_PURE_PYTHON="1"), via_package=False)
    assert fma["core"].startswith("compiled") and pure["core"] == "pure Python"
    differ = _differences(fma["results"], pure["results"])
    assert len(differ) > 50, differ


@pytest.mark.slow
def test_the_core_compiled_for_another_python_gives_the_same_bits(tmp_path, monkeypatch,
                                                                   fmu_dir):
    _compiled_here(fmu_dir)
    monkeypatch.setenv("TMR_CORE_PYTHONS", "all")
    others = [p for p in core_build.pythons() if p.version != sys.version_info[:2]]
    if not others:
        pytest.skip("no other CPython 3.10+ with headers on this machine")
    other = others[-1]
    monkeypatch.setenv("TMR_CORE_PYTHONS", f"{other.version[0]}.{other.version[1]}")
    monkeypatch.setenv("TMR_CACHE_DIR", str(tmp_path / "cache"))
    [files] = core_build.compiled_core().values()
    assert all(f.name.endswith(other.suffix) for f in files)
    folder = _package(tmp_path / "pkg", files)
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    theirs = _battery(other.exe, dict(env, PYTHONPATH=str(folder)), via_package=False)
    ours = _battery(sys.executable, dict(os.environ, TMR_PURE_PYTHON="1"))
    assert theirs["core"] == f"compiled (Cython, {other.tag})"
    assert _differences(theirs["results"], ours["results"]) == []


def test_a_cache_file_changed_on_disk_is_not_used(tmp_path, fmu_dir):
    """Each compiled module is checked against the SHA-256 recorded when it was made."""
    source = _compiled_here(fmu_dir)
    copy = tmp_path / source.name
    shutil.copytree(source, copy)
    assert len(core_build.verified(copy)) == len(core_build.MODULES)
    victim = sorted(copy.glob("*.so"))[0]
    data = bytearray(victim.read_bytes())
    data[len(data) // 2] ^= 0xFF
    victim.write_bytes(bytes(data))
    assert core_build.verified(copy) == []
    (copy / core_build.MANIFEST).unlink()
    assert core_build.verified(copy) == []


def test_the_fmus_carry_the_compiled_core_for_this_python(fmu_dir):
    _compiled_here(fmu_dir)
    tag = f"{sys.version_info[0]}{sys.version_info[1]}"
    with zipfile.ZipFile(fmu_dir / "FTESO.fmu") as zf:
        names = zf.namelist()
    for module in core_build.MODULES:
        assert any(n.startswith(f"resources/tmr_core/{module}.cpython-{tag}") for n in names), \
            module
        assert f"resources/tmr_core/{module}.py" in names  # the pure core, for other Pythons


def _run(name: str, out: Path, stop: float, pure: bool) -> tuple[bytes, dict]:
    env = dict(os.environ)
    if pure:
        env["TMR_PURE_PYTHON"] = "1"
    else:
        env.pop("TMR_PURE_PYTHON", None)
    r = subprocess.run([sys.executable, "-m", "tmr_cosim", "run", name, "--stop-time",
                        str(stop), "--output-interval", "0", "--no-plots", "--quiet",
                        "--out", str(out)], capture_output=True, text=True, env=env,
                       timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    return (out / "results.csv").read_bytes(), json.loads((out / "run.json").read_text())


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["paper", "paper_noisy", "paper_motors"])
def test_a_cosimulation_with_the_compiled_core_equals_the_pure_one(scenario, tmp_path,
                                                                      fmu_dir):
    """Every recorded value of every step, to the bit (the CSV holds 17 digits)."""
    _compiled_here(fmu_dir)
    compiled, meta_c = _run(scenario, tmp_path / "c", 0.3, pure=False)
    pure, meta_p = _run(scenario, tmp_path / "p", 0.3, pure=True)
    assert meta_c["core"].startswith("compiled (Cython, cp")
    assert meta_p["core"] == "pure Python"
    assert compiled.count(b"\n") > 300 and compiled == pure


@pytest.mark.slow
def test_twenty_seconds_of_the_paper_loop_with_the_compiled_core_equal_the_pure_one(
        tmp_path, fmu_dir):
    _compiled_here(fmu_dir)
    compiled, _ = _run("paper", tmp_path / "c", 20.0, pure=False)
    pure, _ = _run("paper", tmp_path / "p", 20.0, pure=True)
    assert compiled == pure


@pytest.mark.slow
def test_without_cython_the_build_says_so_in_one_line_and_carries_the_pure_core_only(tmp_path):
    """Cython made unimportable: the FMU is built with the pure core only, said once."""
    code = ("import sys; sys.modules['Cython'] = None; sys.argv = ['build_fmus.py', "
            f"'--quiet', '--dest', {str(tmp_path)!r}, 'FigureEight']; "
            "from tmr_cosim.build import main; sys.exit(main())")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       env=dict(os.environ, TMR_CACHE_DIR=str(tmp_path / "cache")))
    assert r.returncode == 0, r.stderr
    assert r.stderr.strip().splitlines() == [
        "note: the FMUs carry the pure-Python math core: Cython is not installed "
        "(pip install cython)"]
    with zipfile.ZipFile(tmp_path / "FigureEight.fmu") as zf:
        names = zf.namelist()
    assert "resources/tmr_core/reference.py" in names
    assert not [n for n in names if n.startswith("resources/tmr_core/") and n.endswith(".so")]
