"""Gaussian numerics shared by every motion model: wrapped differences, Cholesky factors, log-pdfs.

Conventions
-----------
- Component axis first: arrays of differences are laid out ``(K, N, D)`` so that the per-component
  matrix products run as one batched BLAS call.
- Periodic dimensions are given as a mapping ``{dim: period}``. A value ``x_d`` of a periodic
  dimension is seen by a Gaussian of mean ``mu_d`` as ``mu_d + wrap(x_d - mu_d)`` with ``wrap`` into
  ``[-period/2, period/2]`` (DESIGN decision 1; a difference of exactly half a period keeps its
  sign: :func:`liveteach.numerics.phase.wrap_centered`), so every difference below is wrapped on those
  dimensions.
- Covariances are handled through the Cholesky factor of the precision (as scikit-learn does):
  ``P = inv(L).T`` where ``cov = L L^T``; then ``(x - mu)^T cov^-1 (x - mu) = |(x - mu) P|^2`` and
  ``log det(cov)^(-1/2) = sum(log diag(P))``.
"""
from __future__ import annotations

import math

from typing import Mapping

import numpy as np

from liveteach.numerics.phase import wrap, wrap_centered

LOG_2PI = float(np.log(2.0 * np.pi))


class NotPositiveDefiniteError(ValueError):
    """A covariance matrix is not symmetric positive definite."""


def check_periodic(periodic: Mapping[int, float] | None, n_dims: int) -> dict[int, float]:
    """Validate a ``{dim: period}`` mapping against the number of dimensions.

    Returns a plain dict with int keys and float periods; raises ``ValueError`` naming the bad entry.
    """
    out: dict[int, float] = {}
    for dim, period in dict(periodic or {}).items():
        if isinstance(dim, bool) or not isinstance(dim, (int, np.integer)):
            raise ValueError(f"periodic dimension must be an integer index, got {dim!r}")
        if not 0 <= int(dim) < n_dims:
            raise ValueError(f"periodic dimension {dim} does not exist: data has {n_dims} "
                             f"dimensions (0..{n_dims - 1})")
        period = float(period)
        if not np.isfinite(period) or period <= 0:
            raise ValueError(f"period of periodic dimension {dim} must be finite and > 0, "
                             f"got {period!r}")
        out[int(dim)] = period
    return out


def wrap_columns(diff: np.ndarray, periodic: Mapping[int, float]) -> np.ndarray:
    """Wrap the periodic columns (last axis) of an array of differences into ``[-P/2, P/2]``, in place.

    Parameters
    ----------
    diff : array, shape (..., D)
    periodic : mapping dim -> period

    Returns
    -------
    The same array, for chaining.
    """
    for dim, period in periodic.items():
        col = diff[..., dim]
        wrap_centered(col, period, out=col)
    return diff


def wrap_values(X: np.ndarray, periodic: Mapping[int, float]) -> np.ndarray:
    """Copy of ``X`` (shape (..., D)) with the periodic columns wrapped into ``[0, P)``."""
    X = np.array(X, dtype=float, copy=True)
    for dim, period in periodic.items():
        X[..., dim] = wrap(X[..., dim], period)
    return X


def differences(X: np.ndarray, means: np.ndarray, periodic: Mapping[int, float]) -> np.ndarray:
    """Differences ``x_i - mu_k``, wrapped on periodic dimensions.

    Parameters
    ----------
    X : array, shape (N, D)
    means : array, shape (K, D)
    periodic : mapping dim -> period

    Returns
    -------
    diff : array, shape (K, N, D)
    """
    diff = X[None, :, :] - means[:, None, :]
    if periodic:
        wrap_columns(diff, periodic)
    return diff


def cholesky_factors(covariances: np.ndarray, what: str = "covariance") -> np.ndarray:
    """Lower Cholesky factors of a stack of covariance matrices.

    Parameters
    ----------
    covariances : array, shape (K, D, D)
    what : str
        Name used in the error message.

    Returns
    -------
    L : array, shape (K, D, D), lower triangular, ``cov[k] = L[k] @ L[k].T``.

    Raises
    ------
    NotPositiveDefiniteError
        Naming the first component whose matrix is not symmetric positive definite or not finite.
    """
    covariances = np.asarray(covariances, dtype=float)
    if not np.all(np.isfinite(covariances)):
        k = int(np.argwhere(~np.isfinite(covariances))[0][0])
        raise NotPositiveDefiniteError(f"{what} of component {k} has non-finite entries")
    try:
        return np.linalg.cholesky(covariances)
    except np.linalg.LinAlgError:
        for k, c in enumerate(covariances):
            try:
                np.linalg.cholesky(c)
            except np.linalg.LinAlgError:
                raise NotPositiveDefiniteError(
                    f"{what} of component {k} is not positive definite "
                    f"(smallest eigenvalue {np.linalg.eigvalsh(0.5 * (c + c.T))[0]:.3g})") from None
        raise


