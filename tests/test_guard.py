"""The learner's guard: bad batches are rejected with a reason, the model in use stays valid."""
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import liveteach as lt
from liveteach.learning.guard import MIN_PHASE_RANGE, guarded_update, model_problem, phase_extent
from liveteach.models.partial import partial_update

TWO_PI = 2 * np.pi


@pytest.fixture(scope="module")
def model():
    s = np.linspace(0, TWO_PI, 800, endpoint=False)
    X = np.c_[s, 0.05 * np.sin(s) + 0.01 * np.sin(3 * s)]
    return lt.GMM(8, periodic={0: TWO_PI}).fit(X)


def _sound(m):
    """Independent check: finite, priors a distribution, covariances symmetric PD."""
    assert np.all(np.isfinite(m.priors)) and np.all(m.priors > 0)
    assert abs(m.priors.sum() - 1) < 1e-9
    assert np.all(np.isfinite(m.means)) and np.all(np.isfinite(m.covariances))
    np.testing.assert_allclose(m.covariances, np.swapaxes(m.covariances, 1, 2), atol=1e-15)
    assert np.all(np.linalg.eigvalsh(m.covariances)[:, 0] > 0)
    np.linalg.cholesky(m.covariances)
    assert np.all(np.isfinite(m.predict(np.linspace(0, TWO_PI, 200))))


def _batch(lo, hi, n=300, offset=0.01, seed=0):
    rng = np.random.default_rng(seed)
    s = np.linspace(lo, hi, n) % TWO_PI
    return np.c_[s, 0.05 * np.sin(s) + 0.01 * np.sin(3 * s) + offset + 1e-4 * rng.normal(size=n)]


def test_good_batch_is_exactly_partial_update(model):
    X = _batch(1.0, 2.0)
    new, reason = guarded_update(model, X, alpha=10.0)
    assert reason is None
    ref = partial_update(model, X, alpha=10.0)
    np.testing.assert_array_equal(new.means, ref.means)
    np.testing.assert_array_equal(new.covariances, ref.covariances)
    _sound(new)


def test_batch_across_phase_zero_counts_its_true_arc(model):
    X = _batch(TWO_PI - 0.05, TWO_PI + 0.03)  # 0.08 rad across 0; max - min would be ~6.2 rad
    assert phase_extent(X[:, 0], TWO_PI) == pytest.approx(0.08, abs=1e-9)
    assert guarded_update(model, X, alpha=10.0).reason is None
    X = _batch(TWO_PI - 0.02, TWO_PI + 0.02)  # 0.04 rad: below the 0.05 rad minimum
    new, reason = guarded_update(model, X, alpha=10.0)
    assert new is None and "phase range of 0.04 rad" in reason and "0.05" in reason
    # not periodic: plain max - min
    assert phase_extent(np.array([6.2, 0.1]), None) == pytest.approx(6.1)


@settings(max_examples=100)
@given(hnp.arrays(float, st.integers(1, 40), elements=st.floats(-20, 20)))
def test_phase_extent_is_the_smallest_arc(p):
    ext = phase_extent(p, TWO_PI)
    w = np.mod(p, TWO_PI)
    brute = min(np.max(np.mod(w - a, TWO_PI)) for a in w)  # arcs starting at each sample
    assert ext == pytest.approx(brute, abs=1e-9)
    assert 0 <= ext < TWO_PI


@pytest.mark.parametrize("batch, words", [
    (np.empty((0, 2)), "batch is empty"),
    (np.ones(5), "must be 2-D"),
    (np.ones((5, 2, 1)), "must be 2-D"),
    (np.ones((5, 3)), "3 columns, the model has 2"),
    ([["a", "b"]], "not a numeric array"),
    ([[1.0, 2.0], [3.0]], "not a numeric array"),
    (np.c_[np.linspace(0, 1, 5), [0, 1, np.nan, 2, np.inf]], "2 non-finite samples (first at "
                                                             "row 2, column 1: nan)"),
    (np.tile([1.0, 0.02], (3000, 1)), "phase range of 0 rad"),
])
def test_rejections_have_reasons(model, batch, words):
    before = model.means.copy()
    new, reason = guarded_update(model, batch, alpha=10.0)
    assert new is None and words in reason
    np.testing.assert_array_equal(model.means, before)


def test_stale_mask(model):
    X = _batch(1.0, 2.0)
    stale = np.zeros(len(X), bool)
    assert guarded_update(model, X, stale=stale, alpha=10.0).reason is None
    stale[[17, 40]] = True
    new, reason = guarded_update(model, X, stale=stale, alpha=10.0)
    assert new is None and reason == "batch holds 2 stale samples (first at row 17)"
    assert "shape (3,)" in guarded_update(model, X, stale=[True] * 3).reason


def test_update_that_raises_or_returns_garbage(model):
    X = _batch(1.0, 2.0)

    def boom(m, X, **kw):
        raise RuntimeError("worker died")

    assert guarded_update(model, X, boom).reason == "update failed (RuntimeError: worker died)"
    K = model.n_components
    bad_cov = model.covariances.copy()
    bad_cov[3] = np.array([[1.0, 2.0], [2.0, 1.0]])  # eigenvalues 3 and -1; symmetric
    fake = SimpleNamespace(priors=model.priors, means=model.means, covariances=bad_cov,
                           periodic=model.periodic, predict=model.predict)
    r = guarded_update(model, X, lambda m, X, **kw: fake).reason
    assert r == "update result rejected: covariance of component 3 is not positive definite " \
                "(Cholesky fails)"
    ill = model.covariances.copy()
    ill[5] = np.diag([1.0, 1e-14])
    fake.covariances = ill
    r = guarded_update(model, X, lambda m, X, **kw: fake).reason
    assert "component 5 is ill-conditioned (condition number 1e+14" in r
    fake.covariances = model.covariances
    fake.means = model.means.copy()
    fake.means[2, 1] = np.inf
    assert "means of component 2 are not finite" in guarded_update(
        model, X, lambda m, X, **kw: fake).reason
    fake.means = model.means
    fake.priors = np.full(K, 1.0 / (K + 1))
    assert "priors" in guarded_update(model, X, lambda m, X, **kw: fake).reason
    assert model_problem(model) is None
    assert "not a model" in model_problem(object())


