"""What the figures say about what they do not show (issue 31, items 15 and 18): a panel
whose scale cuts a curve off names the curve and its peak, and a coarse recording says that
the first instants lie before its first point.  The texts are read off the figures as drawn
(each figure's annotations, caught where it is saved), from a real run of the paper's loop."""
import numpy as np

from tmr_cosim import api, plot


def _texts(res, monkeypatch, tmp_path, panels=None) -> dict:
    """Each figure's annotations as drawn; ``panels``: filled with each linear panel's
    ``(name, y-limits, [each line's y data], [its texts])``."""
    drawn = {}

    def keep(fig, out_dir, name, formats):
        drawn[name] = [t.get_text() for ax in fig.axes for t in ax.texts]
        if panels is not None:
            panels.extend((name, ax.get_ylim(), [np.asarray(ln.get_ydata(), float)
                                                 for ln in ax.get_lines()],
                           [t.get_text() for t in ax.texts])
                          for ax in fig.axes if ax.get_yscale() == "linear")
        plot._plt().close(fig)
        return []

    monkeypatch.setattr(plot, "_save", keep)
    plot.plot_results(res, tmp_path)
    return drawn


def _extreme(t, y, before):
    """The value of ``y`` furthest from zero before ``before`` s, and the note's words."""
    early = y[t <= before]
    v = float(early[np.argmax(np.abs(early))])
    return f"{'up to' if v > 0 else 'down to'} {v:.3g} ("


def test_clipped_panels_and_a_coarse_recording_say_so(fmu_dir, monkeypatch, tmp_path):
    res = api.simulate("paper", stop_time=5.0, fmu_dir=fmu_dir).data  # every 10 ms
    drawn = _texts(res, monkeypatch, tmp_path)
    # the position errors' panel is scaled to t > 2 s; y_e's peak is before
    peak = float(np.max(np.abs(res["kinematic.y_e"][res["time"] <= 2.0])))
    assert peak > 0.1 and float(np.max(np.abs(res["kinematic.y_e"][res["time"] > 2.0]))) < 0.02
    words = _extreme(res["time"], res["kinematic.y_e"], 2.0)
    assert any(f"{words}kinematic.y_e, t = " in text for text in drawn["errors"]), \
        drawn["errors"]
    # the angular velocities' panel: the largest of its curves is named (ω_c's 4 rad/s)
    cols = [c for c in ("robot.omega", "observer.omega_hat", "kinematic.omega_c")
            if c in res.dtype.names]
    peak, col = max((float(np.max(np.abs(res[c]))), c) for c in cols)
    assert col == "kinematic.omega_c" and peak > 3.0
    words = _extreme(res["time"], res[col], 2.0)
    assert any(text.startswith("off this scale (right): ") and f"{words}{col}, t = " in text
               for text in drawn["velocities"]), drawn["velocities"]
    assert ("recorded every 0.01 s: the first 0.01 s lie before the first point "
            "(--output-interval 1e-4 shows them)") in drawn["errors"]


def test_every_curve_a_panel_cuts_off_is_said_on_it_above_and_below(fmu_dir, monkeypatch,
                                                                   tmp_path):
    """Every linear panel: each side (above, below) of its scale that a line leaves is an
    entry of the panel's note, with the furthest value of all its lines on that side
    (velocities.png named robot.v's 1.26 but not v(0) = 0 below the floor; the heading panel
    only θ_e(0), not the dip near 0.5 s; torques.png cut τ_l's -48 N·m without a note)."""
    res = api.simulate("paper", stop_time=5.0, output_interval=1e-3, fmu_dir=fmu_dir).data
    panels = []
    _texts(res, monkeypatch, tmp_path, panels)
    checked = 0
    for name, (lo, hi), lines, texts in panels:
        pad = 1e-9 * max(abs(lo), abs(hi))
        ys = [y[np.isfinite(y)] for y in lines if len(y) > 2]
        top = max((y.max() for y in ys if y.size and y.max() > hi + pad), default=None)
        bottom = min((y.min() for y in ys if y.size and y.min() < lo - pad), default=None)
        notes = [t for t in texts if t.startswith("off this scale")]
        assert len(notes) == (top is not None or bottom is not None), (name, notes)
        for value, word in ((top, "up to"), (bottom, "down to")):
            assert (value is not None) == any(f"{word} {value:.3g} (" in t for t in notes
                                              if value is not None) or value is None, \
                (name, word, value, notes)
            assert (value is None) == (not any(f"{word} " in t for t in notes)), (name, notes)
            checked += value is not None
    assert checked >= 3  # robot.v above, v(0) below, the heading's dip, ...


