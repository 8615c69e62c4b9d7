"""Co-simulation algorithms (after libcosim's): how the blocks of a run step and couple.

An :class:`Algorithm` owns the coupling and the step plan.  :meth:`~Algorithm.setup` lays the
plan out for the instantiated FMUs (which outputs each block reads, where each input comes
from, which inputs move on a line), :meth:`~Algorithm.initialize` brings every block to
consistent outputs at the start time, and :meth:`~Algorithm.do_step` advances them from the
time ``t`` of step ``k`` and returns the time reached.  :meth:`~Algorithm.finished` says
whether the run is done.  The :class:`~tmr_cosim.master.Execution` owns the life cycle and
calls only these.

- :class:`FixedStep`: Gauss-Seidel (``gauss-seidel``, the default) or Jacobi (``jacobi``) on
  the scenario's communication grid ``t_k = t_0 + k h`` (an integer counter), stepping in the
  compiled kernel where it can be built, else in :func:`tmr_cosim.plan.python_step`; the same
  bits either way (tested).
- :class:`StepControl`: Gauss-Seidel with a communication step chosen per step from an error
  estimate (one step of h against two of h/2, from saved FMU states); see its docstring.

Coupling (:func:`coupling`): every loop is broken at inputs that no output depends on directly;
over the step from t_k to t_k+1 an input fed by a block earlier in the Gauss-Seidel order sees
that block's value at t_k+1, one fed by a block later in the order (or under Jacobi) its value
at t_k.  With ``input_interpolation = "linear"``, an input of an FMU that declares
``canInterpolateInputs`` follows a line instead (see :func:`coupling`).
"""
from __future__ import annotations

import math

from . import runtime
from .plan import (DO_STEP, FAILURES, FAILURES3, NON_FINITE, TERMINATED, BlockPlan,
                   NonFiniteError, StepPlan, Terminated, python_step)

#: how an input moves over a step (:func:`coupling`)
HELD, HELD_NEXT, INTERPOLATED, EXTRAPOLATED = "held", "held-next", "interpolated", \
    "extrapolated"
#: between two blocks of the one ODE (tmr_cosim.fmu.ode_group): the source's value at every
#: right-hand side the solver evaluates
CONTINUOUS = "continuous"
_WHEN = {CONTINUOUS: "continuous (one ODE: at every right-hand side of its solver)",
         HELD: "held at its value at t_k",
         HELD_NEXT: "held at its value at t_k+1 (the source stepped first)",
         INTERPOLATED: "interpolated from its values at t_k and t_k+1",
         EXTRAPOLATED: "extrapolated from its values at t_k-1 and t_k"}


def coupling(checked) -> dict:
    """How each connection's input moves over a step: ``{connection: kind}``.

    ``held`` (at the source's value at t_k) and ``held-next`` (at its value at t_k+1, the
    source having stepped first): set once per step to the source's latest value
    (``input_interpolation = "none"``, or an FMU that does not declare
    ``canInterpolateInputs``).  With ``"linear"``, into an FMU that does: ``interpolated``
    where the source steps earlier in the Gauss-Seidel order (the input follows the line from
    the source's value at t_k to its value at t_k+1), ``extrapolated`` where it steps later, or
    under Jacobi (the line through t_k-1 and t_k).  Between two blocks of the one ODE
    (``ode_solver``): ``continuous``.

    The FMI calls, before the block's ``fmi2DoStep(t_k, h)``: ``fmi2SetReal`` gives the input
    its value at t_k (the source's output at t_k), and ``fmi2SetRealInputDerivatives`` (order
    1) the slope of that line: ``(y(t_k+1) - y(t_k)) / h`` interpolated, ``(y(t_k) -
    y(t_k-1)) / h`` extrapolated (0 in the first step, where there is no t_k-1).  FMI 2.0 sets
    inputs and their derivatives "with respect to the beginning of a communication time step".
    """
    sc = checked.scenario
    exp = sc.experiment
    pos = {n: i for i, n in enumerate(checked.order)}
    kinds = {}
    ode = {n for n, i in checked.interfaces.items() if i.kind == "me"} if exp.ode_solver \
        else set()
    for c in sc.connections:
        if c.src in ode and c.dst in ode:
            kinds[c] = CONTINUOUS
            continue
        earlier = exp.algorithm != "jacobi" and pos[c.src] < pos[c.dst]
        if exp.input_interpolation != "linear" or not ramps(checked, c) or \
                not is_float64(checked, c.src, c.src_port):
            kinds[c] = HELD_NEXT if earlier else HELD
        else:
            kinds[c] = INTERPOLATED if earlier else EXTRAPOLATED
    return kinds


