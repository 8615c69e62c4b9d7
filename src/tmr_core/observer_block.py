"""Shared FMU adapter of the three observers (FTESO, LESO, FESO): same ports, other gains.

Inputs ``x, y, theta`` (the measured pose) and ``tau_l, tau_r``; outputs ``v_hat, omega_hat,
rho3_hat, rho4_hat`` (state only) and ``iota_v, iota_omega`` (the velocity injections, which
depend directly on ``x, y, theta``), then ``psi_hat, theta_hat``.
"""
from __future__ import annotations

from .mathfn import substeps
from .observers import (STATE_NAMES, ObserverParams, initial_state, iotas, observer_rhs,
                        observer_step, observer_step_sampled)
from .slave import BlockSlave, inp, out, param

_MEAS = ("x", "y", "theta")
_INPUTS = _MEAS + ("tau_l", "tau_r")
_GAINS = {  # name -> (default, description, check)
    "mu1": (90.0, "Gain of the linear-power (or alpha-power) term of A1", "positive"),
    "mu2": (270.0, "Gain of the linear-power (or alpha-power) term of A2", "positive"),
    "mu3": (2700.0, "Gain of the linear-power (or alpha-power) term of A3", "positive"),
    "eps1": (90.0, "Gain of the beta-power term of A1", "positive"),
    "eps2": (270.0, "Gain of the beta-power term of A2", "positive"),
    "eps3": (2700.0, "Gain of the beta-power term of A3", "positive"),
    "alpha1": (0.8, "Exponent alpha1 of A1, in (0, 1)", "open01"),
    "alpha2": (0.6, "Exponent alpha2 of A2, in (0, 1)", "open01"),
    "alpha3": (0.4, "Exponent alpha3 of A3, in (0, 1)", "open01"),
    "beta1": (1.2, "Exponent beta1 of A1, > 1", "gt1"),
    "beta2": (1.4, "Exponent beta2 of A2, > 1", "gt1"),
    "beta3": (1.6, "Exponent beta3 of A3, > 1", "gt1"),
    "Y": (0.1, "Gain of the Y tanh(e) term of A3", "nonnegative"),
}
#: the gains each observer kind uses (docs/model.md "Observers")
GAINS_OF = {
    "FTESO": tuple(_GAINS),
    "LESO": ("mu1", "mu2", "mu3"),
    "FESO": ("mu1", "mu2", "mu3", "alpha1", "alpha2", "alpha3"),
}


def observer_variables(kind: str) -> tuple:
    """The FMI variables of observer ``kind``, in value-reference order."""
    gains = tuple(param(n, _GAINS[n][0], "", _GAINS[n][1], _GAINS[n][2]) for n in GAINS_OF[kind])
    return (
        param("m", 150.0, "kg", "Model mass", "positive"),
        param("I", 35.0, "kg.m2", "Model yaw moment of inertia", "positive"),
        param("b", 0.25, "m", "Model half the distance between the tracks", "positive"),
        param("r", 0.1, "m", "Model sprocket radius", "positive"),
    ) + gains + (
        param("max_step", 1e-4, "s", "Largest internal RK4 step; each communication step is "
              "split into equal sub-steps no longer than this", "positive"),
        inp("x", "m", "Measured x position"),
        inp("y", "m", "Measured y position"),
        inp("theta", "rad", "Measured heading"),
        inp("tau_l", "N.m", "Applied left track torque"),
        inp("tau_r", "N.m", "Applied right track torque"),
        out("v_hat", "m/s", "Estimated linear velocity"),
        out("omega_hat", "rad/s", "Estimated angular velocity"),
        out("rho3_hat", "N", "Estimated lumped linear disturbance"),
        out("rho4_hat", "N.m", "Estimated lumped angular disturbance"),
        out("iota_v", "m/s2", "Linear velocity injection A2(psi - psi_hat) for the current "
            "measurement", depends=_MEAS),
        out("iota_omega", "rad/s2", "Angular velocity injection A2(theta - theta_hat) for the "
            "current measurement", depends=("theta",)),
        out("psi_hat", "m", "Estimated auxiliary output psi = x cos(theta) + y sin(theta)",
            init_depends=_MEAS),
        out("theta_hat", "rad", "Estimated heading", init_depends=("theta",)),
    )


class ObserverSlave(BlockSlave):
    """Base of the FTESO, LESO and FESO slaves; subclasses set ``KIND`` and ``VARIABLES``."""

    KIND = "FTESO"
    STATE_NAMES = STATE_NAMES
    INTERPOLATES = True
    ASKED_INPUTS = _INPUTS
    KERNEL = "ObserverKernel"  # the step in C where the core is compiled (tmr_core.kernels)

    def reset_state(self):
        gains = {n: getattr(self, n) for n in GAINS_OF[self.KIND]}
        self.params = ObserverParams(self.KIND, self.m, self.I, self.b, self.r, **gains)
        self.state = initial_state(self.x, self.y, self.theta)
        self._substeps = (None, 0)  # (h, RK4 sub-steps of h), for advance

    def advance(self, t, h):
        u = (self.x, self.y, self.theta, self.tau_l, self.tau_r)
        if h != self._substeps[0]:  # the sub-steps of this h (a master keeps h)
            self._substeps = (h, substeps(h, self.max_step))
        asked = self.stage_inputs(_INPUTS, t, h, self._substeps[1])
        if asked is not None:  # an FMI 3.0 host's values at every stage
            self.state = observer_step_sampled(self.state, asked, h, self._substeps[1],
                                               self.params)
            return
        # the measurement and the torques held, or on their ramps (input interpolation)
        self.state = observer_step(self.state, u, self.slopes(_INPUTS), t, h,
                                   self._substeps[1], self.params)

    def derivatives(self):
        return observer_rhs(self.state, self.x, self.y, self.theta, self.tau_l, self.tau_r,
                            self.params)

    def compute_outputs(self):
        th_h, w_h, r4_h, psi_h, v_h, r3_h = self.state
        self.theta_hat, self.omega_hat, self.rho4_hat = th_h, w_h, r4_h
        self.psi_hat, self.v_hat, self.rho3_hat = psi_h, v_h, r3_h
        self.iota_v, self.iota_omega = iotas(self.state, self.x, self.y, self.theta, self.params)
