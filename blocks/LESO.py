"""LESO FMU: Linear extended state observer (ref. [41], the paper's gains).

Equations and ports: ``tmr_core.observers`` and ``tmr_core.observer_block``.  Estimates
``v, omega, rho3, rho4`` from the measured pose and the applied torques; the state is
integrated in ``do_step`` with fixed-step RK4, inputs held over the communication step or
ramped by the derivatives a master sets (canInterpolateInputs).
"""
from tmr_core.observer_block import ObserverSlave as Fmi2Slave, observer_variables


class LESO(Fmi2Slave):
    """Linear extended state observer (ref. [41], the paper's gains)."""

    KIND = "LESO"
    VARIABLES = observer_variables("LESO")
