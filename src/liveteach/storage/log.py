"""A session's log (:class:`SessionLog`): the per-tick signals and events of a running session,
in numbered chunk files that survive a crash (``log/`` and ``demo/`` of the session folder,
:mod:`liveteach.storage.session`); :func:`read_log` reads them back.

Per-tick signals (by default the ones of the teleoperation paper's Fig. 4, :data:`FIG4_SIGNALS`)
go into an in-memory buffer; every ``flush_every`` seconds of wall time (default 1 s), and when
the buffer is full, the rows and the events since the last flush are written as one numbered chunk
file through a temporary name and a rename. Choice: numbered chunks rather than an append-only
CSV, because a rename is all-or-nothing, so every chunk on disk is complete and exact (float64,
no text rounding) and a reader never has to repair a half-written last line; the set of chunk
files is itself the index (no second file that could lag behind). A kill loses at most the rows
since the last flush, i.e. at most ``flush_every`` seconds. :func:`read_log` concatenates the
chunks in order. A log reopened on the same folder continues the numbering.
"""
from __future__ import annotations

import functools
import math
import os
import re
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from liveteach.storage import files as lio
from liveteach.storage.session import LOG_FORMAT_CLASS, SessionError, _FirstWriteError
from liveteach.storage.writer_process import WriterProcess

#: per-tick signals of Fig. 4 and their widths: time (s), phase (rad), dominance per axis, master
#: (handle mapped to slave coordinates), slave and agent reference positions (m), hand force (N)
FIG4_SIGNALS = {"t": 1, "phase": 1, "gamma": 3, "master": 3, "slave": 3, "ref": 3, "hand": 3}
#: per-tick signals of the original demonstration (``demo/``): time (s), slave peg tip (m)
DEMO_SIGNALS = {"t": 1, "slave": 3}
_CHUNK = re.compile(r"^chunk_(\d{6,})\.npz$")


