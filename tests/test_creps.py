"""C-REPS: the dual, the sample weights, the weighted maximum-likelihood update, and learning (chapter 7)."""

import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from handover_tutorial import params
from handover_tutorial.learn.creps import (
    MAX_ETA,
    creps_dual,
    creps_update,
    kl_to_uniform,
    linear_features,
    sample_weights,
    solve_dual,
    standardise_rewards,
    weighted_ml,
)
from handover_tutorial.learn.policy import LinearGaussianPolicy


def _unit_policy(d_omega=2):
    return LinearGaussianPolicy(np.zeros(d_omega), np.zeros((d_omega, 1)), np.eye(d_omega))


def _samples(shape, q=300, seed=0):
    """Contexts (Q,), parameters (Q, 2) and rewards (Q,) of one named reward shape."""
    rng = np.random.default_rng(seed)
    s = rng.uniform(0.1, 1.0, q)
    w = rng.normal(size=(q, 2))
    rewards = {
        "linear": w[:, 0],
        "quadratic": -np.sum(w**2, axis=1),
        "heavy_tailed": rng.standard_cauchy(q),
        "contextual": -((w[:, 0] - 3.0 * s) ** 2) + 5.0 * s,
    }[shape]
    return s, w, rewards


@pytest.mark.parametrize("shape", ["linear", "quadratic", "heavy_tailed", "contextual"])
@pytest.mark.parametrize("epsilon", [0.1, 0.75, 2.0])
def test_weights_spend_exactly_the_kl_bound(shape, epsilon):
    s, w, rewards = _samples(shape)
    _, diag = creps_update(_unit_policy(), s, w, rewards, epsilon)
    assert diag.eta > 1e-3  # the η bound is not active, so the KL bound must be
    assert diag.success
    assert diag.kl == pytest.approx(epsilon, rel=0.01)
    p = diag.weights  # the KL and the effective sample size from their definitions, not from the package
    assert diag.kl == pytest.approx(float(np.sum(p * np.log(len(p) * p))), rel=1e-9)
    assert diag.effective_sample_size == pytest.approx(1.0 / float(np.sum(p**2)), rel=1e-9)


def test_weights_keep_the_mean_of_the_context_features():
    # The θ part of the dual: the reweighted samples must not change the context distribution's feature means.
    s, w, _ = _samples("linear")
    rewards = w[:, 0] + 3.0 * s  # faster contexts simply pay more: a weighting must not favour them
    _, diag = creps_update(_unit_policy(), s, w, rewards, 0.75)
    phi = linear_features(s[:, None])
    np.testing.assert_allclose(diag.weights @ phi, phi.mean(axis=0), atol=1e-5)
    # ...whereas plain REPS weights (no baseline on s) would shift the mean speed towards the rewarding ones.
    _, plain = creps_update(_unit_policy(), s, w, rewards, 0.75, features=lambda c: np.ones((len(c), 1)))
    assert plain.weights @ s > s.mean() + 0.05


def test_analytic_dual_gradient_matches_finite_differences():
    s, _, rewards = _samples("contextual", q=50, seed=4)
    r, _ = standardise_rewards(rewards)
    phi = linear_features(s[:, None])
    rng = np.random.default_rng(0)
    for _ in range(5):
        eta = float(rng.uniform(0.2, 3.0))
        theta = rng.normal(size=2)
        _, d_eta, d_theta = creps_dual(eta, theta, r, phi, 0.75)

        def g(e, t):
            return creps_dual(e, t, r, phi, 0.75)[0]

        h = 1e-6
        fd_eta = (g(eta + h, theta) - g(eta - h, theta)) / (2 * h)
        fd_theta = [(g(eta, theta + h * e) - g(eta, theta - h * e)) / (2 * h) for e in np.eye(2)]
        assert d_eta == pytest.approx(fd_eta, rel=1e-6, abs=1e-8)
        np.testing.assert_allclose(d_theta, fd_theta, rtol=1e-6, atol=1e-8)


def test_dual_is_finite_for_tiny_eta():
    # Without the log-sum-exp shift exp(R / η) overflows long before η = 1e-6.
    r, _ = standardise_rewards(np.array([0.0, 1.0, 2.0, 50.0]))
    g, d_eta, d_theta = creps_dual(1e-6, np.zeros(1), r, np.ones((4, 1)), 0.5)
    assert np.isfinite(g) and np.isfinite(d_eta) and np.all(np.isfinite(d_theta))


