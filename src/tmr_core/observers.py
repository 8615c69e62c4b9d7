"""Extended state observers: FTESO (the paper's), LESO and FESO (docs/model.md "Observers").

All three estimate ``(v, omega, rho3, rho4)`` from the measured pose ``(x, y, theta)`` and the
applied torques, with model knowledge ``m, I, b, r``.  State order::

    (theta_hat, omega_hat, rho4_hat, psi_hat, v_hat, rho3_hat)

Angular subsystem, innovation ``e = theta - theta_hat``::

    theta_hat' = omega_hat + A1(e)
    omega_hat' = (b / (I r)) tau_omega + rho4_hat / I + A2(e)
    rho4_hat'  = A3(e)

Linear subsystem on the auxiliary output ``psi = x cos(theta) + y sin(theta)``, whose derivative
``v + omega (-x sin(theta) + y cos(theta))`` has no skid term, innovation ``e = psi - psi_hat``::

    psi_hat' = v_hat + omega_hat (-x sin(theta) + y cos(theta)) + A1(e)
    v_hat'   = tau_v / (m r) + rho3_hat / m + A2(e)
    rho3_hat' = A3(e)

Injections (what tells the observers apart):

- FTESO (eq. 13/18): ``A_i = mu_i sig^alpha_i(e) + eps_i sig^beta_i(e)``, plus ``Y tanh(e)`` in
  ``A3`` (**fix**: eq. 18 prints ``eps3 sig^alpha3`` and ``Y tanh(x)``).
- LESO (**choice**, ref. [41] with the same gains): ``A_i = mu_i e``.
- FESO (**choice**, ref. [26] with the same gains): ``A_i = mu_i sig^alpha_i(e)``.
"""
try:
    import cython
except ImportError:  # no Cython here: its annotations and decorators do nothing
    from ._cython import cython

if cython.compiled:  # the C library's functions, which Python's math calls too; sig as a
    #                  C function, the records as C structs (mathfn.pxd)
    from cython.cimports.libc.math import cos, sin, tanh
    from cython.cimports.libc.stdlib import free, malloc
    from cython.cimports.tmr_core.mathfn import sig
else:
    from math import cos, sin, tanh

    from .mathfn import State2, State3, State5, State6, sig  # noqa: F401

STATE_NAMES = ("theta_hat", "omega_hat", "rho4_hat", "psi_hat", "v_hat", "rho3_hat")
KINDS = ("FTESO", "LESO", "FESO")


@cython.dataclasses.dataclass(frozen=True)
@cython.cclass
class ObserverParams:
    """Model knowledge and gains of one observer; ``kind`` is FTESO, LESO or FESO."""

    kind: str = "FTESO"
    m: cython.double = 150.0
    I: cython.double = 35.0
    b: cython.double = 0.25
    r: cython.double = 0.1
    mu1: cython.double = 90.0
    mu2: cython.double = 270.0
    mu3: cython.double = 2700.0
    eps1: cython.double = 90.0
    eps2: cython.double = 270.0
    eps3: cython.double = 2700.0
    alpha1: cython.double = 0.8
    alpha2: cython.double = 0.6
    alpha3: cython.double = 0.4
    beta1: cython.double = 1.2
    beta2: cython.double = 1.4
    beta3: cython.double = 1.6
    Y: cython.double = 0.1
    #: ``kind`` as its index in KINDS, for the equations (which run without the GIL)
    code: cython.int = cython.dataclasses.field(init=False, default=0, repr=False,
                                                compare=False)

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"observer kind {self.kind!r} is not one of {', '.join(KINDS)}")
        if cython.compiled:
            self.code = KINDS.index(self.kind)
        else:
            object.__setattr__(self, "code", KINDS.index(self.kind))


@cython.ccall
@cython.nogil
@cython.exceptval(check=False)
def injections(e: cython.double, p: ObserverParams) -> State3:
    """``(A1(e), A2(e), A3(e))`` of the observer kind ``p.kind``."""
    if p.code == 0:  # FTESO
        return (p.mu1 * sig(e, p.alpha1) + p.eps1 * sig(e, p.beta1),
                p.mu2 * sig(e, p.alpha2) + p.eps2 * sig(e, p.beta2),
                p.mu3 * sig(e, p.alpha3) + p.eps3 * sig(e, p.beta3) + p.Y * tanh(e))
    if p.code == 1:  # LESO
        return p.mu1 * e, p.mu2 * e, p.mu3 * e
    return p.mu1 * sig(e, p.alpha1), p.mu2 * sig(e, p.alpha2), p.mu3 * sig(e, p.alpha3)


