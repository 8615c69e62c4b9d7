"""The Python half of tmr-fmi2: finds and instantiates the slave class of an FMU.

This file is compiled into the runtime's core library (``tmr_fmi2_core.c`` embeds it as a
string at build time) and executed once per process and loader version into a private module
(kept in ``sys.modules["_tmr_fmi2"].loaders``, so every FMU of the process with this loader
shares it, whatever copy of the library ran it).  It runs on CPython 3.10 and later.  The C
side calls three functions:

``instantiate(location, guid, instance_name, visible)``
    for one ``fmi2Instantiate``: ``(slave, canGetAndSetFMUstate, canInterpolateInputs,
    maxOutputDerivativeOrder, fixed)``, the slave object, what the model description declares
    (the C side serves those functions only where declared) and, per type (Real, Integer,
    Boolean, String), the ``(value reference, name)`` pairs of the variables that may not be
    set after initialization (fixed parameters, constants), sorted.  ``location`` is the
    ``fmuResourceLocation`` URI.  The GUID passed by the host is checked against the model
    description.
``describe(exc)``
    one line for an exception: its type, its message and where it was raised.
``drain(queue)``
    the slave's queued log messages as ``(status, category, text)`` tuples; empties the queue.

Every FMU runs its own code.  The slave module (named by ``resources/slavemodule.txt``, as
PythonFMU writes it) is imported once per extraction of the FMU, under an import root of its
own, ``_tmr_fmu_<key>`` (``_tmr_fmu_<key>.TrackedRobot``); the packages and modules the
resources carry (``tmr_core``, ``pythonfmu``, ...) are imported under the same root, and the
extraction's modules see an ``__import__`` that maps their absolute imports of those names
there (``from tmr_core.slave import BlockSlave`` is the FMU's own ``tmr_core``), also for
imports made later, inside functions.  Nothing under the host's names is touched, and
``sys.path`` is not changed.  An extraction that has been deleted is forgotten (its modules
removed from ``sys.modules``) at the next load, so a host that extracts an FMU again and again
(fmpy's ``simulate_fmu``) does not accumulate them.

FMU states are the slave's own business (``_get_fmu_state`` / ``_set_fmu_state``).  Nothing
here refers to code in the shared library, so a host may unload the library once its
instances are freed.
"""
import builtins
import hashlib
import importlib
import importlib.machinery
import importlib.util
import inspect
import os
import sys
import threading
import traceback
import types
import xml.etree.ElementTree as ET
from urllib.parse import unquote, urlparse

#: set by the C side before this module's code runs
RUNTIME = "tmr-fmi2"
KINDS = ("Real", "Integer", "Boolean", "String")

#: (resources folder, identity of the extraction) -> (slave class, model description facts,
#: import root)
_classes = {}


