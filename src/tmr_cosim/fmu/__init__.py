"""FMUs as the master sees them: what it reads before a run (:mod:`.interface`), an instance
while it runs (:mod:`.instance`, FMI 2.0 and 3.0), the variable types (:mod:`.types`), and the
cache that extracts each FMU once (:class:`FMUCache`)."""
from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from .instance import (_FFI, STATUS, FMU3Instance, FMUCallError, FMUInstance, RealBuffers,
                       address, double_array, int_array, stock_binary_loaded)
from .interface import FMUInterface, UnsupportedFMU, Variable
from .types import TYPES, VarType, var_type

__all__ = ["STATUS", "TYPES", "FMU3Instance", "FMUCache", "FMUCallError", "FMUInstance",
           "FMUInterface", "RealBuffers", "UnsupportedFMU", "VarType", "Variable", "address",
           "double_array", "int_array", "stock_binary_loaded", "var_type", "_FFI"]


class FMUCache:
    """Extracts each FMU once and reads its interface once per master run."""

    def __init__(self):
        self._dirs: dict[Path, str] = {}
        self._interfaces: dict[Path, FMUInterface] = {}
        self._resolved: dict = {}  # a path as given -> resolved (a sweep asks 10^5 times)
        #: stepping orders by structure (:func:`tmr_cosim.scenario.checks._order`)
        self.orders: dict = {}
        self._folders: dict = {}  # a scenario file -> the folder its relative paths start from

    def folder_of(self, file) -> Path:
        """The folder a scenario file's relative paths start from (the current folder for one
        made in code), once per file for this cache."""
        folder = self._folders.get(file)
        if folder is None:
            from ..scenario.checks import _folder_of

            folder = self._folders[file] = _folder_of(file)
        return folder

    def interface(self, path, kind: str | None = None) -> FMUInterface:
        """The FMU's interface (a ``.csv`` file: a table block's, see :mod:`tmr_cosim.table`);
        a table's is read afresh each time, since the checks narrow its column types.
        ``kind``: "cs" or "me" (None: Co-Simulation where the FMU has it)."""
        resolved = self._resolved.get(path)
        if resolved is None:
            resolved = self._resolved[path] = Path(path).resolve()
        path = resolved
        if path.suffix.lower() == ".csv":
            from ..table import read_table

            return read_table(path)
        key = (path, kind or None)
        if key not in self._interfaces:
            from .interface import read

            self._interfaces[key] = read(path, kind or None)
        return self._interfaces[key]

    def unzip_dir(self, path) -> str:
        from fmpy import extract

        path = Path(path).resolve()
        if path not in self._dirs:
            where = None
            try:
                where = tempfile.mkdtemp(prefix=f"tmr_{path.stem}_")
                self._dirs[path] = extract(str(path), where)
            except OSError as exc:  # a full or read-only temporary folder: named, and tidied
                if where is not None:
                    shutil.rmtree(where, ignore_errors=True)
                folder = os.path.dirname(where) if where else tempfile.gettempdir()
                raise OSError(exc.errno, f"{exc.strerror} (unpacking {path.name} into the "
                              "temporary folder; TMPDIR chooses another)", folder) from None
        return self._dirs[path]

    def instantiate(self, name: str, path, echo_log=False, interface=None, asked=(),
                    callback=None, solver=None) -> FMUInstance:
        """An instance of the FMU at ``path`` (``interface``: the one the checks settled, a
        table block's with its column types; ``asked``, ``callback``: an FMI 3.0 instance's
        inputs answered by intermediate update, see :class:`FMU3Instance`; ``solver``: a
        Model Exchange block's :class:`~.model_exchange.SolverSettings`)."""
        iface = interface or self.interface(path)
        if iface.fmi_version == "table":
            from ..table import TableInstance

            return TableInstance(name, iface)
        if iface.kind == "me":
            from .model_exchange import MEInstance
            from .model_exchange3 import GroupMember3, ME3Instance
            from .ode_group import GroupMember, ODEGroup

            if isinstance(solver, ODEGroup):
                member = GroupMember3 if iface.fmi3 else GroupMember
                return member(name, iface, self.unzip_dir(path), echo_log, solver)
            single = ME3Instance if iface.fmi3 else MEInstance
            return single(name, iface, self.unzip_dir(path), echo_log, solver)
        if iface.fmi3:
            return FMU3Instance(name, iface, self.unzip_dir(path), echo_log, asked, callback)
        return FMUInstance(name, iface, self.unzip_dir(path), echo_log)

    def cleanup(self):
        for d in self._dirs.values():
            shutil.rmtree(d, ignore_errors=True)
        self._dirs.clear()
