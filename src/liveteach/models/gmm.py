"""Gaussian mixture model over (phase, position) with EM and Gaussian mixture regression (GMR).

The model follows the teleoperation paper, section II: full covariances, standard EM with
``reg_covar * I`` in every M-step, and GMR for retrieval. Any dimension can be periodic
(``periodic={dim: period}``); a periodic value is seen by component k as
``mu_k + wrap(x - mu_k)`` with ``wrap`` into ``[-P/2, P/2]`` (an exact half period keeps its
sign) in every pdf, E-step, M-step sum and
GMR term, and periodic means are wrapped into ``[0, P)`` after every M-step (DESIGN decision 1).

A fitted model is a value: its arrays are read-only, ``em_step`` and the partial update return new
models (:meth:`GMM.updated`), and the terms computed from the parameters are the model's own:
:meth:`GMM.factors` (precisions and log-normalisers of the joint Gaussians, made with the
parameters) and :meth:`GMM.regression` (each component conditioned on the inputs, for GMR and the
partial update's input marginals; made when first asked for, then kept). Code outside reads those,
never the model's private attributes.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, NamedTuple, Sequence

import numpy as np

from liveteach.models.fitted import StoredModel, fitted_parameter
from liveteach.numerics.convergence import ConvergenceMonitor
from liveteach.numerics.gaussian import (LOG_2PI, NotPositiveDefiniteError, check_finite_2d,
                                         check_periodic, cholesky_factors, differences,
                                         normalize_log_weights, precision_cholesky, symmetrize,
                                         wrap_values)
from liveteach.numerics.phase import RhythmicPhase, wrap, wrap_centered
from liveteach.numerics.quadratic import Design
from liveteach.numerics.validation import check_choice, check_int, check_real

_FLOOR = 10 * np.finfo(float).eps  # added to responsibility sums, as scikit-learn does


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float, copy=True)
    a.flags.writeable = False
    return a


def m_step(design: Design, resp_kn: np.ndarray, m_old: np.ndarray, masks,
           reg_covar: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Standard M-step from responsibilities, computed from moments about the old means.

    With ``d_ik = x_i - mu_k`` (wrapped on periodic dimensions), ``N_k = sum_i r_ik`` and
    ``delta_k = sum_i r_ik d_ik / N_k``: ``mu_k' = mu_k + delta_k`` (which is ``sum_i r_ik x_i / N_k``
    with periodic values unwrapped around ``mu_k``) and
    ``S_k' = sum_i r_ik (d_ik - delta_k)(d_ik - delta_k)^T / N_k + reg_covar I``.

    Parameters
    ----------
    design : Design of the data X, shape (N, D)
    resp_kn : array, shape (K, N), columns summing to one
    m_old : array, shape (K, D), old means in the design's centred frame
    masks : the design's shift masks for ``m_old``
    reg_covar : float

    Returns
    -------
    priors (K,), means (K, D) wrapped into the period, covariances (K, D, D)
    """
    D = design.d
    S0, S1, S2 = design.moments(resp_kn, m_old, masks)
    nk = S0 + _FLOOR
    delta = S1 / nk[:, None]
    cov = (S2 - delta[:, :, None] * S1[:, None, :] - S1[:, :, None] * delta[:, None, :]
           + S0[:, None, None] * delta[:, :, None] * delta[:, None, :]) / nk[:, None, None]
    cov = symmetrize(cov)
    cov[:, np.arange(D), np.arange(D)] += reg_covar
    means = wrap_values(m_old + delta + design.centre, design.periodic)
    return nk / nk.sum(), means, cov


