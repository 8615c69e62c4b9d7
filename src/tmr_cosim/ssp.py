"""SSP 1.0 packages: export a scenario (``tmr-cosim export-ssp``) and read one back.

The package holds ``SystemStructure.ssd`` and the FMUs under ``resources/``.  The SSD has one
component per block (``type="application/x-fmu-sharedlibrary"``, which OMSimulator wants), its
inputs and outputs as connectors, the connections, the parameter values inline
(``ssd:ParameterBindings`` with an ``ssv:ParameterSet``), the default experiment, and these
annotations:

- ``com.opensimulationplatform``: ``osp:FixedStepAlgorithm baseStepSize`` (libcosim);
- ``org.openmodelica``: ``oms:FixedStepMaster stepSize`` (OMSimulator);
- ``org.tmr-cosim``: the master's own settings (step, output interval, algorithm, input
  interpolation), so that export then import reproduces a run exactly.

Only the ``ssd:``, ``ssc:`` and ``ssv:`` prefixes are used for the standard's elements (libcosim
accepts no others).  Parameters only: libcosim applies SSP values to parameters and inputs, and
every initial condition of these blocks is a parameter.
"""
from __future__ import annotations

import tempfile
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

from .scenario import Block, Connection, Experiment, Problem, Scenario, ScenarioError

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
    "oms": "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd",
    "tmr": "https://github.com/tmr-cosim/ssp-annotations",
}
for _prefix, _uri in NS.items():
    ET.register_namespace(_prefix, _uri)


def _q(prefix, tag):
    return f"{{{NS[prefix]}}}{tag}"


def _num(x) -> str:
    return repr(float(x))


def build_ssd(checked) -> ET.Element:
    """The ``SystemStructure.ssd`` tree of a checked scenario (FMUs as ``resources/<file>``)."""
    sc = checked.scenario
    exp = sc.experiment
    root = ET.Element(_q("ssd", "SystemStructureDescription"), version="1.0", name=sc.name)
    system = ET.SubElement(root, _q("ssd", "System"), name=sc.name)
    if sc.description:
        system.set("description", sc.description)
    elements = ET.SubElement(system, _q("ssd", "Elements"))
    for b in sc.blocks:
        iface = checked.interfaces[b.name]
        comp = ET.SubElement(elements, _q("ssd", "Component"), name=b.name,
                             type="application/x-fmu-sharedlibrary",
                             source=f"resources/{checked.paths[b.name].name}")
        conns = ET.SubElement(comp, _q("ssd", "Connectors"))
        for causality in ("parameter", "input", "output"):
            for port in iface.names(causality):
                var = iface.variables[port]
                c = ET.SubElement(conns, _q("ssd", "Connector"), name=port, kind=causality)
                t = ET.SubElement(c, _q("ssc", var.type if var.type in
                                        ("Real", "Integer", "Boolean", "String") else "Real"))
                if var.unit and var.type == "Real":
                    t.set("unit", var.unit)
        if b.parameters:
            bindings = ET.SubElement(comp, _q("ssd", "ParameterBindings"))
            binding = ET.SubElement(bindings, _q("ssd", "ParameterBinding"))
            values = ET.SubElement(binding, _q("ssd", "ParameterValues"))
            pset = ET.SubElement(values, _q("ssv", "ParameterSet"), version="1.0",
                                 name=f"{b.name}_parameters")
            params = ET.SubElement(pset, _q("ssv", "Parameters"))
            for pname, value in b.parameters.items():
                p = ET.SubElement(params, _q("ssv", "Parameter"), name=pname)
                vtype = iface.variables[pname].type
                if vtype == "Integer":
                    ET.SubElement(p, _q("ssv", "Integer"), value=str(int(value)))
                elif vtype == "Boolean":
                    ET.SubElement(p, _q("ssv", "Boolean"), value=str(bool(value)).lower())
                else:
                    ET.SubElement(p, _q("ssv", "Real"), value=_num(value))
    connections = ET.SubElement(system, _q("ssd", "Connections"))
    for c in sc.connections:
        ET.SubElement(connections, _q("ssd", "Connection"), startElement=c.src,
                      startConnector=c.src_port, endElement=c.dst, endConnector=c.dst_port)
    annotations = ET.SubElement(system, _q("ssd", "Annotations"))
    oms = ET.SubElement(annotations, _q("ssc", "Annotation"), type="org.openmodelica")
    info = ET.SubElement(ET.SubElement(oms, _q("oms", "Annotations")),
                         _q("oms", "SimulationInformation"))
    ET.SubElement(info, _q("oms", "FixedStepMaster"), description="oms-ma",
                  stepSize=_num(exp.step))

    units = ET.SubElement(root, _q("ssd", "Units"))
    from tmr_core.slave import UNITS

    used = sorted({v.unit for i in checked.interfaces.values() for v in i.variables.values()
                   if v.unit})
    for name in used:
        u = ET.SubElement(units, _q("ssc", "Unit"), name=name)
        ET.SubElement(u, _q("ssc", "BaseUnit"), {k: str(v) for k, v in UNITS.get(name, {}).items()})
    if not used:
        root.remove(units)

    de = ET.SubElement(root, _q("ssd", "DefaultExperiment"), startTime=_num(exp.start),
                       stopTime=_num(exp.stop))
    de_ann = ET.SubElement(de, _q("ssd", "Annotations"))
    osp = ET.SubElement(de_ann, _q("ssc", "Annotation"), type="com.opensimulationplatform")
    algo = ET.SubElement(osp, _q("osp", "Algorithm"))
    ET.SubElement(algo, _q("osp", "FixedStepAlgorithm"), baseStepSize=_num(exp.step))
    tmr = ET.SubElement(de_ann, _q("ssc", "Annotation"), type="org.tmr-cosim")
    ET.SubElement(tmr, _q("tmr", "Experiment"), step=_num(exp.step),
                  outputInterval=_num(exp.output_interval), algorithm=exp.algorithm,
                  inputInterpolation=exp.input_interpolation)
    return root


