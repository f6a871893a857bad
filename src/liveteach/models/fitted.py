"""What the fitted models (GMM, HMM) share: their parameters as read-only properties, and their
files through the storage layer."""
from __future__ import annotations


def fitted_parameter(index: int, doc: str) -> property:
    """A read-only property giving ``self._params[index]`` of a fitted model (the model's
    ``_require_fitted`` raises, naming what to call, while it has no parameters)."""
    def get(self):
        self._require_fitted()
        return self._params[index]
    return property(get, doc=doc)


class StoredModel:
    """``save``, ``load`` and ``file_buffers`` of a model that gives and takes arrays
    (``to_arrays``, ``from_arrays``, ``FILE_CLASS``, ``FILE_ARRAYS``): thin calls into
    :mod:`liveteach.storage.models`, imported inside each method (storage is the layer above the
    models, and ``import liveteach`` must not load it)."""

    def save(self, path):
        """Save as ``.npz`` with a JSON header (:func:`liveteach.storage.models.save_model`).

        Parameters
        ----------
        path : path; ``.npz`` appended if it has no suffix.

        Returns
        -------
        pathlib.Path written (with the suffix).
        """
        from liveteach.storage.models import save_model
        return save_model(self, path)

    def file_buffers(self) -> list:
        """The bytes :meth:`save` writes, as a list of buffers (for a writer elsewhere:
        ``liveteach.storage.writer_process``); the arrays are copied into them."""
        from liveteach.storage.models import model_buffers
        return model_buffers(self)

    @classmethod
    def load(cls, path):
        """Load a model saved by :meth:`save`, with bit-identical parameters; refuses corrupt,
        foreign or pickle-bearing files (:func:`liveteach.storage.models.load_model`)."""
        from liveteach.storage.models import load_model
        return load_model(cls, path)
