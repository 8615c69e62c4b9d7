"""Scenarios in: a TOML scenario file or an SSP package, a :class:`~.scenario.Scenario` out.

One loader above :mod:`.scenario` (TOML) and :mod:`.ssp` (SSP 1.0), so neither imports the
other.
"""
from __future__ import annotations

from pathlib import Path

from .scenario import Problem, Scenario, ScenarioError, parse


def read(path) -> Scenario:
    """A scenario from a TOML file, or from an SSP package (``.ssp``, see :mod:`.ssp`)."""
    path = Path(path)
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
