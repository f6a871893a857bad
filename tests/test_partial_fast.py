"""The fast path of the partial update (batch-centred frame, cached coefficients, shifted runs as
linear corrections, normalisation on the feature rows, blend from each component's weighted batch
mean and covariance) against an independent log-domain computation with explicit wrapped
differences, and against the general path it replaced."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st, HealthCheck

import liveteach as lt
from liveteach.numerics.gaussian import NotPositiveDefiniteError
from liveteach.models.partial_estep import responsibilities
from liveteach.numerics.quadratic import Design

from conftest import TWO_PI, rhythmic_demo


def _log_gauss(diff, cov):
    L = np.linalg.cholesky(cov)
    y = np.linalg.solve(L[:, None], diff[..., None])[..., 0]
    return (-0.5 * (y ** 2).sum(-1) - np.log(np.diagonal(L, axis1=1, axis2=2)).sum(1)[:, None]
            - 0.5 * diff.shape[-1] * np.log(2 * np.pi))


def exact_update(model, X, alpha, covariance="seed"):
    """Eq. (3) in the log domain and the seed's M-step, with explicit wrapped differences."""
    mu, S = model.means, model.covariances
    diff = X[None] - mu[:, None]
    diff[..., 0] = (diff[..., 0] + np.pi) % TWO_PI - np.pi
    lw = np.log(model.priors)[:, None] + np.logaddexp(_log_gauss(diff, S),
                                                      _log_gauss(diff[..., :1], S[:, :1, :1]))
    h = np.exp(lw - lw.max(0))
    h /= h.sum(0)
    w = h.sum(1)
    shift = np.einsum("kn,knd->kd", h, diff) / (w + alpha)[:, None]
    dd = diff - shift[:, None]
    scatter = np.einsum("kn,kni,knj->kij", h, dd, dd)
    old = alpha * S
    if covariance == "shifted":
        old = old + alpha * shift[:, :, None] * shift[:, None, :]
    cov = (scatter + old) / (w + alpha)[:, None, None] + model.reg_covar * np.eye(mu.shape[1])
    means = mu + shift
    means[:, 0] %= TWO_PI
    return means, cov


def assert_close_in_own_units(new, means_ref, cov_ref, tol):
    """Means in units of the new standard deviations, covariances relative to sd_i sd_j."""
    sd = np.sqrt(np.diagonal(cov_ref, axis1=1, axis2=2))
    dm = new.means - means_ref
    dm[:, 0] = (dm[:, 0] + np.pi) % TWO_PI - np.pi
    ulps = 8 * np.spacing(np.abs(means_ref))  # a mean far larger than its sd is stored to ulps
    assert np.max(np.maximum(np.abs(dm) - ulps, 0) / sd) < tol
    assert np.max(np.abs(new.covariances - cov_ref) / (sd[:, :, None] * sd[:, None, :])) < tol


@pytest.fixture(scope="module")
def model():
    return lt.GMM(8, periodic={0: TWO_PI}).fit(rhythmic_demo(1500, noise=5e-4, seed=3))


def _batch(model, lo, hi, n=600, offset=0.01, seed=0, sort=True):
    rng = np.random.default_rng(seed)
    s = rng.uniform(lo, hi, n)
    if sort:
        s = np.sort(s)
    s = s % TWO_PI
    return np.c_[s, model.predict(s) + offset]


BATCHES = {
    "local": (0.5, 0.5 + TWO_PI / 5, 0.01),
    "whole cycle": (0.0, TWO_PI, 0.01),
    "wrapped across 0": (-0.6, 0.6, 0.02),
    "far in space": (2.0, 3.0, 50.0),
    "very far in space": (2.0, 3.0, 1e4),
    "a sliver": (2.0, 2.01, -0.01),
}


@pytest.mark.parametrize("name", list(BATCHES))
@pytest.mark.parametrize("alpha", [10.0, 0.5])
@pytest.mark.parametrize("covariance", ["seed", "shifted"])
def test_fast_update_equals_exact_log_domain(model, name, alpha, covariance):
    lo, hi, off = BATCHES[name]
    X = _batch(model, lo, hi, offset=off)
    new = lt.partial_update(model, X, alpha=alpha, covariance=covariance, input_marginal="seed")
    means_ref, cov_ref = exact_update(model, X, alpha, covariance)
    # far batches included: the blend is a sum of PSD terms, nothing large cancels
    assert_close_in_own_units(new, means_ref, cov_ref, 1e-11)
    np.testing.assert_array_equal(new.priors, model.priors)
    assert np.all(np.linalg.eigvalsh(new.covariances) > 0)


