"""TrackMotors FMU: the two track motors between a torque controller and the robot
(docs/blocks.md "TrackMotors"; the equations are in :mod:`tmr_core.actuators`).

Per track, the commanded torque ``tau_*_cmd`` (N m) is clipped to ``+-tau_max``; the motor
torque follows it through a first-order lag ``T_m`` whose rate of change is at most
``rate_max``, solved exactly over each step with the command held; the ground takes at most
``mu m g r / 2`` (a track's share of the weight times friction), so the applied torque
``tau_*`` is capped there and the rest slips.  ``sat_*`` is 1 where a limit held the torque
back during the last step (the clip, the rate limit or traction; at the start time, where the
command exceeds ``tau_max``), ``saturated`` is 1 where either track's was.  ``tau_max = rate_max = mu = inf`` and ``T_m = 0`` switch every limit off: then
the applied torques are the commands, bit for bit.

Defaults: ``tau_max`` 50 N m, a motor sized to the traction it can use (``mu m g r / 2`` =
51.5 N m per track for this robot); ``rate_max`` 2000 N m/s (0 to ``tau_max`` in 25 ms);
``T_m`` 5 ms (a current loop of about 30 Hz bandwidth); ``mu`` 0.7 (rubber track on dry
ground); ``m``, ``g``, ``r`` those of the TrackedRobot.
"""
from tmr_core.actuators import (MotorParams, clip, instantaneous, motor_step,
                                traction_limit)
from tmr_core.slave import BlockSlave as Fmi2Slave, inp, out, param

_LIMITS = ("tau_max", "rate_max", "T_m", "mu", "m", "g", "r")


class TrackMotors(Fmi2Slave):
    """Two track motors: torque limit, rate limit, first-order lag and traction limit."""

    KERNEL = "MotorsKernel"  # its step in C where the core is compiled (tmr_core.kernels)

    STATE_NAMES = ("m_l", "m_r")
    MODEL_EXCHANGE = False  # Co-Simulation only: the limits' exact solution is its step
    VARIABLES = (
        param("tau_max", 50.0, "N.m", "Torque limit at the sprocket (inf: none)", "limit"),
        param("rate_max", 2000.0, "N.m/s", "Largest rate of change of the motor torque "
              "(inf: none)", "limit"),
        param("T_m", 0.005, "s", "Time constant of the torque lag (0: none)", "nonnegative"),
        param("mu", 0.7, "", "Track-ground friction coefficient of the traction limit "
              "mu m g r / 2 per track (inf: none)", "limit"),
        param("m", 150.0, "kg", "Robot mass, of the weight on the tracks", "positive"),
        param("g", 9.81, "m/s2", "Gravitational acceleration", "positive"),
        param("r", 0.1, "m", "Sprocket radius", "positive"),
        inp("tau_l_cmd", "N.m", "Commanded left track torque"),
        inp("tau_r_cmd", "N.m", "Commanded right track torque"),
        out("tau_l", "N.m", "Applied left track torque", depends=("tau_l_cmd",),
            init_depends=_LIMITS),
        out("tau_r", "N.m", "Applied right track torque", depends=("tau_r_cmd",),
            init_depends=_LIMITS),
        out("sat_l", "", "1 where a limit held the left torque back during the last step (at "
            "the start: where its command exceeds tau_max), else 0",
            depends=("tau_l_cmd",), init_depends=_LIMITS),
        out("sat_r", "", "1 where a limit held the right torque back during the last step (at "
            "the start: where its command exceeds tau_max), else 0",
            depends=("tau_r_cmd",), init_depends=_LIMITS),
        out("saturated", "", "1 where either track's limit acted, else 0",
            depends=("tau_l_cmd", "tau_r_cmd"), init_depends=_LIMITS),
    )

    def reset_state(self):
        p = self.params = MotorParams(self.tau_max, self.rate_max, self.T_m,
                                      traction_limit(self.mu, self.m, self.g, self.r))
        s_l, s_r = clip(self.tau_l_cmd, p.tau_max), clip(self.tau_r_cmd, p.tau_max)
        # at the start, a limit acts where the command is clipped
        self._limited = (s_l != self.tau_l_cmd, s_r != self.tau_r_cmd)
        # the motor torque is the clipped command from the start, or the motors start at rest
        self.state = (s_l, s_r) if instantaneous(p) else (0.0, 0.0)

    def advance(self, t, h):
        p = self.params
        m_l, lim_l = motor_step(self.state[0], self.tau_l_cmd, h, p)
        m_r, lim_r = motor_step(self.state[1], self.tau_r_cmd, h, p)
        self.state = (m_l, m_r)
        self._limited = (lim_l, lim_r)

    def compute_outputs(self):
        trac = self.params.tau_trac
        m_l, m_r = self.state
        self.tau_l = clip(m_l, trac)
        self.tau_r = clip(m_r, trac)
        self.sat_l = 1.0 if self._limited[0] or self.tau_l != m_l else 0.0
        self.sat_r = 1.0 if self._limited[1] or self.tau_r != m_r else 0.0
        self.saturated = max(self.sat_l, self.sat_r)
