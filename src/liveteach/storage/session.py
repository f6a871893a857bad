"""A teaching session's folder: every model version with its history, and a log that survives a
crash.

Layout of ``SESSION_DIR``::

    session.json                 the run's settings, for a resume (write_config, atomic)
    history.json                 versions, current version per axis, revert events (atomic)
    models/v0003_axis1.npz       one file per version (GMM.save: .npz + JSON header, atomic)
    log/chunk_000012.npz         the per-tick signals and events of one flush (atomic)
    demo/chunk_000003.npz        the original demonstration as it is taken (same chunks)

A new run never writes into a folder that holds a session (:func:`prepare_output_folder`):
without ``force`` it refuses, with ``force`` it moves the old folder aside (renames it to
``DIR.old-YYYYmmdd-HHMMSS``; nothing is deleted), so a run's folder holds only its own files.

Model history (:class:`ModelHistory`)
-------------------------------------
Every version has an id (0, 1, 2, ... over all axes), the id of its parent (the version it was
learned from, None for an original), the wall time it was added, the axis, the phase range and
size of its batch and the alpha used. Adding a version writes its model file first (temporary
name, fsync, rename), then rewrites ``history.json`` the same way; a kill between the two leaves
an unlisted model file and the previous, intact history. :meth:`ModelHistory.revert` makes an
earlier version current without deleting anything; the next version learned on that axis has the
reverted version as its parent. A new :class:`ModelHistory` on the same folder reads everything
back (a session restarted after a crash). One writer at a time: ``liveteach revert`` on a folder
whose session is running would race with it.

Session log (:class:`SessionLog`)
---------------------------------
Per-tick signals (by default the ones of the teleoperation paper's Fig. 4, :data:`FIG4_SIGNALS`)
go into an in-memory buffer; every ``flush_every`` seconds of wall time (default 1 s), and when
the buffer is full, the rows and the events since the last flush are written as one numbered chunk
file through a temporary name and a rename. Choice: numbered chunks rather than an append-only
CSV, because a rename is all-or-nothing, so every chunk on disk is complete and exact (float64,
no text rounding) and a reader never has to repair a half-written last line; the set of chunk
files is itself the index (no second file that could lag behind). A kill loses at most the rows
since the last flush, i.e. at most ``flush_every`` seconds. :func:`read_log` concatenates the
chunks in order. A log reopened on the same folder continues the numbering.

Recording a running session (:class:`SessionRecorder`)
-----------------------------------------------------
The history and the log together, as a control loop uses them: :meth:`SessionRecorder.tick`
appends the tick's signals, :meth:`SessionRecorder.version` adds a swapped-in model to the history
and logs an ``"update"`` event naming its version id, :meth:`SessionRecorder.event` logs faults,
rejections, stops. With ``background=True`` (a real-time loop) the history's writes (a model file
and ``history.json``, each fsynced: longer than a tick) and the log's chunk writes are made by a
writer process (:class:`liveteach.storage.writer_process.WriterProcess`; a writer thread cost the loop its
GIL hand-offs, see that module), so a tick only queues them, and the encoding happens between ticks
(:meth:`SessionRecorder.idle`). ``liveteach peg-in-hole`` records its supervised execution into its
output folder this way, and ``liveteach resume DIR`` continues from the current versions, with
the same history and log (it logs a ``"resume"`` event first, since simulated time restarts at 0).
"""
from __future__ import annotations

import functools
import json
import math
import os
import re
import time
from collections import deque
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from liveteach.storage import files as lio
from liveteach.storage.writer_process import WriterProcess
from liveteach.models.gmm import GMM

HISTORY_FORMAT = "liveteach-session-history"
LOG_FORMAT_CLASS = "SessionLogChunk"
FORMAT_VERSION = 1
#: per-tick signals of Fig. 4 and their widths: time (s), phase (rad), dominance per axis, master
#: (handle mapped to slave coordinates), slave and agent reference positions (m), hand force (N)
FIG4_SIGNALS = {"t": 1, "phase": 1, "gamma": 3, "master": 3, "slave": 3, "ref": 3, "hand": 3}
#: per-tick signals of the original demonstration (``demo/``): time (s), slave peg tip (m)
DEMO_SIGNALS = {"t": 1, "slave": 3}
#: what marks a folder as holding a session (of a peg-in-hole run or a resume)
SESSION_MARKERS = ("session.json", "history.json", "summary.json", "log", "demo")
_CHUNK = re.compile(r"^chunk_(\d{6,})\.npz$")
_VERSIONS_SLOT = "@@liveteach: the versions go here@@"


