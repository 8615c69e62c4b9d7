"""FigureEight FMU: the figure-eight reference trajectory (eq. 42, docs/model.md "FigureEight").

``x_d = A_x sin(t / T_x)``, ``y_d = A_y sin(t / T_y)`` with the desired heading, speed and turn
rate and their analytic derivatives.  ``theta_d`` is output continuous (unwrapped: the paper's
``atan2`` jumps by 2 pi at t = 15 pi and 25 pi); the control law only uses its sine and cosine.
``t_ramp > 0`` (not in the paper) starts the reference at rest and brings it to the figure
eight's speed smoothly over ``t_ramp`` seconds (a warped clock, :mod:`tmr_core.reference`).
"""
from tmr_core.reference import FigureEightParams, figure_eight, unwrap_near
from tmr_core.source_block import SourceSlave as Fmi2Slave
from tmr_core.slave import out, param

_ALL = ("A_x", "A_y", "T_x", "T_y", "t_ramp")


class FigureEight(Fmi2Slave):
    """Figure-eight reference x_d = A_x sin(t/T_x), y_d = A_y sin(t/T_y) and its derivatives."""

    KERNEL = "FigureEightKernel"  # its step in C where the core is compiled (tmr_core.kernels)

    VARIABLES = (
        param("A_x", 10.0, "m", "Amplitude of x_d", "positive"),
        param("A_y", 10.0, "m", "Amplitude of y_d", "positive"),
        param("T_x", 20.0, "s", "Time scale of x_d (x_d = A_x sin(t / T_x))", "positive"),
        param("T_y", 10.0, "s", "Time scale of y_d (y_d = A_y sin(t / T_y))", "positive"),
        out("x_d", "m", "Desired x position", init_depends=("A_x", "T_x", "t_ramp")),
        out("y_d", "m", "Desired y position", init_depends=("A_y", "T_y", "t_ramp")),
        out("theta_d", "rad", "Desired heading atan2(y_d', x_d'), unwrapped (continuous)",
            init_depends=_ALL),
        out("v_d", "m/s", "Desired linear velocity", init_depends=_ALL),
        out("omega_d", "rad/s", "Desired angular velocity",
            init_depends=_ALL),
        out("dv_d", "m/s2", "Time derivative of v_d", init_depends=_ALL),
        out("domega_d", "rad/s2", "Time derivative of omega_d",
            init_depends=_ALL),
        # last, so that the value references of the paper's variables stay as they were
        param("t_ramp", 0.0, "s", "Smooth start: the reference starts at rest and reaches the "
              "figure eight's speed after t_ramp (0: none, the paper's)", "nonnegative"),
    )

    def reset_state(self):
        self.params = FigureEightParams(self.A_x, self.A_y, self.T_x, self.T_y, self.t_ramp)
        self.theta_d = figure_eight(self.time, self.params)[2]

    def signal(self, t):
        (self.x_d, self.y_d, theta, self.v_d, self.omega_d, self.dv_d,
         self.domega_d) = figure_eight(t, self.params)
        self.theta_d = unwrap_near(theta, self.theta_d)
