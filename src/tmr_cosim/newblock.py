"""``tmr-cosim new-block NAME --like BLOCK``: a new block's slave script, on this project's adapter.

The script gets the ports, units, descriptions, parameter defaults and checks, and the
declared output dependencies of the block (or FMU) it copies, and a model body to replace: as
written it keeps no state and holds every output at 0, which builds, runs and swaps in at
once.  It is written to the checkout's ``blocks/`` when the command runs inside a checkout, else to
``./blocks`` (which every command run from that folder then knows:
:func:`tmr_cosim.locations.block_dirs`), and never over an existing file or block.  See docs/own-block.md.
"""
from __future__ import annotations

import builtins
import keyword
from pathlib import Path

from . import locations


class NewBlockError(ValueError):
    """The block cannot be made (one line saying why)."""


def default_dir() -> Path:
    """``blocks/`` of the checkout when working inside it, else ``./blocks``."""
    root = locations.checkout()
    if root is not None and Path.cwd().resolve().is_relative_to(root.resolve()):
        return root / "blocks"
    return Path("blocks")


def _interface(like: str, fmu_dir=None):
    """The interface of ``like``: a block name (built if needed) or a path to an .fmu."""
    from .build import ensure_built
    from .fmu import FMUInterface

    if like in locations.block_names():
        ensure_built([like], dest=fmu_dir, quiet=True)
        path = Path(fmu_dir or locations.fmu_dir()) / f"{like}.fmu"
    else:
        path = Path(like)
        if not path.is_file():
            raise NewBlockError(f"--like {like}: not a block ({', '.join(locations.block_names())})"
                                " and no such .fmu file")
    try:
        return FMUInterface.read(path)
    except Exception as exc:  # fmpy raises many kinds on what is not an FMU
        raise NewBlockError(f"--like {like}: {path} is not an FMI 2.0 FMU ({exc})") from None


def _text(s) -> str:
    return repr(str(s))


def _call(fn: str, args: list) -> str:
    """``fn(args...),`` in the VARIABLES tuple, wrapped to 99 columns."""
    one = f"        {fn}({', '.join(args)}),"
    if len(one) <= 99:
        return one
    head = f"        {fn}({', '.join(args[:2])},"
    tail = f"            {', '.join(args[2:])}),"
    if len(tail) <= 99:
        return head + "\n" + tail
    return "\n".join([head] + [f"            {a}," for a in args[2:-1]] +
                     [f"            {args[-1]}),"])


#: the slave script new-block writes (str.format: name, description, like, model, note,
#: lines, sets)
TEMPLATE = '''"""{name} FMU: {description}.

Made by ``tmr-cosim new-block {name} --like {like}``: the ports, units, parameter defaults and
checks and the declared output dependencies of {model}, on this project's adapter
(``tmr_core.slave.BlockSlave``: see docs/own-block.md).  Replace the model below: as written it
keeps no state and holds every output at 0.  An output listed with ``depends=(...)`` feeds
through from those inputs within a step; ``depends=()`` means it is computed from the state
only (what lets a Gauss-Seidel master step this block before the ones it feeds).{note}
"""
from tmr_core.mathfn import ramped, rk4, substeps  # noqa: F401 (for the model you write)
from tmr_core.slave import BlockSlave as Fmi2Slave, inp, out, param


class {name}(Fmi2Slave):
    """{description}."""

    VARIABLES = (
{lines}
    )
    #: names of the state components (for messages when one becomes non-finite)
    STATE_NAMES = ()
    #: True once advance() follows input ramps (self.slopes(...)): canInterpolateInputs
    INTERPOLATES = False

    def reset_state(self):
        """The initial state, from the parameters and the first inputs (self.<name>)."""
        self.state = ()

    def advance(self, t, h):
        """Integrate the state over [t, t + h]; the inputs are self.<name>, held over the
        step.  For example: self.state = rk4(f, t, self.state, h, substeps(h, self.max_step))
        with f(t, state) -> the state's derivative."""

    def compute_outputs(self):
        """Every output from the state and the current inputs."""
{sets}
'''


