"""The tracked mobile robot (the plant), docs/model.md, section "TrackedRobot".

States ``(x, y, theta, v, omega)`` in m, m, rad, m/s, rad/s.

Kinematics with a lateral skid velocity ``xi`` (**fix** of the paper's A(q)):
``x' = v cos(theta) - xi sin(theta)``, ``y' = v sin(theta) + xi cos(theta)``, ``theta' = omega``.

Dynamics: ``m v' = tau_v / r + rho3``, ``I omega' = (b / r) tau_omega + rho4`` with
``tau_v = tau_l + tau_r``, ``tau_omega = tau_l - tau_r`` and the lumped disturbances
``rho3 = d_x cos(theta) + d_y sin(theta) + m xi omega``, ``rho4 = d_theta``
(**fix**: the paper's b, h and R are one quantity, the track half-width ``b``).
"""


try:
    import cython
except ImportError:  # no Cython here: its annotations and decorators do nothing
    from ._cython import cython

if cython.compiled:  # the C library's functions, which Python's math calls too
    from cython.cimports.libc.math import cos, sin
    from cython.cimports.libc.stdlib import free, malloc
else:
    from math import cos, sin

    #: the five states (and the five inputs): a tuple in Python, a C struct of doubles
    #: compiled (mathfn.pxd)
    from .mathfn import State2, State5  # noqa: F401

STATE_NAMES = ("x", "y", "theta", "v", "omega")


@cython.dataclasses.dataclass(frozen=True)
@cython.cclass
class RobotParams:
    """Physical parameters (Table 3 of the paper)."""

    m: cython.double = 150.0   # kg, mass
    I: cython.double = 35.0    # kg m^2, yaw inertia
    b: cython.double = 0.25    # m, half the distance between the tracks
    r: cython.double = 0.1     # m, sprocket radius
    xi: cython.double = 0.01   # m/s, lateral skid velocity


@cython.ccall
@cython.nogil
@cython.exceptval(check=False)
def lumped_disturbances(theta: cython.double, omega: cython.double, d_x: cython.double,
                        d_y: cython.double, d_theta: cython.double,
                        p: RobotParams) -> State2:
    """``(rho3, rho4)``: the generalized disturbance seen by the velocity dynamics, N and N m."""
    rho3 = d_x * cos(theta) + d_y * sin(theta) + p.m * p.xi * omega
    return rho3, d_theta


@cython.ccall
@cython.nogil
@cython.exceptval(check=False)
def robot_rhs(state: State5, tau_l: cython.double, tau_r: cython.double, d_x: cython.double,
              d_y: cython.double, d_theta: cython.double, p: RobotParams) -> State5:
    """Time derivative of ``(x, y, theta, v, omega)`` for held torques and disturbance."""
    theta: cython.double = state[2]
    v: cython.double = state[3]
    omega: cython.double = state[4]
    c = cos(theta)
    s = sin(theta)
    rho3 = d_x * c + d_y * s + p.m * p.xi * omega
    tau_v = tau_l + tau_r
    tau_w = tau_l - tau_r
    return (v * c - p.xi * s,
            v * s + p.xi * c,
            omega,
            (tau_v / p.r + rho3) / p.m,
            (p.b / p.r * tau_w + d_theta) / p.I)


@cython.cfunc
@cython.nogil
@cython.exceptval(check=False)
def _rhs_at(ti: cython.double, x: State5, u: State5, du: State5, ramped: cython.bint,
            t: cython.double, p: RobotParams) -> State5:
    """:func:`robot_rhs` with the inputs held at ``u``, or on their ramps ``u + du (ti - t)``."""
    if not ramped:
        return robot_rhs(x, u[0], u[1], u[2], u[3], u[4], p)
    dt = ti - t
    return robot_rhs(x, u[0] + du[0] * dt, u[1] + du[1] * dt, u[2] + du[2] * dt,
                     u[3] + du[3] * dt, u[4] + du[4] * dt, p)


_HELD: State5 = (0.0, 0.0, 0.0, 0.0, 0.0)


@cython.cfunc
@cython.inline
@cython.nogil
@cython.exceptval(check=False)
def _axpy(x: State5, c: cython.double, k: State5) -> State5:
    """``x + c k``, component by component (RK4's stages)."""
    return (x[0] + c * k[0], x[1] + c * k[1], x[2] + c * k[2], x[3] + c * k[3],
            x[4] + c * k[4])


