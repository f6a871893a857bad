"""The E-step of the seed's modified EM (eq. (3)) as the partial update computes it.

``partial.py`` holds the update and its M-step; this module the responsibilities and their
weighted moments, three ways:

- ``_modified_e_step``: the responsibilities themselves, shape (K, N), for any model (the
  general path, and ``modified_responsibilities``);
- ``_modified_e_moments``: their moments over every component, without forming the
  responsibilities (see its docstring);
- ``_pruned_e_moments``: the same moments for the components the batch can reach, the default
  for a model whose one input is its only periodic dimension (or with no periodic dimension);
  ``_pruned_e_features`` its feature sums, which ``partial_update`` blends, with the E-step's
  tail in ``_kernels.moments`` (``_kernel_moments``) where the compiled kernels are built.

Pruning (``_pruned_e_moments``). A partial demonstration covers part of the phase, and a
component far from it in phase has responsibilities there of e^-100 and less. With the batch's
phase arc ``[z0, z1]`` and ``dist_k`` the distance from component k's input mean to it, every
point of the batch has

    log c_ik <= U_k = log pi_k N(dist_k; 0, S_k^II) + log(1 + e^cpk_k)

(``c_ik`` the numerator of eq. (3); ``cpk_k`` the log peak of the component's conditional
density, the most the joint term can add to the input term). Components with ``U_k`` below the
smallest ``log Z_i`` of the batch by more than ``-log tau`` are left out of the E-step and keep
their parameters (their covariance still gets ``eps I``, as the M-step writes it). The same
bound lets a component skip the correction of the points it sees shifted by a period when they
are that far from it. The components are chosen against an estimate of the smallest ``log Z_i``
(the largest input term less ``_PRUNE_MARGIN``); the choice is checked after the E-step against
the exact value, and if the check fails the update takes the unpruned path. With

    tau = PRUNE_EPS * alpha / (N (1 + R^2)),

``R^2 = (sum_d (max|z_d| + max|m_d|) sqrt(max_k (S_k^-1)_dd))^2`` a bound on the squared
Mahalanobis distance between any batch point and any component (``|(S^-1)_ab| <=
sqrt((S^-1)_aa (S^-1)_bb)``), a left-out component's exact weight ``w_k = N_k / (N_k + alpha)``
is below ``PRUNE_EPS / (1 + R^2)``: its exact update would move its mean by less than
``PRUNE_EPS`` standard deviations and its covariance by less than ``5 PRUNE_EPS`` in units of
``sd_i sd_j``. ``PRUNE_EPS = 1e-14`` is below the 4e-11 (alpha = 10) to which the update agrees
with an exact computation (see ``partial.py``); the pruned update agrees with the unpruned one to
1e-12 in ``tests/test_partial_pruned.py`` (at small alpha the M-step's own rounding dominates).
``alpha < 1e-100`` (0 included) takes the unpruned path. The compiled kernel (``_kernels.c``)
applies the same bound point by point as well: in a vector of points where a kept component's
``c_ik <= (its input term) e^lift_k`` is below ``tau`` times the sum of the input terms (a lower
bound of ``Z_i``) on every point, its joint term is not formed and ``c_ik`` is 0 there; a kept
component left out of every point keeps its parameters, as a pruned one does.

Speed (``make bench``, ``benchmarks/results.md``): the exps are taken in base 2 (``exp2`` is
faster than ``exp`` here; the coefficients are scaled instead), the joint and input exps are
added before normalising, and the division by ``Z`` goes to the smaller of the responsibilities
and the features.
"""
from __future__ import annotations

import functools
import math

import numpy as np

from liveteach.models.gmm import GMM
from liveteach.numerics.gaussian import LOG_2PI, cached_constant
from liveteach.numerics.quadratic import Design, _pairs

try:  # the compiled kernels (setup.py); without them, numpy does the same work
    from liveteach.models import _kernels
except ImportError:
    _kernels = None

PRUNE_EPS = 1e-14
# the ufuncs' reductions, without the ndarray-method wrappers (a microsecond each on a path of
# a few hundred microseconds)
_max, _min, _sum = np.maximum.reduce, np.minimum.reduce, np.add.reduce
_any, _all = np.logical_or.reduce, np.logical_and.reduce
_LOG2E = 1.0 / math.log(2.0)
# Margin (in log units) between the estimate of the smallest log Z_i used to choose the
# components and the exact value used to check the choice.
_PRUNE_MARGIN = 5.0


