"""What makes the same handover score differently from one person to the next (chapters 4, 5 and 8).

The learner sees each parameter vector once, with one person, so every difference between people at the same
hand speed is noise to it. This script runs the paper's initial mean at s = 0.1, 0.15, ..., 1.0 m/s with N
people each and prints, per speed, the mean true quality and its spread between people (standard deviation),
with the two metrics that carry most of that spread:

- the handover time: its median, its spread, and the share of handovers slower than 0.8 s. Where that share
  is neither 0 nor 1, the episodes fall into two groups at one speed: quick handovers and slow drags, in which
  the person drags the bottle out of fingers that still grip it. The script also prints how the handover
  times differ between touches at which the robot hand was at rest and touches at which it was still coming
  towards the person;
- the peak force rate, as the package measures it and after a running median over 3 samples of the 200 Hz
  wrist record. The median removes a rise and fall within one control period (5 ms), the impulse of contact
  points appearing or vanishing in a rigid-body solver, and keeps every change that lasts two periods or more.
  The share of episodes whose peak falls by more than a quarter without such impulses, and the quality's
  spread when it is computed from that filtered record, say how much of the noise they make.

Writes bench/results/person_spread.json. Run: ``.venv/bin/python bench/person_spread.py [--seeds N]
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
from scipy.ndimage import median_filter  # noqa: E402

from handover_tutorial import params as P  # noqa: E402

SPEEDS = tuple(round(0.1 + 0.05 * k, 2) for k in range(19))
#: A handover slower than this (s) counts as a slow drag (the paper's good ones took 0.4-0.6 s).
SLOW = 0.8
#: A peak that falls by more than this fraction once single samples are removed counts as set by one sample.
ONE_SAMPLE_DROP = 0.25
#: Columns of one episode's figures.
COLUMNS = ("true_quality", "handover_time", "peak_force_rate", "peak_force_rate_without_one_sample_impulses",
           "true_quality_without_one_sample_impulses", "robot_speed_towards_person_at_touch")
#: Below this speed (m/s) towards the person the robot hand counts as at rest when the person touches the bottle.
AT_REST = 0.1


def _episode(job) -> tuple[float, ...]:
    """One episode's figures, in the order of COLUMNS (NaN handover time for a failure)."""
    speed, seed = job
    from handover_tutorial.feedback.rater import true_quality
    from handover_tutorial.sim.episode import run_episode
    from handover_tutorial.sim.metrics import compute_metrics

    ep = run_episode(P.INITIAL_MEAN, speed, seed)
    release = ep.extra["release_time"]
    end = len(ep.time) if release is None else int(np.searchsorted(ep.time, release, side="right"))
    smooth_force = median_filter(ep.wrist_force[:end], size=(3, 1), mode="nearest")
    smooth = compute_metrics(ep.time[:end], smooth_force, ep.wrist_torque[:end], release, ep.metrics.outcome)
    m = ep.metrics
    touch = ep.extra["contact_time"]
    approach = float("nan")
    if touch is not None:
        # The person walks along world +y, so the robot hand comes towards them along -y.
        i = min(int(np.searchsorted(ep.time, touch)), len(ep.time) - 1)
        approach = -float(np.gradient(ep.robot_hand_pos[:, 1], ep.time)[i])
    return (true_quality(m, speed), m.handover_time, m.peak_force_rate, smooth.peak_force_rate,
            true_quality(smooth, speed), approach)


def _spread(x: np.ndarray) -> float:
    """Standard deviation between people (ddof = 1), ignoring NaN."""
    x = x[np.isfinite(x)]
    return float(x.std(ddof=1)) if x.size > 1 else float("nan")


def _handover_group(t: np.ndarray, selected: np.ndarray) -> dict:
    """Share of all handovers (successful ones, finite t) in the group, its median time and share of slow drags."""
    done = np.isfinite(t)
    group = t[done & selected]
    return {
        "share_of_handovers": float(group.size / done.sum()),
        "median_handover_time": float(np.median(group)) if group.size else None,
        "share_slower_than_slow": float((group > SLOW).mean()) if group.size else None,
    }


