"""Memory of the GP's evidence gradient with many preferences (``learn --implied-preferences``; chapter 6).

With implied preferences every two rated episodes more than one point apart add a preference, so their number
grows as the square of the episodes. The evidence gradient needs each preference's posterior variance of
f_b − f_w. Taken column by column from the (rows of G, preferences) array V_b − V_w, that array alone grows as
E × N; above ``laplace.PAIR_COLUMNS_MAX`` entries the package reads the variances off the (E, E) posterior
covariance K − VᵀV instead. This runs the MAP and one evidence gradient on every episode rated (rounded, noisy)
and all the implied preferences, both ways side by side in one run, and prints the peak memory that numpy
allocated (``tracemalloc``) during the gradient, its time (best of three), and the largest difference between
the two gradients. Writes bench/results/evidence_memory.json.

Run: .venv/bin/python bench/evidence_memory.py   (one core; about 15 s)
"""

from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import handover_tutorial  # noqa: E402, F401, I001  (first: the same arithmetic on every CPU)

import time  # noqa: E402
import tracemalloc  # noqa: E402

import numpy as np  # noqa: E402
from results_file import no_options, write_results  # noqa: E402

from handover_tutorial.learn import laplace  # noqa: E402
from handover_tutorial.learn.kernels import se_ard, se_ard_grad  # noqa: E402

#: Episodes, every one rated; the first size runs both ways, the larger one only the package's way.
SIZES = (600, 1500)
D = 8


def all_rated(E: int, seed: int = 0):
    """Inputs in the unit box, a rounded noisy rating of each, and the implied preferences (gap of 2 or more)."""
    rng = np.random.default_rng(seed)
    X = rng.random((E, D))
    f_true = 5.5 + 3.0 * np.sin(np.pi * X @ np.linspace(1.0, 0.2, D) / 4.8)
    values = np.clip(np.round(f_true + rng.normal(0, 0.7, E)), 1, 10)
    better, worse = np.nonzero(values[:, None] - values[None, :] >= 2)
    return X, (np.arange(E), values), np.column_stack([better, worse])


def gradient_run(K, dK, result, columns_max: int) -> tuple[np.ndarray, float, float]:
    """(gradient, peak MB allocated during it, best time of three in s) with the given PAIR_COLUMNS_MAX."""
    saved = laplace.PAIR_COLUMNS_MAX
    laplace.PAIR_COLUMNS_MAX = columns_max
    try:
        tracemalloc.start()
        _, grad = laplace.laplace_log_evidence(K, result, dK)
        peak = tracemalloc.get_traced_memory()[1] / 1e6
        tracemalloc.stop()
        times = []
        for _ in range(3):
            start = time.perf_counter()
            laplace.laplace_log_evidence(K, result, dK)
            times.append(time.perf_counter() - start)
    finally:
        laplace.PAIR_COLUMNS_MAX = saved
    return grad, peak, min(times)


def main() -> dict:
    no_options(__doc__)
    figures = {"pair_columns_max": laplace.PAIR_COLUMNS_MAX, "sizes": {}}
    for E in SIZES:
        X, ratings, prefs = all_rated(E)
        ell, sf2 = np.full(D, 0.5), 2.0
        K = se_ard(X, X, ell, sf2) + 1e-6 * np.eye(E)
        dK = se_ard_grad(X, ell, sf2)[1]
        result = laplace.laplace_map(K, prefs, ratings, 0.7, 1.0, mean=5.5)
        grad, peak, seconds = gradient_run(K, dK, result, laplace.PAIR_COLUMNS_MAX)
        row = {"preferences": len(prefs), "peak_mb": peak, "seconds": seconds}
        print(f"E = {E}, {len(prefs)} implied preferences: the package's gradient {seconds:.2f} s, "
              f"peak {peak:.0f} MB")
        if E == SIZES[0]:
            grad_cols, peak_cols, seconds_cols = gradient_run(K, dK, result, 10**15)
            difference = float(np.max(np.abs(grad - grad_cols) / np.maximum(np.abs(grad_cols), 1e-300)))
            row.update(by_columns_peak_mb=peak_cols, by_columns_seconds=seconds_cols,
                       memory_ratio=peak_cols / peak, time_ratio=seconds_cols / seconds,
                       largest_relative_difference=difference)
            print(f"  column by column: {seconds_cols:.2f} s, peak {peak_cols:.0f} MB: {peak_cols / peak:.1f}x the "
                  f"memory, {seconds_cols / seconds:.2f}x the time; gradients agree to {difference:.1e} (relative)")
        figures["sizes"][str(E)] = row
    write_results("evidence_memory", figures)
    return figures


if __name__ == "__main__":
    main()
