"""Stress runs of the FMUs' runtime, each meant for a child process with a normal exit.

``python runtime_stress.py KIND ARGS...`` prints ``ok KIND ...`` and exits 0 with the normal
interpreter teardown; a crash shows as a signal exit status.  The test suite runs each several
times (tests/test_runtime.py).

refused FMU_DIR N    N TrackedRobot instances with a refused mass, each terminated and freed,
                     then a normal 0.05 s paper run through the master
every-method PROBE   an exception raised in every slave method of the probe FMU in turn
cycles FMU_DIR N     N instantiate / step / free cycles of every FMU with fmpy, which unloads
                     the library at every free
instances FMU_DIR N  N rounds of one instance of every FMU, each round from a fresh extraction,
                     all kept alive to the end
"""
from __future__ import annotations

import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import fmi2host as H  # noqa: E402

BLOCKS = ("TrackedRobot", "FTESO", "LESO", "FESO", "KinematicController", "FXZNN",
          "FigureEight", "Disturbance", "Noise")

#: the probe's slave methods, in the order the sequence below reaches them
PROBE_METHODS = ("__init__", "setup_experiment", "set_real", "set_integer", "set_string",
                 "enter_initialization_mode", "set_boolean", "get_real", "get_integer",
                 "get_boolean", "get_string", "exit_initialization_mode",
                 "set_real_input_derivatives", "do_step", "_get_fmu_state", "_set_fmu_state",
                 "terminate")


def probe_sequence(fmu: H.FMU, raise_in: str = "") -> dict:
    """Runs the probe through every FMI function; with ``raise_in``, the probe raises in that
    method.  Returns what happened: the status of each step, the messages, and after the
    failure the status of a doStep (illegal now), fmi2Terminate and fmi2Reset."""
    inst = fmu.instantiate(f"probe@{raise_in}" if raise_in else "probe")
    report = {"statuses": [], "messages": inst.messages, "failed_at": None}
    if not inst.c:
        report["failed_at"] = "__init__"
        return report
    state = H.C.c_void_p()
    steps = [
        ("setup_experiment", lambda: inst.setup()),
        ("set_real", lambda: inst.set("Real", t_fail=1.0)),
        ("set_integer", lambda: inst.set("Integer", mode=0)),
        ("set_string", lambda: inst.set("String", label="renamed")),
        ("enter_initialization_mode", lambda: inst.call("fmi2EnterInitializationMode")),
        ("set_boolean", lambda: inst.set("Boolean", flag=1)),
        ("get_real", lambda: inst.get("Real", "y")[0]),
        ("get_integer", lambda: inst.get("Integer", "count")[0]),
        ("get_boolean", lambda: inst.get("Boolean", "echo_flag")[0]),
        ("get_string", lambda: inst.get("String", "label")[0]),
        ("exit_initialization_mode", lambda: inst.call("fmi2ExitInitializationMode")),
        ("set_real_input_derivatives", lambda: inst.set_derivatives(u=0.5)),
        ("do_step", lambda: inst.step(0.0, 0.01)),
        ("_get_fmu_state", lambda: inst.call("fmi2GetFMUstate", H.C.byref(state))),
        ("_set_fmu_state", lambda: inst.call("fmi2SetFMUstate", state)),
        ("terminate", lambda: inst.call("fmi2Terminate")),
    ]
    for method, step in steps:
        status = step()
        report["statuses"].append((method, status))
        if status != H.OK:
            report["failed_at"] = method
            report["after"] = {"doStep": inst.step(0.0, 0.01),
                               "fmi2Terminate": inst.call("fmi2Terminate"),
                               "fmi2Reset": inst.call("fmi2Reset"),
                               "setup after reset": inst.setup()}
            break
    if state:
        inst.call("fmi2FreeFMUstate", H.C.byref(state))
    inst.free()
    return report


def refused(fmu_dir: Path, n: int) -> str:
    from tmr_cosim.fmu import FMUCache
    from tmr_cosim.master import Execution
    from tmr_cosim.load import read
    from tmr_cosim.scenario import check

    robot = H.FMU(fmu_dir / "TrackedRobot.fmu")
    statuses = set()
    for i in range(n):
        inst = robot.instantiate(f"refused{i}")
        assert inst.setup() == H.OK
        assert inst.set("Real", m=-1.0) == H.OK
        assert inst.call("fmi2EnterInitializationMode") == H.OK
        status = inst.call("fmi2ExitInitializationMode")
        assert status >= H.ERROR, inst.texts()
        statuses.add(status)
        inst.call("fmi2Terminate")  # refused by an instance in the fatal state
        inst.free()
    scenario = read(Path(__file__).resolve().parents[1] / "scenarios" / "paper.toml")
    cache = FMUCache()
    checked = check(scenario.with_overrides(stop=0.05), cache, fmu_dir)
    with tempfile.TemporaryDirectory() as out:
        result = Execution(checked, out, cache=cache, quiet=True).run()
    cache.cleanup()
    return f"{n} {result.rows} status={','.join(map(str, sorted(statuses)))}"


def every_method(probe: Path) -> str:
    fmu = H.FMU(probe)
    for method in PROBE_METHODS:
        report = probe_sequence(fmu, method)
        assert report["failed_at"] == method, (method, report)
    assert probe_sequence(fmu)["failed_at"] is None
    return str(len(PROBE_METHODS))


def cycles(fmu_dir: Path, n: int) -> str:
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    done = 0
    for block in BLOCKS:
        path = fmu_dir / f"{block}.fmu"
        md = read_model_description(str(path))
        output = next(v.valueReference for v in md.modelVariables if v.causality == "output")
        unzipped = extract(str(path))
        for i in range(n):
            slave = FMU2Slave(guid=md.guid, unzipDirectory=unzipped,
                              modelIdentifier=block, instanceName=f"{block}{i}")
            slave.instantiate()
            slave.setupExperiment(startTime=0.0)
            slave.enterInitializationMode()
            slave.exitInitializationMode()
            slave.doStep(0.0, 1e-3)
            slave.getReal([output])
            slave.terminate()
            slave.freeInstance()  # fmi2FreeInstance, then the library is unloaded
            done += 1
    return str(done)


def instances(fmu_dir: Path, rounds: int) -> str:
    from tmr_cosim.fmu import FMUCache

    keep, caches = [], []
    for r in range(rounds):
        cache = FMUCache()  # a fresh extraction each round: another copy of every binary
        caches.append(cache)
        for block in BLOCKS:
            inst = cache.instantiate(f"{block}_{r}", fmu_dir / f"{block}.fmu")
            inst.setup(0.0)
            inst.enter_initialization()
            inst.exit_initialization()
            inst.do_step(0.0, 1e-3)
            keep.append(inst)
    for inst in keep:
        inst.terminate()
        inst.free()
    for cache in caches:
        cache.cleanup()
    return str(len(keep))


def main(argv):
    kind, args = argv[0], argv[1:]
    if kind == "refused":
        out = refused(Path(args[0]), int(args[1]))
    elif kind == "every-method":
        out = every_method(Path(args[0]))
    elif kind == "cycles":
        out = cycles(Path(args[0]), int(args[1]))
    elif kind == "instances":
        out = instances(Path(args[0]), int(args[1]))
    else:
        raise SystemExit(f"unknown kind {kind!r}")
    print("ok", kind, out, flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
