"""Checks for the exercises of chapter 3 (the grip-release law): the finger law, its release point, its constants.

The student's ``finger_position(load, slope, f_min)``, ``release_threshold(slope, weight, f_min, pivot_load)``
and ``calibrate(weight, statements)`` are compared with :func:`handover_tutorial.sim.grip.finger_position`,
:func:`handover_tutorial.sim.grip.release_threshold` and :func:`handover_tutorial.sim.grip.calibrate` on loads,
slopes and weights drawn here (slopes within the skill's safe bounds), not on the notebook's numbers.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from handover_tutorial.exercises.common import assert_close, call_student, check, check_rng, lookup, passed, unpack
from handover_tutorial.params import parameter
from handover_tutorial.sim import grip

_SLOPE = parameter("finger_slope")


@check
def check_finger_position(student: Callable | None = None, seed: int | None = None, n_cases: int = 5) -> None:
    """Check ``finger_position(load, slope, f_min) -> counts``: f_min + m F_l saturated to [0, 255].

    load: F_l in N, a float or an array (the answer has the load's shape); slope: m in counts/N; f_min: counts.
    Compared with the package's plain law (no pivot) on saturated and unsaturated loads, scalars and arrays.
    """
    if not isinstance(n_cases, int) or n_cases < 1:
        raise ValueError(f"n_cases must be an integer >= 1, got {n_cases!r}")
    student = lookup(student, "finger_position", (grip.finger_position, grip.FingerLaw))

    # On the linear part: 150 counts plus 2 counts/N times 20 N.
    value = call_student(student, 20.0, 2.0, 150.0, what="finger_position")
    assert_close(value, 190.0, rtol=0, atol=1e-9, what="finger_position(20 N, 2 counts/N, 150 counts)")
    # Saturation at both ends of the Robotiq range.
    value = call_student(student, 60.0, 3.0, 150.0, what="finger_position")
    number = _number(value)
    if number is not None and number > grip.F_CLOSED + 1e-9:
        raise AssertionError(
            f"finger_position(60 N, 3 counts/N, 150 counts) = {number:g}: the Robotiq "
            f"command cannot exceed full closure, {grip.F_CLOSED:g} counts. Saturate the result."
        )
    assert_close(value, grip.F_CLOSED, rtol=0, atol=1e-9, what="a command beyond full closure")
    value = call_student(student, -80.0, 5.0, 150.0, what="finger_position")
    assert_close(value, grip.F_OPEN, rtol=0, atol=1e-9,
                 what="a command below fully open (the person pulls far harder than the weight)")
    # m = 0: the minimal grip whatever the load.
    loads = np.linspace(-30.0, 40.0, 8)
    value = call_student(student, loads, 0.0, 190.0, what="finger_position")
    assert_close(value, np.full(loads.shape, 190.0), rtol=0, atol=1e-9, what="m = 0 on an array of loads")

    for case in range(n_cases):
        rng = check_rng(seed, 300 + case)
        slope = float(rng.uniform(_SLOPE.low, _SLOPE.high))
        f_min = float(rng.uniform(120.0, 240.0))
        loads = rng.uniform(-40.0, 40.0, size=int(rng.integers(5, 40)))
        value = call_student(student, loads, slope, f_min, what="finger_position")
        expected = grip.finger_position(loads, slope, f_min)
        what = f"case {case + 1} (m = {slope:.3f} counts/N, f_min = {f_min:.1f} counts, array of loads)"
        try:
            assert_close(value, expected, rtol=1e-6, atol=1e-9, what=what)
        except AssertionError as error:
            rounded = value is not None and np.shape(value) == expected.shape and np.allclose(
                np.real(np.asarray(value)), np.rint(expected), rtol=0, atol=1e-9)
            if rounded:
                raise AssertionError(f"{error}. Your commands are the right ones rounded to whole counts: return "
                                     "them unrounded (the law's command is a real number)") from None
            raise
        scalar = float(loads[0])
        assert_close(call_student(student, scalar, slope, f_min, what="finger_position"),
                     grip.finger_position(scalar, slope, f_min), rtol=1e-6, atol=1e-9,
                     what=f"case {case + 1}: a scalar load of {scalar:.2f} N")
    passed(f"finger_position matches the package on {n_cases + 4} cases")


def _number(value) -> float | None:
    """The one number an answer holds (a Python or numpy scalar, or a 0-d or 1-element array; its real part),
    or None for anything else, text included."""
    if isinstance(value, str | bytes) or value is None:
        return None
    try:
        array = np.real(np.asarray(value)).astype(float)
    except (TypeError, ValueError):
        return None
    return float(array.reshape(())) if array.size == 1 else None


@check
def check_release_threshold(student: Callable | None = None, seed: int | None = None, n_cases: int = 6) -> None:
    """Check ``release_threshold(slope, weight, f_min, pivot_load) -> F_h`` in N.

    The person's force at which the command f_min + m (F_l − F_pivot), F_l = W − F_h, first drops below full
    closure (255 counts): W − F_pivot − (255 − f_min)/m, never below 0 (the fingers are not saturated even when
    the person carries nothing), and ``math.inf`` for m = 0 (the command never changes).
    """
    if not isinstance(n_cases, int) or n_cases < 1:
        raise ValueError(f"n_cases must be an integer >= 1, got {n_cases!r}")
    student = lookup(student, "release_threshold", (grip.release_threshold, grip.FingerLaw))

    def compare(slope, weight, f_min, pivot, label):
        value = call_student(student, slope, weight, f_min, pivot, what=f"release_threshold ({label})")
        expected = grip.release_threshold(slope, weight, f_min=f_min, pivot_load=pivot)
        if math.isinf(expected):
            if _number(value) != math.inf:
                raise AssertionError(f"{label}: with m = 0 the fingers never move, whatever the person carries; "
                                     f"return math.inf, got {value!r}")
            return
        try:
            assert_close(value, expected, rtol=1e-6, atol=1e-9, what=f"{label}: the person's force F_h in N")
        except AssertionError as error:
            plain_unsaturated = f_min + slope * weight < grip.F_CLOSED <= f_min + slope * (weight - pivot)
            if plain_unsaturated and _number(value) == 0:
                raise AssertionError(
                    f"{error}. With the pivot the command at F_h = 0 is f_min + m (W − F_pivot) = "
                    f"{f_min + slope * (weight - pivot):.1f} counts, saturated: the fingers wait until the person's "
                    "force brings it below 255. (f_min + m W, without F_pivot, is the plain law's command.)"
                ) from None
            raise

    compare(2.5, 20.0, 230.0, 0.0, "the plain law, m = 2.5 counts/N, f_min = 230, W = 20 N (half the weight)")
    compare(0.0, 20.0, 200.0, 0.0, "m = 0")
    compare(1.0, 15.0, 50.0, 0.0, "unsaturated from the start (f_min + m W below 255)")
    f_min, pivot = grip.calibrate(20.0)
    compare(5.0, 20.0, f_min, pivot, "the calibrated law, m = 5 counts/N, W = 20 N (1.2 times the weight)")
    compare(2.5, 20.0, f_min, pivot, "the calibrated law, m = 2.5 counts/N, W = 20 N (half the weight)")
    for case in range(n_cases):
        rng = check_rng(seed, 310 + case)
        weight = float(rng.uniform(5.0, 40.0))
        slope = float(rng.uniform(0.2, _SLOPE.high))
        f_min = float(rng.uniform(150.0, 250.0))
        pivot = float(rng.uniform(-1.2, 0.2) * weight)
        compare(slope, weight, f_min, pivot, f"case {case + 1} (m = {slope:.3f}, W = {weight:.2f} N, "
                f"f_min = {f_min:.1f}, F_pivot = {pivot:.2f} N)")
    passed(f"release_threshold matches the package on {n_cases + 5} cases")


@check
def check_calibrate(student: Callable | None = None, seed: int | None = None, n_cases: int = 4) -> None:
    """Check ``calibrate(weight, statements) -> (f_min, pivot_load)``.

    weight: W in N; statements: two pairs (m_i in counts/N, r_i): the slope m_i must start to open the fingers
    when the person carries r_i W. Returns f_min in counts and F_pivot in N (full closure is 255 counts).
    """
    if not isinstance(n_cases, int) or n_cases < 1:
        raise ValueError(f"n_cases must be an integer >= 1, got {n_cases!r}")
    student = lookup(student, "calibrate", (grip.calibrate, grip.FingerLaw))
    cases = [(grip.PAPER_WEIGHT, grip.CALIBRATION_STATEMENTS)]
    for case in range(n_cases):
        rng = check_rng(seed, 320 + case)
        m1 = float(rng.uniform(1.0, 3.0))
        m2 = float(m1 + rng.uniform(1.0, 3.0))
        r1 = float(rng.uniform(0.2, 0.6))
        r2 = float(r1 + rng.uniform(0.2, 0.8))
        cases.append((float(rng.uniform(8.0, 30.0)), ((m1, r1), (m2, r2))))
    for index, (weight, statements) in enumerate(cases):
        label = "the paper's statements" if index == 0 else f"case {index}"
        result = call_student(student, weight, statements, what="calibrate")
        f_min, pivot = unpack(result, 2, "calibrate (f_min, pivot_load)")
        f_min_ref, pivot_ref = grip.calibrate(weight, statements=statements)
        assert_close(f_min, f_min_ref, rtol=1e-6, atol=1e-7, what=f"{label} (W = {weight:.2f} N): f_min in counts")
        assert_close(pivot, pivot_ref, rtol=1e-6, atol=1e-7, what=f"{label} (W = {weight:.2f} N): F_pivot in N")
        # (Both are numbers now; an imaginary part of rounding was noted above.)
        f_min, pivot = _number(f_min), _number(pivot)
        for slope, fraction in statements:
            opens = grip.release_threshold(slope, weight, f_min=f_min, pivot_load=pivot)
            if abs(opens - fraction * weight) > 1e-6 * weight:
                raise AssertionError(
                    f"{label}: with your constants m = {slope:g} starts to open at {opens:.4g} N, not at "
                    f"{fraction:g} W = {fraction * weight:.4g} N"
                )
    passed(f"calibrate matches the package on {len(cases)} sets of statements")
