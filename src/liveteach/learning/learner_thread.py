"""The online learner with its updates on a worker thread, for runs on the wall clock.

:class:`ThreadedLearner` is :class:`liveteach.learning.learner.OnlineLearner` (same buffers, batches,
versions) whose :meth:`submit` hands the batch to a :class:`liveteach.learning.worker.UpdateWorker` per
axis instead of learning it in the control thread, and whose :meth:`poll` swaps a finished model
in at the start of a tick through the worker's single-slot handoff. A ``prepare`` hook runs on
the worker after each update (the agent's tabulated reference), so the swap in the tick is a
pointer assignment.

With ``threaded=False`` the worker learns at once and publishes ``latency_ticks`` later, which is
deterministic; the simulated-time scenario keeps the plain :class:`OnlineLearner` (swap at the
tick the batch closed) so that its results do not change.

Batches of one axis are chained on the worker (each learned on the previous result). If two
updates finish between two polls, only the newer is swapped in (it already contains the older
batch); the older one then has no version of its own.
"""
from __future__ import annotations

from typing import Callable

from liveteach.learning.guard import guarded_update
from liveteach.learning.learner import (ModelVersion, OnlineLearner, Rejection, contiguous_arcs,
                                        phase_arc)
from liveteach.learning.worker import UpdateWorker


class BatchRejected(ValueError):
    """A batch refused by :func:`liveteach.learning.guard.guarded_update`; the message is the reason."""


class ThreadedLearner(OnlineLearner):
    """OnlineLearner whose updates run off the control thread.

    Parameters
    ----------
    models, batch_size, alpha, threshold : as :class:`OnlineLearner`
    dt : float
        Control period, s (turns loop times into tick indices for the worker's records).
    threaded : bool
        True (default): a worker thread per axis. False: deterministic, see the module docstring.
    latency_ticks : int
        Simulated-time publication delay, ticks (only with ``threaded=False``).
    prepare : callable(axis, model) -> anything, optional
        Runs on the worker after each update; its result is stored in ``self.prepared[axis]``
        (and the update's ``UpdateRecord.prepared``).
    **kwargs : further :class:`OnlineLearner` arguments (update, flush_on_release, ...).

    Attributes
    ----------
    workers : dict axis -> UpdateWorker
    errors : list of failed updates (``UpdateRecord`` with ``error`` and ``traceback``); a batch
        the guard refused is one, its error ``"BatchRejected: <reason>"``
    """

    def __init__(self, models, batch_size: int = 3000, alpha: float = 10.0,
                 threshold: float = 0.7, *, dt: float = 1e-3, threaded: bool = True,
                 latency_ticks: int = 1, prepare: Callable | None = None, **kwargs):
        super().__init__(models, batch_size, alpha, threshold, **kwargs)
        self.dt = float(dt)
        update, a_ = self._update, self.alpha

        def guarded(model, batch):
            new, reason = guarded_update(model, batch, update, alpha=a_)
            if new is None:
                raise BatchRejected(reason)
            return new

        self.workers = {
            axis: UpdateWorker(guarded, model,
                               threaded=threaded, latency_ticks=latency_ticks,
                               prepare=(lambda mod, _ax=axis: prepare(_ax, mod)) if prepare else None)
            for axis, model in self.models.items()}
        self.prepared: dict = {}
        # per axis, (batch id, points) of the batches handed over and not swapped in yet
        self._flight: dict = {axis: [] for axis in self.models}

    def _tick(self, t: float) -> int:
        return int(round(t / self.dt))

    def submit(self, axis: int, batch, t_first: float, t_closed: float) -> None:
        """Hand one batch to the axis's worker; returns at once."""
        times, self._times = self._times, None
        # the batch's phase arcs are worked out on the worker, not in the tick
        info = lambda: (phase_arc(batch[:, 0]), t_first, t_closed, len(batch),
                        tuple(contiguous_arcs(batch[:, 0], times)) if times is not None else ())
        bid = self.workers[axis].submit(batch, self._tick(t_closed), info=info)
        self._flight[axis].append((bid, len(batch)))

    def poll(self, t: float) -> list[ModelVersion]:
        """At the start of a tick: swap in finished models; returns their new versions.

        ``self.prepared[axis]`` then holds what the ``prepare`` hook made for the new model.
        """
        out = []
        for axis, w in self.workers.items():
            rec = w.poll(self._tick(t))
            if rec is None:
                continue
            phase_range, t_first, t_closed, n, ranges = rec.info
            # this model was learned on top of every batch handed over before it
            self._flight[axis] = [(b, k) for b, k in self._flight[axis] if b > rec.batch_id]
            self._count[axis] += 1
            v = ModelVersion(self._count[axis], axis, rec.model, phase_range, t_first, t_closed,
                             float(t), rec.update_ms, n, ranges)
            self.models[axis] = rec.model
            self.prepared[axis] = rec.prepared
            self.versions.append(v)
            out.append(v)
        return out

    def in_progress(self, axis: int) -> int:
        """As :meth:`OnlineLearner.in_progress`: the buffer while the person fills it and the
        points of the batches handed to the axis's worker and not swapped in yet (a failed
        update's are not)."""
        failed = {r.batch_id for r in self.workers[axis].errors}
        return self._filling(axis) + sum(k for b, k in self._flight[axis] if b not in failed)

    def reset(self, axis: int, model) -> None:
        """As :meth:`OnlineLearner.reset`; the axis's worker drops the batches in flight."""
        super().reset(axis, model)
        self.workers[axis].reset(model)
        self._flight[axis] = []

    @property
    def errors(self) -> list:
        """Failed updates of every axis, in the order they failed."""
        return [e for w in self.workers.values() for e in w.errors]

    @property
    def refusals(self) -> list[Rejection]:
        """Every batch that gave no new model (:attr:`errors`: a refused batch or a failed
        update), per axis in the order they failed, as :class:`Rejection` with the error as its
        ``reason``."""
        out = []
        for axis, w in self.workers.items():
            for e in w.errors:
                info = e.info if isinstance(e.info, tuple) else (None, None, None, 0, ())
                out.append(Rejection(axis, info[1], info[2], int(info[3]), e.error or ""))
        return out

    def finish(self, timeout: float = 10.0) -> None:
        """End of a run: wait until every submitted batch has been learned, then stop the
        workers."""
        self.drain(timeout)
        self.close()

    def drain(self, timeout: float = 10.0) -> None:
        """Wait until every submitted batch has been learned."""
        for w in self.workers.values():
            w.drain(timeout)

    def close(self) -> None:
        """Stop the worker threads."""
        for w in self.workers.values():
            w.close()
