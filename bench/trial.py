"""One whole learning trial with the paper's settings (chapter 8): H = 10 updates, L = 40 then 10, Q = 500.

Runs the real simulated handover with the simulated rater on one core and reports, from the same run, the wall
time of the trial and how it splits between the simulator (episodes) and the learning (GP fits, C-REPS). The
target for one whole trial is under 90 s on one core. Writes bench/results/trial.json.

Run: ``.venv/bin/python bench/trial.py [--updates H] [--seed S]``.
"""

from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import handover_tutorial  # noqa: E402, F401, I001  (first: the same arithmetic on every CPU)

import platform  # noqa: E402
import time  # noqa: E402

from results_file import parser_for, whole_number, write_results  # noqa: E402

from handover_tutorial import experiment  # noqa: E402
from handover_tutorial.learn.loop import LoopSettings  # noqa: E402

TARGET_S = 90.0


def main() -> dict:
    parser = parser_for(__doc__)
    parser.add_argument("--updates", type=whole_number(1, 100), default=10, help="updates H (default 10)")
    parser.add_argument("--seed", type=whole_number(0, 2**32 - 1), default=0, help="the trial's seed (default 0)")
    args = parser.parse_args()

    simulated = {"time": 0.0, "episodes": 0}

    def timed_simulate(episode_id, context, omega, seed):
        t0 = time.perf_counter()
        result = experiment.simulate(episode_id, context, omega, seed)
        simulated["time"] += time.perf_counter() - t0
        simulated["episodes"] += 1
        return result

    t0 = time.perf_counter()
    result = experiment.one_trial(args.seed, settings=LoopSettings(n_updates=args.updates), runner=timed_simulate)
    wall = time.perf_counter() - t0
    learning = wall - simulated["time"]
    figures = {
        "updates": args.updates,
        "episodes": simulated["episodes"],
        "trial_wall_s": wall,
        "simulation_s": simulated["time"],
        "learning_and_rest_s": learning,
        "simulation_share": simulated["time"] / wall,
        "per_episode_s": simulated["time"] / simulated["episodes"],
        "target_s": TARGET_S,
        "wall_over_target": wall / TARGET_S,
        "initial_reward": result.updates[0].expected_reward,
        "final_reward": result.updates[-1].expected_reward,
        "blas_threads": os.environ.get("OMP_NUM_THREADS"),
        "machine": platform.machine(),
        "python": platform.python_version(),
    }
    print(f"one trial, H = {args.updates}: {simulated['episodes']} episodes, {wall:.1f} s wall "
          f"(target < {TARGET_S:.0f} s, ratio {wall / TARGET_S:.2f})")
    print(f"  simulation {simulated['time']:.1f} s ({figures['simulation_share']:.0%}), "
          f"{figures['per_episode_s'] * 1000:.0f} ms per episode; learning and the rest {learning:.1f} s")
    write_results("trial", figures)
    return figures


if __name__ == "__main__":
    main()
