"""The simulated rater: its hidden quality follows what the paper reports, and its answers are noisy but fair."""

import math
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from handover_tutorial.feedback.rater import FIRM_TASTE, RaterTaste, SimulatedRater, true_quality, worst_failure
from handover_tutorial.feedback.records import Preference, Rating, Same
from handover_tutorial.params import PAPER_INITIAL_REWARD
from handover_tutorial.sim.record import Metrics


def metrics(t=0.56, force=39.4, rate=250.0, torque=5.5, outcome="success"):
    return {"handover_time": t, "peak_force": force, "peak_torque": torque, "peak_force_rate": rate,
            "time_to_peak_force": 0.3, "outcome": outcome}


TYPICAL = metrics()  # the medians of the authors' 44 real trials
EXCELLENT = metrics(t=0.5, force=25.0, rate=150.0, torque=4.5)
MID_SPEED = 0.55
MIDDLING = metrics(t=0.8)  # a so-so handover: compared with the previous one rather than rated

speeds = st.floats(0.1, 1.0)
times = st.floats(0.5, 3.0)  # below 0.5 s a static release starts to feel too quick
forces = st.floats(0.0, 150.0)
rates = st.floats(0.0, 1500.0)
torques = st.floats(0.0, 15.0)


@pytest.mark.parametrize("outcome", ["drop", "no_release", "unstable"])
@pytest.mark.parametrize("speed", [0.1, 0.55, 1.0])
def test_failures_score_between_1_and_2_whatever_the_numbers(outcome, speed):
    for m in (metrics(outcome=outcome), metrics(t=math.nan, force=None, rate=None, torque=None, outcome=outcome)):
        assert 1.0 <= true_quality(m, speed) <= 2.0


def test_median_real_trial_scores_well_and_an_excellent_one_better():
    # The taste is calibrated on the simulator's initial policy (about 6.8, bench/rater_calibration.py); the
    # authors' median real trial, which includes learned policies, is better than that.
    assert PAPER_INITIAL_REWARD < true_quality(TYPICAL, MID_SPEED) <= 9.0  # above the initial policy's 6.8
    assert true_quality(EXCELLENT, MID_SPEED) > true_quality(TYPICAL, MID_SPEED) + 0.5
    assert true_quality(EXCELLENT, 0.1) >= 9.0


def test_a_slow_release_is_disliked_in_static_handovers():
    assert true_quality(metrics(t=1.5), 0.1) < 6.0
    assert true_quality(metrics(t=1.5), 0.1) < true_quality(metrics(t=0.55), 0.1) - 3.0
    # Within 0.6 s the duration hardly matters when the person stands still.
    assert abs(true_quality(metrics(t=0.45), 0.1) - true_quality(metrics(t=0.55), 0.1)) < 0.3


def test_a_snatch_like_release_costs_a_little_when_static_but_not_when_dynamic():
    assert true_quality(metrics(t=0.25), 0.1) < true_quality(metrics(t=0.45), 0.1) - 0.3
    assert true_quality(metrics(t=0.25), 1.0) > true_quality(metrics(t=0.45), 1.0)


def test_the_worst_successful_real_trial_is_bad_but_not_below_a_failure():
    worst = metrics(t=2.0, force=74.1, rate=412.0, torque=7.6)
    failures = [true_quality(metrics(outcome=outcome), MID_SPEED) for outcome in ("drop", "no_release", "unstable")]
    assert max(failures) == worst_failure() == 1.5
    for speed in (0.1, MID_SPEED, 1.0):
        assert max(failures) <= true_quality(worst, speed) < 3.0
    # Without the floor this trial would score 1.30 at 0.55 m/s: below a robot that never lets go.
    assert true_quality(worst, MID_SPEED) == worst_failure()


@settings(max_examples=60, deadline=None)
@given(speed=speeds, t=st.floats(0.0, 3.0), force=forces, rate=rates, torque=torques)
def test_no_successful_handover_scores_below_a_failure(speed, t, force, rate, torque):
    q = true_quality(metrics(t, force, rate, torque), speed)
    assert q >= max(true_quality(metrics(outcome=o), speed) for o in ("drop", "no_release", "unstable"))


def test_a_taste_with_higher_failure_scores_moves_the_floor_with_them():
    taste = RaterTaste(quality_drop=2.0, quality_no_release=1.2, quality_unstable=1.0)
    assert worst_failure(taste) == 2.0
    assert true_quality(metrics(t=3.0, force=150.0, rate=1500.0), 1.0, taste) == 2.0
    assert true_quality(TYPICAL, MID_SPEED, taste) == true_quality(TYPICAL, MID_SPEED)  # above it: as before


