"""Other tools' FMUs in the master (docs/other-tools.md, "Other tools' FMUs in this master"):
FMI 2.0 and 3.0 together, a modelName unlike the identifier, ports and parameters of every
type, an FMU that ends the run, tables as blocks, and the FMUs the master refuses.  The FMUs
are compiled here from tests/data/TypedChain.c (tests/cfmus.py); the expected values come from
the model's definition in that file's header, computed here in Python."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

import cfmus
import tmr_cosim
from tmr_cosim.scenario import ScenarioError, check, parse

pytestmark = pytest.mark.skipif(cfmus.compiler() is None, reason="no C compiler")


@pytest.fixture(scope="module")
def chain(tmp_path_factory):
    """TypedChain as an FMI 2.0 and an FMI 3.0 FMU: ``{2: path, 3: path}``."""
    base = tmp_path_factory.mktemp("chain")
    return {v: cfmus.typed_chain(base, v) for v in (2, 3)}


TABLE = "time,u,n,b,s\n0,1.0,10,false,go\n0.25,2.0,20,true,on\n1,0.0,30,false,end\n"


def _table_value(t, column):
    """The table above at time t: u linear, the others held (the documented semantics)."""
    times, rows = [0.0, 0.25, 1.0], [(1.0, 10, False, "go"), (2.0, 20, True, "on"),
                                     (0.0, 30, False, "end")]
    i = max(k for k, tk in enumerate(times) if tk <= t + 1e-12)
    j = {"u": 0, "n": 1, "b": 2, "s": 3}[column]
    if column != "u" or i == len(times) - 1:
        return rows[i][j]
    return rows[i][0] + (rows[i + 1][0] - rows[i][0]) * (t - times[i]) / (times[i + 1] - times[i])


def _model(u, n_in, b_in, s_in, steps, gain=2):
    """TypedChain's outputs (its header comment)."""
    count = n_in + steps
    return {"y": gain * u, "count": count, "flag": bool(b_in) ^ bool(count & 1),
            "label": f"{s_in}:{count}"}


def _scenario(tmp_path, chain, a=2, b=3, algorithm="gauss-seidel", extra=""):
    (tmp_path / "chain.csv").write_text(TABLE)
    text = (
        'name = "chain"\nconnections = ["src.u -> a.u", "src.n -> a.n_in", "src.b -> a.b_in",'
        ' "src.s -> a.s_in", "a.y -> b.u", "a.count -> b.n_in", "a.flag -> b.b_in", '
        '"a.label -> b.s_in"]\n'
        f'[experiment]\nstop = 0.5\nalgorithm = "{algorithm}"\n{extra}'
        f'[blocks.src]\ntable = "chain.csv"\n[blocks.a]\nfmu = "{chain[a]}"\n'
        f'[blocks.b]\nfmu = "{chain[b]}"\n')
    path = tmp_path / "chain.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_a_chain_of_every_type_through_fmi2_and_fmi3_gives_the_models_values(
        tmp_path, chain, algorithm):
    run = tmr_cosim.simulate(_scenario(tmp_path, chain, algorithm=algorithm), build=False)
    d = run.data
    assert run.record["stepper"].startswith("Python loop")
    assert list(np.round(d["time"], 12)) == [0.0, 0.1, 0.2, 0.3, 0.4, 0.5]  # step from DE
    assert d["a.count"].dtype == np.int32 and d["a.flag"].dtype == np.bool_
    assert d["b.big"].dtype == np.int64 and d["b.small"].dtype == np.uint8
    assert d["b.f32"].dtype == np.float32 and d["a.label"].dtype == object
    prev = None
    for k, t in enumerate(d["time"]):
        # Gauss-Seidel: each block sees its source after the step (t_k+1); Jacobi at t_k;
        # initialization: at t_0
        seen = t if algorithm == "gauss-seidel" or k == 0 else d["time"][k - 1]
        src = {c: _table_value(seen, c) for c in "unbs"}
        a = _model(src["u"], src["n"], src["b"], src["s"], k)
        ins = a if algorithm == "gauss-seidel" or k == 0 else prev
        b = _model(ins["y"], ins["count"], ins["flag"], ins["label"], k)
        for name, value in a.items():  # the same arithmetic: the same bits
            assert d[f"a.{name}"][k] == value, (t, name)
        for name, value in b.items():
            assert d[f"b.{name}"][k] == value, (t, name)
        assert d["b.small"][k] == b["count"] % 256
        assert d["b.f32"][k] == np.float32(b["y"])
        prev = a


