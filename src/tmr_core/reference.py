"""The figure-eight reference trajectory (eq. 42, docs/model.md "FigureEight").

``x_d = A_x sin(t / T_x)``, ``y_d = A_y sin(t / T_y)``; the desired heading, speed and turn rate
follow from the derivatives (**fix**: the paper prints ``x_d^2 + y_d^2`` where the squared speed
``x_d'^2 + y_d'^2`` belongs).  ``dv_d`` and ``domega_d`` are analytic.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class FigureEightParams:
    A_x: float = 10.0  # m
    A_y: float = 10.0  # m
    T_x: float = 20.0  # s
    T_y: float = 10.0  # s


def figure_eight(t: float, p: FigureEightParams = FigureEightParams()):
    """``(x_d, y_d, theta_d, v_d, omega_d, dv_d, domega_d)`` at time ``t``.

    ``theta_d`` is ``atan2(y_d', x_d')`` in (-pi, pi]; use :func:`unwrap_near` for a continuous one.
    """
    sx, cx = math.sin(t / p.T_x), math.cos(t / p.T_x)
    sy, cy = math.sin(t / p.T_y), math.cos(t / p.T_y)
    x1, y1 = p.A_x / p.T_x * cx, p.A_y / p.T_y * cy              # first derivatives
    x2, y2 = -p.A_x / p.T_x ** 2 * sx, -p.A_y / p.T_y ** 2 * sy  # second
    x3, y3 = -p.A_x / p.T_x ** 3 * cx, -p.A_y / p.T_y ** 3 * cy  # third
    speed2 = x1 * x1 + y1 * y1
    v_d = math.sqrt(speed2)
    num = y2 * x1 - x2 * y1
    omega_d = num / speed2
    dspeed2 = 2.0 * (x1 * x2 + y1 * y2)
    dv_d = 0.5 * dspeed2 / v_d
    dnum = y3 * x1 - x3 * y1
    domega_d = (dnum * speed2 - num * dspeed2) / (speed2 * speed2)
    return (p.A_x * sx, p.A_y * sy, math.atan2(y1, x1), v_d, omega_d, dv_d, domega_d)


def unwrap_near(angle: float, previous: float) -> float:
    """``angle + 2 pi k`` closest to ``previous`` (a continuous heading from a wrapped one)."""
    return angle + TWO_PI * round((previous - angle) / TWO_PI)
