"""A component the batch does not reach, under every variant of ``partial_update`` (issue 14).

The local variant ``input_marginal="keep"`` divided 0 by 0 in ``_blend`` when a component's
responsibility underflowed to exactly 0 (the compiled E-step, since removed, left such a component
out of every point): ``means of component 0 are not finite`` on handwritten point-to-point
demonstrations. The case's model and batch are ``tests/data/keep_unreached_*`` (copied from the
case folder).
"""
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings, strategies as st
from scipy.special import logsumexp
from scipy.stats import multivariate_normal, norm

import liveteach as lt
from liveteach.models import partial

DATA = Path(__file__).parent / "data"
TWO_PI = 2 * np.pi
VARIANTS = ("local", "keep", "seed")
KEEP_INPUT = ("local", "keep")  # the variants that keep every input marginal


@pytest.fixture(scope="module")
def case():
    return (lt.GMM.load(DATA / "keep_unreached_model.npz"),
            np.load(DATA / "keep_unreached_batch.npy"))


def _assert_sound(new):
    assert np.all(np.isfinite(new.means)) and np.all(np.isfinite(new.covariances))
    np.testing.assert_array_equal(new.covariances, np.swapaxes(new.covariances, 1, 2))
    assert np.all(np.linalg.eigvalsh(new.covariances)[:, 0] > 0)
    np.linalg.cholesky(new.covariances)


@pytest.mark.parametrize("variant", VARIANTS)
def test_the_case_component_no_point_reaches(case, variant):
    model, batch = case
    assert model.n_components == 10 and batch.shape == (996, 3)
    # component 0 sits about 11 sd before the batch: its responsibilities underflow to 0
    sd0 = np.sqrt(model.covariances[0, 0, 0])
    assert (batch[:, 0].min() - model.means[0, 0]) / sd0 > 10
    with np.errstate(all="raise"):  # (the 0/0 was a RuntimeWarning before the ValueError)
        new = lt.partial_update(model, batch, alpha=10.0, input_marginal=variant)
    _assert_sound(new)
    np.testing.assert_array_equal(new.means[0], model.means[0])
    if variant in KEEP_INPUT:
        np.testing.assert_array_equal(new.covariances[0], model.covariances[0])
    else:  # the seed's M-step at N_0 = 0: (alpha S) / alpha + eps I
        np.testing.assert_allclose(new.covariances[0],
                                   model.covariances[0] + model.reg_covar * np.eye(3),
                                   rtol=1e-15, atol=1e-20)
    # the correction is learned: y raised over t = 0.4..0.6 by about the 5 mm of the batch
    t = np.linspace(0.4, 0.6, 50)
    dy = new.predict(t)[:, 1] - model.predict(t)[:, 1]
    assert 0.004 < dy.mean() < 0.0055


@pytest.mark.parametrize("variant", ("keep", "seed"))
def test_blend_of_a_component_with_no_responsibility(variant):
    """``_blend`` itself, whichever E-step gives it N_k = 0 exactly: no 0 / 0."""
    model = lt.GMM.from_params([0.5, 0.5], [[0.0, 0.0], [1.0, 0.5]],
                               [np.eye(2) * 0.01, [[0.02, 0.005], [0.005, 0.01]]])
    S0 = np.array([0.0, 40.0])
    T1 = np.array([[0.0, 0.0], [2.0, 1.0]])
    T2 = np.zeros((2, 2, 2))
    T2[1] = 40.0 * np.array([[0.01, 0.0], [0.0, 0.01]]) + np.outer(T1[1], T1[1]) / 40.0
    m = model.means
    with np.errstate(all="raise"):
        means, cov, moved = partial._blend(model, None, S0, T1, T2, m, 10.0, 1e-6, "seed",
                                           variant == "keep")
    np.testing.assert_array_equal(means[0], model.means[0])
    np.testing.assert_array_equal(cov[0], model.covariances[0] + 1e-6 * np.eye(2))
    assert np.all(np.isfinite(means)) and np.all(np.isfinite(cov))
    # component 1: the seed's M-step, by hand
    w = 40.0 / 50.0
    np.testing.assert_allclose(means[1], model.means[1] + w * (T1[1] / 40.0 - model.means[1]))
    if variant == "keep":
        assert moved.tolist() == [False, True]