def main() -> dict:
    args = vector_benchmark_options(__doc__, default_seeds=12, min_seeds=2)  # a spread needs 2 people a speed
    jobs = [(s, 5000 + k) for s in SPEEDS for k in range(args.seeds)]
    with ProcessPoolExecutor(args.workers) as pool:
        out = np.array(list(pool.map(_episode, jobs, chunksize=4)), dtype=float)
    out = out.reshape(len(SPEEDS), args.seeds, len(COLUMNS))
    q, t, rate, rate_smooth, q_smooth, approach = (out[..., i] for i in range(len(COLUMNS)))
    one_sample = rate_smooth < (1 - ONE_SAMPLE_DROP) * rate
    rate_key, rate_smooth_key = "peak_force_rate_spread", "peak_force_rate_spread_without_one_sample_impulses"

    print(f"the paper's initial mean, {args.seeds} people per speed; spread = standard deviation between people")
    print(f"{'speed':>6}{'quality':>9}{'spread':>8}{'time median':>13}{'spread':>8}{f'> {SLOW:g} s':>8}"
          f"{'force rate spread':>19}{'no 1-sample':>13}{'set by 1':>10}{'quality spread no 1-sample':>28}")
    rows = []
    for i, s in enumerate(SPEEDS):
        finite = np.isfinite(t[i])
        row = {
            "speed": s,
            "mean_true_quality": float(q[i].mean()),
            "true_quality_spread": _spread(q[i]),
            "median_handover_time": float(np.median(t[i][finite])) if finite.any() else None,
            "handover_time_spread": _spread(t[i]),
            "share_slower_than_slow": float((t[i][finite] > SLOW).mean()) if finite.any() else None,
            "failures": int((~finite).sum()),
            rate_key: _spread(rate[i]),
            rate_smooth_key: _spread(rate_smooth[i]),
            "share_peak_force_rate_set_by_one_sample": float(one_sample[i].mean()),
            "true_quality_spread_without_one_sample_impulses": _spread(q_smooth[i]),
        }
        rows.append(row)
        median_t = row["median_handover_time"]
        slow = row["share_slower_than_slow"]
        print(f"{s:>6.2f}{row['mean_true_quality']:>9.2f}{row['true_quality_spread']:>8.2f}"
              f"{'-' if median_t is None else f'{median_t:.2f} s':>13}{row['handover_time_spread']:>6.2f} s"
              f"{'-' if slow is None else f'{slow:.0%}':>8}"
              f"{row[rate_key]:>15.0f} N/s{row[rate_smooth_key]:>9.0f} N/s"
              f"{row['share_peak_force_rate_set_by_one_sample']:>10.0%}"
              f"{row['true_quality_spread_without_one_sample_impulses']:>28.2f}")

    def mean_of(key: str) -> float:
        return float(np.nanmean([r[key] for r in rows]))

    # The speeds at which some handovers were quick and others slow drags (by index into SPEEDS).
    mixed = [i for i, r in enumerate(rows) if r["share_slower_than_slow"] not in (None, 0.0, 1.0)]
    two_groups = [SPEEDS[i] for i in mixed]
    spread_q = np.array([r["true_quality_spread"] for r in rows])
    elsewhere = np.setdiff1d(np.arange(len(SPEEDS)), mixed)
    overall = {
        "mean_true_quality": float(q.mean()),
        # Spreads: the mean over speeds of the spread between people at one speed.
        "true_quality_spread": mean_of("true_quality_spread"),
        "true_quality_spread_without_one_sample_impulses": mean_of("true_quality_spread_without_one_sample_impulses"),
        rate_key: mean_of(rate_key),
        rate_smooth_key: mean_of(rate_smooth_key),
        "share_peak_force_rate_set_by_one_sample": float(one_sample.mean()),
        "share_slower_than_slow": float((t[np.isfinite(t)] > SLOW).mean()),
        "speeds_with_quick_and_slow_handovers": two_groups,
        "true_quality_spread_where_quick_and_slow": float(spread_q[mixed].mean()) if mixed else None,
        "true_quality_range_where_quick_and_slow": [float(q[mixed].min()), float(q[mixed].max())] if mixed else None,
        "true_quality_spread_elsewhere": float(spread_q[elsewhere].mean()),
        "robot_at_rest_at_touch": _handover_group(t, approach < AT_REST),
        "robot_moving_towards_person_at_touch": _handover_group(t, approach >= AT_REST),
    }
    print(f"over all speeds: quality {overall['mean_true_quality']:.2f}, spread between people "
          f"{overall['true_quality_spread']:.2f} ({overall['true_quality_spread_without_one_sample_impulses']:.2f} "
          f"without one-sample impulses, whose removal changes the force rate's spread by a factor "
          f"{overall[rate_smooth_key] / overall[rate_key]:.2f})")
    print(f"handovers slower than {SLOW:g} s: {overall['share_slower_than_slow']:.0%}; quick and slow ones at the "
          f"same speed at s = {', '.join(f'{s:g}' for s in two_groups) or 'none'}")
    if two_groups:
        low, high = overall["true_quality_range_where_quick_and_slow"]
        print(f"quality spread at those speeds {overall['true_quality_spread_where_quick_and_slow']:.2f} "
              f"(from {low:.2f} to {high:.2f}), at the others {overall['true_quality_spread_elsewhere']:.2f}")
    for label, key in (("at rest (below", "robot_at_rest_at_touch"),
                       ("moving towards the person (at least", "robot_moving_towards_person_at_touch")):
        g = overall[key]
        if g["median_handover_time"] is None:
            continue
        print(f"robot hand {label} {AT_REST:g} m/s) at the touch: {g['share_of_handovers']:.0%} of handovers, "
              f"median {g['median_handover_time']:.2f} s, {g['share_slower_than_slow']:.0%} slower than {SLOW:g} s")
    figures = {"speeds": list(SPEEDS), "people_per_speed": args.seeds, "slow_handover_s": SLOW,
               "at_rest_m_per_s": AT_REST,
               "one_sample_drop": ONE_SAMPLE_DROP, "by_speed": rows, "overall": overall}
    write_results("person_spread", figures)
    return figures


if __name__ == "__main__":
    main()
