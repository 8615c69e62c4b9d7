"""Communication-step control with FMU states: an algorithm, no change to the execution.

``[experiment] step_tolerance = TOL`` (with ``step_min``, ``step_max``; ``step`` is the first
step) makes the master choose every communication step.  Each step from ``t``:

1. every FMU's state is saved (``fmi2GetFMUstate``) with the outputs the plan read last;
2. one Gauss-Seidel step of ``h`` is taken and its outputs kept; the states are restored
   (``fmi2SetFMUstate``), and two steps of ``h/2`` are taken;
3. the error estimate is the largest difference between the two results over the *state
   outputs* that connections read (outputs that declare no dependency on any input: the
   robot's pose, the observer's estimates; not what only the metrics watch, so that the steps
   do not depend on whether they are on; the algebraic outputs, the torques and the
   injections, follow the states at a gain of thousands and would measure that gain, not the
   error), each scaled by ``1 + |y|``: ``err = max |y_h - y_h/2| / (1 + |y_h/2|)``.  With held
   inputs the coupling is first order; at the running step the estimate grows about as h^1.1
   on the paper's loop, not h^2 (docs/master.md, "Step control");
4. if ``err <= TOL`` (or ``h`` is at ``step_min``), the step is accepted with the two half
   steps' result (the more accurate one) and recorded; else the states are restored and the
   step retried with a smaller ``h``.  A step an FMU refuses (a non-finite state, an overflow:
   beyond its stability limit) is a rejection too, with ``h`` divided by 4.
5. the next ``h`` is ``h * min(2, max(0.2, 0.9 sqrt(TOL / err)))``, within
   ``[step_min, step_max]`` and not past the stop time; with an ``output_interval``, not past
   the next output instant either (``start + n * output_interval``): a step that would pass
   it ends on it, and the step after it is the controller's, not the shortened one.

It needs held inputs (``input_interpolation = "none"``: a line through t_k-1 and t_k assumes
equal steps) and FMUs that save and restore their state (``canGetAndSetFMUstate``);
:func:`tmr_cosim.scenario.check` says so before anything starts.  The run records its
start, every output instant and its stop time (with ``output_interval = 0``: every accepted
step); the run's record (``run.json``, ``RunResult.meta``) counts the accepted and rejected
steps.
"""
from __future__ import annotations

import math

from .algorithm import Algorithm
from .fmu import FMUCallError, double_array
from .plan import NonFiniteError

#: the controller's limits on the change of h per step, and its safety factor
GROW, SHRINK, SAFETY = 2.0, 0.2, 0.9


