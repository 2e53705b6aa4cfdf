"""The checks of chapter 8's exercises pass right answers and name the mistake in wrong ones."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from handover_tutorial.exercises import ch08
from handover_tutorial.learn import loop
from handover_tutorial.learn.policy import LinearGaussianPolicy


def artificial_samples(policy, observed_contexts, n, rng):
    # Chapter 8's solution.
    contexts = observed_contexts[rng.integers(len(observed_contexts), size=n)]
    noise = rng.standard_normal((n, policy.dim_omega))
    return contexts, policy.clip(policy.mean(contexts) + noise @ np.linalg.cholesky(policy.Sigma).T)


def other_order(policy, observed_contexts, n, rng):
    # Right too, with other draws: the parameters first, the contexts by rng.choice, numpy's own sampler.
    noise = rng.multivariate_normal(np.zeros(policy.dim_omega), policy.Sigma, size=n)
    contexts = rng.choice(observed_contexts, size=n, axis=0)
    return contexts, policy.clip(policy.mean(contexts) + noise)


def _unclipped(policy, contexts, rng, factor=None):
    """a + A s plus Gaussian noise L z, with L the Cholesky factor of Σ unless another factor is given."""
    factor = np.linalg.cholesky(policy.Sigma) if factor is None else factor
    return policy.mean(contexts) + rng.standard_normal((len(contexts), policy.dim_omega)) @ factor.T


def confidence_band(curves, level=0.95):
    curves = np.asarray(curves, dtype=float)
    m = curves.shape[0]
    half = stats.t.ppf(0.5 + level / 2, df=m - 1) * curves.std(axis=0, ddof=1) / np.sqrt(m)
    return curves.mean(axis=0), curves.mean(axis=0) - half, curves.mean(axis=0) + half


def test_the_chapter_s_solution_passes_with_every_seed_and_draws_what_the_package_draws():
    for seed in (None, 3, 17):
        ch08.check_artificial_samples(artificial_samples, seed=seed)
    policy = LinearGaussianPolicy.initial()
    observed = np.random.default_rng(0).uniform(0.1, 1.0, size=(40, 1))
    mine = artificial_samples(policy, observed, 500, np.random.default_rng(5))
    package = loop.artificial_samples(policy, observed, 500, np.random.default_rng(5))
    assert np.array_equal(mine[0], package[0]) and np.array_equal(mine[1], package[1])


def test_a_right_answer_with_another_order_of_draws_passes():
    ch08.check_artificial_samples(other_order)
    ch08.check_artificial_samples(other_order, seed=3)


def _fails(student, *fragments):
    with pytest.raises(AssertionError) as caught:
        ch08.check_artificial_samples(student)
    message = str(caught.value)
    for fragment in fragments:
        assert fragment in message, message
    return message


def test_new_hand_speeds_instead_of_the_observed_ones_are_named():
    def uniform(policy, observed, n, rng):
        contexts = rng.uniform(0.1, 1.0, size=(n, 1))
        return contexts, policy.clip(_unclipped(policy, contexts, rng))
    _fails(uniform, "not one of the 7 observed contexts", "resampled")


def test_contexts_drawn_without_regard_to_how_often_they_were_seen_are_named():
    def distinct(policy, observed, n, rng):
        values = np.unique(observed, axis=0)
        contexts = values[rng.integers(len(values), size=n)]
        return contexts, policy.clip(_unclipped(policy, contexts, rng))
    _fails(distinct, "observed 2 time(s)", "twice as often")


def test_a_mean_without_the_gain_is_named():
    def no_gain(policy, observed, n, rng):
        contexts = observed[rng.integers(len(observed), size=n)]
        return contexts, policy.clip(policy.a + rng.standard_normal((n, policy.dim_omega))
                                     @ np.linalg.cholesky(policy.Sigma).T)
    _fails(no_gain, "gain A")


@pytest.mark.parametrize("wrong_factor", ["sigma", "diagonal"])
def test_noise_of_the_wrong_covariance_is_named(wrong_factor):
    def wrong(policy, observed, n, rng):
        contexts = observed[rng.integers(len(observed), size=n)]
        factor = policy.Sigma if wrong_factor == "sigma" else np.diag(np.sqrt(np.diag(policy.Sigma)))
        return contexts, policy.clip(_unclipped(policy, contexts, rng, factor))
    _fails(wrong, "the covariance of ω − (a + A s)", "Cholesky")


def test_samples_that_are_not_clipped_are_named():
    def unclipped(policy, observed, n, rng):
        contexts = observed[rng.integers(len(observed), size=n)]
        return contexts, _unclipped(policy, contexts, rng)
    _fails(unclipped, "outside the bounds", "policy.clip")


def test_redrawing_instead_of_clipping_is_named():
    def redraw(policy, observed, n, rng):
        contexts = observed[rng.integers(len(observed), size=n)]
        omegas = _unclipped(policy, contexts, rng)
        for _ in range(200):
            bad = np.any((omegas < policy.lower) | (omegas > policy.upper), axis=1)
            if not bad.any():
                break
            omegas[bad] = _unclipped(policy, contexts[bad], rng)
        return contexts, policy.clip(omegas)
    _fails(redraw, "lie on a bound", "not drawn again")


def test_clipping_to_the_box_alone_misses_the_gap_between_the_distances():
    def box_only(policy, observed, n, rng):
        contexts = observed[rng.integers(len(observed), size=n)]
        omegas = _unclipped(policy, contexts, rng)
        return contexts, np.clip(omegas, policy.lower, policy.upper)
    _fails(box_only, "d_max − d_min below 50 mm")


def test_numbers_from_another_generator_than_the_one_passed_in_are_named():
    def own_generator(policy, observed, n, rng):
        contexts = observed[np.random.default_rng().integers(len(observed), size=n)]
        return contexts, policy.clip(_unclipped(policy, contexts, rng))
    _fails(own_generator, "same seed gave different samples", "np.random")


def test_contexts_taken_in_order_are_named():
    def in_order(policy, observed, n, rng):
        contexts = np.resize(observed, (n, observed.shape[1]))
        return contexts, policy.clip(_unclipped(policy, contexts, rng))
    _fails(in_order, "different seeds gave the same contexts")


def test_the_package_s_own_sampler_is_refused():
    def package(policy, observed, n, rng):
        contexts = observed[rng.integers(len(observed), size=n)]
        return contexts, policy.sample(contexts, rng)
    _fails(package, "policy.sample")


def test_a_one_dimensional_context_array_is_named_by_its_shape():
    def flat(policy, observed, n, rng):
        contexts, omegas = artificial_samples(policy, observed, n, rng)
        return contexts[:, 0], omegas
    _fails(flat, "the contexts: expected shape (20000, 1), got shape (20000,)")


def test_the_band_passes_a_right_answer():
    ch08.check_confidence_band(confidence_band)
    ch08.check_confidence_band(confidence_band, seed=8, levels=(0.95, 0.9))


@pytest.mark.parametrize(("mistake", "fragment"), [
    ("normal", "as with the normal quantile"),
    ("ddof0", "as with the standard deviation with ddof=0"),
    ("no_sqrt", "as with no division by √m"),
    ("1.96", "as with the normal quantile rounded to 1.96"),
    ("dof_m", "as with m = 5 degrees of freedom instead of m − 1"),
    ("one_sided", "as with the 0.95 quantile instead of the 0.975 one"),
])
def test_the_band_names_the_usual_mistakes(mistake, fragment):
    def wrong(curves, level=0.95):
        curves = np.asarray(curves, dtype=float)
        m = curves.shape[0]
        quantile = {
            "normal": stats.norm.ppf(0.5 + level / 2),
            "1.96": 1.96,
            "dof_m": stats.t.ppf(0.5 + level / 2, m),
            "one_sided": stats.t.ppf(level, m - 1),
        }.get(mistake, stats.t.ppf(0.5 + level / 2, m - 1))
        std = curves.std(axis=0, ddof=0 if mistake == "ddof0" else 1)
        half = quantile * std / (1.0 if mistake == "no_sqrt" else np.sqrt(m))
        return curves.mean(axis=0), curves.mean(axis=0) - half, curves.mean(axis=0) + half
    with pytest.raises(AssertionError, match="5 trials, level 0.95") as caught:
        ch08.check_confidence_band(wrong)
    assert fragment in str(caught.value) and "m − 1 = 4 degrees of freedom" in str(caught.value)


def test_the_band_checks_the_level_it_is_given():
    def always_95(curves, level=0.95):
        return confidence_band(curves, 0.95)
    ch08.check_confidence_band(always_95)
    with pytest.raises(AssertionError, match="level 0.9"):
        ch08.check_confidence_band(always_95, levels=(0.95, 0.9))


def test_a_lopsided_band_is_caught():
    def lopsided(curves, level=0.95):
        mean, low, high = confidence_band(curves, level)
        return mean, mean - 0.5 * (high - mean), high
    with pytest.raises(AssertionError, match="the lower end"):
        ch08.check_confidence_band(lopsided)


def test_noise_from_a_fixed_generator_of_its_own_is_named():
    def fixed_noise(policy, observed, n, rng):
        contexts = observed[rng.integers(len(observed), size=n)]
        return contexts, policy.clip(_unclipped(policy, contexts, np.random.default_rng(0)))
    _fails(fixed_noise, "same draws of ω around a + A s", "rng argument")


def test_an_answer_written_for_the_handover_s_seven_parameters_is_told_the_check_s_dimension():
    def seven(policy, observed_contexts, n, rng):
        contexts = observed_contexts[rng.integers(len(observed_contexts), size=n)]
        noise = rng.standard_normal((n, 7))  # the handover's 7, not policy.dim_omega
        return contexts, policy.clip(policy.mean(contexts) + noise @ np.linalg.cholesky(policy.Sigma).T)

    _fails(seven, "raised ValueError", "this check's policy has 3 parameters, policy.dim_omega, not the handover's 7")
