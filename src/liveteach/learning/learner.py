"""The online learner that updates the models in mini batches (the agent that replays them:
:mod:`liveteach.control.agent`).

Learner (:class:`OnlineLearner`)
--------------------------------
Per-axis buffers fill with ``(s, x_i)`` while axis ``i``'s dominance exceeds the threshold (0.7);
a sample with a non-finite phase or position is never buffered (it is counted in ``rejected``).
Each full buffer of ``batch_size`` points is one batch: it is handed to :meth:`submit`, which runs
the update (by default ``seed_update``: ``partial_update(model, batch, alpha,
input_marginal="seed")``, one iteration of the seed's modified EM, the paper's method). The
result is not used until :meth:`poll` swaps it in at a tick boundary, so the control loop always
works with a complete model. Every model version is kept (:class:`ModelVersion`) with its batch's
phase range and the times it was recorded, learned and swapped in.

**Flush on release** (option ``flush_on_release``, off by default, i.e. exactly the seed's fixed
batches). The seed reads a fall of the operator's energy as "the end of the modification". With
fixed batches, the points recorded after the last full batch of one intervention wait in the
buffer and fill the first part of the next intervention's batch (which then mixes two modified
regions), and the tail of the last intervention is never learned. With the option on, when an
axis's dominance falls back to or below the threshold (the operator hands back) and its buffer
holds at least ``min_flush`` points, the partial buffer is learned at once as a smaller batch (same
update, same ``alpha``); a shorter buffer (a brief excursion over the threshold) is kept and joins
the next batch. ``min_flush`` defaults to ``10 x n_components`` of the axis's model: with fewer
points the ``alpha`` prior weight of each component is not small against the responsibilities a
component collects.

In simulated time the update runs synchronously inside ``submit`` (its wall-clock duration is
measured and recorded); a worker thread only has to replace :meth:`submit` (queue the batch) and
:meth:`poll` (collect finished updates), the bookkeeping stays the same.
"""
from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from liveteach.learning.guard import guarded_update
from liveteach.models.partial import partial_update

from liveteach.numerics.phase import shortest_arc, wrap
from liveteach.numerics.validation import InvalidParameterError, check_int, check_real

TWO_PI = 2.0 * np.pi

#: The learner's default update: the seed's modified EM exactly as the paper writes it (eq. (3)
#: and its M-step). ``partial_update``'s own default is the local variant
#: ``input_marginal="local"``, which the peg-in-hole experiment, the faults, the sweeps and the
#: teaching sessions pass to the learner (``scenarios.peg_in_hole.config.INPUT_MARGINAL``).
seed_update = functools.partial(partial_update, input_marginal="seed")


def phase_arc(phases: np.ndarray) -> tuple[float, float]:
    """Smallest arc of the circle [0, 2*pi) that holds every phase (the rhythmic phase's
    :func:`liveteach.numerics.phase.shortest_arc`).

    Parameters
    ----------
    phases : array, shape (N,), radians

    Returns
    -------
    (start, end) : floats with ``0 <= start < 2*pi`` and ``start <= end < start + 2*pi``; the arc
    runs counter-clockwise from ``start`` to ``end`` (``end`` may exceed ``2*pi`` when it wraps).
    """
    return shortest_arc(phases, TWO_PI)


def contiguous_arcs(phases, times, gap: float = 0.0015) -> list[tuple[float, float]]:
    """Phase arcs of the runs of consecutive samples (a new run wherever time jumps by > ``gap``).

    Parameters
    ----------
    phases, times : arrays, shape (N,)
        Phases (rad) and control-loop times (s) of the samples, in time order.
    gap : float
        Largest time step (s) inside a run.

    Returns
    -------
    list of (start, end) arcs, see :func:`phase_arc`.
    """
    phases, times = np.asarray(phases, float), np.asarray(times, float)
    if phases.size == 0:
        return []
    cuts = np.flatnonzero(np.diff(times) > gap) + 1
    return [phase_arc(p) for p in np.split(phases, cuts)]


