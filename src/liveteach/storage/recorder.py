"""Recording a running session (:class:`SessionRecorder`): the history
(:mod:`liveteach.storage.history`) and the log (:mod:`liveteach.storage.log`) together, as a
control loop uses them.

:meth:`SessionRecorder.tick` appends the tick's signals, :meth:`SessionRecorder.version` adds a
swapped-in model to the history and logs an ``"update"`` event naming its version id,
:meth:`SessionRecorder.event` logs faults, rejections, stops. With ``background=True`` (a
real-time loop) the history's writes (a model file and ``history.json``, each fsynced: longer
than a tick) and the log's chunk writes are made by a writer process
(:class:`liveteach.storage.writer_process.WriterProcess`; a writer thread cost the loop its GIL
hand-offs, see that module), so a tick only queues them, and the encoding happens between ticks
(:meth:`SessionRecorder.idle`). ``liveteach peg-in-hole`` records its supervised execution into
its output folder this way, and ``liveteach resume DIR`` continues from the current versions,
with the same history and log (it logs a ``"resume"`` event first, since simulated time restarts
at 0).
"""
from __future__ import annotations

from collections import deque
from typing import Any, Mapping

from liveteach.storage.history import ModelHistory, VersionRecord
from liveteach.storage.log import SessionLog
from liveteach.storage.writer_process import WriterProcess


class SessionRecorder:
    """A session's history and log, written while a control loop runs (module docstring).

    Parameters
    ----------
    folder : path
        The session folder (created).
    background : bool
        Write model versions and log chunks in a writer process
        (``liveteach.storage.writer_process``), add versions and flush the log only from
        :meth:`idle` (for the wall clock: call it between ticks).
    flush_every : float
        Wall-clock seconds between log flushes (<= 1 s).
    signals : mapping name -> width, optional
        Per-tick signals (default :data:`liveteach.storage.log.FIG4_SIGNALS`).

    Attributes
    ----------
    history : ModelHistory
    log : SessionLog
    """

    def __init__(self, folder, background: bool = False, flush_every: float = 1.0,
                 signals: Mapping[str, int] | None = None):
        self._writer = WriterProcess() if background else None
        try:
            self.history = ModelHistory(folder, writer=self._writer)
            self.log = SessionLog(folder, signals=signals, flush_every=flush_every,
                                  background=background, auto_flush=not background,
                                  writer=self._writer)
        except BaseException:
            if self._writer is not None:
                self._writer.close()
            raise
        self._versions_pending: deque = deque()  # background: waiting for idle()

    def _add(self, model, axis, phase_range, n_points, alpha, t, note) -> None:
        rec = self.history.add(model, axis, phase_range=phase_range, n_points=n_points,
                               alpha=alpha, t=t, note=note)
        self.log.event("update", t, version=rec.id, axis=rec.axis, parent=rec.parent,
                       n_points=n_points, phase_range=rec.phase_range)

    def original(self, model, axis: int, note: str = "original") -> VersionRecord:
        """Add an original (unlearned) model; always synchronous (before the loop starts): its
        files are on disk when this returns."""
        rec = self.history.add(model, axis, parent=None, note=note)
        if self._writer is not None:
            self._writer.wait()
            self.history.raise_write_error()
        self.log.event("original", None, version=rec.id, axis=int(axis))
        return rec

    def version(self, model, axis: int, *, phase_range=None, n_points: int = 0,
                alpha: float | None = None, t: float | None = None, note: str = "") -> None:
        """A model swapped in at loop time ``t``: a new version of ``axis``, child of its
        current one (queued with ``background``)."""
        item = (model, int(axis), phase_range, int(n_points), alpha, t, note)
        if self._writer is not None:
            # encoded and handed to the writer by idle(), between ticks: a swap tick that also
            # woke the writer was much longer (docs/decisions.md, "session: what runs between
            # ticks")
            self._versions_pending.append(item)
        else:
            self._add(*item)

    def undo(self, axis: int, t: float | None = None):
        """Revert ``axis`` to the parent of its current version (the person's undo, while the
        loop runs): the versions still queued are added first, the history records the revert
        (nothing is deleted) and the log an ``"undo"`` event.

        Returns
        -------
        VersionRecord now current, or None when the current version is an original (nothing
        to undo).
        """
        while self._versions_pending:
            self._add(*self._versions_pending.popleft())
        cur = self.history.current(axis)
        if cur.parent is None:
            return None
        rec = self.history.revert(cur.parent)
        self.log.event("undo", t, axis=int(axis), version=rec.id, undone=cur.id)
        return rec

    def tick(self, *values) -> None:
        """One tick's signals, in the order of the log's signals."""
        self.log.append(*values)

    def event(self, kind: str, t: float | None = None, **info: Any) -> None:
        """Log an event (see :meth:`SessionLog.event`)."""
        self.log.event(kind, t, **info)

    def idle(self, k: int | None = None) -> None:
        """Between ticks (``ControlLoop.run(idle=...)``): with ``background``, add one new
        version (its files go to the writer) or else advance the log's flush (without
        ``background`` both happen at once in :meth:`version` and the log flushes itself)."""
        if self._versions_pending:
            self._add(*self._versions_pending.popleft())
        elif not self.log.auto_flush:
            self.log.maybe_flush()

    def close(self) -> None:
        """Write everything queued, flush the log, stop the writer process."""
        while self._versions_pending:
            self._add(*self._versions_pending.popleft())
        try:
            self.log.close()
        finally:
            if self._writer is not None:
                self._writer.close()
                self._writer = None
                self.history._writer = None  # later changes (a revert) are written directly
        self.history.raise_write_error()
