"""The checks of chapters 5-7 accept correct answers (written here independently) and reject typical mistakes."""

import types
from itertools import combinations

import numpy as np
import pytest
from scipy.special import log_ndtr
from scipy.stats import norm

from handover_tutorial.exercises import ch05, ch06, ch07

# --- chapter 5 ------------------------------------------------------------------------------------------------


def implied_preferences(ratings, min_gap):
    pairs = []
    for a, b in combinations(ratings, 2):
        if a.episode_id != b.episode_id and abs(a.value - b.value) >= min_gap:
            pairs.append((a.episode_id, b.episode_id) if a.value > b.value else (b.episode_id, a.episode_id))
    return pairs


def test_ch05_accepts_a_correct_answer():
    ch05.check_implied_preferences(implied_preferences, n_cases=6)


def test_ch05_names_repeats_that_were_dropped():
    def without_repeats(ratings, min_gap):
        return sorted(set(implied_preferences(ratings, min_gap)))

    with pytest.raises(AssertionError, match=r"a pair that comes twice.*some fewer times than expected"):
        ch05.check_implied_preferences(without_repeats)


def test_ch05_rejects_an_off_by_one_gap():
    def strict(ratings, min_gap):
        return [p for p in implied_preferences(ratings, min_gap + 1)]

    with pytest.raises(AssertionError, match="missing pairs"):
        ch05.check_implied_preferences(strict, n_cases=8)


def test_ch05_rejects_pairs_of_the_same_episode():
    def careless(ratings, min_gap):
        return [(a.episode_id, b.episode_id) if a.value > b.value else (b.episode_id, a.episode_id)
                for a, b in combinations(ratings, 2) if abs(a.value - b.value) >= min_gap]

    # With the default cases too: a fixed case rates one episode twice, far enough apart to imply a pair.
    with pytest.raises(AssertionError, match="never preferred over itself"):
        ch05.check_implied_preferences(careless)


def test_ch05_rejects_episode_ids_that_are_not_integers():
    def halves(ratings, min_gap):
        return [(better + 0.5, worse) for better, worse in implied_preferences(ratings, min_gap)]

    with pytest.raises(AssertionError, match=r"episode ids are integers, got 3.5"):
        ch05.check_implied_preferences(halves)


# --- chapter 6 ------------------------------------------------------------------------------------------------


def probit_grad_hess(f, preferences, sigma_p):
    f = np.asarray(f, dtype=float)
    b, w = preferences[:, 0], preferences[:, 1]
    s = np.sqrt(2.0) * sigma_p
    z = (f[b] - f[w]) / s
    lam = np.exp(norm.logpdf(z) - log_ndtr(z))
    c = lam * (lam + z) / s**2
    grad = np.zeros_like(f)
    np.add.at(grad, b, -lam / s)
    np.add.at(grad, w, lam / s)
    hess = np.zeros((f.size, f.size))
    for i, j, ci in zip(b, w, c, strict=True):
        hess[i, i] += ci
        hess[j, j] += ci
        hess[i, j] -= ci
        hess[j, i] -= ci
    return grad, hess


def newton_step(K, f, preferences, ratings, sigma_p, sigma_r, mean):
    grad, W = probit_grad_hess(f, preferences, sigma_p)
    idx, values = ratings
    np.add.at(grad, idx, -(values - f[idx]) / sigma_r**2)
    np.add.at(W, (idx, idx), 1.0 / sigma_r**2)
    # The textbook form with K⁻¹; fine for these well-conditioned test matrices.
    H = W + np.linalg.inv(K)
    return f - np.linalg.solve(H, grad + np.linalg.solve(K, f - mean))


def test_ch06_accepts_correct_answers():
    ch06.check_probit_grad_hess(probit_grad_hess, n_cases=5)
    ch06.check_probit_far_violations(probit_grad_hess)
    ch06.check_newton_step(newton_step)


def test_ch06_names_a_sign_error():
    def flipped(f, preferences, sigma_p):
        grad, hess = probit_grad_hess(f, preferences, sigma_p)
        return -grad, hess

    with pytest.raises(AssertionError, match="wrong sign"):
        ch06.check_probit_grad_hess(flipped)


