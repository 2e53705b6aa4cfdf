"""The checks of chapters 2 and 3 accept right answers written here, refuse the package's own functions (the
exercise is to write them) and reject typical wrong answers."""

import math

import numpy as np
import pytest
import scipy.linalg

from handover_tutorial.exercises import ch02, ch03
from handover_tutorial.sim import grip, impedance

# Right answers as a student would write them (the checks refuse the package's own functions).


def impedance_wrench(error, error_rate, stiffness, damping):
    return np.asarray(stiffness) @ np.asarray(error) + np.asarray(damping) @ np.asarray(error_rate)


def critical_damping(stiffness, inertia):
    # D = 2 L (L⁻¹ P L⁻ᵀ)^½ Lᵀ with Λ = L Lᵀ: the symmetric square root of the reduced stiffness.
    chol = np.linalg.cholesky(inertia)
    reduced = np.linalg.solve(chol, np.linalg.solve(chol, stiffness).T)
    omega2, modes = np.linalg.eigh(0.5 * (reduced + reduced.T))
    root = (modes * np.sqrt(np.clip(omega2, 0.0, None))) @ modes.T
    return 2.0 * chol @ root @ chol.T


def finger_position(load, slope, f_min):
    return np.clip(f_min + slope * np.asarray(load, dtype=float), grip.F_OPEN, grip.F_CLOSED)


def release_threshold(slope, weight, f_min, pivot_load):
    if slope == 0:
        return math.inf
    return max(0.0, weight - pivot_load - (grip.F_CLOSED - f_min) / slope)


def calibrate(weight, statements):
    # W − F_pivot − (255 − f_min)/m_i = r_i W for both statements: two linear equations in f_min and F_pivot.
    (m1, r1), (m2, r2) = statements
    span = (r2 - r1) * weight / (1.0 / m1 - 1.0 / m2)
    return grip.F_CLOSED - span, weight - r1 * weight - span / m1


@pytest.mark.parametrize(("check", "package"), [
    (ch02.check_impedance_wrench, impedance.impedance_wrench),
    (ch02.check_critical_damping, impedance.critical_damping),
    (ch03.check_finger_position, grip.finger_position),
    (ch03.check_release_threshold, grip.release_threshold),
    (ch03.check_calibrate, grip.calibrate),
])
def test_the_packages_own_function_is_refused(check, package):
    with pytest.raises(AssertionError, match=f"calls the package's own `sim.{package.__module__.split('.')[-1]}"
                                             f".{package.__name__}`"):
        check(package)


def test_a_finger_law_built_from_the_packages_class_is_refused():
    def through_the_class(load, slope, f_min):
        return grip.FingerLaw(slope=slope, weight=15.0, f_min=f_min, pivot_load=0.0).command(load)

    with pytest.raises(AssertionError, match="sim.grip.FingerLaw"):
        ch03.check_finger_position(through_the_class)


# --- chapter 2: the impedance wrench ------------------------------------------------------------------------


def test_wrench_check_accepts_a_right_answer():
    ch02.check_impedance_wrench(impedance_wrench, n_cases=6)
    ch02.check_impedance_wrench(impedance_wrench, seed=31, n_cases=3)


def test_wrench_check_rejects_a_spring_that_pushes_away():
    def wrong(error, error_rate, stiffness, damping):
        return damping @ np.asarray(error_rate) - stiffness @ np.asarray(error)

    with pytest.raises(AssertionError, match="pushes away from the reference"):
        ch02.check_impedance_wrench(wrong)


def test_wrench_check_accepts_float32_and_names_a_flipped_damper():
    def single(error, error_rate, stiffness, damping):
        f32 = np.float32
        return damping.astype(f32) @ np.asarray(error_rate, f32) + stiffness.astype(f32) @ np.asarray(error, f32)

    ch02.check_impedance_wrench(single)

    def flipped(error, error_rate, stiffness, damping):
        return stiffness @ np.asarray(error) - damping @ np.asarray(error_rate)

    with pytest.raises(AssertionError, match="damper's sign is flipped"):
        ch02.check_impedance_wrench(flipped)


def test_damping_check_has_a_semi_definite_stiffness():
    def unclipped(stiffness, inertia):  # the generalised eigenvalues without clipping: NaN for a zero spring
        c = np.linalg.cholesky(inertia)
        w, v = np.linalg.eigh(np.linalg.solve(c, np.linalg.solve(c, stiffness).T))
        return 2.0 * c @ (v * np.sqrt(w)) @ v.T @ c.T

    with pytest.raises(AssertionError, match="clip the eigenvalues at 0"):
        ch02.check_critical_damping(unclipped)


def test_wrench_check_rejects_diagonal_gains():
    def wrong(error, error_rate, stiffness, damping):
        return np.diag(damping) * np.asarray(error_rate) + np.diag(stiffness) * np.asarray(error)

    with pytest.raises(AssertionError, match="only the diagonals"):
        ch02.check_impedance_wrench(wrong)


