"""The step plan of a run: one record (``runtime/tmr_plan.h``) that the compiled stepping
kernel and the Python loop both read.

:class:`StepPlan` lays out, for the blocks in stepping order, what one communication step
does: the inputs each block sets (copied as runs of consecutive outputs of one source, or set
on a line with ``fmi2SetRealInputDerivatives``), the outputs it reads after ``fmi2DoStep`` (the
ones other blocks, the metrics and the recorder need), and the FMI functions and buffers of its
instance.  The record is allocated with cffi from the declarations in ``tmr_plan.h``, the same
text ``stepper.c`` includes; :func:`python_step` is the kernel's step written in Python over the
same record (the oracle the kernel is tested against, bit for bit, and the path where no
kernel can be built).  A failing step is ``(block index, what, status)`` in both, ``what`` one
of :data:`FAILURES` (the enum ``tmr_step_failure``).
"""
from __future__ import annotations

import math

from tmr_core.mathfn import first_non_finite

from .fmu import _FFI, double_array, int_array
from .runtime import plan_declarations

_FFI.cdef(plan_declarations("PLAN"))
_ENUM = _FFI.typeof("enum tmr_step_failure").relements  # name -> value, as tmr_plan.h has it
SET_REAL, DO_STEP, GET_REAL, NON_FINITE, SET_DERIVATIVES, TERMINATED, EARLY_RETURN = (
    _ENUM[f"TMR_FAIL_{n}"] for n in ("SET_REAL", "DO_STEP", "GET_REAL", "NON_FINITE",
                                     "SET_DERIVATIVES", "TERMINATED", "EARLY_RETURN"))
#: the FMI function of each failure, FMI 2.0's and 3.0's (None: not a failing call)
FAILURES = {SET_REAL: "fmi2SetReal", DO_STEP: "fmi2DoStep", GET_REAL: "fmi2GetReal",
            NON_FINITE: None, SET_DERIVATIVES: "fmi2SetRealInputDerivatives",
            TERMINATED: None, EARLY_RETURN: "fmi2DoStep"}
FAILURES3 = {**FAILURES, SET_REAL: "fmi3SetFloat64", DO_STEP: "fmi3DoStep",
             GET_REAL: "fmi3GetFloat64", EARLY_RETURN: "fmi3DoStep"}
#: (sizeof tmr_plan, tmr_block, tmr_copy, tmr_ramp) as cffi lays them out, for the kernel's check
SIZES = tuple(_FFI.sizeof(t) for t in ("tmr_plan", "tmr_block", "tmr_copy", "tmr_ramp"))


#: above this communication step a non-finite output is likely the step's fault: the paper's
#: loop is stable up to 0.35 ms with interpolated inputs, 0.5 ms held (tmr-cosim study;
#: docs/model.md: 1 ms is unstable), so the default 0.1 ms gets no such hint
_STEP_HINT_ABOVE = 3e-4


class NonFiniteError(RuntimeError):
    """A block produced a non-finite value."""

    def __init__(self, block, port, t, value, step):
        self.block, self.port, self.time, self.value = block, port, t, value
        self.step = step
        msg = (f"{block}.{port} = {value} after the step to t = {t:.9g} s; the run is stopped")
        if step > _STEP_HINT_ABOVE:
            msg += (f". With the paper's gains a communication step of {step:g} s may be too "
                    f"large (docs/model.md: 1 ms is unstable); try --step-size {step / 10:g}")
        super().__init__(msg)

    def hint(self, scenario) -> str:
        """Where a block was swapped in and the step is one the paper's loop is stable at,
        the swapped block as the likelier cause (the step's hint pointed the wrong way)."""
        swapped = [f"{k[0]} ({origin[1]})" for k, origin in scenario.origins.items()
                   if len(k) == 1 and origin and "swap" in str(origin[1])]
        if not swapped or self.step > _STEP_HINT_ABOVE:
            return ""
        return (f"; the swapped-in block {', '.join(swapped)} is the likelier cause: the "
                f"paper's loop is stable at a step of {self.step:g} s with its own blocks")


def swap_hint(exc, scenario) -> str:
    """:meth:`NonFiniteError.hint` for a run's failure, "" for any other."""
    return exc.hint(scenario) if isinstance(exc, NonFiniteError) else ""