def test_a_fine_recording_needs_no_note(fmu_dir, monkeypatch, tmp_path):
    res = api.simulate("paper", stop_time=0.05, output_interval=1e-4, fmu_dir=fmu_dir).data
    drawn = _texts(res, monkeypatch, tmp_path)
    assert not any(t.startswith("recorded every") for t in drawn["errors"]), drawn["errors"]


def test_the_gains_heat_map_colours_values_close_together_linearly(fmu_dir, fmu_cache,
                                                                  monkeypatch, tmp_path):
    """Issue 31, item 17: values 0.1 % apart had a log10 colour bar (-0.7618 ... -0.7628), and
    no title said how long a run was.  The rows are made up (the figure is what is tested):
    one metric 0.1 % apart, one over three decades."""
    from matplotlib.figure import Figure

    from tmr_cosim.locations import sweeps_dir
    from tmr_cosim.sweep import file as sweep_file
    from tmr_cosim.sweep.figures import plot_sweep

    sweep = sweep_file.load(sweeps_dir() / "gains.toml", fmu_cache, fmu_dir, stop=0.5,
                            check_runs=False)
    sweep.metrics = ("max_position_error", "iae_znn_v")
    rows = [{"index": str(r.index), "status": "done",
             **{k: str(v) for k, v in r.values.items()},
             "max_position_error": str(0.1823 + 1e-4 * (i % 4) / 3),
             "iae_znn_v": str(10.0 ** (-2 - i / 5))} for i, r in enumerate(sweep.runs)]
    drawn = {}

    def keep(fig, path, **kw):
        drawn["title"] = fig._suptitle.get_text()
        drawn["bars"] = [ax.get_ylabel() for ax in fig.axes if ax.get_label() == "<colorbar>"]
        fig.canvas.draw()
        drawn["ticks"] = [t.get_text() for ax in fig.axes if ax.get_label() == "<colorbar>"
                          for t in ax.get_yticklabels()]
        drawn["offsets"] = [ax.yaxis.get_offset_text().get_text() for ax in fig.axes
                            if ax.get_label() == "<colorbar>"]

    monkeypatch.setattr(Figure, "savefig", keep)
    plot_sweep(sweep, rows, tmp_path)
    assert drawn["title"] == "sweep gains: 16 runs done, 0.5 s each"
    assert drawn["bars"] == ["value", "log10 of the value"]
    assert drawn["offsets"] == ["", ""]  # no "+1.82e-1" above the bar: the values themselves
    assert any(t.startswith("0.182") for t in drawn["ticks"]), drawn["ticks"]


def test_the_first_run_of_a_comparison_is_drawn_on_top(fmu_dir, monkeypatch, tmp_path):
    """compare_errors.png: the first variant's line lies above the others' (FESO's markers,
    drawn after it, hid FTESO where the two coincide)."""
    res = api.simulate("paper", stop_time=0.05, output_interval=1e-3, fmu_dir=fmu_dir).data
    orders = {}

    def keep(fig, out_dir, name, formats):
        orders[name] = [{ln.get_label(): ln.get_zorder() for ln in ax.get_lines()}
                        for ax in fig.axes[:4]]
        plot._plt().close(fig)
        return []

    monkeypatch.setattr(plot, "_save", keep)
    plot.plot_overlay({"FTESO": res, "LESO": res, "FESO": res}, tmp_path)
    for panel in orders["compare_errors"]:
        assert panel["FTESO"] > panel["LESO"] > panel["FESO"], panel
