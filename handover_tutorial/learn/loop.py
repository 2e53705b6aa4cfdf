"""The learning loop of the paper's Table 1: C-REPS with a latent reward learned from human feedback.

Chapter 8 runs it on the simulated handover; chapter 7 runs it on a toy problem; chapter 9 lets a person answer.

For h = 1..H: observe L contexts s_i ~ μ(s), draw ω_i ~ π(ω|s_i), run them and collect feedback; estimate the
latent rewards of all E episodes seen so far with the GP; draw Q artificial pairs s_j ~ μ̂(s), ω_j ~ π(ω|s_j) and
predict their rewards with the GP (its predictive mean, or with ``artificial_rewards="sample"`` one reward function
drawn from its posterior, as the authors' code does); update π with C-REPS on those Q samples. Before each update
the loop records the policy's performance: the GP's expected latent reward of the newest L episodes.

The loop is written twice over the same state, so that a person can be the rater:

- :class:`LearningLoop` is a step-by-step object (``propose`` → run it → ``add_feedback`` → ``update`` when
  ``batch_complete``); a widget drives it from callbacks without blocking the kernel;
- :func:`run_trial` drives the same object with an episode runner and a rater passed in, and
  :func:`run_trials` runs several trials on any :class:`concurrent.futures.Executor`.

No simulator is imported here: the episode runner, the rater and the input scaling come from the caller.

Each update runs its linear algebra on one BLAS thread. A multi-threaded BLAS splits the GP's larger matrix
products and factorisations (the 130 episodes of the paper's last update already) differently for each thread
count, which changes the last bits of the new policy; the contact physics turns a one-bit change of ω into a
different episode, so the same seed would give a different trial on a machine with more cores. One thread gives
the same trial whatever the machine's core count (for the CPU type and the library versions, see
:mod:`handover_tutorial.arithmetic`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import FIRST_EXCEPTION, Executor, wait
from dataclasses import asdict, dataclass, field
from functools import partial
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from handover_tutorial import params
from handover_tutorial.feedback.records import Preference, Rating, Same, Skip, list_of_records, to_gp_data
from handover_tutorial.learn.creps import creps_update
from handover_tutorial.learn.gp import RATING_SCALE_MIDDLE, LatentRewardGP
from handover_tutorial.learn.policy import LinearGaussianPolicy

#: How the reward model scores the Q artificial samples, with what each does (printed beside the results). The
#: paper says "predict ... with reward model" and calls it "generative"; the authors' code draws the rewards.
ARTIFICIAL_REWARDS = {
    "mean": "each artificial sample scored by the GP's predictive mean",
    "sample": "the artificial samples scored by one reward function drawn from the GP's posterior at every "
              "update, as the authors' code does",
}


@dataclass(frozen=True)
class LoopSettings:
    """The paper's settings (Sec. 4.1): L = 40 before the first update, then L = 10; Q = 500; ε = 0.75."""

    n_updates: int = 10  # H: the paper does not say how many updates it ran
    first_batch: int = 40  # L before the first update
    batch: int = 10  # L before every later update
    n_artificial: int = 500  # Q
    epsilon: float = 0.75  # the relative-entropy bound of C-REPS
    context_low: float = params.SPEED_MIN  # μ(s): uniform hand speeds in m/s, 0.1-1.0
    context_high: float = params.SPEED_MAX
    optimize_hyperparameters: bool = True  # refit GP hyperparameters by the Laplace evidence at every update
    gp_restarts: int = 2
    reward_mean: float = RATING_SCALE_MIDDLE  # the GP's constant prior mean, 5.5: the middle of the 1-10 scale
    # Also give the GP a preference for every two ratings more than one point apart, as the authors' code does
    # (feedback.records.to_gp_data). Off: a rating already enters through its own likelihood.
    implied_preferences: bool = False
    # How the GP scores the Q artificial samples: "mean" (its predictive mean) or "sample" (one reward function
    # drawn jointly from its posterior, as the authors' code does); see ARTIFICIAL_REWARDS.
    artificial_rewards: str = "mean"

    def __post_init__(self):
        # Checked here, before any episode runs: a bad value found at the first update would cost a batch.
        for name in ("n_updates", "first_batch", "batch", "n_artificial", "gp_restarts"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
                raise ValueError(f"{name} = {value!r} must be a positive integer")
        for name in ("epsilon", "context_low", "context_high", "reward_mean"):
            value = getattr(self, name)
            if params.as_real(value) is None or not np.isfinite(params.as_real(value)):
                raise ValueError(f"{name} = {value!r} must be a finite number")
        for name in ("optimize_hyperparameters", "implied_preferences"):
            if not isinstance(getattr(self, name), bool | np.bool_):
                raise ValueError(f"{name} = {getattr(self, name)!r} must be True or False")
        if self.n_artificial < 2:
            raise ValueError(f"n_artificial = {self.n_artificial!r} must be at least 2: C-REPS weighs samples "
                             "against each other")
        if not (np.isfinite(self.epsilon) and self.epsilon > 0):
            raise ValueError(f"epsilon = {self.epsilon!r} must be a positive number")
        if self.epsilon >= np.log(self.n_artificial):
            raise ValueError(f"epsilon = {self.epsilon!r} must be below ln Q = ln {self.n_artificial} = "
                             f"{np.log(self.n_artificial):.6g}: the weights of Q samples cannot spend more relative "
                             "entropy than by putting all on one, and a bound they cannot reach collapses the policy "
                             "onto one sample")
        if self.artificial_rewards not in ARTIFICIAL_REWARDS:
            raise ValueError(f"artificial_rewards = {self.artificial_rewards!r} is not one of "
                             f"{', '.join(ARTIFICIAL_REWARDS)}")
        if not self.context_low < self.context_high:
            raise ValueError(
                f"context range [{self.context_low}, {self.context_high}] must have context_low < context_high"
            )

    def batch_size(self, update: int) -> int:
        """L for the batch collected before update ``update`` (0-based)."""
        return self.first_batch if update == 0 else self.batch

    @property
    def total_episodes(self) -> int:
        """The episodes of one trial: L before the first update plus L before each later one."""
        return self.first_batch + self.batch * (self.n_updates - 1)


@dataclass(frozen=True)
class Proposal:
    """An episode the loop asks to be run: its id, context s (d_s,) and parameters ω (d_ω,)."""

    episode_id: int
    context: np.ndarray
    omega: np.ndarray


#: Artificial rewards whose standard deviation is below this (points on the 1-10 scale) carry no information:
#: C-REPS standardises its rewards, and would spend its whole KL bound ε on differences of a thousandth of a
#: point. Every answer a 10 gives such a GP (it leans back towards its prior mean between the episodes, by
#: 0.002-0.005 points), and so do a few ratings that its evidence takes for noise (the signal variance at its
#: floor). The loop then keeps the policy as it was (:attr:`UpdateRecord.kept_policy`). In the paper's
#: experiment the rewards differ by tenths of a point and more (0.067 at the least, over trials 0-19).
NEGLIGIBLE_REWARD_SPREAD = 0.01


@dataclass
class UpdateRecord:
    """What the loop measured just before one policy update."""

    update: int  # 1-based h
    n_episodes: int  # E, the episodes the GP was fitted on
    expected_reward: float  # the GP's mean latent reward of the newest L episodes
    expected_reward_std: float  # its standard deviation over those L episodes
    true_quality: float | None  # the mean true quality of those L episodes, when the rater is simulated
    policy_before: dict  # π used for those L episodes (JSON-ready)
    policy_after: dict  # π after the C-REPS update
    kl: float  # KL of the C-REPS weights (≈ ε when the bound is active)
    effective_sample_size: float
    eta: float | None  # None when the rewards did not differ (uniform weights; see kept_policy)
    hyperparameters: dict

    def to_dict(self) -> dict:
        return asdict(self)

    @property
    def kept_policy(self) -> bool:
        """True when the update left π as it was: the artificial rewards did not differ by
        :data:`NEGLIGIBLE_REWARD_SPREAD` (every answer skipped, all "same", every episode rated alike, or
        answers the GP takes for noise); then ``kl`` is 0 and ``eta`` None."""
        return self.policy_after == self.policy_before


@dataclass
class TrialResult:
    seed: int
    updates: list[UpdateRecord]
    policy: dict  # the final policy
    episodes: list[dict] = field(default_factory=list)  # id, context, omega, result summary, true quality
    evaluation: dict | None = None  # the final policy measured on episodes nobody rated, when asked for

    def to_dict(self) -> dict:
        return {
            "seed": self.seed,
            "updates": [u.to_dict() for u in self.updates],
            "policy": self.policy,
            "episodes": self.episodes,
            "evaluation": self.evaluation,
        }

    @classmethod
    def from_dict(cls, data: dict) -> TrialResult:
        """The inverse of :meth:`to_dict` (e.g. of a trial read back from JSON)."""
        return cls(seed=int(data["seed"]), updates=[UpdateRecord(**u) for u in data["updates"]],
                   policy=data["policy"], episodes=list(data["episodes"]), evaluation=data["evaluation"])


InputScaling = Callable[[np.ndarray, np.ndarray], np.ndarray]


def identity_scaling(contexts: np.ndarray, omegas: np.ndarray) -> np.ndarray:
    """GP inputs y = [s, ω] unscaled (for toy problems already in a unit box)."""
    return np.hstack([np.reshape(contexts, (len(omegas), -1)), omegas])


class LearningLoop:
    """The state of one learning trial, advanced one episode at a time.

    policy: the initial π(ω|s); settings: :class:`LoopSettings`; seed: draws contexts, parameters and artificial
    samples; input_scaling(contexts (E, d_s), omegas (E, d_ω)) -> (E, d_s + d_ω): GP inputs, e.g. scaled to the
    unit box by the parameter bounds; gp_factory() -> a fresh :class:`LatentRewardGP`.
    """

    def __init__(
        self,
        policy: LinearGaussianPolicy,
        settings: LoopSettings | None = None,
        seed: int = 0,
        *,
        input_scaling: InputScaling = identity_scaling,
        gp_factory: Callable[[], LatentRewardGP] | None = None,
    ):
        self.settings = settings or LoopSettings()
        if policy.dim_context != 1:
            raise ValueError(f"the policy has dim_context = {policy.dim_context}; the loop draws one context per "
                             "episode, a number between settings.context_low and context_high (the hand speed), so "
                             "it needs a policy over a context of dimension 1")
        needed = fewest_artificial_samples(policy.dim_omega, policy.dim_context)
        if self.settings.n_artificial < needed:
            raise ValueError(
                f"n_artificial = {self.settings.n_artificial} is too few for a policy over {policy.dim_omega} "
                f"parameters and {policy.dim_context} context(s): C-REPS fits a + A s to the samples, and the new Σ "
                f"has all its directions only from {needed} samples on (with fewer it collapses)")
        self.policy = policy
        self.seed = params.validate_seed(seed)
        self.rng = np.random.default_rng(self.seed)
        self.input_scaling = input_scaling
        self.gp_factory = gp_factory or partial(LatentRewardGP, mean=self.settings.reward_mean)
        self.contexts: list[np.ndarray] = []
        self.omegas: list[np.ndarray] = []
        self.true_qualities: list[float | None] = []
        self.records: list[Any] = []
        self.history: list[UpdateRecord] = []
        self.gp: LatentRewardGP | None = None
        self._pending: Proposal | None = None
        self._batch_start = 0
        self._policy_of_batch = policy.to_dict()

    # -- where we are ---------------------------------------------------------------------------------------
    @property
    def n_episodes(self) -> int:
        return len(self.omegas)

    @property
    def update_index(self) -> int:
        """How many policy updates have been made (0-based index of the next one)."""
        return len(self.history)

    @property
    def done(self) -> bool:
        return self.update_index >= self.settings.n_updates

    @property
    def batch_complete(self) -> bool:
        """True when the current batch of L episodes has been run (feedback may still arrive for the last one)."""
        return self.n_episodes - self._batch_start >= self.settings.batch_size(self.update_index)

    # -- one episode ------------------------------------------------------------------------------------------
    def propose(self) -> Proposal:
        """Draw the next episode: s ~ μ(s), ω ~ π(ω|s). Asking twice without recording returns the same one."""
        if self.done:
            raise RuntimeError(f"the trial is finished: all {self.settings.n_updates} updates are made")
        if self.batch_complete:
            raise RuntimeError("the batch is complete: call update() before proposing another episode")
        if self._pending is None:
            s = self.rng.uniform(self.settings.context_low, self.settings.context_high, size=1)
            omega = self.policy.sample(s[None, :], self.rng)[0]
            self._pending = Proposal(self.n_episodes, s, omega)
        return self._pending

    def record_episode(self, proposal: Proposal, true_quality: float | None = None) -> int:
        """The proposed episode has been run; returns its id (feedback then refers to it)."""
        if not isinstance(proposal, Proposal):
            raise ValueError(f"proposal = {proposal!r} must be the Proposal that propose() returned")
        if self._pending is None or proposal.episode_id != self._pending.episode_id:
            raise ValueError(f"episode {proposal.episode_id} is not the pending proposal")
        # Everything is checked before anything is kept, so that a mistake leaves the loop as it was.
        context = _finite_vector(proposal.context, self.policy.dim_context, "the episode's context")
        omega = _finite_vector(proposal.omega, self.policy.dim_omega, "the episode's parameters ω")
        if true_quality is not None:
            number = params.as_real(true_quality)
            if number is None or not np.isfinite(number):
                raise ValueError(f"true_quality = {true_quality!r} must be a finite number (or None: unknown)")
            true_quality = number
        self.contexts.append(context)
        self.omegas.append(omega)
        self.true_qualities.append(true_quality)
        self._pending = None
        return proposal.episode_id

    def restore_episode(self, context: Sequence[float], omega: Sequence[float], true_quality=None) -> int:
        """Re-add an episode read back from a feedback log (resuming a session). Keeps the random stream in
        step by drawing the proposal it replaces."""
        drawn = self.propose()
        restored = Proposal(drawn.episode_id, _finite_vector(context, self.policy.dim_context, "context"),
                            _finite_vector(omega, self.policy.dim_omega, "omega"))
        self._pending = restored
        try:
            return self.record_episode(restored, true_quality)
        except ValueError:
            self._pending = drawn  # as it was: the proposal drawn stays pending
            raise

    def add_feedback(self, records: Iterable[Rating | Preference | Same | Skip]) -> None:
        """Feedback about episodes already recorded (ratings, preferences, "about the same", skips): a list of
        records, all kept or, when one is wrong, none (ValueError naming it)."""
        records = list_of_records(records, "records")
        for record in records:
            ids = _ids_of(record)
            for episode_id in ids:
                if not 0 <= episode_id < self.n_episodes:
                    raise ValueError(
                        f"feedback refers to episode {episode_id}, but episodes 0..{self.n_episodes - 1} exist"
                    )
        self.records.extend(records)

    # -- the GP and the update -----------------------------------------------------------------------------------
    def inputs(self) -> np.ndarray:
        """GP inputs of all E episodes, (E, d_s + d_ω)."""
        return self.input_scaling(np.array(self.contexts), np.array(self.omegas))

    def fit_reward(self) -> LatentRewardGP:
        """Estimate the latent rewards of all E episodes from all feedback so far."""
        preferences, ratings = to_gp_data(self.records, list(range(self.n_episodes)),
                                          implied_preferences=self.settings.implied_preferences)
        gp = self.gp_factory()
        gp.fit(
            self.inputs(),
            preferences,
            ratings,
            optimize=self.settings.optimize_hyperparameters,
            n_restarts=self.settings.gp_restarts,
            seed=int(self.rng.integers(2**31)),
        )
        self.gp = gp
        return gp

    def update(self) -> UpdateRecord:
        """Fit the GP, measure the newest batch, and update π with C-REPS on Q artificial samples.

        Runs on one BLAS thread, so that the result does not depend on the machine's core count (module doc)."""
        if not self.batch_complete:
            need = self.settings.batch_size(self.update_index) - (self.n_episodes - self._batch_start)
            raise RuntimeError(f"the batch is not complete yet: {need} more episode(s) to run")
        if self.done:
            raise RuntimeError("the trial is finished")
        with threadpool_limits(limits=1, user_api="blas"):
            return self._update()

    def _update(self) -> UpdateRecord:
        settings = self.settings
        gp = self.fit_reward()
        newest = slice(self._batch_start, self.n_episodes)
        latent = np.asarray(gp.latent_reward)[newest]
        truths = [q for q in self.true_qualities[newest] if q is not None]

        contexts, omegas = artificial_samples(self.policy, np.array(self.contexts), settings.n_artificial, self.rng)
        artificial = self.input_scaling(contexts, omegas)
        if settings.artificial_rewards == "sample":
            rewards = gp.sample(artificial, self.rng)
        else:
            rewards, _ = gp.predict(artificial)
        before = self.policy.to_dict()
        if np.std(rewards) < NEGLIGIBLE_REWARD_SPREAD:
            # No information: the policy stays, as with uniform weights (KL 0, every sample counts, no η).
            kl, ess, eta = 0.0, float(len(rewards)), np.inf
        else:
            self.policy, diagnostics = creps_update(self.policy, contexts, omegas, rewards, settings.epsilon)
            kl, ess, eta = diagnostics.kl, diagnostics.effective_sample_size, diagnostics.eta

        record = UpdateRecord(
            update=self.update_index + 1,
            n_episodes=self.n_episodes,
            expected_reward=float(np.mean(latent)),
            expected_reward_std=float(np.std(latent)),
            true_quality=float(np.mean(truths)) if truths else None,
            policy_before=before,
            policy_after=self.policy.to_dict(),
            kl=float(kl),
            effective_sample_size=float(ess),
            eta=float(eta) if np.isfinite(eta) else None,
            hyperparameters=_json_ready(gp.hyperparameters),
        )
        self.history.append(record)
        self._batch_start = self.n_episodes
        return record


def _json_ready(values: dict) -> dict:
    return {k: (np.asarray(v).tolist() if isinstance(v, np.ndarray | np.generic) else v) for k, v in values.items()}


def _finite_vector(values, n: int, what: str) -> np.ndarray:
    """``values`` as a float array (n,) of finite numbers, else ValueError naming ``what``."""
    try:
        arr = np.array(values, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{what} = {values!r} must be {n} numbers") from None
    if arr.shape != (n,):
        raise ValueError(f"{what} must have shape ({n},); got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} = {arr} contains NaN or infinite values")
    return arr


def _ids_of(record) -> tuple[int, ...]:
    if isinstance(record, Rating | Skip):
        return (record.episode_id,)
    if isinstance(record, Preference):
        return (record.better, record.worse)
    if isinstance(record, Same):
        return (record.first, record.second)
    raise ValueError(f"unknown feedback record {record!r}")


EpisodeRunner = Callable[[int, np.ndarray, np.ndarray, int], Any]
Rater = Callable[[int, Any, np.ndarray, "tuple[int, Any, np.ndarray] | None"], list]


def run_trial(
    run_episode: EpisodeRunner,
    rater: Rater,
    policy: LinearGaussianPolicy,
    settings: LoopSettings | None = None,
    seed: int = 0,
    *,
    input_scaling: InputScaling = identity_scaling,
    true_quality: Callable[[Any, np.ndarray], float] | None = None,
    summarize: Callable[[Any], dict] | None = None,
    gp_factory: Callable[[], LatentRewardGP] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> TrialResult:
    """One learning trial of the paper's Table 1.

    run_episode(episode_id, context (d_s,), omega (d_ω,), seed) -> result (anything the rater understands);
    rater(episode_id, result, context, previous) -> list of feedback records, where previous is
    (episode_id, result, context) of the episode before or None; true_quality(result, context) -> float, when the
    rater is simulated and its truth is known; summarize(result) -> dict for the trial's episode list;
    progress(done, total) is called after each episode. input_scaling and gp_factory: as for
    :class:`LearningLoop`.

    An error raised by one of these (or by the loop, for feedback it refuses) carries a note naming the trial's
    seed and the episode's id and seed, so that the episode can be run again alone.
    """
    loop = LearningLoop(policy, settings, seed, input_scaling=input_scaling, gp_factory=gp_factory)
    settings = loop.settings
    total = settings.total_episodes
    previous = None
    episodes: list[dict] = []
    seeds = episode_seeds(loop.seed, total)
    while not loop.done:
        while not loop.batch_complete:
            proposal = loop.propose()
            episode_seed = int(seeds[proposal.episode_id])
            try:
                result = run_episode(proposal.episode_id, proposal.context, proposal.omega, episode_seed)
                quality = true_quality(result, proposal.context) if true_quality else None
                loop.record_episode(proposal, quality)
                loop.add_feedback(rater(proposal.episode_id, result, proposal.context, previous))
                entry = {
                    "episode_id": proposal.episode_id,
                    "context": proposal.context.tolist(),
                    "omega": proposal.omega.tolist(),
                    "true_quality": quality,
                }
                if summarize:
                    entry.update(summarize(result))
            except Exception as error:
                error.add_note(f"in episode {proposal.episode_id} (episode seed {episode_seed}, hand speed "
                               f"{float(proposal.context[0]):.3f}) of the trial of seed {loop.seed}")
                raise
            previous = (proposal.episode_id, result, proposal.context)
            episodes.append(entry)
            if progress:
                progress(loop.n_episodes, total)
        try:
            loop.update()
        except Exception as error:
            error.add_note(f"in update {loop.update_index + 1} of the trial of seed {loop.seed}")
            raise
    return TrialResult(seed=loop.seed, updates=loop.history, policy=loop.policy.to_dict(), episodes=episodes)


def artificial_samples(policy: LinearGaussianPolicy, observed_contexts, n: int,
                       rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """The Q artificial pairs of one update: contexts s_j ~ μ̂(s), the contexts observed so far resampled
    uniformly with replacement, and ω_j ~ π(ω|s_j) = N(a + A s_j, Σ), clipped as the robot would run them.

    policy: π; observed_contexts: (E, d_s), every episode's context so far; n: Q; rng: draws the indices first,
    then the parameters. Returns contexts (n, d_s) and omegas (n, d_ω).

    C-REPS fits the clipped draws. Near a bound that narrows Σ a little at each update even where the rewards
    say nothing (at the initial policy about 11% of the d_max draws are clipped, and an unweighted refit shrinks
    its standard deviation to 0.9 of what it was). Fitting the unclipped draws instead is the other defensible
    choice.
    """
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
        raise ValueError(f"n = {n!r} must be an integer >= 1: the number of artificial samples Q")
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy Generator (np.random.default_rng(seed)); got {type(rng).__name__}")
    observed = policy.as_contexts(observed_contexts)
    contexts = observed[rng.integers(len(observed), size=int(n))]
    return contexts, policy.sample(contexts, rng)


def fewest_artificial_samples(dim_omega: int, dim_context: int) -> int:
    """The smallest Q with which C-REPS's weighted fit of a + A s leaves residuals in every one of the dim_omega
    directions, so that the new Σ keeps them all: dim_omega + dim_context + 1."""
    return dim_omega + dim_context + 1


def episode_seeds(seed: int, n_episodes: int) -> np.ndarray:
    """The seed that :func:`run_trial` passes to ``run_episode`` for each episode id of trial ``seed``
    (n_episodes,): with it, any episode of a kept trial can be run again, bit for bit. n_episodes: an integer
    >= 0."""
    seed = params.validate_seed(seed)
    if isinstance(n_episodes, bool) or not isinstance(n_episodes, int | np.integer) or n_episodes < 0:
        raise ValueError(f"n_episodes = {n_episodes!r} must be an integer >= 0")
    return np.random.default_rng([seed, 1]).integers(2**31, size=int(n_episodes))


def run_trials(
    trial: Callable[[int], TrialResult],
    seeds: Sequence[int],
    executor: Executor | None = None,
) -> list[TrialResult]:
    """Run ``trial(seed)`` for each seed, on ``executor`` when given (any concurrent.futures.Executor, e.g. a
    process pool or a cluster's; only its ``submit`` is used), else one after the other. ``trial`` must be
    picklable for a process pool. seeds: integers >= 0.

    When a trial raises, the trials not yet started are cancelled and the running ones are waited for (so that
    none of them still writes after this returns); then the error of the first failed trial, in the order of
    ``seeds``, is raised with a note that names its seed. A Ctrl-C (a notebook's stop button) does the same:
    the running trials finish, and then the KeyboardInterrupt goes on; a second one stops the waiting.
    """
    seeds = [params.validate_seed(s, "a trial's seed") for s in seeds]
    if executor is None:
        results = []
        for s in seeds:
            try:
                results.append(trial(s))
            except Exception as error:
                error.add_note(f"the trial of seed {s} failed")
                raise
        return results
    futures = []
    try:
        for s in seeds:
            futures.append(executor.submit(trial, s))
        wait(futures, return_when=FIRST_EXCEPTION)
    except BaseException:
        # A Ctrl-C: nothing more starts, and the trials that did finish before this goes on, so that none still
        # writes once the caller has let go of its folder (a process pool's next trial has already started).
        for future in futures:
            future.cancel()
        wait(futures)
        raise
    for future in futures:  # after a failed trial: nothing more starts
        future.cancel()
    # exception() waits for a trial that is still running: those that had started when one failed finish.
    failed = [k for k, f in enumerate(futures) if not f.cancelled() and f.exception() is not None]
    if failed:
        error = futures[failed[0]].exception()
        others = ", ".join(str(seeds[k]) for k in failed[1:])
        cancelled = sum(f.cancelled() for f in futures)
        error.add_note(f"the trial of seed {seeds[failed[0]]} failed" + (f" (so did those of seeds {others})"
                       if others else "") + f"; {cancelled} trial(s) not yet started were cancelled")
        raise error
    return [f.result() for f in futures]
