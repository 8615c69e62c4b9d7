"""Nothing lost, nothing overwritten, nothing outside its folder (issue 13's reproducers):
output folders, locks, run.json under signals, a full disk, SSP packages that try to escape
or explode, inputs that used to end in tracebacks, and a property-based test of the parser."""
import json
import signal
import subprocess
import sys
import tempfile
import time
import warnings
import zipfile
from pathlib import Path

import pytest
from disks import tmpfs

from tmr_cosim.results import read_results
from tmr_cosim.scenario import ScenarioError, check, parse

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper.toml"


def cli(*args, cwd=None, **kw):
    return subprocess.run([sys.executable, "-m", "tmr_cosim.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd or ROOT, **kw)


def _one_line_error(r):
    """Exit status 1, no traceback, and the error first (after the progress lines a slow run
    prints)."""
    assert r.returncode == 1, (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr and "internal error" not in r.stderr, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if not ln.startswith("progress: ")]
    assert lines and lines[0].startswith("error: "), r.stderr


# ------------------------------------------------------------------ output folders
@pytest.mark.slow
def test_an_earlier_run_is_never_overwritten_without_force(tmp_path):
    out = tmp_path / "run"
    assert cli("run", PAPER, "--stop-time", "0.02", "--out", out, "--quiet").returncode == 0
    first = (out / "results.csv").read_bytes()
    r = cli("run", PAPER, "--stop-time", "0.01", "--swap", "observer=LESO", "--out", out,
            "--no-plots")
    _one_line_error(r)
    assert f"{out} holds an earlier run's results (run.json of " in r.stderr
    assert "--force" in r.stderr
    assert (out / "results.csv").read_bytes() == first  # untouched
    # --force replaces it, and no figure of the old run stays beside the new results
    (out / "notes.txt").write_text("mine")
    r = cli("run", PAPER, "--stop-time", "0.01", "--swap", "observer=LESO", "--out", out,
            "--no-plots", "--quiet", "--force")
    assert r.returncode == 0, r.stderr
    assert not (out / "errors.png").exists() and not (out / "trajectory.png").exists()
    assert (out / "notes.txt").read_text() == "mine"  # not ours: kept
    assert 'fmu = "LESO"' in (out / "scenario.toml").read_text()


def test_a_second_run_into_a_busy_folder_is_refused_at_once(tmp_path):
    out = tmp_path / "busy"
    first = subprocess.Popen([sys.executable, "-m", "tmr_cosim.cli", "run", str(PAPER),
                              "--stop-time", "60", "--out", str(out), "--no-plots", "--quiet"],
                             cwd=ROOT, stderr=subprocess.PIPE, text=True)
    try:
        for _ in range(600):
            if (out / ".tmr-cosim.lock").exists():
                break
            time.sleep(0.05)
        t0 = time.monotonic()
        r = cli("run", PAPER, "--stop-time", "0.01", "--out", out, "--no-plots", "--force")
        assert time.monotonic() - t0 < 20
        _one_line_error(r)
        assert f"{out} is in use by another run (process {first.pid})" in r.stderr
    finally:
        first.send_signal(signal.SIGINT)
        first.wait(timeout=120)
    meta = json.loads((out / "run.json").read_text())
    assert meta["status"] == "interrupted"  # the first run's, not mixed with the second's


@pytest.mark.parametrize("name", ["/tmp/X", "../../X", "a/b", "..", ".hidden", ""])
def test_a_scenario_name_must_be_a_folder_name(name):
    text = PAPER.read_text().replace('name = "paper"', f"name = {json.dumps(name)}")
    with pytest.raises(ScenarioError) as info:
        parse(text, "s.toml")
    assert "s.toml: name: error:" in str(info.value) and "is not a folder name" in str(info.value)


@pytest.mark.parametrize("out,needle", [
    ("/proc/no/such", "cannot create the output folder /proc/no/such"),
    ("/dev/null/x", "cannot create the output folder /dev/null/x"),
])
def test_an_unusable_output_folder_is_one_line(out, needle):
    r = cli("run", PAPER, "--stop-time", "0.01", "--out", out, "--no-plots")
    _one_line_error(r)
    assert needle in r.stderr


def test_an_output_folder_that_is_a_file_is_refused(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    r = cli("run", PAPER, "--stop-time", "0.01", "--out", f, "--no-plots")
    _one_line_error(r)
    assert "is a file; choose another --out" in r.stderr


# ------------------------------------------------------------------ signals
def _start_and_signal(out, sig):
    proc = subprocess.Popen([sys.executable, "-m", "tmr_cosim.cli", "run", str(PAPER),
                             "--stop-time", "60", "--out", str(out), "--no-plots",
                             "--output-interval", "0.001"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    for _ in range(1200):  # until it is stepping and has written some rows
        try:
            if json.loads((out / "run.json").read_text())["status"] == "running" and \
                    (out / "results.csv").stat().st_size > 200_000:
                break
        except (OSError, ValueError, KeyError):
            pass
        time.sleep(0.05)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    return proc.returncode, err


@pytest.mark.parametrize("sig,code,status", [(signal.SIGINT, 130, "interrupted"),
                                             (signal.SIGTERM, 143, "terminated")])
@pytest.mark.slow
def test_a_signal_ends_the_run_between_steps_and_run_json_says_so(tmp_path, sig, code, status):
    out = tmp_path / status
    rc, err = _start_and_signal(out, sig)
    assert rc == code, err
    meta = json.loads((out / "run.json").read_text())
    assert meta["status"] == status
    assert f"{status} by {signal.Signals(sig).name} at t = " in err
    assert "fmi2" not in err and "FMU" not in err  # never blamed on an FMU
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no torn line
        res = read_results(out / "results.csv")
    assert len(res) == meta["rows"] > 10
    assert f"results up to the interruption ({meta['rows']} rows)" in err


@pytest.mark.slow
def test_after_sigkill_run_json_says_running_and_the_folder_can_be_taken_over(tmp_path):
    out = tmp_path / "killed"
    rc, _ = _start_and_signal(out, signal.SIGKILL)
    assert rc == -signal.SIGKILL
    assert json.loads((out / "run.json").read_text())["status"] == "running"
    assert (out / ".tmr-cosim.lock").exists()  # left by the dead run
    r = cli("run", PAPER, "--stop-time", "0.01", "--out", out, "--no-plots", "--quiet",
            "--force")
    assert r.returncode == 0, r.stderr  # the stale lock is taken over
    assert json.loads((out / "run.json").read_text())["status"] == "done"


# ------------------------------------------------------------------ a full disk
@pytest.fixture()
def small_disk():
    yield from tmpfs("2m")


def test_a_full_disk_is_one_line_and_the_results_end_on_a_whole_row(small_disk):
    out = small_disk / "run"
    r = cli("run", PAPER, "--stop-time", "10", "--output-interval", "0.0001", "--out", out,
            "--no-plots")
    _one_line_error(r)
    assert f"no space left on {small_disk} after " in r.stderr
    assert f"{out / 'results.csv'} holds the rows up to t = " in r.stderr
    assert "OSError" not in r.stderr and "Errno" not in r.stderr
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # cut back to the last whole row: nothing torn
        res = read_results(out / "results.csv")
    rows = int(r.stderr.split(" after ")[1].split()[0])
    assert len(res) == rows > 100
    t_last = float(r.stderr.split("holds the rows up to t = ")[1].split()[0])
    assert res["time"][-1] == pytest.approx(t_last)


def test_a_torn_last_line_is_skipped_with_a_warning(tmp_path):
    f = tmp_path / "results.csv"
    f.write_text('"time","robot.x","robot.y"\n0.0,1.0,2.0\n0.1,1.5,2.5\n0.2,1.7')
    with pytest.warns(UserWarning, match="the last line is incomplete .2 of 3 fields"):
        res = read_results(f)
    assert list(res["time"]) == [0.0, 0.1] and list(res["robot.y"]) == [2.0, 2.5]


# ------------------------------------------------------------------ SSP packages
SSD = """<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
  xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
  xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"
  version="1.0" name="{name}">
  <ssd:System name="s">{system}</ssd:System>
</ssd:SystemStructureDescription>
"""


def _package(tmp_path, system, name="pkg", extra=(), ssd=None):
    path = tmp_path / f"{name}.ssp"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("SystemStructure.ssd", ssd or SSD.format(name=name, system=system))
        for entry, data in extra:
            zf.writestr(entry, data)
    return path


def _ssp_problem(path):
    from tmr_cosim.load import read

    with pytest.raises(ScenarioError) as info:
        read(path)
    return str(info.value)


@pytest.mark.parametrize("source", ["/etc/passwd", "../../etc/passwd", "resources/../../x.fmu",
                                    "file:///etc/passwd", "http://example.org/x.fmu"])
def test_a_component_source_outside_the_package_is_refused(tmp_path, source):
    system = (f'<ssd:Elements><ssd:Component name="robot" source="{source}"/></ssd:Elements>')
    text = _ssp_problem(_package(tmp_path, system))
    assert "Component 'robot': error: source" in text
    assert "is not a relative path inside the package" in text


@pytest.mark.parametrize("system,needle", [
    ("", "no <ssd:System> element"),
    ('<ssd:Elements><ssd:Component name="robot"/></ssd:Elements>',
     "source None is not a relative path inside the package"),
    ('<ssd:Elements><ssd:Component name="robot" source="resources/x.fmu">'
     '<ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues><ssv:ParameterSet '
     'version="1.0" name="p"><ssv:Parameters><ssv:Parameter name="m"/></ssv:Parameters>'
     '</ssv:ParameterSet></ssd:ParameterValues></ssd:ParameterBinding></ssd:ParameterBindings>'
     '</ssd:Component></ssd:Elements>', "parameter 'm': error: a parameter needs a name and a "
                                        "value element"),
    ('<ssd:Connections><ssd:Connection startElement="a"/></ssd:Connections>',
     "Connection #1: error: a connection needs startElement"),
])
def test_a_malformed_ssd_is_a_scenario_error_naming_the_element(tmp_path, system, needle):
    extra = [("resources/x.fmu", b"not really")]
    if system == "":
        path = _package(tmp_path, "", ssd=SSD.replace('<ssd:System name="s">{system}'
                                                      '</ssd:System>', "").format(name="pkg"))
    else:
        path = _package(tmp_path, system, extra=extra)
    assert needle in _ssp_problem(path)


def test_bad_xml_and_entity_tricks_are_refused(tmp_path):
    bad = _package(tmp_path, "", name="bad", ssd="<ssd:System><unclosed>")
    assert "not well-formed XML" in _ssp_problem(bad)
    laughs = ('<?xml version="1.0"?><!DOCTYPE lolz [<!ENTITY lol "lol"><!ENTITY lol2 '
              '"&lol;&lol;&lol;&lol;">]><ssd:SystemStructureDescription>&lol2;'
              '</ssd:SystemStructureDescription>')
    assert "document type declarations and entities are not allowed" in \
        _ssp_problem(_package(tmp_path, "", name="laughs", ssd=laughs))


def test_a_zip_bomb_is_refused_before_it_is_unpacked(tmp_path, monkeypatch):
    from tmr_cosim import ssp

    monkeypatch.setattr(ssp, "MAX_FMU_BYTES", 1 << 20)
    system = '<ssd:Elements><ssd:Component name="robot" source="resources/x.fmu"/></ssd:Elements>'
    bomb = _package(tmp_path, system, extra=[("resources/x.fmu", bytes(20 << 20))])
    assert bomb.stat().st_size < 100_000  # 20 MB of zeros, packed
    # a temporary folder of this test's own: the machine's /tmp gets other processes' files
    # meanwhile (a compiler's /tmp/cc*.s from the other test worker failed it once)
    private = tmp_path / "tmp"
    private.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(private))
    text = _ssp_problem(bomb)
    assert "is 20971520 bytes unpacked, more than the 1048576 allowed" in text
    assert list(private.iterdir()) == []  # nothing extracted


@pytest.mark.slow
def test_running_an_ssp_leaves_nothing_in_the_temp_folder(tmp_path):
    pkg = tmp_path / "paper.ssp"
    assert cli("export-ssp", PAPER, pkg).returncode == 0
    before = {p.name for p in Path(tempfile.gettempdir()).iterdir() if "ssp" in p.name}
    for args in (("validate", pkg), ("run", pkg, "--stop-time", "0.01", "--out",
                                     tmp_path / "o", "--no-plots", "--quiet")):
        assert cli(*args).returncode == 0
    after = {p.name for p in Path(tempfile.gettempdir()).iterdir() if "ssp" in p.name}
    assert after == before


def test_an_ssd_name_must_be_a_folder_name(tmp_path):
    text = _ssp_problem(_package(tmp_path, "", name="../../X"))
    assert "SystemStructureDescription name: error: '../../X' is not a folder name" in text


# ------------------------------------------------------------------ inputs that leaked tracebacks
@pytest.mark.parametrize("edit,needle", [
    (("stop = 120.0", "stop = 1" + "0" * 400), "experiment.stop: error: 1000000000"),
    (("start = 0.0", "start = -1e308"), None),
    (("step = 1e-4", "step = 5e-324"), "more than the 1e+08 a run may take (set TMR_MAX_STEPS"),
    (("output_interval = 1e-2", "output_interval = 1e308"), "experiment.output_interval"),
    (('fmu = "TrackedRobot"', 'fmu = "' + "a" * 300 + '"'), "robot: error: fmu = 'aaaa"),
    (('fmu = "TrackedRobot"\n', 'fmu = "TrackedRobot"\nparameters = { x0 = 1' + "0" * 400
      + " }\n"), "robot.x0: error: parameter value 1000"),
])
@pytest.mark.slow
def test_fuzzed_inputs_are_one_line_errors(tmp_path, edit, needle):
    text = PAPER.read_text()
    assert edit[0] in text, edit[0]
    f = tmp_path / "s.toml"
    f.write_text(text.replace(edit[0], edit[1], 1).replace("stop = 120.0", "stop = 1e308")
                 if edit[0] == "start = 0.0" else text.replace(edit[0], edit[1], 1))
    r = cli("validate", f)
    _one_line_error(r)
    if needle:
        assert needle in r.stderr, r.stderr


@pytest.mark.slow
def test_a_parameter_out_of_range_is_caught_before_anything_starts(tmp_path):
    r = cli("validate", PAPER, "--set", "robot.m=-1")
    _one_line_error(r)
    assert "command line: --set robot.m=-1 (robot.m): error: parameter m = -1 is outside its " \
           "allowed range: > 0" in r.stderr
    out = tmp_path / "never"
    r = cli("run", PAPER, "--set", "robot.m=-150", "--out", out)
    _one_line_error(r)
    assert not out.exists()  # refused before any folder was made
    r = cli("validate", PAPER, "--set", "controller.l1=3", "--set", "noise.kind=9")
    assert "l2 (1 - 1/l1) = 1.3333333333333335 must be < 1" in r.stderr
    assert "parameter kind = 9 is outside its allowed range: one of 0 (none)" in r.stderr


def test_a_bad_set_or_swap_is_blamed_on_the_command_line():
    r = cli("validate", PAPER, "--set", "nobody.m=1")
    _one_line_error(r)
    assert "command line: --set nobody.m=1: error: no block named 'nobody'" in r.stderr
    r = cli("validate", PAPER, "--swap", "observer=NoSuch.fmu")
    _one_line_error(r)
    assert "command line: --swap observer=NoSuch.fmu (observer): error: unknown FMU" in r.stderr


@pytest.mark.slow
def test_info_on_a_file_that_is_not_an_fmu_and_plot_on_a_foreign_csv(tmp_path):
    f = tmp_path / "x.fmu"
    f.write_text("hello")
    r = cli("info", f)
    _one_line_error(r)
    assert "not an FMI 2.0 FMU" in r.stderr
    csv = tmp_path / "x.csv"
    csv.write_text('"time","foo.bar"\n0,1\n1,2\n')
    r = cli("plot", csv)
    _one_line_error(r)
    assert "no figure drawn" in r.stderr


def test_a_bug_is_one_line_with_the_way_to_the_traceback(tmp_path):
    code = ("import sys; from tmr_cosim import cli; "
            "cli.COMMANDS['info'] = lambda args: {}['boom']; sys.exit(cli.main(['info', 'x']))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.strip() == ("internal error: KeyError: 'boom'; rerun with --debug for the "
                                "traceback")
    code = code.replace("['info', 'x']", "['info', 'x', '--debug']")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert "Traceback" in r.stderr  # --debug after the subcommand


# ------------------------------------------------------------------ property-based
hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings, strategies as st  # noqa: E402

_SCALARS = st.one_of(st.integers(min_value=-10**30, max_value=10**30),
                     st.floats(allow_nan=True, allow_infinity=True), st.booleans(),
                     st.text(max_size=20), st.just("1" + "0" * 400))
_LINES = PAPER.read_text().splitlines()


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return {float("inf"): "inf", float("-inf"): "-inf"}.get(v, "nan" if v != v else repr(v))
    if isinstance(v, str) and v.startswith("1000"):
        return v
    return json.dumps(v) if isinstance(v, str) else str(v)


@st.composite
def mutated_scenarios(draw):
    lines = list(_LINES)
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, len(lines) - 1))
        kind = draw(st.sampled_from(["value", "delete", "garbage", "duplicate"]))
        line = lines[i]
        if kind == "value" and "=" in line:
            key = line.split("=", 1)[0]
            lines[i] = f"{key}= {_toml_value(draw(_SCALARS))}"
        elif kind == "delete":
            del lines[i]
        elif kind == "garbage":
            lines[i] = draw(st.text(max_size=30))
        else:
            lines.insert(i, line)
    return "\n".join(lines)


@pytest.fixture(scope="module")
def interfaces_cache(fmu_dir):
    from tmr_cosim.fmu import FMUCache

    cache = FMUCache()
    yield cache, fmu_dir
    cache.cleanup()


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                    HealthCheck.function_scoped_fixture])
@given(text=mutated_scenarios())
def test_every_mutated_scenario_parses_and_checks_or_is_a_scenario_error(interfaces_cache,
                                                                         text):
    cache, fmu_dir = interfaces_cache
    try:
        sc = parse(text, "fuzz.toml")
        check(sc, cache, fmu_dir)
    except ScenarioError:
        pass