class SessionLog(_FirstWriteError):
    """Per-tick signals and events of a session, flushed to numbered chunk files (module
    docstring).

    Parameters
    ----------
    folder : path
        The session folder; chunks go to ``folder/name``.
    signals : mapping name -> width
        Per-tick signals and their widths (default :data:`FIG4_SIGNALS`).
    flush_every : float
        Wall-clock seconds between flushes (<= 1 s for the "lose at most a second" promise).
    capacity : int
        Rows buffered before a flush is forced.
    clock : callable
        Wall clock for the flush schedule (``time.monotonic``).
    background : bool
        Write the chunks in a writer process (``liveteach.storage.writer_process``; for a
        real-time loop: a flush then only encodes the buffer, a fraction of a tick for a second
        of ticks, instead of also writing and fsyncing the file, longer than a tick). A write
        error is raised by the next :meth:`flush` or :meth:`close`.
    writer : liveteach.storage.writer_process.WriterProcess, optional
        With ``background``: the writer process to use (shared with a :class:`ModelHistory`;
        the caller closes it after this log). By default the log starts and closes its own.
    auto_flush : bool
        :meth:`append` and :meth:`event` flush when ``flush_every`` has passed (default). False:
        the caller calls :meth:`maybe_flush` (a real-time loop between ticks, so that no tick
        pays for a flush); a full buffer still flushes at once.
    name : str
        Subfolder of the chunks: ``"log"`` (the supervised execution) or ``"demo"`` (the
        original demonstration).

    Attributes
    ----------
    rows_flushed : int
        Rows handed to :meth:`flush` so far (on disk once :attr:`rows_written` reaches them).
    rows_written : int
        Rows in chunk files on disk.
    """

    def __init__(self, folder, signals: Mapping[str, int] | None = None,
                 flush_every: float = 1.0, capacity: int = 4096,
                 clock: Callable[[], float] = time.monotonic, background: bool = False,
                 auto_flush: bool = True, writer: WriterProcess | None = None,
                 name: str = "log"):
        self.folder = Path(folder)
        self.auto_flush = bool(auto_flush)
        self.dir = self.folder / name
        self.signals = dict(FIG4_SIGNALS if signals is None else signals)
        for name, w in self.signals.items():
            if not isinstance(w, (int, np.integer)) or isinstance(w, bool) or w < 1:
                raise ValueError(f"signal {name!r}: width must be an integer >= 1, got {w!r}")
        if not (math.isfinite(flush_every) and flush_every > 0):
            raise ValueError(f"flush_every must be > 0 s, got {flush_every!r}")
        if int(capacity) < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity!r}")
        self.flush_every = float(flush_every)
        self.capacity = int(capacity)
        self._clock = clock
        self._names = list(self.signals)
        self._cols = []
        c = 0
        for n in self._names:
            self._cols.append((c, c + self.signals[n]))
            c += self.signals[n]
        self._buf = np.empty((self.capacity, c))
        self._n = 0
        self._events: list[dict] = []
        self.dir.mkdir(parents=True, exist_ok=True)
        self.seq = 1 + max((int(m.group(1)) for m in map(_CHUNK.match, os.listdir(self.dir))
                            if m), default=-1)
        self.rows_flushed = 0
        self.rows_written = 0
        self._last_flush = clock()
        self._encoding = None  # a chunk being encoded in steps by maybe_flush
        # The writes go to a child process (writer_process's docstring: a second Python thread
        # costs the 1 kHz loop its GIL hand-offs); the encoding stays in the loop's thread,
        # between ticks, and the chunk goes down a pipe without blocking.
        self._owns_writer = background and writer is None
        self._writer = (WriterProcess() if writer is None else writer) if background else None
        self._write_error: str | None = None

    def _encode_steps(self, seq: int, arrays: dict, events: list):
        """Generator: None per encoding step, then the item for :meth:`_write_chunk`."""
        rows = len(next(iter(arrays.values()))) if arrays else 0
        buffers = None
        for buffers in lio.iter_encode_arrays(
                LOG_FORMAT_CLASS, arrays, meta={"seq": seq, "rows": rows, "events": events,
                                                "signals": self.signals,
                                                "wall_time": time.time()}):
            if buffers is None:
                yield None
        yield self.dir / f"chunk_{seq:06d}.npz", buffers, rows

    def _finish_encoding(self) -> None:
        """Complete a chunk being encoded in steps and hand it on (keeps the chunks in order)."""
        if self._encoding is not None:
            *_, item = self._encoding
            self._encoding = None
            self._hand_on(item)

    def _hand_on(self, item) -> None:
        if self._writer is not None:
            path, buffers, rows = item
            self._writer.put(path, buffers, functools.partial(self._written, rows))
        else:
            self._write_chunk(*item)

    def _write_chunk(self, path, buffers, rows) -> None:
        lio.atomic_write_buffers(path, buffers)
        self.rows_written += rows

    def _written(self, rows: int, error: str | None) -> None:
        if error is None:
            self.rows_written += rows
        else:
            self._keep_write_error(error)

    def _raise_pending(self) -> None:
        self._raise_write_error(self.dir, "writing a log chunk failed")

    def append(self, *values) -> None:
        """Add one tick, the values in the order of :attr:`signals` (scalars or arrays)."""
        row = self._buf[self._n]
        for (a, b), v in zip(self._cols, values):
            row[a:b] = v
        self._n += 1
        if self._n == self.capacity or (self.auto_flush and self._clock() - self._last_flush
                                        >= self.flush_every):
            self.flush()
        elif self.auto_flush and self._writer is not None and self._writer.pending:
            self._writer.pump()

    def maybe_flush(self) -> None:
        """One step of a flush, for a loop that flushes between ticks (``auto_flush=False``).

        When ``flush_every`` has passed, the rows and events are taken (a copy) and their chunk
        is encoded over the following calls, one array per call (a small part of a tick), then
        handed to the writer: no call does more than a small part of a flush."""
        w = self._writer
        if w is not None:  # the rest of a chunk into the pipe, and the writer's answers
            if w.pending:
                w.pump()
            if w.outstanding:
                w.poll()
        if self._encoding is not None:
            item = next(self._encoding)
            if item is not None:
                self._encoding = None
                self._hand_on(item)
            return
        if self._clock() - self._last_flush >= self.flush_every:
            self._last_flush = self._clock()
            self._raise_pending()
            if self._n == 0 and not self._events:
                return
            self._encoding = self._encode_steps(self.seq, *self._take())
            next(self._encoding)

    def _take(self):
        """The buffered rows (copies) and events; the buffer starts over."""
        arrays = {n: self._buf[:self._n, a:b].copy() for n, (a, b) in zip(self._names, self._cols)}
        events = self._events
        self.seq += 1
        self.rows_flushed += self._n
        self._n = 0
        self._events = []
        return arrays, events

    def record(self, **values) -> None:
        """Add one tick by signal name; every signal must be given."""
        missing = [n for n in self._names if n not in values]
        if missing:
            raise ValueError(f"record: missing signals {missing}")
        self.append(*(values[n] for n in self._names))

    def event(self, kind: str, t: float | None = None, **info: Any) -> None:
        """Log an event (an update, a fault, a rejection, ...), written with the next flush.

        Parameters
        ----------
        kind : str
        t : float, optional
            Control-loop time, s.
        **info
            JSON-serialisable details.
        """
        self._events.append({"kind": str(kind), "t": None if t is None else float(t),
                             "wall_time": time.time(), **info})
        if self.auto_flush and self._clock() - self._last_flush >= self.flush_every:
            self.flush()

    def flush(self) -> Path | None:
        """Write the rows and events since the last flush as one chunk; returns its path. (An
        earlier chunk's failed write is raised after this chunk is handed over.)"""
        self._last_flush = self._clock()
        self._finish_encoding()
        path = None
        if self._n or self._events:
            *_, item = self._encode_steps(self.seq, *self._take())
            self._hand_on(item)
            path = item[0]
        self._raise_pending()
        return path

    def close(self) -> None:
        """Flush what is left (and wait for the writer process, closing it if it is the log's
        own), then raise a failed write."""
        try:
            self.flush()
        finally:
            if self._writer is not None:
                w, self._writer = self._writer, None
                if self._owns_writer:
                    w.close()
                else:
                    w.wait()
        self._raise_pending()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


