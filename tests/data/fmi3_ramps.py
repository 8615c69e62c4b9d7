"""The robot alone through fmpy (tests only): FMI 2.0 with input derivatives, FMI 3.0 whose
host answers every intermediate update with u + du (t' - t), and FMI 3.0 with held inputs.

    python fmi3_ramps.py FMU_DIR     (prints JSON: the states as float.hex, the updates)
"""
import json
import shutil
import sys

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave

INPUTS = ["tau_l", "tau_r", "d_x", "d_y", "d_theta"]
STATES = ["x", "y", "theta", "v", "omega"]
U = [10.0, 12.0, 1.0, -2.0, 0.5]
DU = [100.0, -30.0, 3.0, 1.0, -7.0]
H, N = 1e-3, 50


def open_fmu(path, fmi3):
    md = read_model_description(path)
    folder = extract(path)
    kind = FMU3Slave if fmi3 else FMU2Slave
    slave = kind(guid=md.guid, unzipDirectory=folder,
                 modelIdentifier=md.coSimulation.modelIdentifier, instanceName="robot")
    return slave, {v.name: v.valueReference for v in md.modelVariables}, folder


def fmi2(fmu_dir):
    slave, vr, folder = open_fmu(f"{fmu_dir}/TrackedRobot.fmu", False)
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    for k in range(N):
        slave.setReal([vr[n] for n in INPUTS], U)
        slave.setRealInputDerivatives([vr[n] for n in INPUTS], [1] * 5, DU)
        slave.doStep(k * H, H)
    out = slave.getReal([vr[n] for n in STATES])
    slave.freeInstance()
    shutil.rmtree(folder, ignore_errors=True)
    return out


def fmi3(fmu_dir, answer):
    slave, vr, folder = open_fmu(f"{fmu_dir}/fmi3/TrackedRobot.fmu", True)
    ins = [vr[n] for n in INPUTS]
    step = {"t": 0.0, "updates": 0}

    def update(env, time, set_requested, get_allowed, finished, can_return, early, early_t):
        step["updates"] += 1
        slave.setFloat64(ins, [u + du * (time - step["t"]) for u, du in zip(U, DU)])

    if answer:
        slave.instantiate(intermediateUpdate=update, requiredIntermediateVariables=ins)
    else:
        slave.instantiate()
    slave.enterInitializationMode(startTime=0.0)
    slave.exitInitializationMode()
    for k in range(N):
        step["t"] = k * H
        slave.setFloat64(ins, U)
        slave.doStep(k * H, H)
    out = slave.getFloat64([vr[n] for n in STATES])
    step["time"] = slave.getFloat64([vr["time"]])[0]  # the independent variable
    slave.freeInstance()
    shutil.rmtree(folder, ignore_errors=True)
    return out, step


def main():
    fmu_dir = sys.argv[1]
    ramped, step = fmi3(fmu_dir, True)
    held, _ = fmi3(fmu_dir, False)
    print(json.dumps({"fmi2": [v.hex() for v in fmi2(fmu_dir)],
                      "fmi3": [v.hex() for v in ramped], "held": [v.hex() for v in held],
                      "updates": step["updates"], "time": step["time"]}))


if __name__ == "__main__":
    main()
