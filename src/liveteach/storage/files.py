"""Files a person can open without liveteach: models as ``.npz`` plus a JSON header, demonstrations
from CSV or ``.npz``, summaries as JSON. Never pickle.

Model file layout (``save_arrays`` / ``load_arrays``)
----------------------------------------------------
An uncompressed ``.npz`` (a zip of ``.npy`` files, readable by ``numpy.load`` or any zip tool) with

- ``header``: a 0-d unicode array holding a JSON object
  ``{"format": "liveteach-model", "format_version": 1, "class": "GMM", ...class metadata}``;
- one plain float/int array per parameter (``priors``, ``means``, ...).

Files are written to a temporary name in the same folder and renamed, so a crash never leaves a
half-written model under the final name.
"""
from __future__ import annotations

import csv
import io as _stdio
import json
import os
import zipfile
from pathlib import Path
from typing import Any, Mapping

import numpy as np


FORMAT = "liveteach-model"
FORMAT_VERSION = 1


class ModelFileError(ValueError):
    """A model file is corrupt, truncated, of another class or format version, or holds pickles."""


_ZIP_MAGIC = (b"PK\x03\x04", b"PK\x05\x06")  # a zip's first member, or an empty zip


def _what_it_looks_like(raw: bytes) -> str:
    """A few words on what a file that is not a zip archive holds, for an error message."""
    if not raw:
        return "it is empty"
    if raw[:6] == b"\x93NUMPY":
        return "it is a single .npy array"
    head = raw[:512]
    try:
        text = head.decode("utf-8")
    except UnicodeDecodeError:
        text = None
    if text is not None and all(c.isprintable() or c in "\r\n\t" for c in text):
        return "it holds text, perhaps a CSV demonstration"
    return "it is not a zip archive"


def model_path(path: str | os.PathLike) -> Path:
    """The path :func:`save_arrays` writes for ``path``: ``.npz`` appended if it has no suffix."""
    path = Path(path)
    return path.with_suffix(".npz") if path.suffix == "" else path