def test_metrics_record_gives_the_same_quality_as_the_mapping():
    record = Metrics(0.56, 39.4, 5.5, 250.0, 0.3, "success")
    assert true_quality(record, 0.3) == true_quality(TYPICAL, 0.3)


@settings(max_examples=60, deadline=None)
@given(speed=speeds, t=times, force=forces, rate=rates, torque=torques, dt=st.floats(0.01, 1.0),
       df=st.floats(1.0, 50.0), dr=st.floats(10.0, 500.0), dq=st.floats(0.5, 5.0))
def test_quality_stays_on_the_scale_and_falls_with_each_penalty(speed, t, force, rate, torque, dt, df, dr, dq):
    q = true_quality(metrics(t, force, rate, torque), speed)
    assert 1.0 <= q <= 10.0
    assert true_quality(metrics(t + dt, force, rate, torque), speed) <= q
    assert true_quality(metrics(t, force + df, rate, torque), speed) <= q
    assert true_quality(metrics(t, force, rate + dr, torque), speed) <= q
    assert true_quality(metrics(t, force, rate, torque + dq), speed) <= q
    # Large increases are felt, not just "not better" (unless q is already at the floor of a failure's score).
    assert true_quality(metrics(t, force + 30.0, rate, torque), speed) < q or q < worst_failure() + 0.01
    assert true_quality(metrics(t + 0.5, force, rate, torque), speed) < q or q < worst_failure() + 0.01


@settings(max_examples=40, deadline=None)
@given(t=st.floats(0.0, 3.0), dt=st.floats(0.01, 1.0))
def test_at_full_speed_faster_is_always_better(t, dt):
    slower, faster = true_quality(metrics(t + dt), 1.0), true_quality(metrics(t), 1.0)
    # Better, unless both are so slow that they score as a failure (from about 1.7 s on, with these forces).
    assert slower < faster or slower == faster == worst_failure()


@pytest.mark.parametrize("t", [0.4, 0.5, 0.6])  # the contact times the paper discusses
def test_faster_handovers_matter_more_at_high_speed(t):
    def gain_from_faster(speed):
        return true_quality(metrics(t=t - 0.1), speed) - true_quality(metrics(t=t), speed)
    assert gain_from_faster(1.0) > gain_from_faster(0.1)
    assert gain_from_faster(1.0) > 0.3


def test_forces_matter_more_at_high_speed():
    def loss_from_force(speed):
        return true_quality(metrics(t=0.4, force=30.0), speed) - true_quality(metrics(t=0.4, force=60.0), speed)
    assert loss_from_force(1.0) > loss_from_force(0.1) > 0


@pytest.mark.parametrize("speed", [0.0, 0.09, 1.01, -1.0, math.nan])
def test_speed_out_of_range_is_rejected(speed):
    with pytest.raises(ValueError, match="speed"):
        true_quality(TYPICAL, speed)
    with pytest.raises(ValueError, match="speed"):
        SimulatedRater(0).feedback(0, TYPICAL, speed)


@pytest.mark.parametrize("outcome", ["crash", None, "Success"])
def test_unknown_outcome_is_rejected(outcome):
    with pytest.raises(ValueError, match="outcome"):
        true_quality(metrics(outcome=outcome), 0.5)


@pytest.mark.parametrize("key,value", [("handover_time", None), ("peak_force", math.nan), ("peak_force_rate", -1.0),
                                       ("peak_torque", "5")])
def test_a_success_with_a_missing_number_is_rejected(key, value):
    m = metrics()
    m[key] = value
    with pytest.raises(ValueError, match=key):
        true_quality(m, 0.5)


def test_bad_rater_settings_are_rejected():
    for kwargs, words in (({"sigma_rating": -1.0}, "sigma_rating = -1.0 must be a finite number >= 0"),
                          ({"sigma_preference": 0.0}, "sigma_preference = 0 is not allowed"),
                          ({"absolute_low": 9.0, "absolute_high": 8.0}, "need 1 <= absolute_low <= absolute_high"),
                          ({"p_absolute_mid": 1.5}, "p_absolute_mid = 1.5 is a probability in [0, 1]"),
                          ({"same_threshold": math.nan}, "same_threshold = nan must be a finite number")):
        with pytest.raises(ValueError, match=re.escape(words)):
            SimulatedRater(0, **kwargs)
    with pytest.raises(ValueError, match="quality_drop"):
        RaterTaste(quality_drop=0.0)
    with pytest.raises(ValueError, match="time_width = 0 must be > 0"):
        RaterTaste(time_width=0)
    with pytest.raises(ValueError, match="sensitivity = 'x' must be a finite number"):
        RaterTaste(sensitivity="x")
    with pytest.raises(ValueError, match="sigma_rating = 'a' must be a finite number"):
        SimulatedRater(0, sigma_rating="a")
    with pytest.raises(ValueError, match=r"previous = \(2,\) must be \(episode_id, metrics, speed\)"):
        SimulatedRater(0).feedback(3, metrics(), 0.5, previous=(2,))


