"""The figures' content: captions, labels, legends clear of the data, tick labels apart.

Each figure function is run as the scenarios run it; the figure it saves is captured (the saver
is wrapped, the PNG still written) and measured with matplotlib's text extents at the saved size.
"""
import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import to_rgb
from matplotlib.legend import Legend

import liveteach.plots.arm as arm_plots
import liveteach.plots.gmm as gmm_plots
import liveteach.plots.teleop as tplots
from liveteach.models.gmm import GMM
from conftest import capture_figures
from liveteach.scenarios import peg_in_hole as P

TWO_PI = 2 * np.pi


@pytest.fixture
def captured(monkeypatch):
    """Figures saved through ``style.save_figure`` by the plot modules, in order."""
    return capture_figures(monkeypatch, tplots, arm_plots, gmm_plots)


def renderer(fig):
    canvas = FigureCanvasAgg(fig)  # a closed pyplot figure keeps no drawing canvas
    canvas.draw()
    return canvas.get_renderer()


def texts(fig):
    return [t for t in fig.findobj(lambda a: hasattr(a, "get_text") and hasattr(a, "get_gid"))
            if t.get_text()]


def by_gid(fig, gid):
    return [t for t in texts(fig) if t.get_gid() == gid]


def caption(fig):
    (c,) = [t for t in fig.texts if t.get_text().startswith("Fig.")]
    return c


def legends(fig):
    return [lg for lg in fig.findobj(Legend)]


def overlap(a, b, pad=0.5):
    """Do two display bboxes overlap by more than ``pad`` pixels each way?"""
    return (min(a.x1, b.x1) - max(a.x0, b.x0) > pad) and (min(a.y1, b.y1) - max(a.y0, b.y0) > pad)


def check_layout(fig, r):
    """Legends off every axes' data area, caption inside the figure and clear of the axes."""
    areas = [ax.get_window_extent(r) for ax in fig.axes]
    for lg in legends(fig):
        box = lg.get_window_extent(r)
        assert not any(overlap(box, a) for a in areas), lg.get_texts()[0].get_text()
        assert fig.bbox.x0 - 1 <= box.x0 and box.x1 <= fig.bbox.x1 + 1
    cap = [t for t in fig.texts if t.get_text().startswith("Fig.")]
    for c in cap:
        box = c.get_window_extent(r)
        assert fig.bbox.x0 <= box.x0 and box.x1 <= fig.bbox.x1 and box.y0 >= fig.bbox.y0
        for ax in fig.axes:
            assert not overlap(box, ax.get_tightbbox(r))


def tick_labels_apart(fig, r):
    boxes = []
    for ax in fig.axes:
        boxes += [t.get_window_extent(r) for t in ax.get_xticklabels() if t.get_text()]
    assert len(boxes) >= 3
    for i in range(len(boxes)):
        for j in range(i + 1, len(boxes)):
            assert not overlap(boxes[i], boxes[j], pad=0.0), (i, j)


# ---------------------------------------------------------------------- Fig. 4
def _fig4_inputs(offset=0.017, cycles=3, period=10.0):
    t = np.arange(0, cycles * period, 1e-3)
    s = np.mod(TWO_PI * t / period, TWO_PI)
    y_slave = 0.015 - 0.025 * (np.sin(2 * s) > 0.5)
    y_op = y_slave + offset * np.clip((t - 12.0) / 2.0, 0, 1)  # offset from the correction on
    gamma = np.where((t > 10.5) & (t < 12.4), 0.86, 0.14)
    return t, gamma, y_op, y_slave.copy(), y_slave, period, cycles


