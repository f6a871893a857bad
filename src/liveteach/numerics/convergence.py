"""The stopping rule shared by every EM loop of liveteach (``GMM.fit``, ``HMM.fit``,
``partial.direct_update``), after hmmlearn's ``ConvergenceMonitor`` (hmmlearn/base.py).

Only numpy-free stdlib code: the loops hand it one float per iteration.
"""
from __future__ import annotations

import math


class ConvergenceMonitor:
    """Decides when an EM loop stops, and counts its M-steps.

    Every loop has the same shape: evaluate the log-likelihood ``ll`` of the current parameters
    (the E-step), :meth:`report` it, stop if the monitor says so, else run one M-step::

        monitor = ConvergenceMonitor(tol, n_iter)
        while monitor.running:
            ll = e_step(params)
            if monitor.report(ll):
                break
            params = m_step(params)
        n_iter_, converged_ = monitor.iter, monitor.converged

    The rule: the loop has **converged** when the change of ``ll`` from the previous report is
    less than ``tol`` in absolute value, ``|ll_t - ll_{t-1}| < tol`` (scikit-learn's
    ``BaseMixture.fit`` rule). The first report never converges (its predecessor is ``-inf``);
    a NaN change never converges. The loop also stops, **not** converged, once ``n_iter``
    M-steps have run, without evaluating the parameters they gave (so ``converged`` says that
    the last reported change was below ``tol``, never that the budget ran out; hmmlearn's monitor
    counts the budget as convergence, we do not).

    Why the absolute value: the monitored value is not always an objective that each M-step
    raises. ``direct_update`` monitors the new batch's likelihood under an M-step that pools old
    statistics, and the regularised (``+ reg_covar I``) M-steps of ``GMM`` and ``HMM``, and the
    HMM's M-step with scatter about the old means, are not exact maximisers either; a decrease
    of more than ``tol`` is the parameters still moving, not convergence. (``HMM.fit`` stopped on
    the signed change ``ll_t - ll_{t-1} < tol`` before, hmmlearn's rule; the two rules differ
    only after a decrease of ``tol`` or more: docs/decisions.md, "One stopping rule".)

    Parameters
    ----------
    tol : float, >= 0
        Threshold on the change of the reported value (the loop's unit, e.g. nats per sample).
    n_iter : int
        Largest number of M-steps; ``<= 0`` runs none.

    Attributes
    ----------
    iter : int
        M-steps the loop was told to run: reports that did not stop it.
    converged : bool
    history : list of float
        Every reported value, in order (one more than ``iter`` when the loop converged).
    """

    def __init__(self, tol: float, n_iter: int):
        self.tol = float(tol)
        self.n_iter = int(n_iter)
        self.iter = 0
        self.converged = False
        self.history: list[float] = []

    @property
    def running(self) -> bool:
        """True while the loop should evaluate and report once more."""
        return not self.converged and self.iter < self.n_iter

    def report(self, value: float) -> bool:
        """Record the value of the current parameters; True if the loop stops here (converged).

        When it returns False the caller runs one M-step, counted in :attr:`iter`.
        """
        value = float(value)
        prev = self.history[-1] if self.history else -math.inf
        self.history.append(value)
        if abs(value - prev) < self.tol:
            self.converged = True
            return True
        self.iter += 1
        return False

    def __repr__(self) -> str:
        return (f"ConvergenceMonitor(tol={self.tol!r}, n_iter={self.n_iter}, iter={self.iter}, "
                f"converged={self.converged})")


__all__ = ["ConvergenceMonitor"]