@pytest.mark.parametrize("seed", range(6))  # whichever answer a seed's draws choose, a rating or a comparison
def test_a_wrong_episode_id_fails_for_every_seed(seed):
    rater = SimulatedRater(seed)
    with pytest.raises(ValueError, match="previous episode_id = 'x' is not an episode id"):
        rater.feedback(3, MIDDLING, 0.5, previous=("x", MIDDLING, 0.5))
    with pytest.raises(ValueError, match="previous episode_id = 3 is the episode itself"):
        rater.feedback(3, MIDDLING, 0.5, previous=(3, MIDDLING, 0.5))
    with pytest.raises(ValueError, match="episode_id = -1 is negative"):
        rater.feedback(-1, MIDDLING, 0.5, previous=(0, MIDDLING, 0.5))
    with pytest.raises(ValueError, match="seed = -2 must be an integer >= 0"):
        SimulatedRater(-2)


def _population(n, seed):
    """n random episodes spread over the real-trial ranges and beyond, with some failures."""
    rng = np.random.default_rng(seed)
    eps = []
    for _ in range(n):
        outcome = rng.choice(["success"] * 9 + ["no_release"])
        eps.append((metrics(t=rng.uniform(0.3, 2.0), force=rng.uniform(18.0, 75.0), rate=rng.uniform(100.0, 420.0),
                            torque=rng.uniform(4.0, 7.6), outcome=str(outcome)), rng.uniform(0.1, 1.0)))
    return eps


def test_first_episode_is_rated():
    records = SimulatedRater(3).feedback(0, TYPICAL, 0.5)
    assert len(records) == 1 and isinstance(records[0], Rating)


def test_absolute_ratings_are_mostly_given_at_the_extremes():
    rater = SimulatedRater(11)
    eps = _population(600, seed=5)
    rated_q, compared_q = [], []
    for i in range(1, len(eps)):
        (m, s), (m_prev, s_prev) = eps[i], eps[i - 1]
        (record,) = rater.feedback(i, m, s, previous=(i - 1, m_prev, s_prev))
        q = rater.true_quality(m, s)
        (rated_q if isinstance(record, Rating) else compared_q).append(q)
    rated_q, compared_q = np.array(rated_q), np.array(compared_q)
    extreme = (rated_q <= rater.absolute_low) | (rated_q >= rater.absolute_high)
    assert extreme.mean() > 0.6
    assert len(compared_q) > 0 and np.all((compared_q > rater.absolute_low) & (compared_q < rater.absolute_high))
    # Some middling episodes still get an absolute rating, with the small probability p_absolute_mid.
    n_mid_rated = int((~extreme).sum())
    assert 0 < n_mid_rated < 0.3 * (n_mid_rated + len(compared_q))


def test_absolute_ratings_track_the_true_quality():
    rater = SimulatedRater(2, sigma_rating=0.7)
    for m in (metrics(t=0.45, force=22.0, rate=120.0, torque=4.0), metrics(outcome="drop")):
        q = rater.true_quality(m, 0.3)
        values = [rater.feedback(i, m, 0.3)[0].value for i in range(200)]
        assert all(1 <= v <= 10 for v in values)
        assert abs(np.mean(values) - q) < 0.6


def _preference_agreement(q_gap_metrics, n=400, seed=0, **kwargs):
    """Fraction of preferences that name the truly better episode, over n comparisons of two middling episodes."""
    rater = SimulatedRater(seed, p_absolute_mid=0.0, **kwargs)
    (m_a, m_b), speed = q_gap_metrics
    better_first = rater.true_quality(m_a, speed) >= rater.true_quality(m_b, speed)
    agree = 0
    answers = 0
    for i in range(n):
        (record,) = rater.feedback(2 * i + 1, m_a, speed, previous=(2 * i, m_b, speed))
        assert isinstance(record, Preference)
        answers += 1
        agree += (record.better == 2 * i + 1) == better_first
    return agree / answers


