"""Checks for the exercise of chapter 5 (feedback): the preferences implied by absolute ratings.

The student's function is compared with :func:`handover_tutorial.feedback.records.implied_preferences_from_ratings`
on ratings drawn here, not on the notebook's.
"""

from __future__ import annotations

import numbers
from collections import Counter
from collections.abc import Callable

from handover_tutorial.exercises.common import call_student, check, check_rng, lookup, passed
from handover_tutorial.feedback.records import Preference, Rating, implied_preferences_from_ratings, to_gp_data


def _as_pairs(result, what: str) -> Counter:
    """The student's answer as a multiset of (better, worse) id pairs (Preference records or 2-tuples)."""
    if result is None:
        raise AssertionError(f"{what}: your function returned None (did you forget `return`?)")
    pairs = Counter()
    for item in result:
        if isinstance(item, Preference):
            pairs[(item.better, item.worse)] += 1
        else:
            try:
                better, worse = item
            except (TypeError, ValueError) as error:
                raise AssertionError(f"{what}: expected (better, worse) pairs, got the item {item!r}") from error
            ids = []
            for episode_id in (better, worse):
                if isinstance(episode_id, bool) or not isinstance(episode_id, numbers.Integral):
                    raise AssertionError(f"{what}: episode ids are integers, got {episode_id!r} in {item!r}")
                ids.append(int(episode_id))
            pairs[tuple(ids)] += 1
    return pairs


def _repeat_hint(got: Counter, expected: Counter) -> str:
    if set(got) == set(expected) and sum(got.values()) < sum(expected.values()):
        return (" The right pairs, but some fewer times than expected: an episode rated twice takes part with each "
                "of its ratings, so a pair can come more than once (a set, or a check for pairs already found, "
                "drops the repeats).")
    return ""


@check
def check_implied_preferences(student: Callable | None = None, seed: int | None = None, n_cases: int = 4) -> None:
    """Check ``implied_preferences(ratings, min_gap) -> list of (better_id, worse_id)``.

    ratings: a list of :class:`Rating` (episode_id, value 1-10); min_gap: the smallest rating difference that
    implies a preference (points). Order of the pairs does not matter; repeats do.
    """
    if not isinstance(n_cases, int) or n_cases < 1:
        raise ValueError(f"n_cases must be an integer >= 1, got {n_cases!r}")
    student = lookup(student, "implied_preferences", (implied_preferences_from_ratings, to_gp_data))
    # An episode rated twice, 7 points apart: its two ratings imply nothing about it against itself.
    ratings = [Rating(3, 9), Rating(8, 5), Rating(3, 2)]
    got = _as_pairs(call_student(student, list(ratings), 2, what="implied_preferences"), "an episode rated twice")
    expected = Counter((p.better, p.worse) for p in implied_preferences_from_ratings(ratings, min_gap=2))
    if got != expected:
        hint = (" An episode is never preferred over itself: compare ratings of different episodes only."
                if any(better == worse for better, worse in got) else "")
        raise AssertionError(f"an episode rated twice (min_gap = 2, ratings [(3, 9), (8, 5), (3, 2)]): expected "
                             f"the pairs {sorted(expected.elements())}, got {sorted(got.elements())}.{hint}")
    # Episode 3 rated twice, both times 3 or more points above episode 8: the pair (3, 8) comes twice.
    ratings = [Rating(3, 9), Rating(8, 5), Rating(3, 8)]
    got = _as_pairs(call_student(student, list(ratings), 2, what="implied_preferences"), "a pair that comes twice")
    expected = Counter((p.better, p.worse) for p in implied_preferences_from_ratings(ratings, min_gap=2))
    if got != expected:
        raise AssertionError(f"a pair that comes twice (min_gap = 2, ratings [(3, 9), (8, 5), (3, 8)]): expected "
                             f"the pairs {sorted(expected.elements())}, got {sorted(got.elements())}."
                             f"{_repeat_hint(got, expected)}")
    for case in range(n_cases):
        rng = check_rng(seed, 500 + case)
        n = int(rng.integers(3, 10))
        ids = rng.choice(100, size=n, replace=case % 2 == 1)  # odd cases rate some episode twice
        ratings = [Rating(int(i), int(v)) for i, v in zip(ids, rng.integers(1, 11, size=n), strict=True)]
        min_gap = int(rng.integers(1, 4))
        got = _as_pairs(call_student(student, list(ratings), min_gap, what="implied_preferences"),
                        f"case {case + 1}")
        expected = Counter((p.better, p.worse) for p in implied_preferences_from_ratings(ratings, min_gap=min_gap))
        if got != expected:
            missing = sorted((expected - got).elements())
            extra = sorted((got - expected).elements())
            raise AssertionError(
                f"case {case + 1} (min_gap = {min_gap}, ratings {[(r.episode_id, r.value) for r in ratings]}): "
                f"missing pairs {missing}, unexpected pairs {extra}.{_repeat_hint(got, expected)}"
            )
    passed(f"implied_preferences matches the package on two episodes rated twice and {n_cases} random sets of "
           "ratings")
