"""The paper's experiment: the simulated handover, the simulated rater and the learning loop, wired together.

Chapter 8 ("Learning the handover") runs it; ``python -m handover_tutorial learn`` (``make run``,
:mod:`handover_tutorial.learn_command`) runs it with the paper's settings (Sec. 4.1): L = 40 episodes before the
first update and 10 before each later one, Q = 500 artificial samples, ε = 0.75, H updates, 5 independent trials.

Three raters are available (``rater=``, described in
:data:`~handover_tutorial.feedback.rater.RATER_DESCRIPTIONS`): ``"noisy"``, the simulated person of chapter 5;
``"exact"``, who rates every episode with its true quality; and ``"firm"``, who also minds a bottle that slides
through the robot's fingers. The last two are not in the paper: running them beside the first shows how much
the noise of human feedback costs, apart from what the learner itself can reach, and what the rater's taste does.

With an output folder, each trial is kept there as it finishes (:data:`TRIAL_FILE`), and so is the initial
policy's evaluation; ``run_experiment(..., resume=True)`` (``learn --resume``) reuses what an interrupted or
shorter run with the same settings finished, and runs only the rest. A seed's trial is the same bit for bit
either way, so the summary is too.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import pathlib
from collections.abc import Mapping, Sequence
from concurrent.futures import Executor
from contextlib import nullcontext
from dataclasses import asdict, dataclass, replace
from functools import partial

import numpy as np

from handover_tutorial import __version__
from handover_tutorial import params as P
from handover_tutorial.arithmetic import describe as describe_arithmetic
from handover_tutorial.feedback.log import FeedbackLog, describe_differences
from handover_tutorial.feedback.rater import RATER_DESCRIPTIONS, SimulatedRater, true_quality
from handover_tutorial.feedback.records import IMPLIED_PREFERENCES_DESCRIPTION
from handover_tutorial.files import only_writer, write_whole
from handover_tutorial.learn.loop import ARTIFICIAL_REWARDS, LoopSettings, TrialResult, run_trial, run_trials
from handover_tutorial.learn.policy import LinearGaussianPolicy
from handover_tutorial.params import (
    ABOUT_PAPER_FINAL_REWARD,
    EVALUATION_EPISODES,
    EVALUATION_SEED,
    PAPER_FINAL_REWARD,
    PAPER_INITIAL_REWARD,
    PERSON_DESCRIPTIONS,
    PERSON_KINDS,
)

#: Where an experiment's output folder keeps each finished trial and the initial policy's evaluation.
TRIAL_FILE = "trial_seed{seed}.json"
INITIAL_EVALUATION_FILE = "initial_evaluation.json"
#: Each trial's feedback log in the output folder, and the suffix it carries while its trial runs.
FEEDBACK_FILE = "feedback_seed{seed}.jsonl"
RUNNING_SUFFIX = ".running"

#: The GP's inputs in the order of :func:`gp_inputs` (and of its ARD length scales): the context, then ω.
GP_INPUTS = ("hand_speed", *P.NAMES)


def gp_inputs(contexts: np.ndarray, omegas: np.ndarray) -> np.ndarray:
    """GP inputs y = [s, ω] scaled to the unit box: s by its range 0.1-1.0 m/s, ω by the safe bounds.

    contexts: (E, 1) hand speeds in m/s; omegas: (E, 7) in the paper's units. Returns (E, 8).
    """
    contexts = np.reshape(np.asarray(contexts, dtype=float), (len(omegas), -1))
    s = (contexts - P.SPEED_MIN) / (P.SPEED_MAX - P.SPEED_MIN)
    return np.hstack([s, P.unit_box(omegas)])


def _check_person(person) -> str:
    if person not in PERSON_DESCRIPTIONS:
        raise ValueError(f"person = {person!r} is not one of {', '.join(PERSON_KINDS)}")
    return person


def person_of_kind(person: str):
    """The :class:`~handover_tutorial.sim.human.Person` of a kind, or None when the episode's seed draws one."""
    from handover_tutorial.sim.human import Person

    return Person.average() if _check_person(person) == "average" else None


def simulate(episode_id: int, context: np.ndarray, omega: np.ndarray, seed: int, person: str = "varied") -> dict:
    """Run one simulated handover; return what the rater and the summary need (small, picklable).

    episode_id: the episode's number in its trial (unused here: the loop's runner interface passes it);
    context: (1,) the hand speed s in m/s; omega: (7,) the parameters in the paper's units and order
    (:mod:`handover_tutorial.params`); seed: the episode's seed (person, tracker noise).
    person: one of :data:`PERSON_KINDS`; with "varied" the seed draws the person, with "average" it decides
    the tracker's noise only (:meth:`~handover_tutorial.sim.human.Person.average`)."""
    from handover_tutorial.sim.bullet import import_pybullet_quietly

    import_pybullet_quietly()  # a fresh worker process need not greet as its parent has (a no-op after that)
    from handover_tutorial.sim.episode import run_episode

    episode = run_episode(omega, float(context[0]), seed=seed, person=person_of_kind(person))
    return {"speed": float(context[0]), "metrics": episode.metrics.to_dict()}


