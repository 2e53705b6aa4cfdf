"""The standard normal c.d.f. Φ in log space, and the derivatives of log Φ the preference likelihood needs.

A preference "i is better than j" has likelihood Φ(z) with z = (f_i − f_j)/(√2 σ_p) (Chu & Ghahramani 2005).
A strongly violated preference has z far below zero, where Φ(z) underflows and the textbook ratio φ(z)/Φ(z)
becomes 0/0; Newton's method must still see a finite, correct slope there, or a single contradictory rating
would stall the fit. The ratio is computed from the scaled complementary error function, which is exact for
every z, and the curvature from its asymptotic series where a direct difference would cancel.

Chapter 6 ("The GP latent reward") derives it.
"""

from __future__ import annotations

import numpy as np
from scipy.special import erfcx, log_ndtr

_SQRT_2_OVER_PI = np.sqrt(2.0 / np.pi)
_HALF_LOG_2PI = 0.5 * np.log(2.0 * np.pi)
# Below this z, λ(λ + z) is taken from its series: λ + z would lose about log10(z²) digits to cancellation, while
# the series' first neglected term is of order 1/z⁸ (≈ 1e-16 here). Just above it the direct h' keeps about five
# correct digits (h itself about twelve); h' ≈ 2/z³ is then so small that the evidence gradient does not notice.
_SERIES_BELOW = -100.0


def log_cdf_and_ratio(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """log Φ(z) and the inverse Mills ratio λ(z) = φ(z)/Φ(z) = d log Φ/dz, both stable for any finite z.

    z: (N,) standardised preference margins (dimensionless). Returns two (N,) arrays.
    """
    z = np.asarray(z, dtype=float)
    log_cdf = log_ndtr(z)
    ratio = np.empty_like(z)
    neg = z < 0
    # Φ(z) = ½ erfcx(−z/√2) exp(−z²/2) for z < 0, so the Gaussian factors cancel analytically.
    ratio[neg] = _SQRT_2_OVER_PI / erfcx(-z[neg] / np.sqrt(2.0))
    # For z ≥ 0, Φ(z) ≥ ½ and the direct form has no cancellation (it underflows to 0 gracefully).
    zp = z[~neg]
    ratio[~neg] = np.exp(-0.5 * zp**2 - _HALF_LOG_2PI - log_cdf[~neg])
    return log_cdf, ratio


def probit_curvature(z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """λ(z), h(z) = −d² log Φ/dz² = λ(λ + z) ∈ (0, 1), and h'(z) = dh/dz.

    z: (N,) margins. Returns three (N,) arrays. h is the weight of a preference in the Hessian W; h' enters the
    gradient of the Laplace evidence (how W moves with the mode).
    """
    z = np.asarray(z, dtype=float)
    _, lam = log_cdf_and_ratio(z)
    h = lam * (lam + z)
    dh = lam * (1.0 - h) - h * (lam + z)  # from λ' = −h
    far = z < _SERIES_BELOW
    if np.any(far):
        u = 1.0 / z[far] ** 2
        # λ(z) = −z (1 + u − 2u² + 10u³ + ...) gives h = 1 − u + 6u² − 50u³ + ...
        h[far] = 1.0 - u + 6.0 * u**2 - 50.0 * u**3
        dh[far] = (2.0 * u - 24.0 * u**2 + 300.0 * u**3) / z[far]
    return lam, np.clip(h, 0.0, 1.0), dh
