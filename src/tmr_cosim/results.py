"""Results files: CSV with a quoted header (``"time","robot.x",...``), as fmpy writes them.

:func:`read_results` gives a structured numpy array with ``time`` first; fmpy's
``fmpy.util.read_csv`` reads the same files.  :func:`error_indices` computes the paper's
Table 4 indices from a results array.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np


def read_results(path) -> np.ndarray:
    """The results file at ``path`` as a structured array (``time``, then ``block.port``)."""
    path = Path(path)
    with open(path) as f:
        header = f.readline().strip()
    if not header:
        raise ValueError(f"{path}: empty results file")
    names = [n.strip().strip('"') for n in header.split(",")]
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    out = np.empty(len(data), dtype=[(n, "f8") for n in names])
    for i, n in enumerate(names):
        out[n] = data[:, i] if len(data) else []
    return out


def integrals(t: np.ndarray, e: np.ndarray) -> tuple[float, float]:
    """``(int |e| dt, int t |e| dt)`` by the trapezoidal rule on the recorded grid."""
    a = np.abs(e)
    return float(np.trapezoid(a, t)), float(np.trapezoid(t * a, t))


def error_indices(res: np.ndarray, observer="observer", controller="controller",
                  robot="robot", kinematic="kinematic") -> dict:
    """The paper's Table 4 indices in both readings of its ``e_c``.

    ``znn``: the ZNN error ``z_c - z_hat`` (``controller.e_v``, ``controller.e_omega``);
    ``estimation``: ``z - z_hat`` (``robot.v - observer.v_hat``, ``robot.omega - observer.omega_hat``).
    Returns ``{reading: {"IAE_v", "IAE_omega", "ITAE_v", "ITAE_omega"}}``.
    """
    t = res["time"]
    pairs = {
        "znn": (res[f"{controller}.e_v"], res[f"{controller}.e_omega"]),
        "estimation": (res[f"{robot}.v"] - res[f"{observer}.v_hat"],
                       res[f"{robot}.omega"] - res[f"{observer}.omega_hat"]),
    }
    out = {}
    for reading, (ev, ew) in pairs.items():
        iae_v, itae_v = integrals(t, ev)
        iae_w, itae_w = integrals(t, ew)
        out[reading] = {"IAE_v": iae_v, "IAE_omega": iae_w, "ITAE_v": itae_v,
                        "ITAE_omega": itae_w}
    return out
