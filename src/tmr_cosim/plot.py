"""The paper's figures from a results file (matplotlib, imported lazily, no display needed).

Columns are looked up by the paper scenarios' instance names (``reference``, ``robot``,
``observer``, ``kinematic``, ``controller``); a figure whose columns are missing is skipped.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

FIGURES = ("trajectory", "pose", "velocities", "disturbances", "torques", "errors")


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _have(res, *cols):
    return all(c in res.dtype.names for c in cols)


def _save(fig, out_dir: Path, name: str, formats) -> list[Path]:
    paths = []
    for fmt in formats:
        p = out_dir / f"{name}.{fmt}"
        fig.savefig(p, dpi=130, bbox_inches="tight")
        paths.append(p)
    _plt().close(fig)
    return paths


def plot_results(res: np.ndarray, out_dir, title: str = "", formats=("png",)) -> list[Path]:
    """Draw every figure whose columns ``res`` has into ``out_dir``; return the files."""
    plt = _plt()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t = res["time"]
    files = []
    suffix = f" ({title})" if title else ""

    if _have(res, "robot.x", "robot.y"):
        fig, ax = plt.subplots(figsize=(6, 5))
        if _have(res, "reference.x_d", "reference.y_d"):
            ax.plot(res["reference.x_d"], res["reference.y_d"], "k--", lw=1, label="desired")
        ax.plot(res["robot.x"], res["robot.y"], "C0", lw=1.2, label="robot")
        ax.plot(res["robot.x"][:1], res["robot.y"][:1], "C0o", ms=4)
        ax.set(xlabel="x [m]", ylabel="y [m]", title="Trajectory" + suffix, aspect="equal")
        ax.legend(loc="best")
        ax.grid(alpha=0.3)
        files += _save(fig, out_dir, "trajectory", formats)

    desired, true, est, cmd = ("k--", 1.0, "desired"), ("C0", 1.0, "true"), \
        ("C1:", 1.4, "estimate"), ("k--", 1.0, "command (kinematic)")
    robot = ("C0", 1.0, "robot")
    figures = [  # name, title, [(ylabel, yscale, [(column, (style, width, label)), ...])]
        ("pose", "Pose", [
            ("x [m]", None, [("reference.x_d", desired), ("robot.x", robot)]),
            ("y [m]", None, [("reference.y_d", desired), ("robot.y", robot)]),
            ("theta [rad]", None, [("reference.theta_d", desired), ("robot.theta", robot)])]),
        ("velocities", "Velocities", [
            ("v [m/s]", None, [("kinematic.v_c", cmd), ("robot.v", true),
                               ("observer.v_hat", est)]),
            ("omega [rad/s]", None, [("kinematic.omega_c", cmd), ("robot.omega", true),
                                     ("observer.omega_hat", est)])]),
        ("disturbances", "Lumped disturbances", [
            ("rho3 [N]", None, [("robot.rho3", true), ("observer.rho3_hat", est)]),
            ("rho4 [N m]", None, [("robot.rho4", true), ("observer.rho4_hat", est)])]),
        ("torques", "Torques (symmetric log scale: the first milliseconds are large)", [
            ("tau_v [N m]", "symlog", [("controller.tau_v", ("C0", 1.0, None))]),
            ("tau_omega [N m]", "symlog", [("controller.tau_omega", ("C0", 1.0, None))])]),
    ]
    for name, heading, panels in figures:
        # a figure is drawn when the main (last-listed true) column of every panel exists
        if not all(any(c in res.dtype.names for c, _ in lines) for _, _, lines in panels):
            continue
        fig, axes = plt.subplots(len(panels), 1, figsize=(8, 2.3 * len(panels) + 1),
                                 sharex=True)
        for ax, (ylabel, yscale, lines) in zip(axes, panels):
            for col, (style, width, label) in lines:
                if col in res.dtype.names:
                    ax.plot(t, res[col], style, lw=width, label=label)
            ax.set_ylabel(ylabel)
            if yscale:
                ax.set_yscale(yscale, linthresh=10.0)
            ax.grid(alpha=0.3)
        if any(label for _, (_, _, label) in panels[0][2]):
            axes[0].legend(loc="best")
        axes[0].set_title(heading + suffix)
        axes[-1].set_xlabel("t [s]")
        files += _save(fig, out_dir, name, formats)

    if _have(res, "controller.e_v", "controller.e_omega"):
        fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
        tiny = 1e-16
        axes[0].semilogy(t, np.abs(res["controller.e_v"]) + tiny, lw=1, label="|e_v| (ZNN)")
        axes[0].semilogy(t, np.abs(res["controller.e_omega"]) + tiny, lw=1,
                         label="|e_omega| (ZNN)")
        if _have(res, "observer.v_hat", "observer.omega_hat"):
            axes[0].semilogy(t, np.abs(res["robot.v"] - res["observer.v_hat"]) + tiny, lw=1,
                             label="|v - v_hat|")
            axes[0].semilogy(t, np.abs(res["robot.omega"] - res["observer.omega_hat"]) + tiny,
                             lw=1, label="|omega - omega_hat|")
        axes[0].axhline(1e-5, color="k", lw=0.8, ls="--")
        axes[0].set_ylabel("velocity errors")
        axes[0].legend(loc="best", fontsize=8)
        axes[0].set_title("Errors" + suffix)
        if _have(res, "kinematic.x_e", "kinematic.y_e", "kinematic.theta_e"):
            for col in ("kinematic.x_e", "kinematic.y_e", "kinematic.theta_e"):
                axes[1].plot(t, res[col], lw=1, label=col.split(".")[1])
            axes[1].legend(loc="best")
        axes[1].set_ylabel("tracking errors [m, rad]")
        axes[1].set_xlabel("t [s]")
        for ax in axes:
            ax.grid(alpha=0.3)
        files += _save(fig, out_dir, "errors", formats)
    return files


def plot_overlay(runs: dict, out_dir, formats=("png",)) -> list[Path]:
    """Overlay runs ``{label: results}``: trajectory and velocity estimation errors."""
    plt = _plt()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    files = []
    fig, ax = plt.subplots(figsize=(6, 5))
    first = next(iter(runs.values()))
    if _have(first, "reference.x_d"):
        ax.plot(first["reference.x_d"], first["reference.y_d"], "k--", lw=1, label="desired")
    for label, res in runs.items():
        ax.plot(res["robot.x"], res["robot.y"], lw=1, label=label)
    ax.set(xlabel="x [m]", ylabel="y [m]", title="Trajectories", aspect="equal")
    ax.legend(loc="best")
    ax.grid(alpha=0.3)
    files += _save(fig, out_dir, "compare_trajectory", formats)

    fig, axes = plt.subplots(2, 2, figsize=(11, 6), sharex=True)
    for label, res in runs.items():
        t = res["time"]
        axes[0, 0].semilogy(t, np.abs(res["controller.e_v"]) + 1e-16, lw=1, label=label)
        axes[1, 0].semilogy(t, np.abs(res["controller.e_omega"]) + 1e-16, lw=1, label=label)
        axes[0, 1].semilogy(t, np.abs(res["robot.v"] - res["observer.v_hat"]) + 1e-16, lw=1,
                            label=label)
        axes[1, 1].semilogy(t, np.abs(res["robot.omega"] - res["observer.omega_hat"]) + 1e-16,
                            lw=1, label=label)
    for ax, label in zip(axes.flat, ["|e_v| = |v_c - v_hat|", "|v - v_hat|",
                                     "|e_omega| = |omega_c - omega_hat|",
                                     "|omega - omega_hat|"]):
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(loc="best")
    for ax in axes[1]:
        ax.set_xlabel("t [s]")
    files += _save(fig, out_dir, "compare_errors", formats)
    return files
