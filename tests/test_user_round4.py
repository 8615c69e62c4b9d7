"""What a user meets, round four (issue 38)."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def cli(*args, timeout=900, env=None, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "tmr_cosim.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd, timeout=timeout, env=env)


# ------------------------------------------------------- item 1: the first run says what it does
@pytest.mark.slow
def test_the_first_run_shows_its_build_as_it_goes_and_the_api_stays_quiet(tmp_path):
    """`tmr-cosim run` on FMUs not yet built shows the build before the run, a line per FMU
    (it printed nothing for minutes, and `built ...` only after the run); the API's simulate
    builds silently."""
    sc = tmp_path / "noise.toml"
    sc.write_text('name = "n"\nconnections = []\n[experiment]\nstop = 0.01\nstep = 1e-3\n'
                  '[blocks.noise]\nfmu = "Noise"\n')
    env = dict(os.environ, TMR_FMU_DIR=str(tmp_path / "fmus"))
    r = cli("run", sc, "--no-plots", "--out", tmp_path / "o", env=env)
    assert r.returncode == 0, r.stderr
    lines = r.stderr.splitlines()
    first = next(i for i, ln in enumerate(lines) if ln.startswith("building Noise "))
    assert "missing or stale" in lines[first] and str(tmp_path / "fmus") in lines[first]
    assert any(ln.startswith(f"built {tmp_path / 'fmus' / 'Noise.fmu'} (") for ln in
               lines[first + 1:]), r.stderr
    assert "wrote" in r.stdout  # and the run after it
    env = dict(os.environ, TMR_FMU_DIR=str(tmp_path / "fmus2"))
    code = (f"import tmr_cosim; run = tmr_cosim.simulate({str(sc)!r}); "
            "print(run.built)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                       cwd=tmp_path, timeout=900)
    assert r.returncode == 0 and r.stdout.strip() == "['Noise']", (r.stdout, r.stderr)
    assert "built" not in r.stderr and "building" not in r.stderr, r.stderr


# ----------------------------------------------- item 2: docs/api.md's signatures are the code's
def _doc_signatures() -> dict:
    """``{name: [(parameter, default text or None), ...]}`` from docs/api.md's table of
    functions (``*`` and ``**name`` kept as they are written)."""
    import re

    text = (ROOT / "docs" / "api.md").read_text()
    found = {}
    for line in text.splitlines():
        m = re.match(r"\| `(\w+)\((.*?)\)` ", line)
        if not m:
            continue
        items, depth, cur = [], 0, ""
        for ch in m.group(2):
            depth += ch in "([{" and 1 or ch in ")]}" and -1 or 0
            if ch == "," and depth == 0:
                items.append(cur.strip())
                cur = ""
            else:
                cur += ch
        if cur.strip():
            items.append(cur.strip())
        found[m.group(1)] = [tuple(i.split("=", 1)) if "=" in i else (i, None) for i in items]
    return found


def test_the_api_page_gives_every_function_with_the_codes_signature():
    """Every function of docs/api.md's table, with every parameter the code has, in its
    order, its kind (positional, keyword-only after `*`, `**`) and its default: a value
    written is the code's default; a keyword written without one defaults to None (the
    page says so)."""
    import inspect

    import tmr_cosim

    doc = _doc_signatures()
    assert set(doc) == set(tmr_cosim._API) - {"Result", "Comparison"}, set(doc)
    for name, params in doc.items():
        sig = inspect.signature(getattr(tmr_cosim, name))
        expected = []
        star = False
        for p in sig.parameters.values():
            if p.kind is p.KEYWORD_ONLY and not star:
                expected.append(("*", None))
                star = True
            if p.kind is p.VAR_KEYWORD:
                expected.append((f"**{p.name}", None))
                continue
            expected.append((p.name, p.default))
        assert [n for n, _ in params] == [n for n, _ in expected], name
        for (pname, written), (_, default) in zip(params, expected):
            if pname.startswith("*"):
                continue
            if written is None:
                assert default is None or default is inspect.Parameter.empty, \
                    (name, pname, default)
            else:
                assert written == repr(default), (name, pname, written, default)


# ------------------------------------- item 3: a script's broad except does not swallow a stop
_SCRIPT = """
import sys, tmr_cosim
try:
    if sys.argv[1] == "run":
        tmr_cosim.simulate("paper", stop_time=60, out=sys.argv[2])
    else:
        tmr_cosim.run_sweep("observers", stop_time=5, workers=1, out=sys.argv[2])
