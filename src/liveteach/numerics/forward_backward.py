"""Numerics of hidden Markov models with Gaussian-mixture emissions: emission log-densities,
forward-backward, and the posterior statistics that Baum-Welch re-estimation needs.

Everything here takes plain arrays; :mod:`liveteach.models.hmm` holds the model built on top of it.

Notation (shapes)
-----------------
``S`` states, ``M`` mixture components per state, ``D`` observation dimensions, ``T`` frames.

- ``startprob`` (S,), ``transmat`` (S, S) with ``transmat[i, j] = P(q_{t+1} = j | q_t = i)``;
- ``weights`` (S, M), ``means`` (S, M, D), ``covariances`` (S, M, D, D), exactly hmmlearn's
  ``GMMHMM`` with ``covariance_type="full"``.

Forward-backward
----------------
The recursion runs in probability space with two scalings that keep every number in range:

1. per frame, the emission log-likelihoods are shifted by their maximum over states,
   ``b_t(i) = exp(log B_t(i) - m_t)`` with ``m_t = max_i log B_t(i)``, so that ``max_i b_t(i) = 1``;
2. the classic per-frame normalisation (Rabiner 1989):
   ``alpha_t = (alpha_{t-1} A) * b_t / c_t`` with ``c_t`` the sum of the unnormalised vector,
   ``beta_t = A (b_{t+1} beta_{t+1}) / c_{t+1}``.

Then ``log p(O) = sum_t (log c_t + m_t)``, ``gamma_t = alpha_t * beta_t`` and
``sum_t xi_t = A * (alpha_{1..T-1}^T (b_{2..T} * beta_{2..T} / c_{2..T}))``. The default path
renormalises only every 16 frames (the forward vector cannot grow, see
``_forward_backward_blocked``), which halves the Python work per frame; if a block sum gets small
enough to lose precision it falls back to per-frame scaling, and if some ``c_t`` is zero (every
state the chain can reach at ``t`` has an emission more than ~700 nats below the best one) the
sequence is redone in the log domain, which is exact but slower.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.special import logsumexp

from liveteach.numerics.gaussian import cholesky_factors, differences, log_gaussian, precision_cholesky


class Emissions(NamedTuple):
    """Emission log-densities of one sequence.

    Attributes
    ----------
    log_comp : array, shape (S, M, T)
        ``log c_ik + log N(o_t; mu_ik, Sigma_ik)``.
    log_state : array, shape (T, S)
        ``log b_i(o_t) = logsumexp_k log_comp[i, k, t]``.
    diff : array, shape (S*M, T, D)
        ``o_t - mu_ik`` (components flattened state-major), reused by the covariance statistics.
    """

    log_comp: np.ndarray
    log_state: np.ndarray
    diff: np.ndarray


class Posteriors(NamedTuple):
    """Forward-backward output of one sequence.

    Attributes
    ----------
    log_likelihood : float
        ``log p(O | lambda)``.
    gamma : array, shape (T, S)
        ``gamma_i(t) = P(q_t = i | O)``; rows sum to one.
    xi_sum : array, shape (S, S)
        ``sum_{t=1}^{T-1} xi_ij(t)``, the expected number of ``i -> j`` transitions.
    """

    log_likelihood: float
    gamma: np.ndarray
    xi_sum: np.ndarray


def emission_factors(covariances: np.ndarray) -> np.ndarray:
    """Precision Cholesky factors of all components, flattened state-major.

    Parameters
    ----------
    covariances : array, shape (S, M, D, D)

    Returns
    -------
    prec_chol : array, shape (S*M, D, D)
        Upper factors with ``inv(Sigma) = P P^T`` (see :mod:`liveteach.numerics.gaussian`).

    Raises
    ------
    NotPositiveDefiniteError
        Naming the first flattened component (``state * M + mix``) that is not PD.
    """
    S, M, D, _ = covariances.shape
    return precision_cholesky(cholesky_factors(covariances.reshape(S * M, D, D),
                                               what="covariance (state*n_mix + mix)"))


def emissions(X: np.ndarray, log_weights: np.ndarray, means: np.ndarray,
              prec_chol: np.ndarray) -> Emissions:
    """Emission log-densities of all frames under all states and mixture components at once.

    One batched product over the ``S*M`` components (:func:`liveteach.numerics.gaussian.log_gaussian`).

    Parameters
    ----------
    X : array, shape (T, D)
    log_weights : array, shape (S, M)
        ``log c_ik`` (``-inf`` allowed for a zero weight).
    means : array, shape (S, M, D)
    prec_chol : array, shape (S*M, D, D), from :func:`emission_factors`

    Returns
    -------
    Emissions
    """
    S, M, D = means.shape
    diff = differences(X, means.reshape(S * M, D), {})
    with np.errstate(divide="ignore"):
        log_comp = log_gaussian(diff, prec_chol).reshape(S, M, -1) + log_weights[:, :, None]
    if M == 1:
        log_state = log_comp[:, 0, :].T.copy()
    else:
        log_state = logsumexp(log_comp, axis=1).T
    return Emissions(log_comp, log_state, diff)


def forward_backward(log_b: np.ndarray, startprob: np.ndarray, transmat: np.ndarray) -> Posteriors:
    """Posteriors of one sequence: scaled forward-backward, log domain if scaling underflows.

    Parameters
    ----------
    log_b : array, shape (T, S)
        Emission log-likelihoods ``log b_i(o_t)``.
    startprob : array, shape (S,)
    transmat : array, shape (S, S)

    Returns
    -------
    Posteriors
    """
    out = _forward_backward_blocked(log_b, startprob, transmat)
    if out is None:
        out = _forward_backward_scaled(log_b, startprob, transmat)
    if out is None:
        out = forward_backward_log(log_b, startprob, transmat)
    return out


_BLOCK = 16          # frames between renormalisations in the blocked recursion
_TINY = 1e-250       # a block sum below this may have lost precision: redo with per-frame scaling


def _forward_backward_blocked(log_b, startprob, transmat):
    """Scaled forward-backward renormalised every ``_BLOCK`` frames instead of every frame.

    With max-shifted emissions (``max_i b_t(i) = 1``) and a stochastic ``A`` the forward vector
    never grows, so it only needs rescaling when it could underflow; a block whose sum falls
    below ``_TINY`` returns ``None`` (the caller then scales every frame). ``gamma`` is normalised
    per frame and ``xi`` per frame with ``z_t = alpha_t . (A (b_{t+1} beta_{t+1}))``, so the
    scaling of ``alpha`` and ``beta`` cancels. One sequence of
    :func:`_forward_backward_blocked_batch`.
    """
    out = _forward_backward_blocked_batch([log_b], startprob, transmat)
    return None if out is None else out[0]


def forward_backward_batch(log_bs: list[np.ndarray], startprob: np.ndarray,
                           transmat: np.ndarray) -> list[Posteriors]:
    """Posteriors of several sequences at once: one Python loop over frames for all of them.

    The sequences are padded to the longest with ``log b = 0`` (``b = 1``): past its end a
    sequence's forward vector is ignored and its backward vector stays ``A 1 = 1`` (rows of ``A``
    sum to one), so padding changes nothing but rounding (relative 1e-16 per padded frame, which
    cancels in the per-frame normalisation of ``gamma`` and ``xi``). Falls back to
    :func:`forward_backward` per sequence if any block sum underflows.

    Parameters
    ----------
    log_bs : list of arrays, shape (T_d, S)
    startprob : array, shape (S,)
    transmat : array, shape (S, S)

    Returns
    -------
    list of Posteriors, one per sequence, in order
    """
    if len(log_bs) == 1:
        return [forward_backward(log_bs[0], startprob, transmat)]
    out = _forward_backward_blocked_batch(log_bs, startprob, transmat)
    if out is None:
        out = [forward_backward(lb, startprob, transmat) for lb in log_bs]
    return out


def _forward_backward_blocked_batch(log_bs, startprob, transmat):
    lengths = np.array([len(lb) for lb in log_bs])
    N, S, T = len(log_bs), transmat.shape[0], int(lengths.max())
    shifts = [lb.max(axis=1) for lb in log_bs]
    if not all(np.all(np.isfinite(sh)) for sh in shifts):
        return None
    b = np.ones((T, N, S))
    for d, (lb, sh) in enumerate(zip(log_bs, shifts)):
        b[:len(lb), d] = np.exp(lb - sh[:, None])
    last = lengths - 1
    log_scale = np.zeros(N)
    rows = list(b)
    alphas = [None] * T
    with np.errstate(divide="ignore", invalid="ignore", over="ignore", under="ignore"):
        a = startprob * rows[0]
        alphas[0] = a
        scales, ends = [], []
        for start in range(1, T, _BLOCK):
            stop = min(start + _BLOCK, T)
            for t in range(start, stop):
                a = a.dot(transmat)
                a *= rows[t]
                alphas[t] = a
            sc = a.sum(axis=1)
            a = a / sc[:, None]
            alphas[stop - 1] = a
            scales.append(sc)
            ends.append(stop - 1)
        if scales:
            scales = np.array(scales)                                   # (n_blocks, N)
            if not (np.all(scales > _TINY) and np.all(scales < np.inf)):
                return None
            # Only blocks that end inside a sequence count toward its likelihood.
            inside = np.array(ends)[:, None] <= last[None, :]
            log_scale = np.where(inside, np.log(scales), 0.0).sum(axis=0)
        alpha = np.array(alphas)                                        # (T, N, S)
        finals = alpha[last, np.arange(N)].sum(axis=1)
        if not (np.all(finals > _TINY) and np.all(finals < np.inf)):
            return None
        betas = [None] * T
        nxt = np.ones((N, S))
        betas[T - 1] = nxt
        At = transmat.T
        scales = []
        for stop in range(T - 2, -1, -_BLOCK):
            for t in range(stop, max(stop - _BLOCK, -1), -1):
                nxt = (rows[t + 1] * nxt).dot(At)
                betas[t] = nxt
            sc = nxt.max(axis=1)
            nxt = nxt / sc[:, None]
            betas[t] = nxt
            scales.append(sc)
        if scales and not (np.all(np.array(scales) > _TINY) and np.all(np.array(scales) < np.inf)):
            return None
        beta = np.array(betas)
    results = []
    for d in range(N):
        Td = lengths[d]
        al, be, bd = alpha[:Td, d], beta[:Td, d], b[:Td, d]
        gamma = al * be
        norm = gamma.sum(axis=1, keepdims=True)
        if not (np.all(norm > 0) and np.all(np.isfinite(norm))):
            return None
        gamma /= norm
        if Td > 1:
            bb = bd[1:] * be[1:]
            z = np.einsum("ti,ti->t", al[:-1], bb @ At)
            if not (np.all(z > 0) and np.all(np.isfinite(z))):
                return None
            xi_sum = transmat * ((al[:-1] / z[:, None]).T @ bb)
        else:
            xi_sum = np.zeros((S, S))
        log_lik = float(log_scale[d] + np.log(finals[d]) + shifts[d].sum())
        results.append(Posteriors(log_lik, gamma, xi_sum))
    return results


def _forward_backward_scaled(log_b, startprob, transmat):
    T, S = log_b.shape
    shift = log_b.max(axis=1)
    if not np.all(np.isfinite(shift)):
        return None
    b = np.exp(log_b - shift[:, None])
    ones = np.ones(S)
    c = np.empty(T)
    alphas = [None] * T
    # Hot loops: ndarray methods on length-S vectors (the cost of a frame: docs/decisions.md);
    # a zero or NaN scale is detected after the loop and sends the sequence to the log domain.
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        a = startprob * b[0]
        ct = a.dot(ones)
        c[0] = ct
        prev = a / ct
        alphas[0] = prev
        for t in range(1, T):
            a = prev.dot(transmat)
            a *= b[t]
            ct = a.dot(ones)
            c[t] = ct
            prev = a / ct
            alphas[t] = prev
        if not (np.all(c > 0) and np.all(np.isfinite(c))):
            return None
        bb = b / c[:, None]  # b_t / c_t, shared by beta and xi
        betas = [None] * T
        nxt = ones
        betas[T - 1] = nxt
        for t in range(T - 2, -1, -1):
            nxt = transmat.dot(bb[t + 1] * nxt)
            betas[t] = nxt
    alpha = np.array(alphas)
    beta = np.array(betas)
    if not np.all(np.isfinite(beta)):
        return None
    gamma = alpha * beta
    gamma /= gamma.sum(axis=1, keepdims=True)
    if T > 1:
        xi_sum = transmat * (alpha[:-1].T @ (bb[1:] * beta[1:]))
    else:
        xi_sum = np.zeros((S, S))
    log_lik = float(np.log(c).sum() + shift.sum())
    return Posteriors(log_lik, gamma, xi_sum)


def forward_backward_log(log_b: np.ndarray, startprob: np.ndarray,
                         transmat: np.ndarray) -> Posteriors:
    """Log-domain forward-backward (exact for any dynamic range, slower than the scaled one).

    Parameters and return as :func:`forward_backward`.
    """
    T, S = log_b.shape
    with np.errstate(divide="ignore"):
        log_A = np.log(transmat)
        log_pi = np.log(startprob)
    log_alpha = np.empty((T, S))
    log_alpha[0] = log_pi + log_b[0]
    for t in range(1, T):
        log_alpha[t] = logsumexp(log_alpha[t - 1][:, None] + log_A, axis=0) + log_b[t]
    log_beta = np.empty((T, S))
    log_beta[-1] = 0.0
    for t in range(T - 2, -1, -1):
        log_beta[t] = logsumexp(log_A + (log_b[t + 1] + log_beta[t + 1])[None, :], axis=1)
    log_lik = float(logsumexp(log_alpha[-1]))
    log_gamma = log_alpha + log_beta
    log_gamma -= logsumexp(log_gamma, axis=1, keepdims=True)
    gamma = np.exp(log_gamma)
    if T > 1:
        log_xi = (log_alpha[:-1, :, None] + log_A[None, :, :]
                  + (log_b[1:] + log_beta[1:])[:, None, :]) - log_lik
        xi_sum = np.exp(logsumexp(log_xi, axis=0))
    else:
        xi_sum = np.zeros((S, S))
    return Posteriors(log_lik, gamma, xi_sum)


def forward_log_likelihood(log_b: np.ndarray, startprob: np.ndarray,
                           transmat: np.ndarray) -> float:
    """``log p(O | lambda)`` by the forward pass only (scaled, log domain if it underflows).

    Parameters
    ----------
    log_b : array, shape (T, S)
    startprob : array, shape (S,)
    transmat : array, shape (S, S)

    Returns
    -------
    float
    """
    T, S = log_b.shape
    shift = log_b.max(axis=1)
    if np.all(np.isfinite(shift)):
        b = np.exp(log_b - shift[:, None])
        a = startprob * b[0]
        total = 0.0
        ok = True
        log = np.log
        for t in range(T):
            if t:
                a = np.dot(a, transmat)
                a *= b[t]
            ct = a.sum()
            if not ct > 0:
                ok = False
                break
            total += log(ct)
            a /= ct
        if ok:
            return float(total + shift.sum())
    with np.errstate(divide="ignore"):
        log_A = np.log(transmat)
        la = np.log(startprob) + log_b[0]
    for t in range(1, T):
        la = logsumexp(la[:, None] + log_A, axis=0) + log_b[t]
    return float(logsumexp(la))


def mixture_responsibilities(em: Emissions, gamma: np.ndarray) -> np.ndarray:
    """``gamma_ik(t) = gamma_i(t) c_ik N_ik(o_t) / b_i(o_t)``.

    Parameters
    ----------
    em : Emissions
    gamma : array, shape (T, S)

    Returns
    -------
    array, shape (S, M, T)
    """
    with np.errstate(invalid="ignore", under="ignore"):
        r = np.exp(em.log_comp - em.log_state.T[:, None, :])
    r = np.nan_to_num(r, nan=0.0)  # a component with weight 0 under an all -inf frame
    return r * gamma.T[:, None, :]