def source(name: str, iface, like: str) -> str:
    """The slave script of block ``name`` with the interface ``iface`` (see the module
    docstring)."""
    lines, foreign = _variable_lines(iface)
    outputs = [iface.variables[n] for n in iface.names("output")]
    sets = "\n".join(f"        self.{v.name} = 0.0" for v in outputs) or "        pass"
    note = ("\n\nUnits this project's adapter does not know were left out: "
            + ", ".join(foreign) + ".") if foreign else ""
    # ``info`` prints "NAME: description": the name is not repeated here
    description = f"a new block with the ports of {iface.model_name} (replace this line)"
    return TEMPLATE.format(name=name, description=description, like=like,
                           model=iface.model_name, note=note, lines="\n".join(lines), sets=sets)


def _variable_lines(iface):
    """The ``VARIABLES`` entries (``param``, ``inp``, ``out``) of the interface's ports, and
    the ports whose units the adapter does not know (left without one)."""
    from tmr_core.params import CHECKS
    from tmr_core.variables import unit_exponents

    lines, foreign = [], []

    def unit(var):
        try:
            if var.unit:
                unit_exponents(var.unit)  # one the adapter can write (docs/own-block.md)
        except ValueError:
            foreign.append(f"{var.name} [{var.unit}]")
            return ""
        return var.unit or ""

    for v in (iface.variables[n] for n in iface.names("parameter")):
        check = iface.checks.get(v.name, "finite")
        check = check if check in CHECKS else "finite"
        typ = ', type="Integer"' if v.type == "Integer" else ""
        start = v.start if isinstance(v.start, (int, float)) and not isinstance(v.start, bool) \
            else 0.0
        lines.append(_call("param", [repr(v.name), repr(start), repr(unit(v)),
                                     _text(v.description or v.name), repr(check) + typ]))
    for v in (iface.variables[n] for n in iface.names("input")):
        lines.append(_call("inp", [repr(v.name), repr(unit(v)), _text(v.description or v.name)]))
    for v in (iface.variables[n] for n in iface.names("output")):
        deps = tuple(v.depends) if v.declared else tuple(iface.names("input"))
        lines.append(_call("out", [repr(v.name), repr(unit(v)), _text(v.description or v.name),
                                   f"depends={deps!r}"]))
    return lines, foreign


def new_block(name: str, like: str, folder=None, fmu_dir=None) -> Path:
    """Write the script of a new block ``name`` copying ``like``'s interface into ``folder``
    (default: :func:`default_dir`); return its path.  Refuses names that are taken."""
    if keyword.iskeyword(name) or name in dir(builtins):
        raise NewBlockError(f"{name!r} is a name of Python's own (a keyword or a built-in); "
                            "choose another block name (e.g. MyObserver)")
    if len(name) > 100:
        raise NewBlockError(f"a block name of {len(name)} characters: at most 100 (it names "
                            "the FMU file, its library and the folders it is unpacked to)")
    if not name.isidentifier() or not name[0].isupper():
        raise NewBlockError(f"{name!r}: a block name is a Python class name starting with a "
                            "capital letter (e.g. MyObserver)")
    if name in locations.block_names():
        raise NewBlockError(f"{name}: there is a block of that name already "
                            f"({locations.block_sources().get(name)}); choose another name")
    folder = Path(folder) if folder else default_dir()
    target = folder / f"{name}.py"
    if target.exists() or target.is_symlink():
        raise NewBlockError(f"{target} exists: nothing was written")
    text = source(name, _interface(like, fmu_dir), like)
    folder.mkdir(parents=True, exist_ok=True)
    from .outdir import write_bytes

    try:  # whole or not at all (a full disk leaves no empty file to block the name)
        write_bytes(target, text.encode(), replace=False)
    except FileExistsError:  # a file appeared meanwhile: never over it
        raise NewBlockError(f"{target} exists: nothing was written") from None
    return target