class Terminated(Exception):
    """An FMU ended the simulation (FMI 2.0: ``fmi2Discard`` from ``fmi2DoStep`` with
    ``fmi2Terminated`` set; FMI 3.0: ``fmi3DoStep``'s ``terminateSimulation``): the run ends
    there, cleanly, at ``time``."""

    def __init__(self, block: str, time: float, index: int, how: str):
        self.block, self.time, self.index, self.how = block, time, index, how
        super().__init__(f"{block} ended the simulation at t = {time:.9g} s ({how})")


class BlockPlan:
    """One block of the plan, as Python sees it: names, buffers and their views."""

    def __init__(self, index, name, inst):
        self.index, self.name, self.inst = index, name, inst
        self.in_names: list = []
        self.in_src: list = []     # (source BlockPlan, index into its outputs read)
        self.link_names: list = []
        self.rec_names: list = []
        #: interpolated inputs: (input index, source BlockPlan, its output index, extrapolate)
        self.ramp_spec: list = []
        self.keeps_snapshots = False  # a ramp reads this block's outputs at t_k, t_k-1
        #: ports of other types than Float64 (Python loop only): inputs as (port, VarType,
        #: source BlockPlan, index into its typed_out), outputs read after each step as
        #: (port, VarType), their values in typed_vals
        self.typed_in: list = []
        self.typed_out: list = []
        self.typed_vals: list = []
        #: the recorded columns in record order, (port, VarType); rec_names are the Float64
        #: ones (read into rec_buf), rec_typed the others
        self.rec_columns: list = []
        self.rec_typed: list = []

    def add_record(self, port, vtype):
        self.rec_columns.append((port, vtype))
        if vtype.canonical == "Float64":
            self.rec_names.append(port)
        else:
            self.rec_typed.append((port, vtype))

    def recorded(self) -> list:
        """The recorded values now, in record order (a Float64 one non-finite: the caller
        checks)."""
        real = self.inst.get(self.rec_buf) if self.rec_buf else ()
        if not self.rec_typed:
            return list(real)
        typed = iter(self._typed_recorded())
        real = iter(real)
        return [next(real) if vtype.canonical == "Float64" else next(typed)
                for _, vtype in self.rec_columns]

    def _typed_recorded(self) -> list:
        values = [None] * len(self.rec_typed)
        for vtype, vrs, idx in self._rec_groups:
            for k, v in zip(idx, self.inst.get_values(vtype, vrs)):
                values[k] = v
        return values

    def typed_index(self, port, vtype) -> int:
        """The index of output ``port`` among the typed outputs read after each step."""
        for k, (name, _) in enumerate(self.typed_out):
            if name == port:
                return k
        self.typed_out.append((port, vtype))
        return len(self.typed_out) - 1

    def _groups(self, items):
        """``[(VarType, [vr...], [index...])]``: one FMI call per type."""
        groups = {}
        for k, (port, vtype) in enumerate(items):
            g = groups.setdefault(vtype.name, (vtype, [], []))
            g[1].append(self.inst.interface.variables[port].vr)
            g[2].append(k)
        return list(groups.values())

    def get_typed(self):
        """Read the typed outputs (after a step, or in Initialization Mode)."""
        vals = self.typed_vals
        for vtype, vrs, idx in self._out_groups:
            for k, v in zip(idx, self.inst.get_values(vtype, vrs)):
                vals[k] = v

    def gather_typed(self) -> list:
        """The typed inputs' values, from their sources' latest typed outputs."""
        return [src.typed_vals[j] for _, _, src, j in self.typed_in]

    def set_typed(self, values):
        for vtype, vrs, idx in self._in_groups:
            self.inst.set_values(vtype, vrs, [values[k] for k in idx])

    def allocate(self):
        inst = self.inst
        self.typed_vals = [None] * len(self.typed_out)
        self._out_groups = self._groups(self.typed_out)
        self._in_groups = self._groups([(port, vtype) for port, vtype, _, _ in self.typed_in])
        self._rec_groups = self._groups(self.rec_typed)
        self.in_buf = inst.real_buffers(self.in_names) if self.in_names else None
        self.link_buf = inst.real_buffers(self.link_names) if self.link_names else None
        self.rec_buf = inst.real_buffers(self.rec_names) if self.rec_names else None
        #: the outputs read after each step (memoryview): what the observers read
        self.links = self.link_buf.view if self.link_buf else None
        self.n_in = self.in_buf.n if self.in_buf else 0
        self.n_link = self.link_buf.n if self.link_buf else 0
        self.snap = self.prev = None
        if self.keeps_snapshots:
            self.snap, self.snap_view = double_array(self.n_link)
            self.prev, self.prev_view = double_array(self.n_link)
        self.deriv_buf = self.orders = None
        if self.ramp_spec:
            self.deriv_buf = inst.real_buffers([self.in_names[i] for i, *_ in self.ramp_spec])
            self.orders = int_array([1] * len(self.ramp_spec))

    def copies(self) -> list:
        """Where the inputs come from, as runs of consecutive inputs fed by consecutive outputs
        of one source: ``(dst, source index, source offset, count)``."""
        runs = []
        for i, (src, j) in enumerate(self.in_src):
            if runs and runs[-1][1] == src.index and runs[-1][0] + runs[-1][3] == i and \
                    runs[-1][2] + runs[-1][3] == j:
                dst, s, off, count = runs[-1]
                runs[-1] = (dst, s, off, count + 1)
            else:
                runs.append((i, src.index, j, 1))
        return runs

    def check_links(self, t, step):
        """A :class:`NonFiniteError` naming the first output read after the step (Float64,
        or of another floating type) that is not finite."""
        values = self.links
        if values is not None and not math.isfinite(sum(values)):
            # no non-finite value among finite ones: the sum overflowed
            port, value = first_non_finite(self.link_names, values) or ("outputs", float("inf"))
            raise NonFiniteError(self.name, port, t, value, step)
        bad = self.typed_non_finite()
        if bad:
            raise NonFiniteError(self.name, bad[0], t, bad[1], step)

    def typed_non_finite(self, columns=None, values=None):
        """``(port, value)`` of the first floating value of another type than Float64 that
        is not finite: of the typed outputs read after a step, or of ``values`` of the
        ``columns`` given; None where all are."""
        if columns is None:
            columns, values = self.typed_out, self.typed_vals
        for (port, vtype), value in zip(columns, values):
            if vtype.kind == "float" and vtype.canonical != "Float64" and \
                    not math.isfinite(value):
                return port, value
        return None


