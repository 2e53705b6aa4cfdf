"""Checks for the exercises of chapter 2 (Cartesian impedance control): the wrench and critical damping.

The student's ``impedance_wrench(error, error_rate, stiffness, damping)`` and
``critical_damping(stiffness, inertia)`` are compared with :func:`handover_tutorial.sim.impedance.impedance_wrench`
and :func:`handover_tutorial.sim.impedance.critical_damping` on gains, errors and arm inertias drawn here (in the
ranges of the paper's handover skill), not on the notebook's numbers.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from handover_tutorial.exercises.common import (
    assert_close,
    assert_shape,
    call_student,
    check,
    check_rng,
    lookup,
    passed,
)
from handover_tutorial.params import LOWER, NAMES, UPPER
from handover_tutorial.sim import impedance

#: Relative tolerance of the wrench (of each entry, and of the largest entry for small ones): loose enough for
#: an answer computed in float32 (about 1e-7 relative), tight enough for any mistake in the formula.
_RTOL = 1e-6


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random rotation matrix (3, 3): the hand frame at some pose of the arm."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def _random_stiffness(rng: np.random.Generator, rotated: bool) -> np.ndarray:
    """P (6, 6) with the skill's stiffnesses drawn inside their safe bounds; turned into a random frame."""
    bounds = {name: (lo, hi) for name, lo, hi in zip(NAMES, LOWER, UPPER, strict=True)}
    trans = [rng.uniform(*bounds[f"stiffness_{axis}"]) for axis in "xyz"]
    stiffness = impedance.stiffness_matrix(trans, rng.uniform(*bounds["stiffness_rot"]))
    return impedance.rotate_gains(stiffness, _random_rotation(rng)) if rotated else stiffness


def _random_task_inertia(rng: np.random.Generator) -> np.ndarray:
    """A full, symmetric positive definite Λ (6, 6) of the size an arm's hand has (kg, kg m²)."""
    jacobian = rng.normal(scale=0.4, size=(6, 7))
    jacobian[3:] *= 2.0  # angular rows are larger: rad/s per rad/s against m/s per rad/s at ~0.5 m reach
    root = rng.normal(scale=0.3, size=(7, 7))
    mass_matrix = root @ root.T + np.diag(rng.uniform(0.2, 2.0, size=7))
    return impedance.task_inertia(jacobian, mass_matrix)