class SessionError(ValueError):
    """A session folder or its history is missing, malformed, or asked for a version it lacks."""


class SessionExistsError(SessionError):
    """A new run was pointed at a folder that already holds a session (and ``force`` is off)."""


@dataclass(frozen=True)
class VersionRecord:
    """One model version in a session's history.

    Attributes
    ----------
    id : int
        Unique over the session, increasing in the order versions were added.
    axis : int
    parent : int or None
        Version the model was learned from (None for an original model).
    wall_time : float
        When it was added, s since the epoch.
    file : str
        Model file, relative to the session folder.
    phase_range : list of 2 floats or None
        Phase arc ``[start, end]`` of the batch (rad).
    n_points : int
        Samples in the batch (0 for an original).
    alpha : float or None
        Weight of the old model in the update.
    t : float or None
        Control-loop time of the swap, s.
    note : str
    """

    id: int
    axis: int
    parent: int | None
    wall_time: float
    file: str
    phase_range: list | None = None
    n_points: int = 0
    alpha: float | None = None
    t: float | None = None
    note: str = ""


class _FirstWriteError:
    """The first write a ``WriterProcess`` reported failed, kept until raised (``_writer`` and
    ``_write_error`` are the owner's)."""

    def _keep_write_error(self, error: str) -> None:
        if self._write_error is None:
            self._write_error = error

    def _raise_write_error(self, where, what: str) -> None:
        if self._writer is not None:
            self._writer.poll()
        if self._write_error is not None:
            e, self._write_error = self._write_error, None
            raise OSError(f"{where}: {what} ({e})")


