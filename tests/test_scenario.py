"""Scenario loading, every validation error (with its message), ordering, loops, overrides."""
from pathlib import Path

import pytest

from tmr_cosim.load import read
from tmr_cosim.scenario import ScenarioError, check, parse

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"


def _checked(text, fmu_dir, cache, file="test.toml"):
    return check(parse(text, file), cache, fmu_dir)


def _problems(text, fmu_dir, cache):
    with pytest.raises(ScenarioError) as info:
        _checked(text, fmu_dir, cache)
    return info.value.problems, str(info.value)


MINI = """
name = "mini"
connections = [{conns}]
[experiment]
stop = 1.0
step = 0.01
output_interval = 0.1
[blocks.ref]
fmu = "FigureEight"
[blocks.kin]
fmu = "KinematicController"
{extra}
"""


def mini(conns=(), extra=""):
    return MINI.format(conns=", ".join(f'"{c}"' for c in conns), extra=extra)


@pytest.mark.parametrize("name", ["paper", "paper_noisy", "paper_leso", "paper_feso"])
def test_shipped_scenarios_check_clean(name, fmu_dir, fmu_cache):
    sc = read(SCENARIOS / f"{name}.toml")
    checked = check(sc, fmu_cache, fmu_dir)
    assert checked.warnings == []
    assert [b.name for b in sc.blocks] == ["reference", "disturbance", "noise", "robot",
                                           "observer", "kinematic", "controller"]
    assert sc.experiment.step == 1e-4 and sc.experiment.stop == 120.0
    assert checked.order == ["reference", "disturbance", "noise", "robot", "observer",
                             "kinematic", "controller"]
    assert sc.block("observer").fmu == {"paper_leso": "LESO", "paper_feso": "FESO"}.get(name,
                                                                                         "FTESO")
    assert sc.block("noise").parameters["kind"] == (1 if name == "paper_noisy" else 0)


def test_order_follows_feedthrough_not_file_order(fmu_dir, fmu_cache):
    # kinematic first in the file, but it has direct-feedthrough inputs from ref
    text = mini(["ref.x_d -> kin.x_d"]).replace("[blocks.ref]\nfmu = \"FigureEight\"\n", "")
    text += '[blocks.ref]\nfmu = "FigureEight"\n'
    checked = _checked(text, fmu_dir, fmu_cache)
    assert checked.order == ["ref", "kin"]


def test_every_problem_is_reported_at_once(fmu_dir, fmu_cache):
    text = mini(["ref.x_d -> kin.x_d", "ref.y_d -> kin.x_d", "ref.nope -> kin.y_d",
                 "kin.v_c -> ref.x_d", "ghost.a -> kin.theta", "kin.x -> kin.y"],
                extra='parameters = { k1 = "two", k9 = 1.0, v_c = 1.0 }\n'
                      '[blocks.bad]\nfmu = "NoSuchBlock"\n')
    problems, text_ = _problems(text, fmu_dir, fmu_cache)
    errors = [str(p) for p in problems if not p.warning]
    expected = [
        "test.toml: kin.x_d: error: input fed twice: by ref.x_d and by ref.y_d",
        "test.toml: ref.nope: error: connection ref.nope -> kin.y_d: FigureEight has no port 'nope'",
        "test.toml: ref.x_d: error: connection kin.v_c -> ref.x_d: causality mismatch, "
        "ref.x_d is an output (output wired to output), not an input",
        "test.toml: ghost: error: no block named 'ghost', which 1 connection names "
        "(ghost.a -> kin.theta)",
        "test.toml: kin.x: error: connection kin.x -> kin.y: causality mismatch, the start "
        "kin.x is an input, not an output",
        "test.toml: kin.k1: error: parameter value 'two' is not a number (Real parameter)",
        "test.toml: kin.k9: error: KinematicController has no parameter 'k9'",
        "test.toml: kin.v_c: error: 'v_c' is an output of KinematicController, not a parameter",
        "test.toml: bad: error: unknown block 'NoSuchBlock'",
    ]
    for e in expected:
        assert any(line.startswith(e) for line in errors), (e, errors)
    assert text_.startswith(f"{len(errors)} problems in the scenario")


def test_unconnected_inputs_are_warnings(fmu_dir, fmu_cache):
    checked = _checked(mini(["ref.x_d -> kin.x_d"]), fmu_dir, fmu_cache)
    warned = {p.where for p in checked.warnings}
    assert "kin.y_d" in warned and "kin.x_d" not in warned
    assert all("input not connected; it keeps its start value" in p.message
               for p in checked.warnings)


def test_unit_mismatch_is_a_warning(fmu_dir, fmu_cache):
    checked = _checked(mini(["ref.theta_d -> kin.x"]), fmu_dir, fmu_cache)
    assert any("unit mismatch, rad -> m" in p.message for p in checked.warnings)


def test_integer_parameter_type_checked(fmu_dir, fmu_cache):
    text = mini(extra='[blocks.n]\nfmu = "Noise"\nparameters = { kind = 1.5 }\n')
    problems, _ = _problems(text, fmu_dir, fmu_cache)
    assert any(p.where == "n.kind" and "is not an integer" in p.message for p in problems)


def _with_znn(conns):
    text = mini(extra='[blocks.znn]\nfmu = "FXZNN"\n')
    return text.replace("connections = []", "connections = [" +
                        ", ".join(f'"{c}"' for c in conns) + "]")


