"""Disturbance FMU: the paper's external generalized force (Sect. 4), times ``scale``.

``d = scale [2 + cos(t/10) + cos(t/3), 1 + 2 sin(t/5) + cos(t), 1]`` as ``d_x, d_y`` (N) and
``d_theta`` (N m); ``scale = 0`` turns it off.
"""
from tmr_core.slave import out, param
from tmr_core.source_block import SourceSlave as Fmi2Slave
from tmr_core.sources import disturbance


class Disturbance(Fmi2Slave):
    """The paper's disturbance d(t) = scale [2 + cos(t/10) + cos(t/3), 1 + 2 sin(t/5) + cos t, 1]."""

    KERNEL = "DisturbanceKernel"  # its step in C where the core is compiled (tmr_core.kernels)

    VARIABLES = (
        param("scale", 1.0, "", "Factor on the paper's disturbance (0 turns it off)"),
        out("d_x", "N", "External force along the global x axis", init_depends=("scale",)),
        out("d_y", "N", "External force along the global y axis", init_depends=("scale",)),
        out("d_theta", "N.m", "External yaw moment", init_depends=("scale",)),
    )

    def reset_state(self):
        self.signal(self.time)

    def signal(self, t):
        self.d_x, self.d_y, self.d_theta = disturbance(t, self.scale)