def test_ch06_rejects_a_missing_sqrt2():
    def no_sqrt2(f, preferences, sigma_p):
        return probit_grad_hess(f, preferences, sigma_p / np.sqrt(2.0))

    with pytest.raises(AssertionError, match="gradient"):
        ch06.check_probit_grad_hess(no_sqrt2)


def test_ch06_catches_the_naive_ratio_in_the_tail():
    def naive(f, preferences, sigma_p):
        f = np.asarray(f, dtype=float)
        b, w = preferences[:, 0], preferences[:, 1]
        s = np.sqrt(2.0) * sigma_p
        z = (f[b] - f[w]) / s
        with np.errstate(all="ignore"):
            lam = norm.pdf(z) / norm.cdf(z)
        grad = np.zeros_like(f)
        np.add.at(grad, b, -lam / s)
        np.add.at(grad, w, lam / s)
        return grad, probit_grad_hess(f, preferences, sigma_p)[1]

    ch06.check_probit_grad_hess(naive)  # fine for moderate margins
    with pytest.raises(AssertionError, match="NaN or inf"):
        ch06.check_probit_far_violations(naive)


def test_ch06_grades_the_newton_step_apart_from_the_gradient_exercise():
    # A notebook whose probit_grad_hess misses the √2 and whose newton_step, which calls it, is right: one
    # mistake, and only exercise 1 fails.
    def no_sqrt2(f, preferences, sigma_p):
        return probit_grad_hess(f, preferences, sigma_p / np.sqrt(2.0))

    notebook = {"np": np, "probit_grad_hess": no_sqrt2}
    step = types.FunctionType(newton_step.__code__, notebook, "newton_step")
    with pytest.raises(AssertionError, match="the gradient"):
        ch06.check_probit_grad_hess(notebook["probit_grad_hess"])
    ch06.check_newton_step(step)
    assert notebook["probit_grad_hess"] is no_sqrt2  # the student's own again after the check
    with pytest.raises(AssertionError, match="the step itself"):  # a wrong step still fails, and says where
        ch06.check_newton_step(lambda *args: 1.01 * step(*args))


def test_ch06_rejects_a_step_without_the_prior_mean():
    def forgets_mean(K, f, preferences, ratings, sigma_p, sigma_r, mean):
        return newton_step(K, f, preferences, ratings, sigma_p, sigma_r, 0.0)

    with pytest.raises(AssertionError, match="Newton step"):
        ch06.check_newton_step(forgets_mean)


def test_ch06_names_a_gradient_that_drops_repeated_indices():
    def fancy_index(f, preferences, sigma_p):
        s = np.sqrt(2.0) * sigma_p
        b, w = preferences[:, 0], preferences[:, 1]
        z = (f[b] - f[w]) / s
        ratio = np.exp(norm.logpdf(z) - log_ndtr(z))
        grad = np.zeros_like(f)
        grad[b] += -ratio / s  # a repeated index adds one preference only
        grad[w] += ratio / s
        hess = np.zeros((len(f), len(f)))
        c = ratio * (ratio + z) / s**2
        np.add.at(hess, (b, b), c)
        np.add.at(hess, (w, w), c)
        np.add.at(hess, (b, w), -c)
        np.add.at(hess, (w, b), -c)
        return grad, hess

    with pytest.raises(AssertionError, match=r"Hint: this is what `g\[idx\] \+= values` gives"):
        ch06.check_probit_grad_hess(fancy_index)


