"""Build the block FMUs from ``blocks/`` with PythonFMU, reproducibly, with the project's runtime.

Each ``blocks/<Name>.py`` becomes ``fmus/<Name>.fmu``: PythonFMU's builder packages the script
with the ``tmr_core`` package in its resources and writes the model description (our adapter's
``to_xml``); then the archive is finished here:

- ``binaries/linux64/<Name>.so`` is the project's runtime, tmr-fmi2 (:mod:`tmr_cosim.runtime`):
  its shim, with its core ``tmr_fmi2_core.so`` (CPython's stable ABI: any CPython 3.10 or
  later) and ``tmr_fmi2_python.txt`` (the building Python's libpython, which the shim tries
  first in a host without Python) beside it, compiled once per build; PythonFMU's ``win64``
  binary, which cannot do what the model description then declares, is left out.  Where the runtime cannot
  be compiled (no C compiler, no Python headers), the build says why in one line and keeps
  PythonFMU's stock binaries, and the model description drops the capabilities only tmr-fmi2
  has (``canInterpolateInputs``, ``canGetAndSetFMUstate``).  ``--runtime`` (or the environment
  variable ``TMR_FMI_RUNTIME``) chooses: ``auto`` (default), ``tmr``, ``stock``.
- ``resources/tmr_core/`` holds the math core twice: its Python source (what runs on any
  CPython, and with ``TMR_PURE_PYTHON=1``) and, where Cython and a C compiler are here, the
  same modules compiled for every CPython 3.10 or later found on this machine
  (:mod:`tmr_cosim.core_build`; ``plant.cpython-311-x86_64-linux-gnu.so`` beside
  ``plant.py``), compiled once per change of the core, not per block.
- ``resources/tmr_runtime.txt`` names the runtime inside; ``resources/tmr_source_hash.txt`` is a
  hash of the sources and the runtime, which :func:`stale` compares with the current ones.
- The model description loses PythonFMU's time stamp and gets a GUID derived from its content;
  the archive is written with sorted entries and a fixed time stamp.  A rebuild of unchanged
  sources gives the same bytes.

PythonFMU's builder imports every slave module into the building process and leaves it there:
never build and load FMUs in one process.  :func:`ensure_built` builds in a child process.
"""
from __future__ import annotations

import argparse
import hashlib
import os
import subprocess
import sys
import tempfile
import uuid
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

from . import locations, locking
from . import runtime as rt
from .blocks import BLOCKS
from .built import (CHECKSUM_ENTRY, HASH_ENTRY, RUNTIME_ENTRY, DamagedFMU,  # noqa: F401
                    build_record, python_record_of, runtime_of, verify)

BLOCKS_DIR = locations.blocks_dir()
CORE_DIR = locations.core_dir()
ZIP_TIME = (1980, 1, 1, 0, 0, 0)
#: the FMI 3.0 FMUs' folder, inside the FMU folder
FMI3_DIR = "fmi3"
#: --fmi-version: which FMUs a build writes
FMI_VERSIONS = {"2": ("2",), "3": ("3",), "both": ("2", "3")}


class BuildError(RuntimeError):
    """A block could not be built (names the block and the cause)."""


def _check_layout() -> None:
    missing = [str(d) for d in (BLOCKS_DIR, CORE_DIR) if not d.is_dir()]
    if missing:
        raise BuildError(f"the block sources are not installed ({', '.join(missing)} "
                         "missing): reinstall tmr-cosim")


def runtime_choice(choice: str | None = None) -> str:
    """``choice``, else ``$TMR_FMI_RUNTIME``, else ``auto``."""
    return choice or os.environ.get("TMR_FMI_RUNTIME") or "auto"


def source_hash(script: Path, plan: rt.Plan) -> str:
    """SHA-256 over the slave script, the ``tmr_core`` sources, the PythonFMU version and the
    runtime (its sources, compiler and Python, or the stock binary's version)."""
    import pythonfmu

    h = hashlib.sha256()
    for f in [Path(script)] + sorted(CORE_DIR.glob("*.py")):
        h.update(f.name.encode())
        h.update(f.read_bytes())
    h.update(pythonfmu.__version__.encode())
    h.update(plan.tag.encode())
    h.update(core_identity().encode())
    return h.hexdigest()


