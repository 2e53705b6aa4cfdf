"""Cartesian impedance control (chapter 2): gains, critical damping, null space, torques."""

import math

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from handover_tutorial.sim import impedance as imp

IDENTITY = (0.0, 0.0, 0.0, 1.0)
PAPER_P = ([275.0, 450.0, 275.0], 2.75)  # the paper's initial stiffness (N/m, Nm/rad)


def random_spd(rng, n, cond=100.0):
    """A random symmetric positive definite matrix with a given condition number."""
    basis, _ = np.linalg.qr(rng.normal(size=(n, n)))
    eig = np.geomspace(1.0, cond, n) * rng.uniform(0.5, 2.0)
    return (basis * eig) @ basis.T


def hand_inertia(rng, cond=30.0):
    """A coupled (non-diagonal) task-space inertia of hand-like size: a few kg, a few tenths of kg m²."""
    scale = np.sqrt([5.0, 5.0, 5.0, 0.1, 0.1, 0.1])
    return scale[:, None] * random_spd(rng, 6, cond=cond) * scale[None, :]


def arm_like(rng, n=7):
    """A random full-rank (6, n) Jacobian and an SPD (n, n) mass matrix of iiwa-like magnitude."""
    jacobian = rng.normal(scale=0.5, size=(6, n))
    mass = random_spd(rng, n, cond=50.0)
    return jacobian, mass


# --- the wrench ---------------------------------------------------------------------------------------------


def test_one_centimetre_along_y_gives_the_stiffness_times_displacement():
    stiffness = imp.stiffness_matrix(*PAPER_P)
    error = imp.pose_error([0.4, 0.0, 0.6], IDENTITY, [0.4, 0.01, 0.6], IDENTITY)
    wrench = imp.impedance_wrench(error, np.zeros(6), stiffness, np.eye(6))
    np.testing.assert_allclose(wrench, [0.0, 450.0 * 0.01, 0.0, 0.0, 0.0, 0.0], atol=1e-12)


def test_damping_acts_on_the_velocity_error():
    damping = np.diag([10.0, 20.0, 30.0, 1.0, 2.0, 3.0])
    rate = np.array([0.1, 0.0, -0.1, 0.0, 0.5, 0.0])
    wrench = imp.impedance_wrench(np.zeros(6), rate, imp.stiffness_matrix(*PAPER_P), damping)
    np.testing.assert_allclose(wrench, [1.0, 0.0, -3.0, 0.0, 1.0, 0.0])