def test_input_marginal_names():
    assert partial.INPUT_MARGINALS == ("local", "keep", "seed")
    model = lt.GMM.load(DATA / "keep_unreached_model.npz")
    batch = np.load(DATA / "keep_unreached_batch.npy")
    seed = lt.partial_update(model, batch, input_marginal="seed")
    old_name = lt.partial_update(model, batch, input_marginal="update")  # the alias
    np.testing.assert_array_equal(old_name.means, seed.means)
    np.testing.assert_array_equal(old_name.covariances, seed.covariances)
    default = lt.partial_update(model, batch)
    local = lt.partial_update(model, batch, input_marginal="local")
    np.testing.assert_array_equal(default.means, local.means)
    assert np.abs(default.means - seed.means).max() > 1e-3
    with pytest.raises(ValueError, match=r"input_marginal must be one of \('local', 'keep', "
                                         r"'seed'\)"):
        lt.partial_update(model, batch, input_marginal="freeze")


# ---------------------------------------------------------------- the property

def _exact_effect(model, X, alpha):
    """Brute force, in the log domain: each component's bound on its own update from the batch,
    ``w_k (D + tr(S_k^-1 C_k) + d_k^T S_k^-1 d_k)`` (see ``partial_update``), from eq. (3)."""
    K, D = model.means.shape
    logc, Zs = np.empty((K, len(X))), []
    for k in range(K):
        mu, S = model.means[k], model.covariances[k]
        Z = X.copy()
        for d, P in model.periodic.items():
            Z[:, d] = mu[d] + ((X[:, d] - mu[d] + P / 2) % P - P / 2)
        Zs.append(Z)
        logc[k] = np.log(model.priors[k]) + np.logaddexp(
            multivariate_normal(mu, S).logpdf(Z), norm(mu[0], np.sqrt(S[0, 0])).logpdf(Z[:, 0]))
    h = np.exp(logc - logsumexp(logc, axis=0))
    effect = np.zeros(K)
    for k in range(K):
        Nk = h[k].sum()
        if Nk == 0:
            continue
        zbar = h[k] @ Zs[k] / Nk
        C = (h[k, :, None] * (Zs[k] - zbar)).T @ (Zs[k] - zbar) / Nk
        P = np.linalg.inv(model.covariances[k])
        dk = zbar - model.means[k]
        effect[k] = Nk / (Nk + alpha) * (D + np.sum(P * C) + dk @ P @ dk)
    return effect


def _model_and_batch(kind, n_out, n_base, far_in, far_out, far_sd, n, offset):
    """Base components tiling the input (a phase over 2 pi, or time over 1 s), a batch over
    part of it, and one more component ``far_in`` of its input sds past the batch's end and
    ``far_out`` of its output sds off the skill."""
    L = TWO_PI if kind == "rhythmic" else 1.0
    periodic = {0: TWO_PI} if kind == "rhythmic" else {}
    rng = np.random.default_rng(n_base * 7 + n_out)
    D = 1 + n_out
    f = lambda t: 0.05 * np.sin(TWO_PI * np.asarray(t)[..., None] / L + np.arange(n_out))
    means, covs = [], []
    for j in range(n_base):
        t = (j + 0.5) * L / n_base
        means.append(np.r_[t, f(t)])
        sd = np.r_[L / n_base * rng.uniform(0.3, 0.8), rng.uniform(1e-3, 1e-2, n_out)]
        R = np.eye(D)
        R[0, 1:] = R[1:, 0] = rng.uniform(-0.8, 0.8, n_out) / np.sqrt(n_out)
        covs.append(R * np.outer(sd, sd))
    a, b = 0.3 * L, 0.5 * L
    sd_far = np.r_[far_sd * L, np.full(n_out, 2e-3)]
    t_far = b + far_in * sd_far[0]
    if periodic:
        t_far %= TWO_PI
    means.append(np.r_[t_far, f(t_far) + far_out * sd_far[1:]])
    covs.append(np.diag(sd_far ** 2))
    K = n_base + 1
    model = lt.GMM.from_params(np.full(K, 1.0 / K), np.array(means), np.array(covs),
                               periodic=periodic)
    t = np.sort(rng.uniform(a, b, n))
    X = np.c_[t, f(t) + offset + 1e-4 * rng.standard_normal((n, n_out))]
    return model, X


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(kind=st.sampled_from(["rhythmic", "time"]), n_out=st.integers(1, 2),
       n_base=st.integers(3, 10),
       far_in=st.one_of(st.just(0.0), st.floats(0.0, 30.0), st.floats(0.0, 1e4)),
       far_out=st.one_of(st.just(0.0), st.floats(-1e6, 1e6), st.floats(-30.0, 30.0)),
       far_sd=st.floats(1e-3, 0.1), n=st.integers(20, 1000), offset=st.floats(-0.02, 0.02),
       alpha=st.one_of(st.just(0.0), st.floats(-3.0, 5.0).map(lambda e: 10.0 ** e)),
       variant=st.sampled_from(VARIANTS))
