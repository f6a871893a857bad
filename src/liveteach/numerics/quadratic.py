"""Mixture numerics through quadratic features: every log-density and every weighted moment of a
mixture as one matrix product.

A Gaussian log-density is a quadratic polynomial of the data point, so with the features
``phi(z) = [1, z_1..z_D, z_i z_j (i <= j)]`` of a centred point ``z = x - c``,

    log N(x; mu, S) + const = w . phi(z),

and the log-densities of all K components at all N points are the single product ``W @ Phi``,
shape (K, F) @ (F, N). Likewise the responsibility-weighted moments that an M-step needs are
``R @ Phi.T``. This replaces K x N x D passes of elementwise work by BLAS products.

Periodic dimensions (DESIGN decision 1): component k sees a periodic value as
``mu_k + wrap(x - mu_k)``, i.e. the point shifted by ``P j`` with ``j in {-1, 0, 1}``. A shift of
the point is a shift of the mean the other way, so the shifted log-densities come from the same
features with coefficients of the shifted means, and each (k, n) takes the value of its own shift
(a mask). The moments are split by the same masks and shifted back in closed form.

Precision: the data are centred (non-periodic dimensions on their mean, periodic ones on P/2, or
with ``centre_arc`` on the middle of the arc the data cover) before the features are formed, so
the quadratic terms cancel only to the extent of (distance from the data's centre / component
spread)^2, about 1e-12 relative for motion data.
"""
from __future__ import annotations

import functools
import itertools
from typing import Mapping, Sequence

import numpy as np


def _arc_frame(v: np.ndarray, P: float):
    """Centre ``v`` (one periodic row, modified in place) on the shortest arc holding its values.

    The arc is the complement of the largest gap between circularly consecutive values; its
    centre c is returned. When the values come sorted within ``[0, P)``, or sorted but for one
    wrap from the end of the period to its start (a recorded batch, across phase 0 or not),
    ``v`` is also replaced by the wrapped differences ``v - c`` in ``[-P/2, P/2)`` and the
    permutation that sorts them is returned (empty when they are sorted already), with its start
    when it is a rotation, ``r_[arange(start, N), arange(start)]``. Otherwise ``v`` is left
    alone and the order is None.

    A fast path: the reference arc is :func:`liveteach.numerics.phase.shortest_arc`, and
    ``tests/test_design.py`` holds this centre equal to that arc's middle.

    Returns
    -------
    c : float, in [0, P)
    order : array of int, or None
    start : int, or None when the order is not a rotation
    """
    N = len(v)
    gaps = v[1:] - v[:-1]
    rot = _rotation_start(v, gaps)  # v[rot:], v[:rot] is sorted, or None
    if rot is not None and not (v[rot] >= 0.0 and v[rot - 1] < P):
        rot = None  # (v[rot] the smallest value, v[rot - 1] the largest)
    if rot is None:
        s = np.sort(v - P * np.floor(v / P))
        s[s >= P] -= P
        gaps = s[1:] - s[:-1]
    elif rot:
        s = np.concatenate((v[rot:], v[:rot]))
        gaps = s[1:] - s[:-1]
    else:
        s = v
    if N == 1:
        c = float(s[0])
        g = -1
    elif float(s[-1]) - float(s[0]) <= 0.5 * P:  # no inner gap can beat the wrap-around one
        c, g = 0.5 * (float(s[0]) + float(s[-1])), -1
    else:
        g = int(gaps.argmax())
        if float(s[0]) + P - float(s[-1]) >= gaps[g]:
            c, g = 0.5 * (float(s[0]) + float(s[-1])), -1
        else:  # the arc runs from s[g + 1] over P to s[g]
            c = 0.5 * (float(s[g + 1]) + float(s[g]) + P)
            c = c - P if c >= P else c
    if rot is None:
        return c, None, None
    v -= c
    if g < 0:  # the arc lies within [0, P): v - c is within half a period, sorted as v is
        start = rot
    else:
        v -= P * np.floor(v / P + 0.5)
        # the sorted values v - c, once wrapped, are sorted but for a rotation (the values
        # moved by a period): the order sorting them, found on slices, without a sort
        start = _rotation_start(v, v[1:] - v[:-1])
    if start is None:
        return c, np.argsort(v, kind="stable"), None
    if start == 0:
        return c, np.empty(0, dtype=int), None
    return c, np.concatenate((np.arange(start, N), np.arange(start))), start


