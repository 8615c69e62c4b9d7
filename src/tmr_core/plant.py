"""The tracked mobile robot (the plant), docs/model.md, section "TrackedRobot".

States ``(x, y, theta, v, omega)`` in m, m, rad, m/s, rad/s.

Kinematics with a lateral skid velocity ``xi`` (**fix** of the paper's A(q)):
``x' = v cos(theta) - xi sin(theta)``, ``y' = v sin(theta) + xi cos(theta)``, ``theta' = omega``.

Dynamics: ``m v' = tau_v / r + rho3``, ``I omega' = (b / r) tau_omega + rho4`` with
``tau_v = tau_l + tau_r``, ``tau_omega = tau_l - tau_r`` and the lumped disturbances
``rho3 = d_x cos(theta) + d_y sin(theta) + m xi omega``, ``rho4 = d_theta``
(**fix**: the paper's b, h and R are one quantity, the track half-width ``b``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

STATE_NAMES = ("x", "y", "theta", "v", "omega")


@dataclass(frozen=True)
class RobotParams:
    """Physical parameters (Table 3 of the paper)."""

    m: float = 150.0   # kg, mass
    I: float = 35.0    # kg m^2, yaw inertia
    b: float = 0.25    # m, half the distance between the tracks
    r: float = 0.1     # m, sprocket radius
    xi: float = 0.01   # m/s, lateral skid velocity


def lumped_disturbances(theta: float, omega: float, d_x: float, d_y: float, d_theta: float,
                        p: RobotParams) -> tuple[float, float]:
    """``(rho3, rho4)``: the generalized disturbance seen by the velocity dynamics, N and N m."""
    rho3 = d_x * math.cos(theta) + d_y * math.sin(theta) + p.m * p.xi * omega
    return rho3, d_theta


def robot_rhs(state, tau_l: float, tau_r: float, d_x: float, d_y: float, d_theta: float,
              p: RobotParams) -> tuple[float, float, float, float, float]:
    """Time derivative of ``(x, y, theta, v, omega)`` for held torques and disturbance."""
    _, _, theta, v, omega = state
    c = math.cos(theta)
    s = math.sin(theta)
    rho3 = d_x * c + d_y * s + p.m * p.xi * omega
    tau_v = tau_l + tau_r
    tau_w = tau_l - tau_r
    return (v * c - p.xi * s,
            v * s + p.xi * c,
            omega,
            (tau_v / p.r + rho3) / p.m,
            (p.b / p.r * tau_w + d_theta) / p.I)
