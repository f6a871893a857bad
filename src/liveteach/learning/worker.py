""":class:`UpdateWorker` takes full batches from the loop and learns them on a worker thread. A
thread is enough: the update is numpy work (matrix products, exp) that releases the GIL, and a
thread shares the model without copying or pickling it, which a process would need. (The
session's file writes, by contrast, go to a child process, ``liveteach.storage.writer_process``: a thread
woken every second for them costs the loop missed ticks through GIL hand-offs, far more than the
learner's two or three updates per run; ``docs/decisions.md``, "file_writer".) Each result
comes back through a single-slot handoff and is swapped in at the start of a tick by
:meth:`UpdateWorker.poll`. Batches are chained: each is learned on top of the previous result, so
none is lost or learned twice, and a failing update is reported and skipped, leaving the last good
model in use.

In simulated time the worker runs the update at once, in the loop's thread, measures its wall
time, and publishes the result at a reproducible tick: the tick the batch closed plus
``latency_ticks`` (default 1, "the next tick"). The measured time is recorded; if it exceeds the
assumed latency it is flagged in the statistics instead of changing the swap tick, so that runs
are identical on any machine.
"""
from __future__ import annotations

import queue
import threading
import time
import traceback
from dataclasses import dataclass
from typing import Any, Callable


@dataclass
class UpdateRecord:
    """One finished (or failed) update.

    Attributes
    ----------
    batch_id : int, order of submission (0, 1, ...)
    submitted_tick, ready_tick, swapped_tick : ticks (``swapped_tick`` None until swapped)
    update_ms : measured wall time of the update
    model : the new model (None if it failed)
    error : str or None
    info : anything the submitter attached (phase range, axis, ...)
    exceeded_latency : simulated time only: the measured update took longer than the assumed
        ``latency_ticks``
    traceback : str, for a failed update
    prepared : what the worker's ``prepare`` hook returned for this model
    """

    batch_id: int
    submitted_tick: int
    update_ms: float
    model: Any = None
    error: str | None = None
    ready_tick: int | None = None
    swapped_tick: int | None = None
    info: Any = None
    exceeded_latency: bool = False
    traceback: str | None = None
    prepared: Any = None