@dataclass(frozen=True)
class DataInfo:
    """What the columns of a model's data are: plain data that the model carries and its file
    stores, so that later files (an update's batch, a plot's data) are read the same way.

    Set by whoever fits a model from a file (``liveteach fit``); the numerics never read it. Every
    model derived from one that has it carries it (``em_step``, ``partial_update``, ``fit`` on the
    same object, ``save``/``load``); a model file written before it existed loads with
    ``data_info = None`` (no names, no period).

    Attributes
    ----------
    columns : tuple of str
        Names of the fitted file's columns, in order (e.g. ``("t", "x")``); column 0 is the
        model's input (the phase of a rhythmic skill, or time for a point-to-point one).
    period : float or None
        Seconds per cycle when column 0 of the file was time in seconds, turned into the phase
        by :meth:`phase_of`; None when column 0 was the input itself (a phase in rad, or the
        time of a model that is not rhythmic).
    t0 : float
        Time (s) at which the phase is 0 (0 for :class:`~liveteach.numerics.phase.RhythmicPhase`).
    """

    columns: tuple[str, ...] = ()
    period: float | None = None
    t0: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "columns", tuple(str(c) for c in self.columns))
        if self.period is not None:
            period = float(self.period)
            if not (math.isfinite(period) and period > 0):
                raise ValueError(f"period must be a finite number > 0 (seconds), got "
                                 f"{self.period!r}")
            object.__setattr__(self, "period", period)
        t0 = float(self.t0)
        if not math.isfinite(t0):
            raise ValueError(f"t0 must be finite (seconds), got {self.t0!r}")
        object.__setattr__(self, "t0", t0)

    @property
    def time_column(self) -> str | None:
        """Name of the time column the phase is computed from; None without a period."""
        if self.period is None:
            return None
        return self.columns[0] if self.columns else "t"

    def phase_of(self, t) -> np.ndarray:
        """Phase (rad, in ``[0, 2 pi)``) at times ``t`` (s, any shape):
        ``RhythmicPhase(period)(t - t0)``."""
        if self.period is None:
            raise ValueError("no period: this model's input was not converted from time")
        return RhythmicPhase(self.period)(np.asarray(t, dtype=float) - self.t0)

    def to_header(self) -> dict[str, Any]:
        """The model file header's fields: ``columns`` (list of str) and ``time_base``
        (``{"column", "unit": "s", "period", "t0"}``, or None without a period)."""
        tb = None
        if self.period is not None:
            tb = {"column": self.time_column, "unit": "s", "period": self.period, "t0": self.t0}
        return {"columns": list(self.columns), "time_base": tb}

    @classmethod
    def from_header(cls, header: Mapping[str, Any]) -> "DataInfo | None":
        """Read :meth:`to_header`'s fields back; None when the header has neither (an older
        file). Raises ``ValueError``/``TypeError`` on malformed fields."""
        if "columns" not in header and "time_base" not in header:
            return None
        cols = header.get("columns") or []
        if not isinstance(cols, list) or not all(isinstance(c, str) for c in cols):
            raise ValueError(f"'columns' must be a list of names, got {cols!r}")
        tb = header.get("time_base")
        if tb is None:
            return cls(tuple(cols))
        if not isinstance(tb, dict) or "period" not in tb:
            raise ValueError(f"'time_base' must hold a period, got {tb!r}")
        if not cols:
            cols = [str(tb.get("column", "t"))]
        return cls(tuple(cols), float(tb["period"]), float(tb.get("t0", 0.0)))


class Factors(NamedTuple):
    """A GMM's factorised joint Gaussians (:meth:`GMM.factors`): for component k,
    ``log pi_k N(x; mu_k, S_k) = log_norm[k] - 0.5 d^T precisions[k] d`` with ``d = x - mu_k``.
    """

    precisions: np.ndarray  #: (K, D, D), ``inv(S_k)``
    log_norm: np.ndarray  #: (K,), ``log pi_k - 0.5 log det(2 pi S_k)``
    log_priors: np.ndarray  #: (K,), ``log pi_k``


class Regression(NamedTuple):
    """Each component of a GMM split into inputs I and outputs O (:meth:`GMM.regression`),
    gmr's ``MVN.regression_coefficients`` and ``MVN.condition`` per component:
    ``x^O | x^I ~ N(mu_out + slope (x^I - mu_in), cond_cov)`` and the input marginal
    ``log pi_k N(x^I; mu_in, S^II) = log_norm_in - 0.5 d^T precision_in d``."""

    in_dims: tuple  #: the I input dimensions
    out_dims: tuple  #: the O other dimensions, in increasing order
    mu_in: np.ndarray  #: (K, I)
    mu_out: np.ndarray  #: (K, O)
    slope: np.ndarray  #: (K, O, I), ``S^OI (S^II)^-1``
    cond_cov: np.ndarray  #: (K, O, O), ``S^OO - S^OI (S^II)^-1 S^IO``
    prec_chol_in: np.ndarray  #: (K, I, I), upper ``P`` with ``P P^T = (S^II)^-1``
    precision_in: np.ndarray  #: (K, I, I), ``(S^II)^-1``
    log_norm_in: np.ndarray  #: (K,), ``log pi_k - 0.5 log det(2 pi S^II)``
    periodic_in: dict  #: {position in in_dims: period}
    periodic_out: dict  #: {position in out_dims: period}


