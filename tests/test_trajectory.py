"""The hand tracker and the trajectory generator (chapter 4): modes, extrapolation, limits, determinism."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from handover_tutorial.sim.trajectory import MODES, HandTracker, TrajectoryGenerator

HOME = np.array([0.6, 0.0, 1.0])
APPROACH = np.array([-1.0, 0.0, 0.0])  # the person comes along −x towards the robot hand


def run(
    speed=0.3,
    noise=0.0,
    seed=0,
    dt=1e-3,
    duration=6.0,
    start=1.0,
    d_min=0.2,
    d_max=0.6,
    robot_follows=False,
    hand=None,
    frames=None,
    **kwargs,
):
    """Drive a generator with a hand walking in at `speed` (m/s) from `start` m away; return the time series.

    hand(t) may replace the straight walk; frames(t, observation, mode) may replace what the generator sees.
    The robot hand is either held at home or follows the reference exactly (robot_follows).
    """
    tracker = HandTracker(noise_std=noise, rng=seed)
    generator = TrajectoryGenerator(HOME, d_min, d_max, **kwargs)
    hand = hand or (lambda t: HOME - APPROACH * (start - speed * t))
    n = int(round(duration / dt))
    out = {key: [] for key in ("t", "hand", "ref_pos", "ref_vel", "mode", "estimate")}
    robot = HOME.copy()
    for k in range(n):
        t = k * dt
        true = hand(t)
        obs = tracker.observe(t, true)
        if frames is not None:
            obs = frames(t, obs, generator.mode)
        ref_pos, ref_vel = generator.update(t, obs, robot)
        if robot_follows:
            robot = ref_pos
        estimate = generator.hand_estimate(t)
        out["t"].append(t)
        out["hand"].append(true)
        out["ref_pos"].append(ref_pos)
        out["ref_vel"].append(ref_vel)
        out["mode"].append(generator.mode)
        out["estimate"].append(np.full(3, np.nan) if estimate is None else estimate[0])
    result = {key: np.array(value) for key, value in out.items()}
    result["generator"] = generator
    return result


def distance_to_home(result):
    return np.linalg.norm(result["hand"] - HOME, axis=1)


# --- the tracker --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("step_rate", [240.0, 500.0, 1000.0])
def test_tracker_delivers_thirty_frames_a_second_at_any_step_rate(step_rate):
    tracker = HandTracker(rng=0)
    frames = [tracker.observe(k / step_rate, np.zeros(3)) for k in range(int(2 * step_rate))]
    delivered = [f for f in frames if f is not None]
    assert len(delivered) == 60
    assert frames[1] is None  # nothing between two frames


def test_tracker_noise_has_the_stated_spread():
    tracker = HandTracker(rate_hz=30.0, noise_std=0.005, rng=1)
    frames = np.array([tracker.observe(k / 30.0, np.ones(3)) for k in range(3000)])
    np.testing.assert_allclose(frames.mean(axis=0), 1.0, atol=3e-4)
    np.testing.assert_allclose(frames.std(axis=0), 0.005, rtol=0.05)


def test_tracker_is_deterministic_for_a_seed():
    def frames(seed):
        tracker = HandTracker(rng=np.random.default_rng(seed))
        return np.array([tracker.observe(k / 30.0, np.zeros(3)) for k in range(20)])

    np.testing.assert_array_equal(frames(5), frames(5))
    assert not np.array_equal(frames(5), frames(6))


def test_tracker_rejects_bad_settings():
    with pytest.raises(ValueError, match="rate_hz"):
        HandTracker(rate_hz=0.0)
    with pytest.raises(ValueError, match="noise_std"):
        HandTracker(noise_std=-0.001)
    for bad in (None, -1, 1.5, True):  # None would be the operating system's entropy: a tracker takes a seed
        with pytest.raises(ValueError, match=r"rng = .* must be an integer >= 0"):
            HandTracker(rng=bad)


def test_tracker_without_a_seed_is_seed_zero():
    np.testing.assert_array_equal(HandTracker().observe(0.0, np.zeros(3)), HandTracker(rng=0).observe(0.0, np.zeros(3)))


# --- modes --------------------------------------------------------------------------------------------------


def test_modes_switch_at_d_max_and_at_d_min():
    speed, dt = 0.3, 1e-3
    result = run(speed=speed, dt=dt, duration=5.0)
    modes, dist = result["mode"], distance_to_home(result)
    assert set(modes) <= set(MODES)
    first_track = np.flatnonzero(modes == "track")[0]
    first_extrapolate = np.flatnonzero(modes == "extrapolate")[0]
    assert np.all(modes[:first_track] == "hold")
    assert np.all(modes[first_track:first_extrapolate] == "track")
    # The robot hand stays at home here, so the distance is the hand's distance from home.
    assert dist[first_track] <= 0.6 < dist[first_track - 1] + 1e-12
    assert dist[first_extrapolate] < 0.2 <= dist[first_extrapolate - 1] + speed * dt
    np.testing.assert_array_equal(result["ref_pos"][:first_track], np.tile(HOME, (first_track, 1)))


def test_tracking_moves_the_reference_towards_the_hand():
    result = run(speed=0.3, duration=4.0)
    track = np.flatnonzero(result["mode"] == "track")
    gap = np.linalg.norm(result["hand"][track] - result["ref_pos"][track], axis=1)
    moved = np.linalg.norm(result["ref_pos"][track] - HOME, axis=1)
    assert moved[-1] > 0.1  # it goes to meet the hand
    assert gap[-1] < gap[0]


def test_reference_returns_home_when_the_hand_leaves_beyond_d_max():
    def hand(t):  # in to 0.45 m, then back out to 1.5 m
        d = 1.5 - 0.5 * t if t < 2.1 else min(1.5, 0.45 + 0.5 * (t - 2.1))
        return HOME - APPROACH * d

    result = run(hand=hand, duration=7.0)
    modes = result["mode"]
    assert "track" in modes and "extrapolate" not in modes
    assert modes[-1] == "hold"
    np.testing.assert_allclose(result["ref_pos"][-1], HOME, atol=1e-3)
    np.testing.assert_allclose(result["ref_vel"][-1], 0.0, atol=1e-2)


def test_far_away_hand_keeps_the_reference_at_home():
    result = run(hand=lambda t: HOME + np.array([3.0, 0.5, 0.0]), duration=1.0, noise=0.005)
    assert set(result["mode"]) == {"hold"}
    np.testing.assert_array_equal(result["ref_pos"], np.tile(HOME, (len(result["t"]), 1)))


# --- extrapolation below d_min -----------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4])
def test_extrapolation_follows_a_constant_velocity_hand_despite_noise(seed):
    speed = 0.3
    result = run(speed=speed, noise=0.005, seed=seed, duration=5.0)
    inside = result["mode"] == "extrapolate"
    assert 0.95 < inside.sum() * 1e-3 <= 1.0 + 2e-3  # for the horizon of one second
    error = np.linalg.norm(result["estimate"][inside] - result["hand"][inside], axis=1)
    # 10 frames of 5 mm noise give about 1.7 cm/s of velocity error per axis: a few cm after a second.
    assert error.max() < 0.08
    # Holding the last seen position instead would be off by speed × time.
    stale = np.linalg.norm(result["hand"][inside][-1] - result["hand"][inside][0])
    assert stale > 0.28 and error[-1] < stale / 4


def test_observations_below_d_min_are_ignored():
    def teleport(t, obs, mode):  # what vision reports once the hands are close: occlusion garbage
        return obs if obs is None or mode != "extrapolate" else obs + np.array([0.0, 0.5, -0.3])

    clean = run(speed=0.3, noise=0.005, seed=3, duration=4.0)
    spoiled = run(speed=0.3, noise=0.005, seed=3, duration=4.0, frames=teleport)
    np.testing.assert_array_equal(clean["ref_pos"], spoiled["ref_pos"])
    np.testing.assert_array_equal(clean["mode"], spoiled["mode"])


def test_frames_matter_while_tracking():
    def teleport(t, obs, mode):
        return obs if obs is None or mode != "track" else obs + np.array([0.0, 0.05, 0.0])

    clean = run(speed=0.3, duration=3.0)
    shifted = run(speed=0.3, duration=3.0, frames=teleport)
    assert np.abs(clean["ref_pos"] - shifted["ref_pos"]).max() > 0.01


def test_after_the_horizon_the_reference_stops_and_stays():
    result = run(speed=0.3, noise=0.005, duration=6.0, robot_follows=True)
    generator = result["generator"]
    assert generator.finished and result["mode"][-1] == "hold"
    last = result["ref_pos"][-500:]
    np.testing.assert_array_equal(last, np.tile(last[-1], (500, 1)))
    np.testing.assert_array_equal(result["ref_vel"][-1], np.zeros(3))
    generator.reset()
    assert generator.mode == "hold" and not generator.finished
    np.testing.assert_array_equal(generator.ref_pos, HOME)


def test_finish_brakes_the_reference_within_the_acceleration_limit_and_holds_it():
    dt, max_accel = 0.005, 1.0
    generator = TrajectoryGenerator(HOME, 0.2, 0.6, max_speed=0.5, max_accel=max_accel)
    # Track a hand standing 0.4 m away until the reference moves at full speed, then finish.
    hand = HOME - APPROACH * 0.4
    t = 0.0
    while np.linalg.norm(generator.ref_vel) < 0.3:
        generator.update(t, hand, generator.ref_pos)
        t += dt
    speed_before = float(np.linalg.norm(generator.ref_vel))
    generator.finish()
    assert generator.finished and generator.mode == "hold"
    speeds = []
    for _ in range(400):
        _, vel = generator.update(t, hand, generator.ref_pos)
        speeds.append(float(np.linalg.norm(vel)))
        t += dt
    speeds = np.array(speeds)
    # It brakes (no jump to rest) at most max_accel, is at rest after speed/max_accel, and stays put.
    assert np.all(np.diff(np.r_[speed_before, speeds]) >= -max_accel * dt - 1e-12)
    assert speeds[0] > 0.0
    rest = int(np.ceil(speed_before / (max_accel * dt))) + 1
    np.testing.assert_array_equal(speeds[rest:], 0.0)
    assert generator.mode == "hold"


# --- limits and determinism ---------------------------------------------------------------------------------


@pytest.mark.parametrize("speed", [0.3, 1.0])
def test_reference_never_exceeds_its_speed_and_acceleration_limits(speed):
    dt = 1e-3
    result = run(
        speed=speed,
        noise=0.005,
        seed=2,
        dt=dt,
        duration=4.0,
        robot_follows=True,
        max_speed=0.5,
        max_accel=2.0,
    )
    ref_speed = np.linalg.norm(result["ref_vel"], axis=1)
    assert ref_speed.max() <= 0.5 + 1e-12
    accel = np.linalg.norm(np.diff(result["ref_vel"], axis=0), axis=1) / dt
    assert accel.max() <= 2.0 + 1e-9
    assert ref_speed.max() > 0.3  # the limits were actually reached for, not trivially met
    steps = np.diff(result["ref_pos"], axis=0)
    np.testing.assert_allclose(steps, result["ref_vel"][1:] * dt, atol=1e-15)  # the velocity is consistent


@settings(max_examples=15, deadline=None)
@given(
    hand_speed=st.floats(0.1, 1.0),
    max_speed=st.floats(0.05, 1.5),
    max_accel=st.floats(0.2, 10.0),
    seed=st.integers(0, 2**31),
)
def test_limits_hold_for_any_settings(hand_speed, max_speed, max_accel, seed):
    dt = 2e-3
    result = run(
        speed=hand_speed,
        noise=0.005,
        seed=seed,
        dt=dt,
        duration=3.0,
        robot_follows=True,
        max_speed=max_speed,
        max_accel=max_accel,
    )
    assert np.linalg.norm(result["ref_vel"], axis=1).max() <= max_speed * (1 + 1e-12)
    accel = np.linalg.norm(np.diff(result["ref_vel"], axis=0), axis=1) / dt
    assert accel.max() <= max_accel * (1 + 1e-9)


def test_max_reach_bounds_the_workspace():
    result = run(speed=0.5, duration=5.0, robot_follows=True, max_reach=0.15)
    assert np.linalg.norm(result["ref_pos"] - HOME, axis=1).max() <= 0.15 + 1e-3


def test_generator_is_deterministic_for_a_seed():
    a = run(speed=0.5, noise=0.005, seed=11, duration=3.0, robot_follows=True)
    b = run(speed=0.5, noise=0.005, seed=11, duration=3.0, robot_follows=True)
    c = run(speed=0.5, noise=0.005, seed=12, duration=3.0, robot_follows=True)
    np.testing.assert_array_equal(a["ref_pos"], b["ref_pos"])
    np.testing.assert_array_equal(a["mode"], b["mode"])
    assert not np.array_equal(a["ref_pos"], c["ref_pos"])


@pytest.mark.parametrize(
    ("args", "match"),
    [
        ((0.6, 0.2), "d_max"),
        ((0.3, 0.3), "d_max"),
        ((0.0, 0.6), "d_min"),
        ((-0.1, 0.6), "d_min"),
        ((np.nan, 0.6), "d_min"),
    ],
)
def test_bad_distances_raise(args, match):
    with pytest.raises(ValueError, match=match):
        TrajectoryGenerator(HOME, *args)


def test_other_bad_input_raises():
    with pytest.raises(ValueError, match="max_speed"):
        TrajectoryGenerator(HOME, 0.2, 0.6, max_speed=0.0)
    with pytest.raises(ValueError, match="history"):
        TrajectoryGenerator(HOME, 0.2, 0.6, history=1)
    with pytest.raises(ValueError, match="home_pos"):
        TrajectoryGenerator([0.0, 1.0], 0.2, 0.6)
    generator = TrajectoryGenerator(HOME, 0.2, 0.6)
    generator.update(1.0, None, HOME)
    with pytest.raises(ValueError, match="backwards"):
        generator.update(0.5, None, HOME)