def test_huge_epsilon_puts_the_weight_on_the_best_sample():
    s, w, rewards = _samples("quadratic", q=200, seed=2)
    constant_baseline = lambda c: np.ones((len(c), 1))  # noqa: E731 - plain REPS: nothing ties the context
    new, diag = creps_update(_unit_policy(), s, w, rewards, 50.0, features=constant_baseline)
    assert int(np.argmax(diag.weights)) == int(np.argmax(rewards))
    assert diag.weights.max() > 0.99
    assert diag.effective_sample_size < 1.05
    # All weight on one sample: the mean jumps there, and Σ is floored instead of collapsing: no direction
    # keeps less than cov_floor (1e-6) of the old policy's variance, and the smallest sits at that floor.
    np.testing.assert_allclose(new.mean(s[np.argmax(rewards)])[0], w[np.argmax(rewards)], atol=1e-2)
    old_std = np.sqrt(np.diag(_unit_policy().Sigma))
    scaled = np.linalg.eigvalsh(new.Sigma / np.outer(old_std, old_std))
    assert scaled.min() == pytest.approx(1e-6, rel=1e-6)


def test_a_baseline_that_fits_every_reward_leaves_the_weights_uniform():
    # Two samples and the baseline [1, s]: V(s) fits both rewards exactly, the dual is flat in η, and the
    # search ran η up to an overflow (a ValueError for η = inf) in about one case in a hundred.
    pol = LinearGaussianPolicy.initial()
    contexts = np.array([0.6153851114812539, 0.7870983074886834])
    omegas = pol.sample(contexts[:, None], 0)
    new, diag = creps_update(pol, contexts, omegas, np.array([7.52, 7.95]), 0.75)
    assert np.isfinite(diag.eta) and diag.eta <= MAX_ETA
    np.testing.assert_allclose(diag.weights, [0.5, 0.5], atol=1e-5)
    rng = np.random.default_rng(3)
    for _ in range(300):
        contexts = rng.uniform(0.1, 1.0, size=2)
        _, diag = creps_update(pol, contexts, pol.sample(contexts[:, None], rng), rng.uniform(1, 10, size=2), 0.75)
        assert np.isfinite(diag.eta) and abs(diag.kl) < 1e-6


def test_tiny_epsilon_keeps_the_weights_nearly_uniform():
    s, w, rewards = _samples("heavy_tailed", q=200, seed=3)
    _, diag = creps_update(_unit_policy(), s, w, rewards, 1e-5)
    assert diag.effective_sample_size > 0.99 * len(s)
    np.testing.assert_allclose(diag.weights, 1.0 / len(s), rtol=0.05)


def test_rewards_are_standardised_so_their_scale_does_not_matter():
    s, w, rewards = _samples("contextual")
    _, base = creps_update(_unit_policy(), s, w, rewards, 0.75)
    _, scaled = creps_update(_unit_policy(), s, w, 250.0 * rewards - 7.0, 0.75)
    np.testing.assert_allclose(scaled.weights, base.weights, rtol=1e-5, atol=1e-9)


def test_the_dual_itself_does_not_see_the_rewards_scale_or_offset():
    # g(cη, cθ; cR + b) = c g(η, θ; R) up to the shift that θ's constant feature takes up: the same weights and
    # KL, with η scaled by c. Standardising only gives min_eta and the optimiser's start a fixed meaning.
    s, _, rewards = _samples("contextual")
    features = linear_features(s[:, None])
    r, _ = standardise_rewards(rewards)
    eta, theta, _ = solve_dual(r, features, 0.75)
    weights = sample_weights(eta, theta, r, features)
    for c, b in ((10.0, 5.0), (0.1, -2.0)):
        moved = c * r + b
        eta_c, theta_c, _ = solve_dual(moved, features, 0.75)
        np.testing.assert_allclose(sample_weights(eta_c, theta_c, moved, features), weights, rtol=1e-4, atol=1e-9)
        assert eta_c == pytest.approx(c * eta, rel=1e-3)


def test_constant_rewards_give_uniform_weights_and_say_so():
    s, w, _ = _samples("linear", q=40)
    _, diag = creps_update(_unit_policy(), s, w, np.full(40, 3.0), 0.75)
    np.testing.assert_array_equal(diag.weights, np.full(40, 1 / 40))
    assert diag.kl == 0.0 and diag.effective_sample_size == pytest.approx(40)
    assert "constant" in diag.message