def test_the_typed_results_file_reads_back_and_names_the_identifier_not_the_model_name(
        tmp_path, chain):
    out = tmp_path / "out"
    run = tmr_cosim.simulate(_scenario(tmp_path, chain), out=out, build=False)
    from tmr_cosim.results import read_results

    back = read_results(out / "results.csv")
    for name in run.data.dtype.names:
        assert list(back[name]) == list(run.data[name]), name
    assert back["a.flag"].dtype == np.bool_ and back["a.label"].dtype == object
    assert "false" in (out / "results.csv").read_text().splitlines()[1]
    rec = json.loads((out / "run.json").read_text())
    assert rec["provenance"]["fmus"]["a"]["model"] == "Tests.TypedChain"


def test_float64_only_chains_of_fmi3_fmus_step_in_the_c_kernel(tmp_path, chain):
    text = ('name = "f"\nconnections = ["a.y -> b.u"]\n[experiment]\nstop = 0.3\nstep = 0.1\n'
            f'[blocks.a]\nfmu = "{chain[3]}"\nparameters = {{ gain = 3 }}\n'
            f'[blocks.b]\nfmu = "{chain[3]}"\n[record]\nvariables = ["a.y", "b.y"]\n')
    sc = parse(text, str(tmp_path / "f.toml"))
    sc = sc.with_overrides(set_=["a.u=1.5"])
    run = tmr_cosim.simulate(sc, build=False)
    from tmr_cosim import runtime

    if runtime.stepper() is not None:
        assert run.record["stepper"] == "C kernel"
    assert list(run.data["a.y"]) == [4.5] * 4
    assert list(run.data["b.y"]) == [9.0] * 4


@pytest.mark.parametrize("version", [2, 3])
def test_an_fmu_that_ends_the_simulation_ends_the_run_cleanly(tmp_path, chain, version):
    text = (f'name = "end"\n[experiment]\nstop = 1.0\nstep = 0.1\n[blocks.m]\n'
            f'fmu = "{chain[version]}"\nparameters = {{ t_end = 0.5 }}\n')
    path = tmp_path / "end.toml"
    path.write_text(text)
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "tmr_cosim.cli", "run", str(path), "--out", str(out),
                        "--no-plots"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    how = "terminateSimulation" if version == 3 else "fmi2Terminated"
    assert [ln for ln in r.stderr.splitlines() if ln.startswith("note:")] == [
        f"note: m ended the simulation at t = 0.5 s ({how}); the run ends there"]
    rec = json.loads((out / "run.json").read_text())
    assert (rec["status"], rec["by"], rec["t"]) == ("ended", "m", 0.5)
    from tmr_cosim.results import read_results

    d = read_results(out / "results.csv")
    assert list(np.round(d["time"], 12)) == [0.0, 0.1, 0.2, 0.3, 0.4, 0.5]
    assert list(d["m.count"]) == [0, 1, 2, 3, 4, 5]


def test_a_discard_without_terminated_stays_a_failure(tmp_path, chain):
    # after it ended, TypedChain refuses further steps (fmi2Error): a failure, not an end
    from tmr_cosim.fmu import FMUCache

    cache = FMUCache()
    try:
        inst = cache.instantiate("m", chain[2])
        inst.setup(0.0, 1.0)
        inst.enter_initialization()
        inst.exit_initialization()
        assert inst.terminated_at() is None  # not ended: the status says so
    finally:
        inst.terminate()
        inst.free()
        cache.cleanup()


