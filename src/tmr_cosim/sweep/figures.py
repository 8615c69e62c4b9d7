"""The sweep's figure, ``sweep.png`` (:func:`plot_sweep`), chosen by the sweep's shape: box
plots for Monte-Carlo studies, a heat map for a grid of two continuous numbers, the metric
against the parameter for one, and for categories (a swap, an integer parameter such as
``noise.kind``) markers at one category axis, one series per combination of the others, offset
so that none hides another, or bars on a linear axis from zero where one category is all there
is.  One panel per metric, every metric, titled with its unit; categories in the sweep's
order."""
from __future__ import annotations

import math
from pathlib import Path

from .file import Sweep
from .plan import kind_of


def number(text):
    """A table cell as a float, or None."""
    try:
        return float(text)
    except (TypeError, ValueError):
        return None


def x_axis(values: set):
    """``(position of a value, ticks)`` of a numeric sweep axis: a log axis where the values
    are positive and span a decade or more, and ``inf`` (no limit) drawn at the right end, one
    step beyond the largest finite value, labelled ``∞``; ``ticks`` is ``(scale, positions,
    labels)``, or ``None`` where matplotlib's own axis does."""
    finite = sorted(v for v in values if math.isfinite(v))
    log = bool(finite) and finite[0] > 0 and finite[-1] >= 10 * finite[0]
    if math.inf not in values or not finite:
        if not log:
            return (lambda v: v), None
        return (lambda v: v), ("log", finite, [f"{v:g}" for v in finite])
    far = finite[-1] * 10 if log else finite[-1] + max(1.0, finite[-1] - finite[0]) * 0.2

    def at(v):
        return far if v == math.inf else v
    return at, ("log" if log else "linear", finite + [far], [f"{v:g}" for v in finite] + ["∞"])


def plot_sweep(sweep: Sweep, rows: list, out_dir) -> list[Path]:
    """``out_dir/sweep.png`` of the sweep's done rows (the module docstring); [] where there
    is nothing to draw."""
    done = [r for r in rows if r.get("status") == "done"]
    if not done:
        return []
    figure = _SweepFigure(sweep, done)
    if not figure.metrics:
        return []
    return [figure.draw(len(rows) - len(done), Path(out_dir) / "sweep.png")]