@check
def check_impedance_wrench(student: Callable | None = None, seed: int | None = None, n_cases: int = 4) -> None:
    """Check ``impedance_wrench(error, error_rate, stiffness, damping) -> F`` (6,).

    error: (6,) Δx in [m, rad]; error_rate: (6,) Δẋ in [m/s, rad/s]; stiffness P and damping D: (6, 6), full
    matrices (the gains of the hand frame turned into the world frame). Compared with the package on
    ``n_cases`` random cases, and on two cases that isolate the spring and the damper.
    """
    if not isinstance(n_cases, int) or n_cases < 1:
        raise ValueError(f"n_cases must be an integer >= 1, got {n_cases!r}")
    student = lookup(student, "impedance_wrench", (impedance.impedance_wrench,))

    # The spring alone: 1 cm behind the reference along one axis, at rest -> F = P Δx pulls towards it.
    stiffness = impedance.stiffness_matrix([275.0, 450.0, 275.0], 2.75)
    damping = impedance.critical_damping(stiffness, np.diag([3.0, 3.0, 3.0, 0.05, 0.05, 0.05]))
    error = np.array([0.0, 0.01, 0.0, 0.0, 0.0, 0.0])
    wrench = assert_shape(call_student(student, error, np.zeros(6), stiffness, damping, what="impedance_wrench"),
                          (6,), "the wrench F (6,) [N, Nm]")
    if abs(wrench[1] + 4.5) < 1e-6:
        raise AssertionError(
            "the spring pushes away from the reference: Δx = x_ref − x already points towards the reference, "
            "so F = +P Δx (no minus sign)."
        )
    assert_close(wrench, impedance.impedance_wrench(error, np.zeros(6), stiffness, damping), rtol=_RTOL,
                 atol=1e-9, what="1 cm error along y at rest (only the spring acts): F in N, Nm")

    # The damper alone: on the reference, moving away from it.
    rate = np.array([0.0, 0.0, 0.0, 0.2, 0.0, 0.0])
    wrench = assert_shape(call_student(student, np.zeros(6), rate, stiffness, damping, what="impedance_wrench"),
                          (6,), "the wrench F (6,) [N, Nm]")
    expected = impedance.impedance_wrench(np.zeros(6), rate, stiffness, damping)
    if np.allclose(wrench, -expected, rtol=_RTOL, atol=1e-9):
        raise AssertionError(
            "the damper's sign is flipped: Δẋ = ẋ_ref − ẋ already points against the hand's motion away from "
            "the reference, so the damping term is +D Δẋ, like the spring's +P Δx (no minus sign)."
        )
    assert_close(wrench, expected, rtol=_RTOL, atol=1e-9,
                 what="no error, Δẋ = 0.2 rad/s about x (only the damper acts): F in N, Nm")

    for case in range(n_cases):
        rng = check_rng(seed, 200 + case)
        stiffness = _random_stiffness(rng, rotated=True)
        damping = impedance.critical_damping(stiffness, _random_task_inertia(rng))
        error = np.concatenate([rng.normal(scale=0.03, size=3), rng.normal(scale=0.2, size=3)])
        rate = np.concatenate([rng.normal(scale=0.3, size=3), rng.normal(scale=1.0, size=3)])
        wrench = call_student(student, error, rate, stiffness, damping, what="impedance_wrench")
        expected = impedance.impedance_wrench(error, rate, stiffness, damping)
        wrench = assert_shape(wrench, (6,), f"case {case + 1}: the wrench F (6,) [N, Nm]")
        if np.allclose(wrench, np.diag(damping) * rate + np.diag(stiffness) * error, rtol=1e-9, atol=1e-12):
            raise AssertionError(
                f"case {case + 1}: your wrench uses only the diagonals of P and D. In the world frame the gains "
                "are full 6x6 matrices (the hand frame is turned): use matrix products, P @ Δx and D @ Δẋ."
            )
        assert_close(wrench, expected, rtol=_RTOL, atol=_RTOL * float(np.max(np.abs(expected))),
                     what=f"case {case + 1} (full P and D in the world frame): F in N, Nm")
    passed(f"impedance_wrench matches the package on {n_cases + 2} cases")


def _compare_damping(student: Callable, stiffness: np.ndarray, inertia: np.ndarray, label: str) -> None:
    damping = call_student(student, stiffness, inertia, what="critical_damping")
    damping = assert_shape(damping, stiffness.shape, f"{label}: the damping D {stiffness.shape}")
    expected = impedance.critical_damping(stiffness, inertia)
    if not np.all(np.isfinite(damping)):
        raise AssertionError(f"{label}: D contains NaN or inf")
    asymmetry = float(np.max(np.abs(damping - damping.T)))
    if asymmetry > 1e-6 * max(float(np.max(np.abs(expected))), 1.0):
        raise AssertionError(
            f"{label}: D is not symmetric (largest |D − Dᵀ| = {asymmetry:.3g}); a damper that is not symmetric "
            "can feed energy into the arm instead of draining it."
        )
    # The defining property, reported first because it explains what is wrong: every mode critically damped.
    residual = damping @ np.linalg.solve(inertia, damping) - 4.0 * stiffness
    scale = 4.0 * float(np.max(np.abs(stiffness)))
    if float(np.max(np.abs(residual))) > 1e-6 * scale:
        diagonal = np.diag(2.0 * np.sqrt(np.diag(stiffness) * np.diag(inertia)))
        hint = (
            " Your D is 2 sqrt(p_i λ_i) on each axis and 0 off the diagonal (what an elementwise square root of "
            "P times Λ gives too, where P is diagonal); that is only right when Λ is diagonal -- with a full Λ the "
            "axes are coupled and the modes are the generalised eigenvectors of (P, Λ)."
            if np.allclose(damping, diagonal, rtol=1e-8, atol=1e-10) else ""
        )
        raise AssertionError(
            f"{label}: D Λ⁻¹ D should equal 4 P for a critically damped system, but it is off by up to "
            f"{float(np.max(np.abs(residual))):.3g} (P is of size {scale / 4:.3g}).{hint}"
        )
    # The tolerance scales with D: correct methods (a symmetric square root, the generalised eigenvectors of
    # (P, Λ)) differ by ~1e-6 of D's largest entry where P is only semi-definite, far above a fixed 1e-8.
    atol = max(1e-8, 1e-6 * float(np.max(np.abs(expected))))
    assert_close(damping, expected, rtol=1e-6, atol=atol, what=f"{label}: D in N s/m, Nm s/rad")