def _modified_e_step(model: GMM, design: Design, in_dims: tuple[int, ...]):
    """h (K, N), local means (K, D) and shift masks of the seed's eq. (3)."""
    m = design.local_means(model.means)
    masks = design.shift_masks(m)
    t = model._gmr_terms(in_dims)
    # t["log_norm"] holds log pi_k + log det(S_II)^(-1/2) - I/2 log(2 pi): log pi_k N(x^I; ...).
    joint = (model._precisions, model._log_const, None)
    marg = (t["prec_in"], t["log_norm"], in_dims)
    K = model.n_components
    if set(model.periodic) <= set(in_dims):
        L = design.stacked_log_densities(m, [joint, marg], masks)
    else:
        L = np.vstack([design.log_densities(m, *joint, masks=masks),
                       design.log_densities(m, *marg, masks=design.shift_masks(m, in_dims))])
    # log pi_k + logaddexp(a, b) == logaddexp(log pi_k + a, log pi_k + b). Normalising by the
    # per-sample max of the input terms b alone is safe: a - b = log N(x^O | x^I) is bounded
    # above by the conditional density's peak, far below exp's overflow. Differences below
    # -700 are clipped: exp stays out of the subnormal range (far slower) and changes by
    # less than 1e-304 relative to the largest term.
    L -= L[K:].max(axis=0)
    np.maximum(L, -700.0, out=L)
    np.exp(L, out=L)
    h = L[:K]
    h += L[K:]
    h /= h.sum(axis=0)
    return h, m, masks


def _stacked_terms(model: GMM, in_dims: tuple[int, ...]):
    """Per-model constants of the stacked log-densities of eq. (3), cached on the model.

    Rows k: the joint Gaussians; rows K + k: the input marginals with their precision embedded
    in D x D (zeros outside the inputs). Returns precisions (2K, D, D), constants (2K,) and the
    quadratic-feature columns of the coefficients (2K, F) (the rest is filled per batch).
    """
    if len(in_dims) == 1:  # the same terms, made directly (and shared with the pruned path)
        return _scalar_input_terms(model, in_dims[0])[:3]
    key = ("modified_e_step", in_dims)
    terms = model._gmr_cache.get(key)
    if terms is None:
        K, D = model.n_components, model.n_dims
        t = model._gmr_terms(in_dims)
        i = np.array(in_dims)
        P2 = np.zeros((2 * K, D, D))
        P2[:K] = model._precisions
        P2[K:, i[:, None], i[None, :]] = t["prec_in"]
        const = np.concatenate([model._log_const, t["log_norm"]])
        pairs = [(a, b) for a in range(D) for b in range(a, D)]
        iu = np.array(pairs).T
        Wq = np.zeros((2 * K, 1 + D + len(pairs)))
        Wq[:, 1 + D:] = P2[:, iu[0], iu[1]] * np.where(iu[0] == iu[1], -0.5, -1.0)
        terms = (P2, const, Wq)
        model._gmr_cache[key] = terms
    return terms


