"""TrackedRobot FMU: the tracked mobile robot with lateral skid (docs/model.md "TrackedRobot").

Inputs ``tau_l, tau_r`` (N m, track torques) and ``d_x, d_y`` (N), ``d_theta`` (N m), the
external generalized force.  Outputs ``x, y, theta`` (the measured pose) and the true
``v, omega, rho3, rho4``, which are *not measured*: they are there to judge observers, and no
controller or observer may read them.  The state is integrated in ``do_step`` with fixed-step
RK4 over the communication step, split into equal sub-steps of at most ``max_step``; the inputs
are held over the step, or follow the derivatives a master sets with
``fmi2SetRealInputDerivatives`` (canInterpolateInputs).  As a Model Exchange FMU its
continuous states are ``x, y, theta, v, omega``, their derivatives the same right-hand side.
"""


from tmr_core.mathfn import substeps
from tmr_core.plant import (STATE_NAMES, RobotParams, lumped_disturbances, robot_rhs,
                            robot_step, robot_step_sampled)
from tmr_core.slave import BlockSlave as Fmi2Slave, inp, out, param

_INIT = ("x0", "y0", "theta0", "v0", "omega0")
_INPUTS = ("tau_l", "tau_r", "d_x", "d_y", "d_theta")


class TrackedRobot(Fmi2Slave):
    """Tracked mobile robot with lateral skid; states x, y, theta, v, omega (RK4 inside)."""

    STATE_NAMES = STATE_NAMES
    INTERPOLATES = True
    ASKED_INPUTS = _INPUTS
    KERNEL = "RobotKernel"  # its step in C where the core is compiled (tmr_core.kernels)
    VARIABLES = (
        param("m", 150.0, "kg", "Mass", "positive"),
        param("I", 35.0, "kg.m2", "Yaw moment of inertia", "positive"),
        param("b", 0.25, "m", "Half the distance between the tracks", "positive"),
        param("r", 0.1, "m", "Sprocket (track wheel) radius", "positive"),
        param("xi", 0.01, "m/s", "Lateral skid velocity"),
        param("x0", 0.0, "m", "Initial x position"),
        param("y0", 0.0, "m", "Initial y position"),
        param("theta0", 0.0, "rad", "Initial heading"),
        param("v0", 0.0, "m/s", "Initial linear velocity"),
        param("omega0", 0.0, "rad/s", "Initial angular velocity"),
        param("max_step", 1e-4, "s", "Largest internal RK4 step; each communication step is "
              "split into equal sub-steps no longer than this", "positive"),
        inp("tau_l", "N.m", "Left track torque"),
        inp("tau_r", "N.m", "Right track torque"),
        inp("d_x", "N", "External force along the global x axis"),
        inp("d_y", "N", "External force along the global y axis"),
        inp("d_theta", "N.m", "External yaw moment"),
        out("x", "m", "Measured x position", init_depends=("x0",)),
        out("y", "m", "Measured y position", init_depends=("y0",)),
        out("theta", "rad", "Measured heading", init_depends=("theta0",)),
        out("v", "m/s", "True linear velocity (not measured; for judging observers only)",
            init_depends=("v0",)),
        out("omega", "rad/s", "True angular velocity (not measured; for judging observers only)",
            init_depends=("omega0",)),
        out("rho3", "N", "True lumped linear disturbance d_x cos(theta) + d_y sin(theta) + "
            "m xi omega (not measured)", depends=("d_x", "d_y"),
            init_depends=("m", "xi", "theta0", "omega0")),
        out("rho4", "N.m", "True lumped angular disturbance d_theta (not measured)",
            depends=("d_theta",)),
    )

    def reset_state(self):
        self.params = RobotParams(self.m, self.I, self.b, self.r, self.xi)
        self.state = tuple(float(getattr(self, n)) for n in _INIT)
        self._substeps = (None, 0)  # (h, RK4 sub-steps of h), for advance

    def advance(self, t, h):
        u = (self.tau_l, self.tau_r, self.d_x, self.d_y, self.d_theta)
        if h != self._substeps[0]:  # the sub-steps of this h (a master keeps h)
            self._substeps = (h, substeps(h, self.max_step))
        asked = self.stage_inputs(_INPUTS, t, h, self._substeps[1])
        if asked is not None:  # an FMI 3.0 host's values at every stage
            self.state = robot_step_sampled(self.state, asked, h, self._substeps[1],
                                            self.params)
            return
        # the inputs held, or on their ramps (input interpolation)
        self.state = robot_step(self.state, u, self.slopes(_INPUTS), t, h, self._substeps[1],
                                self.params)

    def derivatives(self):
        return robot_rhs(self.state, self.tau_l, self.tau_r, self.d_x, self.d_y, self.d_theta,
                         self.params)

    def compute_outputs(self):
        self.x, self.y, self.theta, self.v, self.omega = self.state
        self.rho3, self.rho4 = lumped_disturbances(self.theta, self.omega, self.d_x, self.d_y,
                                                   self.d_theta, self.params)
