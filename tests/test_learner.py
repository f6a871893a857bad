"""The online learner (batches, versions, NaN guard) and the GMR agent."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from liveteach.models.gmm import GMM
from liveteach.control.agent import GMRAgent
from liveteach.learning.learner import (OnlineLearner, check_learning_params, contiguous_arcs,
                                        in_arcs, phase_arc)
from liveteach.models.partial import partial_update

TWO_PI = 2 * np.pi


@pytest.fixture(scope="module")
def model():
    rng = np.random.default_rng(0)
    s = rng.uniform(0, TWO_PI, 2000)
    y = 0.01 * np.sin(s) + 0.0005 * rng.standard_normal(s.size)
    return GMM(6, periodic={0: TWO_PI}).fit(np.column_stack([s, y]))


def test_phase_arc_cases():
    assert phase_arc([1.0, 1.5, 1.2]) == pytest.approx((1.0, 1.5))
    a, b = phase_arc([6.2, 0.1, 0.2])  # wraps through 0
    assert a == pytest.approx(6.2) and b == pytest.approx(0.2 + TWO_PI)
    assert phase_arc([2.0]) == pytest.approx((2.0, 2.0))
    m = in_arcs(np.array([6.25, 0.05, 3.0]), [(6.2, 0.2 + TWO_PI)])
    assert m.tolist() == [True, True, False]


def test_contiguous_arcs_split_on_time_gaps():
    t = np.r_[np.arange(100) * 1e-3, 5 + np.arange(50) * 1e-3]
    s = np.r_[np.linspace(1.0, 1.1, 100), np.linspace(4.0, 4.2, 50)]
    arcs = contiguous_arcs(s, t)
    assert len(arcs) == 2
    assert arcs[0] == pytest.approx((1.0, 1.1)) and arcs[1] == pytest.approx((4.0, 4.2))


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-20, 20), min_size=1, max_size=60))
def test_phase_arc_covers_all_points(ph):
    a, b = phase_arc(ph)
    assert 0 <= a < TWO_PI and a <= b < a + TWO_PI + 1e-12
    assert np.all(in_arcs(np.array(ph), [(a, b + 1e-12)]))


def test_batches_threshold_nan_and_versions(model):
    calls = []

    def fake_update(m, X, alpha):
        calls.append(X.copy())
        return m

    ticks = iter(np.arange(0, 100, 0.5))
    L = OnlineLearner({1: model}, batch_size=10, alpha=10.0, threshold=0.7,
                      update=fake_update, clock=lambda: next(ticks))
    rng = np.random.default_rng(1)
    kept = []
    for k in range(40):
        t = k * 1e-3
        s = 0.01 * k
        g = [0.0, 0.9 if k % 3 else 0.5, 0.0]  # every third tick below the threshold
        x = [0.0, np.nan if k == 7 else 0.001 * k, 0.0]
        L.offer(t, s, x, g)
        if g[1] > 0.7 and np.isfinite(x[1]):
            kept.append((s, x[1]))
        new = L.poll(t)
        for v in new:
            assert v.t_swapped == t
    kept = np.array(kept)
    assert L.rejected == 1
    assert len(calls) == len(kept) // 10 == 2
    np.testing.assert_allclose(calls[0], kept[:10])
    np.testing.assert_allclose(calls[1], kept[10:20])
    assert L.buffered(1) == len(kept) - 20
    ups = L.updates(1)
    assert [v.version for v in ups] == [1, 2]
    assert ups[0].update_ms == pytest.approx(500.0)  # the fake clock advances 0.5 s per call
    assert ups[0].phase_range == pytest.approx((kept[0, 0], kept[9, 0]))
    assert all(np.isfinite(c).all() for c in calls)


def test_real_update_equals_partial_update(model):
    """The learner's default update is the seed's formula (the paper's method), not
    ``partial_update``'s own default, the local variant; ``update=`` chooses another."""
    L = OnlineLearner({1: model}, batch_size=50, alpha=10.0, threshold=0.7)
    s = np.linspace(1.0, 1.5, 50)
    for k, sk in enumerate(s):
        L.offer(k * 1e-3, sk, [0, 0.02, 0], [0, 0.9, 0])
    assert L.models[1] is model  # not swapped before poll
    (v,) = L.poll(0.05)
    batch = np.column_stack([s, np.full(50, 0.02)])
    ref = partial_update(model, batch, alpha=10.0, input_marginal="seed")
    np.testing.assert_allclose(v.model.means, ref.means)
    np.testing.assert_allclose(v.model.covariances, ref.covariances)
    assert L.models[1] is v.model and L.versions[0].model is model
    local = partial_update(model, batch, alpha=10.0)
    assert np.abs(local.means - ref.means).max() > 1e-3  # (the phase means move under the seed)
    L = OnlineLearner({1: model}, batch_size=50, alpha=10.0, threshold=0.7,
                      update=partial_update)
    for k, sk in enumerate(s):
        L.offer(k * 1e-3, sk, [0, 0.02, 0], [0, 0.9, 0])
    (v,) = L.poll(0.05)
    np.testing.assert_array_equal(v.model.means, local.means)


def test_agent_table_matches_gmr(model):
    a = GMRAgent([model, model], kp=0.0)
    s = np.random.default_rng(2).uniform(0, TWO_PI, 200)
    direct = model.predict(s)[:, 0]
    tab = np.array([a.reference(float(x))[0][0] for x in s])
    np.testing.assert_allclose(tab, direct, atol=1e-7)
    # derivative against a central difference of the GMR itself
    h = 1e-5
    fd = (model.predict(s + h)[:, 0] - model.predict(s - h)[:, 0]) / (2 * h)
    der = np.array([a.reference(float(x))[1][0] for x in s])
    np.testing.assert_allclose(der, fd, atol=2e-5)


def test_agent_velocity_feedback_saturates(model):
    a = GMRAgent([model], kp=10.0, v_fb_max=0.025)
    r, d = a.reference(1.0)
    v, _ = a.velocity(1.0, 0.5, r - 0.001)
    assert v[0] == pytest.approx(d[0] * 0.5 + 0.01)
    v, _ = a.velocity(1.0, 0.5, r - 0.1)
    assert v[0] == pytest.approx(d[0] * 0.5 + 0.025)


def test_bad_learning_parameters(model):
    with pytest.raises(ValueError, match="batch_size=3 is below the number of model components"):
        OnlineLearner({1: model}, batch_size=3)
    with pytest.raises(ValueError, match="threshold"):
        check_learning_params(3000, 10.0, 0.95)
    with pytest.raises(ValueError, match="threshold"):
        check_learning_params(3000, 10.0, 0.1)
    with pytest.raises(ValueError, match="alpha"):
        check_learning_params(3000, -1.0, 0.7)


def test_flush_on_release_learns_the_partial_buffer(model):
    calls = []

    def fake_update(m, X, alpha):
        calls.append(X.copy())
        return m

    L = OnlineLearner({1: model}, batch_size=100, threshold=0.7, update=fake_update,
                      flush_on_release=True, min_flush=20)
    assert OnlineLearner({1: model}, flush_on_release=True).min_flush == 60  # 10 x 6 components
    # an intervention of 130 ticks: one full batch, then 30 points flushed on release
    k = 0
    for g in [0.9] * 130 + [0.5] * 5 + [0.9] * 15 + [0.5] * 5:
        # 2 mrad a tick: the flushed 30 points span 0.06 rad, above the guard's 0.05 minimum
        L.offer(k * 1e-3, 0.002 * k, [0, 0.01 + 1e-5 * k, 0], [0, g, 0])
        L.poll(k * 1e-3)
        k += 1
    assert [len(c) for c in calls] == [100, 30]
    np.testing.assert_allclose(calls[1][:, 0], 0.002 * np.arange(100, 130))
    ups = L.updates(1)
    assert [v.n_points for v in ups] == [100, 30]
    assert ups[1].t_first == pytest.approx(0.100) and ups[1].t_closed == pytest.approx(0.129)
    assert ups[1].phase_range == pytest.approx((0.200, 0.258))
    # a 15-point excursion is below min_flush: kept, it joins the next batch
    assert L.buffered(1) == 15
    # the flushed batch is the same update as a full one, on the partial data
    L2 = OnlineLearner({1: model}, batch_size=3000, flush_on_release=True, min_flush=60)
    s = np.linspace(1.0, 1.3, 80)
    for j, sj in enumerate(s):
        L2.offer(j * 1e-3, sj, [0, 0.02, 0], [0, 0.9, 0])
    L2.offer(0.08, 1.31, [0, 0.02, 0], [0, 0.6, 0])
    (v,) = L2.poll(0.08)
    ref = partial_update(model, np.column_stack([s, np.full(80, 0.02)]), alpha=10.0,
                         input_marginal="seed")
    np.testing.assert_allclose(v.model.means, ref.means)


def test_flush_is_off_by_default_and_min_flush_is_checked(model):
    L = OnlineLearner({1: model}, batch_size=100, threshold=0.7)
    for k in range(50):
        L.offer(k * 1e-3, 0.01 * k, [0, 0.0, 0], [0, 0.9, 0])
    L.offer(0.05, 0.5, [0, 0.0, 0], [0, 0.1, 0])
    assert L.poll(0.05) == [] and L.buffered(1) == 50  # the seed's fixed batches
    assert L.flush(1) and L.buffered(1) == 0 and len(L.poll(0.06)) == 1
    assert not L.flush(1)
    for bad in (5, 101, 2.5, True):
        with pytest.raises(ValueError, match="min_flush"):
            OnlineLearner({1: model}, batch_size=100, flush_on_release=True, min_flush=bad)


@pytest.mark.parametrize("threaded", [False, True])
def test_in_progress_is_the_correction_not_yet_in_the_model(model, threaded):
    """What an undo would drop: the buffer while the person fills it and every batch handed
    over and not swapped in; a remainder left after letting go (under min_flush) is not a
    correction in progress, and neither is anything once swapped in."""
    from liveteach.learning.learner_thread import ThreadedLearner
    kw = dict(flush_on_release=True, min_flush=50)
    ln = (ThreadedLearner({1: model}, 200, 10.0, 0.7, dt=1e-3, threaded=False, **kw)
          if threaded else OnlineLearner({1: model}, 200, 10.0, 0.7, **kw))
    hold, free = np.array([0.0, 0.85, 0.0]), np.zeros(3)
    t, k = 0.0, 0
    for _ in range(30):  # filling: 30 points
        ln.offer(t, 0.5 + 1e-3 * k, np.array([0.0, 0.02, 0.0]), hold)
        t, k = t + 1e-3, k + 1
    assert ln.in_progress(1) == 30
    ln.offer(t, 0.5 + 1e-3 * k, np.zeros(3), free)  # let go: 30 < min_flush stays buffered
    assert ln.buffered(1) == 30 and ln.in_progress(1) == 0
    for _ in range(200):  # a batch of 200 (the 30 first) handed over, 30 filling again
        t, k = t + 1e-3, k + 1
        ln.offer(t, 0.5 + 1e-3 * k, np.array([0.0, 0.02, 0.0]), hold)
    assert ln.in_progress(1) == 200 + 30
    ln.poll(t + 1e-3)
    assert ln.in_progress(1) == 30 and len(ln.updates(1)) == 1
