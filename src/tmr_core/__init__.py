"""Math core of the tracked-mobile-robot FTESO/FXZNN loop.

Every equation of the paper's closed loop lives here, as plain functions on
floats (``math``, no numpy), so that the same code serves the PythonFMU slaves
under ``blocks/``, the monolithic reference model and the tests.  The
equations, parameter values and corrections to the paper's misprints follow
``docs/model.md`` (every fix of the paper, and why, is there).

Modules
-------
mathfn      ``sig``, RK4 sub-stepping helpers
plant       the tracked robot (TrackedRobot)
observers   FTESO, LESO and FESO injections and the observer dynamics
reference   the figure-eight reference (FigureEight)
controllers the kinematic controller and the FXZNN torque law
sources     disturbance and noise signals
params      parameter specifications, defaults, units and range checks
slave       the thin PythonFMU adapter base class (imports pythonfmu)
"""

__all__ = ["mathfn", "plant", "observers", "reference", "controllers", "sources", "params"]
