"""The grip-release law (chapter 3): the paper's statements about the slope, saturation, Chan's law, the
filter."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from handover_tutorial.sim import grip

W = grip.PAPER_WEIGHT  # the paper's bottle: about 20 N


def first_opening(law, step=0.01):
    """Scan the person's force upwards: the first F_h (N) at which the finger command starts to open."""
    forces = np.arange(0.0, 4.0 * law.weight, step)
    commands = np.array([law.command_from_human_force(f) for f in forces])
    moving = np.flatnonzero(commands < commands[0])
    return math.inf if moving.size == 0 else float(forces[moving[0]])


# --- the paper's statements (Sec. 4.1 and 4.2) --------------------------------------------------------------


def test_slope_zero_keeps_the_minimal_grip_whatever_the_load():
    law = grip.FingerLaw.calibrated(0.0, W)
    commands = [law.command(load) for load in np.linspace(-2 * W, 2 * W, 81)]
    assert np.all(np.array(commands) == law.f_min)
    assert grip.F_OPEN < law.f_min < grip.F_CLOSED  # a grip, neither open nor fully closed
    assert first_opening(law) == math.inf
    assert law.release_threshold == math.inf


def test_initial_slope_does_not_move_the_fingers_until_half_the_weight():
    law = grip.FingerLaw.calibrated(2.5, W)
    assert first_opening(law) == pytest.approx(0.5 * W, abs=0.02)
    assert law.command_from_human_force(0.0) == grip.F_CLOSED
    assert law.command_from_human_force(0.45 * W) == grip.F_CLOSED
    assert law.command_from_human_force(0.55 * W) < grip.F_CLOSED


def test_learned_slope_holds_until_at_least_eight_tenths_of_the_weight():
    law = grip.FingerLaw.calibrated(3.63, W)
    opening = first_opening(law)
    assert opening >= 0.8 * W
    assert opening < grip.release_threshold(5.0, W)  # and opens before the conservative slopes


@pytest.mark.parametrize("slope", [5.0, 6.0, 7.0])
def test_slopes_above_five_hold_until_the_person_supports_more_than_the_weight(slope):
    opening = first_opening(grip.FingerLaw.calibrated(slope, W))
    assert opening >= 1.2 * W - 0.02
    if slope == 5.0:
        assert opening == pytest.approx(1.2 * W, abs=0.02)


@pytest.mark.parametrize("weight", [15.0, 20.0, 30.0])
def test_the_statements_hold_as_fractions_of_any_weight(weight):
    assert grip.release_threshold(2.5, weight) == pytest.approx(0.5 * weight, rel=1e-12)
    assert grip.release_threshold(5.0, weight) == pytest.approx(1.2 * weight, rel=1e-12)
    assert grip.release_threshold(3.63, weight) >= 0.8 * weight


def test_threshold_function_agrees_with_the_scanned_command():
    for slope in (1.0, 2.5, 3.0, 3.63, 4.5, 5.0, 7.0):
        law = grip.FingerLaw.calibrated(slope, W)
        assert first_opening(law) == pytest.approx(law.release_threshold, abs=0.011)


def test_the_threshold_is_where_the_plain_law_leaves_full_closure():
    # The cases of the chapter 3 exercise: the plain law (no pivot) and the calibrated one.
    f_min, pivot = grip.calibrate(20.0)
    for slope, weight, law_f_min, law_pivot in ((2.5, 20.0, 230.0, 0.0), (1.0, 15.0, 50.0, 0.0),
                                                (5.0, 20.0, f_min, pivot), (3.63, 20.0, f_min, pivot)):
        threshold = grip.release_threshold(slope, weight, f_min=law_f_min, pivot_load=law_pivot)
        # The command just before and just after the person carries the threshold force.
        before, after = grip.finger_position(weight - (threshold + np.array([-1e-6, 1e-3])), slope, law_f_min,
                                             pivot_load=law_pivot)
        assert after < grip.F_CLOSED
        if threshold > 0:
            assert before == grip.F_CLOSED


