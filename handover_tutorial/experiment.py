"""The paper's experiment: the simulated handover, the simulated rater and the learning loop, wired together.

Chapter 8 ("Learning the handover") runs it; ``python -m handover_tutorial learn`` (``make run``) runs it with the
paper's settings (Sec. 4.1): L = 40 episodes before the first update and 10 before each later one, Q = 500
artificial samples, ε = 0.75, H updates, 5 independent trials.

Two raters are available (``rater=``, described in
:data:`~handover_tutorial.feedback.rater.RATER_DESCRIPTIONS`): ``"noisy"``, the simulated person of chapter 5, and
``"exact"``, who rates every episode with its true quality. The exact rater is not in the paper: running both
shows how much the noise of human feedback costs, apart from what the learner itself can reach.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import pathlib
import queue as queue_module
import sys
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import dataclass, replace
from functools import partial

import numpy as np

from handover_tutorial import params as P
from handover_tutorial.feedback.log import FeedbackLog
from handover_tutorial.feedback.rater import RATER_DESCRIPTIONS, SimulatedRater
from handover_tutorial.learn.loop import LoopSettings, TrialResult, run_trial, run_trials
from handover_tutorial.learn.policy import LinearGaussianPolicy
from handover_tutorial.params import PAPER_FINAL_REWARD, PAPER_INITIAL_REWARD  # printed beside ours


def gp_inputs(contexts: np.ndarray, omegas: np.ndarray) -> np.ndarray:
    """GP inputs y = [s, ω] scaled to the unit box: s by its range 0.1-1.0 m/s, ω by the safe bounds.

    contexts: (E, 1) hand speeds in m/s; omegas: (E, 7) in the paper's units. Returns (E, 8).
    """
    contexts = np.reshape(np.asarray(contexts, dtype=float), (len(omegas), -1))
    s = (contexts - P.SPEED_MIN) / (P.SPEED_MAX - P.SPEED_MIN)
    return np.hstack([s, P.unit_box(omegas)])


def simulate(episode_id: int, context: np.ndarray, omega: np.ndarray, seed: int) -> dict:
    """Run one simulated handover; return what the rater and the summary need (small, picklable)."""
    from handover_tutorial.sim.episode import run_episode

    episode = run_episode(omega, float(context[0]), seed=seed)
    return {"speed": float(context[0]), "metrics": episode.metrics.to_dict()}


@dataclass
class _LoggedRater:
    """The simulated rater, whose every episode and answer goes to a feedback log first."""

    rater: SimulatedRater
    log: FeedbackLog | None

    def __call__(self, episode_id, result, context, previous):
        prev = None if previous is None else (previous[0], previous[1]["metrics"], previous[1]["speed"])
        records = self.rater.feedback(episode_id, result["metrics"], result["speed"], previous=prev)
        if self.log is not None:
            quality = self.rater.true_quality(result["metrics"], result["speed"])
            self.log.add_episode(episode_id, float(context[0]), result["omega"], result["metrics"],
                                 {"true_quality": quality})
            for record in records:
                self.log.append(record)
        return records


def one_trial(
    seed: int,
    *,
    settings: LoopSettings,
    out_dir: str | None = None,
    runner=simulate,
    progress_queue=None,
    rater: str = "noisy",
) -> TrialResult:
    """One learning trial with the simulated rater (its seed derived from the trial's).

    rater: one of :data:`~handover_tutorial.feedback.rater.RATER_KINDS`. Writes the trial's feedback log to
    ``out_dir/feedback_seed<seed>.jsonl`` when ``out_dir`` is given.
    """
    rater = SimulatedRater.of_kind(rater, seed + 7919)
    log = None
    if out_dir is not None:
        path = pathlib.Path(out_dir) / f"feedback_seed{seed}.jsonl"
        path.unlink(missing_ok=True)
        log = FeedbackLog(path)

    def run(episode_id, context, omega, episode_seed):
        return {**runner(episode_id, context, omega, episode_seed), "omega": list(map(float, omega))}

    def progress(done, total):
        if progress_queue is not None:
            progress_queue.put((seed, done, total))

    return run_trial(
        run,
        _LoggedRater(rater, log),
        LinearGaussianPolicy.initial(),
        settings,
        seed,
        input_scaling=gp_inputs,
        true_quality=lambda result, context: rater.true_quality(result["metrics"], result["speed"]),
        summarize=lambda result: {"outcome": result["metrics"]["outcome"], "metrics": result["metrics"]},
        progress=progress,
    )


def run_experiment(
    n_trials: int = 5,
    n_updates: int = 10,
    seed: int = 0,
    *,
    settings: LoopSettings | None = None,
    executor: Executor | None = None,
    out_dir: str | None = None,
    runner=simulate,
    progress_queue=None,
    rater: str = "noisy",
) -> dict:
    """Run ``n_trials`` learning trials (seeds seed, seed+1, ...) and summarise them (see :func:`summarize`).

    executor: any concurrent.futures.Executor (a process pool, or a cluster's) to run the trials in parallel.
    runner(episode_id, context, omega, seed) -> {"speed", "metrics"}: the simulated handover by default.
    rater: one of :data:`~handover_tutorial.feedback.rater.RATER_KINDS`.
    """
    SimulatedRater.of_kind(rater, 0)  # a wrong kind fails here, before any trial starts
    settings = replace(settings or LoopSettings(), n_updates=n_updates)
    trial = partial(one_trial, settings=settings, out_dir=out_dir, runner=runner, progress_queue=progress_queue,
                    rater=rater)
    results = run_trials(trial, [seed + k for k in range(n_trials)], executor)
    return summarize(results, settings, rater)


def _policy_arrays(policy: dict) -> tuple[np.ndarray, np.ndarray]:
    return np.asarray(policy["a"], dtype=float), np.asarray(policy["A"], dtype=float).reshape(P.DIM, -1)


#: The middle of the hand speeds μ(s) draws from (m/s): where the table says how far each parameter moved.
MIDDLE_SPEED = 0.5 * (LoopSettings.context_low + LoopSettings.context_high)


def shift_in_initial_std(mean, change_per_speed, speed: float = MIDDLE_SPEED) -> np.ndarray:
    """How far a policy's mean at hand speed ``speed`` (m/s) lies from the initial mean, per parameter, in
    units of the initial policy's standard deviations: (a + A s − a₀) / σ₀.

    mean: a (7,) and change_per_speed: A (7,) per m/s, in the paper's units. C-REPS moves the mean by at most a
    few of the sampling policy's standard deviations per update, so this says how much of the way learning
    went, in the units that its step size is measured in.
    """
    mean = np.asarray(mean, dtype=float)
    change = np.asarray(change_per_speed, dtype=float)
    if mean.shape != (P.DIM,) or change.shape != (P.DIM,):
        raise ValueError(f"mean and change_per_speed must have shape ({P.DIM},); got {mean.shape} and "
                         f"{change.shape}")
    return (mean + change * float(speed) - P.INITIAL_MEAN) / P.INITIAL_STD


def summarize(results: list[TrialResult], settings: LoopSettings, rater: str = "noisy") -> dict:
    """The figures of the paper's Sec. 4.2, averaged over trials (rewards on the 1-10 scale); ``rater`` names
    the simulated rater that gave the feedback."""
    curves = []
    for r in results:
        curves.append({
            "seed": r.seed,
            "episodes": [u.n_episodes for u in r.updates],
            "expected_reward": [u.expected_reward for u in r.updates],
            "true_quality": [u.true_quality for u in r.updates],
            "kl": [u.kl for u in r.updates],
            "effective_sample_size": [u.effective_sample_size for u in r.updates],
            "success_rate": _success_rates(r),
            "policies": [u.policy_before for u in r.updates] + [r.policy],
        })
    first = [c["expected_reward"][0] for c in curves]
    last = [c["expected_reward"][-1] for c in curves]
    first_q = [c["true_quality"][0] for c in curves]
    last_q = [c["true_quality"][-1] for c in curves]
    a = np.mean([_policy_arrays(r.policy)[0] for r in results], axis=0)
    A = np.mean([_policy_arrays(r.policy)[1] for r in results], axis=0)
    paper_a = [P.PAPER_LEARNED_MEAN[n] for n in P.NAMES]
    paper_A = [P.PAPER_LEARNED_SLOPE[n] for n in P.NAMES]
    true_rose = None
    if all(q is not None for q in first_q + last_q):
        true_rose = bool(all(b > a_ for a_, b in zip(first_q, last_q, strict=True)))
    return {
        "settings": {
            "trials": len(results), "updates": settings.n_updates, "first_batch": settings.first_batch,
            "batch": settings.batch, "artificial_samples": settings.n_artificial, "epsilon": settings.epsilon,
            "rater": rater,
        },
        "parameter_names": list(P.NAMES),
        "parameter_units": [p.unit for p in P.PARAMETERS],
        "initial_reward": float(np.mean(first)),
        "final_reward": float(np.mean(last)),
        "initial_true_quality": _mean_or_none(first_q),
        "final_true_quality": _mean_or_none(last_q),
        "improved_in_every_trial": bool(all(b > a_ for a_, b in zip(first, last, strict=True))),
        "true_quality_improved_in_every_trial": true_rose,
        "initial_mean": P.INITIAL_MEAN.tolist(),
        "learned_mean": a.tolist(),
        "learned_A": A[:, 0].tolist(),
        "middle_speed": MIDDLE_SPEED,
        "learned_shift_in_initial_std": shift_in_initial_std(a, A[:, 0]).tolist(),
        "paper": {
            "initial_reward": PAPER_INITIAL_REWARD,
            "final_reward": PAPER_FINAL_REWARD,
            "learned_mean": paper_a,
            "learned_A": paper_A,
            "learned_shift_in_initial_std": shift_in_initial_std(paper_a, paper_A).tolist(),
        },
        "trials": curves,
    }


def _success_rates(result: TrialResult) -> list[float]:
    """The fraction of successful handovers in each batch (the newest L episodes before each update)."""
    rates, start = [], 0
    for update in result.updates:
        batch = result.episodes[start:update.n_episodes]
        rates.append(float(np.mean([e.get("outcome") == "success" for e in batch])) if batch else math.nan)
        start = update.n_episodes
    return rates


def _mean_or_none(values):
    values = [v for v in values if v is not None]
    return float(np.mean(values)) if values else None


def format_table(summary: dict) -> str:
    """Ours beside the paper's, as plain text: the rewards (mean over trials, then each trial), the learned
    policy mean and its change with the hand speed, and how far each parameter moved at the middle speed."""
    settings = summary["settings"]
    notes = []
    rater = settings.get("rater", "noisy")
    if rater != "noisy":
        description = RATER_DESCRIPTIONS.get(rater, "not the paper's feedback")
        notes.append(f"rater = {rater}: {description}")
    if settings["epsilon"] != LoopSettings.epsilon:
        notes.append(f"epsilon = {settings['epsilon']:g} (the paper's: {LoopSettings.epsilon:g})")
    has_truth = summary["initial_true_quality"] is not None
    lines = notes + [
        f"{'':<26}{'ours':>10}{'paper':>10}",
        f"{'expected latent reward':<26}{'':>10}{'':>10}",
        f"{'  initial policy':<26}{summary['initial_reward']:>10.2f}{summary['paper']['initial_reward']:>10.1f}",
        f"{'  after learning':<26}{summary['final_reward']:>10.2f}{'~' + str(summary['paper']['final_reward']):>10}",
    ]
    if has_truth:
        lines += [
            f"{'true quality (rater)':<26}",
            f"{'  initial policy':<26}{summary['initial_true_quality']:>10.2f}{'-':>10}",
            f"{'  after learning':<26}{summary['final_true_quality']:>10.2f}{'-':>10}",
        ]
    header = f"{'each trial (seed)':<26}{'expected latent reward':>24}"
    lines.append(header + (f"{'true quality':>18}" if has_truth else ""))
    for trial in summary["trials"]:
        row = f"{'  ' + str(trial['seed']):<26}{_first_to_last(trial['expected_reward']):>24}"
        if has_truth:
            row += f"{_first_to_last(trial['true_quality']):>18}"
        lines.append(row)
    speed = summary.get("middle_speed", MIDDLE_SPEED)
    lines.append(f"{'learned mean a':<26}{'ours':>9}{'paper':>9}{'initial':>9} {'A (per m/s)':>12}{'paper':>9}"
                 f"  moved at {speed:g} m/s (initial std)")
    ours_shift = shift_in_initial_std(summary["learned_mean"], summary["learned_A"], speed)
    paper_shift = shift_in_initial_std(summary["paper"]["learned_mean"], summary["paper"]["learned_A"], speed)
    for k, p in enumerate(P.PARAMETERS):
        lines.append(
            f"{'  ' + p.name + ' [' + p.unit + ']':<26}{summary['learned_mean'][k]:>9.2f}"
            f"{summary['paper']['learned_mean'][k]:>9.2f}{P.INITIAL_MEAN[k]:>9.2f} "
            f"{summary['learned_A'][k]:>12.2f}{summary['paper']['learned_A'][k]:>9.2f}"
            f"  ours {ours_shift[k]:+5.1f}, paper {paper_shift[k]:+5.1f}"
        )
    n = summary["settings"]["trials"]
    lines.append(f"expected latent reward rose in every one of {n} trials: "
                 + _yes_or_count([t["expected_reward"] for t in summary["trials"]]))
    if has_truth:
        lines.append(f"true quality rose in every one of {n} trials: "
                     + _yes_or_count([t["true_quality"] for t in summary["trials"]]))
    return "\n".join(lines)


def _first_to_last(curve) -> str:
    return f"{curve[0]:.2f} -> {curve[-1]:.2f}"


def _yes_or_count(curves) -> str:
    rose = sum(c[-1] > c[0] for c in curves)
    return "yes" if rose == len(curves) else f"no ({rose} of {len(curves)})"


def example_handovers(summary: dict, static_speed: float = 0.15, dynamic_speed: float = 0.9, seed: int = 0):
    """A static and a dynamic handover with the initial and the learned policy means (the paper's force
    figures compare such pairs)."""
    from handover_tutorial.sim.episode import run_episode

    learned_a = np.asarray(summary["learned_mean"])
    learned_A = np.asarray(summary["learned_A"])
    examples = {}
    for label, speed in (("static", static_speed), ("dynamic", dynamic_speed)):
        examples[f"initial, {label}"] = run_episode(P.INITIAL_MEAN, speed, seed=seed)
        omega = P.clip_to_bounds(learned_a + learned_A * speed)
        examples[f"learned, {label}"] = run_episode(omega, speed, seed=seed)
    return examples


def run_experiment_cli(args: argparse.Namespace) -> int:
    """``python -m handover_tutorial learn``: run, write summary.json, logs and figures, print the table."""
    from tqdm import tqdm

    out = pathlib.Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        print(f"error: cannot create the output folder {out}: {error.strerror or error}", file=sys.stderr)
        return 2
    settings = LoopSettings(n_updates=args.updates, first_batch=args.first_batch, batch=args.batch,
                            n_artificial=args.samples, epsilon=args.epsilon)
    per_trial = settings.first_batch + settings.batch * (settings.n_updates - 1)
    seeds = [args.seed + k for k in range(args.trials)]
    context = multiprocessing.get_context("spawn")
    with context.Manager() as manager, ProcessPoolExecutor(args.workers, mp_context=context) as executor:
        queue = manager.Queue()
        trial = partial(one_trial, settings=settings, out_dir=str(out), progress_queue=queue, rater=args.rater)
        futures = [executor.submit(trial, s) for s in seeds]
        done: dict[int, int] = {}
        with tqdm(total=per_trial * len(seeds), unit="episode", desc="learning", disable=args.no_progress,
                  file=sys.stderr) as bar:
            while not all(f.done() for f in futures) or not queue.empty():
                try:
                    trial_seed, n, _ = queue.get(timeout=0.2)
                except queue_module.Empty:
                    continue
                bar.update(n - done.get(trial_seed, 0))
                done[trial_seed] = n
        results = [f.result() for f in futures]
    summary = summarize(results, settings, args.rater)
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    from handover_tutorial import plots

    plots.save_experiment_figures(summary, out, examples=example_handovers(summary))
    print(format_table(summary))
    print(f"wrote {out / 'summary.json'}, the feedback logs and the figures to {out}/")
    return 0
