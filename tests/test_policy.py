"""The contextual Gaussian policy π(ω | s) = N(a + A s, Σ) (chapter 7)."""

import json
import re

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from handover_tutorial import params
from handover_tutorial.learn.policy import LinearGaussianPolicy


def _toy_policy(bounds=False):
    a = np.array([1.0, -2.0])
    A = np.array([[0.5], [3.0]])
    Sigma = np.array([[0.4, 0.1], [0.1, 0.9]])
    if bounds:
        return LinearGaussianPolicy(a, A, Sigma, lower=[0.0, -3.0], upper=[2.0, 0.0])
    return LinearGaussianPolicy(a, A, Sigma)


def test_initial_policy_has_the_papers_values():
    pol = LinearGaussianPolicy.initial()
    np.testing.assert_array_equal(pol.a, [2.75, 275, 450, 275, 2.5, 200, 600])
    np.testing.assert_array_equal(pol.A, np.zeros((7, 1)))
    np.testing.assert_array_equal(np.diag(pol.Sigma), np.array([0.5, 50, 75, 50, 0.5, 50, 150]) ** 2)
    assert np.count_nonzero(pol.Sigma - np.diag(np.diag(pol.Sigma))) == 0
    np.testing.assert_array_equal(pol.lower, params.LOWER)
    np.testing.assert_array_equal(pol.upper, params.UPPER)
    # A = 0: the same distribution at every hand speed.
    m = pol.mean([0.1, 1.0])
    np.testing.assert_array_equal(m[0], m[1])


def test_the_authors_initial_exploration_is_wider_around_the_same_mean():
    pol = LinearGaussianPolicy.initial("authors")
    np.testing.assert_array_equal(pol.a, LinearGaussianPolicy.initial().a)
    np.testing.assert_array_equal(np.diag(pol.Sigma), np.array([1.12, 112, 125, 112, 1.12, 50, 125]) ** 2)
    assert np.count_nonzero(pol.Sigma - np.diag(np.diag(pol.Sigma))) == 0
    # Its samples spread wider: the slope's spread is about 1.12 (clipped at 0 and 7), the paper's 0.5.
    rng = np.random.default_rng(0)
    slope = params.NAMES.index("finger_slope")
    wide = pol.sample(np.full((4000, 1), 0.5), rng)[:, slope]
    narrow = LinearGaussianPolicy.initial().sample(np.full((4000, 1), 0.5), rng)[:, slope]
    assert 1.0 < wide.std() < 1.2 and 0.45 < narrow.std() < 0.55
    with pytest.raises(ValueError, match="initial std = 'wide' is not one of paper, authors"):
        LinearGaussianPolicy.initial("wide")


def test_mean_is_affine_in_the_context_and_accepts_both_context_shapes():
    pol = _toy_policy()
    s = np.array([0.0, 0.5, 1.0])
    m = pol.mean(s)
    assert m.shape == (3, 2)
    np.testing.assert_allclose(m, pol.mean(s[:, None]))
    np.testing.assert_allclose(m[1], [1.25, -0.5])
    np.testing.assert_allclose(m[2] - m[1], m[1] - m[0])


def test_samples_match_the_gaussian_moments():
    pol = _toy_policy()
    s = np.full(20000, 0.4)
    x = pol.sample(s, np.random.default_rng(3))
    np.testing.assert_allclose(x.mean(axis=0), pol.mean(0.4)[0], atol=0.03)
    np.testing.assert_allclose(np.cov(x.T), pol.Sigma, atol=0.04)


def test_samples_are_clipped_to_the_bounds():
    pol = _toy_policy(bounds=True)
    x = pol.sample(np.linspace(0, 1, 5000), np.random.default_rng(0))
    assert np.all(x >= pol.lower) and np.all(x <= pol.upper)
    # Clipping piles samples onto the bounds, it does not redraw them.
    assert np.any(x[:, 1] == 0.0)


