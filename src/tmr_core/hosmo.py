"""HOSMO: a higher-order sliding-mode observer, the fourth observer (docs/model.md,
"Observers"; docs/own-block.md).  Not in the paper.

The same structure and state order as the other observers (:mod:`tmr_core.observers`)::

    (theta_hat, omega_hat, rho4_hat, psi_hat, v_hat, rho3_hat)

per channel (angular, on ``theta``; linear, on ``psi = x cos(theta) + y sin(theta)``) a
third-order extended state observer whose third state is the lumped disturbance; with ``e`` the
innovation, the injections are those of Levant's second-order robust exact differentiator in
its non-recursive form::

    A1(e) = lambda1 L^(1/3) sig^(2/3)(e)
    A2(e) = lambda2 L^(2/3) sig^(1/3)(e)
    z3'   = lambda3 L sign(e)              (rho_hat' = M lambda3 L sign(e), M = I or m)

A. Levant, "Higher-order sliding modes, differentiation and output-feedback control",
Int. J. Control 76 (2003) 924-941.  The gains and their reading are blocks/HOSMO.py's.

Stepped like the others: classical RK4 written out for the six states, the measurement and the
torques held, on their ramps, or given at every stage (an FMI 3.0 host's intermediate updates).
"""
try:
    import cython
except ImportError:  # no Cython here: its annotations and decorators do nothing
    from ._cython import cython

if cython.compiled:  # the C library's functions, which Python's math calls too; sig as a
    #                  C function, the records as C structs (mathfn.pxd)
    from cython.cimports.libc.math import cos, sin
    from cython.cimports.libc.stdlib import free, malloc
    from cython.cimports.tmr_core.mathfn import sig
else:
    from math import cos, sin

    from .mathfn import State2, State3, State5, State6, sig  # noqa: F401

STATE_NAMES = ("theta_hat", "omega_hat", "rho4_hat", "psi_hat", "v_hat", "rho3_hat")


@cython.dataclasses.dataclass(frozen=True)
@cython.cclass
class HosmoParams:
    """Model knowledge, the bounds ``L`` of both channels and Levant's three gains."""

    m: cython.double = 150.0
    I: cython.double = 35.0
    b: cython.double = 0.25
    r: cython.double = 0.1
    L_theta: cython.double = 1.0
    L_psi: cython.double = 1.0
    lambda1: cython.double = 2.0
    lambda2: cython.double = 2.12
    lambda3: cython.double = 1.1


def initial_state(x: float, y: float, theta: float) -> tuple[float, ...]:
    """Estimates at start: ``theta_hat, psi_hat`` on the first measurement, the rest zero (as
    the other observers', tmr_core.observers.initial_state)."""
    return (theta, 0.0, 0.0, x * cos(theta) + y * sin(theta), 0.0, 0.0)


@cython.cfunc
@cython.inline
@cython.nogil
@cython.exceptval(check=False)
def _sign(e: cython.double) -> cython.double:
    """``sign(e)``: 1, -1, or 0 at 0."""
    if e > 0.0:
        return 1.0
    if e < 0.0:
        return -1.0
    return 0.0


@cython.ccall
@cython.nogil
@cython.exceptval(check=False)
def hosmo_injections(e: cython.double, L: cython.double, p: HosmoParams) -> State3:
    """``(A1(e), A2(e), z3'(e))`` of one channel for the innovation ``e`` and the bound ``L``."""
    return (p.lambda1 * L ** (1.0 / 3.0) * sig(e, 2.0 / 3.0),
            p.lambda2 * L ** (2.0 / 3.0) * sig(e, 1.0 / 3.0),
            p.lambda3 * L * _sign(e))


@cython.ccall
@cython.nogil
@cython.exceptval(check=False)
def hosmo_velocity_injection(e: cython.double, L: cython.double,
                             p: HosmoParams) -> cython.double:
    """``A2(e)`` alone: the velocity injection ``iota`` the FXZNN law cancels."""
    return p.lambda2 * L ** (2.0 / 3.0) * sig(e, 1.0 / 3.0)


@cython.ccall
@cython.nogil
@cython.exceptval(check=False)
def hosmo_rhs(state: State6, x: cython.double, y: cython.double, theta: cython.double,
              tau_l: cython.double, tau_r: cython.double, p: HosmoParams) -> State6:
    """Time derivative of the observer state for a held measurement and held torques."""
    th_h: cython.double = state[0]
    w_h: cython.double = state[1]
    r4_h: cython.double = state[2]
    psi_h: cython.double = state[3]
    v_h: cython.double = state[4]
    r3_h: cython.double = state[5]
    c = cos(theta)
    s = sin(theta)
    a: State3 = hosmo_injections(theta - th_h, p.L_theta, p)
    b: State3 = hosmo_injections(x * c + y * s - psi_h, p.L_psi, p)
    return (w_h + a[0],
            p.b / (p.I * p.r) * (tau_l - tau_r) + r4_h / p.I + a[1],
            p.I * a[2],
            v_h + w_h * (-x * s + y * c) + b[0],
            (tau_l + tau_r) / (p.m * p.r) + r3_h / p.m + b[1],
            p.m * b[2])