class StepPlan:
    """The record of a run's step plan (see the module docstring), built from the blocks'
    :class:`BlockPlan` once they are wired and allocated."""

    def __init__(self, blocks: list, jacobi: bool):
        self.blocks = blocks
        self.jacobi = jacobi
        keep = self._keep = []  # every cffi object the record points into
        self.record = _FFI.new("tmr_plan *")
        self.table = _FFI.new("tmr_block[]", max(1, len(blocks)))
        self.record.blocks = self.table
        self.record.n_blocks = len(blocks)
        self.record.jacobi = int(jacobi)
        self.record.steps = 0
        self.record.at_block = -1
        #: some block moves values of other types (only the Python loop does that)
        self.typed = any(p.typed_in or p.typed_out for p in blocks)
        self.flags = _FFI.new("_Bool[3]")  # fmi3DoStep's event, terminate, early return
        self.ended = None
        for b, p in zip(self.table, blocks):
            inst = p.inst
            if inst.fmi3:
                b.fmi3 = 1
                b.set_f64, b.get_f64, b.do_step3 = inst._set_real, inst._get_real, inst._do_step
            else:
                b.set_real, b.get_real, b.do_step = inst._set_real, inst._get_real, inst._do_step
                if inst._set_derivs is not None:
                    b.set_derivs = inst._set_derivs
            b.component = inst.component
            # another tool's FMU steps with the GIL released (the watchdog: observers.py)
            b.release_gil = 0 if inst.interface.has_tmr_runtime else 1
            if p.in_buf:
                b.in_vrs, b.in_vals, b.n_in = p.in_buf.vrs, p.in_buf.values, p.in_buf.n
            if p.link_buf:
                b.link_vrs, b.link_vals, b.n_link = (p.link_buf.vrs, p.link_buf.values,
                                                     p.link_buf.n)
            copies = p.copies()
            if copies:
                table = _FFI.new("tmr_copy[]", [dict(dst=d, src_block=s, src_off=o, count=c)
                                                for d, s, o, c in copies])
                keep.append(table)
                b.copies, b.n_copies = table, len(copies)
            if p.rec_buf and not p.rec_typed:  # the kernel's row (Float64 columns only)
                b.rec_vrs, b.rec_vals, b.n_rec = (p.rec_buf.vrs, p.rec_buf.values,
                                                  p.rec_buf.n)
            if p.snap is not None:
                b.snap, b.prev = p.snap, p.prev
            if p.ramp_spec:
                ramps = _FFI.new("tmr_ramp[]", [dict(input=i, src_block=src.index, src_off=j,
                                                     extrapolate=int(ex))
                                                for i, src, j, ex in p.ramp_spec])
                keep.append(ramps)
                b.deriv_vrs, b.orders, b.derivs = p.deriv_buf.vrs, p.orders, p.deriv_buf.values
                b.ramps, b.n_ramps = ramps, len(p.ramp_spec)
                if inst.fmi3:  # answered by intermediate update (see tmr_plan.h)
                    values = _FFI.new("double[]", len(p.ramp_spec))
                    keep.append(values)
                    b.iu_vals = values
                    inst.iu_env[0] = _FFI.cast("void *", _FFI.addressof(b))
        self._envs = [p.inst.iu_env for p in blocks if getattr(p.inst, "iu_env", None)]

    def metrics(self, n_integrals: int, n_peaks: int, threshold: float):
        """The record's tables of ``n_integrals`` integrals and ``n_peaks`` peaks (what the C
        kernel's run adds to after each step), as lists of their entries: for
        tmr_cosim.observers' Metrics, which keeps its sums there."""
        ints = _FFI.new("tmr_integral[]", max(1, n_integrals))
        peaks = _FFI.new("tmr_peak[]", max(1, n_peaks))
        self._keep += [ints, peaks]
        rec = self.record
        rec.integrals, rec.n_integrals = ints, n_integrals
        rec.peaks, rec.n_peaks = peaks, n_peaks
        rec.threshold = threshold
        return [ints + i for i in range(n_integrals)], [peaks + i for i in range(n_peaks)]

    def release(self):
        """The FMI 3.0 instances' intermediate updates no longer reach this record."""
        for env in self._envs:
            env[0] = _FFI.NULL
        self._envs = []

    @property
    def address(self) -> int:
        return int(_FFI.cast("uintptr_t", self.record))

    def kernel(self, module):
        """The compiled kernel's ``Kernel`` on this record (it checks the record first)."""
        return module.Kernel(self.address, SIZES, self)

    def gather(self, i: int):
        """Copy block ``i``'s inputs from its sources' outputs (as the kernel does)."""
        b = self.table[i]
        blocks = self.table
        for j in range(b.n_copies):
            c = b.copies[j]
            _FFI.memmove(b.in_vals + c.dst, blocks[c.src_block].link_vals + c.src_off,
                         c.count * 8)


