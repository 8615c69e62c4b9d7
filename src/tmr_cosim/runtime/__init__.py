"""tmr-fmi2, this project's FMI 2.0 Co-Simulation runtime for the Python slaves.

The runtime is two shared libraries that every FMU carries in ``binaries/linux64/``:

- the shim (``tmr_fmi2_shim.c``), copied in as ``<modelIdentifier>.so``: the library the host
  loads.  It refers to no Python symbol, finds the process's CPython or starts one (see the C
  file's header), then loads the core;
- the core (``tmr_fmi2_core.c`` with the embedded ``loader.py``), ``tmr_fmi2_core.so``: the FMI
  functions, built on CPython's stable ABI, so one file serves CPython 3.10 and later.

:func:`compile_runtime` compiles both with the machine's C compiler (the core against the
running Python's headers) and :mod:`tmr_cosim.build` copies them into every FMU, in place of
PythonFMU's stock binary, with ``tmr_fmi2_python.txt`` naming the shared libpython of the
building Python (the first one the shim tries where the process has no Python).

Where no compiler (or no Python headers) is found, :func:`plan` says why in one line and the
build falls back to PythonFMU's stock binary.

The master's stepping kernel (``stepper.c``, the extension module ``_tmr_stepper``) is compiled
here too, on first use, into a private cache folder (``$TMR_CACHE_DIR``, else
``$XDG_CACHE_HOME`` or ``~/.cache``, ``/tmr-cosim/stepper``: mode 0700, refused where it is a
link, another user's or writable by others; the library is loaded only if it has the SHA-256
recorded when it was compiled, else it is compiled again); :func:`stepper` returns it, or
``None`` where it cannot be built (the master then steps in Python, to the same bits).  ``TMR_STEPPER=0`` turns it off.
"""
from __future__ import annotations

import hashlib
import importlib.util
import os
import re
import shlex
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from dataclasses import dataclass
from pathlib import Path

HERE = Path(__file__).resolve().parent
SOURCES = ("tmr_fmi2_shim.c", "tmr_fmi2_python.c", "tmr_selfcheck.c", "tmr_fmi2_core.c",
           "tmr_fmi2_calls.c", "tmr_fmi2_python_calls.c", "tmr_fmi2_life.c", "tmr_fmi2_live.c",
           "tmr_fmi2_slave.c", "tmr_fmi2_log.c", "tmr_fmi2_values.c", "tmr_fmi2_states.c",
           "tmr_fmi2_cs.c", "tmr_fmi2_kernel.c", "tmr_fmi2_me.c", "tmr_fmi3_shim.c",
           "tmr_fmi3_me.c", "tmr_fmi3_core.c", "tmr_core_api.h", "tmr_kernel.h", "tmr_text.h",
           "fmi2_abi.h", "fmi3_abi.h", "loader.py")
#: the stepping kernel's sources (stepper.c includes the others)
STEPPER_SOURCES = ("stepper.c", "tmr_ode.c", "tmr_row.c", "tmr_plan.h")
#: bumped whenever the runtime's behaviour changes
VERSION = "2.5"
NAME = f"tmr-fmi2 {VERSION}"
#: the FMI 3.0 FMUs' runtime: the same core, tmr_fmi3_shim.c as the library the host loads
NAME3 = f"tmr-fmi3 {VERSION}"
#: the oldest CPython the core's stable ABI serves, and the newest the FMUs are tested with
PYTHON_MIN, PYTHON_TESTED = (3, 10), (3, 13)
#: what the FMUs say about the Pythons they run on
PYTHONS = (f"CPython {PYTHON_MIN[0]}.{PYTHON_MIN[1]} or later, stable ABI (tested "
           f"{PYTHON_MIN[0]}.{PYTHON_MIN[1]} to {PYTHON_TESTED[0]}.{PYTHON_TESTED[1]})")