def resources_path(location):
    """The local folder of an ``fmuResourceLocation`` (a ``file:`` URI, or a plain path)."""
    if not location:
        raise ValueError("the instantiation was given no resource location; the slave's "
                         "Python code lives in the FMU's resources folder")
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
    ``modelIdentifier``, the co-simulation capabilities (defaults where it is missing) and the
    variables that are fixed after initialization."""
    facts = {"guid": None, "modelIdentifier": None, "canGetAndSetFMUstate": False,
             "canInterpolateInputs": False, "maxOutputDerivativeOrder": 0,
             "fixed": ((), (), (), ())}
    path = os.path.join(os.path.dirname(os.path.normpath(resources)), "modelDescription.xml")
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError):
        return facts
    fmi3 = root.get("fmiVersion", "").startswith("3")
    facts["guid"] = root.get("instantiationToken" if fmi3 else "guid")
    cs = root.find("CoSimulation")
    if cs is not None:
        facts["modelIdentifier"] = cs.get("modelIdentifier")
        state = "canGetAndSetFMUState" if fmi3 else "canGetAndSetFMUstate"
        facts["canGetAndSetFMUstate"] = cs.get(state, "false") == "true"
        # FMI 3.0 has no input derivatives: its inputs inside a step come by intermediate update
        facts["canInterpolateInputs"] = not fmi3 and cs.get("canInterpolateInputs") == "true"
        try:
            facts["maxOutputDerivativeOrder"] = int(cs.get("maxOutputDerivativeOrder", "0"))
        except ValueError:
            pass
    fixed = {kind: {} for kind in KINDS}
    for kind, sv in _variables(root, fmi3):
        variability = sv.get("variability", "continuous")
        causality = sv.get("causality", "local")
        # after initialization only inputs and tunable parameters may be set (both standards)
        if variability == "constant" or (causality == "parameter" and variability == "fixed"):
            try:
                fixed[kind][int(sv.get("valueReference"))] = sv.get("name") or "?"
            except (TypeError, ValueError):
                pass
    facts["fixed"] = tuple(tuple(sorted(fixed[kind].items())) for kind in KINDS)
    return facts


#: FMI 3.0's element of each of the core's four kinds
_FMI3_KINDS = {"Float64": "Real", "Int32": "Integer", "Boolean": "Boolean", "String": "String"}


def _variables(root, fmi3):
    """``(kind, element)`` of every variable: FMI 2.0's ScalarVariable (its attributes) with
    its type's child, FMI 3.0's typed elements."""
    if fmi3:
        for sv in root.iterfind("ModelVariables/*"):
            if sv.tag in _FMI3_KINDS:
                yield _FMI3_KINDS[sv.tag], sv
        return
    for sv in root.iterfind("ModelVariables/ScalarVariable"):
        for kind in KINDS:
            if sv.find(kind) is not None:
                yield kind, sv


def _find_class(module, model_identifier, base):
    """The slave class: the one named like the model identifier, else (PythonFMU's builder's
    rule) the ``base`` subclass defined in the module with the longest MRO."""
    own = [c for c in vars(module).values()
           if isinstance(c, type) and issubclass(c, base) and c is not base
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


def _carried(resources):
    """Top-level module and package names that the resources folder provides."""
    names = set()
    protected = set(sys.builtin_module_names) | set(sys.stdlib_module_names)
    for entry in os.listdir(resources):
        full = os.path.join(resources, entry)
        if entry.endswith(".py"):
            names.add(entry[:-3])
        elif os.path.isfile(os.path.join(full, "__init__.py")):
            names.add(entry)
    return names - protected  # a resources file never shadows the standard library


#: (compiled name, SHA-256 of the source) -> code object; code is immutable, so modules of
#: different extractions with the same source share it (their globals stay their own)
_code = {}

#: import root (``_tmr_fmu_<key>``) -> (resources folder, the names it carries, builtins, the
#: folder name its code is compiled under)
_roots = {}


def _importer(root, carried):
    """``__import__`` for the modules of one extraction: an absolute import of a name the FMU
    carries is the FMU's own module, under its root."""
    real = builtins.__import__

    def __import__(name, globals=None, locals=None, fromlist=(), level=0):
        if level == 0 and name.partition(".")[0] in carried:
            module = real(f"{root}.{name}", globals, locals, fromlist, 0)
            return module if fromlist else sys.modules[f"{root}.{name.partition('.')[0]}"]
        return real(name, globals, locals, fromlist, level)
    return __import__


class _Loader(importlib.machinery.SourceFileLoader):
    """Executes a module of an extraction with that extraction's ``__import__``.

    Its code is compiled under a name that is the same for every extraction of the FMU
    (``TrackedRobot.fmu/resources/tmr_core/slave.py``; ``__file__`` stays the real path):
    CPython keeps about 100 bytes per distinct file name it ever compiled, which a host that
    extracts FMUs again and again would otherwise pay for every module of every extraction.
    No bytecode is written into the extraction; code is compiled once per process and content
    (:data:`_code`)."""

    def __init__(self, fullname, path, namespace, display):
        super().__init__(fullname, path)
        self.namespace = namespace
        self.display = display

    def get_code(self, fullname):
        source = self.get_data(self.path)
        key = (self.display, hashlib.sha256(source).digest())
        code = _code.get(key)
        if code is None:  # compiled once per process and content: FMUs share tmr_core's code
            code = _code[key] = compile(source, self.display, "exec", dont_inherit=True)
        return code

    def exec_module(self, module):
        module.__dict__["__builtins__"] = self.namespace
        super().exec_module(module)


