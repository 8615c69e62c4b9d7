"""The commands of the README's "Everyday use" and of docs/other-tools.md's "Standalone FMUs",
run as written, one after the other in a fresh folder (with `scenarios/`, `sweeps/` and
`docs/examples/` linked in), with stop times cut to 0.2 s (the paper report's to 0.05 s) to
keep the suite short.  A command that stops working, or a flag that is renamed, fails here."""
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _block(path: Path, heading: str) -> list[str]:
    """The command lines of the first ```bash block after ``heading``."""
    text = path.read_text()
    start = text.index(heading)
    block = re.search(r"```bash\n(.*?)```", text[start:], re.S).group(1)
    lines = []
    for line in block.splitlines():
        line = line.split("  #")[0].strip()
        if line and not line.startswith("#"):
            lines.append(line)
    return lines


def _shorten(words: list[str]) -> list[str]:
    out = list(words)
    for i, w in enumerate(out[:-1]):
        if w == "--stop-time":
            out[i + 1] = str(min(float(out[i + 1]), 0.05 if "paper" in out[:2] else 0.2))
    if out[:2] == ["tmr-cosim", "paper"]:
        out += ["--study-stop", "0.02"]
    return out


def _run(line: str, cwd: Path):
    words = _shorten(shlex.split(line))
    if words[0] == "tmr-cosim":
        words = [sys.executable, "-m", "tmr_cosim.cli"] + words[1:]
    elif words[0] == "fmpy":
        words = [sys.executable, "-m", "fmpy"] + words[1:]
    else:
        raise AssertionError(f"unexpected command in the docs: {line}")
    return subprocess.run(words, cwd=cwd, capture_output=True, text=True, timeout=900,
                          env=dict(os.environ, MPLBACKEND="Agg"))


@pytest.fixture()
def workdir(tmp_path, fmu_dir):
    (tmp_path / "scenarios").symlink_to(ROOT / "scenarios")
    (tmp_path / "sweeps").symlink_to(ROOT / "sweeps")
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "examples").symlink_to(ROOT / "docs" / "examples")
    (tmp_path / "fmus").symlink_to(fmu_dir, target_is_directory=True)
    (tmp_path / "out").mkdir()
    return tmp_path


@pytest.mark.slow
def test_the_readmes_everyday_commands_work_as_written(workdir):
    lines = _block(ROOT / "README.md", "## Everyday use")
    assert lines[0] == "source .venv/bin/activate"
    for line in lines[1:]:
        r = _run(line, workdir)
        assert r.returncode == 0, f"{line}\n{r.stderr[-2000:]}"
    assert (workdir / "out" / "paper10" / "animation.gif").is_file()
    assert (workdir / "out" / "paper_report" / "report.md").is_file()


@pytest.mark.slow
def test_the_standalone_fmu_commands_work_as_written(workdir):
    from tmr_cosim.build import ensure_built

    ensure_built(quiet=True)  # the docs' commands take the FMUs from fmus/
    for line in _block(ROOT / "docs" / "other-tools.md", "## Standalone FMUs"):
        r = _run(line, workdir)
        assert r.returncode == 0, f"{line}\n{r.stderr[-2000:]}"
        out = workdir / shlex.split(line)[-1]
        assert out.is_file() and len(out.read_text().splitlines()) > 2, line
