"""The study's Fig. 5 from answers (``liveteach.plots.study``): what is drawn is the numbers."""
import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.container import BarContainer
from matplotlib.legend import Legend

import liveteach.plots.study as splots
from liveteach.models import tlx
from conftest import capture_figures

C = ("shared_teleoperation", "incremental_no_coupling", "incremental_coupling")


@pytest.fixture
def captured(monkeypatch):
    return capture_figures(monkeypatch, splots)


def _scores(weighted=True):
    """Three participants' answers: different per condition and subscale, not symmetric."""
    rng = np.random.default_rng(3)
    out = {}
    for j, c in enumerate(C):
        m = {k: [float(5 * rng.integers(0, 21)) for _ in range(3)] for k in tlx.SUBSCALES}
        m["raw_tlx"] = [float(np.mean([m[k][i] for k in tlx.SUBSCALES])) for i in range(3)]
        m["weighted_tlx"] = [m["mental"][0], m["effort"][1]] if weighted else []
        out[c] = m
    return out


def _physical():
    out = {}
    for j, c in enumerate(C):
        m = {}
        for key, base in (("operator_work_J", 0.4), ("time_in_control_s", 6.0),
                          ("peak_force_N", 2.0), ("interventions", 3)):
            v = np.array([base * (3 - j), base * (3 - j) * 1.3, base * (3 - j) * 0.8])
            m[key] = {"mean": float(v.mean()), "min": float(v.min()), "max": float(v.max()),
                      "values": [float(x) for x in v]}
        out[c] = m
    return out


def _bars(fig, prefix):
    """gid -> (height, error bar low, high) of every bar whose gid starts with ``prefix``."""
    out = {}
    for ax in fig.axes:
        for cont in ax.containers:
            if not isinstance(cont, BarContainer):
                continue
            segs = cont.errorbar.lines[2][0].get_segments() if cont.errorbar else None
            for i, p in enumerate(cont.patches):
                if (p.get_gid() or "").startswith(prefix):
                    lo, hi = (segs[i][0][1], segs[i][1][1]) if segs is not None else (None, None)
                    out[p.get_gid()] = (p.get_height(), min(lo, hi), max(lo, hi))
    return out


def _points(fig):
    return {c.get_gid(): c.get_offsets()[:, 1] for ax in fig.axes for c in ax.collections
            if (c.get_gid() or "").startswith("tlx-points:")}


def test_bars_are_the_means_error_bars_the_min_and_max(tmp_path, captured):
    s = _scores()
    splots.fig5(tmp_path / "f.png", s, n_participants=3)
    fig = captured[-1]
    bars, pts = _bars(fig, "tlx:"), _points(fig)
    assert len(bars) == 3 * (6 + 2)
    for c in C:
        for key in (*tlx.SUBSCALES, "raw_tlx", "weighted_tlx"):
            v = np.array(s[c][key])
            h, lo, hi = bars[f"tlx:{c}:{key}"]
            assert h == pytest.approx(v.mean())
            assert (lo, hi) == pytest.approx((v.min(), v.max()))
            np.testing.assert_allclose(pts[f"tlx-points:{c}:{key}"], v)
    ax = fig.axes[0]
    labels = [t.get_text() for t in ax.get_xticklabels()]
    assert labels[:6] == [tlx.subscale_name(k).replace(" ", "\n") for k in tlx.SUBSCALES]
    assert labels[6:] == ["overall\n(raw TLX)", "overall\n(weighted)"]
    assert ax.get_title() == "NASA-TLX per subscale, 3 participants"
    assert [t.get_text() for t in ax.get_legend().get_texts()] == [
        splots.CONDITION_LABELS[c] for c in C]
    assert (tmp_path / "f.png").read_bytes()[:4] == b"\x89PNG"


def test_without_comparisons_no_weighted_group(tmp_path, captured):
    splots.fig5(tmp_path / "f.png", _scores(weighted=False), n_participants=1)
    fig = captured[-1]
    assert not any(k.endswith(":weighted_tlx") for k in _bars(fig, "tlx:"))
    assert len(fig.axes[0].get_xticklabels()) == 7
    assert fig.axes[0].get_title().endswith("1 participant")


def test_physical_measures_beside_the_answers(tmp_path, captured):
    ph = _physical()
    for c in C:  # as run_workload gives it: the learning threshold beside the measures
        ph[c]["time_in_control_threshold"] = {"mean": 0.7, "min": 0.7, "max": 0.7,
                                              "values": [0.7] * 3}
    splots.fig5(tmp_path / "f.png", _scores(), n_participants=3, physical=ph)
    fig = captured[-1]
    assert len(fig.axes) == 1 + 4
    assert [ax.get_title() for ax in fig.axes[1:]] == [
        "positive work on the handle (J)", "time in control,\ndominance > 0.7 (s)",
        "peak hand force (N)", "interventions"]
    bars = _bars(fig, "physical:")
    for c in C:
        for key, _ in splots.PHYSICAL:
            h, lo, hi = bars[f"physical:{c}:{key}"]
            assert h == pytest.approx(ph[c][key]["mean"])
            assert (lo, hi) == pytest.approx((ph[c][key]["min"], ph[c][key]["max"]))
    cap = [t.get_text() for t in fig.texts if t.get_text().startswith("Fig. 5.")]
    assert len(cap) == 1
    text = cap[0].replace("\n", " ")
    assert "3 simulated operators" in text and "not of the participants" in text
    # layout: the legend off every axes, the caption inside the figure and clear of the axes
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    r = canvas.get_renderer()
    areas = [ax.get_window_extent(r) for ax in fig.axes]

    def overlap(a, b):
        return min(a.x1, b.x1) - max(a.x0, b.x0) > 0.5 and min(a.y1, b.y1) - max(a.y0, b.y0) > 0.5

    for lg in fig.findobj(Legend):
        box = lg.get_window_extent(r)
        assert not any(overlap(box, a) for a in areas)
        assert box.x1 <= fig.bbox.x1 + 1
    (c,) = [t for t in fig.texts if t.get_text().startswith("Fig. 5.")]
    box = c.get_window_extent(r)
    assert box.y0 >= fig.bbox.y0 and box.x1 <= fig.bbox.x1
    assert not any(overlap(box, ax.get_tightbbox(r)) for ax in fig.axes)


def test_the_figure_from_records(tmp_path, captured):
    """The answers stored by the study, through write_figure, are the bars."""
    import json

    from liveteach.scenarios import study
    for n, base in ((1, 10), (2, 40)):
        for j, c in enumerate(C):
            study.record_answer(tmp_path, f"P{n}", c,
                                {"ratings": {k: base + 5 * j for k in tlx.SUBSCALES}})
    (tmp_path / "summary.json").write_text(json.dumps({"workload": _physical()}))
    path = study.write_figure(tmp_path)
    assert path == tmp_path / "study" / "fig5.png"
    fig = captured[-1]
    bars = _bars(fig, "tlx:")
    assert bars["tlx:incremental_coupling:effort"] == pytest.approx((35.0, 20.0, 50.0))
    assert bars["tlx:shared_teleoperation:raw_tlx"] == pytest.approx((25.0, 10.0, 40.0))
    assert len(fig.axes) == 5  # the summary's workload beside them
