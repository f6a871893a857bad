"""The E-step of the seed's modified EM, eq. (3), and the weighted moments of the batch that the
M-step (``partial.py``) takes from it.

Eq. (3), the responsibilities, in the log domain (DESIGN decision 3)::

    log h_ik = log pi_k + logaddexp(log N(x_i; mu_k, S_k), log N(x_i^I; mu_k^I, S_k^II)) - log Z_i

each point seen by component k as ``mu_k + wrap(x_i - mu_k)`` on periodic dimensions. The
M-step needs, for each component, ``N_k = sum_i h_ik``, ``sum_i h_ik x~_ik`` and
``sum_i h_ik x~_ik x~_ik^T`` (``x~_ik`` the point as component k sees it, in the batch's frame):
:class:`Moments`.

- ``responsibilities``: eq. (3) itself, shape (K, N), for any model (the reference);
- ``e_step_moments``: the moments the update uses. For a model with one input that holds every
  periodic dimension (the skills of the seed) it takes the one fast path, ``pruned_moments``,
  and the reference's moments (``reference_moments``) otherwise or when the fast path's check
  fails. ``tests/test_partial_pruned.py`` holds the two equal (a hypothesis property).

The fast path (``pruned_moments``). A partial demonstration covers part of the phase, and a
component far from it in phase has responsibilities there of e^-100 and less. With the batch's
phase arc ``[z0, z1]`` and ``dist_k`` the distance from component k's input mean to it, every
point of the batch has

    log c_ik <= U_k = log pi_k N(dist_k; 0, S_k^II) + log(1 + e^cpk_k)

(``c_ik`` the numerator of eq. (3); ``cpk_k`` the log peak of the component's conditional
density, the most the joint term can add to the input term). Components with ``U_k`` below the
smallest ``log Z_i`` of the batch by more than ``-log tau`` are left out of the E-step
(``Moments.keep`` lists the others) and the M-step keeps their means (``partial.py``). The same
bound lets a component skip the correction of the points it sees shifted by a period when they
are that far from it. The components are chosen against an estimate of the smallest
``log Z_i`` (the largest input term less ``_PRUNE_MARGIN``); the choice is checked after the
E-step against the exact value, and if the check fails the reference is used. With

    tau = PRUNE_EPS * alpha / (N (1 + R^2)),

``R^2 = (sum_d (max|z_d| + max|m_d|) sqrt(max_k (S_k^-1)_dd))^2`` a bound on the squared
Mahalanobis distance between any batch point and any component (``|(S^-1)_ab| <=
sqrt((S^-1)_aa (S^-1)_bb)``), a left-out component's exact weight ``w_k = N_k / (N_k + alpha)``
is below ``PRUNE_EPS / (1 + R^2)``: its exact update would move its mean by less than
``PRUNE_EPS`` standard deviations and its covariance by less than ``5 PRUNE_EPS`` in units of
``sd_i sd_j``. ``PRUNE_EPS = 1e-14`` is below the 4e-11 (alpha = 10) to which the update agrees
with an exact computation (``tests/test_partial_fast.py``). ``alpha < 1e-100`` (0 included) takes
the reference. Otherwise the fast path also takes the exps without a per-point max (checked: the
column sums must stay within 1e-20 .. 1e200) and in base 2, and divides by ``Z`` on the smaller of
the responsibilities and the features.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from liveteach.models.gmm import GMM
from liveteach.numerics.gaussian import cached_constant
from liveteach.numerics.quadratic import Design

PRUNE_EPS = 1e-14
# Margin (in log units) between the estimate of the smallest log Z_i used to choose the
# components and the exact value used to check the choice.
_PRUNE_MARGIN = 5.0
_LOG2E = 1.0 / math.log(2.0)
# the ufuncs' reductions, without the ndarray methods' wrappers (their per-call overhead)
_max, _min = np.maximum.reduce, np.minimum.reduce
_any, _all = np.logical_or.reduce, np.logical_and.reduce


class Moments(NamedTuple):
    """The batch as the E-step weighs it, for the components ``keep`` (None: all K), in the
    centred frame of the batch's :class:`~liveteach.numerics.quadratic.Design`."""

    keep: np.ndarray | None  #: (K',) int, the components the batch can reach; None: all
    S0: np.ndarray  #: (K',), ``N_k = sum_i h_ik``
    T1: np.ndarray  #: (K', D), ``sum_i h_ik z~_ik``
    T2: np.ndarray  #: (K', D, D), ``sum_i h_ik z~_ik z~_ik^T``
    m: np.ndarray  #: (K', D), the components' means in the frame (periodic: within P/2)


