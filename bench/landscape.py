"""Which of the 7 parameters move the true quality in this simulator, one at a time (chapters 5 and 8).

From the paper's initial mean, each parameter alone is set 3 and 1.5 initial standard deviations below and
above it (clipped to the safe bounds), and every vector runs at the hand speeds s = 0.1, 0.28, ..., 1.0 m/s
with the same people (seeds) as the initial mean. For each parameter the script prints the mean true quality
(1-10) at the five values, the change per initial standard deviation around the initial mean (the central
difference over ±1.5 std), the change at the fastest hand speed, and the direction the paper's learned mean
took (Sec. 4.2). It answers two questions the learning curve raises: how much of the quality the learner can
reach by moving each parameter within its exploration, and whether this simulator rewards the directions
that the authors' person did.

Writes bench/results/landscape.json. Run: ``.venv/bin/python bench/landscape.py [--seeds N] [--workers W]``.
"""

from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import handover_tutorial  # noqa: E402, F401, I001  (first: the same arithmetic on every CPU)

from concurrent.futures import ProcessPoolExecutor  # noqa: E402

import numpy as np  # noqa: E402
from results_file import vector_benchmark_options, write_results  # noqa: E402

from handover_tutorial import params as P  # noqa: E402
from handover_tutorial.feedback.rater import true_quality  # noqa: E402

SPEEDS = (0.1, 0.28, 0.46, 0.64, 0.82, 1.0)
#: The steps from the initial mean, in initial standard deviations.
STEPS = (-3.0, -1.5, 0.0, 1.5, 3.0)


def vectors() -> dict[str, list[np.ndarray]]:
    """Parameter name -> the five vectors ω (paper's units), one per step, clipped to the safe bounds."""
    out = {}
    for k, name in enumerate(P.NAMES):
        rows = []
        for step in STEPS:
            omega = P.INITIAL_MEAN.copy()
            omega[k] = np.clip(omega[k] + step * P.INITIAL_STD[k], P.LOWER[k], P.UPPER[k])
            rows.append(omega)
        out[name] = rows
    return out


def _episode(job) -> float:
    omega, speed, seed = job
    from handover_tutorial.sim.episode import run_episode

    return true_quality(run_episode(omega, speed, seed=seed).metrics, speed)


def main() -> dict:
    args = vector_benchmark_options(__doc__)
    grid = vectors()
    centre = STEPS.index(0.0)
    # The initial mean is the same vector for every parameter: run it once.
    unique = [P.INITIAL_MEAN] + [w for rows in grid.values() for i, w in enumerate(rows) if i != centre]
    jobs = [(w, s, 3000 + k) for w in unique for s in SPEEDS for k in range(args.seeds)]
    with ProcessPoolExecutor(args.workers) as pool:
        q = np.array(list(pool.map(_episode, jobs, chunksize=4))).reshape(len(unique), len(SPEEDS), args.seeds)
    by_speed = q.mean(axis=2)  # (vector, speed)
    figures = {"speeds": list(SPEEDS), "seeds_per_speed": args.seeds, "steps_in_initial_std": list(STEPS),
               "initial_mean": {"mean_true_quality": float(by_speed[0].mean()),
                                "by_speed": by_speed[0].tolist()},
               "parameters": {}}
    print(f"initial mean: {by_speed[0].mean():.2f}   by speed {np.array2string(by_speed[0], precision=2)}")
    print(f"{'parameter':<24}{'quality at ' + ', '.join(f'{s:+g}' for s in STEPS) + ' std':>42}"
          f"{'per std':>9}{'at 1 m/s':>10}   paper's learned mean")
    others = iter(range(1, len(unique)))
    for k, (name, rows) in enumerate(grid.items()):
        index = [0 if i == centre else next(others) for i in range(len(STEPS))]
        mean = by_speed[index].mean(axis=1)
        lo, hi = STEPS.index(-1.5), STEPS.index(1.5)
        width = (rows[hi][k] - rows[lo][k]) / P.INITIAL_STD[k]  # in std, after clipping
        per_std = float((mean[hi] - mean[lo]) / width)
        per_std_fast = float((by_speed[index[hi], -1] - by_speed[index[lo], -1]) / width)
        paper = (P.PAPER_LEARNED_MEAN[name] - P.INITIAL_MEAN[k]) / P.INITIAL_STD[k]
        figures["parameters"][name] = {
            "values": [float(w[k]) for w in rows],
            "mean_true_quality": mean.tolist(),
            "by_speed": by_speed[index].tolist(),
            "change_per_initial_std": per_std,
            "change_per_initial_std_at_fastest_speed": per_std_fast,
            "paper_learned_shift_in_initial_std": float(paper),
        }
        unit = P.parameter(name).unit
        print(f"{name + ' [' + unit + ']':<24}{'  '.join(f'{m:5.2f}' for m in mean):>42}"
              f"{per_std:>+9.2f}{per_std_fast:>+10.2f}   {paper:+.1f} std", flush=True)
    write_results("landscape", figures)
    return figures


if __name__ == "__main__":
    main()
