"""Names the user may have mistyped: one problem per unknown block, with the near one."""
from __future__ import annotations

import difflib


def unknown_block(name: str, uses: list, declared, connected) -> str:
    """The message for a block ``name`` that connections (``uses``, their text) name and the
    scenario does not declare; where a declared block that no connection names is near it
    (``[blocks.observr]``), it is suggested."""
    unused = sorted(set(declared) - set(connected))
    near = difflib.get_close_matches(name, unused, n=1, cutoff=0.6) or \
        difflib.get_close_matches(name, sorted(declared), n=1, cutoff=0.6)
    shown = ", ".join(uses[:3]) + (f" and {len(uses) - 3} more" if len(uses) > 3 else "")
    hint = ""
    if near:
        hint = f"; did you mean {near[0]!r}" + (
            ", declared and connected to nothing?" if near[0] in unused else "?")
    return (f"no block named {name!r}, which {len(uses)} connection"
            f"{'s name' if len(uses) > 1 else ' names'} ({shown}){hint}")


def unknown_blocks(unknown: dict, declared, connections) -> list:
    """``[(block, message)]`` for the blocks that connections name and the scenario does not
    declare (``unknown``: each with the connections that name it)."""
    connected = {e for c in connections for e in (c.src, c.dst)}
    return [(inst, unknown_block(inst, uses, declared, connected))
            for inst, uses in unknown.items()]