#: SHA-256 of an extension module's file -> the module made from it: the compiled math core
#: of every extraction with the same bytes is one module (an extension module cannot be
#: unloaded; loading each extraction's copy would grow the process with every extraction)
_extensions = {}
#: held while a compiled core module starts with the ``tmr_core.*`` names pointing at its
#: extraction: FMUs instantiated from several threads at once start their cores one by one
_starting = threading.RLock()


class _ExtensionLoader(importlib.machinery.ExtensionFileLoader):
    """The compiled core of an extraction (``tmr_core/plant.cpython-311-...so``; the core's
    modules are stateless and import only each other, so extractions with the same bytes share
    one).  Cython's modules name each other by their compiled names (``tmr_core.mathfn``) when
    they start, and register themselves under those names: while one starts, those names in
    ``sys.modules`` are this extraction's core, and afterwards they are what they were."""

    def __init__(self, fullname, path, package):
        super().__init__(fullname, path)
        self.package = package  # the extraction's name of tmr_core
        with open(path, "rb") as f:
            self.digest = hashlib.sha256(f.read()).hexdigest()

    def create_module(self, spec):
        shared = _extensions.get(self.digest)
        return shared if shared is not None else super().create_module(spec)

    def exec_module(self, module):
        with _starting:
            self._exec(module)

    def _exec(self, module):
        if _extensions.get(self.digest) is module:
            return
        leaf = self.name.rpartition(".")[2]
        # what a module calls at C level starts first: mathfn for every module (mathfn.pxd),
        # and every module for the blocks' kernels (kernels.py cimports them all)
        needs = [] if leaf == "mathfn" else ["mathfn"]
        if leaf == "kernels":  # the package's own list of its compiled modules
            needs += [n for n in getattr(sys.modules[self.package], "COMPILED", ())
                      if n not in ("mathfn", "kernels")]
        for name in needs:
            importlib.import_module(self.package + "." + name)
        saved = {n: sys.modules[n] for n in list(sys.modules)
                 if n == "tmr_core" or n.startswith("tmr_core.")}
        prefix = self.package + "."
        sys.modules["tmr_core"] = sys.modules[self.package]
        # list(sys.modules): a copy made in one C call; other threads import meanwhile
        for name in [n for n in list(sys.modules) if n.startswith(prefix)]:
            sys.modules["tmr_core." + name[len(prefix):]] = sys.modules[name]
        try:
            super().exec_module(module)
        finally:
            for name in [n for n in list(sys.modules)
                         if n == "tmr_core" or n.startswith("tmr_core.")]:
                if name not in saved:
                    del sys.modules[name]
            sys.modules.update(saved)
        _extensions[self.digest] = module


def _pure_python() -> bool:
    return os.environ.get("TMR_PURE_PYTHON", "") == "1"


class _Finder:
    """Finds ``_tmr_fmu_<key>.<name>`` in the resources folder of that extraction: a package,
    an extension module built for this Python (the compiled core; not with
    ``TMR_PURE_PYTHON=1``), or a Python source."""

    @staticmethod
    def find_spec(fullname, path=None, target=None):
        root, _, rest = fullname.partition(".")
        found = _roots.get(root)
        if found is None or not rest:
            return None
        resources, _, namespace, label = found
        parts = rest.split(".")
        base = os.path.join(resources, *parts)
        if len(parts) > 1 and not _pure_python():
            for suffix in importlib.machinery.EXTENSION_SUFFIXES:
                if os.path.isfile(base + suffix):
                    package = fullname.rpartition(".")[0]
                    return importlib.util.spec_from_file_location(
                        fullname, base + suffix,
                        loader=_ExtensionLoader(fullname, base + suffix, package))
        for path, package in ((os.path.join(base, "__init__.py"), True), (base + ".py", False)):
            if os.path.isfile(path):
                folders = parts if package else parts[:-1]
                display = "/".join([label, *folders, os.path.basename(path)])
                return importlib.util.spec_from_file_location(
                    fullname, path, loader=_Loader(fullname, path, namespace, display),
                    submodule_search_locations=[base] if package else None)
        return None


