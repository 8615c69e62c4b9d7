"""Scenarios in: a TOML scenario file or an SSP package, a :class:`~.scenario.Scenario` out.

One loader above :mod:`.scenario` (TOML) and :mod:`.ssp` (SSP 1.0), so neither imports the
other.
"""
from __future__ import annotations

from pathlib import Path

from .scenario import Problem, Scenario, ScenarioError, parse


def resolve(name_or_path, kind: str = "scenarios") -> Path:
    """A scenario (or ``kind="sweeps"``, sweep) file: the path as given where it exists or
    names a file, else the built-in one of that name (``paper``: see ``tmr-cosim
    scenarios``)."""
    from . import locations

    path = Path(name_or_path)
    text = str(name_or_path)
    if not path.exists() and not path.suffix and "/" not in text:
        builtin = locations.builtin(text, kind)
        if builtin is not None:
            return builtin
        what = "scenario" if kind == "scenarios" else "sweep"
        raise ScenarioError([Problem(text, "file", f"no such file, and no built-in {what} of "
                                     f"that name (built-in: "
                                     f"{', '.join(locations.builtin_names(kind))})")])
    return path


def read(path) -> Scenario:
    """A scenario from a TOML file, or from an SSP package (``.ssp``, see :mod:`.ssp`), or a
    built-in scenario by name (``paper``)."""
    path = resolve(path)
    if path.suffix.lower() == ".ssp":
        from .ssp import read_ssp

        return read_ssp(path)
    try:
        text = path.read_text()
    except UnicodeDecodeError:
        raise ScenarioError([Problem(str(path), "file", "not a text file")]) from None
    except OSError as exc:
        raise ScenarioError([Problem(str(path), "file", f"cannot read: "
                                     f"{exc.strerror or exc}")]) from None
    return parse(text, str(path))
