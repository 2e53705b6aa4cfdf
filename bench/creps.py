"""Speed of one C-REPS update with the handover's sizes (chapter 7): Q = 500 samples, d_ω = 7, d_s = 1.

Prints the median time of a whole update and of its two halves (solving the dual, the weighted fit), and, side
by side in the same run, the dual solved with the analytic gradient against the same solve with scipy's
finite-difference gradient, alone and inside a whole update. (The finite-difference objective is the dual's
value from the same function, whose gradient it leaves unused.) The target for a whole update is 20 ms.
Writes bench/results/creps.json.

Run: ``.venv/bin/python bench/creps.py``.
"""

from __future__ import annotations

import os

# One BLAS thread unless the caller says otherwise, as in the test suite. On 2 shared cores OpenBLAS's
# worker threads turned a 1 ms update into ~55 ms whenever the other core was busy (the matrices are tiny).
for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import handover_tutorial  # noqa: E402, F401, I001  (first: the same arithmetic on every CPU)

import platform  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
from scipy.optimize import minimize  # noqa: E402

from handover_tutorial.learn import creps  # noqa: E402
from handover_tutorial.learn.creps import (  # noqa: E402
    creps_dual,
    creps_update,
    linear_features,
    solve_dual,
    standardise_rewards,
    weighted_ml,
)
from handover_tutorial.learn.policy import LinearGaussianPolicy  # noqa: E402

Q = 500
REPEATS = 50
TARGET_MS = 20.0
EPSILON = 0.75
from results_file import no_options, write_results  # noqa: E402


def _problem(seed: int):
    """Q handover samples from the paper's initial policy with a smooth made-up reward."""
    rng = np.random.default_rng(seed)
    policy = LinearGaussianPolicy.initial()
    s = rng.uniform(0.1, 1.0, Q)
    omegas = policy.sample(s, rng)
    z = (omegas - policy.a) / np.sqrt(np.diag(policy.Sigma))
    rewards = -np.sum((z - 0.5 * s[:, None]) ** 2, axis=1)
    return policy, s, omegas, rewards


def _median_ms(fn, repeats=REPEATS) -> float:
    fn()  # warm up caches and imports
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def _solve_without_gradient(r, phi, epsilon=EPSILON, min_eta=1e-6):
    def value(x):
        return creps_dual(np.exp(x[0]), x[1:], r, phi, epsilon)[0]

    bounds = [(np.log(min_eta), None)] + [(None, None)] * phi.shape[1]
    return minimize(value, np.zeros(1 + phi.shape[1]), method="L-BFGS-B", bounds=bounds,
                    options={"maxiter": 1000, "ftol": 1e-12, "gtol": 1e-8})


def _solve_dual_without_gradient(r, phi, epsilon, min_eta=1e-6):
    """:func:`solve_dual`'s contract, solved with finite-difference gradients (for the whole-update timing)."""
    result = _solve_without_gradient(r, phi, epsilon, min_eta)
    return float(np.exp(result.x[0])), result.x[1:].copy(), result


def _update_without_gradient(policy, s, omegas, rewards):
    original = creps.solve_dual
    creps.solve_dual = _solve_dual_without_gradient
    try:
        return creps_update(policy, s, omegas, rewards, EPSILON)
    finally:
        creps.solve_dual = original


def main() -> dict:
    no_options(__doc__)
    policy, s, omegas, rewards = _problem(seed=0)
    r, _ = standardise_rewards(rewards)
    phi = linear_features(s[:, None])
    _, diag = creps_update(policy, s, omegas, rewards, EPSILON)
    eta, theta, _ = solve_dual(r, phi, EPSILON)
    no_grad = _solve_without_gradient(r, phi)

    update_ms = _median_ms(lambda: creps_update(policy, s, omegas, rewards, EPSILON))
    dual_ms = _median_ms(lambda: solve_dual(r, phi, EPSILON))
    dual_fd_ms = _median_ms(lambda: _solve_without_gradient(r, phi))
    update_fd_ms = _median_ms(lambda: _update_without_gradient(policy, s, omegas, rewards))
    fit_ms = _median_ms(lambda: weighted_ml(s[:, None], omegas, diag.weights))

    figures = {
        "Q": Q, "d_omega": policy.dim_omega, "d_s": policy.dim_context, "epsilon": EPSILON,
        "repeats": REPEATS,
        "update_ms": update_ms,
        "target_ms": TARGET_MS,
        "update_over_target": update_ms / TARGET_MS,
        "dual_analytic_gradient_ms": dual_ms,
        "dual_finite_difference_ms": dual_fd_ms,
        "finite_difference_over_analytic": dual_fd_ms / dual_ms,
        "update_finite_difference_ms": update_fd_ms,
        "update_finite_difference_over_analytic": update_fd_ms / update_ms,
        "weighted_ml_ms": fit_ms,
        "iterations_analytic": diag.n_iterations,
        "function_evaluations_finite_difference": int(no_grad.nfev),
        "kl": diag.kl,
        "effective_sample_size": diag.effective_sample_size,
        "eta_difference_between_solvers": abs(float(np.exp(no_grad.x[0])) - eta),
        "blas_threads": os.environ["OPENBLAS_NUM_THREADS"],
        "python": platform.python_version(),
        "machine": platform.machine(),
    }
    print(f"C-REPS update, Q = {Q}, d_ω = {policy.dim_omega}, d_s = {policy.dim_context}, ε = {EPSILON}")
    print(f"  whole update           {update_ms:8.3f} ms   "
          f"({update_ms / TARGET_MS:.2f} of the {TARGET_MS:g} ms target)")
    print(f"  dual, analytic grad    {dual_ms:8.3f} ms   ({diag.n_iterations} L-BFGS-B iterations)")
    print(f"  dual, finite diffs     {dual_fd_ms:8.3f} ms   "
          f"({dual_fd_ms / dual_ms:.1f}x the analytic gradient, {no_grad.nfev} evaluations)")
    print(f"  weighted ML fit        {fit_ms:8.3f} ms")
    print(f"  whole update, finite-difference dual {update_fd_ms:8.3f} ms   "
          f"({update_fd_ms / update_ms:.1f}x the update with the analytic gradient)")
    print(f"  KL = {diag.kl:.4f} (ε = {EPSILON}), "
          f"effective sample size {diag.effective_sample_size:.1f} of {Q}")
    write_results("creps", figures)
    return figures


if __name__ == "__main__":
    main()