CORE_FILE = "tmr_fmi2_core.so"
PYTHON_RECORD = "tmr_fmi2_python.txt"
LIMITED_API = "0x030A0000"
#: what ``resources/tmr_runtime.txt`` of an FMU says when it carries PythonFMU's binary
STOCK = "pythonfmu-stock"
CHOICES = ("auto", "tmr", "stock")
CFLAGS = ("-std=gnu11", "-O2", "-fPIC", "-shared", "-fvisibility=hidden", "-Wall", "-Wextra")


def plan_declarations(section: str) -> str:
    """What cffi reads of tmr_plan.h: the plain C declarations between ``/* TMR_<section>_BEGIN
    */`` and ``/* TMR_<section>_END */`` ("PLAN": the step plan, "ODE": the one ODE), comments
    removed."""
    text = (HERE / "tmr_plan.h").read_text()
    body = text.split(f"/* TMR_{section}_BEGIN */", 1)[1].split(f"/* TMR_{section}_END */", 1)[0]
    return re.sub(r"/\*.*?\*/", "", body, flags=re.S)


class RuntimeUnavailable(RuntimeError):
    """The runtime cannot be compiled here (the message says why, in one line)."""


@dataclass(frozen=True)
class Plan:
    """What a build will put into the FMUs: ``kind`` is ``"tmr"`` or ``"stock"``; ``tag`` goes
    into the source hash (so a change of runtime rebuilds the FMUs); ``reason`` says why the
    stock binary is used, if it is."""

    kind: str
    tag: str
    reason: str = ""


def compiler() -> list[str]:
    """The C compiler command: ``$CC``, else the one Python was built with, else ``cc``/``gcc``."""
    candidates = [os.environ.get("CC", ""), sysconfig.get_config_var("CC") or "", "cc", "gcc"]
    for cand in candidates:
        words = shlex.split(cand)
        if words and shutil.which(words[0]):
            return words
    raise RuntimeUnavailable("no C compiler found (tried $CC, Python's CC, cc, gcc)")


def _include_dir() -> Path:
    inc = Path(sysconfig.get_paths()["include"])
    if not (inc / "Python.h").is_file():
        raise RuntimeUnavailable(f"Python's headers are not installed (no {inc / 'Python.h'})")
    return inc


def _compiler_version(cc: list[str]) -> str:
    try:
        out = subprocess.run(cc + ["--version"], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise RuntimeUnavailable(f"the C compiler {cc[0]} does not run: {exc}") from None
    return (out.stdout.splitlines() or [""])[0]


def source_digest(cc: list[str] | None = None) -> str:
    """SHA-256 over the runtime's sources, its version, the Python version, the compiler and
    the flags: what decides the library's bytes."""
    cc = cc or compiler()
    h = hashlib.sha256()
    for name in SOURCES:
        h.update(name.encode())
        h.update((HERE / name).read_bytes())
    for part in (VERSION, sys.version.split()[0], " ".join(cc), _compiler_version(cc),
                 " ".join(CFLAGS)):
        h.update(part.encode())
    return h.hexdigest()


def plan(choice: str = "auto") -> Plan:
    """What a build with runtime ``choice`` (``auto``, ``tmr`` or ``stock``) will use.

    ``auto`` takes the project's runtime where it can be compiled and PythonFMU's stock binary
    otherwise; ``tmr`` raises :class:`RuntimeUnavailable` where it cannot.
    """
    if choice not in CHOICES:
        raise ValueError(f"runtime {choice!r} is not one of {', '.join(CHOICES)}")
    import pythonfmu

    stock = f"{STOCK} {pythonfmu.__version__}"
    if choice == "stock":
        return Plan("stock", stock, "PythonFMU's stock binary was asked for")
    try:
        if sys.platform != "linux":
            raise RuntimeUnavailable(f"the runtime is built for linux64 only, not {sys.platform}")
        cc = compiler()
        _include_dir()
        return Plan("tmr", f"{NAME} {source_digest(cc)}")
    except RuntimeUnavailable as exc:
        if choice == "tmr":
            raise
        return Plan("stock", stock, str(exc))


def _c_string(text: str) -> str:
    """``text`` as a C string literal, one source line per line of text."""
    out = []
    for line in text.encode("utf-8").splitlines(keepends=True):
        chars = []
        for b in line:
            c = chr(b)
            if c in '\\"':
                chars.append("\\" + c)
            elif c == "\n":
                chars.append("\\n")
            elif 32 <= b < 127:
                chars.append(c)
            else:
                chars.append(f"\\{b:03o}")
        out.append('"' + "".join(chars) + '"')
    return "\n".join(out) or '""'


def _compile(folder: Path, source: str, out_name: str, what: str, label: str, flags,
             libs, python: bool = True) -> Path:
    """Compile ``folder/source`` into ``folder/out_name`` (a shared library) with the machine's
    compiler, :data:`CFLAGS` and (``python``) Python's headers.  Relative names: the temporary
    folder's name must not end up in the library.  Raises :class:`RuntimeUnavailable` with the
    compiler's first error line; warnings are printed on stderr under ``label``."""
    include = [f"-I{_include_dir()}"] if python else []
    cmd = compiler() + list(CFLAGS) + [*include, *flags, "-o", out_name, source, *libs]
    out = folder / out_name
    try:
        result = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=folder)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise RuntimeUnavailable(f"compiling {what} failed: {exc}") from None
    if result.returncode != 0 or not out.is_file():
        lines = [ln for ln in result.stderr.splitlines() if "error" in ln] or \
            result.stderr.splitlines() or ["no output"]
        raise RuntimeUnavailable(f"compiling {what} failed: {lines[0].strip()}")
    if result.stderr.strip():
        # the sources compile without warnings here; say so if another compiler disagrees
        print(f"{label}: compiler warnings:\n{result.stderr.strip()}", file=sys.stderr)
    return out


