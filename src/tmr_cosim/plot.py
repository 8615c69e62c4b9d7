"""The paper's figures from a results file (matplotlib, imported lazily, no display needed).

Columns are looked up by the paper scenarios' instance names (``reference``, ``robot``,
``observer``, ``kinematic``, ``controller``); a figure whose columns are missing is skipped.

Conventions, after the paper's Figures 3-10: every axis has its unit and shows one quantity;
where the first milliseconds dwarf the rest (the torques, the commanded velocities, the initial
heading error), the full run is drawn on limits taken after the transient and a second panel
shows the first seconds; log axes start after t = 0 (the errors are 0 there); the paper's
threshold 1e-5 (its Table 5) is labelled; the torques are the paper's tau_l and tau_r, and with
track motors (a ``motors`` block) the applied ones next to the commanded.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .paper_model import FIGURES, THRESHOLD, THRESHOLD_TEXT  # noqa: F401 (FIGURES)
#: the zoom panels show the first ZOOM seconds; the full run's limits fit what follows them
ZOOM = 2.0
STYLES = [dict(ls="-", marker=None), dict(ls="--", marker="o"), dict(ls=":", marker="s"),
          dict(ls="-.", marker="^")]


def _plt():
    """pyplot, with whatever backend the process has (the CLI chooses Agg; a notebook keeps
    its own)."""
    import matplotlib.pyplot as plt

    return plt


def _have(res, *cols):
    return all(c in res.dtype.names for c in cols)


def _save(fig, out_dir: Path, name: str, formats) -> list[Path]:
    """Each format into ``out_dir/name.fmt`` through a temporary file and a rename, so that a
    file (or a symbolic link planted) at that name is replaced, never written through."""
    import os

    paths = []
    for fmt in formats:
        p = out_dir / f"{name}.{fmt}"
        tmp = out_dir / f".{name}.{os.getpid()}.tmp.{fmt}"
        try:
            tmp.unlink(missing_ok=True)
            fig.savefig(tmp, dpi=130, bbox_inches="tight", format=fmt)
            os.replace(tmp, p)
        finally:
            tmp.unlink(missing_ok=True)
        paths.append(p)
    _plt().close(fig)
    return paths


def _limits(t, series, after=ZOOM, pad=0.08):
    """y-limits that fit the curves after ``after`` seconds (all of them for short runs)."""
    late = t >= min(after, t[-1] * 0.5)
    values = np.concatenate([np.asarray(s)[late] for s in series])
    values = values[np.isfinite(values)]
    if values.size == 0:
        return None
    lo, hi = float(values.min()), float(values.max())
    span = hi - lo or max(abs(hi), 1e-12)
    return lo - pad * span, hi + pad * span


def _log_limits(t, series):
    """Lower and upper limits of a log axis from t > 0 (ignoring exact zeros)."""
    values = np.concatenate([np.abs(np.asarray(s))[t > 0] for s in series])
    values = values[np.isfinite(values) & (values > 0)]
    if values.size == 0:
        return None
    return max(float(np.percentile(values, 0.5)) / 3, 1e-14), float(values.max()) * 3


def _markevery(t):
    return max(1, len(t) // 12)


def _time_panels(plt, rows, title, zoom=True):
    """A figure with one row per quantity and, with ``zoom``, a second column for the first
    ZOOM seconds."""
    ncols = 2 if zoom else 1
    fig, axes = plt.subplots(rows, ncols, figsize=(11 if zoom else 8, 2.4 * rows + 1),
                             squeeze=False, gridspec_kw={"width_ratios": [3, 1.3][:ncols]})
    fig.suptitle(title)
    return fig, axes


def plot_results(res: np.ndarray, out_dir, title: str = "", formats=("png",)) -> list[Path]:
    """Draw every figure whose columns ``res`` has into ``out_dir``; return the files."""
    plt = _plt()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t = res["time"]
    files = []
    suffix = f" ({title})" if title else ""
    zoom = t[-1] > 2 * ZOOM  # a zoom panel only where the run is longer than the zoom
    early = t <= ZOOM

    if _have(res, "robot.x", "robot.y"):
        fig, ax = plt.subplots(figsize=(6.5, 5.5))
        if _have(res, "reference.x_d", "reference.y_d"):
            ax.plot(res["reference.x_d"], res["reference.y_d"], "k--", lw=1,
                    label="desired (figure eight)")
        ax.plot(res["robot.x"], res["robot.y"], "C0", lw=1.3, label="robot")
        ax.plot(res["robot.x"][:1], res["robot.y"][:1], "C0o", ms=5, label="start")
        ax.set(xlabel="x [m]", ylabel="y [m]", title="Trajectory" + suffix, aspect="equal")
        ax.legend(loc="best", fontsize=8)  # where it covers the least of the path
        ax.grid(alpha=0.3)
        files += _save(fig, out_dir, "trajectory", formats)

    desired = dict(color="k", ls="--", lw=1.0, label="desired")
    robot = dict(color="C0", ls="-", lw=1.1, label="robot")
    command = dict(color="k", ls="--", lw=1.0, label="command (kinematic controller)")
    true = dict(color="C0", ls="-", lw=1.1, label="true")
    estimate = dict(color="C1", ls=":", lw=1.6, label="estimate (observer)")
    figures = [  # name, title, [(ylabel, [(column, style)])]
        ("pose", "Pose", [
            ("x [m]", [("reference.x_d", desired), ("robot.x", robot)]),
            ("y [m]", [("reference.y_d", desired), ("robot.y", robot)]),
            ("θ [rad]", [("reference.theta_d", desired), ("robot.theta", robot)])]),
        ("velocities", "Velocities", [
            ("v [m/s]", [("kinematic.v_c", command), ("robot.v", true),
                         ("observer.v_hat", estimate)]),
            ("ω [rad/s]", [("kinematic.omega_c", command), ("robot.omega", true),
                           ("observer.omega_hat", estimate)])]),
        ("disturbances", "Lumped disturbances", [
            ("ρ₃ [N]", [("robot.rho3", true), ("observer.rho3_hat", estimate)]),
            ("ρ₄ [N·m]", [("robot.rho4", true), ("observer.rho4_hat", estimate)])]),
        ("torques", "Track torques", [
            ("τ_l [N·m]", [("controller.tau_l", dict(color="C0", lw=1.0, label=None))]),
            ("τ_r [N·m]", [("controller.tau_r", dict(color="C3", lw=1.0, label=None))])]),
    ]
    if "motors.tau_l" in res.dtype.names:  # track motors: the commanded and the applied torques
        cmd = dict(color="k", ls="--", lw=0.9, label="commanded (controller)")
        figures[-1] = ("torques", "Track torques", [
            ("τ_l [N·m]", [("controller.tau_l", cmd), ("motors.tau_l", dict(
                color="C0", lw=1.1, label="applied (motors)"))]),
            ("τ_r [N·m]", [("controller.tau_r", cmd), ("motors.tau_r", dict(
                color="C3", lw=1.1, label="applied (motors)"))])])
    for name, heading, panels in figures:
        if not all(any(c in res.dtype.names for c, _ in lines) for _, lines in panels):
            continue
        fig, axes = _time_panels(plt, len(panels), heading + suffix, zoom)
        for row, (ylabel, lines) in enumerate(panels):
            present = [(c, st) for c, st in lines if c in res.dtype.names]
            ax = axes[row, 0]
            for col, style in present:
                ax.plot(t, res[col], **style)
            lim = _limits(t, [res[c] for c, _ in present], after=ZOOM)
            if lim and zoom:
                ax.set_ylim(*lim)  # the first seconds are in the zoom panel
            log = name == "torques" and len(present) > 1 and not (lim and zoom)
            if log:  # commanded 1e5 N m, applied 50 N m: both visible
                ax.set_yscale("symlog", linthresh=10.0)
            ax.set_ylabel(ylabel + (" (symmetric log)" if log else ""))
            ax.grid(alpha=0.3)
            if not log:
                ax.ticklabel_format(axis="y", useOffset=False)  # no "+1" above the axis
            if zoom:
                zax = axes[row, 1]
                for col, style in present:
                    zax.plot(t[early], res[col][early], **style)
                if name == "torques":  # thousands of N m in the first milliseconds
                    zax.set_yscale("symlog", linthresh=10.0)
                zax.grid(alpha=0.3)
                zax.set_title(f"first {ZOOM:g} s" + (" (symmetric log)" if name == "torques"
                                                     else ""), fontsize=9)
        handles, labels = axes[0, 0].get_legend_handles_labels()
        if any(labels):
            fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8,
                       bbox_to_anchor=(0.5, -0.01))
        for ax in axes[-1]:
            ax.set_xlabel("t [s]")
        fig.tight_layout(rect=(0, 0.04, 1, 1))
        files += _save(fig, out_dir, name, formats)

    if _have(res, "controller.e_v", "controller.e_omega"):
        files += _errors(plt, res, out_dir, suffix, formats)
    return files


def _errors(plt, res, out_dir, suffix, formats):
    t = res["time"]
    pos = t > 0
    rows = [("linear velocity errors [m/s]",
             [("|e_v| = |v_c − v̂| (ZNN error)", res["controller.e_v"], dict(color="C0")),
              ("|v − v̂| (estimation error)",
               res["robot.v"] - res["observer.v_hat"] if _have(res, "observer.v_hat") else None,
               dict(color="C1", ls="--"))]),
            ("angular velocity errors [rad/s]",
             [("|e_ω| = |ω_c − ω̂| (ZNN error)", res["controller.e_omega"], dict(color="C0")),
              ("|ω − ω̂| (estimation error)",
               res["robot.omega"] - res["observer.omega_hat"]
               if _have(res, "observer.omega_hat") else None, dict(color="C1", ls="--"))])]
    track = _have(res, "kinematic.x_e", "kinematic.y_e", "kinematic.theta_e")
    fig, axes = plt.subplots(len(rows) + (2 if track else 0), 1, sharex=True,
                             figsize=(8.5, 2.6 * (len(rows) + (2 if track else 0)) + 0.6))
    axes = np.atleast_1d(axes)
    for ax, (ylabel, curves) in zip(axes, rows):
        present = [(lab, e, st) for lab, e, st in curves if e is not None]
        for label, e, style in present:
            ax.semilogy(t[pos], np.abs(e[pos]), lw=0.9, label=label, **style)
        lim = _log_limits(t, [e for _, e, _ in present])
        if lim:
            ax.set_ylim(*lim)
        ax.axhline(THRESHOLD, color="k", lw=0.8, ls=":",
                   label=f"the paper's threshold {THRESHOLD_TEXT} (Table 5)")
        ax.set_ylabel(ylabel)
        ax.legend(loc="best", fontsize=7)  # where it hides the least
        ax.grid(alpha=0.3, which="both")
    if track:
        ax = axes[len(rows)]
        for col, style in (("kinematic.x_e", dict(color="C0")),
                           ("kinematic.y_e", dict(color="C2", ls="--"))):
            ax.plot(t, res[col], lw=1, label=col.split(".")[1], **style)
        lim = _limits(t, [res["kinematic.x_e"], res["kinematic.y_e"]], after=ZOOM)
        if lim and t[-1] > 2 * ZOOM:
            ax.set_ylim(*lim)
        ax.set_ylabel("position errors\nin the robot's frame [m]")
        ax.legend(loc="upper right", fontsize=7)
        ax = axes[len(rows) + 1]
        ax.plot(t, res["kinematic.theta_e"], color="C4", lw=1, label="θ_e")
        lim = _limits(t, [res["kinematic.theta_e"]], after=ZOOM)
        if lim and t[-1] > 2 * ZOOM:
            ax.set_ylim(*lim)
            ax.annotate(f"θ_e(0) = {res['kinematic.theta_e'][0]:.3g} rad, off this scale",
                        (0, lim[1]), xytext=(4, -10), textcoords="offset points", fontsize=7)
        ax.set_ylabel("heading error [rad]")
        for a in axes[len(rows):]:
            a.grid(alpha=0.3)
    axes[0].set_title("Errors" + suffix)
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    return _save(fig, out_dir, "errors", formats)


def plot_overlay(runs: dict, out_dir, formats=("png",)) -> list[Path]:
    """Overlay runs ``{label: results}``: trajectories, and the velocity errors on log axes
    (distinct line styles and markers, since some nearly coincide) with a panel of each run's
    difference from the first."""
    plt = _plt()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    files = []
    labels = list(runs)
    fig, ax = plt.subplots(figsize=(6.5, 5.5))
    first = runs[labels[0]]
    if _have(first, "reference.x_d"):
        ax.plot(first["reference.x_d"], first["reference.y_d"], color="k", lw=2.5, alpha=0.25,
                label="desired")
    for i, (label, res) in enumerate(runs.items()):
        st = STYLES[i % len(STYLES)]
        ax.plot(res["robot.x"], res["robot.y"], lw=1.1, ls=st["ls"], marker=st["marker"],
                markevery=_markevery(res["time"]), ms=4, label=label, color=f"C{i}")
    ax.set(xlabel="x [m]", ylabel="y [m]", title="Trajectories", aspect="equal")
    ax.legend(loc="best", fontsize=8)  # where it covers the least of the paths
    ax.grid(alpha=0.3)
    files += _save(fig, out_dir, "compare_trajectory", formats)

    quantities = [
        ("|e_v| = |v_c − v̂| [m/s]", lambda r: r["controller.e_v"]),
        ("|v − v̂| [m/s]", lambda r: r["robot.v"] - r["observer.v_hat"]),
        ("|e_ω| = |ω_c − ω̂| [rad/s]", lambda r: r["controller.e_omega"]),
        ("|ω − ω̂| [rad/s]", lambda r: r["robot.omega"] - r["observer.omega_hat"]),
    ]
    fig, axes = plt.subplots(3, 2, figsize=(12, 9), sharex=True)
    for k, (ylabel, f) in enumerate(quantities):
        ax = axes[k % 2, k // 2]  # column 0 the linear channel, column 1 the angular
        series = []
        for i, (label, res) in enumerate(runs.items()):
            t = res["time"]
            pos = t > 0
            st = STYLES[i % len(STYLES)]
            e = np.abs(f(res))
            series.append(e)
            ax.semilogy(t[pos], e[pos], lw=0.9, ls=st["ls"], marker=st["marker"],
                        markevery=_markevery(t), ms=4, label=label, color=f"C{i}")
        lim = _log_limits(runs[labels[0]]["time"], series)
        if lim:
            ax.set_ylim(*lim)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3, which="both")
    handles, names = axes[0, 0].get_legend_handles_labels()  # one legend, below the panels
    # differences from the first run, where curves coincide on the log axes
    base = runs[labels[0]]
    for col, (key, unit) in enumerate((("v", "m/s"), ("omega", "rad/s"))):
        ax = axes[2, col]
        for i, (label, res) in enumerate(list(runs.items())[1:], start=1):
            if len(res) != len(base):
                continue
            st = STYLES[i % len(STYLES)]
            d = (res[f"robot.{key}"] - res[f"observer.{key}_hat"]) - \
                (base[f"robot.{key}"] - base[f"observer.{key}_hat"])
            pos = res["time"] > 0
            ax.semilogy(res["time"][pos], np.abs(d[pos]), lw=0.9, ls=st["ls"],
                        marker=st["marker"], markevery=_markevery(res["time"]), ms=4,
                        color=f"C{i}", label=f"{label} − {labels[0]}")
        sym = "v − v̂" if key == "v" else "ω − ω̂"
        ax.set_ylabel(f"|difference of {sym}|\nfrom {labels[0]} [{unit}]")
        ax.grid(alpha=0.3, which="both")
        ax.set_xlabel("t [s]")
    axes[0, 0].set_title("linear channel")
    axes[0, 1].set_title("angular channel")
    if len(runs) > 1:
        axes[2, 0].set_title(f"each run's difference from {labels[0]}", fontsize=9)
        axes[2, 1].set_title(f"each run's difference from {labels[0]}", fontsize=9)
    fig.legend(handles, names, loc="lower center", ncol=len(names), fontsize=9, frameon=False)
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    files += _save(fig, out_dir, "compare_errors", formats)
    return files


def animate(res: np.ndarray, path, fps: int = 20, duration: float = 10.0,
            scale: float = 4.0, half_width: float = 0.25) -> Path:
    """A GIF (or MP4, by ``path``'s suffix) of the robot following the figure eight.

    The robot is drawn as its body between two tracks, oriented by θ, ``scale`` times its size
    (``half_width`` = the track half-width b, the body 1.6 b long) so that it shows on a 20 m
    figure; the reference point (x_d, y_d) is the marker it chases.  ``duration`` seconds of
    animation at ``fps`` frames per second cover the whole run.  GIFs are written with Pillow
    (which matplotlib already needs), MP4s with ffmpeg where it is installed.
    """
    plt = _plt()
    from matplotlib import animation
    from matplotlib.patches import Polygon

    import math

    path = Path(path)
    for name, value in (("--fps", fps), ("--duration", duration), ("--scale", scale)):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ValueError(f"{name} {value}: must be a positive number")
    if fps > 120 or fps * duration > 20_000:
        raise ValueError(f"--fps {fps} and --duration {duration:g} make "
                         f"{fps * duration:.0f} frames; at most 120 per second and 20000 in all")
    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ValueError(f"{path}: the animation is written as .gif or .mp4")
    if suffix == ".mp4" and not animation.writers.is_available("ffmpeg"):
        raise ValueError("writing MP4 needs ffmpeg, which is not installed; write a .gif")
    if not _have(res, "robot.x", "robot.y", "robot.theta"):
        raise ValueError("the results have no robot.x, robot.y, robot.theta to animate")
    t = res["time"]
    n_frames = max(2, min(len(t), int(round(fps * duration))))
    index = np.unique(np.linspace(0, len(t) - 1, n_frames).round().astype(int))
    x, y, th = res["robot.x"], res["robot.y"], res["robot.theta"]
    ref = _have(res, "reference.x_d", "reference.y_d")

    fig, ax = plt.subplots(figsize=(6.5, 6))
    if ref:
        ax.plot(res["reference.x_d"], res["reference.y_d"], color="k", lw=2.5, alpha=0.2,
                label="desired path")
    trace, = ax.plot([], [], "C0", lw=1.2, label="robot's path")
    target, = ax.plot([], [], "kx", ms=8, mew=2, label="reference point")
    b, length, track = half_width * scale, 1.6 * half_width * scale, 0.35 * half_width * scale

    def outline(cx, cy, angle, dy, w):
        c, s = np.cos(angle), np.sin(angle)
        corners = [(-length / 2, dy - w), (length / 2, dy - w), (length / 2, dy + w),
                   (-length / 2, dy + w)]
        return [(cx + c * u - s * v, cy + s * u + c * v) for u, v in corners]

    body = Polygon(outline(0, 0, 0, 0, b - track), closed=True, fc="C0", alpha=0.6)
    nose = Polygon([(0, 0)] * 3, closed=True, fc="w")
    tracks = [Polygon(outline(0, 0, 0, side * (b - track / 2), track / 2), closed=True,
                      fc="0.2") for side in (-1, 1)]
    for patch in [body, nose] + tracks:
        ax.add_patch(patch)
    pad = 2 * length
    xs = np.concatenate([x] + ([res["reference.x_d"]] if ref else []))
    ys = np.concatenate([y] + ([res["reference.y_d"]] if ref else []))
    ax.set(xlim=(xs.min() - pad, xs.max() + pad), ylim=(ys.min() - pad, ys.max() + pad),
           xlabel="x [m]", ylabel="y [m]", aspect="equal")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    label = ax.set_title("")

    def draw(i):
        k = index[i]
        trace.set_data(x[:k + 1], y[:k + 1])
        if ref:
            target.set_data([res["reference.x_d"][k]], [res["reference.y_d"][k]])
        body.set_xy(outline(x[k], y[k], th[k], 0, b - track))
        c, s = np.cos(th[k]), np.sin(th[k])
        tip = (x[k] + c * length / 2, y[k] + s * length / 2)
        back = [(x[k] + c * length / 4 - s * side * (b - track) * 0.6,
                 y[k] + s * length / 4 + c * side * (b - track) * 0.6) for side in (-1, 1)]
        nose.set_xy([tip] + back)
        for patch, side in zip(tracks, (-1, 1)):
            patch.set_xy(outline(x[k], y[k], th[k], side * (b - track / 2), track / 2))
        label.set_text(f"t = {t[k]:6.2f} s   (robot drawn {scale:g}× its size)")
        return [trace, target, body, nose, label] + tracks

    anim = animation.FuncAnimation(fig, draw, frames=len(index), blit=False)
    writer = animation.FFMpegWriter(fps=fps) if suffix == ".mp4" else \
        animation.PillowWriter(fps=fps)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{suffix}")
    try:  # through a temporary file: a link at that name is replaced, never written through
        anim.save(str(tmp), writer=writer)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    plt.close(fig)
    return path


def plot_overview(runs: dict, path, title="FTESO, noise-free, h = 0.1 ms") -> Path:
    """The landing figure: the trajectory, and the ZNN velocity error of each coupling
    ``{label: results}`` on a log axis."""
    plt = _plt()
    path = Path(path)
    labels = list(runs)
    fig, (ax, ex) = plt.subplots(1, 2, figsize=(12, 4.8), gridspec_kw={"width_ratios": [1, 1.5]})
    res = runs[labels[-1]]
    if _have(res, "reference.x_d"):
        ax.plot(res["reference.x_d"], res["reference.y_d"], color="k", lw=2.5, alpha=0.25,
                label="desired figure eight")
    ax.plot(res["robot.x"], res["robot.y"], "C0", lw=1.1, label="robot")
    ax.plot(res["robot.x"][:1], res["robot.y"][:1], "C0o", ms=5)
    ax.set(xlabel="x [m]", ylabel="y [m]", aspect="equal", title="Trajectory")
    ax.legend(loc="upper right", fontsize=8)
    ax.grid(alpha=0.3)
    for i, (label, r) in enumerate(runs.items()):
        t = r["time"]
        pos = t > 0
        st = STYLES[i % len(STYLES)]
        ex.semilogy(t[pos], np.abs(r["controller.e_v"][pos]), lw=0.9, ls=st["ls"],
                    color=f"C{i + 1}", label=f"|e_v|, {label}")
    ex.axhline(THRESHOLD, color="k", lw=0.8, ls=":",
               label=f"the paper's threshold {THRESHOLD_TEXT}")
    lim = _log_limits(res["time"], [r["controller.e_v"] for r in runs.values()])
    if lim:
        ex.set_ylim(*lim)
    ex.set(xlabel="t [s]", ylabel="ZNN linear velocity error |v_c − v̂| [m/s]",
           title="Held against interpolated inputs")
    ex.legend(loc="upper right", fontsize=8)
    ex.grid(alpha=0.3, which="both")
    fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path
