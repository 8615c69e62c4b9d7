"""Runs the FMUs through fmpy's API alone, for the tests of the FMUs on other Pythons.

Usage: python fmpy_run.py FMU_DIR WIRING.json STEPS [3]

Needs only the standard library and fmpy (it runs on CPython 3.10 to 3.13, in a venv made by
the test).  Prints one JSON object: for every FMU, fmpy's ``simulate_fmu`` for 0.1 s (the last
row, as ``float.hex``), the FMI 2.0 FMUs' Model Exchange interfaces through fmpy's ME loop
(Euler and CVode, 0.1 s; the FMI 3.0 FMUs' too, with ``3``), and the paper's loop (WIRING.json: blocks and connections, written by
the test from scenarios/paper.toml) stepped by hand with fmpy's ``FMU2Slave``, Jacobi, held
inputs, ``STEPS`` steps of 0.1 ms (every output at the end, as ``float.hex``).  With ``3``:
the FMI 3.0 FMUs of FMU_DIR (``FMU3Slave``), the same loop; the values are comparable with the
FMI 2.0 run's, name for name.
"""
import json
import shutil
import sys

from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave


def hexes(values):
    return [float(v).hex() for v in values]


def simulate_each(fmu_dir, names):
    out = {}
    for name in names:
        result = simulate_fmu(f"{fmu_dir}/{name}.fmu", stop_time=0.1)
        out[name] = hexes(result[-1].tolist())
    return out


def simulate_each_me(fmu_dir, names):
    """Every FMU with a Model Exchange interface through fmpy's own ME loop for 0.1 s:
    Euler at 1 ms and CVode (the last row of each)."""
    out = {}
    for name in names:
        path = f"{fmu_dir}/{name}.fmu"
        if read_model_description(path).modelExchange is None:
            continue
        for solver in ("Euler", "CVode"):
            result = simulate_fmu(path, fmi_type="ModelExchange", solver=solver,
                                  step_size=1e-3, stop_time=0.1, output_interval=1e-3)
            out[f"{name} {solver}"] = hexes(result[-1].tolist())
    return out


def paper_loop(fmu_dir, wiring, steps, h=1e-4, fmi3=False):
    blocks, connections = wiring["blocks"], wiring["connections"]
    slaves, variables, reals, folders = {}, {}, {}, []
    for inst, name in blocks.items():
        path = f"{fmu_dir}/{name}.fmu"
        md = read_model_description(path)
        folder = extract(path)
        folders.append(folder)
        kind = FMU3Slave if fmi3 else FMU2Slave
        slave = kind(guid=md.guid, unzipDirectory=folder,
                     modelIdentifier=md.coSimulation.modelIdentifier, instanceName=inst)
        slave.instantiate()
        if fmi3:
            slave.enterInitializationMode(startTime=0.0)
        else:
            slave.setupExperiment(startTime=0.0)
            slave.enterInitializationMode()
        slaves[inst] = slave
        variables[inst] = {v.name: v.valueReference for v in md.modelVariables}
        # not the der(<state>) variables (Model Exchange's), as in the runs this one is
        # compared with
        reals[inst] = [v.valueReference for v in md.modelVariables
                       if v.type in ("Real", "Float64") and v.causality != "independent"
                       and not v.name.startswith("der(")]
    for slave in slaves.values():
        slave.exitInitializationMode()
    links = []
    for text in connections:
        src, dst = (part.strip() for part in text.split("->"))
        (si, sp), (di, dp) = src.split("."), dst.split(".")
        links.append((si, variables[si][sp], di, variables[di][dp]))
    get = "getFloat64" if fmi3 else "getReal"
    set_ = "setFloat64" if fmi3 else "setReal"
    for k in range(steps):
        values = [getattr(slaves[si], get)([svr])[0] for si, svr, _, _ in links]
        for (_, _, di, dvr), value in zip(links, values):
            getattr(slaves[di], set_)([dvr], [value])
        for slave in slaves.values():
            slave.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
    out = {}
    for inst, slave in slaves.items():
        out[inst] = hexes(getattr(slave, get)(reals[inst]))
        slave.terminate()
        slave.freeInstance()
    for folder in folders:
        shutil.rmtree(folder, ignore_errors=True)
    return out


def main():
    fmu_dir, wiring_file, steps = sys.argv[1], sys.argv[2], int(sys.argv[3])
    fmi3 = sys.argv[4:] == ["3"]
    if fmi3:
        fmu_dir = f"{fmu_dir}/fmi3"
    with open(wiring_file) as f:
        wiring = json.load(f)
    names = sorted(set(wiring["all"]))
    print(json.dumps({"python": sys.version.split()[0],
                      "simulate_fmu": simulate_each(fmu_dir, names),
                      "model_exchange": simulate_each_me(fmu_dir, names),
                      "loop": paper_loop(fmu_dir, wiring, steps, fmi3=fmi3)}))


if __name__ == "__main__":
    sys.exit(main())
