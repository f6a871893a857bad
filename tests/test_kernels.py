"""The compiled fast path of the partial update (``liveteach.models._kernels``) against the numpy path
it replaces, for every vector width this CPU runs: the same models to rounding, its exp2 against
a long-double reference, and its errors."""
import shutil

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

import liveteach as lt
from liveteach.models import partial_estep

from conftest import TWO_PI, rhythmic_demo

kernels = partial_estep._kernels
needs_kernels = pytest.mark.skipif(kernels is None, reason="liveteach.models._kernels is not built")


def _lane_counts():
    if kernels is None:
        return []
    before = kernels.info()[0]
    counts = []
    for n in (2, 4, 8):
        try:
            kernels.use_lanes(n)
            counts.append(n)
        except ValueError:
            pass
    kernels.use_lanes(before)
    return counts


LANES = _lane_counts()


@pytest.fixture(params=LANES or [None], ids=lambda n: f"{n} lanes")
def lanes(request):
    if request.param is None:
        pytest.skip("liveteach.models._kernels is not built")
    before = kernels.use_lanes(request.param)
    yield request.param
    kernels.use_lanes(before)


def test_kernels_are_built_where_there_is_a_c_compiler():
    if not (shutil.which("cc") or shutil.which("gcc")):
        pytest.skip("no C compiler: the numpy path is the one installed")
    assert kernels is not None, "setup.py's optional extension failed to build: see pip's log"
    assert kernels.info()[0] == max(LANES)  # the widest vectors this CPU has, by default


@needs_kernels
def test_exp2_within_one_and_a_half_ulp_of_a_long_double_reference(lanes):
    rng = np.random.default_rng(0)
    x = np.concatenate([np.linspace(-1000.0, 1000.0, 200_001), rng.uniform(-60, 5, 100_003),
                        [-1000.0, -999.5, -0.5, 0.0, 0.5, 1e-300, -1e-300, 999.5, 1000.0]])
    y = np.empty_like(x)
    kernels.exp2(x, y)
    ref = np.exp2(x.astype(np.longdouble))
    ulps = np.abs(y.astype(np.longdouble) - ref) / np.spacing(ref.astype(np.float64))
    # (measured: 1.0 with FMA, the 4 and 8 lanes on x86-64; 1.07 without, the 2 lanes)
    assert float(ulps.max()) < 1.5
    # clipped to [-1000, 1000] (the numpy path's fmax at -1000), exactly
    out = np.empty(4)
    kernels.exp2(np.array([-1e308, -1001.0, 1001.0, 1e308]), out)
    assert out.tolist() == [2.0 ** -1000, 2.0 ** -1000, 2.0 ** 1000, 2.0 ** 1000]


def _model(D: int, seed: int = 4):
    X = rhythmic_demo(3000, noise=5e-4, seed=seed)
    if D > 2:  # more outputs: the same rhythm, phase-shifted and scaled
        s, y = X[:, 0], X[:, 1]
        extra = [0.5 * np.roll(y, 300 * j) + 0.01 * j for j in range(1, D - 1)]
        X = np.column_stack([s, y, *extra])
    return lt.GMM(15, periodic={0: TWO_PI}).fit(X)


@pytest.fixture(scope="module")
def models():
    return {D: _model(D) for D in (2, 4)}


def _batch(model, lo, hi, n=1500, offset=0.01, seed=0):
    s = np.sort(np.random.default_rng(seed).uniform(lo, hi, n)) % TWO_PI
    return np.c_[s, model.predict(s) + offset]


def _numpy_update(model, X, monkeypatch, **kw):
    with monkeypatch.context() as mp:
        mp.setattr(partial_estep, "_kernels", None)
        return lt.partial_update(model, X, **kw, input_marginal="seed")


def assert_same_model(a, b, tol):
    """Means and covariances to ``tol`` in each component's own units; precisions and log
    constants to ``tol`` times the condition number of each component's correlation matrix
    (an inverse amplifies the rounding of the matrix by it)."""
    sd = np.sqrt(np.diagonal(b.covariances, axis1=1, axis2=2))
    units = sd[:, :, None] * sd[:, None, :]
    np.testing.assert_array_equal(a.priors, b.priors)
    assert np.max(np.abs(a.means - b.means) / sd) < tol
    assert np.max(np.abs(a.covariances - b.covariances) / units) < tol
    cond = np.linalg.cond(b.covariances / units)
    assert np.all(np.max(np.abs(a.factors().precisions - b.factors().precisions) * units, axis=(1, 2))
                  < 10 * tol * cond)
    assert np.all(np.abs(a.factors().log_norm - b.factors().log_norm) < 10 * tol * cond)


