"""Tests of liveteach.numerics.forward_backward: the scaled recursion and the log-domain
reference, each against the enumeration of every state path and against hmmlearn."""
import itertools

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.special import logsumexp

from liveteach.numerics.forward_backward import (_scaled, forward_backward, forward_backward_batch,
                                                 forward_backward_log, forward_log_likelihood)

try:
    from hmmlearn import _hmmc
except ImportError:
    _hmmc = None


def _mask(S, topology):
    """Allowed transitions: left-right (i -> i, i+1), cyclic (and last -> first), ergodic."""
    mask = np.eye(S, dtype=bool)
    if topology == "ergodic":
        mask[:] = True
    else:
        mask[np.arange(S - 1), np.arange(1, S)] = True
        if topology == "cyclic":
            mask[S - 1, 0] = True
    return mask


def _chain(rng, S, topology):
    """A random transition matrix with the topology's structural zeros, and a start vector."""
    A = rng.uniform(0.1, 1.0, (S, S)) * _mask(S, topology)
    A /= A.sum(axis=1, keepdims=True)
    pi = rng.uniform(0.1, 1.0, S) if topology == "ergodic" else np.eye(S)[0]
    return pi / pi.sum(), A


def brute_force(log_b, pi, A):
    """log p(O), gamma and the xi sum by summing over every state path (S**T of them)."""
    T, S = log_b.shape
    with np.errstate(divide="ignore"):
        log_A, log_pi = np.log(A), np.log(pi)
    paths = np.array(list(itertools.product(range(S), repeat=T)))           # (S^T, T)
    lp = log_pi[paths[:, 0]] + log_b[np.arange(T), paths].sum(axis=1)
    lp += log_A[paths[:, :-1], paths[:, 1:]].sum(axis=1)
    log_lik = logsumexp(lp)
    p = np.exp(lp - log_lik)                                                 # P(path | O)
    gamma = np.zeros((T, S))
    xi = np.zeros((S, S))
    for t in range(T):
        np.add.at(gamma[t], paths[:, t], p)
        if t < T - 1:
            np.add.at(xi, (paths[:, t], paths[:, t + 1]), p)
    return log_lik, gamma, xi


def _assert_equal_posteriors(post, log_lik, gamma, xi, rtol=1e-10, atol=1e-12):
    assert post.log_likelihood == pytest.approx(log_lik, rel=rtol, abs=atol)
    np.testing.assert_allclose(post.gamma, gamma, rtol=rtol, atol=atol)
    np.testing.assert_allclose(post.xi_sum, xi, rtol=rtol, atol=atol)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), S=st.integers(1, 3), T=st.integers(1, 6),
       topology=st.sampled_from(["left-right", "cyclic", "ergodic"]),
       scale=st.sampled_from([0.1, 3.0, 40.0]))
def test_both_recursions_equal_the_enumeration_of_state_paths(seed, S, T, topology, scale):
    rng = np.random.default_rng(seed)
    pi, A = _chain(rng, S, topology)
    log_b = rng.normal(size=(T, S)) * scale
    ref = brute_force(log_b, pi, A)
    _assert_equal_posteriors(forward_backward_log(log_b, pi, A), *ref)
    _assert_equal_posteriors(forward_backward(log_b, pi, A), *ref)
    for block in (16, 1):
        fast = _scaled([log_b], pi, A, block)
        if fast is not None:
            _assert_equal_posteriors(fast[0], *ref)
    assert forward_log_likelihood(log_b, pi, A) == pytest.approx(ref[0], rel=1e-10, abs=1e-12)
    # two sequences in one batch (padding) give each its own posteriors
    other = rng.normal(size=(T + 2, S)) * scale
    posts = forward_backward_batch([log_b, other], pi, A)
    _assert_equal_posteriors(posts[0], *ref)
    if T + 2 <= 7:
        _assert_equal_posteriors(posts[1], *brute_force(other, pi, A))


@pytest.mark.skipif(_hmmc is None, reason="hmmlearn is not installed (it is in the test extra)")
@pytest.mark.parametrize("scale", [0.5, 4.0, 60.0])
def test_both_recursions_equal_hmmlearn_on_long_sequences(scale):
    """300 frames, 6 states: hmmlearn's compiled log-domain forward, backward and xi sum."""
    rng = np.random.default_rng(1)
    pi, A = _chain(rng, 6, "cyclic")
    pi = np.full(6, 1 / 6)
    log_b = rng.normal(size=(300, 6)) * scale
    log_lik, fwd = _hmmc.forward_log(pi, A, log_b)
    bwd = _hmmc.backward_log(pi, A, log_b)
    log_xi = _hmmc.compute_log_xi_sum(fwd, A, bwd, log_b)
    log_gamma = fwd + bwd
    gamma = np.exp(log_gamma - logsumexp(log_gamma, axis=1, keepdims=True))
    for post in (forward_backward_log(log_b, pi, A), forward_backward(log_b, pi, A)):
        assert post.log_likelihood == pytest.approx(log_lik, rel=1e-11)
        np.testing.assert_allclose(post.gamma, gamma, atol=1e-9)
        np.testing.assert_allclose(post.xi_sum, np.exp(log_xi), rtol=1e-7, atol=1e-9)
    assert forward_log_likelihood(log_b, pi, A) == pytest.approx(log_lik, rel=1e-11)


