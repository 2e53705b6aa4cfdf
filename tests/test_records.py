"""Feedback records: validation, JSON round trip, and the GP's index arrays."""

import json
import math
import re

import numpy as np
import pytest

from handover_tutorial.feedback.records import (
    Preference,
    Rating,
    Same,
    Skip,
    implied_preferences_from_ratings,
    record_from_dict,
    record_to_dict,
    to_gp_data,
)


@pytest.mark.parametrize("bad", [0, 11, -3, 7.5, 7.0, math.nan, True, False, "7", None])
def test_rating_rejects_anything_but_an_integer_from_1_to_10(bad):
    with pytest.raises(ValueError, match="an integer from 1 to 10") as info:
        Rating(0, bad)
    assert repr(bad) in str(info.value)


def test_rating_accepts_every_value_on_the_scale_and_numpy_integers():
    assert [Rating(3, v).value for v in range(1, 11)] == list(range(1, 11))
    r = Rating(np.int64(4), np.int32(9))
    assert r == Rating(4, 9) and type(r.value) is int and type(r.episode_id) is int


@pytest.mark.parametrize("make", [lambda: Preference(2, 2), lambda: Same(5, 5)])
def test_an_episode_cannot_be_compared_with_itself(make):
    with pytest.raises(ValueError, match="itself"):
        make()


@pytest.mark.parametrize("bad_id", [-1, 1.0, "3", True, None])
@pytest.mark.parametrize("make", [lambda i: Rating(i, 5), lambda i: Preference(i, 7), lambda i: Preference(7, i),
                                  lambda i: Same(i, 7), lambda i: Skip(i)])
def test_ids_must_be_non_negative_integers(make, bad_id):
    with pytest.raises(ValueError, match="id"):
        make(bad_id)


def test_records_are_frozen():
    r = Rating(1, 5)
    with pytest.raises(AttributeError):
        r.value = 6


def test_json_round_trip_of_every_kind():
    records = [Rating(0, 10), Preference(3, 1), Same(4, 2), Skip(9)]
    for r in records:
        d = record_to_dict(r)
        assert d["kind"] in {"rating", "preference", "same", "skip"}
        assert record_from_dict(json.loads(json.dumps(d))) == r


@pytest.mark.parametrize("data", [
    {"kind": "vote", "episode_id": 1},
    {"kind": "rating", "episode_id": 1},
    {"kind": "rating", "episode_id": 1, "value": 5, "extra": 1},
    {"kind": "rating", "episode_id": 1, "value": 12},
    {"kind": "preference", "better": 1, "worse": 1},
    [1, 2],
])
def test_from_dict_rejects_malformed_data(data):
    with pytest.raises(ValueError):
        record_from_dict(data)


def test_to_gp_data_maps_ids_to_rows():
    ids = [10, 20, 30, 40]
    records = [Rating(30, 8), Preference(20, 10), Skip(40), Rating(10, 2), Preference(40, 30)]
    prefs, (r_idx, r_val) = to_gp_data(records, ids)
    assert prefs.tolist() == [[1, 0], [3, 2]]
    assert r_idx.tolist() == [2, 0]
    assert r_val.tolist() == [8.0, 2.0] and r_val.dtype == float
    assert prefs.dtype.kind == "i" and r_idx.dtype.kind == "i"


def test_to_gp_data_same_becomes_both_preferences():
    prefs, _ = to_gp_data([Same(5, 7)], [7, 5])
    assert sorted(map(tuple, prefs.tolist())) == [(0, 1), (1, 0)]


def test_to_gp_data_empty_has_the_right_shapes():
    prefs, (r_idx, r_val) = to_gp_data([], [1, 2])
    assert prefs.shape == (0, 2) and r_idx.shape == (0,) and r_val.shape == (0,)


def test_to_gp_data_names_unknown_ids():
    with pytest.raises(ValueError, match=r"\[5, 99\]"):
        to_gp_data([Rating(99, 3), Preference(1, 5)], [0, 1, 2])


def test_to_gp_data_rejects_repeated_episode_ids():
    with pytest.raises(ValueError, match="distinct"):
        to_gp_data([], [1, 2, 1])


def test_implied_preferences_only_for_ratings_more_than_one_point_apart():
    ids = [0, 1, 2, 3]
    records = [Rating(0, 9), Rating(1, 8), Rating(2, 4), Rating(3, 9)]
    without, _ = to_gp_data(records, ids)
    assert without.shape == (0, 2)
    with_implied, (r_idx, _) = to_gp_data(records, ids, implied_preferences=True)
    # 9 vs 8 and 9 vs 9 imply nothing; every pair with a gap of 2 or more implies higher > lower.
    assert sorted(map(tuple, with_implied.tolist())) == [(0, 2), (1, 2), (3, 2)]
    assert len(r_idx) == 4  # the ratings themselves are still there


def test_implied_preferences_ignore_two_ratings_of_one_episode():
    assert implied_preferences_from_ratings([Rating(1, 2), Rating(1, 9)]) == []


def test_to_gp_data_wants_the_rows_in_an_order():
    # A set's order is not the caller's: its ids would be matched to the GP's input rows by chance.
    for unordered in ({0, 1}, frozenset({0, 1}), {0: "a", 1: "b"}):
        with pytest.raises(ValueError, match="has no order; give a list"):
            to_gp_data([Rating(0, 5)], unordered)
    assert to_gp_data([Rating(1, 5)], (2, 1))[1][0].tolist() == [1]  # a tuple is ordered


def test_implied_preferences_refuse_a_bare_rating_and_a_number():
    with pytest.raises(ValueError, match=r"ratings = Rating\(episode_id=1, value=5\) is one record; give a list"):
        implied_preferences_from_ratings(Rating(1, 5))
    with pytest.raises(ValueError, match="ratings = 5 must be a list of Rating records"):
        implied_preferences_from_ratings(5)


def test_gp_data_refuses_a_bare_record_and_a_switch_given_as_text():
    with pytest.raises(ValueError, match="must be a list of feedback records"):
        to_gp_data(Rating(0, 5), [0])
    with pytest.raises(ValueError, match="implied_preferences = 'no' must be True or False"):
        to_gp_data([Rating(0, 5)], [0], implied_preferences="no")
    with pytest.raises(ValueError, match="episode_ids = 3 must be a list of episode ids"):
        to_gp_data([Rating(0, 5)], 3)


@pytest.mark.parametrize(("call", "words"), [
    (lambda: implied_preferences_from_ratings([Rating(0, 5), Rating(1, 5)], min_gap=0),
     "min_gap = 0 must be an integer >= 1 (two equal ratings imply no preference)"),
    (lambda: implied_preferences_from_ratings([Rating(0, 5)], min_gap="2"), "min_gap = '2' must be an integer"),
    (lambda: implied_preferences_from_ratings([Rating(0, 5), Skip(1)]), "Skip(episode_id=1) is not a Rating"),
    (lambda: record_from_dict({"kind": ["rating"]}), "unknown feedback kind ['rating']"),
    (lambda: to_gp_data(5, [0]), "records = 5 must be a list of feedback records"),
])
def test_input_of_the_wrong_type_is_refused_by_name(call, words):
    with pytest.raises(ValueError, match=re.escape(words)):
        call()
