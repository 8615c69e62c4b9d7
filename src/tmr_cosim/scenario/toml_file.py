"""Scenario files: TOML text to a :class:`~.records.Scenario`, structure only (the FMUs are
checked by :mod:`.checks`).  Writing is :meth:`~.records.Scenario.to_toml`."""
from __future__ import annotations

import re
from pathlib import Path

from .. import locations
from .experiment import Experiment
from .problems import Problem, ScenarioError
from .records import Block, Connection, Scenario
from .values import load_toml

_CONNECTION = re.compile(r"^\s*([A-Za-z_]\w*)\.([A-Za-z_][\w.]*)\s*->\s*([A-Za-z_]\w*)\."
                         r"([A-Za-z_][\w.]*)\s*$")

# ---------------------------------------------------------------- parsing
#: ``[experiment] step_control = {tolerance = .., min_step = .., max_step = ..}``: the keys of
#: the table and the settings they stand for
STEP_CONTROL_KEYS = {"tolerance": "step_tolerance", "min_step": "step_min",
                     "max_step": "step_max"}


def _step_control_table(exp_data: dict, err) -> dict:
    """``exp_data`` with a ``step_control`` table spelled out as the flat settings
    (``step_tolerance``, ``step_min``, ``step_max``); a problem for every unknown key of the
    table and for a setting given both ways."""
    table = exp_data.get("step_control")
    if table is None:
        return exp_data
    out = {k: v for k, v in exp_data.items() if k != "step_control"}
    if not isinstance(table, dict):
        err("experiment.step_control", "must be a table like {tolerance = 1e-3, "
            "min_step = 1e-6, max_step = 5e-4}")
        return out
    if "tolerance" not in table:  # {} or bounds alone: no step control, which it cannot mean
        err("experiment.step_control", "needs its tolerance (step_control = {tolerance = "
            "1e-3, ...}); without it there is no step control: remove the table")
    for key, value in table.items():
        flat = STEP_CONTROL_KEYS.get(key)
        if flat is None:
            err(f"experiment.step_control.{key}",
                f"unknown key (allowed: {', '.join(STEP_CONTROL_KEYS)})")
        elif flat in exp_data:
            err(f"experiment.step_control.{key}", f"given twice: also as experiment.{flat}")
        else:
            out[flat] = value
    return out


_TOP_KEYS = {"name", "description", "connections", "experiment", "blocks", "record"}

def parse(text: str, file: str = "<scenario>") -> Scenario:
    """Parse scenario TOML into records, checking structure only (not the FMUs)."""
    problems = []

    def err(where, message):
        problems.append(Problem(file, where, message))

    data = load_toml(text, file)
    for key in data:
        if key not in _TOP_KEYS:
            err(key, f"unknown key {key!r} (allowed: {', '.join(sorted(_TOP_KEYS))})")
    experiment, given = _experiment(data.get("experiment", {}), file, err, problems)
    blocks_data = data.get("blocks", {})
    if not isinstance(blocks_data, dict) or not blocks_data:
        err("blocks", "no blocks: add [blocks.NAME] tables with an fmu = ... key")
        blocks_data = {}
    blocks = [b for name, spec in blocks_data.items() if (b := _block(name, spec, err))]
    connections = _connections(data.get("connections", []), err)
    record = None
    if "record" in data:
        rec = data["record"]
        if not isinstance(rec, dict) or not isinstance(rec.get("variables", []), list):
            err("record", "must be a table with variables = [\"block.port\", ...]")
        else:
            record = tuple(rec.get("variables", []))
    name = data.get("name", Path(file).stem)
    problem = name_problem(name)
    if problem:
        err("name", problem)
    if problems:
        raise ScenarioError(problems)
    return Scenario(str(name), file, tuple(blocks), tuple(connections), experiment, record,
                    str(data.get("description", "")), given=given)


def _experiment(exp_data, file, err, problems):
    """``(Experiment, the keys the file gives)``."""
    if not isinstance(exp_data, dict):
        err("experiment", "must be a table")
        return Experiment(), frozenset()
    exp_data = _step_control_table(exp_data, err)
    try:
        return Experiment.from_values(exp_data, file), frozenset(exp_data)
    except ScenarioError as exc:
        problems.extend(exc.problems)
        return Experiment(), frozenset(exp_data)


