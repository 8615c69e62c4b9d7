"""Kinematic controller (eq. 21) and the FXZNN torque law (eq. 22-26), docs/model.md.

Kinematic controller (Kanayama's law), errors in the robot frame::

    x_e = cos(th)(x_d - x) + sin(th)(y_d - y),  y_e = -sin(th)(x_d - x) + cos(th)(y_d - y)
    theta_e = theta_d - theta
    v_c = v_d cos(theta_e) + k1 x_e,   omega_c = omega_d + k2 v_d y_e + k3 v_d sin(theta_e)

Their derivatives use the estimates in place of the unmeasured velocities::

    x_e' = omega_hat y_e - v_hat + v_d cos(theta_e),  y_e' = -omega_hat x_e + v_d sin(theta_e)
    theta_e' = omega_d - omega_hat

(the true ``y_e'`` also has ``-xi``, the skid the controller does not know).  **choice**: the
paper gives no k1, k2, k3; the defaults k1 = 2, k2 = 4, k3 = 4 make the lateral error critically
damped at v_d ~ 1 m/s (k3^2 = 4 k2).

FXZNN: error ``e_c = z_c - z_hat``, design formula ``e_c' = -gamma Phi(e_c) + n``, activation
(eq. 26, **fix**: the outer power keeps the sign so that Phi is odd)::

    phi(e) = sig^l2(g1 sig^l1(e) + g2 sig^(1 - 1/l1)(e)) + g3 e

torques (eq. 25, **fix** of the printed sign of gamma phi)::

    tau_v = m r (v_c' + gamma phi(e_v) - n_v - rho3_hat / m - iota_v)
    tau_omega = (I r / b)(omega_c' + gamma phi(e_omega) - n_omega - rho4_hat / I - iota_omega)
    tau_l = (tau_v + tau_omega) / 2,  tau_r = (tau_v - tau_omega) / 2
"""
try:
    import cython
except ImportError:  # no Cython here: its annotations and decorators do nothing
    from ._cython import cython

if cython.compiled:  # the C library's functions, which Python's math calls too; sig as a
    #                  C function, the records as C structs (mathfn.pxd)
    from cython.cimports.libc.math import cos, sin
    from cython.cimports.tmr_core.mathfn import sig
else:
    from math import cos, sin

    from .mathfn import State6, State7, sig  # noqa: F401

#: the kinematic controller's outputs are a State7, the FXZNN's a State6 (mathfn.pxd)


@cython.dataclasses.dataclass(frozen=True)
@cython.cclass
class KinematicParams:
    k1: cython.double = 2.0   # 1/s
    k2: cython.double = 4.0   # 1/m^2
    k3: cython.double = 4.0   # 1/m


@cython.dataclasses.dataclass(frozen=True)
@cython.cclass
class FXZNNParams:
    m: cython.double = 150.0
    I: cython.double = 35.0
    b: cython.double = 0.25
    r: cython.double = 0.1
    gamma: cython.double = 150.0
    g1: cython.double = 1.0
    g2: cython.double = 0.1
    g3: cython.double = 10.0
    l1: cython.double = 1.5
    l2: cython.double = 2.0


_KINEMATIC = KinematicParams()
_FXZNN = FXZNNParams()


@cython.ccall
def kinematic_control(x: cython.double, y: cython.double, theta: cython.double,
                      x_d: cython.double, y_d: cython.double, theta_d: cython.double,
                      v_d: cython.double, omega_d: cython.double, dv_d: cython.double,
                      domega_d: cython.double, v_hat: cython.double, omega_hat: cython.double,
                      p: KinematicParams = _KINEMATIC) -> State7:
    """``(v_c, omega_c, dv_c, domega_c, x_e, y_e, theta_e)``, docs/model.md "KinematicController"."""
    return kinematic_c(x, y, theta, x_d, y_d, theta_d, v_d, omega_d, dv_d, domega_d, v_hat,
                       omega_hat, p)


