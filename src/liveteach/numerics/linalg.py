"""Small linear algebra shared by the control laws: the damped pseudo-inverse."""
from __future__ import annotations

import numpy as np


def damped_pinv(A, damping: float = 0.05, threshold: float = 0.1) -> np.ndarray:
    """Damped pseudo-inverse with damping only on small singular values.

    Each singular value ``s`` of ``A`` is inverted as ``s / (s^2 + l(s)^2)`` with
    ``l(s)^2 = damping^2 (1 - (s / threshold)^2)`` for ``s < threshold`` and 0 above (Maciejewski's
    variable damping applied per singular value). Directions with ``s >= threshold`` are inverted
    exactly; the gain is continuous in ``s``, 0 at ``s = 0`` and never above about
    ``1 / (2 damping)``.

    Parameters
    ----------
    A : array, shape (m, n)
    damping : float
        Largest damping factor, in the units of the singular values of ``A``, >= 0.
    threshold : float
        Singular value below which damping starts, > ``damping`` (so the gain is continuous and
        bounded).

    Returns
    -------
    array, shape (n, m)
    """
    A = np.asarray(A, dtype=float)
    if A.ndim != 2:
        raise ValueError(f"A must be a 2-D matrix, got shape {A.shape}")
    if not (damping >= 0 and threshold > damping):
        raise ValueError(f"need 0 <= damping < threshold, got damping={damping!r}, "
                         f"threshold={threshold!r}")
    if A.size == 0:
        return np.zeros((A.shape[1], A.shape[0]))
    U, s, Vt = np.linalg.svd(A, full_matrices=False)
    # per singular value on floats (at most min(m, n) of them; the control laws call this every
    # tick), the same operations as on the array: lam2 = where(s < threshold, damping^2 (1 -
    # (s/threshold)^2), 0), gain = s / maximum(s^2 + lam2, 1e-300) (s = 0 gives 0)
    d2 = damping ** 2
    gain = []
    for si in s.tolist():
        r = si / threshold
        lam2 = d2 * (1.0 - r * r) if si < threshold else 0.0
        gain.append(si / max(si * si + lam2, 1e-300))
    return (Vt.T * np.array(gain)) @ U.T
