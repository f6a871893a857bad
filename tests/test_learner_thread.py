"""The threaded learner: same buffering as OnlineLearner, updates on a worker, swap at poll."""
import time

import numpy as np

import liveteach as lt
from liveteach.learning.learner import OnlineLearner
from liveteach.learning.learner_thread import ThreadedLearner

from conftest import TWO_PI, rhythmic_demo


def _drive(learner, n=7000, gamma_on=(1000, 4500)):
    """Offer n ticks, dominance above the threshold between the given ticks; poll every tick."""
    swaps = []
    for k in range(n):
        t = k * 1e-3
        for v in learner.poll(t):
            swaps.append((k, v))
        s = (TWO_PI * t / 10.0) % TWO_PI
        g = 0.86 if gamma_on[0] <= k < gamma_on[1] else 0.14
        learner.offer(t, s, [0.0, 0.03 + 0.0 * s, 0.0], [0.0, g, 0.0])
        if isinstance(learner, ThreadedLearner):
            time.sleep(0)  # let the worker run, as the wall-clock loop's sleeps do
    return swaps


def test_threaded_learner_learns_the_same_model_as_the_synchronous_one():
    model = lt.GMM(8, periodic={0: TWO_PI}).fit(rhythmic_demo(2000))
    ref = OnlineLearner({1: model}, 3000, 10.0, 0.7)
    _drive(ref)
    tl = ThreadedLearner({1: model}, 3000, 10.0, 0.7,
                         prepare=lambda axis, m: m.predict(np.linspace(0, TWO_PI, 16)))
    swaps = _drive(tl)
    tl.drain()
    swaps += [(None, v) for v in tl.poll(7.0)]
    tl.close()
    assert len(ref.updates(1)) == 1 and len(tl.updates(1)) == 1
    np.testing.assert_array_equal(tl.models[1].means, ref.models[1].means)
    v = tl.updates(1)[0]
    assert v.n_points == 3000 and v.t_swapped >= v.t_closed
    np.testing.assert_allclose(tl.prepared[1], tl.models[1].predict(np.linspace(0, TWO_PI, 16)))
    assert not tl.errors


def test_failed_update_keeps_last_good_model():
    model = lt.GMM(4, periodic={0: TWO_PI}).fit(rhythmic_demo(500))

    def broken(m, batch, alpha):
        raise np.linalg.LinAlgError("boom")

    tl = ThreadedLearner({1: model}, 100, 10.0, 0.7, update=broken)
    _drive(tl, n=400, gamma_on=(0, 300))
    tl.drain()
    tl.poll(1.0)
    tl.close()
    assert tl.models[1] is model and tl.errors and "boom" in tl.errors[0].error


def test_guard_rejects_a_batch_with_no_phase_extent_and_keeps_the_model():
    model = lt.GMM(4, periodic={0: TWO_PI}).fit(rhythmic_demo(500))
    for cls in (OnlineLearner, ThreadedLearner):
        learner = cls({1: model}, 100, 10.0, 0.7)
        frozen = np.c_[np.full(100, 1.0), np.full(100, 0.05)]  # a frozen phase clock
        learner._times = np.arange(100) * 1e-3
        learner.submit(1, frozen, 0.0, 0.099)
        if cls is ThreadedLearner:
            learner.drain()
            learner.poll(1.0)
            learner.close()
            reasons = [e.error for e in learner.errors]
        else:
            learner.poll(1.0)
            reasons = [r.reason for r in learner.rejections]
        assert learner.models[1] is model and not learner.updates()
        assert len(reasons) == 1 and "phase" in reasons[0]
        # one interface for both learners: the refusals with their reasons and the batch
        (r,) = learner.refusals
        assert r.axis == 1 and r.n_points == 100 and r.t_closed == 0.099 and "phase" in r.reason
        assert r.reason.endswith(reasons[0].removeprefix("BatchRejected: "))
        learner.finish()  # idempotent at the end of a run
        assert learner.prepared == {} or cls is ThreadedLearner
        assert (learner.workers == {}) == (cls is OnlineLearner)


def test_both_learners_update_with_the_seeds_formula_by_default():
    """The experiments reproduce the paper: the learners' default update is the seed's M-step,
    not ``partial_update``'s own default (the local variant)."""
    from liveteach.learning.learner import seed_update
    from liveteach.models.partial import partial_update
    model = lt.GMM(4, periodic={0: TWO_PI}).fit(rhythmic_demo(400))
    assert seed_update.func is partial_update
    assert seed_update.keywords == {"input_marginal": "seed"}
    assert OnlineLearner({1: model}, 100, 10.0, 0.7)._update is seed_update
    tl = ThreadedLearner({1: model}, 100, 10.0, 0.7, threaded=False)
    assert tl._update is seed_update