def test_uniform_weights_give_ordinary_least_squares():
    rng = np.random.default_rng(7)
    q = 60
    s = rng.uniform(0.1, 1.0, (q, 1))
    omegas = 2.0 + s @ np.array([[1.0, -4.0, 0.5]]) + rng.normal(scale=0.3, size=(q, 3))
    X = linear_features(s)
    coef = np.linalg.lstsq(X, omegas, rcond=None)[0]
    residuals = omegas - X @ coef
    a, A, Sigma = weighted_ml(s, omegas, np.full(q, 1 / q), ridge=0.0)
    np.testing.assert_allclose(a, coef[0], rtol=1e-10)
    np.testing.assert_allclose(A, coef[1:].T, rtol=1e-10)
    # The weighting correction 1/(1 − Σp²) turns 1/Q into 1/(Q − 1) for uniform weights. It would be unbiased
    # about a weighted mean; residuals of a fit of 1 + d_s coefficients would need 1/(Q − 2) here, which at the
    # loop's Q = 500 differs by 0.2%.
    np.testing.assert_allclose(Sigma, residuals.T @ residuals / (q - 1), rtol=1e-10)
    # Through the whole update: a constant reward carries no preference, so the update is that same fit.
    pol = LinearGaussianPolicy(np.zeros(3), np.zeros((3, 1)), np.eye(3))
    new, _ = creps_update(pol, s, omegas, np.zeros(q), ridge=0.0)
    np.testing.assert_allclose(new.a, coef[0], rtol=1e-10)
    np.testing.assert_allclose(new.A, coef[1:].T, rtol=1e-10)


def test_ridge_shrinks_the_context_gain_only():
    s, w, _ = _samples("linear", q=100)
    omegas = 1.0 + 2.0 * s[:, None] + 0.1 * w
    p = np.full(100, 0.01)
    _, A0, _ = weighted_ml(s[:, None], omegas, p, ridge=0.0)
    a1, A1, _ = weighted_ml(s[:, None], omegas, p, ridge=10.0)
    assert np.all(np.abs(A1) < 0.1 * np.abs(A0))
    # With A shrunk to ~0 the unpenalised offset moves to the weighted mean of ω.
    np.testing.assert_allclose(a1 + A1 @ [s.mean()], omegas.mean(axis=0), atol=1e-9)


def _contextual_quadratic_run(seed, n_updates=40, q=300, epsilon=0.75):
    a_star0 = np.array([1.0, -2.0, 0.5])
    A_star = np.array([[2.0], [1.0], [-3.0]])
    W = np.diag([1.0, 2.0, 0.5])
    rng = np.random.default_rng(seed)
    pol = LinearGaussianPolicy(np.zeros(3), np.zeros((3, 1)), 4.0 * np.eye(3))
    history = []
    for _ in range(n_updates):
        s = rng.uniform(0.1, 1.0, q)
        omegas = pol.sample(s, rng)
        diff = omegas - (a_star0 + s[:, None] @ A_star.T)
        rewards = -np.einsum("qi,ij,qj->q", diff, W, diff)
        pol, diag = creps_update(pol, s, omegas, rewards, epsilon)
        history.append((pol, diag, rewards.mean()))
    return pol, history, (a_star0, A_star)


def test_learns_a_known_linear_optimum_on_a_contextual_quadratic():
    pol, history, (a_star0, A_star) = _contextual_quadratic_run(seed=11)
    grid = np.linspace(0.1, 1.0, 10)
    target = a_star0 + grid[:, None] @ A_star.T
    start_error = np.max(np.abs(np.zeros(3) - target))
    error = np.max(np.abs(pol.mean(grid) - target))
    assert start_error > 2.0
    assert error < 0.02  # within 1% of the initial error, everywhere on the grid of speeds
    # Every update kept Σ positive definite and spent the KL bound; the reward went up.
    for p, diag, _ in history:
        assert np.linalg.eigvalsh(p.Sigma)[0] > 0
        assert diag.success
    assert history[-1][2] > 100 * history[0][2]  # rewards are negative: closer to 0 is better


def test_same_seed_gives_the_same_learning_run():
    pol1, hist1, _ = _contextual_quadratic_run(seed=5, n_updates=5, q=100)
    pol2, hist2, _ = _contextual_quadratic_run(seed=5, n_updates=5, q=100)
    pol3, _, _ = _contextual_quadratic_run(seed=6, n_updates=5, q=100)
    assert pol1.to_dict() == pol2.to_dict()
    np.testing.assert_array_equal(hist1[-1][1].weights, hist2[-1][1].weights)
    assert pol1.to_dict() != pol3.to_dict()


def test_handover_update_keeps_the_safe_bounds():
    pol = LinearGaussianPolicy.initial()
    rng = np.random.default_rng(0)
    s = rng.uniform(params.SPEED_MIN, params.SPEED_MAX, 200)
    omegas = pol.sample(s, rng)
    # A made-up preference: softer rotation and a steeper grip slope at higher speeds are better.
    rewards = -omegas[:, 0] + s * omegas[:, 4]
    new, diag = creps_update(pol, s, omegas, rewards)
    assert diag.kl == pytest.approx(0.75, rel=0.01)
    assert new.A.shape == (7, 1)
    assert new.mean(0.5)[0, 0] < pol.mean(0.5)[0, 0]
    np.testing.assert_array_equal(new.lower, params.LOWER)
    x = new.sample(s, rng)
    assert np.all(x >= params.LOWER) and np.all(x <= params.UPPER)
    assert np.all(x[:, params.NAMES.index("d_min")] < x[:, params.NAMES.index("d_max")])


