"""The paper's closed loop as one ODE, controller inside (its Simulink/ode45 setup).

State: the robot ``(x, y, theta, v, omega)`` and the observer ``(theta_hat, omega_hat,
rho4_hat, psi_hat, v_hat, rho3_hat)``.  At every time the right-hand side evaluates the
reference, the disturbance and the noise, the kinematic controller and the FXZNN torque law from
the current state: no sampling, no hold.  Solved with :func:`scipy.integrate.solve_ivp`.
"""
from __future__ import annotations

import time as _time

import numpy as np

from tmr_core.observers import initial_state, observer_rhs
from tmr_core.plant import lumped_disturbances, robot_rhs
from tmr_core.reference import figure_eight
from tmr_core.sources import disturbance, noise

from .reference_model import LoopConfig

#: recorded columns, a subset of the co-simulation's names
COLUMNS = ("reference.x_d", "reference.y_d", "robot.x", "robot.y", "robot.theta", "robot.v",
           "robot.omega", "robot.rho3", "robot.rho4", "observer.v_hat", "observer.omega_hat",
           "observer.rho3_hat", "observer.rho4_hat", "kinematic.v_c", "kinematic.omega_c",
           "controller.tau_v", "controller.tau_omega", "controller.e_v", "controller.e_omega")


#: the quadrature states appended with ``indices=True``: IAE then ITAE of these errors
INDEX_ERRORS = ("znn_v", "znn_omega", "estimation_v", "estimation_omega")


class ContinuousLoop:
    def __init__(self, cfg: LoopConfig):
        self.cfg = cfg
        self.evaluations = 0

    def signals(self, t, z):
        """Everything the loop computes at time ``t`` from the state ``z``."""
        c = self.cfg
        robot, obs = z[:5], z[5:11]
        x, y, th = robot[0], robot[1], robot[2]
        ref = figure_eight(t, c.figure)
        d = disturbance(t, c.disturbance_scale)
        nz = noise(t, c.noise_kind)
        _, kin, ctl = c.control(x, y, th, obs, ref, ref[2], nz)
        return ref, d, kin, ctl

    def rhs(self, t, z):
        self.evaluations += 1
        c = self.cfg
        ref, d, kin, ctl = self.signals(t, z)
        robot, obs = tuple(z[:5]), tuple(z[5:11])
        tau_l, tau_r = ctl[0], ctl[1]
        dz = (robot_rhs(robot, tau_l, tau_r, *d, c.robot)
              + observer_rhs(obs, robot[0], robot[1], robot[2], tau_l, tau_r, c.observer))
        if len(z) > 11:  # quadratures of the Table 4 indices (see INDEX_ERRORS)
            errs = (abs(ctl[4]), abs(ctl[5]), abs(robot[3] - obs[4]), abs(robot[4] - obs[1]))
            dz = dz + errs + tuple(t * e for e in errs)
        return dz

    def run(self, stop=None, method="DOP853", rtol=1e-9, atol=1e-11, record_dt=None,
            indices=False, max_step=None):
        """Solve; return ``(results, info)`` with the recorded columns and the solver's cost.

        ``max_step``: the solver's longest step (None: scipy's default, no limit).
        ``indices=True`` integrates IAE and ITAE of the ZNN and estimation errors as extra
        states (exact to the solver's tolerance, unlike a sum over the recorded grid);
        they are returned in ``info["indices"]``.
        """
        from scipy.integrate import solve_ivp

        c = self.cfg
        stop = c.stop if stop is None else stop
        dt = record_dt or c.step * c.record_every
        t_eval = c.start + dt * np.arange(round((stop - c.start) / dt) + 1)
        z0 = c.robot_init + initial_state(*c.robot_init[:3])
        if indices:
            z0 = z0 + (0.0,) * 8
        self.evaluations = 0
        wall = _time.perf_counter()
        extra = {"max_step": max_step} if max_step else {}
        sol = solve_ivp(self.rhs, (c.start, stop), z0, method=method, rtol=rtol, atol=atol,
                        t_eval=t_eval, **extra)
        wall = _time.perf_counter() - wall
        if not sol.success:
            raise RuntimeError(f"solve_ivp ({method}) failed: {sol.message}")
        out = np.empty(len(sol.t), dtype=[("time", "f8")] + [(n, "f8") for n in COLUMNS])
        out["time"] = sol.t
        for i, t in enumerate(sol.t):
            z = sol.y[:11, i]
            ref, d, kin, ctl = self.signals(t, z)
            rho = lumped_disturbances(z[2], z[4], *d, c.robot)
            out[i] = (t, ref[0], ref[1], *z[:5], *rho, z[9], z[6], z[10], z[7], kin[0], kin[1],
                      ctl[2], ctl[3], ctl[4], ctl[5])
        info = {"method": method, "rtol": rtol, "atol": atol, "wall_time_s": wall,
                "rhs_evaluations": self.evaluations, "steps": len(sol.t)}
        if indices:
            final = sol.y[11:, -1]
            info["indices"] = {name: {"IAE": float(final[i]), "ITAE": float(final[4 + i])}
                               for i, name in enumerate(INDEX_ERRORS)}
        return out, info
