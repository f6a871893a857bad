"""GMM with EM and GMR against scikit-learn, gmr and closed forms."""
import warnings

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st, HealthCheck

import liveteach as lt
from liveteach.storage.files import ModelFileError

from conftest import TWO_PI, rhythmic_demo


def _blobs(seed=0, n=600, d=3):
    rng = np.random.default_rng(seed)
    centres = rng.normal(scale=3.0, size=(4, d))
    return np.vstack([c + rng.normal(size=(n // 4, d)) @ np.diag(rng.uniform(0.3, 1.0, d))
                      for c in centres])


def _random_model(seed=0, K=4, D=3, periodic=None):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(K, D, D))
    cov = A @ np.swapaxes(A, 1, 2) + 0.3 * np.eye(D)
    means = rng.normal(scale=2.0, size=(K, D))
    if periodic:
        for d, P in periodic.items():
            means[:, d] = rng.uniform(0, P, K)
    pri = rng.uniform(0.5, 1.5, K)
    return lt.GMM.from_params(pri / pri.sum(), means, cov, periodic=periodic)


def test_em_step_equals_sklearn_one_iteration():
    from sklearn.mixture import GaussianMixture
    X = _blobs()
    m = _random_model(1)
    new = m.em_step(X)
    sk = GaussianMixture(4, covariance_type="full", reg_covar=m.reg_covar, max_iter=1, tol=0,
                         weights_init=m.priors, means_init=m.means,
                         precisions_init=np.linalg.inv(m.covariances))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sk.fit(X)
    np.testing.assert_allclose(new.priors, sk.weights_, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(new.means, sk.means_, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(new.covariances, sk.covariances_, rtol=1e-8, atol=1e-10)
    # the old model is untouched (models are values)
    assert not np.allclose(m.means, new.means)


def test_score_and_responsibilities_equal_sklearn():
    from sklearn.mixture import GaussianMixture
    X = _blobs(2)
    m = _random_model(3)
    sk = GaussianMixture(4, covariance_type="full")
    sk.weights_, sk.means_, sk.covariances_ = m.priors, m.means, m.covariances
    sk.precisions_cholesky_ = np.linalg.cholesky(np.linalg.inv(m.covariances))
    assert m.score(X) == pytest.approx(sk.score(X), rel=1e-10)
    np.testing.assert_allclose(m.responsibilities(X), sk.predict_proba(X), atol=1e-10)
    np.testing.assert_allclose(m.score_samples(X), sk.score_samples(X), rtol=1e-10)


def test_predict_equals_gmr():
    from gmr import GMM as GmrGMM
    m = _random_model(4, K=5, D=4)
    ref = GmrGMM(5, priors=m.priors, means=m.means, covariances=m.covariances)
    rng = np.random.default_rng(0)
    for in_dims in [(0,), (1, 3)]:
        x = rng.normal(size=(50, len(in_dims)))
        np.testing.assert_allclose(m.predict(x, in_dims=in_dims),
                                   ref.predict(np.array(in_dims), x), rtol=1e-8, atol=1e-10)
    # the conditional covariance, against gmr's conditional distribution at one point
    x = rng.normal(size=(1, 1))
    mean, cov = m.predict(x, in_dims=(0,), return_cov=True)
    cond = ref.condition([0], x[0])
    samples_mean = cond.priors @ cond.means
    spread = sum(p * (c + np.outer(mu - samples_mean, mu - samples_mean))
                 for p, mu, c in zip(cond.priors, cond.means, cond.covariances))
    np.testing.assert_allclose(mean[0], samples_mean, rtol=1e-8)
    np.testing.assert_allclose(cov[0], spread, rtol=1e-8, atol=1e-12)


def test_scalar_fast_path_equals_vector_path(rhythmic_model):
    s = np.linspace(0, TWO_PI, 37)
    vec = rhythmic_model.predict(s)
    for i, si in enumerate(s):
        np.testing.assert_allclose(rhythmic_model.predict(float(si)), vec[i], rtol=1e-12,
                                   atol=1e-15)


def test_periodic_log_density_uses_wrapped_difference():
    """A component at phase 0.1 sees a point at 2*pi - 0.1 at distance 0.2, not 2*pi - 0.2."""
    m = lt.GMM.from_params([1.0], [[0.1, 0.0]], [np.diag([0.04, 1.0])], periodic={0: TWO_PI})
    from scipy.stats import multivariate_normal
    expected = multivariate_normal([0.1, 0.0], np.diag([0.04, 1.0])).logpdf([-0.1, 0.0])
    assert m.score(np.array([[TWO_PI - 0.1, 0.0]])) == pytest.approx(expected, rel=1e-12)


def test_periodic_em_step_against_brute_force():
    """EM step on a periodic model equals an explicit per-point, per-component computation."""
    rng = np.random.default_rng(5)
    m = _random_model(6, K=4, D=2, periodic={0: TWO_PI})
    X = np.c_[rng.uniform(0, TWO_PI, 300), rng.normal(size=300)]
    new = m.em_step(X)
    from scipy.stats import multivariate_normal
    K = 4
    unwrapped = np.empty((K, 300, 2))
    logp = np.empty((K, 300))
    for k in range(K):
        for i in range(300):
            d = X[i] - m.means[k]
            d[0] = (d[0] + np.pi) % TWO_PI - np.pi
            unwrapped[k, i] = m.means[k] + d
            logp[k, i] = np.log(m.priors[k]) + multivariate_normal(m.means[k],
                                                                   m.covariances[k]).logpdf(
                unwrapped[k, i])
    r = np.exp(logp - logp.max(0))
    r /= r.sum(0)
    for k in range(K):
        nk = r[k].sum()
        mu = (r[k, :, None] * unwrapped[k]).sum(0) / nk
        c = ((r[k, :, None] * (unwrapped[k] - mu)).T @ (unwrapped[k] - mu)) / nk + m.reg_covar * np.eye(2)
        mu[0] %= TWO_PI
        np.testing.assert_allclose(new.means[k], mu, rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(new.covariances[k], c, rtol=1e-9, atol=1e-11)
        assert new.priors[k] == pytest.approx(nk / 300, rel=1e-9)


def test_fit_replays_rhythmic_demo(demo):
    m = lt.GMM(12, periodic={0: TWO_PI}).fit(demo)
    assert m.converged_ and 1 <= m.n_iter_ < m.max_iter
    rms = np.sqrt(np.mean((m.predict(demo[:, 0])[:, 0] - demo[:, 1]) ** 2))
    assert rms < 1e-3  # metres, on a 50 mm motion
    # deterministic initialisation: the same fit twice
    m2 = lt.GMM(12, periodic={0: TWO_PI}).fit(demo)
    np.testing.assert_array_equal(m.means, m2.means)


def test_fit_kmeanspp_option(demo):
    m = lt.GMM(8, periodic={0: TWO_PI}, init="kmeans++", random_state=3).fit(demo)
    assert np.isfinite(m.score(demo)) and m.converged_


def test_gmr_continuous_across_phase_origin(rhythmic_model):
    eps = 1e-7
    a = rhythmic_model.predict(TWO_PI - eps)
    b = rhythmic_model.predict(0.0)
    c = rhythmic_model.predict(eps)
    assert abs(a[0] - b[0]) < 1e-8 and abs(c[0] - b[0]) < 1e-8


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.floats(-20.0, 20.0), min_size=1, max_size=30),
       st.integers(-3, 3))
def test_shift_by_two_pi_changes_nothing(rhythmic_model, phases, k):
    s = np.array(phases)
    y = 0.01 * np.cos(s)
    X = np.c_[s, y]
    Xs = np.c_[s + k * TWO_PI, y]
    np.testing.assert_allclose(rhythmic_model.score_samples(X), rhythmic_model.score_samples(Xs),
                               rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(rhythmic_model.predict(s), rhythmic_model.predict(s + k * TWO_PI),
                               rtol=1e-9, atol=1e-12)
    r = rhythmic_model.responsibilities(X)
    np.testing.assert_allclose(r, rhythmic_model.responsibilities(Xs), atol=1e-8)
    np.testing.assert_allclose(r.sum(axis=1), 1.0, rtol=1e-12)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.floats(-1e6, 1e6), st.floats(-1e6, 1e6))
def test_far_away_data_no_nan(rhythmic_model, s, y):
    X = np.array([[s, y]])
    r = rhythmic_model.responsibilities(X)
    assert np.all(np.isfinite(r)) and r.sum() == pytest.approx(1.0)
    assert np.isfinite(rhythmic_model.score(X))


def test_sample_wraps_phase(rhythmic_model):
    X = rhythmic_model.sample(2000, random_state=0)
    assert X.shape == (2000, 2)
    assert X[:, 0].min() >= 0 and X[:, 0].max() < TWO_PI


def test_save_load_bit_for_bit(tmp_path, rhythmic_model):
    path = tmp_path / "m.npz"
    rhythmic_model.save(path)
    back = lt.GMM.load(path)
    s = np.linspace(0, TWO_PI, 101)
    np.testing.assert_array_equal(back.predict(s), rhythmic_model.predict(s))
    assert back.predict(1.234)[0] == rhythmic_model.predict(1.234)[0]
    assert back.periodic == {0: TWO_PI} and back.reg_covar == rhythmic_model.reg_covar
    # readable without liveteach
    with np.load(path, allow_pickle=False) as z:
        assert set(z.files) >= {"header", "priors", "means", "covariances"}


def test_load_refuses_bad_files(tmp_path, rhythmic_model):
    good = tmp_path / "m.npz"
    rhythmic_model.save(good)
    trunc = tmp_path / "t.npz"
    trunc.write_bytes(good.read_bytes()[:200])
    with pytest.raises(ModelFileError):
        lt.GMM.load(trunc)
    junk = tmp_path / "j.npz"
    junk.write_bytes(b"not a zip at all")
    with pytest.raises(ModelFileError):
        lt.GMM.load(junk)
    pick = tmp_path / "p.npz"
    np.savez(pick, header=np.array('{"format": "liveteach-model", "format_version": 1, "class": "GMM"}'),
             priors=np.array([object()], dtype=object), means=np.zeros((1, 2)),
             covariances=np.eye(2)[None])
    with pytest.raises(ModelFileError, match="pickle"):
        lt.GMM.load(pick)
    with pytest.raises(OSError):
        lt.GMM.load(tmp_path / "missing.npz")


def test_bad_input_messages():
    X = rhythmic_demo(100)
    bad = X.copy()
    bad[7, 1] = np.nan
    with pytest.raises(ValueError, match="row 7, column 1"):
        lt.GMM(3).fit(bad)
    with pytest.raises(ValueError, match="fewer than n_components"):
        lt.GMM(200).fit(X)
    with pytest.raises(ValueError, match="periodic dimension 5"):
        lt.GMM(3, periodic={5: TWO_PI}).fit(X)
    m = lt.GMM(3, periodic={0: TWO_PI}).fit(X)
    with pytest.raises(ValueError, match="3 columns, expected 2"):
        m.score(np.zeros((4, 3)))
    with pytest.raises(ValueError, match="priors must sum to 1"):
        lt.GMM.from_params([0.5, 0.6], np.zeros((2, 2)), np.stack([np.eye(2)] * 2))
    with pytest.raises(ValueError, match="component 1 is not positive definite"):
        lt.GMM.from_params([0.5, 0.5], np.zeros((2, 2)), np.stack([np.eye(2), -np.eye(2)]))


def test_degenerate_identical_points():
    X = np.tile([[1.0, 0.02]], (50, 1))
    m = lt.GMM(3, periodic={0: TWO_PI}).fit(X)
    assert np.all(np.isfinite(m.means)) and np.all(np.linalg.eigvalsh(m.covariances) > 0)


def test_two_periodic_dimensions_em_step_against_brute_force():
    """Two periodic dimensions (the general mask path): EM step equals explicit wrapping."""
    from scipy.stats import multivariate_normal
    periodic = {0: TWO_PI, 2: 1.0}
    m = _random_model(8, K=3, D=3, periodic=periodic)
    rng = np.random.default_rng(9)
    X = np.c_[rng.uniform(0, TWO_PI, 200), rng.normal(size=200), rng.uniform(0, 1, 200)]
    new = m.em_step(X)
    K, N = 3, 200
    unwrapped = np.empty((K, N, 3))
    logp = np.empty((K, N))
    for k in range(K):
        for i in range(N):
            d = X[i] - m.means[k]
            for dim, P in periodic.items():
                d[dim] = (d[dim] + P / 2) % P - P / 2
            unwrapped[k, i] = m.means[k] + d
            logp[k, i] = np.log(m.priors[k]) + multivariate_normal(
                m.means[k], m.covariances[k]).logpdf(unwrapped[k, i])
    r = np.exp(logp - logp.max(0))
    r /= r.sum(0)
    for k in range(K):
        nk = r[k].sum()
        mu = (r[k, :, None] * unwrapped[k]).sum(0) / nk
        c = ((r[k, :, None] * (unwrapped[k] - mu)).T @ (unwrapped[k] - mu)) / nk \
            + m.reg_covar * np.eye(3)
        for dim, P in periodic.items():
            mu[dim] %= P
        np.testing.assert_allclose(new.means[k], mu, rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(new.covariances[k], c, rtol=1e-9, atol=1e-11)


def test_factor_interface_against_closed_forms_and_gmr():
    """GMM.factors and GMM.regression against np.linalg and gmr's MVN.condition, per
    component; both are the model's own (read-only, the same object on a second call)."""
    from gmr import MVN
    from scipy.stats import multivariate_normal
    m = _random_model(5, K=4, D=4)
    f = m.factors()
    np.testing.assert_allclose(f.precisions, np.linalg.inv(m.covariances), rtol=1e-10)
    x = np.array([0.3, -1.0, 0.5, 2.0])
    for k in range(4):
        ref = np.log(m.priors[k]) + multivariate_normal(m.means[k], m.covariances[k]).logpdf(x)
        d = x - m.means[k]
        assert f.log_norm[k] - 0.5 * d @ f.precisions[k] @ d == pytest.approx(ref, rel=1e-12)
    r = m.regression((1, 3))
    assert r.in_dims == (1, 3) and r.out_dims == (0, 2) and m.regression([1, 3]) is r
    x_in = np.array([0.2, -0.4])
    for k in range(4):
        cond = MVN(mean=m.means[k], covariance=m.covariances[k]).condition([1, 3], x_in)
        np.testing.assert_allclose(r.mu_out[k] + r.slope[k] @ (x_in - r.mu_in[k]), cond.mean,
                                   rtol=1e-10)
        np.testing.assert_allclose(r.cond_cov[k], cond.covariance, rtol=1e-10, atol=1e-14)
        S_ii = m.covariances[k][np.ix_([1, 3], [1, 3])]
        np.testing.assert_allclose(r.precision_in[k], np.linalg.inv(S_ii), rtol=1e-10)
        ref = np.log(m.priors[k]) + multivariate_normal(m.means[k, [1, 3]], S_ii).logpdf(x_in)
        d = x_in - r.mu_in[k]
        assert r.log_norm_in[k] - 0.5 * d @ r.precision_in[k] @ d == pytest.approx(ref,
                                                                                  rel=1e-12)
    for a in (f.precisions, f.log_norm, r.slope, r.cond_cov, r.precision_in):
        assert not a.flags.writeable
    with pytest.raises(ValueError, match="leave at least one output"):
        m.regression((0, 1, 2, 3))


def test_updated_is_a_new_checked_value():
    m = _random_model(6)
    means, cov = m.means + 0.1, m.covariances * 1.5
    new = m.updated(means, cov)
    np.testing.assert_array_equal(new.means, means)
    assert new.priors is m.priors and new is not m and not new.means.flags.writeable
    means[0, 0] = 99.0  # the caller's arrays are not the model's
    assert new.means[0, 0] != 99.0
    np.testing.assert_allclose(new.factors().precisions, np.linalg.inv(cov), rtol=1e-10)
    with pytest.raises(ValueError, match="shapes"):
        m.updated(means[:2], cov)
    bad = cov.copy()
    bad[1, 0, 1] += 1.0
    with pytest.raises(ValueError, match="component 1 is not symmetric"):
        m.updated(m.means, bad)


def test_partial_update_reads_only_the_public_interface():
    """partial.py and partial_estep.py read no private attribute of anything (of GMM in
    particular: its factors come from GMM.factors and GMM.regression)."""
    import re
    from pathlib import Path
    import liveteach.models.partial as partial
    for name in ("partial.py", "partial_estep.py"):
        src = (Path(partial.__file__).parent / name).read_text()
        code = re.sub(r'"""[\s\S]*?"""|#.*', "", src)  # docstrings and comments aside
        assert not re.findall(r"\w\._[a-z]\w*", code), name


@settings(max_examples=200, deadline=None)
@given(k=st.integers(1, 6), n=st.integers(1, 40), axis=st.integers(0, 1), seed=st.integers(0, 2**16),
       scale=st.floats(0.1, 2000.0), n_inf=st.integers(0, 3))
def test_normalize_log_weights_equals_the_log_sum_exp_formula(k, n, axis, seed, scale, n_inf):
    """The in-place log-sum-exp against its formula written out of place (the same ufuncs,
    bit for bit), with -inf entries and all -inf columns; the input is left as it was."""
    from liveteach.numerics.gaussian import normalize_log_weights
    rng = np.random.default_rng(seed)
    log_w = rng.standard_normal((k, n)) * scale
    log_w.flat[rng.integers(0, k * n, n_inf)] = -np.inf
    if n_inf == 3:
        log_w[:, 0] = -np.inf
    before = log_w.copy()
    w, log_norm = normalize_log_weights(log_w, axis=axis)
    m = np.max(log_w, axis=axis, keepdims=True)
    m = np.where(np.isfinite(m), m, 0.0)
    ref = np.exp(np.maximum(log_w - m, -700.0))
    s = np.sum(ref, axis=axis, keepdims=True)
    np.testing.assert_array_equal(w, ref / s)
    np.testing.assert_array_equal(log_norm, np.squeeze(np.log(s) + m, axis=axis))
    np.testing.assert_array_equal(log_w, before)


def test_scalar_and_vector_paths_wrap_half_a_period_alike():
    """A phase exactly half a period from a component's mean is on the same side for the scalar
    path (the agent's, a float) and the vector path (its table): both wrap with
    numerics.phase.wrap_centered, which keeps the sign of an exact half."""
    m = lt.GMM.from_params([1.0], [[0.0, 0.0]], [np.array([[1.0, 0.5], [0.5, 1.0]])],
                           periodic={0: TWO_PI})
    for s in (np.pi, -np.pi + TWO_PI, 0.3, 6.0):
        assert m.predict(float(s))[0] == m.predict(np.array([s]))[0, 0]
    assert m.predict(np.pi)[0] == pytest.approx(0.5 * np.pi)  # slope 0.5 times +pi


@given(st.floats(min_value=-50.0, max_value=50.0, allow_nan=False),
       st.floats(min_value=0.1, max_value=20.0))
def test_wrap_centered_is_the_centred_remainder(d, period):
    from liveteach.numerics.phase import wrap_centered
    w = float(wrap_centered(d, period))
    assert -period / 2 <= w <= period / 2
    k = round((d - w) / period)
    assert abs(d - w - k * period) <= 1e-12 * max(1.0, abs(d))
    col = np.array([[d, 1.0]])
    from liveteach.numerics.gaussian import wrap_columns
    assert wrap_columns(col, {0: period})[0, 0] == w and col[0, 1] == 1.0


def test_periodic_gmr_against_brute_force():
    """Periodic GMR on random components equals an explicit per-query computation (the wrapped
    difference, each component's Gaussian weight and its regression line), both paths."""
    from scipy.stats import norm
    rng = np.random.default_rng(1)
    K = 7
    means = np.c_[rng.uniform(0, TWO_PI, K), rng.normal(size=K)]
    A = rng.normal(size=(K, 2, 2)) * 0.5
    cov = A @ np.swapaxes(A, 1, 2) + 0.05 * np.eye(2)
    cov[:, 0, 0] += rng.uniform(0, 2, K)
    pri = rng.uniform(0.2, 1.0, K)
    pri /= pri.sum()
    m = lt.GMM.from_params(pri, means, cov, periodic={0: TWO_PI})
    s = rng.uniform(0, TWO_PI, 300)
    brute = []
    for si in s:
        d = (si - means[:, 0] + np.pi) % TWO_PI - np.pi
        w = pri * norm.pdf(d, 0.0, np.sqrt(cov[:, 0, 0]))
        brute.append((w / w.sum()) @ (means[:, 1] + cov[:, 1, 0] / cov[:, 0, 0] * d))
    np.testing.assert_allclose(m.predict(s)[:, 0], brute, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose([m.predict(float(x))[0] for x in s[:50]], brute[:50], rtol=1e-12,
                               atol=1e-14)