except Exception as exc:
    print("swallowed", type(exc).__name__, flush=True)
except KeyboardInterrupt as exc:
    print("stopped:", exc, flush=True)
    sys.exit(getattr(exc, "exit_code", 130))
print("carried on", flush=True)
"""


@pytest.mark.slow
@pytest.mark.parametrize("what", ["run", "sweep"])
def test_sigterm_to_a_script_is_not_swallowed_by_except_exception(tmp_path, what):
    """SIGTERM into a script's simulate or run_sweep: the interruption goes past its
    `except Exception` (SweepInterrupted was a RuntimeError: the script carried on), and the
    sweep's message speaks of the call, not of a command a script does not have."""
    import json
    import signal
    import time

    out = tmp_path / "o"
    proc = subprocess.Popen([sys.executable, "-c", _SCRIPT, what, str(out)], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    mark = out / ("run.json" if what == "run" else "sweep.csv")
    t0 = time.monotonic()
    while True:  # running: its record says so (a run), or its table has a row (a sweep)
        try:
            text = mark.read_text()
            if (json.loads(text).get("status") == "running" if what == "run"
                    else text.count("\n") >= 2):
                break
        except (OSError, ValueError):
            pass
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - t0 < 600
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=300)
    assert "swallowed" not in stdout and "carried on" not in stdout, (stdout, stderr)
    assert proc.returncode == 143 and "stopped: terminated" in stdout, (stdout, stderr)
    if what == "sweep":
        assert "the same call (run_sweep with this out) resumes the others" in stdout


# -------------------------------- item 4: one of our FMUs with another platform's binaries only
def test_our_fmu_with_only_another_platforms_binaries_says_so(fmu_dir, tmp_path):
    """FTESO.fmu repacked with binaries/linux64 renamed to binaries/win64: the platform is
    said, as for another tool's FMU (it was "binaries/linux64/FTESO.so is missing; rebuild
    it", and a file given by path cannot be rebuilt)."""
    import zipfile

    bad = tmp_path / "FTESO_win.fmu"
    with zipfile.ZipFile(fmu_dir / "FTESO.fmu") as zin, zipfile.ZipFile(bad, "w") as zout:
        for info in zin.infolist():
            data = zin.read(info)
            info.filename = info.filename.replace("binaries/linux64/", "binaries/win64/")
            zout.writestr(info, data)
    r = cli("validate", "paper", "--swap", f"observer={bad}")
    assert r.returncode == 1, r.stderr
    assert "FTESO_win.fmu cannot run on this machine (Linux x86_64): it has no " \
        "binaries/linux64/FTESO.so (binaries for win64 only)" in r.stderr, r.stderr
    assert "rebuild" not in r.stderr


# ----------------------------------------------------- item 9: API messages say what was given
@pytest.mark.parametrize("swap, given", [
    (["FTESO", "LESO"], "not the list ['FTESO', 'LESO']"),
    ("LESO", "not the str 'LESO'"),
    ({"observer": "LESO", "robot": "TrackedRobot"}, "not a dict of 2 blocks"),
])
def test_compare_says_what_it_was_given_not_a_dict_the_user_never_wrote(swap, given):
    import tmr_cosim

    with pytest.raises(tmr_cosim.ScenarioError) as info:
        tmr_cosim.compare("paper", swap)
    message = str(info.value)
    assert "compare varies one block: give it and its variants as a dict of one entry, " \
        "such as {'observer': ['FTESO', 'LESO']}, " + given in message, message


# ------------------------------------------------ item 8: a mistyped block's name is suggested
def test_a_mistyped_block_table_is_one_problem_that_names_the_declared_block(tmp_path):
    """[blocks.observr] in the paper's scenario: one problem for 'observer', with how many
    connections name it and the declared, unconnected 'observr' suggested (13 lines of "no
    block named 'observer'" before, and observr never named)."""
    text = (ROOT / "scenarios" / "paper.toml").read_text()
    assert "[blocks.observer]" in text
    f = tmp_path / "observr.toml"
    f.write_text(text.replace("[blocks.observer]", "[blocks.observr]"))
    r = cli("validate", f)
    assert r.returncode == 1
    lines = [ln for ln in r.stderr.splitlines() if "error:" in ln and "problem" not in ln]
    assert lines == [f"  {f}: observer: error: no block named 'observer', which 13 connections "
                     "name (robot.x -> observer.x, robot.y -> observer.y, robot.theta -> "
                     "observer.theta and 10 more); did you mean 'observr', declared and "
                     "connected to nothing?"], r.stderr


