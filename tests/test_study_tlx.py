"""The NASA-TLX answer (``liveteach.models.tlx``): scores against hand-computed examples and an
independent tally, and the validation that refuses bad answers with one line naming the
subscale."""
import json
from itertools import combinations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from liveteach.models import tlx

RATINGS = {"mental": 70, "physical": 20, "temporal": 50, "performance": 30, "effort": 60,
           "frustration": 40}
#: every comparison won by the subscale ranked higher in this ranking: tallies 5, 4, 3, 2, 1, 0
RANKING = ("mental", "effort", "temporal", "frustration", "performance", "physical")


def _choices_by_ranking(ranking):
    return {f"{a}/{b}": min((a, b), key=ranking.index) for a, b in tlx.PAIRS}


def test_the_form_six_subscales_fifteen_pairs():
    assert tlx.SUBSCALES == ("mental", "physical", "temporal", "performance", "effort",
                             "frustration")
    assert len(tlx.PAIRS) == tlx.N_PAIRS == 15
    assert set(tlx.PAIRS) == set(combinations(tlx.SUBSCALES, 2))
    assert (tlx.LOW, tlx.HIGH, tlx.STEP) == (0, 100, 5)
    assert tlx.SUBSCALE_INFO["performance"][2:] == ("perfect", "failure")  # the reversed scale


def test_raw_tlx_is_the_mean_of_the_six():
    # (70 + 20 + 50 + 30 + 60 + 40) / 6 = 270 / 6
    assert tlx.raw_tlx(RATINGS) == 45.0
    assert tlx.raw_tlx(dict.fromkeys(tlx.SUBSCALES, 100)) == 100.0
    assert tlx.raw_tlx({**dict.fromkeys(tlx.SUBSCALES, 0), "effort": 5}) == pytest.approx(5 / 6)


def test_weights_are_the_tallies_and_the_weighted_score_by_hand():
    ch = _choices_by_ranking(RANKING)
    w = tlx.weights_from_choices(ch)
    assert w == {"mental": 5, "effort": 4, "temporal": 3, "frustration": 2, "performance": 1,
                 "physical": 0}
    # (5 x 70 + 0 x 20 + 3 x 50 + 1 x 30 + 4 x 60 + 2 x 40) / 15 = 850 / 15
    assert tlx.weighted_tlx(RATINGS, w) == pytest.approx(850 / 15)
    # every pair won by its first subscale (the form's order): 5, 4, 3, 2, 1, 0
    first = {f"{a}/{b}": a for a, b in tlx.PAIRS}
    w = tlx.weights_from_choices(first)
    assert [w[k] for k in tlx.SUBSCALES] == [5, 4, 3, 2, 1, 0]
    # (5 x 70 + 4 x 20 + 3 x 50 + 2 x 30 + 1 x 60) / 15 = 700 / 15
    assert tlx.weighted_tlx(RATINGS, w) == pytest.approx(700 / 15)


def test_a_pair_key_either_way_round():
    ch = {f"{b}/{a}": c for (a, b), c in zip(tlx.PAIRS, _choices_by_ranking(RANKING).values())}
    assert tlx.check_choices(ch) == _choices_by_ranking(RANKING)
    assert list(tlx.check_choices(ch)) == [f"{a}/{b}" for a, b in tlx.PAIRS]


@settings(max_examples=200, deadline=None)
@given(ratings=st.lists(st.sampled_from(range(0, 101, 5)), min_size=6, max_size=6),
       wins=st.lists(st.booleans(), min_size=15, max_size=15))
def test_weights_sum_to_15_and_the_weighted_score_lies_within_the_ratings(ratings, wins):
    r = dict(zip(tlx.SUBSCALES, ratings))
    ch = {f"{a}/{b}": (a if first else b) for (a, b), first in zip(tlx.PAIRS, wins)}
    w = tlx.weights_from_choices(ch)
    assert sum(w.values()) == 15
    assert all(0 <= v <= 5 for v in w.values())
    # an independent tally: the winner index of each pair, counted by numpy
    winners = [tlx.SUBSCALES.index(a if first else b) for (a, b), first in zip(tlx.PAIRS, wins)]
    np.testing.assert_array_equal([w[k] for k in tlx.SUBSCALES],
                                  np.bincount(winners, minlength=6))
    score = tlx.weighted_tlx(r, w)
    assert min(ratings) - 1e-9 <= score <= max(ratings) + 1e-9
    assert score == pytest.approx(np.average(ratings, weights=[w[k] for k in tlx.SUBSCALES]))
    a = tlx.TLXAnswer.from_dict({"ratings": r, "choices": ch})
    assert a.weighted_score == pytest.approx(score)
    assert a.raw == pytest.approx(np.mean(ratings))


