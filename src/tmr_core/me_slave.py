"""The Model Exchange side of :class:`tmr_core.slave.BlockSlave` (a mixin of its hooks).

tmr-fmi2's Model Exchange room (``runtime/tmr_fmi2_me.c``) calls the ``_tmr_me_*`` methods; a
block gives its right-hand side as :meth:`ModelExchangeHooks.derivatives`.  The outputs and the
derivatives are computed when read after a change of the time, the states or an input (the
``_me_stale`` flags; where the block has a C kernel, the runtime serves all that from it
and these methods only the rest, :meth:`ModelExchangeHooks._me_sync`), and the derivatives
are readable as the ``der(<state>)`` variables, value
references ``len(VARIABLES) + 1 + i`` (after ``time``), kept as the attributes ``_der_i``.
"""
from __future__ import annotations

import math

from .mathfn import first_non_finite


class ModelExchangeHooks:
    def derivatives(self) -> tuple:
        """The time derivative of ``self.state`` at ``self.time`` with the inputs as they are
        (Model Exchange); a block without state has none."""
        if self.state:
            raise NotImplementedError(f"{type(self).__name__} does not define derivatives()")
        return ()

    # tmr-fmi2's Model Exchange room (runtime/tmr_fmi2_me.c) calls these; the outputs and the
    # derivatives are computed when read after a change of the time, the states or an input.
    def _tmr_me_start(self) -> int:
        if not self.MODEL_EXCHANGE:
            raise TypeError(f"{type(self).__name__} supports Co-Simulation only")
        self._me = True
        return len(self.STATE_NAMES)

    def _tmr_me_set_time(self, t):
        self.time = t
        self._me_stale = self._me_derivatives_stale = True

    def _me_sync(self):
        """Before the Python path serves a call: in Initialization Mode (FMI 3.0 serves the
        states and derivatives there), the initial state of the parameters as they are set
        now; after it, where a C kernel serves the time, states and inputs
        (runtime/tmr_fmi2_me.c), the kernel's values."""
        if self._init_mode and self._dirty:
            self._refresh_initial_outputs()
        elif self._kernel is not None and not self._init_mode:
            self._kernel.store(self)
            self._me_stale = self._me_derivatives_stale = True

    def _tmr_me_get_states(self):
        self._me_sync()
        return self.state

    def _tmr_me_set_states(self, values):
        self.state = tuple(values)
        self._me_stale = self._me_derivatives_stale = True

    def _tmr_me_derivatives(self):
        self._me_sync()
        d = self.derivatives()
        if not math.isfinite(sum(d)):
            bad = first_non_finite(self.STATE_NAMES, d)
            raise ValueError(f"{self.modelName} {self.instance_name!r}: the derivative of "
                             f"state {bad[0]} is {bad[1]} at t = {self.time:.9g} s")
        return d

    def _me_refresh(self, vrs):
        if self._me_stale and self._me:
            self.compute_outputs()
            self._me_stale = False
        if self._me_derivatives_stale and self.STATE_NAMES and \
                max(vrs, default=-1) > len(self.vars):
            for i, v in enumerate(self._tmr_me_derivatives()):
                setattr(self, f"_der_{i}", v)
            self._me_derivatives_stale = False
