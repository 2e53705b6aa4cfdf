"""How much each kind of feedback tells the GP about the handover (chapters 5, 6 and 8).

C-REPS can only follow what the GP's latent reward gets right. This runs episodes of the paper's initial policy
(s ~ U(0.1, 1.0), ω ~ π(ω|s)) once, then lets three simulated people answer the first E of them in order and
fits the GP as the learning loop does (prior mean 5.5, hyperparameters by the Laplace evidence, two starts):

- "paper's mix": the default rater, absolute ratings mostly for very good or very bad handovers, otherwise a
  noisy preference against the previous one (what ``make run`` uses);
- "noisy rating of each": the same person's noisy absolute rating of every episode;
- "exact rating of each": every episode rated with its true quality, rounded (``learn --rater exact``).

Each fit predicts the latent reward of held-out episodes, and the script prints its correlation with their
true quality (r), and the correlation left once the hand speed's linear effect is taken out of both (r given s):
that part ranks parameter vectors at the same speed, which is all that C-REPS's weights use (its baseline V(s)
removes the rest). Figures are the mean over ``--repeats`` orders of the episodes and rater seeds, side by side
in one run. For scale, it also runs every held-out (s, ω) a second time with another person (another seed): the
correlation of the two runs' true qualities given s says how much of an episode's quality its parameters
decide at all, and its square root bounds the r given s of any model; the same pairs run with a rigid hand
(``sim.human.SKIN_STIFFNESS = None``) show what the skin's compliance does to it. Writes
bench/results/feedback_value.json.

Run: ``.venv/bin/python bench/feedback_value.py [--test N] [--repeats R] [--workers W]``.
"""

from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import handover_tutorial  # noqa: E402, F401, I001  (first: the same arithmetic on every CPU)

from concurrent.futures import ProcessPoolExecutor  # noqa: E402

import numpy as np  # noqa: E402
from results_file import parser_for, whole_number, write_results  # noqa: E402

from handover_tutorial.experiment import gp_inputs  # noqa: E402
from handover_tutorial.feedback.rater import SimulatedRater  # noqa: E402
from handover_tutorial.feedback.records import to_gp_data  # noqa: E402
from handover_tutorial.learn.gp import LatentRewardGP  # noqa: E402
from handover_tutorial.learn.loop import LoopSettings  # noqa: E402
from handover_tutorial.learn.policy import LinearGaussianPolicy  # noqa: E402
from handover_tutorial.sim.human import SKIN_STIFFNESS  # noqa: E402

#: E: the loop's first batch, and after 4 and 9 updates.
SIZES = (40, 80, 130)
RATERS = {
    "paper's mix": lambda seed: SimulatedRater.of_kind("noisy", seed),
    "noisy rating of each": lambda seed: SimulatedRater(seed, absolute_low=10.0, absolute_high=10.0),
    "exact rating of each": lambda seed: SimulatedRater.of_kind("exact", seed),
}


def _episode(job) -> dict:
    speed, omega, seed, rigid = job
    from handover_tutorial.sim import human
    from handover_tutorial.sim.episode import run_episode

    # The person's skin as the simulator has it, or (for the comparison) a rigid hand.
    human.SKIN_STIFFNESS = None if rigid else SKIN_STIFFNESS
    return {"speed": speed, "omega": omega, "metrics": run_episode(omega, speed, seed=seed).metrics.to_dict()}


def _without_speed(values: np.ndarray, speeds: np.ndarray) -> np.ndarray:
    """Residuals of a least-squares line in the hand speed."""
    design = np.column_stack([np.ones_like(speeds), speeds])
    coef = np.linalg.lstsq(design, values, rcond=None)[0]
    return values - design @ coef


def _correlation(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.corrcoef(a, b)[0, 1])


