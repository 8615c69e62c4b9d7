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
hosmo       HOSMO, the fourth observer (Levant's differentiator as injections)
reference   the figure-eight reference (FigureEight)
controllers the kinematic controller and the FXZNN torque law
sources     disturbance and noise signals
params      parameter specifications, defaults, units and range checks
slave       the thin PythonFMU adapter base class (imports pythonfmu)

The modules of :data:`COMPILED` also run compiled: Cython compiles these same files
(``tmr_cosim.core_build``; their annotations are Cython's pure-Python mode) into extension
modules that give the same bits; :func:`core` says which runs, and ``TMR_PURE_PYTHON=1`` forces
the Python source.
"""

__all__ = ["mathfn", "plant", "observers", "hosmo", "reference", "controllers", "sources",
           "params", "core", "COMPILED"]

import os as _os
import sys as _sys

#: the modules that may run compiled (tmr_cosim.core_build compiles them from these files)
COMPILED = ("mathfn", "plant", "observers", "hosmo", "controllers", "reference", "sources",
            "actuators", "kernels")


def core() -> str:
    """Which core runs here: ``"compiled (Cython, cp311)"`` or ``"pure Python"``."""
    import importlib

    mathfn = importlib.import_module(__name__ + ".mathfn")
    if str(getattr(mathfn, "__file__", "")).endswith((".so", ".pyd")):
        return f"compiled (Cython, cp{_sys.version_info[0]}{_sys.version_info[1]})"
    return "pure Python"


def pure_python_forced() -> bool:
    """``TMR_PURE_PYTHON=1``: the pure-Python core, whatever compiled modules are there."""
    return _os.environ.get("TMR_PURE_PYTHON", "") == "1"


class _PureFinder:
    """With ``TMR_PURE_PYTHON=1``: this package's compiled modules are found as their Python
    source (the import system would take an extension module beside a ``.py`` first)."""

    @staticmethod
    def find_spec(name, path=None, target=None):
        import importlib.util

        package, _, leaf = name.rpartition(".")
        if package != __name__ or leaf not in COMPILED:
            return None
        for folder in __path__:  # noqa: F821 (a package's own __path__)
            source = _os.path.join(folder, leaf + ".py")
            if _os.path.isfile(source):
                return importlib.util.spec_from_file_location(name, source)
        return None


# tmr-fmi2 imports an FMU's core under a name of its own and chooses itself; elsewhere (the
# master, an FMU under PythonFMU's stock binary) the choice is made here
if __name__ == "tmr_core" and pure_python_forced():
    _sys.meta_path.insert(0, _PureFinder)
