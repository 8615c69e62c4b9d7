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
    root.append(_structure(block))
    return root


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


def _structure(block) -> Element:
    """The ModelStructure: each output's declared dependencies, and at initialization also
    those of its start."""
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
    return structure
