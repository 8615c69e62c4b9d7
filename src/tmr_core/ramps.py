"""The input interpolation side of :class:`tmr_core.slave.BlockSlave` (a mixin).

``fmi2SetRealInputDerivatives`` reaches :meth:`InputRamps.set_real_input_derivatives` (or, from
tmr-fmi2, the compiled setter of :meth:`InputRamps._tmr_derivative_setter`); over the next step
the block's ``advance`` reads the slopes with :meth:`InputRamps.slopes`.  Under an FMI 3.0 host
that answers intermediate updates, :meth:`InputRamps._asked_slopes` and
:meth:`InputRamps.stage_inputs` ask it for the inputs inside the step instead.
"""
from __future__ import annotations

import math
from types import MethodType

from .accessors import ramp_setter as _ramp_setter
from .mathfn import first_non_finite


class InputRamps:
    def set_real_input_derivatives(self, vrs, orders, values):
        """``fmi2SetRealInputDerivatives``: first derivatives of inputs, for the next step."""
        names = self._derivative_names.get(vrs) if isinstance(vrs, tuple) else None
        if names is None:
            names = self._derivative_inputs(vrs)
        if orders.count(1) != len(orders):
            bad = next((n, o) for n, o in zip(names, orders) if o != 1)
            raise ValueError(f"{self.modelName} {self.instance_name!r}: input {bad[0]}: a "
                             f"derivative of order {bad[1]}; the block interpolates linearly "
                             "and takes first derivatives (order 1) only")
        if not math.isfinite(sum(values)):
            bad = first_non_finite(names, values) or (names[0], "too large")
            raise ValueError(f"{self.modelName} {self.instance_name!r}: input {bad[0]}: the "
                             f"derivative {bad[1]} is not finite")
        if self._slopes:
            self._slopes.update(zip(names, map(float, values)))
            self._ramp = None  # merged from several calls: the general path
        else:
            self._slopes = dict(zip(names, map(float, values)))

    def _tmr_derivative_setter(self, vrs):
        """A function ``(orders, values)`` storing the derivatives of ``vrs`` (for tmr-fmi2),
        compiled for them: the common case (first derivatives, all finite, one call per step)
        at a fraction of :meth:`set_real_input_derivatives`'s cost; anything else goes there."""
        names = self._derivative_names.get(vrs) or self._derivative_inputs(vrs)
        fn = self._ramp_setters.get(vrs)
        if fn is None:
            fn = self._ramp_setters[vrs] = _ramp_setter(names, vrs)
        return MethodType(fn, self)

    def _derivative_inputs(self, vrs):
        """The input names of ``vrs`` (checked, and cached per tuple)."""
        if not self.INTERPOLATES:
            raise TypeError(f"{self.modelName} holds its inputs over a step "
                            "(canInterpolateInputs = false)")
        names = []
        for vr in vrs:
            name = self._inputs.get(vr)
            if name is None:
                raise KeyError(f"{self.modelName} {self.instance_name!r}: value reference {vr} "
                               "is not a Real input")
            names.append(name)
        names = tuple(names)
        if isinstance(vrs, tuple):
            self._derivative_names[vrs] = names
        return names

    def slopes(self, names):
        """The derivatives of the inputs ``names`` set for this step (0 where none was set),
        or ``None`` when every input is held: for :meth:`advance`.  Under an FMI 3.0 host
        that answers intermediate updates (and sets no derivatives: FMI 3.0 has none), the
        slopes of the lines to the inputs it gives for the end of the step
        (:meth:`_asked_slopes`): a block that ramps its inputs interpolates under both."""
        slopes = self._slopes
        if not slopes:
            if self._tmr_intermediate is None or self._step is None:
                return None
            return self._asked_slopes(names)
        ramp = self._ramp
        if ramp is not None and ramp[0] == names:  # set in one call, in this order
            return ramp[1]
        try:  # the common case: a master ramps all of them
            return tuple(map(slopes.__getitem__, names))
        except KeyError:
            return tuple(slopes.get(n, 0.0) for n in names)

    def _asked_slopes(self, names):
        """The slopes ``(u(t + h) - u(t)) / h`` of the inputs ``names`` over this step, ``u(t
        + h)`` asked of the FMI 3.0 host by intermediate update; the inputs keep their values
        at ``t`` for :meth:`advance`, and end the step at the end of their lines, as with
        input derivatives.  ``None`` where the host changed none of them."""
        t, h = self._step
        start = tuple(getattr(self, name) for name in names)
        self._tmr_intermediate[0](t + h)
        end = tuple(getattr(self, name) for name in names)
        if end == start:
            return None
        for name, value in zip(names, start):
            setattr(self, name, value)
        self._slopes = dict(zip(names, ((b - a) / h for a, b in zip(start, end))))
        self._ramp = None
        return tuple(self._slopes[name] for name in names)

    def stage_inputs(self, names, t, h, n):
        """The inputs ``names`` at every RK4 stage of the step from ``t`` (``n`` sub-steps of
        ``h / n``; at ``t_i``, ``t_i + dt/2`` and ``t_i + dt`` of each, the times the ramped
        kernels evaluate), asked of an FMI 3.0 host by intermediate update, one time after the
        other: what ``robot_step_sampled``/``observer_step_sampled`` take.  ``None`` where there
        is no such host (FMI 2.0, or a host that answers none: the inputs are held, or on the
        ramps of ``fmi2SetRealInputDerivatives``).  The values at ``t`` are those set before
        the step; after it, the inputs are the ones at its end, as with ramps."""
        offer = self._tmr_intermediate
        if offer is None or self._slopes:
            return None
        ask = offer[0]
        dt = h / n
        samples = [tuple(getattr(self, name) for name in names)]
        for i in range(n):
            ti = t + i * dt
            for s in ((ti + 0.5 * dt, ti + dt) if i == 0 else (ti, ti + 0.5 * dt, ti + dt)):
                ask(s)
                samples.append(tuple(getattr(self, name) for name in names))
        return tuple(samples)
