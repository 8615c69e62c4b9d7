"""The math core compiled from its own Python source (docs/speed.md, "The compiled core").

:func:`compiled_core` runs Cython once on the core's modules (:data:`MODULES`: the pure math,
stateless, importing nothing but each other and the standard library) into C, then compiles
that C with gcc for every CPython 3.10 or later found on this machine (:func:`pythons`: the one
running, ``python3.X`` on ``PATH``, pyenv's), into extension modules named for their Python
(``plant.cpython-311-x86_64-linux-gnu.so``; ``TMR_CORE_PYTHONS`` narrows the choice, see
:func:`pythons`).  Everything is cached in the per-user cache
(``$TMR_CACHE_DIR/core/<hash>/``, a private folder), keyed by the sources, Cython's version and
the flags, and each file is checked against the SHA-256 recorded when it was made before it is
used; a damaged or foreign file is rebuilt.

No ``-ffast-math`` and no FMA contraction (``-ffp-contract=off``): every operation rounds as
Python's does, and the compiled core gives the pure one's bits (tests/test_core_compiled.py).
Where Cython or a C compiler is missing, :func:`compiled_core` says why and the FMUs carry the
pure Python core only, which every FMU carries anyway: it is what runs on a CPython the FMU
has no compiled modules for, and wherever ``TMR_PURE_PYTHON=1`` is set.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from . import locations, locking
from .private import is_private, private_dir

from tmr_core import COMPILED as MODULES  # noqa: E402 (the adapters, which subclass PythonFMU's
#                                           classes and hold per-FMU state, stay Python)
#: how every module is compiled: Python's own -fwrapv and -fno-strict-aliasing, and no FMA
FLAGS = ("-O2", "-fPIC", "-shared", "-fwrapv", "-fno-strict-aliasing", "-ffp-contract=off",
         "-fno-fast-math", "-DNDEBUG")
#: Cython's directives: ``cpow`` keeps ``x ** a`` of doubles a C ``pow`` (the core raises
#: only positive bases to fractional powers: ``sig``), which is what Python's float power
#: calls; ``cdivision``: a division is C's (the equations run without the GIL, in the blocks'
#: C kernels, where no exception can be raised; a division by zero, which only parameters the
#: checks refuse can cause, gives inf or NaN, which the blocks' non-finite checks catch, where
#: the pure core raises ZeroDivisionError; the core divides no integers); the rest are
#: Cython's defaults
DIRECTIVES = {"language_level": 3, "cpow": True, "cdivision": True}
PYTHON_MIN = (3, 10)
MANIFEST = "sha256.txt"


class CoreUnavailable(RuntimeError):
    """The core cannot be compiled here (no Cython, no C compiler, no Python headers)."""


@dataclass(frozen=True)
class Python:
    exe: str
    version: tuple
    include: str
    suffix: str  # the extension modules' file suffix, e.g. .cpython-311-x86_64-linux-gnu.so

    @property
    def tag(self) -> str:
        return f"cp{self.version[0]}{self.version[1]}"


_QUERY = ("import sys, sysconfig; print(sys.implementation.name, sys.version_info[0], "
          "sys.version_info[1], sysconfig.get_paths()['include'], "
          "sysconfig.get_config_var('EXT_SUFFIX'))")


def _candidates() -> list[str]:
    found = [sys.executable]
    for minor in range(PYTHON_MIN[1], 14):
        exe = shutil.which(f"python3.{minor}")
        if exe:
            found.append(exe)
    pyenv = Path(os.environ.get("PYENV_ROOT", Path.home() / ".pyenv")) / "versions"
    for folder in sorted(pyenv.glob("3.*")) if pyenv.is_dir() else ():
        found += [str(p) for p in sorted(folder.glob("bin/python3.*"))
                  if p.name.replace("python", "").replace(".", "").isdigit()]
    return list(dict.fromkeys(found))


def pythons() -> list[Python]:
    """Every CPython 3.10 or later on this machine that has its headers, one per version;
    ``TMR_CORE_PYTHONS`` narrows the choice: ``this`` (the running one only) or versions
    (``3.11,3.13``)."""
    chosen = os.environ.get("TMR_CORE_PYTHONS", "all").strip() or "all"
    wanted = None if chosen == "all" else {f"{sys.version_info[0]}.{sys.version_info[1]}"} \
        if chosen == "this" else {v.strip() for v in chosen.split(",")}
    out = {}
    for exe in _candidates() if chosen != "this" else [sys.executable]:
        try:
            r = subprocess.run([exe, "-c", _QUERY], capture_output=True, text=True, timeout=30,
                               env={k: v for k, v in os.environ.items()
                                    if not k.startswith("PYTHON")})
        except (OSError, subprocess.SubprocessError):
            continue
        parts = r.stdout.split()
        if r.returncode != 0 or len(parts) != 5 or parts[0] != "cpython":
            continue
        version = (int(parts[1]), int(parts[2]))
        if wanted is not None and f"{version[0]}.{version[1]}" not in wanted:
            continue
        if version >= PYTHON_MIN and (Path(parts[3]) / "Python.h").is_file() and \
                parts[4] not in {p.suffix for p in out.values()}:
            out.setdefault(version, Python(exe, version, parts[3], parts[4]))
    return [out[v] for v in sorted(out)]


#: the header of the contract between the blocks' C kernels and the runtime (kernels.py
#: includes it through kernel_abi.pxd), in tmr_cosim/runtime/
KERNEL_HEADER = "tmr_kernel.h"


def _sources() -> dict:
    """``{file name: bytes}`` of what the compiled core is made from: the modules, the
    ``.pxd`` files that tell Cython what one module calls of another, and the kernels'
    header."""
    from .runtime import HERE

    core = locations.core_dir()
    names = [f"{m}.py" for m in MODULES] + sorted(p.name for p in core.glob("*.pxd"))
    out = {name: (core / name).read_bytes() for name in names}
    out[KERNEL_HEADER] = (HERE / KERNEL_HEADER).read_bytes()
    return out


def _compiler() -> list[str]:
    """The runtime's C compiler (:func:`tmr_cosim.runtime.compiler`); CoreUnavailable if none."""
    from . import runtime

    try:
        return runtime.compiler()
    except runtime.RuntimeUnavailable as exc:
        raise CoreUnavailable(str(exc)) from None