@cython.cfunc
@cython.nogil
@cython.exceptval(check=False)
def kinematic_c(x: cython.double, y: cython.double, theta: cython.double, x_d: cython.double,
                y_d: cython.double, theta_d: cython.double, v_d: cython.double,
                omega_d: cython.double, dv_d: cython.double, domega_d: cython.double,
                v_hat: cython.double, omega_hat: cython.double, p: KinematicParams) -> State7:
    """:func:`kinematic_control` (no GIL needed: the blocks' C kernels call it)."""
    c, s = cos(theta), sin(theta)
    dx, dy = x_d - x, y_d - y
    x_e = c * dx + s * dy
    y_e = -s * dx + c * dy
    theta_e = theta_d - theta
    ce, se = cos(theta_e), sin(theta_e)
    v_c = v_d * ce + p.k1 * x_e
    omega_c = omega_d + p.k2 * v_d * y_e + p.k3 * v_d * se
    dx_e = omega_hat * y_e - v_hat + v_d * ce
    dy_e = -omega_hat * x_e + v_d * se
    dth_e = omega_d - omega_hat
    dv_c = dv_d * ce - v_d * se * dth_e + p.k1 * dx_e
    domega_c = (domega_d + p.k2 * (dv_d * y_e + v_d * dy_e)
                + p.k3 * (dv_d * se + v_d * ce * dth_e))
    return v_c, omega_c, dv_c, domega_c, x_e, y_e, theta_e


@cython.ccall
def phi(e: cython.double, p: FXZNNParams = _FXZNN) -> cython.double:
    """The FXZNN activation ``phi(e)`` (odd, strictly increasing for admissible exponents)."""
    return phi_c(e, p)


@cython.cfunc
@cython.nogil
@cython.exceptval(check=False)
def phi_c(e: cython.double, p: FXZNNParams) -> cython.double:
    """:func:`phi` (no GIL needed)."""
    inner = p.g1 * sig(e, p.l1) + p.g2 * sig(e, 1.0 - 1.0 / p.l1)
    return sig(inner, p.l2) + p.g3 * e


def fixed_time_bound(p: FXZNNParams = _FXZNN) -> float:
    """Upper bound on the ZNN error's settling time (eq. 27/38), s; 2.003 s for the paper's values."""
    return (1.0 / (p.gamma * p.g1 ** p.l2 * (p.l1 * p.l2 - 1.0))
            + 1.0 / (p.gamma * p.g2 ** p.l2 * (1.0 - p.l2 * (1.0 - 1.0 / p.l1))))


@cython.ccall
def fxznn_control(v_c: cython.double, omega_c: cython.double, dv_c: cython.double,
                  domega_c: cython.double, v_hat: cython.double, omega_hat: cython.double,
                  rho3_hat: cython.double, rho4_hat: cython.double, iota_v: cython.double,
                  iota_omega: cython.double, n_v: cython.double, n_omega: cython.double,
                  p: FXZNNParams = _FXZNN) -> State6:
    """``(tau_l, tau_r, tau_v, tau_omega, e_v, e_omega)``, docs/model.md "FXZNN controller"."""
    return fxznn_c(v_c, omega_c, dv_c, domega_c, v_hat, omega_hat, rho3_hat, rho4_hat, iota_v,
                   iota_omega, n_v, n_omega, p)


@cython.cfunc
@cython.nogil
@cython.exceptval(check=False)
def fxznn_c(v_c: cython.double, omega_c: cython.double, dv_c: cython.double,
            domega_c: cython.double, v_hat: cython.double, omega_hat: cython.double,
            rho3_hat: cython.double, rho4_hat: cython.double, iota_v: cython.double,
            iota_omega: cython.double, n_v: cython.double, n_omega: cython.double,
            p: FXZNNParams) -> State6:
    """:func:`fxznn_control` (no GIL needed: the blocks' C kernels call it)."""
    e_v = v_c - v_hat
    e_w = omega_c - omega_hat
    tau_v = p.m * p.r * (dv_c + p.gamma * phi_c(e_v, p) - n_v - rho3_hat / p.m - iota_v)
    tau_w = p.I * p.r / p.b * (domega_c + p.gamma * phi_c(e_w, p) - n_omega - rho4_hat / p.I
                               - iota_omega)
    return 0.5 * (tau_v + tau_w), 0.5 * (tau_v - tau_w), tau_v, tau_w, e_v, e_w
