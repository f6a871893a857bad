"""The NASA Task Load Index (NASA-TLX, Hart and Staveland 1988) as values: one participant's
answer for one task condition, validated, and its scores.

The teleoperation paper's Fig. 5 reports the overall NASA-TLX workload of three conditions. One
answer holds

- six **ratings**, one per subscale (:data:`SUBSCALES`), each 0-100 in steps of 5 (:data:`STEP`),
  the 21 marks of the NASA form, low to high; *performance* is the one reversed scale
  (0 = perfect, 100 = failure), as on the form;
- optionally the **pairwise comparisons** of the weighted version: for each of the 15 pairs of
  subscales (:data:`PAIRS`) the one that contributed more to the workload of the task. A
  subscale's **weight** is the number of times it was chosen (0-5; the weights sum to 15).

Scores: the raw TLX (RTLX) is the mean of the six ratings; the weighted TLX is
``sum(weight x rating) / 15``, a convex combination of the ratings, so it lies within their range.

This module is pure data (standard library only): the terminal dialogue, a browser form, the
study's records (:mod:`liveteach.scenarios.study`) and the figure (:mod:`liveteach.plots.study`)
all build an answer with :meth:`TLXAnswer.from_dict` and so refuse the same bad input with the
same one-line message (:class:`TLXError`, a ``ValueError``) naming the subscale.
"""
from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from itertools import combinations
from typing import Any, Mapping

#: The six subscales in the order of the NASA form: key -> (name, question, low, high anchor).
SUBSCALE_INFO: dict[str, tuple[str, str, str, str]] = {
    "mental": ("Mental demand", "How mentally demanding was the task?", "very low", "very high"),
    "physical": ("Physical demand", "How physically demanding was the task?", "very low",
                 "very high"),
    "temporal": ("Temporal demand", "How hurried or rushed was the pace of the task?",
                 "very low", "very high"),
    "performance": ("Performance", "How successful were you in accomplishing what you were "
                    "asked to do?", "perfect", "failure"),
    "effort": ("Effort", "How hard did you have to work to accomplish your level of "
               "performance?", "very low", "very high"),
    "frustration": ("Frustration", "How insecure, discouraged, irritated, stressed and annoyed "
                    "were you?", "very low", "very high"),
}
#: The subscale keys, in the order of the NASA form.
SUBSCALES: tuple[str, ...] = tuple(SUBSCALE_INFO)
#: The rating scale: 0 to 100 in steps of 5 (the form's 21 marks).
LOW, HIGH, STEP = 0, 100, 5
#: The 15 pairs of the weighted version, each (a, b) with a before b in :data:`SUBSCALES`.
PAIRS: tuple[tuple[str, str], ...] = tuple(combinations(SUBSCALES, 2))
N_PAIRS = len(PAIRS)  # 15


class TLXError(ValueError):
    """An answer that is not a valid NASA-TLX answer (one line, naming the subscale or pair)."""


def subscale_name(key: str) -> str:
    """The subscale's name as the form prints it (``"mental"`` -> ``"Mental demand"``)."""
    return SUBSCALE_INFO[key][0]


def pair_key(a: str, b: str) -> str:
    """The key of the pair ``{a, b}`` in a record: ``"a/b"`` in the order of :data:`PAIRS`."""
    i, j = SUBSCALES.index(a), SUBSCALES.index(b)
    return f"{a}/{b}" if i < j else f"{b}/{a}"


def check_rating(key: str, value: Any) -> int:
    """One rating as an int in 0, 5, ..., 100, or :class:`TLXError` naming the subscale.

    Accepted: an int, a float with an integral value (``55.0``, from JSON) or a string of one
    (``"55"``, from a form or the terminal). Refused: bools, other types, values off the scale
    or between its marks.
    """
    name = f"{key} ({subscale_name(key)})" if key in SUBSCALE_INFO else repr(key)
    what = f"give a whole number from {LOW} to {HIGH} in steps of {STEP}"
    if value is None or (isinstance(value, str) and not value.strip()):
        raise TLXError(f"{name} is missing: {what}")
    v = value
    if isinstance(v, str):
        try:
            v = float(v.strip())
        except ValueError:
            raise TLXError(f"{name} = {value!r} is not a number: {what}") from None
    if isinstance(v, bool) or not isinstance(v, numbers.Real):
        raise TLXError(f"{name} = {value!r} is not a number: {what}")
    if not math.isfinite(v) or v < LOW or v > HIGH:
        raise TLXError(f"{name} = {value} is out of range: {what}")
    if v != int(v) or int(v) % STEP:
        raise TLXError(f"{name} = {value} is not on the scale's marks: {what}")
    return int(v)


def check_ratings(ratings: Mapping[str, Any]) -> dict[str, int]:
    """The six ratings checked (:func:`check_rating`), in the order of :data:`SUBSCALES`.

    Refuses (:class:`TLXError`) a missing subscale and a key that is not a subscale.
    """
    if not isinstance(ratings, Mapping):
        raise TLXError(f"ratings must map each subscale ({', '.join(SUBSCALES)}) to a number, "
                       f"not {type(ratings).__name__}")
    unknown = [k for k in ratings if k not in SUBSCALE_INFO]
    if unknown:
        raise TLXError(f"unknown subscale {unknown[0]!r}: the subscales are "
                       f"{', '.join(SUBSCALES)}")
    return {k: check_rating(k, ratings.get(k)) for k in SUBSCALES}