# two where the compiled E-step (since removed) left the far component out of every point (N_k = 0:
# the 0 / 0 of the case; found by a scan of 1500 random draws, 17 hits)
@example(kind="time", n_out=2, n_base=3, far_in=11.18, far_out=0.0, far_sd=0.008617, n=192,
         offset=0.005, alpha=10.0, variant="keep")
@example(kind="rhythmic", n_out=2, n_base=9, far_in=10.74, far_out=12.18, far_sd=0.011032,
         n=88, offset=0.005, alpha=10.0, variant="keep")
@example(kind="time", n_out=2, n_base=4, far_in=40.0, far_out=0.0, far_sd=0.02, n=300,
         offset=0.005, alpha=10.0, variant="keep")  # the case: left behind in the input
@example(kind="rhythmic", n_out=1, n_base=5, far_in=0.0, far_out=1e5, far_sd=0.01, n=300,
         offset=0.005, alpha=10.0, variant="keep")  # at the batch in phase, 100 m away
@example(kind="time", n_out=1, n_base=3, far_in=1e3, far_out=-1e3, far_sd=0.001, n=50,
         offset=0.0, alpha=1e-3, variant="seed")
@example(kind="time", n_out=2, n_base=3, far_in=11.18, far_out=0.0, far_sd=0.008617, n=192,
         offset=0.005, alpha=10.0, variant="local")
@example(kind="rhythmic", n_out=2, n_base=9, far_in=10.74, far_out=12.18, far_sd=0.011032,
         n=88, offset=0.005, alpha=10.0, variant="local")
@example(kind="rhythmic", n_out=1, n_base=5, far_in=0.0, far_out=1e5, far_sd=0.01, n=300,
         offset=0.005, alpha=10.0, variant="local")
def test_any_component_distance_gives_a_sound_model(kind, n_out, n_base, far_in, far_out,
                                                    far_sd, n, offset, alpha, variant):
    """Finite, positive definite, and a component the batch cannot reach (its own update from
    the data, computed by brute force, below the pruning's bound) unchanged to that bound (the
    seed adds its M-step's eps I); under "local" and "keep" every input marginal is the old one
    exactly."""
    model, X = _model_and_batch(kind, n_out, n_base, far_in, far_out, far_sd, n, offset)
    with np.errstate(all="ignore"):
        new = lt.partial_update(model, X, alpha=alpha, input_marginal=variant)
    _assert_sound(new)
    np.testing.assert_array_equal(new.priors, model.priors)
    if variant in KEEP_INPUT:
        np.testing.assert_array_equal(new.means[:, 0], model.means[:, 0])
        np.testing.assert_array_equal(new.covariances[:, 0, 0], model.covariances[:, 0, 0])
    if alpha == 0:  # (every component with N_k > 0 moves to the batch: nothing is unreached)
        return
    effect = _exact_effect(model, X, alpha)
    eps_eye = model.reg_covar * np.eye(model.n_dims) if variant == "seed" else 0.0
    for k in np.flatnonzero(effect < 1e-16):
        sd = np.sqrt(np.diag(model.covariances[k]))
        dmu = new.means[k] - model.means[k]
        if model.periodic:
            dmu[0] = (dmu[0] + np.pi) % TWO_PI - np.pi
        assert np.all(np.abs(dmu) <= 1e-13 * sd), (k, dmu / sd)
        dS = new.covariances[k] - model.covariances[k] - eps_eye
        assert np.all(np.abs(dS) <= 1e-13 * np.outer(sd, sd)), (k, dS)