class StepControl(Algorithm):
    """Gauss-Seidel with the step chosen per step from one step of h against two of h/2."""

    name = "gauss-seidel, step control"

    def __init__(self, checked):
        super().__init__(checked)
        self.tol = checked.scenario.experiment.step_tolerance
        #: accepted step sizes, and the number of rejected tries
        self.accepted: list = []
        self.rejected = 0

    def setup(self, instances, watched=()):
        super().setup(instances, watched)
        checked = self.checked
        exp = checked.scenario.experiment
        self.t0, self.stop, self.h = exp.start, exp.stop, exp.step
        self.h_min, self.h_max = exp.step_bounds
        self.readers = [p for p in self.blocks if p.n_link]
        # the state outputs that connections read: declared, and depending on no input (not
        # the values only the metrics watch: the steps do not depend on whether they are on)
        connected = {(c.src, c.src_port) for c in checked.scenario.connections}
        self.compared = [(p, [i for i, n in enumerate(p.link_names) if (p.name, n) in connected
                              and (v := checked.interfaces[p.name].variables[n]).declared
                              and not v.depends])
                         for p in self.readers]
        self.compared = [(p, idx) for p, idx in self.compared if idx]
        #: the recording grid (0: every accepted step), the next output instant's index, and
        #: whether the last accepted step ended on an output instant or the stop time
        self.dt_out, self.n_out, self.landed = exp.output_interval, 1, True
        self._saved = {p.name: double_array(p.n_link) for p in self.readers}
        self._full = {p.name: double_array(p.n_link) for p in self.readers}

    def finished(self, k, t):
        return t >= self.stop - 1e-12 * max(1.0, abs(self.stop))

    def _save(self):
        states = {p.name: p.inst.get_state() for p in self.blocks}
        for p in self.readers:
            self._saved[p.name][1][:] = p.links
        return states

    def _restore(self, states):
        for p in self.blocks:
            p.inst.set_state(states[p.name])
        for p in self.readers:
            p.links[:] = self._saved[p.name][1]

    def _free(self, states):
        for p in self.blocks:
            p.inst.free_state(states[p.name])

    def _advance(self, t, h) -> bool:
        """One plain step; False where an FMU refused it (beyond its stability limit)."""
        failed = self._step(t, h)
        if failed is None:
            return True
        try:
            self.raise_failure(failed, t, t + h, h)
        except (FMUCallError, NonFiniteError) as exc:
            if isinstance(exc, FMUCallError) and exc.status not in (2, 3):
                raise  # fatal, or an error other than a refused step
            return False
        return False

    def _bounded(self, t):
        """This try's step from ``t``, its end, and whether it ends on the stop time or an
        output instant (a step within 1 % of step_min of either ends on it)."""
        h, end, landed = self.h, None, False
        if self.dt_out > 0:
            t_out = self.t0 + self.n_out * self.dt_out
            if t_out < self.stop and t + h > t_out - 0.01 * self.h_min:
                end, landed = t_out, True
        if end is None and t + h > self.stop - 0.01 * self.h_min:
            end, landed = self.stop, True
        return (end - t, end, True) if landed else (h, t + h, False)

    def do_step(self, k, t):
        while True:
            proposed = self.h
            h, end, landed = self._bounded(t)
            states = self._save()
            try:
                ok = self._advance(t, h)
                if ok:
                    for p in self.readers:
                        self._full[p.name][1][:] = p.links
                    self._restore(states)
                    ok = self._advance(t, h / 2) and self._advance(t + h / 2, h / 2)
                err = self._error() if ok else math.inf
                if err <= self.tol or h <= self.h_min * (1 + 1e-12):
                    if not ok:  # even the smallest step is refused: the FMU's message
                        self._restore(states)
                        failed = self._step(t, h)
                        self.raise_failure(failed, t, t + h, h) if failed else None
                    self.accepted.append(h)
                    self.h = self._next(h, err)
                    if landed and h < proposed:  # shortened to land: not the controller's
                        self.h = max(self.h, min(proposed, self.h_max))
                    self.landed = landed or self.dt_out <= 0
                    if landed and end < self.stop:
                        self.n_out += 1
                    return end
                self.rejected += 1
                self._restore(states)
                self.h = max(self.h_min, h / 4 if not ok else h * max(
                    SHRINK, SAFETY * math.sqrt(self.tol / err)))
            finally:
                self._free(states)

    def _error(self) -> float:
        worst = 0.0
        for p, idx in self.compared:
            full, now = self._full[p.name][1], p.links
            for i in idx:
                e = abs(full[i] - now[i]) / (1.0 + abs(now[i]))
                if e > worst:
                    worst = e
        return worst

    def _next(self, h, err) -> float:
        factor = GROW if err == 0 else min(GROW, max(SHRINK, SAFETY * math.sqrt(self.tol / err)))
        return min(self.h_max, max(self.h_min, h * factor))

    @property
    def record_every(self) -> int:
        return 1

    def record_due(self) -> bool:
        """Whether the step just accepted is recorded: it ended on an output instant or the
        stop time (or every step is recorded)."""
        return self.landed

    def progress(self, k, t):
        exp = self.checked.scenario.experiment
        return round((t - exp.start) / exp.step)

    def summary(self) -> dict:
        steps = self.accepted
        return {"step_control": {
                "tolerance": self.tol, "accepted_steps": len(steps),
                "rejected_steps": self.rejected,
                "smallest_step": min(steps) if steps else None,
                "largest_step": max(steps) if steps else None,
                "median_step": sorted(steps)[len(steps) // 2] if steps else None}}
