"""FXZNN FMU: the fixed-time zeroing-neural-network torque law (eq. 22-26, docs/model.md).

Algebraic: every output is a function of the inputs set before the step, computed in
``do_step`` (and, in Initialization Mode, as soon as the inputs are set).  Error
``e = z_c - z_hat``, activation ``phi(e) = sig^l2(g1 sig^l1(e) + g2 sig^(1-1/l1)(e)) + g3 e``
(**fix**: signed outer power), torque law with the sign of ``gamma phi`` that makes the error
decay (**fix** of eq. 25).  The exponents must satisfy l1 > 1, l1 l2 > 1, l2 (1 - 1/l1) < 1.
"""
from tmr_core.controllers import FXZNNParams, fxznn_control
from tmr_core.slave import BlockSlave as Fmi2Slave, inp, out, param

_V = ("v_c", "dv_c", "v_hat", "rho3_hat", "iota_v", "n_v")
_W = ("omega_c", "domega_c", "omega_hat", "rho4_hat", "iota_omega", "n_omega")


class FXZNN(Fmi2Slave):
    """Fixed-time ZNN velocity controller: torques from commands, estimates and injections."""

    KERNEL = "FXZNNKernel"  # its step in C where the core is compiled (tmr_core.kernels)

    RELATIONS = ("fxznn_exponents",)
    VARIABLES = (
        param("m", 150.0, "kg", "Model mass", "positive"),
        param("I", 35.0, "kg.m2", "Model yaw moment of inertia", "positive"),
        param("b", 0.25, "m", "Model half the distance between the tracks", "positive"),
        param("r", 0.1, "m", "Model sprocket radius", "positive"),
        param("gamma", 150.0, "1/s", "ZNN design gain gamma", "positive"),
        param("g1", 1.0, "", "Activation gain g1", "positive"),
        param("g2", 0.1, "", "Activation gain g2", "positive"),
        param("g3", 10.0, "", "Activation gain g3 (linear term)", "nonnegative"),
        param("l1", 1.5, "", "Activation exponent l1 (> 1)", "positive"),
        param("l2", 2.0, "", "Activation exponent l2", "positive"),
        inp("v_c", "m/s", "Commanded linear velocity"),
        inp("omega_c", "rad/s", "Commanded angular velocity"),
        inp("dv_c", "m/s2", "Time derivative of v_c"),
        inp("domega_c", "rad/s2", "Time derivative of omega_c"),
        inp("v_hat", "m/s", "Estimated linear velocity"),
        inp("omega_hat", "rad/s", "Estimated angular velocity"),
        inp("rho3_hat", "N", "Estimated lumped linear disturbance"),
        inp("rho4_hat", "N.m", "Estimated lumped angular disturbance"),
        inp("iota_v", "m/s2", "Observer's linear velocity injection"),
        inp("iota_omega", "rad/s2", "Observer's angular velocity injection"),
        inp("n_v", "m/s2", "Noise on the linear channel"),
        inp("n_omega", "rad/s2", "Noise on the angular channel"),
        out("tau_l", "N.m", "Left track torque", depends=_V + _W),
        out("tau_r", "N.m", "Right track torque", depends=_V + _W),
        out("tau_v", "N.m", "Sum of the track torques tau_l + tau_r", depends=_V),
        out("tau_omega", "N.m", "Difference of the track torques tau_l - tau_r", depends=_W),
        out("e_v", "m/s", "ZNN linear velocity error v_c - v_hat", depends=("v_c", "v_hat")),
        out("e_omega", "rad/s", "ZNN angular velocity error omega_c - omega_hat",
            depends=("omega_c", "omega_hat")),
    )

    def reset_state(self):
        self.params = FXZNNParams(self.m, self.I, self.b, self.r, self.gamma, self.g1,
                                  self.g2, self.g3, self.l1, self.l2)

    def compute_outputs(self):
        (self.tau_l, self.tau_r, self.tau_v, self.tau_omega, self.e_v,
         self.e_omega) = fxznn_control(
            self.v_c, self.omega_c, self.dv_c, self.domega_c, self.v_hat, self.omega_hat,
            self.rho3_hat, self.rho4_hat, self.iota_v, self.iota_omega, self.n_v, self.n_omega,
            self.params)
