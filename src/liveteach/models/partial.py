"""Updating a GMM from a partial demonstration: the teleoperation paper's modified EM and the two
baselines a user would compare it with.

``partial_update`` is the seed's method (section III.C), one iteration per mini batch:

E-step, eq. (3) (``partial_estep.py``: the responsibilities and the batch's weighted moments)::

    h_ik = pi_k (N(x_i; mu_k, S_k) + N(x_i^I; mu_k^I, S_k^II)) / sum_l (...)

with the two pdfs of different dimension added exactly as written. The second term, the pdf of the
input (phase) alone, keeps a point that is far from every component in the output assigned to the
components nearest in phase, instead of letting all pdfs underflow.

M-step (DESIGN decision 4; ``_blend``), means and covariances only, priors unchanged::

    mu_k'  = (sum_i h_ik x_i + alpha mu_k) / (sum_i h_ik + alpha)
    S_k'   = (sum_i h_ik (x_i - mu_k')(x_i - mu_k')^T + alpha S_k) / (sum_i h_ik + alpha) + eps I

periodic values are seen as ``mu_k + wrap(x_i - mu_k)`` and periodic means are wrapped back.

Three variants (``input_marginal``). ``"seed"`` is the M-step above exactly as the seed writes it
(the paper's method and ``OnlineLearner``'s default; the experiments pass ``"local"``). With the seed's alpha = 10
and batches of 3000 points it moves every entry of a mean, the phase included, so a component whose
phase extent straddles the border of the corrected region is dragged into it, and the replay
changes by centimetres elsewhere in the skill. ``"keep"`` keeps each component's phase marginal
and takes only its seed-updated regression, so a batch cannot drag a component along the phase;
but a component only partly covered then has its line refitted to the covered part and
extrapolated over the rest. ``"local"``, the default, keeps the phase marginals too and weighs the
batch against the component's own data outside the batch's input range (see ``_local_blend``):
the component's line is fitted to the new data where there is new data and to its old line
elsewhere. ``tests/test_partial_locality.py`` measures the three (the numbers are in the README).
Under every variant a component the batch does not reach (no responsibility, left out by the
E-step's pruning, or an update from the data below ``PRUNE_EPS``) keeps its mean exactly; under
``"seed"`` its covariance gets the M-step's ``eps I``, under ``"local"`` and ``"keep"`` it comes
out exactly as it was.

The blend is computed from each component's weighted batch mean and covariance, a sum of positive
semi-definite terms (no cancellation for batches far from the model) that is exactly symmetric.
Against an exact log-domain computation with explicit wrapped differences
(``tests/test_partial_fast.py``, ``tests/test_partial_pruned.py``; how the bound was found:
``docs/decisions.md``, "partial: accuracy"): 4e-11 or better in each component's own units at the
seed's alpha = 10, far batches included. The scatter is formed about the batch frame's centre and
loses about eps (|zbar - centre| / sd')^2, so at small alpha, where the update follows the batch
alone, the covariance error grows: 4e-10 at alpha = 0.5, 3e-9 at alpha = 1e-6.

Baselines: ``refit_update`` (a new fit to samples of the old model plus the new data) and
``direct_update`` (Calinon & Billard 2007, the "direct update" with accumulated responsibilities).
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from scipy.special import ndtr

from liveteach.models import partial_estep
from liveteach.models.gmm import GMM, regression_coefficients
from liveteach.numerics.convergence import ConvergenceMonitor
from liveteach.numerics.gaussian import (cached_constant, check_finite_2d, normalize_log_weights,
                                         symmetrize)
from liveteach.numerics.quadratic import Design
from liveteach.numerics.validation import check_int, check_real

COVARIANCE_BLENDS = ("seed", "shifted")
#: the names of ``partial_update``'s ``input_marginal``; ``"update"`` (the seed's formula's name
#: before the default became ``"keep"``) is still accepted as an alias of ``"seed"``
INPUT_MARGINALS = ("local", "keep", "seed")
#: the default variant, here and in the experiments and teaching sessions that learn with it:
#: the local correction (the paper's formula moves the rest of the skill; docs/reliability.md)
INPUT_MARGINAL = "local"
_INPUT_MARGINAL_ALIASES = {"update": "seed"}


def _check_alpha(alpha) -> float:
    return check_real("alpha", alpha, min=0)


def _check_batch(model: GMM, X_batch, name: str = "X_batch") -> np.ndarray:
    X = np.asarray(X_batch, dtype=float)
    if X.ndim == 2 and X.shape[0] == 0:
        raise ValueError(f"{name} is empty: a batch needs at least one sample")
    return check_finite_2d(X, name, n_cols=model.n_dims)


def modified_responsibilities(model: GMM, X_batch, in_dims: Sequence[int] = (0,)) -> np.ndarray:
    """Responsibilities of the modified E-step, seed eq. (3).

    Parameters
    ----------
    model : GMM
    X_batch : array, shape (N, D)
    in_dims : sequence of int
        Input dimensions (the phase) whose marginal pdf is added to the joint pdf.

    Returns
    -------
    h : array, shape (N, K), rows summing to one.
    """
    X = _check_batch(model, X_batch)
    in_dims = tuple(int(d) for d in in_dims)
    model.regression(in_dims)  # (checks in_dims)
    design = Design(X, model.periodic)
    return design.unsort(partial_estep.responsibilities(model, design, in_dims)[0]).T


def partial_update(model: GMM, X_batch, alpha: float = 10.0, in_dims: Sequence[int] = (0,),
                   reg_covar: float | None = None, covariance: str = "seed",
                   input_marginal: str = INPUT_MARGINAL) -> GMM:
    """One iteration of the seed's modified EM on a mini batch of a partial demonstration.

    Parameters
    ----------
    model : GMM
        The model in use; not modified.
    X_batch : array, shape (N, D)
        New samples (phase in the input dimensions, positions in the others), N >= 1.
    alpha : float
        Weight of the old parameters, >= 0 (the seed uses 10). ``alpha -> inf`` leaves the model
        unchanged; ``alpha = 0`` is a plain M-step on the batch.
    in_dims : sequence of int
        Input dimensions whose marginal pdf enters the E-step (the phase: ``(0,)``).
    reg_covar : float, optional
        The ``eps`` added to every covariance; default the model's ``reg_covar``.
    covariance : {"seed", "shifted"}
        ``"seed"`` (default) blends the old covariance as the seed writes it; ``"shifted"`` also
        adds the shift of the mean, ``alpha (mu_k - mu_k')(mu_k - mu_k')^T``, so that the blend is
        the covariance of the pooled old and new statistics.
    input_marginal : {"local", "keep", "seed"}
        ``"seed"`` (the seed's formula, the paper's method) updates every entry of the means and
        covariances; ``"update"``, its name before the default changed, is an alias of it.
        ``"keep"`` (an option beyond the seed) keeps each component's input marginal
        ``(mu_k^I, S_k^II)``, for the reason the seed keeps the priors: a partial demonstration
        says where the motion goes over part of the phase, not how the components divide the
        phase. The seed-updated regression of each component is kept exactly: with
        ``A' = S'^OI (S'^II)^-1`` and ``C' = S'^OO - A' S'^II A'^T`` from the seed's update, the
        new component is ``mu^O = mu'^O + A' (mu^I - mu'^I)``, ``S^OI = A' S^II``,
        ``S^OO = C' + A' S^II A'^T`` (positive definite by construction). ``"local"`` (default,
        one input dimension) does the same from a blend that also pools, for each component, its
        own data outside the batch's input range (``_local_blend``), so that a correction of
        part of the input changes what the model does there and not elsewhere. Under
        ``"local"`` and ``"keep"`` a component the batch does not reach comes out exactly as
        it was (not with the regression of ``S + eps I``, which would flatten its slope by
        ``eps / S^II`` at every update): one with no responsibility, one the pruning leaves out
        (``partial_estep``), or one whose update from the data, ``w_k (D + tr(S_k^-1 C_k) +
        d_k^T S_k^-1 d_k)`` with ``w_k = N_k / (N_k + alpha)``, ``C_k`` and ``d_k`` the
        covariance and the offset from ``mu_k`` of the batch as it weighs it, is below
        ``PRUNE_EPS`` (1e-14: a change below that in its own standard deviations).

    Returns
    -------
    GMM
        A new model with the same priors.
    """
    alpha = _check_alpha(alpha)
    if covariance not in COVARIANCE_BLENDS:
        raise ValueError(f"covariance must be one of {COVARIANCE_BLENDS}, got {covariance!r}")
    eps = model.reg_covar if reg_covar is None else check_real("reg_covar", reg_covar, min=0)
    if isinstance(input_marginal, str):
        input_marginal = _INPUT_MARGINAL_ALIASES.get(input_marginal, input_marginal)
    if input_marginal not in INPUT_MARGINALS:
        raise ValueError(f"input_marginal must be one of {INPUT_MARGINALS} ('update' is an "
                         f"alias of 'seed'), got {input_marginal!r}")
    local = input_marginal in ("keep", "local")
    if input_marginal == "local" and len(in_dims) != 1:
        raise ValueError(f"input_marginal='local' needs one input dimension, got in_dims="
                         f"{tuple(in_dims)}: use input_marginal='keep' for several inputs")
    X = _check_batch(model, X_batch)
    in_dims = tuple(int(d) for d in in_dims)
    model.regression(in_dims)  # (checks in_dims)
    # E-step, eq. (3): the batch's weighted moments, for the components it can reach
    mom = partial_estep.e_step_moments(model, X, in_dims, alpha)
    # M-step: the seed's blend, or the local variant's
    if input_marginal == "local":
        means, cov, moved = _local_blend(model, *mom, X, in_dims[0], alpha, eps, covariance)
    else:
        means, cov, moved = _blend(model, *mom, alpha, eps, covariance, local)
    if local:
        mu_old, S_old = model.means, model.covariances
        if np.all(moved):
            means, cov = _keep_input_marginal(mu_old, S_old, means, cov, in_dims)
        else:  # the unreached components come out as they were
            means_m, cov_m = _keep_input_marginal(mu_old[moved], S_old[moved], means[moved],
                                                  cov[moved], in_dims)
            means, cov = mu_old.copy(), S_old.copy()
            means[moved], cov[moved] = means_m, cov_m
    return model.updated(means, cov)


def _blend(model: GMM, keep, S0, T1, T2, m, alpha: float, eps: float, covariance: str,
           find_moved: bool = False):
    """The seed's M-step from the frame moments of the components ``keep`` (None: all).

    S0 (K',), T1 (K', D), T2 (K', D, D): sums of h_ik, h_ik z~_ik and h_ik z~_ik z~_ik^T with
    z~_ik the centred point as component k sees it (periodic values within half a period of its
    local mean m_k, shape (K', D)). The components not in ``keep`` keep their means, and their
    covariances get ``eps I``. Returns new means (K, D), covariances (K, D, D), the latter
    exactly symmetric: every term is (i, j)-symmetric elementwise, and, with ``find_moved``, a
    mask (K,) of the components the batch reaches (``partial_update``'s ``"keep"``: not left
    out, ``N_k > 0`` and an update from the data of at least ``PRUNE_EPS`` in the component's
    own units), else None.
    """
    D = m.shape[1]
    denom = S0 + alpha
    empty = None
    if S0.min() > 0:
        S0s = S0
    else:
        # A component with N_k = 0 (its responsibilities underflow to exactly 0) divides by 1:
        # T1 = T2 = 0 give zbar = 0 and C = 0, and
        # with w_k = 0, r_k = 1 the blend below is exactly mu_k and S_k + eps I, the M-step at
        # N_k = 0 (0 / 0 here was the NaN of issue 14).
        none = S0 <= 0
        S0s = np.where(none, 1.0, S0)
        if alpha <= 0:  # alpha = 0 as well: 0 / 0 in the M-step; keeps its parameters
            empty = none
            denom = np.where(empty, 1.0, denom)
    # The batch as component k weighs it: mean zbar_k and covariance C_k (about zbar_k, so
    # that no large terms cancel when the batch is far from the component). Then
    # mu_k' - mu_k = w_k (zbar_k - m_k) with w_k = N_k / (N_k + alpha), and
    # sum_i h_ik (x_i - mu_k')(x_i - mu_k')^T = N_k C_k + N_k (zbar_k - mu_k')(zbar_k - mu_k')^T
    # with zbar_k - mu_k' = (1 - w_k)(zbar_k - m_k): every term of the blend is a PSD sum,
    #   S_k' = w_k C_k + w_k r_k^2 d_k d_k^T + r_k S_k + eps I,  C_k = T2_k / N_k - zbar zbar^T
    # with d_k = zbar_k - m_k and r_k = 1 - w_k. Each product below is taken as v_i v_j or
    # with a scalar, so the result is exactly symmetric. (Per unit weight, then times w_k: a
    # subnormal N_k with alpha = 0 divides by itself, never by 0 or into infinity.)
    zbar = T1 / S0s[:, None]
    C = T2 / S0s[:, None, None]
    C -= zbar[:, :, None] * zbar[:, None, :]
    w = S0 / denom
    r = alpha / denom  # 1 - w_k
    d = zbar - m
    moved = None
    if find_moved:
        # w_k (D + tr(S_k^-1 C_k) + d_k^T S_k^-1 d_k) bounds the change of the mean (in
        # standard deviations) and of the covariance (whitened) that the data make
        P = model.factors().precisions
        P = P if keep is None else P[keep]
        effect = np.einsum("kab,kab->k", P, C)
        effect += np.einsum("ka,kab,kb->k", d, P, d)
        effect += D
        effect *= w
        # (NaN, from a batch that overflows, counts as moved: the result then fails the check)
        moved_k = ~(effect < partial_estep.PRUNE_EPS)
        moved_k &= ~(S0 <= 0)
        if keep is None:
            moved = moved_k
        else:
            moved = np.zeros(model.n_components, dtype=bool)
            moved[keep] = moved_k
    C *= w[:, None, None]
    shift = w[:, None] * d
    # "shifted" also adds alpha shift shift^T / (N_k + alpha) = r w^2 d d^T
    d *= (np.sqrt(w * r * (r + w)) if covariance == "shifted" else r * np.sqrt(w))[:, None]
    C += d[:, :, None] * d[:, None, :]
    eps_eye = eps * _eye(D)
    mu, old = model.means, model.covariances
    if keep is None:
        C += r[:, None, None] * old
        C += eps_eye
        means = mu + shift
        if empty is not None and np.any(empty):
            C[empty] = old[empty]
            means[empty] = mu[empty]
        return means, C, moved
    C += r[:, None, None] * old[keep]
    C += eps_eye
    cov = old + eps_eye
    cov[keep] = C
    means = mu.copy()
    means[keep] += shift
    return means, cov, moved


def _local_blend(model: GMM, keep, S0, T1, T2, m, X, q: int, alpha: float, eps: float,
                 covariance: str):
    """The local variant's M-step (``input_marginal="local"``) from the frame moments of the
    components ``keep`` (None: all), before the input marginals are put back.

    A batch covers part of the input, ``[lo_k, hi_k]`` as component k sees it (its wrapped view
    on a periodic input). The correction replaces what the old model says there, not what it
    says elsewhere, so each component pools three groups of data (about its mean ``mu_k``):

    - the old parameters, weight ``alpha`` (the seed's prior): mean 0, covariance ``S_k``;
    - the old component's own data outside ``[lo_k, hi_k]``: the Gaussian truncated to the two
      tails of its input, in closed form (truncated-normal moments of the input, the
      component's regression ``x^O = mu^O + A (x^I - mu^I) + e``, ``e ~ N(0, S^O|I)``, for the
      outputs), weighted as the batch would have weighed it had it covered that part too:
      ``W_k = N_k P_out,k / P_in,k`` with ``P_in,k`` the component's input mass in
      ``[lo_k, hi_k]`` and ``N_k = sum_i h_ik``;
    - the batch: weight ``N_k``, its weighted mean and covariance.

    A component the batch covers fully (``P_out = 0``) takes the seed's update; one it barely
    covers keeps its parameters; one it covers in part gets a line fitted to the new data where
    there is new data and to its old line elsewhere, instead of the new data's line
    extrapolated over its whole extent. Returns means (K, D), covariances (K, D, D) (exactly
    symmetric) and the mask (K,) of the components the batch reaches.
    """
    K, D = model.n_components, model.n_dims
    mu_all, S_all = model.means, model.covariances
    rows = np.arange(K) if keep is None else np.asarray(keep)
    mu, S = mu_all[rows], S_all[rows]
    # (a NaN, from a batch that overflows, counts as reached: the result then fails the model's
    # checks instead of passing as unchanged)
    reached = ~(S0 <= 0)
    S0s = np.where(reached, S0, 1.0)
    zbar = T1 / S0s[:, None]
    C = T2 / S0s[:, None, None]
    C -= zbar[:, :, None] * zbar[:, None, :]
    dz = zbar - m  # the batch's mean as the component weighs it, about mu_k
    # the batch's input extent in each component's view (wrapped about its mean if periodic)
    dq = X[None, :, q] - mu[:, q, None]
    P = model.periodic.get(q)
    if P is not None:
        dq -= P * np.rint(dq / P)
    sd = np.sqrt(S[:, q, q])
    a, b = dq.min(axis=1) / sd, dq.max(axis=1) / sd
    pa, pb = ndtr(a), ndtr(-b)  # the input mass below and above the batch
    p_in = np.where(a > 0, ndtr(-a) - pb, np.where(b < 0, ndtr(b) - pa, 1.0 - pa - pb))
    phi_a, phi_b = np.exp(-0.5 * a * a) / _SQRT_2PI, np.exp(-0.5 * b * b) / _SQRT_2PI
    p_out = pa + pb
    reached &= ~(p_in <= 0)
    # a component whose own update from the batch is below PRUNE_EPS in its own units (the bound
    # of ``_blend``, with the seed's weight, larger than this one's) is not moved: it comes out
    # exactly as it was, as under "keep"
    Pk = model.factors().precisions[rows]
    w_seed = np.where(reached, S0 / (S0 + alpha), 0.0)
    effect = np.einsum("kab,kab->k", Pk, C) + np.einsum("ka,kab,kb->k", dz, Pk, dz) + D
    reached &= ~(w_seed * effect < partial_estep.PRUNE_EPS)
    ratio = np.where(reached, S0 / np.where(p_in > 0, p_in, 1.0), 0.0)
    W = ratio * p_out
    # tails of the standardised input: sum of x phi(x) and of x^2 phi(x) over them
    e1 = sd * (phi_b - phi_a)
    e2 = S[:, q, q] * (p_out - a * phi_a + b * phi_b)
    has_out = W > 0
    mass = np.where(has_out, p_out, 1.0)
    E1, E2 = e1 / mass, e2 / mass  # per unit outside mass
    # each component's regression on the input, as GMR has it: slopes (K', O), conditional
    # covariances (K', O, O)
    t = model.regression((q,))
    o = np.array(t.out_dims)
    A, Cc = t.slope[rows, :, 0], t.cond_cov[rows]
    mo = np.zeros((len(rows), D))
    mo[:, q] = E1
    mo[:, o] = A * E1[:, None]
    var_in = E2 - E1 * E1  # variance of the truncated input about its own mean
    Cout = np.zeros((len(rows), D, D))
    Cout[:, q, q] = var_in
    Cout[:, o, q] = A * var_in[:, None]
    Cout[:, q, o] = Cout[:, o, q]
    Cout[:, o[:, None], o[None, :]] = Cc + A[:, :, None] * A[:, None, :] * var_in[:, None, None]
    Wt = alpha + W + np.where(reached, S0, 0.0)
    Wt = np.where(reached, Wt, 1.0)
    wp, wo, wb = alpha / Wt, W / Wt, np.where(reached, S0, 0.0) / Wt
    dstar = wo[:, None] * mo + wb[:, None] * dz
    cov = wp[:, None, None] * S + wo[:, None, None] * Cout + wb[:, None, None] * C
    spread = [(wo, mo), (wb, dz)]  # each group's mean about the pooled one
    if covariance == "shifted":
        spread.append((wp, np.zeros_like(dz)))
    for wg, mg in spread:
        e = mg - dstar
        cov += wg[:, None, None] * (e[:, :, None] * e[:, None, :])
    cov = symmetrize(cov) + eps * _eye(D)
    means, covs = mu_all.copy(), S_all.copy()
    means[rows[reached]] = mu[reached] + dstar[reached]
    covs[rows[reached]] = cov[reached]
    moved = np.zeros(K, dtype=bool)
    moved[rows[reached]] = True
    return means, covs, moved


_SQRT_2PI = math.sqrt(2.0 * math.pi)


def _eye(D: int) -> np.ndarray:
    return cached_constant(("eye", D), lambda: np.eye(D))


def _keep_input_marginal(mu_old, S_old, mu_new, S_new, in_dims):
    """Components with the old input marginals and the new conditional regressions.

    With ``A' = S'^OI (S'^II)^-1`` and ``C' = S'^OO - A' S'^IO`` of the new component
    (:func:`~liveteach.models.gmm.regression_coefficients`, GMR's conditioning) and the old
    input marginal ``(mu^I, S^II)``: ``mu^O = mu'^O + A' (mu^I - mu'^I)``, ``S^OI = A' S^II``,
    ``S^OO = C' + A' S^II A'^T`` (positive definite by construction). Arrays (K, D), (K, D, D).
    """
    D = mu_old.shape[1]
    i = np.array(in_dims)
    o = np.array([d for d in range(D) if d not in in_dims])
    A, C, _ = regression_coefficients(S_new, in_dims)  # (K, O, I), (K, O, O)
    Sii = S_old[:, i[:, None], i[None, :]]
    mu = mu_new.copy()
    # periodic inputs: the old minus the new input mean is a small (unwrapped) difference
    mu[:, o] = mu_new[:, o] + np.einsum("koi,ki->ko", A, mu_old[:, i] - mu_new[:, i])
    mu[:, i] = mu_old[:, i]
    S = np.empty_like(S_new)
    S[:, i[:, None], i[None, :]] = Sii
    Soi = A @ Sii
    S[:, o[:, None], i[None, :]] = Soi
    S[:, i[:, None], o[None, :]] = np.swapaxes(Soi, 1, 2)
    S[:, o[:, None], o[None, :]] = C + A @ Sii @ np.swapaxes(A, 1, 2)
    return mu, symmetrize(S)


def refit_update(model: GMM, X_batch, n_samples: int | None = None, random_state=0,
                 **fit_kwargs) -> GMM:
    """Baseline: a full refit on samples of the old model plus the new data.

    Parameters
    ----------
    model : GMM
    X_batch : array, shape (N, D)
    n_samples : int, optional
        Samples drawn from the old model; default ``model.n_samples_`` (or N if unknown).
    random_state : int or Generator
        Seed for the samples.
    **fit_kwargs : passed to the new :class:`GMM` (tol, max_iter, init, ...).

    Returns
    -------
    GMM
        A new model fitted by standard EM, with ``n_iter_`` and ``converged_`` set.
    """
    X = _check_batch(model, X_batch)
    n = int(n_samples if n_samples is not None else (model.n_samples_ or len(X)))
    old = model.sample(n, random_state=random_state) if n > 0 else np.empty((0, model.n_dims))
    kwargs = dict(periodic=model.periodic, reg_covar=model.reg_covar, tol=model.tol,
                  max_iter=model.max_iter, random_state=random_state)
    kwargs.update(fit_kwargs)
    return GMM(model.n_components, **kwargs).fit(np.vstack([old, X]))


def direct_update(model: GMM, X_batch, n_old: int | None = None, tol: float | None = None,
                  max_iter: int = 100) -> GMM:
    """Baseline: Calinon & Billard's direct update with accumulated responsibilities.

    The old data are summarised by ``E_k = n_old * pi_k`` and the old parameters; EM then runs on
    the new data only, the M-step pooling old and new statistics::

        E_k'   = E_k + sum_i h_ik
        pi_k'  = E_k' / (n_old + N)
        mu_k'  = (E_k mu_k + sum_i h_ik x_i) / E_k'
        S_k'   = (E_k (S_k + (mu_k - mu_k')(mu_k - mu_k')^T)
                  + sum_i h_ik (x_i - mu_k')(x_i - mu_k')^T) / E_k' + reg_covar I

    with standard responsibilities on the new data, iterated until the mean log-likelihood of the
    new data changes by less than ``tol``.

    Parameters
    ----------
    model : GMM
    X_batch : array, shape (N, D)
    n_old : int, optional
        Number of samples the old model summarises; default ``model.n_samples_`` (must be > 0).
    tol : float, optional (default: the model's tol)
    max_iter : int

    Returns
    -------
    GMM, with ``n_iter_`` set to the iterations run.
    """
    X = _check_batch(model, X_batch)
    n_old = int(n_old if n_old is not None else model.n_samples_)
    if n_old <= 0:
        raise ValueError("direct_update needs n_old > 0: the number of samples the model summarises")
    tol = model.tol if tol is None else check_real("tol", tol, min=0, finite=False)
    max_iter = check_int("max_iter", max_iter, min=0)
    E_old = n_old * model.priors
    mu_old, S_old = model.means, model.covariances
    D = model.n_dims
    design = Design(X, model.periodic)
    m_old = design.local_means(mu_old)
    masks_old = design.shift_masks(m_old)
    cur = model
    monitor = ConvergenceMonitor(tol, max_iter)
    while monitor.running:
        # the standard E-step on the new data, from the current model's factors
        f = cur.factors()
        m_cur = design.local_means(cur.means)
        log_w = design.log_densities(m_cur, f.precisions, f.log_norm,
                                     masks=design.shift_masks(m_cur))
        resp, log_z = normalize_log_weights(log_w, axis=0)
        if monitor.report(float(np.mean(log_z))):
            break
        # Statistics relative to the old means (wrapped), so periodic data pool correctly.
        S0, S1, S2 = design.moments(resp, m_old, masks_old)
        E_new = E_old + S0
        shift = S1 / E_new[:, None]  # mu' - mu_old
        scatter = (S2 - shift[:, :, None] * S1[:, None, :] - S1[:, :, None] * shift[:, None, :]
                   + S0[:, None, None] * shift[:, :, None] * shift[:, None, :])
        old_part = E_old[:, None, None] * (S_old + shift[:, :, None] * shift[:, None, :])
        cov = symmetrize((scatter + old_part) / E_new[:, None, None])
        cov[:, np.arange(D), np.arange(D)] += model.reg_covar
        priors = E_new / E_new.sum()
        cur = model.updated(mu_old + shift, cov, priors)
    if cur is model:  # no M-step ran (max_iter <= 0): a new model all the same, never the input
        cur = model.updated(model.means, model.covariances, model.priors)
    cur.n_samples_ = n_old + len(X)
    cur.n_iter_ = monitor.iter
    return cur


__all__ = ["partial_update", "modified_responsibilities", "refit_update", "direct_update",
           "COVARIANCE_BLENDS", "INPUT_MARGINALS"]