def _execute(resources, module_name, script, key):
    """Imports the slave script as ``_tmr_fmu_<key>.<module>``, with the modules the
    resources carry under the same root; returns the module and the ``pythonfmu.Fmi2Slave``
    its classes derive from (see the module docstring)."""
    if not any(isinstance(f, type) and f is _Finder for f in sys.meta_path):
        sys.meta_path.insert(0, _Finder)
    root = "_tmr_fmu_" + hashlib.sha256(repr(key).encode()).hexdigest()[:16]
    carried = _carried(resources) | {module_name}
    namespace = dict(vars(builtins))
    namespace["__import__"] = _importer(root, carried)
    _roots[root] = (resources, carried, namespace, f"{module_name}.fmu/resources")
    package = types.ModuleType(root, f"the Python code of the FMU extracted to {resources}")
    package.__path__ = []
    sys.modules[root] = package
    try:
        module = importlib.import_module(f"{root}.{module_name}")
        module.__tmr_runtime__ = RUNTIME  # tells the slave code which runtime hosts it
        base = namespace["__import__"]("pythonfmu", fromlist=("Fmi2Slave",)).Fmi2Slave
    except BaseException:
        _drop(root)
        raise
    return root, module, base


def _drop(root):
    """Forgets one extraction: its modules, its import root, and what the standard library
    keeps of them: the loggers its modules made with ``logging.getLogger(__name__)`` (PythonFMU's
    builder module makes one), which logging keeps for ever, and the generic aliases of its
    classes (PythonFMU's ``List[ModelOptions]``) in typing's caches, cleared as CPython's own
    test suite clears them (``typing._cleanups``)."""
    _roots.pop(root, None)
    for name in [n for n in list(sys.modules) if n == root or n.startswith(root + ".")]:
        del sys.modules[name]
    logging = sys.modules.get("logging")
    if logging is not None:
        loggers = logging.Logger.manager.loggerDict
        for name in [n for n in list(loggers) if n == root or n.startswith(root + ".")]:
            loggers.pop(name, None)
    typing = sys.modules.get("typing")
    for clear in getattr(typing, "_cleanups", ()):
        clear()


def _forget_deleted():
    for key, (_, _, root) in list(_classes.items()):
        if not os.path.isdir(key[0]):
            del _classes[key]
            _drop(root)


def _load(resources):
    with open(os.path.join(resources, "slavemodule.txt")) as f:
        module_name = f.readline().strip()
    script = os.path.join(resources, module_name + ".py")
    md = os.path.join(os.path.dirname(os.path.normpath(resources)), "modelDescription.xml")
    identity = []
    for path in (script, md):
        try:
            st = os.stat(path)
            identity.append((st.st_ino, st.st_mtime_ns, st.st_size))
        except OSError:
            identity.append(None)
    key = (os.path.realpath(resources), tuple(identity))
    entry = _classes.get(key)
    if entry is None:
        _forget_deleted()
        facts = _model_description(resources)
        root, module, base = _execute(resources, module_name, script, key)
        entry = _classes[key] = (_find_class(module, facts["modelIdentifier"], base), facts,
                                 root)
    return entry[:2]


def instantiate(location, guid, instance_name, visible):
    resources = resources_path(location)
    cls, facts = _load(resources)
    if facts["guid"] and guid and guid != facts["guid"]:
        raise ValueError(f"the GUID {guid} given at instantiation is not this FMU's "
                         f"({facts['guid']} in its modelDescription.xml): the host read another "
                         "version of the FMU")
    slave = cls(instance_name=instance_name, resources=resources, visible=bool(visible),
                fmi_runtime=RUNTIME)
    return (slave, facts["canGetAndSetFMUstate"], facts["canInterpolateInputs"],
            facts["maxOutputDerivativeOrder"], facts["fixed"])


def describe(exc):
    text = "".join(traceback.format_exception_only(type(exc), exc)).strip()
    frames = traceback.extract_tb(exc.__traceback__)
    if frames:
        last = frames[-1]
        text += f" (at {os.path.basename(last.filename)}:{last.lineno} in {last.name})"
    return text


def _status(value):
    """A log status as an fmi2Status number (0 to 5); anything else is an error (3)."""
    try:
        status = int(value)
    except Exception:
        return 3
    return status if 0 <= status <= 5 else 3


def drain(queue):
    items = []
    for message in queue:
        try:
            items.append((_status(message.status), str(message.category or ""),
                          str(message.msg)))
        except Exception as exc:  # a message that cannot be read must not hide the others
            items.append((3, "logStatusError", f"unreadable log message: {exc}"))
    del queue[:]
    return items
