"""Contextual relative entropy policy search (C-REPS): one policy update from weighted samples.

Chapter 7 derives it. Given Q samples (s_j, ω_j) with rewards R_j, C-REPS looks for the new joint
distribution p(s, ω) that maximises the expected reward while its relative entropy to the sampling
distribution stays below ε and its context marginal keeps the observed feature means. The Lagrangian gives
p_j ∝ exp((R_j − V(s_j)) / η) with a baseline V(s) = θᵀφ(s); η and θ minimise the convex dual

    g(η, θ) = η ε + θᵀ φ̄ + η log( (1/Q) Σ_j exp((R_j − θᵀφ_j) / η) ),   φ̄ = (1/Q) Σ_j φ_j.

The new Gaussian policy is the weighted maximum-likelihood fit to the samples. References: Kupcsik et al.
(AAAI 2013) and Deisenroth, Neumann, Peters, "A Survey on Policy Search for Robotics" (2013), Sec. 2.4.

Choices made here:
- rewards are standardised first (zero mean, unit standard deviation), so that ``min_eta`` and the optimiser's
  start (η = 1) mean the same thing whatever the reward's scale. The weights themselves do not depend on it
  (scaling the rewards scales the optimal η and θ alike, and θ's constant feature absorbs a shift) as long as
  η stays above ``min_eta``. A constant reward carries no information and gives uniform weights (the
  diagnostics' ``message`` says so);
- the dual is minimised over (log η, θ) with L-BFGS-B and the analytic gradient, log η bounded below by
  log(min_eta); the log-sum-exp is shifted by its maximum so that a small η cannot overflow;
- the mean a + A s is fitted by weighted least squares on [1, s] with the ridge on A only (a is not
  penalised), in the raw context units; the baseline features φ only shape V(s);
- Σ comes from the weighted residuals against the new mean, Σ = Σ_j p_j r_j r_jᵀ / (1 − Σ_j p_j²) (the
  correction of a weighted covariance; with equal weights, division by Q − 1), then its eigenvalues are floored
  (measured in units of the old policy's standard deviations) so that it stays positive definite even when the
  weights pick one sample.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from handover_tutorial.learn.policy import LinearGaussianPolicy

#: A relative spread of the rewards below this counts as constant.
CONSTANT_REWARD_RTOL = 1e-12


@dataclass(frozen=True)
class CrepsDiagnostics:
    """What one C-REPS update did.

    eta: the temperature η, in standardised reward units (inf for a constant reward);
    theta: (k,) the baseline's weights, V(s) = θᵀφ(s);
    kl: KL(p || uniform) = Σ p_j log(Q p_j) of the weights in nats (≈ ε when the bound is active);
    effective_sample_size: 1 / Σ p_j², between 1 and Q;
    dual: g(η, θ) at the solution (nan when skipped);
    success, n_iterations: the optimiser's verdict and iteration count;
    weights: (Q,) the sample weights p_j;
    message: the optimiser's message, or why it was skipped.
    """

    eta: float
    theta: np.ndarray
    kl: float
    effective_sample_size: float
    dual: float
    success: bool
    n_iterations: int
    weights: np.ndarray
    message: str


def linear_features(contexts: np.ndarray) -> np.ndarray:
    """The default baseline features φ(s) = [1, s]. contexts: (Q, d_s); returns (Q, 1 + d_s)."""
    contexts = np.asarray(contexts, dtype=float)
    return np.hstack([np.ones((contexts.shape[0], 1)), contexts])


def standardise_rewards(rewards: np.ndarray) -> tuple[np.ndarray, bool]:
    """Shift and scale rewards (Q,) to zero mean and unit standard deviation.

    Returns (standardised (Q,), is_constant); a constant reward comes back as zeros with is_constant = True.
    """
    rewards = np.asarray(rewards, dtype=float)
    scale = float(np.max(np.abs(rewards)))
    if scale == 0.0:
        return np.zeros_like(rewards), True
    # Divide by the largest magnitude first so that squaring in std cannot underflow or overflow.
    scaled = rewards / scale
    std = float(np.std(scaled))
    if std <= CONSTANT_REWARD_RTOL:
        return np.zeros_like(rewards), True
    return (scaled - np.mean(scaled)) / std, False


def creps_dual(eta: float, theta: np.ndarray, rewards: np.ndarray, features: np.ndarray,
               epsilon: float) -> tuple[float, float, np.ndarray]:
    """The C-REPS dual g(η, θ) and its gradient.

    eta: η > 0; theta: (k,); rewards: (Q,); features: (Q, k) φ(s_j); epsilon: the KL bound ε > 0.
    Returns (g, ∂g/∂η, ∂g/∂θ (k,)). ∂g/∂η = ε − KL(p || uniform) and ∂g/∂θ = φ̄ − Σ p_j φ_j, so at the minimum
    the weights spend exactly ε of relative entropy and keep the context features' mean.
    """
    if not (math.isfinite(eta) and eta > 0 and math.isfinite(epsilon) and epsilon > 0):
        raise ValueError(f"eta = {eta!r} and epsilon = {epsilon!r} must both be finite and > 0")
    if np.ndim(rewards) != 1 or np.ndim(features) != 2 or np.shape(theta) != (np.shape(features)[1],) \
            or len(rewards) != len(features):
        raise ValueError(f"need rewards (Q,), features (Q, k) and theta (k,); got shapes {np.shape(rewards)}, "
                         f"{np.shape(features)} and {np.shape(theta)}")
    z = (rewards - features @ theta) / eta
    z_max = float(np.max(z))
    exp_z = np.exp(z - z_max)
    total = float(np.sum(exp_z))
    log_mean_exp = z_max + np.log(total) - np.log(z.size)
    p = exp_z / total
    phi_bar = features.mean(axis=0)
    g = eta * epsilon + float(theta @ phi_bar) + eta * log_mean_exp
    kl = float(p @ z) - log_mean_exp
    return g, epsilon - kl, phi_bar - p @ features


def sample_weights(eta: float, theta: np.ndarray, rewards: np.ndarray, features: np.ndarray) -> np.ndarray:
    """The C-REPS weights p_j ∝ exp((R_j − V(s_j)) / η), V(s) = θᵀφ(s), normalised to sum to one: (Q,).

    eta: η > 0; theta: (k,); rewards: (Q,); features: (Q, k) φ(s_j). The same p as inside :func:`creps_dual`
    (its largest exponent is subtracted first, so no weight overflows).
    """
    z = (rewards - features @ theta) / eta
    w = np.exp(z - np.max(z))
    return w / np.sum(w)


def kl_to_uniform(weights: np.ndarray) -> float:
    """KL(p || uniform) = Σ p_j log(Q p_j) in nats, for weights (Q,) that sum to one (0 log 0 = 0)."""
    weights = np.asarray(weights, dtype=float)
    nz = weights[weights > 0]
    return float(np.sum(nz * np.log(weights.size * nz)))


#: The largest η the dual is searched over, in standardised reward units: the weights are uniform to ten digits
#: long before. Where the baseline fits every reward exactly (as few samples as features) the dual is flat in η,
#: and without a ceiling the search ran η up to an overflow.
MAX_ETA = 1e10


def solve_dual(rewards: np.ndarray, features: np.ndarray, epsilon: float, min_eta: float = 1e-6):
    """Minimise the dual over min_eta ≤ η ≤ :data:`MAX_ETA` and θ. rewards: (Q,) (standardised); features: (Q, k).

    Returns (eta, theta (k,), scipy OptimizeResult).
    """
    k = features.shape[1]

    def objective(x):
        log_eta, theta = x[0], x[1:]
        eta = np.exp(log_eta)
        g, d_eta, d_theta = creps_dual(eta, theta, rewards, features, epsilon)
        # Chain rule for the log-parametrisation: ∂g/∂log η = η ∂g/∂η.
        return g, np.concatenate([[eta * d_eta], d_theta])

    x0 = np.zeros(1 + k)  # η = 1: the standard deviation of standardised rewards
    bounds = [(np.log(min_eta), np.log(MAX_ETA))] + [(None, None)] * k
    result = minimize(objective, x0, jac=True, method="L-BFGS-B", bounds=bounds,
                      options={"maxiter": 1000, "ftol": 1e-12, "gtol": 1e-8})
    return float(np.exp(result.x[0])), result.x[1:].copy(), result


def weighted_ml(contexts: np.ndarray, omegas: np.ndarray, weights: np.ndarray, ridge: float = 1e-6
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Weighted maximum-likelihood fit of N(ω | a + A s, Σ) to samples.

    contexts: (Q, d_s); omegas: (Q, d_ω); weights: (Q,) nonnegative, summing to one; ridge ≥ 0 is added to the
    weighted context covariance (units of s²) and so shrinks A only. Returns a (d_ω,), A (d_ω, d_s) and the
    weighted residual covariance Σ (d_ω, d_ω) with the 1 / (1 − Σ p²) correction (not floored: it may be
    singular).
    """
    contexts, omegas = np.asarray(contexts, dtype=float), np.asarray(omegas, dtype=float)
    p = np.asarray(weights, dtype=float)
    if contexts.ndim != 2 or omegas.ndim != 2 or p.shape != (len(contexts),) or len(omegas) != len(contexts):
        raise ValueError(f"need contexts (Q, d_s), omegas (Q, d_ω) and weights (Q,) for the same Q; got shapes "
                         f"{contexts.shape}, {omegas.shape} and {p.shape}")
    if not (np.all(np.isfinite(p)) and np.all(p >= 0) and abs(float(p.sum()) - 1.0) < 1e-6):
        raise ValueError("weights must be finite, nonnegative and sum to one (sample_weights gives them); got sum "
                         f"{float(p.sum())!r} and smallest {float(p.min()) if p.size else None!r}")
    s_bar = p @ contexts
    omega_bar = p @ omegas
    ds = contexts - s_bar
    domega = omegas - omega_bar
    # Centring makes the unpenalised offset exact: a = ω̄ − A s̄ minimises the weighted squared error for any A.
    cov_ss = (ds * p[:, None]).T @ ds + ridge * np.eye(contexts.shape[1])
    cov_ws = (domega * p[:, None]).T @ ds
    A = np.linalg.lstsq(cov_ss, cov_ws.T, rcond=None)[0].T
    a = omega_bar - A @ s_bar
    residuals = omegas - (a + contexts @ A.T)
    correction = 1.0 - float(p @ p)
    scatter = (residuals * p[:, None]).T @ residuals
    # With all weight on one sample the correction is 0 and the scatter is 0 too: keep the (zero) scatter.
    Sigma = scatter / correction if correction > 1e-12 else scatter
    return a, A, 0.5 * (Sigma + Sigma.T)