def export_ssp(checked, out_path) -> Path:
    """Write the SSP package of a checked scenario; return its path."""
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    root = build_ssd(checked)
    ET.indent(root)
    xml = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
    with zipfile.ZipFile(out_path, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("SystemStructure.ssd", xml)
        for name in sorted({p.name for p in checked.paths.values()}):
            path = next(p for p in checked.paths.values() if p.name == name)
            zf.write(path, f"resources/{name}")
    return out_path


def read_ssp(path, extract_to=None) -> Scenario:
    """A scenario from an SSP package (FMUs extracted to ``extract_to`` or a temp folder)."""
    path = Path(path)
    where = Path(extract_to or tempfile.mkdtemp(prefix=f"tmr_ssp_{path.stem}_"))
    try:
        with zipfile.ZipFile(path) as zf:
            zf.extractall(where)
    except (OSError, zipfile.BadZipFile) as exc:
        raise ScenarioError([Problem(str(path), "file", f"not an SSP package: {exc}")]) from None
    ssd = where / "SystemStructure.ssd"
    if not ssd.is_file():
        raise ScenarioError([Problem(str(path), "file", "no SystemStructure.ssd inside")])
    root = ET.parse(ssd).getroot()
    system = root.find("ssd:System", NS)
    blocks = []
    for comp in system.findall("ssd:Elements/ssd:Component", NS):
        params = {}
        for p in comp.findall("ssd:ParameterBindings/ssd:ParameterBinding/ssd:ParameterValues/"
                              "ssv:ParameterSet/ssv:Parameters/ssv:Parameter", NS):
            value = p[0]
            kind = value.tag.split("}")[1]
            text = value.get("value")
            params[p.get("name")] = (int(text) if kind == "Integer" else
                                     text == "true" if kind == "Boolean" else float(text))
        blocks.append(Block(comp.get("name"), str(where / comp.get("source")), params))
    connections = tuple(Connection(c.get("startElement"), c.get("startConnector"),
                                   c.get("endElement"), c.get("endConnector"))
                        for c in system.findall("ssd:Connections/ssd:Connection", NS))
    de = root.find("ssd:DefaultExperiment", NS)
    exp = Experiment()
    if de is not None:
        kw = {"start": float(de.get("startTime", exp.start)),
              "stop": float(de.get("stopTime", exp.stop))}
        ours = de.find("ssd:Annotations/ssc:Annotation/tmr:Experiment", NS)
        osp = de.find("ssd:Annotations/ssc:Annotation/osp:Algorithm/osp:FixedStepAlgorithm", NS)
        if ours is not None:
            kw.update(step=float(ours.get("step")),
                      output_interval=float(ours.get("outputInterval")),
                      algorithm=ours.get("algorithm"),
                      # packages written before input interpolation held every input
                      input_interpolation=ours.get("inputInterpolation", "none"))
        elif osp is not None:
            kw["step"] = float(osp.get("baseStepSize"))
        exp = Experiment(**kw)
    return Scenario(root.get("name") or path.stem, str(path), tuple(blocks), connections, exp,
                    None, system.get("description", ""))