@cython.ccall
@cython.nogil
@cython.exceptval(check=False)
def velocity_injection(e: cython.double, p: ObserverParams) -> cython.double:
    """``A2(e)`` alone: the velocity injection ``iota`` that the FXZNN law cancels (eq. 24-25)."""
    if p.code == 0:  # FTESO
        return p.mu2 * sig(e, p.alpha2) + p.eps2 * sig(e, p.beta2)
    if p.code == 1:  # LESO
        return p.mu2 * e
    return p.mu2 * sig(e, p.alpha2)


@cython.ccall
@cython.nogil
@cython.exceptval(check=False)
def psi_of(x: cython.double, y: cython.double, theta: cython.double) -> cython.double:
    """Auxiliary output ``psi = x cos(theta) + y sin(theta)``, m."""
    return x * cos(theta) + y * sin(theta)


def initial_state(x: float, y: float, theta: float) -> tuple[float, ...]:
    """Estimates at start: ``theta_hat, psi_hat`` on the first measurement, the rest zero."""
    return (theta, 0.0, 0.0, psi_of(x, y, theta), 0.0, 0.0)


@cython.ccall
@cython.nogil
@cython.exceptval(check=False)
def observer_rhs(state: State6, x: cython.double, y: cython.double, theta: cython.double,
                 tau_l: cython.double, tau_r: cython.double, p: ObserverParams) -> State6:
    """Time derivative of the observer state for a held measurement and held torques."""
    th_h: cython.double = state[0]
    w_h: cython.double = state[1]
    r4_h: cython.double = state[2]
    psi_h: cython.double = state[3]
    v_h: cython.double = state[4]
    r3_h: cython.double = state[5]
    c = cos(theta)
    s = sin(theta)
    a: State3 = injections(theta - th_h, p)
    b: State3 = injections(x * c + y * s - psi_h, p)
    tau_v = tau_l + tau_r
    tau_w = tau_l - tau_r
    return (w_h + a[0],
            p.b / (p.I * p.r) * tau_w + r4_h / p.I + a[1],
            a[2],
            v_h + w_h * (-x * s + y * c) + b[0],
            tau_v / (p.m * p.r) + r3_h / p.m + b[1],
            b[2])


@cython.cfunc
@cython.nogil
@cython.exceptval(check=False)
def _rhs_at(ti: cython.double, s: State6, u: State5, du: State5, ramped: cython.bint,
            t: cython.double, p: ObserverParams) -> State6:
    """:func:`observer_rhs` with the measurement and the torques ``u = (x, y, theta, tau_l,
    tau_r)`` held, or on their ramps ``u + du (ti - t)``."""
    if not ramped:
        return observer_rhs(s, u[0], u[1], u[2], u[3], u[4], p)
    dt = ti - t
    return observer_rhs(s, u[0] + du[0] * dt, u[1] + du[1] * dt, u[2] + du[2] * dt,
                        u[3] + du[3] * dt, u[4] + du[4] * dt, p)


_HELD: State5 = (0.0, 0.0, 0.0, 0.0, 0.0)


@cython.cfunc
@cython.inline
@cython.nogil
@cython.exceptval(check=False)
def _axpy(x: State6, c: cython.double, k: State6) -> State6:
    """``x + c k``, component by component (RK4's stages)."""
    return (x[0] + c * k[0], x[1] + c * k[1], x[2] + c * k[2], x[3] + c * k[3],
            x[4] + c * k[4], x[5] + c * k[5])


@cython.cfunc
@cython.inline
@cython.nogil
@cython.exceptval(check=False)
def _rk4_sum(x: State6, w: cython.double, k1: State6, k2: State6, k3: State6,
             k4: State6) -> State6:
    """``x + w (k1 + 2 k2 + 2 k3 + k4)``, component by component (RK4's update)."""
    return (x[0] + w * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
            x[1] + w * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
            x[2] + w * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]),
            x[3] + w * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3]),
            x[4] + w * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4]),
            x[5] + w * (k1[5] + 2.0 * k2[5] + 2.0 * k3[5] + k4[5]))


