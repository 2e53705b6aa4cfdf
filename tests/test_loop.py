"""The learning loop of the paper's Table 1 on a toy contextual problem, without a simulator."""

import re
import signal
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from functools import partial

import numpy as np
import pytest
from scipy.stats import norm
from threadpoolctl import threadpool_limits

from handover_tutorial.feedback.records import Preference, Rating
from handover_tutorial.learn.gp import LatentRewardGP
from handover_tutorial.learn.loop import (
    LearningLoop,
    LoopSettings,
    Proposal,
    artificial_samples,
    episode_seeds,
    run_trial,
    run_trials,
)
from handover_tutorial.learn.policy import LinearGaussianPolicy

# A hidden optimum that moves with the context, like the handover's parameters move with hand speed.
A0 = np.array([0.3, 0.7])
A1 = np.array([0.4, -0.3])


def toy_quality(context, omega):
    target = A0 + A1 * float(context[0])
    return float(9.0 - 12.0 * np.sum((omega - target) ** 2))


def toy_runner(episode_id, context, omega, seed):
    return {"quality": toy_quality(context, omega)}


def make_toy_rater(seed):
    rng = np.random.default_rng(seed)

    def rater(episode_id, result, context, previous):
        q = result["quality"]
        if previous is None or q > 8.0 or q < 3.0:
            return [Rating(episode_id, int(np.clip(np.rint(q + rng.normal(0, 0.5)), 1, 10)))]
        q_prev = previous[1]["quality"]
        better = rng.random() < norm.cdf((q - q_prev) / (np.sqrt(2) * 0.5))
        return [Preference(episode_id, previous[0]) if better else Preference(previous[0], episode_id)]

    return rater


def toy_policy():
    return LinearGaussianPolicy(a=[0.8, 0.2], A=np.zeros((2, 1)), Sigma=np.diag([0.15**2, 0.15**2]))


SETTINGS = LoopSettings(n_updates=6, first_batch=20, batch=10, n_artificial=300, epsilon=0.75, context_low=0.0,
                        context_high=1.0, gp_restarts=1)


def toy_trial(seed, settings=SETTINGS):
    return run_trial(toy_runner, make_toy_rater(seed), toy_policy(), settings, seed,
                     true_quality=lambda result, context: result["quality"])


def test_learning_from_noisy_feedback_improves_the_true_quality():
    result = toy_trial(3)
    truth = [u.true_quality for u in result.updates]
    estimate = [u.expected_reward for u in result.updates]
    assert truth[-1] > truth[0] + 1.0, truth
    assert estimate[-1] > estimate[0], estimate
    # The learned mean moved towards the hidden optimum a*(s) = A0 + A1 s at both ends of the context range.
    final = LinearGaussianPolicy.from_dict(result.policy)
    start = toy_policy()
    for s in (0.0, 1.0):
        target = A0 + A1 * s
        assert np.linalg.norm(final.mean([[s]])[0] - target) < np.linalg.norm(start.mean([[s]])[0] - target)


def test_update_records_follow_the_papers_table():
    result = toy_trial(0, LoopSettings(n_updates=3, first_batch=12, batch=5, n_artificial=100, context_low=0.0,
                                       context_high=1.0, optimize_hyperparameters=False))
    assert [u.n_episodes for u in result.updates] == [12, 17, 22]
    assert [u.update for u in result.updates] == [1, 2, 3]
    assert len(result.episodes) == 22
    for u in result.updates:
        assert u.kl <= 0.75 * 1.01  # the weights spend at most the bound ε
        assert 1.0 <= u.effective_sample_size <= 100


def test_episode_seeds_are_the_seeds_the_trial_ran_its_episodes_with():
    seen = {}

    def recording(episode_id, context, omega, seed):
        seen[episode_id] = seed
        return toy_runner(episode_id, context, omega, seed)

    settings = LoopSettings(n_updates=2, first_batch=6, batch=4, n_artificial=50, context_low=0.0, context_high=1.0,
                            optimize_hyperparameters=False)
    run_trial(recording, make_toy_rater(5), toy_policy(), settings, 5)
    assert list(episode_seeds(5, settings.total_episodes)) == [seen[k] for k in range(settings.total_episodes)]
    assert len(set(seen.values())) == len(seen)  # every episode meets another person
    with pytest.raises(ValueError, match="seed = -5 must be an integer >= 0"):
        episode_seeds(-5, 3)
    for count in (-1, 2.5, "3", True):
        with pytest.raises(ValueError, match=f"n_episodes = {count!r} must be an integer >= 0"):
            episode_seeds(5, count)
    assert episode_seeds(5, 0).shape == (0,)


