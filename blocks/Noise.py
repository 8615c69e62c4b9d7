"""Noise FMU: the paper's additive noise and the kinds of its Table 2.

``kind`` (Integer): 0 none, 1 the paper's ``[0.5 cos(2 pi t) + 0.5, 0.5 exp(-t) + 0.5]``,
2 constant 0.5, 3 periodic ``0.5 cos(pi t)``, 4 vanishing ``0.5 exp(-t)`` (2-4 on both
channels).  Outputs ``n_v`` (m/s2) and ``n_omega`` (rad/s2), added to the ZNN design formula.
"""
from tmr_core.slave import out, param
from tmr_core.source_block import SourceSlave as Fmi2Slave
from tmr_core.sources import noise


class Noise(Fmi2Slave):
    """Additive noise n(t) of the FXZNN design formula: none, the paper's, or a Table 2 kind."""

    KERNEL = "NoiseKernel"  # its step in C where the core is compiled (tmr_core.kernels)

    RELATIONS = ("noise_kind",)
    VARIABLES = (
        param("kind", 1, "", "Noise kind: 0 none, 1 paper (0.5 cos(2 pi t) + 0.5, "
              "0.5 exp(-t) + 0.5), 2 constant 0.5, 3 periodic 0.5 cos(pi t), "
              "4 vanishing 0.5 exp(-t)", type="Integer"),
        out("n_v", "m/s2", "Noise on the linear channel", init_depends=("kind",)),
        out("n_omega", "rad/s2", "Noise on the angular channel", init_depends=("kind",)),
    )

    def reset_state(self):
        self.signal(self.time)

    def signal(self, t):
        self.n_v, self.n_omega = noise(t, self.kind)
