"""The blocks' C kernels: each block's step with no Python in it (docs/runtime.md, "The step
in C"; the contract with the runtime is tmr_cosim/runtime/tmr_kernel.h).  A kernel holds a
block's variables (by value reference), state, input slopes and scratch in C memory, and steps
them with the core's nogil equations (:mod:`tmr_core.plant`, :mod:`~tmr_core.observers`, ...)
in the order of the block's Python hooks (``advance``, the inputs to the ends of their ramps,
``compute_outputs``), so a step gives the Python path's bits (tests/test_kernels.py).
:class:`tmr_core.slave.BlockSlave` makes one after initialization where the core is compiled;
the runtime then serves the step, the Real values and (Model Exchange) the outputs and
derivatives from it, the slave's Python only the rest (``load``/``store`` move the values
between the kernel and the slave).  Each kind declares its ports in the order its equations
take them (``io``), its parameters, its state, ``advance(t, h)``, ``outputs()`` and, with a
state, ``derivatives(dx)``.
"""
import cython

if not cython.compiled:  # Python serves the pure core through the blocks' hooks
    raise ImportError("tmr_core.kernels runs compiled only")

def _aligned(size):
    """``size`` bytes of zeros on cache lines of their own (64 bytes), or NULL."""
    p: cython.p_void = cython.NULL
    if posix_memalign(cython.address(p), 64, (size + 63) // 64 * 64) != 0:
        return cython.NULL
    memset(p, 0, (size + 63) // 64 * 64)
    return p


_KIND = {"parameter": TMR_KV_PARAMETER, "input": TMR_KV_INPUT, "output": TMR_KV_OUTPUT}


# What the runtime calls (tmr_kernel.h): the kernel object's step and, for Model Exchange,
# its right-hand side and outputs at the record's time, states and inputs (`owner` is a
# borrowed reference: the object owns the record).
def _step_entry(k, t, h):
    return cython.cast(Kernel, k.owner).step(t, h)


def _derivatives_entry(k, dx):
    cython.cast(Kernel, k.owner).derivatives(dx)


def _outputs_entry(k):
    cython.cast(Kernel, k.owner).outputs()


class Kernel:
    """What every kind shares: the C record, the memory, loading and storing, the step's frame
    (see the module docstring); a kind defines ``setup``, ``advance`` and ``outputs``, and
    ``load_state``/``store_state`` where it has a state."""

    def __cinit__(self):
        # what a step writes lies in memory of this kernel's own, on cache lines of its own:
        # two instances stepping on two threads share none (no false sharing)
        self.c = cython.cast(cython.pointer(tmr_kernel), _aligned(cython.sizeof(tmr_kernel)))
        self.state = cython.cast(cython.p_double, _aligned(8 * cython.sizeof(cython.double)))
        self.flags = cython.cast(cython.p_int, _aligned(4 * cython.sizeof(cython.int)))
        if not (self.c and self.state and self.flags):
            raise MemoryError("the kernel's memory")
        self.samples, self.n_samples, self.n_state = cython.NULL, 0, 0
        self.sub_h, self.sub_n = -1.0, 0

    def __dealloc__(self):
        if self.c:
            free(self.c.values)
            free(self.c.slopes)
            free(self.c.sloped)
            free(self.c.kind)
        free(self.c)
        free(self.state)
        free(self.flags)
        free(self.samples)

    def __init__(self, slave):
        variables = slave.VARIABLES
        n: cython.uint = len(variables) + 1  # the last: the time (FMI 3.0's independent one)
        self.c.values = cython.cast(cython.p_double, _aligned(n * cython.sizeof(cython.double)))
        self.c.slopes = cython.cast(cython.p_double, _aligned(n * cython.sizeof(cython.double)))
        self.c.sloped = cython.cast(cython.pointer(cython.uchar), _aligned(n))
        self.c.kind = cython.cast(cython.pointer(cython.uchar), _aligned(n))
        if not (self.c.values and self.c.slopes and self.c.sloped and self.c.kind):
            raise MemoryError("the kernel's memory")
        self.c.abi = TMR_KERNEL_ABI
        self.c.n_vr = n
        self.c.time_vr = n - 1
        self.names = [v.name for v in variables]
        self.vr = {v.name: i for i, v in enumerate(variables)}
        i: cython.uint
        i: cython.int
        self.n_ins = 0
        for i in range(n - 1):
            var = variables[i]
            self.c.kind[i] = _KIND[var.causality] if var.type == "Real" else TMR_KV_NONE
            if self.c.kind[i] == TMR_KV_INPUT:
                if self.n_ins == 20:
                    raise ValueError("a kernel takes at most 20 inputs")
                self.ins[self.n_ins] = i
                self.n_ins += 1
        self.c.kind[n - 1] = TMR_KV_TIME
        self.c.step, self.c.derivatives, self.c.outputs = (_step_entry, _derivatives_entry,
                                                           _outputs_entry)
        self.c.state, self.c.owner = self.state, cython.cast(cython.p_void, self)
        self.setup(slave)
        self.load(slave)

    def _ports(self, names):
        """The value references of ``names``, in this order, as ``io``."""
        for i, name in enumerate(names):
            self.io[i] = self.vr[name]

    def setup(self, slave):
        raise NotImplementedError

    # ---------------------------------------------------------------- Python's side
    def load(self, slave):
        """The slave's values, state and pending slopes into the kernel's memory."""
        c = self.c
        vr: cython.uint
        for vr in range(c.n_vr - 1):
            if c.kind[vr] != TMR_KV_NONE:
                c.values[vr] = getattr(slave, self.names[vr])
            c.slopes[vr] = 0.0
            c.sloped[vr] = 0
        c.values[c.time_vr] = slave.time
        c.ramped = 0
        for name, slope in slave._slopes.items():
            vr = self.vr[name]
            c.slopes[vr] = slope
            c.sloped[vr] = 1
            c.ramped = 1
        state = slave.state
        self.n_state = len(state)
        self.c.n_state = self.n_state
        for i in range(self.n_state):
            self.state[i] = state[i]
        self.load_extra(slave)

    def store(self, slave):
        """The kernel's values, state and pending slopes into the slave's attributes."""
        c = self.c
        vr: cython.uint
        for vr in range(c.n_vr - 1):
            if c.kind[vr] != TMR_KV_NONE:
                setattr(slave, self.names[vr], c.values[vr])
        slave.time = c.values[c.time_vr]
        slave._slopes = {self.names[vr]: c.slopes[vr] for vr in range(c.n_vr - 1)
                         if c.sloped[vr]}
        slave._ramp = None
        slave.state = tuple(self.state[i] for i in range(self.n_state))
        self.store_extra(slave)

    def load_extra(self, slave):
        pass

    def store_extra(self, slave):
        pass

    def capsule(self):
        """``(capsule of the C record, self)``: what the runtime keeps while it steps."""
        return PyCapsule_New(self.c, TMR_KERNEL_CAPSULE, cython.NULL), self

    # ---------------------------------------------------------------- the step, in C
    def step(self, t, h):
        """tmr_core.slave.BlockSlave.do_step, in C: advance, the inputs to the ends of their
        ramps, the outputs, the time, the state checked."""
        c = self.c
        rc = self.advance(t, h)
        j: cython.int
        vr: cython.int
        if rc == TMR_KS_OK:
            if c.ramped:  # in value-reference order, as the slave's dict of slopes
                for j in range(self.n_ins):
                    vr = self.ins[j]
                    if c.sloped[vr]:
                        c.values[vr] = c.values[vr] + c.slopes[vr] * h
            self.outputs()
        if c.ramped:  # a derivative applies to the one step that follows it
            for j in range(self.n_ins):
                vr = self.ins[j]
                c.slopes[vr] = 0.0
                c.sloped[vr] = 0
            c.ramped = 0
        if rc != TMR_KS_OK:
            return rc
        c.values[c.time_vr] = t + h
        total = 0.0
        i: cython.int
        for i in range(self.n_state):  # one test in the common case, as the Python path's
            total += self.state[i]
        if self.n_state and not isfinite(total):
            return TMR_KS_NON_FINITE
        return TMR_KS_OK

    def advance(self, t, h):
        return TMR_KS_OK

    def outputs(self):
        pass

    def derivatives(self, dx):  # Model Exchange: dx = the right-hand side (none: no state)
        pass

    def substeps(self, h):
        """The RK4 sub-steps of ``h`` (cached: a master keeps h), -1 for too many."""
        if h != self.sub_h:
            n = substeps_c(h, self.max_step)
            if n < 0:
                return -1
            self.sub_h, self.sub_n = h, n
        return self.sub_n

    def inputs5(self, first):
        """The five inputs ``io[first ..]`` now."""
        v = self.c.values
        io = self.io
        return (v[io[first]], v[io[first + 1]], v[io[first + 2]], v[io[first + 3]],
                v[io[first + 4]])

    def slopes5(self, first):
        s = self.c.slopes
        io = self.io
        return (s[io[first]], s[io[first + 1]], s[io[first + 2]], s[io[first + 3]],
                s[io[first + 4]])

    def asks(self):
        """Whether this step asks the host for its inputs at the RK4 stages (an FMI 3.0 host
        that answers intermediate updates, and no slopes set: BlockSlave.stage_inputs)."""
        return self.c.ask != cython.NULL and not self.c.ramped

    def ask_stages(self, first, t, h, n):
        """The inputs ``io[first ..]`` at every RK4 stage time into ``samples`` (the layout of
        tmr_core.plant.robot_step_sampled), asked of the host one time after the other, as
        BlockSlave.stage_inputs asks; 0, or -1 where the host's answer failed."""
        if 3 * n > self.n_samples:
            grown = cython.cast(cython.pointer(State5),
                                realloc(self.samples, 3 * n * cython.sizeof(State5)))
            if grown == cython.NULL:
                return -1
            self.samples, self.n_samples = grown, 3 * n
        dt = h / n
        self.samples[0] = self.inputs5(first)
        k: cython.int = 1
        i: cython.int
        for i in range(n):
            ti = t + i * dt
            if i > 0:
                if self.c.ask(self.c.ask_ctx, ti) != 0:
                    return -1
                self.samples[k] = self.inputs5(first)
                k += 1
            if self.c.ask(self.c.ask_ctx, ti + 0.5 * dt) != 0:
                return -1
            self.samples[k] = self.inputs5(first)
            if self.c.ask(self.c.ask_ctx, ti + dt) != 0:
                return -1
            self.samples[k + 1] = self.inputs5(first)
            k += 2
        return 0

    def put(self, i, value):
        """Output ``io[i]`` = value."""
        self.c.values[self.io[i]] = value


class RobotKernel(Kernel):
    """TrackedRobot: inputs (tau_l, tau_r, d_x, d_y, d_theta), state (x, y, theta, v, omega)."""

    def setup(self, slave):
        self._ports(("tau_l", "tau_r", "d_x", "d_y", "d_theta", "x", "y", "theta", "v",
                     "omega", "rho3", "rho4"))
        self.p = slave.params
        self.max_step = slave.max_step

    def advance(self, t, h):
        n = self.substeps(h)
        if n < 0:
            return TMR_KS_TOO_LONG
        s = self.state
        x: State5 = (s[0], s[1], s[2], s[3], s[4])
        if self.asks():
            if self.ask_stages(0, t, h, n) != 0:
                return TMR_KS_ASK_FAILED
            x = robot_advance_sampled(x, self.samples, h, n, self.p)
        else:
            x = robot_advance(x, self.inputs5(0), self.slopes5(0), self.c.ramped, t, h, n,
                              self.p)
        s[0], s[1], s[2], s[3], s[4] = x[0], x[1], x[2], x[3], x[4]
        return TMR_KS_OK

    def derivatives(self, dx):
        s = self.state
        u: State5 = self.inputs5(0)
        d: State5 = robot_rhs((s[0], s[1], s[2], s[3], s[4]), u[0], u[1], u[2], u[3], u[4],
                              self.p)
        dx[0], dx[1], dx[2], dx[3], dx[4] = d[0], d[1], d[2], d[3], d[4]

    def outputs(self):
        s = self.state
        i: cython.int
        for i in range(5):
            self.put(5 + i, s[i])
        u: State5 = self.inputs5(0)
        rho: State2 = lumped_disturbances(s[2], s[4], u[2], u[3], u[4], self.p)
        self.put(10, rho[0])
        self.put(11, rho[1])


class ObserverKernel(Kernel):
    """FTESO, LESO, FESO (and HOSMO, :class:`HosmoKernel`): inputs (x, y, theta, tau_l,
    tau_r), state (theta_hat, omega_hat, rho4_hat, psi_hat, v_hat, rho3_hat)."""

    def setup(self, slave):
        self._ports(("x", "y", "theta", "tau_l", "tau_r", "theta_hat", "omega_hat", "rho4_hat",
                     "psi_hat", "v_hat", "rho3_hat", "iota_v", "iota_omega"))
        self.hosmo = isinstance(slave.params, HosmoParams)
        if self.hosmo:
            self.hp = slave.params
        else:
            self.p = slave.params
        self.max_step = slave.max_step

    def advance(self, t, h):
        n = self.substeps(h)
        if n < 0:
            return TMR_KS_TOO_LONG
        s = self.state
        x: State6 = (s[0], s[1], s[2], s[3], s[4], s[5])
        if self.asks():
            if self.ask_stages(0, t, h, n) != 0:
                return TMR_KS_ASK_FAILED
            if self.hosmo:
                x = hosmo_advance_sampled(x, self.samples, h, n, self.hp)
            else:
                x = observer_advance_sampled(x, self.samples, h, n, self.p)
        elif self.hosmo:
            x = hosmo_advance(x, self.inputs5(0), self.slopes5(0), self.c.ramped, t, h, n,
                              self.hp)
        else:
            x = observer_advance(x, self.inputs5(0), self.slopes5(0), self.c.ramped, t, h, n,
                                 self.p)
        s[0], s[1], s[2], s[3], s[4], s[5] = x[0], x[1], x[2], x[3], x[4], x[5]
        return TMR_KS_OK

    def derivatives(self, dx):
        s = self.state
        x: State6 = (s[0], s[1], s[2], s[3], s[4], s[5])
        u: State5 = self.inputs5(0)
        d: State6 = (hosmo_rhs(x, u[0], u[1], u[2], u[3], u[4], self.hp) if self.hosmo
                     else observer_rhs(x, u[0], u[1], u[2], u[3], u[4], self.p))
        dx[0], dx[1], dx[2], dx[3], dx[4], dx[5] = d[0], d[1], d[2], d[3], d[4], d[5]

    def outputs(self):
        s = self.state
        i: cython.int
        for i in range(6):
            self.put(5 + i, s[i])
        x: State6 = (s[0], s[1], s[2], s[3], s[4], s[5])
        u: State5 = self.inputs5(0)
        if self.hosmo:
            io: State2 = hosmo_iotas(x, u[0], u[1], u[2], self.hp)
        else:
            io = iotas(x, u[0], u[1], u[2], self.p)
        self.put(11, io[0])
        self.put(12, io[1])


class HosmoKernel(ObserverKernel):
    """HOSMO: an observer kernel on HOSMO's equations (tmr_core.hosmo)."""


class KinematicKernel(Kernel):
    """KinematicController: algebraic, the outputs from the inputs set before the step."""

    def setup(self, slave):
        self._ports(("x", "y", "theta", "x_d", "y_d", "theta_d", "v_d", "omega_d", "dv_d",
                     "domega_d", "v_hat", "omega_hat", "v_c", "omega_c", "dv_c", "domega_c",
                     "x_e", "y_e", "theta_e"))
        self.p = slave.params

    def outputs(self):
        v = self.c.values
        io = self.io
        r: State7 = kinematic_c(v[io[0]], v[io[1]], v[io[2]], v[io[3]], v[io[4]], v[io[5]],
                                v[io[6]], v[io[7]], v[io[8]], v[io[9]], v[io[10]], v[io[11]],
                                self.p)
        self.put(12, r[0])
        self.put(13, r[1])
        self.put(14, r[2])
        self.put(15, r[3])
        self.put(16, r[4])
        self.put(17, r[5])
        self.put(18, r[6])


class FXZNNKernel(Kernel):
    """FXZNN: algebraic, the torques from the inputs set before the step."""

    def setup(self, slave):
        self._ports(("v_c", "omega_c", "dv_c", "domega_c", "v_hat", "omega_hat", "rho3_hat",
                     "rho4_hat", "iota_v", "iota_omega", "n_v", "n_omega", "tau_l", "tau_r",
                     "tau_v", "tau_omega", "e_v", "e_omega"))
        self.p = slave.params

    def outputs(self):
        v = self.c.values
        io = self.io
        r: State6 = fxznn_c(v[io[0]], v[io[1]], v[io[2]], v[io[3]], v[io[4]], v[io[5]],
                            v[io[6]], v[io[7]], v[io[8]], v[io[9]], v[io[10]], v[io[11]],
                            self.p)
        self.put(12, r[0])
        self.put(13, r[1])
        self.put(14, r[2])
        self.put(15, r[3])
        self.put(16, r[4])
        self.put(17, r[5])


class SourceKernel(Kernel):
    """The sources: after the step, the signal at its end (tmr_core.source_block)."""

    def advance(self, t, h):
        self.c.values[self.c.time_vr] = t + h
        return TMR_KS_OK


class FigureEightKernel(SourceKernel):

    def setup(self, slave):
        self._ports(("x_d", "y_d", "theta_d", "v_d", "omega_d", "dv_d", "domega_d"))
        self.p = slave.params

    def outputs(self):
        f: State7 = figure_eight_c(self.c.values[self.c.time_vr], self.p)
        self.put(0, f[0])
        self.put(1, f[1])
        self.put(2, unwrap_near(f[2], self.c.values[self.io[2]]))
        self.put(3, f[3])
        self.put(4, f[4])
        self.put(5, f[5])
        self.put(6, f[6])


class DisturbanceKernel(SourceKernel):

    def setup(self, slave):
        self._ports(("d_x", "d_y", "d_theta"))
        self.scale = slave.scale

    def outputs(self):
        d: State3 = disturbance(self.c.values[self.c.time_vr], self.scale)
        self.put(0, d[0])
        self.put(1, d[1])
        self.put(2, d[2])


class NoiseKernel(SourceKernel):

    def setup(self, slave):
        self._ports(("n_v", "n_omega"))
        self.kind = slave.kind

    def outputs(self):
        n: State2 = noise_c(self.c.values[self.c.time_vr], self.kind)
        self.put(0, n[0])
        self.put(1, n[1])


class MotorsKernel(Kernel):
    """TrackMotors: inputs (tau_l_cmd, tau_r_cmd), state (m_l, m_r), and whether a limit held
    each back during the last step (flags[0], flags[1])."""

    def setup(self, slave):
        self._ports(("tau_l_cmd", "tau_r_cmd", "tau_l", "tau_r", "sat_l", "sat_r", "saturated"))
        self.p = slave.params

    def load_extra(self, slave):
        self.flags[0], self.flags[1] = slave._limited

    def store_extra(self, slave):
        slave._limited = (bool(self.flags[0]), bool(self.flags[1]))

    def advance(self, t, h):
        v = self.c.values
        left: Step = motor_step(self.state[0], v[self.io[0]], h, self.p)
        right: Step = motor_step(self.state[1], v[self.io[1]], h, self.p)
        self.state[0], self.state[1] = left[0], right[0]
        self.flags[0], self.flags[1] = left[1], right[1]
        return TMR_KS_OK

    def outputs(self):
        trac = self.p.tau_trac
        m_l, m_r = self.state[0], self.state[1]
        tau_l = clip(m_l, trac)
        tau_r = clip(m_r, trac)
        sat_l = 1.0 if self.flags[0] or tau_l != m_l else 0.0
        sat_r = 1.0 if self.flags[1] or tau_r != m_r else 0.0
        self.put(2, tau_l)
        self.put(3, tau_r)
        self.put(4, sat_l)
        self.put(5, sat_r)
        self.put(6, sat_l if sat_l >= sat_r else sat_r)
