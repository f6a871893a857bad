"""Checks of the parameters a user gives liveteach's classes and functions, so that all of them
accept and refuse the same kinds of numbers (a small version of scikit-learn's parameter
constraints, sklearn/utils/_param_validation.py).

The kinds:

- an **integer** parameter takes a Python ``int`` or a numpy integer (``np.int64``, ...); it
  refuses ``bool`` (``True`` is not a count), every float (``2.0`` as well as ``2.5``: a float
  where a count is expected is a mistake to report, not to round) and anything else;
- a **real** parameter takes an ``int``, a ``float``, a numpy integer or floating scalar (or a
  0-d numeric array); it refuses ``bool``, strings and anything else, and NaN always;
- a **choice** parameter takes one of a fixed tuple of values.

Every refusal is an :class:`InvalidParameterError` (a ``ValueError``) with one message shape,
``"<name> must be <kind> <range> [(<note>)], got <value>"``, e.g.
``"max_iter must be an integer >= 1, got 2.5"``, ``"alpha must be a finite number >= 0, got
True"``, ``"threshold must be a finite number in (0.1, 0.9) (the range of the dominance), got
0.95"``.

Only the standard library and numpy: every layer may use it.
"""
from __future__ import annotations

import math
import numbers

import numpy as np


class InvalidParameterError(ValueError, TypeError):
    """A parameter of the wrong kind or outside its range.

    A ``ValueError`` (the package's rule for bad input); also a ``TypeError``, as scikit-learn's
    ``InvalidParameterError`` is, so that code that caught the ``TypeError`` of ``float(None)``
    before still catches it.
    """


def _num(x) -> str:
    return repr(int(x)) if isinstance(x, numbers.Integral) else repr(float(x))


def _range_text(min, max, include) -> str:
    lo_in, hi_in = include
    if min is not None and max is not None:
        return f" in {'[' if lo_in else '('}{_num(min)}, {_num(max)}{']' if hi_in else ')'}"
    if min is not None:
        return f" {'>=' if lo_in else '>'} {_num(min)}"
    if max is not None:
        return f" {'<=' if hi_in else '<'} {_num(max)}"
    return ""


def _refuse(name, kind, value, min=None, max=None, include=(True, True), allow_none=False,
            note=None) -> InvalidParameterError:
    text = f"{name} must be {kind}{_range_text(min, max, include)}"
    if allow_none:
        text += " or None"
    if note:
        text += f" ({note})"
    return InvalidParameterError(f"{text}, got {value!r}")


def _in_range(v, min, max, include) -> bool:
    lo_in, hi_in = include
    if min is not None and not (v >= min if lo_in else v > min):
        return False
    if max is not None and not (v <= max if hi_in else v < max):
        return False
    return True


def is_integer(value) -> bool:
    """True for an ``int`` or numpy integer that is not a ``bool``."""
    return (isinstance(value, numbers.Integral)
            and not isinstance(value, (bool, np.bool_)))


def check_int(name: str, value, min: int | None = None, max: int | None = None, *,
              allow_none: bool = False, note: str | None = None) -> int | None:
    """``value`` as an ``int`` if it is an integer in ``[min, max]`` (either bound optional).

    Parameters
    ----------
    name : str
        The parameter's name, as the user wrote it (the message starts with it).
    value : the user's value
    min, max : int, optional
        Inclusive bounds.
    allow_none : bool
        Accept (and return) ``None``.
    note : str, optional
        Why the range, or the unit, shown in parentheses after it.

    Returns
    -------
    int, or None (``allow_none``)

    Raises
    ------
    InvalidParameterError
        ``"<name> must be an integer >= <min>, got <value>"`` (or ``in [min, max]``, ``<= max``).
    """
    if value is None and allow_none:
        return None
    if not is_integer(value) or not _in_range(value, min, max, (True, True)):
        raise _refuse(name, "an integer", value, min, max, (True, True), allow_none, note)
    return int(value)


def check_real(name: str, value, min: float | None = None, max: float | None = None,
               include: tuple[bool, bool] = (True, True), *, finite: bool = True,
               allow_none: bool = False, note: str | None = None) -> float | None:
    """``value`` as a ``float`` if it is a real number in the range (bounds optional).

    Parameters
    ----------
    name : str
    value : the user's value
    min, max : float, optional
        Bounds; ``include = (min_included, max_included)`` (default both closed).
    include : (bool, bool)
    finite : bool
        Refuse ``inf`` (default); NaN is refused always.
    allow_none : bool
        Accept (and return) ``None``.
    note : str, optional
        Why the range, or the unit, shown in parentheses after it (``"W"``, ``"seconds"``).

    Returns
    -------
    float, or None (``allow_none``)

    Raises
    ------
    InvalidParameterError
        ``"<name> must be a finite number >= <min>, got <value>"`` (``a number`` when
        ``finite=False``; ``> min``, ``in (min, max]``, ... by the bounds).
    """
    if value is None and allow_none:
        return None
    kind = "a finite number" if finite else "a number"
    v = value
    if isinstance(v, np.ndarray) and v.ndim == 0 and v.dtype.kind in "iuf":
        v = v[()]
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Real):
        raise _refuse(name, kind, value, min, max, include, allow_none, note)
    v = float(v)
    if math.isnan(v) or (finite and math.isinf(v)) or not _in_range(v, min, max, include):
        raise _refuse(name, kind, value, min, max, include, allow_none, note)
    return v


def check_choice(name: str, value, choices: tuple, note: str | None = None):
    """``value`` if it is one of ``choices`` (compared with ``==``, same type).

    Raises
    ------
    InvalidParameterError
        ``"<name> must be one of (<choices>)[ (<note>)], got <value>"``.
    """
    for c in choices:
        if isinstance(value, type(c)) and value == c:
            return value
    text = f"{name} must be one of {tuple(choices)}"
    if note:
        text += f" ({note})"
    raise InvalidParameterError(f"{text}, got {value!r}")


__all__ = ["InvalidParameterError", "check_int", "check_real", "check_choice", "is_integer"]