def coupling_record(checked) -> dict:
    """What run.json records of the coupling each block got: ``{block: {input: kind}}``
    (:func:`coupling`'s kinds), in the stepping order."""
    kinds = coupling(checked)
    out = {}
    for name in checked.order:
        got = {c.dst_port: kinds[c] for c in checked.scenario.connections if c.dst == name}
        if got:
            out[name] = got
    return out


def ramps(checked, c) -> bool:
    """Whether connection ``c``'s input can follow a line over a step: its FMU declares
    ``canInterpolateInputs`` (FMI 2.0: the master sets the input's derivative) or, FMI 3.0,
    the input ``intermediateUpdate`` (the FMU asks for it inside the step and the master
    answers from the same line)."""
    iface = checked.interfaces[c.dst]
    return c.dst_port in iface.intermediate_inputs if iface.fmi3 else \
        iface.can_interpolate_inputs


def asked_inputs(checked, name: str) -> list:
    """The inputs of FMI 3.0 block ``name`` that this run ramps: what its instance requires
    by intermediate update (none: the master is not asked)."""
    kinds = coupling(checked)
    return [c.dst_port for c in checked.scenario.connections
            if c.dst == name and kinds[c] in (INTERPOLATED, EXTRAPOLATED)]


def is_float64(checked, block: str, port: str) -> bool:
    """Whether ``block.port`` is a Float64 (FMI 2.0 Real) variable: what the step plan's
    arrays and the C kernel carry."""
    vtype = checked.interfaces[block].variables[port].vtype
    return vtype is not None and vtype.canonical == "Float64"


def describe_order(checked) -> str:
    """What ``validate`` prints: the stepping order and how each input moves over a step."""
    sc = checked.scenario
    exp = sc.experiment
    kinds = coupling(checked)
    lines = [f"algorithm: {exp.algorithm}; input interpolation: {exp.input_interpolation}",
             "stepping order: " + " -> ".join(checked.order),
             "over the step from t_k to t_k+1, each input:"]
    rows = []
    for name in checked.order:
        iface = checked.interfaces[name]
        ft = iface.feedthrough_inputs
        ins = [c for c in sc.connections if c.dst == name]
        if not ins:
            continue
        rows.append((f"  {name} ({iface.model_name}):",))
        for c in ins:
            feed = "direct feedthrough" if c.dst_port in ft else "no direct feedthrough"
            rows.append((f"    {c.dst_port}", f"<- {c.src}.{c.src_port}", _WHEN[kinds[c]], feed))
    widths = [max((len(r[i]) for r in rows if len(r) > 1), default=0) for i in range(3)]
    for r in rows:
        if len(r) == 1:
            lines.append(r[0])
        else:
            lines.append(f"{r[0]:<{widths[0]}} {r[1]:<{widths[1]}}  {r[2]:<{widths[2]}}  {r[3]}")
    return "\n".join(lines)