def responsibilities(model: GMM, design: Design, in_dims: tuple[int, ...]):
    """Eq. (3): h (K, N) (columns in the design's order, summing to one), the local means
    (K, D) and the shift masks of the design's points.

    Both terms in the log domain; ``log pi_k + logaddexp(a, b)`` is taken as the sum of the
    exps of ``log pi_k + a`` and ``log pi_k + b`` after each point's largest input term ``b``
    is subtracted: ``a - b = log N(x^O | x^I)`` is bounded above by the conditional density's
    peak, far below exp's overflow. Differences below -700 are clipped: exp stays out of the
    subnormal range and changes by less than 1e-304 relative to the largest term.
    """
    m = design.local_means(model.means)
    masks = design.shift_masks(m)
    f, r = model.factors(), model.regression(in_dims)
    joint = (f.precisions, f.log_norm, None)  # log pi_k N(x; mu_k, S_k) + const
    marg = (r.precision_in, r.log_norm_in, in_dims)  # log pi_k N(x^I; mu_k^I, S_k^II)
    K = model.n_components
    if set(model.periodic) <= set(in_dims):
        L = design.stacked_log_densities(m, [joint, marg], masks)
    else:
        L = np.vstack([design.log_densities(m, *joint, masks=masks),
                       design.log_densities(m, *marg, masks=design.shift_masks(m, in_dims))])
    L -= L[K:].max(axis=0)
    np.maximum(L, -700.0, out=L)
    np.exp(L, out=L)
    h = L[:K]
    h += L[K:]
    h /= h.sum(axis=0)
    return h, m, masks


def reference_moments(model: GMM, design: Design, in_dims: tuple[int, ...]) -> Moments:
    """The :class:`Moments` of every component from :func:`responsibilities`."""
    h, m, masks = responsibilities(model, design, in_dims)
    return Moments(None, *design.frame_moments(h @ design.Phi.T, design.run_sums(h, masks)), m)


def e_step_moments(model: GMM, X: np.ndarray, in_dims: tuple[int, ...],
                   alpha: float) -> Moments:
    """The E-step of the partial update: the :class:`Moments` of the batch X (N, D).

    The batch's frame is centred on the middle of the phase arc it covers (one periodic
    dimension) or on its mean, so that a component sees its points with small differences. The
    fast path (:func:`pruned_moments`) where it applies and its check passes, else the
    reference.
    """
    design = Design(X, model.periodic, centre_arc=True)
    if len(in_dims) == 1 and set(model.periodic) <= set(in_dims):
        res = pruned_moments(model, design, in_dims[0], alpha)
        if res is not None:
            return res
    return reference_moments(model, design, in_dims)


