#!/usr/bin/env python3
"""The figures behind HOSMO's description (docs/model.md, "Observers"; docs/own-block.md):
how large the unknown part of the linear channel's third derivative, d(rho3/m)/dt, gets and
for how long it stays above L = 1 m/s^3 (the skid term m xi omega while omega rises); and,
late in a run, how HOSMO's and the FTESO's estimates sit against the truth.

    python docs/own_block/hosmo_checks.py
"""
import time

import numpy as np

from tmr_cosim import api

M, INERTIA = 150.0, 35.0  # the robot's m and I (docs/model.md)


def main():
    print(f"# HOSMO checks, paper's loop, {time.strftime('%Y-%m-%d')}")
    r = api.simulate("paper", stop_time=0.01, step_size=1e-5, output_interval=1e-5,
                     swap={"observer": "HOSMO"}).data
    t, rate = r["time"], np.abs(np.gradient(r["robot.rho3"] / M, r["time"]))
    print(f"|d(rho3/m)/dt| (steps of 10 us): largest {rate.max():.3g} m/s^3 at t = "
          f"{t[np.argmax(rate)]:g} s, above L = 1 until t = {t[rate > 1.0].max() * 1e3:.2f} ms")
    for obs in ("FTESO", "HOSMO"):
        r = api.simulate("paper", stop_time=30, output_interval=1e-3,
                         swap={"observer": obs}).data
        t = r["time"]
        rate = np.abs(np.gradient(r["robot.rho3"] / M, t))
        late = t >= 15
        ew = np.abs(r["robot.omega"] - r["observer.omega_hat"])[late]
        ev = np.abs(r["robot.v"] - r["observer.v_hat"])[late]
        e4 = (r["observer.rho4_hat"] - r["robot.rho4"])[late] / INERTIA
        moves = np.count_nonzero(np.diff(r["observer.rho4_hat"][late]))
        print(f"{obs}: from 15 to 30 s (every 1 ms) median |w - w_hat| {np.median(ew):.3g} "
              f"rad/s, median |v - v_hat| {np.median(ev):.3g} m/s; (rho4_hat - rho4)/I from "
              f"{e4.min():.3g} to {e4.max():.3g} rad/s^2, rho4_hat moved at {moves} of "
              f"{ew.size - 1} samples; |d(rho3/m)/dt| after 0.1 s at most "
              f"{rate[t > 0.1].max():.3g} m/s^3", flush=True)


if __name__ == "__main__":
    main()