class Algorithm:
    """The protocol :class:`~tmr_cosim.master.Execution` steps a run with (module docstring)."""

    name = ""
    #: the stepping path, for run.json ("C kernel" or "Python loop (why)")
    stepper = None
    _step = _kernel = None
    #: whether run_to takes many steps in one call (FixedStep on the C kernel)
    runs = False

    def __init__(self, checked):
        self.checked = checked

    @property
    def kernel(self):
        """The compiled stepping kernel on this plan (None: the Python loop steps)."""
        return self._kernel

    @property
    def record_every(self) -> int:
        """Record after every this many steps (and after the last)."""
        return self.checked.scenario.experiment.record_every

    def progress(self, k: int, t: float) -> int:
        """Steps done, as the progress line counts them (of ``experiment.n_steps``)."""
        return k

    def summary(self) -> dict:
        """What run.json adds about the algorithm's run (nothing, for a fixed grid)."""
        return {}

    def setup(self, instances: dict, watched=()) -> None:
        """Lay the plan out: ``instances`` by block name; ``watched``: further ``block.port``
        values to read after every step (the metrics').  Sets :attr:`blocks` (the
        :class:`~tmr_cosim.plan.BlockPlan` in stepping order), :attr:`columns` (the recorded
        ``block.port`` names, grouped by block in stepping order) and :attr:`terms`
        (``{"block.port": (block plan, index)}`` of every value read after a step)."""
        checked = self.checked
        sc = checked.scenario
        plans = {n: BlockPlan(i, n, instances[n]) for i, n in enumerate(checked.order)}
        real = {c: is_float64(checked, c.src, c.src_port) for c in sc.connections}
        for c in sc.connections:
            src = plans[c.src]
            if real[c] and c.src_port not in src.link_names:
                src.link_names.append(c.src_port)
        terms = {}
        for item in watched:  # integrated and watched values are read every step
            block, _, port = item.partition(".")
            if block not in plans or port not in checked.interfaces[block].variables:
                raise ValueError(f"no variable {item} to integrate or watch")
            if not is_float64(checked, block, port):
                raise ValueError(f"{item} is a {checked.interfaces[block].variables[port].type}"
                                 " variable: only Float64 (Real) values are integrated or "
                                 "watched")
            if port not in plans[block].link_names:
                plans[block].link_names.append(port)
            terms[item] = (plans[block], plans[block].link_names.index(port))
        kinds = coupling(checked)
        for c in sc.connections:
            dst, src = plans[c.dst], plans[c.src]
            if not real[c]:
                vtype = checked.interfaces[c.src].variables[c.src_port].vtype
                dst.typed_in.append((c.dst_port, checked.interfaces[c.dst].variables[
                    c.dst_port].vtype, src, src.typed_index(c.src_port, vtype)))
                continue
            dst.in_names.append(c.dst_port)
            dst.in_src.append((src, src.link_names.index(c.src_port)))
            if kinds[c] in (INTERPOLATED, EXTRAPOLATED):
                dst.ramp_spec.append((len(dst.in_names) - 1, src,
                                      src.link_names.index(c.src_port),
                                      kinds[c] == EXTRAPOLATED))
                src.keeps_snapshots = True
        for item in checked.record:
            block, _, port = item.partition(".")
            plans[block].add_record(port, checked.interfaces[block].variables[port].vtype)
        self.columns = [f"{n}.{p}" for n in checked.order for p, _ in plans[n].rec_columns]
        self.column_types = [v for n in checked.order for _, v in plans[n].rec_columns]
        for p in plans.values():
            p.allocate()
        self.blocks = [plans[n] for n in checked.order]
        self.terms = terms
        self.plan = StepPlan(self.blocks, sc.experiment.algorithm == "jacobi")
        self._step = self._stepper()

    def initialize(self) -> None:
        """Initialization Mode: after ``fmi2EnterInitializationMode`` every block's outputs
        (from start values and parameters) are read; then, in stepping order, each block's
        inputs are set from its sources and its outputs read again (FMI 2.0 allows
        set-then-get in Initialization Mode); ``fmi2ExitInitializationMode``; the outputs are
        read and checked."""
        blocks = self.blocks
        for p in blocks:
            p.inst.enter_initialization()
        for p in blocks:            # outputs from start values and parameters
            if p.link_buf:
                p.inst.get(p.link_buf)
            if p.typed_out:
                p.get_typed()
        for p in blocks:            # then propagate in dependency order
            if p.n_in:
                self.plan.gather(p.index)
                p.inst.set(p.in_buf)
            if p.typed_in:
                p.set_typed(p.gather_typed())
            if p.link_buf:
                p.inst.get(p.link_buf)
            if p.typed_out:
                p.get_typed()
        for p in blocks:
            p.inst.exit_initialization()
        start = self.checked.scenario.experiment.start
        for p in blocks:
            if p.link_buf:
                p.inst.get(p.link_buf)
            if p.typed_out:
                p.get_typed()
            p.check_links(start, 0.0)

    def finished(self, k: int, t: float) -> bool:
        raise NotImplementedError

    def do_step(self, k: int, t: float) -> float:
        raise NotImplementedError

    def release(self) -> None:
        """Drop what points into the instances (before they are freed): the stepper, and the
        plan that FMI 3.0 instances' intermediate updates read."""
        self._step = self._kernel = None
        if getattr(self, "plan", None) is not None:
            self.plan.release()

    # ------------------------------------------------------------- shared
    def _stepper(self):
        """``step(t, h)`` of the compiled kernel on this plan, or the Python loop's."""
        module = None if self.plan.typed else runtime.stepper()
        if module is None:
            why = ("the C kernel moves Float64 values only, and this plan connects ports of "
                   "other types" if self.plan.typed else runtime.stepper_reason())
            self.stepper = f"Python loop ({why})"
            plan = self.plan
            return lambda t, h: python_step(plan, t, h)
        self.stepper = "C kernel"
        self._kernel = self.plan.kernel(module)
        return self._kernel.step

    def raise_failure(self, failed, t: float, t_next: float, h: float):
        """Turn a failed step ``(block index, what, status)`` from ``t`` to ``t_next`` into
        the master's errors: :class:`~tmr_cosim.fmu.FMUCallError` or
        :class:`~tmr_cosim.plan.NonFiniteError`."""
        i, what, status = failed
        p = self.blocks[i]
        if what == NON_FINITE:
            p.check_links(t_next, h)  # raises NonFiniteError naming the port
            raise NonFiniteError(p.name, "outputs", t_next, math.inf, h)
        if what == TERMINATED:
            raise Terminated(p.name, self.table_time(i), i, "terminateSimulation")
        if what == DO_STEP and status == 2 and not p.inst.fmi3:
            end = p.inst.terminated_at()
            if end is not None:
                raise Terminated(p.name, end, i, "fmi2Terminated")
        p.inst.failed((FAILURES3 if p.inst.fmi3 else FAILURES)[what], t, status)

    def table_time(self, i: int) -> float:
        """Block ``i``'s lastSuccessfulTime after its last fmi3DoStep."""
        return float(self.plan.table[i].last_time)