def check_choices(choices: Mapping[str, Any]) -> dict[str, str]:
    """The 15 pairwise choices checked: ``{"a/b": chosen}`` for every pair of :data:`PAIRS`
    (:func:`pair_key`; ``"b/a"`` is read as ``"a/b"``), chosen one of the pair's two subscales.
    Returns them keyed and ordered as :data:`PAIRS`, or :class:`TLXError` naming the pair."""
    if not isinstance(choices, Mapping):
        raise TLXError(f"pairwise choices must map each pair 'a/b' to a or b, not "
                       f"{type(choices).__name__}")
    out: dict[str, str] = {}
    for k, chosen in choices.items():
        parts = str(k).split("/")
        if len(parts) != 2 or any(p not in SUBSCALE_INFO for p in parts) or parts[0] == parts[1]:
            raise TLXError(f"unknown pair {k!r}: a pair is two different subscales 'a/b' of "
                           f"{', '.join(SUBSCALES)}")
        key = pair_key(*parts)
        if key in out:
            raise TLXError(f"pair {key} is answered twice")
        if chosen not in parts:
            raise TLXError(f"pair {key}: the choice {chosen!r} is not one of {parts[0]}, "
                           f"{parts[1]}")
        out[key] = chosen
    for a, b in PAIRS:
        if pair_key(a, b) not in out:
            raise TLXError(f"pair {a}/{b} ({subscale_name(a)} or {subscale_name(b)}) is "
                           f"missing: choose the one that contributed more to the workload")
    return {pair_key(a, b): out[pair_key(a, b)] for a, b in PAIRS}


def weights_from_choices(choices: Mapping[str, str]) -> dict[str, int]:
    """Each subscale's weight: the number of the 15 comparisons it won (0-5; they sum to 15)."""
    c = check_choices(choices)
    w = dict.fromkeys(SUBSCALES, 0)
    for chosen in c.values():
        w[chosen] += 1
    return w


def raw_tlx(ratings: Mapping[str, Any]) -> float:
    """The raw TLX (RTLX): the mean of the six ratings, 0-100."""
    r = check_ratings(ratings)
    return sum(r.values()) / len(SUBSCALES)


def weighted_tlx(ratings: Mapping[str, Any], weights: Mapping[str, int]) -> float:
    """The weighted TLX: ``sum over subscales of weight x rating / 15``, 0-100.

    ``weights``: tallies of the pairwise comparisons (:func:`weights_from_choices`), whole
    numbers 0-5 summing to 15 (checked).
    """
    r = check_ratings(ratings)
    extra = sorted(set(weights) - set(SUBSCALES))
    if extra:
        raise TLXError(f"unknown subscale {extra[0]!r} in the weights: the subscales are "
                       f"{', '.join(SUBSCALES)}")
    for k in SUBSCALES:
        w = weights.get(k)
        if isinstance(w, bool) or not isinstance(w, int) or not 0 <= w <= len(SUBSCALES) - 1:
            raise TLXError(f"weight of {k} ({subscale_name(k)}) = {w!r}: give a whole number "
                           f"from 0 to {len(SUBSCALES) - 1}, its tally of the comparisons")
    if sum(weights.values()) != N_PAIRS:
        raise TLXError(f"the weights sum to {sum(weights.values())}, not {N_PAIRS}: they are "
                       f"the tallies of the {N_PAIRS} pairwise comparisons")
    return sum(weights[k] * r[k] for k in SUBSCALES) / N_PAIRS


@dataclass(frozen=True)
class TLXAnswer:
    """One participant's NASA-TLX answer for one condition (a value; build it with
    :meth:`from_dict`, which validates).

    Attributes
    ----------
    ratings : dict subscale -> int, 0-100 in steps of 5, in the order of :data:`SUBSCALES`
    choices : dict ``"a/b"`` -> chosen subscale for the 15 pairs, or None (raw TLX only)
    """

    ratings: dict
    choices: dict | None = None

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "TLXAnswer":
        """Validate ``{"ratings": {subscale: rating}, "choices": {"a/b": chosen} or absent}``.

        The shape a terminal dialogue, a browser form or a stored record (:meth:`to_dict`'s
        output, whose extra fields are ignored) gives. :class:`TLXError` (one line, naming the
        subscale or the pair) on anything missing, unknown or out of range.
        """
        if not isinstance(d, Mapping):
            raise TLXError(f"an answer is a mapping with 'ratings' (and optionally 'choices'), "
                           f"not {type(d).__name__}")
        if "ratings" not in d:
            raise TLXError("the answer has no 'ratings': rate each of "
                           f"{', '.join(SUBSCALES)} from {LOW} to {HIGH}")
        choices = d.get("choices")
        return cls(check_ratings(d["ratings"]),
                   None if choices is None else check_choices(choices))

    @property
    def weighted(self) -> bool:
        """Whether the answer holds the pairwise comparisons."""
        return self.choices is not None

    @property
    def raw(self) -> float:
        """The raw TLX, the mean of the six ratings."""
        return raw_tlx(self.ratings)

    @property
    def weights(self) -> dict[str, int] | None:
        """The weights (tallies of the comparisons), or None without comparisons."""
        return None if self.choices is None else weights_from_choices(self.choices)

    @property
    def weighted_score(self) -> float | None:
        """The weighted TLX, or None without comparisons."""
        return None if self.choices is None else weighted_tlx(self.ratings, self.weights)

    def to_dict(self) -> dict:
        """JSON-ready: ``ratings``, ``choices`` (or None), ``weights`` (or None), ``raw_tlx``,
        ``weighted_tlx`` (or None). :meth:`from_dict` reads it back (the scores are recomputed,
        not trusted)."""
        return {"ratings": dict(self.ratings),
                "choices": None if self.choices is None else dict(self.choices),
                "weights": self.weights, "raw_tlx": self.raw,
                "weighted_tlx": self.weighted_score}