def evaluation_speeds(n_episodes: int) -> np.ndarray:
    """The hand speeds of an evaluation: the midpoints of ``n_episodes`` equal bins of μ(s) (0.1-1.0 m/s).

    Spread evenly rather than drawn, so that the speed, which alone moves the quality by about 3 points, adds
    no sampling noise to the mean.
    """
    if isinstance(n_episodes, bool) or not isinstance(n_episodes, int | np.integer) or n_episodes < 1:
        raise ValueError(f"n_episodes = {n_episodes!r} must be a whole number of episodes, at least 1")
    n = int(n_episodes)
    low, high = LoopSettings.context_low, LoopSettings.context_high
    return low + (high - low) * (np.arange(n) + 0.5) / n


def evaluate_policy(policy: LinearGaussianPolicy, n_episodes: int = EVALUATION_EPISODES, *,
                    seed: int = EVALUATION_SEED, runner=simulate, quality=None, progress=None) -> dict:
    """A policy's true quality, measured on ``n_episodes`` new episodes that nobody rates.

    The newest batch of a trial (10 episodes at random speeds with random people) reads the true quality with
    a standard error of about 0.2-0.3, and the policy after the last update never runs in the trial at all. This runs
    that policy (its samples, exploration included, as a batch would) at :func:`evaluation_speeds`; ``seed``
    fixes the people and the exploration draws, so two policies evaluated with the same seed meet the same
    people at the same speeds (common random numbers) and their difference is not a difference of draws.

    runner(episode_id, context, omega, seed) -> {"speed", "metrics"}; quality(metrics, speed) -> 1-10, the
    simulated rater's true quality by default; progress(done, total) after each episode.
    Returns {"n_episodes", "mean", "sem" (its standard error, None for one episode), "failures", "seed"}.
    """
    seed = P.validate_seed(seed)
    speeds = evaluation_speeds(n_episodes)
    quality = quality or true_quality
    rng = np.random.default_rng([seed, 0])
    omegas = policy.sample(speeds[:, None], rng)
    people = np.random.default_rng([seed, 1]).integers(2**31, size=len(speeds))
    values, failures = [], 0
    for k, (speed, omega) in enumerate(zip(speeds, omegas, strict=True)):
        result = runner(k, np.array([speed]), omega, int(people[k]))
        values.append(float(quality(result["metrics"], result["speed"])))
        failures += result["metrics"]["outcome"] != "success"
        if progress is not None:
            progress(k + 1, len(speeds))
    values = np.asarray(values)
    sem = float(values.std(ddof=1) / math.sqrt(len(values))) if len(values) > 1 else None
    return {"n_episodes": len(values), "mean": float(values.mean()), "sem": sem, "failures": int(failures),
            "seed": int(seed)}


def evaluate_initial_policy(n_episodes: int = EVALUATION_EPISODES, *, runner=simulate, rater: str = "noisy",
                            progress_queue=None, initial_std: str = "paper") -> dict:
    """:func:`evaluate_policy` of the paper's initial policy (with ``initial_std``'s exploration), with the rater
    kind's true quality."""
    def progress(done, total):
        if progress_queue is not None:
            progress_queue.put(("initial", done, total))

    return evaluate_policy(LinearGaussianPolicy.initial(initial_std), n_episodes, runner=runner,
                           quality=SimulatedRater.of_kind(rater, 0).true_quality, progress=progress)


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
    evaluation_episodes: int = 0,
    kept_with: dict | None = None,
    initial_std: str = "paper",
) -> TrialResult:
    """One learning trial with the simulated rater (its seed derived from the trial's).

    rater: one of :data:`~handover_tutorial.feedback.rater.RATER_KINDS`. Writes the trial's feedback log to
    ``out_dir/feedback_seed<seed>.jsonl`` when ``out_dir`` is given (named ``….jsonl.running`` until the trial
    is done). evaluation_episodes: when > 0, the learned policy is then measured on that many unrated episodes
    (:func:`evaluate_policy`, in ``result.evaluation``).
    kept_with: the experiment's :func:`made_with`; with ``out_dir``, the finished trial is kept there beside it
    (:data:`TRIAL_FILE`), for :func:`finished_results`. initial_std: the initial policy's exploration, one of
    :data:`~handover_tutorial.params.INITIAL_STD_KINDS`.
    """
    evaluation_episodes = _check_evaluation_episodes(evaluation_episodes)
    seed = P.validate_seed(seed)
    rater = SimulatedRater.of_kind(rater, seed + 7919)
    if out_dir is None:
        return _one_trial(seed, settings, None, runner, progress_queue, rater, evaluation_episodes, initial_std)
    # The log grows under a temporary name and replaces an earlier run's log of this seed only when the trial is
    # done, together with its kept result: a stopped run leaves the earlier trial as it was.
    log_path = pathlib.Path(out_dir) / FEEDBACK_FILE.format(seed=seed)
    running = log_path.with_name(log_path.name + RUNNING_SUFFIX)
    running.unlink(missing_ok=True)
    log = FeedbackLog(running)
    # Held open until the end, so that its file's identity (the inode) cannot pass to another file meanwhile.
    with open(running, "rb") as own:
        result = _one_trial(seed, settings, log, runner, progress_queue, rater, evaluation_episodes, initial_std)
        # Another process writing the same trial to the same folder (not through run_experiment, which holds the
        # folder) would have replaced the log: keep nothing rather than this result beside another's log.
        if not running.exists() or running.stat().st_ino != os.fstat(own.fileno()).st_ino:
            raise RuntimeError(f"{running} is no longer this trial's feedback log: another run writing to {out_dir} "
                               "replaced it, so this trial is not kept; run it again, one run per folder")
        # The kept result first, with its log's fingerprint, then the log: a result that cannot be written (a full
        # disk) leaves the earlier trial and its log as they were, and a log that is not the one its result was
        # written with is found out on --resume (finished_results).
        if kept_with is not None:
            _keep(pathlib.Path(out_dir) / TRIAL_FILE.format(seed=seed), kept_with, result.to_dict(),
                  feedback_log=log_fingerprint(running))
    os.replace(running, log_path)
    return result


