"""Checks for the exercises of chapter 6 (the GP latent reward): the probit likelihood's gradient and Hessian,
and one Newton step on the negative log posterior.

The student's functions are compared with :func:`handover_tutorial.learn.laplace.log_likelihood`,
:func:`handover_tutorial.learn.laplace.neg_log_posterior` and :func:`handover_tutorial.learn.laplace.laplace_map`
on inputs drawn here, not on the notebook's.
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
    in_place_of,
    lookup,
    passed,
    unpack,
)
from handover_tutorial.learn import kernels, laplace, probit

#: The package's functions that give an exercise's answer whole (the gradient and the Hessian; the step from
#: them): a student's function that calls one is refused. Its pieces per preference (probit.log_cdf_and_ratio,
#: probit.probit_curvature, which chapter 6 shows) are like scipy's log_ndtr: allowed.
_ANSWERS = {"probit_grad_hess": (laplace.log_likelihood, laplace.neg_log_posterior),
            "newton_step": (laplace.laplace_map, laplace.neg_log_posterior)}

#: The rating noise handed to the package when only preferences are compared: ratings are absent, so any σ_r
#: gives the same answer.
_UNUSED_SIGMA_R = 1.0


def _preferences(rng: np.random.Generator, n_items: int, n_pairs: int) -> np.ndarray:
    first = rng.integers(n_items, size=n_pairs)
    second = (first + rng.integers(1, n_items, size=n_pairs)) % n_items  # never an item against itself
    return np.stack([first, second], axis=1)


def _problem(rng: np.random.Generator, n_items: int | None = None, with_ratings: bool = True):
    """A random 1-D feedback problem: K (E, E), f (E,), preferences (N, 2), ratings, σ_p, σ_r, mean."""
    e = int(rng.integers(6, 15)) if n_items is None else n_items
    x = np.sort(rng.uniform(0.0, 1.0, size=(e, 1)), axis=0)
    K = kernels.se_ard(x, x, float(rng.uniform(0.15, 0.5)), float(rng.uniform(1.0, 4.0))) + 1e-6 * np.eye(e)
    mean = float(rng.uniform(3.0, 7.0))
    f = mean + rng.normal(scale=1.5, size=e)
    prefs = _preferences(rng, e, int(rng.integers(e, 3 * e)))
    if with_ratings:
        idx = rng.choice(e, size=max(2, e // 3), replace=False)
        idx = np.append(idx, idx[0])  # one episode rated twice, as a person may: each rating counts
        ratings = (idx, np.clip(np.rint(mean + rng.normal(scale=2.0, size=idx.size)), 1, 10))
    else:
        ratings = None
    return K, f, prefs, ratings, float(rng.uniform(0.5, 1.5)), float(rng.uniform(0.5, 1.5)), mean


@check
def check_probit_grad_hess(student: Callable | None = None, seed: int | None = None, n_cases: int = 4) -> None:
    """Check ``probit_grad_hess(f, preferences, sigma_p) -> (grad, hess)``.

    f: (E,) latent rewards; preferences: (N, 2) integer rows (better, worse); sigma_p > 0. grad: (E,) and
    hess: (E, E), the gradient and Hessian of −Σ_i log Φ((f_b − f_w) / (√2 σ_p)) with respect to f.
    """
    if not isinstance(n_cases, int) or n_cases < 1:
        raise ValueError(f"n_cases must be an integer >= 1, got {n_cases!r}")
    student = lookup(student, "probit_grad_hess", _ANSWERS["probit_grad_hess"])
    for case in range(n_cases):
        _, f, prefs, _, sigma_p, _, _ = _problem(check_rng(seed, 600 + case), with_ratings=False)
        result = call_student(student, f, prefs, sigma_p, what="probit_grad_hess")
        grad, hess = unpack(result, 2, "probit_grad_hess (grad, hess)")
        _, loglik_grad, W = laplace.log_likelihood(f, prefs, None, sigma_p, _UNUSED_SIGMA_R)
        label = f"case {case + 1} ({len(f)} items, {len(prefs)} preferences)"
        grad = assert_shape(grad, f.shape, f"{label}: the gradient")
        if np.allclose(grad, loglik_grad, rtol=1e-6, atol=1e-9) and not np.allclose(grad, 0.0):
            raise AssertionError(f"{label}: the gradient has the wrong sign: it is the gradient of +Σ log Φ, "
                                 "the exercise asks for the negative log likelihood −Σ log Φ")
        hess = assert_shape(hess, W.shape, f"{label}: the Hessian")
        try:
            assert_close(grad, -loglik_grad, rtol=1e-6, atol=1e-9, what=f"{label}: the gradient of −Σ log Φ")
            assert_close(hess, W, rtol=1e-6, atol=1e-9, what=f"{label}: the Hessian of −Σ log Φ")
        except AssertionError as error:
            raise AssertionError(f"{error}{_repeated_index_hint(grad, hess, f, prefs, sigma_p)}") from None
    passed(f"probit_grad_hess matches the package on {n_cases} random problems")


def _repeated_index_hint(grad: np.ndarray, hess: np.ndarray, f: np.ndarray, prefs: np.ndarray,
                         sigma_p: float) -> str:
    """A hint when the gradient or the Hessian is what ``g[idx] += v`` gives: buffered fancy indexing, which
    adds one value per repeated index (the last) instead of all of them."""
    scale = np.sqrt(2.0) * sigma_p
    better, worse = prefs[:, 0], prefs[:, 1]
    ratio, curvature, _ = probit.probit_curvature((f[better] - f[worse]) / scale)
    one_per_index_grad = np.zeros_like(f)
    one_per_index_grad[better] += -ratio / scale
    one_per_index_grad[worse] += ratio / scale
    c = curvature / scale**2
    one_per_index_hess = np.zeros((len(f), len(f)))
    one_per_index_hess[better, better] += c
    one_per_index_hess[worse, worse] += c
    one_per_index_hess[better, worse] -= c
    one_per_index_hess[worse, better] -= c
    repeated = np.bincount(prefs.ravel(), minlength=len(f)).max() > 1
    if repeated and (np.allclose(grad, one_per_index_grad, rtol=1e-6, atol=1e-9)
                     or np.allclose(hess, one_per_index_hess, rtol=1e-6, atol=1e-9)):
        return (". Hint: this is what `g[idx] += values` gives, which adds one value per repeated index (items "
                "take part in several preferences); `np.add.at(g, idx, values)` adds them all (and the same for "
                "the Hessian's entries)")
    return ""


@check
def check_probit_far_violations(student: Callable | None = None) -> None:
    """A preference contradicted by a wide margin (z ≈ −42) must still give a finite, correct gradient."""
    student = lookup(student, "probit_grad_hess", _ANSWERS["probit_grad_hess"])
    f = np.array([0.0, 60.0, 1.0])
    prefs = np.array([[0, 1], [2, 0]])  # item 0 "beats" item 1 although f says the opposite by 60
    result = call_student(student, f, prefs, 1.0, what="probit_grad_hess")
    grad, hess = unpack(result, 2, "probit_grad_hess (grad, hess)")
    _, loglik_grad, W = laplace.log_likelihood(f, prefs, None, 1.0, _UNUSED_SIGMA_R)
    grad = as_floats(grad, "far violation: the gradient")
    if not np.all(np.isfinite(grad)) or not np.all(np.isfinite(as_floats(hess, "far violation: the Hessian"))):
        raise AssertionError(
            "probit_grad_hess returned NaN or inf for a strongly violated preference (z ≈ −42): compute "
            "φ(z)/Φ(z) without dividing two tiny numbers, e.g. exp(log φ(z) − log Φ(z)) with scipy.special.log_ndtr"
        )
    assert_close(grad, -loglik_grad, rtol=1e-5, atol=1e-9, what="far violation: the gradient")
    assert_close(hess, W, rtol=1e-4, atol=1e-8, what="far violation: the Hessian")
    passed("probit_grad_hess is stable for strongly violated preferences")


def _reference_step(K, f, prefs, ratings, sigma_p, sigma_r, mean) -> np.ndarray:
    _, gradient, hessian = laplace.neg_log_posterior(f, K, prefs, ratings, sigma_p, sigma_r, mean)
    return f - np.linalg.solve(hessian, gradient)


def _package_probit_grad_hess(f, preferences, sigma_p):
    """Exercise 1's answer from the package: the gradient and Hessian of −Σ log Φ."""
    _, loglik_grad, W = laplace.log_likelihood(np.asarray(f, dtype=float), np.asarray(preferences), None, sigma_p,
                                               _UNUSED_SIGMA_R)
    return -loglik_grad, W


