"""Results files: CSV with a quoted header (``"time","robot.x",...``), as fmpy writes them.

:func:`read_results` gives a structured numpy array with ``time`` first; fmpy's
``fmpy.util.read_csv`` reads the same files.  :func:`error_indices` computes the paper's
Table 4 indices from a results array.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np


def read_results(path, columns=None, max_rows: int | None = None) -> np.ndarray:
    """The results file at ``path`` as a structured array (``time``, then ``block.port``).

    ``columns``: read only these (``time`` is always read).  ``max_rows``: keep every n-th row
    (and the last) so that at most about ``max_rows`` are held: memory stays bounded whatever
    the output interval of the run.
    """
    path = Path(path)
    try:
        with open(path) as f:
            header = f.readline().strip()
            n_rows = 0
            last = ""
            for last in f:
                n_rows += 1
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a results file of this tool (not text)") from None
    if not header:
        raise ValueError(f"{path}: empty results file")
    names = [n.strip().strip('"') for n in header.split(",")]
    if names[0] != "time" or len(names) < 2:
        raise ValueError(f"{path}: not a results file of this tool (its header does not start "
                         "with \"time\" and block.port columns)")
    if n_rows and (not last.endswith("\n") or last.count(",") + 1 != len(names)):
        import warnings

        warnings.warn(f"{path}: the last line is incomplete ({last.count(',') + 1} of "
                      f"{len(names)} fields; the run was cut short) and is skipped",
                      stacklevel=2)
        n_rows -= 1
    if columns is not None:
        missing = [c for c in columns if c not in names]
        if missing:
            raise ValueError(f"{path}: no column(s) {', '.join(missing)}")
        wanted = ["time"] + [c for c in columns if c != "time"]
    else:
        wanted = names
    use = [names.index(c) for c in wanted]
    stride = max(1, -(-n_rows // max_rows)) if max_rows else 1

    def lines():
        with open(path) as f:
            f.readline()
            for i, line in enumerate(f):
                if i >= n_rows:  # the torn last line
                    break
                if i % stride == 0 or i == n_rows - 1:
                    yield line

    data = np.loadtxt(lines(), delimiter=",", usecols=use, ndmin=2) if n_rows else \
        np.empty((0, len(use)))
    out = np.empty(len(data), dtype=[(n, "f8") for n in wanted])
    for i, n in enumerate(wanted):
        out[n] = data[:, i]
    return out


def integrals(t: np.ndarray, e: np.ndarray) -> tuple[float, float]:
    """``(int |e| dt, int t |e| dt)`` by the trapezoidal rule on the recorded grid."""
    a = np.abs(e)
    return float(np.trapezoid(a, t)), float(np.trapezoid(t * a, t))


def error_indices(res: np.ndarray, observer="observer", controller="controller",
                  robot="robot", kinematic="kinematic") -> dict:
    """The paper's Table 4 indices in both readings of its ``e_c``, from a results file.

    The sums run over the *recorded* grid: with the paper's gains the first transient lasts
    about 0.7 ms, so record every step, or let the master sum at every communication step
    (``Execution(..., integrals=table4_integrals())``, as ``compare`` and ``paper`` do).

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


#: The paper's Table 4 (MODEL.md), "e_c1" as the linear, "e_c2" as the angular channel.
PAPER_TABLE4 = {
    "FTESO": {"IAE_v": 5.2872e-4, "IAE_omega": 5.39e-3, "ITAE_v": 2.61e-3, "ITAE_omega": 1.4131e-4},
    "LESO": {"IAE_v": 0.02994, "IAE_omega": 0.05634, "ITAE_v": 1.4943, "ITAE_omega": 0.03808},
    "FESO": {"IAE_v": 0.13891, "IAE_omega": 0.60107, "ITAE_v": 5.17001, "ITAE_omega": 39.38684},
}


def table4_integrals(observer="observer") -> dict:
    """The integrals of the paper's Table 4, both readings, for the master's on-the-fly sums."""
    return {"znn_v": ("controller.e_v", None), "znn_omega": ("controller.e_omega", None),
            "estimation_v": ("robot.v", f"{observer}.v_hat"),
            "estimation_omega": ("robot.omega", f"{observer}.omega_hat")}


def indices_from_integrals(integrals: dict) -> dict:
    """``{reading: {IAE_v, IAE_omega, ITAE_v, ITAE_omega}}`` from a run's integrals."""
    return {reading: {f"{kind}_{ch}": integrals[f"{reading}_{ch}"][kind]
                      for kind in ("IAE", "ITAE") for ch in ("v", "omega")}
            for reading in ("znn", "estimation")}
