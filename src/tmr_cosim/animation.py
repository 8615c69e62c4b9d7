"""The robot following the figure eight, as a GIF or an MP4 (:func:`animate`,
``tmr-cosim animate``)."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .plot import _have, _plt


def animate(res: np.ndarray, path, fps: int = 20, duration: float = 10.0,
            scale: float = 4.0, half_width: float = 0.25, force: bool = False) -> Path:
    """A GIF (or MP4, by ``path``'s suffix) of the robot following the figure eight.

    The robot is drawn as its body between two tracks, oriented by θ, ``scale`` times its size
    (``half_width`` = the track half-width b, the body 1.6 b long) so that it shows on a 20 m
    figure; the reference point (x_d, y_d) is the marker it chases.  ``duration`` seconds of
    animation at ``fps`` frames per second cover the whole run.  GIFs are written with Pillow
    (which matplotlib already needs), MP4s with ffmpeg where it is installed.  A file that is
    there already is replaced only with ``force``.
    """
    from matplotlib import animation

    path = Path(path)
    _check_animation(res, path, fps, duration, scale, force)
    plt = _plt()
    t = res["time"]
    n_frames = max(2, min(len(t), int(round(fps * duration))))
    index = np.unique(np.linspace(0, len(t) - 1, n_frames).round().astype(int))
    fig, ax = plt.subplots(figsize=(6.5, 6))
    drawing = _RobotDrawing(ax, res, index, scale, half_width)
    anim = animation.FuncAnimation(fig, drawing.draw, frames=len(index), blit=False)
    writer = animation.FFMpegWriter(fps=fps) if path.suffix.lower() == ".mp4" else \
        animation.PillowWriter(fps=fps)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix.lower()}")
    try:  # through a temporary file: a link at that name is replaced, never written through
        anim.save(str(tmp), writer=writer)
        os.replace(tmp, path)
    except OSError as exc:  # named by the file it was to be, not its temporary name
        raise OSError(exc.errno, exc.strerror, str(path)) from None
    finally:
        tmp.unlink(missing_ok=True)
        plt.close(fig)
    return path


def _check_animation(res, path, fps, duration, scale, force):
    import math

    from matplotlib import animation

    from .outdir import OutputError, add_force, another_out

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
    if (path.exists() or path.is_symlink()) and not force:
        raise OutputError(f"{path} exists; {another_out()}, or {add_force()} to replace it")


class _RobotDrawing:
    """The animation's figure: the desired path, the robot's trace, its body between two
    tracks, and the reference point; :meth:`draw` moves them to frame ``i``."""

    def __init__(self, ax, res, index, scale, half_width):
        from matplotlib.patches import Polygon

        self.res, self.index, self.scale = res, index, scale
        self.ref = _have(res, "reference.x_d", "reference.y_d")
        if self.ref:
            ax.plot(res["reference.x_d"], res["reference.y_d"], color="k", lw=2.5, alpha=0.2,
                    label="desired path")
        self.trace, = ax.plot([], [], "C0", lw=1.2, label="robot's path")
        self.target, = ax.plot([], [], "kx", ms=8, mew=2, label="reference point")
        self.b, self.length = half_width * scale, 1.6 * half_width * scale
        self.track = 0.35 * half_width * scale
        b, track = self.b, self.track
        self.body = Polygon(self.outline(0, 0, 0, 0, b - track), closed=True, fc="C0",
                            alpha=0.6)
        self.nose = Polygon([(0, 0)] * 3, closed=True, fc="w")
        self.tracks = [Polygon(self.outline(0, 0, 0, side * (b - track / 2), track / 2),
                               closed=True, fc="0.2") for side in (-1, 1)]
        for patch in [self.body, self.nose] + self.tracks:
            ax.add_patch(patch)
        pad = 2 * self.length
        xs = np.concatenate([res["robot.x"]] + ([res["reference.x_d"]] if self.ref else []))
        ys = np.concatenate([res["robot.y"]] + ([res["reference.y_d"]] if self.ref else []))
        ax.set(xlim=(xs.min() - pad, xs.max() + pad), ylim=(ys.min() - pad, ys.max() + pad),
               xlabel="x [m]", ylabel="y [m]", aspect="equal")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
        self.label = ax.set_title("")

    def outline(self, cx, cy, angle, dy, w):
        c, s = np.cos(angle), np.sin(angle)
        corners = [(-self.length / 2, dy - w), (self.length / 2, dy - w),
                   (self.length / 2, dy + w), (-self.length / 2, dy + w)]
        return [(cx + c * u - s * v, cy + s * u + c * v) for u, v in corners]

    def draw(self, i):
        res, k = self.res, self.index[i]
        x, y, th = res["robot.x"][k], res["robot.y"][k], res["robot.theta"][k]
        b, track, length = self.b, self.track, self.length
        self.trace.set_data(res["robot.x"][:k + 1], res["robot.y"][:k + 1])
        if self.ref:
            self.target.set_data([res["reference.x_d"][k]], [res["reference.y_d"][k]])
        self.body.set_xy(self.outline(x, y, th, 0, b - track))
        c, s = np.cos(th), np.sin(th)
        tip = (x + c * length / 2, y + s * length / 2)
        back = [(x + c * length / 4 - s * side * (b - track) * 0.6,
                 y + s * length / 4 + c * side * (b - track) * 0.6) for side in (-1, 1)]
        self.nose.set_xy([tip] + back)
        for patch, side in zip(self.tracks, (-1, 1)):
            patch.set_xy(self.outline(x, y, th, side * (b - track / 2), track / 2))
        self.label.set_text(f"t = {res['time'][k]:6.2f} s   (robot drawn {self.scale:g}× its "
                            "size)")
        return [self.trace, self.target, self.body, self.nose, self.label] + self.tracks
