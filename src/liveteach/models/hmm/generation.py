"""Generation from an HMM (Gaussian regression over time, or the state occupancy) and the
forgetting-factor refinement built on it (SAPHARI report, sections 2 and 3).

The functions take the model's arrays (shapes as in :mod:`liveteach.models.hmm.baum_welch`);
:meth:`HMM.generate` and :meth:`HMM.refine` validate their arguments and call them.
"""
from __future__ import annotations

import numpy as np

from liveteach.models.gmm import GMM
from liveteach.numerics.gaussian import symmetrize


def occupancy(startprob: np.ndarray, transmat: np.ndarray, n_steps: int) -> np.ndarray:
    """``p_t = pi A^t`` for ``t = 0..n_steps-1``: the state distribution of each frame under the
    Markov chain alone.

    Parameters
    ----------
    startprob : array, shape (S,)
    transmat : array, shape (S, S)
    n_steps : int, >= 1

    Returns
    -------
    array, shape (n_steps, S)
    """
    p = np.empty((n_steps, len(startprob)))
    p[0] = startprob
    for t in range(1, n_steps):
        p[t] = p[t - 1] @ transmat
    return p


def state_weights(startprob: np.ndarray, transmat: np.ndarray, n_frames: int) -> np.ndarray:
    """Each state's expected share of ``n_frames`` frames,
    ``w_i = (1/n) sum_{t=0}^{n-1} (pi A^t)_i``: the prior weight of its Gaussians in the
    regression of :func:`time_regression`.

    Returns
    -------
    array, shape (S,), summing to one
    """
    w = occupancy(startprob, transmat, n_frames).mean(axis=0)
    return w / w.sum()


def span_from_time_marginals(means_t: np.ndarray, var_t: np.ndarray) -> tuple[float, float]:
    """A time span ``[min(mu_t - sqrt(3) sigma_t), max(mu_t + sqrt(3) sigma_t)]`` (seconds) for a
    model without a stored one (exact for states covering uniform time segments).

    Parameters
    ----------
    means_t, var_t : arrays, shape (S, M): the time column's means and variances
    """
    half = np.sqrt(3.0 * var_t)
    return (float(np.min(means_t - half)), float(np.max(means_t + half)))


def generation_times(span: tuple[float, float], n_samples: float | None,
                     n_steps: int | None = None, duration: float | None = None,
                     rate: float | None = None) -> np.ndarray:
    """Query times of the generation (seconds), shape (n_steps,).

    Start at ``span[0]``; ``duration`` defaults to ``span[1] - span[0]``; the number of steps is
    ``n_steps``, or ``round(duration * rate) + 1`` with ``rate`` defaulting to the
    demonstrations' mean rate ``(n_samples - 1) / (span[1] - span[0])``.

    Raises
    ------
    ValueError
        Naming the argument (``n_steps``, ``duration``, ``rate``) that is unusable, or saying that
        the model has no sampling information to default them from.
    """
    if n_steps is not None and rate is not None:
        raise ValueError("give n_steps or rate, not both")
    t0, full = span[0], span[1] - span[0]
    if duration is None:
        duration = full
    duration = float(duration)
    if not np.isfinite(duration) or duration <= 0:
        raise ValueError(f"duration must be a finite number > 0 (seconds), got {duration!r}")
    if n_steps is None:
        if rate is None:
            if not n_samples:
                raise ValueError("the model has no sampling information; pass n_steps or rate")
            if n_samples < 2:
                raise ValueError("the model's demonstrations had a single frame; pass "
                                 "n_steps or rate")
            rate = (n_samples - 1.0) / full
        rate = float(rate)
        if not np.isfinite(rate) or rate <= 0:
            raise ValueError(f"rate must be a finite number > 0 (Hz), got {rate!r}")
        n_steps = int(round(duration * rate)) + 1
    if isinstance(n_steps, bool) or int(n_steps) < 2:
        raise ValueError(f"n_steps must be an integer >= 2, got {n_steps!r}")
    return t0 + np.linspace(0.0, duration, int(n_steps))


