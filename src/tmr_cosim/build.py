"""Build the block FMUs from ``blocks/`` with PythonFMU, reproducibly.

Each ``blocks/<Name>.py`` becomes ``fmus/<Name>.fmu``, with the ``tmr_core`` package inside its
resources.  The archive is rewritten with sorted entries and a fixed time stamp, and the model
description carries a content-derived GUID, so a rebuild of unchanged sources gives the same
bytes.  A hash of the sources is stored in ``resources/tmr_source_hash.txt``; :func:`stale`
compares it with the current sources.

PythonFMU's builder imports every slave module into the building process and leaves it there:
never build and load FMUs in one process.  :func:`ensure_built` builds in a child process.
"""
from __future__ import annotations

import argparse
import hashlib
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
BLOCKS_DIR = ROOT / "blocks"
CORE_DIR = ROOT / "src" / "tmr_core"
FMU_DIR = ROOT / "fmus"
HASH_ENTRY = "resources/tmr_source_hash.txt"
ZIP_TIME = (1980, 1, 1, 0, 0, 0)

#: every block of the paper's loop, in the order the docs list them
BLOCKS = ("TrackedRobot", "FTESO", "LESO", "FESO", "KinematicController", "FXZNN",
          "FigureEight", "Disturbance", "Noise")


class BuildError(RuntimeError):
    """A block could not be built (names the block and the cause)."""


def _check_layout() -> None:
    if not BLOCKS_DIR.is_dir() or not CORE_DIR.is_dir():
        raise BuildError(f"block sources not found under {ROOT} (expected blocks/ and "
                         "src/tmr_core/); install the project from its checkout with "
                         "'pip install -e .'")


def source_hash(name: str) -> str:
    """SHA-256 over the block script, the ``tmr_core`` sources and the PythonFMU version."""
    import pythonfmu

    h = hashlib.sha256()
    files = [BLOCKS_DIR / f"{name}.py"] + sorted(CORE_DIR.glob("*.py"))
    for f in files:
        h.update(f.name.encode())
        h.update(f.read_bytes())
    h.update(pythonfmu.__version__.encode())
    return h.hexdigest()


def stale(name: str, dest: Path = FMU_DIR) -> bool:
    """True if ``dest/<name>.fmu`` is missing or was built from other sources."""
    fmu = Path(dest) / f"{name}.fmu"
    if not fmu.is_file():
        return True
    try:
        with zipfile.ZipFile(fmu) as zf:
            built = zf.read(HASH_ENTRY).decode().strip()
    except (KeyError, zipfile.BadZipFile, OSError):
        return True
    return built != source_hash(name)


def _normalize(fmu: Path, digest: str) -> None:
    """Rewrite ``fmu`` with sorted entries, fixed time stamps and the source hash."""
    with zipfile.ZipFile(fmu) as zf:
        entries = {i.filename: zf.read(i) for i in zf.infolist()
                   if "__pycache__" not in i.filename and not i.filename.endswith("/")}
    entries[HASH_ENTRY] = (digest + "\n").encode()
    tmp = fmu.with_suffix(".tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        for name in sorted(entries):
            info = zipfile.ZipInfo(name, ZIP_TIME)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            zf.writestr(info, entries[name])
    tmp.replace(fmu)


def build(names=None, dest: Path = FMU_DIR, quiet: bool = False) -> list[Path]:
    """Build the named blocks (default: all) into ``dest``; return the FMU paths.

    Run this in a process that does not load the FMUs afterwards (see the module docstring).
    """
    from pythonfmu import FmuBuilder

    _check_layout()
    names = list(names or BLOCKS)
    unknown = [n for n in names if n not in BLOCKS]
    if unknown:
        raise BuildError(f"unknown block(s) {', '.join(unknown)}; the blocks are "
                         + ", ".join(BLOCKS))
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    built = []
    for name in names:
        script = BLOCKS_DIR / f"{name}.py"
        with tempfile.TemporaryDirectory(prefix=f"tmr_build_{name}_") as tmp:
            try:
                fmu = FmuBuilder.build_FMU(script, dest=tmp, project_files=[CORE_DIR])
            except Exception as exc:  # the builder raises bare exceptions of many kinds
                raise BuildError(f"building {name} from {script} failed: {exc}") from exc
            fmu = Path(fmu)
            if fmu.name != f"{name}.fmu":
                raise BuildError(f"{script}: the slave class must be named {name}, "
                                 f"PythonFMU built {fmu.name}")
            _normalize(fmu, source_hash(name))
            target = dest / fmu.name
            target.write_bytes(fmu.read_bytes())
        built.append(target)
        if not quiet:
            print(f"built {target} ({target.stat().st_size // 1024} KiB)")
    return built


def ensure_built(names=None, dest: Path = FMU_DIR, quiet: bool = False) -> list[str]:
    """Build, in a child process, the named FMUs that are missing or stale; return their names."""
    _check_layout()
    todo = [n for n in (names or BLOCKS) if n in BLOCKS and stale(n, dest)]
    if todo:
        cmd = [sys.executable, "-m", "tmr_cosim.build", "--dest", str(dest)]
        if quiet:
            cmd.append("--quiet")
        result = subprocess.run(cmd + todo, capture_output=quiet, text=True)
        if result.returncode != 0:
            raise BuildError(f"building {', '.join(todo)} failed"
                             + (f":\n{result.stderr.strip()}" if quiet else ""))
    return todo


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="build_fmus.py",
        description="Build the block FMUs (FMI 2.0 Co-Simulation, PythonFMU) from blocks/.")
    parser.add_argument("names", nargs="*", metavar="BLOCK",
                        help="blocks to build (default: all): " + ", ".join(BLOCKS))
    parser.add_argument("--dest", default=str(FMU_DIR), help="output folder (default: fmus/)")
    parser.add_argument("--quiet", action="store_true", help="print nothing on success")
    args = parser.parse_args(argv)
    try:
        build(args.names, Path(args.dest), quiet=args.quiet)
    except BuildError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