class ModelHistory(_FirstWriteError):
    """Every model version of a session, with a current version per axis (module docstring).

    Parameters
    ----------
    folder : path
        The session folder; created if missing (unless ``create=False``).
    create : bool
        Create the folder if it does not exist; otherwise raise :class:`SessionError`.
    clock : callable
        Wall clock for the records (``time.time``).
    writer : liveteach.storage.writer_process.WriterProcess, optional
        Hand the file writes to it (a real-time loop) instead of writing them here; a failed
        write is then raised by :meth:`raise_write_error`. The records change at once either way.
    """

    def __init__(self, folder, create: bool = True, clock: Callable[[], float] = time.time,
                 writer: WriterProcess | None = None):
        self.folder = Path(folder)
        self._clock = clock
        self._writer = writer
        self._record_text: dict[int, str] = {}  # version id -> its JSON text in history.json
        self._write_error: str | None = None
        self._write_failed = False  # with a writer: the files on disk stop at the failure
        self.records: dict[int, VersionRecord] = {}
        self.current_ids: dict[int, int] = {}
        self.events: list[dict] = []
        path = self.folder / "history.json"
        if path.exists():
            self._load(path)
        elif not create:
            raise SessionError(f"{self.folder}: no history.json, not a session folder")

    # ------------------------------------------------------------------ files
    def _load(self, path: Path) -> None:
        try:
            doc = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
            raise SessionError(f"{path}: cannot read the history ({e})") from e
        if not isinstance(doc, dict) or doc.get("format") != HISTORY_FORMAT:
            raise SessionError(f"{path}: not a liveteach session history")
        if not isinstance(doc.get("format_version"), int) or doc["format_version"] > FORMAT_VERSION:
            raise SessionError(f"{path}: format version {doc.get('format_version')!r} is not "
                               f"supported (this liveteach reads 1..{FORMAT_VERSION})")
        try:
            for r in doc["versions"]:
                rec = VersionRecord(**r)
                self.records[rec.id] = rec
            self.current_ids = {int(a): int(v) for a, v in doc["current"].items()}
            self.events = list(doc.get("events", []))
        except (KeyError, TypeError, ValueError) as e:
            raise SessionError(f"{path}: malformed history ({e})") from e
        for a, v in self.current_ids.items():
            if v not in self.records or self.records[v].axis != a:
                raise SessionError(f"{path}: current version {v} of axis {a} is not in the history")

    def _write(self, after_previous: bool = False) -> None:
        self._put(self.folder / "history.json", [self._history_bytes()], after_previous)

    def _history_bytes(self) -> bytes:
        """``history.json``, as ``io.write_json`` lays it out, with each version's text encoded
        once: a real-time loop rewrites the file at every version, between two ticks, and
        encoding every record again grows with the history to many ticks' worth
        (``docs/decisions.md``, "session: what runs between ticks"); this way the encoding
        grows only by a copy of the text."""
        parts = []
        for i in sorted(self.records):
            text = self._record_text.get(i)
            if text is None:
                text = "    " + json.dumps(asdict(self.records[i]), indent=2).replace(
                    "\n", "\n    ")
                self._record_text[i] = text
            parts.append(text)
        doc = {"format": HISTORY_FORMAT, "format_version": FORMAT_VERSION,
               "current": {str(a): v for a, v in sorted(self.current_ids.items())},
               "versions": _VERSIONS_SLOT, "events": self.events}
        versions = "[\n" + ",\n".join(parts) + "\n  ]" if parts else "[]"
        # nothing before the slot can hold its text (keys come in this order, current is ints)
        text = lio.json_bytes(doc).decode("utf-8").replace(json.dumps(_VERSIONS_SLOT), versions, 1)
        return text.encode("utf-8")

    def _put(self, path: Path, buffers: list, after_previous: bool = False) -> None:
        if self._writer is None:
            lio.atomic_write_buffers(path, buffers)
        elif self._write_failed:
            # after a failed write nothing more is written: the folder keeps the last history
            # that lists only files on disk
            self._keep_write_error(f"{path}: not written, as an earlier write failed")
        else:
            # after_previous: history.json only if the model file it lists was written
            self._writer.put(path, buffers, self._written, after_previous=after_previous)

    def _written(self, error: str | None) -> None:
        if error is not None:
            self._write_failed = True
            self._keep_write_error(error)

    def raise_write_error(self) -> None:
        """With a ``writer``: raise ``OSError`` for the first write that failed so far."""
        self._raise_write_error(self.folder, "writing the history failed")

    # ------------------------------------------------------------------ queries
    @property
    def axes(self) -> list[int]:
        """Axes that have a current version."""
        return sorted(self.current_ids)

    def get(self, version_id) -> VersionRecord:
        """The record of a version; :class:`SessionError` if there is none."""
        try:
            vid = int(version_id)
        except (TypeError, ValueError):
            raise SessionError(f"version must be an integer id, got {version_id!r}") from None
        if vid not in self.records:
            known = ", ".join(str(i) for i in sorted(self.records)) or "none"
            raise SessionError(f"version {vid} is not in the history of {self.folder} (versions: "
                               f"{known})")
        return self.records[vid]

    def versions(self, axis: int | None = None) -> list[VersionRecord]:
        """Every version (of one axis), in the order they were added."""
        return [self.records[i] for i in sorted(self.records)
                if axis is None or self.records[i].axis == axis]

    def current(self, axis: int) -> VersionRecord:
        """The current version of ``axis``."""
        if axis not in self.current_ids:
            raise SessionError(f"axis {axis} has no model in {self.folder}")
        return self.records[self.current_ids[axis]]

    def model(self, version_id) -> GMM:
        """Load a version's model."""
        return GMM.load(self.folder / self.get(version_id).file)

    def current_model(self, axis: int) -> GMM:
        """Load the current model of ``axis``."""
        return self.model(self.current(axis).id)

    def lineage(self, version_id) -> list[int]:
        """Ids from ``version_id`` back through its parents to an original."""
        out, v = [], self.get(version_id).id
        while v is not None:
            out.append(v)
            v = self.records[v].parent
        return out

    # ------------------------------------------------------------------ changes
    def add(self, model, axis: int, parent="current", phase_range=None, n_points: int = 0,
            alpha: float | None = None, t: float | None = None, note: str = "") -> VersionRecord:
        """Add a version and make it current on its axis.

        Parameters
        ----------
        model : GMM
        axis : int
        parent : int, None or "current"
            The version it was learned from; default the axis' current version (None if the
            axis has none yet).
        phase_range : (start, end) or None
            Phase arc of the batch, rad.
        n_points : int
            Samples in the batch.
        alpha : float or None
        t : float or None
            Control-loop time, s.
        note : str

        Returns
        -------
        VersionRecord
        """
        axis = int(axis)
        if parent == "current":
            parent = self.current_ids.get(axis)
        elif parent is not None:
            parent = self.get(parent).id
        vid = max(self.records, default=-1) + 1
        rel = f"models/v{vid:04d}_axis{axis}.npz"
        self._put(self.folder / rel, model.file_buffers())  # atomic: temporary name, fsync, rename
        pr = None if phase_range is None else [float(phase_range[0]), float(phase_range[1])]
        rec = VersionRecord(vid, axis, parent, float(self._clock()), rel, pr, int(n_points),
                            None if alpha is None else float(alpha),
                            None if t is None else float(t), str(note))
        self.records[vid] = rec
        self.current_ids[axis] = vid
        self._write(after_previous=True)  # the history lists the file once it is written
        return rec

    def revert(self, version_id) -> VersionRecord:
        """Make an earlier version current on its axis; nothing is deleted.

        Returns
        -------
        VersionRecord of the version now current.
        """
        rec = self.get(version_id)
        before = self.current_ids.get(rec.axis)
        self.current_ids[rec.axis] = rec.id
        self.events.append({"kind": "revert", "wall_time": float(self._clock()), "axis": rec.axis,
                            "version": rec.id, "previous": before})
        self._write()
        return rec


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
        Write the chunks in a writer process (``liveteach.storage.writer_process``; for a real-time loop: a
        flush then only encodes the buffer, a fraction of a tick for a second of ticks,
        instead of also writing and fsyncing the file, longer than a tick). A write error is
        raised by the next :meth:`flush` or :meth:`close`.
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
        # The writes go to a child process (file_writer's docstring: a second Python thread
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
    for _, name in names:
        header, arrays = lio.load_arrays(d / name, LOG_FORMAT_CLASS)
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