def in_arcs(phases, arcs) -> np.ndarray:
    """Boolean mask of the phases (radians, any shape) that lie in any of the ``(start, end)`` arcs."""
    s = np.asarray(phases, dtype=float)
    out = np.zeros(s.shape, dtype=bool)
    for a, b in arcs:
        out |= wrap(s - a) <= (b - a)
    return out


@dataclass(frozen=True)
class ModelVersion:
    """One model version of one axis.

    Attributes
    ----------
    version : int
        0 for the original model, then 1, 2, ... per axis.
    axis : int
    model : object
        The model (a GMM), immutable.
    phase_range : tuple of float or None
        Arc ``(start, end)`` (radians, see :func:`phase_arc`) covering the batch that produced it.
    phase_ranges : list of tuple
        Arcs of the batch's runs of consecutive samples (a batch may span several
        interventions; the single ``phase_range`` then also covers the phases in between).
    t_first, t_closed : float or None
        Control-loop time (s) of the batch's first sample and of the sample that filled it.
    t_swapped : float or None
        Control-loop time (s) at which the model was swapped in.
    update_ms : float or None
        Wall-clock duration of the update, ms.
    n_points : int
    """

    version: int
    axis: int
    model: object
    phase_range: tuple | None = None
    t_first: float | None = None
    t_closed: float | None = None
    t_swapped: float | None = None
    update_ms: float | None = None
    n_points: int = 0
    phase_ranges: tuple = ()


@dataclass
class Rejection:
    """A batch the learner refused (:func:`liveteach.learning.guard.guarded_update`), with the reason."""

    axis: int
    t_first: float | None
    t_closed: float | None
    n_points: int
    reason: str