def log_fingerprint(path) -> dict:
    """The size and SHA-256 of a feedback log, which its kept trial records (a log replaced or cut short after
    the trial was kept no longer matches)."""
    with open(path, "rb") as file:
        return {"bytes": os.fstat(file.fileno()).st_size, "sha256": hashlib.file_digest(file, "sha256").hexdigest()}


def _one_trial(seed, settings, log, runner, progress_queue, rater, evaluation_episodes, initial_std) -> TrialResult:
    def run(episode_id, context, omega, episode_seed):
        return {**runner(episode_id, context, omega, episode_seed), "omega": list(map(float, omega))}

    def progress(done, total):
        if progress_queue is not None:
            progress_queue.put((seed, done, total))

    result = run_trial(
        run,
        _LoggedRater(rater, log),
        LinearGaussianPolicy.initial(initial_std),
        settings,
        seed,
        input_scaling=gp_inputs,
        true_quality=lambda result, context: rater.true_quality(result["metrics"], result["speed"]),
        summarize=lambda result: {"outcome": result["metrics"]["outcome"], "metrics": result["metrics"]},
        progress=progress,
    )
    if evaluation_episodes > 0:
        learned = len(result.episodes)
        evaluation = evaluate_policy(
            LinearGaussianPolicy.from_dict(result.policy), evaluation_episodes, runner=runner,
            quality=rater.true_quality, progress=lambda done, total: progress(learned + done, learned + total))
        result = replace(result, evaluation=evaluation)
    return result


def made_with(settings: LoopSettings, rater: str = "noisy", person: str = "varied",
              evaluation_episodes: int = 0, initial_std: str = "paper") -> dict:
    """Everything a trial's result depends on besides its seed (JSON-ready): a kept trial is reused only under
    the same."""
    return json.loads(json.dumps({"version": __version__, "settings": asdict(settings), "rater": rater,
                                  "person": person, "evaluation_episodes": int(evaluation_episodes),
                                  "initial_std": initial_std}))


def _keep(path: pathlib.Path, record: dict, content: dict, feedback_log: dict | None = None) -> None:
    # Written whole or not at all: a run stopped mid-write leaves no half file behind.
    kept = {"made_with": record, "result": content}
    if feedback_log is not None:
        kept["feedback_log"] = feedback_log
    text = json.dumps(kept)
    write_whole(path, lambda part: part.write_text(text, encoding="utf-8"))


def _with_later_defaults(kept):
    # A setting added to the package after a result was kept is missing from its record. Every new setting's
    # default does what the package did before the setting existed, so the missing value is that default.
    if not isinstance(kept.get("settings"), dict):
        return kept
    defaults = made_with(LoopSettings())
    return {**defaults, **kept, "settings": {**defaults["settings"], **kept["settings"]}}


def _read_kept(path: pathlib.Path, record: dict):
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        kept, content = data["made_with"], data["result"]
        if not (isinstance(kept, dict) and isinstance(content, dict)):
            raise TypeError("its record or its result is not a JSON object")
        # (absent in trials kept before the package recorded it; trials_beside_another_log compares it)
        if not isinstance(data.get("feedback_log", {}), dict):
            raise TypeError("its feedback_log entry is not a JSON object")
    except (OSError, ValueError, KeyError, TypeError) as error:
        why = f"it has no {error.args[0]!r} entry" if isinstance(error, KeyError) else str(error)
        raise ValueError(f"cannot reuse {path}: it is not a result this package kept ({why}); delete it, or "
                         "run without resume") from None
    kept = _with_later_defaults(kept)
    if kept != record:
        raise ValueError(f"cannot reuse {path}: it was made with other settings "
                         f"({describe_differences(kept, record)}); choose another output folder, or run without "
                         "resume to replace it")
    return content


def _number(value, what: str, *, optional: bool = False) -> None:
    if value is None and optional:
        return
    number = P.as_real(value)
    if number is None or not math.isfinite(number):
        raise ValueError(f"{what} = {value!r} is not a finite number")


