"""Where the project's files are, installed or in a checkout.

The wheel carries the block sources (``blocks/``, as the package data ``tmr_cosim.blocks``),
``tmr_core`` and the example scenarios and sweeps (``tmr_cosim.scenarios``,
``tmr_cosim.sweeps``); ``pyproject.toml`` maps the checkout's top-level folders onto those
packages, so an editable install (``pip install -e .``) reads the checkout's own files.

Built FMUs go to, in this order: ``$TMR_FMU_DIR``; ``fmus/`` of the checkout, when the package
runs from one (an editable install); else a per-user cache folder (``$TMR_CACHE_DIR``, else
``$XDG_CACHE_HOME`` or ``~/.cache``, ``/tmr-cosim/fmus``).  Every command that builds or uses
them takes ``--fmu-dir`` as well.
"""
from __future__ import annotations

import functools
import os
from importlib import resources
from pathlib import Path


@functools.lru_cache(maxsize=None)  # where a package is does not change in a process
def _package_dir(name: str) -> Path:
    """The folder of a data package, found without importing it: an imported
    ``tmr_cosim.scenarios`` would become the package's attribute ``scenarios`` and hide the
    API's function of that name."""
    import importlib.util

    spec = importlib.util.find_spec(name)
    if spec is not None and spec.submodule_search_locations:
        return Path(list(spec.submodule_search_locations)[0])
    return Path(str(resources.files(name)))


def blocks_dir() -> Path:
    """The folder of the block slave scripts (``TrackedRobot.py``, ...)."""
    return _package_dir("tmr_cosim.blocks")


def core_dir() -> Path:
    """The folder of the ``tmr_core`` package that every FMU carries: its sources (the folder
    of its ``__init__.py``, whatever compiled modules its import path finds first)."""
    import importlib.util

    spec = importlib.util.find_spec("tmr_core")
    if spec is not None and spec.origin:
        return Path(spec.origin).parent
    return _package_dir("tmr_core")


def scenarios_dir() -> Path:
    """The built-in scenarios (``paper.toml``, ...)."""
    return _package_dir("tmr_cosim.scenarios")


def sweeps_dir() -> Path:
    """The built-in sweep files (``observers.toml``, ...)."""
    return _package_dir("tmr_cosim.sweeps")


def checkout() -> Path | None:
    """The project checkout the package runs from (an editable install), or ``None``."""
    root = blocks_dir().parent
    if (root / "pyproject.toml").is_file() and (root / "build_fmus.py").is_file():
        return root
    return None


