"""Baum-Welch for an HMM with Gaussian-mixture emissions, as pure functions of arrays.

The estimator :class:`liveteach.models.hmm.HMM` is a thin layer over these (scikit-learn's
pattern: ``GaussianMixture._m_step`` over ``_estimate_gaussian_parameters``): it validates its
input, keeps the parameters, and runs the loop; everything computed lives here.

One Baum-Welch iteration is::

    ems = [emissions(X, log_weights, means, prec_chol) for X in sequences]   # B_i(o_t)
    stats, log_lik = e_step(ems, seq_weights, startprob, transmat)          # gamma, xi sums
    params = m_step(stats, *old_params, reg_covar)                           # the SAPHARI update

with :func:`time_emissions` in between for the time-aligned E-step, and :func:`k_bins` as the
initialisation of ``fit``.

Shapes: ``S`` states, ``M`` Gaussians per state, ``D`` observation dimensions, ``T`` frames;
``startprob`` (S,), ``transmat`` (S, S), ``weights`` (S, M), ``means`` (S, M, D),
``covariances`` (S, M, D, D): exactly hmmlearn's ``GMMHMM(covariance_type="full")``. Components
flattened to ``S*M`` are state-major (``state * M + mix``).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.special import logsumexp

from liveteach.numerics.forward_backward import forward_backward_batch
from liveteach.numerics.gaussian import (LOG_2PI, cholesky_factors, differences, log_gaussian,
                                         precision_cholesky, symmetrize)

#: share of all weighted frames below which a state or component counts as not visited
VISIT_FLOOR = 1e-10


# ------------------------------------------------------------------ emissions
class Emissions(NamedTuple):
    """Emission log-densities of one sequence.

    Attributes
    ----------
    log_comp : array, shape (S, M, T)
        ``log c_ik + log N(o_t; mu_ik, Sigma_ik)``.
    log_state : array, shape (T, S)
        ``log B_i(o_t) = logsumexp_k log_comp[i, k, t]`` (the report's ``B_j(o)``, section 2).
    diff : array, shape (S*M, T, D)
        ``o_t - mu_ik``, reused by the covariance statistics.
    """

    log_comp: np.ndarray
    log_state: np.ndarray
    diff: np.ndarray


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
    """Emission log-densities ``B_i(o) = sum_k c_ik N(o; mu_ik, Sigma_ik)`` of all frames under
    all states and components, as one batched product over the ``S*M`` components.

    Parameters
    ----------
    X : array, shape (T, D)
    log_weights : array, shape (S, M)
        ``log c_ik`` (``-inf`` for a zero weight).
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


def time_emissions(X: np.ndarray, em: Emissions, log_weights: np.ndarray, means: np.ndarray,
                   covariances: np.ndarray, time_dim: int) -> Emissions:
    """The emissions of the time column alone, ``sum_k c_ik N(t; mu_ik^t, s_ik^tt)``: the
    observation model of the time-aligned E-step (``align="time"``).

    ``log_comp`` and ``log_state`` are replaced by the time marginals' values; ``diff`` (all D
    columns) is kept from ``em``, for the statistics of every column.

    Parameters
    ----------
    X : array, shape (T, D)
    em : Emissions of ``X`` (:func:`emissions`)
    log_weights : array, shape (S, M)
    means : array, shape (S, M, D)
    covariances : array, shape (S, M, D, D)
    time_dim : int, the time column

    Returns
    -------
    Emissions
    """
    M = means.shape[1]
    td = time_dim
    var = covariances[:, :, td, td]
    dt = X[None, None, :, td] - means[:, :, td, None]                      # (S, M, T)
    log_comp = (log_weights - 0.5 * (LOG_2PI + np.log(var)))[:, :, None] \
        - 0.5 * dt ** 2 / var[:, :, None]
    log_state = (log_comp[:, 0, :] if M == 1 else logsumexp(log_comp, axis=1)).T
    return em._replace(log_comp=log_comp, log_state=np.ascontiguousarray(log_state))


def mixture_responsibilities(em: Emissions, gamma: np.ndarray) -> np.ndarray:
    """``gamma_ik(t) = gamma_i(t) c_ik N_ik(o_t) / B_i(o_t)``.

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


# ------------------------------------------------------------------ E-step
class Statistics(NamedTuple):
    """Weighted sufficient statistics of the SAPHARI re-estimation (sums over sequences ``d``
    with weights ``w^d`` and their frames ``t``).

    Attributes
    ----------
    start : array, shape (S,)
        ``sum_d w^d gamma_i^d(1)``.
    trans : array, shape (S, S)
        ``sum_d w^d sum_{t<T_d} xi_ij^d(t)``.
    n : array, shape (S*M,)
        ``N_ik = sum_d w^d sum_t gamma_ik^d(t)``.
    delta : array, shape (S*M, D)
        ``sum_d w^d sum_t gamma_ik^d(t) (o^d(t) - mu_ik)``, about the current means.
    scatter : array, shape (S*M, D, D)
        ``sum_d w^d sum_t gamma_ik^d(t) (o^d(t) - mu_ik)(o^d(t) - mu_ik)^T``.
    """

    start: np.ndarray
    trans: np.ndarray
    n: np.ndarray
    delta: np.ndarray
    scatter: np.ndarray


def e_step(ems: list[Emissions], seq_weights, startprob: np.ndarray,
           transmat: np.ndarray) -> tuple[Statistics, float]:
    """Forward-backward on every sequence, and the weighted statistics of the M-step.

    Parameters
    ----------
    ems : list of Emissions, one per sequence (all of the same S, M, D)
    seq_weights : array-like, shape (len(ems),)
        ``w^d``; give only sequences with a non-zero weight.
    startprob : array, shape (S,)
    transmat : array, shape (S, S)

    Returns
    -------
    stats : Statistics
    log_likelihood : float
        ``sum_d w^d log p(O^d | lambda)``, nats.
    """
    S, M, _ = ems[0].log_comp.shape
    D = ems[0].diff.shape[2]
    st = Statistics(start=np.zeros(S), trans=np.zeros((S, S)), n=np.zeros(S * M),
                    delta=np.zeros((S * M, D)), scatter=np.zeros((S * M, D, D)))
    total = 0.0
    posts = forward_backward_batch([em.log_state for em in ems], startprob, transmat)
    for wd, em, post in zip(seq_weights, ems, posts):
        total += wd * post.log_likelihood
        r = (wd * mixture_responsibilities(em, post.gamma)).reshape(S * M, -1)  # (SM, T)
        st.start[...] += wd * post.gamma[0]
        st.trans[...] += wd * post.xi_sum
        st.n[...] += r.sum(axis=1)
        st.delta[...] += np.einsum("kt,ktd->kd", r, em.diff)
        st.scatter[...] += np.matmul(np.swapaxes(em.diff * r[:, :, None], 1, 2), em.diff)
    return st, total


# ------------------------------------------------------------------ M-step
def m_step(stats: Statistics, startprob: np.ndarray, transmat: np.ndarray, weights: np.ndarray,
           means: np.ndarray, covariances: np.ndarray,
           reg_covar: float) -> tuple[np.ndarray, ...]:
    """The SAPHARI re-estimation (report, section 3) from weighted statistics::

        pi_i'     = start_i / sum_j start_j
        A_ij'     = trans_ij / sum_j trans_ij
        c_ik'     = N_ik / sum_k N_ik
        mu_ik'    = mu_ik + delta_ik / N_ik
        Sigma_ik' = scatter_ik / N_ik + reg_covar I

    The covariance is centred on the **old** means ``mu_ik``, as the report writes it (and as
    hmmlearn's GMMHMM accumulates it): the ML scatter about the new mean plus
    ``(mu_ik' - mu_ik)(mu_ik' - mu_ik)^T``. Zeros of the old ``startprob`` and ``transmat`` stay
    zero (the topology). A row of ``A``, a state's weights, or a component whose statistics are
    below ``VISIT_FLOOR`` of the total weighted frame count keep their old values: dividing by
    near-subnormal sums would return noise, not an estimate.

    Parameters
    ----------
    stats : Statistics, from :func:`e_step` under the old parameters
    startprob, transmat, weights, means, covariances : the old parameters
    reg_covar : float, >= 0, added to every new covariance's diagonal

    Returns
    -------
    (startprob, transmat, weights, means, covariances), new arrays of the old shapes
    """
    S, M, D = means.shape
    floor = VISIT_FLOOR * stats.n.sum()
    start = np.where(startprob == 0, 0.0, stats.start)
    pi = start / start.sum()
    trans = np.where(transmat == 0, 0.0, stats.trans)
    rows = trans.sum(axis=1, keepdims=True)
    A = np.where(rows > floor, trans / np.where(rows > floor, rows, 1.0), transmat)
    n = stats.n.reshape(S, M)
    n_state = n.sum(axis=1, keepdims=True)
    c = np.where(n_state > floor, n / np.where(n_state > floor, n_state, 1.0), weights)
    n_flat = stats.n
    seen = n_flat > floor
    safe = np.where(seen, n_flat, 1.0)
    mu = means.reshape(S * M, D) + np.where(seen[:, None], stats.delta / safe[:, None], 0.0)
    cov = symmetrize(stats.scatter / safe[:, None, None])
    cov[:, np.arange(D), np.arange(D)] += reg_covar
    cov = np.where(seen[:, None, None], cov, covariances.reshape(S * M, D, D))
    return pi, A, c, mu.reshape(S, M, D), cov.reshape(S, M, D, D)


# ------------------------------------------------------------------ initialisation
def k_bins(sequences: list[np.ndarray], n_states: int, n_mix: int, topology: str,
           reg_covar: float) -> tuple[np.ndarray, ...]:
    """The deterministic K-bins initialisation of ``HMM.fit``.

    Every sequence is cut into ``n_states`` consecutive segments of (nearly) equal length, each
    segment into ``n_mix`` consecutive sub-segments; component ``(i, k)`` starts from the mean
    and covariance (+ ``reg_covar I``) of its sub-segments pooled over the sequences (the whole
    state's frames if it has none), ``c_ik`` from their share of the state's frames, and ``A``
    from the mean segment length ``d_i``: ``a_ii = 1 - 1/max(d_i, 2)``, the rest to ``i+1``
    (left-right, cyclic; ergodic: 90 % to ``i+1 mod S`` and 10 % spread over the others).
    ``pi`` starts in state 0 (left-right: exactly; otherwise with one pseudo-count spread over
    all states, so that no start is a structural zero).

    Parameters
    ----------
    sequences : list of arrays, shape (T_d, D), T_d >= n_states
    n_states, n_mix : int
    topology : {"left-right", "cyclic", "ergodic"}
    reg_covar : float

    Returns
    -------
    (startprob, transmat, weights, means, covariances)
    """
    S, M, D = n_states, n_mix, sequences[0].shape[1]
    chunks = [[[] for _ in range(M)] for _ in range(S)]
    seg_len = np.zeros(S)
    for X in sequences:
        for i, seg in enumerate(np.array_split(np.arange(len(X)), S)):
            seg_len[i] += len(seg) / len(sequences)
            for k, sub in enumerate(np.array_split(seg, M)):
                if len(sub):
                    chunks[i][k].append(X[sub])
    weights = np.zeros((S, M))
    means = np.zeros((S, M, D))
    cov = np.zeros((S, M, D, D))
    eye = np.eye(D)
    for i in range(S):
        state_pts = np.concatenate([c for ck in chunks[i] for c in ck])
        for k in range(M):
            pts = np.concatenate(chunks[i][k]) if chunks[i][k] else state_pts
            weights[i, k] = len(pts) if chunks[i][k] else 1.0
            means[i, k] = pts.mean(axis=0)
            dev = pts - means[i, k]
            cov[i, k] = symmetrize(dev.T @ dev / len(pts)) + reg_covar * eye
    weights /= weights.sum(axis=1, keepdims=True)
    stay = 1.0 - 1.0 / np.maximum(seg_len, 2.0)
    A = np.diag(stay)
    if topology == "left-right":
        A[np.arange(S - 1), np.arange(1, S)] = 1.0 - stay[:-1]
        A[S - 1, S - 1] = 1.0
    elif topology == "cyclic":
        if S > 1:
            A[np.arange(S), (np.arange(S) + 1) % S] = 1.0 - stay
        else:
            A[0, 0] = 1.0
    else:
        if S == 1:
            A[0, 0] = 1.0
        elif S == 2:
            A[[0, 1], [1, 0]] = 1.0 - stay
        else:
            for i in range(S):
                others = [j for j in range(S) if j != i]
                A[i, others] = 0.1 * (1.0 - stay[i]) / (S - 2)
                A[i, (i + 1) % S] = 0.9 * (1.0 - stay[i])
    A /= A.sum(axis=1, keepdims=True)
    pi = np.zeros(S)
    pi[0] = 1.0
    if topology != "left-right":
        pi = (len(sequences) * pi + np.full(S, 1.0 / S)) / (len(sequences) + 1)
    return pi, A, weights, means, cov


__all__ = ["VISIT_FLOOR", "Emissions", "emission_factors", "emissions", "time_emissions",
           "mixture_responsibilities", "Statistics", "e_step", "m_step", "k_bins"]
