"""A block's FMI 3.0 FMU, made from its FMI 2.0 one (docs/other-tools.md, "FMI 3.0"): Co-Simulation,
and Model Exchange where the FMI 2.0 FMU has it (one FMU, both interfaces).

The block script is the same; so are the resources (the slave's Python, the math core) and the
runtime's core library.  What changes:

- ``modelDescription.xml`` is written for FMI 3.0 (:func:`model_description`): the
  ModelExchange element where FMI 2.0's has one, with the ``der(<state>)`` variables (their
  ``derivative`` the state's value reference) and the ContinuousStateDerivative list (the
  state vector's order); every
  ScalarVariable as its typed element (Real -> Float64, Integer -> Int32, Boolean, String),
  with its unit, display unit, start and limits; ``instantiationToken`` is the FMI 2.0 GUID;
  the ModelStructure names value references where FMI 2.0 names indices, with the same
  dependencies; a block that asks for its inputs at its RK4 stages (``ASKED_INPUTS``, in the
  FMI 2.0 description's annotation ``IntermediateUpdate``) declares
  ``providesIntermediateUpdate`` and those inputs ``intermediateUpdate``; a block that
  interpolates under FMI 2.0 must ask for every Real input (else :class:`ExportError`), and
  its FMI 3.0 description names them (the annotation ``tmr-cosim-interpolation``);
- ``binaries/x86_64-linux/`` holds tmr-fmi3's shim as ``<modelIdentifier>.so`` (the FMI 3.0
  functions over the same core, ``tmr_fmi3_shim.c``) beside the core and the Python record;
- ``resources/tmr_runtime.txt`` names tmr-fmi3.

The FMU's other entries are copied unchanged (tmr_cosim.build writes the checksums again).
"""
from __future__ import annotations

import xml.etree.ElementTree as ET

#: FMI 2.0's type element -> FMI 3.0's variable element
TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String"}
#: the attributes a variable keeps (both standards spell them alike)
_VARIABLE = ("name", "valueReference", "description", "causality", "variability", "initial")
#: the attributes of a type's element that FMI 3.0 puts on the variable
_TYPE_ATTRS = ("declaredType", "quantity", "unit", "displayUnit", "relativeQuantity", "min",
               "max", "nominal", "unbounded", "start")
PLATFORM2, PLATFORM3 = "binaries/linux64/", "binaries/x86_64-linux/"
#: the Annotation naming the inputs a block follows on lines over a step (FMI 2.0's
#: canInterpolateInputs), which the master checks it answers by intermediate update
INTERPOLATION = "tmr-cosim-interpolation"


#: the capabilities both interfaces declare: FMI 2.0's attribute -> FMI 3.0's
_COMMON = (("needsExecutionTool", "needsExecutionTool"),
           ("canBeInstantiatedOnlyOncePerProcess", "canBeInstantiatedOnlyOncePerProcess"),
           ("canGetAndSetFMUstate", "canGetAndSetFMUState"),
           ("canSerializeFMUstate", "canSerializeFMUState"))


def _interface(tag: str, el2: ET.Element, renamed) -> ET.Element:
    """FMI 3.0's ``tag`` element with FMI 2.0's ``el2``'s model identifier and the attributes
    ``renamed`` (pairs of names) it has."""
    el = ET.Element(tag)
    el.set("modelIdentifier", el2.get("modelIdentifier", ""))
    for name2, name3 in renamed:
        if el2.get(name2) is not None:
            el.set(name3, el2.get(name2))
    return el


def _cosimulation(cs2: ET.Element, intermediate: bool) -> ET.Element:
    cs = _interface("CoSimulation", cs2, _COMMON + (
        ("canHandleVariableCommunicationStepSize", "canHandleVariableCommunicationStepSize"),
        ("maxOutputDerivativeOrder", "maxOutputDerivativeOrder")))
    cs.set("hasEventMode", "false")
    cs.set("providesIntermediateUpdate", "true" if intermediate else "false")
    cs.set("canReturnEarlyAfterIntermediateUpdate", "false")
    return cs


def _model_exchange(me2: ET.Element) -> ET.Element:
    """FMI 3.0's ModelExchange element from FMI 2.0's (the same capabilities; FMI 2.0's
    ``completedIntegratorStepNotNeeded`` is FMI 3.0's ``needsCompletedIntegratorStep``
    negated)."""
    me = _interface("ModelExchange", me2, _COMMON)
    needed = me2.get("completedIntegratorStepNotNeeded") != "true"
    me.set("needsCompletedIntegratorStep", "true" if needed else "false")
    return me