@cython.cfunc
@cython.nogil
@cython.exceptval(check=False)
def _rhs_at(ti: cython.double, s: State6, u: State5, du: State5, ramped: cython.bint,
            t: cython.double, p: HosmoParams) -> State6:
    """:func:`hosmo_rhs` with ``u = (x, y, theta, tau_l, tau_r)`` held, or on their ramps
    ``u + du (ti - t)``."""
    if not ramped:
        return hosmo_rhs(s, u[0], u[1], u[2], u[3], u[4], p)
    dt = ti - t
    return hosmo_rhs(s, u[0] + du[0] * dt, u[1] + du[1] * dt, u[2] + du[2] * dt,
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
def hosmo_step(x: State6, u: State5, du, t: cython.double, h: cython.double,
               n: cython.int, p: HosmoParams) -> State6:
    """The state after ``h`` from ``t``: ``n`` classical RK4 sub-steps (:func:`mathfn.rk4`,
    written out) with ``u = (x, y, theta, tau_l, tau_r)`` held (``du`` None) or on their
    ramps ``u + du (t' - t)``."""
    ramped: cython.bint = du is not None
    slopes: State5 = du if ramped else _HELD
    return hosmo_advance(x, u, slopes, ramped, t, h, n, p)


@cython.cfunc
@cython.nogil
@cython.exceptval(check=False)
def hosmo_advance(x: State6, u: State5, du: State5, ramped: cython.bint, t: cython.double,
                  h: cython.double, n: cython.int, p: HosmoParams) -> State6:
    """:func:`hosmo_step` with the slopes ``du`` used where ``ramped`` (no GIL needed)."""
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
def hosmo_step_sampled(x: State6, samples: tuple, h: cython.double, n: cython.int,
                       p: HosmoParams) -> State6:
    """:func:`hosmo_step` with the inputs given at every RK4 stage (the layout of
    :func:`tmr_core.plant.robot_step_sampled`); samples on the ramps give its bits."""
    if cython.compiled:  # the samples as a C array of records
        k: cython.Py_ssize_t
        buf = cython.cast(cython.pointer(State5), malloc(len(samples) * cython.sizeof(State5)))
        for k in range(len(samples)):
            buf[k] = samples[k]
        x = hosmo_advance_sampled(x, buf, h, n, p)
        free(buf)
        return x
    return hosmo_advance_sampled(x, samples, h, n, p)


@cython.cfunc
@cython.nogil
@cython.exceptval(check=False)
def hosmo_advance_sampled(x: State6, samples: cython.pointer(State5), h: cython.double,
                          n: cython.int, p: HosmoParams) -> State6:
    """:func:`hosmo_step_sampled` over a C array of samples (a tuple in Python)."""
    dt = h / n
    c = 0.5 * dt
    i: cython.int
    for i in range(n):
        a: State5 = samples[3 * i]
        m: State5 = samples[3 * i + 1]
        e: State5 = samples[3 * i + 2]
        k1: State6 = hosmo_rhs(x, a[0], a[1], a[2], a[3], a[4], p)
        k2: State6 = hosmo_rhs(_axpy(x, c, k1), m[0], m[1], m[2], m[3], m[4], p)
        k3: State6 = hosmo_rhs(_axpy(x, c, k2), m[0], m[1], m[2], m[3], m[4], p)
        k4: State6 = hosmo_rhs(_axpy(x, dt, k3), e[0], e[1], e[2], e[3], e[4], p)
        x = _rk4_sum(x, dt / 6.0, k1, k2, k3, k4)
    return x


@cython.ccall
@cython.nogil
@cython.exceptval(check=False)
def hosmo_iotas(state: State6, x: cython.double, y: cython.double, theta: cython.double,
                p: HosmoParams) -> State2:
    """``(iota_v, iota_omega) = (A2(psi - psi_hat), A2(theta - theta_hat))`` for this
    measurement."""
    psi = x * cos(theta) + y * sin(theta)
    return (hosmo_velocity_injection(psi - state[3], p.L_psi, p),
            hosmo_velocity_injection(theta - state[0], p.L_theta, p))