def _modified_e_moments(model: GMM, design: Design, in_dims: tuple[int, ...], alpha: float):
    """Frame moments (see ``Design.frame_moments``) of the responsibilities of eq. (3).

    The same numbers as from ``_modified_e_step`` (to rounding) in
    fewer passes over (K, N) arrays, for models whose periodic dimensions (at most one) are all
    inputs:

    - the two sets of log-densities come from one product with coefficients whose quadratic part
      is cached on the model; for the points a component sees shifted by +-P (a run of the
      sorted batch) the shift changes only the constant and linear coefficients, so each run
      gets one small correction product;
    - the normalisation ``h = c / Z`` is applied to the F feature rows (``c @ (Phi / Z)^T``)
      instead of the K rows of ``c``.

    Returns
    -------
    S0 (K,), T1 (K, D), T2 (K, D, D), m (K, D) local means
    """
    K, N, D = model.n_components, design.n, design.d
    P2, const, Wq = _stacked_terms(model, in_dims)
    m = design.local_means(model.means)
    m2 = np.concatenate([m, m])
    Lm = np.matmul(P2, m2[:, :, None])[:, :, 0]
    W = Wq.copy()
    W[:, 0] = const - 0.5 * np.einsum("ki,ki->k", m2, Lm)
    W[:, 1:1 + D] = Lm
    Phi = design.Phi
    masks, delta = [], None
    if design.sorted_dim is not None:
        p = design.sorted_dim
        P = design.periodic[p]
        mp = m[:, p]
        # z - m < -P/2 (a prefix of the sorted column): shift +P; z - m >= P/2 (a suffix): -P
        lohi = np.searchsorted(Phi[1 + p], np.concatenate([mp - 0.5 * P, mp + 0.5 * P]),
                               side="left").tolist()
        runs, sp = [], [0.0] * K
        for k in range(K):
            if lohi[k] > 0:
                runs.append((k, slice(0, lohi[k])))
                sp[k] = P
            elif lohi[K + k] < N:
                runs.append((k, slice(lohi[K + k], N)))
                sp[k] = -P
        if runs:
            shifts = np.zeros((K, D))
            shifts[:, p] = sp
            masks = [(shifts, runs)]
            # log-densities of the point shifted by s e_p minus the unshifted ones: linear in z,
            # with coefficients -s P[:, p] (linear) and s (P m)_p - s^2 P_pp / 2 (constant)
            delta = _shift_delta(P2, Lm, np.concatenate([shifts[:, p], shifts[:, p]]), p)

    def log_terms():
        E = W @ Phi  # rows k: log pi_k N(x; ...), rows K + k: log pi_k N(x^I; ...)
        Phi1 = Phi[:1 + D]
        for k, sel in runs if masks else ():
            E[k::K, sel] += delta[k::K] @ Phi1[:, sel]
        return E

    # exp of the log-terms as they are, clipped at -700 so that exp stays out of the subnormal
    # range (far slower): the normalisation below removes any common factor of a column.
    # That is safe when every column's sum is far from under- and overflow, the usual case
    # (the input terms of the components nearest in phase are near their peaks), and the
    # terms clipped are then below e^-650 relative to their column's sum. Otherwise (a batch
    # far in phase from every component), and with alpha = 0, where a component with no
    # responsibility moves to the mean of the batch weighted by its clipped terms, each
    # column is first shifted by the max of its input terms, as in _modified_e_step.
    E = log_terms() if alpha >= 1e-100 else None
    if E is not None:
        np.maximum(E, -700.0, out=E)
        np.exp(E, out=E)
        c = E[:K]
        c += E[K:]
        Z = c.sum(axis=0)
    if E is None or not (Z.min() > 1e-20 and Z.max() < 1e200):
        E = log_terms()
        E -= E[K:].max(axis=0)
        np.maximum(E, -700.0, out=E)
        np.exp(E, out=E)
        c = E[:K]
        c += E[K:]
        Z = c.sum(axis=0)
    Phi_z = Phi / Z
    G = c @ Phi_z.T
    return (*design.frame_moments(G, design.run_sums(c, masks, phi=Phi_z)), m)


def _input_bounds(model: GMM, q: int):
    """Per-model constants of the pruning bound for the one input q, cached on the model.

    Returns a tuple

    - log_norm (K,): ``log pi_k N(0; 0, S_k^qq)``; prec_in (K,): ``1 / S_k^qq``;
      half_prec (K,): ``1 / (2 S_k^qq)``;
    - lift (K,): ``log(1 + e^cpk_k)``, cpk_k the log peak of the conditional density;
    - prec_sqrt (D,): ``sqrt(max_k (S_k^-1)_dd)``, for the Mahalanobis bound.
    """
    key = ("input bounds", q)
    terms = model._gmr_cache.get(key)
    if terms is None:
        var = model._params[2][:, q, q]
        prec_in = 1.0 / var
        log_norm = model._log_priors - 0.5 * (np.log(var) + LOG_2PI)
        # cpk_k = log N(x^O = its mean | x^I) at its peak = log_const_k - log_norm_k
        lift = np.logaddexp(0.0, model._log_const - log_norm)
        diag = np.diagonal(model._precisions, axis1=1, axis2=2)
        terms = (log_norm, prec_in, 0.5 * prec_in, lift, np.sqrt(diag.max(axis=0)))
        model._gmr_cache[key] = terms
    return terms


