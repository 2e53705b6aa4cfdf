"""The squared-exponential ARD kernel: values, positive semi-definiteness, gradients, input errors."""

import numpy as np
import pytest

from handover_tutorial.learn.kernels import se_ard, se_ard_grad


def test_se_ard_matches_its_definition_entry_by_entry():
    rng = np.random.default_rng(1)
    X1, X2 = rng.random((4, 3)), rng.random((5, 3))
    ell = np.array([0.3, 1.0, 2.5])
    K = se_ard(X1, X2, ell, 2.0)
    assert K.shape == (4, 5)
    for i in range(4):
        for j in range(5):
            r2 = sum(((X1[i, k] - X2[j, k]) / ell[k]) ** 2 for k in range(3))
            assert K[i, j] == pytest.approx(2.0 * np.exp(-0.5 * r2), rel=1e-12)


def test_kernel_matrix_is_symmetric_psd_with_signal_variance_on_the_diagonal():
    X = np.random.default_rng(2).random((30, 8))
    K = se_ard(X, X, 0.4, 3.0)
    np.testing.assert_allclose(K, K.T, atol=0)
    np.testing.assert_allclose(np.diag(K), 3.0)
    assert np.linalg.eigvalsh(K).min() > -1e-10


def test_a_long_length_scale_makes_that_input_irrelevant():
    X = np.random.default_rng(3).random((6, 2))
    moved = X.copy()
    moved[:, 1] = np.random.default_rng(4).random(6)
    K_a = se_ard(X, X, [0.3, 1e6], 1.0)
    K_b = se_ard(moved, moved, [0.3, 1e6], 1.0)
    np.testing.assert_allclose(K_a, K_b, atol=1e-10)
    assert not np.allclose(se_ard(X, X, [0.3, 0.3], 1.0), se_ard(moved, moved, [0.3, 0.3], 1.0))


def test_gradients_match_finite_differences_in_log_space():
    X = np.random.default_rng(5).random((7, 3))
    log_theta = np.log([0.5, 0.8, 1.7, 2.0])
    _, dK = se_ard_grad(X, np.exp(log_theta[:3]), np.exp(log_theta[3]))
    eps = 1e-6
    for j in range(4):
        step = np.zeros(4)
        step[j] = eps
        hi, lo = np.exp(log_theta + step), np.exp(log_theta - step)
        numeric = (se_ard(X, X, hi[:3], hi[3]) - se_ard(X, X, lo[:3], lo[3])) / (2 * eps)
        np.testing.assert_allclose(dK[j], numeric, atol=1e-8)


@pytest.mark.parametrize(
    ("args", "match"),
    [
        ((np.zeros((2, 3)), np.zeros((2, 2)), 1.0, 1.0), "same d"),
        ((np.zeros((2, 3)), np.zeros((2, 3)), [1.0, 2.0], 1.0), "lengthscales"),
        ((np.zeros((2, 3)), np.zeros((2, 3)), -1.0, 1.0), "lengthscales"),
        ((np.zeros((2, 3)), np.zeros((2, 3)), 1.0, 0.0), "signal_var"),
        ((np.full((2, 3), np.nan), np.zeros((2, 3)), 1.0, 1.0), "NaN"),
    ],
)
def test_bad_input_names_the_problem(args, match):
    with pytest.raises(ValueError, match=match):
        se_ard(*args)


def test_a_one_dimensional_array_of_inputs_is_refused_as_ambiguous():
    x = np.linspace(0.0, 1.0, 4)
    with pytest.raises(ValueError, match=r"X1 must be \(n, d\).*x\[:, None\]"):
        se_ard(x, x, 0.3, 1.0)
    assert se_ard(x[:, None], x[:, None], 0.3, 1.0).shape == (4, 4)
    with pytest.raises(ValueError, match="signal_var = 'big' must be finite and > 0"):
        se_ard(x[:, None], x[:, None], 0.3, "big")