def test_ch06_names_a_hessian_that_drops_repeated_indices_and_no_other_mistake_gets_that_hint():
    def fancy_hessian(f, preferences, sigma_p):
        grad, _ = probit_grad_hess(f, preferences, sigma_p)
        s = np.sqrt(2.0) * sigma_p
        b, w = preferences[:, 0], preferences[:, 1]
        z = (f[b] - f[w]) / s
        ratio = np.exp(norm.logpdf(z) - log_ndtr(z))
        c = ratio * (ratio + z) / s**2
        hess = np.zeros((len(f), len(f)))
        hess[b, b] += c  # one preference per repeated (row, column) pair
        hess[w, w] += c
        hess[b, w] -= c
        hess[w, b] -= c
        return grad, hess

    def doubled(f, preferences, sigma_p):  # every item of the visible problems is in several preferences
        grad, hess = probit_grad_hess(f, preferences, sigma_p)
        return 2.0 * grad, hess

    with pytest.raises(AssertionError, match=r"the Hessian.*Hint: this is what `g\[idx\] \+= values` gives"):
        ch06.check_probit_grad_hess(fancy_hessian)
    with pytest.raises(AssertionError, match="the gradient") as caught:
        ch06.check_probit_grad_hess(doubled)
    assert "Hint" not in str(caught.value)


def test_ch07_names_a_ridge_added_to_the_corrected_covariance():
    def with_np_cov(contexts, omegas, weights, ridge):
        d_s = contexts.shape[1]
        cov = np.cov(np.hstack([contexts, omegas]).T, aweights=weights)
        A = np.linalg.solve(cov[:d_s, :d_s] + ridge * np.eye(d_s), cov[d_s:, :d_s].T).T
        a = weights @ omegas - A @ (weights @ contexts)
        r = omegas - a - contexts @ A.T
        return a, A, (r * weights[:, None]).T @ r / (1.0 - weights @ weights)

    with pytest.raises(AssertionError, match=r"ridge=0.05\): the gain A.*without the 1/\(1 − Σ p²\) correction"):
        ch07.check_weighted_ml(with_np_cov)
    # With seed 5 the tiny ridge of case 1 leaves that A within the tolerance, and only the offset shows it.
    with pytest.raises(AssertionError, match=r"ridge=1e-06\): the offset a.*without the 1/\(1 − Σ p²\) correction"):
        ch07.check_weighted_ml(with_np_cov, seed=5)


def test_ch07_gives_no_ridge_hint_to_an_offset_wrong_for_another_reason():
    def no_shift(contexts, omegas, weights, ridge):  # a = ω̄, forgetting − A s̄
        a, A, Sigma = weighted_ml(contexts, omegas, weights, ridge)
        return weights @ omegas, A, Sigma

    with pytest.raises(AssertionError, match="the offset a") as caught:
        ch07.check_weighted_ml(no_shift)
    assert "Hint" not in str(caught.value)


def test_ch06_counts_both_ratings_of_an_episode_rated_twice():
    def fancy_index(K, f, preferences, ratings, sigma_p, sigma_r, mean):
        grad, W = probit_grad_hess(f, preferences, sigma_p)
        idx, values = ratings
        grad[idx] += -(values - f[idx]) / sigma_r**2  # a repeated index adds one rating only
        W[idx, idx] += 1.0 / sigma_r**2
        return f - np.linalg.solve(W + np.linalg.inv(K), grad + np.linalg.solve(K, f - mean))

    with pytest.raises(AssertionError, match=r"rated twice here.*np.add.at"):
        ch06.check_newton_step(fancy_index)


def test_ch06_newton_step_is_not_fooled_by_a_step_that_changes_its_inputs():
    def in_place(K, f, preferences, ratings, sigma_p, sigma_r, mean):
        idx, values = ratings
        result = newton_step(K, f, preferences, (idx, values.copy()), sigma_p, sigma_r, mean)
        values -= f[idx]  # spoils the caller's ratings, which the check must not read afterwards
        return result

    ch06.check_newton_step(in_place)


def test_ch06_rejects_a_damped_step():
    def half_step(K, f, preferences, ratings, sigma_p, sigma_r, mean):
        return 0.5 * (f + newton_step(K, f, preferences, ratings, sigma_p, sigma_r, mean))

    with pytest.raises(AssertionError, match="Newton step"):
        ch06.check_newton_step(half_step)


# --- chapter 7 ------------------------------------------------------------------------------------------------


