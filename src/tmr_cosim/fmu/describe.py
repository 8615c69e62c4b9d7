"""One FMU described for a reader (``tmr-cosim info``): what it is, the runtime inside, its
default experiment, and its parameters, inputs and outputs with units, types, defaults, the
values a parameter takes and what an output depends on."""
from __future__ import annotations

from pathlib import Path

from .interface import FMUInterface, UnsupportedFMU


def read_any(path) -> FMUInterface:
    """The interface of the file at ``path``; what is not an FMU is one ``ValueError``."""
    from ..build import DamagedFMU

    try:
        return FMUInterface.read(path)
    except (DamagedFMU, UnsupportedFMU):
        raise
    except Exception as exc:  # fmpy raises many kinds on what is not an FMU
        raise ValueError(f"{path}: not an FMI 2.0 FMU, nor 3.0 ({type(exc).__name__}: {exc})") \
            from None


def describe(iface: FMUInterface, path: Path) -> list[str]:
    """The lines ``tmr-cosim info`` prints."""
    lines = [f"{iface.model_name}: {iface.description}", f"file: {path}",
             f"FMI {iface.fmi_version} Co-Simulation, model identifier "
             f"{iface.model_identifier}",
             f"runtime: {iface.runtime or 'not built by tmr-cosim'}; inputs "
             + ("interpolated when a master sets their derivatives (canInterpolateInputs)"
                if iface.can_interpolate_inputs else "held over a step")
             + ("; FMU states can be saved and restored" if iface.can_get_and_set_fmu_state
                else "")]
    if iface.has_tmr_runtime:
        from ..build import python_record_of
        from ..runtime import PYTHONS

        built = python_record_of(path).get("version")
        lines.append(f"runs on: {PYTHONS}, in any FMI host" + (
            f"; built with Python {built}" if built else ""))
    de = iface.default_experiment
    if de is not None:
        lines.append(f"default experiment: {de.startTime or 0} .. {de.stopTime or '(no stop)'} "
                     "s, " + (f"step {de.stepSize} s" if de.stepSize else "no step given"))
    width = max([12] + [len(n) + 1 for n in iface.variables])
    for causality in ("parameter", "input", "output"):
        names = iface.names(causality)
        if names:
            lines.append(f"\n{causality}s:" + ("  (name, unit, type, default; what it is, "
                                                "and the values it takes)"
                                                if causality == "parameter" else ""))
            lines += [_variable(iface, iface.variables[n], width) for n in names]
    return lines


def _variable(iface, v, width) -> str:
    from tmr_core.params import CHECKS

    unit = f"[{v.unit}]" if v.unit else ""
    if v.causality == "parameter":
        allowed = CHECKS.get(iface.checks.get(v.name, ""), (None, ""))[1]
        default = f"{v.start:g}" if isinstance(v.start, float) else str(v.start)
        if v.usable_problem():
            default = "(not settable)"
        return (f"  {v.name:<{width}}{unit:<9}{v.type:<8}{default:<9}{v.description}"
                + (f"; allowed: {allowed}" if allowed else ""))
    extra = ""
    if v.causality == "output":
        extra = (f"  (depends on {', '.join(v.depends)})" if v.depends
                 else "  (state: no direct feedthrough)")
    return f"  {v.name:<{width}}{unit:<9}{v.type:<8}{v.description}{extra}"
