"""The learner's guard: a mini batch is learned only if it and the model it gives are sound.

:func:`guarded_update` never raises for a bad batch: it returns ``(new_model, None)`` or
``(None, reason)``, and the caller keeps the model it has, which therefore always stays valid.
A batch is rejected, in this order, when

1. it is not a numeric 2-D array with the model's number of columns, or is empty or smaller
   than ``min_points``;
2. it holds a non-finite value (the reason names the first row and column);
3. a stale mask is given and marks any sample (master data older than the safety timeout);
4. its phase (column ``phase_dim``) covers an arc below ``min_phase_range`` (default
   :data:`MIN_PHASE_RANGE` = 0.05 rad, 0.8 % of a cycle: 0.15 s of the peg-in-hole's cycle of
   about 18.6 s, where a batch of 3000 points at 1 kHz covers about 1.0 rad). On a periodic phase the arc is
   the circle minus the largest gap between sorted phases, so a batch across phase 0 counts its
   true extent. A batch with (almost) one phase, e.g. a frozen clock or a single repeated point,
   says nothing about the motion along the skill and would collapse the components it touches;
5. the update raises (any exception; the reason names its type and message);
6. the new model is not sound (:func:`model_problem`): priors not finite, positive and summing
   to one; means not finite; a covariance not finite, not symmetric, not positive definite
   (Cholesky and smallest eigenvalue > 0) or with a condition number above ``max_condition``
   (default 1e12: beyond it the log-determinants and GMR solves lose most digits); or GMR on
   a grid of phases over the period not finite.

Learning layer: imports numerics and models only.
"""
from __future__ import annotations

from typing import Callable, NamedTuple

import numpy as np

from liveteach.models.partial import partial_update
from liveteach.numerics.phase import shortest_arc

MIN_PHASE_RANGE = 0.05  #: rad, smallest phase arc a batch must cover
MAX_CONDITION = 1e12  #: largest condition number of a covariance in an accepted model
N_CHECK_PHASES = 64  #: phases on which the new model's GMR is checked


class Guarded(NamedTuple):
    """Result of :func:`guarded_update`: exactly one of the two is None."""

    model: object | None
    reason: str | None


def phase_extent(phases: np.ndarray, period: float | None) -> float:
    """Length of the smallest interval (arc, on a periodic phase) that holds every phase.

    On a periodic phase the arc is :func:`liveteach.numerics.phase.shortest_arc`'s.

    Parameters
    ----------
    phases : array, shape (N,), N >= 1, finite
    period : float or None
        Period of the phase (2*pi for a rhythmic phase), None if not periodic.

    Returns
    -------
    float, in the phase's unit; 0 for a single distinct value.
    """
    p = np.asarray(phases, dtype=float).ravel()
    if period is None:
        return float(p.max() - p.min())
    start, end = shortest_arc(p, period)
    return end - start


def model_problem(model, max_condition: float = MAX_CONDITION, check_dims=(0,)) -> str | None:
    """What is wrong with a GMM, or None if it is sound (see the module docstring, item 6).

    Parameters
    ----------
    model : GMM-like
        With ``priors`` (K,), ``means`` (K, D), ``covariances`` (K, D, D), ``periodic``,
        ``predict``.
    max_condition : float
        Largest allowed condition number of a covariance.
    check_dims : tuple of int
        Input dimensions for the GMR check on a grid (skipped unless the first is periodic).

    Returns
    -------
    str or None
    """
    try:
        priors = np.asarray(model.priors, dtype=float)
        means = np.asarray(model.means, dtype=float)
        covs = np.asarray(model.covariances, dtype=float)
    except Exception as e:  # noqa: BLE001 - anything that is not a model is a problem
        return f"not a model ({type(e).__name__}: {e})"
    if priors.ndim != 1 or means.ndim != 2 or covs.ndim != 3 or len(priors) != len(means) \
            or covs.shape != (len(means), means.shape[1], means.shape[1]):
        return (f"inconsistent shapes: priors {priors.shape}, means {means.shape}, covariances "
                f"{covs.shape}")
    if not np.all(np.isfinite(priors)) or np.any(priors <= 0) or abs(priors.sum() - 1) > 1e-6:
        return "priors are not finite, positive and summing to 1"
    bad = ~np.isfinite(means)
    if bad.any():
        return f"means of component {int(np.argwhere(bad)[0][0])} are not finite"
    bad = ~np.isfinite(covs).reshape(len(covs), -1).all(axis=1)
    if bad.any():
        return f"covariance of component {int(np.flatnonzero(bad)[0])} is not finite"
    asym = np.abs(covs - np.swapaxes(covs, 1, 2)).max(axis=(1, 2))
    scale = np.abs(covs).max(axis=(1, 2))
    if np.any(asym > 1e-8 * scale + 1e-300):
        return f"covariance of component {int(np.argmax(asym / (scale + 1e-300)))} is not symmetric"
    try:
        np.linalg.cholesky(covs)
    except np.linalg.LinAlgError:
        for k, c in enumerate(covs):
            try:
                np.linalg.cholesky(c)
            except np.linalg.LinAlgError:
                return f"covariance of component {k} is not positive definite (Cholesky fails)"
    ev = np.linalg.eigvalsh(covs)  # ascending per component
    if np.any(ev[:, 0] <= 0):
        k = int(np.argmin(ev[:, 0]))
        return (f"covariance of component {k} is not positive definite (smallest eigenvalue "
                f"{ev[k, 0]:.3g})")
    cond = ev[:, -1] / ev[:, 0]
    if np.any(~(cond <= max_condition)):
        k = int(np.argmax(cond))
        return (f"covariance of component {k} is ill-conditioned (condition number {cond[k]:.3g} "
                f"> {max_condition:.3g})")
    periodic = getattr(model, "periodic", {}) or {}
    d0 = check_dims[0] if check_dims else None
    if d0 is not None and d0 in periodic and len(check_dims) == 1:
        P = float(periodic[d0])
        grid = np.linspace(0.0, P, N_CHECK_PHASES, endpoint=False)
        try:
            out = np.asarray(model.predict(grid, in_dims=tuple(check_dims)), dtype=float)
        except Exception as e:  # noqa: BLE001
            return f"GMR fails on the phase grid ({type(e).__name__}: {e})"
        if not np.all(np.isfinite(out)):
            return "GMR is not finite on the phase grid"
    return None