def test_same_seed_same_trial_and_executor_matches_sequential():
    settings = LoopSettings(n_updates=2, first_batch=10, batch=5, n_artificial=100, context_low=0.0,
                            context_high=1.0, optimize_hyperparameters=False)
    trial = partial(toy_trial, settings=settings)
    sequential = run_trials(trial, [1, 2])
    with ThreadPoolExecutor(2) as pool:
        parallel = run_trials(trial, [1, 2], executor=pool)
    for a, b in zip(sequential, parallel, strict=True):
        assert a.to_dict() == b.to_dict()
    assert sequential[0].to_dict() != sequential[1].to_dict()


QUICK = LoopSettings(n_updates=2, first_batch=10, batch=5, n_artificial=100, context_low=0.0, context_high=1.0,
                     optimize_hyperparameters=False)


def test_a_failing_episode_is_named_with_its_trial_and_episode_seed():
    def breaks_at_episode_7(episode_id, context, omega, seed):
        if episode_id == 7:
            raise RuntimeError("the simulator crashed")
        return toy_runner(episode_id, context, omega, seed)

    with pytest.raises(RuntimeError, match="the simulator crashed") as caught:
        run_trial(breaks_at_episode_7, make_toy_rater(5), toy_policy(), QUICK, 5)
    notes = "\n".join(caught.value.__notes__)
    assert f"in episode 7 (episode seed {episode_seeds(5, 8)[7]}, hand speed " in notes
    assert "of the trial of seed 5" in notes


def test_a_trial_failing_on_an_executor_cancels_the_rest_and_leaves_none_running():
    import threading
    import time

    started, finished = set(), set()
    lock = threading.Lock()

    def trial(seed):
        with lock:
            started.add(seed)
        if seed == 10:
            raise ValueError("bad answer in the rater")
        time.sleep(1.0)  # long enough that the worker cannot start a third trial before the rest are cancelled
        with lock:
            finished.add(seed)
        return seed

    with ThreadPoolExecutor(1) as pool:
        with pytest.raises(ValueError, match="bad answer") as caught:
            run_trials(trial, [10, 11, 12, 13, 14], executor=pool)
        assert started == finished | {10}  # nothing that started is still running once run_trials has raised
    assert started <= {10, 11}  # at most the trial the worker had already taken ran on
    assert any(re.match(r"the trial of seed 10 failed; [34] trial\(s\) not yet started were cancelled", note)
               for note in caught.value.__notes__), caught.value.__notes__


@pytest.mark.skipif(not hasattr(signal, "pthread_kill"), reason="needs POSIX signals")
def test_a_ctrl_c_on_an_executor_waits_for_the_running_trial_and_starts_no_other():
    import threading
    import time

    started, finished = [], []
    lock = threading.Lock()

    def trial(seed):
        with lock:
            started.append(seed)
        if seed == 20:
            time.sleep(0.2)  # all three submitted: run_trials waits for them
            signal.pthread_kill(threading.main_thread().ident, signal.SIGINT)  # a Ctrl-C, this trial still running
        time.sleep(0.5)
        with lock:
            finished.append(seed)
        return seed

    with ThreadPoolExecutor(1) as pool:
        with pytest.raises(KeyboardInterrupt):
            run_trials(trial, [20, 21, 22], executor=pool)
        # The interrupt goes on only once the running trial is done (its files are written while the caller still
        # holds its folder), and the trials not yet started never start.
        assert finished == [20], (started, finished)
    assert started == [20]


def test_trial_seeds_must_be_integers_and_a_numpy_seed_gives_a_json_result():
    import json

    with pytest.raises(ValueError, match=r"a trial's seed = 1.7 must be an integer >= 0"):
        run_trials(lambda seed: seed, [1.7])
    result = run_trial(toy_runner, make_toy_rater(3), toy_policy(), QUICK, np.int64(3))
    assert type(result.seed) is int
    json.dumps(result.to_dict())


def test_a_policy_over_more_than_one_context_is_refused_by_the_loop():
    two = LinearGaussianPolicy(a=[0.5, 0.5], A=np.zeros((2, 2)), Sigma=np.eye(2) * 0.01)
    with pytest.raises(ValueError, match="dim_context = 2.*context of dimension 1"):
        LearningLoop(two, QUICK)


def test_a_trial_does_not_depend_on_how_many_blas_threads_the_caller_allows():
    # With 150 episodes a multi-threaded BLAS splits the GP's matrix work by the thread count and changes the
    # last bits of the policy, which the contact physics would turn into different episodes.
    settings = LoopSettings(n_updates=2, first_batch=150, batch=10, n_artificial=300, context_low=0.0,
                            context_high=1.0, gp_restarts=1)
    with threadpool_limits(limits=1):
        one = toy_trial(4, settings).to_dict()
    with threadpool_limits(limits=2):
        two = toy_trial(4, settings).to_dict()
    assert one == two