def building_libpython() -> str:
    """The shared libpython of the running Python (a venv's is its base's), or ``""`` where
    it is linked statically."""
    if not sysconfig.get_config_var("Py_ENABLE_SHARED"):
        return ""
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    for name in (sysconfig.get_config_var("INSTSONAME"), sysconfig.get_config_var("LDLIBRARY")):
        if name and (Path(libdir) / name).is_file():
            return str(Path(libdir) / name)
    return ""


def host_settings() -> dict:
    """What a host *may* set for these FMUs: ``TMR_FMI2_PYTHON``, this interpreter's shared
    libpython, to make FMUs run on this Python in a process that has none (without it they take
    the Python they were built with, else one they find).  Empty where this Python has no
    shared libpython.  Nothing is needed: the FMUs find a Python themselves."""
    lib = building_libpython()
    return {"TMR_FMI2_PYTHON": lib} if lib else {}


def python_record() -> bytes:
    """``tmr_fmi2_python.txt``: the libpython the shim tries first in a process without one."""
    return (f"# the Python this FMU was built with (tmr-fmi2 {VERSION}); the FMU runs on "
            f"{PYTHONS}\nversion={sys.version.split()[0]}\n"
            f"library={building_libpython()}\n").encode()


def write_loader_header(folder: Path) -> Path:
    """``loader_source.h`` in ``folder``: loader.py as a C string and its digest (the key under
    which the process keeps one loader module per loader version)."""
    loader = (HERE / "loader.py").read_bytes()
    digest = hashlib.sha256(loader).hexdigest()[:16]
    out = Path(folder) / "loader_source.h"
    out.write_text("/* generated from loader.py by tmr_cosim.runtime.write_loader_header */\n"
                   f"#define TMR_LOADER_DIGEST \"{VERSION}-{digest}\"\n"
                   f"static const char TMR_LOADER_SOURCE[] =\n{_c_string(loader.decode())};\n")
    return out