class UpdateWorker:
    """Learns submitted batches off the control thread and hands models back one at a time.

    Parameters
    ----------
    update : callable(model, batch) -> model
        The learning step (for instance ``partial_update`` with its options).
    model : the initial model
    threaded : bool
        True: a daemon worker thread (real time). False: the update runs inside ``submit`` and
        is published ``latency_ticks`` after the submitting tick (simulated time, deterministic).
    latency_ticks : int
        Ticks between submission and publication in simulated time, >= 1.
    on_swap : callable(record), optional
        Called in the loop's thread when a model is swapped in; keep it cheap (a pointer swap).
    prepare : callable(model) -> anything, optional
        Called on the worker right after each update; its result is stored as ``record.prepared``
        (for instance the agent's tabulated reference), so that the swap itself costs nothing
        inside a tick.
    """

    def __init__(self, update: Callable, model, threaded: bool = False, latency_ticks: int = 1,
                 on_swap: Callable | None = None, prepare: Callable | None = None):
        if int(latency_ticks) < 1:
            raise ValueError(f"latency_ticks must be >= 1, got {latency_ticks!r}")
        self.update = update
        self.model = model          # the model in use by the loop
        self._latest = model        # the model the next batch is learned on
        self.threaded = bool(threaded)
        self.latency_ticks = int(latency_ticks)
        self.on_swap = on_swap
        self.prepare = prepare
        self.records: list[UpdateRecord] = []
        self.errors: list[UpdateRecord] = []
        self.stats = None  # the loop's TickStats (liveteach.runtime.loop), set by the loop
        self._n_submitted = 0
        self._pending: list[UpdateRecord] = []   # simulated time: waiting for their tick
        self._slot: UpdateRecord | None = None   # real time: the single-slot handoff
        self._slot_lock = threading.Lock()
        self._jobs: queue.Queue = queue.Queue()
        self._thread = None
        self._tick = 0
        self._epoch = 0  # raised by reset: results of batches submitted before it are dropped
        self.dropped: list[UpdateRecord] = []  #: results a reset made obsolete
        if self.threaded:
            self._thread = threading.Thread(target=self._run, name="liveteach-learner",
                                            daemon=True)
            self._thread.start()

    # -------------------------------------------------------------- loop side
    def submit(self, batch, tick: int, info=None) -> int:
        """Hand a full batch to the learner; returns its batch id. Never blocks (threaded).

        ``info`` is stored with the record; a callable is called on the worker and its result
        stored instead (for bookkeeping that should not run inside a tick).
        """
        bid = self._n_submitted
        self._n_submitted += 1
        if self.stats is not None:
            self.stats.mark("handoff", tick)
        if self.threaded:
            self._jobs.put((bid, batch, tick, info, self._epoch))
        else:
            rec = self._learn(bid, batch, tick, info)
            rec.ready_tick = tick + self.latency_ticks
            dt = self.stats.dt if self.stats is not None else 1e-3
            rec.exceeded_latency = rec.update_ms > self.latency_ticks * dt * 1e3
            self._pending.append(rec)
        return bid

    def poll(self, tick: int) -> UpdateRecord | None:
        """At the start of a tick: swap in a finished model if one is ready; return its record."""
        self._tick = tick
        rec = None
        if self.threaded:
            if self._slot is not None:
                with self._slot_lock:
                    rec, self._slot = self._slot, None
        else:
            while self._pending and self._pending[0].ready_tick <= tick:
                r = self._pending.pop(0)
                if r.model is not None:
                    rec = r
                else:
                    self.errors.append(r)
        if rec is None:
            return None
        rec.swapped_tick = tick
        self.model = rec.model
        if self.stats is not None:
            self.stats.mark("swap", tick)
        if self.on_swap is not None:
            self.on_swap(rec)
        return rec

    def reset(self, model) -> None:
        """Make ``model`` the one in use and the one the next batch is learned on (an undo: the
        session's revert), at a tick boundary. Batches submitted before and not yet swapped in
        are dropped (they were learned on the model being undone); see :attr:`dropped`."""
        with self._slot_lock:
            self._epoch += 1
            if self._slot is not None:
                self.dropped.append(self._slot)
                self._slot = None
            self.dropped.extend(self._pending)
            self._pending = []
            self.model = model
            self._latest = model

    def drain(self, timeout: float = 10.0) -> None:
        """Wait until every submitted batch has been learned (threaded mode)."""
        if not self.threaded:
            return
        deadline = time.perf_counter() + timeout
        while (self._jobs.unfinished_tasks and time.perf_counter() < deadline):
            time.sleep(1e-3)

    def close(self) -> None:
        """Stop the worker thread after the queued batches."""
        if self._thread is not None:
            self._jobs.put(None)
            self._thread.join(timeout=10.0)
            self._thread = None

    # -------------------------------------------------------------- worker side
    def _learn(self, bid, batch, tick, info) -> UpdateRecord:
        t0 = time.perf_counter()
        if callable(info):  # bookkeeping the submitter wants done here, off the control thread
            info = info()
        try:
            new = self.update(self._latest, batch)
        except Exception as e:  # reported, and the last good model stays in use
            rec = UpdateRecord(bid, tick, (time.perf_counter() - t0) * 1e3, None,
                               f"{type(e).__name__}: {e}", info=info)
            rec.traceback = traceback.format_exc()
            self.records.append(rec)
            return rec
        prepared = None
        if self.prepare is not None:
            try:
                prepared = self.prepare(new)
            except Exception as e:
                rec = UpdateRecord(bid, tick, (time.perf_counter() - t0) * 1e3, None,
                                   f"{type(e).__name__} while preparing the model: {e}",
                                   info=info, traceback=traceback.format_exc())
                self.records.append(rec)
                return rec
        rec = UpdateRecord(bid, tick, (time.perf_counter() - t0) * 1e3, new, info=info,
                           prepared=prepared)
        self._latest = new
        self.records.append(rec)
        return rec

    def _run(self) -> None:
        while True:
            job = self._jobs.get()
            if job is None:
                self._jobs.task_done()
                return
            *args, epoch = job
            rec = self._learn(*args)
            rec.ready_tick = self._tick
            if rec.model is None:
                self.errors.append(rec)
            else:
                with self._slot_lock:
                    if epoch != self._epoch:  # learned on a model a reset undid
                        self.dropped.append(rec)
                        self._latest = self.model
                    else:
                        # A result not yet swapped in is superseded: the new one was learned on
                        # top of it, so its batch is kept.
                        self._slot = rec
            self._jobs.task_done()