def _check_evaluation(evaluation, n_episodes: int, what: str) -> None:
    """A kept evaluation (:func:`evaluate_policy`'s result) of ``n_episodes`` episodes, with what the summary
    reads of it; ValueError naming ``what`` and the entry if not."""
    if not isinstance(evaluation, dict):
        raise ValueError(f"{what} is missing")
    if evaluation.get("n_episodes") != n_episodes:
        raise ValueError(f"{what} has n_episodes = {evaluation.get('n_episodes')!r}, the run asks for {n_episodes}")
    _number(evaluation.get("mean"), f"{what}'s mean")
    _number(evaluation.get("sem"), f"{what}'s sem", optional=n_episodes == 1)
    failures = evaluation.get("failures")
    if isinstance(failures, bool) or not isinstance(failures, int) or not 0 <= failures <= n_episodes:
        raise ValueError(f"{what} has failures = {failures!r}, not a count in [0, {n_episodes}]")


def _checked_trial(trial: TrialResult, seed: int, record: dict) -> TrialResult:
    """The kept trial, if it holds what the summary reads: its seed, every update, the policy, the episodes."""
    settings = LoopSettings(**record["settings"])
    if trial.seed != seed:
        raise ValueError(f"it holds the trial of seed {trial.seed}")
    if len(trial.updates) != settings.n_updates:
        raise ValueError(f"it holds {len(trial.updates)} of the {settings.n_updates} updates")
    for u in trial.updates:
        for name in ("expected_reward", "expected_reward_std", "kl", "effective_sample_size"):
            _number(getattr(u, name), f"update {u.update}'s {name}")
        _number(u.true_quality, f"update {u.update}'s true_quality", optional=True)
        LinearGaussianPolicy.from_dict(u.policy_after)
    LinearGaussianPolicy.from_dict(trial.policy)
    if len(trial.episodes) != settings.total_episodes:
        raise ValueError(f"it holds {len(trial.episodes)} of the {settings.total_episodes} episodes")
    if record["evaluation_episodes"]:
        _check_evaluation(trial.evaluation, record["evaluation_episodes"], "its learned policy's evaluation")
    return trial


def trials_without_log(out_dir, seeds) -> list[int]:
    """The seeds among ``seeds`` whose trial ``out_dir`` keeps (:data:`TRIAL_FILE`) without its feedback log."""
    out_dir = pathlib.Path(out_dir)
    return [int(s) for s in seeds if (out_dir / TRIAL_FILE.format(seed=s)).exists()
            and not (out_dir / FEEDBACK_FILE.format(seed=s)).exists()]


def trials_beside_another_log(out_dir, seeds) -> dict[int, str]:
    """The seeds among ``seeds`` whose kept trial stands beside a feedback log that is not the one it wrote, with
    what differs: the log was cut short or edited, or another run's log stayed there (a run stopped between
    keeping the trial and moving its log into place). Trials kept before the package recorded their log's size
    and SHA-256 are not in it."""
    out_dir = pathlib.Path(out_dir)
    found = {}
    for seed in seeds:
        trial, log = out_dir / TRIAL_FILE.format(seed=seed), out_dir / FEEDBACK_FILE.format(seed=seed)
        if not (trial.exists() and log.exists()):
            continue
        try:
            fingerprint = json.loads(trial.read_text(encoding="utf-8")).get("feedback_log")
        except (OSError, ValueError, AttributeError):  # a trial file that is not one: finished_results says so
            continue
        if isinstance(fingerprint, dict):
            now = log_fingerprint(log)
            if now != fingerprint:
                found[int(seed)] = (f"{now['bytes']} bytes, the trial's log had {fingerprint.get('bytes')!r}"
                                    if now["bytes"] != fingerprint.get("bytes") else "another content")
    return found


def finished_results(out_dir, seeds, record: dict) -> tuple[dict[int, TrialResult], dict | None]:
    """What ``out_dir`` keeps from an earlier run made with ``record`` (:func:`made_with`): the finished trials
    among ``seeds``, by seed, and the initial policy's evaluation (None when not kept or not asked for). A kept
    result made with other settings, or a file that is not one, raises ValueError naming the file (and the
    settings that differ); nothing is changed or deleted. A trial whose feedback log is missing
    (:func:`trials_without_log`) or that stands beside a log it did not write (:func:`trials_beside_another_log`)
    is not reused: it runs again, which writes its log and the same result."""
    out_dir = pathlib.Path(out_dir)
    run_again = {*trials_without_log(out_dir, seeds), *trials_beside_another_log(out_dir, seeds)}
    trials = {}
    for seed in seeds:
        path = out_dir / TRIAL_FILE.format(seed=seed)
        content = _read_kept(path, record)
        if content is None or int(seed) in run_again:
            continue
        try:
            trials[int(seed)] = _checked_trial(TrialResult.from_dict(content), int(seed), record)
        except (KeyError, TypeError, ValueError) as error:
            raise ValueError(f"cannot reuse {path}: its trial is incomplete ({error}); delete it, or run without "
                             "resume") from None
    initial = None
    if record["evaluation_episodes"]:
        path = out_dir / INITIAL_EVALUATION_FILE
        initial = _read_kept(path, record)
        if initial is not None:
            try:
                _check_evaluation(initial, record["evaluation_episodes"], "its evaluation")
            except ValueError as error:
                raise ValueError(f"cannot reuse {path}: {error}; delete it, or run without resume") from None
    return trials, initial


