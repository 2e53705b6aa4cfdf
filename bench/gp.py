"""Speed of the GP latent reward on feedback shaped like the experiment's (chapter 6; used by chapter 8's loop).

E episodes with d = 8 inputs (hand speed + 7 parameters, unit box); about 30% get an absolute rating (rounded,
noisy), the others a noisy preference against the previous episode. For E = 40, 140, 500, 1000 it times the
MAP with fixed hyperparameters (``fit(optimize=False)``: the kernel matrix and the MAP, as the experiment calls
it), a full fit (evidence maximisation, with the learning loop's number of starts) and prediction at Q = 500
points, and, side by side in the same run and on the same kernel matrix, the MAP of ``laplace_map`` against the
MAP by the textbook dense form (B = I + W^½ K W^½ with W^½ from an eigendecomposition at every Newton step),
each the best of three runs, to show what the sparse row factor of W saves.

One core: BLAS is held to one thread (as in the test suite and the other benchmarks).

Run: .venv/bin/python bench/gp.py   (figures printed and written to bench/results/gp.json)
"""

from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import handover_tutorial  # noqa: E402, F401, I001  (first: the same arithmetic on every CPU)

import platform  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
from results_file import no_options, write_results  # noqa: E402
from scipy.linalg import cho_solve, cholesky, eigh  # noqa: E402

from handover_tutorial.learn.gp import LatentRewardGP  # noqa: E402
from handover_tutorial.learn.kernels import se_ard  # noqa: E402
from handover_tutorial.learn.laplace import laplace_map, log_likelihood  # noqa: E402
from handover_tutorial.learn.loop import LoopSettings  # noqa: E402

SIZES = (40, 140, 500, 1000)
Q = 500
D = 8
TARGETS = {"map_s_E1000": 0.5, "full_fit_s_E140": 2.0}


def experiment_like(E: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    X = rng.random((E, D))
    w = np.linspace(1.0, 0.2, D)
    f_true = 5.5 + 3.0 * np.sin(np.pi * (X @ w) / w.sum())
    rated = rng.random(E) < 0.3
    rated[0] = True
    idx = np.flatnonzero(rated)
    ratings = (idx, np.clip(np.round(f_true[idx] + rng.normal(0, 0.5, len(idx))), 1, 10))
    prefs = []
    for i in np.flatnonzero(~rated):
        noisy = f_true[i] - f_true[i - 1] + rng.normal(0, 0.7)
        prefs.append([i, i - 1] if noisy > 0 else [i - 1, i])
    return X, f_true, np.array(prefs, dtype=int).reshape(-1, 2), ratings


def dense_reference_map(K, prefs, ratings, sigma_p, sigma_r, mean, tol=1e-8, max_iter=100):
    """The textbook a-form Newton with a symmetric W^½ from eigh (R&W Alg. 3.1 with a full W), for timing."""
    E = len(K)
    a, f = np.zeros(E), np.full(E, mean)

    def J(a_, f_):
        return -log_likelihood(f_, prefs, ratings, sigma_p, sigma_r)[0] + 0.5 * a_ @ (f_ - mean)

    Jc = J(a, f)
    for _ in range(max_iter):
        _, grad, W = log_likelihood(f, prefs, ratings, sigma_p, sigma_r)
        lam, U = eigh(W)
        Ws = (U * np.sqrt(np.maximum(lam, 0.0))) @ U.T
        L = cholesky(np.eye(E) + Ws @ K @ Ws, lower=True)
        b = W @ (f - mean) + grad
        a_new = b - Ws @ cho_solve((L, True), Ws @ (K @ b))
        step = a_new - a
        t = 1.0
        while t > 1e-10:
            a_t = a + t * step
            f_t = mean + K @ a_t
            J_t = J(a_t, f_t)
            if J_t <= Jc:
                break
            t *= 0.5
        done = Jc - J_t <= tol * (1 + abs(J_t))
        a, f, Jc = a_t, f_t, J_t
        if done:
            break
    return f


def best_of(fn, repeats):
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def main() -> dict:
    no_options(__doc__)
    restarts = LoopSettings().gp_restarts
    rows = []
    for E in SIZES:
        X, _, prefs, ratings = experiment_like(E)
        Xq = np.random.default_rng(1).random((Q, D))
        gp = LatentRewardGP(lengthscales=1.0, signal_var=4.0, sigma_p=0.5, sigma_r=0.5)
        t_map, gp = best_of(lambda gp=gp, X=X, p=prefs, r=ratings: gp.fit(X, p, r, optimize=False), 3)
        n_iter = gp.laplace.n_iter
        f_map = gp.latent_reward
        t_pred, _ = best_of(lambda gp=gp, Xq=Xq: gp.predict(Xq), 3)
        K = se_ard(X, X, gp.lengthscales, gp.signal_var) + gp.jitter * np.eye(E)
        mean = gp.laplace.mean
        t_core, core = best_of(lambda K=K, p=prefs, r=ratings, m=mean: laplace_map(K, p, r, 0.5, 0.5, m), 3)
        t_dense, f_dense = best_of(lambda K=K, p=prefs, r=ratings, m=mean: dense_reference_map(K, p, r, 0.5, 0.5, m), 3)
        full = LatentRewardGP()
        t_full, full = best_of(lambda full=full, X=X, p=prefs, r=ratings: full.fit(X, p, r, n_restarts=restarts), 1)
        rows.append({
            "E": E, "n_preferences": len(prefs), "n_ratings": len(ratings[0]), "newton_steps": n_iter,
            "map_s": t_map, "map_on_K_s": t_core, "map_dense_reference_s": t_dense,
            "dense_over_sparse": t_dense / t_core,
            "max_abs_diff_dense_vs_sparse": float(np.max(np.abs(f_dense - core.f))),
            "max_abs_diff_fit_vs_map_on_K": float(np.max(np.abs(core.f - f_map))),
            "full_fit_s": t_full, "predict_Q500_s": t_pred,
            "full_fit_evidence": full.log_evidence,
        })
        r = rows[-1]
        print(f"E={E:5d}  N={r['n_preferences']:4d} M={r['n_ratings']:4d}  MAP {t_map * 1e3:8.1f} ms "
              f"({n_iter} steps; on K {t_core * 1e3:8.1f} ms, dense form {t_dense * 1e3:8.1f} ms, "
              f"×{r['dense_over_sparse']:.1f})  "
              f"full fit {t_full:7.2f} s  predict Q={Q} {t_pred * 1e3:6.1f} ms")
    by_e = {r["E"]: r for r in rows}
    checks = {
        "map_s_E1000": by_e[1000]["map_s"],
        "full_fit_s_E140": by_e[140]["full_fit_s"],
    }
    for name, value in checks.items():
        verdict = "ok" if value < TARGETS[name] else "MISSED"
        print(f"target {name}: {value:.3f} s (< {TARGETS[name]} s) {verdict}")
    result = {
        "rows": rows, "targets_s": TARGETS, "measured_s": checks, "full_fit_restarts": restarts,
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count(),
                    "blas_threads_env": {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")}},
    }
    write_results("gp", result)
    return result


if __name__ == "__main__":
    main()