def creps_dual(params, rewards, features, epsilon):
    eta, theta = params[0], params[1:]
    z = (rewards - features @ theta) / eta
    m = z.max()
    lme = m + np.log(np.mean(np.exp(z - m)))
    p = np.exp(z - m) / np.exp(z - m).sum()
    value = eta * epsilon + theta @ features.mean(axis=0) + eta * lme
    d_eta = epsilon + lme - p @ z
    return value, np.concatenate([[d_eta], features.mean(axis=0) - p @ features])


def weighted_ml(contexts, omegas, weights, ridge):
    X = np.hstack([np.ones((len(contexts), 1)), contexts])
    penalty = ridge * np.eye(X.shape[1])
    penalty[0, 0] = 0.0  # the offset is not shrunk
    coef = np.linalg.solve(X.T @ (weights[:, None] * X) + penalty, X.T @ (weights[:, None] * omegas))
    r = omegas - X @ coef
    return coef[0], coef[1:].T, (weights[:, None] * r).T @ r / (1.0 - weights @ weights)


def test_ch07_accepts_correct_answers():
    ch07.check_creps_dual(creps_dual, n_cases=6)
    ch07.check_creps_dual_stable(creps_dual)
    ch07.check_weighted_ml(weighted_ml)
    ch07.check_weighted_ml_uniform(weighted_ml)


def test_ch07_catches_an_overflowing_dual():
    def naive(params, rewards, features, epsilon):
        eta, theta = params[0], params[1:]
        with np.errstate(all="ignore"):
            e = np.exp((rewards - features @ theta) / eta)
            p = e / e.sum()
            value = eta * epsilon + theta @ features.mean(axis=0) + eta * np.log(e.mean())
            d_eta = epsilon + np.log(e.mean()) - p @ ((rewards - features @ theta) / eta)
        return value, np.concatenate([[d_eta], features.mean(axis=0) - p @ features])

    ch07.check_creps_dual(naive)  # fine for moderate η
    with pytest.raises(AssertionError, match="overflowed"):
        ch07.check_creps_dual_stable(naive)


def test_ch07_a_weight_that_underflows_is_named_and_its_warning_does_not_reach_stderr(capsys):
    def textbook_kl(params, rewards, features, epsilon):  # ∂g/∂η = ε − KL, with the KL as the chapter writes it
        value, grad = creps_dual(params, rewards, features, epsilon)
        z = (rewards - features @ params[1:]) / params[0]
        p = np.exp(z - z.max()) / np.exp(z - z.max()).sum()
        grad[0] = epsilon - np.sum(p * np.log(len(p) * p))  # 0 · log 0 = NaN for a weight that underflowed
        return value, grad

    ch07.check_creps_dual(textbook_kl)
    with pytest.raises(AssertionError, match=r"underflowed to exactly 0"):
        ch07.check_creps_dual_stable(textbook_kl)
    out, err = capsys.readouterr()
    assert err == "" and "note: creps_dual warned: RuntimeWarning: divide by zero" in out


def test_ch07_rejects_a_gradient_without_the_baseline_term():
    def no_phi_bar(params, rewards, features, epsilon):
        value, grad = creps_dual(params, rewards, features, epsilon)
        grad[1:] += -features.mean(axis=0)
        return value, grad

    with pytest.raises(AssertionError, match="∂g/∂θ"):
        ch07.check_creps_dual(no_phi_bar)


@pytest.mark.parametrize("check", ["check_creps_dual", "check_creps_dual_stable"])
def test_ch07_names_a_dual_value_that_is_not_one_number(check):
    def per_sample(params, rewards, features, epsilon):  # θᵀ φ_j for every sample, not g
        return features @ params[1:], creps_dual(params, rewards, features, epsilon)[1]

    def no_value(params, rewards, features, epsilon):
        return None, creps_dual(params, rewards, features, epsilon)[1]

    def ragged_gradient(params, rewards, features, epsilon):
        value, grad = creps_dual(params, rewards, features, epsilon)
        return value, (grad[0], grad[1:])

    with pytest.raises(AssertionError, match=r"the dual value g\(η, θ\) should be one number, got an array of shape"):
        getattr(ch07, check)(per_sample)
    with pytest.raises(AssertionError, match="returned None for it"):
        getattr(ch07, check)(no_value)
    with pytest.raises(AssertionError, match=r"the gradient \[∂g/∂η, ∂g/∂θ\]: expected an array of shape \(3,\)"):
        getattr(ch07, check)(ragged_gradient)