class OnlineLearner:
    """Per-axis mini-batch learner.

    Parameters
    ----------
    models : mapping axis -> model
        The original model of each axis that learns (e.g. ``{1: gmm_y}``).
    batch_size : int
        Points per batch (3000 in the seed); must be >= the models' number of components.
    alpha : float
        Weight of the old model in the update (10 in the seed), >= 0.
    threshold : float
        Dominance above which samples are buffered, in (0.1, 0.9) (0.7 in the seed).
    update : callable, optional
        ``update(model, X_batch, alpha) -> model``; default :data:`seed_update`, the seed's
        formula (``partial_update(..., input_marginal="seed")``); pass ``partial_update`` for the
        local variant, which the experiments use.
    clock : callable
        Wall clock for the update timing (``time.perf_counter``).
    flush_on_release : bool
        Learn a partial buffer as a smaller batch when the dominance falls back to or below the
        threshold (see the module docstring). Off by default (the seed's fixed batches).
    min_flush : int, optional
        Smallest partial buffer that is flushed, points; default ``10 x`` the largest number of
        components of the models; must lie in ``[n_components, batch_size]``.

    Attributes
    ----------
    models : dict axis -> model
        The models in use now.
    versions : list of ModelVersion
        Every version, originals first, in the order they were swapped in.
    rejected : int
        Samples not buffered because they were not finite.
    rejections : list of Rejection
        Batches the guard refused (the model in use stayed); see :attr:`refusals`.
    prepared : dict axis -> object
        What a ``prepare`` hook made for the newest model of an axis; empty here (the agent
        tabulates a new model itself), filled by :class:`liveteach.learning.learner_thread.ThreadedLearner`.
    workers : dict axis -> UpdateWorker
        The update workers; none here (updates run in :meth:`submit`).

    The interface a control loop uses, the same for both learners: :meth:`offer` every tick,
    :meth:`poll` at a tick's start, :attr:`prepared`, :attr:`refusals`, :attr:`workers` and
    :meth:`finish` at the end of a run.
    """

    def __init__(self, models, batch_size: int = 3000, alpha: float = 10.0,
                 threshold: float = 0.7, update: Callable | None = None,
                 clock: Callable[[], float] = time.perf_counter, flush_on_release: bool = False,
                 min_flush: int | None = None):
        n_comp = max(getattr(m, "n_components", 1) for m in dict(models).values())
        check_learning_params(batch_size, alpha, threshold, n_comp)
        if min_flush is None:
            min_flush = min(10 * n_comp, int(batch_size))
        if (isinstance(min_flush, bool) or not isinstance(min_flush, (int, np.integer))
                or not n_comp <= min_flush <= batch_size):
            raise ValueError(f"min_flush must be an integer in [n_components, batch_size] = "
                             f"[{n_comp}, {batch_size}], got {min_flush!r}")
        self.flush_on_release = bool(flush_on_release)
        self.min_flush = int(min_flush)
        if update is None:
            update = seed_update
        self.models = dict(models)
        self.batch_size = int(batch_size)
        self.alpha = float(alpha)
        self.threshold = float(threshold)
        self._update = update
        self._clock = clock
        self._buf = {a: np.empty((self.batch_size, 3)) for a in self.models}  # s, x, t
        self._fill = {a: 0 for a in self.models}
        self._t_first = {a: None for a in self.models}
        self._t_offer = None  # the last offered sample's time
        self._pending: list[ModelVersion] = []
        self._times = None  # control-loop times of the batch being submitted
        self._count = {a: 0 for a in self.models}
        self.versions = [ModelVersion(0, a, m) for a, m in self.models.items()]
        self.rejections: list[Rejection] = []
        self.rejected = 0
        self.prepared: dict = {}
        self.workers: dict = {}

    def offer(self, t: float, s: float, x: Sequence[float], gamma: Sequence[float]) -> None:
        """Offer one control tick's sample.

        Parameters
        ----------
        t : float
            Control-loop time, s.
        s : float
            Phase, radians.
        x : sequence, shape (n_axes,)
            Slave position, m.
        gamma : sequence, shape (n_axes,)
            Operator dominance.
        """
        thr = self.threshold
        self._t_offer = t
        for a in self._buf:
            if gamma[a] <= thr:
                if self.flush_on_release and self._fill[a] >= self.min_flush:
                    self.flush(a)
                continue
            xa = x[a]
            if not (math.isfinite(s) and math.isfinite(xa)):
                self.rejected += 1
                continue
            i = self._fill[a]
            if i == 0:
                self._t_first[a] = t
            buf = self._buf[a]
            buf[i, 0] = s
            buf[i, 1] = xa
            buf[i, 2] = t
            i += 1
            if i == self.batch_size:
                self._fill[a] = 0
                self._times = buf[:, 2].copy()  # the runs' arcs are found in submit
                self.submit(a, buf[:, :2].copy(), self._t_first[a], t)
            else:
                self._fill[a] = i

    def flush(self, axis: int) -> bool:
        """Learn ``axis``'s partial buffer now as a smaller batch (if it holds any point).

        The batch's ``t_closed`` is the time of its last sample.

        Parameters
        ----------
        axis : int

        Returns
        -------
        bool, whether a batch was submitted.
        """
        i = self._fill[axis]
        if i == 0:
            return False
        buf = self._buf[axis]
        self._fill[axis] = 0
        self._times = buf[:i, 2].copy()
        self.submit(axis, buf[:i, :2].copy(), self._t_first[axis], float(buf[i - 1, 2]))
        return True

    def _batch_ranges(self, batch) -> tuple:
        """Arcs of the runs of consecutive samples of the batch being submitted."""
        times, self._times = self._times, None
        return tuple(contiguous_arcs(batch[:, 0], times)) if times is not None else ()

    def buffered(self, axis: int) -> int:
        """Points waiting in ``axis``'s buffer."""
        return self._fill[axis]

    def _filling(self, axis: int) -> int:
        """The buffer's points while the person is giving them (the last offered sample is in
        it), else 0: a short remainder left after letting go waits for the next correction
        and is not one in progress."""
        i = self._fill[axis]
        return i if i and self._buf[axis][i - 1, 2] == self._t_offer else 0

    def in_progress(self, axis: int) -> int:
        """Points of ``axis`` of a correction not in a swapped-in model yet: the buffer while the
        person fills it and the batches learned or being learned but not swapped in (0: every
        correction so far is in the model in use)."""
        return self._filling(axis) + sum(v.n_points for v in self._pending if v.axis == axis)

    def submit(self, axis: int, batch: np.ndarray, t_first: float, t_closed: float) -> None:
        """Learn one batch (full, or a flushed partial buffer); the result waits for :meth:`poll`.

        Parameters
        ----------
        axis : int
        batch : array, shape (n, 2)
            Columns: phase (rad), position (m); ``n = batch_size`` except for a flushed partial
            buffer.
        t_first, t_closed : float
            Control-loop times of the batch's first and last samples, s.
        """
        t0 = self._clock()
        new, reason = guarded_update(self.models[axis], batch, self._update, alpha=self.alpha)
        ms = (self._clock() - t0) * 1e3
        ranges = self._batch_ranges(batch)
        if new is None:  # the model in use stays; the reason is kept
            self.rejections.append(Rejection(axis, t_first, t_closed, len(batch), reason))
            return
        self._pending.append(ModelVersion(0, axis, new, phase_arc(batch[:, 0]), t_first, t_closed,
                                          None, ms, len(batch), ranges))

    def poll(self, t: float) -> list[ModelVersion]:
        """Swap finished updates in (call at a tick boundary); returns the new versions."""
        if not self._pending:
            return []
        out = []
        for v in self._pending:
            self._count[v.axis] += 1
            v = ModelVersion(self._count[v.axis], v.axis, v.model, v.phase_range, v.t_first,
                             v.t_closed, float(t), v.update_ms, v.n_points, v.phase_ranges)
            self.models[v.axis] = v.model
            self.versions.append(v)
            out.append(v)
        self._pending = []
        return out

    def reset(self, axis: int, model) -> None:
        """Undo: ``model`` (an earlier version) is the one in use on ``axis`` and the one the next
        batch is learned on; the points buffered so far and updates not yet swapped in are
        dropped (they belong to the correction being undone). Call at a tick boundary."""
        if axis not in self.models:
            raise ValueError(f"reset: axis {axis!r} does not learn (axes {sorted(self.models)})")
        self.models[axis] = model
        self._fill[axis] = 0
        self._pending = [v for v in self._pending if v.axis != axis]
        self.prepared.pop(axis, None)

    @property
    def refusals(self) -> list[Rejection]:
        """Every batch that gave no new model, in the order it was refused (each with its
        ``reason``): here the batches the guard refused."""
        return list(self.rejections)

    def finish(self) -> None:
        """End of a run: every submitted batch learned, the workers stopped (nothing to do here:
        updates run in :meth:`submit`)."""

    def updates(self, axis: int | None = None) -> list[ModelVersion]:
        """The versions produced by updates (not the originals), optionally of one axis."""
        return [v for v in self.versions if v.version > 0 and (axis is None or v.axis == axis)]


def check_learning_params(batch_size, alpha, threshold, n_components: int = 1) -> None:
    """Validate the learner's meta-parameters; ``ValueError`` naming the bad one."""
    n_components = check_int("n_components", n_components, min=1)
    batch_size = check_int("batch_size", batch_size)
    if batch_size < n_components:
        raise ValueError(f"batch_size={batch_size} is below the number of model components "
                         f"({n_components}); a batch must hold at least one point per component")
    check_real("alpha", alpha, min=0)
    try:
        check_real("threshold", threshold, min=0.1, max=0.9, include=(False, False))
    except InvalidParameterError:  # its words kept: scripts and tests match them
        raise InvalidParameterError(f"threshold must lie in (0.1, 0.9), the range of the "
                                    f"dominance, got {threshold!r}") from None
