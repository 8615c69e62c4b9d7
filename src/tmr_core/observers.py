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
from __future__ import annotations

import math
from dataclasses import dataclass

from .mathfn import sig

STATE_NAMES = ("theta_hat", "omega_hat", "rho4_hat", "psi_hat", "v_hat", "rho3_hat")
KINDS = ("FTESO", "LESO", "FESO")


@dataclass(frozen=True)
class ObserverParams:
    """Model knowledge and gains of one observer; ``kind`` is FTESO, LESO or FESO."""

    kind: str = "FTESO"
    m: float = 150.0
    I: float = 35.0
    b: float = 0.25
    r: float = 0.1
    mu1: float = 90.0
    mu2: float = 270.0
    mu3: float = 2700.0
    eps1: float = 90.0
    eps2: float = 270.0
    eps3: float = 2700.0
    alpha1: float = 0.8
    alpha2: float = 0.6
    alpha3: float = 0.4
    beta1: float = 1.2
    beta2: float = 1.4
    beta3: float = 1.6
    Y: float = 0.1

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"observer kind {self.kind!r} is not one of {', '.join(KINDS)}")


def injections(e: float, p: ObserverParams) -> tuple[float, float, float]:
    """``(A1(e), A2(e), A3(e))`` of the observer kind ``p.kind``."""
    if p.kind == "FTESO":
        return (p.mu1 * sig(e, p.alpha1) + p.eps1 * sig(e, p.beta1),
                p.mu2 * sig(e, p.alpha2) + p.eps2 * sig(e, p.beta2),
                p.mu3 * sig(e, p.alpha3) + p.eps3 * sig(e, p.beta3) + p.Y * math.tanh(e))
    if p.kind == "LESO":
        return p.mu1 * e, p.mu2 * e, p.mu3 * e
    return p.mu1 * sig(e, p.alpha1), p.mu2 * sig(e, p.alpha2), p.mu3 * sig(e, p.alpha3)


def velocity_injection(e: float, p: ObserverParams) -> float:
    """``A2(e)`` alone: the velocity injection ``iota`` that the FXZNN law cancels (eq. 24-25)."""
    return injections(e, p)[1]


def psi_of(x: float, y: float, theta: float) -> float:
    """Auxiliary output ``psi = x cos(theta) + y sin(theta)``, m."""
    return x * math.cos(theta) + y * math.sin(theta)


def initial_state(x: float, y: float, theta: float) -> tuple[float, ...]:
    """Estimates at start: ``theta_hat, psi_hat`` on the first measurement, the rest zero."""
    return (theta, 0.0, 0.0, psi_of(x, y, theta), 0.0, 0.0)


def observer_rhs(state, x: float, y: float, theta: float, tau_l: float, tau_r: float,
                 p: ObserverParams) -> tuple[float, ...]:
    """Time derivative of the observer state for a held measurement and held torques."""
    th_h, w_h, r4_h, psi_h, v_h, r3_h = state
    c = math.cos(theta)
    s = math.sin(theta)
    a1, a2, a3 = injections(theta - th_h, p)
    b1, b2, b3 = injections(x * c + y * s - psi_h, p)
    tau_v = tau_l + tau_r
    tau_w = tau_l - tau_r
    return (w_h + a1,
            p.b / (p.I * p.r) * tau_w + r4_h / p.I + a2,
            a3,
            v_h + w_h * (-x * s + y * c) + b1,
            tau_v / (p.m * p.r) + r3_h / p.m + b2,
            b3)


def iotas(state, x: float, y: float, theta: float, p: ObserverParams) -> tuple[float, float]:
    """``(iota_v, iota_omega) = (A2(psi - psi_hat), A2(theta - theta_hat))`` for this measurement."""
    return (velocity_injection(psi_of(x, y, theta) - state[3], p),
            velocity_injection(theta - state[0], p))