def _scalar_input_terms(model: GMM, q: int):
    """Per-model constants of the numpy E-step for the one input q, cached on the model.

    The same stacked terms as ``_stacked_terms(model, (q,))``, computed directly from the
    input variances, and those of ``_input_bounds``. Returns a tuple

    - P2 (2K, D, D): precisions of the joint Gaussians, then of the input marginals embedded in
      D x D (only entry (q, q) non-zero);
    - const (2K,): ``log pi_k + log det(2 pi S)^(-1/2)`` of each;
    - Wq (2K, F): the quadratic-feature columns of the coefficients (the rest is per batch);
    - log_norm, half_prec, lift, prec_sqrt: as ``_input_bounds``.
    """
    key = ("pruned_e_step", q)
    terms = model._gmr_cache.get(key)
    if terms is None:
        K, D = model.n_components, model.n_dims
        log_norm, prec_in, half_prec, lift, prec_sqrt = _input_bounds(model, q)
        P2 = np.zeros((2 * K, D, D))
        P2[:K] = model._precisions
        P2[K:, q, q] = prec_in
        const = np.concatenate([model._log_const, log_norm])
        _, (iu0, iu1), factor, _ = _pairs(D)
        Wq = np.zeros((2 * K, 1 + D + len(iu0)))
        Wq[:, 1 + D:] = P2[:, iu0, iu1] * factor
        terms = (P2, const, Wq, log_norm, half_prec, lift, prec_sqrt)
        model._gmr_cache[key] = terms
    return terms


def _pruned_e_moments(model: GMM, design: Design, q: int, alpha: float):
    """Frame moments of eq. (3)'s responsibilities for the components the batch reaches.

    For a model whose periodic dimensions (at most one) are all the input ``q``, on a design
    built with ``centre_arc=True``. Same numbers as ``_modified_e_moments`` for the components
    kept (to rounding and to ``PRUNE_EPS``, see the module docstring); ``_modified_e_moments``
    itself when the pruning's check fails.

    Returns
    -------
    keep : array of int (K',), the components kept, or None for all
    S0 (K',), T1 (K', D), T2 (K', D, D), m (K', D) local means of the kept components
    """
    res = _pruned_e_features(model, design, q, alpha)
    if res is None:
        S0, T1, T2, m = _modified_e_moments(model, design, (q,), alpha)
        return None, S0, T1, T2, m
    keep, G, mk = res
    S0, S1, S2 = design.frame_moments(G, ())
    return keep, S0, S1, S2, mk