def core_hash(cc: list[str] | None = None) -> str:
    """The identity of a compiled core: the sources, Cython's version, the compiler and the
    flags."""
    import Cython

    cc = " ".join(cc or _compiler())
    h = hashlib.sha256(f"Cython {Cython.__version__} {cc} {' '.join(_flags())} "
                       f"{DIRECTIVES}".encode())
    for name, data in _sources().items():
        h.update(name.encode() + b"\0" + data)
    return h.hexdigest()[:20]


def _cache() -> Path:
    """The compiled cores' private folder (:func:`tmr_cosim.private.private_dir`)."""
    try:
        return private_dir(locations.cache_dir() / "core")
    except OSError as exc:
        raise CoreUnavailable(str(exc)) from None


def _cythonize(folder: Path) -> dict:
    """The C source of every module (``{module: path}``), made once per hash, from a copy of
    the sources laid out as the package (so that ``cimport tmr_core.mathfn`` finds its
    ``.pxd``)."""
    import contextlib
    import io

    from Cython.Compiler.Main import CompilationOptions, compile_single

    c_dir = folder / "c"
    package = c_dir / "tmr_core"
    package.mkdir(parents=True, exist_ok=True)
    (package / "__init__.py").write_text("")
    for name, data in _sources().items():
        (c_dir / name if name == KERNEL_HEADER else package / name).write_bytes(data)
    out = {}
    for name in MODULES:
        target = c_dir / f"{name}.c"
        if not target.is_file():
            options = CompilationOptions(language_level=3, output_file=str(target),
                                         compiler_directives=DIRECTIVES,
                                         include_path=[str(c_dir)])
            said = io.StringIO()  # Cython's warnings (on its own generated code) kept quiet
            with contextlib.redirect_stderr(said), contextlib.redirect_stdout(said):
                result = compile_single(str(package / f"{name}.py"), options,
                                        full_module_name=f"tmr_core.{name}")
            if result.num_errors:
                first = next((ln for ln in said.getvalue().splitlines() if ln.strip()), "")
                raise CoreUnavailable(f"Cython could not compile tmr_core/{name}.py: {first}")
        out[name] = target
    return out