def test_rotated_gains_follow_the_hand_axes():
    # Hand turned 90° about world z: its y axis points along world −x, so world x feels p_y.
    rotation = Rotation.from_euler("z", 90, degrees=True).as_matrix()
    stiffness = imp.rotate_gains(imp.stiffness_matrix(*PAPER_P), rotation)
    wrench = stiffness @ np.array([0.01, 0.0, 0.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(wrench, [4.5, 0.0, 0.0, 0.0, 0.0, 0.0], atol=1e-12)
    wrench = stiffness @ np.array([0.0, 0.01, 0.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(wrench, [0.0, 2.75, 0.0, 0.0, 0.0, 0.0], atol=1e-12)


def test_rotated_gains_keep_their_eigenvalues_and_rotate_back():
    rng = np.random.default_rng(3)
    gains = random_spd(rng, 6)
    rotation = Rotation.random(random_state=rng).as_matrix()
    world = imp.rotate_gains(gains, rotation)
    np.testing.assert_allclose(np.linalg.eigvalsh(world), np.linalg.eigvalsh(gains), rtol=1e-12)
    np.testing.assert_allclose(imp.rotate_gains(world, rotation.T), gains, atol=1e-12)


def test_rotational_error_gives_torque_about_the_same_axis():
    orn = Rotation.from_rotvec([0.0, 0.0, 0.1]).as_quat()
    error = imp.pose_error(np.zeros(3), IDENTITY, np.zeros(3), orn)
    wrench = imp.impedance_wrench(error, np.zeros(6), imp.stiffness_matrix(*PAPER_P), np.eye(6))
    np.testing.assert_allclose(wrench, [0, 0, 0, 0, 0, 0.275], atol=1e-12)


# --- pose error ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "rotvec", [[math.pi / 2, 0, 0], [0, -0.3, 0], [0.2, 0.4, -0.1], [1e-10, 0, 0], [0, 0, 0]]
)
def test_pose_error_of_a_known_rotation(rotvec):
    start = Rotation.from_euler("xyz", [0.3, -0.2, 1.0])
    target = Rotation.from_rotvec(rotvec) * start  # R_ref = R_err R
    error = imp.pose_error([0, 0, 0], start.as_quat(), [0.1, -0.2, 0.3], target.as_quat())
    np.testing.assert_allclose(error[:3], [0.1, -0.2, 0.3])
    np.testing.assert_allclose(error[3:], rotvec, atol=1e-13)


def test_pose_error_takes_the_shortest_way_and_ignores_the_quaternion_sign():
    target = Rotation.from_rotvec([0, 0, math.radians(350)]).as_quat()
    error = imp.orientation_error(IDENTITY, target)
    np.testing.assert_allclose(error, [0, 0, -math.radians(10)], atol=1e-12)
    np.testing.assert_allclose(imp.orientation_error(IDENTITY, -target), error, atol=1e-12)


def test_pose_error_at_half_a_turn_has_length_pi():
    target = Rotation.from_rotvec([0, math.pi, 0]).as_quat()
    error = imp.orientation_error(IDENTITY, target)
    assert np.linalg.norm(error) == pytest.approx(math.pi, abs=1e-12)
    np.testing.assert_allclose(np.abs(error), [0, math.pi, 0], atol=1e-12)


def test_orientation_error_matches_scipy_for_random_rotations():
    rng = np.random.default_rng(7)
    for _ in range(50):
        a, b = Rotation.random(random_state=rng), Rotation.random(random_state=rng)
        expected = (b * a.inv()).as_rotvec()
        np.testing.assert_allclose(imp.orientation_error(a.as_quat(), b.as_quat()), expected, atol=1e-12)


def test_quaternion_to_matrix_matches_scipy():
    rotation = Rotation.from_euler("zyx", [10, -50, 120], degrees=True)
    np.testing.assert_allclose(imp.quaternion_to_matrix(rotation.as_quat()), rotation.as_matrix(), atol=1e-14)


# --- task inertia and critical damping ----------------------------------------------------------------------


def test_task_inertia_inverts_the_mobility():
    rng = np.random.default_rng(0)
    jacobian, mass = arm_like(rng)
    expected = np.linalg.inv(jacobian @ np.linalg.inv(mass) @ jacobian.T)
    np.testing.assert_allclose(imp.task_inertia(jacobian, mass, damping=0.0), expected, rtol=1e-10)
    np.testing.assert_allclose(imp.task_inertia(jacobian, mass), expected, rtol=1e-3)


def test_task_inertia_stays_finite_and_spd_at_a_singularity():
    rng = np.random.default_rng(1)
    jacobian, mass = arm_like(rng)
    jacobian[5] = jacobian[4]  # two task directions that the joints can no longer tell apart
    inertia = imp.task_inertia(jacobian, mass)
    assert np.all(np.isfinite(inertia))
    eig = np.linalg.eigvalsh(inertia)
    assert eig.min() > 0
    np.testing.assert_allclose(inertia, inertia.T, atol=0)


def test_damping_for_diagonal_inertia_is_two_sqrt_p_lambda():
    stiffness = imp.stiffness_matrix(*PAPER_P)
    inertia = np.diag([3.0, 4.0, 5.0, 0.1, 0.2, 0.3])
    np.testing.assert_allclose(
        imp.critical_damping(stiffness, inertia), 2.0 * np.sqrt(stiffness @ inertia), rtol=1e-12
    )
    np.testing.assert_allclose(
        imp.critical_damping(stiffness, inertia, zeta=0.7), 1.4 * np.sqrt(stiffness @ inertia), rtol=1e-12
    )


def closed_loop(inertia, damping, stiffness):
    """State matrix of Λ ë + D ė + P e = 0 for the state [e, ė]."""
    n = inertia.shape[0]
    return np.block(
        [
            [np.zeros((n, n)), np.eye(n)],
            [-np.linalg.solve(inertia, stiffness), -np.linalg.solve(inertia, damping)],
        ]
    )


def modal_responses(inertia, stiffness, zeta, n_steps=2000, periods=12.0):
    """Release from e(0) = v_i, ė(0) = 0 for each generalised eigenvector v_i (P v = ω² Λ v) and project e(t)
    on
    v_i; each over `periods` of its own 1/ω_i. Returns (ω (6,), times (6, n_steps), projections (6,
    n_steps))."""
    omega2, modes = scipy.linalg.eigh(stiffness, inertia)  # modesᵀ Λ modes = I
    system = closed_loop(inertia, imp.critical_damping(stiffness, inertia, zeta), stiffness)
    n = inertia.shape[0]
    omega = np.sqrt(omega2)
    times, out = np.empty((n, n_steps)), np.empty((n, n_steps))
    for i in range(n):
        dt = periods / omega[i] / (n_steps - 1)
        step = scipy.linalg.expm(system * dt)
        state = np.r_[modes[:, i], np.zeros(n)]
        for k in range(n_steps):
            times[i, k] = k * dt
            out[i, k] = modes[:, i] @ inertia @ state[:n]
            state = step @ state
    return omega, times, out


def test_critical_damping_returns_without_overshoot_and_less_damping_overshoots():
    rng = np.random.default_rng(2)
    inertia = hand_inertia(rng)
    rotation = Rotation.random(random_state=rng).as_matrix()
    stiffness = imp.rotate_gains(imp.stiffness_matrix(*PAPER_P), rotation)
    omega, times, critical = modal_responses(inertia, stiffness, 1.0)
    # Every mode follows the critically damped curve (1 + ωt) e^(−ωt) of its own frequency: back to 0, no
    # crossing.
    wt = omega[:, None] * times
    np.testing.assert_allclose(critical, (1 + wt) * np.exp(-wt), atol=1e-9)
    assert critical.min() > -1e-9
    _, _, under = modal_responses(inertia, stiffness, 0.9)
    # ζ = 0.9 overshoots by exp(−πζ/sqrt(1 − ζ²)) ≈ 0.15 % in every mode.
    expected = math.exp(-math.pi * 0.9 / math.sqrt(1 - 0.81))
    np.testing.assert_allclose(-under.min(axis=1), expected, rtol=0.01)


def test_closed_loop_poles_are_real_at_critical_damping_and_complex_below():
    rng = np.random.default_rng(4)
    inertia = hand_inertia(rng)
    stiffness = imp.rotate_gains(
        imp.stiffness_matrix(*PAPER_P), Rotation.random(random_state=rng).as_matrix()
    )
    poles = np.linalg.eigvals(closed_loop(inertia, imp.critical_damping(stiffness, inertia), stiffness))
    # Double poles split numerically by about sqrt(machine epsilon); a real oscillation is far larger.
    assert np.max(np.abs(poles.imag) / np.abs(poles.real)) < 1e-5
    poles = np.linalg.eigvals(closed_loop(inertia, imp.critical_damping(stiffness, inertia, 0.8), stiffness))
    assert np.max(np.abs(poles.imag) / np.abs(poles.real)) == pytest.approx(0.6 / 0.8, rel=1e-6)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), zeta=st.floats(0.3, 3.0), cond=st.floats(1.0, 1e4))
def test_damping_is_the_scaled_geometric_mean_for_random_spd_inertia(seed, zeta, cond):
    rng = np.random.default_rng(seed)
    inertia = random_spd(rng, 6, cond=cond)
    stiffness = imp.rotate_gains(
        imp.stiffness_matrix(rng.uniform(50, 800, 3), rng.uniform(0.5, 5.0)),
        Rotation.random(random_state=rng).as_matrix(),
    )
    damping = imp.critical_damping(stiffness, inertia, zeta)
    np.testing.assert_allclose(damping, damping.T, atol=0)
    assert np.linalg.eigvalsh(damping).min() > 0
    # D Λ⁻¹ D = 4ζ² P characterises it; and D is diagonal in the modal coordinates of (P, Λ).
    np.testing.assert_allclose(
        damping @ np.linalg.solve(inertia, damping),
        4 * zeta**2 * stiffness,
        rtol=1e-7,
        atol=1e-7 * np.abs(stiffness).max(),
    )
    omega2, modes = scipy.linalg.eigh(stiffness, inertia)
    modal = modes.T @ damping @ modes
    np.testing.assert_allclose(np.diag(modal), 2 * zeta * np.sqrt(omega2), rtol=1e-6)
    off = modal - np.diag(np.diag(modal))
    assert np.abs(off).max() < 1e-6 * np.abs(np.diag(modal)).max()


# --- null space and torques ---------------------------------------------------------------------------------


def test_nullspace_torque_causes_no_hand_acceleration():
    rng = np.random.default_rng(5)
    jacobian, mass = arm_like(rng)
    q, dq, q_rest = rng.normal(size=7), rng.normal(size=7), np.zeros(7)
    tau_null = imp.nullspace_torque(jacobian, mass, q, dq, q_rest, 10.0, 2.0, damping=0.0)
    tau0 = 10.0 * (q_rest - q) - 2.0 * dq
    hand_accel = jacobian @ np.linalg.solve(mass, tau_null)
    assert np.linalg.norm(hand_accel) < 1e-10 * np.linalg.norm(jacobian @ np.linalg.solve(mass, tau0))
    assert np.linalg.norm(tau_null) > 1e-3 * np.linalg.norm(tau0)  # the posture term is not projected away
    # Applying it twice changes nothing: it is a projection.
    again = imp.nullspace_torque(jacobian, mass, np.zeros(7), np.zeros(7), tau_null, 1.0, 0.0, damping=0.0)
    np.testing.assert_allclose(again, tau_null, atol=1e-9 * np.linalg.norm(tau_null))


def test_nullspace_torque_reuses_a_given_task_inertia():
    rng = np.random.default_rng(6)
    jacobian, mass = arm_like(rng)
    q, dq = rng.normal(size=7), rng.normal(size=7)
    inertia = imp.task_inertia(jacobian, mass)
    a = imp.nullspace_torque(jacobian, mass, q, dq, np.zeros(7), 5.0, 1.0, task_inertia_matrix=inertia)
    b = imp.nullspace_torque(jacobian, mass, q, dq, np.zeros(7), 5.0, 1.0)
    np.testing.assert_allclose(a, b, rtol=1e-12)


def test_joint_torques_add_up():
    rng = np.random.default_rng(8)
    jacobian = rng.normal(size=(6, 7))
    wrench, tau_ff, tau_null = rng.normal(size=6), rng.normal(size=7), rng.normal(size=7)
    np.testing.assert_allclose(imp.joint_torques(jacobian, wrench, tau_ff), jacobian.T @ wrench + tau_ff)
    np.testing.assert_allclose(
        imp.joint_torques(jacobian, wrench, tau_ff, tau_null), jacobian.T @ wrench + tau_ff + tau_null
    )


def test_clip_torques_per_joint_to_the_iiwa14_limits():
    limits = imp.IIWA14_TORQUE_LIMITS
    tau = np.array([1000.0, -1000.0, 100.0, -176.5, 0.0, 39.0, -41.0])
    clipped = imp.clip_torques(tau)
    np.testing.assert_array_equal(clipped, [320.0, -320.0, 100.0, -176.0, 0.0, 39.0, -40.0])
    assert np.all(np.abs(imp.clip_torques(5 * limits)) <= limits)
    with pytest.raises(ValueError, match="shape"):
        imp.clip_torques(np.zeros(6))


# --- bad input ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("trans", "rot", "name"),
    [
        ([0.0, 450, 275], 2.75, "stiffness_x"),
        ([275, -1, 275], 2.75, "stiffness_y"),
        ([275, 450, np.nan], 2.75, "stiffness_z"),
        ([275, 450, 275], 0.0, "stiffness_rot"),
        ([275, 450, 275], np.inf, "stiffness_rot"),
    ],
)
def test_stiffness_matrix_names_the_bad_value(trans, rot, name):
    with pytest.raises(ValueError, match=name):
        imp.stiffness_matrix(trans, rot)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"q_rest": np.zeros(7), "k_null": math.nan}, r"k_null = nan must be finite and >= 0 \(Nm/rad\)"),
        ({"q_rest": np.full(7, math.nan)}, "q_rest = .* must be finite"),
        ({"torque_limits": math.nan}, "torque_limits = nan must be one value per joint"),
        ({"torque_limits": np.full(7, -5.0)}, "torque_limits = .* must be finite and >= 0"),
        ({"q_rest": np.zeros(7), "k_null": -10.0}, "k_null = -10.0 must be finite and >= 0"),
        ({"q_rest": np.zeros(7), "d_null": [1.0, 2.0]}, r"d_null = \[1.0, 2.0\] must be 7 values \(or one for all\)"),
        ({"q_rest": np.zeros(7), "torque_limits": [1.0, 2.0]}, r"torque_limits = \[1.0, 2.0\] must be 7 values"),
    ],
)
def test_the_controller_refuses_bad_posture_gains_and_torque_limits_when_it_is_made(kwargs, match):
    with pytest.raises(ValueError, match=match):
        imp.ImpedanceController(*PAPER_P, **kwargs)


