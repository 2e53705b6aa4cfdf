"""The squared-exponential ARD kernel of the GP latent reward, and its gradients.

k(y, y') = σ_f² exp(−½ Σ_d (y_d − y'_d)² / ℓ_d²), one length scale ℓ_d per input dimension (automatic relevance
determination: a long ℓ_d says the reward hardly depends on input d). Inputs are y = [s, ω] scaled to the unit
box, so length scales are fractions of a parameter's safe range.

Chapter 6 ("The GP latent reward") derives it.
"""

from __future__ import annotations

import numpy as np

from handover_tutorial.params import as_real


def _check(X1: np.ndarray, X2: np.ndarray, lengthscales, signal_var) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    X1 = np.asarray(X1, dtype=float)
    X2 = np.asarray(X2, dtype=float)
    for name, X in (("X1", X1), ("X2", X2)):
        if X.ndim != 2:  # a 1-D array would be ambiguous: n points on a line, or one point in n dimensions
            raise ValueError(f"{name} must be (n, d), n points of d inputs; got shape {X.shape} (for n points "
                             "of one input write x[:, None], for one point of d inputs x[None, :])")
    if X1.shape[1] != X2.shape[1]:
        raise ValueError(f"inputs must be (n, d) and (m, d) with the same d; got shapes {X1.shape} and {X2.shape}")
    d = X1.shape[1]
    ell = np.asarray(lengthscales, dtype=float)
    if ell.ndim == 0:
        ell = np.full(d, float(ell))
    if ell.shape != (d,):
        raise ValueError(f"lengthscales must be a scalar or have shape ({d},) (one per input dimension); "
                         f"got shape {ell.shape}")
    if not np.all(np.isfinite(ell)) or np.any(ell <= 0):
        raise ValueError(f"lengthscales = {ell} must be finite and > 0")
    number = as_real(signal_var)
    if number is None or not np.isfinite(number) or number <= 0:
        raise ValueError(f"signal_var = {signal_var!r} must be finite and > 0")
    for name, X in (("X1", X1), ("X2", X2)):
        if not np.all(np.isfinite(X)):
            raise ValueError(f"{name} contains NaN or infinite values")
    return X1, X2, ell


def se_ard(X1: np.ndarray, X2: np.ndarray, lengthscales, signal_var: float) -> np.ndarray:
    """Squared-exponential ARD covariance between two sets of inputs.

    X1: (n, d) and X2: (m, d) inputs (unit-box scaled); lengthscales: scalar or (d,) in the same units;
    signal_var: σ_f², the prior variance of the latent reward (reward units²). Returns K: (n, m).
    """
    X1, X2, ell = _check(X1, X2, lengthscales, signal_var)
    A, B = X1 / ell, X2 / ell
    # |a|² + |b|² − 2 a·b is one BLAS call; clip the tiny negatives it leaves for coincident points.
    sq = np.sum(A**2, axis=1)[:, None] + np.sum(B**2, axis=1)[None, :] - 2.0 * A @ B.T
    return signal_var * np.exp(-0.5 * np.maximum(sq, 0.0))


def se_ard_grad(X: np.ndarray, lengthscales, signal_var: float) -> tuple[np.ndarray, np.ndarray]:
    """K(X, X) and its derivatives with respect to the log hyperparameters.

    X: (n, d) inputs; returns K: (n, n) and dK: (d + 1, n, n) where dK[j] = ∂K/∂log ℓ_j for j < d and
    dK[d] = ∂K/∂log σ_f² (= K). Log space because the hyperparameters are positive and span decades.
    """
    X, _, ell = _check(X, X, lengthscales, signal_var)
    K = se_ard(X, X, ell, signal_var)
    n, d = X.shape
    dK = np.empty((d + 1, n, n))
    for j in range(d):
        diff = (X[:, j][:, None] - X[:, j][None, :]) / ell[j]
        # ∂/∂log ℓ of exp(−½ Δ²/ℓ²) is Δ²/ℓ² times the kernel.
        dK[j] = K * diff**2
    dK[d] = K
    return K, dK