def regression_coefficients(covariances: np.ndarray, in_dims: Sequence[int]):
    """Gaussian conditioning of each covariance on the dimensions ``in_dims`` (the algebra of
    gmr's ``MVN.regression_coefficients``/``condition``; the one home of GMR's terms and of the
    partial update's kept input marginals).

    Parameters
    ----------
    covariances : array, shape (K, D, D)
    in_dims : sequence of I ints; the outputs are the other D - I dimensions, increasing

    Returns
    -------
    slope : array (K, O, I), ``S^OI (S^II)^-1``
    cond_cov : array (K, O, O), ``S^OO - slope S^IO``, exactly symmetric
    prec_chol_in : array (K, I, I), upper triangular, ``P P^T = (S^II)^-1``

    Raises ``NotPositiveDefiniteError`` naming a component whose input covariance is not
    positive definite.
    """
    D = covariances.shape[-1]
    i = np.array(in_dims)
    o = np.array([d for d in range(D) if d not in set(in_dims)])
    S_ii = covariances[:, i[:, None], i[None, :]]
    S_oi = covariances[:, o[:, None], i[None, :]]
    S_oo = covariances[:, o[:, None], o[None, :]]
    prec_ii = precision_cholesky(cholesky_factors(S_ii, "input covariance"))
    slope = np.matmul(np.matmul(S_oi, prec_ii), np.swapaxes(prec_ii, 1, 2))  # S_oi P P^T
    cond_cov = symmetrize(S_oo - np.matmul(slope, np.swapaxes(S_oi, 1, 2)))
    return slope, cond_cov, prec_ii


def _check_in_dims(in_dims: tuple[int, ...], D: int) -> None:
    """Raise ``ValueError`` unless ``in_dims`` are distinct dimensions of D leaving an output."""
    for d in in_dims:
        if not 0 <= d < D:
            raise ValueError(f"input dimension {d} does not exist in a model with {D} dims")
    if len(set(in_dims)) != len(in_dims) or len(in_dims) >= D:
        raise ValueError(f"in_dims must be distinct and leave at least one output, "
                         f"got {in_dims} for D={D}")


