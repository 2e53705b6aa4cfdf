"""The checks of chapter 4's exercises pass right answers and name the mistake in wrong ones."""

from __future__ import annotations

import math

import numpy as np
import pytest

from handover_tutorial.exercises import ch04


def sensor_readings(time, values, sample_rate=50.0):
    # Chapter 4's solution.
    time = np.asarray(time, dtype=float)
    values = np.asarray(values, dtype=float)
    index = np.floor((time - time[0]) * sample_rate).astype(int)
    _, inverse, counts = np.unique(index, return_inverse=True, return_counts=True)
    bin_times = np.bincount(inverse, weights=time) / counts
    columns = values.reshape(len(time), -1)
    bin_values = np.column_stack([np.bincount(inverse, weights=column) / counts for column in columns.T])
    return bin_times, bin_values.reshape((len(counts),) + values.shape[1:])


def with_a_loop(time, values, sample_rate=50.0):
    # Right too: a plain loop over the bins.
    index = np.floor((np.asarray(time) - time[0]) * sample_rate)
    bins = [index == k for k in np.unique(index)]
    return (np.array([np.mean(time[b]) for b in bins]),
            np.array([np.mean(np.asarray(values)[b], axis=0) for b in bins]))


def peak_force_rate(bin_times, bin_forces):
    if len(bin_times) < 2:
        return math.nan
    rates = np.diff(np.linalg.norm(bin_forces, axis=1)) / np.diff(bin_times)
    return max(0.0, float(rates.max()))


def test_right_answers_pass():
    for seed in (None, 4, 11):
        ch04.check_sensor_readings(sensor_readings, seed=seed)
        ch04.check_sensor_readings(with_a_loop, seed=seed)
        ch04.check_peak_force_rate(peak_force_rate, seed=seed)


@pytest.mark.parametrize("stamp", ["start", "middle"])
def test_readings_stamped_at_their_bins_start_or_middle_are_named(stamp):
    def stamped(time, values, sample_rate=50.0):
        bin_times, bin_values = sensor_readings(time, values, sample_rate)
        start = time[0] + np.floor((bin_times - time[0]) * sample_rate) / sample_rate
        return start + (0.5 / sample_rate if stamp == "middle" else 0.0), bin_values
    with pytest.raises(AssertionError, match="stamped at the bins' starts or middles.*mean time"):
        ch04.check_sensor_readings(stamped)


def test_bins_counted_from_time_zero_instead_of_the_record_s_start_are_caught():
    def from_zero(time, values, sample_rate=50.0):
        index = np.floor(np.asarray(time) * sample_rate)  # the record starts at 0.123 s, inside a bin
        bins = [index == k for k in np.unique(index)]
        return (np.array([np.mean(time[b]) for b in bins]),
                np.array([np.mean(np.asarray(values)[b], axis=0) for b in bins]))
    with pytest.raises(AssertionError, match="case 1"):
        ch04.check_sensor_readings(from_zero)


def test_a_rate_of_none_is_named_as_a_missing_return():
    def forgets(bin_times, bin_forces):
        if len(bin_times) >= 2:
            return peak_force_rate(bin_times, bin_forces)
    with pytest.raises(AssertionError, match="returned None .*forget `return`"):
        ch04.check_peak_force_rate(forgets)


def test_a_reading_of_every_bin_with_or_without_samples_is_caught():
    def every_bin(time, values, sample_rate=50.0):
        bin_times, bin_values = sensor_readings(time, values, sample_rate)
        index = np.floor((bin_times - time[0]) * sample_rate).astype(int)
        full = np.arange(index[-1] + 1)
        return (np.interp(full, index, bin_times),
                np.array([np.interp(full, index, column) for column in np.asarray(bin_values).reshape(
                    len(index), -1).T]).T.reshape((len(full),) + np.shape(bin_values)[1:]))
    with pytest.raises(AssertionError, match="case 4 .*with a gap.*expected shape"):
        ch04.check_sensor_readings(every_bin)


@pytest.mark.parametrize(("mistake", "fragment"), [
    ("component", "the largest rise of one force component"),
    ("per_reading", "per reading, in N"),
    ("signed", "when |F| only falls, it is 0"),
    ("zero", "return NaN"),
    ("vector_change", "the largest |ΔF| / Δt"),
])
def test_the_usual_mistakes_of_the_peak_force_rate_are_named(mistake, fragment):
    def wrong(bin_times, bin_forces):
        if len(bin_times) < 2:
            return 0.0 if mistake == "zero" else math.nan
        if mistake == "component":
            return float(np.max(np.diff(bin_forces, axis=0) / np.diff(bin_times)[:, None]))
        if mistake == "vector_change":
            return float(np.max(np.linalg.norm(np.diff(bin_forces, axis=0), axis=1) / np.diff(bin_times)))
        rises = np.diff(np.linalg.norm(bin_forces, axis=1))
        if mistake == "per_reading":
            return max(0.0, float(rises.max()))
        if mistake == "signed":
            return float(np.max(rises / np.diff(bin_times)))
        return peak_force_rate(bin_times, bin_forces)
    with pytest.raises(AssertionError) as caught:
        ch04.check_peak_force_rate(wrong)
    assert fragment in str(caught.value)


def test_a_rate_that_is_not_one_number_is_named():
    with pytest.raises(AssertionError, match="should return one number"):
        ch04.check_peak_force_rate(lambda bin_times, bin_forces: [1.0, 2.0])


def test_a_complex_rate_is_refused_unless_its_imaginary_part_is_rounding(capsys):
    def complex_rate(bin_times, bin_forces, imaginary):
        rate = peak_force_rate(bin_times, bin_forces)
        return np.complex128(rate + 1j * imaginary * rate)

    with pytest.raises(AssertionError, match="the peak force rate: is complex"):
        ch04.check_peak_force_rate(lambda t, f: complex_rate(t, f, 1.0))
    ch04.check_peak_force_rate(lambda t, f: complex_rate(t, f, 1e-12))
    out, err = capsys.readouterr()
    assert "is complex, with imaginary parts of at most" in out and err == ""
