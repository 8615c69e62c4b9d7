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

import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

from .scenario import (SETTINGS, Block, Connection, Experiment, Problem, Scenario, ScenarioError,
                       name_problem)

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


#: the settings that SSP's DefaultExperiment itself carries, by its attribute names
_IN_DEFAULT_EXPERIMENT = {"start": "startTime", "stop": "stopTime"}


def _num(x) -> str:
    return repr(float(x))


def _ssc_type(var) -> str:
    """The SSP connector and parameter type of a variable: Real for FMI 2.0 Real and FMI 3.0
    Float32/Float64, Integer for every integer type (and an Enumeration, whose declared type
    SSP would need too), Boolean, String."""
    kind = var.vtype.kind if var.vtype is not None else "float"
    return {"float": "Real", "int": "Integer", "bool": "Boolean", "str": "String"}[kind]


def _component(elements, b, iface, source, set_name):
    """A block as an ``ssd:Component``: its connectors, parameter bindings and declaration.
    Every component's ``ssv:ParameterSet`` has the one name ``set_name`` (the scenario's): a
    host that applies one named set (Ecos, libcosim's ``parameter_set_name``) then applies all
    the scenario's values (one name per component gave an Ecos user one block's, never two);
    OMSimulator applies the bindings whatever their name."""
    comp = ET.SubElement(elements, _q("ssd", "Component"), name=b.name,
                         type="application/x-fmu-sharedlibrary", source=source)
    conns = ET.SubElement(comp, _q("ssd", "Connectors"))
    for causality in ("parameter", "input", "output"):
        for port in iface.names(causality):
            var = iface.variables[port]
            c = ET.SubElement(conns, _q("ssd", "Connector"), name=port, kind=causality)
            t = ET.SubElement(c, _q("ssc", _ssc_type(var)))
            if var.unit and _ssc_type(var) == "Real":
                t.set("unit", var.unit)
    if b.parameters:
        binding = ET.SubElement(ET.SubElement(comp, _q("ssd", "ParameterBindings")),
                                _q("ssd", "ParameterBinding"))
        values = ET.SubElement(binding, _q("ssd", "ParameterValues"))
        pset = ET.SubElement(values, _q("ssv", "ParameterSet"), version="1.0", name=set_name)
        params = ET.SubElement(pset, _q("ssv", "Parameters"))
        for pname, value in b.parameters.items():
            p = ET.SubElement(params, _q("ssv", "Parameter"), name=pname)
            kind = _ssc_type(iface.variables[pname])
            text = {"Integer": lambda: str(int(value)),
                    "Boolean": lambda: str(bool(value)).lower(),
                    "String": lambda: str(value)}.get(kind, lambda: _num(value))()
            ET.SubElement(p, _q("ssv", kind), value=text)
    if b.no_feedthrough:  # the scenario's declaration for an FMU that declares none
        ann = ET.SubElement(ET.SubElement(comp, _q("ssd", "Annotations")),
                            _q("ssc", "Annotation"), type="org.tmr-cosim")
        ET.SubElement(ann, _q("tmr", "Block"), noFeedthrough=" ".join(b.no_feedthrough))


def build_ssd(checked) -> ET.Element:
    """The ``SystemStructure.ssd`` tree of a checked scenario (FMUs as ``resources/<file>``)."""
    sc = checked.scenario
    exp = sc.experiment
    sources = resource_names(checked)
    root = ET.Element(_q("ssd", "SystemStructureDescription"), version="1.0", name=sc.name)
    system = ET.SubElement(root, _q("ssd", "System"), name=sc.name)
    if sc.description:
        system.set("description", sc.description)
    elements = ET.SubElement(system, _q("ssd", "Elements"))
    for b in sc.blocks:
        _component(elements, b, checked.interfaces[b.name], sources[b.name], sc.name)
    # the schema wants at least one Connection in a Connections element (OMSimulator too)
    connections = ET.SubElement(system, _q("ssd", "Connections")) if sc.connections else None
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
    ET.SubElement(tmr, _q("tmr", "Experiment"), {
        f.metadata["ssp"]: _num(getattr(exp, f.name)) if not f.metadata["choices"]
        else getattr(exp, f.name) for f in SETTINGS if f.name not in _IN_DEFAULT_EXPERIMENT})
    return root


