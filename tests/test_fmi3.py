"""The blocks as FMI 3.0 Co-Simulation FMUs (tmr_cosim.fmi3_export, tmr-fmi3): valid model
descriptions that say what the FMI 2.0 ones say, the same results in fmpy and in this
master (held inputs to the bit; interpolated inputs by intermediate update to round-off, and
to the bit where the host answers with the FMI 2.0 slave's own arithmetic), a loop mixing
both standards, the refusals, and the shim under AddressSanitizer."""
from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import pytest

import cfmus
from fmpy.validation import validate_fmu

from tmr_cosim.build import BLOCKS

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"
EMPTY_ENV = {"PATH": "/usr/bin:/bin"}
TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String"}


def _md(path: Path) -> ET.Element:
    with zipfile.ZipFile(path) as zf:
        return ET.fromstring(zf.read("modelDescription.xml"))


@pytest.mark.parametrize("block", BLOCKS)
def test_every_fmi3_fmu_is_valid_and_declares_what_its_fmi2_twin_does(fmu_dir, block):
    fmu3 = fmu_dir / "fmi3" / f"{block}.fmu"
    assert validate_fmu(str(fmu3)) == []
    md2, md3 = _md(fmu_dir / f"{block}.fmu"), _md(fmu3)
    assert md3.get("fmiVersion") == "3.0" and md3.get("instantiationToken", "").startswith("{")
    assert "tmr-fmi3" in md3.get("generationTool") and md3.get("modelName") == block
    # the der(<state>) variables serve Model Exchange, which both FMUs have or lack together:
    # the same value references, FMI 3.0's derivative naming the state's value reference
    # where FMI 2.0's names its index, and the same state order
    every = list(md2.iterfind("ModelVariables/ScalarVariable"))
    svs = [sv for sv in every if not sv.get("name").startswith("der(")]
    ders = [sv for sv in every if sv.get("name").startswith("der(")]
    vars3 = {v.get("name"): v for v in md3.find("ModelVariables")}
    assert (md3.find("ModelExchange") is not None) == (md2.find("ModelExchange") is not None)
    assert not ders or md2.find("ModelExchange") is not None
    assert len(ders) == len(md3.findall("ModelStructure/ContinuousStateDerivative"))
    for sv in ders:
        state = every[int(sv.find("Real").get("derivative")) - 1]
        assert sv.get("name") == f"der({state.get('name')})"
        v3 = vars3[sv.get("name")]
        assert v3.get("valueReference") == sv.get("valueReference")
        assert v3.get("derivative") == state.get("valueReference")
    vr_of2 = {str(i): sv.get("valueReference") for i, sv in enumerate(every, 1)}
    assert [d.get("valueReference") for d in
            md3.iterfind("ModelStructure/ContinuousStateDerivative")] == \
        [vr_of2[u.get("index")] for u in md2.iterfind("ModelStructure/Derivatives/Unknown")]
    for sv in svs:
        (kind,) = [c for c in sv if c.tag in TYPES]
        v3 = vars3[sv.get("name")]
        assert v3.tag == TYPES[kind.tag]
        for attr in ("valueReference", "causality", "variability", "initial"):
            assert v3.get(attr) == sv.get(attr), (sv.get("name"), attr)
        for attr in ("unit", "start"):
            if kind.tag != "String":
                assert v3.get(attr) == kind.get(attr), (sv.get("name"), attr)
    time = vars3["time"]
    assert time.get("causality") == "independent" and \
        int(time.get("valueReference")) == len(svs)
    vr_of = {str(i): sv.get("valueReference")
             for i, sv in enumerate(md2.iterfind("ModelVariables/ScalarVariable"), 1)}
    deps2 = {vr_of[u.get("index")]: sorted(vr_of[d] for d in u.get("dependencies").split())
             for u in md2.iterfind("ModelStructure/Outputs/Unknown")}
    deps3 = {o.get("valueReference"): sorted(o.get("dependencies", "").split())
             for o in md3.iterfind("ModelStructure/Output")}
    assert deps3 == deps2
    cs = md3.find("CoSimulation")
    asks = block in ("TrackedRobot", "FTESO", "LESO", "FESO")
    assert cs.get("providesIntermediateUpdate") == ("true" if asks else "false")
    asked = {v.get("name") for v in vars3.values() if v.get("intermediateUpdate") == "true"}
    inputs = {sv.get("name") for sv in svs if sv.get("causality") == "input"}
    assert asked == (inputs if asks else set())
    with zipfile.ZipFile(fmu3) as zf:
        names = zf.namelist()
    assert f"binaries/x86_64-linux/{block}.so" in names
    assert not [n for n in names if n.startswith("binaries/linux64/")]