class _SweepFigure:
    def __init__(self, sweep: Sweep, done: list):
        self.sweep, self.done = sweep, done
        first = sweep.runs[0].values if sweep.runs else {}

        def is_category(k):
            v = first.get(k)
            return kind_of(k)[0] == "swap" or isinstance(v, (str, bool)) or (
                isinstance(v, int) and not isinstance(v, bool))

        # a number with two values (on and off, say) reads better as two series than an axis
        self.numeric = [k for k in sweep.varied if not is_category(k)
                        and all(number(r[k]) is not None for r in done)
                        and (len({r[k] for r in done}) > 2 or sweep.shape["random"])]
        self.categorical = [k for k in sweep.varied if k not in self.numeric]
        self.metrics = [m for m in sweep.metrics
                        if any(number(r.get(m)) is not None for r in done)]
        self.order = {k: [] for k in sweep.varied}  # each key's values in the sweep's order
        for run in sweep.runs:
            for k, v in run.values.items():
                if str(v) not in self.order[k]:
                    self.order[k].append(str(v))
        self.kind = self._kind()
        # the category on the x axis (the one with most values); the others make the series
        self.axis_key = max(self.categorical, key=lambda k: len(self.order[k])) \
            if self.kind == "points" else None
        self.series_keys = [k for k in self.categorical if k != self.axis_key]
        keys = self.series_keys if self.kind == "points" else None
        self.groups = list(dict.fromkeys(self.group(r, keys) for r in
                                         sorted(done, key=lambda r: int(r["index"]))))

    def _kind(self) -> str:
        if self.sweep.shape["random"]:
            return "boxes"
        if len(self.numeric) == 2 and all(k in self.sweep.shape["grid"] for k in self.numeric):
            return "heatmap"
        if len(self.numeric) == 1:
            return "lines"
        return "bars" if len(self.categorical) == 1 else "points"

    def shown(self, k, v) -> str:
        from ..paper_model import CATEGORY_NAMES

        names = CATEGORY_NAMES.get(k)
        try:
            return names[int(v)] if names else str(v)
        except (ValueError, IndexError):
            return str(v)

    def group(self, r, keys=None) -> str:
        keys = self.categorical if keys is None else keys
        return ", ".join(f"{k} = {self.shown(k, r[k])}" for k in keys) or "all runs"

    # ------------------------------------------------------------ the figure
    def draw(self, failed: int, path: Path) -> Path:
        from ..plot import _plt

        plt = _plt()
        ncols = min(4, len(self.metrics))
        nrows = -(-len(self.metrics) // ncols)
        fig, axes = plt.subplots(nrows, ncols, figsize=(4.6 * ncols, 3.8 * nrows),
                                 squeeze=False)
        for ax, m in zip(axes.flat, self.metrics):
            self.panel(fig, ax, m)
        for ax in list(axes.flat)[len(self.metrics):]:
            ax.set_visible(False)
        fig.suptitle(f"sweep {self.sweep.name}: {len(self.done)} runs done"
                     + (f", {failed} failed (not shown)" if failed else "") + self.length())
        self.legend(fig, axes.flat[0])
        fig.savefig(path, dpi=110, bbox_inches="tight")
        plt.close(fig)
        return path

    def length(self) -> str:
        """The simulated time of a run, for the title: one span, or the range where the runs
        differ (a swept stop time)."""
        spans = sorted({r.scenario.experiment.stop - r.scenario.experiment.start
                        for r in self.sweep.runs})
        if not spans:
            return ""
        if len(spans) == 1:
            return f", {spans[0]:g} s each"
        return f", {spans[0]:g} to {spans[-1]:g} s"

    def panel(self, fig, ax, m):
        from ..paper_model import metric_label

        label = metric_label(m)
        values = [v for r in self.done if (v := number(r.get(m))) is not None]
        # a log axis only where the values span a decade or more (else its labels say little)
        positive = bool(values) and min(values) > 0 and max(values) >= 10 * min(values)
        if len(values) < len(self.done) and m.startswith("settle_"):
            label += " (missing: never below)"
        label += getattr(self, self.kind)(fig, ax, m, positive) or ""
        if not positive and self.kind in ("lines", "points", "boxes"):
            ax.ticklabel_format(axis="y", style="sci", scilimits=(-3, 4), useOffset=False)
        ax.set_title(label, fontsize=10)
        ax.grid(alpha=0.3, which="both")

    def legend(self, fig, ax):
        handles, labels = ax.get_legend_handles_labels()
        if not (handles and len(self.groups) > 1 and self.kind in ("lines", "points")):
            fig.tight_layout()
            return
        # as many columns as the figure's width holds (about 13 characters per inch at 9 pt)
        width = fig.get_size_inches()[0] * 13
        ncol = max(1, min(len(labels), 5, int(width // (max(map(len, labels)) + 6))))
        legend_rows = -(-len(labels) // ncol)
        fig.legend(handles, labels, loc="lower center", ncol=ncol, fontsize=9, frameon=False)
        fig.tight_layout(rect=(0, min(0.4, 0.03 + 0.2 * legend_rows / fig.get_size_inches()[1]),
                               1, 1))

    # ----------------------------------------------------- one kind each
    def boxes(self, fig, ax, m, positive):
        data = [[v for r in self.done if self.group(r) == g if (v := number(r[m])) is not None]
                for g in self.groups]
        ax.boxplot(data, showfliers=True)
        ax.set_xticks(range(1, len(self.groups) + 1), self.groups, fontsize=8)
        ax.set_yscale("log" if positive else "linear")

    def heatmap(self, fig, ax, m, positive):
        import numpy as np

        kx, ky = self.numeric
        first = [r for r in self.done if self.group(r) == self.groups[0]]
        xs = sorted({number(r[kx]) for r in first})
        ys = sorted({number(r[ky]) for r in first})
        grid = np.full((len(ys), len(xs)), np.nan)
        for r in first:
            v = number(r[m])
            if v is not None:
                grid[ys.index(number(r[ky])), xs.index(number(r[kx]))] = v
        # log10 colours only where the values span a decade (0.1 % apart, its colour bar
        # read -0.7618 to -0.7628: the values themselves say more)
        finite = grid[np.isfinite(grid)]
        log = finite.size > 0 and finite.min() > 0 and finite.max() >= 10 * finite.min()
        im = ax.imshow(np.log10(grid) if log else grid, origin="lower", aspect="auto",
                       cmap="viridis")
        ax.set_xticks(range(len(xs)), [f"{x:g}" for x in xs], fontsize=8)
        ax.set_yticks(range(len(ys)), [f"{y:g}" for y in ys], fontsize=8)
        ax.set(xlabel=kx, ylabel=ky)
        bar = fig.colorbar(im, ax=ax, label="log10 of the value" if log else "value")
        if not log:
            bar.formatter.set_useOffset(False)
            bar.formatter.set_powerlimits((-3, 4))
            bar.update_ticks()
        return f" ({self.groups[0]})" if len(self.groups) > 1 else ""

    def lines(self, fig, ax, m, positive):
        from ..plot import STYLES

        (k,) = self.numeric
        at, ticks = x_axis({number(r[k]) for r in self.done})
        for i, g in enumerate(self.groups):
            pts = sorted((at(number(r[k])), number(r[m])) for r in self.done
                         if self.group(r) == g)
            pts = [(x, y) for x, y in pts if y is not None]
            if pts:
                st = STYLES[i % len(STYLES)]
                ax.plot(*zip(*pts), marker=st["marker"] or "o", ls=st["ls"], ms=5,
                        color=f"C{i}", label=g)
        ax.set_xlabel(k)
        if ticks:
            ax.set_xscale(ticks[0])
            ax.set_xticks(*ticks[1:], fontsize=8)
            ax.minorticks_off()
        if positive:
            ax.set_yscale("log")

    def points(self, fig, ax, m, positive):
        from ..plot import STYLES

        cats = self.order[self.axis_key]
        width = 0.7 / max(1, len(self.groups))
        for i, g in enumerate(self.groups):
            xs, ys = [], []
            for r in self.done:
                v = number(r[m])
                if self.group(r, self.series_keys) == g and v is not None:
                    xs.append(cats.index(str(r[self.axis_key]))
                              + (i - (len(self.groups) - 1) / 2) * width)
                    ys.append(v)
            st = STYLES[i % len(STYLES)]
            ax.plot(xs, ys, ls="none", marker=st["marker"] or "o", ms=6, color=f"C{i}",
                    label=g)
        ax.set_xticks(range(len(cats)), [self.shown(self.axis_key, c) for c in cats],
                      fontsize=8)
        ax.set_xlabel(self.axis_key)
        if positive:
            ax.set_yscale("log")

    def bars(self, fig, ax, m, positive):
        """One category: a linear axis from zero."""
        import numpy as np

        (k,) = self.categorical
        cats = self.order[k]
        heights = []
        for c in cats:
            v = next((number(r[m]) for r in self.done if str(r[k]) == c), None)
            heights.append(np.nan if v is None else v)
        ax.bar(range(len(cats)), heights, color=[f"C{i}" for i in range(len(cats))])
        ax.set_xticks(range(len(cats)), [self.shown(k, c) for c in cats], fontsize=9)
        ax.set_ylim(0, None)
        ax.ticklabel_format(axis="y", style="sci", scilimits=(-3, 4))
