"""How far the bottle slides in the robot's fingers before the person's grip has built, per finger slope (ch. 3, 5).

A gentle finger law (a low slope m) is the one direction in which learning gains much on our simulator
(``bench/landscape.py``). This script shows what such handovers look like: it runs the paper's initial mean with
the slope set to 0, 1, 1.75, 2.5, 3.25 and 4 counts/N at six hand speeds with N people each, and prints per
slope and speed the mean true quality and the median premature slip: how far the bottle moved in the robot's
hand from the person's first touch until their own grip had built (the episode's metric ``premature_slip``).
For the three fastest speeds it splits that slip by when it happened: before the person's fingers touched the
bottle (their palm pushing it), before their hand held it firmly (half-way through their grip's build-up,
``sim.human.HOLD_AFTER``; the fingers closing), and after (their first pull drawing it through the robot's
fingers while their grip still builds). The simulated rater does not see any of it (it scores the paper's
metrics: time, force, force rate, torque). It also draws episodes from the paper's initial policy, as
``bench/rater_calibration.py`` does, and prints how many of them slip more than 5 mm.

Writes bench/results/premature_slip.json. Run: ``.venv/bin/python bench/premature_slip.py [--seeds N]
[--workers W]``.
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

SLOPES = (0.0, 1.0, 1.75, 2.5, 3.25, 4.0)
SPEEDS = (0.1, 0.28, 0.46, 0.64, 0.82, 1.0)
#: A slip beyond this (m) is more than the grip settling: the bottle slid through the robot's fingers.
SLIPPED = 0.005
#: Episodes drawn from the initial policy (the calibration's own number) and the seed of their draws.
POLICY_EPISODES = 120
POLICY_SEED = 0
SEED_BASE = 9000


def _episode(job) -> tuple[float, float, float, float]:
    """(true quality, premature slip, slip before the person's fingers touched, slip before their firm hold) of
    one episode, slips in m."""
    omega, speed, seed = job
    from handover_tutorial.feedback.rater import true_quality
    from handover_tutorial.sim.episode import run_episode
    from handover_tutorial.sim.human import HOLD_AFTER
    from handover_tutorial.sim.metrics import slip_in_hand

    episode = run_episode(omega, speed, seed)
    metrics, extra = episode.metrics, episode.extra
    touch, fingers = extra["contact_time"], extra["grip_time"]
    if touch is None or fingers is None:
        return true_quality(metrics, speed), metrics.premature_slip, float("nan"), float("nan")
    hold = fingers + HOLD_AFTER * extra["person"]["close_time"]
    parts = [slip_in_hand(episode.time, episode.robot_hand_pos, episode.robot_hand_orn, episode.bottle_pos,
                          touch, end) for end in (fingers, hold)]
    return true_quality(metrics, speed), metrics.premature_slip, *parts


def _policy_jobs() -> list[tuple[np.ndarray, float, int]]:
    from handover_tutorial.learn.policy import LinearGaussianPolicy

    rng = np.random.default_rng(POLICY_SEED)
    policy = LinearGaussianPolicy.initial()
    jobs = []
    for _ in range(POLICY_EPISODES):
        s = float(rng.uniform(P.SPEED_MIN, P.SPEED_MAX))
        jobs.append((policy.sample(np.array([[s]]), rng)[0], s, int(rng.integers(2**31))))
    return jobs


def main() -> dict:
    args = vector_benchmark_options(__doc__)
    i_slope = P.NAMES.index("finger_slope")
    grid = []
    for slope in SLOPES:
        omega = P.INITIAL_MEAN.copy()
        omega[i_slope] = slope
        grid += [(omega, s, SEED_BASE + k) for s in SPEEDS for k in range(args.seeds)]
    policy_jobs = _policy_jobs()
    with ProcessPoolExecutor(args.workers) as pool:
        out = np.array(list(pool.map(_episode, grid + policy_jobs, chunksize=4)))
    quality = out[: len(grid), 0].reshape(len(SLOPES), len(SPEEDS), args.seeds)
    slip = out[: len(grid), 1].reshape(len(SLOPES), len(SPEEDS), args.seeds)
    before_fingers = out[: len(grid), 2].reshape(slip.shape)
    before_hold = out[: len(grid), 3].reshape(slip.shape)
    policy_q, policy_slip = out[len(grid):, 0], out[len(grid):, 1]

    people = "person" if args.seeds == 1 else "people"
    print(f"premature slip: the paper's initial mean with the slope set, {args.seeds} {people} per speed")
    print(f"  median slip (mm) at hand speeds (m/s); slipped: the share slipping more than {1000 * SLIPPED:.0f} mm")
    print("  slope (counts/N)  mean q |" + "".join(f"{s:6.2f}" for s in SPEEDS) + " | slipped")
    fast = slice(len(SPEEDS) - 3, len(SPEEDS))
    by_slope = {}
    for i, slope in enumerate(SLOPES):
        medians = np.nanmedian(slip[i], axis=1)
        slipped = float(np.mean(slip[i] > SLIPPED))
        print(f"  {slope:16.2f}  {quality[i].mean():6.2f} |" + "".join(f"{1000 * m:6.0f}" for m in medians)
              + f" | {100 * slipped:5.0f}%")
        by_slope[f"{slope:g}"] = {
            "mean_true_quality": float(quality[i].mean()),
            "true_quality_by_speed": quality[i].mean(axis=1).tolist(),
            "median_slip_m_by_speed": medians.tolist(),
            "share_slipped": slipped,
            "fast_speeds_median_slip_m": {
                "before_the_persons_fingers_touched": float(np.nanmedian(before_fingers[i, fast])),
                "before_their_firm_hold": float(np.nanmedian(before_hold[i, fast])),
                "before_their_grip_had_built": float(np.nanmedian(slip[i, fast])),
            },
        }
    print(f"  at {SPEEDS[fast][0]:.2f}-{SPEEDS[-1]:.2f} m/s, median slip (mm) before the person's fingers "
          "touched / before their hand held the bottle firmly / before their grip had built:")
    for slope in SLOPES:
        part = by_slope[f"{slope:g}"]["fast_speeds_median_slip_m"]
        print(f"  {slope:16.2f}  " + " / ".join(f"{1000 * v:.0f}" for v in part.values()))
    slipped = policy_slip > SLIPPED
    print(f"the initial policy's samples ({POLICY_EPISODES}): {100 * slipped.mean():.0f}% slipped more than "
          f"{1000 * SLIPPED:.0f} mm; mean quality {policy_q[slipped].mean():.2f} of those, "
          f"{policy_q[~slipped].mean():.2f} of the others")
    return {
        "speeds": list(SPEEDS),
        "seeds_per_speed": args.seeds,
        "slipped_beyond_m": SLIPPED,
        "slopes": by_slope,
        "initial_policy_samples": {
            "episodes": POLICY_EPISODES,
            "share_slipped": float(slipped.mean()),
            "mean_true_quality_slipped": float(policy_q[slipped].mean()),
            "mean_true_quality_others": float(policy_q[~slipped].mean()),
        },
    }


if __name__ == "__main__":
    write_results("premature_slip", main())
