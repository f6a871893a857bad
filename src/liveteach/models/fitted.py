"""What the fitted models (GMM, HMM) share: their parameters as read-only properties."""
from __future__ import annotations


def fitted_parameter(index: int, doc: str) -> property:
    """A read-only property giving ``self._params[index]`` of a fitted model (the model's
    ``_require_fitted`` raises, naming what to call, while it has no parameters)."""
    def get(self):
        self._require_fitted()
        return self._params[index]
    return property(get, doc=doc)