def core_identity() -> str:
    """What a build puts of the compiled core into the FMUs, for :func:`source_hash`:
    Cython's version, the compiler and the core's sources (``pure`` where Cython or a
    compiler is missing).  ``TMR_PURE_PYTHON=1`` chooses at run time, not here: the FMUs
    carry both."""
    from . import core_build

    try:
        return "compiled " + core_build.core_hash()
    except (ImportError, core_build.CoreUnavailable):
        return "pure"


def prepare_core(quiet: bool = False) -> dict:
    """``{FMU entry: bytes}`` of the compiled core for every CPython found (compiled first
    where the cache has none: it says so, and how long it took, on stderr, unless ``quiet``);
    ``{}`` where it cannot be compiled, said in one line (once: a missing compiler has been
    said by :func:`prepare_runtime`): the FMUs then carry the pure-Python core only."""
    from . import core_build

    try:
        sets = core_build.compiled_core(
            log=None if quiet else lambda text: print(text, file=sys.stderr))
    except core_build.CoreUnavailable as exc:
        if str(exc) != _no_compiler():
            print(f"note: the FMUs carry the pure-Python math core: {exc}", file=sys.stderr)
        return {}
    return {f"resources/tmr_core/{f.name}": f.read_bytes()
            for files in sets.values() for f in files}


def stale(name: str, dest: Path | None = None, plan: rt.Plan | None = None,
          version: str = "2") -> bool:
    """True if ``dest/<name>.fmu`` (FMI 3.0: ``dest/fmi3/<name>.fmu``) is missing or was built
    from other sources or runtime."""
    fmu = target(name, dest, version)
    if not fmu.is_file():
        return True
    built, fmi_version = build_record(fmu)
    if built is None or not fmi_version.startswith(version):  # damaged, foreign, or of the
        return True                                          # other standard: rebuilt
    source = locations.block_sources().get(name)
    return source is None or built != source_hash(source, plan or rt.plan(runtime_choice()))


def target(name: str, dest: Path | None = None, version: str = "2") -> Path:
    """Where block ``name``'s FMU of FMI ``version`` is built: ``dest/<name>.fmu`` or
    ``dest/fmi3/<name>.fmu``."""
    return Path(dest or locations.fmu_dir()) / (FMI3_DIR if version == "3" else "") / \
        f"{name}.fmu"


def finish_model_description(xml: bytes, plan: rt.Plan) -> bytes:
    """The model description as the FMU carries it: no time stamp, the generation tool with
    the runtime, the capabilities the runtime has, and a GUID derived from the content."""
    import pythonfmu

    root = ET.fromstring(xml)
    root.attrib.pop("generationDateAndTime", None)
    inside = rt.NAME if plan.kind == "tmr" else "its stock binary"
    root.set("generationTool", f"PythonFMU {pythonfmu.__version__} with {inside}")
    if plan.kind == "stock":  # what PythonFMU 0.7.0's binary cannot do
        cs = root.find("CoSimulation")
        cs.set("canInterpolateInputs", "false")
        cs.set("canGetAndSetFMUstate", "false")
    ET.indent(root, space="  ")
    root.set("guid", "")
    digest = hashlib.sha256(ET.tostring(root, encoding="utf-8")).digest()
    root.set("guid", "{%s}" % uuid.UUID(bytes=digest[:16], version=5))
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"


