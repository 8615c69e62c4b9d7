"""Small FMUs the tests build from C (tests/data/TypedChain.c) or from a model description
alone: FMI 2.0 and 3.0 ports of every type, a modelName unlike the identifier, an FMU that ends
the simulation, and FMUs the master must refuse (Model Exchange only, FMI 1.0, no binary for
this machine)."""
from __future__ import annotations

import shutil
import subprocess
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"
RUNTIME = ROOT / "src" / "tmr_cosim" / "runtime"

#: TypedChain's variables: (name, value reference, causality, FMI 2.0 type, FMI 3.0 type,
#: variability, start, dependencies)
CHAIN = [
    ("u", 1, "input", "Real", "Float64", "continuous", "0", None),
    ("y", 2, "output", "Real", "Float64", "continuous", None, ["u"]),
    ("n_in", 3, "input", "Integer", "Int32", "discrete", "0", None),
    ("count", 4, "output", "Integer", "Int32", "discrete", None, ["n_in"]),
    ("b_in", 5, "input", "Boolean", "Boolean", "discrete", "false", None),
    ("flag", 6, "output", "Boolean", "Boolean", "discrete", None, ["n_in", "b_in"]),
    ("s_in", 7, "input", "String", "String", "discrete", "start", None),
    ("label", 8, "output", "String", "String", "discrete", None, ["n_in", "s_in"]),
    ("t_end", 9, "parameter", "Real", "Float64", "fixed", "0", None),
    ("gain", 10, "parameter", "Integer", "Int32", "fixed", "2", None),
    ("big_in", 11, "input", None, "Int64", "discrete", "0", None),
    ("big", 12, "output", None, "Int64", "discrete", None, ["big_in"]),
    ("small", 13, "output", None, "UInt8", "discrete", None, ["n_in"]),
    ("f32", 14, "output", None, "Float32", "continuous", None, ["u"]),
]
MODEL_NAME = "Tests.TypedChain"


def compiler() -> str | None:
    return shutil.which("gcc") or shutil.which("cc")


def _md2(identifier: str, experiment: str) -> str:
    rows, index = [], {}
    for name, vr, causality, t2, _, variability, start, _ in CHAIN:
        if t2 is None:
            continue
        index[name] = len(rows) + 1
        attr = f' start="{start}"' if start is not None else ""
        initial = ' initial="calculated"' if causality == "output" else ""
        rows.append(f'    <ScalarVariable name="{name}" valueReference="{vr}" causality='
                    f'"{causality}" variability="{variability}"{initial}><{t2}{attr}/>'
                    "</ScalarVariable>")
    outs = "".join(f'<Unknown index="{index[n]}" dependencies="'
                   f'{" ".join(str(index[d]) for d in deps)}"/>'
                   for n, _, c, t2, _, _, _, deps in CHAIN if c == "output" and t2)
    return ('<?xml version="1.0" encoding="UTF-8"?>\n<fmiModelDescription fmiVersion="2.0" '
            f'modelName="{MODEL_NAME}" guid="{{4d0a2c3e-0000-4000-8000-{identifier[-1]}0000000'
            '0002}" variableNamingConvention="flat" numberOfEventIndicators="0">\n'
            f'  <CoSimulation modelIdentifier="{identifier}" '
            'canHandleVariableCommunicationStepSize="true"/>\n'
            f"  {experiment}\n  <ModelVariables>\n" + "\n".join(rows) +
            f"\n  </ModelVariables>\n  <ModelStructure><Outputs>{outs}</Outputs>"
            f"<InitialUnknowns>{outs}</InitialUnknowns></ModelStructure>\n"
            "</fmiModelDescription>\n")