@pytest.mark.parametrize("scale", [0.5, 4.0, 60.0, 400.0])
def test_forward_backward_scaled_equals_log_domain(scale):
    """The scaled recursion, renormalised every 16 frames or every frame, equals the log domain
    (the reference and the last fallback)."""
    rng = np.random.default_rng(0)
    log_b = rng.normal(size=(300, 6)) * scale
    A = rng.uniform(size=(6, 6)) * _mask(6, "cyclic")
    A /= A.sum(axis=1, keepdims=True)
    pi = np.full(6, 1 / 6)
    ref = forward_backward_log(log_b, pi, A)
    candidates = [forward_backward(log_b, pi, A)]
    candidates += [out[0] for out in (_scaled([log_b], pi, A, b) for b in (16, 1)) if out]
    if scale <= 4.0:
        assert len(candidates) == 3  # the fast path itself ran, not a fallback
    for a in candidates:
        assert abs(a.log_likelihood - ref.log_likelihood) < 1e-9 * abs(ref.log_likelihood)
        np.testing.assert_allclose(a.gamma, ref.gamma, atol=1e-9)
        np.testing.assert_allclose(a.xi_sum, ref.xi_sum, rtol=1e-7, atol=1e-9)
    assert forward_log_likelihood(log_b, pi, A) == pytest.approx(ref.log_likelihood, rel=1e-11)
    # The only reachable state is 1000 nats a frame worse than an unreachable one: the scaled
    # recursion underflows (exp(-1000) = 0) at either block size and the log domain gives the
    # exact answer.
    lb = np.column_stack([np.full(20, -1000.0), np.zeros(20)])
    pi0, stay = np.array([1.0, 0.0]), np.eye(2)
    assert _scaled([lb], pi0, stay, 16) is None
    assert _scaled([lb], pi0, stay, 1) is None
    out = forward_backward(lb, pi0, stay)
    assert out.log_likelihood == pytest.approx(-20000.0, rel=1e-14)
    np.testing.assert_array_equal(out.gamma, np.tile([1.0, 0.0], (20, 1)))
    assert forward_log_likelihood(lb, pi0, stay) == pytest.approx(-20000.0, rel=1e-14)


def test_per_frame_renormalisation_rescues_a_block_that_underflows():
    """The chain leaves state 0 only with probability 1e-280 and state 0 emits 40 nats a frame
    below state 1: the forward mass falls by ~e^-40 a frame for 16 frames (e^-640 over a block,
    below 1e-250), so the recursion is redone with per-frame scaling, not in the log domain."""
    lb = np.column_stack([np.full(40, -40.0), np.zeros(40)])
    pi0, A = np.array([1.0, 0.0]), np.array([[1.0 - 1e-280, 1e-280], [0.0, 1.0]])
    assert _scaled([lb], pi0, A, 16) is None
    out = _scaled([lb], pi0, A, 1)[0]
    ref = forward_backward_log(lb, pi0, A)
    assert out.log_likelihood == pytest.approx(np.log(1e-280) - 40.0, rel=1e-14)
    assert out.log_likelihood == pytest.approx(ref.log_likelihood, rel=1e-14)
    np.testing.assert_allclose(out.gamma, ref.gamma, atol=1e-14)
    np.testing.assert_allclose(out.xi_sum, ref.xi_sum, atol=1e-12)
    assert forward_backward(lb, pi0, A).log_likelihood == out.log_likelihood
    assert forward_log_likelihood(lb, pi0, A) == out.log_likelihood


def test_forward_backward_batch_equals_one_by_one():
    rng = np.random.default_rng(4)
    A = rng.uniform(size=(5, 5)) * _mask(5, "left-right")
    A /= A.sum(axis=1, keepdims=True)
    pi = np.eye(5)[0]
    log_bs = [rng.normal(size=(n, 5)) * 3 for n in (1, 17, 16, 33, 250)]
    for lb, post in zip(log_bs, forward_backward_batch(log_bs, pi, A)):
        ref = forward_backward_log(lb, pi, A)
        assert post.log_likelihood == pytest.approx(ref.log_likelihood, rel=1e-11)
        np.testing.assert_allclose(post.gamma, ref.gamma, atol=1e-10)
        np.testing.assert_allclose(post.xi_sum, ref.xi_sum, rtol=1e-8, atol=1e-10)
