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

This module holds what concerns the folder as a whole (its settings, its markers, moving it
aside), the errors and the format constants. The parts have their own modules, and their names
are also importable from here (loaded at their first use, so that ``write_config`` or
``SessionError`` does not load the models or the writer process):

- :mod:`liveteach.storage.history`: :class:`ModelHistory`, :class:`VersionRecord`
  (``history.json``, ``models/``);
- :mod:`liveteach.storage.log`: :class:`SessionLog`, :func:`read_log`, :class:`LogData`,
  :data:`FIG4_SIGNALS`, :data:`DEMO_SIGNALS` (``log/``, ``demo/``);
- :mod:`liveteach.storage.recorder`: :class:`SessionRecorder` (the history and the log written
  while a control loop runs).
"""
from __future__ import annotations

import contextlib
import importlib
import json
import os
import sys
import time
from pathlib import Path
from typing import Any, Callable, Mapping

from liveteach.storage import files as lio

HISTORY_FORMAT = "liveteach-session-history"
LOG_FORMAT_CLASS = "SessionLogChunk"
FORMAT_VERSION = 1
#: what marks a folder as holding a session (of a peg-in-hole run or a resume)
SESSION_MARKERS = ("session.json", "history.json", "summary.json", "log", "demo")

#: the names of the parts' modules importable from here: name -> module
_PARTS = {"ModelHistory": "history", "VersionRecord": "history",
          "SessionLog": "log", "LogData": "log", "read_log": "log",
          "FIG4_SIGNALS": "log", "DEMO_SIGNALS": "log",
          "SessionRecorder": "recorder"}

__all__ = ["HISTORY_FORMAT", "LOG_FORMAT_CLASS", "FORMAT_VERSION", "SESSION_MARKERS",
           "SessionError", "SessionExistsError", "write_config", "read_config",
           "session_markers", "move_aside", "prepare_output_folder", "SessionBusyError",
           "SessionLock", "refuse_session_file", "session_busy", "claimed_folder",
           "open_output_folder", "LOCK_NAME", *_PARTS]


def __getattr__(name: str):
    """A part's name (``_PARTS``), from its module, imported at the first use."""
    module = _PARTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"liveteach.storage.{module}"), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_PARTS))


class SessionError(ValueError):
    """A session folder or its history is missing, malformed, or asked for a version it lacks."""


class SessionExistsError(SessionError):
    """A new run was pointed at a folder that already holds a session (and ``force`` is off)."""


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


class SessionBusyError(SessionError):
    """The folder's session is being run by another process (it holds the folder's lock)."""


#: the lock file a running session holds (an advisory ``flock``; the OS releases it when the
#: process ends, however it ends)
LOCK_NAME = ".lock"


class SessionLock:
    """Held while a process runs or changes the session in ``folder``: an exclusive advisory
    lock on ``folder/.lock`` (``fcntl.flock``), with the holder's pid in the file. A second
    process asking for it gets :class:`SessionBusyError` naming the pid. Use as a context
    manager; without ``fcntl`` (not POSIX) it does nothing."""

    def __init__(self, folder):
        self.path = Path(folder) / LOCK_NAME
        self._fd = None

    def __enter__(self) -> "SessionLock":
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX: no lock
            return self
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            pid = os.read(fd, 32).decode(errors="replace").strip() or "?"
            os.close(fd)
            raise SessionBusyError(f"{self.path.parent} is in use by a running session (process "
                                   f"{pid}): wait until it ends, or choose another folder") from None
        os.ftruncate(fd, 0)
        os.write(fd, str(os.getpid()).encode())
        self._fd = fd
        return self

    def __exit__(self, *exc) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing the descriptor releases the lock
            self._fd = None


def session_busy(folder) -> bool:
    """Whether a running process holds ``folder``'s session lock (:class:`SessionLock`)."""
    if not (Path(folder) / LOCK_NAME).exists():
        return False
    try:
        with SessionLock(folder):
            return False
    except SessionBusyError:
        return True


def open_output_folder(folder, force: bool = False) -> Path:
    """:func:`prepare_output_folder`, saying on stderr where an earlier session was moved;
    returns the folder (a Path)."""
    folder = Path(folder)
    moved = prepare_output_folder(folder, force)
    if moved is not None:
        print(f"liveteach: moved the earlier session in {folder} to {moved}", file=sys.stderr)
    return folder


@contextlib.contextmanager
def claimed_folder(folder, force: bool = False):
    """:func:`open_output_folder`, then the new run's :class:`SessionLock` held on the folder for
    as long as the ``with`` block runs; yields the folder (a Path)."""
    folder = open_output_folder(folder, force)
    with SessionLock(folder):
        yield folder


def refuse_session_file(path) -> None:
    """Refuse to write ``path`` when it is a file of a session (in a folder that holds a session,
    or in its ``models/``): a session's files are written by its run and listed by its history,
    and overwriting one would change a recorded version without a trace. Raises
    :class:`SessionExistsError` naming the session."""
    path = Path(path).absolute()
    for folder in (path.parent, path.parent.parent if path.parent.name == "models" else None):
        if folder is not None and session_markers(folder):
            raise SessionExistsError(f"{path} is inside the session in {folder}: write to a file "
                                     "outside it (the session's own files are its history's)")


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
    if folder.exists() and not folder.is_dir():
        raise NotADirectoryError(f"{folder} is a file, not a folder: give a folder for the run's "
                                 "outputs (it is created if missing)")
    if (folder / LOCK_NAME).exists():  # never moved away from under a running session
        with SessionLock(folder):  # SessionBusyError naming the running process, if one holds it
            pass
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