class GMM(StoredModel):
    """Gaussian mixture model with full covariances and optional periodic dimensions.

    Parameters
    ----------
    n_components : int
        Number of Gaussians K, >= 1.
    periodic : mapping dim -> period, optional
        Periodic dimensions, e.g. ``{0: 2*np.pi}`` for a rhythmic phase in column 0.
    reg_covar : float
        Added to the diagonal of every covariance in every M-step (the seed's ``eps I``), >= 0.
    tol : float
        EM stops when the mean log-likelihood per sample changes by less than ``tol``.
    max_iter : int
        Maximum number of EM iterations.
    init : {"phase", "kmeans++"}
        ``"phase"`` (default, deterministic): the data are cut into K consecutive bins of equal
        width along column ``init_dim`` (the phase) and each component starts from its bin's mean
        and covariance, as LfD toolkits do. ``"kmeans++"``: k-means++ seeding (with
        ``random_state``) followed by a few Lloyd iterations on standardised data.
    init_dim : int
        Column used by the phase initialisation (default 0).
    random_state : int or numpy Generator, optional
        Seed for ``init="kmeans++"`` and for ``sample``.
    data_info : DataInfo, optional
        What the data's columns are (names, the period a time column was converted with);
        carried by every model derived from this one and stored in its file, never used by the
        numerics.

    Attributes
    ----------
    priors : array, shape (K,)
    means : array, shape (K, D)
    covariances : array, shape (K, D, D)
    n_iter_ : int
        EM iterations run by ``fit``.
    converged_ : bool
    n_samples_ : int
        Number of samples the model was fitted to (used by the direct-update baseline).

    Parameters are set in one place: ``fit``, :meth:`from_params` (and :meth:`from_arrays`,
    which storage uses) and :meth:`updated` (an update's new model) all check, freeze and
    factorise them the same way.
    """

    def __init__(self, n_components: int, periodic: Mapping[int, float] | None = None,
                 reg_covar: float = 1e-6, tol: float = 1e-5, max_iter: int = 500,
                 init: str = "phase", init_dim: int = 0, random_state=None,
                 data_info: "DataInfo | None" = None):
        n_components = check_int("n_components", n_components, min=1)
        reg_covar = check_real("reg_covar", reg_covar, min=0)
        tol = check_real("tol", tol, min=0, finite=False)
        max_iter = check_int("max_iter", max_iter, min=1)
        init = check_choice("init", init, ("phase", "kmeans++"))
        init_dim = check_int("init_dim", init_dim, min=0)
        if data_info is not None and not isinstance(data_info, DataInfo):
            raise TypeError(f"data_info must be a DataInfo or None, got "
                            f"{type(data_info).__name__}")
        self.n_components = int(n_components)
        self.periodic = dict(periodic or {})
        self.reg_covar = reg_covar
        self.tol = float(tol)
        self.max_iter = int(max_iter)
        self.init = init
        self.init_dim = int(init_dim)
        self.random_state = random_state
        self.data_info = data_info
        self.n_iter_ = 0
        self.converged_ = False
        self.n_samples_ = 0
        self._params = None

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_params(cls, priors, means, covariances, periodic: Mapping[int, float] | None = None,
                    reg_covar: float = 1e-6, **kwargs) -> "GMM":
        """A model from given parameters, validated.

        Parameters
        ----------
        priors : array, shape (K,), positive, summing to one
        means : array, shape (K, D)
        covariances : array, shape (K, D, D), symmetric positive definite
        periodic : mapping dim -> period, optional
        reg_covar : float
        **kwargs : further constructor arguments (tol, max_iter, ...)

        Returns
        -------
        GMM
        """
        priors = np.asarray(priors, dtype=float)
        means = np.asarray(means, dtype=float)
        covariances = np.asarray(covariances, dtype=float)
        if priors.ndim != 1:
            raise ValueError(f"priors must have shape (K,), got {priors.shape}")
        K = priors.shape[0]
        if means.ndim != 2 or means.shape[0] != K:
            raise ValueError(f"means must have shape ({K}, D), got {means.shape}")
        D = means.shape[1]
        if covariances.shape != (K, D, D):
            raise ValueError(f"covariances must have shape ({K}, {D}, {D}), got "
                             f"{covariances.shape}")
        model = cls(K, periodic=periodic, reg_covar=reg_covar, **kwargs)
        model.periodic = check_periodic(model.periodic, D)
        model._set_params(priors, means, covariances)
        return model

    def updated(self, means, covariances, priors=None) -> "GMM":
        """A new model with this model's settings and new parameters: an update's result (this
        model is unchanged; models are values).

        Parameters
        ----------
        means : array, shape (K, D); periodic dimensions are wrapped into ``[0, P)``
        covariances : array, shape (K, D, D), symmetric (to 1e-8, then made exactly so)
            positive definite
        priors : array, shape (K,), optional
            Default: this model's own (the partial update keeps them).

        Returns
        -------
        GMM, with this model's ``periodic``, ``reg_covar``, ``tol``, ``max_iter``, ``init``,
        ``random_state``, ``data_info`` and ``n_samples_``; ``n_iter_ = 0``.

        Raises
        ------
        ValueError
            A mean that is not finite, priors that are not positive or do not sum to one, or
            (``NotPositiveDefiniteError``) a covariance that is not symmetric positive definite,
            naming the component.
        """
        self._require_fitted()
        means = np.array(means, dtype=float)
        covariances = np.array(covariances, dtype=float)
        K, D = self.n_components, self.n_dims
        if means.shape != (K, D) or covariances.shape != (K, D, D):
            raise ValueError(f"means and covariances must have shapes ({K}, {D}) and ({K}, {D}, "
                             f"{D}), got {means.shape} and {covariances.shape}")
        m = GMM.__new__(GMM)
        m.__dict__.update(n_components=K, periodic=dict(self.periodic), reg_covar=self.reg_covar,
                          tol=self.tol, max_iter=self.max_iter, init=self.init,
                          init_dim=self.init_dim, random_state=self.random_state,
                          data_info=self.data_info, n_iter_=0, converged_=False,
                          n_samples_=self.n_samples_, _params=None)
        if priors is None:
            m._set_params(self.priors, means, covariances, log_priors=self._factors.log_priors)
        else:
            m._set_params(priors, means, covariances)
        return m

    def _set_params(self, priors, means, covariances, log_priors=None) -> None:
        """Check, freeze and factorise new parameters: the one place a model's parameters are
        set (``fit``, ``from_params``, ``updated``). ``log_priors`` given: ``priors`` are a
        model's own, already checked, with these logs."""
        means = np.array(means, dtype=float)  # (a copy: the model's own, frozen below)
        covariances = np.array(covariances, dtype=float)
        D = means.shape[1]
        if log_priors is None:
            priors = np.asarray(priors, dtype=float)
            if not np.all(np.isfinite(priors)) or np.any(priors <= 0):
                raise ValueError(f"priors must be finite and > 0, got {priors}")
            if abs(priors.sum() - 1.0) > 1e-6:
                raise ValueError(f"priors must sum to 1, they sum to {priors.sum():.9g}")
            priors = _readonly(priors if abs(priors.sum() - 1.0) < 1e-12 else priors / priors.sum())
            log_priors = _readonly(np.log(priors))
        if not np.all(np.isfinite(means)):
            k = int(np.argwhere(~np.isfinite(means))[0][0])
            raise ValueError(f"means of component {k} are not finite")
        transposed = np.swapaxes(covariances, 1, 2)
        if not np.array_equal(covariances, transposed):  # (an update's are exactly symmetric)
            if not np.allclose(covariances, transposed, rtol=1e-8, atol=1e-12):
                k = int(np.argmax(np.abs(covariances - transposed).max(axis=(1, 2))))
                raise NotPositiveDefiniteError(f"covariance of component {k} is not symmetric")
            covariances = symmetrize(covariances)
        prec_chol = precision_cholesky(cholesky_factors(covariances))
        for dim, P in self.periodic.items():  # periodic means into [0, P)
            means[:, dim] = wrap(means[:, dim], P)
        means.flags.writeable = False
        covariances.flags.writeable = False
        self._params = (priors, means, covariances)
        log_norm = (log_priors + np.log(np.diagonal(prec_chol, axis1=1, axis2=2)).sum(axis=1)
                    - 0.5 * D * LOG_2PI)
        self._factors = Factors(_readonly(np.matmul(prec_chol, np.swapaxes(prec_chol, 1, 2))),
                                _readonly(log_norm), log_priors)
        self._cache: dict = {}  # per-model terms (GMR's), made when first asked for

    def _require_fitted(self):
        if self._params is None:
            raise ValueError("this GMM has no parameters yet: call fit(X) or use GMM.from_params")

    priors = fitted_parameter(0, "Mixing weights, shape (K,).")

    means = fitted_parameter(1, "Component means, shape (K, D).")

    covariances = fitted_parameter(2, "Component covariances, shape (K, D, D).")

    @property
    def n_dims(self) -> int:
        """Number of dimensions D."""
        return self.means.shape[1]

    # ------------------------------------------------------------------ validation helpers
    def _check_X(self, X, name: str = "X") -> np.ndarray:
        return check_finite_2d(X, name, n_cols=self.n_dims if self._params is not None else None)

    # ------------------------------------------------------------------ EM
    def _log_weighted(self, design: Design):
        """log(pi_k N(x_i; mu_k, S_k)), shape (K, N), with the local means and shift masks."""
        m = design.local_means(self.means)
        masks = design.shift_masks(m)
        f = self._factors
        return design.log_densities(m, f.precisions, f.log_norm, masks=masks), m, masks

    def _e_step(self, design: Design):
        log_w, m, masks = self._log_weighted(design)
        resp, log_norm = normalize_log_weights(log_w, axis=0)
        return resp, float(np.mean(log_norm)), m, masks

    def em_step(self, X) -> "GMM":
        """One standard EM iteration (E-step then M-step with ``reg_covar``), as a new model.

        Parameters
        ----------
        X : array, shape (N, D)

        Returns
        -------
        GMM
        """
        self._require_fitted()
        design = Design(self._check_X(X), self.periodic)
        resp, _, m, masks = self._e_step(design)
        priors, means, covariances = m_step(design, resp, m, masks, self.reg_covar)
        return self.updated(means, covariances, priors)

    def fit(self, X) -> "GMM":
        """Fit by EM until the mean log-likelihood changes by less than ``tol``.

        Parameters
        ----------
        X : array, shape (N, D), N >= n_components; column ``init_dim`` is the phase for the
            default initialisation.

        Returns
        -------
        self, with ``n_iter_``, ``converged_`` and ``n_samples_`` set.
        """
        X = check_finite_2d(X, "X")
        N, D = X.shape
        if N < self.n_components:
            raise ValueError(f"X has {N} samples, fewer than n_components={self.n_components}")
        self.periodic = check_periodic(self.periodic, D)
        if not 0 <= self.init_dim < D:
            raise ValueError(f"init_dim={self.init_dim} does not exist in data with {D} columns")
        X = wrap_values(X, self.periodic)
        design = Design(X, self.periodic)
        self._set_params(*self._initial_params(X, design))
        monitor = ConvergenceMonitor(self.tol, self.max_iter)
        while monitor.running:
            resp, ll, m, masks = self._e_step(design)
            if monitor.report(ll):
                break
            self._set_params(*m_step(design, resp, m, masks, self.reg_covar))
        self.n_iter_, self.converged_ = monitor.iter, monitor.converged
        self.n_samples_ = N
        return self

    def _initial_params(self, X: np.ndarray, design: Design):
        if design.order is not None:  # responsibilities are in the design's row order
            X = X[design.order]
        K = self.n_components
        N, D = X.shape
        if self.init == "phase":
            col = X[:, self.init_dim]
            if self.init_dim in self.periodic:
                lo, hi = 0.0, self.periodic[self.init_dim]
            else:
                lo, hi = float(col.min()), float(col.max())
            if hi > lo:
                labels = np.minimum(((col - lo) / (hi - lo) * K).astype(int), K - 1)
            else:
                labels = np.arange(N) * K // N
            # A bin left empty (data covering part of the phase) takes points by rank instead.
            if np.unique(labels).size < K:
                labels = np.empty(N, dtype=int)
                labels[np.argsort(col, kind="stable")] = np.arange(N) * K // N
        else:
            labels = _kmeanspp_labels(X, K, np.random.default_rng(self.random_state))
        resp = np.zeros((K, N))
        resp[labels, np.arange(N)] = 1.0
        # Start the periodic means at the bin centres' circular mean so that wrapped differences
        # of a bin are small; then one M-step from those responsibilities.
        means0 = np.empty((K, D))
        for k in range(K):
            pts = X[labels == k]
            means0[k] = _circular_mean(pts, self.periodic) if len(pts) else X.mean(axis=0)
        m0 = design.local_means(means0)
        return m_step(design, resp, m0, design.shift_masks(m0), self.reg_covar)

    # ------------------------------------------------------------------ scoring
    def score_samples(self, X) -> np.ndarray:
        """Log-likelihood of each sample, shape (N,)."""
        self._require_fitted()
        design = Design(self._check_X(X), self.periodic)
        return design.unsort(normalize_log_weights(self._log_weighted(design)[0], axis=0)[1])

    def score(self, X) -> float:
        """Mean log-likelihood per sample of X (shape (N, D))."""
        return float(np.mean(self.score_samples(X)))

    def responsibilities(self, X) -> np.ndarray:
        """Posterior probability of each component for each sample, shape (N, K)."""
        self._require_fitted()
        design = Design(self._check_X(X), self.periodic)
        return design.unsort(normalize_log_weights(self._log_weighted(design)[0], axis=0)[0]).T

    def sample(self, n_samples: int, random_state=None) -> np.ndarray:
        """Draw samples, periodic dimensions wrapped into their period.

        Parameters
        ----------
        n_samples : int
        random_state : int or Generator, optional (default: the model's ``random_state``)

        Returns
        -------
        X : array, shape (n_samples, D)
        """
        self._require_fitted()
        rng = np.random.default_rng(self.random_state if random_state is None else random_state)
        counts = rng.multinomial(int(n_samples), self.priors)
        chol = np.linalg.cholesky(self.covariances)
        out = [self.means[k] + rng.standard_normal((c, self.n_dims)) @ chol[k].T
               for k, c in enumerate(counts)]
        X = np.concatenate(out, axis=0)
        return wrap_values(X[rng.permutation(len(X))], self.periodic)

    # ------------------------------------------------------------------ GMR
    def factors(self) -> "Factors":
        """The factorised joint Gaussians: ``log pi_k N(x; mu_k, S_k) = log_norm_k -
        0.5 d^T precisions_k d`` with ``d = x - mu_k`` (wrapped on periodic dimensions).

        Made once when the parameters are set (a model is a value); read-only arrays.
        """
        self._require_fitted()
        return self._factors

    def regression(self, in_dims: Sequence[int] = (0,)) -> "Regression":
        """Each component split into inputs ``in_dims`` and the other dimensions (outputs): the
        terms of GMR (:meth:`predict`) and of the partial update's input marginals.

        As gmr's ``MVN.regression_coefficients`` and ``MVN.condition``, per component (see
        :func:`regression_coefficients`). Computed when first asked for and kept by the model
        (read-only arrays). Raises ``ValueError`` for input dimensions that do not exist, repeat
        or leave no output.
        """
        self._require_fitted()
        in_dims = tuple(int(d) for d in in_dims)
        terms = self._cache.get(in_dims)
        if terms is not None:
            return terms
        D = self.n_dims
        _check_in_dims(in_dims, D)
        out_dims = tuple(d for d in range(D) if d not in in_dims)
        slope, cond_cov, prec_ii = regression_coefficients(self.covariances, in_dims)
        log_norm = (self._factors.log_priors
                    + np.log(np.diagonal(prec_ii, axis1=1, axis2=2)).sum(1)
                    - 0.5 * len(in_dims) * LOG_2PI)
        i, o = list(in_dims), list(out_dims)
        terms = Regression(
            in_dims=in_dims, out_dims=out_dims, mu_in=_readonly(self.means[:, i]),
            mu_out=_readonly(self.means[:, o]), slope=_readonly(slope),
            cond_cov=_readonly(cond_cov), prec_chol_in=_readonly(prec_ii),
            precision_in=_readonly(np.matmul(prec_ii, np.swapaxes(prec_ii, 1, 2))),
            log_norm_in=_readonly(log_norm),
            periodic_in={j: self.periodic[d] for j, d in enumerate(in_dims) if d in self.periodic},
            periodic_out={j: self.periodic[d] for j, d in enumerate(out_dims)
                          if d in self.periodic})
        self._cache[in_dims] = terms
        return terms

    def _scalar_terms(self, t: "Regression"):
        """``predict``'s terms for one scalar input as 1-D arrays (kept with the model)."""
        key = ("scalar", t.in_dims)
        scalar = self._cache.get(key)
        if scalar is None:
            scalar = (t.mu_in[:, 0].copy(), -0.5 * t.prec_chol_in[:, 0, 0] ** 2,
                      t.log_norm_in.copy(), t.mu_out, t.slope[:, :, 0].copy(),
                      t.periodic_in.get(0), t.periodic_out)
            self._cache[key] = scalar
        return scalar

    def predict(self, x_in, in_dims: Sequence[int] = (0,), return_cov: bool = False):
        """Gaussian mixture regression: E[x_out | x_in] and optionally Cov[x_out | x_in].

        ``h_k = pi_k N(x_in; mu_k^I, S_k^II) / sum_l ...``,
        ``m_k = mu_k^O + S_k^OI (S_k^II)^-1 (x_in - mu_k^I)``, mean ``sum_k h_k m_k`` and
        covariance ``sum_k h_k (S_k^OO - S_k^OI (S_k^II)^-1 S_k^IO + m_k m_k^T) - mean mean^T``
        (the spread between components included). Periodic input dimensions use wrapped
        differences; periodic outputs are wrapped into their period.

        Parameters
        ----------
        x_in : float, or array of shape (N,) (one input dimension) or (N, len(in_dims))
        in_dims : sequence of int
            Input dimensions; the outputs are the remaining ones in increasing order.
        return_cov : bool

        Returns
        -------
        mean : array, shape (D_out,) for a scalar ``x_in``, else (N, D_out)
        cov : array, shape (D_out, D_out) or (N, D_out, D_out), if ``return_cov``
        """
        if not return_cov and isinstance(x_in, (float, int, np.floating)):
            # the tick's case: one scalar query with terms the model keeps (no lookups beyond one)
            scalar = self._cache.get(("scalar", in_dims)) if type(in_dims) is tuple else None
            if scalar is not None:
                return self._predict_scalar(float(x_in), scalar, scalar[-1])
        self._require_fitted()
        t = self.regression(in_dims)
        if not return_cov and len(t.in_dims) == 1 and isinstance(x_in, (float, int,
                                                                      np.floating)):
            return self._predict_scalar(float(x_in), self._scalar_terms(t), t.periodic_out)
        scalar_input = np.ndim(x_in) == 0
        x = np.asarray(x_in, dtype=float)
        n_in = len(t.in_dims)
        x = x.reshape(-1, n_in) if (x.ndim <= 1) else x
        x = check_finite_2d(x, "x_in", n_cols=n_in)
        diff = differences(x, t.mu_in, t.periodic_in)  # (K, N, I)
        log_w = t.log_norm_in[:, None] - 0.5 * np.einsum(
            "kni,kni->kn", *(2 * [np.matmul(diff, t.prec_chol_in)]))
        h, _ = normalize_log_weights(log_w, axis=0)  # (K, N)
        m = t.mu_out[:, None, :] + np.matmul(diff, np.swapaxes(t.slope, 1, 2))  # (K, N, O)
        mean = np.einsum("kn,kno->no", h, m)
        if return_cov:
            cov = np.einsum("kn,koq->noq", h, t.cond_cov) + np.einsum("kn,kno,knq->noq", h, m, m)
            cov -= mean[:, :, None] * mean[:, None, :]
            cov = symmetrize(cov)
        if t.periodic_out:
            mean = wrap_values(mean, t.periodic_out)
        if scalar_input:
            return (mean[0], cov[0]) if return_cov else mean[0]
        return (mean, cov) if return_cov else mean

    @staticmethod
    def _predict_scalar(s: float, terms, periodic_out) -> np.ndarray:
        mu_i, neg_half_prec, log_norm, mu_o, slope, period, _ = terms
        if not math.isfinite(s):
            raise ValueError(f"x_in must be finite, got {s}")
        d = s - mu_i
        if period is not None:  # the same wrap as the array path's (wrap_columns)
            d = wrap_centered(d, period)
        log_w = log_norm + neg_half_prec * d * d
        w = np.exp(log_w - log_w.max())
        out = (w @ (mu_o + slope * d[:, None])) / w.sum()
        if periodic_out:
            out = wrap_values(out, periodic_out)
        return out

    # ------------------------------------------------------------------ files
    #: class name written in a model file's header, and the arrays a file must hold
    FILE_CLASS = "GMM"
    FILE_ARRAYS = ("priors", "means", "covariances")

    def to_arrays(self) -> tuple[dict, dict]:
        """The model as arrays plus JSON-ready metadata: ``({"priors": (K,), "means": (K, D),
        "covariances": (K, D, D)}, {"periodic", "reg_covar", "tol", "max_iter", "n_samples"}
        and :class:`DataInfo`'s ``columns`` and ``time_base`` when the model has one)``. The
        arrays are the model's own (not copies): do not modify them."""
        self._require_fitted()
        meta = {"periodic": {str(k): v for k, v in self.periodic.items()},
                "reg_covar": self.reg_covar, "tol": self.tol, "max_iter": self.max_iter,
                "n_samples": self.n_samples_}
        if self.data_info is not None:  # added fields: readers before them ignore them
            meta.update(self.data_info.to_header())
        return ({"priors": self.priors, "means": self.means, "covariances": self.covariances},
                meta)

    @classmethod
    def from_arrays(cls, arrays, meta) -> "GMM":
        """The model :meth:`to_arrays` gave (``meta`` may lack the optional fields); raises
        ``KeyError``, ``TypeError`` or ``ValueError`` for parameters it refuses."""
        periodic = {int(k): float(v) for k, v in meta.get("periodic", {}).items()}
        model = cls.from_params(arrays["priors"], arrays["means"], arrays["covariances"],
                                periodic=periodic, reg_covar=float(meta["reg_covar"]),
                                tol=float(meta.get("tol", 1e-5)),
                                max_iter=int(meta.get("max_iter", 500)),
                                data_info=DataInfo.from_header(meta))
        model.n_samples_ = int(meta.get("n_samples", 0))
        return model

    def __repr__(self) -> str:
        state = f"D={self.n_dims}" if self._params is not None else "unfitted"
        return f"GMM(n_components={self.n_components}, periodic={self.periodic}, {state})"