def batch_problem(model, batch, stale=None, min_phase_range: float = MIN_PHASE_RANGE,
                  phase_dim: int = 0, min_points: int = 1) -> tuple[np.ndarray | None, str | None]:
    """Check a batch against items 1-4 of the module docstring.

    Parameters
    ----------
    model : GMM
    batch : array-like, shape (N, D)
    stale : array-like of bool, shape (N,), optional
        True for samples taken while the master data was stale.
    min_phase_range : float
        Smallest arc the batch's phases must cover (in the phase's unit, rad).
    phase_dim : int
        Column of the phase.
    min_points : int
        Smallest number of samples.

    Returns
    -------
    (X, None) with X the batch as a float array, or (None, reason).
    """
    try:
        X = np.asarray(batch, dtype=float)
    except (TypeError, ValueError, OverflowError) as e:
        return None, f"batch is not a numeric array ({e})"
    D = int(np.asarray(model.means).shape[1])
    if X.ndim != 2:
        return None, f"batch must be 2-D (n_samples, {D}), got shape {X.shape}"
    if X.shape[1] != D:
        return None, f"batch has {X.shape[1]} columns, the model has {D}"
    if X.shape[0] == 0:
        return None, "batch is empty"
    if X.shape[0] < min_points:
        return None, f"batch has {X.shape[0]} samples, fewer than min_points={min_points}"
    bad = ~np.isfinite(X)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        return None, (f"batch has {int(bad.any(axis=1).sum())} non-finite samples (first at row "
                      f"{r}, column {c}: {X[r, c]})")
    if stale is not None:
        try:
            m = np.asarray(stale, dtype=bool)
        except (TypeError, ValueError) as e:
            return None, f"stale mask is not boolean ({e})"
        if m.shape != (X.shape[0],):
            return None, f"stale mask has shape {m.shape}, expected ({X.shape[0]},)"
        if m.any():
            return None, (f"batch holds {int(m.sum())} stale samples (first at row "
                          f"{int(np.argmax(m))})")
    if not 0 <= phase_dim < D:
        return None, f"phase_dim={phase_dim} is not a column of the batch (D={D})"
    period = (getattr(model, "periodic", {}) or {}).get(phase_dim)
    ext = phase_extent(X[:, phase_dim], period)
    if not ext >= min_phase_range:
        return None, (f"batch covers a phase range of {ext:.4g} rad, below the minimum "
                      f"{min_phase_range:g} rad")
    return X, None


def guarded_update(model, batch, update: Callable = partial_update, *, stale=None,
                   min_phase_range: float = MIN_PHASE_RANGE, phase_dim: int = 0,
                   min_points: int = 1, max_condition: float = MAX_CONDITION,
                   **kwargs) -> Guarded:
    """Learn one batch if it and its result are sound (module docstring); never raises for a bad
    batch or a failing update.

    Parameters
    ----------
    model : GMM
        The model in use (not modified).
    batch : array-like, shape (N, D)
    update : callable
        ``update(model, X, **kwargs) -> model``; default :func:`liveteach.models.partial.partial_update`.
    stale : array-like of bool, shape (N,), optional
        Samples recorded while master data was stale; any True rejects the batch.
    min_phase_range, phase_dim, min_points, max_condition :
        See :func:`batch_problem` and :func:`model_problem`.
    **kwargs
        Passed to ``update`` (e.g. ``alpha=10.0``).

    Returns
    -------
    Guarded ``(model, reason)``: ``(new_model, None)`` or ``(None, reason)``.
    """
    X, reason = batch_problem(model, batch, stale, min_phase_range, phase_dim, min_points)
    if reason is not None:
        return Guarded(None, reason)
    try:
        with np.errstate(all="ignore"):
            new = update(model, X, **kwargs)
    except Exception as e:  # noqa: BLE001 - the point is that nothing escapes
        return Guarded(None, f"update failed ({type(e).__name__}: {e})")
    with np.errstate(all="ignore"):
        problem = model_problem(new, max_condition, (phase_dim,))
    if problem is not None:
        return Guarded(None, f"update result rejected: {problem}")
    return Guarded(new, None)
