"""Whether a shared library (ELF, as Linux loads them) is whole: a library cut short past its
first pages is mapped by the dynamic loader all the same, and the process that touches the
missing pages dies of SIGBUS, a host and this master alike.  Its headers say how long it must
be: the file extents of its loaded segments, and its section header table, which linkers
write at the end."""
from __future__ import annotations

import struct

_MAGIC = b"\x7fELF"
_PT_LOAD = 1


def needed_size(head: bytes) -> int | None:
    """The size the ELF file starting with ``head`` (its first bytes, at least through its
    program headers) must have; None where ``head`` is not a 64- or 32-bit ELF file of
    either byte order that can be told (the loader then refuses it by itself)."""
    if len(head) < 52 or head[:4] != _MAGIC or head[4] not in (1, 2) or head[5] not in (1, 2):
        return None
    wide, order = head[4] == 2, "<" if head[5] == 1 else ">"
    if wide and len(head) < 64:
        return None
    if wide:
        phoff, shoff = struct.unpack_from(order + "QQ", head, 0x20)
        phentsize, phnum, shentsize, shnum = struct.unpack_from(order + "HHHH", head, 0x36)
    else:
        phoff, shoff = struct.unpack_from(order + "II", head, 0x1C)
        phentsize, phnum, shentsize, shnum = struct.unpack_from(order + "HHHH", head, 0x2A)
    need = max(shoff + shentsize * shnum, phoff + phentsize * phnum)
    for k in range(phnum):
        at = phoff + k * phentsize
        if at + phentsize > len(head):
            break  # past what was read: the table's own end above already exceeds the file
        if wide:
            kind, _, offset, _, _, filesz = struct.unpack_from(order + "IIQQQQ", head, at)
        else:
            kind, offset, _, _, filesz = struct.unpack_from(order + "IIIII", head, at)
        if kind == _PT_LOAD:
            need = max(need, offset + filesz)
    return need


def cut_short(data: bytes) -> int | None:
    """The size the library ``data`` needs where it is shorter; None where it is whole (or not
    an ELF file: the loader says what it is)."""
    need = needed_size(data[:1 << 16])
    return need if need is not None and len(data) < need else None
