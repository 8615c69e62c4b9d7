"""A Model Exchange FMU as a block on the communication grid (:class:`MEInstance`): the master
integrates it over each communication step with a solver of its own, so that it couples like
a Co-Simulation block (what fmpy's and OMSimulator's CS wrappers of ME FMUs do).

Over a step from ``t`` to ``t + h`` the inputs set before it are held (an ME FMU has no input
derivatives; the block declares no interpolation), and the FMU's continuous states are
integrated by one of :data:`SOLVERS`:

``euler``
    forward Euler, sub-steps of at most ``step`` (default: one per communication step); state
    events are seen at the end of a sub-step (a sign change of an event indicator), as fmpy's
    ``simulate_fmu(solver="Euler")`` sees them, so the two give the same bits on one grid.
``rk4``
    the classic Runge-Kutta of order 4, sub-steps of at most ``step``; state events at the end
    of a sub-step, as for Euler (located to within one sub-step, not by root finding).
``cvode``
    SUNDIALS' CVODE (BDF, the one fmpy ships), relative tolerance ``rtol``, absolute tolerance
    ``rtol`` times each state's nominal value (fmpy's rule), at most ``max_step``; state
    events located by CVODE's root finding.  Restarted at every communication point where the
    block has inputs (they jump there) and after every event.

Time events (``nextEventTime``) end a sub-step exactly at the event.  At an event the FMU goes
to Event Mode and ``fmi2NewDiscreteStates`` is called until it needs no more (at most
:data:`MAX_EVENT_ITERATIONS` times; more is an error: "the event iteration did not settle"),
then back to Continuous-Time Mode, and the solver goes on from the states the FMU gives.  An
FMU that sets ``terminateSimulation`` ends the run at that time, as a Co-Simulation FMU's
``fmi2Terminated`` does.  A non-finite derivative or state is an error naming the state and the
time.  Every failure ends the step with fmi2Error and a message in the instance's log, so the
master's one line names the block, the FMI function and ``t``, and the rows so far are kept.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .instance import _FFI, FMUCallError, FMUInstance, exported

#: the solvers a Model Exchange block can be integrated with
SOLVERS = ("euler", "rk4", "cvode")
#: fmi2NewDiscreteStates calls at one event before the iteration is called unsettled
MAX_EVENT_ITERATIONS = 100


class MEFailure(Exception):
    """A failure inside the integration of one step: the FMI function and what happened."""

    def __init__(self, function: str, message: str, status: int = 3, block: str | None = None):
        super().__init__(message)
        #: the one ODE's failures: the block whose call failed ("": the solver's own)
        self.function, self.status, self.block = function, status, block


@dataclass(frozen=True)
class SolverSettings:
    """How an ME block is integrated over a communication step (``[blocks.X] solver = {...}``
    in a scenario file)."""

    method: str = "cvode"
    #: euler and rk4: the longest sub-step (0: one sub-step per communication step)
    step: float = 0.0
    #: cvode: relative tolerance (the absolute one is rtol times each state's nominal)
    rtol: float = 1e-6
    #: cvode: the longest internal step (0: no limit)
    max_step: float = 0.0

    KEYS = ("method", "step", "rtol", "max_step")

    @classmethod
    def from_table(cls, table: dict) -> "SolverSettings":
        """From a scenario's ``solver = {...}``; ValueError naming the key that is wrong."""
        unknown = [k for k in table if k not in cls.KEYS]
        if unknown:
            raise ValueError(f"unknown key {unknown[0]!r} (allowed: {', '.join(cls.KEYS)})")
        method = table.get("method", cls.method)
        if method not in SOLVERS:
            raise ValueError(f"method = {method!r} is not a solver of this master (one of: "
                             f"{', '.join(SOLVERS)})")
        values = {"method": method}
        for key in ("step", "rtol", "max_step"):
            if key not in table:
                continue
            value = table[key]
            if isinstance(value, bool) or not isinstance(value, (int, float)) or \
                    not math.isfinite(value) or value < 0 or (key == "rtol" and value == 0):
                raise ValueError(f"{key} = {value!r} must be a " +
                                 ("positive number" if key == "rtol" else
                                  "number >= 0 (0: no limit)"))
            values[key] = float(value)
        return cls(**values)

    def describe(self) -> dict:
        """What run.json records."""
        if self.method == "cvode":
            return {"method": "cvode", "rtol": self.rtol, "max_step": self.max_step or None}
        return {"method": self.method, "step": self.step or None}


def solver_settings(block) -> SolverSettings:
    """A scenario block's solver settings (its ``solver`` table, checked when read)."""
    return SolverSettings.from_table(getattr(block, "solver", None) or {})


