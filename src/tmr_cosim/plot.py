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
import warnings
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

    paths = []
    for fmt in formats:
        p = out_dir / f"{name}.{fmt}"
        tmp = out_dir / f".{name}.{os.getpid()}.tmp.{fmt}"
        try:
            tmp.unlink(missing_ok=True)
            fig.savefig(tmp, dpi=130, bbox_inches="tight", format=fmt)
            os.replace(tmp, p)
        except OSError as exc:  # named by the figure it was to be, not its temporary name
            _plt().close(fig)
            raise OSError(exc.errno, exc.strerror, str(p)) from None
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


def _log_axis(ax, lim):
    """A log y axis on ``lim``; past six decades without minor ticks (nine a decade, each laid
    out and drawn, cost more than the rest of the figure and read as a grey band)."""
    if not lim:
        return
    ax.set_ylim(*lim)
    if lim[1] > 1e6 * lim[0]:
        from matplotlib.ticker import NullLocator

        ax.yaxis.set_minor_locator(NullLocator())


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
    with warnings.catch_warnings():  # values near 1e308: matplotlib's ticks overflow
        warnings.filterwarnings("ignore", "overflow encountered", RuntimeWarning)
        return _plot_results(res, out_dir, title, formats)


def _plot_results(res, out_dir, title, formats):
    plt = _plt()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    suffix = f" ({title})" if title else ""
    files = []
    if _have(res, "robot.x", "robot.y"):
        files += _trajectory(plt, res, out_dir, suffix, formats)
    for name, heading, panels in _time_figures(res):
        if all(any(c in res.dtype.names for c, _ in lines) for _, lines in panels):
            files += _time_figure(plt, res, name, heading + suffix, panels, out_dir, formats)
    if _have(res, "controller.e_v", "controller.e_omega"):
        files += _errors(plt, res, out_dir, suffix, formats)
    return files


def _trajectory(plt, res, out_dir, suffix, formats):
    fig, ax = plt.subplots(figsize=(6.5, 5.5))
    if _have(res, "reference.x_d", "reference.y_d"):
        ax.plot(res["reference.x_d"], res["reference.y_d"], "k--", lw=1,
                label="desired (figure eight)")
    ax.plot(res["robot.x"], res["robot.y"], "C0", lw=1.3, label="robot")
    ax.plot(res["robot.x"][:1], res["robot.y"][:1], "C0o", ms=5, label="start")
    ax.set(xlabel="x [m]", ylabel="y [m]", title="Trajectory" + suffix, aspect="equal")
    ax.legend(loc="best", fontsize=8)  # where it covers the least of the path
    ax.grid(alpha=0.3)
    return _save(fig, out_dir, "trajectory", formats)


def _time_figures(res) -> list:
    """``[(file name, title, [(y label, [(column, line style)])])]`` of the time figures."""
    desired = dict(color="k", ls="--", lw=1.0, label="desired")
    robot = dict(color="C0", ls="-", lw=1.1, label="robot")
    command = dict(color="k", ls="--", lw=1.0, label="command (kinematic controller)")
    true = dict(color="C0", ls="-", lw=1.1, label="true")
    estimate = dict(color="C1", ls=":", lw=1.6, label="estimate (observer)")
    figures = [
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
                color="C0", lw=1.1, label="applied τ_l (motors)"))]),
            ("τ_r [N·m]", [("controller.tau_r", cmd), ("motors.tau_r", dict(
                color="C3", lw=1.1, label="applied τ_r (motors)"))])])
    return figures


def _time_figure(plt, res, name, heading, panels, out_dir, formats):
    """One figure of time panels: the full run (on limits after the first seconds, where a
    zoom panel shows those) and the zoom."""
    t = res["time"]
    zoom = t[-1] > 2 * ZOOM  # a zoom panel only where the run is longer than the zoom
    fig, axes = _time_panels(plt, len(panels), heading, zoom)
    for row, (ylabel, lines) in enumerate(panels):
        present = [(c, st) for c, st in lines if c in res.dtype.names]
        _full_panel(axes[row, 0], res, name, ylabel, present, zoom)
        if zoom:
            _zoom_panel(axes[row, 1], res, name, present)
    handles, labels = {}, []
    for ax in axes[:, 0]:  # every row's curves once (the applied τ_r is only in its row)
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in handles:
                handles[lab] = h
                labels.append(lab)
    if labels:
        fig.legend([handles[lab] for lab in labels], labels, loc="lower center",
                   ncol=len(labels), fontsize=8, bbox_to_anchor=(0.5, -0.01))
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    return _save(fig, out_dir, name, formats)


def _full_panel(ax, res, name, ylabel, present, zoom):
    t = res["time"]
    for col, style in present:
        ax.plot(t, res[col], **style)
    lim = _limits(t, [res[c] for c, _ in present], after=ZOOM)
    if lim and zoom:
        ax.set_ylim(*lim)  # the first seconds are in the zoom panel
        _say_clipped(ax, res, present, lim)
    log = name == "torques" and len(present) > 1 and not (lim and zoom)
    if log:  # commanded 1e5 N m, applied 50 N m: both visible
        ax.set_yscale("symlog", linthresh=10.0)
    ax.set_ylabel(ylabel + (" (symmetric log)" if log else ""))
    ax.grid(alpha=0.3)
    if not log:
        ax.ticklabel_format(axis="y", useOffset=False)  # no "+1" above the axis