@dataclass
class LogData:
    """A session log read back.

    Attributes
    ----------
    signals : dict name -> array, shape (n_rows, width), or (n_rows,) for width 1
    events : list of dict
    chunks : int
    """

    signals: dict
    events: list
    chunks: int

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]

    @property
    def rows(self) -> int:
        """Ticks in the log."""
        return len(next(iter(self.signals.values()))) if self.signals else 0


def read_log(folder, name: str = "log") -> LogData:
    """Read a session log (every chunk, in order); see :class:`SessionLog`.

    Parameters
    ----------
    folder : path
        The session folder (or its ``name`` subfolder).
    name : str
        ``"log"`` (the supervised execution) or ``"demo"`` (the demonstration).

    Returns
    -------
    LogData

    Raises
    ------
    SessionError
        No log folder; a chunk of another class or with other signals than the first.
    """
    folder = Path(folder)
    d = folder if folder.name == name and not (folder / name).is_dir() else folder / name
    if not d.is_dir():
        raise SessionError(f"{folder}: no {name} folder")
    names = sorted((int(m.group(1)), m.group(0)) for m in map(_CHUNK.match, os.listdir(d)) if m)
    parts: dict[str, list] = {}
    events: list = []
    widths = None
    for i, (_, name) in enumerate(names):
        try:
            header, arrays = lio.load_arrays(d / name, LOG_FORMAT_CLASS)
        except (OSError, ValueError) as e:
            if i < len(names) - 1:
                raise
            # the last chunk only: our writes are atomic, so it was damaged after it was written
            # (a power cut before the disk had it, a copy cut short); the rest still reads
            warnings.warn(f"{d / name} cannot be read ({e}); the log is read without this, its "
                          f"last chunk", stacklevel=2)
            names = names[:i]
            break
        sig = header.get("signals", {})
        if widths is None:
            widths = sig
            parts = {n: [] for n in sig}
        elif sig != widths:
            raise SessionError(f"{d / name}: signals {sig} differ from the first chunk's {widths}")
        for n in sig:
            parts[n].append(np.asarray(arrays[n], dtype=float).reshape(-1, sig[n]))
        events += header.get("events", [])
    sigs = {}
    for n, v in parts.items():
        a = np.concatenate(v) if v else np.empty((0, widths[n]))
        sigs[n] = a[:, 0] if widths[n] == 1 else a
    return LogData(sigs, events, len(names))
