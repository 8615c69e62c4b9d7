"""The model description a block FMU carries (:meth:`tmr_core.slave.BlockSlave.to_xml`):
PythonFMU's, with units, the real ``ModelStructure``, the parameter checks and the
co-simulation capabilities the block has under tmr-fmi2.  The build (:mod:`tmr_cosim.build`)
then sets the GUID from the content and, where it falls back to PythonFMU's binary, takes back
what that binary cannot do."""
from __future__ import annotations

from xml.etree.ElementTree import Element, SubElement

from .params import CHECKS, RELATIONS
from .variables import OUTPUT, PARAMETER, UNITS


def describe(block, root: Element) -> Element:
    """PythonFMU's model description ``root`` of ``block`` completed (see the module)."""
    cs = root.find("CoSimulation")
    cs.set("canInterpolateInputs", "true" if block.INTERPOLATES else "false")
    cs.set("maxOutputDerivativeOrder", "0")
    cs.set("canGetAndSetFMUstate", "true")
    _units(block, root, cs)
    root.insert(list(root).index(root.find("ModelVariables")), _annotations(block))
    root.remove(root.find("ModelStructure"))
    derivatives = _model_exchange(block, root, cs)
    root.append(_structure(block, derivatives))
    return root


def _model_exchange(block, root: Element, cs: Element) -> list:
    """A block that serves Model Exchange (``MODEL_EXCHANGE``): the ModelExchange element
    before the CoSimulation one (the same library serves both), no event indicators, and a
    variable ``der(<state>)`` per continuous state, after the others (their value references
    after the time's: the one after the last variable, FMI 3.0's independent variable).
    Returns the indices of (state, derivative) pairs, for the ModelStructure."""
    if not block.MODEL_EXCHANGE:
        return []
    me = Element("ModelExchange", modelIdentifier=cs.get("modelIdentifier"),
                 completedIntegratorStepNotNeeded="true", canGetAndSetFMUstate="true",
                 canNotUseMemoryManagementFunctions="true")
    root.insert(list(root).index(cs), me)
    root.set("numberOfEventIndicators", "0")
    variables = root.find("ModelVariables")
    svs = list(variables)
    index = {sv.get("name"): i + 1 for i, sv in enumerate(svs)}
    units = {var.name: var.unit for var in block.VARIABLES}
    first = len(svs) + 1  # the value reference after the time's
    pairs = []
    for i, name in enumerate(block.STATE_NAMES):
        if name not in index:
            raise ValueError(f"{type(block).__name__}: state {name!r} is not one of its "
                             "variables: Model Exchange needs each state as a variable")
        state_sv = svs[index[name] - 1]
        state_sv.set("variability", "continuous")
        sv = SubElement(variables, "ScalarVariable", name=f"der({name})",
                        valueReference=str(first + i), causality="local",
                        variability="continuous", initial="calculated",
                        description=f"Time derivative of {name}")
        real = SubElement(sv, "Real", derivative=str(index[name]))
        unit = _derivative_unit(units.get(name))
        if unit:
            real.set("unit", unit)
            _add_unit(root, unit)
        pairs.append((index[name], len(svs) + 1 + i))
    return pairs


def _derivative_unit(unit: str | None) -> str | None:
    """The unit of the time derivative of a quantity in ``unit`` (one of UNITS), or None."""
    if not unit:
        return None
    per_s = {"m": "m/s", "rad": "rad/s", "m/s": "m/s2", "rad/s": "rad/s2", "N": "N/s",
             "N.m": "N.m/s"}
    name = per_s.get(unit)
    return name if name in UNITS else None


def _add_unit(root: Element, name: str) -> None:
    units = root.find("UnitDefinitions")
    if units is None:
        units = Element("UnitDefinitions")
        after = root.find("CoSimulation")
        root.insert(list(root).index(after) + 1, units)
    if units.find(f"Unit[@name='{name}']") is None:
        SubElement(SubElement(units, "Unit", name=name), "BaseUnit",
                   {k: str(v) for k, v in UNITS[name].items()})


def _units(block, root: Element, cs: Element) -> None:
    """Each variable's unit, and the UnitDefinitions of those used, after ``cs``."""
    by_name = {var.name: var for var in block.VARIABLES}
    used_units = []
    for sv in root.find("ModelVariables"):
        var = by_name[sv.get("name")]
        if var.causality == OUTPUT:
            sv.set("initial", "calculated")
        if var.unit:
            sv.find(var.type).set("unit", var.unit)
            if var.unit not in used_units:
                used_units.append(var.unit)
    if used_units:
        units = Element("UnitDefinitions")
        for name in used_units:
            SubElement(SubElement(units, "Unit", name=name), "BaseUnit",
                       {k: str(v) for k, v in UNITS[name].items()})
        root.insert(list(root).index(cs) + 1, units)


def _annotations(block) -> Element:
    """The parameter checks, for hosts that check before instantiating (tmr-cosim's master),
    and the inputs the FMI 3.0 FMU asks for by intermediate update (a Tool of its own: FMI 2.0
    allows one element in a Tool)."""
    vendor = Element("VendorAnnotations")
    checks = SubElement(SubElement(vendor, "Tool", name="tmr-cosim"), "Checks")
    for var in block.VARIABLES:
        if var.causality == PARAMETER:
            SubElement(checks, "Parameter", name=var.name, check=var.check,
                       allowed=CHECKS[var.check][1])
    for name in block.RELATIONS:
        SubElement(checks, "Relation", name=name, parameters=" ".join(RELATIONS[name][0]))
    if block.ASKED_INPUTS:
        SubElement(SubElement(vendor, "Tool", name="tmr-cosim-fmi3"), "IntermediateUpdate",
                   inputs=" ".join(block.ASKED_INPUTS))
    return vendor


def _structure(block, derivatives=()) -> Element:
    """The ModelStructure: each output's declared dependencies, and at initialization also
    those of its start; under Model Exchange the state derivatives (depending on every
    input and state: not declared), which are initial unknowns too."""
    index = {var.name: i + 1 for i, var in enumerate(block.VARIABLES)}
    structure = Element("ModelStructure")
    outputs = [var for var in block.VARIABLES if var.causality == OUTPUT]
    if outputs:
        out_node = SubElement(structure, "Outputs")
        init_node = SubElement(structure, "InitialUnknowns")
        for var in outputs:
            deps = " ".join(str(index[n]) for n in var.depends)
            SubElement(out_node, "Unknown", index=str(index[var.name]), dependencies=deps)
            init = sorted({index[n] for n in var.depends + var.init_depends})
            SubElement(init_node, "Unknown", index=str(index[var.name]),
                       dependencies=" ".join(map(str, init)))
    if derivatives:
        der_node = Element("Derivatives")
        for _state, der in derivatives:
            SubElement(der_node, "Unknown", index=str(der))
        structure.insert(1 if outputs else 0, der_node)
        init_node = structure.find("InitialUnknowns")
        if init_node is None:
            init_node = SubElement(structure, "InitialUnknowns")
        for _state, der in derivatives:
            SubElement(init_node, "Unknown", index=str(der))
    return structure