def test_fig4_regions_of_interest_numbered_in_every_cycle(tmp_path, captured):
    t, gamma, y_op, y_agent, y_slave, period, cycles = _fig4_inputs()
    arcs = [(0.3, 1.5), (3.2, 4.5)]
    tplots.fig4(tmp_path / "f4.png", t, gamma, y_op, y_agent, y_slave, period, cycles, 0.7, arcs,
                cap_time=8.0)
    assert (tmp_path / "f4.png").read_bytes()[:4] == b"\x89PNG"
    fig = captured[-1]
    r = renderer(fig)
    # 2 ranges x 3 cycles, numbered 1..6 in time order, each at the centre of its band
    centres = sorted(c * period + 0.5 * (a + b) / TWO_PI * period for c in range(3)
                     for a, b in arcs)
    labels = [by_gid(fig, f"region-{i}")[0] for i in range(1, 7)]
    assert [lb.get_text() for lb in labels] == [str(i) for i in range(1, 7)]
    np.testing.assert_allclose([lb.get_position()[0] for lb in labels], centres, atol=1e-9)
    assert not by_gid(fig, "region-7")
    text = caption(fig).get_text().replace("\n", " ")
    assert "regions of interest" in text and "same phase in every cycle" in text
    assert "Dashed vertical lines: boundaries of consecutive cycles" in text
    assert "(0.7)" in text and "caps are placed" in text
    # the master-slave offset, measured independently: median over the last cycle
    last = t >= 2 * period
    off = np.median(y_op[last] - y_slave[last]) * 1000
    assert f"master stays {off:.0f} mm above the slave" in text and "re-index" in text
    assert by_gid(fig, "offset-label")[0].get_text() == f"offset\n{off:.0f} mm"
    assert by_gid(fig, "plate-label")
    check_layout(fig, r)
    # the offset label sits right of the run's end, clear of every curve
    box = by_gid(fig, "offset-label")[0].get_window_extent(r)
    x_end = fig.axes[1].transData.transform((t[-1], 0))[0]
    assert box.x0 > x_end


def test_fig4_without_offset_or_regions_says_so(tmp_path, captured):
    t, gamma, y_op, y_agent, y_slave, period, cycles = _fig4_inputs(offset=0.0)
    tplots.fig4(tmp_path / "f4.png", t, gamma * 0, y_slave, y_agent, y_slave, period, cycles,
                0.7, [])
    fig = captured[-1]
    text = caption(fig).get_text().replace("\n", " ")
    assert "no region of interest" in text and "offset" not in text
    assert not by_gid(fig, "region-1") and not by_gid(fig, "offset-label")


# ---------------------------------------------------------------------- Fig. 5
def _workload(threshold=0.7):
    rng = np.random.default_rng(0)
    out = {}
    for c in P.CONDITIONS:
        m = {}
        for key in ("operator_work_J", "time_in_control_s", "peak_force_N", "interventions"):
            v = rng.uniform(1, 5, 3)
            m[key] = {"mean": float(v.mean()), "min": float(v.min()), "max": float(v.max())}
        m["time_in_control_threshold"] = {"mean": threshold, "min": threshold, "max": threshold}
        out[c] = m
    return out


def test_fig5_tick_labels_apart_and_threshold_named(tmp_path, captured):
    tplots.fig5(tmp_path / "f5.png", _workload(0.7), 3, 3, blocked=(1, 3))
    fig = captured[-1]
    r = renderer(fig)
    tick_labels_apart(fig, r)
    titles = [ax.get_title() for ax in fig.axes]
    assert "time in control, dominance > 0.7 (s)" in titles
    text = caption(fig).get_text().replace("\n", " ")
    assert "above 0.7, the learning threshold of Fig. 4" in text and "NASA-TLX" in text
    assert "end of the master's workspace" in text
    assert "holes 1 and 3 blocked" in fig._suptitle.get_text()
    # interventions are counts: integer ticks only
    ax = fig.axes[[a.get_title() for a in fig.axes].index("interventions")]
    ticks = ax.get_yticks()
    np.testing.assert_allclose(ticks, np.round(ticks))
    check_layout(fig, r)


# ---------------------------------------------------------------------- Fig. 3
def _demo_four_dips(period=20.0):
    t = np.arange(0, period, 1e-3)
    s = TWO_PI * t / period
    y = np.full_like(t, 0.015)
    for k in range(4):  # one insertion per hole, in visiting order
        c = (k + 0.4) * TWO_PI / 4
        y = np.where(np.abs(s - c) < 0.3, -0.010, y)
    return t, y, s