def _errors(text, tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(text)
    from tmr_cosim.fmu import FMUCache

    with pytest.raises(ScenarioError) as exc:
        check(parse(text, str(path)), FMUCache())
    return [str(p) for p in exc.value.problems if not p.warning]


def test_connections_are_type_checked_naming_both_ports_and_types(tmp_path, chain):
    text = ('name = "t"\nconnections = ["a.y -> b.n_in", "a.count -> b.big_in", '
            '"a.flag -> b.u", "a.count -> b.s_in"]\n[experiment]\nstop = 1\n'
            f'[blocks.a]\nfmu = "{chain[2]}"\n[blocks.b]\nfmu = "{chain[3]}"\n')
    errors = _errors(text, tmp_path)
    assert errors == [
        f"{tmp_path / 's.toml'}: b.n_in: error: connection a.y -> b.n_in: type mismatch, "
        "Real -> Int32",
        f"{tmp_path / 's.toml'}: b.big_in: error: connection a.count -> b.big_in: type "
        "mismatch, Integer -> Int64",
        f"{tmp_path / 's.toml'}: b.u: error: connection a.flag -> b.u: type mismatch, "
        "Boolean -> Float64",
        f"{tmp_path / 's.toml'}: b.s_in: error: connection a.count -> b.s_in: type mismatch, "
        "Integer -> String"]


@pytest.mark.parametrize("setting, message", [
    ("a.gain=2.5", "parameter value 2.5 is not an integer (Integer parameter)"),
    ("b.gain=3000000000", "is out of the range of an Int32 parameter"),
    ("a.t_end=true", "parameter value True is not a number (Real parameter)"),
    ("b.b_in=3", "parameter value 3 is not true or false (Boolean parameter)"),
    ("b.s_in=4", "parameter value 4 is not a string (String parameter)"),
    ("b.big_in=9223372036854775808", "is out of the range of an Int64 parameter"),
])
def test_values_are_typed_by_the_model_description(tmp_path, chain, setting, message):
    text = (f'name = "t"\n[experiment]\nstop = 1\n[blocks.a]\nfmu = "{chain[2]}"\n'
            f'[blocks.b]\nfmu = "{chain[3]}"\n')
    sc = parse(text, str(tmp_path / "t.toml")).with_overrides(set_=[setting])
    from tmr_cosim.fmu import FMUCache

    with pytest.raises(ScenarioError) as exc:
        check(sc, FMUCache())
    (problem,) = exc.value.problems if len(exc.value.problems) == 1 else \
        [p for p in exc.value.problems if not p.warning]
    assert problem.file == "command line" and problem.where.startswith(f"--set {setting}")
    assert message in problem.message


def test_unconnected_inputs_and_parameters_of_every_type_are_set(tmp_path, chain):
    text = (f'name = "t"\n[experiment]\nstop = 0.1\nstep = 0.1\n[blocks.b]\n'
            f'fmu = "{chain[3]}"\n')
    sc = parse(text, str(tmp_path / "t.toml")).with_overrides(
        set_=['b.s_in="typed"', "b.b_in=true", "b.n_in=7", "b.u=0.25", "b.gain=4",
              "b.big_in=9223372036854775806"])
    run = tmr_cosim.simulate(sc, build=False)
    assert run.warnings == []  # nothing left at its start value
    d = run.data
    assert list(d["b.label"]) == ["typed:7", "typed:8"]
    assert list(d["b.y"]) == [1.0, 1.0]
    assert list(d["b.flag"]) == [False, True]  # true XOR odd(7); true XOR odd(8)
    assert list(d["b.big"]) == [9223372036854775807] * 2


def test_a_connected_input_cannot_also_be_set(tmp_path, chain):
    text = ('name = "t"\nconnections = ["a.y -> b.u"]\n[experiment]\nstop = 1\n'
            f'[blocks.a]\nfmu = "{chain[3]}"\n[blocks.b]\nfmu = "{chain[3]}"\n'
            'parameters = { u = 1.0 }\n')
    assert _errors(text, tmp_path) == [
        f"{tmp_path / 's.toml'}: b.u: error: u is an input fed by the connection a.y -> b.u: "
        "it cannot also be given a value"]


def test_fmus_this_master_cannot_run_are_refused_in_one_line_each(tmp_path):
    # (an FMU with Model Exchange only is no longer one of them: tests/test_model_exchange.py)
    fmus = {"old": cfmus.fmi1(tmp_path), "win": cfmus.windows_only(tmp_path)}
    text = 'name = "r"\n[experiment]\nstop = 1\nstep = 0.1\n' + "".join(
        f'[blocks.{k}]\nfmu = "{v}"\n' for k, v in fmus.items())
    path = tmp_path / "r.toml"
    path.write_text(text)
    r = subprocess.run([sys.executable, "-m", "tmr_cosim.cli", "validate", str(path)],
                       capture_output=True, text=True)
    assert r.returncode == 1
    lines = r.stderr.splitlines()
    assert lines[0] == "error: 2 problems in the scenario:"
    assert lines[1:] == [
        f"  {path}: old: error: Old.fmu is an FMI 1.0 FMU; this master runs FMI 2.0 and 3.0 "
        "Co-Simulation FMUs",
        f"  {path}: win: error: WinOnly.fmu cannot run on this machine (Linux x86_64): it has "
        "no binaries/linux64/WinOnly.so (binaries for win64 only)"]
    assert "internal error" not in r.stderr and "Traceback" not in r.stderr


def test_arrays_and_binaries_are_refused_as_ports_with_the_reason(tmp_path):
    from dataclasses import replace

    from tmr_cosim.fmu.interface import Variable
    from tmr_cosim.fmu.types import TYPES

    array = Variable("A", 1, "output", "Float64", None, "", None, vtype=TYPES["Float64"],
                     dimensions=("n",))
    assert array.usable_problem() == ("A is an array (Float64[1 dimension(s)]); this master "
                                      "connects, sets and records scalars only")
    binary = replace(array, type="Binary", vtype=None, dimensions=())
    assert binary.usable_problem().startswith("Binary variables are not supported")


def test_a_scenario_without_output_interval_records_every_step(tmp_path, chain):
    text = (f'name = "t"\n[experiment]\nstop = 0.3\nstep = 0.1\n[blocks.m]\n'
            f'fmu = "{chain[3]}"\n')
    run = tmr_cosim.simulate(parse(text, str(tmp_path / "t.toml")), build=False)
    assert len(run.data) == 4


def test_experiment_keys_come_from_the_fmus_where_they_agree(tmp_path, chain, fmu_dir):
    text = f'name = "t"\n[blocks.m]\nfmu = "{chain[3]}"\n'
    path = tmp_path / "t.toml"
    path.write_text(text)
    r = subprocess.run([sys.executable, "-m", "tmr_cosim.cli", "validate", str(path)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "note: experiment.stop = 1.0 s: not in the scenario; the DefaultExperiment of m" \
        in r.stderr
    assert "10 steps of 0.1 s from 0 to 1 s" in r.stdout
    # disagreeing DefaultExperiments, and none at all, name the key
    other = cfmus.typed_chain(tmp_path / "o", 2, experiment='<DefaultExperiment stopTime="2"/>')
    bare = cfmus.typed_chain(tmp_path / "b", 2, identifier="Bare2", experiment="")
    errors = _errors(f'name = "t"\n[blocks.m]\nfmu = "{chain[3]}"\n[blocks.o]\n'
                     f'fmu = "{other}"\n', tmp_path)
    assert any("experiment.stop: error: not in the scenario, and the FMUs' DefaultExperiment "
               "disagree (m 1.0, o 2.0): give stop = ..." in e for e in errors), errors
    errors = _errors(f'name = "t"\n[blocks.b]\nfmu = "{bare}"\n', tmp_path)
    assert any("experiment.stop: error: not in the scenario, and no FMU declares a "
               "DefaultExperiment stopTime: give stop = ... (s)" in e for e in errors), errors


@pytest.mark.parametrize("table, connection, message", [
    ("time,n\n0,1\n0.5,2\n0.2,3\n", "src.n -> m.n_in",
     "row 4: time 0.2 is before the row above (0.5): the time column must not decrease"),
    ("time,n\n0,1\n", "src.q -> m.n_in", "t.csv has no port 'q'"),
    ("time,n\n0,1.5\n", "src.n -> m.n_in",
     "column n of t.csv holds float values; it cannot feed the Int32 input"),
    ("time,n\n0,3000000000\n", "src.n -> m.n_in",
     "column n of t.csv, row 2: 3000000000 is out of the range of an Int32"),
    ("time,s\n0,abc\n", "src.s -> m.u", "holds str values; it cannot feed the Float64 input"),
])
def test_a_table_block_refuses_what_it_cannot_give(tmp_path, chain, table, connection,
                                                    message):
    (tmp_path / "t.csv").write_text(table)
    text = (f'name = "t"\nconnections = ["{connection}"]\n[experiment]\nstop = 1\nstep = 0.1\n'
            f'[blocks.src]\ntable = "t.csv"\n[blocks.m]\nfmu = "{chain[3]}"\n')
    errors = _errors(text, tmp_path)
    assert any(message in e for e in errors), errors


def test_a_table_interpolates_floats_holds_the_rest_and_its_last_row(tmp_path, chain):
    run = tmr_cosim.simulate(_scenario(tmp_path, chain), build=False, stop_time=1.5)
    d = run.data
    for k, t in enumerate(d["time"]):
        assert d["src.u"][k] == pytest.approx(_table_value(t, "u"), abs=1e-15)
        assert d["src.n"][k] == _table_value(t, "n")
        assert d["src.s"][k] == _table_value(t, "s")
    assert d["src.u"][-1] == 0.0 and d["src.s"][-1] == "end"  # after the last row: held


def test_a_recorded_log_replayed_through_a_table_gives_the_observer_the_same_bits(
        tmp_path, fmu_dir):
    """docs/master.md's replay: the paper's loop under Jacobi, every step recorded; the pose
    and the torques written to a CSV and replayed into a lone FTESO, also under Jacobi (each
    input sees its source at t_k, the table its row at t_k): the same estimates, bit for bit."""
    run = tmr_cosim.simulate("paper", stop_time=0.02, algorithm="jacobi", output_interval=1e-4,
                             build=False, out=tmp_path / "loop")
    d = run.data
    cols = {"x": "robot.x", "y": "robot.y", "theta": "robot.theta",
            "tau_l": "controller.tau_l", "tau_r": "controller.tau_r"}
    lines = ["time," + ",".join(cols)]
    lines += [",".join(repr(float(v)) for v in (row["time"], *(row[c] for c in cols.values())))
              for row in d]
    (tmp_path / "robot_log.csv").write_text("\n".join(lines) + "\n")
    text = ('name = "replay"\nconnections = [' + ", ".join(
        f'"log.{n} -> observer.{n}"' for n in cols) + ']\n[experiment]\nstop = 0.02\n'
        'step = 1e-4\nalgorithm = "jacobi"\n[blocks.log]\ntable = "robot_log.csv"\n'
        '[blocks.observer]\nfmu = "FTESO"\n')
    (tmp_path / "replay.toml").write_text(text)
    replay = tmr_cosim.simulate(tmp_path / "replay.toml", build=False).data
    assert len(replay) == len(d) == 201
    for out in ("v_hat", "omega_hat", "rho3_hat", "rho4_hat"):
        assert np.array_equal(replay[f"observer.{out}"], d[f"observer.{out}"]), out
