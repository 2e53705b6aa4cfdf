"""What a person can answer after a handover: an absolute rating, a preference, "about the same", or a skip.

Chapter 5 ("Feedback") derives these records from the paper's Sec. 3.3 and 4.2: the person either rates the
handover on an absolute scale from 1 (worst) to 10 (best) or says whether it was better than the previous one.
:func:`to_gp_data` turns a list of records into the index arrays the GP latent reward of chapter 6 consumes.

Every record checks itself on construction, so an invalid answer can never reach a log or the GP.
"""

from __future__ import annotations

import numbers
from collections.abc import Iterable, Mapping, Sequence, Set
from dataclasses import dataclass
from itertools import combinations

import numpy as np

RATING_MIN = 1
RATING_MAX = 10


#: The largest episode id (numpy's int64).
EPISODE_ID_MAX = 2**63 - 1


def check_episode_id(field_name: str, value: object) -> int:
    """Check an episode id: a non-negative integer (bool is rejected: True is not an episode)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ValueError(f"{field_name} = {value!r} is not an episode id; an id is a non-negative integer")
    if value < 0:
        raise ValueError(f"{field_name} = {value!r} is negative; an episode id is a non-negative integer")
    if value > EPISODE_ID_MAX:  # the GP's and the log's arrays of ids are 64-bit
        raise ValueError(f"{field_name} = {value!r} is too large; an episode id is at most {EPISODE_ID_MAX}")
    return int(value)


def _rating_value(value: object) -> int:
    """Check an absolute rating: an integer from 1 to 10; 7.5, NaN, True and "7" are all rejected."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ValueError(f"rating value {value!r} is invalid: a rating is an integer from {RATING_MIN} to "
                         f"{RATING_MAX}")
    if not RATING_MIN <= value <= RATING_MAX:
        raise ValueError(f"rating value {value!r} is out of range: a rating is an integer from {RATING_MIN} "
                         f"to {RATING_MAX}")
    return int(value)


@dataclass(frozen=True)
class Rating:
    """An absolute rating of one episode: an integer from 1 (worst) to 10 (best), as in the paper."""

    episode_id: int
    value: int

    def __post_init__(self):
        # Normalise numpy integers to plain int so records compare equal and serialise to JSON.
        object.__setattr__(self, "episode_id", check_episode_id("episode_id", self.episode_id))
        object.__setattr__(self, "value", _rating_value(self.value))

    @property
    def episode_ids(self) -> tuple[int, ...]:
        return (self.episode_id,)


@dataclass(frozen=True)
class Preference:
    """The handover of episode ``better`` was preferred over that of episode ``worse``."""

    better: int
    worse: int

    def __post_init__(self):
        object.__setattr__(self, "better", check_episode_id("better", self.better))
        object.__setattr__(self, "worse", check_episode_id("worse", self.worse))
        if self.better == self.worse:
            raise ValueError(f"episode {self.better} cannot be preferred over itself (better == worse)")

    @property
    def episode_ids(self) -> tuple[int, ...]:
        return (self.better, self.worse)


@dataclass(frozen=True)
class Same:
    """The two handovers felt about the same.

    The GP reads this as both preferences, ``first ≻ second`` and ``second ≻ first``. Under the probit
    likelihood Φ((R_i − R_j)/(√2 σ_p)) the product of the two terms is largest when R_i = R_j, so the pair
    pulls the two latent rewards together without saying which is higher.
    """

    first: int
    second: int

    def __post_init__(self):
        object.__setattr__(self, "first", check_episode_id("first", self.first))
        object.__setattr__(self, "second", check_episode_id("second", self.second))
        if self.first == self.second:
            raise ValueError(f"episode {self.first} cannot be compared with itself (first == second)")

    @property
    def episode_ids(self) -> tuple[int, ...]:
        return (self.first, self.second)


@dataclass(frozen=True)
class Skip:
    """The person answered but gave no information about this episode (it still counts as seen)."""

    episode_id: int

    def __post_init__(self):
        object.__setattr__(self, "episode_id", check_episode_id("episode_id", self.episode_id))

    @property
    def episode_ids(self) -> tuple[int, ...]:
        return (self.episode_id,)


Record = Rating | Preference | Same | Skip

_KINDS: dict[str, type] = {"rating": Rating, "preference": Preference, "same": Same, "skip": Skip}
_KIND_OF: dict[type, str] = {cls: kind for kind, cls in _KINDS.items()}
_FIELDS: dict[str, tuple[str, ...]] = {
    "rating": ("episode_id", "value"),
    "preference": ("better", "worse"),
    "same": ("first", "second"),
    "skip": ("episode_id",),
}
#: The "kind" values of the feedback records.
KINDS: tuple[str, ...] = tuple(_KINDS)


def _not_a_record(obj: object) -> str:
    return f"{obj!r} is not a feedback record; expected one of Rating, Preference, Same, Skip"


def is_record(obj: object) -> bool:
    """True for a Rating, Preference, Same or Skip."""
    return type(obj) in _KIND_OF


def list_of_records(value, name: str, what: str = "feedback records") -> list:
    """``value``, a list (or other iterable) of records, as a list; a bare record or something that is not
    iterable raises ValueError naming ``name`` (the items themselves are the caller's to check)."""
    if is_record(value):
        raise ValueError(f"{name} = {value!r} is one record; give a list of them, e.g. [record] ({name} must be a "
                         f"list of {what})")
    try:
        return list(value)
    except TypeError:
        raise ValueError(f"{name} = {value!r} must be a list of {what}") from None


