"""KinematicController FMU: Kanayama's tracking law (eq. 21) and its derivative (docs/model.md).

Algebraic: every output is a function of the inputs set before the step (direct feedthrough),
computed in ``do_step`` (and, in Initialization Mode, as soon as the inputs are set).  The
derivatives ``dv_c, domega_c`` use the estimates ``v_hat, omega_hat`` in place of the unmeasured
velocities.  **choice**: the paper gives no gains; defaults k1 = 2, k2 = 4, k3 = 4.
"""
from tmr_core.controllers import KinematicParams, kinematic_control
from tmr_core.slave import BlockSlave as Fmi2Slave, inp, out, param

_E = ("x", "y", "theta", "x_d", "y_d")  # what the position errors depend on
_VC = _E + ("theta_d", "v_d")
_WC = _VC + ("omega_d",)


class KinematicController(Fmi2Slave):
    """Kinematic tracking controller v_c, omega_c (Kanayama) with their time derivatives."""

    KERNEL = "KinematicKernel"  # its step in C where the core is compiled (tmr_core.kernels)

    VARIABLES = (
        param("k1", 2.0, "1/s", "Gain on the longitudinal error x_e", "positive"),
        param("k2", 4.0, "1/m2", "Gain on the lateral error y_e", "positive"),
        param("k3", 4.0, "1/m", "Gain on the heading error sin(theta_e)", "positive"),
        inp("x", "m", "Measured x position"),
        inp("y", "m", "Measured y position"),
        inp("theta", "rad", "Measured heading"),
        inp("x_d", "m", "Desired x position"),
        inp("y_d", "m", "Desired y position"),
        inp("theta_d", "rad", "Desired heading"),
        inp("v_d", "m/s", "Desired linear velocity"),
        inp("omega_d", "rad/s", "Desired angular velocity"),
        inp("dv_d", "m/s2", "Time derivative of v_d"),
        inp("domega_d", "rad/s2", "Time derivative of omega_d"),
        inp("v_hat", "m/s", "Estimated linear velocity"),
        inp("omega_hat", "rad/s", "Estimated angular velocity"),
        out("v_c", "m/s", "Commanded linear velocity", depends=_VC),
        out("omega_c", "rad/s", "Commanded angular velocity", depends=_WC),
        out("dv_c", "m/s2", "Time derivative of v_c (with the estimated velocities)",
            depends=_WC + ("dv_d", "v_hat", "omega_hat")),
        out("domega_c", "rad/s2", "Time derivative of omega_c (with the estimated velocities)",
            depends=_WC + ("dv_d", "domega_d", "omega_hat")),
        out("x_e", "m", "Longitudinal tracking error in the robot frame", depends=_E),
        out("y_e", "m", "Lateral tracking error in the robot frame", depends=_E),
        out("theta_e", "rad", "Heading error theta_d - theta", depends=("theta", "theta_d")),
    )

    def reset_state(self):
        self.params = KinematicParams(self.k1, self.k2, self.k3)

    def compute_outputs(self):
        (self.v_c, self.omega_c, self.dv_c, self.domega_c, self.x_e, self.y_e,
         self.theta_e) = kinematic_control(
            self.x, self.y, self.theta, self.x_d, self.y_d, self.theta_d, self.v_d,
            self.omega_d, self.dv_d, self.domega_d, self.v_hat, self.omega_hat, self.params)