@check
def check_critical_damping_diagonal(student: Callable | None = None, seed: int | None = None) -> None:
    """Check ``critical_damping(stiffness, inertia) -> D`` when P and Λ are both diagonal: D = 2 sqrt(P Λ).

    Also checks the 1-D case (1, 1) matrices: a 2 kg mass on a 200 N/m spring needs d = 2 sqrt(400) = 40 N s/m.
    """
    student = lookup(student, "critical_damping", (impedance.critical_damping,))
    _compare_damping(student, np.array([[200.0]]), np.array([[2.0]]), "a 2 kg mass on a 200 N/m spring")
    rng = check_rng(seed, 210)
    for case in range(3):
        stiffness = _random_stiffness(rng, rotated=False)
        inertia = np.diag(np.concatenate([rng.uniform(1.0, 8.0, size=3), rng.uniform(0.02, 0.3, size=3)]))
        _compare_damping(student, stiffness, inertia, f"diagonal case {case + 1}")
    passed("critical_damping is right for diagonal stiffness and inertia")


@check
def check_critical_damping(student: Callable | None = None, seed: int | None = None, n_cases: int = 4) -> None:
    """Check ``critical_damping(stiffness, inertia) -> D`` for a full task-space inertia Λ (6, 6) of an arm.

    stiffness: (6, 6) P, also turned into a random frame; inertia: (6, 6) symmetric positive definite Λ.
    D must be symmetric, make D Λ⁻¹ D = 4 P (every mode critically damped) and match the package.
    """
    if not isinstance(n_cases, int) or n_cases < 1:
        raise ValueError(f"n_cases must be an integer >= 1, got {n_cases!r}")
    student = lookup(student, "critical_damping", (impedance.critical_damping,))
    for case in range(n_cases):
        rng = check_rng(seed, 220 + case)
        stiffness = _random_stiffness(rng, rotated=bool(case % 2))
        _compare_damping(student, stiffness, _random_task_inertia(rng), f"full-inertia case {case + 1}")
    # P is only positive semi-definite when an axis has no spring: its modes have frequency 0, and rounding can
    # put their eigenvalues a hair below 0.
    rng = check_rng(seed, 230)
    stiffness = impedance.rotate_gains(np.diag([275.0, 450.0, 275.0, 0.0, 0.0, 0.0]), _random_rotation(rng))
    try:
        _compare_damping(student, stiffness, _random_task_inertia(rng), "no rotational stiffness (P semi-definite)")
    except AssertionError as error:
        if "NaN" not in str(error):
            raise
        raise AssertionError(f"{error}. A mode without a spring has the eigenvalue 0, which rounding can make "
                             "slightly negative: clip the eigenvalues at 0 before the square root.") from None
    passed(f"critical_damping matches the package on {n_cases + 1} arms with a full task-space inertia, one of them "
           "without rotational stiffness")
