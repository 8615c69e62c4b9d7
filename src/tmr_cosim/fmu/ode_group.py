"""All the Model Exchange blocks of a scenario as one ODE (``[experiment] ode_solver = ...``).

The master gathers the continuous states of every block that runs as Model Exchange
(``interface = "me"``) into one vector and hands the whole to one solver: scipy's ``RK45``
(Dormand-Prince, MATLAB's and Simulink's ``ode45``), ``RK23``, ``DOP853``, ``Radau``, ``BDF``,
``LSODA`` (:mod:`scipy.integrate`), or SUNDIALS' ``cvode`` (the BDF fmpy ships).  At every
right-hand-side call :meth:`ODEGroup.evaluate` sets each block's time and states, then, in the
stepping order (a topological order of the direct-feedthrough graph, so an output is computed
after the inputs it depends on), copies the outputs into the inputs they feed, and finally reads
the derivatives: the blocks' values are those of one continuous model at that time, with no
sampling and no hold between them.

The communication grid stays: the group is advanced to each grid point ``t_k`` (the first of
its blocks' ``fmi2DoStep`` there does it, the others find it done) and every block is left at
``t_k``'s states and values, which the master records and passes on to the Co-Simulation blocks
of the scenario.  Where no Co-Simulation block feeds the group, the solver runs through the grid
points without restarting (its dense output gives the values at ``t_k``); where one does, its
outputs are held over each communication step and the solver restarts at every grid point (they
jump there).

Events, as FMI 2.0 section 3.1 describes them: time events (the earliest ``nextEventTime`` of the
blocks) end a solver run exactly there; state events (a sign change of an event indicator over
an accepted step) are located by bisection on the solver's dense output (cvode: its own root
finding) to a relative 1e-12 of the time, and the step is cut there; a block that needs
``fmi2CompletedIntegratorStep`` gets it after every accepted step and may ask for a step event.
At an event every block goes to Event Mode, the values are propagated and ``fmi2NewDiscreteStates``
is called on each until none needs more (at most :data:`MAX_EVENT_ITERATIONS` rounds), then back
to Continuous-Time Mode, and the solver restarts from the states the blocks give.  A block that
asks to terminate ends the run at that time; a failing call, a non-finite derivative or a solver
that gives up ends the step with a message naming the block (or the solver) and ``t``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .instance import _FFI, FMUCallError, exported
from .model_exchange import (MAX_EVENT_ITERATIONS, MEFailure, MEInstance, _close,
                             call_failed, check_finite)
from .ode_fast import c_evaluation, dense_at

#: the solvers of the one ODE: scipy's OdeSolver classes, and SUNDIALS' CVODE (fmpy's)
ODE_SOLVERS = ("RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA", "cvode")
#: bisection steps locating a state event (2^-50 of a solver step)
EVENT_BISECTIONS = 50

#: the Model Exchange calls each right-hand side makes through the FMUs' own libraries
_ME_CALLS = ("fmi2SetTime", "fmi2SetContinuousStates", "fmi2GetDerivatives",
             "fmi2GetEventIndicators")


@dataclass(frozen=True)
class ODESettings:
    """The one ODE's solver (the experiment's ``ode_*`` settings)."""

    method: str
    rtol: float = 1e-3
    atol: float = 1e-6
    #: the longest solver step (0: no limit)
    max_step: float = 0.0

    @classmethod
    def of(cls, exp) -> "ODESettings | None":
        """The settings of an :class:`~tmr_cosim.scenario.Experiment`; None where it asks for
        no ODE (``ode_solver`` empty)."""
        if not exp.ode_solver:
            return None
        return cls(exp.ode_solver, exp.ode_rtol, exp.ode_atol, exp.ode_max_step)

    def describe(self) -> dict:
        return {"method": self.method, "rtol": self.rtol, "atol": self.atol,
                "max_step": self.max_step or None}


def describe_ode(checked) -> str:
    """What ``validate`` says of a scenario's one ODE."""
    st = ODESettings.of(checked.scenario.experiment)
    names = [n for n in checked.order if checked.interfaces[n].kind == "me"]
    limit = f"steps of at most {st.max_step:g} s" if st.max_step else "no step limit"
    return (f"one ODE: {st.method}, rtol {st.rtol:g}, atol {st.atol:g}, {limit}, of "
            f"{', '.join(names)}")