def _finish(fmu: Path, digest: str, plan: rt.Plan, library: dict | None,
            core: dict | None = None) -> dict:
    """The entries of ``fmu`` as described in the module docstring (``{name: bytes}``, the
    checksums not yet in).  ``library``: the runtime's ``{"shim": bytes, "core": bytes, ...}``,
    or None to keep PythonFMU's binaries; ``core``: the compiled math core's entries
    (:func:`prepare_core`)."""
    with zipfile.ZipFile(fmu) as zf:
        entries = {i.filename: zf.read(i) for i in zf.infolist()
                   if "__pycache__" not in i.filename and not i.filename.endswith("/")
                   and not i.filename.endswith((".so", ".pxd")) or
                   i.filename.startswith("binaries/")}
    entries.update(core or {})
    if library is not None:
        for name in [n for n in entries if n.startswith("binaries/")]:
            if name.startswith("binaries/linux64/") and name.endswith(".so"):
                entries[name] = library["shim"]
            else:
                del entries[name]
        entries[f"binaries/linux64/{rt.CORE_FILE}"] = library["core"]
        entries[f"binaries/linux64/{rt.PYTHON_RECORD}"] = rt.python_record()
    entries["modelDescription.xml"] = finish_model_description(entries["modelDescription.xml"],
                                                               plan)
    entries[HASH_ENTRY] = (digest + "\n").encode()
    entries[RUNTIME_ENTRY] = ((rt.NAME if plan.kind == "tmr" else plan.tag) + "\n").encode()
    return entries


def _write(fmu: Path, entries: dict) -> Path:
    """``fmu`` written from ``entries`` with their checksums, sorted, with a fixed time stamp,
    through a temporary file beside it."""
    entries = dict(entries)
    entries.pop(CHECKSUM_ENTRY, None)
    entries[CHECKSUM_ENTRY] = "".join(
        f"{hashlib.sha256(entries[n]).hexdigest()}  {n}\n" for n in sorted(entries)).encode()
    tmp = locking.temporary_name(fmu)  # its own: another process may write the same FMU
    try:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
            for name in sorted(entries):
                info = zipfile.ZipInfo(name, ZIP_TIME)
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = 0o644 << 16
                zf.writestr(info, entries[name])
        tmp.replace(fmu)
    finally:
        tmp.unlink(missing_ok=True)
    return fmu


def build_script(script: Path, dest: Path, plan: rt.Plan, library: dict | None,
                 name: str | None = None, core: dict | None = None,
                 versions: tuple = ("2",), **options) -> list:
    """Build one slave script into ``dest`` with the runtime of ``plan``; return the FMUs:
    the FMI 2.0 one in ``dest`` and (``"3"`` in ``versions``) the FMI 3.0 one in
    ``dest/fmi3`` (:mod:`tmr_cosim.fmi3_export`).

    ``options``: PythonFMU's model options (``canInterpolateInputs=True``, ...), for slaves that
    do not write their own ``CoSimulation`` attributes as the blocks do.
    """
    from pythonfmu import FmuBuilder

    script = Path(script)
    with tempfile.TemporaryDirectory(prefix=f"tmr_build_{script.stem}_") as tmp:
        try:
            fmu = FmuBuilder.build_FMU(script, dest=tmp, project_files=[CORE_DIR], **options)
        except Exception as exc:  # the builder raises bare exceptions of many kinds
            raise BuildError(f"building {script.stem} from {script} failed: {exc}") from exc
        fmu = Path(fmu)
        if name and fmu.name != f"{name}.fmu":
            raise BuildError(f"{script}: the slave class must be named {name}, "
                             f"PythonFMU built {fmu.name}")
        entries = _finish(fmu, source_hash(script, plan), plan, library, core)
    targets = []
    if "2" in versions:
        targets.append(_write(Path(dest) / fmu.name, entries))
    if "3" in versions:
        from . import fmi3_export

        if library is None:
            raise BuildError(f"{script.stem}: an FMI 3.0 FMU needs tmr-fmi3, which is built "
                             "with the project's runtime (a C compiler; not --runtime stock)")
        try:
            entries3 = fmi3_export.entries(entries, library["shim3"], rt.NAME, rt.NAME3)
        except fmi3_export.ExportError as exc:
            raise BuildError(f"{script}: {exc}") from None
        (Path(dest) / FMI3_DIR).mkdir(exist_ok=True)
        targets.append(_write(Path(dest) / FMI3_DIR / fmu.name, entries3))
    return targets