def evaluate(train: list[dict], test: list[dict], rater: SimulatedRater, settings: LoopSettings, seed: int):
    """Feed ``train`` to the rater in order, fit the GP, and score it on ``test``: (r, r given s, answers)."""
    records, previous = [], None
    for k, episode in enumerate(train):
        records += rater.feedback(k, episode["metrics"], episode["speed"], previous)
        previous = (k, episode["metrics"], episode["speed"])
    preferences, ratings = to_gp_data(records, list(range(len(train))))

    def inputs(episodes):
        return gp_inputs(np.array([[e["speed"]] for e in episodes]), np.array([e["omega"] for e in episodes]))

    gp = LatentRewardGP(mean=settings.reward_mean)
    gp.fit(inputs(train), preferences, ratings, n_restarts=settings.gp_restarts, seed=seed)
    predicted = gp.predict(inputs(test))[0]
    truth = np.array([rater.true_quality(e["metrics"], e["speed"]) for e in test])
    speeds = np.array([e["speed"] for e in test])
    r_given_s = _correlation(_without_speed(predicted, speeds), _without_speed(truth, speeds))
    return _correlation(predicted, truth), r_given_s, {"ratings": len(ratings[0]), "preferences": len(preferences)}


def _fisher_interval(r: float, n: int) -> tuple[float, float]:
    """The 95% interval of a correlation r of n pairs (Fisher's z: atanh r ± 1.96 / √(n − 3))."""
    if n <= 3 or not -1.0 < r < 1.0:
        return float("nan"), float("nan")
    half = 1.959963984540054 / np.sqrt(n - 3)
    return float(np.tanh(np.arctanh(r) - half)), float(np.tanh(np.arctanh(r) + half))