def floor_covariance(Sigma: np.ndarray, reference: np.ndarray, floor: float) -> np.ndarray:
    """Raise the eigenvalues of Σ (d, d), in units of the reference's standard deviations, to ``floor``.

    reference: (d, d) a positive definite covariance that sets the scale of each axis (the old policy's Σ).
    """
    std = np.sqrt(np.diag(reference))
    scaled = Sigma / np.outer(std, std)
    eigval, eigvec = np.linalg.eigh(0.5 * (scaled + scaled.T))
    scaled = (eigvec * np.maximum(eigval, floor)) @ eigvec.T
    out = scaled * np.outer(std, std)
    return 0.5 * (out + out.T)


def _check_inputs(policy, contexts, omegas, rewards, epsilon, ridge, min_eta, cov_floor):
    if not isinstance(policy, LinearGaussianPolicy):
        raise ValueError(f"policy must be a LinearGaussianPolicy; got {type(policy).__name__}")
    s = policy.as_contexts(contexts)
    q = s.shape[0]
    omegas = np.asarray(omegas, dtype=float)
    if omegas.shape != (q, policy.dim_omega):
        raise ValueError(f"omegas must have shape (Q, d_ω) = ({q}, {policy.dim_omega}) to match the "
                         f"contexts; got shape {omegas.shape}")
    if not np.all(np.isfinite(omegas)):
        raise ValueError("omegas must be finite")
    rewards = np.asarray(rewards, dtype=float)
    if rewards.shape != (q,):
        raise ValueError(f"rewards must have shape (Q,) = ({q},) to match the contexts; "
                         f"got shape {rewards.shape}")
    bad = np.flatnonzero(~np.isfinite(rewards))
    if bad.size:
        raise ValueError(f"rewards must be finite; rewards[{int(bad[0])}] = {rewards[bad[0]]}")
    if q < 2:
        raise ValueError(f"C-REPS needs at least Q = 2 samples; got Q = {q}")
    checks = (("epsilon", epsilon, False), ("min_eta", min_eta, False), ("ridge", ridge, True),
              ("cov_floor", cov_floor, False))
    for name, value, zero_ok in checks:
        value = float(value)
        if not np.isfinite(value) or value < 0 or (value == 0 and not zero_ok):
            allowed = "[0, inf)" if zero_ok else "(0, inf)"
            raise ValueError(f"{name} = {value} is outside the allowed range {allowed}")
    return s, omegas, rewards