# --------------------------------------------------------- item 6: hints that point the right way
def test_a_swapped_block_that_diverges_is_named_not_the_stable_step(tmp_path):
    """An observer swapped in that diverges at the default 0.1 ms step: the message names it
    as the likelier cause (it said the step may be too large, try 1e-05), and says nothing of
    the step; at a step past the stable 0.35 ms the step's hint stays."""
    import cfmus

    if cfmus.compiler() is None:
        pytest.skip("no C compiler")
    fmu = cfmus.c_observer(tmp_path, defines=("INF_AFTER=20",))
    r = cli("run", "paper", "--swap", f"observer={fmu}", "--stop-time", "0.01", "--no-plots",
            "--out", tmp_path / "o")
    assert r.returncode == 1, r.stderr
    line = next(ln for ln in r.stderr.splitlines() if ln.startswith("error:"))
    assert "observer.v_hat = inf after the step to t = 0.002" in line, line
    assert f"the swapped-in block observer (--swap observer={fmu}) is the likelier cause: " \
        "the paper's loop is stable at a step of 0.0001 s with its own blocks" in line, line
    assert "may be too large" not in line and "--step-size" not in line
    from tmr_cosim.plan import NonFiniteError
    from tmr_cosim.scenario import parse

    swapped = parse((ROOT / "scenarios" / "paper.toml").read_text(), "paper.toml") \
        .with_overrides(swap=[f"observer={fmu}"])
    for step, step_hint in ((1e-4, False), (3e-4, False), (5e-4, True), (1e-3, True)):
        exc = NonFiniteError("kinematic", "dv_c", 0.1, float("inf"), step)
        assert ("may be too large" in str(exc)) is step_hint, (step, str(exc))
        assert bool(exc.hint(swapped)) is not step_hint, step


def test_the_step_controls_default_smallest_step_is_said_to_be_the_default():
    r = cli("validate", "paper", "--step-tolerance", "1e-3")
    assert r.returncode == 1
    assert "steps of the default step_min, step / 100 = 1e-06 s, from 0.0 to 120.0 s would " \
        "be 1.2e+08 steps" in r.stderr and "--step-min on the command line" in r.stderr, \
        r.stderr


def test_the_loop_error_for_an_fmi3_fmu_names_fmi3(tmp_path):
    """The rule that an FMU declaring no dependencies has every output depend on every input
    is said under the FMU's own standard (it said FMI 2.0 for an FMI 3.0 FMU)."""
    from tmr_cosim.scenario.order import _assumed_error

    class Iface:
        model_name, fmi_version = "M", "3.0"

    class Sc:
        origins = {}

    said = []
    _assumed_error(Sc, {"m": Iface}, {"m": ["y"]}, "m.y -> m.u",
                   lambda where, msg, origin=None: said.append(msg))
    assert "(FMI 3.0 then has every output depend on every input)" in said[0], said


# --------------------------------------- item 10: the time to go, measured on the stepping alone
def test_the_time_to_go_is_measured_from_the_first_step_and_given_once_it_means_something(
        monkeypatch):
    """14 s of start-up, then steps at a steady rate: the first line gives no estimate (it
    said 'about 166812 s to go' at 0.0 %); later ones the rate of the steps alone."""
    import io

    from tmr_cosim import progress as pg

    clock = [0.0]
    monkeypatch.setattr(pg._time, "perf_counter", lambda: clock[0])
    stream = io.StringIO()
    p = pg.Progress(1000, True, delay=0.0, every=0.0, stream=stream)
    clock[0] = 14.0  # the start-up
    p.update(1, 0.0001)
    clock[0] = 24.0  # 100 steps in 10 s
    p.update(101, 0.0101)
    lines = stream.getvalue().splitlines()
    assert lines[0].endswith("14 s elapsed, estimating the time to go"), lines
    assert lines[1].endswith("24 s elapsed, about 90 s to go"), lines  # 899 steps at 0.1 s


# --------------------------------------------------- item 5: a new block declares its own units
def test_every_unit_of_the_table_reads_the_same_from_its_symbols():
    """The hand-written table of units against the reading of their names (two paths)."""
    from tmr_core.variables import UNITS, read_unit

    for name, exponents in list(UNITS.items()):
        assert read_unit(name) == exponents, name