def _circular_mean(pts: np.ndarray, periodic: Mapping[int, float]) -> np.ndarray:
    """Mean of points, circular on the periodic dimensions; shape (D,)."""
    m = pts.mean(axis=0)
    for d, P in periodic.items():
        ang = pts[:, d] * (2 * np.pi / P)
        m[d] = (np.arctan2(np.sin(ang).mean(), np.cos(ang).mean()) % (2 * np.pi)) * P / (2 * np.pi)
    return m


def _kmeanspp_labels(X: np.ndarray, K: int, rng: np.random.Generator, n_iter: int = 10):
    """k-means++ seeding then Lloyd iterations on standardised data; labels, shape (N,)."""
    Z = (X - X.mean(0)) / np.maximum(X.std(0), 1e-12)
    centres = [Z[rng.integers(len(Z))]]
    d2 = np.sum((Z - centres[0]) ** 2, axis=1)
    for _ in range(1, K):
        p = d2 / d2.sum() if d2.sum() > 0 else np.full(len(Z), 1.0 / len(Z))
        centres.append(Z[rng.choice(len(Z), p=p)])
        d2 = np.minimum(d2, np.sum((Z - centres[-1]) ** 2, axis=1))
    C = np.array(centres)
    for _ in range(n_iter):
        labels = np.argmin(((Z[:, None, :] - C[None]) ** 2).sum(-1), axis=1)
        for k in range(K):
            if np.any(labels == k):
                C[k] = Z[labels == k].mean(0)
    labels = np.argmin(((Z[:, None, :] - C[None]) ** 2).sum(-1), axis=1)
    # Give every component at least one point so that no bin is empty.
    for k in range(K):
        if not np.any(labels == k):
            labels[rng.integers(len(Z))] = k
    return labels