def _md3(identifier: str, experiment: str) -> str:
    vr = {name: v for name, v, *_ in CHAIN}
    rows = ['    <Float64 name="time" valueReference="0" causality="independent" '
            'variability="continuous"/>']
    for name, v, causality, _, t3, variability, start, _ in CHAIN:
        if t3 == "String":
            inner = f'><Start value="{start}"/></String>' if start is not None else "/>"
            rows.append(f'    <String name="{name}" valueReference="{v}" causality='
                        f'"{causality}" variability="{variability}"{inner}')
            continue
        attr = f' start="{start}"' if start is not None else ""
        rows.append(f'    <{t3} name="{name}" valueReference="{v}" causality="{causality}" '
                    f'variability="{variability}"{attr}/>')
    outs = "\n".join(f'    <{kind} valueReference="{v}" dependencies="'
                     f'{" ".join(str(vr[d]) for d in deps)}"/>'
                     for kind in ("Output", "InitialUnknown")
                     for n, v, c, _, _, _, _, deps in CHAIN if c == "output")
    return ('<?xml version="1.0" encoding="UTF-8"?>\n<fmiModelDescription fmiVersion="3.0" '
            f'modelName="{MODEL_NAME}" instantiationToken="{{4d0a2c3e-0000-4000-8000-3'
            '00000000003}">\n'
            f'  <CoSimulation modelIdentifier="{identifier}" '
            'canHandleVariableCommunicationStepSize="true"/>\n'
            f"  {experiment}\n  <ModelVariables>\n" + "\n".join(rows) +
            f"\n  </ModelVariables>\n  <ModelStructure>\n{outs}\n  </ModelStructure>\n"
            "</fmiModelDescription>\n")


def typed_chain(dest: Path, fmi_version: int, identifier: str | None = None,
                experiment: str = '<DefaultExperiment startTime="0" stopTime="1" '
                                  'stepSize="0.1"/>') -> Path:
    """tests/data/TypedChain.c as an FMI 2.0 or 3.0 FMU in ``dest``."""
    identifier = identifier or f"TypedChain{fmi_version}"
    dest.mkdir(parents=True, exist_ok=True)
    lib = dest / f"{identifier}.so"
    subprocess.run([compiler(), "-std=gnu11", "-O2", "-fPIC", "-shared", "-fvisibility=hidden",
                    f"-DFMI_VERSION={fmi_version}", f"-I{RUNTIME}", "-o", str(lib),
                    str(DATA / "TypedChain.c"), "-lm"], check=True)
    md = (_md3 if fmi_version == 3 else _md2)(identifier, experiment)
    platform = "x86_64-linux" if fmi_version == 3 else "linux64"
    fmu = dest / f"{identifier}.fmu"
    with zipfile.ZipFile(fmu, "w") as zf:
        zf.writestr("modelDescription.xml", md)
        zf.write(lib, f"binaries/{platform}/{identifier}.so")
    lib.unlink()
    return fmu


def description_only(dest: Path, name: str, text: str, entries=()) -> Path:
    """An FMU of a model description (and ``entries``: (name, bytes)) only."""
    dest.mkdir(parents=True, exist_ok=True)
    fmu = dest / f"{name}.fmu"
    with zipfile.ZipFile(fmu, "w") as zf:
        zf.writestr("modelDescription.xml", text)
        for entry, data in entries:
            zf.writestr(entry, data)
    return fmu


def fmi1(dest: Path) -> Path:
    return description_only(dest, "Old", (
        '<?xml version="1.0" encoding="UTF-8"?>\n<fmiModelDescription fmiVersion="1.0" '
        'modelName="Old" modelIdentifier="Old" guid="{1}" numberOfContinuousStates="0" '
        'numberOfEventIndicators="0">\n  <ModelVariables>\n'
        '    <ScalarVariable name="x" valueReference="0" causality="output"><Real start="1"/>'
        '</ScalarVariable>\n  </ModelVariables>\n  <Implementation><CoSimulation_StandAlone>'
        '<Capabilities/></CoSimulation_StandAlone></Implementation>\n</fmiModelDescription>\n'))


def windows_only(dest: Path) -> Path:
    """An FMU whose only binary is for win64."""
    text = _md2("WinOnly", "").replace(MODEL_NAME, "WinOnly")
    return description_only(dest, "WinOnly", text, [("binaries/win64/WinOnly.dll", b"MZ")])


OBS_IN = ("x", "y", "theta", "tau_l", "tau_r")
OBS_OUT = ("v_hat", "omega_hat", "rho3_hat", "rho4_hat", "iota_v", "iota_omega")