def _variable(sv: ET.Element, intermediate: set) -> ET.Element:
    (kind,) = [c for c in sv if c.tag in TYPES]
    var = ET.Element(TYPES[kind.tag])
    for attr in _VARIABLE:
        if sv.get(attr) is not None:
            var.set(attr, sv.get(attr))
    for attr in _TYPE_ATTRS:
        value = kind.get(attr)
        if value is None or (attr == "start" and kind.tag == "String"):
            continue
        var.set(attr, value)
    if kind.tag == "Real" and kind.get("derivative"):
        var.set("derivative", kind.get("derivative"))  # an index in FMI 2.0: fixed below
    if sv.get("name") in intermediate and kind.tag == "Real" and \
            sv.get("causality") == "input":
        var.set("intermediateUpdate", "true")
    if kind.tag == "String" and kind.get("start") is not None:
        ET.SubElement(var, "Start", value=kind.get("start"))
    return var


def _type_definitions(types2: ET.Element) -> ET.Element:
    out = ET.Element("TypeDefinitions")
    for simple in types2.iterfind("SimpleType"):
        (kind,) = [c for c in simple if c.tag in TYPES]
        t = ET.SubElement(out, TYPES[kind.tag] + "Type", name=simple.get("name", ""))
        if simple.get("description"):
            t.set("description", simple.get("description"))
        for attr, value in kind.attrib.items():
            t.set(attr, value)
        for item in kind.iterfind("Item"):  # an Enumeration has none here: Integer items only
            ET.SubElement(t, "Item", dict(item.attrib))
    return out


def _structure(ms2: ET.Element | None, vr_of: dict, dropped=frozenset()) -> ET.Element:
    """FMI 2.0's Outputs, Derivatives and InitialUnknowns (by index) as FMI 3.0's Output,
    ContinuousStateDerivative and InitialUnknown elements (by value reference, in that
    order: the derivatives' order is the state vector's), without the variables ``dropped``
    (indices)."""
    ms = ET.Element("ModelStructure")
    for section, tag in (("Outputs", "Output"), ("Derivatives", "ContinuousStateDerivative"),
                         ("InitialUnknowns", "InitialUnknown")):
        for unknown in ms2.iterfind(f"{section}/Unknown") if ms2 is not None else ():
            if unknown.get("index") in dropped:
                continue
            el = ET.SubElement(ms, tag, valueReference=vr_of[unknown.get("index")])
            deps = unknown.get("dependencies")
            if deps is not None:
                el.set("dependencies", " ".join(vr_of[i] for i in deps.split()))
                kinds = unknown.get("dependenciesKind")
                if kinds is not None:
                    el.set("dependenciesKind", kinds)
    return ms


class ExportError(ValueError):
    """A block whose FMI 3.0 FMU would not do what its FMI 2.0 one does."""


def _interpolated_inputs(root2: ET.Element, intermediate: set) -> list:
    """The Real inputs a block follows on lines over a step (FMI 2.0's
    ``canInterpolateInputs``), each of which its FMI 3.0 FMU must ask for by intermediate
    update: else it would hold them, silently, where its FMI 2.0 FMU interpolates
    (:class:`ExportError` naming them)."""
    cs2 = root2.find("CoSimulation")
    if cs2 is None or cs2.get("canInterpolateInputs") != "true":
        return []
    inputs = [sv.get("name") for sv in root2.iterfind("ModelVariables/ScalarVariable")
              if sv.get("causality") == "input" and sv.find("Real") is not None]
    missing = [n for n in inputs if n not in intermediate]
    if missing:
        raise ExportError(
            f"{root2.get('modelName')}: interpolates its inputs under FMI 2.0 "
            "(canInterpolateInputs) but would hold " + ", ".join(missing) + " under FMI 3.0: "
            "its slave's ASKED_INPUTS must name every Real input it interpolates")
    return inputs


def _annotations(root: ET.Element, root2: ET.Element, follows: list) -> None:
    """FMI 3.0's Annotations, last: one Annotation per tool of FMI 2.0's VendorAnnotations,
    the same content, and the inputs the block follows on lines (which the master checks it
    can give, tmr_cosim.fmu.interface)."""
    tools = list(root2.iterfind("VendorAnnotations/Tool"))
    if not tools and not follows:
        return
    annotations = ET.SubElement(root, "Annotations")
    for tool in tools:
        note = ET.SubElement(annotations, "Annotation", type=tool.get("name", ""))
        note.extend(list(tool))
    if follows:
        note = ET.SubElement(annotations, "Annotation", type=INTERPOLATION)
        ET.SubElement(note, "Interpolates", inputs=" ".join(follows))