def atomic_write_buffers(path: str | os.PathLike, buffers) -> None:
    """Write ``buffers`` (bytes-like objects, in order) to ``path`` through a temporary file,
    fsync and a rename: :func:`liveteach.storage.writer_process.atomic_write_buffers`.

    ``writer_process`` is imported here, at the first write, not with this module: it imports
    subprocess, signal, fcntl and ctypes for its writer process, and the models that import this
    module (``GMM.save``, ``HMM.save``) must not load them with ``import liveteach``.
    """
    from liveteach.storage.writer_process import atomic_write_buffers as write

    write(path, buffers)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and a rename (atomic on POSIX); see
    :func:`atomic_write_buffers`."""
    atomic_write_buffers(path, [data])


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write text (UTF-8) to ``path`` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


def save_npz(path: str | os.PathLike, arrays: Mapping[str, np.ndarray]) -> None:
    """``arrays`` as a plain numpy ``.npz`` (``np.load`` reads it, no header of ours), written
    atomically (:func:`atomic_write_bytes`): a crash never leaves half a file."""
    buf = _stdio.BytesIO()
    np.savez(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue())


def write_json(path: str | os.PathLike, obj: Any) -> None:
    """Write ``obj`` as indented JSON, atomically; numpy scalars and arrays are converted."""
    atomic_write_bytes(path, json_bytes(obj))


def json_bytes(obj: Any) -> bytes:
    """The UTF-8 bytes :func:`write_json` writes."""
    return (json.dumps(obj, indent=2, default=_json_default) + "\n").encode("utf-8")


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    raise TypeError(f"cannot write {type(o).__name__} to JSON")


def save_arrays(path: str | os.PathLike, cls: str, arrays: Mapping[str, np.ndarray],
                meta: Mapping[str, Any] | None = None) -> Path:
    """Save a model's arrays and metadata as ``.npz`` with a JSON header.

    Parameters
    ----------
    path : path
        Destination; ``.npz`` is appended if it has no suffix.
    cls : str
        Class name written in the header and checked on load.
    arrays : mapping name -> array
        Numeric arrays only (no object arrays).
    meta : mapping, optional
        JSON-serialisable metadata stored in the header.

    Returns
    -------
    The path written.
    """
    path = model_path(path)
    atomic_write_buffers(path, encode_arrays(cls, arrays, meta))
    return path


def encode_arrays(cls: str, arrays: Mapping[str, np.ndarray],
                  meta: Mapping[str, Any] | None = None) -> list:
    """The bytes :func:`save_arrays` writes, as a list of buffers (for
    :func:`atomic_write_buffers`); lets a caller encode in one thread and write in another.

    The arrays are copied into the buffer: they may change once this returns.
    """
    *_, buffers = iter_encode_arrays(cls, arrays, meta)
    return buffers


def iter_encode_arrays(cls: str, arrays: Mapping[str, np.ndarray],
                       meta: Mapping[str, Any] | None = None):
    """:func:`encode_arrays` in steps: a generator that yields None after the header and after
    each array, then the list of buffers. For a real-time loop that spreads one file's encoding
    over the idle time of several ticks."""
    header = {"format": FORMAT, "format_version": FORMAT_VERSION, "class": cls, **(meta or {})}
    payload = {"header": np.array(json.dumps(header, default=_json_default))}
    for name, arr in arrays.items():
        arr = np.asarray(arr)
        if arr.dtype == object:
            raise TypeError(f"array {name!r} has dtype object, which would need pickle")
        payload[name] = arr
    yield None
    yield from _npz_steps(payload)


#: the zip members' time stamp: a fixed one, so that the same arrays give the same file
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)


def _npz_steps(arrays: Mapping[str, np.ndarray]):
    """An uncompressed ``.npz``, as ``numpy.savez`` writes it (``zipfile``, each member by
    ``np.lib.format.write_array``, zip64 forced as numpy does), one member per step: a generator
    that yields None after each member, then the file as a list of one buffer.

    The steps keep each call short enough for the loop's thread between two ticks
    (``docs/decisions.md``, "files: the .npz written by numpy and zipfile"). Arrays that are not
    C-contiguous are written in C order (same values; the bytes of a C-ordered copy). The
    members carry a fixed time stamp, so the same arrays always give the same bytes.
    """
    out = _stdio.BytesIO()
    with zipfile.ZipFile(out, mode="w", compression=zipfile.ZIP_STORED) as z:
        for name, arr in arrays.items():
            arr = np.asarray(arr)
            if not arr.flags.c_contiguous:  # (np.ascontiguousarray would make 0-d arrays 1-d)
                arr = arr.copy(order="C")
            info = zipfile.ZipInfo(name + ".npy", date_time=_ZIP_DATE)
            with z.open(info, "w", force_zip64=True) as member:
                np.lib.format.write_array(member, arr, allow_pickle=False)
            yield None
    yield [out.getbuffer()]


def load_arrays(path: str | os.PathLike, cls: str | None = None,
                required: tuple[str, ...] = ()) -> tuple[dict, dict[str, np.ndarray]]:
    """Load a file written by :func:`save_arrays`, refusing anything that is not one.

    Parameters
    ----------
    path : path
    cls : str, optional
        Expected class name in the header.
    required : tuple of str
        Array names that must be present.

    Returns
    -------
    header : dict
    arrays : dict name -> array (header excluded)

    Raises
    ------
    OSError
        The file cannot be read at all (missing, a directory, no permission).
    ModelFileError
        Not a zip/npz, truncated, holding object (pickled) arrays, a missing or malformed header,
        another format, a newer format version, another class, or a missing array. The message
        never suggests unpickling: a file that is not a zip archive is refused before numpy
        reads it (``np.load`` would take it for a pickle and advise ``allow_pickle``).
    """
    path = Path(path)
    with open(path, "rb") as f:  # OSError for missing/unreadable files, as documented
        raw = f.read()
    if raw[:4] not in _ZIP_MAGIC:
        raise ModelFileError(f"{path}: not a liveteach model file ({_what_it_looks_like(raw)}; "
                             "a model file is the .npz that liveteach fit or save writes)")
    try:
        with np.load(_stdio.BytesIO(raw), allow_pickle=False) as z:
            names = list(z.files)
            arrays = {}
            for name in names:
                try:
                    arrays[name] = z[name]
                except ValueError as e:  # object arrays need pickle
                    raise ModelFileError(f"{path}: array {name!r} holds Python objects (pickle); "
                                         "refusing to load it") from e
    except ModelFileError:
        raise
    except (zipfile.BadZipFile, EOFError, ValueError, OSError, KeyError) as e:
        why = "truncated or corrupt archive" if "pickle" in str(e) else str(e)
        raise ModelFileError(f"{path}: not a readable liveteach model file ({why})") from e
    if "header" not in arrays:
        raise ModelFileError(f"{path}: no 'header' entry; not a liveteach model file")
    try:
        header = json.loads(str(arrays.pop("header")))
    except (json.JSONDecodeError, TypeError) as e:
        raise ModelFileError(f"{path}: header is not valid JSON ({e})") from e
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise ModelFileError(f"{path}: header does not say format {FORMAT!r}")
    version = header.get("format_version")
    if not isinstance(version, int) or version > FORMAT_VERSION or version < 1:
        raise ModelFileError(f"{path}: format version {version!r} is not supported "
                             f"(this liveteach reads 1..{FORMAT_VERSION})")
    if cls is not None and header.get("class") != cls:
        raise ModelFileError(f"{path}: holds a {header.get('class')!r}, expected {cls!r}")
    missing = [r for r in required if r not in arrays]
    if missing:
        raise ModelFileError(f"{path}: missing arrays {missing}")
    return header, arrays


def load_demo(path: str | os.PathLike) -> tuple[np.ndarray, list[str]]:
    """Load a demonstration (one row per sample) from CSV or ``.npz``.

    CSV: a header row naming the columns, then numeric rows (comma separated). ``.npz``: an array
    named ``X`` (or the only array), optionally a unicode array ``columns``.

    Parameters
    ----------
    path : path

    Returns
    -------
    X : array, shape (n_samples, n_columns)
    columns : list of str

    Raises
    ------
    ValueError
        Naming the line and column of a value that is not a finite number, a row with the wrong
        number of columns, or an empty file.
    """
    path = Path(path)
    if path.suffix.lower() == ".npz":
        with open(path, "rb") as f:
            raw = f.read()
        if raw[:4] not in _ZIP_MAGIC:
            raise ValueError(f"{path}: not an .npz archive ({_what_it_looks_like(raw)}); a CSV "
                             "demonstration needs the .csv suffix")
        try:
            z = np.load(_stdio.BytesIO(raw), allow_pickle=False)
        except (zipfile.BadZipFile, EOFError, ValueError, OSError) as e:
            raise ValueError(f"{path}: not a readable .npz archive (truncated or corrupt)") from e
        with z:
            names = list(z.files)
            key = "X" if "X" in names else (names[0] if len([n for n in names if n != "columns"]) == 1
                                            else None)
            if key is None:
                raise ValueError(f"{path}: expected an array named 'X', found {names}")
            try:
                X = np.asarray(z[key], dtype=float)
                cols = [str(c) for c in z["columns"]] if "columns" in names else None
            except (ValueError, TypeError) as e:  # object arrays (pickle), non-numbers
                raise ValueError(f"{path}: array {key!r} is not a plain numeric array") from e
        if X.ndim == 1:
            X = X[:, None]
        if X.ndim != 2:
            raise ValueError(f"{path}: array {key!r} must be 2-D, got shape {X.shape}")
        cols = cols or [f"x{i}" for i in range(X.shape[1])]
        bad = ~np.isfinite(X)
        if bad.any():
            r, c = np.argwhere(bad)[0]
            raise ValueError(f"{path}: non-finite value at row {r}, column {c} ({cols[c]})")
        return X, cols
    with open(path, newline="") as f:
        reader = csv.reader(f)
        try:
            header = next(reader)
        except StopIteration:
            raise ValueError(f"{path}: empty file (expected a header row naming the columns)")
        cols = [h.strip() for h in header]
        try:
            [float(c) for c in cols]
            raise ValueError(f"{path}: the first row must name the columns, got numbers {cols}")
        except ValueError as e:
            if "first row" in str(e):
                raise
        rows = []
        for lineno, row in enumerate(reader, start=2):
            if not row or all(not c.strip() for c in row):
                continue
            if len(row) != len(cols):
                raise ValueError(f"{path}: line {lineno} has {len(row)} columns, the header has "
                                 f"{len(cols)}")
            vals = []
            for j, c in enumerate(row):
                try:
                    v = float(c)
                except ValueError:
                    raise ValueError(f"{path}: line {lineno}, column {j} ({cols[j]}): "
                                     f"{c!r} is not a number") from None
                if not np.isfinite(v):
                    raise ValueError(f"{path}: line {lineno}, column {j} ({cols[j]}): "
                                     f"non-finite value {c!r}")
                vals.append(v)
            rows.append(vals)
    if not rows:
        raise ValueError(f"{path}: no data rows after the header")
    return np.array(rows, dtype=float), cols


def save_demo_csv(path: str | os.PathLike, X: np.ndarray, columns: list[str]) -> None:
    """Write a demonstration as CSV with a header row, atomically.

    Parameters
    ----------
    X : array, shape (n_samples, n_columns)
    columns : list of str, length n_columns
    """
    X = np.asarray(X, dtype=float)
    if X.ndim != 2 or X.shape[1] != len(columns):
        raise ValueError(f"X has shape {X.shape}, expected (n, {len(columns)}) for columns "
                         f"{columns}")
    buf = _stdio.StringIO()
    buf.write(",".join(columns) + "\n")
    np.savetxt(buf, X, delimiter=",", fmt="%.10g")
    atomic_write_text(path, buf.getvalue())
