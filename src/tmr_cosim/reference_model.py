"""A monolithic model of the paper's loop on the same math core as the FMUs (no FMI).

:class:`SampledLoop` reproduces the co-simulation's semantics exactly, in one process: the
master's default Gauss-Seidel order (reference, disturbance, noise, robot, observer, kinematic,
controller), which value each block sees over each step (the torques from ``t_k``, everything
else from ``t_{k+1}``), the same RK4 sub-stepping, and the master's initialization; with the
scenario's ``input_interpolation``: ``"none"``, inputs held; ``"linear"``, the robot's and the
observer's inputs ramped as the master ramps them (the measurement and the disturbance on the
line from ``t_k`` to ``t_{k+1}``, the torques on the line through ``t_{k-1}`` and ``t_k``), with
the same values at the end of the step.
Run against the co-simulation at the same step it pins the master's wiring, ordering and hold
semantics: the numbers agree to round-off.

It takes its parameters from a scenario with the paper's topology (the instance names of
``scenarios/paper.toml``), so overrides (``--set``, ``--swap observer=LESO``) apply to both.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from tmr_core.controllers import FXZNNParams, KinematicParams, fxznn_control, kinematic_control
from tmr_core.mathfn import ramp, substeps
from tmr_core.observers import ObserverParams, initial_state, iotas, observer_step
from tmr_core.plant import RobotParams, lumped_disturbances, robot_step
from tmr_core.reference import FigureEightParams, figure_eight, unwrap_near
from tmr_core.sources import disturbance, noise

#: recorded columns, named like the co-simulation's
COLUMNS = ("reference.x_d", "reference.y_d", "reference.theta_d", "reference.v_d",
           "reference.omega_d", "robot.x", "robot.y", "robot.theta", "robot.v", "robot.omega",
           "robot.rho3", "robot.rho4", "observer.v_hat", "observer.omega_hat",
           "observer.rho3_hat", "observer.rho4_hat", "observer.iota_v", "observer.iota_omega",
           "kinematic.v_c", "kinematic.omega_c", "kinematic.dv_c", "kinematic.domega_c",
           "controller.tau_l", "controller.tau_r", "controller.tau_v", "controller.tau_omega",
           "controller.e_v", "controller.e_omega")


def _params(cls, given: dict, **extra):
    names = {f.name for f in fields(cls)}
    return cls(**extra, **{k: float(v) for k, v in given.items() if k in names})


@dataclass
class LoopConfig:
    """Everything the monolithic loop needs, read from a paper-shaped scenario."""

    robot: RobotParams
    robot_init: tuple
    robot_max_step: float
    observer: ObserverParams
    observer_max_step: float
    figure: FigureEightParams
    kinematic: KinematicParams
    fxznn: FXZNNParams
    disturbance_scale: float
    noise_kind: int
    start: float
    stop: float
    step: float
    record_every: int
    input_interpolation: str = "none"

    @classmethod
    def from_scenario(cls, sc) -> "LoopConfig":
        need = {"reference": "FigureEight", "disturbance": "Disturbance", "noise": "Noise",
                "robot": "TrackedRobot", "kinematic": "KinematicController",
                "controller": "FXZNN"}
        blocks = {b.name: b for b in sc.blocks}
        for name, fmu in need.items():
            if name not in blocks or blocks[name].fmu != fmu:
                raise ValueError(f"{sc.file}: the reference model needs block {name!r} = {fmu}")
        if "observer" not in blocks or blocks["observer"].fmu not in ("FTESO", "LESO", "FESO"):
            raise ValueError(f"{sc.file}: the reference model needs block 'observer' = "
                             "FTESO, LESO or FESO")
        if sc.experiment.algorithm != "gauss-seidel":
            raise ValueError("the sampled reference model reproduces the gauss-seidel master")
        p = {n: dict(b.parameters) for n, b in blocks.items()}
        rp = p["robot"]
        init = tuple(float(rp.get(k, 0.0)) for k in ("x0", "y0", "theta0", "v0", "omega0"))
        op = p["observer"]
        kind = blocks["observer"].fmu
        e = sc.experiment
        return cls(
            robot=_params(RobotParams, rp), robot_init=init,
            robot_max_step=float(rp.get("max_step", 1e-4)),
            observer=_params(ObserverParams, {k: v for k, v in op.items() if k != "kind"},
                             kind=kind),
            observer_max_step=float(op.get("max_step", 1e-4)),
            figure=_params(FigureEightParams, p["reference"]),
            kinematic=_params(KinematicParams, p["kinematic"]),
            fxznn=_params(FXZNNParams, p["controller"]),
            disturbance_scale=float(p["disturbance"].get("scale", 1.0)),
            noise_kind=int(p["noise"].get("kind", 1)),
            start=e.start, stop=e.stop, step=e.step, record_every=e.record_every,
            input_interpolation=e.input_interpolation)


    def control(self, x, y, theta, obs, ref, theta_d, nz, seen=None):
        """The algebraic part of the loop, ``(iotas, kinematic outputs, FXZNN outputs)``, from
        the measured pose, the observer state, the reference (with ``theta_d`` given apart, as
        the blocks see it) and the noise: the same calls, in the same order, as the FMUs.
        ``seen``: the pose the observer holds at the end of the step, where it differs from the
        measured one (the end of its input ramps)."""
        io = iotas(obs, *(seen or (x, y, theta)), self.observer)
        v_hat, w_hat = obs[4], obs[1]
        kin = kinematic_control(x, y, theta, ref[0], ref[1], theta_d, *ref[3:], v_hat, w_hat,
                                self.kinematic)
        ctl = fxznn_control(*kin[:4], v_hat, w_hat, obs[5], obs[2], *io, *nz, self.fxznn)
        return io, kin, ctl


class SampledLoop:
    """The co-simulated loop's exact semantics without FMI (see the module docstring)."""

    def __init__(self, cfg: LoopConfig):
        self.cfg = cfg

    def run(self, stop: float | None = None) -> np.ndarray:
        """Simulate; return a structured array with ``time`` and :data:`COLUMNS`."""
        c = self.cfg
        h, t0, every = c.step, c.start, c.record_every
        n = round(((stop if stop is not None else c.stop) - t0) / h)
        rp, op, fp, scale, kind = c.robot, c.observer, c.figure, c.disturbance_scale, c.noise_kind
        n_robot, n_obs = substeps(h, c.robot_max_step), substeps(h, c.observer_max_step)

        ref, theta_d, d, robot, obs, io, kin, ctl = self._initial(t0)
        tau = ctl[:2]
        rows = []

        def record(t):
            rho = lumped_disturbances(robot[2], robot[4], *d, rp)
            rows.append((t, ref[0], ref[1], theta_d, ref[3], ref[4], *robot, *rho, obs[4], obs[1],
                         obs[5], obs[2], *io, *kin[:4], *ctl))

        record(t0)
        linear = c.input_interpolation == "linear"
        tau_prev = tau
        for k in range(n):
            t = t0 + k * h
            t1 = t0 + (k + 1) * h
            ts = t + h  # a source FMU knows only currentCommunicationPoint + stepSize
            ref = figure_eight(ts, fp)
            theta_d = unwrap_near(ref[2], theta_d)
            d_next = disturbance(ts, scale)
            nz = noise(ts, kind)
            q = robot[:3]
            if linear:
                # the torques extrapolated (the controller steps last), the disturbance
                # interpolated (it steps first), as tmr_cosim.master.coupling says
                dtau = ((tau[0] - tau_prev[0]) / h, (tau[1] - tau_prev[1]) / h) if k else \
                    (0.0, 0.0)
                dd = tuple((b - a) / h for a, b in zip(d, d_next))
                robot = robot_step(robot, (tau[0], tau[1], *d), (*dtau, *dd), t, h, n_robot,
                                   rp)
                d = ramp(d, dd, h)  # what the robot holds after the step
                x, y, th = robot[0], robot[1], robot[2]
                dq = tuple((b - a) / h for a, b in zip(q, (x, y, th)))
                obs = observer_step(obs, (*q, tau[0], tau[1]), (*dq, *dtau), t, h, n_obs, op)
                seen = ramp(q, dq, h)
            else:
                d = d_next
                u = (tau[0], tau[1], d[0], d[1], d[2])
                robot = robot_step(robot, u, None, t, h, n_robot, rp)
                x, y, th = robot[0], robot[1], robot[2]
                obs = observer_step(obs, (x, y, th, tau[0], tau[1]), None, t, h, n_obs, op)
                seen = None
            io, kin, ctl = c.control(x, y, th, obs, ref, theta_d, nz, seen)
            tau_prev, tau = tau, ctl[:2]
            if not math.isfinite(robot[0] + robot[3] + obs[4] + tau[0]):
                raise FloatingPointError(f"sampled loop diverged at t = {t1:.9g} s")
            if (k + 1) % every == 0 or k + 1 == n:
                record(t1)
        return _table(rows)

    def _initial(self, t0):
        """The loop at the start time, as the master's initialization leaves it: ``(ref,
        theta_d, disturbance, robot, observer, iotas, kinematic, controller)``."""
        c = self.cfg
        ref = figure_eight(t0, c.figure)
        d = disturbance(t0, c.disturbance_scale)
        nz = noise(t0, c.noise_kind)
        robot = c.robot_init
        obs = initial_state(robot[0], robot[1], robot[2])
        io, kin, ctl = c.control(robot[0], robot[1], robot[2], obs, ref, ref[2], nz)
        return ref, ref[2], d, robot, obs, io, kin, ctl


def _table(rows) -> np.ndarray:
    out = np.empty(len(rows), dtype=[("time", "f8")] + [(col, "f8") for col in COLUMNS])
    data = np.array(rows)
    for i, name in enumerate(out.dtype.names):
        out[name] = data[:, i]
    return out