class _HeldInputs:
    """What fmpy's CVodeSolver asks of its inputs: here they are held on the FMU already."""

    def apply(self, t, continuous=True, discrete=True, after_event=False):
        pass


class MEInstance(FMUInstance):
    """An FMI 2.0 Model Exchange FMU, with :class:`FMUInstance`'s protocol; its
    ``fmi2DoStep`` is a cffi callback that integrates (see the module docstring)."""

    F = {"set": "fmi2SetReal", "get": "fmi2GetReal", "step": "fmi2DoStep",
         "instantiate": "fmi2Instantiate"}
    #: FMI 2.0's function names -> this instance's standard's, in its messages (FMI 3.0:
    #: tmr_cosim.fmu.model_exchange3)
    RENAMED: dict = {}

    def _named(self, text: str) -> str:
        """``text`` with the FMI functions named as this instance's standard names them."""
        for old, new in self.RENAMED.items():
            text = text.replace(old, new)
        return text

    def __init__(self, name, interface, unzip_dir, echo_log=False, solver=None):
        self.settings = solver or SolverSettings()
        self._terminated = None
        self._failure = None
        #: integration statistics for run.json: sub-steps, right-hand sides, events
        self.counts = {"steps": 0, "derivatives": 0, "events": 0}
        super().__init__(name, interface, unzip_dir, echo_log)
        self._make_step()

    def _make_step(self):
        """The step the master calls: a cffi callback with fmi2DoStep's signature."""
        self._step_cb = _FFI.callback("int(void *, double, double, int)", self._c_do_step,
                                      error=3)
        self._do_step = self._step_cb

    def _slave(self, unzip_dir):
        from fmpy.fmi2 import FMU2Model

        iface = self.interface
        return FMU2Model(guid=iface.guid, unzipDirectory=unzip_dir,
                         modelIdentifier=iface.model_identifier, instanceName=self.name)

    def raw_functions(self):
        set_real, get_real = exported(self.slave.dll, ("fmi2SetReal", "fmi2GetReal"))
        return set_real, get_real, None, None

    # ------------------------------------------------------------- life cycle
    def exit_initialization(self):
        import numpy as np

        self._call(self._named("fmi2ExitInitializationMode"), self.slave.exitInitializationMode)
        self._t0 = self.time
        iface = self.interface
        self.nx, self.nz = iface.n_states, iface.n_event_indicators
        self.x, self.dx = np.zeros(self.nx), np.zeros(self.nx)
        self.z, self.z_prev = np.zeros(self.nz), np.zeros(self.nz)
        self._px, self._pdx, self._pz = (self._pointer(a) for a in (self.x, self.dx, self.z))
        try:
            self._next_event = None
            self._event_iteration(self.time)
            self._guard("fmi2EnterContinuousTimeMode", self.slave.enterContinuousTimeMode)
            self._read_states()
            if self.nz:
                self._guard("fmi2GetEventIndicators", self.slave.getEventIndicators,
                            self._pz, self.nz)
            self._solver = self._make_solver(self.time)
        except MEFailure as exc:
            self._failure = exc
            self.failed(exc.function, self.time, exc.status)
        if self._terminated is not None:
            raise FMUCallError(self.name, self._named("fmi2NewDiscreteStates"), self.time,
                               "terminate",
                               self.log + ["[error] the FMU asked to terminate the simulation "
                                           "in its initial event iteration"])

    @staticmethod
    def _pointer(array):
        import ctypes

        return array.ctypes.data_as(ctypes.POINTER(ctypes.c_double))

    def _make_solver(self, t):
        if self.settings.method != "cvode":
            return None
        from fmpy.sundials import CVodeSolver

        s = self.slave
        return CVodeSolver(
            nx=self.nx, nz=self.nz, get_x=s.getContinuousStates, set_x=s.setContinuousStates,
            get_dx=self._counted_derivatives, get_z=s.getEventIndicators,
            get_nominals=s.getNominalsOfContinuousStates, set_time=s.setTime,
            input=_HeldInputs(), startTime=t, maxStep=self.settings.max_step or math.inf,
            relativeTolerance=self.settings.rtol, maxNumSteps=100_000)

    def _counted_derivatives(self, dx, nx):
        self.counts["derivatives"] += 1
        self.slave.getDerivatives(dx, nx)

    def terminated_at(self):
        return self._terminated

    def failed(self, function, t, status):
        if self._failure is not None:  # the call inside the integration that failed
            function, self._failure = self._failure.function, None
        super().failed(self._named(function), t, status)

    def free(self):
        self._solver = None
        super().free()

    # ----------------------------------------------------------- integration
    def _guard(self, function, fn, *args):
        """One FMI call of the integration; its failure as :class:`MEFailure`."""
        from fmpy.fmi1 import FMICallException

        try:
            return fn(*args)
        except FMICallException as exc:
            raise call_failed(self._named(function), exc.status) from None

    def _read_states(self):
        if self.nx:
            self._guard("fmi2GetContinuousStates", self.slave.getContinuousStates, self._px,
                        self.nx)

    def _grid_end(self, t, h):
        """Where the step ends: the master's next grid point ``t0 + (k + 1) h`` where ``t + h``
        is it to round-off (the next step starts there, to the bit), else ``t + h``."""
        end = t + h
        k = round((end - self._t0) / h)
        grid = self._t0 + k * h
        return grid if _close(grid, end) else end

    def _advance(self, t, h):
        """The integration over the step from ``t`` (MEFailure where it fails)."""
        # RK4 ends at t + h, as this project's Co-Simulation blocks do; Euler and CVODE at the
        # grid's next time (fmpy's rule)
        end = t + h if self.settings.method == "rk4" else self._grid_end(t, h)
        self._step = (t, end, h)
        self._integrate(t, end)

    def _c_do_step(self, c, t, h, flag):
        try:
            self._advance(t, h)
            return 2 if self.terminated_at() is not None else 0
        except MEFailure as exc:
            self._failure = exc
            self.log.append(self._named(f"[error] {exc}"))
            return 3 if exc.status < 3 else exc.status
        except Exception as exc:  # fmpy's solver raises RuntimeError; anything else too
            self._failure = MEFailure("fmi2DoStep", str(exc))
            self.log.append(f"[error] {type(exc).__name__}: {exc}")
            return 3

    def _integrate(self, t, t_end):
        """From ``t`` to ``t_end``: sub-steps, time events, state events, step events."""
        s = self.slave
        if self._solver is not None and self.interface.has_inputs:
            self._read_states()
            self._solver.reset(t)  # the inputs jumped at t
        n = at_once = 0
        while t < t_end and not _close(t, t_end):
            target, time_event = t_end, False
            pending = self._next_event
            if pending is not None and (pending < target or _close(pending, target)):
                # an event at (or, from an FMU that was late to say, before) t is handled at t
                target, time_event = (t, True) if pending <= t or _close(pending, t) \
                    else (pending, True)
            if target == t:
                at_once += 1
                if at_once > MAX_EVENT_ITERATIONS:
                    raise MEFailure("fmi2NewDiscreteStates",
                                    f"time events at t = {t:.9g} s do not advance: "
                                    f"{MAX_EVENT_ITERATIONS} events at the same time, each "
                                    "giving nextEventTime = t again")
                event, t_new = False, t
            elif self._solver is not None:
                event, t_new = self._cvode(t, target)
            else:
                event, t_new = self._fixed(t, target)
            time_event = time_event and _close(t_new, target)
            t = t_new
            n += 1
            if self._terminated is not None:
                return
            if time_event or event:
                self.counts["events"] += 1
                self._guard("fmi2EnterEventMode", s.enterEventMode)
                self._event_iteration(t)
                if self._terminated is not None:
                    return
                self._guard("fmi2EnterContinuousTimeMode", s.enterContinuousTimeMode)
                self._read_states()
                if self.nz:
                    self._guard("fmi2GetEventIndicators", s.getEventIndicators, self._pz,
                                self.nz)
                if self._solver is not None:
                    self._solver.reset(t)
        if n == 0:  # a step shorter than round-off: the time set, nothing to integrate
            self._guard("fmi2SetTime", s.setTime, t_end)

    def _event_iteration(self, t):
        for _ in range(MAX_EVENT_ITERATIONS):
            (needed, terminate, _nominals, _values, defined,
             next_time) = self._guard("fmi2NewDiscreteStates", self.slave.newDiscreteStates)
            if terminate:
                self._terminated = t
                return
            if not needed:
                self._next_event = float(next_time) if defined else None
                return
        raise MEFailure("fmi2NewDiscreteStates",
                        f"the event iteration at t = {t:.9g} s did not settle: "
                        f"newDiscreteStatesNeeded after {MAX_EVENT_ITERATIONS} calls of "
                        "fmi2NewDiscreteStates")

    def _fixed(self, t, target):
        """Euler or RK4 sub-steps from ``t`` to ``target``; (an event, the time).

        ``n`` equal sub-steps of at most ``step`` (one where it is 0).  Euler's sub-step is
        the difference of the grid's times (fmpy's rule: ``t_{k+1} - t_k``), RK4's is the
        communication step ``h`` over ``n`` and its stages at ``t + i h/n (+ h/2n)`` (the
        rule of this project's Co-Simulation blocks), so each equals the other tool's to the
        bit where both integrate the same right-hand side."""
        s, x, nx = self.slave, self.x, self.nx
        whole = t == self._step[0] and target == self._step[1]
        span = self._step[2] if whole else target - t
        max_step = self.settings.step
        n = max(1, math.ceil(span / max_step - 1e-9)) if max_step else 1
        rk4 = self.settings.method == "rk4"
        dt, start = span / n, t
        for k in range(n):
            if rk4:
                t_next = target if k == n - 1 else start + (k + 1) * dt
                if nx:
                    x[:] = self._rk4(start + k * dt, dt)
            else:
                t_next = target if k == n - 1 else start + span * (k + 1) / n
                if nx:
                    x += (t_next - t) * self._derivatives(t, None)
            if nx:
                self._check_finite(x, "state", t_next)
            self._guard("fmi2SetTime", s.setTime, t_next)
            if nx:
                self._guard("fmi2SetContinuousStates", s.setContinuousStates, self._px, nx)
            self.counts["steps"] += 1
            t = t_next
            state_event = bool(self.nz) and self._state_event()
            if self._completed(t) or state_event:
                return True, t
        return False, t

    def _completed(self, t) -> bool:
        """fmi2CompletedIntegratorStep where the FMU needs it: True for a step event (a
        request to terminate is noted, and ends the step)."""
        if not self.interface.needs_completed_integrator_step:
            return False
        step_event, terminate = self._guard("fmi2CompletedIntegratorStep",
                                            self.slave.completedIntegratorStep)
        if terminate:
            self._terminated = t
            return True
        return bool(step_event)

    def _derivatives(self, t, states):
        """The derivatives at ``t`` (the FMU's current states where ``states`` is None)."""
        s = self.slave
        if states is not None:
            self._guard("fmi2SetTime", s.setTime, t)
            self.x_stage[:] = states
            self._guard("fmi2SetContinuousStates", s.setContinuousStates, self._pstage,
                        self.nx)
        self._guard("fmi2GetDerivatives", s.getDerivatives, self._pdx, self.nx)
        self.counts["derivatives"] += 1
        self._check_finite(self.dx, "derivative", t)
        return self.dx.copy()

    def _rk4(self, t, dt):
        import numpy as np

        if not hasattr(self, "x_stage"):
            self.x_stage = np.zeros(self.nx)
            self._pstage = self._pointer(self.x_stage)
        x = self.x.copy()
        k1 = self._derivatives(t, x)
        k2 = self._derivatives(t + dt / 2, x + dt / 2 * k1)
        k3 = self._derivatives(t + dt / 2, x + dt / 2 * k2)
        k4 = self._derivatives(t + dt, x + dt * k3)
        return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    def _check_finite(self, values, what, t):
        check_finite(values, what, t, self.interface.state_names)

    def _state_event(self) -> bool:
        """A sign change of an event indicator since the last sub-step (fmpy's rule)."""
        self.z_prev[:] = self.z
        self._guard("fmi2GetEventIndicators", self.slave.getEventIndicators, self._pz, self.nz)
        for before, now in zip(self.z_prev, self.z):
            if (before < 0 <= now) or (before > 0 >= now):
                return True
        return False

    def _cvode(self, t, target):
        state_event, _roots, t_new = self._solver.step(t, target)
        self.counts["steps"] += 1
        self._read_states()
        self._check_finite(self.x, "state", t_new)
        self._guard("fmi2SetTime", self.slave.setTime, t_new)
        return self._completed(t_new) or bool(state_event), t_new


def call_failed(function: str, status: int, block: str | None = None) -> MEFailure:
    """The failure of an FMI call of the integration that returned ``status``."""
    return MEFailure(function, f"{function} returned status {status}", status, block=block)


def check_finite(values, what: str, t: float, names, block: str | None = None) -> None:
    """:class:`MEFailure` naming the first of ``values`` (states or derivatives: ``what``,
    named by ``names``) that is not finite, if one is not."""
    import numpy as np

    if not np.all(np.isfinite(values)):
        j = int(np.flatnonzero(~np.isfinite(values))[0])
        name = names[j] if j < len(names) else f"#{j}"
        raise MEFailure("fmi2GetDerivatives" if what == "derivative" else "fmi2DoStep",
                        f"the {what} of state {name} is {values[j]} at t = {t:.9g} s",
                        block=block)


def _close(a: float, b: float) -> bool:
    """The same time to round-off (fmpy's isclose: 1e-9 relative to the larger, at least
    1e-12 absolute)."""
    return abs(a - b) <= max(1e-12, 1e-9 * max(abs(a), abs(b)))
