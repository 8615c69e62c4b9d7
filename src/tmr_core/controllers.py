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
from __future__ import annotations

import math
from dataclasses import dataclass

from .mathfn import sig


@dataclass(frozen=True)
class KinematicParams:
    k1: float = 2.0   # 1/s
    k2: float = 4.0   # 1/m^2
    k3: float = 4.0   # 1/m


@dataclass(frozen=True)
class FXZNNParams:
    m: float = 150.0
    I: float = 35.0
    b: float = 0.25
    r: float = 0.1
    gamma: float = 150.0
    g1: float = 1.0
    g2: float = 0.1
    g3: float = 10.0
    l1: float = 1.5
    l2: float = 2.0


def kinematic_control(x, y, theta, x_d, y_d, theta_d, v_d, omega_d, dv_d, domega_d,
                      v_hat, omega_hat, p: KinematicParams = KinematicParams()):
    """``(v_c, omega_c, dv_c, domega_c, x_e, y_e, theta_e)``, docs/model.md "KinematicController"."""
    c, s = math.cos(theta), math.sin(theta)
    dx, dy = x_d - x, y_d - y
    x_e = c * dx + s * dy
    y_e = -s * dx + c * dy
    theta_e = theta_d - theta
    ce, se = math.cos(theta_e), math.sin(theta_e)
    v_c = v_d * ce + p.k1 * x_e
    omega_c = omega_d + p.k2 * v_d * y_e + p.k3 * v_d * se
    dx_e = omega_hat * y_e - v_hat + v_d * ce
    dy_e = -omega_hat * x_e + v_d * se
    dth_e = omega_d - omega_hat
    dv_c = dv_d * ce - v_d * se * dth_e + p.k1 * dx_e
    domega_c = (domega_d + p.k2 * (dv_d * y_e + v_d * dy_e)
                + p.k3 * (dv_d * se + v_d * ce * dth_e))
    return v_c, omega_c, dv_c, domega_c, x_e, y_e, theta_e


def phi(e: float, p: FXZNNParams = FXZNNParams()) -> float:
    """The FXZNN activation ``phi(e)`` (odd, strictly increasing for admissible exponents)."""
    inner = p.g1 * sig(e, p.l1) + p.g2 * sig(e, 1.0 - 1.0 / p.l1)
    return sig(inner, p.l2) + p.g3 * e


def fixed_time_bound(p: FXZNNParams = FXZNNParams()) -> float:
    """Upper bound on the ZNN error's settling time (eq. 27/38), s; 2.003 s for the paper's values."""
    return (1.0 / (p.gamma * p.g1 ** p.l2 * (p.l1 * p.l2 - 1.0))
            + 1.0 / (p.gamma * p.g2 ** p.l2 * (1.0 - p.l2 * (1.0 - 1.0 / p.l1))))


def fxznn_control(v_c, omega_c, dv_c, domega_c, v_hat, omega_hat, rho3_hat, rho4_hat,
                  iota_v, iota_omega, n_v, n_omega, p: FXZNNParams = FXZNNParams()):
    """``(tau_l, tau_r, tau_v, tau_omega, e_v, e_omega)``, docs/model.md "FXZNN controller"."""
    e_v = v_c - v_hat
    e_w = omega_c - omega_hat
    tau_v = p.m * p.r * (dv_c + p.gamma * phi(e_v, p) - n_v - rho3_hat / p.m - iota_v)
    tau_w = p.I * p.r / p.b * (domega_c + p.gamma * phi(e_w, p) - n_omega - rho4_hat / p.I
                               - iota_omega)
    return 0.5 * (tau_v + tau_w), 0.5 * (tau_v - tau_w), tau_v, tau_w, e_v, e_w
