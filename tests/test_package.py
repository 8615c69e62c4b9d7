"""tmr-cosim as a package: a normal (non-editable) install that runs from any folder, the Python
API (equal to the CLI to the bit, typed errors, no files unless asked), one schema for the
experiment settings on every path, and the example notebook."""
from __future__ import annotations

import os
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.usefixtures("tmr_runtime")


# ------------------------------------------------------------------ a wheel, installed
@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """The wheel built from the checkout, installed (not editable) into a fresh venv.  Its
    dependencies come from this test environment's site-packages by a .pth file (what is
    tested is the wheel's own content, not pip's resolver); the editable install of the
    checkout there is not activated (its finder's .pth is not read through a .pth)."""
    import shutil

    base = tmp_path_factory.mktemp("wheel")
    source = base / "source"  # a copy: building in the checkout would leave build/ there
    shutil.copytree(ROOT, source, ignore=shutil.ignore_patterns(
        ".git", ".venv", "fmus", "out", "build", "dist", "*.egg-info", "__pycache__"))
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w",
                        str(base / "dist"), str(source)], capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    wheel = next((base / "dist").glob("tmr_cosim-*.whl"))
    venv = base / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    py = venv / "bin" / "python"
    r = subprocess.run([str(py), "-m", "pip", "install", "-q", "--no-deps", "--no-index",
                        str(wheel)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    site = Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()"
                                "['purelib'])"], capture_output=True, text=True,
                               check=True).stdout.strip())
    (site / "_test_dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    return venv, wheel


def _in(venv, *args, cwd, cache):
    env = dict(os.environ, TMR_CACHE_DIR=str(cache))
    env.pop("TMR_FMU_DIR", None)
    return subprocess.run([str(venv / "bin" / args[0]), *map(str, args[1:])], cwd=cwd,
                          capture_output=True, text=True, env=env, timeout=900)


@pytest.mark.slow
def test_the_wheel_carries_the_block_sources_scenarios_and_sweeps(installed):
    _, wheel = installed
    names = zipfile.ZipFile(wheel).namelist()
    for needed in ("tmr_cosim/blocks/TrackedRobot.py", "tmr_cosim/blocks/FXZNN.py",
                   "tmr_core/slave.py", "tmr_cosim/scenarios/paper.toml",
                   "tmr_cosim/sweeps/observers.toml", "tmr_cosim/runtime/tmr_fmi2_shim.c",
                   "tmr_cosim/runtime/tmr_fmi2_core.c", "tmr_cosim/runtime/loader.py"):
        assert needed in names, needed


@pytest.mark.slow
def test_an_installed_package_runs_the_paper_from_an_empty_folder(installed, tmp_path):
    venv, _ = installed
    cwd, cache = tmp_path / "work", tmp_path / "cache"
    cwd.mkdir()
    r = _in(venv, "tmr-cosim", "run", "paper", "--stop-time", "0.1", "--no-plots",
            cwd=cwd, cache=cache)
    assert r.returncode == 0, r.stderr
    assert "wrote out/paper/results.csv (11 rows, 1000 steps" in r.stdout
    assert sorted(p.name for p in (cache / "fmus").glob("*.fmu")) == sorted(
        f"{b}.fmu" for b in ("FigureEight", "Disturbance", "Noise", "TrackedRobot", "FTESO",
                             "KinematicController", "FXZNN"))
    assert not (ROOT / "out" / "paper" / "results.csv").exists() or \
        (cwd / "out" / "paper" / "results.csv").is_file()
    # the same run through the installed API, from the same folder, to the same bits
    code = ("import sys, numpy as np, tmr_cosim\n"
            "from tmr_cosim.results import read_results\n"
            "run = tmr_cosim.simulate('paper', stop_time=0.1)\n"
            "cli = read_results('out/paper/results.csv')\n"
            "assert run.data.dtype.names == cli.dtype.names\n"
            "assert all(np.array_equal(run.data[n], cli[n]) for n in cli.dtype.names)\n"
            "print(tmr_cosim.__file__)\n")
    r = _in(venv, "python", "-c", code, cwd=cwd, cache=cache)
    assert r.returncode == 0, r.stderr
    assert str(venv) in r.stdout  # the installed package, not the checkout


@pytest.mark.slow
def test_an_installed_package_builds_into_a_folder_lists_and_copies(installed, tmp_path):
    venv, _ = installed
    cwd, cache = tmp_path / "work", tmp_path / "cache"
    cwd.mkdir()
    r = _in(venv, "tmr-cosim", "build", "--fmu-dir", "mine", "FigureEight", "--quiet",
            cwd=cwd, cache=cache)
    assert r.returncode == 0, r.stderr
    assert (cwd / "mine" / "FigureEight.fmu").is_file() and not (cache / "fmus").exists()
    r = _in(venv, "tmr-cosim", "scenarios", cwd=cwd, cache=cache)
    assert r.returncode == 0 and "paper_noisy" in r.stdout and "observers" in r.stdout
    r = _in(venv, "tmr-cosim", "init", "edit", cwd=cwd, cache=cache)
    assert r.returncode == 0, r.stderr
    assert (cwd / "edit" / "scenarios" / "paper.toml").is_file()
    assert (cwd / "edit" / "sweeps" / "observers.toml").is_file()
    r = _in(venv, "tmr-cosim", "init", "edit", cwd=cwd, cache=cache)
    assert r.returncode == 1 and "nothing was copied; --force replaces them" in r.stderr
    r = _in(venv, "tmr-cosim", "--fmu-dir", "mine", "validate", "edit/scenarios/paper.toml",
            cwd=cwd, cache=cache)
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in (cwd / "mine").glob("*.fmu"))[:2] == ["Disturbance.fmu",
                                                                         "FTESO.fmu"]