def pruned_moments(model: GMM, design: Design, q: int, alpha: float) -> Moments | None:
    """The :class:`Moments` of the components the batch can reach (see the module docstring),
    for a model whose periodic dimensions (at most one) are its one input ``q``, on a design
    built with ``centre_arc=True``.

    Returns None when the batch needs the reference: alpha below 1e-100 (a component with no
    responsibility would move to the mean of the batch weighted by its clipped terms), or the
    check of the choice of components, or of the range of ``Z``, failed.
    """
    if alpha < 1e-100:
        return None
    N, D = design.n, design.d
    f, r = model.factors(), model.regression((q,))
    prec_in, log_norm = r.precision_in[:, 0, 0], r.log_norm_in
    # cpk_k = log N(x^O = its mean | x^I) at its peak = log_norm_k - log_norm_in_k
    lift = np.logaddexp(0.0, f.log_norm - log_norm)
    m = design.local_means(model.means)
    Phi = design.Phi
    Phi1 = Phi[:1 + D]  # [1, z] (1 + D, N)
    z = Phi1[1 + q]
    P = design.periodic.get(q)
    sorted_q = design.sorted_dim == q
    z0, z1 = (float(z[0]), float(z[-1])) if sorted_q else (float(_min(z)), float(_max(z)))
    keep = None
    u_left = -np.inf  # the largest bound of a term left out or left unshifted
    # (the frame is centred on the batch's arc, so the local means are within half a period
    # of its centre cz: |m_q - cz| is the distance on the circle, no wrap needed)
    cz, hw = 0.5 * (z0 + z1), 0.5 * (z1 - z0)
    mq = m[:, q]
    a_q = np.abs(mq - cz)
    # A run: the points z with z - m < -P/2 (a prefix of the sorted row, seen shifted by +P)
    # or z - m >= P/2 (a suffix, -P). Once shifted they are at least dmin = P - hw - |m - cz|
    # from m; a component has a run only if dmin <= P/2.
    periodic_runs = P is not None and sorted_q
    if periodic_runs:
        dmin = (P - hw) - a_q
        run_cand = dmin <= 0.5 * P
    # R^2 = max (z - m)^T S^-1 (z - m) <= (sum_d |z_d - m_d| sqrt((S^-1)_dd))^2, as
    # |(S^-1)_ab| <= sqrt((S^-1)_aa (S^-1)_bb); |z_d - m_d| <= max|z_d| + max|m_d|
    ZT = Phi1[1:]
    ext = np.maximum(_max(ZT, axis=1), -_min(ZT, axis=1))
    ext += _max(np.abs(m), axis=0)
    prec_sqrt = np.sqrt(_max(np.diagonal(f.precisions, axis1=1, axis2=2), axis=0))
    log_tau = (math.log(PRUNE_EPS) + math.log(alpha) - math.log(N)
               - math.log1p(float(ext @ prec_sqrt) ** 2))
    dist = np.maximum(a_q - hw, 0.0)
    U = log_norm - 0.5 * prec_in * dist * dist  # the input term's largest value over the batch
    # The smallest log Z_i is about the largest input term when the components tile the
    # phase (a demonstration's phase is spread evenly): the estimate, checked below.
    log_tau_sel = float(_max(U)) - _PRUNE_MARGIN + log_tau
    U += lift  # the bound of log c_ik
    sel = U >= log_tau_sel
    if periodic_runs and _any(run_cand):
        # the bound of a run's terms; a run below the threshold is left unshifted
        u_run = (log_norm + lift) - 0.5 * prec_in * dmin * dmin
        run_cand &= sel
        skip = run_cand & (u_run < log_tau_sel)
        if _any(skip):
            u_left = float(_max(u_run[skip]))
            run_cand &= ~skip
    rows = slice(None)
    if not _all(sel):
        keep = rows = np.flatnonzero(sel)
        u_left = max(u_left, float(_max(U[~sel])))
        mq = mq[keep]
        if periodic_runs:
            run_cand = run_cand[keep]
    runs = []
    if periodic_runs and _any(run_cand):
        runs = _shifted_runs(mq, z, P, np.flatnonzero(run_cand).tolist())
    mk = m[rows]
    Kk = len(mk)
    if Kk == 0:  # (Z = 0: the check fails)
        return None
    # the 2K' log-terms: rows k the joint Gaussians, rows K' + k the input marginals (their
    # precision embedded in D x D), as coefficients of the quadratic features
    P2 = np.zeros((2 * Kk, D, D))
    P2[:Kk] = f.precisions[rows]
    P2[Kk:, q, q] = prec_in[rows]
    mk2 = np.concatenate([mk, mk])
    W = design.coefficients(mk2, P2, np.concatenate([f.log_norm[rows], log_norm[rows]]))
    masks = []
    if runs:
        s2 = np.zeros(2 * Kk)
        shifts = np.zeros((Kk, D))
        for k, sh, _ in runs:
            s2[k] = s2[Kk + k] = shifts[k, q] = sh
        masks = [(shifts, [(k, sl) for k, _, sl in runs])]
        # log-densities of the point shifted by s e_q minus the unshifted ones: linear in z,
        # with coefficients -s P[:, q] (linear) and s (P m)_q - s^2 P_qq / 2 (constant)
        delta = np.empty((2 * Kk, 1 + D))
        np.multiply(P2[:, :, q], -s2[:, None], out=delta[:, 1:])
        delta[:, 0] = s2 * (W[:, 1 + q] - 0.5 * s2 * P2[:, q, q])
        delta *= _LOG2E
    # in base 2: exp2 is faster than exp, and scaling the coefficients is free
    W *= _LOG2E
    E = W @ Phi  # rows k: log2 pi_k N(x; ...), rows Kk + k: log2 pi_k N(x^I; ...)
    for k, _, sl in runs:
        E[k::Kk, sl] += delta[k::Kk] @ Phi1[:, sl]
    # exp of the log-terms as they are, clipped at 2^-1000 (exp of a subnormal result is far
    # slower); the normalisation removes any common factor of a column, which is safe while
    # the column sums stay far from under- and overflow (checked)
    np.fmax(E, -1000.0, out=E)  # (fmax: E has no NaN, and fmax is faster than maximum)
    np.exp2(E, out=E)
    c = E[:Kk]
    c += E[Kk:]
    Z = _ones(Kk) @ c
    z_min, z_max = float(_min(Z)), float(_max(Z))
    if not (z_min > 1e-20 and z_max < 1e200) or u_left >= math.log(z_min) + log_tau:
        return None
    # h = c / Z: the division goes to the smaller of c (K', N) and Phi (F, N)
    if Kk <= len(Phi):
        c *= 1.0 / Z
        Phi_z = Phi
    else:
        Phi_z = Phi * (1.0 / Z)
    G = c @ Phi_z.T
    return Moments(keep, *design.frame_moments(G, design.run_sums(c, masks, phi=Phi_z)), mk)


def _shifted_runs(mq, z, P, cand):
    """The runs of sorted points ``z`` that components ``cand`` (phase means ``mq[k]``) see
    shifted by a period: a list of ``(k, shift, run)`` with ``run`` a slice of the points."""
    N, n = len(z), len(cand)
    mc = mq[cand]
    lohi = np.searchsorted(z, np.concatenate([mc - 0.5 * P, mc + 0.5 * P])).tolist()
    runs = []
    for r, k in enumerate(cand):
        if lohi[r] > 0:
            runs.append((k, P, slice(0, lohi[r])))
        elif lohi[n + r] < N:
            runs.append((k, -P, slice(lohi[n + r], N)))
    return runs


def _ones(n: int) -> np.ndarray:
    return cached_constant(("ones", n), lambda: np.ones(n))