BATCHES = {"a fifth": (0.5, 0.5 + TWO_PI / 5), "across phase 0": (-0.6, 0.6),
           "whole cycle": (0.0, TWO_PI), "half": (2.0, 2.0 + TWO_PI / 2),
           "a sliver": (2.0, 2.02), "far side": (3.0, 3.6)}


@needs_kernels
@pytest.mark.parametrize("D", [2, 4])
@pytest.mark.parametrize("name", list(BATCHES))
@pytest.mark.parametrize("covariance", ["seed", "shifted"])
def test_compiled_update_is_the_numpy_update(models, D, name, covariance, lanes, monkeypatch):
    model = models[D]
    X = _batch(model, *BATCHES[name])
    fast = lt.partial_update(model, X, alpha=10.0, covariance=covariance, input_marginal="seed")
    ref = _numpy_update(model, X, monkeypatch, alpha=10.0, covariance=covariance)
    assert_same_model(fast, ref, 1e-11)
    np.testing.assert_allclose(fast.predict(X[:, 0]), ref.predict(X[:, 0]), rtol=0, atol=1e-12)


@needs_kernels
def test_runs_shifted_by_a_period_go_through_the_kernel(models, monkeypatch):
    """The whole cycle and the half cycle have components that see part of the batch shifted
    by +-2 pi: the kernel's masked corrections, not a fallback."""
    seen, calls = [], []
    runs_of = partial_estep._shifted_runs

    def spy_runs(*args):
        seen.append(runs_of(*args))
        return seen[-1]

    class Spy:
        def __getattr__(self, name):
            return getattr(kernels, name)

        def moments(self, *args):
            calls.append(args[11])  # the run bounds
            return kernels.moments(*args)

    monkeypatch.setattr(partial_estep, "_shifted_runs", spy_runs)
    monkeypatch.setattr(partial_estep, "_kernels", Spy())
    model = models[2]
    lt.partial_update(model, _batch(model, 2.0, 2.0 + TWO_PI / 2), alpha=10.0,
                      input_marginal="seed")
    assert seen and seen[-1] and calls and np.any(calls[-1][:, 0] < calls[-1][:, 1])


@needs_kernels
@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(D=st.sampled_from([2, 4]), lo=st.floats(0.0, TWO_PI), width=st.floats(0.01, TWO_PI),
       offset=st.floats(-0.05, 0.05), alpha=st.sampled_from([1e-3, 0.5, 10.0, 1e4]),
       n=st.integers(1, 400), seed=st.integers(0, 3))
def test_compiled_update_matches_numpy_on_any_arc(models, monkeypatch, D, lo, width, offset,
                                                  alpha, n, seed):
    model = models[D]
    X = _batch(model, lo, lo + width, n=n, offset=offset, seed=seed)
    fast = lt.partial_update(model, X, alpha=alpha, input_marginal="seed")
    ref = _numpy_update(model, X, monkeypatch, alpha=alpha)
    assert np.all(np.isfinite(fast.covariances)) and np.all(np.isfinite(fast.factors().precisions))
    assert np.all(np.linalg.eigvalsh(fast.covariances) > 0)
    # at the seed's alpha and above, 1e-10; at small alpha the update follows a few points alone
    # and the scatter about the frame's centre loses about eps (|zbar - centre| / sd')^2 on
    # either path (partial.py: 3e-9 at alpha = 1e-6; a random run found 1.02e-10 at alpha = 1e-3
    # with 3 points)
    assert_same_model(fast, ref, 1e-10 if alpha >= 10.0 else 5e-9)


@needs_kernels
def test_compiled_model_is_a_frozen_value(models):
    model = models[2]
    # across 2 pi
    new = lt.partial_update(model, _batch(model, 5.5, 6.9), alpha=10.0, input_marginal="seed")
    assert new is not model and not new.means.flags.writeable
    assert not new.covariances.flags.writeable
    assert np.all((new.means[:, 0] >= 0) & (new.means[:, 0] < TWO_PI))
    eye = np.broadcast_to(np.eye(2), new.covariances.shape)
    np.testing.assert_allclose(new.factors().precisions @ new.covariances, eye, atol=1e-9)
    # the priors and their logs are the old model's, as on the numpy path
    assert new.priors is model.priors and new.factors().log_priors is model.factors().log_priors