@pytest.mark.parametrize(
    ("change", "words"),
    [
        ({"rewards": np.r_[np.zeros(9), np.nan]}, r"rewards must be finite; rewards\[9\] = nan"),
        ({"rewards": np.zeros(9)}, r"rewards must have shape \(Q,\) = \(10,\)"),
        ({"omegas": np.zeros((10, 3))}, r"omegas must have shape \(Q, d_ω\) = \(10, 2\)"),
        ({"contexts": np.zeros((10, 2))}, r"contexts must have shape \(N, 1\)"),
        ({"epsilon": 0.0}, r"epsilon = 0.0 is outside the allowed range \(0, inf\)"),
        ({"epsilon": -1.0}, r"epsilon = -1.0 is outside"),
        ({"epsilon": np.nan}, r"epsilon = nan is outside"),
        ({"min_eta": 0.0}, r"min_eta = 0.0 is outside"),
        ({"ridge": -1e-3}, r"ridge = -0.001 is outside the allowed range \[0, inf\)"),
        ({"features": lambda c: np.ones((3, 1))}, r"features must return shape \(Q, k\) = \(10, k\)"),
    ],
)
def test_invalid_input_is_rejected(change, words):
    s, w, rewards = _samples("linear", q=10)
    args = {"contexts": s, "omegas": w, "rewards": rewards, "epsilon": 0.75} | change
    extra = {key: args.pop(key) for key in ("min_eta", "ridge", "features") if key in args}
    with pytest.raises(ValueError, match=words):
        creps_update(_unit_policy(), args["contexts"], args["omegas"], args["rewards"], args["epsilon"],
                     **extra)


@settings(max_examples=60, deadline=None)
@given(
    rewards=arrays(np.float64, st.integers(2, 60), elements=st.floats(-1e6, 1e6, allow_subnormal=False)),
    epsilon=st.floats(0.01, 5.0),
    seed=st.integers(0, 2**16),
)
def test_weights_are_a_distribution_within_the_kl_bound(rewards, epsilon, seed):
    q = rewards.size
    rng = np.random.default_rng(seed)
    s = rng.uniform(0.1, 1.0, q)
    omegas = rng.normal(size=(q, 2))
    new, diag = creps_update(_unit_policy(), s, omegas, rewards, epsilon)
    assert np.all(diag.weights >= 0)
    assert diag.weights.sum() == pytest.approx(1.0, abs=1e-12)
    assert diag.kl <= epsilon * 1.001 + 1e-9
    assert np.linalg.eigvalsh(new.Sigma)[0] > 0


def test_learning_code_needs_no_simulator():
    # learn/ works on arrays: importing the policy and C-REPS must not pull in PyBullet or the simulator.
    code = ("import sys, handover_tutorial.learn.policy, handover_tutorial.learn.creps; "
            "print(sorted(m for m in sys.modules if m.startswith(('pybullet', 'handover_tutorial.sim', "
            "'ipywidgets'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_kl_to_uniform_from_its_definition_with_zero_weights():
    assert kl_to_uniform(np.full(4, 0.25)) == 0.0  # uniform weights spend nothing
    assert kl_to_uniform(np.array([1.0, 0.0, 0.0, 0.0])) == pytest.approx(np.log(4.0), rel=1e-12)  # 0 log 0 = 0
    p = np.array([0.5, 0.3, 0.2, 0.0])
    assert kl_to_uniform(p) == pytest.approx(sum(w * np.log(4 * w) for w in p[:3]), rel=1e-12)


def test_the_dual_and_the_weighted_fit_refuse_what_they_cannot_mean():
    s, w, rewards = _samples("quadratic", q=50, seed=5)
    phi = linear_features(s[:, None])
    with pytest.raises(ValueError, match="eta = 0.0 and epsilon = 0.75 must both be finite and > 0"):
        creps_dual(0.0, np.zeros(2), rewards, phi, 0.75)
    with pytest.raises(ValueError, match=r"theta \(k,\); got shapes \(50,\), \(50, 2\) and \(3,\)"):
        creps_dual(1.0, np.zeros(3), rewards, phi, 0.75)
    with pytest.raises(ValueError, match="weights must be finite, nonnegative and sum to one"):
        weighted_ml(s[:, None], w, np.ones(50))  # not normalised: Σ would come out 50 times too large
    with pytest.raises(ValueError, match=r"weights \(Q,\) for the same Q"):
        weighted_ml(s, w, np.full(50, 0.02))  # contexts (Q,) instead of (Q, 1)