@check
def check_newton_step(student: Callable | None = None, seed: int | None = None, n_cases: int = 3) -> None:
    """Check ``newton_step(K, f, preferences, ratings, sigma_p, sigma_r, mean) -> f_new``.

    K: (E, E) prior covariance; f: (E,) current latent rewards; preferences: (N, 2); ratings: (indices (M,),
    values (M,)); sigma_p, sigma_r > 0; mean: the prior mean m. f_new: (E,) one full Newton step (no line
    search) on J(f) = −log p(D | f) + ½ (f − m)ᵀ K⁻¹ (f − m). Also checks that repeating the step from f = m
    reaches the package's MAP estimate.
    """
    if not isinstance(n_cases, int) or n_cases < 1:
        raise ValueError(f"n_cases must be an integer >= 1, got {n_cases!r}")
    student = lookup(student, "newton_step", _ANSWERS["newton_step"])
    # The step calls probit_grad_hess by name: the package's stands in for the student's exercise 1 meanwhile.
    with in_place_of(student, "probit_grad_hess", _package_probit_grad_hess):
        _check_newton_step(student, seed, n_cases)
    passed(f"newton_step matches the package on {n_cases} random problems and converges to its MAP")


def _check_newton_step(student: Callable, seed: int | None, n_cases: int) -> None:
    for case in range(n_cases):
        K, f, prefs, ratings, sigma_p, sigma_r, mean = _problem(check_rng(seed, 650 + case))
        label = f"case {case + 1} ({len(f)} items, {len(prefs)} preferences, {len(ratings[0])} ratings)"
        f_new = assert_shape(call_student(student, K, f, prefs, ratings, sigma_p, sigma_r, mean, what="newton_step"),
                             f.shape, f"{label}: f_new")
        try:
            assert_close(f_new, _reference_step(K, f, prefs, ratings, sigma_p, sigma_r, mean),
                         rtol=1e-5, atol=1e-6, what=f"{label}: the Newton step f_new")
        except AssertionError as error:
            # Item idx[0] is rated twice (its first and last rating): `a[idx] += b` keeps only the last of them.
            one_rating = (ratings[0][1:], ratings[1][1:])
            if np.allclose(f_new, _reference_step(K, f, prefs, one_rating, sigma_p, sigma_r, mean), rtol=1e-5,
                           atol=1e-6):
                hint = (f"item {ratings[0][0]} is rated twice here and your step counts one of its ratings: each "
                        "rating adds its own term to the gradient and to W, and `a[idx] += b` adds only one per "
                        "repeated index, where `np.add.at(a, idx, b)` adds them all.")
            else:
                hint = ("this check runs your step with the package's probit gradient and Hessian in place of your "
                        "probit_grad_hess, so the difference is in the step itself: the ratings' terms, the sign of "
                        "the gradient, or the form of the step.")
            raise AssertionError(f"{error}. Hint: {hint}") from None
    K, _, prefs, ratings, sigma_p, sigma_r, mean = _problem(check_rng(seed, 660), n_items=8)
    f = np.full(len(K), mean)
    for _ in range(30):
        f = np.asarray(call_student(student, K, f, prefs, ratings, sigma_p, sigma_r, mean, what="newton_step"),
                       dtype=float)
    mode = laplace.laplace_map(K, prefs, ratings, sigma_p, sigma_r, mean).f
    assert_close(f, mode, rtol=1e-5, atol=1e-5, what="30 Newton steps from f = m: the MAP latent rewards")