@pytest.mark.parametrize("name", ["local", "whole cycle", "wrapped across 0"])
def test_row_order_does_not_matter(model, name):
    """Sorted, unsorted and rotated (sorted but cut by the centring) batches: same model."""
    lo, hi, off = BATCHES[name]
    X = _batch(model, lo, hi, offset=off)
    ref = lt.partial_update(model, X, input_marginal="seed")
    rng = np.random.default_rng(5)
    for Xp in (X[rng.permutation(len(X))], np.roll(X, 137, axis=0), X[::-1]):
        new = lt.partial_update(model, Xp, input_marginal="seed")
        np.testing.assert_allclose(new.means, ref.means, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(new.covariances, ref.covariances, rtol=1e-11, atol=1e-16)


@pytest.mark.parametrize("name", list(BATCHES))
@pytest.mark.parametrize("alpha", [10.0, 0.0])
def test_fast_path_equals_general_path(model, name, alpha):
    """The update against the reference E-step (partial_estep.responsibilities) on the
    P/2-centred design, through the blend written out: the same model to 1e-12."""
    lo, hi, off = BATCHES[name]
    X = _batch(model, lo, hi, offset=off)
    fast = lt.partial_update(model, X, alpha=alpha, input_marginal="seed")
    design = Design(X, model.periodic)
    h, m, masks = responsibilities(model, design, (0,))
    S0, T1, T2 = design.frame_moments(h @ design.Phi.T, design.run_sums(h, masks))
    # the blend written out from the general path's moments
    denom = S0 + alpha
    zbar = T1 / S0[:, None]
    C = T2 / S0[:, None, None] - zbar[:, :, None] * zbar[:, None, :]
    d = zbar - m
    w, r = S0 / denom, alpha / denom
    cov = (w[:, None, None] * C + (w * r * r)[:, None, None] * d[:, :, None] * d[:, None, :]
           + r[:, None, None] * model.covariances + model.reg_covar * np.eye(2))
    means = model.means + w[:, None] * d
    means[:, 0] %= TWO_PI
    # With alpha = 0 a component far from the batch is rebuilt from the batch alone with
    # weights of e^-1000 and less (relative precision 1e-16 of |log h|), and the general path's
    # frame, centred at P/2 instead of on the batch, loses (distance / spread)^2 digits in C
    # for a narrow batch: 1e-8 there, 1e-11 otherwise.
    assert_close_in_own_units(fast, means, cov, 1e-8 if alpha == 0 else 1e-11)


def test_batch_far_in_phase_from_every_component_uses_the_shifted_exp():
    """Components crowded in a tenth of the cycle, a batch on the other side: the column sums
    of the unshifted terms underflow, the update falls back to per-column shifting."""
    rng = np.random.default_rng(0)
    s = rng.uniform(0.0, 0.6, 2000)
    X = np.c_[s, 0.02 * np.sin(8 * s) + 1e-4 * rng.standard_normal(2000)]
    model = lt.GMM(4, periodic={0: TWO_PI}).fit(X)
    assert np.sqrt(model.covariances[:, 0, 0]).max() < 0.2
    sb = np.sort(rng.uniform(3.0, 3.3, 500))
    batch = np.c_[sb, np.full(500, 0.01)]
    new = lt.partial_update(model, batch, alpha=10.0, input_marginal="seed")
    means_ref, cov_ref = exact_update(model, batch, 10.0)
    assert np.all(np.isfinite(new.means)) and np.all(np.isfinite(new.covariances))
    assert_close_in_own_units(new, means_ref, cov_ref, 1e-9)


def test_alpha_zero_narrow_batch_gives_a_finite_positive_definite_model(model):
    X = _batch(model, 1.0, 1.2, offset=0.0)
    new = lt.partial_update(model, X, alpha=0.0, input_marginal="seed")
    assert np.all(np.isfinite(new.means)) and np.all(np.linalg.eigvalsh(new.covariances) > 0)


def test_deterministic_bit_for_bit(model):
    X = _batch(model, 0.5, 2.0, offset=0.01)
    a = lt.partial_update(model, X, input_marginal="seed")
    b = lt.partial_update(model, X, input_marginal="seed")
    np.testing.assert_array_equal(a.means, b.means)
    np.testing.assert_array_equal(a.covariances, b.covariances)


def test_updated_model_is_frozen_and_input_untouched(model):
    X = _batch(model, 0.5, 2.0, offset=0.01)
    X0 = X.copy()
    means0 = model.means.copy()
    new = lt.partial_update(model, X, input_marginal="seed")
    np.testing.assert_array_equal(X, X0)
    np.testing.assert_array_equal(model.means, means0)
    for a in (new.priors, new.means, new.covariances):
        assert not a.flags.writeable
    assert new.periodic == model.periodic and new.periodic is not model.periodic


def test_updated_checks_definiteness_and_finiteness(model):
    cov = model.covariances.copy()
    cov[2] = np.array([[1.0, 2.0], [2.0, 1.0]])
    with pytest.raises(NotPositiveDefiniteError, match="component 2"):
        model.updated(model.means.copy(), cov)
    means = model.means.copy()
    means[1, 1] = np.nan
    with pytest.raises(ValueError, match="component 1"):
        model.updated(means, model.covariances.copy())


@settings(max_examples=25, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(start=st.floats(0.0, TWO_PI), width=st.floats(0.05, TWO_PI),
       offset=st.floats(-0.05, 0.05), alpha=st.floats(0.1, 100.0),
       sort=st.booleans())
def test_fast_update_equals_exact_on_random_arcs(model, start, width, offset, alpha, sort):
    X = _batch(model, start, start + width, n=200, offset=offset, sort=sort)
    new = lt.partial_update(model, X, alpha=alpha, input_marginal="seed")
    means_ref, cov_ref = exact_update(model, X, alpha)
    assert_close_in_own_units(new, means_ref, cov_ref, 1e-10)