def compile_runtime(folder: Path) -> dict:
    """Compile the shims and the core into ``folder``; return ``{"shim": path, "core": path,
    "shim3": path}`` (``shim3``: the FMI 3.0 FMUs' shim).

    Raises :class:`RuntimeUnavailable` with the compiler's first error line if it fails.  The
    same sources, Python headers, compiler and flags give the same bytes (no debug information,
    no time stamps), which keeps rebuilt FMUs byte-identical.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="tmr_fmi2_") as tmp:
        tmp = Path(tmp)
        for name in SOURCES:
            shutil.copyfile(HERE / name, tmp / name)
        write_loader_header(tmp)
        shim = _compile(tmp, "tmr_fmi2_shim.c", "tmr_fmi2_shim.so", "the runtime's shim",
                        "tmr-fmi2", ["-I."], ["-ldl", "-lpthread"], python=False)
        core = _compile(tmp, "tmr_fmi2_core.c", CORE_FILE, "the runtime's core", "tmr-fmi2",
                        ["-I.", f'-DTMR_RUNTIME_VERSION="{VERSION}"'],
                        ["-ldl", "-lpthread", "-lm"])
        shim3 = _compile(tmp, "tmr_fmi3_shim.c", "tmr_fmi3_shim.so", "the FMI 3.0 shim",
                         "tmr-fmi3", ["-I."], ["-ldl", "-lpthread"], python=False)
        out = {"shim": folder / "tmr_fmi2_shim.so", "core": folder / CORE_FILE,
               "shim3": folder / "tmr_fmi3_shim.so"}
        shutil.copyfile(shim, out["shim"])
        shutil.copyfile(core, out["core"])
        shutil.copyfile(shim3, out["shim3"])
    return out


_STEPPER = []  # [module or None, reason]


def cache_dir() -> Path:
    base = os.environ.get("TMR_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "tmr-cosim")
    return Path(base)


def _build_stepper() -> Path:
    cc = compiler()
    _include_dir()
    h = hashlib.sha256(b"".join((HERE / n).read_bytes() for n in STEPPER_SOURCES))
    for part in (sys.version, " ".join(cc), " ".join(CFLAGS)):
        h.update(part.encode())
    suffix = sysconfig.get_config_var("EXT_SUFFIX") or ".so"
    from ..private import private_dir

    try:  # a private folder: what is loaded from it runs in every tmr-cosim process
        folder = private_dir(cache_dir() / "stepper")
    except OSError as exc:
        raise RuntimeUnavailable(str(exc)) from None
    target = folder / f"_tmr_stepper-{h.hexdigest()[:16]}{suffix}"
    record = folder / (target.name + ".sha256")
    if _verified(target, record):
        return target
    with tempfile.TemporaryDirectory(prefix="tmr_stepper_", dir=folder) as tmp:
        for name in STEPPER_SOURCES:
            shutil.copyfile(HERE / name, Path(tmp) / name)
        out = _compile(Path(tmp), "stepper.c", target.name, "the stepping kernel",
                       "_tmr_stepper", ["-ffp-contract=off"], ["-lm"])
        digest = hashlib.sha256(out.read_bytes()).hexdigest()
        (Path(tmp) / "record").write_text(digest + "\n")
        os.replace(out, target)  # atomic: a concurrent build finds a whole file or none
        os.replace(Path(tmp) / "record", record)
    return target


def _verified(target: Path, record: Path) -> bool:
    """Whether ``target`` has the SHA-256 its build recorded (a truncated or replaced library
    is compiled again instead of loaded)."""
    try:
        if target.is_symlink() or record.is_symlink():
            return False
        return hashlib.sha256(target.read_bytes()).hexdigest() == record.read_text().strip()
    except OSError:
        return False


def stepper():
    """The compiled stepping kernel module (``_tmr_stepper``), or ``None``; see the module
    docstring.  Compiled once per machine and version, loaded once per process."""
    if not _STEPPER:
        module, reason = None, ""
        if os.environ.get("TMR_STEPPER", "1") == "0":
            reason = "TMR_STEPPER=0"
        else:
            try:
                path = _build_stepper()
                spec = importlib.util.spec_from_file_location("_tmr_stepper", path)
                module = importlib.util.module_from_spec(spec)
                spec.loader.exec_module(module)
            except (RuntimeUnavailable, OSError, ImportError) as exc:
                module, reason = None, str(exc)
        _STEPPER.extend([module, reason])
    return _STEPPER[0]


def stepper_reason() -> str:
    """Why :func:`stepper` returned ``None`` (empty if it did not)."""
    stepper()
    return _STEPPER[1]