def test_answer_round_trips_through_json():
    a = tlx.TLXAnswer.from_dict({"ratings": RATINGS, "choices": _choices_by_ranking(RANKING)})
    d = json.loads(json.dumps(a.to_dict()))
    assert d["raw_tlx"] == 45.0 and d["weighted_tlx"] == pytest.approx(850 / 15)
    assert d["weights"]["mental"] == 5
    assert tlx.TLXAnswer.from_dict(d) == a
    raw_only = tlx.TLXAnswer.from_dict({"ratings": RATINGS})
    assert not raw_only.weighted and raw_only.to_dict()["weighted_tlx"] is None


def test_form_values_strings_and_integral_floats_are_read_as_ints():
    """What a browser form (strings) or JSON (55.0) gives is the same answer."""
    a = tlx.TLXAnswer.from_dict({"ratings": {k: str(v) for k, v in RATINGS.items()}})
    b = tlx.TLXAnswer.from_dict({"ratings": {k: float(v) for k, v in RATINGS.items()}})
    assert a.ratings == b.ratings == RATINGS
    assert all(type(v) is int for v in a.ratings.values())


@pytest.mark.parametrize("value, words", [
    (105, "physical (Physical demand) = 105 is out of range"),
    (-5, "physical (Physical demand) = -5 is out of range"),
    (52, "physical (Physical demand) = 52 is not on the scale's marks"),
    (52.5, "physical (Physical demand) = 52.5 is not on the scale's marks"),
    ("abc", "physical (Physical demand) = 'abc' is not a number"),
    (True, "physical (Physical demand) = True is not a number"),
    (float("nan"), "physical (Physical demand) = nan is out of range"),
    (float("inf"), "physical (Physical demand) = inf is out of range"),
    ("", "physical (Physical demand) is missing"),
    (None, "physical (Physical demand) is missing"),
])
def test_bad_rating_refused_naming_the_subscale(value, words):
    with pytest.raises(tlx.TLXError) as e:
        tlx.TLXAnswer.from_dict({"ratings": {**RATINGS, "physical": value}})
    msg = str(e.value)
    assert msg.startswith(words) and "\n" not in msg
    assert msg.endswith("give a whole number from 0 to 100 in steps of 5")
    assert isinstance(e.value, ValueError)


def test_missing_or_unknown_subscale_refused():
    r = dict(RATINGS)
    del r["effort"]
    with pytest.raises(tlx.TLXError, match=r"^effort \(Effort\) is missing"):
        tlx.check_ratings(r)
    with pytest.raises(tlx.TLXError, match=r"^unknown subscale 'mentl': the subscales are "
                                           r"mental, physical"):
        tlx.check_ratings({**RATINGS, "mentl": 50})
    with pytest.raises(tlx.TLXError, match="has no 'ratings'"):
        tlx.TLXAnswer.from_dict({"choices": None})
    with pytest.raises(tlx.TLXError, match="not list"):
        tlx.TLXAnswer.from_dict({"ratings": [50] * 6})


def test_bad_choices_refused_naming_the_pair():
    ch = _choices_by_ranking(RANKING)
    missing = dict(ch)
    del missing["temporal/effort"]
    with pytest.raises(tlx.TLXError, match=r"^pair temporal/effort \(Temporal demand or "
                                           r"Effort\) is missing"):
        tlx.check_choices(missing)
    with pytest.raises(tlx.TLXError, match=r"^pair mental/physical: the choice 'effort' is not "
                                           r"one of mental, physical"):
        tlx.check_choices({**ch, "mental/physical": "effort"})
    with pytest.raises(tlx.TLXError, match="pair mental/physical is answered twice"):
        tlx.check_choices({**ch, "physical/mental": "mental"})
    with pytest.raises(tlx.TLXError, match="unknown pair 'mental/mental'"):
        tlx.check_choices({**ch, "mental/mental": "mental"})


def test_weights_checked():
    w = tlx.weights_from_choices(_choices_by_ranking(RANKING))
    with pytest.raises(tlx.TLXError, match="the weights sum to 16, not 15"):
        tlx.weighted_tlx(RATINGS, {**w, "physical": 1})
    with pytest.raises(tlx.TLXError, match=r"weight of mental \(Mental demand\) = 6"):
        tlx.weighted_tlx(RATINGS, {**w, "mental": 6, "effort": 3})
    with pytest.raises(tlx.TLXError, match="unknown subscale 'x' in the weights"):
        tlx.weighted_tlx(RATINGS, {**w, "x": 0})