def prepare_runtime(choice: str | None = None):
    """``(plan, {"shim": bytes, "core": bytes} or None)`` for a build: compiles tmr-fmi2 where
    it can, and says in one line (on stderr) why not where ``auto`` falls back to PythonFMU's
    binary."""
    choice = runtime_choice(choice)
    plan = rt.plan(choice)
    library = None
    if plan.kind == "tmr":
        with tempfile.TemporaryDirectory(prefix="tmr_fmi2_build_") as tmp:
            try:
                built = rt.compile_runtime(Path(tmp))
                library = {part: path.read_bytes() for part, path in built.items()}
            except rt.RuntimeUnavailable as exc:
                if choice == "tmr":
                    raise
                plan = rt.Plan("stock", rt.plan("stock").tag, str(exc))
    if plan.kind == "stock" and choice == "auto":
        same = "; the math core stays pure Python, for the same reason" \
            if plan.reason == _no_compiler() else ""
        print(f"note: the FMUs carry PythonFMU's stock binary, not tmr-fmi2: {plan.reason}"
              f"{same}", file=sys.stderr)
    return plan, library


def _no_compiler() -> str:
    """The compiler finder's complaint, or "" where there is a compiler."""
    try:
        rt.compiler()
    except rt.RuntimeUnavailable as exc:
        return str(exc)
    return ""


def build(names=None, dest: Path | None = None, quiet: bool = False,
          runtime: str | None = None, fmi_version: str = "2") -> list[Path]:
    """Build the named blocks (default: all) into ``dest`` (default:
    :func:`tmr_cosim.locations.fmu_dir`); return the FMU paths.

    Run this in a process that does not load the FMUs afterwards (see the module docstring).
    """
    _check_layout()
    sources = locations.block_sources()
    names = list(names or locations.block_names())
    unknown = [n for n in names if n not in sources]
    if unknown:
        raise BuildError(f"unknown block(s) {', '.join(unknown)}; the blocks are "
                         + ", ".join(locations.block_names()))
    try:
        plan, library = prepare_runtime(runtime)
    except (rt.RuntimeUnavailable, ValueError) as exc:
        raise BuildError(str(exc)) from None
    dest = Path(dest or locations.fmu_dir())
    dest.mkdir(parents=True, exist_ok=True)
    if fmi_version not in FMI_VERSIONS:
        raise BuildError(f"fmi_version {fmi_version!r} is not one of "
                         + ", ".join(FMI_VERSIONS))
    core = prepare_core(quiet)
    built = []
    with locking.exclusive(dest, _waiting(dest, quiet)):  # one build in a folder at a time
        for name in names:
            for target in build_script(sources[name], dest, plan, library, name, core,
                                       FMI_VERSIONS[fmi_version]):
                built.append(target)
                if not quiet:
                    print(f"built {target} ({target.stat().st_size // 1024} KiB, "
                          f"{runtime_of(target)})")
    return built


def _waiting(dest: Path, quiet: bool):
    def say():
        if not quiet:
            print(f"waiting for another build of the FMUs in {dest} ...", file=sys.stderr)
    return say


def _to_build(names, dest: Path, plan, versions) -> list[str]:
    """The named blocks (default: all) whose FMU of a version in ``versions`` is missing or
    stale; a foreign FMU in a block's place is refused, not replaced."""
    known = locations.block_names()
    todo = [n for n in (names or known)
            if n in known and any(stale(n, dest, plan, v) for v in versions)]
    for n in todo:
        for v in versions:
            fmu = target(n, dest, v)
            if fmu.is_file() and build_record(fmu)[0] == "":
                raise BuildError(f"{fmu} is not an FMU this project built (another tool's "
                                 f"{build_record(fmu)[1] or '?'} FMU, no build record): not "
                                 f"replaced by the build of block {n}; move it away, or give "
                                 "it to the scenario by its path")
    return todo


