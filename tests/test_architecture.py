"""The rooms of the code base (docs/architecture.md): no function over 60 lines, no module over
500 lines, the CLI at most 450, and no import circle between the project's modules (imports
inside functions count too)."""
from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"
MAX_FUNCTION, MAX_MODULE, MAX_CLI = 60, 500, 450


def _modules() -> dict:
    """``{dotted name: (path, is a package)}`` of every module under src/."""
    mods = {}
    for f in sorted(SRC.rglob("*.py")):
        parts = list(f.relative_to(SRC).with_suffix("").parts)
        package = parts[-1] == "__init__"
        mods[".".join(parts[:-1] if package else parts)] = (f, package)
    return mods


def test_no_function_is_longer_than_60_lines():
    long = []
    for name, (path, _) in _modules().items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                length = node.end_lineno - node.lineno + 1
                if length > MAX_FUNCTION:
                    long.append(f"{name}.{node.name}: {length} lines")
    assert long == []


def test_no_module_is_longer_than_500_lines_and_the_cli_450():
    sizes = {name: len(path.read_text().splitlines()) for name, (path, _) in _modules().items()}
    assert {n: s for n, s in sizes.items() if s > MAX_MODULE} == {}
    assert sizes["tmr_cosim.cli"] <= MAX_CLI


def _imports(mods: dict) -> dict:
    """``{module: {modules it imports}}``, anywhere in its text (a function's imports too)."""
    edges = {}
    for name, (path, package) in mods.items():
        base = name.split(".") if package else name.split(".")[:-1]
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                up = base[:len(base) - node.level + 1] if node.level else []
                target = ".".join(up + ([node.module] if node.module else [])) \
                    if node.level else node.module
                subs = [f"{target}.{a.name}" for a in node.names if f"{target}.{a.name}" in mods]
                deps.update(subs or ([target] if target in mods else []))
            elif isinstance(node, ast.Import):
                deps.update(a.name for a in node.names if a.name in mods)
        edges[name] = {d for d in deps if d != name and not name.startswith(d + ".")}
    return edges


def test_no_two_modules_import_each_other_even_through_others():
    edges = _imports(_modules())
    # the reader resolves what it should (relative, package and function-level imports)
    assert {"tmr_cosim.scenario", "tmr_cosim.step_control"} <= edges["tmr_cosim.master"]
    assert "tmr_cosim.algorithm" in edges["tmr_cosim.step_control"]
    assert "tmr_cosim.table" in edges["tmr_cosim.fmu"]  # inside a function
    assert [m for m in edges if m in _reachable(edges, m)] == []


def test_the_checker_finds_a_circle():
    edges = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    back = [s for s in edges if s in _reachable(edges, s)]
    assert back == ["a", "b", "c"]


def _reachable(edges, start):
    seen, todo = set(), list(edges[start])
    while todo:
        m = todo.pop()
        if m not in seen:
            seen.add(m)
            todo += edges.get(m, ())
    return seen


def _c_functions(path: Path):
    """``(first line of the signature, lines)`` of every function of a C file of the runtime,
    whose bodies open and close with a brace in column 0 (the runtime's style)."""
    lines = path.read_text().splitlines()
    start = None
    for i, line in enumerate(lines):
        if line == "{" and start is None:
            start = i - 1
            while start > 0 and lines[start - 1].strip() and \
                    not lines[start - 1].startswith(("}", "/*", " *", "#")):
                start -= 1
        elif line == "}" and start is not None:
            yield lines[start], i - start + 1
            start = None


def test_the_runtimes_c_keeps_the_same_rooms():
    """The C of the runtime and the stepping kernel (src/tmr_cosim/runtime/*.c): no file over
    500 lines, no function over 60 (rooms included in place, as tmr_fmi2_core.c does)."""
    runtime = SRC / "tmr_cosim" / "runtime"
    files = sorted(runtime.glob("*.c"))
    assert len(files) >= 20
    assert {f.name: n for f in files if (n := len(f.read_text().splitlines())) > MAX_MODULE} \
        == {}
    long = [f"{f.name}: {sig.strip()[:60]} ({n} lines)" for f in files
            for sig, n in _c_functions(f) if n > MAX_FUNCTION]
    assert long == []
