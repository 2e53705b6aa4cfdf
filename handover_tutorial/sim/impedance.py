"""Cartesian impedance control of the iiwa: the arm as a spring-damper around the reference pose.

Chapter 2 ("Cartesian impedance control") derives this module. The paper's law (Sec. 3.2) is

    F = M Δẍ + D Δẋ + P Δx,        τ = Jᵀ F + τ_ff,

with the inertia term M Δẍ left to the robot (the arm keeps its own task-space inertia Λ), D chosen so that
the closed loop is critically damped, and P = diag(p_x, p_y, p_z, p_r, p_r, p_r) in the robot hand frame. τ_ff
compensates gravity and Coriolis forces (the caller gets it from inverse dynamics). Because the iiwa has seven
joints and the wrench fixes only six, a posture term acts in the dynamically consistent null space, where it
cannot disturb the wrench. PyBullet ignores the effort limits of a URDF, so the torques are clipped here to
the real iiwa 14's limits.

Everything is numpy on 6x6 and 7x7 matrices, in SI units: positions in m, angles in rad, forces in N, torques
in Nm, translational stiffness in N/m, rotational stiffness in Nm/rad. Wrenches and errors are ordered
[force/linear (3), torque/angular (3)]. Quaternions are (x, y, z, w), as PyBullet gives them.

Critical damping of a coupled system ("double diagonalisation", Albu-Schäffer et al., ICRA 2003): the closed
loop Λ ë + D ė + P e = 0 has one natural frequency ω_i per generalised eigenvector v_i of P v = ω² Λ v.
Writing Λ = Qᵀ Q and P = Qᵀ Ω Q with Ω = diag(ω_i²) decouples it into z̈_i + d_i ż_i + ω_i² z_i = 0 (z = Q e),
and D = 2ζ Qᵀ Ω^½ Q makes every mode critically damped for ζ = 1. This D is symmetric positive definite,
equals 2ζ sqrt(P Λ) when both are diagonal, and is characterised by D Λ⁻¹ D = 4ζ² P.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from handover_tutorial.params import as_real

#: Joint torque limits of the KUKA LBR iiwa 14 R820 in Nm (the manufacturer's data sheet), joints 1..7.
IIWA14_TORQUE_LIMITS = np.array([320.0, 320.0, 176.0, 176.0, 110.0, 40.0, 40.0])


# --- gains --------------------------------------------------------------------------------------------------


def stiffness_matrix(stiffness_trans: Sequence[float] | np.ndarray, stiffness_rot: float) -> np.ndarray:
    """The paper's stiffness P = diag(p_x, p_y, p_z, p_r, p_r, p_r) in the hand frame.

    stiffness_trans: (3,) translational stiffness p_t along x, y, z of the hand frame in N/m.
    stiffness_rot: rotational stiffness p_r in Nm/rad, the same for all three axes (a (3,) array is accepted
    too). Returns (6, 6). Raises ValueError naming a value that is not finite and positive.
    """
    trans = np.asarray(stiffness_trans, dtype=float)
    if trans.shape != (3,):
        raise ValueError(
            f"stiffness_trans must have 3 values (p_x, p_y, p_z) in N/m; got shape {trans.shape}"
        )
    rot = np.asarray(stiffness_rot, dtype=float)
    rot = np.full(3, float(rot)) if rot.ndim == 0 else rot
    if rot.shape != (3,):
        raise ValueError(f"stiffness_rot must be one value (or 3) in Nm/rad; got shape {rot.shape}")
    for axis, value in zip("xyz", trans, strict=True):
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"stiffness_{axis} = {value} N/m must be finite and > 0")
    for value in rot:
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"stiffness_rot = {value} Nm/rad must be finite and > 0")
    return np.diag(np.concatenate([trans, rot]))


def rotate_gains(gains_hand: np.ndarray, rotation_hand_to_world: np.ndarray) -> np.ndarray:
    """Express a 6x6 gain matrix given in the hand frame in the world frame.

    gains_hand: (6, 6) stiffness or damping in the hand frame.
    rotation_hand_to_world: (3, 3) rotation matrix R of the hand frame (its columns are the hand axes in
    world). Returns (6, 6) blockwise [[R K_tt Rᵀ, R K_tr Rᵀ], [R K_rt Rᵀ, R K_rr Rᵀ]].
    """
    gains_hand = np.asarray(gains_hand, dtype=float)
    rotation = np.asarray(rotation_hand_to_world, dtype=float)
    if gains_hand.shape != (6, 6):
        raise ValueError(f"gains_hand must be (6, 6); got shape {gains_hand.shape}")
    if rotation.shape != (3, 3):
        raise ValueError(f"rotation_hand_to_world must be (3, 3); got shape {rotation.shape}")
    out = np.empty((6, 6))
    for i in (0, 3):
        for j in (0, 3):
            out[i : i + 3, j : j + 3] = rotation @ gains_hand[i : i + 3, j : j + 3] @ rotation.T
    return out


def task_inertia(jacobian: np.ndarray, mass_matrix: np.ndarray, damping: float = 1e-6) -> np.ndarray:
    """Task-space (operational-space) inertia Λ = (J M⁻¹ Jᵀ)⁻¹ of the hand.

    jacobian: (6, n) geometric Jacobian of the hand [linear; angular] in the world frame.
    mass_matrix: (n, n) joint-space mass matrix M(q), symmetric positive definite.
    damping: Tikhonov regularisation, relative to the mean eigenvalue of J M⁻¹ Jᵀ (unit-free): near a
        singularity Λ stays finite, capped at about 1/damping times its typical size, instead of blowing up.
    Returns (6, 6) symmetric positive definite, in kg for the linear block and kg m² for the angular block.

    M⁻¹ Jᵀ comes from a linear solve, and the small 6x6 inverse from a Cholesky factor, so no explicit inverse
    of M is formed.
    """
    jacobian, mass_matrix = _check_jacobian_mass(jacobian, mass_matrix)
    if not _finite_at_least(damping, 0.0):
        raise ValueError(f"damping = {damping!r} must be finite and >= 0")
    if not (np.all(np.isfinite(jacobian)) and np.all(np.isfinite(mass_matrix))):
        raise ValueError("jacobian and mass_matrix must be finite (one of them holds NaN or inf)")
    minv_jt = np.linalg.solve(mass_matrix, jacobian.T)
    return _inverse_spd(_regularised(jacobian @ minv_jt, damping))


def critical_damping(stiffness: np.ndarray, task_inertia: np.ndarray, zeta: float = 1.0) -> np.ndarray:
    """Damping D that makes Λ ë + D ė + P e = 0 critically damped (ζ = 1) in every direction.

    stiffness: (k, k) stiffness P, symmetric positive semi-definite (N/m, Nm/rad), in the same frame as Λ.
    task_inertia: (k, k) task-space inertia Λ, symmetric positive definite (kg, kg m²).
    zeta: damping ratio ζ > 0 applied to every mode (1 = critical, < 1 oscillates, > 1 creeps).
    Returns (k, k) symmetric D = 2ζ Qᵀ Ω^½ Q (N s/m, Nm s/rad), exact for a full, non-diagonal Λ; see the
    module docstring. Computed as D = 2ζ L (L⁻¹ P L⁻ᵀ)^½ Lᵀ with the Cholesky factor Λ = L Lᵀ.
    """
    stiffness = np.asarray(stiffness, dtype=float)
    inertia = np.asarray(task_inertia, dtype=float)
    if stiffness.ndim != 2 or stiffness.shape[0] != stiffness.shape[1] or stiffness.shape != inertia.shape:
        raise ValueError(
            f"stiffness and task_inertia must be square and of the same shape; got {stiffness.shape} and "
            f"{inertia.shape}"
        )
    if not _finite_at_least(zeta, 0.0, strict=True):
        raise ValueError(f"zeta = {zeta!r} must be finite and > 0")
    if not (np.all(np.isfinite(stiffness)) and np.all(np.isfinite(inertia))):
        raise ValueError("stiffness and task_inertia must be finite (one of them holds NaN or inf)")
    try:
        chol = np.linalg.cholesky(0.5 * (inertia + inertia.T))
    except np.linalg.LinAlgError:
        raise ValueError(
            "task_inertia must be symmetric positive definite (its Cholesky factorisation failed)"
        ) from None
    # L⁻¹ P L⁻ᵀ: P is symmetric, so solving twice against L gives the congruence without forming L⁻¹.
    half = np.linalg.solve(chol, stiffness)
    reduced = np.linalg.solve(chol, half.T)
    omega2, modes = np.linalg.eigh(0.5 * (reduced + reduced.T))
    if omega2[0] < -1e-9 * max(abs(omega2[-1]), 1e-300):
        raise ValueError(f"stiffness must be positive semi-definite; it has an eigenvalue {omega2[0]:g}")
    root = (modes * np.sqrt(np.clip(omega2, 0.0, None))) @ modes.T
    damping = (2.0 * zeta) * (chol @ root @ chol.T)
    return 0.5 * (damping + damping.T)


# --- errors and the law -------------------------------------------------------------------------------------


def quaternion_to_matrix(orn: Sequence[float]) -> np.ndarray:
    """Rotation matrix (3, 3) of a quaternion (x, y, z, w); the quaternion need not be normalised."""
    x, y, z, w = _floats(orn, 4, "quaternion")
    n = x * x + y * y + z * z + w * w
    if not (n > 0 and math.isfinite(n)):
        raise ValueError(f"quaternion {tuple(orn)} has no finite, non-zero norm")
    s = 2.0 / n
    return np.array(
        [
            [1.0 - s * (y * y + z * z), s * (x * y - z * w), s * (x * z + y * w)],
            [s * (x * y + z * w), 1.0 - s * (x * x + z * z), s * (y * z - x * w)],
            [s * (x * z - y * w), s * (y * z + x * w), 1.0 - s * (x * x + y * y)],
        ]
    )


def orientation_error(orn: Sequence[float], orn_ref: Sequence[float]) -> np.ndarray:
    """Rotation vector (3,) in rad, world frame, of R_ref Rᵀ: the shortest rotation from orn to orn_ref.

    orn, orn_ref: quaternions (x, y, z, w). Its length is the angle in [0, π], its direction the axis. Safe at
    0 (no division by a vanishing sine) and at π (where either direction of the axis is a valid answer).
    """
    x1, y1, z1, w1 = _unit_quaternion(orn, "orn")
    x2, y2, z2, w2 = _unit_quaternion(orn_ref, "orn_ref")
    # q_err = q_ref ⊗ conj(q) is R_ref Rᵀ.
    w = w2 * w1 + x2 * x1 + y2 * y1 + z2 * z1
    x = -w2 * x1 + w1 * x2 - (y2 * z1 - z2 * y1)
    y = -w2 * y1 + w1 * y2 - (z2 * x1 - x2 * z1)
    z = -w2 * z1 + w1 * z2 - (x2 * y1 - y2 * x1)
    if w < 0.0:  # q and -q are the same rotation; this sign gives the angle in [0, π]
        x, y, z, w = -x, -y, -z, -w
    sine = math.sqrt(x * x + y * y + z * z)
    scale = 2.0 * math.atan2(sine, w) / sine if sine > 1e-12 else 2.0 / w
    return np.array([x * scale, y * scale, z * scale])


def pose_error(pos, orn, pos_ref, orn_ref) -> np.ndarray:
    """Pose error Δx (6,) in the world frame: [p_ref − p in m, rotation vector of R_ref Rᵀ in rad].

    pos, pos_ref: (3,) hand position and its reference in m; orn, orn_ref: quaternions (x, y, z, w).
    """
    out = np.empty(6)
    out[:3] = np.asarray(pos_ref, dtype=float) - np.asarray(pos, dtype=float)
    out[3:] = orientation_error(orn, orn_ref)
    return out


def impedance_wrench(
    error: np.ndarray, error_rate: np.ndarray, stiffness: np.ndarray, damping: np.ndarray
) -> np.ndarray:
    """The paper's wrench F = D Δẋ + P Δx (6,): force in N and torque in Nm, world frame.

    error: (6,) pose error Δx = [m, rad] (see :func:`pose_error`); error_rate: (6,) Δẋ = ẋ_ref − ẋ in
    [m/s, rad/s]; stiffness P and damping D: (6, 6) in the same frame.
    """
    error, error_rate = _vector(error, 6, "error"), _vector(error_rate, 6, "error_rate")
    stiffness, damping = np.asarray(stiffness, dtype=float), np.asarray(damping, dtype=float)
    if stiffness.shape != (6, 6) or damping.shape != (6, 6):
        raise ValueError(f"stiffness and damping must be (6, 6) matrices (stiffness_matrix builds P from the "
                         f"gains); got shapes {stiffness.shape} and {damping.shape}")
    return damping @ error_rate + stiffness @ error


def nullspace_torque(
    jacobian: np.ndarray,
    mass_matrix: np.ndarray,
    q: np.ndarray,
    dq: np.ndarray,
    q_rest: np.ndarray,
    k_null: float | np.ndarray,
    d_null: float | np.ndarray,
    *,
    task_inertia_matrix: np.ndarray | None = None,
    damping: float = 1e-6,
) -> np.ndarray:
    """Posture torque (n,) in Nm that pulls the redundant joint towards q_rest without disturbing the hand.

    jacobian: (6, n); mass_matrix: (n, n); q, dq, q_rest: (n,) joint positions (rad), velocities (rad/s) and
    rest posture (rad); k_null: stiffness in Nm/rad and d_null: damping in Nm s/rad (scalars or (n,)).
    task_inertia_matrix: Λ (6, 6) if the caller has it already (else computed with ``damping``).
    Returns N τ₀ with τ₀ = k_null (q_rest − q) − d_null dq and the dynamically consistent projector
    N = I − Jᵀ J̄ᵀ, J̄ = M⁻¹ Jᵀ Λ, so that J M⁻¹ (N τ₀) = 0: the posture term causes no hand acceleration.
    """
    jacobian, mass_matrix = _check_jacobian_mass(jacobian, mass_matrix)
    n = mass_matrix.shape[0]
    q, dq, q_rest = (_vector(v, n, name) for v, name in ((q, "q"), (dq, "dq"), (q_rest, "q_rest")))
    tau0 = np.asarray(k_null, dtype=float) * (q_rest - q) - np.asarray(d_null, dtype=float) * dq
    if tau0.shape != (n,):
        raise ValueError(f"k_null and d_null must be scalars or have {n} values")
    minv_jt = np.linalg.solve(mass_matrix, jacobian.T)
    if task_inertia_matrix is None:
        task_inertia_matrix = _inverse_spd(_regularised(jacobian @ minv_jt, damping))
    # N τ₀ = τ₀ − Jᵀ Λ J M⁻¹ τ₀, and J M⁻¹ = (M⁻¹ Jᵀ)ᵀ because M is symmetric.
    return tau0 - jacobian.T @ (task_inertia_matrix @ (minv_jt.T @ tau0))


def joint_torques(
    jacobian: np.ndarray, wrench: np.ndarray, tau_ff: np.ndarray, tau_null: np.ndarray | None = None
) -> np.ndarray:
    """Joint torques τ = Jᵀ F + τ_ff (+ τ_null), (n,) in Nm.

    jacobian: (6, n); wrench: (6,) F in N and Nm (world frame); tau_ff: (n,) gravity and Coriolis compensation
    from inverse dynamics; tau_null: (n,) optional null-space posture torque.
    """
    jacobian = np.asarray(jacobian, dtype=float)
    wrench = np.asarray(wrench, dtype=float)
    if jacobian.ndim != 2 or jacobian.shape[0] != 6 or wrench.shape != (6,):
        raise ValueError(f"need a (6, n) jacobian and a (6,) wrench; got {jacobian.shape} and {wrench.shape}")
    tau = jacobian.T @ wrench + _vector(tau_ff, jacobian.shape[1], "tau_ff")
    if tau_null is not None:
        tau += _vector(tau_null, jacobian.shape[1], "tau_null")
    return tau


def clip_torques(tau: np.ndarray, limits: np.ndarray = IIWA14_TORQUE_LIMITS) -> np.ndarray:
    """Clip each joint torque to [−limit, +limit] (Nm), (n,). ValueError if the shapes differ."""
    tau = np.asarray(tau, dtype=float)
    limits = np.asarray(limits, dtype=float)
    if tau.shape != limits.shape:
        raise ValueError(f"tau has shape {tau.shape} but the torque limits have shape {limits.shape}")
    if np.any(~np.isfinite(limits) | (limits < 0)):
        raise ValueError(f"torque limits must be finite and >= 0; got {limits}")
    return np.clip(tau, -limits, limits)


# --- a controller that reuses its work between steps --------------------------------------------------------


class ImpedanceController:
    """The paper's impedance controller for one episode: fixed gains, torques at every control step.

    stiffness_trans: (3,) p_x, p_y, p_z in N/m in the hand frame; stiffness_rot: p_r in Nm/rad.
    zeta: damping ratio of every mode (1 = critical damping, the paper's choice).
    q_rest: (n,) rest posture in rad for the null-space term (None: no posture term); k_null in Nm/rad and
    d_null in Nm s/rad its gains. torque_limits: (n,) symmetric limits in Nm (None: no clipping).
    gains_frame: "current" turns P with the measured hand orientation (the hand frame moves with the hand),
    "reference" with the reference orientation.
    regularisation: relative regularisation of Λ near singularities (``damping`` of :func:`task_inertia`).
    refresh_every: recompute Λ, D and the null-space map every this many steps (1: every step, exact). They
    change with the arm's configuration, slowly compared with the 200 Hz control loop, so a few steps trade a
    little accuracy for speed (the handover refreshes every :data:`~handover_tutorial.sim.scene.REFRESH_EVERY`
    periods, 40 ms); the spring term P Δx always uses the current orientation.

    A refresh is one 7x7 solve, one 6x6 Cholesky factorisation with its triangular inverse (for Λ) and one 6x6
    symmetric eigendecomposition (for D); a step in between is a handful of 3- and 6-vector products. The last
    error, wrench, damping, task inertia and unclipped torque stay readable for plots.
    """

    def __init__(
        self,
        stiffness_trans: Sequence[float] | np.ndarray,
        stiffness_rot: float,
        *,
        zeta: float = 1.0,
        q_rest: np.ndarray | None = None,
        k_null: float | np.ndarray = 10.0,
        d_null: float | np.ndarray = 2.0,
        torque_limits: np.ndarray | None = IIWA14_TORQUE_LIMITS,
        gains_frame: str = "current",
        regularisation: float = 1e-6,
        refresh_every: int = 1,
    ):
        stiffness = stiffness_matrix(stiffness_trans, stiffness_rot)
        if not _finite_at_least(zeta, 0.0, strict=True):
            raise ValueError(f"zeta = {zeta!r} must be finite and > 0")
        if gains_frame not in ("current", "reference"):
            raise ValueError(f"gains_frame = {gains_frame!r} must be 'current' or 'reference'")
        if not _finite_at_least(regularisation, 0.0):
            raise ValueError(f"regularisation = {regularisation!r} must be finite and >= 0")
        if isinstance(refresh_every, bool) or not isinstance(refresh_every, int | np.integer) or refresh_every < 1:
            raise ValueError(f"refresh_every = {refresh_every} must be an integer >= 1")
        self.stiffness_hand = stiffness
        self.zeta = float(zeta)
        self.gains_frame = gains_frame
        self.regularisation = float(regularisation)
        self.refresh_every = int(refresh_every)
        self._p_trans = np.diag(stiffness)[:3].copy()
        self._p_rot = np.diag(stiffness)[3:].copy()
        self._isotropic_rot = bool(np.all(self._p_rot == self._p_rot[0]))
        self.q_rest = None if q_rest is None else _joint_values("q_rest", q_rest, "rad").copy()
        n = None if self.q_rest is None else len(self.q_rest)
        self.k_null = _joint_values("k_null", k_null, "Nm/rad", n, scalar=True, at_least=0.0)
        self.d_null = _joint_values("d_null", d_null, "Nm s/rad", n, scalar=True, at_least=0.0)
        self.torque_limits = (None if torque_limits is None
                              else _joint_values("torque_limits", torque_limits, "Nm", n, at_least=0.0).copy())
        self._neg_limits = None if torque_limits is None else -self.torque_limits
        self.reset()

    def reset(self) -> None:
        """Forget the cached Λ and D (the next step refreshes them)."""
        self._since_refresh = self.refresh_every
        self.last_error = np.zeros(6)
        self.last_wrench = np.zeros(6)
        self.last_damping = np.zeros((6, 6))
        self.last_inertia = np.zeros((6, 6))
        self.last_unclipped: np.ndarray | None = None
        self._null_map: np.ndarray | None = None

    @property
    def refresh_due(self) -> bool:
        """True if the next :meth:`torques` call recomputes Λ and D (only then is the mass matrix read)."""
        return self._null_map is None or self._since_refresh >= self.refresh_every

    @classmethod
    def from_params(cls, omega: Mapping[str, float] | np.ndarray | None, **kwargs) -> ImpedanceController:
        """A controller from the skill parameters ω (paper's units; see :mod:`handover_tutorial.params`)."""
        from handover_tutorial.params import to_si, validate

        si = to_si(validate(omega if omega is not None else {}))
        trans = (si["stiffness_x"], si["stiffness_y"], si["stiffness_z"])
        return cls(trans, si["stiffness_rot"], **kwargs)

    def stiffness_world(self, orn: Sequence[float]) -> np.ndarray:
        """P (6, 6) in the world frame for a hand orientation (x, y, z, w).

        One rotational stiffness for all axes is invariant under rotation, so only R diag(p_t) Rᵀ is computed.
        """
        return self._stiffness_world(quaternion_to_matrix(orn))

    def _stiffness_world(self, rot: np.ndarray) -> np.ndarray:
        out = np.zeros((6, 6))
        out[:3, :3] = (rot * self._p_trans) @ rot.T
        out[3:, 3:] = np.diag(self._p_rot) if self._isotropic_rot else (rot * self._p_rot) @ rot.T
        return out

    def _refresh(self, jacobian: np.ndarray, mass_matrix: np.ndarray, rot: np.ndarray) -> None:
        # With the Cholesky factor of the mobility, J M⁻¹ Jᵀ = C Cᵀ, the inertia is Λ = C⁻ᵀ C⁻¹, so L = C⁻ᵀ is
        # a factor of Λ with L⁻¹ P L⁻ᵀ = Cᵀ P C: the double diagonalisation needs no solve against Λ at all.
        minv_jt = np.linalg.solve(mass_matrix, jacobian.T)
        mobility = jacobian @ minv_jt
        mobility += mobility.T
        mobility *= 0.5
        scale = self.regularisation * max(float(np.trace(mobility)) / 6.0, 1e-12)
        mobility.flat[::7] += scale
        try:
            chol = np.linalg.cholesky(mobility)
        except np.linalg.LinAlgError:
            raise ValueError(
                "J M⁻¹ Jᵀ is singular (the arm is at a singularity); use regularisation > 0"
            ) from None
        reduced = chol.T @ self._stiffness_world(rot) @ chol
        omega2, modes = np.linalg.eigh(reduced)
        omega = np.sqrt(np.maximum(omega2, 0.0))
        chol_inv = np.linalg.inv(chol)
        self.last_damping = (2.0 * self.zeta) * (chol_inv.T @ ((modes * omega) @ modes.T) @ chol_inv)
        self.last_inertia = chol_inv.T @ chol_inv
        self._null_map = self.last_inertia @ minv_jt.T  # Λ J M⁻¹, for N τ₀ = τ₀ − Jᵀ Λ J M⁻¹ τ₀
        self._since_refresh = 0

    def torques(
        self, q, dq, pos, orn, lin_vel, ang_vel, jacobian, mass_matrix, tau_ff, pos_ref, orn_ref, vel_ref
    ) -> np.ndarray:
        """Joint torques (n,) in Nm for one control step.

        q, dq: (n,) joint positions (rad) and velocities (rad/s); pos (3,) m, orn (x, y, z, w), lin_vel (3,)
        m/s, ang_vel (3,) rad/s: the measured hand state in the world frame; jacobian (6, n) and mass_matrix
        (n, n) at q (mass_matrix may be None when :attr:`refresh_due` is False); tau_ff (n,) gravity and
        Coriolis compensation; pos_ref (3,) m and orn_ref: the reference pose; vel_ref: (3,) reference linear
        velocity in m/s (reference angular velocity 0) or (6,) both.
        """
        jacobian = np.asarray(jacobian, dtype=float)
        rot = quaternion_to_matrix(orn if self.gains_frame == "current" else orn_ref)
        if self._null_map is None or self._since_refresh >= self.refresh_every:
            if mass_matrix is None:
                raise ValueError("mass_matrix is needed on a step that refreshes Λ and D (see refresh_due)")
            self._refresh(jacobian, np.asarray(mass_matrix, dtype=float), rot)
        self._since_refresh += 1

        error = pose_error(pos, orn, pos_ref, orn_ref)
        vel_ref = np.asarray(vel_ref, dtype=float)
        if vel_ref.shape == (3,):
            rate = np.concatenate((vel_ref - lin_vel, np.negative(ang_vel, dtype=float)))
        elif vel_ref.shape == (6,):
            rate = vel_ref - np.concatenate((lin_vel, ang_vel))
        else:
            raise ValueError(f"vel_ref must have 3 or 6 values; got shape {vel_ref.shape}")
        # P Δx without forming P: R diag(p_t) Rᵀ Δp, and p_r Δθ for the rotation.
        spring = np.empty(6)
        spring[:3] = rot @ (self._p_trans * (error[:3] @ rot))
        spring[3:] = (
            self._p_rot * error[3:] if self._isotropic_rot else rot @ (self._p_rot * (error[3:] @ rot))
        )
        wrench = self.last_damping @ rate
        wrench += spring

        tau = jacobian.T @ wrench
        tau += tau_ff
        if self.q_rest is not None:
            tau0 = self.k_null * (self.q_rest - q) - self.d_null * dq
            tau += tau0 - jacobian.T @ (self._null_map @ tau0)

        self.last_error = error
        self.last_wrench = wrench
        self.last_unclipped = tau
        if self.torque_limits is None:
            return tau.copy()
        return np.minimum(np.maximum(tau, self._neg_limits), self.torque_limits)


# --- internals ----------------------------------------------------------------------------------------------


def _finite_at_least(value, low: float, *, strict: bool = False) -> bool:
    """True for a finite real number >= low (> low when strict); False for anything else (NaN, a text, None)."""
    number = as_real(value)
    return number is not None and math.isfinite(number) and (number > low if strict else number >= low)


def _joint_values(name: str, value, unit: str, n: int | None = None, *, scalar: bool = False,
                  at_least: float | None = None) -> np.ndarray:
    """``value`` as a float array of one value per joint (n of them, when known; or one for all joints when
    ``scalar``), finite and at least ``at_least``; else ValueError naming it and what is allowed."""
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        array = None
    per_joint = f"{n} values" if n is not None else "one value per joint"
    wanted = f"{per_joint} (or one for all)" if scalar else per_joint
    if array is None or not (array.ndim == 1 and (n is None or len(array) == n) or scalar and array.ndim == 0):
        raise ValueError(f"{name} = {value!r} must be {wanted}, in {unit}")
    if not np.all(np.isfinite(array)) or (at_least is not None and np.any(array < at_least)):
        bound = "" if at_least is None else f" and >= {at_least:g}"
        raise ValueError(f"{name} = {value!r} must be finite{bound} ({unit})")
    return array


def _check_jacobian_mass(jacobian, mass_matrix) -> tuple[np.ndarray, np.ndarray]:
    jacobian = np.asarray(jacobian, dtype=float)
    mass_matrix = np.asarray(mass_matrix, dtype=float)
    if jacobian.ndim != 2 or jacobian.shape[0] != 6:
        raise ValueError(f"jacobian must be (6, n); got shape {jacobian.shape}")
    n = jacobian.shape[1]
    if mass_matrix.shape != (n, n):
        raise ValueError(
            f"mass_matrix must be ({n}, {n}) to match the jacobian; got shape {mass_matrix.shape}"
        )
    return jacobian, mass_matrix


def _vector(value, n: int, name: str) -> np.ndarray:
    value = np.asarray(value, dtype=float)
    if value.shape != (n,):
        raise ValueError(f"{name} must have {n} values; got shape {value.shape}")
    return value


def _regularised(mobility: np.ndarray, damping: float) -> np.ndarray:
    mobility = 0.5 * (mobility + mobility.T)
    scale = max(float(np.trace(mobility)) / mobility.shape[0], 1e-12)
    return mobility + (damping * scale) * np.eye(mobility.shape[0])


def _inverse_spd(matrix: np.ndarray) -> np.ndarray:
    """Inverse of a symmetric positive definite matrix through its Cholesky factor (exactly symmetric)."""
    chol = np.linalg.cholesky(matrix)
    chol_inv = np.linalg.solve(chol, np.eye(matrix.shape[0]))
    return chol_inv.T @ chol_inv


def _floats(values, n: int, name: str) -> list[float]:
    """A short vector as Python floats (``tolist`` is far quicker than iterating over an array)."""
    try:
        if isinstance(values, np.ndarray):
            out = (values if values.dtype == np.float64 else values.astype(float)).tolist()
        else:
            out = [float(c) for c in values]
    except (TypeError, ValueError):
        raise ValueError(f"{name} must have {n} numbers; got {values!r}") from None
    if len(out) != n:
        raise ValueError(f"{name} must have {n} numbers; got {values!r}")
    return out


def _unit_quaternion(quat, name: str) -> tuple[float, float, float, float]:
    x, y, z, w = _floats(quat, 4, f"{name} (a quaternion x, y, z, w)")
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not (n > 0 and math.isfinite(n)):
        raise ValueError(f"{name} = {tuple(quat)} has no finite, non-zero norm")
    return x / n, y / n, z / n, w / n