# ------------------------------------------------------------------ the API
def test_the_api_equals_the_cli_to_the_bit_and_writes_nothing(tmp_path, monkeypatch):
    import tmr_cosim
    from tmr_cosim.results import read_results

    args = ["--stop-time", "0.05", "--swap", "observer=LESO", "--set", "robot.theta0=0.3",
            "--input-interpolation", "none", "--no-plots", "--quiet"]
    r = subprocess.run([sys.executable, "-m", "tmr_cosim.cli", "run", "paper", "--out",
                        str(tmp_path / "cli"), *args], capture_output=True, text=True,
                       cwd=ROOT, timeout=600)
    assert r.returncode == 0, r.stderr
    cli = read_results(tmp_path / "cli" / "results.csv")
    empty = tmp_path / "empty"
    empty.mkdir()
    monkeypatch.chdir(empty)
    run = tmr_cosim.simulate("paper", stop_time=0.05, swap={"observer": "LESO"},
                             set={"robot.theta0": 0.3}, input_interpolation="none")
    assert list(empty.iterdir()) == [] and run.out is None and run.results is None
    assert run.data.dtype.names == cli.dtype.names
    for name in cli.dtype.names:
        assert np.array_equal(run.data[name], cli[name]), name
    assert run.record["status"] == "done" and run.record["rows"] == len(cli)
    assert "[swapped: observer = LESO]" in run.scenario.description


def test_api_errors_are_the_typed_ones_with_the_checks_messages():
    import tmr_cosim
    from tmr_cosim.scenario import ScenarioError

    with pytest.raises(ScenarioError) as info:
        tmr_cosim.simulate("paper", stop_time=0.01, algorithm="Jacobi")
    assert "arguments: algorithm='Jacobi': error: 'Jacobi' is not one of gauss-seidel, " \
           "jacobi" in str(info.value)
    with pytest.raises(ScenarioError) as info:
        tmr_cosim.simulate("paper", stop_time=0.01, set={"robot.m": -1.0})
    assert "parameter m = -1.0 is outside its allowed range: > 0" in str(info.value)
    with pytest.raises(ScenarioError) as info:
        tmr_cosim.simulate("paper", swap={"nobody": "LESO"})
    assert "no block named 'nobody'" in str(info.value)
    with pytest.raises(ScenarioError) as info:
        tmr_cosim.simulate("no_such_scenario")
    assert "no built-in scenario of that name (built-in: paper, paper_feso" in str(info.value)
    with pytest.raises(TypeError, match="unexpected keyword argument 'stoptime'"):
        tmr_cosim.simulate("paper", stoptime=1)
    with pytest.raises(TypeError, match="unknown keyword 'stoptime' .the experiment keywords "
                                        "are start_time, stop_time, step_size"):
        tmr_cosim.load_scenario("paper", stoptime=1)


@pytest.mark.slow
def test_compare_through_the_api_gives_the_clis_table(tmp_path):
    import tmr_cosim

    result = tmr_cosim.compare("paper", {"observer": ["FTESO", "LESO"]}, stop_time=0.05,
                               out=tmp_path / "cmp")
    assert set(result.indices) == {"FTESO", "LESO"}
    r = subprocess.run([sys.executable, "-m", "tmr_cosim.cli", "compare", "paper", "--swap",
                        "observer=FTESO,LESO", "--stop-time", "0.05", "--no-plots", "--out",
                        str(tmp_path / "cli")], capture_output=True, text=True,
                       cwd=ROOT, timeout=600)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "cmp" / "indices.txt").read_text() == \
        (tmp_path / "cli" / "indices.txt").read_text()
    assert result.table in r.stdout