def run_experiment(
    n_trials: int = 5,
    n_updates: int | None = None,
    seed: int = 0,
    *,
    settings: LoopSettings | None = None,
    executor: Executor | None = None,
    out_dir: str | None = None,
    runner=simulate,
    progress_queue=None,
    rater: str = "noisy",
    evaluation_episodes: int = 0,
    person: str = "varied",
    resume: bool = False,
    initial_std: str = "paper",
) -> dict:
    """Run ``n_trials`` learning trials (seeds seed, seed+1, ...) and summarise them (see :func:`summarize`).

    n_updates: H, the policy updates of each trial; None takes ``settings.n_updates`` (10 without settings: the
    paper does not say how many it ran), and a number replaces it. settings: the loop's other settings (the
    paper's by default).
    executor: any concurrent.futures.Executor (a process pool, or a cluster's) to run the trials in parallel.
    Each trial is submitted as one picklable call that writes its own files to ``out_dir`` (made absolute here),
    so the executor's workers must see the same file system. When a trial raises, or a Ctrl-C comes (a
    notebook's stop button), the trials not yet started are cancelled, the running ones are waited for (their
    files are written while the folder is still held), and the error (or the KeyboardInterrupt) is raised, an
    error with a note naming the trial's seed and, where it came from an episode, the episode's id and seed.
    runner(episode_id, context, omega, seed) -> {"speed", "metrics"}: the simulated handover by default.
    rater: one of :data:`~handover_tutorial.feedback.rater.RATER_KINDS`. evaluation_episodes: when > 0, the
    initial policy and each trial's learned policy are measured on that many unrated episodes
    (:func:`evaluate_policy`). person: one of :data:`PERSON_KINDS`, who takes the bottle in every episode of
    the simulated handover, the evaluations' included ("varied", the paper's situation, for any other runner).
    out_dir: keeps each trial's feedback log, the finished trials and the initial policy's evaluation; a run
    without ``resume`` starts over and replaces what the folder keeps for its seeds, each file as its new
    content is complete, so a run stopped half-way leaves the earlier run's unfinished trials as they were.
    While it runs, the process holds ``out_dir`` (:func:`~handover_tutorial.files.only_writer`): a second run on
    the same folder from another process raises :class:`~handover_tutorial.files.FolderInUse` before it writes.
    resume: reuse the trials and the evaluation that ``out_dir`` keeps from a run with the same settings
    (:func:`finished_results`) and run only the rest; kept results made with other settings raise ValueError
    before anything runs. initial_std: the initial policy's exploration, one of
    :data:`~handover_tutorial.params.INITIAL_STD_KINDS` (``"paper"``, Sec. 4.1, or the authors' code's).
    progress_queue: None, or a queue whose ``put`` receives ``(seed, episodes done, episodes in all)`` after
    each episode of the trial of that seed, and ``("initial", done, all)`` from the initial policy's
    evaluation. It must reach the workers: a ``queue.Queue`` serves a thread pool or no executor, a
    ``multiprocessing.Manager().Queue()`` a process pool on this machine.
    """
    SimulatedRater.of_kind(rater, 0)  # a wrong kind fails here, before any trial starts
    LinearGaussianPolicy.initial(initial_std)  # and so does a wrong initial std
    seed = P.validate_seed(seed)
    if isinstance(n_trials, bool) or not isinstance(n_trials, int | np.integer) or n_trials < 1:
        raise ValueError(f"n_trials = {n_trials!r} must be an integer >= 1")
    evaluation_episodes = _check_evaluation_episodes(evaluation_episodes)
    if _check_person(person) != "varied":
        if runner is not simulate:
            raise ValueError(f"person = {person!r} chooses the person of the simulated handover; "
                             "another runner brings its own")
        runner = partial(simulate, person=person)
    settings = settings or LoopSettings()
    if n_updates is not None:
        settings = replace(settings, n_updates=n_updates)
    record = made_with(settings, rater, person, evaluation_episodes, initial_std)
    if not isinstance(resume, bool | np.bool_):
        raise ValueError(f"resume = {resume!r} must be True or False")
    if resume and out_dir is None:
        raise ValueError("resume = True needs out_dir, the folder of the earlier run")
    seeds = [seed + k for k in range(n_trials)]
    if out_dir is not None:
        # Absolute, so that a worker with another working directory writes to the same folder.
        out_dir = str(pathlib.Path(out_dir).resolve())
        pathlib.Path(out_dir).mkdir(parents=True, exist_ok=True)
    # A second run on the same folder stops here, before it writes anything.
    with nullcontext() if out_dir is None else only_writer(out_dir):
        return _run_experiment(seeds, settings, record, executor, out_dir, runner, progress_queue, rater,
                               evaluation_episodes, person, resume, initial_std)


