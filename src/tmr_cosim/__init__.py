"""tmr-cosim: co-simulation of a tracked mobile robot with an FTESO-based FXZNN controller.

The block FMUs are built from ``blocks/`` (see :mod:`tmr_cosim.build`); the master
(:mod:`tmr_cosim.master`) steps them on a shared clock, wired by a scenario graph
(:mod:`tmr_cosim.scenario`).
"""
__version__ = "0.1.0"