def test_preferences_agree_with_the_truth_when_qualities_differ_a_lot():
    pair = (metrics(t=0.75, force=30.0, rate=180.0), metrics(t=1.3, force=50.0, rate=350.0)), 0.5
    rater = SimulatedRater(0)
    gap = rater.true_quality(pair[0][0], 0.5) - rater.true_quality(pair[0][1], 0.5)
    assert gap > 2.0
    assert _preference_agreement(pair) > 0.95


def test_preferences_are_a_coin_flip_when_qualities_are_equal():
    pair = (MIDDLING, dict(MIDDLING)), 0.5
    assert 0.4 < _preference_agreement(pair, n=600) < 0.6


def test_preference_follows_the_probit_model():
    a, b = metrics(t=0.8), metrics(t=0.86)
    rater = SimulatedRater(0)
    gap = rater.true_quality(a, 0.5) - rater.true_quality(b, 0.5)
    expected = 0.5 * (1.0 + math.erf(gap / (math.sqrt(2.0) * rater.sigma_preference) / math.sqrt(2.0)))
    observed = _preference_agreement(((a, b), 0.5), n=2000, seed=4)
    assert abs(observed - expected) < 4.0 * math.sqrt(expected * (1.0 - expected) / 2000)


def test_same_is_answered_for_close_episodes_when_enabled():
    rater = SimulatedRater(1, p_absolute_mid=0.0, same_threshold=0.5)
    answers = [rater.feedback(1, MIDDLING, 0.5, previous=(0, MIDDLING, 0.5))[0] for _ in range(200)]
    assert any(isinstance(a, Same) for a in answers)
    far = [rater.feedback(1, metrics(t=0.7, force=30.0), 0.5, previous=(0, metrics(t=1.4), 0.5))[0]
           for _ in range(200)]
    assert not any(isinstance(a, Same) for a in far)


def test_same_seed_same_feedback_different_seed_different_feedback():
    eps = _population(80, seed=9)

    def run(seed):
        rater = SimulatedRater(seed)
        out, prev = [], None
        for i, (m, s) in enumerate(eps):
            out.extend(rater.feedback(i, m, s, previous=prev))
            prev = (i, m, s)
        return out

    assert run(123) == run(123)
    assert run(123) != run(124)
    assert run(np.random.default_rng(5)) == run(np.random.default_rng(5))


def test_the_exact_rater_rates_every_episode_with_its_rounded_true_quality():
    exact = SimulatedRater.of_kind("exact", 4)
    eps = _population(300, seed=8)
    previous = None
    for i, (m, s) in enumerate(eps):
        (record,) = exact.feedback(i, m, s, previous=previous)
        assert isinstance(record, Rating), record
        assert record.value == int(np.clip(np.rint(true_quality(m, s)), 1, 10))
        previous = (i, m, s)
    noisy = SimulatedRater.of_kind("noisy", 4)
    assert (noisy.sigma_rating, noisy.absolute_low, noisy.absolute_high) == (0.7, 3.0, 8.0)  # the defaults
    with pytest.raises(ValueError, match="'perfect' is not one of noisy, exact, firm"):
        SimulatedRater.of_kind("perfect", 4)


def test_only_the_firm_rater_minds_a_bottle_sliding_through_the_robots_fingers_too_early():
    held, slid = dict(TYPICAL, premature_slip=0.001), dict(TYPICAL, premature_slip=0.07)
    # The paper's person (the default taste) scores the paper's metrics only, with or without the slip.
    assert true_quality(slid, MID_SPEED) == true_quality(held, MID_SPEED) == true_quality(TYPICAL, MID_SPEED)
    # The firm person hardly notices the grip settling, and counts 7 cm through loosened fingers as nearly a drop.
    none = dict(TYPICAL, premature_slip=0.0)
    assert true_quality(held, MID_SPEED, FIRM_TASTE) == pytest.approx(true_quality(none, MID_SPEED, FIRM_TASTE),
                                                                      abs=0.05)
    assert true_quality(slid, MID_SPEED, FIRM_TASTE) < 3.0
    firm = SimulatedRater.of_kind("firm", 4)
    assert firm.taste == FIRM_TASTE and firm.sigma_rating == SimulatedRater.of_kind("noisy", 4).sigma_rating
    assert SimulatedRater.of_kind("firm", 4, taste=RaterTaste()).taste == RaterTaste()
    # A record without the slip (e.g. a log written before it was measured) is refused, naming the metric.
    with pytest.raises(ValueError, match="premature_slip = None"):
        true_quality(TYPICAL, MID_SPEED, FIRM_TASTE)