def _run_experiment(seeds, settings, record, executor, out_dir, runner, progress_queue, rater, evaluation_episodes,
                    person, resume, initial_std) -> dict:
    evaluation_file = None if out_dir is None else pathlib.Path(out_dir) / INITIAL_EVALUATION_FILE
    reused, initial = {}, None
    if resume:
        reused, initial = finished_results(out_dir, seeds, record)
        if progress_queue is not None:
            per_trial = settings.total_episodes + evaluation_episodes
            for kept in reused:
                progress_queue.put((kept, per_trial, per_trial))
            if initial is not None:
                progress_queue.put(("initial", evaluation_episodes, evaluation_episodes))
    trial = partial(one_trial, settings=settings, out_dir=out_dir, runner=runner, progress_queue=progress_queue,
                    rater=rater, evaluation_episodes=evaluation_episodes, kept_with=record,
                    initial_std=initial_std)
    job = partial(evaluate_initial_policy, evaluation_episodes, runner=runner, rater=rater,
                  progress_queue=progress_queue, initial_std=initial_std)
    needs_evaluation = evaluation_episodes and initial is None
    # On an executor the initial policy's evaluation runs beside the trials.
    pending = executor.submit(job) if needs_evaluation and executor is not None else None
    try:
        ran = run_trials(trial, [s for s in seeds if s not in reused], executor)
    except BaseException:
        # A failed trial ends the run; an initial evaluation that is already done is kept for a resume.
        if pending is not None and not pending.cancel() and pending.done() and pending.exception() is None:
            if evaluation_file is not None:
                _keep(evaluation_file, record, pending.result())
        raise
    by_seed = {**reused, **{r.seed: r for r in ran}}
    if needs_evaluation:
        initial = pending.result() if pending is not None else job()
        if evaluation_file is not None:
            _keep(evaluation_file, record, initial)
    return summarize([by_seed[s] for s in seeds], settings, rater, initial_evaluation=initial, person=person,
                     initial_std=initial_std)


def _check_evaluation_episodes(value) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 0:
        raise ValueError(f"evaluation_episodes = {value!r} must be an integer >= 0 (0 skips the evaluation)")
    return int(value)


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