def creps_update(policy: LinearGaussianPolicy, contexts, omegas, rewards, epsilon: float = 0.75, *,
                 features: Callable[[np.ndarray], np.ndarray] | None = None, ridge: float = 1e-6,
                 min_eta: float = 1e-6, cov_floor: float = 1e-6
                 ) -> tuple[LinearGaussianPolicy, CrepsDiagnostics]:
    """One C-REPS update of a linear-Gaussian policy.

    policy: the sampling policy π(ω | s); its bounds carry over, its Σ sets the scale of the floor.
    contexts: (Q, d_s) or (Q,) the contexts of the samples (for the handover: hand speeds in m/s).
    omegas: (Q, d_ω) the parameters tried (for the handover: the paper's units).
    rewards: (Q,) their rewards, any scale (standardised here).
    epsilon: the bound ε on KL(p || q) in nats (the paper: 0.75).
    features: callable (Q, d_s) -> (Q, k) for the baseline V(s) = θᵀφ(s); default [1, s].
    ridge: ≥ 0, added to the weighted context covariance (context units²): shrinks A, never a.
    min_eta: lower bound on η, in standardised reward units.
    cov_floor: smallest eigenvalue of the new Σ in units of the old policy's variances.

    Returns (the new policy, :class:`CrepsDiagnostics`). Raises ValueError on shapes that do not match, NaN or
    infinite values, ε ≤ 0, or features of the wrong shape.
    """
    s, omegas, rewards = _check_inputs(policy, contexts, omegas, rewards, epsilon, ridge, min_eta, cov_floor)
    q = s.shape[0]
    phi = linear_features(s) if features is None else np.asarray(features(s), dtype=float)
    if phi.ndim != 2 or phi.shape[0] != q or phi.shape[1] == 0:
        raise ValueError(f"features must return shape (Q, k) = ({q}, k) with k >= 1; got shape {phi.shape}")
    if not np.all(np.isfinite(phi)):
        raise ValueError("features returned non-finite values")

    r, constant = standardise_rewards(rewards)
    if constant:
        weights = np.full(q, 1.0 / q)
        eta, theta = np.inf, np.zeros(phi.shape[1])
        dual, success, n_iter = float("nan"), True, 0
        message = "constant rewards carry no information: uniform weights (the update is a plain ML refit)"
    else:
        eta, theta, result = solve_dual(r, phi, float(epsilon), float(min_eta))
        weights = sample_weights(eta, theta, r, phi)
        dual = float(result.fun)
        success, n_iter = bool(result.success), int(result.nit)
        message = str(result.message)

    a, A, Sigma = weighted_ml(s, omegas, weights, float(ridge))
    Sigma = floor_covariance(Sigma, policy.Sigma, float(cov_floor))
    new_policy = LinearGaussianPolicy(a, A, Sigma, policy.lower, policy.upper)
    diagnostics = CrepsDiagnostics(
        eta=float(eta), theta=theta, kl=kl_to_uniform(weights),
        effective_sample_size=float(1.0 / (weights @ weights)), dual=dual, success=success,
        n_iterations=n_iter, weights=weights, message=message,
    )
    return new_policy, diagnostics