def test_handover_samples_respect_safe_bounds_and_keep_d_min_below_d_max():
    pol = LinearGaussianPolicy.initial()
    # A wide covariance makes d_min > d_max likely before clipping.
    wide = LinearGaussianPolicy(pol.a, pol.A, pol.Sigma * 16, pol.lower, pol.upper)
    x = wide.sample(np.random.default_rng(1).uniform(0.1, 1.0, 3000), np.random.default_rng(2))
    assert np.all(x >= params.LOWER) and np.all(x <= params.UPPER)
    i_min, i_max = params.NAMES.index("d_min"), params.NAMES.index("d_max")
    assert np.all(x[:, i_min] < x[:, i_max])
    for omega in x[:50]:
        params.validate(omega)  # every sample can be simulated


def test_sampling_is_deterministic_for_a_seed():
    pol = LinearGaussianPolicy.initial()
    s = np.linspace(0.1, 1.0, 7)
    first = pol.sample(s, np.random.default_rng(5))
    np.testing.assert_array_equal(first, pol.sample(s, np.random.default_rng(5)))
    np.testing.assert_array_equal(first, pol.sample(s, 5))
    assert not np.array_equal(first, pol.sample(s, np.random.default_rng(6)))


def test_log_prob_matches_scipy():
    pol = _toy_policy()
    s = np.array([0.1, 0.7, 0.3])
    x = pol.sample(s, np.random.default_rng(0))
    expected = [multivariate_normal(pol.mean(si)[0], pol.Sigma).logpdf(xi)
                for si, xi in zip(s, x, strict=True)]
    np.testing.assert_allclose(pol.log_prob(x, s), expected, rtol=1e-10)


def test_dict_round_trip_through_json_and_copy_is_independent():
    pol = LinearGaussianPolicy.initial()
    back = LinearGaussianPolicy.from_dict(json.loads(json.dumps(pol.to_dict())))
    for name in ("a", "A", "Sigma", "lower", "upper"):
        np.testing.assert_array_equal(getattr(back, name), getattr(pol, name))
    s = np.linspace(0.1, 1.0, 4)
    np.testing.assert_array_equal(back.sample(s, 0), pol.sample(s, 0))
    twin = pol.copy()
    twin.a[0] = 99.0
    assert pol.a[0] == 2.75
    unbounded = LinearGaussianPolicy.from_dict(json.loads(json.dumps(_toy_policy().to_dict())))
    assert unbounded.lower is None


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"Sigma": [[1.0, 0.5], [0.0, 1.0]]}, "symmetric"),
        ({"Sigma": [[1.0, 2.0], [2.0, 1.0]]}, "positive definite"),
        ({"Sigma": np.eye(3)}, "Sigma must have shape (2, 2)"),
        ({"A": np.zeros((3, 1))}, "A must have shape"),
        ({"a": [1.0, np.nan]}, "a must be finite"),
        ({"lower": [0.0, 0.0]}, "both lower and upper"),
        ({"lower": [1.0, 0.0], "upper": [0.0, 1.0]}, "lower[0] = 1 must be below upper[0] = 0"),
    ],
)
def test_invalid_policies_are_rejected(kwargs, words):
    args = {"a": [0.0, 0.0], "A": np.zeros((2, 1)), "Sigma": np.eye(2)} | kwargs
    with pytest.raises(ValueError, match=re.escape(words)):
        LinearGaussianPolicy(**args)


def test_wrong_context_or_parameter_shapes_are_rejected():
    pol = _toy_policy()
    with pytest.raises(ValueError, match=r"contexts must have shape \(N, 1\)"):
        pol.mean(np.zeros((4, 2)))
    with pytest.raises(ValueError, match=r"omegas must have shape \(3, 2\)"):
        pol.log_prob(np.zeros((2, 2)), np.zeros(3))
    with pytest.raises(ValueError, match="rng must be a numpy Generator"):
        pol.sample([0.5], rng=np.random.RandomState(0))
    with pytest.raises(ValueError, match="rng = -1 must be an integer >= 0"):
        pol.sample([0.5], rng=-1)
    with pytest.raises(ValueError, match="missing: Sigma"):
        LinearGaussianPolicy.from_dict({"a": [0.0], "A": [[0.0]]})


def test_clipping_names_vectors_of_the_wrong_length():
    policy = LinearGaussianPolicy.initial()
    with pytest.raises(ValueError, match=r"omegas must have 7 values per vector \(d_ω\); got shape \(2, 6\)"):
        policy.clip(np.ones((2, 6)))