def test_inertia_and_damping_refuse_matrices_with_nan():
    with pytest.raises(ValueError, match="stiffness and task_inertia must be finite"):
        imp.critical_damping(np.full((6, 6), math.nan), np.eye(6))
    with pytest.raises(ValueError, match="jacobian and mass_matrix must be finite"):
        imp.task_inertia(np.ones((6, 7)), np.full((7, 7), math.nan))


def test_bad_shapes_and_matrices_raise():
    rng = np.random.default_rng(9)
    jacobian, mass = arm_like(rng)
    with pytest.raises(ValueError, match="stiffness_trans"):
        imp.stiffness_matrix([1.0, 2.0], 1.0)
    with pytest.raises(ValueError, match="rotation"):
        imp.rotate_gains(np.eye(6), np.eye(4))
    with pytest.raises(ValueError, match="mass_matrix"):
        imp.task_inertia(jacobian, mass[:6, :6])
    with pytest.raises(ValueError, match="jacobian"):
        imp.task_inertia(jacobian[:3], mass)
    with pytest.raises(ValueError, match="positive definite"):
        imp.critical_damping(np.eye(6), -np.eye(6))
    with pytest.raises(ValueError, match="semi-definite"):
        imp.critical_damping(-np.eye(6), np.eye(6))
    with pytest.raises(ValueError, match="zeta"):
        imp.critical_damping(np.eye(6), np.eye(6), zeta=0.0)
    with pytest.raises(ValueError, match="orn_ref"):
        imp.pose_error(np.zeros(3), IDENTITY, np.zeros(3), (0.0, 0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="4 numbers"):
        imp.orientation_error([0.0, 0.0, 1.0], IDENTITY)
    np.testing.assert_array_equal(imp.orientation_error(np.array([0, 0, 0, 2]), IDENTITY), np.zeros(3))
    with pytest.raises(ValueError, match="q_rest"):
        imp.nullspace_torque(jacobian, mass, np.zeros(7), np.zeros(7), np.zeros(6), 1.0, 1.0)


# --- the controller ----------------------------------------------------------------------------------------


def test_controller_equals_the_composition_of_the_pure_functions():
    rng = np.random.default_rng(10)
    jacobian, mass = arm_like(rng)
    q, dq, tau_ff = rng.normal(size=7), rng.normal(size=7), rng.normal(size=7)
    orn = Rotation.random(random_state=rng).as_quat()
    orn_ref = (Rotation.from_rotvec([0.05, -0.02, 0.1]) * Rotation.from_quat(orn)).as_quat()
    pos, pos_ref = np.array([0.5, 0.1, 0.6]), np.array([0.52, 0.08, 0.61])
    lin_vel, ang_vel, vel_ref = rng.normal(size=3) * 0.1, rng.normal(size=3) * 0.2, np.array([0.1, 0.0, 0.0])
    controller = imp.ImpedanceController(*PAPER_P, q_rest=np.zeros(7), k_null=8.0, d_null=1.5)
    tau = controller.torques(
        q, dq, pos, orn, lin_vel, ang_vel, jacobian, mass, tau_ff, pos_ref, orn_ref, vel_ref
    )

    stiffness = imp.rotate_gains(imp.stiffness_matrix(*PAPER_P), imp.quaternion_to_matrix(orn))
    inertia = imp.task_inertia(jacobian, mass)
    damping = imp.critical_damping(stiffness, inertia)
    error = imp.pose_error(pos, orn, pos_ref, orn_ref)
    rate = np.r_[vel_ref - lin_vel, -ang_vel]
    wrench = imp.impedance_wrench(error, rate, stiffness, damping)
    tau_null = imp.nullspace_torque(jacobian, mass, q, dq, np.zeros(7), 8.0, 1.5)
    expected = imp.clip_torques(imp.joint_torques(jacobian, wrench, tau_ff, tau_null))
    np.testing.assert_allclose(tau, expected, rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(controller.last_wrench, wrench, rtol=1e-8, atol=1e-9)


def test_controller_survives_a_singular_jacobian_only_when_regularised():
    rng = np.random.default_rng(14)
    jacobian, mass = arm_like(rng)
    jacobian[5] = 0.0  # the hand cannot turn about world z at all
    state = (
        np.zeros(7),
        np.zeros(7),
        np.zeros(3),
        IDENTITY,
        np.zeros(3),
        np.zeros(3),
        jacobian,
        mass,
        np.zeros(7),
        [0.0, 0.01, 0.0],
        IDENTITY,
        np.zeros(3),
    )
    tau = imp.ImpedanceController(*PAPER_P).torques(*state)
    assert np.all(np.isfinite(tau))
    with pytest.raises(ValueError, match="singular"):
        imp.ImpedanceController(*PAPER_P, regularisation=0.0).torques(*state)


def test_controller_from_params_uses_the_paper_stiffness():
    controller = imp.ImpedanceController.from_params(None)
    np.testing.assert_allclose(np.diag(controller.stiffness_hand), [275, 450, 275, 2.75, 2.75, 2.75])
    with pytest.raises(ValueError, match="stiffness_y"):
        imp.ImpedanceController.from_params({"stiffness_y": -5.0})


def test_controller_clips_to_the_torque_limits():
    rng = np.random.default_rng(11)
    jacobian, mass = arm_like(rng)
    controller = imp.ImpedanceController([5000.0, 5000.0, 5000.0], 50.0)
    tau = controller.torques(
        np.zeros(7),
        np.zeros(7),
        np.zeros(3),
        IDENTITY,
        np.zeros(3),
        np.zeros(3),
        jacobian,
        mass,
        np.zeros(7),
        [1.0, 1.0, 1.0],
        IDENTITY,
        np.zeros(3),
    )
    assert np.any(np.abs(controller.last_unclipped) > imp.IIWA14_TORQUE_LIMITS)
    assert np.all(np.abs(tau) <= imp.IIWA14_TORQUE_LIMITS)


def rotvec_to_quat(rotvec):
    angle = np.linalg.norm(rotvec)
    if angle < 1e-12:
        return np.r_[0.5 * rotvec, 1.0]
    return np.r_[np.sin(angle / 2) * rotvec / angle, np.cos(angle / 2)]


@pytest.mark.parametrize("refresh_every", [1, 5])
def test_controlled_arm_settles_critically_damped_on_a_step_of_the_reference(refresh_every):
    """A linearised 7-joint arm (M q̈ = τ, x = J q) under the controller: the hand follows a 1 cm step in y
    without overshoot, while the posture term moves the redundant joint."""
    rng = np.random.default_rng(12)
    jacobian, mass = arm_like(rng)
    controller = imp.ImpedanceController(
        *PAPER_P,
        q_rest=np.full(7, 0.2),
        k_null=5.0,
        d_null=2.0,
        torque_limits=None,
        refresh_every=refresh_every,
    )
    dt, steps = 5e-4, 6000
    q, dq = np.zeros(7), np.zeros(7)
    target = np.array([0.0, 0.01, 0.0])
    ys = np.empty(steps)
    for k in range(steps):
        x = jacobian @ q
        xd = jacobian @ dq
        tau = controller.torques(
            q,
            dq,
            x[:3],
            rotvec_to_quat(x[3:]),
            xd[:3],
            xd[3:],
            jacobian,
            mass,
            np.zeros(7),
            target,
            IDENTITY,
            np.zeros(3),
        )
        dq = dq + dt * np.linalg.solve(mass, tau)
        q = q + dt * dq
        ys[k] = x[1]
    assert ys[-1] == pytest.approx(0.01, abs=1e-4)  # settled
    assert ys.max() < 0.01 * (1 + 2e-3)  # no overshoot beyond integration error
    # The null-space motion exists: the joints moved although the hand is at rest at its target.
    assert np.linalg.norm(q) > 1e-3


def test_refreshing_less_often_changes_nothing_when_the_arm_does_not_change():
    rng = np.random.default_rng(13)
    jacobian, mass = arm_like(rng)
    every, sometimes = (
        imp.ImpedanceController(*PAPER_P, q_rest=np.zeros(7), refresh_every=k) for k in (1, 4)
    )
    for _ in range(10):
        state = (
            rng.normal(size=7),
            rng.normal(size=7),
            rng.normal(size=3) * 0.01,
            IDENTITY,
            rng.normal(size=3),
            rng.normal(size=3),
            jacobian,
            mass,
            np.zeros(7),
            np.zeros(3),
            IDENTITY,
            np.zeros(3),
        )
        np.testing.assert_allclose(every.torques(*state), sometimes.torques(*state), rtol=1e-12, atol=1e-12)
    # Between refreshes the mass matrix is not read, so the caller may skip computing it.
    while sometimes.refresh_due:
        sometimes.torques(*state)
    np.testing.assert_allclose(
        sometimes.torques(*state[:7], None, *state[8:]), every.torques(*state), rtol=1e-12
    )
    # With a new Jacobian, the cached damping is kept until the next refresh.
    damping = sometimes.last_damping.copy()
    sometimes.torques(*state[:6], 2.0 * jacobian, *state[7:])
    np.testing.assert_array_equal(sometimes.last_damping, damping)
    sometimes.reset()
    assert sometimes.refresh_due
    with pytest.raises(ValueError, match="mass_matrix"):
        sometimes.torques(*state[:7], None, *state[8:])
    sometimes.torques(*state[:6], 2.0 * jacobian, *state[7:])
    assert not np.allclose(sometimes.last_damping, damping)


def test_impedance_wrench_refuses_gains_given_as_vectors_and_errors_of_the_wrong_shape():
    stiffness = imp.stiffness_matrix(*PAPER_P)
    with pytest.raises(ValueError, match=r"must be \(6, 6\) matrices .*got shapes \(6,\) and \(6, 6\)"):
        imp.impedance_wrench(np.ones(6), np.zeros(6), np.diag(stiffness), np.eye(6))  # the gains, not P
    with pytest.raises(ValueError, match=r"error must have 6 values; got shape \(6, 1\)"):
        imp.impedance_wrench(np.ones((6, 1)), np.zeros(6), stiffness, np.eye(6))


def test_a_damping_ratio_or_refresh_that_is_not_a_number_is_named():
    inertia, stiffness = np.eye(6), imp.stiffness_matrix(*PAPER_P)
    with pytest.raises(ValueError, match="zeta = None must be finite and > 0"):
        imp.critical_damping(stiffness, inertia, zeta=None)
    with pytest.raises(ValueError, match="zeta = 'one' must be finite and > 0"):
        imp.ImpedanceController(*PAPER_P, zeta="one")
    with pytest.raises(ValueError, match="refresh_every = 1.5 must be an integer >= 1"):
        imp.ImpedanceController(*PAPER_P, refresh_every=1.5)