class FixedStep(Algorithm):
    """Gauss-Seidel or Jacobi on the scenario's fixed communication grid."""

    def setup(self, instances, watched=()):
        super().setup(instances, watched)
        exp = self.checked.scenario.experiment
        self.name = exp.algorithm
        self.t0, self.h, self.n = exp.start, exp.step, exp.n_steps

    def finished(self, k, t):
        return k >= self.n

    def do_step(self, k, t):
        failed = self._step(t, self.h)
        t_next = self.t0 + (k + 1) * self.h
        if failed is not None:
            self.raise_failure(failed, t, t_next, self.h)
        return t_next

    @property
    def runs(self) -> bool:
        """Whether :meth:`run_to` can take many steps in one call (the C kernel steps)."""
        return self._kernel is not None

    def run_to(self, k: int, t: float, k_end: int, seconds: float):
        """The steps ``k`` .. ``k_end - 1`` from ``t`` in one call of the C kernel, which also
        adds the metrics after each (the plan's records), for at most about ``seconds`` of
        wall time: ``(steps done, their time, None)``, or, where a step failed, ``(steps
        done, their time, the failure)`` for :meth:`raise_failure`.  The same times as
        :meth:`do_step`'s, the same bits."""
        done, failed = self._kernel.run(t, self.t0, self.h, k, k_end, seconds)
        t_done = t if done == k else self.t0 + done * self.h
        return done, t_done, failed
