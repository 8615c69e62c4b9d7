"""Values as TOML writes and reads them: a literal for a written scenario, a ``--set`` value,
and TOML text to a dict with every failure one :class:`~.problems.ScenarioError`."""
from __future__ import annotations

import tomllib

from .problems import Problem, ScenarioError


def toml_literal(value) -> str:
    """``value`` as a TOML literal (a string quoted and escaped)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)
    text = str(value).replace("\\", "\\\\").replace('"', '\\"')
    return f'"{text}"'


def parse_value(text: str):
    """A ``--set`` value: TOML's literal syntax (``1``, ``2.5``, ``true``, ``"text"``)."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text  # reported as a wrong type by the checks


def load_toml(text: str, file: str, what: str = "the scenario") -> dict:
    """TOML to a dict; every failure a :class:`ScenarioError` naming the file (also tables
    nested past Python's recursion limit and integers of thousands of digits)."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError([Problem(file, "TOML", str(exc))], what) from None
    except RecursionError:
        raise ScenarioError([Problem(file, "TOML", "tables or arrays nested too deeply")],
                            what) from None
    except ValueError as exc:  # e.g. an integer of more than 4300 digits
        message = str(exc)
        if "integer string conversion" in message:
            message = (f"an integer of more digits than can be read{_where_long(text)} "
                       "(Python reads up to 4300); no parameter needs one")
        raise ScenarioError([Problem(file, "TOML", message)], what) from None



def _where_long(text: str) -> str:
    """Where the first integer of over 4300 digits is: " at line N (key)", or ""."""
    import re

    found = re.search(r"[0-9][0-9_]{4300,}", text)
    if not found:
        return ""
    start = text.rfind("\n", 0, found.start()) + 1
    line = text.count("\n", 0, found.start()) + 1
    key = re.match(r"\s*([A-Za-z0-9_.\"'-]+)\s*=", text[start:found.start()])
    return f" at line {line}" + (f" ({key.group(1).strip()})" if key else "")