#: a note on a panel: in its corner (axes fraction), offset in points, on a white box
NOTE = dict(xycoords="axes fraction", textcoords="offset points", fontsize=7,
            bbox=dict(boxstyle="round,pad=0.2", fc="white", ec="none", alpha=0.85))


def _say_clipped(ax, res, present, lim, where=" (right)"):
    """Where the limits cut curves off, say so on the panel: on each side of the scale the
    curves leave, the furthest value, its curve and its time, and where to see it."""
    t, (lo, hi) = res["time"], lim
    said = []
    for side, word in ((1, "up to"), (-1, "down to")):
        out = [(side * float(np.nanmax(side * y[m])), c, float(t[m][np.nanargmax(side * y[m])]))
               for c, _ in present
               for y in [np.asarray(res[c], dtype=float)]
               for m in [np.isfinite(y) & (side * y > side * (hi if side > 0 else lo))]
               if m.any()]
        if out:
            v, c, when = max(out, key=lambda e: side * e[0])
            said.append(f"{word} {v:.3g} ({c}, t = {when:.2g} s)")
    if said:
        ax.annotate("off this scale" + where + ": " + "; ".join(said), (0, 1), xytext=(4, -10),
                    **NOTE)


def _zoom_panel(zax, res, name, present):
    t = res["time"]
    early = t <= ZOOM
    for col, style in present:
        zax.plot(t[early], res[col][early], **style)
    if name == "torques":  # thousands of N m in the first milliseconds
        zax.set_yscale("symlog", linthresh=10.0)
    zax.grid(alpha=0.3)
    zax.set_title(f"first {ZOOM:g} s" + (" (symmetric log)" if name == "torques" else ""),
                  fontsize=9)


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
        _log_axis(ax, _log_limits(t, [e for _, e, _ in present]))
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
            _say_clipped(ax, res, [("kinematic.x_e", None), ("kinematic.y_e", None)], lim,
                         where="")
        ax.set_ylabel("position errors\nin the robot's frame [m]")
        ax.legend(loc="upper right", fontsize=7)
        ax = axes[len(rows) + 1]
        ax.plot(t, res["kinematic.theta_e"], color="C4", lw=1, label="θ_e")
        lim = _limits(t, [res["kinematic.theta_e"]], after=ZOOM)
        if lim and t[-1] > 2 * ZOOM:
            ax.set_ylim(*lim)
            _say_clipped(ax, res, [("kinematic.theta_e", None)], lim, where="")
        ax.set_ylabel("heading error [rad]")
        for a in axes[len(rows):]:
            a.grid(alpha=0.3)
    _say_first_sample(axes[0], t)
    axes[0].set_title("Errors" + suffix)
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    return _save(fig, out_dir, "errors", formats)


def _say_first_sample(ax, t):
    """A log axis starts at the first sample after t = 0: where the recording is coarse, what
    happened before it is not on the figure; say so, and how to see it."""
    if len(t) > 1 and t[1] - t[0] > 1e-3:
        ax.annotate(f"recorded every {t[1] - t[0]:.3g} s: the first {t[1] - t[0]:.3g} s lie "
                    "before the first point (--output-interval 1e-4 shows them)", (0, 0),
                    xytext=(4, 4), **NOTE)


def plot_overlay(runs: dict, out_dir, formats=("png",)) -> list[Path]:
    """Overlay runs ``{label: results}``: trajectories, and the velocity errors on log axes
    (distinct line styles and markers, since some nearly coincide) with a panel of each run's
    difference from the first."""
    plt = _plt()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    return _overlay_trajectories(plt, runs, out_dir, formats) + \
        _overlay_errors(plt, runs, out_dir, formats)


def _overlay_trajectories(plt, runs, out_dir, formats):
    fig, ax = plt.subplots(figsize=(6.5, 5.5))
    first = next(iter(runs.values()))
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
    return _save(fig, out_dir, "compare_trajectory", formats)


def _overlay_errors(plt, runs, out_dir, formats):
    labels = list(runs)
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
            # the first run on top: the others are drawn under it (FESO's markers hid FTESO)
            ax.semilogy(t[pos], e[pos], lw=0.9, ls=st["ls"], marker=st["marker"],
                        markevery=_markevery(t), ms=4, label=label, color=f"C{i}",
                        zorder=2 + len(runs) - i)
        _log_axis(ax, _log_limits(runs[labels[0]]["time"], series))
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3, which="both")
    handles, names = axes[0, 0].get_legend_handles_labels()  # one legend, below the panels
    for col, (key, unit) in enumerate((("v", "m/s"), ("omega", "rad/s"))):
        _difference_panel(axes[2, col], runs, key, unit)
    axes[0, 0].set_title("linear channel")
    axes[0, 1].set_title("angular channel")
    if len(runs) > 1:
        axes[2, 0].set_title(f"each run's difference from {labels[0]}", fontsize=9)
        axes[2, 1].set_title(f"each run's difference from {labels[0]}", fontsize=9)
    fig.legend(handles, names, loc="lower center", ncol=len(names), fontsize=9, frameon=False)
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    return _save(fig, out_dir, "compare_errors", formats)


def _difference_panel(ax, runs, key, unit):
    """Each run's estimation error minus the first run's, where curves coincide on the log
    axes."""
    labels = list(runs)
    base = runs[labels[0]]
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
    # below the panel: inside it, it covered the held curve's last 20 s
    ex.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=3, fontsize=8)
    ex.grid(alpha=0.3, which="both")
    fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path
