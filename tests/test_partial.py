"""The seed's mini-batch partial update against an independent brute-force computation."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st, HealthCheck
from scipy.stats import multivariate_normal, norm

import liveteach as lt
from liveteach.models.partial import modified_responsibilities

from conftest import TWO_PI, rhythmic_demo


def brute_force_update(model, X, alpha, periodic, in_dim=0):
    """Eq. (3) and the M-step written point by point, component by component."""
    K, D = model.means.shape
    N = len(X)
    num = np.zeros((K, N))
    unwrapped = np.zeros((K, N, D))
    for k in range(K):
        mu, S = model.means[k], model.covariances[k]
        for i in range(N):
            x = X[i].copy()
            for d, P in periodic.items():
                x[d] = mu[d] + ((x[d] - mu[d] + P / 2) % P - P / 2)
            unwrapped[k, i] = x
            joint = multivariate_normal(mu, S).pdf(x)
            marg = norm(mu[in_dim], np.sqrt(S[in_dim, in_dim])).pdf(x[in_dim])
            num[k, i] = model.priors[k] * (joint + marg)
    h = num / num.sum(axis=0)
    means = np.zeros((K, D))
    covs = np.zeros((K, D, D))
    for k in range(K):
        w = h[k].sum()
        mu_new = (sum(h[k, i] * unwrapped[k, i] for i in range(N)) + alpha * model.means[k]) / (w + alpha)
        acc = sum(h[k, i] * np.outer(unwrapped[k, i] - mu_new, unwrapped[k, i] - mu_new)
                  for i in range(N))
        covs[k] = (acc + alpha * model.covariances[k]) / (w + alpha) + model.reg_covar * np.eye(D)
        for d, P in periodic.items():
            mu_new[d] %= P
        means[k] = mu_new
    return h, means, covs


@pytest.mark.parametrize("periodic", [{0: TWO_PI}, {}])
def test_partial_update_equals_brute_force(periodic):
    rng = np.random.default_rng(1)
    X = rhythmic_demo(400, noise=1e-3, seed=2)
    model = lt.GMM(6, periodic=periodic).fit(X)
    # a batch near the origin of the phase, so that wrapping matters, raised by 10 mm
    s = np.r_[rng.uniform(TWO_PI - 0.6, TWO_PI, 60), rng.uniform(0, 0.6, 60)]
    batch = np.c_[s, 0.05 * np.sin(s) + 0.01 + 1e-3 * rng.standard_normal(120)]
    new = lt.partial_update(model, batch, alpha=10.0, input_marginal="seed")
    h_ref, means_ref, covs_ref = brute_force_update(model, batch, 10.0, periodic)
    np.testing.assert_allclose(modified_responsibilities(model, batch).T, h_ref, rtol=1e-8,
                               atol=1e-12)
    np.testing.assert_allclose(new.means, means_ref, rtol=1e-8, atol=1e-11)
    np.testing.assert_allclose(new.covariances, covs_ref, rtol=1e-8, atol=1e-12)
    np.testing.assert_array_equal(new.priors, model.priors)


def test_four_dimensional_model_brute_force():
    rng = np.random.default_rng(4)
    s = np.linspace(0, TWO_PI, 500, endpoint=False)
    X = np.c_[s, np.sin(s), np.cos(2 * s), 0.3 * s] + 0.01 * rng.standard_normal((500, 4))
    X[:, 0] = s
    model = lt.GMM(5, periodic={0: TWO_PI}).fit(X)
    batch = X[100:160] + np.r_[0, 0.05, -0.02, 0.01]
    new = lt.partial_update(model, batch, alpha=3.0, input_marginal="seed")
    _, means_ref, covs_ref = brute_force_update(model, batch, 3.0, {0: TWO_PI})
    np.testing.assert_allclose(new.means, means_ref, rtol=1e-8, atol=1e-11)
    np.testing.assert_allclose(new.covariances, covs_ref, rtol=1e-8, atol=1e-12)


def test_large_alpha_does_not_move(rhythmic_model):
    batch = rhythmic_demo(300, seed=3)[:100] + [0, 0.02]
    new = lt.partial_update(rhythmic_model, batch, alpha=1e12, input_marginal="seed")
    np.testing.assert_allclose(new.means, rhythmic_model.means, atol=1e-9)
    np.testing.assert_allclose(new.covariances, rhythmic_model.covariances,
                               atol=rhythmic_model.reg_covar * 1.01)
    assert new is not rhythmic_model


def test_locality_of_a_partial_correction(demo):
    """Raising one phase region by 10 mm moves the replay there, the rest stays within 1 mm."""
    model = lt.GMM(15, periodic={0: TWO_PI}).fit(demo)
    s_all = np.linspace(0, TWO_PI, 2000, endpoint=False)
    before = model.predict(s_all)[:, 0]
    lo, hi = 2.0, 3.0
    rng = np.random.default_rng(0)
    m = model
    for _ in range(4):  # four mini batches of the same correction, as the seed's cycle 2
        s = rng.uniform(lo, hi, 3000)
        y = model.predict(s)[:, 0] + 0.010 + 2e-4 * rng.standard_normal(3000)
        m = lt.partial_update(m, np.c_[s, y], alpha=10.0, input_marginal="seed")
    after = m.predict(s_all)[:, 0]
    inside = (s_all > lo + 0.2) & (s_all < hi - 0.2)
    outside = (s_all < lo - 0.6) | (s_all > hi + 0.6)
    assert np.mean(after[inside] - before[inside]) > 0.007
    rms_out = np.sqrt(np.mean((after[outside] - before[outside]) ** 2))
    assert rms_out < 1e-3


def test_far_batch_underflow_survives(rhythmic_model):
    """A batch 100 m away: every joint pdf underflows; the phase pdf keeps h finite."""
    s = np.linspace(1.0, 1.5, 200)
    batch = np.c_[s, np.full(200, 100.0)]
    h = modified_responsibilities(rhythmic_model, batch)
    assert np.all(np.isfinite(h)) and np.allclose(h.sum(axis=1), 1)
    # the component nearest in phase takes the points
    nearest = np.argmin(np.abs(rhythmic_model.means[:, 0] - 1.25))
    assert h[:, nearest].mean() > 0.3
    new = lt.partial_update(rhythmic_model, batch, input_marginal="seed")
    assert np.all(np.isfinite(new.means)) and np.all(np.linalg.eigvalsh(new.covariances) > 0)


def test_degenerate_batches(rhythmic_model):
    one_phase = np.c_[np.full(500, 2.0), np.full(500, 0.03)]
    for batch in (one_phase, one_phase[:1]):
        new = lt.partial_update(rhythmic_model, batch, input_marginal="seed")
        assert np.all(np.linalg.eigvalsh(new.covariances) > 0)


def test_bad_input(rhythmic_model):
    with pytest.raises(ValueError, match="alpha"):
        lt.partial_update(rhythmic_model, np.zeros((5, 2)), alpha=-1)
    with pytest.raises(ValueError, match="empty"):
        lt.partial_update(rhythmic_model, np.zeros((0, 2)))
    with pytest.raises(ValueError, match="3 columns, expected 2"):
        lt.partial_update(rhythmic_model, np.zeros((5, 3)))
    bad = np.zeros((5, 2))
    bad[3, 0] = np.inf
    with pytest.raises(ValueError, match="row 3, column 0"):
        lt.partial_update(rhythmic_model, bad)
    with pytest.raises(ValueError, match="covariance"):
        lt.partial_update(rhythmic_model, np.zeros((5, 2)), covariance="nope")


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.tuples(st.floats(-50, 50), st.floats(-1e3, 1e3), st.integers(1, 200),
                          st.floats(0.0, 100.0)), min_size=1, max_size=4))
def test_covariances_stay_positive_definite(rhythmic_model, batches):
    m = rhythmic_model
    for centre, offset, n, alpha in batches:
        s = centre + np.linspace(0, 0.5, n)
        X = np.c_[s, np.full(n, offset)]
        m = lt.partial_update(m, X, alpha=alpha, input_marginal="seed")
        assert np.all(np.isfinite(m.means)) and np.all(np.isfinite(m.covariances))
        assert np.all(np.linalg.eigvalsh(m.covariances) > 0)
        np.testing.assert_array_equal(m.priors, rhythmic_model.priors)
        h = modified_responsibilities(m, X)
        np.testing.assert_allclose(h.sum(axis=1), 1.0, rtol=1e-12)


def test_shifted_covariance_option(rhythmic_model):
    batch = np.c_[np.linspace(1, 2, 300), np.full(300, 0.08)]
    seed = lt.partial_update(rhythmic_model, batch, input_marginal="seed")
    shifted = lt.partial_update(rhythmic_model, batch, covariance="shifted", input_marginal="seed")
    np.testing.assert_allclose(seed.means, shifted.means)
    assert np.all(np.linalg.eigvalsh(shifted.covariances - seed.covariances) > -1e-15)


def test_direct_update_matches_pooled_refit_on_disjoint_clusters():
    """Calinon & Billard's direct update with well-separated components equals the pooled
    statistics computed by hand."""
    rng = np.random.default_rng(0)
    A = rng.normal([0, 0], 0.1, (500, 2))
    B = rng.normal([10, 10], 0.1, (500, 2))
    model = lt.GMM(2).fit(np.vstack([A, B]))
    newA = rng.normal([0.5, 0], 0.1, (200, 2))
    up = lt.direct_update(model, newA)
    pooled = np.vstack([A, newA])
    k = int(np.argmin(np.abs(up.means[:, 0])))
    np.testing.assert_allclose(up.means[k], pooled.mean(0), atol=1e-6)
    np.testing.assert_allclose(up.covariances[k], np.cov(pooled.T, bias=True), atol=2e-5)
    assert up.priors[k] == pytest.approx(700 / 1200, abs=1e-6)


def test_refit_update_runs(rhythmic_model):
    batch = np.c_[np.linspace(1, 2, 300), np.full(300, 0.08)]
    up = lt.refit_update(rhythmic_model, batch, n_samples=1000)
    assert up.n_iter_ >= 1 and np.isfinite(up.score(batch))


def test_keep_input_marginal_option(demo):
    model = lt.GMM(12, periodic={0: TWO_PI}).fit(demo)
    rng = np.random.default_rng(2)
    s = rng.uniform(2.0, 3.0, 2000)
    batch = np.c_[s, np.full(2000, 0.06)]
    seed = lt.partial_update(model, batch, input_marginal="seed")
    keep = lt.partial_update(model, batch, input_marginal="keep")
    # phase marginals untouched
    np.testing.assert_allclose(keep.means[:, 0], model.means[:, 0], atol=1e-12)
    np.testing.assert_allclose(keep.covariances[:, 0, 0], model.covariances[:, 0, 0], rtol=1e-12)
    # a component the batch does not reach comes out exactly as it was (the seed's update
    # leaves its mean and adds eps I); each other's regression line is the seed update's line
    eye = model.reg_covar * np.eye(2)
    reached = []
    for k in range(model.n_components):
        if (np.array_equal(keep.means[k], model.means[k])
                and np.array_equal(keep.covariances[k], model.covariances[k])):
            sd = np.sqrt(np.diag(model.covariances[k]))
            assert np.all(np.abs(seed.means[k] - model.means[k]) <= 1e-13 * sd)
            assert np.all(np.abs(seed.covariances[k] - model.covariances[k] - eye)
                          <= 1e-13 * np.outer(sd, sd))
            continue
        reached.append(k)
        slope_seed = seed.covariances[k, 1, 0] / seed.covariances[k, 0, 0]
        slope_keep = keep.covariances[k, 1, 0] / keep.covariances[k, 0, 0]
        assert slope_keep == pytest.approx(slope_seed, rel=1e-9)
        x0 = model.means[k, 0]
        d = (x0 - seed.means[k, 0] + np.pi) % TWO_PI - np.pi
        line_seed = seed.means[k, 1] + slope_seed * d
        assert keep.means[k, 1] == pytest.approx(line_seed, rel=1e-9, abs=1e-12)
        cond_seed = seed.covariances[k, 1, 1] - slope_seed * seed.covariances[k, 1, 0]
        cond_keep = keep.covariances[k, 1, 1] - slope_keep * keep.covariances[k, 1, 0]
        assert cond_keep == pytest.approx(cond_seed, rel=1e-8)
    assert 4 <= len(reached) < model.n_components, reached
    assert np.all(np.linalg.eigvalsh(keep.covariances) > 0)
    with pytest.raises(ValueError, match="input_marginal"):
        lt.partial_update(model, batch, input_marginal="freeze")


@pytest.mark.parametrize("mu, S, span, alpha, n", [
    ((1.0, 0.2), ((0.3, 0.05), (0.05, 0.04)), (0.9, 1.5), 10.0, 400),
    ((0.0, -1.0), ((1.0, -0.3), (-0.3, 0.5)), (-2.0, -0.5), 1.0, 150),
    ((2.0, 0.0), ((0.05, 0.01), (0.01, 0.02)), (1.7, 2.05), 100.0, 1000),
])
def test_local_update_against_quadrature(mu, S, span, alpha, n):
    """input_marginal="local" on one component, computed independently: the old Gaussian
    (weight alpha), its part outside the batch's input range (the truncated Gaussian's moments by
    numerical integration, weight N P_out / P_in) and the batch (weight N) are pooled; the
    result keeps the old input marginal and takes the pooled regression of the output on it."""
    from scipy.integrate import quad
    mu, S = np.array(mu), np.array(S)
    m = lt.GMM.from_params([1.0], [mu], [S], reg_covar=1e-6)
    rng = np.random.default_rng(0)
    s = rng.uniform(*span, n)
    X = np.c_[s, 0.5 + 0.1 * s + 0.01 * rng.standard_normal(n)]
    new = lt.partial_update(m, X, alpha=alpha, input_marginal="local")

    sd = np.sqrt(S[0, 0])
    lo, hi = X[:, 0].min(), X[:, 0].max()
    p_in = norm.cdf(hi, mu[0], sd) - norm.cdf(lo, mu[0], sd)
    p_out = 1.0 - p_in

    def outside(f):
        g = lambda x: f(x) * norm.pdf(x, mu[0], sd)
        return (quad(g, -np.inf, lo, epsabs=1e-14, epsrel=1e-12)[0]
                + quad(g, hi, np.inf, epsabs=1e-14, epsrel=1e-12)[0])

    e1, e2 = outside(lambda x: x) / p_out, outside(lambda x: x * x) / p_out
    a = S[1, 0] / S[0, 0]
    c = S[1, 1] - a * S[0, 1]
    m_out = np.array([e1, mu[1] + a * (e1 - mu[0])])
    v_in = e2 - e1 ** 2
    C_out = np.array([[v_in, a * v_in], [a * v_in, c + a * a * v_in]])
    w = n * p_out / p_in
    xb, Cb = X.mean(0), np.cov(X.T, bias=True)
    tot = alpha + w + n
    mp = (alpha * mu + w * m_out + n * xb) / tot
    Cp = (alpha * S + w * (C_out + np.outer(m_out - mp, m_out - mp))
          + n * (Cb + np.outer(xb - mp, xb - mp))) / tot + 1e-6 * np.eye(2)
    a2 = Cp[1, 0] / Cp[0, 0]
    c2 = Cp[1, 1] - a2 * Cp[0, 1]
    expected_mean = [mu[0], mp[1] + a2 * (mu[0] - mp[0])]
    expected_cov = [[S[0, 0], a2 * S[0, 0]], [a2 * S[0, 0], c2 + a2 * a2 * S[0, 0]]]
    np.testing.assert_allclose(new.means[0], expected_mean, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(new.covariances[0], expected_cov, rtol=1e-8, atol=1e-12)
    assert new.priors[0] == 1.0
