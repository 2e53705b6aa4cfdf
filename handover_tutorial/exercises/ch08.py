"""Checks for the exercises of chapter 8 (learning the handover): the artificial samples of one update, and the
95% band over trials.

The artificial samples are random, so :func:`check_artificial_samples` does not ask for the package's numbers: it
draws many samples with the student's function and tests what their distribution must be (the contexts resampled
from the observed ones, ω given s Gaussian around a + A s with covariance Σ, clipped to the bounds, every number
from the generator passed in). Its statistical tests use a margin of 5 standard errors, so a correct function
fails one of them with a probability of about 10⁻⁵ whatever its order of draws. The band is compared with
:func:`handover_tutorial.plots.confidence_band` on curves drawn here.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy import stats

from handover_tutorial import params
from handover_tutorial.exercises.common import (
    assert_close,
    assert_shape,
    call_student,
    check,
    check_rng,
    lookup,
    passed,
    unpack,
)
from handover_tutorial.learn.policy import LinearGaussianPolicy
from handover_tutorial.plots import confidence_band

#: The statistical tests' margin, in standard errors.
MARGIN = 5.0


class _DrawItYourself(LinearGaussianPolicy):
    """A policy whose own ``sample`` is the package's answer to the exercise, so it refuses to serve."""

    def sample(self, contexts, rng):
        raise AssertionError("artificial_samples called policy.sample, which is the package's answer to this "
                             "exercise: draw ω = a + A s + L z yourself (policy.mean, policy.Sigma, policy.clip)")


def _beyond_margin(z: np.ndarray) -> tuple[int, ...] | None:
    """The index of the largest |z| (standard errors) when it is beyond :data:`MARGIN`, else None."""
    k = tuple(int(i) for i in np.unravel_index(int(np.argmax(np.abs(z))), z.shape))
    return k if abs(z[k]) > MARGIN else None


def _draw(student: Callable, policy, observed, n: int, rng: np.random.Generator, label: str):
    # The check's policies have fewer parameters than the handover's 7: an answer written for 7 fails here.
    sized = (f" (this check's policy has {policy.dim_omega} parameters, policy.dim_omega, not the handover's 7: "
             "size the draws with policy.dim_omega)")
    try:
        result = call_student(student, policy, observed, n, rng, what="artificial_samples")
        contexts, omegas = unpack(result, 2, "artificial_samples (contexts, omegas)")
        contexts = assert_shape(contexts, (n, observed.shape[1]), f"{label}: the contexts")
        omegas = assert_shape(omegas, (n, policy.dim_omega), f"{label}: the parameters ω")
    except AssertionError as error:
        if policy.dim_omega != 7 and ("raised" in str(error) or "got shape" in str(error)):
            raise AssertionError(f"{error}{sized}") from None
        raise
    if not (np.all(np.isfinite(contexts)) and np.all(np.isfinite(omegas))):
        raise AssertionError(f"{label}: the samples contain NaN or inf")
    return contexts, omegas


def _correlated_covariance(rng: np.random.Generator, std: np.ndarray) -> np.ndarray:
    """A covariance with the given standard deviations and correlations of about ±0.6 between neighbours."""
    d = len(std)
    corr = np.eye(d)
    for i in range(d - 1):
        corr[i, i + 1] = corr[i + 1, i] = rng.choice([-0.6, 0.6])
    return corr * np.outer(std, std)