def test_a_larger_slope_holds_longer():
    thresholds = np.array([grip.release_threshold(m, W) for m in np.linspace(0.5, 7.0, 27)])
    assert np.all(np.diff(thresholds) >= 0)
    assert np.all(np.diff(thresholds[thresholds > 0]) > 0)
    # A gentle slope never saturates the fingers: they open from the first newton the person takes.
    law = grip.FingerLaw.calibrated(1.0, W)
    assert law.command_from_human_force(0.0) < grip.F_CLOSED
    assert law.release_threshold == 0.0


def test_every_slope_returns_to_the_minimal_grip_at_the_same_force():
    forces = []
    for slope in (1.0, 2.5, 5.0, 7.0):
        law = grip.FingerLaw.calibrated(slope, W)
        forces.append(law.minimal_grip_force)
        assert law.command_from_human_force(law.minimal_grip_force) == pytest.approx(law.f_min)
        assert law.command_from_human_force(law.minimal_grip_force + 1.0) < law.f_min
    assert np.ptp(forces) == 0


def test_plain_law_cannot_hold_beyond_the_full_weight():
    """The module's argument: without a pivot, no f_min makes m = 5 hold until 1.2 W."""
    for f_min in np.linspace(grip.F_OPEN, grip.F_CLOSED, 52):
        assert grip.release_threshold(5.0, W, f_min=f_min, pivot_load=0.0) <= W


def test_plain_law_cannot_meet_both_precise_statements_with_one_f_min():
    # m = 2.5 opening at 0.5 W fixes f_min; the same f_min then opens m = 3.63 well before 0.8 W.
    f_min = grip.F_CLOSED - 2.5 * 0.5 * W
    assert grip.release_threshold(2.5, W, f_min=f_min, pivot_load=0.0) == pytest.approx(0.5 * W)
    assert grip.release_threshold(3.63, W, f_min=f_min, pivot_load=0.0) < 0.7 * W


@settings(max_examples=60, deadline=None)
@given(slope=st.just(0.0) | st.floats(0.01, 50.0), weight=st.floats(1.0, 72.0))
def test_command_only_opens_as_the_person_takes_more_and_matches_its_threshold(slope, weight):
    law = grip.FingerLaw.calibrated(slope, weight)
    forces = np.linspace(0.0, 6.0 * weight, 601)
    commands = np.array([law.command_from_human_force(f) for f in forces])
    assert np.all(np.diff(commands) <= 1e-9)
    assert commands.min() >= grip.F_OPEN and commands.max() <= grip.F_CLOSED
    threshold = law.release_threshold
    step = forces[1]
    if math.isinf(threshold):
        assert slope == 0 and np.all(commands == law.f_min)
    else:
        # Before the threshold the fingers hold still; one grid step after it they have started to open.
        assert np.all(commands[forces < threshold - 1e-9] == commands[0])
        after = forces[forces > threshold + step]
        if after.size:
            assert law.command_from_human_force(after[0]) < commands[0]


# --- the law itself -----------------------------------------------------------------------------------------


def test_finger_position_is_linear_between_the_saturations():
    loads = np.linspace(-5.0, 5.0, 11)
    np.testing.assert_allclose(grip.finger_position(loads, 3.0, 120.0), 120.0 + 3.0 * loads)
    np.testing.assert_allclose(grip.finger_position(loads, 3.0, 120.0, pivot_load=-2.0), 126.0 + 3.0 * loads)


def test_finger_position_saturates_at_the_robotiq_range():
    assert grip.finger_position(1000.0, 2.5, 185.0) == grip.F_CLOSED
    assert grip.finger_position(-1000.0, 2.5, 185.0) == grip.F_OPEN
    out = grip.finger_position(np.array([[-1e3, 0.0], [1e3, 10.0]]), 2.5, 185.0)
    assert out.shape == (2, 2)
    np.testing.assert_array_equal(out, [[0.0, 185.0], [255.0, 210.0]])
    assert isinstance(grip.finger_position(1.0, 2.5, 185.0), float)


