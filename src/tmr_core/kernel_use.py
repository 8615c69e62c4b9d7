"""Which path a block's step takes: its C kernel (:mod:`tmr_core.kernels`) or its Python
hooks, and why (:func:`kernel_for`; the FMU's log and run.json say it)."""
from __future__ import annotations

import os


def kernel_for(slave) -> tuple:
    """``(kernel, path)``: the block's C kernel made from the slave (after initialization),
    or ``None``; ``path`` says which path steps the block, ``"C kernel (RobotKernel)"`` or
    ``"Python (why)"``.  A kernel is the step of the class that declares ``KERNEL``: a subclass
    that redefines one of its hooks (a block made from another by ``new-block``) steps in
    Python."""
    name = type(slave).KERNEL
    if not name:
        return None, "Python (the block has no C kernel)"
    owner = next(c for c in type(slave).__mro__ if "KERNEL" in vars(c))
    for hook in ("reset_state", "advance", "compute_outputs", "signal", "derivatives"):
        if getattr(type(slave), hook, None) is not getattr(owner, hook, None):
            return None, f"Python ({type(slave).__name__} redefines {hook} of {owner.__name__})"
    if not slave.fmi_runtime:
        return None, "Python (PythonFMU's stock binary cannot call a C kernel)"
    if os.environ.get("TMR_KERNELS", "") == "0":
        return None, "Python (TMR_KERNELS=0)"
    from . import core

    if not core().startswith("compiled"):
        return None, "Python (the math core is pure Python here)"
    try:
        from . import kernels
    except ImportError as exc:
        return None, f"Python (no compiled kernels: {exc})"
    return getattr(kernels, name)(slave), f"C kernel ({name})"