@cython.cfunc
@cython.inline
@cython.nogil
@cython.exceptval(check=False)
def _rk4_sum(x: State5, w: cython.double, k1: State5, k2: State5, k3: State5,
             k4: State5) -> State5:
    """``x + w (k1 + 2 k2 + 2 k3 + k4)``, component by component (RK4's update)."""
    return (x[0] + w * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
            x[1] + w * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
            x[2] + w * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]),
            x[3] + w * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3]),
            x[4] + w * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4]))


@cython.ccall
def robot_step(x: State5, u: State5, du, t: cython.double, h: cython.double,
               n: cython.int, p: RobotParams) -> State5:
    """The state after ``h`` from ``t``: ``n`` classical RK4 sub-steps (:func:`mathfn.rk4`,
    written out for the five states) with the inputs ``u = (tau_l, tau_r, d_x, d_y,
    d_theta)`` held (``du`` None) or on their ramps ``u + du (t' - t)``."""
    ramped: cython.bint = du is not None
    slopes: State5 = du if ramped else _HELD
    return robot_advance(x, u, slopes, ramped, t, h, n, p)


@cython.cfunc
@cython.nogil
@cython.exceptval(check=False)
def robot_advance(x: State5, u: State5, du: State5, ramped: cython.bint, t: cython.double,
                  h: cython.double, n: cython.int, p: RobotParams) -> State5:
    """:func:`robot_step` with the slopes ``du`` used where ``ramped`` (no GIL needed: the
    blocks' C kernels call it, tmr_core.kernels)."""
    dt = h / n
    c = 0.5 * dt
    i: cython.int
    for i in range(n):
        ti = t + i * dt
        k1: State5 = _rhs_at(ti, x, u, du, ramped, t, p)
        k2: State5 = _rhs_at(ti + 0.5 * dt, _axpy(x, c, k1), u, du, ramped, t, p)
        k3: State5 = _rhs_at(ti + 0.5 * dt, _axpy(x, c, k2), u, du, ramped, t, p)
        k4: State5 = _rhs_at(ti + dt, _axpy(x, dt, k3), u, du, ramped, t, p)
        x = _rk4_sum(x, dt / 6.0, k1, k2, k3, k4)
    return x


@cython.ccall
def robot_step_sampled(x: State5, samples: tuple, h: cython.double, n: cython.int,
                       p: RobotParams) -> State5:
    """:func:`robot_step` with the inputs given at every RK4 stage instead of on ramps (an
    FMI 3.0 host's intermediate updates): ``samples[3 i]``, ``samples[3 i + 1]`` and
    ``samples[3 i + 2]`` are the inputs at ``t_i``, ``t_i + dt/2`` and ``t_i + dt`` of
    sub-step ``i`` (tmr_core.slave.BlockSlave.stage_inputs).  Samples that equal
    ``u + du (t' - t)`` give :func:`robot_step`'s bits."""
    if cython.compiled:  # the samples as a C array of records
        k: cython.Py_ssize_t
        buf = cython.cast(cython.pointer(State5), malloc(len(samples) * cython.sizeof(State5)))
        for k in range(len(samples)):
            buf[k] = samples[k]
        x = robot_advance_sampled(x, buf, h, n, p)
        free(buf)
        return x
    return robot_advance_sampled(x, samples, h, n, p)


@cython.cfunc
@cython.nogil
@cython.exceptval(check=False)
def robot_advance_sampled(x: State5, samples: cython.pointer(State5), h: cython.double,
                          n: cython.int, p: RobotParams) -> State5:
    """:func:`robot_step_sampled` over a C array of samples (a tuple in Python)."""
    dt = h / n
    c = 0.5 * dt
    i: cython.int
    for i in range(n):
        a: State5 = samples[3 * i]
        m: State5 = samples[3 * i + 1]
        e: State5 = samples[3 * i + 2]
        k1: State5 = robot_rhs(x, a[0], a[1], a[2], a[3], a[4], p)
        k2: State5 = robot_rhs(_axpy(x, c, k1), m[0], m[1], m[2], m[3], m[4], p)
        k3: State5 = robot_rhs(_axpy(x, c, k2), m[0], m[1], m[2], m[3], m[4], p)
        k4: State5 = robot_rhs(_axpy(x, dt, k3), e[0], e[1], e[2], e[3], e[4], p)
        x = _rk4_sum(x, dt / 6.0, k1, k2, k3, k4)
    return x
