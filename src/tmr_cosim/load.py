"""Scenarios in: a TOML scenario file or an SSP package, a :class:`~.scenario.Scenario` out.

One loader above :mod:`.scenario` (TOML) and :mod:`.ssp` (SSP 1.0), so neither imports the
other.
"""
from __future__ import annotations

from pathlib import Path

from .scenario import Problem, Scenario, ScenarioError, parse


def resolve(name_or_path, kind: str = "scenarios") -> Path:
    """A scenario (or ``kind="sweeps"``, sweep) file: the path as given where it exists or
    names a file, else the built-in one of that name (``paper``: see ``tmr-cosim
    scenarios``)."""
    from . import locations

    path = Path(name_or_path)
    text = str(name_or_path)
    if not path.exists() and not path.suffix and "/" not in text:
        builtin = locations.builtin(text, kind)
        if builtin is not None:
            return builtin
        what = "scenario" if kind == "scenarios" else "sweep"
        raise ScenarioError([Problem(text, "file", f"no such file, and no built-in {what} of "
                                     f"that name (built-in: "
                                     f"{', '.join(locations.builtin_names(kind))})")])
    return path


#: the largest scenario or sweep file read (a scenario is a few kB)
MAX_FILE_BYTES = 16 << 20


def read_text_file(path, what: str = "the scenario") -> str:
    """The text of a scenario or sweep file: a regular file (not a FIFO or a device) of at most
    :data:`MAX_FILE_BYTES`, UTF-8 (with or without a byte-order mark; UTF-16 and UTF-32 are
    named as such, with or without one).  Every failure is a :class:`ScenarioError` naming the file."""
    import stat

    path = Path(path)
    file = str(path)

    def fail(message):
        return ScenarioError([Problem(file, "file", message)], what)

    try:
        st = path.stat()
    except OSError as exc:
        raise fail(f"cannot read: {exc.strerror or exc}") from None
    if not stat.S_ISREG(st.st_mode):
        raise fail("not a regular file (a folder, a FIFO or a device); give a .toml file")
    if st.st_size > MAX_FILE_BYTES:
        raise fail(f"{st.st_size} bytes: more than a scenario file can be "
                   f"({MAX_FILE_BYTES >> 20} MiB)")
    try:
        with open(path, "rb") as f:
            data = f.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise fail(f"cannot read: {exc.strerror or exc}") from None
    wide = _wide_encoding(data[:400])
    if wide:
        raise fail(f"is {wide}; scenario and sweep files are UTF-8: save it as UTF-8")
    if data[:3] == b"\xef\xbb\xbf":
        data = data[3:]  # a UTF-8 byte-order mark, as some editors write: harmless
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise fail(f"not UTF-8 text (byte {exc.start} is 0x{data[exc.start]:02x}); scenario "
                   "and sweep files are UTF-8") from None


def _wide_encoding(head: bytes) -> str | None:
    """The name of a UTF-16 or UTF-32 encoding the start of a file is in, by its byte-order
    mark or, without one, by where its NUL bytes fall (TOML text has none); None otherwise."""
    if head.startswith((b"\xff\xfe\x00\x00", b"\x00\x00\xfe\xff")):
        return "UTF-32 text"
    if head[:2] in (b"\xff\xfe", b"\xfe\xff"):
        return "UTF-16 text"
    n = len(head) // 4 * 4
    if n == 0 or b"\x00" not in head:
        return None
    zeros = [head[k:n:4].count(0) for k in range(4)]
    quads = n // 4
    if zeros[1] == zeros[2] == quads and quads in (zeros[0], zeros[3]):
        return "UTF-32 text without a byte-order mark"
    if sum(zeros[0::2]) > quads or sum(zeros[1::2]) > quads:  # one of each pair of bytes
        return "UTF-16 text without a byte-order mark"
    return None


def read(path) -> Scenario:
    """A scenario from a TOML file, or from an SSP package (``.ssp``, see :mod:`.ssp`), or a
    built-in scenario by name (``paper``)."""
    path = resolve(path)
    if path.suffix.lower() == ".ssp":
        from .ssp import read_ssp

        return read_ssp(path)
    return parse(read_text_file(path), str(path))
