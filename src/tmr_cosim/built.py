"""What an FMU this project built carries about its build, read back: the hash of its
sources (:func:`build_record`, which :func:`tmr_cosim.build.stale` compares), the runtime
inside (:func:`runtime_of`), the Python its runtime was built with (:func:`python_record_of`),
and the SHA-256 of every entry, checked before the FMU is used (:func:`verify`)."""
from __future__ import annotations

import hashlib
import zipfile
from pathlib import Path

from . import runtime as rt

HASH_ENTRY = "resources/tmr_source_hash.txt"
#: SHA-256 of every other entry of an FMU built here, checked before the FMU is used
CHECKSUM_ENTRY = "resources/tmr_checksums.txt"
RUNTIME_ENTRY = "resources/tmr_runtime.txt"


def build_record(fmu: Path):
    """``(source hash, fmiVersion)`` of an FMU this project built; ``(None, "")`` for one
    that cannot be read, ``("", version)`` for another tool's (no build record)."""
    import re

    try:
        with zipfile.ZipFile(fmu) as zf:
            head = zf.read("modelDescription.xml")[:4096].decode("utf-8", "replace")
            names = set(zf.namelist())
            built = zf.read(HASH_ENTRY).decode().strip() if HASH_ENTRY in names else ""
    except (KeyError, zipfile.BadZipFile, OSError, UnicodeDecodeError, EOFError):
        return None, ""
    found = re.search(r"<fmiModelDescription\b[^>]*\bfmiVersion\s*=\s*[\"']([^\"']*)", head)
    return (built or ""), (found.group(1) if found else "")


class DamagedFMU(ValueError):
    """An FMU built here whose content no longer matches what its build recorded."""


def verify(fmu) -> None:
    """Check every entry of an FMU built here against ``resources/tmr_checksums.txt`` (a
    truncated or replaced library would otherwise crash the process that loads it, SIGBUS);
    FMUs built elsewhere, without that record, pass.  Raises :class:`DamagedFMU`."""
    try:
        zf = zipfile.ZipFile(fmu)
    except (zipfile.BadZipFile, OSError):
        return  # not an archive at all: reading its model description says so
    with zf:
        try:
            record = zf.read(CHECKSUM_ENTRY).decode()
        except KeyError:
            return
        except (zipfile.BadZipFile, OSError, UnicodeDecodeError, EOFError) as exc:
            raise DamagedFMU(f"{fmu}: its checksums cannot be read ({exc})") from None
        names = set(zf.namelist())
        folders = {n.rsplit("/", 1)[0] for n in names if "/" in n}
        for line in record.splitlines():
            digest, _, name = line.partition("  ")
            if name.startswith("binaries/") and name.rsplit("/", 1)[0] not in folders:
                continue  # no binaries of that platform at all: the platform check says so
            try:
                data = zf.read(name) if name in names else None
            except (zipfile.BadZipFile, OSError, EOFError) as exc:
                raise DamagedFMU(f"{fmu}: {name} cannot be read ({exc}); rebuild it") from None
            if data is None or hashlib.sha256(data).hexdigest() != digest:
                raise DamagedFMU(f"{fmu} is damaged: {name} "
                                 + ("is missing" if data is None else
                                    "does not match the checksum its build recorded")
                                 + "; rebuild it (tmr-cosim build)")


def runtime_of(fmu) -> str:
    """The runtime an FMU built here carries (``tmr-fmi2 1.0``, ``pythonfmu-stock 0.7.0``), or
    ``""`` for an FMU built elsewhere."""
    try:
        with zipfile.ZipFile(fmu) as zf:
            return zf.read(RUNTIME_ENTRY).decode().strip()
    except (KeyError, zipfile.BadZipFile, OSError):
        return ""


def python_record_of(fmu) -> dict:
    """What ``binaries/linux64/tmr_fmi2_python.txt`` of an FMU built here says (``version``,
    ``library``), or ``{}``."""
    try:
        with zipfile.ZipFile(fmu) as zf:
            text = zf.read(f"binaries/linux64/{rt.PYTHON_RECORD}").decode()
    except (KeyError, zipfile.BadZipFile, OSError, UnicodeDecodeError):
        return {}
    return dict(line.split("=", 1) for line in text.splitlines()
                if "=" in line and not line.startswith("#"))