def ensure_built(names=None, dest: Path | None = None, quiet: bool = False,
                 runtime: str | None = None, fmi_version: str = "2") -> list[str]:
    """Build, in a child process, the named FMUs (of ``fmi_version``: 2, 3 or both) that are
    missing or stale; return their names.  Of several processes that find the same FMUs
    stale, one builds them (the folder's lock, :mod:`tmr_cosim.locking`) and the others wait
    and use its FMUs."""
    _check_layout()
    dest = Path(dest or locations.fmu_dir())
    if dest.exists() and not dest.is_dir():
        raise BuildError(f"the FMU folder {dest} is a file, not a folder (from --fmu-dir or "
                         "TMR_FMU_DIR): give a folder")
    try:
        plan = rt.plan(runtime_choice(runtime))
    except (rt.RuntimeUnavailable, ValueError) as exc:
        raise BuildError(str(exc)) from None
    versions = FMI_VERSIONS.get(fmi_version, ("2",))
    if not _to_build(names, dest, plan, versions):
        return []
    try:
        dest.mkdir(parents=True, exist_ok=True)
        with locking.exclusive(dest, _waiting(dest, quiet)):
            todo = _to_build(names, dest, plan, versions)  # another build may have done it
            if todo:
                _build_in_child(todo, dest, quiet, runtime, fmi_version)
    except OSError as exc:
        from .outdir import file_error

        raise BuildError(f"cannot build into {dest}: {file_error(exc)}") from None
    return todo


def _build_in_child(todo, dest: Path, quiet: bool, runtime, fmi_version: str) -> None:
    """The build of ``todo`` in a child process.  Its lines (one per FMU, and the math core's
    compilation for each Python, which takes minutes the first time) are shown as they come,
    on stderr, where ``quiet`` is False or the command line speaks (``tmr-cosim run`` on a
    fresh clone was silent for minutes); the API's ``quiet=True`` shows nothing."""
    from .outdir import WORDS

    show = not quiet or WORDS["cli"]
    cmd = [sys.executable, "-u", "-m", "tmr_cosim.build", "--dest", str(dest),
           "--runtime", runtime_choice(runtime), "--fmi-version", fmi_version]
    if not show:
        cmd.append("--quiet")
    if show:
        print(f"building {', '.join(todo)} (missing or stale; FMI {fmi_version}) into {dest} "
              "...", file=sys.stderr, flush=True)
    proc = subprocess.Popen(cmd + todo, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, env=locking.child_env(dest))
    said = []
    with proc:
        for line in proc.stdout:
            said.append(line.rstrip("\n"))
            if show and not line.startswith("error: "):
                print(line, end="", file=sys.stderr, flush=True)
    if proc.returncode != 0:
        errors = [ln[len("error: "):] for ln in said if ln.startswith("error: ")]
        raise BuildError(f"building {', '.join(todo)} failed"
                         + (f": {errors[-1]}" if errors else ":\n" + "\n".join(said).strip()))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="build_fmus.py",
        description="Build the block FMUs (FMI 2.0 and 3.0, PythonFMU; each one FMU with "
                    "both Co-Simulation and Model Exchange, TrackMotors Co-Simulation only) "
                    "from blocks/.")
    parser.add_argument("names", nargs="*", metavar="BLOCK",
                        help="blocks to build (default: all, the paper's and yours): "
                             + ", ".join(BLOCKS))
    parser.add_argument("--dest", "--fmu-dir", help="output folder (default: fmus/ of the "
                        "checkout, else $TMR_FMU_DIR or the per-user cache)")
    parser.add_argument("--quiet", action="store_true", help="print nothing on success")
    parser.add_argument("--runtime", choices=rt.CHOICES, default=None,
                        help="the FMI runtime inside the FMUs: tmr (the project's tmr-fmi2), "
                             "stock (PythonFMU's binary) or auto (tmr where a C compiler is "
                             "found; default, or $TMR_FMI_RUNTIME)")
    parser.add_argument("--fmi-version", choices=list(FMI_VERSIONS), default="2",
                        help="FMI 2.0 FMUs (2, the default), FMI 3.0 FMUs (3, into the fmi3/ "
                             "folder of the output folder) or both")
    args = parser.parse_args(argv)
    try:
        build(args.names, Path(args.dest) if args.dest else None, quiet=args.quiet,
              runtime=args.runtime, fmi_version=args.fmi_version)
    except BuildError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:  # a folder that cannot be written: the file and why, one line
        from .outdir import file_error

        print(f"error: {file_error(exc)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