def _check_contexts(contexts: np.ndarray, observed: np.ndarray, label: str) -> None:
    """Every context is one of the observed ones, each drawn with probability (its multiplicity) / E."""
    values, multiplicity = np.unique(observed[:, 0], return_counts=True)
    position = np.searchsorted(values, contexts[:, 0]).clip(0, len(values) - 1)
    foreign = values[position] != contexts[:, 0]
    if np.any(foreign):
        j = int(np.argmax(foreign))
        raise AssertionError(
            f"{label}: context {j} is s = {contexts[j, 0]:.6g}, which is not one of the {len(observed)} observed "
            f"contexts. μ̂(s) is the observed contexts resampled (pick rows of observed_contexts at random), not a "
            "new draw of hand speeds"
        )
    n = len(contexts)
    counts = np.bincount(position, minlength=len(values))
    p = multiplicity / len(observed)
    z = (counts - n * p) / np.sqrt(n * p * (1 - p))
    if (worst := _beyond_margin(z)) is not None:
        (k,) = worst
        raise AssertionError(
            f"{label}: s = {values[k]:.6g}, observed {multiplicity[k]} time(s) among {len(observed)}, was drawn "
            f"{counts[k]} times in {n}, where about {n * p[k]:.0f} are expected ({z[k]:+.1f} standard errors). "
            "Draw each sample's context uniformly from the observed rows, with replacement (a context observed "
            "twice is drawn twice as often)"
        )


def _check_distribution(contexts, omegas, policy, label: str) -> None:
    """ω − (a + A s) has mean 0 in every context and covariance Σ (the gain first: without it the mean is off
    too, and the gain is what the message should name)."""
    n = len(omegas)
    residuals = omegas - policy.mean(contexts)
    std = np.sqrt(np.diag(policy.Sigma))
    centred = contexts[:, 0] - contexts[:, 0].mean()
    slope = centred @ residuals / (centred @ centred)
    slope_se = std / np.sqrt(centred @ centred)
    if (worst := _beyond_margin(slope / slope_se)) is not None:
        (k,) = worst
        raise AssertionError(
            f"{label}: ω_{k + 1} − (a + A s)_{k + 1} still changes with s, by {slope[k]:.4g} per unit of s "
            f"({slope[k] / slope_se[k]:+.1f} standard errors): the mean depends on the context through the gain "
            f"A (A = {np.array2string(policy.A[:, 0], precision=3)})"
        )
    offset = residuals.mean(axis=0) / (std / np.sqrt(n))
    if (worst := _beyond_margin(offset)) is not None:
        (k,) = worst
        raise AssertionError(
            f"{label}: the mean of ω_{k + 1} − (a + A s)_{k + 1} over {n} samples is "
            f"{residuals[:, k].mean():.4g}, {offset[k]:+.1f} standard errors from 0: the samples are centred on "
            "the policy mean a + A s of their own context"
        )
    covariance = residuals.T @ residuals / (n - 1)
    sigma = policy.Sigma
    se = np.sqrt((np.outer(np.diag(sigma), np.diag(sigma)) + sigma**2) / n)
    z = (covariance - sigma) / se
    if (worst := _beyond_margin(z)) is not None:
        i, j = worst
        raise AssertionError(
            f"{label}: the covariance of ω − (a + A s) is {covariance[i, j]:.4g} at ({i + 1}, {j + 1}), where Σ "
            f"has {sigma[i, j]:.4g} ({z[i, j]:+.1f} standard errors). Draw z ~ N(0, I) and add L z with L the "
            "Cholesky factor of Σ (L Lᵀ = Σ): Σ z has covariance Σ², and √diag(Σ) z loses the correlations"
        )