@pytest.mark.parametrize("unit, message", [
    ("furlong/s", "'furlong' is not a symbol with an exponent"),
    ("m/s/s", "more than one '/'"),
    ("m^2", "'m^2' is not a symbol with an exponent"),
])
def test_a_unit_that_cannot_be_read_says_the_syntax_and_where_the_table_is(unit, message):
    from tmr_core.variables import param

    with pytest.raises(ValueError) as info:
        param("L2", 1.0, unit, "a gain")
    text = str(info.value)
    assert text.startswith(f"variable L2: unit {unit!r} cannot be read (") and message in text
    assert "symbols: m, s, kg, rad" in text and "UNITS in tmr_core/variables.py" in text


@pytest.mark.slow
def test_a_new_block_with_a_unit_of_its_own_builds_and_declares_it(tmp_path):
    """param('L2', 1e4, '1/s2', ...) in a new-block observer: it builds, and its model
    description defines 1/s2 as s^-2 (it was "unit '1/s2' is not in UNITS")."""
    import zipfile
    from xml.etree import ElementTree as ET

    env = dict(os.environ, TMR_FMU_DIR=str(tmp_path / "fmus"))
    work = tmp_path / "work"
    work.mkdir()
    r = cli("new-block", "MyObs", "--like", "LESO", cwd=work, env=env)
    assert r.returncode == 0, r.stderr
    script = work / "blocks" / "MyObs.py"
    text = script.read_text()
    assert "    VARIABLES = (\n" in text, text
    script.write_text(text.replace("    VARIABLES = (\n", '    VARIABLES = (\n        param('
                                   '"L2", 1e4, "1/s2", "a gain of my own"),\n', 1))
    r = cli("build", "MyObs", "--dest", tmp_path / "fmus", cwd=work, env=env)
    assert r.returncode == 0, r.stderr
    with zipfile.ZipFile(tmp_path / "fmus" / "MyObs.fmu") as zf:
        root = ET.fromstring(zf.read("modelDescription.xml"))
    unit = root.find("UnitDefinitions/Unit[@name='1/s2']/BaseUnit")
    assert unit is not None and unit.attrib == {"s": "-2"}, ET.tostring(root)[:400]
    var = root.find("ModelVariables/ScalarVariable[@name='L2']/Real")
    assert var is not None and var.get("unit") == "1/s2"


# ------------------------------------------------- item 14: the figures the docs quote, measured
@pytest.mark.slow
def test_the_torque_swings_docs_actuators_quotes_are_the_runs(tmp_path):
    """docs/actuators.md's oscillation of the commanded torque with the motors: 27 zero
    crossings between 1.37 and 2.07 s, half-waves of about 700 N·m at first, 250 near 1.91 s,
    84 at 2.00-2.02 s, and the last three 9.0, 9.2 and 0.7 N·m; then within -5 and -1 N·m
    (it said "±80 N·m at the end", where the last swings are 9 and 0.7)."""
    import numpy as np

    from tmr_cosim.results import read_results

    r = cli("run", "scenarios/paper_motors.toml", "--stop-time", "3", "--output-interval",
            "1e-4", "--no-plots", "--quiet", "--out", tmp_path / "m")
    assert r.returncode == 0, r.stderr
    d = read_results(tmp_path / "m" / "results.csv", columns=["controller.tau_l"])
    t, u = d["time"], d["controller.tau_l"]
    z = np.flatnonzero(np.sign(u[1:]) != np.sign(u[:-1]))
    z = z[t[z] >= 1.3]
    assert len(z) == 27 and round(t[z[0]], 2) == 1.37 and round(t[z[-1]], 2) == 2.07
    peaks = [(float(t[a]), float(abs(u[a + 1:b + 1]).max())) for a, b in zip(z[:-1], z[1:])]
    assert all(650 < p < 800 for _, p in peaks[:4]), peaks
    assert all(220 < p < 280 for s, p in peaks if 1.88 < s < 1.93), peaks
    assert [round(p) for s, p in peaks if 2.0 < s < 2.01] == [84], peaks
    assert [round(p, 1) for _, p in peaks[-3:]] == [9.0, 9.2, 0.7], peaks
    after = u[t >= 2.07]
    assert -5 < after.min() and after.max() < -1



