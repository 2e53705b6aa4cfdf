"""How the simulated rater scores the paper's initial policy on our simulator (chapter 5).

The paper's GP put the expected latent reward of the hand-tuned initial policy at about 6.8, from its person's
feedback (Sec. 4.2); the rater's one scale constant (``RaterTaste.sensitivity``) is set so that our initial
policy's mean true quality is about that. This draws episodes from the initial policy π(ω|s) over contexts
s ~ U(0.1, 1.0), runs them in the simulator and prints the mean true quality overall, with its standard error
(the quality varies from one episode to the next with the speed, the parameters drawn and the person: 120
episodes read the mean to about ±0.1), and per speed band, with the outcomes; then the mean under the taste of
the "firm" rater, who also minds premature slip (``FIRM_TASTE``), whose own scale constant is set the same way.
Writes bench/results/rater_calibration.json.

Run: ``.venv/bin/python bench/rater_calibration.py [--episodes N] [--seed S]``.
"""

from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import handover_tutorial  # noqa: E402, F401, I001  (first: the same arithmetic on every CPU)

from collections import Counter  # noqa: E402

import numpy as np  # noqa: E402
from results_file import parser_for, whole_number, write_results  # noqa: E402

from handover_tutorial.experiment import PAPER_INITIAL_REWARD  # noqa: E402
from handover_tutorial.feedback.rater import FIRM_TASTE, RaterTaste, true_quality  # noqa: E402
from handover_tutorial.learn.policy import LinearGaussianPolicy  # noqa: E402
from handover_tutorial.sim.episode import run_episode  # noqa: E402

BANDS = ((0.1, 0.4), (0.4, 0.7), (0.7, 1.0))


def main() -> dict:
    parser = parser_for(__doc__)
    parser.add_argument("--episodes", type=whole_number(1, 100000), default=120,
                        help="episodes of the initial policy (default 120)")
    parser.add_argument("--seed", type=whole_number(0, 2**32 - 1), default=0, help="seed (default 0)")
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    policy = LinearGaussianPolicy.initial()
    speeds, qualities, firm, outcomes = [], [], [], []
    for _ in range(args.episodes):
        s = float(rng.uniform(0.1, 1.0))
        omega = policy.sample(np.array([[s]]), rng)[0]
        episode = run_episode(omega, s, seed=int(rng.integers(2**31)))
        speeds.append(s)
        qualities.append(true_quality(episode.metrics, s))
        firm.append(true_quality(episode.metrics, s, FIRM_TASTE))
        outcomes.append(episode.metrics.outcome)
    speeds, qualities, firm = np.array(speeds), np.array(qualities), np.array(firm)
    bands = {}
    for lo, hi in BANDS:
        sel = (speeds >= lo) & (speeds <= hi)
        bands[f"{lo}-{hi} m/s"] = float(qualities[sel].mean()) if sel.any() else None
    figures = {
        "episodes": args.episodes,
        "sensitivity": RaterTaste().sensitivity,
        "mean_true_quality": float(qualities.mean()),
        "standard_error": float(qualities.std(ddof=1) / np.sqrt(len(qualities))) if len(qualities) > 1 else None,
        "paper_initial_reward": PAPER_INITIAL_REWARD,
        "ours_over_paper": float(qualities.mean() / PAPER_INITIAL_REWARD),
        "by_speed": bands,
        "outcomes": dict(Counter(outcomes)),
        "firm": {"sensitivity": FIRM_TASTE.sensitivity, "mean_true_quality": float(firm.mean())},
    }
    error = figures["standard_error"]
    spread = "" if error is None else f" ± {error:.2f} (standard error)"
    print(f"initial policy, {args.episodes} episodes: mean true quality {figures['mean_true_quality']:.2f}{spread} "
          f"(the paper's GP estimate: {PAPER_INITIAL_REWARD}; ratio {figures['ours_over_paper']:.2f})")
    for band, value in bands.items():
        print(f"  {band:<12} " + ("-  (no episode at these speeds)" if value is None else f"{value:.2f}"))
    print(f"  outcomes: {figures['outcomes']}")
    print(f"the \"firm\" rater (minds premature slip; sensitivity {FIRM_TASTE.sensitivity}): mean true quality "
          f"{firm.mean():.2f} on the same episodes")
    write_results("rater_calibration", figures)
    return figures


if __name__ == "__main__":
    main()