@needs_kernels
def test_blend_names_the_first_bad_component():
    K, D = 3, 2
    F = 1 + D + D * (D + 1) // 2
    keep = np.arange(K, dtype=np.int64)
    G = np.tile([10.0, 0.0, 0.0, 10.0, 0.0, 10.0], (K, 1))  # unit second moments about 0
    m = np.zeros((K, D))
    mu = np.zeros((K, D))
    S = np.tile(np.eye(D), (K, 1, 1))
    outs = [np.empty((K, D)), np.empty((K, D, D)), np.empty((K, D, D)), np.empty(K)]
    assert kernels.blend(G, m, keep, K, mu, S, K, D, 10.0, 1e-6, False, *outs) == -1
    np.testing.assert_allclose(outs[2] @ outs[1], np.broadcast_to(np.eye(D), (K, D, D)),
                               atol=1e-14)
    np.testing.assert_allclose(outs[3], -0.5 * np.log(np.linalg.det(outs[1])), rtol=0,
                               atol=1e-15)
    bad = S.copy()
    bad[1] = [[1.0, 3.0], [3.0, 1.0]]  # indefinite, and kept out of the blend
    assert kernels.blend(G[:1], m[:1], keep[:1], 1, mu, bad, K, D, 10.0, 1e-6, False,
                         *outs) == 1
    nan_mean = mu.copy()
    nan_mean[2, 1] = np.nan
    assert kernels.blend(G, m, keep, K, nan_mean, S, K, D, 10.0, 1e-6, False, *outs) == K + 2
    with pytest.raises(ValueError, match=r"blend G \(K', F\)"):
        kernels.blend(G[:, :F - 1].copy(), m, keep, K, mu, S, K, D, 10.0, 1e-6, False, *outs)
    with pytest.raises(ValueError, match="keep"):
        kernels.blend(G, m, np.array([0, 1, 7]), K, mu, S, K, D, 10.0, 1e-6, False, *outs)


@needs_kernels
def test_a_bad_covariance_from_the_kernel_is_named_by_the_model(models, monkeypatch):
    """When the kernel reports a component, the update goes through GMM._new, whose error names
    it (here the kernel is made to report one it did not reject: the model is still built)."""

    class Reports:
        def __getattr__(self, name):
            return getattr(kernels, name)

        def blend(self, *args):
            kernels.blend(*args)
            return 0

    model = models[2]
    X = _batch(model, 0.5, 1.5)
    expected = lt.partial_update(model, X, alpha=10.0, input_marginal="seed")
    monkeypatch.setattr(partial_estep, "_kernels", Reports())
    got = lt.partial_update(model, X, alpha=10.0, input_marginal="seed")
    np.testing.assert_array_equal(got.covariances, expected.covariances)


@needs_kernels
def test_moments_rejects_buffers_of_the_wrong_size():
    K, D, N, q = 2, 2, 10, 0
    F = 1 + D + D * (D + 1) // 2
    prec = np.tile(np.eye(D), (K, 1, 1))
    zeros = np.zeros(K)
    args = [prec, zeros, zeros, np.ones(K), np.zeros((K, D)), np.arange(K, dtype=np.int64),
            np.zeros((1 + D, N)), K, D, q, N, np.zeros((K, 2), dtype=np.int64), np.zeros(K),
            np.zeros(K), 1e-20, np.empty((K, F))]
    # z = 0 and the means at 0: every log-term is its constant, 0, so Z = K (2^0 + 2^0)
    assert kernels.moments(*args) == (4.0, 4.0)
    bad = list(args)
    bad[13] = np.zeros(K - 1)
    with pytest.raises(ValueError, match=r"moments lift \(K,\)"):
        kernels.moments(*bad)
    bad = list(args)
    bad[6] = np.zeros((F, N))
    with pytest.raises(ValueError, match=r"moments Phi \(1 \+ D, N\)"):
        kernels.moments(*bad)
    bad = list(args)
    bad[5] = np.array([0, 5], dtype=np.int64)
    with pytest.raises(ValueError, match=r"keep\[1\] = 5 is not a component"):
        kernels.moments(*bad)
    bad = list(args)
    bad[6] = np.zeros((N, 1 + D)).T  # not C-contiguous
    with pytest.raises((ValueError, BufferError)):
        kernels.moments(*bad)


def test_a_model_of_sixteen_dimensions_takes_the_numpy_path(monkeypatch):
    """The kernels hold up to 15 dimensions; past that partial_update uses numpy, and says so by
    working (a review found it raising)."""
    rng = np.random.default_rng(0)
    s = np.sort(rng.uniform(0, TWO_PI, 2000))
    X = np.column_stack([s] + [np.sin(s + j) + 0.01 * rng.standard_normal(2000)
                               for j in range(15)])
    model = lt.GMM(6, periodic={0: TWO_PI}).fit(X)
    batch = X[(s > 1.0) & (s < 2.0)]
    new = lt.partial_update(model, batch, alpha=10.0, input_marginal="seed")
    ref = _numpy_update(model, batch, monkeypatch, alpha=10.0)
    np.testing.assert_array_equal(new.means, ref.means)
