"""Forward-backward for hidden Markov models: state posteriors, expected transitions and the
log-likelihood of observation sequences, from emission log-likelihoods.

Everything here takes plain arrays and knows nothing of the emission model;
:mod:`liveteach.models.hmm` computes the emissions and builds Baum-Welch on top of it.

Notation (shapes)
-----------------
``S`` states, ``T`` frames; ``log_b`` (T, S) holds ``log b_i(o_t)``; ``startprob`` (S,),
``transmat`` (S, S) with ``transmat[i, j] = P(q_{t+1} = j | q_t = i)`` (hmmlearn's convention).

Two recursions
--------------
- :func:`forward_backward_log`, the **reference**: the recursion in the log domain (logsumexp
  per frame), exact for any dynamic range, slow. Tested against the enumeration of every state
  path and against hmmlearn (``tests/test_forward_backward.py``).
- The **scaled** recursion (:func:`forward_backward_batch`, and :func:`forward_backward` for one
  sequence), tested equal to the reference. It runs in probability space with two scalings:

  1. per frame, the emission log-likelihoods are shifted by their maximum over states,
     ``b_t(i) = exp(log B_t(i) - m_t)`` with ``m_t = max_i log B_t(i)``, so ``max_i b_t(i) = 1``
     and (``A`` being stochastic) the forward vector never grows;
  2. the forward vector is renormalised by its sum every ``block`` frames (Rabiner 1989 with
     ``block = 1``), the backward vector by its maximum; the scalings cancel in ``gamma`` and
     ``xi`` (each normalised per frame) and ``log p(O) = sum_blocks log c + log(sum alpha_T) +
     sum_t m_t``.

  Renormalising every 16 frames instead of every frame halves the Python work per frame. A
  block whose sum falls below 1e-250 may have lost precision: the sequences are then redone with
  ``block = 1``, and if one frame's sum is that small (every state the chain can reach at ``t``
  has an emission more than ~575 nats below the best one) in the log domain.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.special import logsumexp


class Posteriors(NamedTuple):
    """Forward-backward output of one sequence.

    Attributes
    ----------
    log_likelihood : float
        ``log p(O | lambda)``, nats.
    gamma : array, shape (T, S)
        ``gamma_i(t) = P(q_t = i | O)``; rows sum to one.
    xi_sum : array, shape (S, S)
        ``sum_{t=1}^{T-1} xi_ij(t)``, the expected number of ``i -> j`` transitions.
    """

    log_likelihood: float
    gamma: np.ndarray
    xi_sum: np.ndarray


_BLOCK = 16          # frames between renormalisations of the scaled recursion
_TINY = 1e-250       # a block sum below this may have lost precision: renormalise more often


def forward_backward(log_b: np.ndarray, startprob: np.ndarray, transmat: np.ndarray) -> Posteriors:
    """Posteriors of one sequence (the scaled recursion; the log domain if scaling underflows).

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
    for block in (_BLOCK, 1):
        out = _scaled([log_b], startprob, transmat, block)
        if out is not None:
            return out[0]
    return forward_backward_log(log_b, startprob, transmat)


def forward_backward_batch(log_bs: list[np.ndarray], startprob: np.ndarray,
                           transmat: np.ndarray) -> list[Posteriors]:
    """Posteriors of several sequences at once: one Python loop over frames for all of them.

    The sequences are padded to the longest with ``log b = 0`` (``b = 1``): past its end a
    sequence's forward vector is ignored and its backward vector stays ``A 1 = 1`` (rows of ``A``
    sum to one), so padding changes nothing but rounding (relative 1e-16 per padded frame, which
    cancels in the per-frame normalisation of ``gamma`` and ``xi``). If any block sum underflows,
    every sequence goes through :func:`forward_backward` on its own.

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
    out = _scaled(log_bs, startprob, transmat, _BLOCK)
    if out is None:
        out = [forward_backward(lb, startprob, transmat) for lb in log_bs]
    return out


def forward_log_likelihood(log_b: np.ndarray, startprob: np.ndarray,
                           transmat: np.ndarray) -> float:
    """``log p(O | lambda)`` by the forward pass of the scaled recursion alone (the log domain if
    it underflows).

    Parameters
    ----------
    log_b : array, shape (T, S)
    startprob : array, shape (S,)
    transmat : array, shape (S, S)

    Returns
    -------
    float, nats
    """
    for block in (_BLOCK, 1):
        out = _scaled([log_b], startprob, transmat, block, posteriors=False)
        if out is not None:
            return out[0]
    return forward_backward_log(log_b, startprob, transmat).log_likelihood


def _scaled(log_bs, startprob, transmat, block, posteriors=True):
    """The scaled recursion over a batch of sequences, renormalised every ``block`` frames.

    Returns a list of :class:`Posteriors` (of floats, the log-likelihoods, when ``posteriors``
    is False), or ``None`` if a renormalisation sum left ``(1e-250, inf)``, an emission row was
    all ``-inf``, or a ``gamma``/``xi`` normaliser was not positive and finite: the caller then
    renormalises more often or goes to the log domain. ``gamma`` is normalised per frame and
    ``xi`` per frame with ``z_t = alpha_t . (A (b_{t+1} beta_{t+1}))``, so the scaling of
    ``alpha`` and ``beta`` cancels. The hot loops use ndarray methods on (N, S) arrays.
    """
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
        for start in range(1, T, block):
            stop = min(start + block, T)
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
        if not posteriors:
            return [float(log_scale[d] + np.log(finals[d]) + shifts[d].sum()) for d in range(N)]
        betas = [None] * T
        nxt = np.ones((N, S))
        betas[T - 1] = nxt
        At = transmat.T
        scales = []
        for stop in range(T - 2, -1, -block):
            for t in range(stop, max(stop - block, -1), -1):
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


def forward_backward_log(log_b: np.ndarray, startprob: np.ndarray,
                         transmat: np.ndarray) -> Posteriors:
    """Log-domain forward-backward: the reference (exact for any dynamic range, slower).

    ``log alpha_t(j) = logsumexp_i(log alpha_{t-1}(i) + log a_ij) + log b_j(o_t)``,
    ``log beta_t(i) = logsumexp_j(log a_ij + log b_j(o_{t+1}) + log beta_{t+1}(j))``,
    ``gamma_t = alpha_t beta_t / p(O)``, ``xi_t(i, j) = alpha_t(i) a_ij b_j(o_{t+1})
    beta_{t+1}(j) / p(O)``.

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


__all__ = ["Posteriors", "forward_backward", "forward_backward_batch", "forward_log_likelihood",
           "forward_backward_log"]