def _flags() -> list:
    """:data:`FLAGS`, and ``TMR_CORE_EXTRA_CFLAGS`` after them (for the tests, which show
    that the bit-for-bit comparison catches FMA contraction: ``-ffp-contract=fast``)."""
    return list(FLAGS) + os.environ.get("TMR_CORE_EXTRA_CFLAGS", "").split()


def _compile(c_files: dict, py: Python, dest: Path, cc: list[str]) -> None:
    """Every module's C compiled for ``py`` into ``dest``, in parallel, with the manifest."""
    from concurrent.futures import ThreadPoolExecutor

    dest.mkdir(parents=True, exist_ok=True)

    def one(item):
        name, c = item
        target = dest / f"{name}{py.suffix}"
        tmp = locking.temporary_name(target)
        r = subprocess.run(cc + _flags() + [f"-I{py.include}", f"-I{c.parent}", "-o",
                                             str(tmp), str(c), "-lm"],
                           capture_output=True, text=True)
        if r.returncode != 0:
            first = next((ln for ln in r.stderr.splitlines() if "error" in ln), r.stderr[:200])
            raise CoreUnavailable(f"compiling tmr_core/{name} for Python "
                                  f"{py.version[0]}.{py.version[1]} failed: {first}")
        tmp.replace(target)
        return f"{hashlib.sha256(target.read_bytes()).hexdigest()}  {target.name}\n"

    with ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
        lines = list(pool.map(one, c_files.items()))
    (dest / MANIFEST).write_text("".join(lines))


def verified(dest: Path) -> list[Path]:
    """The extension modules of one compiled set, each checked against its recorded SHA-256;
    [] where the set is missing, incomplete or damaged."""
    try:
        lines = (dest / MANIFEST).read_text().splitlines()
    except OSError:
        return []
    files = []
    for line in lines:
        digest, _, name = line.partition("  ")
        path = dest / name
        try:
            if hashlib.sha256(path.read_bytes()).hexdigest() != digest:
                return []
        except OSError:
            return []
        files.append(path)
    return files if len(files) == len(MODULES) else []


def compiled_core(quiet: bool = True, log=None) -> dict:
    """``{Python: [extension module paths]}`` of the compiled core for every CPython found,
    compiled where the cache has no verified set; :class:`CoreUnavailable` where it cannot be
    compiled.  ``log``: told what is compiled and how long it took."""
    try:
        import Cython  # noqa: F401
    except ImportError:
        raise CoreUnavailable("Cython is not installed (pip install cython)") from None
    cc = _compiler()
    folder = _cache() / core_hash(cc)
    try:
        folder.mkdir(exist_ok=True)
    except OSError as exc:
        raise CoreUnavailable(f"cannot write the compiled core's cache {folder}: "
                              f"{exc.strerror}") from None
    with locking.exclusive(folder, log and (lambda: log("waiting for another compilation of "
                                                        "the math core ..."))):
        return _compiled_sets(folder, cc, log)


def _compiled_sets(folder: Path, cc: list[str], log) -> dict:
    out, c_files = {}, None
    for py in pythons():
        dest = folder / py.tag
        files = verified(dest)
        if not files:
            t0 = time.perf_counter()
            if log:
                log(f"compiling the math core (Cython) for Python {py.version[0]}."
                    f"{py.version[1]}, once per change of its sources: about 10 to 20 s ...")
            c_files = c_files or _cythonize(folder)
            _compile(c_files, py, dest, cc)
            files = verified(dest)
            if log:
                log(f"compiled the math core for Python {py.version[0]}.{py.version[1]} in "
                    f"{time.perf_counter() - t0:.1f} s")
        if files:
            out[py] = files
    if not out:
        raise CoreUnavailable("no CPython 3.10 or later with its headers was found")
    return out


def for_this_python() -> Path | None:
    """The folder of the verified compiled core for the running Python, where the cache has
    it (the master's own reference models use it); None otherwise, or where Cython is not
    installed (its version is part of the key)."""
    try:  # looks only: makes no folder
        folder = locations.cache_dir() / "core" / core_hash()
    except (ImportError, OSError, CoreUnavailable):
        return None
    if not is_private(folder.parent):
        return None  # what is in it is not trusted (private.private_dir)
    tag = f"cp{sys.version_info[0]}{sys.version_info[1]}"
    return folder / tag if verified(folder / tag) else None
