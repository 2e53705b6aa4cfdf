"""Property tests of the a-form Newton method on small random feedback problems."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from handover_tutorial.learn.kernels import se_ard
from handover_tutorial.learn.laplace import laplace_log_evidence, laplace_map, neg_log_posterior


@st.composite
def feedback_problems(draw):
    E = draw(st.integers(2, 8))
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    X = rng.random((E, 2))
    if draw(st.booleans()):
        X[-1] = X[0]  # a duplicate input
    ell = draw(st.floats(0.05, 5.0))
    sv = draw(st.floats(0.1, 20.0))
    K = se_ard(X, X, ell, sv) + 1e-6 * np.eye(E)
    n_pref = draw(st.integers(0, 3 * E))
    pairs = rng.integers(0, E, size=(n_pref, 2))
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    n_rate = draw(st.integers(0, E))
    idx = rng.integers(0, E, size=n_rate)
    vals = rng.uniform(1.0, 10.0, size=n_rate)
    sp = draw(st.floats(0.05, 5.0))
    sr = draw(st.floats(0.1, 5.0))
    mean = draw(st.floats(-5.0, 10.0))
    f0 = rng.normal(mean, 30.0, E) if draw(st.booleans()) else None
    return K, pairs, (idx, vals), sp, sr, mean, f0


@settings(max_examples=60, deadline=None)
@given(feedback_problems())
def test_newton_decreases_J_monotonically_and_ends_finite_and_converged(problem):
    K, pairs, ratings, sp, sr, mean, f0 = problem
    res = laplace_map(K, pairs, ratings, sp, sr, mean, f0=f0)
    trace = np.array(res.objective_trace)
    assert np.all(np.isfinite(trace))
    assert np.all(np.diff(trace) <= 1e-9 * (1 + np.abs(trace[:-1])))
    assert res.converged
    assert np.all(np.isfinite(res.f)) and np.isfinite(laplace_log_evidence(K, res))
    # the a-form objective is the true J at the returned point, and its gradient vanishes there
    J, grad, _ = neg_log_posterior(res.f, K, pairs, ratings, sp, sr, mean)
    assert abs(J - res.objective) <= 1e-6 * (1 + abs(J))
    H_scale = np.linalg.norm(np.linalg.inv(K), 2)
    assert np.max(np.abs(grad)) <= 1e-4 * (1 + H_scale)


@settings(max_examples=30, deadline=None)
@given(feedback_problems(), st.floats(0.5, 3.0))
def test_shifting_all_ratings_and_the_mean_shifts_the_map(problem, shift):
    K, pairs, (idx, vals), sp, sr, mean, _ = problem
    a = laplace_map(K, pairs, (idx, vals), sp, sr, mean)
    b = laplace_map(K, pairs, (idx, vals + shift), sp, sr, mean + shift)
    np.testing.assert_allclose(b.f, a.f + shift, atol=1e-6 * (1 + np.max(np.abs(a.f))))