def test_wrench_check_rejects_swapped_gains():
    def wrong(error, error_rate, stiffness, damping):
        return stiffness @ np.asarray(error_rate) + damping @ np.asarray(error)

    with pytest.raises(AssertionError, match=r"at rest \(only the spring acts\)"):
        ch02.check_impedance_wrench(wrong)


def test_wrench_check_says_when_nothing_is_implemented():
    def unsolved(error, error_rate, stiffness, damping):
        raise NotImplementedError()

    with pytest.raises(AssertionError, match="not implemented yet"):
        ch02.check_impedance_wrench(unsolved)


# --- chapter 2: critical damping ----------------------------------------------------------------------------


def test_damping_checks_accept_a_right_answer():
    ch02.check_critical_damping_diagonal(critical_damping)
    ch02.check_critical_damping(critical_damping, n_cases=6)
    ch02.check_critical_damping(critical_damping, seed=23, n_cases=2)


def test_a_damping_with_rounding_in_its_imaginary_parts_passes_with_a_note(capsys):
    # scipy.linalg.sqrtm returns a complex matrix for the semi-definite case, with imaginary parts of rounding.
    def with_sqrtm(stiffness, inertia):
        chol = np.linalg.cholesky(inertia)
        reduced = scipy.linalg.solve_triangular(chol, scipy.linalg.solve_triangular(chol, stiffness, lower=True).T,
                                                lower=True).T
        return 2.0 * chol @ scipy.linalg.sqrtm(reduced) @ chol.T

    ch02.check_critical_damping(with_sqrtm)
    out, err = capsys.readouterr()
    assert "is complex, with imaginary parts of at most" in out and "OK: critical_damping" in out
    assert err == ""


def test_damping_check_accepts_another_correct_method():
    # The modal form from the generalised eigenvectors of (P, Λ): Vᵀ Λ V = I, Vᵀ P V = diag(ω²), so that
    # D = Λ V diag(2ω) Vᵀ Λ. Where P is semi-definite it differs from the package's symmetric square root by
    # ~1e-6 of D's size, rounding only.
    def modal(stiffness, inertia):
        omega2, modes = scipy.linalg.eigh(stiffness, inertia)
        return inertia @ (modes * (2.0 * np.sqrt(np.clip(omega2, 0.0, None)))) @ modes.T @ inertia

    ch02.check_critical_damping_diagonal(modal)
    for seed in (None, 23, 31):
        ch02.check_critical_damping(modal, seed=seed, n_cases=6)


def _per_axis(stiffness, inertia):
    return np.diag(2.0 * np.sqrt(np.diag(stiffness) * np.diag(inertia)))


def test_damping_check_accepts_per_axis_damping_only_when_it_is_right():
    # 2 sqrt(p λ) per axis is exact for diagonal P and Λ ...
    ch02.check_critical_damping_diagonal(_per_axis)
    # ... and wrong once the arm's inertia couples the axes: the message names the mistake.
    with pytest.raises(AssertionError, match="on each axis and 0 off the diagonal"):
        ch02.check_critical_damping(_per_axis)


def test_damping_check_rejects_a_missing_factor_two():
    def wrong(stiffness, inertia):
        return 0.5 * critical_damping(stiffness, inertia)

    with pytest.raises(AssertionError, match="4 P"):
        ch02.check_critical_damping_diagonal(wrong)


def test_damping_check_rejects_an_unsymmetric_damper():
    def wrong(stiffness, inertia):
        # D = 2 L S^½ L with the closing transpose forgotten: a plausible slip that breaks the symmetry.
        chol = np.linalg.cholesky(inertia)
        reduced = np.linalg.solve(chol, np.linalg.solve(chol, stiffness).T)
        omega2, modes = np.linalg.eigh(0.5 * (reduced + reduced.T))
        root = (modes * np.sqrt(np.clip(omega2, 0.0, None))) @ modes.T
        return 2.0 * chol @ root @ chol

    with pytest.raises(AssertionError, match="not symmetric"):
        ch02.check_critical_damping(wrong)


# --- chapter 3: the finger law ------------------------------------------------------------------------------


def test_finger_check_accepts_a_right_answer():
    ch03.check_finger_position(finger_position, n_cases=8)


def test_finger_check_rejects_a_law_without_saturation():
    def wrong(load, slope, f_min):
        return f_min + slope * np.asarray(load, dtype=float)

    with pytest.raises(AssertionError, match="cannot exceed full closure"):
        ch03.check_finger_position(wrong)


def test_finger_check_rejects_a_law_that_only_saturates_at_the_top():
    def wrong(load, slope, f_min):
        return np.minimum(f_min + slope * np.asarray(load, dtype=float), grip.F_CLOSED)

    with pytest.raises(AssertionError, match="below fully open"):
        ch03.check_finger_position(wrong)


