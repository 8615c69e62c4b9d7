"""HOSMO FMU: a higher-order sliding-mode observer (Levant's robust exact differentiator as the
extended state observer's injections), the fourth observer beside FTESO, LESO and FESO.

Made with ``tmr-cosim new-block HOSMO --like FTESO`` (the FTESO's ports, units and declared
output dependencies), then given its own gains and model: the worked example of
docs/own-block.md.  The paper does not compare against it.

Same structure as the other observers (docs/model.md, "Observers"): per channel (angular, on
``theta``; linear, on ``psi = x cos(theta) + y sin(theta)``) a third-order extended state
observer whose third state is the lumped disturbance.  With ``e`` the innovation, the known
model terms as in docs/model.md, and ``z3`` the disturbance in acceleration units (``rho4 / I``,
``rho3 / m``), the injections are those of Levant's second-order robust exact differentiator in
its non-recursive form::

    A1(e) = lambda1 L^(1/3) sig^(2/3)(e)
    A2(e) = lambda2 L^(2/3) sig^(1/3)(e)
    z3'   = lambda3 L sign(e)              (rho_hat' = M lambda3 L sign(e), M = I or m)

A. Levant, "Higher-order sliding modes, differentiation and output-feedback control",
Int. J. Control 76 (2003) 924-941: the recursive form and, as this project reads it, its gains
for this order (2, 1.5, 1.1); the non-recursive gains (2, 2.12, 1.1) follow by an exact
substitution (2.12 = 1.5 sqrt(2); docs/model.md, "Observers").  In exact arithmetic the
estimates become exact in finite time when the unknown part of the measurement's third
derivative, ``d/dt (rho / M)``, stays below ``L``.  The gains are not tuned: ``L = 1`` (m/s^3,
rad/s^3) was fixed before any run of the loop; measured, ``|d(rho3/m)/dt|`` stays below 0.1
m/s^3 after the first 0.1 s, but the skid term takes it to 160 m/s^3 at the start, above L for
the first 2.4 ms (docs/own_block/hosmo_checks.py).  The velocity injections ``iota_v = A2(psi -
psi_hat)``, ``iota_omega = A2(theta - theta_hat)`` are output for the FXZNN as the other
observers' are.  The equations are :mod:`tmr_core.hosmo`'s (compiled with the rest of the
core); this script is the FMU's ports and their glue.
"""
from tmr_core.hosmo import (STATE_NAMES, HosmoParams, hosmo_iotas, hosmo_rhs, hosmo_step,
                           hosmo_step_sampled, initial_state)
from tmr_core.mathfn import substeps
from tmr_core.slave import BlockSlave as Fmi2Slave, inp, out, param

_MEAS = ("x", "y", "theta")
_INPUTS = _MEAS + ("tau_l", "tau_r")


class HOSMO(Fmi2Slave):
    """Higher-order sliding-mode observer (Levant's robust exact differentiator)."""

    VARIABLES = (
        param("m", 150.0, "kg", "Model mass", "positive"),
        param("I", 35.0, "kg.m2", "Model yaw moment of inertia", "positive"),
        param("b", 0.25, "m", "Model half the distance between the tracks", "positive"),
        param("r", 0.1, "m", "Model sprocket radius", "positive"),
        param("L_theta", 1.0, "rad/s3", "Bound L of the angular channel: |d(rho4/I)/dt| "
              "below it gives exact estimates", "positive"),
        param("L_psi", 1.0, "m/s3", "Bound L of the linear channel: |d(rho3/m)/dt| "
              "below it gives exact estimates", "positive"),
        param("lambda1", 2.0, "", "Levant's gain of A1 (2 for this order)", "positive"),
        param("lambda2", 2.12, "", "Levant's gain of A2 (2.12 for this order)", "positive"),
        param("lambda3", 1.1, "", "Levant's gain of the sign term (1.1 for this order)",
              "positive"),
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
    STATE_NAMES = STATE_NAMES
    INTERPOLATES = True  # advance() follows the input ramps a master sets
    ASKED_INPUTS = _INPUTS  # and, under FMI 3.0, asks for the inputs at its RK4 stages
    KERNEL = "HosmoKernel"  # its step in C where the core is compiled (tmr_core.kernels)

    def reset_state(self):
        self.params = HosmoParams(self.m, self.I, self.b, self.r, self.L_theta, self.L_psi,
                                  self.lambda1, self.lambda2, self.lambda3)
        self.state = initial_state(self.x, self.y, self.theta)
        self._substeps = (None, 0)  # (h, RK4 sub-steps of h), for advance

    def advance(self, t, h):
        u = (self.x, self.y, self.theta, self.tau_l, self.tau_r)
        if h != self._substeps[0]:  # the sub-steps of this h (a master keeps h)
            self._substeps = (h, substeps(h, self.max_step))
        asked = self.stage_inputs(_INPUTS, t, h, self._substeps[1])
        if asked is not None:  # an FMI 3.0 host's values at every stage
            self.state = hosmo_step_sampled(self.state, asked, h, self._substeps[1],
                                            self.params)
            return
        self.state = hosmo_step(self.state, u, self.slopes(_INPUTS), t, h, self._substeps[1],
                                self.params)

    def derivatives(self):
        # sign terms: no event indicators (docs/other-tools.md "Model Exchange")
        return hosmo_rhs(self.state, self.x, self.y, self.theta, self.tau_l, self.tau_r,
                         self.params)

    def compute_outputs(self):
        th_h, w_h, r4_h, psi_h, v_h, r3_h = self.state
        self.theta_hat, self.omega_hat, self.rho4_hat = th_h, w_h, r4_h
        self.psi_hat, self.v_hat, self.rho3_hat = psi_h, v_h, r3_h
        self.iota_v, self.iota_omega = hosmo_iotas(self.state, self.x, self.y, self.theta,
                                                   self.params)