def resource_names(checked) -> dict:
    """``{block: "resources/<file>"}``: each FMU once; two different FMUs that share a file name
    (two blocks' ``src.fmu``) go under their blocks' names, ``resources/<block>/<file>``."""
    by_name = {}
    for b in checked.scenario.blocks:
        by_name.setdefault(checked.paths[b.name].name, set()).add(
            Path(checked.paths[b.name]).resolve())
    out = {}
    for b in checked.scenario.blocks:
        path = checked.paths[b.name]
        clash = len(by_name[path.name]) > 1
        out[b.name] = f"resources/{b.name}/{path.name}" if clash else f"resources/{path.name}"
    return out


def export_ssp(checked, out_path, force: bool = False) -> Path:
    """Write the SSP package of a checked scenario; return its path.  An existing file is
    replaced only with ``force``; the name must end in ``.ssp``."""
    from .outdir import OutputError, write_bytes

    out_path = Path(out_path)
    if out_path.suffix.lower() != ".ssp":
        raise OutputError(f"{out_path}: an SSP package's name ends in .ssp")
    tables = [b.name for b in checked.scenario.blocks if b.table]
    if tables:
        raise OutputError(f"block {tables[0]} is a table ({checked.scenario.block(tables[0]).table}"
                          "): an SSP package holds FMUs only; export the scenario without it")
    if (out_path.exists() or out_path.is_symlink()) and not force:
        raise OutputError(f"{out_path} exists; choose another name, or add --force to "
                          "replace it")
    out_path.parent.mkdir(parents=True, exist_ok=True)
    root = build_ssd(checked)
    ET.indent(root)
    xml = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
    import io

    buf = io.BytesIO()
    sources = resource_names(checked)
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("SystemStructure.ssd", xml)
        written = set()
        for block, arcname in sorted(sources.items(), key=lambda kv: kv[1]):
            if arcname not in written:
                zf.write(checked.paths[block], arcname)
                written.add(arcname)
    try:  # atomic, never through a link at that name; without force never over a file
        write_bytes(out_path, buf.getvalue(), replace=force)  # that appeared meanwhile
    except FileExistsError:
        raise OutputError(f"{out_path} exists (written meanwhile by another process); "
                          "choose another name, or add --force to replace it") from None
    return out_path


#: limits on a package before anything is extracted (a zip bomb stops here)
MAX_ENTRIES = 10_000
MAX_SSD_BYTES = 16 << 20
MAX_FMU_BYTES = 512 << 20
MAX_TOTAL_BYTES = 2 << 30


def _fmu_cache() -> Path:
    from .runtime import cache_dir

    return cache_dir() / "ssp-fmus"


def _read_limited(zf, info, limit, what, problem):
    """The bytes of one entry, refusing more than ``limit`` whatever the header claims."""
    if info.file_size > limit:
        raise problem(f"{what} ({info.filename}) is {info.file_size} bytes unpacked, more "
                      f"than the {limit} allowed")
    out, size = [], 0
    with zf.open(info) as f:
        while chunk := f.read(1 << 20):
            size += len(chunk)
            if size > limit:
                raise problem(f"{what} ({info.filename}) unpacks to more than {limit} bytes")
            out.append(chunk)
    return b"".join(out)


def _inside(source: str) -> str | None:
    """The package entry a component's ``source`` names, if it stays inside the package."""
    if not source or "\\" in source or ":" in source.split("/")[0] or source.startswith("/"):
        return None
    parts = [p for p in source.split("/") if p not in ("", ".")]
    if not parts or ".." in parts:
        return None
    return "/".join(parts)