def _pruned_e_features(model: GMM, design: Design, q: int, alpha: float, kernels=None):
    """The pruned E-step's feature sums: ``G = (c / Z) @ Phi^T`` over the kept components.

    ``c`` (K', N) is the sum of the exps of the joint and the input terms, each component seeing
    the points shifted into its period. Done by ``_kernels.moments`` in one pass when given
    ``kernels``, else as numpy products and ufuncs on (2K', N) arrays.

    Returns
    -------
    (keep, G, m), or None when the batch needs the unpruned path (alpha below 1e-100, or the
    check of the choice of components failed):

    keep : array of int (K',), the components kept, or None for all
    G : array (K', F), feature sums of the points as each component sees them
    m : array (K', D), local means of the kept components
    """
    if alpha < 1e-100:
        # alpha = 0 (or as good as): a component with no responsibility would move to the mean
        # of the batch weighted by its clipped terms; the unpruned path shifts each column
        return None
    K, N, D = model.n_components, design.n, design.d
    log_norm, prec_in, half_prec, lift, prec_sqrt = _input_bounds(model, q)
    m = design.local_means(model._params[1])
    # the kernel forms the quadratic features itself
    Phi = design.Phi if kernels is None else design.linear_features
    z = Phi[1 + q]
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
    ZT = Phi[1:1 + D]
    ext = np.maximum(_max(ZT, axis=1), -_min(ZT, axis=1))  # reductions only, no |Z| pass
    ext += _max(np.abs(m), axis=0)
    log_tau = (math.log(PRUNE_EPS) + math.log(alpha) - math.log(N)
               - math.log1p(float(ext @ prec_sqrt) ** 2))
    dist = a_q - hw
    np.maximum(dist, 0.0, out=dist)
    dist *= dist
    dist *= half_prec
    U = log_norm - dist  # the input term's largest value over the batch
    # The smallest log Z_i is about the largest input term when the components tile the
    # phase (a demonstration's phase is spread evenly): the estimate, checked below.
    log_tau_sel = float(_max(U)) - _PRUNE_MARGIN + log_tau
    U += lift  # the bound of log c_ik
    sel = U >= log_tau_sel
    if periodic_runs and _any(run_cand):
        # the bound of a run's terms; a run below the threshold is left unshifted
        dmin *= dmin
        dmin *= half_prec
        u_run = (log_norm + lift) - dmin
        run_cand &= sel
        skip = run_cand & (u_run < log_tau_sel)
        if _any(skip):
            u_left = float(_max(u_run[skip]))
            run_cand &= ~skip
    if not _all(sel):
        keep = np.flatnonzero(sel)
        u_left = max(u_left, float(_max(U[~sel])))
        mq = mq[keep]
        if periodic_runs:
            run_cand = run_cand[keep]
    runs = []
    if periodic_runs and _any(run_cand):
        runs = _shifted_runs(mq, z, P, np.flatnonzero(run_cand).tolist())
    if kernels is not None:
        return _kernel_moments(kernels, model, design, q, m, keep, runs, prec_in, log_norm,
                               lift, u_left, log_tau)
    P2, const, Wq = _scalar_input_terms(model, q)[:3]
    if keep is None:
        Kk, rows = K, slice(None)
        mk2 = np.concatenate([m, m])
        W = Wq.copy()
    else:
        Kk = len(keep)
        rows = np.concatenate([keep, keep])
        mk2 = m[rows]
        rows[Kk:] += K
        W = Wq[rows]
    P2k = P2[rows]
    Lm = np.matmul(P2k, mk2[:, :, None])[:, :, 0]
    W[:, 0] = const[rows] - 0.5 * _sum(mk2 * Lm, axis=1)
    W[:, 1:1 + D] = Lm
    mk = mk2[:Kk]
    # in base 2: exp2 is faster than exp (decisions.md), and scaling the coefficients is free
    W *= _LOG2E
    E = W @ Phi  # rows k: log2 pi_k N(x; ...), rows Kk + k: log2 pi_k N(x^I; ...)
    if runs:
        s2 = np.zeros(2 * Kk)
        for k, sh, _ in runs:
            s2[k] = s2[Kk + k] = sh
        delta = _shift_delta(P2k, Lm, s2, q)
        delta *= _LOG2E
        Phi1 = Phi[:1 + D]
        for k, _, sl in runs:
            E[k::Kk, sl] += delta[k::Kk] @ Phi1[:, sl]
    # exp of the log-terms as they are, clipped at 2^-1000 (exp of a subnormal result is far
    # slower); the normalisation removes any common factor of a column, which is safe while
    # the column sums stay far from under- and overflow (checked; else the unpruned path,
    # which shifts each column first).
    np.fmax(E, -1000.0, out=E)  # (fmax: E has no NaN, and fmax is faster than maximum)
    np.exp2(E, out=E)
    c = E[:Kk]
    c += E[Kk:]
    Z = _ones(Kk) @ c
    z_min, z_max = float(_min(Z)), float(_max(Z))
    if not (z_min > 1e-20 and z_max < 1e200) or u_left >= math.log(z_min) + log_tau:
        return None
    # h = c / Z: the division goes to the smaller of c (K', N) and Phi (F, N)
    if Kk <= len(Phi):  # (in place: no new array when they are the same size)
        c *= 1.0 / Z
        Phi_z = Phi
    else:
        Phi_z = Phi * (1.0 / Z)
    G = c @ Phi_z.T
    if runs:
        # feature sums of z + s e_q instead of z over the shifted runs: add the difference,
        # linear in the sums of [1, z] over the run (one cached matrix per shift; cheaper here
        # than Design.frame_moments' correction of the moments, for the one or two runs of a
        # partial batch)
        Phiz1 = Phi_z[:1 + D]
        for k, sh, sl in runs:
            G[k] += _shift_matrix(D, q, sh) @ (Phiz1[:, sl] @ c[k, sl])
    return keep, G, mk


