"""The Python half of tmr-fmi2: finds and instantiates the slave class of an FMU.

This file is compiled into the runtime's shared library (``tmr_fmi2.c`` embeds it as a string
at build time) and executed once per loaded library into a private module, so an FMU needs
nothing beyond its own ``resources/``.  The C side calls four functions:

``instantiate(location, guid, instance_name, visible)``
    for one ``fmi2Instantiate``: ``(slave, canGetAndSetFMUstate, canInterpolateInputs,
    maxOutputDerivativeOrder)``, the slave object and what the model description declares
    (the C side serves those functions only where declared); ``location`` is the
    ``fmuResourceLocation`` URI.  The slave module (named by ``resources/slavemodule.txt``, as PythonFMU writes it) is
    executed once per extraction of the FMU and its class kept, so further instances cost one
    constructor call.  The GUID passed by the host is checked against the model description.
``describe(exc)``
    one line for an exception: its type, its message and where it was raised.
``drain(queue)``
    the slave's queued log messages as ``(status, category, text)`` tuples; empties the queue.
FMU states are the slave's own business (``_get_fmu_state`` / ``_set_fmu_state``).

Nothing here refers to code in the shared library, so a host may unload the library once its
instances are freed.
"""
import importlib.util
import inspect
import os
import sys
import traceback
import xml.etree.ElementTree as ET
from urllib.parse import unquote, urlparse

#: set by the C side before this module's code runs
RUNTIME = "tmr-fmi2"

_classes = {}  # (resources folder, script identity) -> (slave class, model description facts)


def resources_path(location):
    """The local folder of an ``fmuResourceLocation`` (a ``file:`` URI, or a plain path)."""
    if not location:
        raise ValueError("fmi2Instantiate was given no fmuResourceLocation; the slave's Python "
                         "code lives in the FMU's resources folder")
    if location.startswith("file:"):
        parsed = urlparse(location)
        if parsed.netloc not in ("", "localhost"):
            raise ValueError(f"fmuResourceLocation {location!r} is not on this machine")
        path = unquote(parsed.path)
    else:
        path = location
    if not os.path.isdir(path):
        raise FileNotFoundError(f"the resources folder {path!r} (fmuResourceLocation "
                                f"{location!r}) does not exist")
    return path


def _model_description(resources):
    """What the model description beside ``resources`` declares: ``guid``,
    ``modelIdentifier`` and the co-simulation capabilities (defaults where it is missing)."""
    facts = {"guid": None, "modelIdentifier": None, "canGetAndSetFMUstate": False,
             "canInterpolateInputs": False, "maxOutputDerivativeOrder": 0}
    path = os.path.join(os.path.dirname(os.path.normpath(resources)), "modelDescription.xml")
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError):
        return facts
    facts["guid"] = root.get("guid")
    cs = root.find("CoSimulation")
    if cs is not None:
        facts["modelIdentifier"] = cs.get("modelIdentifier")
        for flag in ("canGetAndSetFMUstate", "canInterpolateInputs"):
            facts[flag] = cs.get(flag, "false") == "true"
        try:
            facts["maxOutputDerivativeOrder"] = int(cs.get("maxOutputDerivativeOrder", "0"))
        except ValueError:
            pass
    return facts


def _find_class(module, model_identifier):
    """The slave class: the one named like the model identifier, else (PythonFMU's builder's
    rule) the ``Fmi2Slave`` subclass defined in the module with the longest MRO."""
    from pythonfmu import Fmi2Slave

    own = [c for c in vars(module).values()
           if isinstance(c, type) and issubclass(c, Fmi2Slave) and c is not Fmi2Slave
           and c.__module__ == module.__name__ and not inspect.isabstract(c)]
    for cls in own:
        if cls.__name__ == model_identifier:
            return cls
    if not own:
        raise TypeError(f"{module.__file__} defines no subclass of pythonfmu.Fmi2Slave")
    longest = max(len(c.__mro__) for c in own)
    best = [c for c in own if len(c.__mro__) == longest]
    if len(best) > 1:
        raise TypeError(f"{module.__file__} defines several slave classes: "
                        + ", ".join(c.__name__ for c in best))
    return best[0]


def _load(resources):
    with open(os.path.join(resources, "slavemodule.txt")) as f:
        module_name = f.readline().strip()
    script = os.path.join(resources, module_name + ".py")
    st = os.stat(script)
    key = (os.path.realpath(resources), st.st_ino, st.st_mtime_ns, st.st_size)
    entry = _classes.get(key)
    if entry is None:
        facts = _model_description(resources)
        if resources not in sys.path:  # for the packages the FMU carries (pythonfmu, tmr_core)
            sys.path.insert(0, resources)
        spec = importlib.util.spec_from_file_location(module_name, script)
        module = importlib.util.module_from_spec(spec)
        module.__tmr_runtime__ = RUNTIME  # tells the slave code which runtime hosts it
        sys.modules[module_name] = module
        spec.loader.exec_module(module)
        entry = _classes[key] = (_find_class(module, facts["modelIdentifier"]), facts)
    return entry


def instantiate(location, guid, instance_name, visible):
    resources = resources_path(location)
    cls, facts = _load(resources)
    if facts["guid"] and guid and guid != facts["guid"]:
        raise ValueError(f"the GUID {guid} given to fmi2Instantiate is not this FMU's "
                         f"({facts['guid']} in its modelDescription.xml): the host read another "
                         "version of the FMU")
    slave = cls(instance_name=instance_name, resources=resources, visible=bool(visible),
                fmi_runtime=RUNTIME)
    return (slave, facts["canGetAndSetFMUstate"], facts["canInterpolateInputs"],
            facts["maxOutputDerivativeOrder"])


def describe(exc):
    text = "".join(traceback.format_exception_only(type(exc), exc)).strip()
    frames = traceback.extract_tb(exc.__traceback__)
    if frames:
        last = frames[-1]
        text += f" (at {os.path.basename(last.filename)}:{last.lineno} in {last.name})"
    return text


def drain(queue):
    items = []
    for message in queue:
        try:
            items.append((int(message.status), str(message.category or ""), str(message.msg)))
        except Exception as exc:  # a message that cannot be read must not hide the others
            items.append((3, "logStatusError", f"unreadable log message {message!r}: {exc}"))
    del queue[:]
    return items