def test_step_by_step_use_guards_its_order():
    loop = LearningLoop(toy_policy(), LoopSettings(n_updates=1, first_batch=2, batch=1, n_artificial=50,
                                                   context_low=0.0, context_high=1.0,
                                                   optimize_hyperparameters=False), seed=0)
    first = loop.propose()
    assert loop.propose() == first  # asking again shows the same episode
    with pytest.raises(RuntimeError, match="not complete"):
        loop.update()
    loop.record_episode(first)
    with pytest.raises(ValueError, match="episode 5"):
        loop.add_feedback([Rating(5, 7)])
    loop.add_feedback([Rating(first.episode_id, 7)])
    second = loop.propose()
    loop.record_episode(second)
    loop.add_feedback([Preference(second.episode_id, first.episode_id)])
    with pytest.raises(RuntimeError, match="batch is complete"):
        loop.propose()
    record = loop.update()
    assert record.n_episodes == 2 and loop.done
    with pytest.raises(RuntimeError, match="finished"):
        loop.propose()


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="batch = 0"):
        LoopSettings(batch=0)
    with pytest.raises(ValueError, match="epsilon"):
        LoopSettings(epsilon=-1.0)
    with pytest.raises(ValueError, match="implied_preferences = 'yes' must be True or False"):
        LoopSettings(implied_preferences="yes")
    with pytest.raises(ValueError, match="artificial_rewards = 'median' is not one of mean, sample"):
        LoopSettings(artificial_rewards="median")
    with pytest.raises(ValueError, match="n_artificial = 1 must be at least 2"):
        LoopSettings(n_artificial=1)
    # KL(weights || uniform) is at most ln Q: a bound at or beyond it put every update's weight on one sample.
    with pytest.raises(ValueError, match=r"epsilon = 7.0 must be below ln Q = ln 500 = 6.21461"):
        LoopSettings(epsilon=7.0)
    with pytest.raises(ValueError, match=r"epsilon = 0.75 must be below ln Q = ln 2 = 0.693147"):
        LoopSettings(n_artificial=2)
    LoopSettings(n_artificial=3)  # ln 3 > 0.75
    with pytest.raises(ValueError, match="seed = -1 must be an integer >= 0"):
        LearningLoop(LinearGaussianPolicy.initial(), SETTINGS, seed=-1)


def test_too_few_artificial_samples_for_the_policy_are_refused_before_any_episode():
    # With Q ≤ d_ω + d_s the residuals of a + A s span fewer than d_ω directions: the new Σ collapsed to the
    # covariance floor (a thousandth of the old spread) in all of them, and every later episode was the same.
    settings = LoopSettings(n_artificial=8)
    with pytest.raises(ValueError, match=r"n_artificial = 8 is too few for a policy over 7 parameters and 1 "
                                         r"context\(s\).*from 9 samples on"):
        LearningLoop(LinearGaussianPolicy.initial(), settings)
    LearningLoop(LinearGaussianPolicy.initial(), replace(settings, n_artificial=9))
    LearningLoop(toy_policy(), replace(settings, n_artificial=4))  # 2 parameters, 1 context


def test_rewards_drawn_from_the_posterior_learn_the_toy_problem_too():
    from dataclasses import replace

    settings = replace(SETTINGS, artificial_rewards="sample")
    for seed in (0, 1):
        drawn = toy_trial(seed, settings)
        truth = [u.true_quality for u in drawn.updates]
        assert truth[-1] > truth[0] + 1.5, truth
    assert drawn.to_dict() == toy_trial(1, settings).to_dict()
    assert drawn.policy != toy_trial(1).policy  # the drawn rewards are not the predictive mean


def test_implied_preferences_reach_the_gp_only_when_asked():
    seen = []

    class RecordingGP(LatentRewardGP):
        def fit(self, X, preferences, ratings, **options):
            seen.append(sorted(map(tuple, np.asarray(preferences).tolist())))
            return super().fit(X, preferences, ratings, **options)

    for implied in (False, True):
        settings = LoopSettings(n_updates=1, first_batch=3, batch=1, n_artificial=50, context_low=0.0,
                                context_high=1.0, optimize_hyperparameters=False, implied_preferences=implied)
        loop = LearningLoop(toy_policy(), settings, seed=0, gp_factory=RecordingGP)
        for value in (9, 2, 8):
            proposal = loop.propose()
            loop.record_episode(proposal)
            loop.add_feedback([Rating(proposal.episode_id, value)])
        loop.update()
        predicted, _ = loop.gp.predict(loop.inputs())
        assert predicted[0] > predicted[2] > predicted[1]  # the ratings' order, either way
    # Ratings only: no preference. Implied: 9 over 2 and 8 over 2; 9 and 8 are not more than a point apart.
    assert seen == [[], [(0, 1), (2, 1)]]