def record_to_dict(record: Record) -> dict:
    """A JSON-ready dict with a "kind" field, e.g. ``{"kind": "rating", "episode_id": 3, "value": 8}``."""
    if not is_record(record):
        raise ValueError(_not_a_record(record))
    kind = _KIND_OF[type(record)]
    return {"kind": kind, **{name: getattr(record, name) for name in _FIELDS[kind]}}


def record_from_dict(data: Mapping) -> Record:
    """The inverse of :func:`record_to_dict`; an unknown kind or missing/extra fields raise ValueError."""
    if not isinstance(data, Mapping):
        raise ValueError(f"a feedback record is a mapping with a 'kind' field, got {data!r}")
    kind = data.get("kind")
    if not isinstance(kind, str) or kind not in _KINDS:
        raise ValueError(f"unknown feedback kind {kind!r}; the kinds are: {', '.join(KINDS)}")
    expected = set(_FIELDS[kind])
    given = set(data) - {"kind"}
    if given != expected:
        raise ValueError(f"a {kind!r} record has the fields {sorted(expected)}, got {sorted(given)}")
    return _KINDS[kind](**{name: data[name] for name in _FIELDS[kind]})


#: What ``implied_preferences=True`` adds, in words (``learn --implied-preferences`` prints it beside the results).
IMPLIED_PREFERENCES_DESCRIPTION = (
    "every two ratings more than one point apart also enter the GP as a preference of the higher, as the "
    "authors' code does; each rating then counts once more for every other rating that far from it"
)


def implied_preferences_from_ratings(ratings: Sequence[Rating], *, min_gap: int = 2) -> list[Preference]:
    """Preferences implied by pairs of ratings: for every two rated episodes whose ratings differ by at least
    ``min_gap`` points (default 2, i.e. "more than one point", as the authors' code does), the higher-rated
    episode is preferred over the lower-rated one. Two ratings of the same episode imply nothing.
    """
    if isinstance(min_gap, bool) or not isinstance(min_gap, numbers.Integral) or min_gap < 1:
        raise ValueError(f"min_gap = {min_gap!r} must be an integer >= 1 (two equal ratings imply no preference)")
    ratings = list_of_records(ratings, "ratings", "Rating records")
    for r in ratings:
        if not isinstance(r, Rating):
            raise ValueError(f"{r!r} is not a Rating; implied preferences come from ratings only")
    implied = []
    for a, b in combinations(ratings, 2):
        if a.episode_id == b.episode_id or abs(a.value - b.value) < min_gap:
            continue
        hi, lo = (a, b) if a.value > b.value else (b, a)
        implied.append(Preference(hi.episode_id, lo.episode_id))
    return implied


def to_gp_data(
    records: Iterable[Record], episode_ids: Sequence[int], *, implied_preferences: bool = False
) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """Turn feedback records into the GP's data, with episodes addressed by their row in ``episode_ids``.

    records: the answers, in any order (Skip records carry no information and are dropped).
    episode_ids: (E,) distinct ids; row i of the GP's inputs belongs to episode ``episode_ids[i]``.
    implied_preferences: also add, for each two rated episodes more than one point apart, a preference of the
        higher over the lower (what the authors' code does). Off by default: a rating already enters the GP
        through its Gaussian likelihood, so its implied preferences count the same answer again, once for every
        other rating more than a point from it, and make the posterior over-confident; switch it on to
        reproduce the authors' setting or to compare.

    Returns ``preferences`` (N, 2) int rows (better, worse) of row indices -- a Same adds both orders -- and
    ``(rating_indices (M,) int, rating_values (M,) float)`` on the paper's 1-10 scale.
    Unknown ids raise ValueError naming them.
    """
    if not isinstance(implied_preferences, bool | np.bool_):
        raise ValueError(f"implied_preferences = {implied_preferences!r} must be True or False")
    records = list_of_records(records, "records")
    if isinstance(episode_ids, Set | Mapping):
        raise ValueError(f"episode_ids = {episode_ids!r} has no order; give a list, whose order is that of the GP's "
                         "input rows")
    try:
        ids = [check_episode_id("episode_ids entry", i) for i in episode_ids]
    except TypeError:
        raise ValueError(f"episode_ids = {episode_ids!r} must be a list of episode ids, one per GP input row") from None
    row = {episode_id: i for i, episode_id in enumerate(ids)}
    if len(row) != len(ids):
        duplicates = sorted({i for i in ids if ids.count(i) > 1})
        raise ValueError(f"episode_ids must be distinct; repeated: {duplicates}")
    for r in records:
        if not is_record(r):
            raise ValueError(_not_a_record(r))
    unknown = sorted({i for r in records for i in r.episode_ids if i not in row})
    if unknown:
        raise ValueError(f"feedback refers to episode ids {unknown} that are not in episode_ids")

    ratings = [r for r in records if isinstance(r, Rating)]
    pairs: list[tuple[int, int]] = []
    for r in records:
        if isinstance(r, Preference):
            pairs.append((row[r.better], row[r.worse]))
        elif isinstance(r, Same):
            pairs.append((row[r.first], row[r.second]))
            pairs.append((row[r.second], row[r.first]))
    if implied_preferences:
        pairs.extend((row[p.better], row[p.worse]) for p in implied_preferences_from_ratings(ratings))

    preferences = np.array(pairs, dtype=np.int64).reshape(-1, 2)
    rating_indices = np.array([row[r.episode_id] for r in ratings], dtype=np.int64)
    rating_values = np.array([float(r.value) for r in ratings], dtype=float)
    return preferences, (rating_indices, rating_values)