class _Member:
    """What the group keeps of one block: its state slice, buffers and raw ME functions."""

    def __init__(self, inst, offset):
        self.inst, self.name = inst, inst.name
        self.nx, self.nz = inst.nx, inst.nz
        self.offset = offset
        self.c = inst._component
        self.set_time, self.set_x, self.get_dx, self.get_z = (
            exported(inst.slave.dll, [inst._named(n) for n in _ME_CALLS]))
        self.x_c = _FFI.new("double[]", max(1, self.nx))
        self.dx_c = _FFI.new("double[]", max(1, self.nx))
        self.z_c = _FFI.new("double[]", max(1, self.nz))
        self.x = np.frombuffer(_FFI.buffer(self.x_c), dtype=float)[:self.nx]
        self.dx = np.frombuffer(_FFI.buffer(self.dx_c), dtype=float)[:self.nx]
        self.z = np.frombuffer(_FFI.buffer(self.z_c), dtype=float)[:self.nz]
        self.outputs = None   # RealBuffers of the outputs other members read (or None)
        self.inputs = None    # RealBuffers of the inputs fed from other members
        self.sources = ()     # per input: (member index, position in its outputs)
        self.late = ()        # positions of inputs whose source comes at or after this member


class ODEGroup:
    """The Model Exchange blocks of a scenario, integrated together (module docstring)."""

    def __init__(self, settings: ODESettings, stop: float):
        self.settings, self.stop = settings, stop
        self.instances = []          # GroupMember instances, in the stepping order
        self.links = []              # (src, src port, dst, dst port) among them
        self.external = False        # a Co-Simulation block feeds the group
        self.t = None                # the time the group's blocks are at
        self.counts = {"steps": 0, "derivatives": 0, "events": 0, "restarts": 0}
        self.terminated = None
        self._solver = None
        self._segments = []          # (t0, t1, dense output) of the last solver steps
        self._pending = None         # (t, y) of an event found, not yet handled
        self._fast = None            # the evaluation in C (fmu/ode_fast.py), where built
        self.done = None             # (t, h) of the step the group was last advanced by

    @property
    def names(self) -> list:
        return [m.name for m in self.instances]

    def join(self, inst):
        self.instances.append(inst)

    def wire(self, connections):
        """The connections of the scenario (``Connection`` records); those between two of the
        group's blocks are the group's, any other into it makes it ``external``."""
        names = set(self.names)
        for c in connections:
            if c.dst in names:
                if c.src in names:
                    self.links.append((c.src, c.src_port, c.dst, c.dst_port))
                else:
                    self.external = True

    # ---------------------------------------------------------------- set-up
    def _start(self, t):
        offset, self.members = 0, []
        for inst in self.instances:
            self.members.append(_Member(inst, offset))
            offset += inst.nx
        self.nx = offset
        self.nz = sum(m.nz for m in self.members)
        index = {m.name: i for i, m in enumerate(self.members)}
        read = {}
        for src, sport, _, _ in self.links:
            read.setdefault(src, [])
            if sport not in read[src]:
                read[src].append(sport)
        for m in self.members:
            if m.name in read:
                m.outputs = m.inst.real_buffers(read[m.name])
            feeds = [(dport, src, sport) for src, sport, dst, dport in self.links
                     if dst == m.name]
            if feeds:
                m.inputs = m.inst.real_buffers([d for d, _, _ in feeds])
                m.sources = [(index[src], read[src].index(sport)) for _, src, sport in feeds]
                me = index[m.name]
                m.late = [k for k, (s, _) in enumerate(m.sources) if s >= me]
        self.y = np.empty(self.nx)
        for m in self.members:
            m.inst._read_states()
            self.y[m.offset:m.offset + m.nx] = m.inst.x
        self.t = t
        self._next_event = self._earliest_event()
        self._fast = c_evaluation(self.members, self.nx)

    def _earliest_event(self):
        times = [m.inst._next_event for m in self.members if m.inst._next_event is not None]
        return min(times) if times else None

    # ------------------------------------------------------------ evaluation
    def _call(self, m, function, status):
        if status > 1:
            raise call_failed(function, status, m.name)

    def evaluate(self, t, y, derivatives=True):
        """Every block at ``(t, y)``, the values propagated; the derivatives as one vector
        (``derivatives``), else None."""
        if self._fast is not None:  # the same loop in C (fmu/ode_fast.py)
            dy = np.empty(self.nx) if derivatives else None
            self._fast(t, y, dy)
            if derivatives:
                self.counts["derivatives"] += 1
            return dy
        ms = self.members
        for m in ms:
            self._call(m, "fmi2SetTime", m.set_time(m.c, t))
            if m.nx:
                m.x[:] = y[m.offset:m.offset + m.nx]
                self._call(m, "fmi2SetContinuousStates", m.set_x(m.c, m.x_c, m.nx))
        for m in ms:
            if m.inputs is not None:
                view = m.inputs.view
                for k, (s, pos) in enumerate(m.sources):
                    view[k] = ms[s].outputs.view[pos]
                m.inst.set(m.inputs)
            if m.outputs is not None:
                m.inst.get(m.outputs)
        for m in ms:  # inputs whose source came after the block (not feedthrough to it)
            if m.late:
                view = m.inputs.view
                for k in m.late:
                    s, pos = m.sources[k]
                    view[k] = ms[s].outputs.view[pos]
                m.inst.set(m.inputs)
        if not derivatives:
            return None
        dy = np.empty(self.nx)
        for m in ms:
            if m.nx:
                self._call(m, "fmi2GetDerivatives", m.get_dx(m.c, m.dx_c, m.nx))
                check_finite(m.dx, "derivative", t, m.inst.interface.state_names, m.name)
                dy[m.offset:m.offset + m.nx] = m.dx
        self.counts["derivatives"] += 1
        return dy

    def indicators(self, t, y):
        """All event indicators at ``(t, y)``, as one vector."""
        self.evaluate(t, y, derivatives=False)
        z = np.empty(self.nz)
        k = 0
        for m in self.members:
            if m.nz:
                self._call(m, "fmi2GetEventIndicators", m.get_z(m.c, m.z_c, m.nz))
                z[k:k + m.nz] = m.z
                k += m.nz
        return z

    # ------------------------------------------------------------ advancing
    def advance(self, t, t_end):
        """The group from ``t`` (where it is) to ``t_end``; its blocks left at ``t_end``."""
        if self.t is None:
            self._start(t)
        if self.terminated is not None or _close(self.t, t_end) or self.t > t_end:
            return
        if self._solver is None or self.external:
            self._restart(self.t, self.y, t_end if self.external else None)
        while True:
            if self._pending is not None:  # an event found inside the last solver step
                t_e, y_e = self._pending
                if t_e > t_end and not _close(t_e, t_end):
                    break  # after this grid point: handled when the group gets there
                self._pending = None
                self._event(t_e, y_e)
                if self.terminated is not None:
                    return
                continue
            s = self._solver
            if s.t >= t_end or _close(s.t, t_end):
                break
            if self.settings.method == "cvode":
                self._cvode_step(t_end)
            else:
                self._scipy_step()
        s = self._solver
        y = s.y.copy() if self._pending is None and _close(s.t, t_end) else \
            self._interpolate(t_end)
        self.evaluate(t_end, y, derivatives=False)
        self.t, self.y = t_end, y

    def _interpolate(self, t):
        """The state at ``t`` from the dense output of the solver step that covers it (an
        event may have cut the step and restarted the solver after ``t``)."""
        for a, b, dense in reversed(self._segments):
            if a <= t <= b or _close(t, a) or _close(t, b):
                return dense_at(dense, t)
        raise MEFailure("fmi2DoStep", f"the one ODE has no solution at t = {t:.9g} s (its "
                        "solver's steps do not cover it)", block="")

    def _bound(self, t_end):
        bound = self.stop if t_end is None else t_end
        if self._next_event is not None:
            bound = min(bound, self._next_event)
        return bound

    def _restart(self, t, y, t_end=None):
        self.counts["restarts"] += 1
        self._t_end = t_end
        bound = self._bound(t_end)
        if self.settings.method == "cvode":
            from .ode_cvode import CVodeGroup

            self._solver = CVodeGroup(self, t, y, bound)
            return
        import scipy.integrate as si

        cls = getattr(si, self.settings.method)
        options = {"rtol": self.settings.rtol, "atol": self.settings.atol}
        if self.settings.max_step:
            options["max_step"] = self.settings.max_step
        if bound <= t or _close(bound, t):  # an event at t itself
            self._solver = _AtEvent(t, y)
            return
        self._solver = cls(lambda tt, yy: self.evaluate(tt, yy), t, y, bound, **options)

    def _scipy_step(self):
        """One solver step; an event in it (state, step or time) is left pending at its
        time, so that the grid points before it are interpolated from before it."""
        s = self._solver
        if isinstance(s, _AtEvent):
            self._pending = (s.t, s.y.copy())
            return
        t0, y0 = s.t, s.y.copy()
        message = s.step()
        if s.status == "failed":
            raise MEFailure("fmi2DoStep", f"the one ODE's solver ({self.settings.method}) "
                            f"failed at t = {s.t:.9g} s: {message}", block="")
        self.counts["steps"] += 1
        dense = s.dense_output()
        t1, y1 = s.t, s.y
        if self.nz:
            z0, z1 = self.indicators(t0, y0), self.indicators(t1, y1)
            if _crossed(z0, z1):
                t_e = self._locate(t0, t1, z0, dense)
                self._keep(t0, t_e, dense)
                self._pending = (t_e, dense(t_e))
                return
        self._keep(t0, t1, dense)
        if self._completed(t1, y1) or (s.status == "finished" and self._next_event is not None
                                       and _close(t1, self._next_event)):
            self._pending = (t1, y1.copy())

    def _keep(self, t0, t1, dense):
        self._segments.append((t0, t1, dense))
        del self._segments[:-4]

    def _locate(self, t0, t1, z0, dense):
        """The earliest time in ``(t0, t1]`` where an indicator has changed sign (bisection)."""
        lo, hi = t0, t1
        for _ in range(EVENT_BISECTIONS):
            mid = 0.5 * (lo + hi)
            if mid <= lo or mid >= hi or hi - lo <= 1e-12 * max(1.0, abs(hi)):
                break
            if _crossed(z0, self.indicators(mid, dense(mid))):
                hi = mid
            else:
                lo = mid
        return hi

    def _completed(self, t, y) -> bool:
        """fmi2CompletedIntegratorStep of the blocks that need it: a step event?"""
        needing = [m for m in self.members if m.inst.interface.needs_completed_integrator_step]
        if not needing:
            return False
        self.evaluate(t, y, derivatives=False)
        event = False
        for m in needing:
            step_event, terminate = m.inst._guard("fmi2CompletedIntegratorStep",
                                                  m.inst.slave.completedIntegratorStep)
            if terminate:
                self.terminated = t
            event = event or bool(step_event)
        return event and self.terminated is None

    def _event(self, t, y):
        """An event at ``t``: Event Mode, the iteration, the new states; the solver restarted."""
        self.counts["events"] += 1
        self.evaluate(t, y, derivatives=False)
        for m in self.members:
            m.inst._guard("fmi2EnterEventMode", m.inst.slave.enterEventMode)
        for _ in range(MAX_EVENT_ITERATIONS):
            needed = False
            for m in self.members:
                (more, terminate, _n, _v, defined,
                 next_time) = m.inst._guard("fmi2NewDiscreteStates",
                                            m.inst.slave.newDiscreteStates)
                if terminate:
                    self.terminated = t
                    return
                needed = needed or bool(more)
                m.inst._next_event = float(next_time) if defined else None
            if not needed:
                break
            self.evaluate(t, y, derivatives=False)
        else:
            raise MEFailure("fmi2NewDiscreteStates",
                            f"the event iteration at t = {t:.9g} s did not settle: "
                            f"newDiscreteStatesNeeded after {MAX_EVENT_ITERATIONS} rounds",
                            block="")
        for m in self.members:
            m.inst._guard("fmi2EnterContinuousTimeMode", m.inst.slave.enterContinuousTimeMode)
            m.inst._read_states()
            y[m.offset:m.offset + m.nx] = m.inst.x
        self._next_event = self._earliest_event()
        if self._next_event is not None and (self._next_event < t or
                                             _close(self._next_event, t)):
            raise MEFailure("fmi2NewDiscreteStates", f"a block gives nextEventTime = "
                            f"{self._next_event:.9g} s at t = {t:.9g} s: time events must "
                            "move forward", block="")
        self.y, self.t = y, t
        self._restart(t, y, self._t_end)

    def _cvode_step(self, t_end):
        s = self._solver
        target = min(t_end, self._bound(None))
        state_event, t_new = s.step(target)
        self.counts["steps"] += 1
        y = s.y.copy()
        if state_event or self._completed(t_new, y) or (
                self._next_event is not None and _close(t_new, self._next_event)):
            self._pending = (t_new, y)