def cache_dir() -> Path:
    """This tool's per-user cache folder (``$TMR_CACHE_DIR``, else ``~/.cache/tmr-cosim``)."""
    base = os.environ.get("TMR_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "tmr-cosim")
    return Path(base)


def fmu_dir() -> Path:
    """Where the block FMUs are built and found by default (see the module docstring)."""
    given = os.environ.get("TMR_FMU_DIR")
    if given:
        return Path(given).expanduser()
    root = checkout()
    return root / "fmus" if root is not None else cache_dir() / "fmus"


def block_dirs() -> list[Path]:
    """The folders of block slave scripts: the built-in one, then ``$TMR_BLOCKS_DIR`` (folders
    separated by ``:``) and ``./blocks`` of the current folder (where ``tmr-cosim new-block``
    writes outside a checkout), each once."""
    dirs = [blocks_dir()]
    extra = [Path(d).expanduser() for d in os.environ.get("TMR_BLOCKS_DIR", "").split(
        os.pathsep) if d] + [Path("blocks")]
    for d in extra:
        if d.is_dir() and all(d.resolve() != known.resolve() for known in dirs):
            dirs.append(d)
    return dirs


def block_sources() -> dict:
    """``{block name: slave script}`` of every block this tool can build: a script named like
    the class it declares (``TrackedRobot.py`` with ``class TrackedRobot(``; read as text,
    never imported here: another script in a blocks/ folder is not a block); a name in an
    earlier folder wins."""
    given = os.environ.get("TMR_BLOCKS_DIR", "")
    key = (os.getcwd() if os.path.isdir("blocks") else "", given,
           tuple(_mtime(d) for d in [blocks_dir(), *given.split(os.pathsep), "blocks"] if d))
    if _SOURCES and _SOURCES[0] == key:  # a sweep asks for every block of every run
        return dict(_SOURCES[1])
    found = {}
    for d in block_dirs():
        for script in sorted(d.glob("*.py")):
            if script.stem.isidentifier() and not script.stem.startswith("_") and \
                    script.stem not in found and _declares(script, script.stem):
                found[script.stem] = script
    _SOURCES[:] = [key, dict(found)]
    return found


#: the last answer of block_sources and the folders (with their modification times: a
#: script added, removed or renamed changes its folder's) it came from
_SOURCES: list = []


def _mtime(folder) -> int:
    try:
        return os.stat(os.path.expanduser(folder)).st_mtime_ns
    except OSError:
        return -1


def _declares(script: Path, name: str) -> bool:
    try:
        text = script.read_text(errors="replace")
    except OSError:
        return False
    return f"class {name}(" in text or f"class {name}:" in text


def block_names() -> list[str]:
    """The names of every block this tool knows: the paper's, then any user blocks."""
    from .blocks import BLOCKS

    names = list(BLOCKS)
    names += [n for n in block_sources() if n not in names]
    return names


def builtin_names(kind: str = "scenarios") -> list[str]:
    """The names of the built-in scenarios (or ``kind="sweeps"``)."""
    folder = scenarios_dir() if kind == "scenarios" else sweeps_dir()
    return sorted(p.stem for p in folder.glob("*.toml"))


def builtin(name: str, kind: str = "scenarios") -> Path | None:
    """The built-in scenario (or sweep) file called ``name`` (``paper``), or ``None``."""
    folder = scenarios_dir() if kind == "scenarios" else sweeps_dir()
    path = folder / f"{name}.toml"
    return path if path.is_file() and "/" not in name else None


def builtin_dir(kind: str = "scenarios") -> Path:
    """The folder of the built-in scenarios (or ``kind="sweeps"``)."""
    return scenarios_dir() if kind == "scenarios" else sweeps_dir()


def builtin_descriptions(kind: str = "scenarios") -> dict:
    """``{name: description}`` of the built-in scenarios (or sweeps), as their files say."""
    import tomllib

    out = {}
    for name in builtin_names(kind):
        try:
            data = tomllib.loads((builtin_dir(kind) / f"{name}.toml").read_text())
            out[name] = str(data.get("description", ""))
        except (OSError, ValueError):
            out[name] = ""
    return out


def copy_builtins(dest: Path, force: bool = False) -> int:
    """Copy the built-in scenarios and sweeps into ``dest/scenarios`` and ``dest/sweeps``;
    the number of files.  Files that are there are refused (nothing copied) unless
    ``force``; so is a ``scenarios`` or ``sweeps`` that is a symbolic link (the files would
    land wherever it points) or not a folder.  Each file is written atomically (a temporary
    name, then a rename): a full disk leaves no empty or torn file to block the name."""
    from .outdir import OutputError, write_bytes

    for kind in ("scenarios", "sweeps"):
        folder = dest / kind
        if folder.is_symlink() or (folder.exists() and not folder.is_dir()):
            what = "a symbolic link" if folder.is_symlink() else "not a folder"
            raise OutputError(f"{folder}: is {what}; nothing was copied; init writes into "
                              "folders of its own (choose another folder)")
    pairs = [(builtin_dir(kind) / f"{name}.toml", dest / kind / f"{name}.toml")
             for kind in ("scenarios", "sweeps") for name in builtin_names(kind)]
    there = [str(d) for _, d in pairs if d.exists() or d.is_symlink()]
    if there and not force:
        raise OutputError(f"{dest}: {len(there)} of the files are there already ("
                          f"{', '.join(there[:3])}{', ...' if len(there) > 3 else ''}); "
                          "nothing was copied; --force replaces them")
    for src, dst in pairs:
        dst.parent.mkdir(parents=True, exist_ok=True)
        write_bytes(dst, src.read_bytes())  # a link at dst is replaced, not written through
    return len(pairs)