def _rotation_start(v: np.ndarray, gaps: np.ndarray):
    """The start r such that ``v[r:], v[:r]`` is sorted (0: v is), or None; ``gaps`` the
    differences of consecutive values."""
    if len(v) < 2 or float(np.minimum.reduce(gaps)) >= 0.0:
        return 0
    desc = np.flatnonzero(gaps < 0.0)
    if len(desc) == 0:
        return 0
    if len(desc) == 1 and v[-1] < v[0]:  # (equal ends: argsort, stable for the ties)
        return int(desc[0]) + 1
    return None


@functools.lru_cache(maxsize=None)
def _pairs(D: int):
    """The (i, j), i <= j, of the quadratic rows, their index arrays and coefficient factors."""
    pairs = [(i, j) for i in range(D) for j in range(i, D)]
    iu = np.array(pairs).reshape(-1, 2).T
    iu0, iu1 = iu[0].copy(), iu[1].copy()
    factor = np.where(iu0 == iu1, -0.5, -1.0)
    # feature row of entry (i, j) of the D x D matrix of products, row-major
    square = np.array([1 + D + pairs.index((min(i, j), max(i, j)))
                       for i in range(D) for j in range(D)])
    for a in (iu0, iu1, factor, square):
        a.flags.writeable = False
    return pairs, (iu0, iu1), factor, square