def test_hole_dips_in_visiting_order():
    t, y, s = _demo_four_dips()
    dips = tplots.hole_dips(s, y)
    assert len(dips) == 4
    centres = [(k + 0.4) * TWO_PI / 4 for k in range(4)]
    np.testing.assert_allclose([0.5 * (a + b) for a, b in dips], centres, atol=2e-3)
    assert tplots.hole_dips(s, np.abs(y)) == []


def test_fig3_marks_holes_blocked_and_plate_top(tmp_path, captured):
    t, y, s = _demo_four_dips()
    model = GMM(12, periodic={0: TWO_PI}, random_state=0).fit(np.column_stack([s, y])[::10])
    grid = np.linspace(0, TWO_PI, 400, endpoint=False)
    ref = model.predict(grid)[:, 0]
    tplots.fig3(tmp_path / "f3.png", t, y, 20.0, model, grid, ref, [ref + 0.001, ref + 0.002],
                blocked=(1, 3))
    fig = captured[-1]
    r = renderer(fig)
    dips = tplots.hole_dips(s, y)
    for k in range(1, 5):
        labels = by_gid(fig, f"hole-{k}")
        assert len(labels) == 3  # in every panel
        for lb in labels:
            assert lb.get_position()[0] == pytest.approx(0.5 * sum(dips[k - 1]))
            blocked = k in (1, 3)
            assert lb.get_text() == f"hole {k}" + ("\nblocked" if blocked else "")
            assert (to_rgb(lb.get_color()) == to_rgb(tplots.BLOCKED_COLOUR)) == blocked
    assert len(by_gid(fig, "plate-label")) == 3
    assert by_gid(fig, "plate-label")[0].get_text() == "plate top\n(y = 0)"
    assert "blocked in the modified task (1, 3)" in caption(fig).get_text().replace("\n", " ")
    # hole labels clear of each other and of the legends
    boxes = [lb.get_window_extent(r) for k in range(1, 5) for lb in by_gid(fig, f"hole-{k}")]
    for lg in legends(fig):
        assert not any(overlap(lg.get_window_extent(r), b) for b in boxes)
    check_layout(fig, r)


# ---------------------------------------------------------------------- model_demo
def test_model_demo_legend_clear_of_the_corrected_region(tmp_path, captured):
    from liveteach.scenarios.model_demo import run_model_demo
    s = run_model_demo(tmp_path)
    lo, hi = s["corrected_phase_range"]
    fig = captured[-1]
    r = renderer(fig)
    (ax,) = fig.axes
    assert ax.get_ylabel() == "y (m)" and "rad" in ax.get_xlabel()
    (lg,) = legends(fig)
    assert "corrected phase range (0.3-1.3 rad)" in [t.get_text() for t in lg.get_texts()]
    x0, x1 = ax.transData.transform([(lo, 0), (hi, 0)])[:, 0]
    box = lg.get_window_extent(r)
    assert box.x0 > x1 or box.x1 < x0  # the legend is not over the corrected phases
    check_layout(fig, r)
    title = ax.title.get_window_extent(r)
    assert fig.bbox.x0 <= title.x0 and title.x1 <= fig.bbox.x1  # not cut off


# ---------------------------------------------------------------------- arm figures
def _traj(n=50, shift=0.0):
    t = np.linspace(0, 3.5, n)
    return np.column_stack([t, 0.5 + shift + 0.01 * t, 0.1 * t, 0.5 - 0.05 * t])


def test_goal_refinement_legend_names_what_is_drawn(tmp_path, captured):
    demos = [_traj(shift=0.01 * k) for k in range(3)]
    generated = [_traj(shift=0.002 * k) for k in range(5)]
    guided = [{"t": g[:, 0], "ee": g[:, 1:] + 0.003} for g in generated[:4]]
    arm_plots.plot_goal_refinement(tmp_path / "g.png", demos, generated, guided,
                                   [100, 30, 13, 5, 2.7], np.array([0.45, 0.3, 0.3]),
                                   np.array([0.45, 0.36, 0.22]))
    fig = captured[-1]
    r = renderer(fig)
    assert not any("black" in t.get_text() for t in texts(fig))
    (lg,) = legends(fig)
    entries = dict(zip([t.get_text() for t in lg.get_texts()], lg.legend_handles))
    assert {"demonstrations", "guided executions", "old goal", "new goal",
            "original model", "after refinement 4"} <= set(entries)
    # the legend's colour for the demonstrations is the colour they are drawn in
    demo_lines = [ln for ln in fig.axes[0].get_lines() if ln.get_label() == "demonstrations"]
    assert to_rgb(entries["demonstrations"].get_color()) == to_rgb(demo_lines[0].get_color())
    err = fig.axes[3]
    ticks = [tk for tk in err.get_xticks() if err.get_xlim()[0] <= tk <= err.get_xlim()[1]]
    np.testing.assert_allclose(ticks, np.round(ticks))
    assert len(ticks) == 5
    check_layout(fig, r)