def c_observer(base: Path, defines=()) -> Path:
    """tests/data/CObserver.c compiled into base/CObserver.fmu, with a model description that
    declares its outputs' (empty) dependencies; ``defines``: ``-D`` flags (``SLEEP_AFTER=50``:
    an fmi2DoStep that never returns after 50 steps)."""
    gcc = compiler()
    lib = base / "CObserver.so"
    subprocess.run([gcc, "-std=gnu11", "-O2", "-fPIC", "-shared", "-fvisibility=hidden",
                    *(f"-D{d}" for d in defines), f"-I{RUNTIME}", "-o", str(lib),
                    str(DATA / "CObserver.c"), "-lm"], check=True)
    rows = [f'    <ScalarVariable name="{n}" valueReference="{i}" causality="input">'
            '<Real start="0"/></ScalarVariable>' for i, n in enumerate(OBS_IN)]
    rows += [f'    <ScalarVariable name="{n}" valueReference="{i + 5}" causality="output" '
             'initial="calculated"><Real/></ScalarVariable>' for i, n in enumerate(OBS_OUT)]
    outs = "".join(f'<Unknown index="{i + 6}" dependencies=""/>' for i in range(len(OBS_OUT)))
    md = ('<?xml version="1.0" encoding="UTF-8"?>\n<fmiModelDescription fmiVersion="2.0" '
          'modelName="CObserver" guid="{8c4e810f-3df3-4a00-8276-176fa3c9f000}" '
          'variableNamingConvention="flat" numberOfEventIndicators="0">\n'
          '  <CoSimulation modelIdentifier="CObserver" canHandleVariableCommunicationStepSize='
          '"true"/>\n  <ModelVariables>\n' + "\n".join(rows) + '\n  </ModelVariables>\n'
          f'  <ModelStructure><Outputs>{outs}</Outputs><InitialUnknowns>{outs}'
          '</InitialUnknowns></ModelStructure>\n</fmiModelDescription>\n')
    fmu = base / "CObserver.fmu"
    with zipfile.ZipFile(fmu, "w") as zf:
        zf.writestr("modelDescription.xml", md)
        zf.write(lib, "binaries/linux64/CObserver.so")
    return fmu


def arrays3(dest: Path, scalar_too: bool = False) -> Path:
    """An FMI 3.0 FMU (description only) whose output ``y`` is an array of 3, like the
    Reference-FMUs' StateSpace; ``scalar_too``: with a scalar output ``s`` beside it."""
    scalar = ('    <Float64 name="s" valueReference="3" causality="output" '
              'variability="continuous"/>\n') if scalar_too else ""
    outs = '<Output valueReference="2"/>' + ('<Output valueReference="3"/>' if scalar_too
                                            else "")
    return description_only(dest, "Arrays", (
        '<?xml version="1.0" encoding="UTF-8"?>\n<fmiModelDescription fmiVersion="3.0" '
        'modelName="Arrays" instantiationToken="{1}">\n'
        '  <CoSimulation modelIdentifier="Arrays"/>\n  <ModelVariables>\n'
        '    <Float64 name="time" valueReference="0" causality="independent" '
        'variability="continuous"/>\n'
        '    <UInt64 name="n" valueReference="1" causality="structuralParameter" '
        'variability="fixed" start="3"/>\n'
        '    <Float64 name="y" valueReference="2" causality="output" variability="continuous">'
        '<Dimension valueReference="1"/></Float64>\n' + scalar +
        f'  </ModelVariables>\n  <ModelStructure>{outs}</ModelStructure>\n'
        '</fmiModelDescription>\n'),
        [("binaries/x86_64-linux/Arrays.so", b"not loaded")])


def record_checksums(folder: Path, names) -> None:
    """After files of an extracted FMU of this project were replaced (a runtime built with a
    sanitizer, say): their SHA-256 in its resources/tmr_checksums.txt, as a build would
    record them (the runtime refuses code files that differ from the record)."""
    import hashlib

    record = Path(folder) / "resources" / "tmr_checksums.txt"
    lines = []
    for line in record.read_text().splitlines():
        digest, _, name = line.partition("  ")
        if name in names:
            digest = hashlib.sha256((Path(folder) / name).read_bytes()).hexdigest()
        lines.append(f"{digest}  {name}\n")
    record.write_text("".join(lines))