def time_regression(tau: np.ndarray, state_w: np.ndarray, weights: np.ndarray, means: np.ndarray,
                    covariances: np.ndarray, time_dim: int, reg_covar: float,
                    return_cov: bool = False):
    """Gaussian regression of the other columns on the time column (DESIGN decision 9).

    Every component ``(i, k)`` is a joint Gaussian over time ``t`` and the outputs ``x``; at each
    query ``t``::

        h_ik(t) = w_i c_ik N(t; mu_ik^t, s_ik^tt) / sum_jl w_j c_jl N(t; mu_jl^t, s_jl^tt)
        m_ik(t) = mu_ik^x + Sigma_ik^xt / s_ik^tt (t - mu_ik^t)
        x(t)    = sum_ik h_ik(t) m_ik(t)
        Cov(t)  = sum_ik h_ik(t) (Sigma_ik^xx - Sigma_ik^xt Sigma_ik^tx / s_ik^tt
                                  + m_ik m_ik^T) - x x^T

    computed as GMR (:meth:`liveteach.models.gmm.GMM.predict`) of a GMM with priors
    ``w_i c_ik``; components with prior zero drop out.

    Parameters
    ----------
    tau : array, shape (n,), the query values of the time column (model space)
    state_w : array, shape (S,), the state weights ``w_i`` (:func:`state_weights`)
    weights, means, covariances : the model's (S, M), (S, M, D), (S, M, D, D)
    time_dim : int
    reg_covar : float, the regressor GMM's (not added here)
    return_cov : bool

    Returns
    -------
    x : array, shape (n, D - 1), the non-time columns in order
    cov : array, shape (n, D - 1, D - 1), if ``return_cov``
    """
    S, M, D = means.shape
    priors = (state_w[:, None] * weights).reshape(-1)
    keep = priors > 0
    regressor = GMM.from_params(priors[keep] / priors[keep].sum(),
                                means.reshape(S * M, D)[keep],
                                covariances.reshape(S * M, D, D)[keep],
                                reg_covar=reg_covar)
    return regressor.predict(tau, in_dims=(time_dim,), return_cov=return_cov)


def occupancy_regression(p: np.ndarray, weights: np.ndarray, means: np.ndarray,
                         covariances: np.ndarray, return_cov: bool = False):
    """The mixture mean (and covariance) of each frame under state occupancies ``p``:
    ``x(t) = sum_ik p_t(i) c_ik mu_ik``, for a model without a time column.

    Parameters
    ----------
    p : array, shape (n, S), e.g. :func:`occupancy`
    weights, means, covariances : the model's (S, M), (S, M, D), (S, M, D, D)
    return_cov : bool

    Returns
    -------
    X : array, shape (n, D)
    cov : array, shape (n, D, D), if ``return_cov``
    """
    n = len(p)
    D = means.shape[2]
    h = (p[:, :, None] * weights[None]).reshape(n, -1)                     # (n, SM)
    mu = means.reshape(-1, D)
    X = h @ mu
    if not return_cov:
        return X
    second = np.einsum("nk,kde->nde", h, covariances.reshape(-1, D, D)
                       + mu[:, :, None] * mu[:, None, :])
    return X, symmetrize(second - X[:, :, None] * X[:, None, :])


def refine(model, new_demo: np.ndarray, eta: float, align: str):
    """Incremental refinement with a forgetting factor (report, section 3; DESIGN decision 10).

    One weighted Baum-Welch step (:meth:`HMM.weighted_em_step`, the report's five update
    equations) over two sequences: ``new_demo`` with weight ``eta`` and the trajectory the
    current model generates (:meth:`HMM.generate` with its defaults: the demonstrations' mean
    duration and rate) with weight ``1 - eta``. No old data is kept; the generated trajectory
    stands for everything learned so far.

    Parameters
    ----------
    model : HMM, fitted
    new_demo : array, shape (T, D), validated, in the demonstrations' space (time in seconds)
    eta : float in (0, 1]
    align : {"joint", "time"}, the E-step of the weighted step

    Returns
    -------
    HMM, a new model
    """
    generated = model.generate()
    return model.weighted_em_step([new_demo, generated], [eta, 1.0 - eta], align=align)


__all__ = ["occupancy", "state_weights", "span_from_time_marginals", "generation_times",
           "time_regression", "occupancy_regression", "refine"]