def python_step(plan: StepPlan, t: float, h: float):
    """One communication step of every block, as the kernel's ``step`` does it, over the same
    record: ``None``, or ``(block index, what failed, status)``.  Values of other types than
    Float64 (the blocks' typed inputs and outputs) are moved here too, through the instances.
    The record's ``at_block``, ``at_call`` and ``at_t`` say where it is, as the kernel's."""
    try:
        return _python_step(plan, t, h)
    finally:
        plan.record.at_block = -1


def _python_step(plan: StepPlan, t: float, h: float):
    rec = plan.record
    rec.at_t = t
    blocks = plan.table
    n = rec.n_blocks
    have_prev = rec.steps > 0
    rec.steps += 1
    memmove = _FFI.memmove
    for i in range(n):
        b = blocks[i]
        if b.snap != _FFI.NULL:
            memmove(b.prev, b.snap, b.n_link * 8)
            memmove(b.snap, b.link_vals, b.n_link * 8)
    jacobi = rec.jacobi
    typed = plan.typed
    pending = [None] * n
    if jacobi:
        for i in range(n):
            plan.gather(i)
            if typed and plan.blocks[i].typed_in:
                pending[i] = plan.blocks[i].gather_typed()
    for i in range(n):
        b = blocks[i]
        rec.at_block, rec.at_call = i, SET_REAL
        if b.n_in:
            failed = _set_inputs(plan, i, b, t, h, have_prev, jacobi)
            if failed:
                return failed
        if typed:
            p = plan.blocks[i]
            p.inst.time = t
            if p.typed_in:
                p.set_typed(pending[i] if jacobi else p.gather_typed())
        rec.at_call = DO_STEP
        failed = _step_block(plan, i, b, t, h)
        if failed:
            return failed
        if typed and plan.blocks[i].typed_out:
            plan.blocks[i].get_typed()
            if plan.blocks[i].typed_non_finite():
                return i, NON_FINITE, 0
        if plan.ended is not None:
            return plan.ended
    return None