def test_algebraic_loop_is_spelled_out(fmu_dir, fmu_cache):
    # kin.v_c depends on kin.v_d, znn.e_v on znn.v_c: a loop of direct feedthrough only
    problems, _ = _problems(_with_znn(["kin.v_c -> znn.v_c", "znn.e_v -> kin.v_d"]), fmu_dir,
                            fmu_cache)
    loop = [p for p in problems if "algebraic loop" in p.message]
    assert len(loop) == 1
    cycle = loop[0].message.split(": ", 1)[1].split(" -> ")
    assert cycle[0] == cycle[-1] and len(cycle) == 5
    ring = ["kin.v_d", "kin.v_c", "znn.v_c", "znn.e_v"]
    i = ring.index(cycle[0])
    assert cycle[:-1] == ring[i:] + ring[:i]


def test_block_cycle_without_algebraic_loop_has_no_gauss_seidel_order(fmu_dir, fmu_cache):
    # kin.v_hat only reaches kin.dv_c, which does not feed znn here: no port-level loop, but
    # each block has a direct-feedthrough input fed by the other
    problems, _ = _problems(_with_znn(["kin.v_c -> znn.v_c", "znn.e_v -> kin.v_hat"]), fmu_dir,
                            fmu_cache)
    msgs = [p.message for p in problems if not p.warning]
    assert msgs == ["no Gauss-Seidel order exists: these blocks feed each other's "
                    "direct-feedthrough inputs: kin (kin.v_c -> znn.v_c) -> znn "
                    "(znn.e_v -> kin.v_hat)"]


def test_loop_through_a_state_is_not_algebraic(fmu_dir, fmu_cache):
    # robot -> observer -> controller -> robot is broken at the torques (no direct feedthrough)
    checked = check(read(SCENARIOS / "paper.toml"), fmu_cache, fmu_dir)
    assert checked.order.index("robot") < checked.order.index("controller")


@pytest.mark.parametrize("snippet,where,needle", [
    ("step = 0.0", "experiment.step", "must be a positive number"),
    ("stop = -1.0", "experiment.stop", "must be after start"),
    ("output_interval = 0.015", "experiment.output_interval", "not a whole multiple"),
    ("stop = 1.005", "experiment.stop", "not a whole number of steps"),
])
def test_experiment_checks(fmu_dir, fmu_cache, snippet, where, needle):
    key = snippet.split(" = ")[0]
    text = "\n".join(snippet if line.startswith(key + " =") else line
                     for line in mini().splitlines())
    problems, _ = _problems(text, fmu_dir, fmu_cache)
    assert any(p.where == where and needle in p.message for p in problems), problems


@pytest.mark.parametrize("text,needle", [
    ("name = 1\n[experiment\n", "TOML"),
    ('bogus = 1\n[blocks.a]\nfmu = "Noise"\n', "unknown key 'bogus'"),
    ('connections = ["a.x => b.y"]\n[blocks.a]\nfmu = "Noise"\n', "is not of the form"),
    ('[experiment]\nalgorithm = "euler"\n[blocks.a]\nfmu = "Noise"\n', "is not one of"),
    ('[blocks.a]\nparameters = {}\n', "missing fmu"),
    ("name = 'x'\n", "no blocks"),
])
def test_structural_errors(text, needle):
    with pytest.raises(ScenarioError) as info:
        parse(text, "s.toml")
    assert needle in str(info.value)
    assert "s.toml" in str(info.value)


def test_time_grid_is_exact():
    from tmr_cosim.scenario import Experiment

    e = Experiment(start=0.0, stop=120.0, step=1e-4, output_interval=1e-2)
    assert e.n_steps == 1200000 and e.record_every == 100
    # t_k = t0 + k h, never accumulated: the last point is 120 up to one rounding
    assert e.start + e.n_steps * e.step == pytest.approx(120.0, abs=1e-12)
    t = 0.0
    for _ in range(e.n_steps):
        t += e.step
    assert abs(t - 120.0) > 1e-10  # what an accumulating master would have drifted to


def test_overrides_swap_set_and_experiment(fmu_dir, fmu_cache):
    sc = read(SCENARIOS / "paper.toml").with_overrides(
        swap=["observer=LESO"], set_=["robot.x0=1.5", "noise.kind=2"], stop=3.0, step=2e-4,
        algorithm="jacobi")
    assert sc.block("observer").fmu == "LESO"
    assert sc.block("robot").parameters == {"x0": 1.5}
    assert sc.block("noise").parameters == {"kind": 2}
    assert (sc.experiment.stop, sc.experiment.step, sc.experiment.algorithm) == \
        (3.0, 2e-4, "jacobi")
    check(sc, fmu_cache, fmu_dir)
    with pytest.raises(ScenarioError, match="no block named 'ghost'"):
        sc.with_overrides(swap=["ghost=LESO"])
    with pytest.raises(ScenarioError, match="expected INSTANCE.PARAM=VALUE"):
        sc.with_overrides(set_=["robot=1"])
    bad = sc.with_overrides(set_=["observer.eps1=3.0"])  # LESO has no eps1
    with pytest.raises(ScenarioError, match="LESO has no parameter 'eps1'"):
        check(bad, fmu_cache, fmu_dir)


def test_resolved_scenario_round_trips():
    sc = read(SCENARIOS / "paper_noisy.toml").with_overrides(set_=["robot.theta0=0.25"])
    again = parse(sc.to_toml(), "again.toml")
    assert again.blocks == sc.blocks
    assert again.connections == sc.connections
    assert again.experiment == sc.experiment
    assert again.name == sc.name


def test_type_mismatch_is_reported(fmu_dir, fmu_cache, probe_fmu):
    text = mini(["probe.count -> kin.x"], extra=f'[blocks.probe]\nfmu = "{probe_fmu}"\n')
    problems, _ = _problems(text, fmu_dir, fmu_cache)
    assert [str(p) for p in problems if not p.warning] == [
        "test.toml: kin.x: error: connection probe.count -> kin.x: type mismatch, "
        "Integer -> Real"]
