"""Track motors: the commanded torque -> the torque at the sprocket (docs/blocks.md
"TrackMotors").

Per track, over one step of length ``h`` with the command ``u`` held:

1. torque limit: ``s = clip(u, -tau_max, tau_max)``;
2. the motor torque ``m`` follows ``s`` through a first-order lag with a rate limit,
   ``dm/dt = clip((s - m) / T_m, -rate_max, rate_max)``, solved exactly (:func:`motor_step`);
3. traction: the ground takes at most ``tau_trac = mu m_robot g r / 2`` per track (half the
   robot's weight on each track, Coulomb friction ``mu``), so the applied torque is
   ``clip(m, -tau_trac, tau_trac)``; the rest slips the track.

``tau_max = inf``, ``rate_max = inf``, ``T_m = 0`` and ``mu = inf`` switch each limit off;
with all four off the applied torque is the command itself, bit for bit.
"""
import math

try:
    import cython
except ImportError:  # no Cython here: its annotations and decorators do nothing
    from ._cython import cython

if cython.compiled:  # the C library's exp, which Python's math.exp calls too
    from cython.cimports.libc.math import exp
else:
    from math import exp

INF = math.inf
if not cython.compiled:  # compiled: actuators.pxd declares it
    #: motor_step's result: the motor torque, and whether a limit acted (a C struct compiled)
    Step = cython.typedef(tuple[cython.double, cython.bint])


@cython.dataclasses.dataclass(frozen=True)
@cython.cclass
class MotorParams:
    tau_max: cython.double   # N m, torque limit of the motor at the sprocket
    rate_max: cython.double  # N m/s, largest rate of change of the motor torque
    T_m: cython.double       # s, time constant of the torque lag (0: none)
    tau_trac: cython.double  # N m, the most torque the ground takes per track


def traction_limit(mu: float, mass: float, g: float, r: float) -> float:
    """``mu mass g r / 2``: one track's share of the weight times friction, at radius ``r``
    (``inf`` for ``mu = inf``)."""
    return math.inf if mu == math.inf else mu * mass * g * r / 2.0


def instantaneous(p: MotorParams) -> bool:
    """No lag and no rate limit: the motor torque is the clipped command at every instant."""
    return p.T_m == 0.0 and p.rate_max == math.inf


@cython.ccall
@cython.nogil
@cython.exceptval(check=False)
def clip(x: cython.double, limit: cython.double) -> cython.double:
    """``x`` limited to ``[-limit, limit]`` (``x`` itself, exactly, when ``|x| <= limit``)."""
    if x > limit:
        return limit
    if x < -limit:
        return -limit
    return x


@cython.ccall
@cython.nogil
@cython.exceptval(check=False)
def motor_step(m: cython.double, u: cython.double, h: cython.double, p: MotorParams) -> Step:
    """The motor torque after ``h`` seconds from ``m`` with the command ``u`` held, and whether
    a limit (the torque clip or the rate limit) acted during the step.

    ``dm/dt = clip((s - m) / T_m, +-rate_max)`` with ``s = clip(u, tau_max)``: while
    ``|s - m| > rate_max T_m`` the torque moves at ``rate_max`` (a ramp), then it approaches
    ``s`` exponentially; both pieces are exact.
    """
    s = clip(u, p.tau_max)
    clipped: cython.bint = s != u
    e = s - m
    if p.T_m == 0.0:
        if p.rate_max == INF:
            return s, clipped
        d = p.rate_max * h
        if abs(e) <= d:
            return s, clipped
        return (m + d if e > 0 else m - d), True
    band = p.rate_max * p.T_m  # |s - m| at which the lag's rate equals rate_max
    if abs(e) <= band:
        return s - e * exp(-h / p.T_m), clipped
    t_ramp = (abs(e) - band) / p.rate_max  # time spent on the ramp
    sign = 1.0 if e > 0 else -1.0
    if h <= t_ramp:
        return m + sign * p.rate_max * h, True
    return s - sign * band * exp(-(h - t_ramp) / p.T_m), True