def _connections(conn_data, err) -> list:
    if not isinstance(conn_data, list):
        err("connections", "must be a list of \"a.port -> b.port\" strings")
        return []
    connections = []
    for i, item in enumerate(conn_data):
        m = _CONNECTION.match(item) if isinstance(item, str) else None
        if not m:
            err(f"connections[{i}]", f"{item!r} is not of the form \"a.port -> b.port\"")
            continue
        connections.append(Connection(*m.groups()))
    return connections


_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.+-]{0,99}$")


def name_problem(name) -> str | None:
    """Why ``name`` cannot be a scenario's name (it is the default output folder's), or None."""
    if not isinstance(name, str):
        return f"{name!r} is not a string"
    if not _NAME.match(name) or name in (".", ".."):
        return (f"{name!r} is not a folder name: use letters, digits and _ . + - (at most 100, "
                "not starting with . or -); it names the default output folder out/<name>")
    return None



_BLOCK_KEYS = ("fmu", "table", "parameters", "no_feedthrough", "fmi_version", "interface",
               "solver")


def _block(name, spec, err) -> Block | None:
    """One ``[blocks.NAME]`` table: an FMU (``fmu``, ``parameters``, ``no_feedthrough``, for a
    built-in block ``fmi_version`` = 2 or 3) or a table of values (``table = "inputs.csv"``, see :mod:`tmr_cosim.table`)."""
    if not isinstance(spec, dict):
        err(name, "a block must be a table with fmu = ... and parameters = {...}")
        return None
    for key in spec:
        if key not in _BLOCK_KEYS:
            err(name, f"unknown key {key!r} (allowed: {', '.join(_BLOCK_KEYS)})")
    table = spec.get("table")
    if table is not None:
        if not isinstance(table, str) or not table:
            err(f"{name}.table", "must be the path of a CSV file, e.g. table = \"inputs.csv\"")
            table = ""
        for key in ("fmu", "parameters", "no_feedthrough", "interface", "solver"):
            if key in spec:
                err(name, f"a table block has no {key} (it is table = {table!r}: its columns "
                    "are its outputs)")
        return Block(name, "", table=table)
    fmu = spec.get("fmu")
    if not isinstance(fmu, str) or not fmu:
        err(name, "missing fmu = \"<block name or path to .fmu>\" (or table = \"<file.csv>\")")
        fmu = ""
    params = spec.get("parameters", {})
    if not isinstance(params, dict):
        err(f"{name}.parameters", "must be a table of NAME = value")
        params = {}
    nof = spec.get("no_feedthrough", [])
    if not isinstance(nof, list) or not all(isinstance(o, str) and o for o in nof):
        err(f"{name}.no_feedthrough", "must be a list of output names (or [\"*\"]: all "
            "outputs), e.g. no_feedthrough = [\"v_hat\", \"omega_hat\"]")
        nof = []
    version = spec.get("fmi_version")
    if version is not None:
        if version not in (2, 3, "2", "3") or isinstance(version, bool):
            err(f"{name}.fmi_version", f"must be 2 or 3, not {version!r}")
            version = None
        elif fmu not in locations.block_names():
            err(f"{name}.fmi_version", f"is for the built-in blocks ({fmu!r} is a file: it "
                "says which standard it is)")
            version = None
    interface, solver = _model_exchange(name, spec, err)
    return Block(name, fmu, dict(params), tuple(nof),
                 fmi_version=str(version) if version is not None else "",
                 interface=interface, solver=solver)


def _model_exchange(name, spec, err) -> tuple[str, dict]:
    """A block's ``interface`` ("cs", "me" or unset) and ``solver`` table (checked)."""
    interface = spec.get("interface", "")
    if interface not in ("", "cs", "me"):
        err(f"{name}.interface", f"must be \"cs\" (Co-Simulation) or \"me\" (Model "
            f"Exchange, integrated by the master), not {interface!r}")
        interface = ""
    solver = spec.get("solver", {})
    if not isinstance(solver, dict):
        err(f"{name}.solver", "must be a table, e.g. solver = { method = \"cvode\", "
            "rtol = 1e-6 }")
        solver = {}
    else:
        from ..fmu.model_exchange import SolverSettings

        try:
            SolverSettings.from_table(solver)
        except ValueError as exc:
            err(f"{name}.solver", str(exc))
            solver = {}
    return interface, dict(solver)