def test_law_opens_fully_for_a_strong_pull_and_never_leaves_the_range():
    law = grip.FingerLaw.calibrated(2.5, W)
    commands = [law.command(load) for load in np.linspace(-20 * W, 20 * W, 401)]
    assert min(commands) == grip.F_OPEN
    assert max(commands) == grip.F_CLOSED


def test_the_episodes_law_is_finger_position_with_its_calibrated_constants():
    # Chapter 3 derives and grades finger_position; every episode runs FingerLaw.command.
    for slope in (0.0, 1.3, 2.5, 6.0):
        law = grip.FingerLaw.calibrated(slope, W)
        loads = np.linspace(-3 * W, 3 * W, 121)
        expected = grip.finger_position(loads, slope, law.f_min, law.f_closed, law.f_open, pivot_load=law.pivot_load)
        assert [law.command(load) for load in loads] == list(expected)
        np.testing.assert_array_equal(law.command(loads), expected)


def test_calibrate_solves_the_stated_conditions():
    f_min, pivot = grip.calibrate(W)
    for slope, fraction in grip.CALIBRATION_STATEMENTS:
        assert W - pivot - (grip.F_CLOSED - f_min) / slope == pytest.approx(fraction * W)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"slope": -1.0}, "slope"),
        ({"slope": math.nan}, "slope"),
        ({"f_min": 300.0}, "f_min"),
        ({"f_closed": -1.0}, "f_open < f_closed"),
    ],
)
def test_bad_law_parameters_raise(kwargs, match):
    args = {"load": 1.0, "slope": 2.5, "f_min": 185.0} | kwargs
    with pytest.raises(ValueError, match=match):
        grip.finger_position(**args)


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: grip.FingerLaw.calibrated(True), "slope = True must be a finite number"),  # not 1 count/N
        (lambda: grip.FingerLaw.calibrated(None), "slope = None must be a finite number"),
        (lambda: grip.FingerLaw.calibrated("abc"), "slope = 'abc' must be a finite number"),
        (lambda: grip.FingerLaw.calibrated(2.5, "15"), "weight = '15' must be a finite number"),
        (lambda: grip.FingerLaw.calibrated(2.5, W).command(math.nan), "load = nan must be a finite number"),
        (lambda: grip.FingerLaw.calibrated(2.5, W).command("3"), "load = '3' must be a finite number"),
        (lambda: grip.FingerLaw.calibrated(2.5, W).command(np.array([1.0, math.inf])), "must be finite numbers"),
        (lambda: grip.grip_force_chan(1.0, "1", 5.0), "k = '1' must be a finite number"),
        (lambda: grip.grip_force_chan(math.nan, 1.0, 5.0), "load = nan must be a finite number"),  # not "released"
    ],
)
def test_texts_switches_and_non_finite_loads_are_refused_by_name(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_bad_weight_or_calibration_raises():
    with pytest.raises(ValueError, match="weight"):
        grip.FingerLaw.calibrated(2.5, 0.0)
    with pytest.raises(ValueError, match="slope"):
        grip.FingerLaw.calibrated(-2.5, W)
    with pytest.raises(ValueError, match="weight = 80 N"):
        grip.FingerLaw.calibrated(2.5, 80.0)  # 3.5 counts/N × 80 N is more than the whole count scale
    with pytest.raises(ValueError, match="two different positive"):
        grip.calibrate(W, statements=((2.5, 0.5), (2.5, 0.8)))
    with pytest.raises(ValueError, match="f_closed"):
        grip.calibrate(W, statements=((1.0, 0.5), (2.0, 30.0)))


# --- Chan et al.'s force law --------------------------------------------------------------------------------


def test_chan_grip_force_is_linear_in_the_load_and_keeps_the_overload_at_zero_load():
    loads = np.array([0.0, 5.0, 20.0])
    np.testing.assert_allclose(grip.grip_force_chan(loads, 0.8, 3.0), [3.0, 7.0, 19.0])
    assert grip.grip_force_chan(0.0, 0.8, 3.0) == 3.0


def test_chan_grip_releases_where_the_force_reaches_zero_and_never_goes_negative():
    k, overload = 0.8, 3.0
    release = grip.chan_release_load(k, overload)
    assert release == pytest.approx(-overload / k)
    assert grip.grip_force_chan(release + 1e-6, k, overload) > 0
    assert grip.grip_force_chan(release, k, overload) == pytest.approx(0.0, abs=1e-12)
    assert np.all(grip.grip_force_chan(np.linspace(-100, release, 50), k, overload) == 0.0)
    assert grip.chan_release_load(0.0, overload) == -math.inf  # k = 0 never lets go
    with pytest.raises(ValueError, match="f_overload"):
        grip.grip_force_chan(1.0, 0.8, -1.0)
    with pytest.raises(ValueError, match="k = "):
        grip.chan_release_load(-0.1, 1.0)


# --- the low-pass filter ------------------------------------------------------------------------------------


@pytest.mark.parametrize("cutoff", [10.0, 20.0])
def test_low_pass_step_response_reaches_63_percent_at_one_time_constant(cutoff):
    tau = 1.0 / (2 * math.pi * cutoff)
    for per_tau in (4, 16, 100):  # the exact discretisation does not depend on the step
        lp = grip.LowPass(cutoff, tau / per_tau)
        outputs = [lp(1.0) for _ in range(3 * per_tau)]
        assert outputs[per_tau - 1] == pytest.approx(1 - math.exp(-1), rel=1e-12)
        assert outputs[3 * per_tau - 1] == pytest.approx(1 - math.exp(-3), rel=1e-12)
        assert np.all(np.diff(outputs) > 0) and max(outputs) < 1.0


def amplitude(lp, freq, dt, periods=40):
    n = int(round(periods / freq / dt))
    t = np.arange(n) * dt
    y = np.array([lp(math.sin(2 * math.pi * freq * ti)) for ti in t])
    tail = y[n // 2 :]
    return 0.5 * (tail.max() - tail.min())


def test_low_pass_frequency_response():
    dt, cutoff = 1e-3, 15.0
    assert amplitude(grip.LowPass(cutoff, dt), cutoff, dt) == pytest.approx(1 / math.sqrt(2), rel=0.03)
    assert amplitude(grip.LowPass(cutoff, dt), cutoff / 10, dt) == pytest.approx(1.0, rel=0.01)
    assert amplitude(grip.LowPass(cutoff, dt), 10 * cutoff, dt) == pytest.approx(0.1, rel=0.1)


def test_low_pass_filters_vectors_and_resets():
    lp = grip.LowPass(10.0, 1e-3, initial=np.zeros(3))
    out = lp(np.array([1.0, -2.0, 0.0]))
    np.testing.assert_allclose(out, lp.alpha * np.array([1.0, -2.0, 0.0]))
    out[0] = 99.0  # the caller's copy, not the filter's state
    np.testing.assert_allclose(lp.value, lp.alpha * np.array([1.0, -2.0, 0.0]))
    lp.reset(np.ones(3))
    np.testing.assert_allclose(lp(np.ones(3)), np.ones(3))
    with pytest.raises(ValueError, match="shape"):
        lp(np.zeros(2))


def test_low_pass_rejects_bad_settings():
    with pytest.raises(ValueError, match="cutoff_hz"):
        grip.LowPass(0.0, 1e-3)
    with pytest.raises(ValueError, match="dt"):
        grip.LowPass(10.0, -1e-3)


def test_a_law_constant_that_is_not_a_number_is_named():
    with pytest.raises(ValueError, match="slope = '2.5', f_min = 200.0.* must be numbers"):
        grip.finger_position(10.0, "2.5", 200.0)
    with pytest.raises(ValueError, match="f_min = None"):
        grip.finger_position(10.0, 2.5, None)
    with pytest.raises(ValueError, match="slope = True.* must be numbers"):  # not read as 1 count/N
        grip.finger_position(10.0, True, 200.0)
    with pytest.raises(ValueError, match="pivot_load = nan N must be finite"):  # it returned NaN counts
        grip.finger_position(10.0, 2.5, 200.0, pivot_load=float("nan"))
    with pytest.raises(ValueError, match="pivot_load = 'x'.* must be numbers"):
        grip.release_threshold(2.5, f_min=200.0, pivot_load="x")