def main() -> dict:
    parser = parser_for(__doc__)
    parser.add_argument("--test", type=whole_number(3, 10000), default=100, help="held-out episodes (default 100)")
    parser.add_argument("--repeats", type=whole_number(1, 1000), default=5,
                        help="orders of the episodes and rater seeds (default 5)")
    parser.add_argument("--workers", type=whole_number(1, 64), default=2,
                        help="processes for the simulation (default 2)")
    parser.add_argument("--seed", type=whole_number(0, 2**32 - 1), default=0,
                        help="seed of the episodes drawn (default 0)")
    args = parser.parse_args()
    settings = LoopSettings()
    rng = np.random.default_rng(args.seed)
    policy = LinearGaussianPolicy.initial()
    n = max(SIZES) + args.test
    jobs = []
    for _ in range(n):
        s = float(rng.uniform(settings.context_low, settings.context_high))
        jobs.append((s, policy.sample(np.array([[s]]), rng)[0].tolist(), int(rng.integers(2**31)), False))
    with ProcessPoolExecutor(args.workers) as pool:
        episodes = list(pool.map(_episode, jobs, chunksize=4))
        held_out = jobs[max(SIZES):]
        again = list(pool.map(_episode, [(s, w, seed + 1, False) for s, w, seed, _ in held_out], chunksize=4))
        rigid = [list(pool.map(_episode, [(s, w, seed + k, True) for s, w, seed, _ in held_out], chunksize=4))
                 for k in (0, 1)]
    failures = sum(e["metrics"]["outcome"] != "success" for e in episodes)
    pool_, test = episodes[: max(SIZES)], episodes[max(SIZES):]
    judge = SimulatedRater(0)
    speeds = np.array([e["speed"] for e in test])

    def retest_r(first_runs, second_runs):
        first, second = (np.array([judge.true_quality(e["metrics"], e["speed"]) for e in runs])
                         for runs in (first_runs, second_runs))
        return _correlation(_without_speed(first, speeds), _without_speed(second, speeds))

    retest, retest_rigid = retest_r(test, again), retest_r(*rigid)
    print(f"{len(episodes)} episodes of the initial policy ({failures} failures); GP fitted on the first E in "
          f"order, scored on {len(test)} held out")
    ratio = f", ratio {retest / retest_rigid:.1f}" if retest_rigid > 0.05 else ""
    print(f"the same (s, ω) run twice with different people: r given s = {retest:.2f}, so no model of the "
          f"parameters exceeds r given s = {np.sqrt(max(retest, 0.0)):.2f} (with a rigid hand instead of the "
          f"skin: {retest_rigid:.2f}{ratio})")
    print(f"{'feedback':<24}" + "".join(f"{'E = ' + str(e):>22}" for e in SIZES))
    print(f"{'':<24}" + "".join(f"{'r':>11}{'r given s':>11}" for _ in SIZES))
    figures = {"episodes": len(episodes), "test": len(test), "repeats": args.repeats, "sizes": list(SIZES),
               "failures": failures, "retest_r_given_speed": retest, "retest_r_given_speed_rigid_hand": retest_rigid,
               "raters": {}}
    for name, make_rater in RATERS.items():
        row, entry = f"{name:<24}", {}
        for size in SIZES:
            scores, answers = [], []
            for rep in range(args.repeats):
                order = np.random.default_rng(1000 + rep).permutation(len(pool_))[:size]
                train = [pool_[i] for i in order]
                r, r_s, count = evaluate(train, test, make_rater(7919 + rep), settings, seed=rep)
                scores.append((r, r_s))
                answers.append(count)
            scores = np.array(scores)
            entry[str(size)] = {
                "r": float(scores[:, 0].mean()), "r_given_speed": float(scores[:, 1].mean()),
                "r_given_speed_per_repeat": scores[:, 1].tolist(),
                "ratings": float(np.mean([a["ratings"] for a in answers])),
                "preferences": float(np.mean([a["preferences"] for a in answers])),
            }
            row += f"{scores[:, 0].mean():>11.2f}{scores[:, 1].mean():>11.2f}"
        figures["raters"][name] = entry
        print(row, flush=True)
    mix, each = figures["raters"]["paper's mix"], figures["raters"]["noisy rating of each"]
    exact = figures["raters"]["exact rating of each"]
    # The repeats are paired (the same episodes in the same order and rater seeds for every kind of feedback),
    # so a kind's gain over the paper's mix is read from its per-repeat differences, with their standard error.
    figures["paired_gain_over_mix"] = {}
    for name, other in (("noisy rating of each", each), ("exact rating of each", exact)):
        gains = {}
        for size in SIZES:
            key = str(size)
            diff = np.array(other[key]["r_given_speed_per_repeat"]) - np.array(mix[key]["r_given_speed_per_repeat"])
            se = float(diff.std(ddof=1) / np.sqrt(len(diff))) if len(diff) > 1 else float("nan")
            gains[key] = {"mean": float(diff.mean()), "standard_error": se}
            print(f"E = {size}: r given s, {name} − paper's mix = {diff.mean():+.3f} ± {se:.3f} (standard error "
                  f"over {len(diff)} paired repeats)")
        figures["paired_gain_over_mix"][name] = gains
    if max(SIZES) == len(pool_):
        print(f"(at E = {max(SIZES)} every repeat fits all {len(pool_)} training episodes; only the order and the "
              "answers' noise differ)")
    # A correlation of n pairs carries a sampling error: Fisher's z gives its 95% interval.
    figures["retest_interval95"] = {}
    for label, value in (("skin", retest), ("rigid hand", retest_rigid)):
        low, high = _fisher_interval(value, len(test))
        figures["retest_interval95"][label] = [low, high]
        print(f"retest r given s with the {label}: {value:.2f}, 95% interval {low:.2f} to {high:.2f} "
              f"({len(test)} pairs)")
    for size in SIZES:
        key = str(size)
        base = mix[key]["r_given_speed"]
        if base < 0.05:  # a ratio to (almost) nothing says nothing
            print(f"E = {size}: r given s of the paper's mix is {base:.2f}, too small for a ratio")
            continue
        print(f"E = {size}: r given s, noisy rating of each / paper's mix = "
              f"{each[key]['r_given_speed'] / base:.2f}; exact / paper's mix = "
              f"{exact[key]['r_given_speed'] / base:.2f}")
    write_results("feedback_value", figures)
    return figures


if __name__ == "__main__":
    main()