def _model_variables(variables: ET.Element, root2: ET.Element, every: list, vr_of: dict,
                     intermediate: set, model_exchange: bool) -> set:
    """FMI 2.0's ScalarVariables ``every`` as FMI 3.0's typed variables into ``variables``,
    and the time; the indices left out (the state derivatives, where the FMU has no Model
    Exchange interface)."""
    derivatives = {str(i) for i, sv in enumerate(every, 1)
                   if sv.find("Real") is not None and sv.find("Real").get("derivative")}
    # the state derivatives serve Model Exchange: not in the description of an FMU without it
    dropped = derivatives if not model_exchange else set()
    svs = [sv for i, sv in enumerate(every, 1) if str(i) not in dropped]
    for sv in svs:
        var = _variable(sv, intermediate)
        if var.get("derivative"):
            var.set("derivative", vr_of[var.get("derivative")])
        variables.append(var)
    # FMI 3.0 wants its independent variable: the value reference after the last one but the
    # derivatives', which tmr_core's BlockSlave answers with its time
    time_vr = 1 + max((int(sv.get("valueReference")) for i, sv in enumerate(every, 1)
                       if str(i) not in derivatives), default=-1)
    if str(time_vr) in {sv.get("valueReference") for sv in svs}:
        raise ExportError(f"{root2.get('modelName')}: value reference {time_vr}, the time's, "
                          "is a variable's")
    ET.SubElement(variables, "Float64", name="time", valueReference=str(time_vr),
                  causality="independent", variability="continuous",
                  description="Simulation time", unit="s")
    return dropped


def model_description(xml2: bytes, runtime2: str, runtime3: str) -> bytes:
    """The FMI 3.0 model description of the block whose FMI 2.0 one is ``xml2``;
    ``runtime2``/``runtime3`` (tmr-fmi2's and tmr-fmi3's names) rename the runtime in
    generationTool."""
    root2 = ET.fromstring(xml2)
    root = ET.Element("fmiModelDescription", fmiVersion="3.0")
    for attr in ("modelName", "description", "author", "version", "copyright", "license",
                 "generationTool", "generationDateAndTime", "variableNamingConvention"):
        if root2.get(attr) is not None:
            root.set(attr, root2.get(attr))
    root.set("instantiationToken", root2.get("guid", ""))
    if root.get("generationTool"):
        root.set("generationTool", root.get("generationTool").replace(runtime2, runtime3))
    cs2, me2 = root2.find("CoSimulation"), root2.find("ModelExchange")
    asked = root2.find("VendorAnnotations/Tool[@name='tmr-cosim-fmi3']/IntermediateUpdate")
    intermediate = set(asked.get("inputs", "").split()) if asked is not None else set()
    follows = _interpolated_inputs(root2, intermediate)
    if me2 is not None:
        root.append(_model_exchange(me2))
    if cs2 is not None:
        root.append(_cosimulation(cs2, bool(intermediate)))
    units = root2.find("UnitDefinitions")
    if units is None:
        units = ET.Element("UnitDefinitions")
    if units.find("Unit[@name='s']") is None:  # the time's unit
        ET.SubElement(ET.SubElement(units, "Unit", name="s"), "BaseUnit", s="1")
    root.append(units)
    if root2.find("TypeDefinitions") is not None:
        root.append(_type_definitions(root2.find("TypeDefinitions")))
    if root2.find("LogCategories") is not None:
        cats = root2.find("LogCategories")
        for cat in cats:
            if cat.get("description"):
                cat.set("description", cat.get("description").replace("fmi2", "fmi3"))
        root.append(cats)
    if root2.find("DefaultExperiment") is not None:
        root.append(root2.find("DefaultExperiment"))
    every = list(root2.iterfind("ModelVariables/ScalarVariable"))
    vr_of = {str(i): sv.get("valueReference") for i, sv in enumerate(every, 1)}
    dropped = _model_variables(ET.SubElement(root, "ModelVariables"), root2, every, vr_of,
                               intermediate, me2 is not None)
    root.append(_structure(root2.find("ModelStructure"), vr_of, dropped))
    _annotations(root, root2, follows)
    ET.indent(root, "  ")
    return b"<?xml version='1.0' encoding='UTF-8'?>\n" + ET.tostring(root, encoding="utf-8")


def entries(entries2: dict, shim3: bytes, runtime2: str, runtime3: str) -> dict:
    """``{name: bytes}`` of the FMI 3.0 FMU of the FMI 2.0 FMU whose entries are ``entries2``
    (see the module's text); the instantiationToken is derived from the new model
    description's content, as the FMI 2.0 GUID is from its."""
    import hashlib
    import uuid

    xml2 = entries2["modelDescription.xml"]
    root2 = ET.fromstring(xml2)
    identifier = (root2.find("CoSimulation") if root2.find("CoSimulation") is not None
                  else root2.find("ModelExchange")).get("modelIdentifier")
    out = {}
    for name, data in entries2.items():
        if name == "modelDescription.xml":
            root = ET.fromstring(model_description(data, runtime2, runtime3))
            root.set("instantiationToken", "")
            digest = hashlib.sha256(ET.tostring(root, encoding="utf-8")).digest()
            root.set("instantiationToken", "{%s}" % uuid.UUID(bytes=digest[:16], version=5))
            data = ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"
        elif name.startswith(PLATFORM2):
            leaf = name[len(PLATFORM2):]
            name = PLATFORM3 + leaf
            if leaf == f"{identifier}.so":
                data = shim3
        elif name == "resources/tmr_runtime.txt":
            data = data.replace(runtime2.encode(), runtime3.encode())
        out[name] = data
    return out
