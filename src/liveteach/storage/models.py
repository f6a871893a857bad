"""Model files: a model's arrays and metadata (``to_arrays`` / ``from_arrays``, which the models
own) written to and read from ``.npz`` files with a JSON header (:mod:`liveteach.storage.files`).

The models know nothing of files; ``GMM.save`` / ``GMM.load`` (and HMM's) are thin calls into the
functions here.
"""
from __future__ import annotations

import os
from pathlib import Path

from liveteach.storage.files import ModelFileError, encode_arrays, load_arrays, save_arrays


def _class_name(model_or_cls) -> str:
    cls = model_or_cls if isinstance(model_or_cls, type) else type(model_or_cls)
    return cls.FILE_CLASS


def save_model(model, path: str | os.PathLike) -> Path:
    """Write ``model`` (a fitted GMM or HMM) to ``path`` (``.npz`` appended if it has no suffix);
    returns the path written. The write is atomic (a temporary file, fsync, rename)."""
    arrays, meta = model.to_arrays()
    return save_arrays(path, _class_name(model), arrays, meta)


def model_buffers(model) -> list:
    """The bytes :func:`save_model` writes, as a list of buffers (for a writer elsewhere: the
    session's writer process). The model's arrays are copied into them."""
    arrays, meta = model.to_arrays()
    return encode_arrays(_class_name(model), arrays, meta)


def load_model(cls, path: str | os.PathLike):
    """Read a model of class ``cls`` (GMM or HMM) saved by :func:`save_model`.

    Raises
    ------
    OSError : the file cannot be read.
    ModelFileError : not a model file, another class, or parameters the class refuses.
    """
    header, arrays = load_arrays(path, _class_name(cls), cls.FILE_ARRAYS)
    try:
        return cls.from_arrays(arrays, header)
    except (KeyError, TypeError, ValueError) as e:
        raise ModelFileError(f"{path}: invalid {cls.FILE_CLASS} parameters ({e})") from e
