"""The pruned E-step of the partial update (components the batch cannot reach left out, far shifted
runs left unshifted, the bound checked after the E-step) against the same update without pruning,
and the D = 2 closed-form factorisation of updated models against LAPACK."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st, HealthCheck

import liveteach as lt
from liveteach.models import partial_estep
from liveteach.numerics.gaussian import NotPositiveDefiniteError
from liveteach.numerics.quadratic import Design

from conftest import TWO_PI, rhythmic_demo
from test_partial_fast import assert_close_in_own_units, exact_update


@pytest.fixture(scope="module")
def model():
    return lt.GMM(15, periodic={0: TWO_PI}).fit(rhythmic_demo(3000, noise=5e-4, seed=4))


def _batch(model, lo, hi, n=1500, offset=0.01, seed=0):
    s = np.sort(np.random.default_rng(seed).uniform(lo, hi, n)) % TWO_PI
    return np.c_[s, model.predict(s) + offset]


def _unpruned(model, X, alpha, monkeypatch):
    """The update with pruning off: PRUNE_EPS so small that no bound is below the threshold."""
    with monkeypatch.context() as mp:
        mp.setattr(partial_estep, "PRUNE_EPS", 1e-300)
        mp.setattr(partial_estep, "_PRUNE_MARGIN", 1e6)
        return lt.partial_update(model, X, alpha=alpha, input_marginal="seed")


def _kept(model, X, alpha=10.0):
    """The components the fast path keeps (None: all, or the reference is used)."""
    design = Design(X, model.periodic, centre_arc=True)
    res = partial_estep.pruned_moments(model, design, 0, alpha)
    return None if res is None else res.keep


BATCHES = {"a fifth": (0.5, 0.5 + TWO_PI / 5), "across phase 0": (-0.6, 0.6),
           "a sliver": (2.0, 2.02), "far side": (3.0, 3.6)}


@pytest.mark.parametrize("name", list(BATCHES))
def test_pruning_leaves_out_components_and_changes_nothing(model, name, monkeypatch):
    lo, hi = BATCHES[name]
    X = _batch(model, lo, hi)
    keep = _kept(model, X)
    assert keep is not None and 1 <= len(keep) < model.n_components  # something was pruned
    pruned = lt.partial_update(model, X, alpha=10.0, input_marginal="seed")
    full = _unpruned(model, X, 10.0, monkeypatch)
    # the documented bound: a left-out component moves by < PRUNE_EPS sd; rounding dominates
    assert_close_in_own_units(pruned, full.means, full.covariances, 1e-12)
    left_out = np.setdiff1d(np.arange(model.n_components), keep)
    np.testing.assert_array_equal(pruned.means[left_out], model.means[left_out])
    np.testing.assert_allclose(pruned.covariances[left_out],
                               model.covariances[left_out] + model.reg_covar * np.eye(2),
                               rtol=1e-15, atol=0)


def test_whole_cycle_keeps_every_component(model):
    assert _kept(model, _batch(model, 0.0, TWO_PI)) is None


def test_alpha_zero_prunes_nothing(model):
    assert _kept(model, _batch(model, 0.5, 1.5), alpha=0.0) is None


def test_a_wrong_estimate_is_caught_by_the_check(model, monkeypatch):
    """A selection margin so negative that needed components are left out: the check against
    the exact smallest log Z catches it and the update takes the unpruned path."""
    X = _batch(model, 0.5, 0.5 + TWO_PI / 5)
    calls = []
    full_path = partial_estep.reference_moments

    def spy(*args):
        calls.append(1)
        return full_path(*args)

    monkeypatch.setattr(partial_estep, "reference_moments", spy)
    monkeypatch.setattr(partial_estep, "_PRUNE_MARGIN", -200.0)
    new = lt.partial_update(model, X, alpha=10.0, input_marginal="seed")
    assert calls, "the check did not send the update to the unpruned path"
    means_ref, cov_ref = exact_update(model, X, 10.0)
    assert_close_in_own_units(new, means_ref, cov_ref, 1e-11)


def _dips(n=3000, seed=0):
    """A cycle with four dips and flat parts between: wide components (phase sd 0.25 rad)."""
    rng = np.random.default_rng(seed)
    s = np.linspace(0, TWO_PI, n, endpoint=False)
    y = 0.03 * np.ones(n)
    for c in (0.125, 0.375, 0.625, 0.875):
        y -= 0.04 * np.exp(-0.5 * ((s / TWO_PI - c) / 0.035) ** 4)
    return np.c_[s, y + 5e-4 * rng.standard_normal(n)]


@pytest.fixture(scope="module")
def wide_model():
    return lt.GMM(15, periodic={0: TWO_PI}).fit(_dips())


@pytest.mark.parametrize("lo, hi, n_runs", [(-0.6, 0.6, 1), (0.5, 1.76, 0), (2.5, 4.0, 0),
                                            (0.0, TWO_PI, None)])
def test_shifted_runs_of_kept_components(wide_model, lo, hi, n_runs, monkeypatch):
    """Across phase 0 the component at phase pi (sd 0.25 rad) is kept and sees half the batch
    shifted by a period: its run is corrected. Elsewhere the runs are far enough to be left
    unshifted. Every case is the exact computation."""
    runs = []
    find = partial_estep._shifted_runs

    def spy(*args):
        runs.append(find(*args))
        return runs[-1]

    monkeypatch.setattr(partial_estep, "_shifted_runs", spy)
    X = _batch(wide_model, lo, hi)
    new = lt.partial_update(wide_model, X, alpha=10.0, input_marginal="seed")
    if n_runs is not None:
        assert sum(len(r) for r in runs) == n_runs
    else:
        assert sum(len(r) for r in runs) >= 4  # a whole cycle: many components see a run
    means_ref, cov_ref = exact_update(wide_model, X, 10.0)
    assert_close_in_own_units(new, means_ref, cov_ref, 1e-11)


def test_updated_covariances_are_exactly_symmetric(model):
    for lo, hi in list(BATCHES.values()) + [(0.0, TWO_PI)]:
        for covariance in ("seed", "shifted"):
            new = lt.partial_update(model, _batch(model, lo, hi), alpha=3.0,
                                    covariance=covariance, input_marginal="seed")
            np.testing.assert_array_equal(new.covariances, np.swapaxes(new.covariances, 1, 2))


def test_closed_form_factorisation_matches_lapack(model):
    """The trusted D = 2 path (closed-form inverse and determinant) against a model built by
    the general path (Cholesky) from the same parameters."""
    new = lt.partial_update(model, _batch(model, 1.0, 2.0), alpha=10.0, input_marginal="seed")
    ref = lt.GMM.from_params(new.priors, new.means, new.covariances, periodic=new.periodic,
                             reg_covar=new.reg_covar)
    np.testing.assert_allclose(new.factors().precisions, ref.factors().precisions, rtol=1e-12)
    np.testing.assert_allclose(new.factors().log_norm, ref.factors().log_norm, rtol=1e-13,
                               atol=1e-13)
    s = np.linspace(0, TWO_PI, 50)
    np.testing.assert_allclose(new.predict(s), ref.predict(s), rtol=1e-12, atol=1e-15)
    X = _batch(model, 0.0, TWO_PI, n=200)
    assert new.score(X) == pytest.approx(ref.score(X), rel=1e-12)


def test_closed_form_refuses_what_is_not_positive_definite(model):
    cov = model.covariances.copy()
    cov[4] = [[1e-4, 2e-4], [2e-4, 1e-4]]  # det < 0
    with pytest.raises(NotPositiveDefiniteError, match="component 4"):
        model.updated(model.means.copy(), cov)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(start=st.floats(0.0, TWO_PI), width=st.floats(0.01, 2.5),
       offset=st.sampled_from([0.0, 0.01, -0.03, 0.5, 30.0]), alpha=st.floats(0.05, 500.0),
       n=st.integers(5, 400))
def test_pruned_update_equals_exact_on_random_batches(model, start, width, offset, alpha, n):
    X = _batch(model, start, start + width, n=n, offset=offset, seed=n)
    new = lt.partial_update(model, X, alpha=alpha, input_marginal="seed")
    means_ref, cov_ref = exact_update(model, X, alpha)
    assert_close_in_own_units(new, means_ref, cov_ref, 1e-10)
    assert np.all(np.linalg.eigvalsh(new.covariances) > 0)


@pytest.mark.parametrize("alpha", [5e-324, 1e-310, 1e-150, 1e-99, 1e-50])
def test_tiny_alpha_takes_the_unpruned_path_or_prunes_safely(model, alpha):
    """alpha down to the smallest float: no log of zero, a finite positive-definite model; below
    1e-100 the update is the unpruned one (which shifts each column of exps)."""
    X = _batch(model, 0.5, 0.5 + TWO_PI / 5)
    new = lt.partial_update(model, X, alpha=alpha, input_marginal="seed")
    assert np.all(np.isfinite(new.means)) and np.all(np.linalg.eigvalsh(new.covariances) > 0)
    if alpha < 1e-100:
        assert _kept(model, X, alpha) is None


def test_alpha_zero_with_a_subnormal_weight_stays_finite():
    """(Found in review.) alpha = 0, one sample, a component so far that its weight is
    subnormal: the blend divides by its own weight, never into infinity; the component moves
    to the batch, as a plain M-step does."""
    model = lt.GMM.from_params([0.5, 0.5], [[1.0, 0.0], [4.0, 0.0]],
                               [np.diag([1e-12, 1e-12]), np.diag([0.03 ** 2, 0.01 ** 2])],
                               periodic={0: TWO_PI})
    new = lt.partial_update(model, np.array([[1.0, 0.0]]), alpha=0.0, input_marginal="seed")
    np.testing.assert_allclose(new.means, [[1.0, 0.0], [1.0, 0.0]], atol=1e-12)


def test_covariance_singular_to_lu_but_not_to_cholesky_is_accepted():
    """(Found in review.) With reg_covar = 0 a three-point batch can give a covariance whose
    closed-form determinant rounds to <= 0 while its Cholesky factor exists: the update takes
    the precision from the factor instead of failing in the LU inverse."""
    model = lt.GMM.from_params([0.5, 0.5], [[1.0, 0.0], [2.0, 0.01]],
                               [np.diag([0.3 ** 2, 0.01 ** 2])] * 2, periodic={0: TWO_PI})
    X = np.array([[1.6038696577407527, 0.01727629575330638],
                  [1.515160366902642, 0.016873847192047733],
                  [1.8327178493802307, 0.01831451423754641]])
    new = lt.partial_update(model, X, alpha=0.0, reg_covar=0.0, input_marginal="seed")
    f = new.factors()
    assert np.all(np.isfinite(f.precisions)) and np.all(np.isfinite(f.log_norm))


@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(start=st.floats(0.0, TWO_PI), width=st.floats(0.01, TWO_PI),
       offset=st.sampled_from([0.0, 0.01, -0.03, 0.5, 30.0]),
       alpha=st.sampled_from([1e-3, 0.5, 10.0, 1e4]), n=st.integers(1, 600),
       wide=st.booleans())
def test_fast_path_moments_equal_the_reference(model, wide_model, start, width, offset, alpha,
                                               n, wide):
    """The one fast path of the E-step (pruned_moments) against the reference
    (reference_moments, from eq. (3)'s responsibilities) on the same batch: the kept components'
    sums to rounding, and every component left out below the pruning's bound."""
    from hypothesis import assume
    m = wide_model if wide else model
    X = _batch(m, start, start + width, n=n, offset=offset, seed=n)
    design = Design(X, m.periodic, centre_arc=True)
    fast = partial_estep.pruned_moments(m, design, 0, alpha)
    assume(fast is not None)  # (the check failed: the update uses the reference itself)
    ref = partial_estep.reference_moments(m, design, (0,))
    keep = np.arange(m.n_components) if fast.keep is None else fast.keep
    ext = np.abs(design.Z).max()
    np.testing.assert_array_equal(fast.m, ref.m[keep])
    np.testing.assert_allclose(fast.S0, ref.S0[keep], rtol=1e-11, atol=1e-13 * n)
    np.testing.assert_allclose(fast.T1, ref.T1[keep], rtol=1e-11, atol=1e-13 * n * ext)
    np.testing.assert_allclose(fast.T2, ref.T2[keep], rtol=1e-11, atol=1e-13 * n * ext ** 2)
    left = np.setdiff1d(np.arange(m.n_components), keep)
    assert np.all(ref.S0[left] / (ref.S0[left] + alpha) < partial_estep.PRUNE_EPS)