@check
def check_artificial_samples(student: Callable | None = None, seed: int | None = None) -> None:
    """Check ``artificial_samples(policy, observed_contexts, n, rng) -> (contexts, omegas)``.

    policy: a LinearGaussianPolicy (``mean``, ``Sigma``, ``clip``; its ``sample`` is not to be used);
    observed_contexts: (E, d_s); n: Q; rng: a numpy Generator. contexts: (n, d_s) rows of observed_contexts drawn
    uniformly with replacement; omegas: (n, d_ω), N(a + A s, Σ) per row, clipped with ``policy.clip``.
    """
    student = lookup(student, "artificial_samples", (LinearGaussianPolicy.sample,))
    rng = check_rng(seed, 800)

    # 1. The distribution, with bounds too far away to matter.
    d = 3
    a = rng.normal(scale=2.0, size=d)
    A = rng.normal(scale=3.0, size=(d, 1))
    std = rng.uniform(0.3, 1.5, size=d)
    sigma = _correlated_covariance(rng, std)
    policy = _DrawItYourself(a, A, sigma, a - 1e3, a + 1e3)
    observed = rng.uniform(0.1, 1.0, size=(6, 1))
    observed = np.vstack([observed, observed[:1]])  # one context observed twice
    label = "ω given s"
    contexts, omegas = _draw(student, policy, observed, 20000, np.random.default_rng(rng.integers(2**31)), label)
    _check_contexts(contexts, observed, label)
    _check_distribution(contexts, omegas, policy, label)

    # 2. Every number comes from the generator passed in.
    small = _DrawItYourself(a, A, sigma, a - 1e3, a + 1e3)
    seed_value = int(rng.integers(2**31))
    first = _draw(student, small, observed, 50, np.random.default_rng(seed_value), "the same seed twice")
    second = _draw(student, small, observed, 50, np.random.default_rng(seed_value), "the same seed twice")
    if not (np.array_equal(first[0], second[0]) and np.array_equal(first[1], second[1])):
        raise AssertionError("two generators with the same seed gave different samples: draw every random number "
                             "from the rng argument (rng.integers, rng.standard_normal, ...), not from np.random")
    other = _draw(student, small, observed, 50, np.random.default_rng(seed_value + 1), "another seed")
    if np.array_equal(first[0], other[0]):
        raise AssertionError("two generators with different seeds gave the same contexts: draw the contexts at "
                             "random from the observed ones, not in their order")
    if np.allclose(first[1] - small.mean(first[0]), other[1] - small.mean(other[0])):
        raise AssertionError("two generators with different seeds gave the same draws of ω around a + A s: draw "
                             "the noise from the rng argument too, not from a generator of your own")

    # 3. Draws outside the bounds are clipped to them, as the robot would run them.
    bounded = _DrawItYourself([0.9, 0.5], [[0.0], [0.0]], np.diag([0.1**2, 0.3**2]), [0.0, 0.0], [1.0, 1.0])
    n = 5000
    contexts, omegas = _draw(student, bounded, observed, n, np.random.default_rng(rng.integers(2**31)),
                             "bounds [0, 1]")
    if np.any(omegas < 0.0) or np.any(omegas > 1.0):
        raise AssertionError(f"bounds [0, 1]: {int(np.sum((omegas < 0) | (omegas > 1)))} of the {2 * n} values lie "
                             "outside the bounds: clip the samples with policy.clip")
    beyond = np.array([stats.norm.sf(1.0, 0.9, 0.1), 2 * stats.norm.sf(1.0, 0.5, 0.3)])
    at_bound = np.array([np.mean(omegas[:, 0] == 1.0), np.mean((omegas[:, 1] == 0.0) | (omegas[:, 1] == 1.0))])
    z = (at_bound - beyond) / np.sqrt(beyond * (1 - beyond) / n)
    if (worst := _beyond_margin(z)) is not None:
        (k,) = worst
        raise AssertionError(
            f"bounds [0, 1]: {at_bound[k]:.1%} of the draws of ω_{k + 1} lie on a bound, where {beyond[k]:.1%} "
            "of the Gaussian lies beyond it: a draw outside the bounds is clipped to the bound (the robot runs "
            "the clipped one), not drawn again, which would narrow the spread"
        )

    # 4. The handover's own bounds: policy.clip also keeps d_min at least 50 mm below d_max.
    start = LinearGaussianPolicy.initial()
    handover = _DrawItYourself(start.a, start.A, start.Sigma, start.lower, start.upper)
    contexts, omegas = _draw(student, handover, observed, 5000, np.random.default_rng(rng.integers(2**31)),
                             "the handover's initial policy")
    gap = omegas[:, params.NAMES.index("d_max")] - omegas[:, params.NAMES.index("d_min")]
    outside = np.any((omegas < params.LOWER) | (omegas > params.UPPER), axis=1)
    if np.any(outside) or np.any(gap < 50.0 - 1e-9):
        raise AssertionError(
            f"the handover's initial policy: {int(np.sum(outside))} samples lie outside the safe bounds and "
            f"{int(np.sum(gap < 50.0 - 1e-9))} have d_max − d_min below 50 mm: clip with policy.clip, which also "
            "keeps d_min below d_max"
        )
    passed("artificial_samples draws μ̂(s) π(ω|s), clipped, from the generator it is given")