# -------------------------------------------- item 13: the SSP's parameters in every host at once
@pytest.mark.slow
def test_an_ssp_with_two_blocks_parameters_applies_both_in_libcosim(fmu_dir, fmu_cache,
                                                                   tmp_path):
    """The robot's mass and the noise's kind set: one ParameterSet name for the whole
    scenario (a host that applies one named set, Ecos, got one block's values, never two),
    and libcosim applies both: its run equals our Jacobi master's with the same settings."""
    import json
    from xml.etree import ElementTree as ET
    import zipfile

    from test_ssp import LIBCOSIM
    from tmr_cosim.master import Execution
    from tmr_cosim.load import read
    from tmr_cosim.scenario import check
    from tmr_cosim.ssp import export_ssp

    stop, h = 0.3, 1e-4
    sc = read(ROOT / "scenarios" / "paper.toml").with_overrides(
        stop=stop, output_interval=0.1, set_=["robot.m=140", "noise.kind=2"])
    ssp = export_ssp(check(sc, fmu_cache, fmu_dir), tmp_path / "paper.ssp")
    with zipfile.ZipFile(ssp) as zf:
        ssd = ET.fromstring(zf.read("SystemStructure.ssd"))
    names = {e.get("name") for e in ssd.iter("{http://ssp-standard.org/SSP1/SystemStructure"
                                             "ParameterValues}ParameterSet")}
    assert names == {sc.name}, names
    r = subprocess.run([sys.executable, "-c", LIBCOSIM, str(ssp), str(h), str(stop)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    theirs = json.loads(r.stdout.strip().splitlines()[-1])
    res = Execution(check(sc.with_overrides(algorithm="jacobi", input_interpolation="none"),
                          fmu_cache, fmu_dir), tmp_path / "ours", cache=fmu_cache,
                    quiet=True).run().load()
    default = Execution(check(read(ROOT / "scenarios" / "paper.toml").with_overrides(
        stop=stop, output_interval=0.1, algorithm="jacobi", input_interpolation="none"),
        fmu_cache, fmu_dir), tmp_path / "default", cache=fmu_cache, quiet=True).run().load()
    for k, v in theirs.items():
        assert res[k][-1] == pytest.approx(v, rel=1e-9, abs=1e-12), k
    assert abs(default["controller.tau_v"][-1] - theirs["controller.tau_v"]) > 1e-6


@pytest.mark.slow
def test_the_readme_counts_the_fast_tier_as_pytest_collects_it(tmp_path):
    """README's "N tests" of the fast tier is what pytest collects for -m "not slow" (it said
    341 where 351 were collected)."""
    import re

    r = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q", "-m",
                        "not slow", "-n", "0", "-p", "no:cacheprovider"], cwd=ROOT,
                       capture_output=True, text=True, timeout=600,
                       env=dict(os.environ, TMR_TEST_RUN_DIR=str(tmp_path)))
    found = re.search(r"(\d+)/\d+ tests collected", r.stdout)
    assert found, r.stdout[-2000:]
    readme = (ROOT / "README.md").read_text()
    said = re.search(r"runs the fast tier \(.*?\): (\d+) tests in", readme, re.S)
    assert said and said.group(1) == found.group(1), (said and said.group(1), found.group(1))


# ----------------------------- item 7: the paper's values in the rows of the paper's reading only
def test_the_compare_table_gives_the_papers_values_in_the_znn_rows_only():
    """The paper's Table 4 is of the ZNN error: its values stand in the znn rows and nowhere
    else (they were repeated in the estimation rows: 0.0005287 in both ∫|e_v| rows), and a
    failed variant is listed under the table with its reason."""
    from tmr_cosim.paper_model import PAPER_TABLE4, format_indices_table

    ind = {"znn": {"IAE_v": 1.0, "IAE_omega": 2.0, "ITAE_v": 3.0, "ITAE_omega": 4.0},
           "estimation": {"IAE_v": 5.0, "IAE_omega": 6.0, "ITAE_v": 7.0, "ITAE_omega": 8.0}}
    text = format_indices_table({"FTESO": ind}, PAPER_TABLE4, {"MyObserver": "failed: x"})
    lines = text.splitlines()
    znn = [ln for ln in lines if ln.startswith("znn ")]
    est = [ln for ln in lines if ln.startswith("estimation ")]
    assert len(znn) == len(est) == 4
    assert all(ln.split()[-1] == f"{v:.4g}" for ln, v in zip(znn, PAPER_TABLE4["FTESO"].values()))
    assert not any(f"{v:.4g}" in ln for ln in est for v in PAPER_TABLE4["FTESO"].values())
    assert lines[-1] == "MyObserver: failed: x"
