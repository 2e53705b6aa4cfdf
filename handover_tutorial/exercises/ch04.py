"""Checks for the exercises of chapter 4 (one handover): the sensor's 50 Hz readings, and the peak force rate.

The student's functions are compared with :func:`handover_tutorial.sim.metrics.resample` and with the peak force
rate of :func:`handover_tutorial.sim.metrics.compute_metrics` (:func:`~handover_tutorial.sim.metrics.peak_rate`)
on records drawn here, not on the notebook's. The records'
sample times are jittered, so that no sample falls exactly on a bin edge, where rounding would decide the bin.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from handover_tutorial.exercises.common import (
    as_floats,
    assert_close,
    assert_shape,
    call_student,
    check,
    check_rng,
    lookup,
    passed,
    unpack,
)
from handover_tutorial.sim import metrics


def _record(rng: np.random.Generator, columns: int | None, rate: float = 200.0, seconds: float = 0.37):
    """A jittered record at about ``rate`` Hz: (time (T,), values (T,) or (T, columns)), a smooth force-like
    signal with noise, starting at a time that is not 0."""
    n = int(seconds * rate)
    time = 0.123 + (np.arange(n) + rng.uniform(-0.3, 0.3, size=n)) / rate
    shape = (n,) if columns is None else (n, columns)
    base = 20.0 * np.sin(2.0 * np.pi * 1.3 * time)
    values = (base if columns is None else base[:, None] * rng.uniform(0.5, 1.5, size=columns)) \
        + rng.normal(scale=2.0, size=shape)
    return time, values


@check
def check_sensor_readings(student: Callable | None = None, seed: int | None = None) -> None:
    """Check ``sensor_readings(time, values, sample_rate) -> (bin_times, bin_values)``.

    time: (T,) increasing, s; values: (T,) or (T, k); sample_rate: Hz. The bins are 1/sample_rate s wide from
    time[0]; each non-empty bin gives the mean of its samples, stamped with the mean time of its samples.
    """
    student = lookup(student, "sensor_readings",
                     (metrics.resample, metrics.complete_bins, metrics._bins, metrics.compute_metrics))
    cases = [(None, 50.0, 200.0), (3, 50.0, 200.0), (6, 50.0, 600.0), (3, 25.0, 200.0)]
    for case, (columns, sample_rate, rate) in enumerate(cases):
        rng = check_rng(seed, 400 + case)
        time, values = _record(rng, columns, rate)
        if case == 3:  # a gap in the record: a bin without samples gives no reading
            keep = (time < 0.2) | (time > 0.31)
            time, values = time[keep], values[keep]
        label = f"case {case + 1} ({len(time)} samples at about {rate:g} Hz, read at {sample_rate:g} Hz" + (
            ", with a gap" if case == 3 else "") + ")"
        expected_times, expected_values = metrics.resample(time, values, sample_rate)
        result = call_student(student, time, values, sample_rate, what="sensor_readings")
        bin_times, bin_values = unpack(result, 2, "sensor_readings (bin_times, bin_values)")
        bin_times = assert_shape(bin_times, expected_times.shape, f"{label}: the bin times")
        bin_values = assert_shape(bin_values, expected_values.shape, f"{label}: the readings")
        # Each reading's mean time lies well inside its bin, so its bin's start is read off safely.
        starts = time[0] + np.floor((expected_times - time[0]) * sample_rate) / sample_rate
        if any(np.allclose(bin_times, starts + shift / sample_rate, rtol=0, atol=1e-9) for shift in (0.0, 0.5)):
            raise AssertionError(
                f"{label}: the readings are stamped at the bins' starts or middles. Stamp each with the mean time "
                "of its own samples: for a signal that is linear within a bin, the mean is its value at exactly "
                "that time, so the stamp is neither early nor late"
            )
        assert_close(bin_times, expected_times, rtol=0, atol=1e-9, what=f"{label}: the bin times (s)")
        assert_close(bin_values, expected_values, rtol=1e-9, atol=1e-9, what=f"{label}: the readings")
    passed(f"sensor_readings matches the package on {len(cases)} records")


@check
def check_peak_force_rate(student: Callable | None = None, seed: int | None = None) -> None:
    """Check ``peak_force_rate(bin_times, bin_forces) -> float``.

    bin_times: (B,) s; bin_forces: (B, 3) N, the 50 Hz readings. Returns the largest rise of |F| per second
    between consecutive readings, in N/s: 0 when |F| never rises (the fall at the release does not count), NaN
    with fewer than two readings.
    """
    student = lookup(student, "peak_force_rate", (metrics.rise_rates, metrics.peak_rate, metrics.compute_metrics))
    rng = check_rng(seed, 410)
    bin_times = np.sort(rng.uniform(0.0, 1.0, size=25)) + 0.02 * np.arange(25)  # uneven spacing
    rising = np.column_stack([np.linspace(0, 30, 25), rng.normal(0, 3, 25), np.linspace(5, -8, 25)])
    falling = np.column_stack([np.linspace(40, 0, 25), np.zeros(25), np.zeros(25)])
    cases = {
        "a handover's readings": (bin_times, rising + rng.normal(0, 2.0, size=(25, 3))),
        "a force that only falls (the release)": (bin_times, falling),
        "two readings": (bin_times[:2], rising[:2]),
        "one reading": (bin_times[:1], rising[:1]),
    }
    for label, (times, forces) in cases.items():
        expected = metrics.peak_rate(times, np.linalg.norm(forces, axis=1))
        value = call_student(student, times, forces, what="peak_force_rate")
        if value is None:
            raise AssertionError(f"{label}: peak_force_rate returned None (did you forget `return`? With fewer than "
                                 "two readings, return math.nan)")
        try:
            value = float(as_floats(value, f"{label}: the peak force rate").reshape(()))
        except (TypeError, ValueError) as error:
            raise AssertionError(f"{label}: peak_force_rate should return one number, got {value!r:.80}") from error
        if math.isnan(expected):
            if not math.isnan(value):
                raise AssertionError(f"{label}: with one reading there is no rate; return NaN (math.nan), not "
                                     f"{value:g}")
            continue
        if label.startswith("a force that only falls") and value < 0:
            raise AssertionError(f"{label}: got {value:.6g} N/s. The peak force rate is the largest *rise*: when "
                                 "|F| only falls, it is 0")
        if label == "a handover's readings":
            components = float(np.max(np.diff(forces, axis=0) / np.diff(times)[:, None]))
            if abs(value - components) < 1e-6 * abs(components):
                raise AssertionError(f"{label}: got {value:.6g} N/s, the largest rise of one force component. The "
                                     "rate is that of the magnitude |F| = ‖(Fx, Fy, Fz)‖ between readings")
            change = float(np.max(np.linalg.norm(np.diff(forces, axis=0), axis=1) / np.diff(times)))
            if abs(value - change) < 1e-6 * abs(change):
                raise AssertionError(f"{label}: got {value:.6g} N/s, the largest |ΔF| / Δt: how fast the force vector "
                                     "changes, turning included. The rate is that of the magnitude, Δ|F| / Δt: take "
                                     "|F| = ‖(Fx, Fy, Fz)‖ of each reading first, then its differences")
            per_bin = float(np.max(np.diff(np.linalg.norm(forces, axis=1))))
            if abs(value - per_bin) < 1e-6 * abs(per_bin):
                raise AssertionError(f"{label}: got {value:.6g}, the largest rise of |F| per reading, in N. Divide "
                                     "by the time between the readings (they are not evenly spaced here)")
        assert_close(value, expected, rtol=1e-9, atol=1e-9, what=f"{label}: the peak force rate (N/s)")
    passed("peak_force_rate matches the package on 4 records")