def test_huge_values_never_reach_the_model(model):
    X = _batch(1.0, 2.0)
    X[:, 1] = 1e300
    new, reason = guarded_update(model, X, alpha=10.0)
    assert new is None and reason  # the update's covariances overflow: rejected
    X[:, 1] = 1e200
    new, reason = guarded_update(model, X, alpha=0.0)
    assert new is None and reason


# ---------------------------------------------------------------- fuzzing
special = st.sampled_from([np.nan, np.inf, -np.inf, 1e300, -1e300, 1e-300, 0.0, 1e154])
elements = st.one_of(st.floats(allow_nan=True, allow_infinity=True), special,
                     st.floats(-10, 10))


@st.composite
def batches(draw):
    kind = draw(st.sampled_from(["random", "shape", "repeated", "plausible", "empty"]))
    if kind == "random":
        n = draw(st.integers(1, 60))
        return draw(hnp.arrays(float, (n, 2), elements=elements))
    if kind == "shape":
        shape = draw(hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=6))
        return draw(hnp.arrays(float, shape, elements=elements))
    if kind == "repeated":
        x = draw(hnp.arrays(float, 2, elements=elements))
        return np.tile(x, (draw(st.integers(1, 500)), 1))
    if kind == "empty":
        return np.empty((0, draw(st.integers(0, 3))))
    # plausible batches with a few corrupted entries
    n = draw(st.integers(2, 400))
    lo = draw(st.floats(0, TWO_PI))
    width = draw(st.floats(0, 3))
    X = _batch(lo, lo + width, n, offset=draw(st.floats(-0.1, 0.1)),
               seed=draw(st.integers(0, 100)))
    for _ in range(draw(st.integers(0, 3))):
        X[draw(st.integers(0, n - 1)), draw(st.integers(0, 1))] = draw(elements)
    return X


@settings(max_examples=300, suppress_health_check=[HealthCheck.too_slow], deadline=None)
@given(batches(), st.sampled_from([0.0, 1.0, 10.0, 1e6]),
       st.one_of(st.none(), st.booleans()))
def test_fuzz_model_always_valid_and_every_rejection_has_a_reason(model, X, alpha, stale_flag):
    stale = None
    if stale_flag is not None and np.ndim(X) == 2:
        stale = np.zeros(len(X), bool)
        if stale_flag and len(X):
            stale[len(X) // 2] = True
    before = model.means.copy()
    new, reason = guarded_update(model, X, alpha=alpha, stale=stale)  # must not raise
    assert (new is None) != (reason is None)
    if new is None:
        assert isinstance(reason, str) and len(reason) > 10
    else:
        _sound(new)
        assert stale is None or not stale.any()
    in_use = new if new is not None else model
    _sound(in_use)
    np.testing.assert_array_equal(model.means, before)  # the old model is untouched


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2 ** 31 - 1))
def test_fuzz_a_chain_of_updates_stays_valid(model, seed):
    """A learner applying many random (good and bad) batches in turn keeps a valid model."""
    rng = np.random.default_rng(seed)
    m = model
    accepted = expected = 0
    for _ in range(8):
        lo = rng.uniform(0, TWO_PI)
        width = rng.uniform(0, 2)
        X = _batch(lo, lo + width, int(rng.integers(2, 300)),
                   offset=rng.normal(0, 0.05), seed=int(rng.integers(1000)))
        r = rng.random()
        # What the guard must say, decided from how the batch was made, in the guard's order
        # (module docstring): non-finite -> rejected; one phase or an arc under 0.05 rad ->
        # rejected; 1e300 -> the update fails (overflow) or gives a model that is not sound;
        # any other batch -> learned.
        short = width < MIN_PHASE_RANGE - 1e-9
        boundary = abs(width - MIN_PHASE_RANGE) <= 1e-9  # either answer is right
        huge = False
        if r < 0.2:
            bad = rng.choice([np.nan, np.inf, 1e300])
            X[rng.integers(len(X)), 1] = bad
            huge = bool(np.isfinite(bad))
        elif r < 0.3:
            X[:, 0] = X[0, 0]
            short, boundary = True, False  # 0 rad, or 1e-15 from the wrap
        if r < 0.2 and not huge:
            words = "non-finite"
        elif boundary:
            words = None
        elif short:
            words = "phase range of"
        elif huge:
            words = "update"
        else:
            words = ""
        new, reason = guarded_update(m, X, alpha=float(rng.choice([0.0, 10.0])))
        if words == "":
            assert reason is None
            expected += 1
        elif words is not None:
            assert new is None and words in reason, (words, reason)
        if new is not None:
            m = new
            accepted += 1
        _sound(m)
    assert accepted == expected


def test_min_phase_range_default_is_documented():
    assert MIN_PHASE_RANGE == 0.05