def read_ssp(path) -> Scenario:
    """A scenario from an SSP package.

    Only ``SystemStructure.ssd`` and the FMUs its components name are read, each within the
    limits above; a component's ``source`` must be a relative path inside the package.  The
    FMUs go to a cache keyed by their content (``~/.cache/tmr-cosim/ssp-fmus/<sha256>.fmu``),
    so nothing is left behind per run and a package read twice costs one copy.  Every problem
    is a :class:`ScenarioError` naming the package and the element.
    """
    path = Path(path)
    reader = _SspReader(str(path))
    try:
        zf = zipfile.ZipFile(path)
    except FileNotFoundError:
        raise reader.problem("no such file", "file") from None
    except (OSError, zipfile.BadZipFile) as exc:
        raise reader.problem(f"not an SSP package (a zip file): {exc}", "file") from None
    with zf:
        root, system = reader.open(zf)
        blocks = [b for i, comp in enumerate(system.findall("ssd:Elements/ssd:Component", NS))
                  if (b := reader.component(zf, i, comp)) is not None]
    connections = reader.connections(system)
    exp = reader.experiment(root.find("ssd:DefaultExperiment", NS))
    name = root.get("name") or path.stem
    bad_name = name_problem(name)
    if bad_name:
        reader.problems.append(Problem(reader.file, "SystemStructureDescription name", bad_name))
    if reader.problems:
        raise ScenarioError(reader.problems)
    return Scenario(name, reader.file, tuple(blocks), tuple(connections), exp, None,
                    system.get("description", ""))