@check
def check_confidence_band(student: Callable | None = None, seed: int | None = None,
                          levels: tuple[float, ...] = (0.95,)) -> None:
    """Check ``confidence_band(curves, level) -> (mean, low, high)``.

    curves: (m trials, n points), no NaN; level: e.g. 0.95. mean, low, high: (n,), the mean over trials and a
    Student-t band for it, mean ± t_{(1 + level)/2, m − 1} · s / √m with s the sample standard deviation.
    Compared with :func:`handover_tutorial.plots.confidence_band` for m = 2, 3, 5 and 8 trials.
    """
    student = lookup(student, "confidence_band", (confidence_band,))
    for case, m in enumerate((5, 2, 3, 8)):
        rng = check_rng(seed, 810 + case)
        n_points = int(rng.integers(4, 12))
        curves = 6.8 + np.cumsum(rng.normal(0.1, 0.3, size=(m, n_points)), axis=1)
        for level in levels:
            label = f"{m} trials, level {level}"
            result = call_student(student, curves, level, what="confidence_band")
            mean, low, high = unpack(result, 3, "confidence_band (mean, low, high)")
            expected = confidence_band(curves, level)
            assert_close(mean, expected[0], rtol=1e-9, atol=1e-9, what=f"{label}: the mean over trials")
            half = assert_shape(high, (n_points,), f"{label}: high") - expected[0]
            assert_shape(low, (n_points,), f"{label}: low")
            ratio = float(np.median(half / (expected[2] - expected[0])))
            t = stats.t.ppf(0.5 + level / 2, df=m - 1)
            hints = {
                "the normal quantile": stats.norm.ppf(0.5 + level / 2) / t,
                f"the normal quantile rounded to {1.96 if level == 0.95 else 'two decimals'}":
                    round(float(stats.norm.ppf(0.5 + level / 2)), 2) / t,
                f"m = {m} degrees of freedom instead of m − 1": stats.t.ppf(0.5 + level / 2, df=m) / t,
                f"the {level} quantile instead of the {0.5 + level / 2} one (a two-sided band leaves "
                f"{(1 - level) / 2:g} out on each side)": stats.t.ppf(level, df=m - 1) / t,
                "the standard deviation with ddof=0": np.sqrt((m - 1) / m),
                "no division by √m": np.sqrt(m),
            }
            for why, factor in hints.items():
                if abs(ratio - factor) < 1e-6 * factor:
                    raise AssertionError(
                        f"{label}: your band is {ratio:.4f} times as wide as it should be, as with {why}. The band "
                        f"of the mean of m = {m} trials is mean ± t · s / √m, with t = {t:.4f} the {0.5 + level / 2} "
                        f"quantile of Student's t with m − 1 = {m - 1} degrees of freedom (scipy.stats.t.ppf) and s "
                        "the sample standard deviation (ddof=1)"
                    )
            assert_close(high, expected[2], rtol=1e-9, atol=1e-9, what=f"{label}: the upper end")
            assert_close(low, expected[1], rtol=1e-9, atol=1e-9, what=f"{label}: the lower end")
    passed("confidence_band matches the package for 2, 3, 5 and 8 trials")