def summarize(results: list[TrialResult], settings: LoopSettings, rater: str = "noisy", *,
              initial_evaluation: dict | None = None, person: str = "varied", initial_std: str = "paper") -> dict:
    """The figures of the paper's Sec. 4.2, averaged over trials (rewards on the 1-10 scale); ``rater`` names
    the simulated rater that gave the feedback, ``person`` who took the bottle (:data:`PERSON_KINDS`),
    ``initial_std`` the initial policy's exploration (:data:`~handover_tutorial.params.INITIAL_STD_KINDS`).
    initial_evaluation: :func:`evaluate_policy` of the initial policy, to set beside the trials' ``evaluation``
    of their learned policies (both or neither).

    ``goal`` counts the trials whose figure after learning reached about the paper's 8
    (:data:`~handover_tutorial.params.ABOUT_PAPER_FINAL_REWARD` or more): the GP's estimate, the newest batch's
    true quality and the learned policy's evaluation (None where the figure is not known)."""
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
            "learned_policy_evaluation": r.evaluation,
            # What the GP's evidence chose at each update: its ARD length scales over GP_INPUTS (unit box), the
            # signal variance and the noise levels (plots.gp_length_scales draws them).
            "gp_hyperparameters": [u.hyperparameters for u in r.updates],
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
    evaluations = [r.evaluation for r in results]
    if any((e is None) != (initial_evaluation is None) for e in evaluations):
        raise ValueError("initial_evaluation and every trial's evaluation must be given together, or none")
    evaluated = None
    if initial_evaluation is not None:
        learned = [e["mean"] for e in evaluations]
        evaluated = {
            "n_episodes": initial_evaluation["n_episodes"],
            "initial_policy": initial_evaluation,
            "learned_policy_mean": float(np.mean(learned)),
            "better_in_every_trial": bool(all(q > initial_evaluation["mean"] for q in learned)),
        }

    def reached(values):
        return None if any(v is None for v in values) else int(sum(v >= ABOUT_PAPER_FINAL_REWARD for v in values))

    goal = {
        "threshold": ABOUT_PAPER_FINAL_REWARD,
        "expected_reward": reached(last),
        "true_quality": reached(last_q),
        "learned_policy": None if evaluated is None else reached([e["mean"] for e in evaluations]),
    }
    return {
        "settings": {
            "trials": len(results), "updates": settings.n_updates, "first_batch": settings.first_batch,
            "batch": settings.batch, "artificial_samples": settings.n_artificial, "epsilon": settings.epsilon,
            "rater": rater, "person": _check_person(person),
            "implied_preferences": bool(settings.implied_preferences), "initial_std": initial_std,
            "artificial_rewards": settings.artificial_rewards,
        },
        "arithmetic": describe_arithmetic(),  # same seed, same figures: on which code paths they were made
        "parameter_names": list(P.NAMES),
        "gp_inputs": list(GP_INPUTS),
        "parameter_units": [p.unit for p in P.PARAMETERS],
        "initial_reward": float(np.mean(first)),
        "final_reward": float(np.mean(last)),
        "initial_true_quality": _mean_or_none(first_q),
        "final_true_quality": _mean_or_none(last_q),
        "improved_in_every_trial": bool(all(b > a_ for a_, b in zip(first, last, strict=True))),
        "true_quality_improved_in_every_trial": true_rose,
        "evaluation": evaluated,
        "goal": goal,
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


def length_scales_per_update(summary: dict) -> tuple[list[str], list[np.ndarray]]:
    """The GP's inputs (``summary["gp_inputs"]``) and, per trial, the ARD length scales that the evidence chose
    at each update, an (updates, inputs) array in unit-box units (from ``trials[k]["gp_hyperparameters"]``).

    Raises ValueError for a summary without them (one written by an earlier version of the package) or with
    the wrong number of length scales."""
    trials = summary["trials"]
    if any(not t.get("gp_hyperparameters") for t in trials) or "gp_inputs" not in summary:
        raise ValueError("the summary has no GP hyperparameters per update (trials[k]['gp_hyperparameters']); "
                         "a summary written by an earlier version of the package lacks them: run the experiment "
                         "again")
    names = list(summary["gp_inputs"])
    for t in trials:
        for h in t["gp_hyperparameters"]:
            if np.shape(h["lengthscales"]) != (len(names),):
                raise ValueError(f"trial {t['seed']} has length scales {h['lengthscales']}: each update needs "
                                 f"{len(names)} length scales, one per input ({', '.join(names)})")
    return names, [np.array([h["lengthscales"] for h in t["gp_hyperparameters"]], dtype=float) for t in trials]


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


def check_summary(summary, keys: Sequence[str] = ("settings", "trials")) -> Mapping:
    """``summary`` if it is what :func:`summarize` returns (a dict with these keys
    and at least one trial), else ValueError saying what it is instead."""
    if not isinstance(summary, Mapping):
        raise ValueError(f"summary must be the dict that run_experiment returns (or summary.json read back); got "
                         f"a {type(summary).__name__}")
    missing = [key for key in keys if key not in summary]
    if missing:
        raise ValueError(f"summary has no {', '.join(map(repr, missing))}: it is not what run_experiment returns "
                         f"(its keys: {', '.join(map(str, list(summary)[:8])) or 'none'})")
    if "trials" in keys and (not isinstance(summary["trials"], Sequence) or len(summary["trials"]) == 0):
        raise ValueError("summary['trials'] must list at least one trial")
    return summary


def format_table(summary: dict) -> str:
    """Ours beside the paper's, as plain text: the rewards (mean over trials, then each trial), the learned
    policy mean and its change with the hand speed, and how far each parameter moved at the middle speed."""
    settings = check_summary(summary)["settings"]
    notes = []
    rater = settings.get("rater", "noisy")
    if rater != "noisy":
        description = RATER_DESCRIPTIONS.get(rater, "not the paper's feedback")
        notes.append(f"rater = {rater}: {description}")
    person = settings.get("person", "varied")
    if person != "varied":
        description = PERSON_DESCRIPTIONS.get(person, "not the paper's situation")
        notes.append(f"person = {person}: {description}")
    initial_std = settings.get("initial_std", "paper")
    if initial_std != "paper":
        description = P.INITIAL_STD_DESCRIPTIONS.get(initial_std, "not the paper's")
        notes.append(f"initial std = {initial_std}: {description}")
    if settings.get("implied_preferences", False):
        notes.append(f"implied preferences: {IMPLIED_PREFERENCES_DESCRIPTION}")
    artificial = settings.get("artificial_rewards", "mean")
    if artificial != "mean":
        notes.append(f"artificial rewards = {artificial}: {ARTIFICIAL_REWARDS.get(artificial, 'not the mean')}")
    if settings["epsilon"] != LoopSettings.epsilon:
        notes.append(f"epsilon = {settings['epsilon']:g} (the paper's: {LoopSettings.epsilon:g})")
    has_truth = summary["initial_true_quality"] is not None
    # The curve's last point is the batch run with the policy of the update before the last: after one update no
    # rated batch has run a learned policy, and "after learning" would be the initial policy again.
    one_update = summary["settings"].get("updates") == 1
    if one_update:
        notes.append("one update: every rated batch ran the initial policy, so no rated figure shows learning "
                     "(the learned policy runs only in the evaluation, --eval-episodes)")

    def after(value: float) -> str:
        return f"{'-' if one_update else format(value, '.2f'):>10}"

    lines = notes + [
        f"{'':<26}{'ours':>10}{'paper':>10}",
        f"{'expected latent reward':<26}{'':>10}{'':>10}",
        f"{'  initial policy':<26}{summary['initial_reward']:>10.2f}{summary['paper']['initial_reward']:>10.1f}",
        f"{'  after learning':<26}{after(summary['final_reward'])}{'~' + str(summary['paper']['final_reward']):>10}",
    ]
    if has_truth:
        lines += [
            f"{'true quality (rater)':<26}",
            f"{'  initial policy':<26}{summary['initial_true_quality']:>10.2f}{'-':>10}",
            f"{'  after learning':<26}{after(summary['final_true_quality'])}{'-':>10}",
        ]
    evaluation = summary.get("evaluation")
    if evaluation:
        initial = evaluation["initial_policy"]
        lines += [
            f"true quality on {evaluation['n_episodes']} unrated episodes at evenly spread speeds",
            f"{'  initial policy':<26}{initial['mean']:>10.2f}{'-':>10}   ({_plus_minus(initial['sem'])} s.e.)",
            f"{'  learned policy':<26}{evaluation['learned_policy_mean']:>10.2f}{'-':>10}",
        ]
    header = f"{'each trial (seed)':<26}{'expected latent reward':>24}"
    lines.append(header + (f"{'true quality':>18}" if has_truth else "")
                 + (f"{'learned policy, evaluated':>28}" if evaluation else ""))
    for trial in summary["trials"]:
        row = f"{'  ' + str(trial['seed']):<26}{_first_to_last(trial['expected_reward']):>24}"
        if has_truth:
            row += f"{_first_to_last(trial['true_quality']):>18}"
        if evaluation:
            e = trial["learned_policy_evaluation"]
            row += f"{e['mean']:>20.2f} {_plus_minus(e['sem'])}"
        lines.append(row)
    speed = summary.get("middle_speed", MIDDLE_SPEED)
    yardstick = "initial std" if initial_std == "paper" else "the paper's initial std"  # shift_in_initial_std's
    lines.append(f"{'learned mean a':<26}{'ours':>9}{'paper':>9}{'initial':>9} {'A (per m/s)':>12}{'paper':>9}"
                 f"  moved at {speed:g} m/s ({yardstick})")
    ours_shift = shift_in_initial_std(summary["learned_mean"], summary["learned_A"], speed)
    paper_shift = shift_in_initial_std(summary["paper"]["learned_mean"], summary["paper"]["learned_A"], speed)
    for k, p in enumerate(P.PARAMETERS):
        # "~": the paper's words ("almost 100 N/m lower"), not a figure it gives
        paper_a = ("~" if p.name in P.PAPER_LEARNED_APPROXIMATE else "") + f"{summary['paper']['learned_mean'][k]:.2f}"
        lines.append(
            f"{'  ' + p.name + ' [' + p.unit + ']':<26}{summary['learned_mean'][k]:>9.2f}{paper_a:>9}"
            f"{P.INITIAL_MEAN[k]:>9.2f} "
            f"{summary['learned_A'][k]:>12.2f}{summary['paper']['learned_A'][k]:>9.2f}"
            f"  ours {ours_shift[k]:+5.1f}, paper {paper_shift[k]:+5.1f}"
        )
    n = summary["settings"]["trials"]
    seeds = [t["seed"] for t in summary["trials"]]
    if not one_update:
        lines.append(f"expected latent reward rose in every one of {n} trials: "
                     + _yes_or_count([t["expected_reward"] for t in summary["trials"]], seeds))
    if has_truth and not one_update:
        lines.append(f"true quality rose in every one of {n} trials: "
                     + _yes_or_count([t["true_quality"] for t in summary["trials"]], seeds))
    if evaluation:
        start = evaluation["initial_policy"]["mean"]
        lines.append(f"learned policy evaluated better than the initial one in every one of {n} trials: "
                     + _yes_or_count([[start, t["learned_policy_evaluation"]["mean"]] for t in summary["trials"]],
                                     seeds))
    goal = summary.get("goal")
    if goal:
        counts = [("GP estimate", None if one_update else goal["expected_reward"]),
                  ("newest batch's true quality", None if one_update else goal["true_quality"]),
                  ("learned policy evaluated", goal["learned_policy"])]
        counted = [f"{name} {count}" for name, count in counts if count is not None]
        if counted:
            lines.append(f"trials that reached about 8 ({goal['threshold']:g} or more) after learning, of {n}: "
                         + ", ".join(counted))
    return "\n".join(lines)


def _plus_minus(sem) -> str:
    return "± -" if sem is None else f"± {sem:.2f}"


def _first_to_last(curve) -> str:
    return f"{curve[0]:.2f} -> {curve[-1]:.2f}"


def _yes_or_count(curves, seeds) -> str:
    rises = [c[-1] - c[0] for c in curves]
    rose = sum(rise > 0 for rise in rises)
    if rose < len(curves):
        return f"no ({rose} of {len(curves)})"
    # A rise within a batch's reading error is a yes too: the least of them says how close it came.
    least = int(np.argmin(rises))
    by = f"{rises[least]:+.2f}" if rises[least] >= 0.005 else "less than +0.01"
    return f"yes (least in trial {seeds[least]}: {by})" if len(curves) > 1 else f"yes ({by})"


def example_handovers(summary: dict, static_speed: float = 0.15, dynamic_speed: float = 0.9, seed: int = 0):
    """A static and a dynamic handover with the initial policy's mean and the learned one (the paper's force
    figures compare such pairs). The learned policy is the trials' mean a + A s (``learned_mean``,
    ``learned_A``), which no single trial learned when there are several: its labels say so."""
    from handover_tutorial.sim.episode import run_episode

    learned_a = np.asarray(summary["learned_mean"])
    learned_A = np.asarray(summary["learned_A"])
    person = person_of_kind(summary["settings"].get("person", "varied"))
    examples = {}
    n = len(summary.get("trials", ()))
    learned = "learned" if n <= 1 else f"learned (mean of {n} trials)"
    for label, speed in (("static", static_speed), ("dynamic", dynamic_speed)):
        examples[f"initial, {label}"] = run_episode(P.INITIAL_MEAN, speed, seed=seed, person=person)
        omega = P.clip_to_bounds(learned_a + learned_A * speed)
        examples[f"{learned}, {label}"] = run_episode(omega, speed, seed=seed, person=person)
    return examples