def test_finger_check_rejects_a_sign_error():
    def wrong(load, slope, f_min):
        return np.clip(f_min - slope * np.asarray(load, dtype=float), grip.F_OPEN, grip.F_CLOSED)

    with pytest.raises(AssertionError, match="got 110, expected 190"):
        ch03.check_finger_position(wrong)


# --- chapter 3: the release point ---------------------------------------------------------------------------


def test_threshold_check_accepts_a_right_answer():
    ch03.check_release_threshold(release_threshold, n_cases=10)


def test_threshold_check_rejects_zero_for_a_zero_slope():
    def wrong(slope, weight, f_min, pivot_load):
        return 0.0 if slope == 0 else release_threshold(slope, weight, f_min, pivot_load)

    with pytest.raises(AssertionError, match="never move"):
        ch03.check_release_threshold(wrong)


def test_threshold_check_rejects_a_forgotten_pivot():
    def wrong(slope, weight, f_min, pivot_load):
        return release_threshold(slope, weight, f_min, 0.0)

    with pytest.raises(AssertionError, match=r"the calibrated law.*got 6, expected 24"):
        ch03.check_release_threshold(wrong)


def test_threshold_check_rejects_a_negative_force():
    def wrong(slope, weight, f_min, pivot_load):
        if slope == 0:
            return math.inf
        return weight - pivot_load - (grip.F_CLOSED - f_min) / slope  # no max(0, ...)

    with pytest.raises(AssertionError, match=r"unsaturated from the start.*got -190, expected 0"):
        ch03.check_release_threshold(wrong)


# --- chapter 3: the calibration -----------------------------------------------------------------------------


def test_calibrate_check_accepts_a_right_answer():
    ch03.check_calibrate(calibrate, n_cases=6)


def test_calibrate_check_rejects_the_span_for_f_min():
    def wrong(weight, statements):
        f_min, pivot = calibrate(weight, statements)
        return grip.F_CLOSED - f_min, pivot

    with pytest.raises(AssertionError, match="f_min"):
        ch03.check_calibrate(wrong)


def test_calibrate_check_rejects_a_pivot_from_the_wrong_statement_sign():
    def wrong(weight, statements):
        f_min, pivot = calibrate(weight, statements)
        return f_min, -pivot

    with pytest.raises(AssertionError, match="F_pivot"):
        ch03.check_calibrate(wrong)


def test_calibrate_check_rejects_a_single_value():
    with pytest.raises(AssertionError, match="should return 2 values, got a float"):
        ch03.check_calibrate(lambda weight, statements: calibrate(weight, statements)[0])


@pytest.mark.parametrize("answer", [np.float64(math.inf), np.array([math.inf]), np.array(math.inf)])
def test_release_threshold_takes_infinity_as_any_number(answer):
    def threshold(slope, weight, f_min, pivot_load):
        return answer if slope == 0 else release_threshold(slope, weight, f_min, pivot_load)

    ch03.check_release_threshold(threshold)


@pytest.mark.parametrize("answer", ["inf", -math.inf, None])
def test_release_threshold_refuses_what_is_not_plus_infinity(answer):
    def threshold(slope, weight, f_min, pivot_load):
        return answer if slope == 0 else release_threshold(slope, weight, f_min, pivot_load)

    with pytest.raises(AssertionError, match="m = 0 the fingers never move"):
        ch03.check_release_threshold(threshold)


def test_a_release_threshold_that_divides_by_zero_names_the_case():
    def threshold(slope, weight, f_min, pivot_load):
        return weight - (grip.F_CLOSED - f_min) / slope

    with pytest.raises(AssertionError, match=r"release_threshold \(m = 0\) raised ZeroDivisionError"):
        ch03.check_release_threshold(threshold)


def test_a_saturation_test_without_the_pivot_is_caught_and_named():
    # The calibrated law with m = 2.5 starts saturated (f_min + m (W − F_pivot) = 280 counts) although
    # f_min + m W = 235 is below 255: testing the plain law's command returns 0 instead of 10 N.
    def without_pivot(slope, weight, f_min, pivot_load):
        if slope == 0:
            return math.inf
        if f_min + slope * weight < grip.F_CLOSED:
            return 0.0
        return weight - pivot_load - (grip.F_CLOSED - f_min) / slope

    with pytest.raises(AssertionError, match=r"m = 2.5 counts/N, W = 20 N.*got 0, expected 10.*W − F_pivot"):
        ch03.check_release_threshold(without_pivot)


def test_a_finger_command_rounded_to_whole_counts_is_named():
    def rounded(load, slope, f_min):
        return np.rint(finger_position(load, slope, f_min))

    with pytest.raises(AssertionError, match="rounded to whole counts"):
        ch03.check_finger_position(rounded)


def test_a_finger_law_for_one_number_only_is_told_that_arrays_come():
    def scalar_only(load, slope, f_min):
        return min(max(f_min + slope * load, grip.F_OPEN), grip.F_CLOSED)

    with pytest.raises(AssertionError, match=r"ambiguous.*np.clip, np.minimum and np.maximum work elementwise"):
        ch03.check_finger_position(scalar_only)