def _execution(n=40, d=0.0):
    t = np.linspace(0, 4, n)
    p = np.column_stack([0.2 + 0.02 * t, 0.03 * t + d, 0.6 - 0.01 * t])
    return {"t": t, "elbow": p, "ee": p + [0.3, 0.0, -0.3], "ee_ref": p + [0.3, 0, -0.3],
            "ee_error": 1e-4 * np.abs(np.sin(t)), "clearance": 0.05 - 0.01 * t}


def test_nullspace_figures_draw_what_they_promise(tmp_path, captured):
    nominal, learned = _execution(), _execution(d=0.01)
    pushed = [_execution(d=0.011), _execution(d=0.012)]
    arm_plots.plot_nullspace_elbow(tmp_path / "e.png", nominal, pushed, learned,
                                   np.array([0.25, 0.05, 0.6]), 0.05, nominal["clearance"],
                                   learned["clearance"])
    fig = captured[-1]
    r = renderer(fig)
    a3d = fig.axes[0]
    dashed = [ln for ln in a3d.get_lines() if ln.get_linestyle() == "--"]
    assert len(dashed) == 2 * len(pushed)  # elbow and end effector of every pushed execution
    # drawn on top of the learned path they run along (no depth re-sorting)
    solid = [ln for ln in a3d.get_lines() if ln.get_linestyle() == "-"]
    assert a3d.computed_zorder is False
    assert min(a3d.get_children().index(d) for d in dashed) > max(
        a3d.get_children().index(s) for s in solid)
    names = [t.get_text() for lg in legends(fig) for t in lg.get_texts()]
    assert "elbow, pushed (dashed)" in names and "end effector, pushed (dashed)" in names
    lg3d = a3d.get_legend().get_window_extent(r)
    for ax in fig.axes[1:]:
        assert not overlap(lg3d, ax.get_tightbbox(r))

    demos = [np.column_stack([d["t"], d["elbow"]]) for d in pushed]
    arm_plots.plot_nullspace_learning(tmp_path / "l.png", demos,
                                      np.column_stack([learned["t"], learned["elbow"]]))
    fig = captured[-1]
    r = renderer(fig)
    (lg,) = legends(fig)
    names = [t.get_text() for t in lg.get_texts()]
    assert names[0].startswith("demonstrations") and names[1].startswith("HMM regression")
    assert [to_rgb(h.get_color()) for h in lg.legend_handles] == [(0, 0, 0), (1, 0, 0)]
    check_layout(fig, r)


# ---------------------------------------------------------------------- workload measure
class _Op:
    class log:
        interventions = [[0.1, 0.5, 1, "anticipated"]]


def test_workload_time_in_control_counts_above_the_given_threshold():
    n = 1000
    t = np.arange(n) * 1e-3
    gamma = np.zeros((n, 3))
    gamma[:, 1] = (np.arange(n) + 0.5) / n  # 0.6 s above 0.4, 0.5 s above 0.5, 0.3 s above 0.7
    z = np.zeros((n, 3))
    log = P.RunLog(t, t, gamma, z, z, z, z, z, z, z, 1.0, operator=_Op())
    for thr in (0.4, 0.5, 0.7):
        m = P.workload_measures(log, (), thr)
        assert m["time_in_control_s"] == pytest.approx(np.sum(gamma[:, 1] > thr) * 1e-3)
        assert m["time_in_control_threshold"] == thr
    assert P.workload_measures(log)["time_in_control_s"] == pytest.approx(0.3)  # default 0.7