def precision_cholesky(chol: np.ndarray) -> np.ndarray:
    """Precision Cholesky factors ``P = inv(L).T`` (upper triangular) from lower factors ``L``.

    Parameters
    ----------
    chol : array, shape (K, D, D)

    Returns
    -------
    P : array, shape (K, D, D), with ``inv(cov[k]) = P[k] @ P[k].T``.
    """
    inv = np.linalg.inv(chol)  # batched; the inverse of a lower-triangular matrix is lower
    # LU round-off can leave ~1e-17 above the diagonal: keep the factor exactly triangular.
    inv *= _lower_mask(chol.shape[-1])
    return np.swapaxes(inv, 1, 2)


_CONSTANTS: dict = {}


def cached_constant(key, make) -> np.ndarray:
    """A read-only array made once by ``make()`` and kept under ``key`` (small constants of the
    numerics: masks, identities, vectors of ones)."""
    arr = _CONSTANTS.get(key)
    if arr is None:
        arr = _CONSTANTS[key] = make()
        arr.flags.writeable = False
    return arr


def _lower_mask(D: int) -> np.ndarray:
    """1.0 on and below the diagonal of a D x D matrix, 0.0 above (cached, read-only)."""
    return cached_constant(("lower", D), lambda: np.tril(np.ones((D, D))))


def log_gaussian(diff: np.ndarray, prec_chol: np.ndarray) -> np.ndarray:
    """Log-density of each difference under each component.

    Parameters
    ----------
    diff : array, shape (K, N, D)
        ``x_i - mu_k`` (already wrapped on periodic dimensions).
    prec_chol : array, shape (K, D, D)
        Precision Cholesky factors.

    Returns
    -------
    log_pdf : array, shape (K, N)
    """
    D = diff.shape[-1]
    y = np.matmul(diff, prec_chol)
    maha = np.einsum("knd,knd->kn", y, y)
    log_det_half = np.log(np.diagonal(prec_chol, axis1=1, axis2=2)).sum(axis=1)
    return (log_det_half - 0.5 * D * LOG_2PI)[:, None] - 0.5 * maha


def normalize_log_weights(log_w: np.ndarray, axis: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Normalise log-weights along ``axis`` without underflow (log-sum-exp).

    Parameters
    ----------
    log_w : array, for instance shape (K, N)
    axis : int
        Axis summed over (the component axis).

    Returns
    -------
    weights : array, same shape, summing to one along ``axis``.
    log_norm : array, ``log_w`` reduced along ``axis`` by log-sum-exp.
    """
    m = np.max(log_w, axis=axis, keepdims=True)
    # An all -inf column (impossible under finite parameters) would give NaN: keep it finite.
    m = np.where(np.isfinite(m), m, 0.0)
    # Clipping at -700 keeps exp out of the subnormal range (far slower)
    # and changes a weight by less than 1e-304 relative to the largest one. One array, the
    # steps in place: no (K, N) temporary per step.
    w = np.subtract(log_w, m)
    np.maximum(w, -700.0, out=w)
    np.exp(w, out=w)
    s = np.sum(w, axis=axis, keepdims=True)
    w /= s
    return w, np.squeeze(np.log(s) + m, axis=axis)


def symmetrize(A: np.ndarray) -> np.ndarray:
    """``0.5 * (A + A^T)`` over the last two axes."""
    return 0.5 * (A + np.swapaxes(A, -1, -2))


def check_finite_2d(X, name: str = "X", n_cols: int | None = None) -> np.ndarray:
    """Validate a data matrix: 2-D, float, finite, with ``n_cols`` columns if given.

    Raises ``ValueError`` naming the first bad row and column.
    """
    X = np.asarray(X, dtype=float)
    if X.ndim == 1:
        raise ValueError(f"{name} must be 2-D (n_samples, n_dims), got a 1-D array of length "
                         f"{X.shape[0]}; use X.reshape(-1, 1) for a single dimension")
    if X.ndim != 2:
        raise ValueError(f"{name} must be 2-D (n_samples, n_dims), got shape {X.shape}")
    if n_cols is not None and X.shape[1] != n_cols:
        raise ValueError(f"{name} has {X.shape[1]} columns, expected {n_cols}")
    # one reduction: a NaN or an infinity makes the sum non-finite (so may an overflow)
    if not math.isfinite(float(np.add.reduce(X, axis=None))):
        bad = np.argwhere(~np.isfinite(X))
        if len(bad):
            r, c = bad[0]
            raise ValueError(f"{name} has a non-finite value ({X[r, c]}) at row {r}, column {c}")
    return X