class Design:
    """Data prepared once for repeated mixture computations.

    Parameters
    ----------
    X : array, shape (N, D)
        Finite data; periodic columns are wrapped into ``[0, P)`` here.
    periodic : mapping dim -> period
    centre_arc : bool
        With one periodic dimension: centre it on the middle of the shortest arc holding the
        data (instead of P/2), so that a batch covering part of the period sits in the middle of
        the frame and few components see some of its points shifted by +-P.

    Attributes
    ----------
    centre : array, shape (D,)
    Z : array, shape (N, D), ``X - centre`` (periodic columns wrapped), a view of ``Phi``
    Phi : array, shape (F, N), the quadratic features, ``F = 1 + D + D (D + 1) / 2``
    pairs : list of (i, j), i <= j, the order of the quadratic rows
    square_index : array of int, shape (D * D,)
        The feature row of each entry (i, j) of the D x D products, row-major: ``G[:, idx]``
        reshaped to (K, D, D) turns feature sums into symmetric second moments.
    sorted_dim : int or None
        With one periodic dimension, that dimension: the columns of ``Phi`` are sorted along it.
    order : array of int or None
        The permutation of the rows of X into the columns of ``Phi`` (None: the identity).
    """

    def __init__(self, X: np.ndarray, periodic: Mapping[int, float], centre_arc: bool = False):
        X = np.asarray(X, dtype=float)
        N, D = X.shape
        self.periodic = dict(periodic)
        self.n, self.d = N, D
        pairs, self._iu, self._pair_factor, self.square_index = _pairs(D)
        self.pairs = list(pairs)
        self.n_features = 1 + D + len(pairs)
        F = 1 + D + len(pairs)
        Phi = np.empty((F, N))
        # Everything is built from contiguous rows of Z^T = Phi[1:1 + D], shape (D, N):
        # reductions and products along contiguous rows are several times faster than along
        # the columns of X.
        ZT = Phi[1:1 + D]
        ZT[...] = X.T
        # the mean of the non-periodic rows (the periodic ones are set below)
        centre = np.add.reduce(ZT, axis=1) * (1.0 / N) if N else np.zeros(D)
        self.order = None
        self.sorted_dim = None
        wrapped = set()
        rotation = None
        for dim, P in self.periodic.items():
            centre[dim] = 0.5 * P
            if centre_arc and len(self.periodic) == 1 and N:
                centre[dim], order, rotation = _arc_frame(ZT[dim], P)
                if order is not None:  # data sorted along the period: centred and sorted here
                    wrapped.add(dim)
                    self.sorted_dim = dim
                    if len(order):
                        self.order = order
        self.centre = centre
        if wrapped:
            (w,) = wrapped
            # the other rows in (at most) two contiguous blocks, one broadcast subtraction each
            for lo, hi in ((0, w), (w + 1, D)):
                if hi > lo:
                    ZT[lo:hi] -= centre[lo:hi, None]
        else:
            ZT -= centre[:, None]
        for dim, P in self.periodic.items():
            if dim not in wrapped:
                # into [-P/2, P/2): the wrapped data, relative to the centre of the period
                ZT[dim] -= P * np.floor(ZT[dim] / P + 0.5)
        if rotation is not None:  # two slice copies (a gather is slower)
            head = ZT[:, :rotation].copy()
            ZT[:, :N - rotation] = ZT[:, rotation:]  # (numpy copies overlapping slices right)
            ZT[:, N - rotation:] = head
        elif self.order is not None:
            ZT[...] = ZT[:, self.order]
        # With one periodic dimension the rows are sorted along it, so that the points a
        # component sees shifted by +-P form one contiguous run (see shift_masks). ``order`` is
        # None when the data come sorted already (the stable sort is then the identity).
        if len(self.periodic) == 1 and self.sorted_dim is None:
            (pdim,) = self.periodic
            self.sorted_dim = pdim
            col = ZT[pdim]
            if not bool(np.all(col[1:] >= col[:-1])):
                self.order = np.argsort(col, kind="stable")
                ZT[...] = ZT[:, self.order]
        Phi[0] = 1.0
        # quadratic rows (i, j >= i) in the order of ``pairs``, one product of two rows each
        # (faster than broadcasting a block of rows)
        for r, (i, j) in enumerate(self.pairs):
            np.multiply(Phi[1 + i], Phi[1 + j], out=Phi[1 + D + r])
        self.Phi = Phi
        self.Z = Phi[1:1 + D].T  # (N, D) view

    def local_means(self, means: np.ndarray) -> np.ndarray:
        """Means in the centred frame, periodic ones in ``[-P/2, P/2)``; shape (K, D)."""
        m = np.asarray(means, dtype=float) - self.centre
        for dim, P in self.periodic.items():
            m[:, dim] -= P * np.floor(m[:, dim] / P + 0.5)
        return m

    def shift_masks(self, m: np.ndarray, dims: Sequence[int] | None = None):
        """Which (component, point) pairs see a periodic value shifted by +-P.

        Parameters
        ----------
        m : array, shape (K, D), local means
        dims : dimensions considered (default all); periodic ones among them are wrapped.

        Returns
        -------
        list of groups ``(shifts, runs)``: ``shifts`` array (K, D), the shift added to the points
        of component k in this group; ``runs`` a list of ``(k, sel)`` where ``sel`` selects the
        points (a slice when the rows are sorted along the one periodic dimension, else an index
        array). Empty when nothing is shifted.
        """
        per = [d for d in self.periodic if dims is None or d in dims]
        if not per:
            return []
        K = m.shape[0]
        if self.sorted_dim is not None:
            (d,) = per
            P = self.periodic[d]
            col = self.Z[:, d]
            # z - m < -P/2 (a prefix of the sorted column): shift +P; z - m >= P/2 (a suffix): -P
            lo = np.searchsorted(col, m[:, d] - 0.5 * P, side="left")
            hi = np.searchsorted(col, m[:, d] + 0.5 * P, side="left")
            shifts = np.zeros((K, self.d))
            runs = []
            for k in range(K):
                if lo[k] > 0:
                    shifts[k, d] = P
                    runs.append((k, slice(0, int(lo[k]))))
                elif hi[k] < self.n:
                    shifts[k, d] = -P
                    runs.append((k, slice(int(hi[k]), self.n)))
            return [(shifts, runs)] if runs else []
        j = {}
        for d in per:
            P = self.periodic[d]
            diff = self.Z[None, :, d] - m[:, d, None]
            j[d] = (diff < -0.5 * P, diff >= 0.5 * P)  # point shifted by +P, by -P
        out = []
        for combo in itertools.product((-1, 0, 1), repeat=len(per)):
            if not any(combo):
                continue
            mask = None
            for d, c in zip(per, combo):
                part = j[d][0] if c == 1 else j[d][1] if c == -1 else ~(j[d][0] | j[d][1])
                mask = part if mask is None else mask & part
            runs = [(k, np.flatnonzero(mask[k])) for k in range(K) if mask[k].any()]
            if runs:
                shifts = np.zeros((K, self.d))
                for d, c in zip(per, combo):
                    shifts[:, d] = c * self.periodic[d]
                out.append((shifts, runs))
        return out

    def unsort(self, A: np.ndarray) -> np.ndarray:
        """Put the columns (last axis, one per point) of ``A`` back in the order of the input X."""
        if self.order is None:
            return A
        out = np.empty_like(A)
        out[..., self.order] = A
        return out

    def coefficients(self, m: np.ndarray, precisions: np.ndarray, const: np.ndarray,
                     dims: Sequence[int] | None = None) -> np.ndarray:
        """Coefficients W such that ``W @ Phi`` is ``const_k - 0.5 (z - m_k)^T L_k (z - m_k)``.

        Parameters
        ----------
        m : array, shape (K, D), local means
        precisions : array, shape (K, I, I), inverse covariances over ``dims``
        const : array, shape (K,)
        dims : the I dimensions the Gaussians live on (default all D)

        Returns
        -------
        W : array, shape (K, F)
        """
        D = self.d
        K = m.shape[0]
        W = np.zeros((K, 1 + D + len(self.pairs)))
        if dims is None or len(dims) == D and all(a == d for a, d in enumerate(dims)):
            Lm = np.einsum("kij,kj->ki", precisions, m)
            W[:, 0] = const - 0.5 * np.einsum("ki,ki->k", m, Lm)
            W[:, 1:1 + D] = Lm
            W[:, 1 + D:] = precisions[:, self._iu[0], self._iu[1]] * self._pair_factor
            return W
        dims = list(dims)
        mi = m[:, dims]
        Lm = np.einsum("kij,kj->ki", precisions, mi)
        W[:, 0] = const - 0.5 * np.einsum("ki,ki->k", mi, Lm)
        W[:, [1 + d for d in dims]] = Lm
        pos = {d: a for a, d in enumerate(dims)}
        for r, (i, j) in enumerate(self.pairs):
            if i in pos and j in pos:
                a, b = pos[i], pos[j]
                W[:, 1 + D + r] = (-0.5 if i == j else -1.0) * precisions[:, a, b]
        return W

    def log_densities(self, m: np.ndarray, precisions: np.ndarray, const: np.ndarray,
                      dims: Sequence[int] | None = None, masks=None) -> np.ndarray:
        """``const_k - 0.5 d_kn^T L_k d_kn`` with ``d_kn`` the wrapped ``z_n - m_k``; shape (K, N).

        Parameters
        ----------
        m, precisions, const, dims : as in :meth:`coefficients`
        masks : output of :meth:`shift_masks` for these means and dims (computed if None)
        """
        if masks is None:
            masks = self.shift_masks(m, dims)
        return self.stacked_log_densities(m, [(precisions, const, dims)], masks)

    def stacked_log_densities(self, m: np.ndarray, specs, masks) -> np.ndarray:
        """Several sets of log-densities sharing the means and the shift masks, in one product.

        Parameters
        ----------
        m : array, shape (K, D), local means
        specs : list of S tuples (precisions, const, dims) as in :meth:`coefficients`; the masks
            must be valid for each (true when every periodic dimension is in every ``dims``).
        masks : output of :meth:`shift_masks`

        Returns
        -------
        L : array, shape (S * K, N), the S blocks of (K, N) stacked
        """
        K = m.shape[0]
        W = np.vstack([self.coefficients(m, p, c, d) for p, c, d in specs])
        L = W @ self.Phi
        for shifts, runs in masks:
            # The point shifted by +shift is the mean shifted by -shift. One product for all
            # components, then plain copies of the runs: small products in a loop would each
            # wake BLAS's threads.
            Ws = np.vstack([self.coefficients(m - shifts, p, c, d) for p, c, d in specs])
            Ls = Ws @ self.Phi
            for k, sel in runs:  # rows k, K + k, ... of L are component k in each set
                L[k::K, sel] = Ls[k::K, sel]
        return L

    def moments(self, R: np.ndarray, m: np.ndarray, masks=None):
        """Weighted moments of the wrapped differences ``d_kn = z~_kn - m_k``.

        Parameters
        ----------
        R : array, shape (K, N), weights (responsibilities)
        m : array, shape (K, D), local means
        masks : output of :meth:`shift_masks` over all dims (computed if None)

        Returns
        -------
        S0 : array (K,), ``sum_n r_kn``
        S1 : array (K, D), ``sum_n r_kn d_kn``
        S2 : array (K, D, D), ``sum_n r_kn d_kn d_kn^T``
        """
        if masks is None:
            masks = self.shift_masks(m)
        G = R @ self.Phi.T  # (K, F): sum r, sum r z, sum r z_i z_j
        return self.moments_from_features(G, self.run_sums(R, masks), m)

    def run_sums(self, R: np.ndarray, masks, rows=None, phi=None):
        """Weighted sums of the features ``[1, z]`` over the shifted runs.

        Parameters
        ----------
        R : array, shape (K', N), weights of the components in ``rows``
        masks : output of :meth:`shift_masks`
        rows : array of int (K,), optional
            Row of ``R`` holding component k, or -1 for a component not in ``R`` (default: row k).
        phi : array, shape (>= 1 + D, N), optional
            Features to sum instead of ``Phi`` (for instance ``Phi`` with columns scaled).

        Returns
        -------
        list of ``(shifts, ks, g)``: components ``ks`` (array), their shifts (len(ks), D) and
        ``g`` (len(ks), 1 + D), ``sum_n r_kn [1, z_n]`` over the points shifted for component k.
        """
        D = self.d
        Phi1 = (self.Phi if phi is None else phi)[:1 + D]
        out = []
        for shifts, runs in masks:
            if rows is not None:
                runs = [(k, sel) for k, sel in runs if rows[k] >= 0]
            if not runs:
                continue
            ks = np.array([k for k, _ in runs])
            g = np.empty((len(runs), 1 + D))
            if isinstance(runs[0][1], slice):
                for r, (k, sel) in enumerate(runs):
                    np.dot(Phi1[:, sel], R[k if rows is None else rows[k], sel], out=g[r])
            else:
                Rs = np.zeros((len(runs), R.shape[1]))
                for r, (k, sel) in enumerate(runs):
                    Rs[r, sel] = R[k if rows is None else rows[k], sel]
                g = Rs @ Phi1.T
            out.append((shifts[ks], ks, g))
        return out

    def frame_moments(self, G: np.ndarray, run_sums):
        """Weighted moments of the points as each component sees them, in the centred frame.

        Parameters
        ----------
        G : array, shape (K, F), ``sum_n r_kn phi(z_n)`` (unshifted)
        run_sums : output of :meth:`run_sums`

        Returns
        -------
        S0 (K,) ``sum_n r_kn``, S1 (K, D) ``sum_n r_kn z~_kn``, S2 (K, D, D)
        ``sum_n r_kn z~_kn z~_kn^T``, with ``z~_kn`` the point shifted into component k's period.
        """
        D = self.d
        K = G.shape[0]
        S0 = G[:, 0].copy()
        S1 = G[:, 1:1 + D].copy()
        S2 = G[:, self.square_index].reshape(K, D, D)
        for shifts, ks, g in run_sums:
            # moments of z + s instead of z over the shifted runs: add the difference
            g0, g1 = g[:, 0], g[:, 1:]
            S1[ks] += g0[:, None] * shifts
            S2[ks] += (g1[:, :, None] * shifts[:, None, :] + shifts[:, :, None] * g1[:, None, :]
                       + g0[:, None, None] * shifts[:, :, None] * shifts[:, None, :])
        return S0, S1, S2

    def moments_from_features(self, G: np.ndarray, run_sums, m: np.ndarray):
        """Moments about the local means from the feature sums (see :meth:`moments`).

        Parameters
        ----------
        G : array, shape (K, F), ``sum_n r_kn phi(z_n)`` (unshifted)
        run_sums : output of :meth:`run_sums`
        m : array, shape (K, D), local means

        Returns
        -------
        S0 (K,), S1 (K, D), S2 (K, D, D)
        """
        S0, S1, S2 = self.frame_moments(G, run_sums)
        # re-centre on each component's mean: sum r (z - m)(z - m)^T
        S2 = (S2 - S1[:, :, None] * m[:, None, :] - m[:, :, None] * S1[:, None, :]
              + S0[:, None, None] * m[:, :, None] * m[:, None, :])
        S1 = S1 - S0[:, None] * m
        return S0, S1, S2
