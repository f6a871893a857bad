"""The estimator :class:`HMM`: validation, the parameters as read-only arrays, the Baum-Welch loop,
generation and refinement as thin calls, and the model as arrays for the files.

What it computes lives in :mod:`liveteach.models.hmm.baum_welch` (E-step, M-step,
initialisation) and :mod:`liveteach.models.hmm.generation` (regression, occupancy, refinement);
the package docstring (:mod:`liveteach.models.hmm`) describes the model and its time column.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from liveteach.models.fitted import StoredModel, fitted_parameter
from liveteach.models.hmm import baum_welch, generation
from liveteach.models.hmm.baum_welch import emission_factors, emissions
from liveteach.numerics.convergence import ConvergenceMonitor
from liveteach.numerics.forward_backward import forward_backward, forward_log_likelihood
from liveteach.numerics.gaussian import NotPositiveDefiniteError, check_finite_2d
from liveteach.numerics.validation import check_choice, check_int, check_real

TOPOLOGIES = ("left-right", "cyclic", "ergodic")
_SUM_TOL = 1e-6  # tolerance on "rows sum to one"


def topology_mask(n_states: int, topology: str) -> np.ndarray:
    """Allowed transitions of a topology.

    ``"left-right"``: ``i -> i`` and ``i -> i+1`` (the last state is absorbing);
    ``"cyclic"``: the same plus ``last -> first`` (a rhythmic skill);
    ``"ergodic"``: every transition.

    Parameters
    ----------
    n_states : int
    topology : str, one of ``TOPOLOGIES``

    Returns
    -------
    mask : bool array, shape (n_states, n_states)
    """
    if topology not in TOPOLOGIES:
        raise ValueError(f"topology must be one of {TOPOLOGIES}, got {topology!r}")
    S = int(n_states)
    if topology == "ergodic":
        return np.ones((S, S), dtype=bool)
    mask = np.eye(S, dtype=bool)
    idx = np.arange(S - 1)
    mask[idx, idx + 1] = True
    if topology == "cyclic":
        mask[S - 1, 0] = True
    return mask


def _readonly(a) -> np.ndarray:
    a = np.array(a, dtype=float, copy=True)
    a.flags.writeable = False
    return a


class HMM(StoredModel):
    """HMM with Gaussian-mixture emissions (full covariances), Baum-Welch, regression, refinement.

    Parameters
    ----------
    n_states : int
        Number of hidden states S, >= 1.
    n_mix : int
        Gaussians per state M, >= 1.
    topology : {"left-right", "cyclic", "ergodic"}
        Allowed transitions (:func:`topology_mask`). Structural zeros of ``startprob`` and
        ``transmat`` (every zero, as in hmmlearn) are kept by every re-estimation.
    reg_covar : float
        Added to the diagonal of every covariance in every M-step (and the initialisation), >= 0.
        In the unit of the observations squared (m^2 for positions in metres; the time column is
        progress, unitless, with ``normalize_time``).
    tol : float
        ``fit`` stops when the log-likelihood per frame (all sequences) changes by less than
        ``tol`` nats in absolute value (:class:`liveteach.numerics.convergence.ConvergenceMonitor`).
    max_iter : int
        Maximum Baum-Welch iterations of ``fit``.
    random_state : int or numpy Generator, optional
        Seed of :meth:`sample`. The K-bins initialisation of ``fit`` is deterministic.
    time_dim : int or None
        Column of the observations that holds time (seconds), the input of the regression in
        :meth:`generate`; ``None`` when the observations carry no time.
    normalize_time : bool
        With ``time_dim`` set: every sequence given to ``fit``, ``weighted_em_step``, ``refine``,
        ``score`` and ``posteriors`` has its time column mapped to the progress
        ``tau = (t - t_0) / (t_end - t_0)`` in [0, 1] before any computation, so the model's time
        column (``means[..., time_dim]``) is progress, demonstrations of different durations
        align start to start and end to end, and the durations in seconds are kept in
        ``time_span``; :meth:`generate` maps progress back to seconds. ``False`` keeps seconds.
        A rhythmic (``"cyclic"``) model revisits its states, so a monotone time column does not
        suit it: give it ``time_dim=None`` (generation by occupancy) or a phase column with
        ``normalize_time=False``.

    Attributes
    ----------
    startprob : array, shape (S,)
    transmat : array, shape (S, S)
    weights : array, shape (S, M)
    means : array, shape (S, M, D)
    covariances : array, shape (S, M, D, D)
        Read-only arrays; every update returns a new HMM.
    time_span_ : tuple (t_start, t_end) or None
        Mean start and end time of the demonstrations (seconds), weighted like the statistics.
    n_samples_ : float or None
        Mean number of frames of the demonstrations (weighted likewise).
    time_span, n_samples
        Read-only aliases of ``time_span_`` and ``n_samples_``, kept for existing scripts (the
        model file keeps the keys ``time_span`` and ``n_samples``).
    n_iter_ : int
    converged_ : bool
    """

    def __init__(self, n_states: int, n_mix: int = 1, topology: str = "left-right",
                 reg_covar: float = 1e-6, tol: float = 1e-4, max_iter: int = 100,
                 random_state=None, time_dim: int | None = 0, normalize_time: bool = True):
        self.n_states = check_int("n_states", n_states, min=1)
        self.n_mix = check_int("n_mix", n_mix, min=1)
        self.topology = check_choice("topology", topology, TOPOLOGIES)
        self.reg_covar = check_real("reg_covar", reg_covar, min=0)
        self.tol = check_real("tol", tol, min=0, finite=False)
        self.max_iter = check_int("max_iter", max_iter, min=1)
        self.random_state = random_state
        self.time_dim = check_int("time_dim", time_dim, min=0, allow_none=True,
                                  note="a column index")
        self.normalize_time = bool(normalize_time)
        self.time_span_: tuple[float, float] | None = None
        self.n_samples_: float | None = None
        self.n_iter_ = 0
        self.converged_ = False
        self._params = None

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_params(cls, startprob, transmat, weights, means, covariances,
                    topology: str = "ergodic", reg_covar: float = 1e-6,
                    time_span: tuple[float, float] | None = None, n_samples: float | None = None,
                    **kwargs) -> "HMM":
        """A model from given parameters, validated.

        Parameters
        ----------
        startprob : array, shape (S,), >= 0, summing to one
        transmat : array, shape (S, S), >= 0, every row summing to one, zero wherever the
            ``topology`` forbids a transition
        weights : array, shape (S, M), >= 0, every row summing to one
        means : array, shape (S, M, D), finite
        covariances : array, shape (S, M, D, D), symmetric positive definite
        topology : str
            Default ``"ergodic"`` (no constraint on ``transmat``).
        reg_covar : float
        time_span : (t_start, t_end), optional
            Duration information for :meth:`generate` (seconds).
        n_samples : float, optional
            Typical number of frames of a demonstration, for :meth:`generate`.
        **kwargs : further constructor arguments (``n_mix`` is taken from ``weights``;
            ``tol``, ``max_iter``, ``random_state``, ``time_dim``).

        Returns
        -------
        HMM

        Raises
        ------
        ValueError
            Naming the parameter (and state / row / entry) that is malformed.
        """
        weights = np.asarray(weights, dtype=float)
        if weights.ndim != 2:
            raise ValueError(f"weights must have shape (S, M), got {weights.shape}")
        S, M = weights.shape
        model = cls(S, n_mix=M, topology=topology, reg_covar=reg_covar, **kwargs)
        model._set_params(startprob, transmat, weights, means, covariances)
        model.time_span_ = None if time_span is None else _check_span(time_span)
        model.n_samples_ = check_real("n_samples", n_samples, min=1, allow_none=True)
        return model

    def _settings(self) -> dict:
        return dict(n_mix=self.n_mix, topology=self.topology, reg_covar=self.reg_covar,
                    tol=self.tol, max_iter=self.max_iter, random_state=self.random_state,
                    time_dim=self.time_dim, normalize_time=self.normalize_time)

    def _new(self, params, time_span, n_samples) -> "HMM":
        m = HMM(self.n_states, **self._settings())
        m._set_params(*params)
        m.time_span_, m.n_samples_ = time_span, n_samples
        return m

    def _set_params(self, startprob, transmat, weights, means, covariances) -> None:
        S, M = self.n_states, self.n_mix
        startprob = np.asarray(startprob, dtype=float)
        transmat = np.asarray(transmat, dtype=float)
        weights = np.asarray(weights, dtype=float)
        means = np.asarray(means, dtype=float)
        covariances = np.asarray(covariances, dtype=float)
        if startprob.shape != (S,):
            raise ValueError(f"startprob must have shape ({S},), got {startprob.shape}")
        if transmat.shape != (S, S):
            raise ValueError(f"transmat must have shape ({S}, {S}), got {transmat.shape}")
        if weights.shape != (S, M):
            raise ValueError(f"weights must have shape ({S}, {M}), got {weights.shape}")
        if means.ndim != 3 or means.shape[:2] != (S, M):
            raise ValueError(f"means must have shape ({S}, {M}, D), got {means.shape}")
        D = means.shape[2]
        if covariances.shape != (S, M, D, D):
            raise ValueError(f"covariances must have shape ({S}, {M}, {D}, {D}), got "
                             f"{covariances.shape}")
        if self.time_dim is not None and not self.time_dim < D:
            raise ValueError(f"time_dim={self.time_dim} does not exist in observations with {D} "
                             f"columns (pass time_dim=None for observations without time)")
        _check_stochastic(startprob[None, :], "startprob", row_word=None)
        _check_stochastic(transmat, "transmat", row_word="row")
        _check_stochastic(weights, "weights", row_word="state")
        forbidden = ~topology_mask(S, self.topology) & (transmat != 0)
        if forbidden.any():
            i, j = np.argwhere(forbidden)[0]
            raise ValueError(f"transmat[{i}, {j}] = {transmat[i, j]:.3g} but a {self.topology} "
                             f"topology has no transition {i} -> {j}")
        if not np.all(np.isfinite(means)):
            i, k = np.argwhere(~np.isfinite(means))[0][:2]
            raise ValueError(f"means of state {i}, mixture {k} are not finite")
        asym = np.abs(covariances - np.swapaxes(covariances, -1, -2)).max(axis=(-1, -2))
        scale = np.abs(covariances).max(axis=(-1, -2)) + 1e-300
        if not np.all(np.isfinite(asym)) or np.any(asym > 1e-8 * scale):
            bad = ~np.isfinite(asym) | (asym > 1e-8 * scale)
            i, k = np.argwhere(bad)[0]
            raise NotPositiveDefiniteError(f"covariance of state {i}, mixture {k} is not "
                                           f"symmetric or not finite")
        try:
            prec = emission_factors(covariances)
        except NotPositiveDefiniteError:
            for i in range(S):
                for k in range(M):
                    try:
                        np.linalg.cholesky(covariances[i, k])
                    except np.linalg.LinAlgError:
                        ev = np.linalg.eigvalsh(covariances[i, k])[0]
                        raise NotPositiveDefiniteError(
                            f"covariance of state {i}, mixture {k} is not positive definite "
                            f"(smallest eigenvalue {ev:.3g})") from None
            raise
        self._params = tuple(_readonly(a) for a in (startprob, transmat, weights, means,
                                                    covariances))
        self._prec = prec
        with np.errstate(divide="ignore"):
            self._log_weights = np.log(self._params[2])

    def _require_fitted(self):
        if self._params is None:
            raise ValueError("this HMM has no parameters yet: call fit(sequences) or use "
                             "HMM.from_params")

    startprob = fitted_parameter(0, "Initial state distribution, shape (S,).")

    transmat = fitted_parameter(
        1, "Transition matrix, ``transmat[i, j] = P(q_{t+1}=j | q_t=i)``, shape (S, S).")

    weights = fitted_parameter(2, "Mixture weights ``c_ik``, shape (S, M).")

    means = fitted_parameter(3, "Component means ``mu_ik``, shape (S, M, D).")

    covariances = fitted_parameter(4, "Component covariances ``Sigma_ik``, shape (S, M, D, D).")

    @property
    def n_dims(self) -> int:
        """Observation dimension D (time column included)."""
        return self.means.shape[2]

    # Kept for existing scripts: the fitted attributes were named without the trailing
    # underscore before they took scikit-learn's style. Read-only; files keep their keys.
    @property
    def time_span(self) -> tuple[float, float] | None:
        """Alias of :attr:`time_span_` (read-only), kept for existing scripts."""
        return self.time_span_

    @property
    def n_samples(self) -> float | None:
        """Alias of :attr:`n_samples_` (read-only), kept for existing scripts."""
        return self.n_samples_

    # ------------------------------------------------------------------ input checks
    def _check_sequences(self, sequences, n_dims: int | None, min_len: int,
                         name: str = "sequences") -> list[np.ndarray]:
        if isinstance(sequences, np.ndarray) and sequences.ndim == 2:
            sequences = [sequences]
        try:
            seqs = list(sequences)
        except TypeError:
            raise ValueError(f"{name} must be a list of arrays of shape (T, D)") from None
        if not seqs:
            raise ValueError(f"{name} is empty: need at least one sequence")
        out = []
        for d, X in enumerate(seqs):
            X = check_finite_2d(X, f"{name}[{d}]")
            if n_dims is None:
                n_dims = X.shape[1]
            if X.shape[1] != n_dims:
                raise ValueError(f"{name}[{d}] has {X.shape[1]} columns, expected {n_dims} "
                                 f"(all sequences must have the same dimensions)")
            if X.shape[0] < min_len:
                raise ValueError(f"{name}[{d}] has {X.shape[0]} frames, fewer than n_states="
                                 f"{self.n_states}")
            if self.time_dim is not None:
                if self.time_dim >= n_dims:
                    raise ValueError(f"{name}[{d}] has {n_dims} columns, so time_dim="
                                     f"{self.time_dim} does not exist (pass time_dim=None for "
                                     f"observations without time)")
                if self.topology != "cyclic":
                    back = np.flatnonzero(np.diff(X[:, self.time_dim]) < 0)
                    if back.size:
                        r = int(back[0]) + 1
                        raise ValueError(f"{name}[{d}]: time (column {self.time_dim}) decreases "
                                         f"at row {r} ({X[r - 1, self.time_dim]:.6g} -> "
                                         f"{X[r, self.time_dim]:.6g}); for observations "
                                         f"without a time column pass time_dim=None")
                if self.normalize_time and not X[-1, self.time_dim] > X[0, self.time_dim]:
                    raise ValueError(f"{name}[{d}]: time (column {self.time_dim}) must end later "
                                     f"than it starts to be normalised, got "
                                     f"{X[0, self.time_dim]:.6g} .. {X[-1, self.time_dim]:.6g}")
            out.append(X)
        return out

    def _model_space(self, X: np.ndarray) -> np.ndarray:
        """A validated sequence in the model's observation space (time as progress if asked)."""
        if self.time_dim is None or not self.normalize_time:
            return X
        td = self.time_dim
        t = X[:, td]
        if not t[-1] > t[0]:
            raise ValueError(f"time (column {td}) must end later than it starts to be "
                             f"normalised, got {t[0]:.6g} .. {t[-1]:.6g}")
        X = X.copy()
        X[:, td] = (t - t[0]) / (t[-1] - t[0])
        return X

    # ------------------------------------------------------------------ inference
    def _emissions(self, X):
        return emissions(X, self._log_weights, self.means, self._prec)

    def score(self, X) -> float:
        """Total log-likelihood ``log p(X | lambda)`` of one sequence (as hmmlearn's ``score``).

        Parameters
        ----------
        X : array, shape (T, D)

        Returns
        -------
        float, nats
        """
        self._require_fitted()
        X = self._model_space(check_finite_2d(X, "X", n_cols=self.n_dims))
        em = self._emissions(X)
        return forward_log_likelihood(em.log_state, self.startprob, self.transmat)

    def posteriors(self, X) -> np.ndarray:
        """State posteriors ``gamma_i(t) = P(q_t = i | X, lambda)`` of one sequence.

        Parameters
        ----------
        X : array, shape (T, D)

        Returns
        -------
        gamma : array, shape (T, S), rows summing to one
        """
        self._require_fitted()
        X = self._model_space(check_finite_2d(X, "X", n_cols=self.n_dims))
        return forward_backward(self._emissions(X).log_state, self.startprob,
                                self.transmat).gamma

    # ------------------------------------------------------------------ Baum-Welch
    def _statistics(self, seqs: list[np.ndarray], w: np.ndarray, align: str = "joint"):
        """Weighted E-step statistics over sequences (model space): (Statistics, total log-lik)."""
        if align not in ("joint", "time"):
            raise ValueError(f"align must be 'joint' or 'time', got {align!r}")
        if align == "time" and self.time_dim is None:
            raise ValueError("align='time' needs a time dimension; this HMM has time_dim=None")
        active = [(X, wd) for X, wd in zip(seqs, w) if wd != 0]
        ems = [self._emissions(X) for X, _ in active]
        if align == "time":
            ems = [baum_welch.time_emissions(X, em, self._log_weights, self.means,
                                             self.covariances, self.time_dim)
                   for (X, _), em in zip(active, ems)]
        return baum_welch.e_step(ems, [wd for _, wd in active], self.startprob, self.transmat)

    def _m_step(self, st) -> tuple[np.ndarray, ...]:
        """The SAPHARI re-estimation from weighted statistics (:func:`baum_welch.m_step`)."""
        return baum_welch.m_step(st, *self._params, self.reg_covar)

    def _summary(self, seqs, w):
        """Weighted mean duration information of the sequences (time_span, n_samples)."""
        w = np.asarray(w, dtype=float) / np.sum(w)
        n = float(np.dot(w, [len(X) for X in seqs]))
        span = None
        if self.time_dim is not None:
            t0 = float(np.dot(w, [X[0, self.time_dim] for X in seqs]))
            t1 = float(np.dot(w, [X[-1, self.time_dim] for X in seqs]))
            span = (t0, t1) if t1 > t0 else None
        return span, n

    def weighted_em_step(self, sequences: Sequence[np.ndarray], weights,
                         align: str = "joint") -> "HMM":
        """One Baum-Welch re-estimation with per-sequence weights: the SAPHARI equations.

        With ``gamma_i^d(t)``, ``gamma_ik^d(t)`` and ``xi_ij^d(t)`` from forward-backward on
        sequence ``d`` under the current model and ``w^d`` its weight::

            pi_i'    = sum_d w^d gamma_i^d(1) / sum_d w^d
            A_ij'    = sum_d w^d sum_{t<T_d} xi_ij^d(t) / sum_d w^d sum_{t<T_d} gamma_i^d(t)
            c_ik'    = sum_d w^d sum_t gamma_ik^d(t) / sum_d w^d sum_t gamma_i^d(t)
            mu_ik'   = sum_d w^d sum_t gamma_ik^d(t) o^d(t) / N_ik,
                       N_ik = sum_d w^d sum_t gamma_ik^d(t)
            Sigma_ik' = sum_d w^d sum_t gamma_ik^d(t) (o^d(t) - mu_ik)(o^d(t) - mu_ik)^T / N_ik
                        + reg_covar I

        (:func:`liveteach.models.hmm.baum_welch.e_step` and
        :func:`~liveteach.models.hmm.baum_welch.m_step`.) The covariance statistics are centred
        on the **old** means ``mu_ik``, as the report writes them (and as hmmlearn's GMMHMM
        accumulates them); this equals the ML scatter about the new mean plus
        ``(mu_ik' - mu_ik)(mu_ik' - mu_ik)^T``, so a correction that moves a mean also widens
        that Gaussian. The ``pi`` of the report is normalised by ``sum_d w^d`` so that any
        positive weights give a distribution. Zeros of ``pi`` and ``A`` stay zero (topology). A
        state or component that the frames do not visit (statistics below 1e-10 of the total
        weighted frame count) keeps its old parameters.
        ``time_span`` and ``n_samples`` become the weighted means over the sequences.

        ``align`` chooses the observation model of the E-step that yields ``gamma`` and ``xi``:
        ``"joint"`` (default, the plain Baum-Welch E-step, identical to hmmlearn's) uses the full
        emissions ``B_i(o)``; ``"time"`` uses only the time marginals
        ``sum_k c_ik N(t; mu_ik^t, s_ik^tt)`` (needs ``time_dim``), so each frame is attributed to
        the states active at its time whatever its position, the analogue for the HMM of the
        phase-marginal E-step of DESIGN decision 3. The M-step is the same in both cases.

        Parameters
        ----------
        sequences : list of arrays, shape (T_d, D), T_d >= n_states
        weights : array-like, shape (n_sequences,), >= 0 with a positive sum
        align : {"joint", "time"}

        Returns
        -------
        HMM, a new model (this one is unchanged)
        """
        self._require_fitted()
        seqs = self._check_sequences(sequences, self.n_dims, self.n_states)
        w = np.asarray(weights, dtype=float).reshape(-1)
        if w.shape != (len(seqs),):
            raise ValueError(f"weights has {w.size} entries for {len(seqs)} sequences")
        if not np.all(np.isfinite(w)) or np.any(w < 0) or not w.sum() > 0:
            raise ValueError(f"weights must be finite, >= 0 and not all zero, got {w}")
        st, _ = self._statistics([self._model_space(X) for X in seqs], w, align)
        span, n = self._summary(seqs, w)
        return self._new(self._m_step(st), span, n)

    def fit(self, sequences: Sequence[np.ndarray], align: str = "joint") -> "HMM":
        """Baum-Welch over several demonstrations of possibly different lengths.

        Initialisation: K-bins (:func:`liveteach.models.hmm.baum_welch.k_bins`, deterministic):
        every demonstration is cut into ``n_states`` consecutive segments of (nearly) equal
        length, each into ``n_mix`` sub-segments, which give the first Gaussians; ``A`` starts
        from the mean segment lengths and ``pi`` in state 0. K-bins reads every demonstration as
        one pass through the states (for ``"cyclic"``: one cycle, so the ``last -> first``
        transition is learned only if the data show it). Then Baum-Welch (all weights one) until
        the log-likelihood per frame changes by less than ``tol``
        (:class:`liveteach.numerics.convergence.ConvergenceMonitor`).

        ``align="joint"`` (default) is plain Baum-Welch: maximum likelihood of the full model.
        With few demonstrations that differ in path, maximum likelihood tends to give some states
        to a subset of the demonstrations, the others passing through them in one frame
        ("route splitting"; measured in docs/decisions.md, "hmm: refinements align by time").
        The generated mean stays smooth, but those states, broad in time,
        make later refinements wobble. ``align="time"`` takes the E-step from the time marginals
        only (see :meth:`weighted_em_step`): every demonstration then visits every state over
        the same part of its progress, the time parameters follow EM for the time-only HMM (its
        likelihood is the convergence measure), and the spatial parameters are the weighted
        statistics of the frames so aligned.

        Parameters
        ----------
        sequences : list of arrays, shape (T_d, D), T_d >= n_states; or one (T, D) array.
            With ``time_dim`` set, that column is time and must not decrease (except cyclic).
        align : {"joint", "time"}

        Returns
        -------
        self, with ``n_iter_``, ``converged_``, ``time_span_`` and ``n_samples_`` set.
        """
        raw = self._check_sequences(sequences, None, self.n_states)
        seqs = [self._model_space(X) for X in raw]
        self._set_params(*baum_welch.k_bins(seqs, self.n_states, self.n_mix, self.topology,
                                            self.reg_covar))
        w = np.ones(len(seqs))
        n_frames = sum(len(X) for X in seqs)
        monitor = ConvergenceMonitor(self.tol, self.max_iter)
        while monitor.running:
            st, ll = self._statistics(seqs, w, align)
            if monitor.report(ll / n_frames):
                break
            self._set_params(*self._m_step(st))
        self.n_iter_, self.converged_ = monitor.iter, monitor.converged
        self.time_span_, self.n_samples_ = self._summary(raw, w)
        return self

    # ------------------------------------------------------------------ generation
    def state_weights(self, n_steps: int | None = None) -> np.ndarray:
        """Prior weight of each state in the regression: its expected share of the frames.

        ``w_i = (1/n) sum_{t=0}^{n-1} (pi A^t)_i`` with ``n`` the demonstrations' mean length
        ``n_samples`` (or ``n_steps`` if the model has no ``n_samples``): the expected fraction of
        the motion spent in state ``i`` under the model's own Markov chain
        (:func:`liveteach.models.hmm.generation.state_weights`).

        Parameters
        ----------
        n_steps : int, optional

        Returns
        -------
        array, shape (S,), summing to one
        """
        self._require_fitted()
        n = int(round(self.n_samples_)) if self.n_samples_ else n_steps
        if not n or n < 1:
            raise ValueError("the model has no n_samples; pass n_steps")
        return generation.state_weights(self.startprob, self.transmat, int(n))

    def generation_times(self, n_steps: int | None = None, duration: float | None = None,
                         rate: float | None = None) -> np.ndarray:
        """Query times of :meth:`generate` (seconds), shape (n_steps,).

        Start at ``time_span[0]``; ``duration`` defaults to the demonstrations' mean duration;
        the number of steps is ``n_steps``, or ``round(duration * rate) + 1`` with ``rate``
        defaulting to the demonstrations' mean rate ``(n_samples - 1) / (t_end - t_start)``.
        Without a stored ``time_span`` (a model built by ``from_params`` without one) the span is
        estimated from the time marginals as ``[min(mu_t - sqrt(3) sigma_t),
        max(mu_t + sqrt(3) sigma_t)]`` (exact for states covering uniform time segments).

        Parameters
        ----------
        n_steps : int, optional, >= 2
        duration : float, optional, seconds
        rate : float, optional, Hz (not together with ``n_steps``)

        Returns
        -------
        times : array, shape (n_steps,), seconds
        """
        self._require_fitted()
        if self.time_dim is None:
            raise ValueError("this HMM has no time dimension (time_dim=None): generate by n_steps")
        span = self.time_span_
        if span is None:
            td = self.time_dim
            span = generation.span_from_time_marginals(self.means[:, :, td],
                                                       self.covariances[:, :, td, td])
        return generation.generation_times(span, self.n_samples_, n_steps, duration, rate)

    def generate(self, n_steps: int | None = None, duration: float | None = None,
                 rate: float | None = None, return_cov: bool = False):
        """A smooth trajectory from the model by time-driven Gaussian regression.

        With a time column (``time_dim``), DESIGN decision 9, "HMM generation" over time: every
        component ``(i, k)`` is a joint Gaussian over time ``t`` and the outputs ``x`` (the other
        columns); at each query time (:meth:`generation_times`)::

            h_ik(t) = w_i c_ik N(t; mu_ik^t, s_ik^tt) / sum_jl w_j c_jl N(t; mu_jl^t, s_jl^tt)
            m_ik(t) = mu_ik^x + Sigma_ik^xt / s_ik^tt (t - mu_ik^t)
            x(t)    = sum_ik h_ik(t) m_ik(t)
            Cov(t)  = sum_ik h_ik(t) (Sigma_ik^xx - Sigma_ik^xt Sigma_ik^tx / s_ik^tt
                                      + m_ik m_ik^T) - x x^T

        with ``w_i`` the state's expected share of the motion (:meth:`state_weights`;
        :func:`liveteach.models.hmm.generation.time_regression`). The trajectory is infinitely
        differentiable (ratios of Gaussians in ``t``) and spans the demonstrations' mean duration
        unless told otherwise. Where neighbouring states have narrow time Gaussians the hand-over
        between their regression lines is quick, so the jerk there is well above a minimum-jerk
        motion's (measured in docs/decisions.md, "hmm: refinements align by time").
        With ``normalize_time`` the regression input is the progress
        ``tau = linspace(0, 1, n_steps)`` and the returned time column is
        ``t_start + tau * duration`` (seconds), so the whole motion is played in ``duration``.

        Without a time column (``time_dim=None``) the state occupancy is propagated through the
        transition matrix, one step per frame, ``p_t = pi A^t``, and
        ``x(t) = sum_ik p_t(i) c_ik mu_ik`` with the matching mixture covariance
        (:func:`liveteach.models.hmm.generation.occupancy_regression`);
        ``duration`` and ``rate`` do not apply and ``n_steps`` defaults to ``n_samples``. The
        geometric state durations spread ``p_t`` as ``t`` grows, so this mean is smoother and
        lags the demonstrations toward the end (and, for a cyclic model, fades to the stationary
        mean over a few cycles); the time-driven regression has no such drift.

        Parameters
        ----------
        n_steps : int, optional
        duration : float, optional, seconds
        rate : float, optional, Hz
        return_cov : bool

        Returns
        -------
        X : array, shape (n_steps, D)
            Same columns as the demonstrations (time column = the query times).
        cov : array, shape (n_steps, D_out, D_out), if ``return_cov``
            Covariance of the non-time columns (all D columns when ``time_dim`` is None).
        """
        self._require_fitted()
        if self.time_dim is None:
            if duration is not None or rate is not None:
                raise ValueError("duration and rate need a time dimension; this HMM has "
                                 "time_dim=None, pass n_steps")
            n = n_steps if n_steps is not None else (
                int(round(self.n_samples_)) if self.n_samples_ else None)
            if n is None or isinstance(n, bool) or int(n) < 1:
                raise ValueError(f"n_steps must be an integer >= 1, got {n_steps!r}")
            p = generation.occupancy(self.startprob, self.transmat, int(n))  # (n, S)
            return generation.occupancy_regression(p, self.weights, self.means,
                                                   self.covariances, return_cov)
        times = self.generation_times(n_steps, duration, rate)
        tau = np.linspace(0.0, 1.0, len(times)) if self.normalize_time else times
        out = [d for d in range(self.n_dims) if d != self.time_dim]
        X = np.empty((len(times), self.n_dims))
        X[:, self.time_dim] = times
        reg = generation.time_regression(tau, self.state_weights(len(times)), self.weights,
                                         self.means, self.covariances, self.time_dim,
                                         self.reg_covar, return_cov)
        if not return_cov:
            X[:, out] = reg
            return X
        X[:, out], cov = reg
        return X, cov

    def refine(self, new_demo, forgetting: float = 0.5, align: str | None = None) -> "HMM":
        """Incremental refinement with a forgetting factor (report, section 3; DESIGN decision 10).

        One :meth:`weighted_em_step` over two sequences: ``new_demo`` with weight ``eta =
        forgetting`` and the trajectory the current model generates (:meth:`generate` with its
        defaults: the demonstrations' mean duration and rate) with weight ``1 - eta``
        (:func:`liveteach.models.hmm.generation.refine`). No old data is kept; the generated
        trajectory stands for everything learned so far.

        Alignment (our choice where the report is silent): by default (``align=None``) a model
        with a time column aligns both sequences to the states by time (``align="time"`` of
        :meth:`weighted_em_step`); a model without one uses the joint E-step. The reason: a
        correction is, by design, far from the old path at the place it corrects (a new goal
        100 mm away is some 40 standard deviations of the end state), and the joint E-step then
        hands those frames to whichever state is broadest, so the end states never see the
        correction (``tests/test_hmm.py``; the figures: ``docs/decisions.md``, "hmm"). With time
        alignment the end point's error after n refinements is about (1 - eta)^n of the offset
        plus the demonstrations' scatter. Aligning by time attributes every corrected frame to
        the state active at that time, and the report's M-step moves that state by ``eta`` of
        the correction.
        ``align="joint"`` gives the E-step of plain Baum-Welch.

        Parameters
        ----------
        new_demo : array, shape (T, D), T >= n_states, same columns as the model
        forgetting : float in (0, 1]
        align : {None, "joint", "time"}

        Returns
        -------
        HMM, a new model
        """
        self._require_fitted()
        try:
            eta = float(forgetting)
        except (TypeError, ValueError):
            raise ValueError(f"forgetting must be a number in (0, 1], got {forgetting!r}") \
                from None
        if not (np.isfinite(eta) and 0.0 < eta <= 1.0):
            raise ValueError(f"forgetting must be in (0, 1], got {forgetting!r}")
        new_demo = self._check_sequences([new_demo], self.n_dims, self.n_states,
                                         name="new_demo")[0]
        if align is None:
            align = "joint" if self.time_dim is None else "time"
        return generation.refine(self, new_demo, eta, align)

    def sample(self, n_steps: int, random_state=None) -> tuple[np.ndarray, np.ndarray]:
        """Draw one sequence from the model (state path by the Markov chain, then emissions).

        Parameters
        ----------
        n_steps : int, >= 1
        random_state : int or Generator, optional (default: the model's ``random_state``)

        Returns
        -------
        X : array, shape (n_steps, D)
        states : int array, shape (n_steps,)
        """
        self._require_fitted()
        if isinstance(n_steps, bool) or int(n_steps) < 1:
            raise ValueError(f"n_steps must be an integer >= 1, got {n_steps!r}")
        rng = np.random.default_rng(self.random_state if random_state is None else random_state)
        n = int(n_steps)
        S = self.n_states
        states = np.empty(n, dtype=int)
        states[0] = rng.choice(S, p=self.startprob)
        for t in range(1, n):
            states[t] = rng.choice(S, p=self.transmat[states[t - 1]])
        chol = np.linalg.cholesky(self.covariances)
        X = np.empty((n, self.n_dims))
        for t, i in enumerate(states):
            k = rng.choice(self.n_mix, p=self.weights[i])
            X[t] = self.means[i, k] + chol[i, k] @ rng.standard_normal(self.n_dims)
        return X, states

    # ------------------------------------------------------------------ files
    #: class name written in a model file's header, and the arrays a file must hold
    FILE_CLASS = "HMM"
    FILE_ARRAYS = ("startprob", "transmat", "weights", "means", "covariances")

    def to_arrays(self) -> tuple[dict, dict]:
        """The model as arrays (``startprob`` (S,), ``transmat`` (S, S), ``weights`` (S, M),
        ``means`` (S, M, D), ``covariances`` (S, M, D, D)) plus JSON-ready metadata (topology,
        settings, time span, fit statistics). The arrays are the model's own, not copies."""
        self._require_fitted()
        return ({"startprob": self.startprob, "transmat": self.transmat,
                 "weights": self.weights, "means": self.means,
                 "covariances": self.covariances},
                {"n_states": self.n_states, "n_mix": self.n_mix,
                 "topology": self.topology, "reg_covar": self.reg_covar,
                 "tol": self.tol, "max_iter": self.max_iter,
                 "time_dim": self.time_dim, "normalize_time": self.normalize_time,
                 "time_span": None if self.time_span_ is None else list(self.time_span_),
                 "n_samples": self.n_samples_, "n_iter": self.n_iter_,
                 "converged": self.converged_})

    @classmethod
    def from_arrays(cls, arrays, meta) -> "HMM":
        """The model :meth:`to_arrays` gave; raises ``KeyError``, ``TypeError`` or
        ``ValueError`` for parameters it refuses."""
        span = meta.get("time_span")
        model = cls.from_params(*(arrays[n] for n in cls.FILE_ARRAYS),
                                topology=str(meta["topology"]),
                                reg_covar=float(meta["reg_covar"]),
                                time_span=None if span is None else tuple(span),
                                n_samples=meta.get("n_samples"),
                                tol=float(meta.get("tol", 1e-4)),
                                max_iter=int(meta.get("max_iter", 100)),
                                time_dim=meta.get("time_dim"),
                                normalize_time=bool(meta.get("normalize_time", True)))
        model.n_iter_ = int(meta.get("n_iter", 0))
        model.converged_ = bool(meta.get("converged", False))
        return model

    def __repr__(self) -> str:
        dims = f"D={self.n_dims}" if self._params is not None else "unfitted"
        return (f"HMM(n_states={self.n_states}, n_mix={self.n_mix}, topology={self.topology!r}, "
                f"time_dim={self.time_dim}, {dims})")


def _check_stochastic(P: np.ndarray, name: str, row_word: str | None) -> None:
    """Entries finite and >= 0, rows summing to one; ValueError naming the bad row."""
    where = (lambda r: "") if row_word is None else (lambda r: f" {row_word} {r}")
    bad = ~np.isfinite(P) | (P < 0)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise ValueError(f"{name}{where(r)} has an entry that is negative or not finite "
                         f"({P[r, c]!r})")
    sums = P.sum(axis=1)
    off = np.abs(sums - 1.0) > _SUM_TOL
    if off.any():
        r = int(np.argmax(off))
        raise ValueError(f"{name}{where(r)} sums to {sums[r]:.9g}, not 1")


def _check_span(span) -> tuple[float, float]:
    try:
        t0, t1 = (float(v) for v in span)
    except (TypeError, ValueError):
        raise ValueError(f"time_span must be (t_start, t_end), got {span!r}") from None
    if not (np.isfinite(t0) and np.isfinite(t1) and t1 > t0):
        raise ValueError(f"time_span must be finite with t_end > t_start, got {span!r}")
    return (t0, t1)
