"""Checks for the exercises of chapter 7 (C-REPS): the dual with its gradient, and the weighted ML update.

The student's functions are compared with :func:`handover_tutorial.learn.creps.creps_dual` and
:func:`handover_tutorial.learn.creps.weighted_ml` on inputs drawn here, not on the notebook's.
"""

from __future__ import annotations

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
from handover_tutorial.learn import creps


def _dual_case(rng: np.random.Generator, eta_range=(0.2, 3.0), reward_scale=1.0):
    q = int(rng.integers(15, 60))
    s = rng.uniform(0.1, 1.0, size=(q, 1))
    features = creps.linear_features(s)
    rewards = reward_scale * rng.normal(size=q)
    eta = float(rng.uniform(*eta_range))
    theta = rng.normal(scale=0.5, size=features.shape[1])
    epsilon = float(rng.choice([0.1, 0.75, 2.0]))
    return eta, theta, rewards, features, epsilon


def _one_number(value, label: str) -> np.ndarray:
    """The dual value as a 0-d array, or AssertionError saying what came back instead of one number."""
    what = f"{label}: the dual value g(η, θ)"
    if value is None:
        raise AssertionError(f"{what}: your function returned None for it (did you forget to return g?)")
    try:
        array = as_floats(value, what)
    except (TypeError, ValueError) as error:
        raise AssertionError(f"{what} should be one number, got {value!r:.80}") from error
    if array.size != 1:
        raise AssertionError(f"{what} should be one number, got an array of shape {array.shape}: g = η ε + θᵀ φ̂ "
                             "+ η log of the mean over the samples of exp((R_j − θᵀ φ_j) / η)")
    return array.reshape(())


def _compare_dual(student: Callable, eta, theta, rewards, features, epsilon, label: str) -> None:
    params = np.concatenate([[eta], theta])
    result = call_student(student, params, rewards, features, epsilon, what="creps_dual")
    value, grad = unpack(result, 2, "creps_dual (value, grad)")
    g, d_eta, d_theta = creps.creps_dual(eta, theta, rewards, features, epsilon)
    assert_close(_one_number(value, label), g, rtol=1e-6, atol=1e-8, what=f"{label}: the dual value g(η, θ)")
    grad = assert_shape(grad, params.shape, f"{label}: the gradient [∂g/∂η, ∂g/∂θ]")
    assert_close(grad[0], d_eta, rtol=1e-6, atol=1e-8, what=f"{label}: ∂g/∂η")
    assert_close(grad[1:], d_theta, rtol=1e-6, atol=1e-8, what=f"{label}: ∂g/∂θ")


@check
def check_creps_dual(student: Callable | None = None, seed: int | None = None, n_cases: int = 4) -> None:
    """Check ``creps_dual(params, rewards, features, epsilon) -> (value, grad)``.

    params: (1 + k,) = [η, θ]; rewards: (Q,); features: (Q, k); epsilon: the KL bound in nats. value: g(η, θ);
    grad: (1 + k,) = [∂g/∂η, ∂g/∂θ]. Compared with the package on ``n_cases`` seeded random problems.
    """
    if not isinstance(n_cases, int) or n_cases < 1:
        raise ValueError(f"n_cases must be an integer >= 1, got {n_cases!r}")
    student = lookup(student, "creps_dual", (creps.creps_dual,))
    for case in range(n_cases):
        eta, theta, rewards, features, epsilon = _dual_case(check_rng(seed, 700 + case))
        _compare_dual(student, eta, theta, rewards, features, epsilon, f"case {case + 1}")
    passed(f"creps_dual matches the package on {n_cases} random problems")


@check
def check_creps_dual_stable(student: Callable | None = None, seed: int | None = None) -> None:
    """Check that ``creps_dual`` stays finite for a small η and large rewards (it needs the log-sum-exp shift)."""
    student = lookup(student, "creps_dual", (creps.creps_dual,))
    eta, theta, rewards, features, epsilon = _dual_case(check_rng(seed, 710), eta_range=(1e-3, 2e-3),
                                                        reward_scale=50.0)
    params = np.concatenate([[eta], theta])
    value, grad = unpack(call_student(student, params, rewards, features, epsilon, what="creps_dual"), 2,
                         "creps_dual (value, grad)")
    numbers = (_one_number(value, "small η"), assert_shape(grad, params.shape, "small η: the gradient [∂g/∂η, ∂g/∂θ]"))
    if not all(np.all(np.isfinite(x)) for x in numbers):
        raise AssertionError(
            "creps_dual returned NaN or inf with η = 0.001 and rewards of size 50. Either exp(R/η) overflowed "
            "(subtract the largest exponent before exponentiating: log Σ exp(z) = z_max + log Σ exp(z − z_max)), "
            "or a weight p_j underflowed to exactly 0 and p_j log(Q p_j) became 0 · (−inf) = NaN (its limit "
            "is 0: leave such terms out, or write Σ p_j log(Q p_j) as Σ p_j z_j − log mean exp(z))."
        )
    _compare_dual(student, eta, theta, rewards, features, epsilon, "small η")
    passed("creps_dual is stable for small η")