@pytest.mark.parametrize(("kwargs", "words"), [
    ({"gp_restarts": 0}, "gp_restarts = 0 must be a positive integer"),
    ({"gp_restarts": 1.5}, "gp_restarts = 1.5 must be a positive integer"),
    ({"n_updates": True}, "n_updates = True must be a positive integer"),
    ({"reward_mean": float("nan")}, "reward_mean = nan must be a finite number"),
    ({"reward_mean": "five"}, "reward_mean = 'five' must be a finite number"),
    ({"context_high": float("inf")}, "context_high = inf must be a finite number"),
    ({"optimize_hyperparameters": "no"}, "optimize_hyperparameters = 'no' must be True or False"),
])
def test_settings_that_would_fail_at_the_first_update_are_refused_at_once(kwargs, words):
    with pytest.raises(ValueError, match=re.escape(words)):
        LoopSettings(**kwargs)


def test_a_refused_episode_or_answer_leaves_the_loop_as_it_was():
    loop = LearningLoop(toy_policy(), SETTINGS, seed=3)
    proposal = loop.propose()
    with pytest.raises(ValueError, match="true_quality = 'good' must be a finite number"):
        loop.record_episode(proposal, true_quality="good")
    with pytest.raises(ValueError, match=r"parameters ω must have shape \(2,\)"):
        loop.record_episode(Proposal(proposal.episode_id, proposal.context, np.ones(3)))
    assert loop.n_episodes == 0 and loop.propose() is proposal  # still pending, nothing kept
    assert loop.record_episode(proposal, true_quality=7.0) == 0 and loop.n_episodes == 1
    # A list with one wrong record keeps none of it; a bare record is named as such.
    with pytest.raises(ValueError, match="feedback refers to episode 5"):
        loop.add_feedback([Rating(0, 7), Rating(5, 3)])
    with pytest.raises(ValueError, match="is one record; give a list of them"):
        loop.add_feedback(Rating(0, 7))
    assert loop.records == []
    loop.add_feedback([Rating(0, 7)])
    assert loop.records == [Rating(0, 7)]
    # Restoring an episode with bad numbers keeps the proposal it would have replaced.
    drawn = loop.propose()
    with pytest.raises(ValueError, match="omega = .* contains NaN"):
        loop.restore_episode(drawn.context, [0.5, float("nan")])
    assert loop.n_episodes == 1 and loop.propose() is drawn


def test_a_loop_can_be_pickled_and_goes_on_as_the_original():
    import pickle

    loop = LearningLoop(toy_policy(), QUICK, seed=2)
    rater = make_toy_rater(2)
    for _ in range(QUICK.first_batch):
        proposal = loop.propose()
        loop.record_episode(proposal)
        result = toy_runner(proposal.episode_id, proposal.context, proposal.omega, 0)
        loop.add_feedback(rater(proposal.episode_id, result, proposal.context, None))
    copy = pickle.loads(pickle.dumps(loop))
    for each in (loop, copy):
        each.update()
    np.testing.assert_array_equal(copy.propose().omega, loop.propose().omega)


def test_artificial_samples_resample_the_observed_contexts_and_refuse_bad_input():
    policy = LinearGaussianPolicy.initial()
    observed = np.array([[0.2], [0.5], [0.9]])
    contexts, omegas = artificial_samples(policy, observed, 500, np.random.default_rng(0))
    assert contexts.shape == (500, 1) and omegas.shape == (500, 7)
    assert set(contexts[:, 0]) == {0.2, 0.5, 0.9}
    assert np.array_equal(omegas, policy.clip(omegas))  # inside the safe bounds, d_min 50 mm below d_max
    again = artificial_samples(policy, observed, 500, np.random.default_rng(0))
    assert np.array_equal(again[0], contexts) and np.array_equal(again[1], omegas)
    for n in (0, -3, 2.5, True):
        with pytest.raises(ValueError, match=f"n = {re.escape(repr(n))} must be an integer >= 1"):
            artificial_samples(policy, observed, n, np.random.default_rng(0))
    with pytest.raises(ValueError, match="rng must be a numpy Generator"):
        artificial_samples(policy, observed, 10, 7)
    with pytest.raises(ValueError, match="contexts must have shape"):
        artificial_samples(policy, np.empty((0, 1)), 10, np.random.default_rng(0))
