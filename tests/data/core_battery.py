"""Every compiled function of the math core on seeded random arguments (tests only): prints
which core ran and, per function, the results as float.hex, so that two runs (the compiled
core and the pure one, or two Pythons) can be compared bit for bit.

    python core_battery.py [N]     (tmr_core importable; TMR_PURE_PYTHON chooses the core)
"""
import json
import math
import random
import sys

import tmr_core
from tmr_core.actuators import MotorParams, motor_step
from tmr_core.controllers import FXZNNParams, KinematicParams, fxznn_control, kinematic_control, phi
from tmr_core.mathfn import sig
from tmr_core.observers import ObserverParams, injections, iotas, observer_rhs, observer_step
from tmr_core.plant import RobotParams, lumped_disturbances, robot_rhs, robot_step
from tmr_core.reference import FigureEightParams, figure_eight, unwrap_near
from tmr_core.sources import disturbance, noise


def _hex(value):
    if isinstance(value, (tuple, list)):
        return [_hex(v) for v in value]
    if isinstance(value, bool):
        return value
    return float(value).hex()


def battery(n: int) -> dict:
    rng = random.Random(20261217)

    def r(scale=1.0):
        return rng.uniform(-scale, scale)

    out = {k: [] for k in ("sig", "phi", "robot_rhs", "robot_step", "lumped", "observer",
                           "kinematic", "fxznn", "figure_eight", "unwrap", "sources", "motor")}
    rp = RobotParams(150.0 + r(10), 35.0 + r(3), 0.25, 0.1, 0.01 + r(0.005))
    fp = FXZNNParams()
    kp = KinematicParams(2.0 + r(), 4.0 + r(), 4.0 + r())
    for _ in range(n):
        e, a = r(5), rng.uniform(0.1, 2.5)
        out["sig"].append(_hex(sig(e, a)))
        out["phi"].append(_hex(phi(r(3), fp)))
        x5 = tuple(r(3) for _ in range(5))
        u5 = tuple(r(100) for _ in range(5))
        du = tuple(r(1000) for _ in range(5))
        out["robot_rhs"].append(_hex(robot_rhs(x5, *u5, rp)))
        t, h, k = rng.uniform(0, 100), rng.choice((1e-4, 2.5e-4, 1e-3)), rng.choice((1, 2, 7))
        out["robot_step"].append(_hex([robot_step(x5, u5, None, t, h, k, rp),
                                       robot_step(x5, u5, du, t, h, k, rp)]))
        out["lumped"].append(_hex(lumped_disturbances(r(3), r(3), r(5), r(5), r(5), rp)))
        x6 = tuple(r(2) for _ in range(6))
        for kind in ("FTESO", "LESO", "FESO"):
            op = ObserverParams(kind)
            out["observer"].append(_hex([injections(r(2), op), iotas(x6, r(), r(), r(), op),
                                         observer_rhs(x6, *u5, op),
                                         observer_step(x6, u5, None, t, h, k, op),
                                         observer_step(x6, u5, du, t, h, k, op)]))
        out["kinematic"].append(_hex(kinematic_control(*(r(10) for _ in range(12)), kp)))
        out["fxznn"].append(_hex(fxznn_control(*(r(10) for _ in range(12)), fp)))
        ramp = rng.choice((0.0, 2.0))
        out["figure_eight"].append(_hex(figure_eight(rng.uniform(0, 120),
                                                     FigureEightParams(t_ramp=ramp))))
        out["unwrap"].append(_hex(unwrap_near(r(4), r(40))))
        out["sources"].append(_hex([disturbance(t, 1.0 + r()), noise(t, rng.randrange(5))]))
        mp = MotorParams(rng.choice((50.0, math.inf)), rng.choice((2000.0, math.inf)),
                         rng.choice((0.0, 0.005)), 51.5)
        out["motor"].append(_hex(motor_step(r(60), r(80), h, mp)))
    return out


if __name__ == "__main__":
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 200
    print(json.dumps({"core": tmr_core.core(), "results": battery(n)}))
