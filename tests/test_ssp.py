"""SSP export: schema-valid, round-trips exactly, and runs in a second master (libcosim)."""
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from tmr_cosim.master import Execution
from tmr_cosim.load import read
from tmr_cosim.scenario import check
from tmr_cosim.ssp import NS, export_ssp

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture()
def paper_ssp(fmu_dir, fmu_cache, tmp_path):
    sc = read(ROOT / "scenarios" / "paper.toml").with_overrides(
        stop=0.3, output_interval=1e-3, set_=["robot.theta0=0.2", "noise.kind=3"])
    return sc, export_ssp(check(sc, fmu_cache, fmu_dir), tmp_path / "paper.ssp")


def test_ssd_is_valid_against_the_ssp_1_0_schema(paper_ssp):
    from lxml import etree
    import fmpy.ssp

    xsd = Path(fmpy.ssp.__file__).parent / "schema" / "SystemStructureDescription.xsd"
    schema = etree.XMLSchema(etree.parse(str(xsd)))
    _, ssp = paper_ssp
    with zipfile.ZipFile(ssp) as zf:
        doc = etree.fromstring(zf.read("SystemStructure.ssd"))
        names = zf.namelist()
    assert schema.validate(doc), schema.error_log
    assert sorted(n for n in names if n.startswith("resources/")) == sorted(
        f"resources/{b}.fmu" for b in ("FigureEight", "Disturbance", "Noise", "TrackedRobot",
                                       "FTESO", "KinematicController", "FXZNN"))
    # the prefixes libcosim accepts, and the hosts' annotations
    text = zipfile.ZipFile(ssp).read("SystemStructure.ssd").decode()
    assert "<ssd:System " in text and "<ssc:Annotation " in text and "<ssv:Parameter " in text
    assert 'baseStepSize="0.0001"' in text and 'stepSize="0.0001"' in text
    assert 'type="application/x-fmu-sharedlibrary"' in text
    comp = doc.find(".//ssd:Component[@name='robot']", NS)
    assert comp.find(".//ssv:Parameter[@name='theta0']/ssv:Real", NS).get("value") == "0.2"


@pytest.mark.slow
def test_export_then_import_reproduces_the_run_exactly(paper_ssp, fmu_dir, fmu_cache, tmp_path):
    sc, ssp = paper_ssp
    again = read(ssp)
    assert again.experiment == sc.experiment
    assert again.connections == sc.connections
    assert [(b.name, b.parameters) for b in again.blocks] == \
        [(b.name, b.parameters) for b in sc.blocks]
    a = Execution(check(sc, fmu_cache, fmu_dir), tmp_path / "a", cache=fmu_cache,
                  quiet=True).run()
    b = Execution(check(again, fmu_cache, fmu_dir), tmp_path / "b", cache=fmu_cache,
                  quiet=True).run()
    assert a.results.read_text() == b.results.read_text()


LIBCOSIM = """
import json, sys, zipfile, tempfile
import libcosimpy.CosimLogging as log
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimObserver import CosimObserver
log.log_output_level(log.CosimLogLevel.ERROR)
d = tempfile.mkdtemp()
zipfile.ZipFile(sys.argv[1]).extractall(d)
ex = CosimExecution.from_ssp_file(d, step_size=int(round(float(sys.argv[2]) * 1e9)))
obs = CosimObserver.create_last_value()
ex.add_observer(obs)
out = {}
ex.simulate_until(int(round(float(sys.argv[3]) * 1e9)))
for inst, names in (("robot", ["x", "y", "theta", "v", "omega"]),
                    ("observer", ["v_hat", "omega_hat"]), ("controller", ["tau_v"])):
    i = ex.slave_index_from_instance_name(inst)
    vr = {v.name.decode(): v.reference for v in ex.slave_variables(i)}
    out.update(zip([f"{inst}.{n}" for n in names], obs.last_real_values(i, [vr[n] for n in names])))
print(json.dumps(out))
"""


@pytest.mark.slow
def test_libcosim_runs_the_exported_scenario_like_our_jacobi_master(fmu_dir, fmu_cache,
                                                                     tmp_path):
    import json

    import importlib.util

    # only look: importing libcosimpy here would load libcosim into the test process, whose
    # teardown then sometimes aborts ("corrupted double-linked list"); it runs in a child
    assert importlib.util.find_spec("libcosimpy"), "libcosimpy (test extras) is not installed"
    stop, h = 0.3, 1e-4
    sc = read(ROOT / "scenarios" / "paper.toml").with_overrides(stop=stop, output_interval=0.1)
    ssp = export_ssp(check(sc, fmu_cache, fmu_dir), tmp_path / "paper.ssp")
    r = subprocess.run([sys.executable, "-c", LIBCOSIM, str(ssp), str(h), str(stop)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    theirs = json.loads(r.stdout.strip().splitlines()[-1])
    ours = {}
    for algo, interpolation in (("jacobi", "none"), ("gauss-seidel", "none"),
                                ("jacobi", "linear")):
        res = Execution(check(sc.with_overrides(algorithm=algo,
                                                input_interpolation=interpolation),
                              fmu_cache, fmu_dir),
                        tmp_path / f"{algo}_{interpolation}", cache=fmu_cache,
                        quiet=True).run().load()
        ours[algo if interpolation == "none" else "jacobi linear"] = {k: res[k][-1]
                                                                      for k in theirs}
    for k, v in theirs.items():
        # libcosim couples by Jacobi and sets no input derivatives: the FMUs hold their inputs,
        # and the numbers are those of our Jacobi master with held inputs to near round-off
        assert ours["jacobi"][k] == pytest.approx(v, rel=1e-9, abs=1e-12), k
    # with input interpolation our Jacobi master is another loop (extrapolated inputs)
    assert abs(ours["jacobi linear"]["robot.v"] - theirs["robot.v"]) > 1e-6
    # our default Gauss-Seidel differs by the one-step lag only: far less than the state
    gs_v = abs(ours["gauss-seidel"]["robot.v"] - theirs["robot.v"])
    assert 0 < gs_v < 1e-2 * abs(theirs["robot.v"])


def test_export_never_replaces_a_package_written_meanwhile(fmu_dir, fmu_cache, tmp_path,
                                                             monkeypatch):
    """Issue 30, item 11 (rerun by tests/probes.py: three export-ssp at once, two succeeded):
    the name was checked, then the package renamed over whatever had appeared there."""
    import tmr_cosim.ssp as ssp
    from tmr_cosim.outdir import OutputError

    target = tmp_path / "x.ssp"
    build = ssp.build_ssd

    def meanwhile(checked):  # another export finishes between the check and the write
        target.write_bytes(b"the other one")
        return build(checked)

    monkeypatch.setattr(ssp, "build_ssd", meanwhile)
    checked = check(read(ROOT / "scenarios" / "paper.toml"), fmu_cache, fmu_dir)
    with pytest.raises(OutputError, match="x.ssp exists .written meanwhile"):
        export_ssp(checked, target)
    assert target.read_bytes() == b"the other one"
    assert [p.name for p in tmp_path.iterdir()] == ["x.ssp"]  # no temporary file left
    export_ssp(checked, target, force=True)  # with force it is replaced
    assert zipfile.is_zipfile(target)