def test_fmpy_runs_the_fmi3_fmus_to_the_fmi2_ones_bits(fmu_dir, tmp_path):
    """fmpy's simulate_fmu of every FMU for 0.1 s and the paper's loop stepped by hand
    (Jacobi, held inputs, 300 steps), in an environment of PATH only: FMI 3.0 = FMI 2.0."""
    from tmr_cosim.load import read

    sc = read(ROOT / "scenarios" / "paper.toml")
    wiring = tmp_path / "paper.json"
    wiring.write_text(json.dumps({"blocks": {b.name: b.fmu for b in sc.blocks},
                                  "connections": [str(c) for c in sc.connections],
                                  "all": list(BLOCKS)}))
    runs = []
    for extra in ([], ["3"]):
        r = subprocess.run([sys.executable, str(DATA / "fmpy_run.py"), str(fmu_dir),
                            str(wiring), "300", *extra], capture_output=True, text=True,
                           timeout=900, env=EMPTY_ENV)
        assert r.returncode == 0, r.stderr[-3000:]
        runs.append(json.loads(r.stdout))
    assert runs[1]["simulate_fmu"] == runs[0]["simulate_fmu"]
    assert runs[1]["loop"] == runs[0]["loop"]


def test_a_python_host_answering_intermediate_updates_gets_the_fmi2_ramps_bits(fmu_dir):
    """The robot alone, 50 steps of 1 ms (10 RK4 sub-steps each): FMI 2.0 with input
    derivatives against FMI 3.0 whose host answers every intermediate update with u + du (t' -
    t), the arithmetic the FMI 2.0 slave does itself: the same state, to the bit; held inputs
    give another one (so the updates are used)."""
    r = subprocess.run([sys.executable, str(DATA / "fmi3_ramps.py"), str(fmu_dir)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    got = json.loads(r.stdout)
    assert got["fmi3"] == got["fmi2"]
    assert got["held"] != got["fmi2"]
    assert got["updates"] == 50 * (3 * 10 - 1)  # every stage but the step's start
    assert got["time"] == pytest.approx(50 * 1e-3, rel=1e-12)  # the independent variable


FMUSIM = Path.home() / ".cache" / "tmr-hosts" / "fmusim" / "bin" / "fmusim"


@pytest.mark.skipif(not FMUSIM.is_file(), reason="fmusim is not built "
                    "(../shared/hosts/build-fmusim.sh)")
@pytest.mark.parametrize("block", BLOCKS)
def test_fmusim_runs_each_fmi3_fmu_as_its_fmi2_twin(fmu_dir, tmp_path, block):
    """Reference-FMUs' fmusim, PATH only: 0.1 s at 1 ms, the same CSV from both standards."""
    out = {}
    for version, path in (("2", fmu_dir / f"{block}.fmu"),
                          ("3", fmu_dir / "fmi3" / f"{block}.fmu")):
        csv_file = tmp_path / f"{version}.csv"
        r = subprocess.run([str(FMUSIM), "--interface-type", "cs", "--stop-time", "0.1",
                            "--output-interval", "1e-3", "--output-file", str(csv_file),
                            str(path)], capture_output=True, text=True, env=EMPTY_ENV,
                           timeout=300)
        assert r.returncode == 0, (version, r.stdout + r.stderr)
        out[version] = csv_file.read_text()
    assert out["3"].count("\n") == 102 and out["3"] == out["2"]


def _run(tmp_path, name, *args):
    out = tmp_path / name
    r = subprocess.run([sys.executable, "-m", "tmr_cosim", "run", "paper", "--stop-time", "0.3",
                        "--output-interval", "0", "--no-plots", "--quiet", "--out", str(out),
                        *args], capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    with open(out / "results.csv") as f:
        rows = list(csv.reader(f))
    return rows, json.loads((out / "run.json").read_text())


def _largest_difference(a, b) -> float:
    return max(abs(float(x) - float(y)) for ra, rb in zip(a[1:], b[1:])
               for x, y in zip(ra[1:], rb[1:]))


@pytest.mark.slow
@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_the_paper_loop_of_fmi3_fmus_equals_the_fmi2_loop(tmp_path, fmu_dir, algorithm):
    """Held inputs: every value of every step to the bit.  Interpolated inputs (the FMI 3.0
    FMUs ask for theirs by intermediate update): not to the bit, because an output that reads
    an input at the step's end sees u + du (t + h - t) from the master instead of the FMI 2.0
    slave's u + du h; the difference stays at round-off, four orders of magnitude and more
    below what interpolation itself changes (against held inputs)."""
    held2, _ = _run(tmp_path, "h2", "--algorithm", algorithm, "--input-interpolation", "none")
    held3, meta = _run(tmp_path, "h3", "--algorithm", algorithm, "--input-interpolation",
                       "none", "--fmi-version", "3")
    assert len(held2) == 3002 and held3 == held2
    assert meta["provenance"]["overrides"]["fmi_version"] == "3"
    lin2, _ = _run(tmp_path, "l2", "--algorithm", algorithm)
    lin3, _ = _run(tmp_path, "l3", "--algorithm", algorithm, "--fmi-version", "3")
    assert lin3[0] == lin2[0] and lin3[1] == lin2[1]  # the start is the same
    rounding = _largest_difference(lin2, lin3)
    effect = _largest_difference(lin2, held2)
    assert 0 < rounding < 1e-4 * effect, (rounding, effect)


@pytest.mark.slow
def test_a_loop_mixing_fmi2_and_fmi3_blocks(tmp_path, fmu_dir):
    """The robot and the observer as FMI 3.0 FMUs, the rest FMI 2.0 (a block's fmi_version),
    held inputs: the FMI 2.0 loop's bits; the resolved scenario says which block is which."""
    text = (ROOT / "scenarios" / "paper.toml").read_text()
    for block in ("robot", "observer"):
        text = text.replace(f"[blocks.{block}]\n", f"[blocks.{block}]\nfmi_version = 3\n")
    mixed = tmp_path / "mixed.toml"
    mixed.write_text(text)
    base, _ = _run(tmp_path, "two", "--input-interpolation", "none")
    out = tmp_path / "mixed"
    r = subprocess.run([sys.executable, "-m", "tmr_cosim", "run", str(mixed), "--stop-time",
                        "0.3", "--output-interval", "0", "--input-interpolation", "none",
                        "--no-plots", "--quiet", "--out", str(out)],
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    with open(out / "results.csv") as f:
        assert list(csv.reader(f)) == base
    resolved = (out / "scenario.toml").read_text()
    assert resolved.count("fmi_version = 3") == 2


def test_fmi_version_is_for_built_in_blocks_only(tmp_path):
    from tmr_cosim.scenario import ScenarioError, parse

    bad = tmp_path / "s.toml"
    bad.write_text('connections = []\n[experiment]\nstop = 1\nstep = 0.001\n'
                   '[blocks.a]\nfmu = "./Other.fmu"\nfmi_version = 3\n'
                   '[blocks.b]\nfmu = "FigureEight"\nfmi_version = 4\n')
    with pytest.raises(ScenarioError) as err:
        parse(bad.read_text(), str(bad))
    text = str(err.value)
    assert "a.fmi_version: error: is for the built-in blocks" in text
    assert "b.fmi_version: error: must be 2 or 3, not 4" in text


# ------------------------------------------------------------------ a C host, ASan
@pytest.fixture(scope="module")
def asan3(tmp_path_factory, fmu_dir):
    """tmr-fmi3's shim and the core built with AddressSanitizer and UBSan, in the FMI 3.0
    robot; the C host c_host3.c built the same way."""
    from tmr_cosim import runtime as rt

    gcc = shutil.which("gcc")
    probe = subprocess.run([gcc or "gcc", "-print-file-name=libasan.so"], capture_output=True,
                           text=True).stdout.strip() if gcc else ""
    if not gcc or not os.path.isfile(probe):
        pytest.skip("gcc with libasan is not installed")
    base = tmp_path_factory.mktemp("asan3")
    src = base / "src"
    src.mkdir()
    for name in rt.SOURCES:
        shutil.copyfile(rt.HERE / name, src / name)
    rt.write_loader_header(src)
    flags = ["-std=gnu11", "-O1", "-g", "-fPIC", "-shared", "-fsanitize=address,undefined",
             "-fno-omit-frame-pointer", f"-I{src}"]
    subprocess.run([gcc, *flags, "-o", str(base / "shim3.so"), str(src / "tmr_fmi3_shim.c"),
                    "-ldl", "-lpthread"], check=True)
    subprocess.run([gcc, *flags, f"-I{sysconfig.get_paths()['include']}",
                    f'-DTMR_RUNTIME_VERSION="{rt.VERSION}"', "-o", str(base / "core.so"),
                    str(src / "tmr_fmi2_core.c"), "-ldl", "-lpthread", "-lm"], check=True)
    folder = base / "TrackedRobot"
    zipfile.ZipFile(fmu_dir / "fmi3" / "TrackedRobot.fmu").extractall(folder)
    bins = folder / "binaries" / "x86_64-linux"
    shutil.copyfile(base / "shim3.so", bins / "TrackedRobot.so")
    shutil.copyfile(base / "core.so", bins / rt.CORE_FILE)
    cfmus.record_checksums(folder, ["binaries/x86_64-linux/TrackedRobot.so",
                                    f"binaries/x86_64-linux/{rt.CORE_FILE}"])
    exe = base / "c_host3"
    subprocess.run([gcc, "-O1", "-g", "-fsanitize=address,undefined", f"-I{rt.HERE}", "-o",
                    str(exe), str(DATA / "c_host3.c"), "-ldl"], check=True)
    env = dict(EMPTY_ENV, ASAN_OPTIONS="detect_leaks=0:abort_on_error=0",
               UBSAN_OPTIONS="print_stacktrace=1")
    return exe, folder, env


def test_a_c_host_steps_the_fmi3_robot_with_intermediate_updates_under_asan(asan3):
    exe, folder, env = asan3
    md = ET.parse(folder / "modelDescription.xml").getroot()
    vr = {v.get("name"): v.get("valueReference") for v in md.find("ModelVariables")}
    inputs = [vr[n] for n in ("tau_l", "tau_r", "d_x", "d_y", "d_theta")]
    r = subprocess.run([str(exe), str(folder), "TrackedRobot", md.get("instantiationToken"),
                        vr["x"], *inputs], capture_output=True, text=True, env=env,
                       timeout=300)
    assert "ERROR: AddressSanitizer" not in r.stderr and "runtime error" not in r.stderr, \
        r.stderr[-3000:]
    assert r.returncode == 0, r.stderr[-3000:]
    value, answered, last = r.stdout.splitlines()[0].split()
    # 1000 steps of 1 ms, ten RK4 sub-steps of 0.1 ms each: 3 stages each, but the start
    assert float(value) > 0.0 and int(answered) == 1000 * (3 * 10 - 1)
    assert float(last) == pytest.approx(1.0)
    assert r.stdout.splitlines()[1] == ("ok state 1 float32 3 nvalues 3 reset 0 terminate 0 "
                                        "event-mode refused")
    assert "fmi3GetFloat32: this FMU has no variables of type Float32" in r.stderr
    assert "fmi3SetFloat64: nValues = 2 differs from nValueReferences = 1" in r.stderr
    assert "fmi3InstantiateCoSimulation: this FMU has no Event Mode" in r.stderr
