"""Fast accessors of a block's attributes, compiled from source as :mod:`dataclasses` does,
because they run at every FMI call (see :func:`accessor`)."""
from __future__ import annotations

import math


def accessor(names: tuple, what: str):
    """A function ``get(self) -> [self.a, self.b, ...]`` or ``set(self, values)`` doing
    ``self.a, self.b, ... = values``, for the attribute names ``names``.

    Compiled from source, as :mod:`dataclasses` does, because it runs at every FMI call:
    for the robot's seven outputs this getter takes 0.18 us where ``list(attrgetter(...))``
    takes 0.44 us, and this setter 0.13 us where a ``setattr`` loop over five inputs takes
    1.0 us.  The names are the block's own variable names (checked to be identifiers).
    """
    for name in names:
        if not name.isidentifier():
            raise ValueError(f"variable name {name!r} is not an identifier")
    fields = "".join(f"self.{name}, " for name in names)
    if what == "get":
        source = f"def get_(self):\n    return [{fields}]\n"
    else:
        source = f"def set_(self, values):\n    {fields or '()'} = values\n"
    namespace = {}
    exec(source, namespace)  # noqa: S102 (identifiers only, see above)
    return namespace[f"{what}_"]


def ramp_setter(names: tuple, vrs: tuple):
    """``set_(self, orders, values)`` for the inputs ``names`` (value references ``vrs``):
    stores their first derivatives, or (orders other than 1, a non-finite value, derivatives
    already set this step) hands the call to ``set_real_input_derivatives``, the general path
    with its messages.  Compiled like :func:`accessor`."""
    for name in names:
        if not name.isidentifier():
            raise ValueError(f"variable name {name!r} is not an identifier")
    n = len(names)
    vals = ", ".join(f"v{i}" for i in range(n)) + ("," if n == 1 else "")
    items = ", ".join(f"{name!r}: v{i}" for i, name in enumerate(names))
    ends = "".join(f"    self.{name} = self.{name} + s[{i}] * h\n"
                   for i, name in enumerate(names))
    source = (f"def end_(self, h, s):\n{ends or '    pass'}\n"
              f"def set_(self, orders, values):\n"
              f"    if self._slopes or orders.count(1) != {n}:\n"
              f"        return self.set_real_input_derivatives(VRS, orders, values)\n"
              f"    {vals} = values\n"
              f"    if not isfinite({' + '.join(f'v{i}' for i in range(n)) or '0.0'}):\n"
              f"        return self.set_real_input_derivatives(VRS, orders, values)\n"
              f"    self._slopes = {{{items}}}\n"
              f"    self._ramp = (NAMES, values, end_)\n")
    namespace = {"isfinite": math.isfinite, "NAMES": names, "VRS": vrs}
    exec(source, namespace)  # noqa: S102 (identifiers only, see above)
    return namespace["set_"]