class _SspReader:
    """One package's reading: the problems found, its entries, the FMU cache."""

    def __init__(self, file: str):
        self.file = file
        self.problems: list = []
        self.cache = _fmu_cache()

    def problem(self, message, where="package"):
        return ScenarioError([Problem(self.file, where, message)])

    def open(self, zf):
        """``(root, system)`` of the package's SystemStructure.ssd, within the limits."""
        infos = zf.infolist()
        if len(infos) > MAX_ENTRIES:
            raise self.problem(f"{len(infos)} entries, more than the {MAX_ENTRIES} allowed")
        if sum(i.file_size for i in infos) > MAX_TOTAL_BYTES:
            raise self.problem(f"unpacks to more than {MAX_TOTAL_BYTES} bytes")
        self.entries = {i.filename: i for i in infos}
        if "SystemStructure.ssd" not in self.entries:
            raise self.problem("no SystemStructure.ssd inside")
        ssd = "SystemStructure.ssd"
        try:
            xml = _read_limited(zf, self.entries[ssd], MAX_SSD_BYTES, ssd, self.problem)
        except (zipfile.BadZipFile, OSError, EOFError) as exc:
            raise self.problem(f"SystemStructure.ssd cannot be read: {exc}") from None
        if b"<!DOCTYPE" in xml or b"<!ENTITY" in xml:
            raise self.problem("document type declarations and entities are not allowed in "
                               "an SSD", ssd)
        try:
            root = ET.fromstring(xml)
        except ET.ParseError as exc:
            raise self.problem(f"not well-formed XML: {exc}", ssd) from None
        if root.tag != _q("ssd", "SystemStructureDescription"):
            raise self.problem(f"the root element is {root.tag}, not "
                               "ssd:SystemStructureDescription", ssd)
        system = root.find("ssd:System", NS)
        if system is None:
            raise self.problem("no <ssd:System> element", ssd)
        return root, system

    def component(self, zf, i, comp) -> Block | None:
        """One component as a block, its FMU in the cache; None (the problem kept)."""
        from .outdir import OutputError, cached_blob

        name = comp.get("name")
        where = f"Component {name!r}" if name else f"Component #{i + 1}"
        source = comp.get("source")
        entry = _inside(source or "")
        if not name or not name.isidentifier():
            return self._note(where, "a component needs a name that is an identifier (got "
                                     f"{name!r})")
        if entry is None:
            return self._note(where, f"source {source!r} is not a relative path inside the "
                                     "package")
        if entry not in self.entries:
            return self._note(where, f"source {source!r} is not in the package")
        params = self.parameters(comp, where)
        try:
            data = _read_limited(zf, self.entries[entry], MAX_FMU_BYTES, "the FMU",
                                 self.problem)
        except (zipfile.BadZipFile, OSError, EOFError) as exc:
            return self._note(where, f"{entry} cannot be read: {exc}")
        try:
            target = cached_blob(self.cache, data)  # checked against its hash, or rewritten
        except (OSError, OutputError) as exc:
            raise self.problem(f"cannot store {entry} in the FMU cache {self.cache}: "
                               f"{getattr(exc, 'strerror', None) or exc}") from None
        ours = comp.find("ssd:Annotations/ssc:Annotation/tmr:Block", NS)
        nof = tuple((ours.get("noFeedthrough") or "").split()) if ours is not None else ()
        return Block(name, str(target), params, nof)

    def _note(self, where, message):
        self.problems.append(Problem(self.file, where, message))
        return None

    def parameters(self, comp, where) -> dict:
        params = {}
        for p in comp.findall("ssd:ParameterBindings/ssd:ParameterBinding/ssd:ParameterValues/"
                              "ssv:ParameterSet/ssv:Parameters/ssv:Parameter", NS):
            pname = p.get("name")
            pwhere = f"{where} parameter {pname!r}"
            if not pname or len(p) == 0:
                self._note(pwhere, "a parameter needs a name and a value element")
                continue
            kind, text = p[0].tag.split("}")[-1], p[0].get("value")
            try:
                params[pname] = _parameter_value(kind, text)
            except (TypeError, ValueError):
                self._note(pwhere, f"{kind} value {text!r} cannot be read")
        return params

    def connections(self, system) -> list:
        connections = []
        for i, c in enumerate(system.findall("ssd:Connections/ssd:Connection", NS)):
            ends = [c.get(k) for k in ("startElement", "startConnector", "endElement",
                                       "endConnector")]
            if not all(ends):
                self._note(f"Connection #{i + 1}", "a connection needs startElement, "
                           "startConnector, endElement and endConnector")
                continue
            connections.append(Connection(*ends))
        return connections

    def experiment(self, de) -> Experiment:
        if de is None:
            return Experiment()
        kw = {}
        try:
            for key, attribute in _IN_DEFAULT_EXPERIMENT.items():
                if de.get(attribute) is not None:
                    kw[key] = float(de.get(attribute))
            ours = de.find("ssd:Annotations/ssc:Annotation/tmr:Experiment", NS)
            osp = de.find("ssd:Annotations/ssc:Annotation/osp:Algorithm/osp:FixedStepAlgorithm",
                          NS)
            if ours is not None:
                # packages written before input interpolation held every input
                kw["input_interpolation"] = "none"
                for f in SETTINGS:
                    text = ours.get(f.metadata["ssp"])
                    if f.name not in _IN_DEFAULT_EXPERIMENT and text is not None:
                        kw[f.name] = text if f.metadata["choices"] else float(text)
            elif osp is not None and osp.get("baseStepSize") is not None:
                kw["step"] = float(osp.get("baseStepSize"))
        except (TypeError, ValueError) as exc:
            self._note("DefaultExperiment", f"cannot be read: {exc}")
        try:
            return Experiment.from_values(kw, self.file, "DefaultExperiment")
        except ScenarioError as exc:
            self.problems.extend(exc.problems)
            return Experiment()


def _parameter_value(kind: str, text):
    """An ``ssv:`` parameter's value; ``ValueError`` where it cannot be read."""
    if kind == "Integer":
        return int(text)
    if kind == "Boolean":
        if text not in ("true", "false"):
            raise ValueError(text)
        return text == "true"
    if kind == "Real":
        return float(text)
    if kind == "String" and text is not None:
        return text
    raise ValueError(f"type {kind}")