# ------------------------------------------------------------------ one schema
def test_an_ssp_with_a_bad_algorithm_or_interpolation_is_refused_like_toml(tmp_path, fmu_dir,
                                                                           fmu_cache):
    """The records check themselves: the SSP import gets the TOML parser's messages."""
    from tmr_cosim.load import read
    from tmr_cosim.scenario import ScenarioError, check, parse
    from tmr_cosim.ssp import export_ssp

    sc = read("paper").with_overrides(stop=0.01)
    ssp = export_ssp(check(sc, fmu_cache, fmu_dir), tmp_path / "paper.ssp")
    for attribute, key, bad in (("algorithm", "algorithm", "Jacobi"),
                                ("inputInterpolation", "input_interpolation", "cubic")):
        edited = tmp_path / f"bad_{key}.ssp"
        with zipfile.ZipFile(ssp) as zin, zipfile.ZipFile(edited, "w") as zout:
            for item in zin.infolist():
                data = zin.read(item)
                if item.filename == "SystemStructure.ssd":
                    text = data.decode()
                    value = "gauss-seidel" if key == "algorithm" else "linear"
                    assert f'{attribute}="{value}"' in text
                    data = text.replace(f'{attribute}="{value}"', f'{attribute}="{bad}"').encode()
                zout.writestr(item, data)
        with pytest.raises(ScenarioError) as from_ssp:
            read(edited)
        with pytest.raises(ScenarioError) as from_toml:
            parse(f'[experiment]\n{key} = "{bad}"\n[blocks.a]\nfmu = "Noise"\n', "x.toml")
        ssp_msg = [str(p) for p in from_ssp.value.problems]
        toml_msg = [str(p) for p in from_toml.value.problems]
        assert ssp_msg == [f"{edited}: DefaultExperiment.{key}: error: {bad!r} is not one of "
                           + (", ".join(("gauss-seidel", "jacobi")) if key == "algorithm"
                              else "linear, none")]
        assert toml_msg == [ssp_msg[0].replace(f"{edited}: DefaultExperiment.",
                                               "x.toml: experiment.")]


def test_the_experiment_settings_are_declared_once():
    """TOML keys, SSP attributes, CLI options and API keywords all come from the record."""
    import inspect

    import tmr_cosim
    from tmr_cosim.cli import make_parser
    from tmr_cosim.scenario import SETTINGS, Experiment

    assert [f.name for f in SETTINGS] == list(vars(Experiment()))
    run_options = {a.dest for a in make_parser()._subparsers._group_actions[0].choices["run"]
                   ._actions}
    params = inspect.signature(tmr_cosim.simulate).parameters
    for f in SETTINGS:
        api = f.metadata["api"]
        assert api in params, api
        assert api in run_options, api
    sc = tmr_cosim.load_scenario("paper", stop_time=3, step_size=2e-4)
    assert (sc.experiment.stop, sc.experiment.step) == (3.0, 2e-4)
    assert "stop = 3.0" in sc.to_toml() and "step = 0.0002" in sc.to_toml()


# ------------------------------------------------------------------ the notebook
@pytest.mark.slow
def test_the_example_notebook_runs(tmp_path):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    path = ROOT / "docs" / "examples" / "observers.ipynb"
    nb = nbformat.read(path, as_version=4)

    def printed(book):
        return "".join(o.get("text", "") for c in book.cells if c.cell_type == "code"
                       for o in c.get("outputs", ()))

    stored = printed(nb)  # stored executed, so that a reader sees its output and figures
    assert "FTESO: 501 rows" in stored and stored.count("gamma = ") == 4
    nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                            resources={"metadata": {"path": str(tmp_path)}}).execute()
    text = printed(nb)
    assert text == stored  # what it prints today is what it shows (the same digits)
    assert "FTESO: 501 rows" in text and "LESO: 501 rows" in text
    assert text.count("gamma = ") == 4
    figures = sum("image/png" in o.get("data", {}) for c in nb.cells
                  if c.cell_type == "code" for o in c.outputs)
    assert figures == 2
    assert list(tmp_path.iterdir()) == []  # it writes nothing