@cython.ccall
def observer_step(x: State6, u: State5, du, t: cython.double, h: cython.double,
                  n: cython.int, p: ObserverParams) -> State6:
    """The state after ``h`` from ``t``: ``n`` classical RK4 sub-steps (:func:`mathfn.rk4`,
    written out for the six states) with the measurement and the torques ``u = (x, y, theta,
    tau_l, tau_r)`` held (``du`` None) or on their ramps ``u + du (t' - t)``."""
    ramped: cython.bint = du is not None
    slopes: State5 = du if ramped else _HELD
    return observer_advance(x, u, slopes, ramped, t, h, n, p)


@cython.cfunc
@cython.nogil
@cython.exceptval(check=False)
def observer_advance(x: State6, u: State5, du: State5, ramped: cython.bint, t: cython.double,
                     h: cython.double, n: cython.int, p: ObserverParams) -> State6:
    """:func:`observer_step` with the slopes ``du`` used where ``ramped`` (no GIL needed: the
    blocks' C kernels call it, tmr_core.kernels)."""
    dt = h / n
    c = 0.5 * dt
    i: cython.int
    for i in range(n):
        ti = t + i * dt
        k1: State6 = _rhs_at(ti, x, u, du, ramped, t, p)
        k2: State6 = _rhs_at(ti + 0.5 * dt, _axpy(x, c, k1), u, du, ramped, t, p)
        k3: State6 = _rhs_at(ti + 0.5 * dt, _axpy(x, c, k2), u, du, ramped, t, p)
        k4: State6 = _rhs_at(ti + dt, _axpy(x, dt, k3), u, du, ramped, t, p)
        x = _rk4_sum(x, dt / 6.0, k1, k2, k3, k4)
    return x


@cython.ccall
def observer_step_sampled(x: State6, samples: tuple, h: cython.double, n: cython.int,
                          p: ObserverParams) -> State6:
    """:func:`observer_step` with the measurement and the torques given at every RK4 stage
    (an FMI 3.0 host's intermediate updates; the layout of
    :func:`tmr_core.plant.robot_step_sampled`).  Samples that equal ``u + du (t' - t)`` give
    :func:`observer_step`'s bits."""
    if cython.compiled:  # the samples as a C array of records
        k: cython.Py_ssize_t
        buf = cython.cast(cython.pointer(State5), malloc(len(samples) * cython.sizeof(State5)))
        for k in range(len(samples)):
            buf[k] = samples[k]
        x = observer_advance_sampled(x, buf, h, n, p)
        free(buf)
        return x
    return observer_advance_sampled(x, samples, h, n, p)


@cython.cfunc
@cython.nogil
@cython.exceptval(check=False)
def observer_advance_sampled(x: State6, samples: cython.pointer(State5), h: cython.double,
                             n: cython.int, p: ObserverParams) -> State6:
    """:func:`observer_step_sampled` over a C array of samples (a tuple in Python)."""
    dt = h / n
    c = 0.5 * dt
    i: cython.int
    for i in range(n):
        a: State5 = samples[3 * i]
        m: State5 = samples[3 * i + 1]
        e: State5 = samples[3 * i + 2]
        k1: State6 = observer_rhs(x, a[0], a[1], a[2], a[3], a[4], p)
        k2: State6 = observer_rhs(_axpy(x, c, k1), m[0], m[1], m[2], m[3], m[4], p)
        k3: State6 = observer_rhs(_axpy(x, c, k2), m[0], m[1], m[2], m[3], m[4], p)
        k4: State6 = observer_rhs(_axpy(x, dt, k3), e[0], e[1], e[2], e[3], e[4], p)
        x = _rk4_sum(x, dt / 6.0, k1, k2, k3, k4)
    return x


@cython.ccall
@cython.nogil
@cython.exceptval(check=False)
def iotas(state: State6, x: cython.double, y: cython.double, theta: cython.double,
          p: ObserverParams) -> State2:
    """``(iota_v, iota_omega) = (A2(psi - psi_hat), A2(theta - theta_hat))`` for this measurement."""
    return (velocity_injection(psi_of(x, y, theta) - state[3], p),
            velocity_injection(theta - state[0], p))