def _set_inputs(plan, i, b, t, h, have_prev, jacobi):
    """Block ``i``'s Float64 inputs (and the slopes of its ramps) set; None or the failure."""
    if not jacobi:
        plan.gather(i)
    blocks = plan.table
    for j in range(b.n_ramps):
        r = b.ramps[j]
        src = blocks[r.src_block]
        snap = src.snap[r.src_off]
        b.in_vals[r.input] = snap
        b.derivs[j] = ((src.link_vals[r.src_off] - snap) / h if not r.extrapolate
                       else (snap - src.prev[r.src_off]) / h if have_prev else 0.0)
    if b.fmi3:
        rc = b.set_f64(b.component, b.in_vrs, b.n_in, b.in_vals, b.n_in)
    else:
        rc = b.set_real(b.component, b.in_vrs, b.n_in, b.in_vals)
    if rc > 1:
        return i, SET_REAL, rc
    if b.fmi3:
        b.step_t = t  # its ramps start here (the intermediate updates)
        b.iu_status = 0
    elif b.n_ramps:
        rc = b.set_derivs(b.component, b.deriv_vrs, b.n_ramps, b.orders, b.derivs)
        if rc > 1:
            return i, SET_DERIVATIVES, rc
    return None


def _step_block(plan, i, b, t, h):
    """Block ``i``'s step and its Float64 outputs read and checked; None or the failure (an
    FMI 3.0 block that ends the simulation is noted in ``plan.ended``, its outputs read)."""
    plan.ended = None
    if b.fmi3:
        flags = plan.flags
        b.last_time = t + h
        rc = b.do_step3(b.component, t, h, True, flags, flags + 1, flags + 2,
                        _FFI.addressof(b, "last_time"))
        if rc <= 1 and (flags[1] or flags[2]):
            plan.ended = (i, TERMINATED if flags[1] else EARLY_RETURN, rc)
    else:
        rc = b.do_step(b.component, t, h, 1)
    if rc > 1:
        return i, DO_STEP, rc
    if b.fmi3 and b.iu_status > 1:
        return i, SET_REAL, b.iu_status
    if b.n_link:
        if b.fmi3:
            rc = b.get_f64(b.component, b.link_vrs, b.n_link, b.link_vals, b.n_link)
        else:
            rc = b.get_real(b.component, b.link_vrs, b.n_link, b.link_vals)
        if rc > 1:
            return i, GET_REAL, rc
        total = 0.0
        vals = b.link_vals
        for j in range(b.n_link):
            total += vals[j]
        if not math.isfinite(total):
            return i, NON_FINITE, 0
    return None


@_FFI.callback("void(void *, double, _Bool, _Bool, _Bool, _Bool, _Bool *, double *)")
def _python_intermediate_update(env, time, set_requested, get_allowed, step_finished,
                                can_return_early, early_return_requested, early_return_time):
    """The stepping kernel's ``tmr_intermediate_update`` in Python, for a process without the
    kernel: the same values, by the same operations."""
    if early_return_requested != _FFI.NULL:
        early_return_requested[0] = False
    if env == _FFI.NULL or not set_requested:
        return
    b = _FFI.cast("tmr_iu_env *", env).block
    if b == _FFI.NULL or not b.n_ramps or b.iu_vals == _FFI.NULL:
        return
    for j in range(b.n_ramps):
        b.iu_vals[j] = b.in_vals[b.ramps[j].input] + b.derivs[j] * (time - b.step_t)
    rc = b.set_f64(b.component, b.deriv_vrs, b.n_ramps, b.iu_vals, b.n_ramps)
    if rc > b.iu_status:
        b.iu_status = rc


def intermediate_update_address() -> int:
    """The address of the function that answers FMI 3.0 intermediate updates: the stepping
    kernel's (C), else :func:`_python_intermediate_update`."""
    from . import runtime

    module = runtime.stepper()
    if module is not None:
        return module.intermediate_update
    return int(_FFI.cast("uintptr_t", _python_intermediate_update))
