"""tmr-cosim: co-simulation of a tracked mobile robot with an FTESO-based FXZNN controller.

The Python API (see docs/api.md)::

    import tmr_cosim
    run = tmr_cosim.simulate("paper", stop_time=5, swap={"observer": "LESO"})
    run.data["robot.v"], run.metrics

:func:`simulate`, :func:`compare`, :func:`run_sweep`, :func:`load_scenario`,
:func:`validate`, :func:`build_fmus` (in :mod:`tmr_cosim.api`, imported on first use; the
submodules ``tmr_cosim.build`` and ``tmr_cosim.sweep`` keep their names).  The block FMUs are built from
the block sources (:mod:`tmr_cosim.build`); the master (:mod:`tmr_cosim.master`) steps them on
a shared clock, wired by a scenario graph (:mod:`tmr_cosim.scenario`).
"""
from pathlib import Path as _Path

__version__ = "0.1.0"

# Run from a checkout's src/ without installing (build_fmus.py, the benchmarks): the checkout's
# blocks/, scenarios/ and sweeps/ are this package's data, as an install maps them.
_checkout = _Path(__file__).resolve().parents[2]
if not (_Path(__file__).parent / "blocks").exists() and \
        (_checkout / "blocks" / "__init__.py").is_file():
    __path__.append(str(_checkout))  # noqa: F821 (a package's own __path__)



def _compiled_core() -> None:
    """The master's own math core (its reference models, the study, the sweeps' workers)
    compiled, where the per-user cache has a verified compiled core of the current sources for
    this Python (tmr_cosim.core_build; a build makes it); else, or with ``TMR_PURE_PYTHON=1``,
    the Python source."""
    import os
    import sys

    if os.environ.get("TMR_PURE_PYTHON") == "1" or "tmr_core.mathfn" in sys.modules:
        return
    try:
        from .core_build import for_this_python

        folder = for_this_python()
    except Exception:  # no Cython, no cache: the source
        return
    if folder is not None:
        import tmr_core

        tmr_core.__path__.insert(0, str(folder))


_compiled_core()

_API = ("simulate", "compare", "run_sweep", "load_scenario", "validate", "build_fmus", "scenarios",
        "Result", "Comparison")
#: the exceptions the API raises, by the module that defines them (all one-line messages)
_ERRORS = {"ScenarioError": "scenario", "Problem": "scenario", "RunError": "master",
           "Interrupted": "master", "FMUCallError": "fmu", "UnsupportedFMU": "fmu",
           "BuildError": "build", "DamagedFMU": "build", "OutputError": "outdir",
           "SweepInterrupted": "sweep", "NonFiniteError": "plan", "TableError": "table",
           "NewBlockError": "newblock", "ClusterError": "sweep"}
__all__ = list(_API) + list(_ERRORS)


def __getattr__(name):
    if name in _API:
        from . import api

        return getattr(api, name)
    if name in _ERRORS:
        import importlib

        return getattr(importlib.import_module(f".{_ERRORS[name]}", __name__), name)
    raise AttributeError(f"module 'tmr_cosim' has no attribute {name!r}")