def test_ch07_rejects_a_biased_covariance():
    def biased(contexts, omegas, weights, ridge):
        a, A, Sigma = weighted_ml(contexts, omegas, weights, ridge)
        return a, A, Sigma * (1.0 - weights @ weights)

    with pytest.raises(AssertionError, match="covariance"):
        ch07.check_weighted_ml(biased)


def test_ch07_rejects_a_ridge_on_the_offset():
    def shrinks_offset(contexts, omegas, weights, ridge):
        X = np.hstack([np.ones((len(contexts), 1)), contexts])
        coef = np.linalg.solve(X.T @ (weights[:, None] * X) + ridge * np.eye(X.shape[1]),
                               X.T @ (weights[:, None] * omegas))
        r = omegas - X @ coef
        return coef[0], coef[1:].T, (weights[:, None] * r).T @ r / (1.0 - weights @ weights)

    with pytest.raises(AssertionError, match="your ridge shrinks the offset a too"):
        ch07.check_weighted_ml(shrinks_offset)


def test_checks_find_the_function_by_name_in_the_caller():
    # The notebook calls ch07.check_creps_dual() without arguments: the function is found in its globals.
    ch07.check_creps_dual()
    ch07.check_weighted_ml()


@pytest.mark.parametrize("check", [ch05.check_implied_preferences, ch06.check_probit_grad_hess,
                                   ch06.check_newton_step, ch07.check_creps_dual])
def test_checks_reject_a_bad_number_of_cases(check):
    with pytest.raises(ValueError, match="n_cases"):
        check(lambda *a: None, n_cases=0)


def test_ch06_a_gradient_built_from_the_packages_per_preference_pieces_is_the_students_own():
    # probit.probit_curvature gives λ and h per preference (chapter 6 shows it before the exercise): putting
    # them together into the gradient and the Hessian is the exercise, so it is not refused.
    from handover_tutorial.learn import probit

    def from_pieces(f, preferences, sigma_p):
        s = np.sqrt(2.0) * sigma_p
        b, w = preferences[:, 0], preferences[:, 1]
        lam, h, _ = probit.probit_curvature((f[b] - f[w]) / s)
        grad = np.zeros_like(f)
        np.add.at(grad, b, -lam / s)
        np.add.at(grad, w, lam / s)
        hess = np.zeros((len(f), len(f)))
        for rows, cols, sign in ((b, b, 1), (w, w, 1), (b, w, -1), (w, b, -1)):
            np.add.at(hess, (rows, cols), sign * h / s**2)
        return grad, hess

    ch06.check_probit_grad_hess(from_pieces)
    ch06.check_probit_far_violations(from_pieces)


def test_ch06_a_newton_step_from_the_packages_whole_objective_is_refused():
    from handover_tutorial.learn import laplace

    def from_the_package(K, f, preferences, ratings, sigma_p, sigma_r, mean):
        _, grad, hess = laplace.neg_log_posterior(f, K, preferences, ratings, sigma_p, sigma_r, mean)
        return f - np.linalg.solve(hess, grad)

    with pytest.raises(AssertionError, match="learn.laplace.neg_log_posterior"):
        ch06.check_newton_step(from_the_package)


def test_ch07_a_dual_value_with_a_large_imaginary_part_is_refused():
    def complex_value(params, rewards, features, epsilon):
        value, grad = creps_dual(params, rewards, features, epsilon)
        return value + 1j * abs(value), grad

    with pytest.raises(AssertionError, match=r"the dual value g\(η, θ\): is complex"):
        ch07.check_creps_dual(complex_value)
