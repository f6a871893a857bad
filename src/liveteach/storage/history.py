"""A session's model history (:class:`ModelHistory`): every model version of a teaching session,
with a current version per axis, in ``history.json`` and ``models/`` of the session folder
(:mod:`liveteach.storage.session`).

Every version has an id (0, 1, 2, ... over all axes), the id of its parent (the version it was
learned from, None for an original), the wall time it was added, the axis, the phase range and
size of its batch and the alpha used. Adding a version writes its model file first (temporary
name, fsync, rename), then rewrites ``history.json`` the same way; a kill between the two leaves
an unlisted model file and the previous, intact history. :meth:`ModelHistory.revert` makes an
earlier version current without deleting anything; the next version learned on that axis has the
reverted version as its parent. A new :class:`ModelHistory` on the same folder reads everything
back (a session restarted after a crash). One writer at a time: ``liveteach revert`` on a folder
whose session is running would race with it.
"""
from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

from liveteach.models.gmm import GMM
from liveteach.storage import files as lio
from liveteach.storage.session import FORMAT_VERSION, HISTORY_FORMAT, SessionError, _FirstWriteError
from liveteach.storage.writer_process import WriterProcess

_VERSIONS_SLOT = "@@liveteach: the versions go here@@"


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