def _kernel_moments(kernels, model: GMM, design: Design, q: int, m, keep, runs, prec_in,
                    log_norm, lift, u_left: float, log_tau: float):
    """The tail of ``_pruned_e_features`` in one call of ``kernels.moments``, which forms the
    coefficients of the kept components' log-terms, the quadratic features and the runs'
    corrections itself (see ``_kernels.c``); the same returns."""
    K = model.n_components
    if keep is None:
        keep = _arange(K)
        mk = m
    else:
        if len(keep) == 0:  # (Z = 0: the check fails)
            return None
        mk = m[keep]
        if keep.dtype != np.int64:
            keep = keep.astype(np.int64)
    Kk = len(keep)
    if runs:
        lohi = np.zeros((Kk, 2), dtype=np.int64)
        shift = np.zeros(Kk)
        for k, sh, sl in runs:
            lohi[k] = sl.start, sl.stop
            shift[k] = sh
    else:
        lohi, shift = _no_runs(Kk)
    G = np.empty((Kk, design.n_features))
    c = np.ascontiguousarray  # (a model's own arrays can be views)
    z_min, z_max = kernels.moments(c(model._precisions), c(model._log_const), c(log_norm),
                                   c(prec_in), m, keep, design.linear_features, K, design.d, q,
                                   design.n, lohi, shift, c(lift), math.exp(log_tau), G)
    # (a point with every kept component left out by the kernel, possible only for a huge
    # alpha, has Z = 0: this check sends it down the unpruned path too)
    if not (z_min > 1e-20 and z_max < 1e200) or u_left >= math.log(z_min) + log_tau:
        return None
    return (None if Kk == K else keep), G, mk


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


@functools.lru_cache(maxsize=None)
def _shift_matrix(D: int, q: int, s: float) -> np.ndarray:
    """M (F, 1 + D) with ``phi(z + s e_q) - phi(z) = M @ [1, z]`` for the quadratic features.

    ``z_a`` gains ``s [a = q]``; ``z_a z_b`` gains ``s ([a = q] z_b + [b = q] z_a) + s^2 [a = b = q]``.
    """
    pairs = [(a, b) for a in range(D) for b in range(a, D)]
    M = np.zeros((1 + D + len(pairs), 1 + D))
    M[1 + q, 0] = s
    for r, (a, b) in enumerate(pairs):
        if a == q:
            M[1 + D + r, 1 + b] += s
        if b == q:
            M[1 + D + r, 1 + a] += s
        if a == b == q:
            M[1 + D + r, 0] = s * s
    M.flags.writeable = False
    return M


def _shift_delta(P2, Lm, s2, p: int) -> np.ndarray:
    """Coefficients (R, 1 + D) of ``log N(z + s e_p) - log N(z)``, linear in ``[1, z]``: the
    point shifted by ``s2[r]`` along the periodic dimension p, for Gaussians of precisions
    ``P2`` (R, D, D) and ``Lm = P m`` (R, D): ``-s P[:, p]`` (linear) and
    ``s (P m)_p - s^2 P_pp / 2`` (constant)."""
    delta = np.empty((len(s2), 1 + P2.shape[1]))
    np.multiply(P2[:, :, p], -s2[:, None], out=delta[:, 1:])
    delta[:, 0] = s2 * (Lm[:, p] - 0.5 * s2 * P2[:, p, p])
    return delta


def _no_runs(K: int):
    """The kernel's run arguments for no runs: bounds (K, 2) and shifts (K,)."""
    return (cached_constant(("no run bounds", K), lambda: np.zeros((K, 2), dtype=np.int64)),
            cached_constant(("no run shifts", K), lambda: np.zeros(K)))


def _arange(K: int) -> np.ndarray:
    return cached_constant(("arange", K), lambda: np.arange(K, dtype=np.int64))


def _ones(n: int) -> np.ndarray:
    return cached_constant(("ones", n), lambda: np.ones(n))