def _ridge_hint(a, A, contexts, omegas, weights, ridge: float, a_ref, A_ref) -> str:
    """A hint when (a, A) is what one of two misplaced ridges gives and differs from the answer (a_ref, A_ref):
    the ridge on the covariances with the 1/(1 − Σp²) correction, or the ridge on the offset as well."""
    if ridge == 0:
        return ""
    try:
        a, A = as_floats(a), as_floats(A)
    except (TypeError, ValueError):
        return ""
    if a.shape != np.shape(a_ref) or A.shape != np.shape(A_ref):
        return ""
    mean_s, mean_w = weights @ contexts, weights @ omegas
    correction = 1.0 - float(weights @ weights)
    ds, dw = contexts - mean_s, omegas - mean_w
    cov_ss = (ds * weights[:, None]).T @ ds / correction + ridge * np.eye(contexts.shape[1])
    cov_ws = (dw * weights[:, None]).T @ ds / correction
    corrected_A = np.linalg.solve(cov_ss, cov_ws.T).T
    design = np.hstack([np.ones((len(contexts), 1)), contexts])
    everything = np.linalg.solve(design.T @ (weights[:, None] * design) + ridge * np.eye(design.shape[1]),
                                 design.T @ (weights[:, None] * omegas))
    mistakes = (
        (mean_w - corrected_A @ mean_s, corrected_A,
         ". Hint: the ridge is added to Σ_j p_j (s_j − s̄)(s_j − s̄)ᵀ, the weighted covariance without the "
         "1/(1 − Σ p²) correction (which np.cov(..., aweights=...) applies); the correction belongs to Σ only"),
        (everything[0], everything[1:].T,
         ". Hint: your ridge shrinks the offset a too (it is added to the column of ones as well); it acts on the "
         "gain A only, so that a = ω̄ − A s̄ stays unshrunk"),
    )

    def close(x, y) -> bool:
        return np.allclose(x, y, rtol=1e-6, atol=1e-8)

    for wrong_a, wrong_A, hint in mistakes:
        if close(a, wrong_a) and close(A, wrong_A) and not (close(wrong_a, a_ref) and close(wrong_A, A_ref)):
            return hint
    return ""


@check
def check_weighted_ml(student: Callable | None = None, seed: int | None = None) -> None:
    """Check ``weighted_ml(contexts, omegas, weights, ridge) -> (a, A, Sigma)``.

    contexts: (Q, d_s); omegas: (Q, d_ω); weights: (Q,) summing to one; ridge ≥ 0 on A only. a: (d_ω,),
    A: (d_ω, d_s), Sigma: (d_ω, d_ω) the weighted residual covariance with the 1 / (1 − Σ p²) correction.
    """
    student = lookup(student, "weighted_ml", (creps.weighted_ml, creps.creps_update))
    cases = [(1, 3, 1e-6), (2, 2, 0.0), (1, 4, 0.05)]
    for case, (d_s, d_w, ridge) in enumerate(cases):
        rng = check_rng(seed, 720 + case)
        q = int(rng.integers(30, 80))
        contexts = rng.uniform(0.1, 1.0, size=(q, d_s))
        A_true = rng.normal(size=(d_w, d_s))
        omegas = rng.normal(size=d_w) + contexts @ A_true.T + 0.3 * rng.normal(size=(q, d_w))
        weights = rng.dirichlet(np.full(q, 0.5))
        result = call_student(student, contexts, omegas, weights, ridge, what="weighted_ml")
        a, A, Sigma = unpack(result, 3, "weighted_ml (a, A, Sigma)")
        a_ref, A_ref, Sigma_ref = creps.weighted_ml(contexts, omegas, weights, ridge)
        label = f"case {case + 1} (d_s={d_s}, d_ω={d_w}, ridge={ridge})"
        # The gain first: a wrong A makes the offset a = ω̄ − A s̄ wrong too. A small ridge may leave a wrongly
        # placed ridge's A within the tolerance and show only in a, so each comparison gets the ridge's hint.
        try:
            assert_close(A, A_ref, rtol=1e-6, atol=1e-8, what=f"{label}: the gain A")
            assert_close(a, a_ref, rtol=1e-6, atol=1e-8, what=f"{label}: the offset a")
            assert_close(Sigma, Sigma_ref, rtol=1e-6, atol=1e-8, what=f"{label}: the covariance Σ")
        except AssertionError as error:
            hint = _ridge_hint(a, A, contexts, omegas, weights, ridge, a_ref, A_ref)
            raise AssertionError(f"{error}{hint}") from None
    passed(f"weighted_ml matches the package on {len(cases)} random problems")


@check
def check_weighted_ml_uniform(student: Callable | None = None, seed: int | None = None) -> None:
    """With equal weights and no ridge, ``weighted_ml`` must be ordinary least squares and the sample covariance
    of the residuals (divided by Q − 1): the fit a statistics course would give."""
    student = lookup(student, "weighted_ml", (creps.weighted_ml, creps.creps_update))
    rng = check_rng(seed, 730)
    q = 40
    contexts = rng.uniform(0.1, 1.0, size=(q, 1))
    omegas = np.hstack([2.0 + 3.0 * contexts, -1.0 + 0.5 * contexts]) + 0.1 * rng.normal(size=(q, 2))
    weights = np.full(q, 1.0 / q)
    a, A, Sigma = unpack(call_student(student, contexts, omegas, weights, 0.0, what="weighted_ml"), 3,
                         "weighted_ml (a, A, Sigma)")
    design = np.hstack([np.ones((q, 1)), contexts])
    coef = np.linalg.lstsq(design, omegas, rcond=None)[0]
    residuals = omegas - design @ coef
    assert_close(a, coef[0], rtol=1e-6, atol=1e-8, what="equal weights: a (ordinary least squares)")
    assert_close(A, coef[1:].T, rtol=1e-6, atol=1e-8, what="equal weights: A (ordinary least squares)")
    assert_close(Sigma, residuals.T @ residuals / (q - 1), rtol=1e-6, atol=1e-8,
                 what="equal weights: Σ (sample covariance of the residuals)")
    passed("weighted_ml reduces to least squares for equal weights")