def _crossed(z0, z1) -> bool:
    """A sign change of any indicator from ``z0`` to ``z1`` (fmpy's rule)."""
    return bool(np.any(((z0 < 0) & (z1 >= 0)) | ((z0 > 0) & (z1 <= 0))))


class _AtEvent:
    """A solver stand-in where a time event falls on the start time itself."""

    status = "running"

    def __init__(self, t, y):
        self.t, self.y = t, y.copy()


class GroupMember(MEInstance):
    """A Model Exchange block of the one ODE: its ``fmi2DoStep`` advances the whole group to
    the step's end (or finds it there)."""

    def __init__(self, name, interface, unzip_dir, echo_log=False, group=None):
        self.group = group
        super().__init__(name, interface, unzip_dir, echo_log)
        self.settings = None  # run.json describes the group once, not per block
        group.join(self)

    def _make_solver(self, t):
        return None

    def _advance(self, t, h):
        self.group.advance(t, self._grid_end(t, h))

    def _c_do_step(self, c, t, h, flag):
        """The step; the group's other members find it done (the first one of the step
        advanced the group: the same step, noted in ``group.done``)."""
        g = self.group
        if g.done == (t, h) and g.terminated is None:
            return 0
        status = super()._c_do_step(c, t, h, flag)
        if status == 0:
            g.done = (t, h)
        return status

    def terminated_at(self):
        return self.group.terminated

    def failed(self, function, t, status):
        """A failure inside the group names the block whose call failed (or the solver)."""
        f = self._failure
        if f is None or f.block is None:
            return super().failed(function, t, status)
        self._failure = None
        self.time = t
        if not f.block:
            raise FMUCallError(f"the one ODE ({', '.join(self.group.names)})",
                               self._named(f.function), t, status, self.log)
        inst = next(m for m in self.group.instances if m.name == f.block)
        log = self.log if inst is self else inst.log + [inst._named(f"[error] {f}")]
        raise FMUCallError(f.block, inst._named(f.function), t, status, log)