def write_config(folder, config: Mapping[str, Any]) -> Path:
    """Write the session's settings (scenario parameters, faults, seed, ...) to ``session.json``.

    Parameters
    ----------
    folder : path
    config : mapping
        JSON-serialisable (numpy scalars and arrays are converted).

    Returns
    -------
    The path written (atomically).
    """
    path = Path(folder) / "session.json"
    lio.write_json(path, {"format": "liveteach-session", "format_version": FORMAT_VERSION,
                          "config": dict(config)})
    return path


def read_config(folder) -> dict:
    """The settings written by :func:`write_config`; :class:`SessionError` if absent or bad."""
    path = Path(folder) / "session.json"
    try:
        doc = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise SessionError(f"{path}: cannot read the session settings ({e})") from e
    if not isinstance(doc, dict) or doc.get("format") != "liveteach-session" \
            or not isinstance(doc.get("config"), dict):
        raise SessionError(f"{path}: not a liveteach session settings file")
    return doc["config"]


class SessionRecorder:
    """A session's history and log, written while a control loop runs (module docstring).

    Parameters
    ----------
    folder : path
        The session folder (created).
    background : bool
        Write model versions and log chunks in a writer process (``liveteach.storage.writer_process``),
        add versions and flush the log only from :meth:`idle` (for the wall clock: call it
        between ticks).
    flush_every : float
        Wall-clock seconds between log flushes (<= 1 s).
    signals : mapping name -> width, optional
        Per-tick signals (default :data:`FIG4_SIGNALS`).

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
            # woke the writer was more than twice as long (docs/decisions.md, "session")
            self._versions_pending.append(item)
        else:
            self._add(*item)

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


def session_markers(folder) -> list[str]:
    """The :data:`SESSION_MARKERS` present in ``folder`` (empty: no session there)."""
    folder = Path(folder)
    return [n for n in SESSION_MARKERS if (folder / n).exists()]


def move_aside(folder, now: Callable[[], float] = time.time) -> Path:
    """Rename ``folder`` to a free ``NAME.old-YYYYmmdd-HHMMSS`` (``-2``, ``-3``, ... appended if
    taken) next to it; returns the new path. Nothing is deleted or copied."""
    folder = Path(folder).absolute()
    stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(now()))
    base = folder.with_name(f"{folder.name}.old-{stamp}")
    dest, k = base, 1
    while dest.exists():
        k += 1
        dest = base.with_name(f"{base.name}-{k}")
    os.rename(folder, dest)
    return dest


def prepare_output_folder(folder, force: bool = False) -> Path | None:
    """Make ``folder`` ready for a new run that records a session there.

    A folder without a session (missing, empty, or holding other files) is created if needed
    and used as it is. A folder holding a session (any of :data:`SESSION_MARKERS`) is refused
    with :class:`SessionExistsError` unless ``force``; with ``force`` it is moved aside
    (:func:`move_aside`) and a new empty folder takes its place, so the new run's folder holds
    only its own files and the old session stays intact under its new name.

    Returns
    -------
    Path where the old session went, or None if nothing was moved.
    """
    folder = Path(folder)
    found = session_markers(folder)
    moved = None
    if found:
        if not force:
            raise SessionExistsError(
                f"{folder} already holds a session ({', '.join(found)}); pass --force to move it "
                f"aside to {folder.name}.old-<date-time> (nothing is deleted), or choose another "
                f"folder")
        if Path.cwd().resolve().is_relative_to(folder.resolve()):
            raise SessionExistsError(f"{folder} holds a session and contains the current "
                                     f"directory: cannot move it aside; run from elsewhere")
        moved = move_aside(folder)
    folder.mkdir(parents=True, exist_ok=True)
    return moved
