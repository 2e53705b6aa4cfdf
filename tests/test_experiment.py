"""The experiment's wiring (rater, feedback logs, summary, figures), on a fast synthetic handover.

The real simulated handover is exercised by the episode tests and by the end-to-end test of the command line;
here a closed-form stand-in with the same outputs keeps the learning runs short.
"""

import json
import math
import multiprocessing
import os
import re
import time
from concurrent.futures import Executor, Future, ProcessPoolExecutor, ThreadPoolExecutor
from dataclasses import replace

import numpy as np
import pytest
from folder_support import held_by_another_process, needs_folder_lock
from scipy import stats

import handover_tutorial.experiment as experiment
from handover_tutorial import params as P
from handover_tutorial.experiment import (
    MIDDLE_SPEED,
    evaluate_policy,
    evaluation_speeds,
    finished_results,
    format_table,
    gp_inputs,
    made_with,
    one_trial,
    run_experiment,
    shift_in_initial_std,
    simulate,
    summarize,
)
from handover_tutorial.feedback.log import FeedbackLog
from handover_tutorial.feedback.rater import RATER_DESCRIPTIONS, true_quality
from handover_tutorial.feedback.records import IMPLIED_PREFERENCES_DESCRIPTION
from handover_tutorial.files import LOCK_FILE, FolderInUse
from handover_tutorial.learn.gp import DEFAULT_BOUNDS
from handover_tutorial.learn.loop import LoopSettings, TrialResult
from handover_tutorial.learn.policy import LinearGaussianPolicy


def synthetic_handover(episode_id, context, omega, seed):
    """Metrics that respond to the parameters like the real system: stiff y and soft x/rot are faster."""
    rng = np.random.default_rng(seed)
    speed = float(context[0])
    w = P.as_dict(omega)
    time = 0.35 + 0.4 * (450.0 / w["stiffness_y"]) * (1 - 0.4 * speed) + 0.05 * abs(w["finger_slope"] - 3.6)
    force = 20 + 0.04 * w["stiffness_x"] * (0.3 + speed) + 4.0 * w["stiffness_rot"] + rng.normal(0, 1.0)
    outcome = "no_release" if time > 1.6 else "success"
    return {
        "speed": speed,
        "metrics": {
            "handover_time": time if outcome == "success" else None,
            "peak_force": force,
            "peak_torque": 3.0 + 0.8 * w["stiffness_rot"],
            "peak_force_rate": 6.0 * force,
            "time_to_peak_force": 0.3,
            "outcome": outcome,
        },
    }


SHORT = LoopSettings(n_updates=3, first_batch=12, batch=6, n_artificial=150, gp_restarts=1)


def test_gp_inputs_are_in_the_unit_box():
    X = gp_inputs(np.array([[0.1], [1.0]]), np.vstack([P.LOWER, P.UPPER]))
    np.testing.assert_allclose(X, [[0.0] * 8, [1.0] * 8])


def test_trial_writes_a_feedback_log_that_replays_the_trial(tmp_path):
    result = one_trial(4, settings=SHORT, out_dir=str(tmp_path), runner=synthetic_handover)
    log = FeedbackLog(tmp_path / "feedback_seed4.jsonl", create=False)
    assert len(log.episodes) == 24 == len(result.episodes)
    assert [e.episode_id for e in log.episodes] == list(range(24))
    assert len(log.feedback) == 24  # the simulated rater answers once per episode
    for logged, ran in zip(log.episodes, result.episodes, strict=True):
        np.testing.assert_array_equal(logged.omega_array, ran["omega"])
        assert [logged.context] == list(ran["context"])


def test_experiment_summary_has_the_papers_figures_and_is_json(tmp_path):
    with ThreadPoolExecutor(2) as pool:
        summary = run_experiment(2, 3, seed=10, settings=SHORT, executor=pool, runner=synthetic_handover)
    text = json.dumps(summary, allow_nan=False)
    assert json.loads(text)["settings"]["trials"] == 2
    for key in ("initial_reward", "final_reward", "initial_true_quality", "final_true_quality"):
        assert 1.0 <= summary[key] <= 10.0, key
    assert len(summary["learned_mean"]) == len(summary["learned_A"]) == 7
    assert [len(t["expected_reward"]) for t in summary["trials"]] == [3, 3]
    assert summary["trials"][0]["episodes"] == [12, 18, 24]
    # What the GP's evidence chose at each update, an ARD length scale per input inside the fit's bounds.
    assert summary["gp_inputs"] == ["hand_speed", *P.NAMES]
    floor, ceiling = DEFAULT_BOUNDS["lengthscales"]
    for trial in summary["trials"]:
        assert len(trial["gp_hyperparameters"]) == 3
        for chosen in trial["gp_hyperparameters"]:
            assert len(chosen["lengthscales"]) == 8
            assert all(floor * (1 - 1e-9) <= ell <= ceiling * (1 + 1e-9) for ell in chosen["lengthscales"])
            assert chosen["sigma_p"] > 0 and chosen["sigma_r"] > 0 and chosen["signal_var"] > 0
    again = run_experiment(2, 3, seed=10, settings=SHORT, runner=synthetic_handover)
    assert again == summary  # a process pool, a thread pool or none: the same seeds give the same result
    table = format_table(summary)
    assert "6.8" in table and "stiffness_y" in table and "1.29" in table  # the paper's column
    assert f"{summary['initial_reward']:.2f}" in table and f"{summary['final_reward']:.2f}" in table  # ours


def test_a_process_pool_of_fresh_interpreters_gives_the_same_trials():
    # What a cluster's executor does too: every trial goes to another interpreter as one pickled call.
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:
        pooled = run_experiment(2, 2, seed=10, settings=SHORT, executor=pool, runner=synthetic_handover)
    assert pooled == run_experiment(2, 2, seed=10, settings=SHORT, runner=synthetic_handover)


def test_the_number_of_updates_comes_from_the_settings_unless_given():
    two = run_experiment(1, settings=replace(SHORT, n_updates=2), runner=synthetic_handover)
    assert two["settings"]["updates"] == 2 and len(two["trials"][0]["expected_reward"]) == 2
    one = run_experiment(1, 1, settings=replace(SHORT, n_updates=2), runner=synthetic_handover)
    assert one["settings"]["updates"] == 1


class _ElsewhereExecutor(Executor):
    """Runs each call at once, in another working directory, like a cluster's worker."""

    def __init__(self, where):
        self.where = where

    def submit(self, fn, /, *args, **kwargs):
        future, here = Future(), os.getcwd()
        os.chdir(self.where)
        try:
            future.set_result(fn(*args, **kwargs))
        except Exception as error:
            future.set_exception(error)
        finally:
            os.chdir(here)
        return future


def test_a_relative_out_dir_is_the_callers_folder_for_every_worker(tmp_path, monkeypatch):
    (tmp_path / "caller").mkdir()
    (tmp_path / "worker").mkdir()
    monkeypatch.chdir(tmp_path / "caller")
    run_experiment(1, 1, settings=SHORT, runner=synthetic_handover, out_dir="runs",
                   executor=_ElsewhereExecutor(tmp_path / "worker"))
    assert (tmp_path / "caller" / "runs" / "trial_seed0.json").exists()
    assert (tmp_path / "caller" / "runs" / "feedback_seed0.jsonl").exists()
    assert not (tmp_path / "worker" / "runs").exists()


def test_a_failed_trial_keeps_the_finished_initial_evaluation_for_a_resume(tmp_path):
    def fails_in_the_trials(episode_id, context, omega, seed):
        if episode_id == 5:  # the evaluation's 3 episodes have ids 0-2, and take milliseconds
            time.sleep(1.0)
            raise RuntimeError("the simulator crashed")
        return synthetic_handover(episode_id, context, omega, seed)

    kept = dict(settings=SHORT, out_dir=str(tmp_path), evaluation_episodes=3)
    with ThreadPoolExecutor(2) as pool, pytest.raises(RuntimeError, match="crashed") as caught:
        run_experiment(1, 2, seed=4, executor=pool, runner=fails_in_the_trials, **kept)
    assert any("the trial of seed 4 failed" in note for note in caught.value.__notes__)
    assert (tmp_path / experiment.INITIAL_EVALUATION_FILE).exists()
    record = made_with(replace(SHORT, n_updates=2), "noisy", "varied", 3, "paper")
    assert finished_results(tmp_path, [4], record)[1] is not None


def test_the_table_shows_every_trial_and_how_far_the_policy_moved():
    summary = run_experiment(3, 3, seed=20, settings=SHORT, runner=synthetic_handover)
    table = format_table(summary)
    for trial in summary["trials"]:
        gp, truth = trial["expected_reward"], trial["true_quality"]
        row = next(line for line in table.splitlines() if line.split()[:1] == [str(trial["seed"])])
        assert f"{gp[0]:.2f} -> {gp[-1]:.2f}" in row and f"{truth[0]:.2f} -> {truth[-1]:.2f}" in row
    rose = sum(t["true_quality"][-1] > t["true_quality"][0] for t in summary["trials"])
    verdict = "yes" if rose == 3 else f"no ({rose} of 3)"
    assert f"true quality rose in every one of 3 trials: {verdict}" in table
    assert summary["true_quality_improved_in_every_trial"] == (rose == 3)
    # A yes says how close the closest trial came (a batch reads its policy with an error of about 0.2-0.3).
    said = []
    for key, line in (("expected_reward", "expected latent reward rose"), ("true_quality", "true quality rose")):
        rises = {t["seed"]: t[key][-1] - t[key][0] for t in summary["trials"]}
        least = min(rises, key=rises.get)
        if rises[least] > 0:
            said.append(f"{line} in every one of 3 trials: yes (least in trial {least}: {rises[least]:+.2f})")
        else:
            said.append(f"{line} in every one of 3 trials: no ({sum(r > 0 for r in rises.values())} of 3)")
        assert said[-1] in table.splitlines(), table
    assert any(": yes (least in trial" in line for line in said)  # this seed checks the new words too
    # The paper gives no figure for x and z ("almost 100 N/m lower"): the table marks its 175 as approximate.
    rows = {line.split()[0]: line for line in table.splitlines() if line.startswith("  ")}
    assert "~175.00" in rows["stiffness_x"] and "~175.00" in rows["stiffness_z"] and "~" not in rows["stiffness_y"]
    # The shift at the middle speed is the mean policy's, in initial standard deviations.
    a, A = np.array(summary["learned_mean"]), np.array(summary["learned_A"])
    expected = (a + A * MIDDLE_SPEED - P.INITIAL_MEAN) / P.INITIAL_STD
    np.testing.assert_allclose(summary["learned_shift_in_initial_std"], expected)
    slope_row = next(line for line in table.splitlines() if line.lstrip().startswith("finger_slope"))
    assert f"ours {expected[P.NAMES.index('finger_slope')]:+5.1f}" in slope_row


def test_evaluation_speeds_spread_evenly_over_the_contexts():
    np.testing.assert_allclose(evaluation_speeds(3), [0.25, 0.55, 0.85])
    assert evaluation_speeds(50).mean() == pytest.approx(0.55)
    for bad in (0, -2):
        with pytest.raises(ValueError, match=f"n_episodes = {bad}"):
            evaluation_speeds(bad)


def test_evaluating_a_policy_runs_unrated_episodes_with_common_random_numbers():
    policy = LinearGaussianPolicy.initial()
    calls = []

    def runner(episode_id, context, omega, seed):
        calls.append((episode_id, float(context[0]), seed))
        return synthetic_handover(episode_id, context, omega, seed)

    first = evaluate_policy(policy, 12, runner=runner)
    assert [c[0] for c in calls] == list(range(12))
    np.testing.assert_allclose([c[1] for c in calls], evaluation_speeds(12))
    assert first["n_episodes"] == 12 and first["failures"] == 0
    # The mean is the rater's true quality of exactly those episodes.
    qualities = [true_quality(synthetic_handover(k, np.array([s]), w, seed)["metrics"], s)
                 for (k, s, seed), w in zip(calls, policy.sample(evaluation_speeds(12)[:, None],
                                                                 np.random.default_rng([first["seed"], 0])),
                                            strict=True)]
    assert first["mean"] == pytest.approx(np.mean(qualities))
    assert first["sem"] == pytest.approx(np.std(qualities, ddof=1) / np.sqrt(12))
    # Another policy meets the same people at the same speeds; the same seed repeats the evaluation.
    a = P.INITIAL_MEAN.copy()
    a[P.NAMES.index("stiffness_y")] = 700.0
    stiffer = LinearGaussianPolicy(a, policy.A, policy.Sigma, policy.lower, policy.upper)
    second = evaluate_policy(stiffer, 12, runner=runner)
    assert [c[2] for c in calls[12:]] == [c[2] for c in calls[:12]]
    assert second["mean"] > first["mean"]  # the synthetic handover is faster with a stiffer y
    assert evaluate_policy(policy, 12, runner=synthetic_handover) == first
    assert evaluate_policy(policy, 12, runner=synthetic_handover, seed=5) != first


def test_the_experiment_evaluates_the_initial_and_every_learned_policy():
    summary = run_experiment(2, 3, seed=30, settings=SHORT, runner=synthetic_handover, evaluation_episodes=10)
    evaluation = summary["evaluation"]
    initial = evaluate_policy(LinearGaussianPolicy.initial(), 10, runner=synthetic_handover)
    assert evaluation["initial_policy"] == initial and evaluation["n_episodes"] == 10
    learned = []
    for trial in summary["trials"]:
        policy = LinearGaussianPolicy.from_dict(trial["policies"][-1])
        assert trial["learned_policy_evaluation"] == evaluate_policy(policy, 10, runner=synthetic_handover)
        learned.append(trial["learned_policy_evaluation"]["mean"])
    assert evaluation["learned_policy_mean"] == pytest.approx(np.mean(learned))
    assert evaluation["better_in_every_trial"] == all(q > initial["mean"] for q in learned)
    json.dumps(summary, allow_nan=False)
    with ThreadPoolExecutor(2) as pool:  # on an executor the initial evaluation runs beside the trials
        assert run_experiment(2, 3, seed=30, settings=SHORT, runner=synthetic_handover, evaluation_episodes=10,
                              executor=pool) == summary
    table = format_table(summary)
    assert "true quality on 10 unrated episodes" in table
    for trial in summary["trials"]:
        row = next(line for line in table.splitlines() if line.split()[:1] == [str(trial["seed"])])
        e = trial["learned_policy_evaluation"]
        assert row.endswith(f"{e['mean']:.2f} ± {e['sem']:.2f}")
    # One episode has no standard error: the summary stays valid JSON and the table says so.
    single = run_experiment(1, 2, seed=30, settings=SHORT, runner=synthetic_handover, evaluation_episodes=1)
    assert single["evaluation"]["initial_policy"]["sem"] is None
    json.dumps(single, allow_nan=False)
    assert "(± - s.e.)" in format_table(single)
    better = sum(q > initial["mean"] for q in learned)
    assert ("learned policy evaluated better than the initial one in every one of 2 trials: "
            + ("yes" if better == 2 else f"no ({better} of 2)")) in table
    from handover_tutorial import plots

    ax = plots.learning_curve(summary).axes[0]
    assert any("10 unrated episodes" in t.get_text() for t in ax.get_legend().get_texts())
    # One trial: no band over trials, so its learned policy's bar is its own episodes' ±1.96 s.e., as the
    # initial policy's is; one evaluation episode has none.
    one = run_experiment(1, 2, seed=30, settings=SHORT, runner=synthetic_handover, evaluation_episodes=4)
    ax = plots.learning_curve(one).axes[0]
    assert ax.get_title() == "learning in one trial"
    bars = [c for c in ax.containers if (c.get_label() or "").startswith("true quality on 4")]
    (bar,) = bars
    segment = bar.lines[2][0].get_segments()[0]
    e = one["trials"][0]["learned_policy_evaluation"]
    np.testing.assert_allclose([segment[0][1], segment[1][1]], e["mean"] + 1.96 * e["sem"] * np.array([-1, 1]))
    plots.learning_curve(single)  # draws without an error bar
    # Without it (the default of the Python function), the summary says so and the table has no such rows.
    plain = run_experiment(1, 2, seed=30, settings=SHORT, runner=synthetic_handover)
    assert plain["evaluation"] is None and "unrated" not in format_table(plain)
    with pytest.raises(ValueError, match="evaluation_episodes = -1"):
        run_experiment(1, 2, settings=SHORT, runner=synthetic_handover, evaluation_episodes=-1)


def test_a_summary_needs_every_evaluation_or_none():
    result = one_trial(2, settings=SHORT, runner=synthetic_handover, evaluation_episodes=4)
    with pytest.raises(ValueError, match="together"):
        summarize([result], SHORT)


def test_shift_in_initial_std():
    assert MIDDLE_SPEED == pytest.approx(0.55)
    np.testing.assert_allclose(shift_in_initial_std(P.INITIAL_MEAN, np.zeros(7)), np.zeros(7))
    # The paper's learned rotational stiffness at 0.55 m/s, 1.29 - 0.31 * 0.55 Nm/rad, is 3.3 initial std below.
    paper = shift_in_initial_std(P.as_array(P.PAPER_LEARNED_MEAN), P.as_array(P.PAPER_LEARNED_SLOPE))
    assert paper[0] == pytest.approx((1.29 - 0.31 * 0.55 - 2.75) / 0.5)
    with pytest.raises(ValueError, match=r"shape \(7,\)"):
        shift_in_initial_std(np.zeros(6), np.zeros(7))


def test_learning_improves_the_synthetic_handover():
    settings = LoopSettings(n_updates=6, first_batch=30, batch=10, n_artificial=300, gp_restarts=1)
    summary = run_experiment(1, 6, seed=1, settings=settings, runner=synthetic_handover)
    assert summary["final_true_quality"] > summary["initial_true_quality"] + 0.5
    y = P.NAMES.index("stiffness_y")
    assert summary["learned_mean"][y] + 0.5 * summary["learned_A"][y] > P.INITIAL_MEAN[y]


def test_the_exact_rater_and_epsilon_reach_the_trial_and_the_summary(tmp_path):
    settings = LoopSettings(n_updates=2, first_batch=12, batch=6, n_artificial=150, gp_restarts=1, epsilon=1.5)
    summary = run_experiment(1, 2, seed=3, settings=settings, runner=synthetic_handover, rater="exact",
                             out_dir=str(tmp_path))
    assert summary["settings"]["rater"] == "exact" and summary["settings"]["epsilon"] == 1.5
    assert all(abs(kl - 1.5) < 0.015 for kl in summary["trials"][0]["kl"])  # the bound is active
    log = FeedbackLog(tmp_path / "feedback_seed3.jsonl", create=False)
    truth = {e.episode_id: e.extra["true_quality"] for e in log.episodes}
    assert len(log.feedback) == len(truth) == 18  # one rating per episode, no preferences
    for record in log.feedback:
        assert record.value == int(np.clip(np.rint(truth[record.episode_id]), 1, 10))
    table = format_table(summary)
    assert f"rater = exact: {RATER_DESCRIPTIONS['exact']}" in table and "epsilon = 1.5 (the paper's: 0.75)" in table
    assert "rater =" not in format_table(run_experiment(1, 2, seed=3, settings=SHORT, runner=synthetic_handover))
    with pytest.raises(ValueError, match="rater = 'perfect'"):
        run_experiment(1, 2, settings=SHORT, runner=synthetic_handover, rater="perfect")


def test_implied_preferences_reach_the_summary_and_the_table():
    settings = LoopSettings(n_updates=2, first_batch=12, batch=6, n_artificial=150, gp_restarts=1,
                            implied_preferences=True)
    summary = run_experiment(1, 2, seed=3, settings=settings, runner=synthetic_handover)
    assert summary["settings"]["implied_preferences"] is True
    assert format_table(summary).splitlines()[0] == f"implied preferences: {IMPLIED_PREFERENCES_DESCRIPTION}"
    plain = run_experiment(1, 2, seed=3, settings=SHORT, runner=synthetic_handover)
    assert plain["settings"]["implied_preferences"] is False and "implied" not in format_table(plain)


def test_a_resumed_experiment_reuses_the_kept_trials_and_gives_the_same_summary(tmp_path):
    calls = []

    def counting(episode_id, context, omega, seed):
        calls.append(seed)
        return synthetic_handover(episode_id, context, omega, seed)

    kept = {"settings": SHORT, "out_dir": str(tmp_path), "evaluation_episodes": 3}
    first = run_experiment(3, 3, seed=7, runner=synthetic_handover, **kept)
    assert sorted(p.name for p in tmp_path.glob("*.json")) == [
        "initial_evaluation.json", "trial_seed7.json", "trial_seed8.json", "trial_seed9.json"]
    (tmp_path / "trial_seed8.json").unlink()  # as if the run had been stopped before trial 8 finished
    again = run_experiment(3, 3, seed=7, runner=counting, resume=True, **kept)
    assert json.dumps(again) == json.dumps(first)
    # Only the missing trial ran (its learned policy's evaluation included), not the initial policy's evaluation.
    assert len(calls) == SHORT.first_batch + SHORT.batch * (SHORT.n_updates - 1) + 3
    # Kept results made with other settings are refused before anything runs, naming what differs; none is lost.
    calls.clear()
    other = {**kept, "settings": replace(SHORT, epsilon=1.5)}
    with pytest.raises(ValueError, match=r"trial_seed7.json: it was made with other settings \(epsilon 0.75 there, "
                                         r"1.5 now\); choose another output folder"):
        run_experiment(3, 3, seed=7, runner=counting, resume=True, **other)
    assert calls == [] and (tmp_path / "trial_seed7.json").exists()
    # A trial kept before a setting existed ran with that setting's default, and is reused under it.
    older = json.loads((tmp_path / "trial_seed7.json").read_text(encoding="utf-8"))
    del older["made_with"]["settings"]["artificial_rewards"]
    (tmp_path / "trial_seed7.json").write_text(json.dumps(older))
    assert finished_results(tmp_path, [7], made_with(SHORT, evaluation_episodes=3))[0][7].to_dict() == \
        TrialResult.from_dict(older["result"]).to_dict()
    with pytest.raises(ValueError, match=r"artificial_rewards 'mean' there, 'sample' now"):
        finished_results(tmp_path, [7], made_with(replace(SHORT, artificial_rewards="sample"),
                                                  evaluation_episodes=3))
    with pytest.raises(ValueError, match="resume = True needs out_dir"):
        run_experiment(1, 3, settings=SHORT, runner=synthetic_handover, resume=True)
    broken = json.loads((tmp_path / "trial_seed9.json").read_text(encoding="utf-8"))
    del broken["result"]["updates"][0]["kl"]
    (tmp_path / "trial_seed9.json").write_text(json.dumps(broken))
    with pytest.raises(ValueError, match="trial_seed9.json: its trial is incomplete"):
        run_experiment(3, 3, seed=7, runner=counting, resume=True, **kept)
    # Content that the summary could not read is refused too, naming what is wrong with it.
    for spoil, words in ((lambda r: r.update(updates=[]), "it holds 0 of the 3 updates"),
                         (lambda r: r.update(seed=2), "it holds the trial of seed 2"),
                         (lambda r: r.update(policy={}), "a policy needs the keys a, A, Sigma"),
                         (lambda r: r["updates"][1].update(expected_reward="abc"),
                          "update 2's expected_reward = 'abc' is not a finite number"),
                         (lambda r: r.update(episodes=r["episodes"][:-1]), "it holds 23 of the 24 episodes"),
                         (lambda r: r.update(evaluation=None), "its learned policy's evaluation is missing"),
                         (lambda r: r["evaluation"].update(mean=math.nan),
                          "its learned policy's evaluation's mean = nan is not a finite number"),
                         (lambda r: r["evaluation"].update(n_episodes=2),
                          "its learned policy's evaluation has n_episodes = 2, the run asks for 3")):
        spoilt = json.loads(json.dumps(broken))
        spoilt["result"]["updates"][0]["kl"] = 0.75
        spoil(spoilt["result"])
        (tmp_path / "trial_seed9.json").write_text(json.dumps(spoilt))
        with pytest.raises(ValueError, match=f"trial_seed9.json: its trial is incomplete \\({re.escape(words)}"):
            run_experiment(3, 3, seed=7, runner=counting, resume=True, **kept)
    (tmp_path / "trial_seed9.json").write_text(json.dumps({"made_with": [], "result": {}}))
    with pytest.raises(ValueError, match="trial_seed9.json: it is not a result this package kept"):
        run_experiment(3, 3, seed=7, runner=counting, resume=True, **kept)
    (tmp_path / "trial_seed9.json").write_text("{}")
    with pytest.raises(ValueError, match=r"trial_seed9.json: it is not a result this package kept \(it has no "
                                         r"'made_with' entry\)"):
        run_experiment(3, 3, seed=7, runner=counting, resume=True, **kept)
    # The initial policy's kept evaluation is checked too (it was reused as it was, a NaN mean included).
    spoilt = json.loads(json.dumps(broken))
    spoilt["result"]["updates"][0]["kl"] = 0.75
    (tmp_path / "trial_seed9.json").write_text(json.dumps(spoilt))
    initial = (tmp_path / "initial_evaluation.json").read_text(encoding="utf-8")
    for spoil, words in ((lambda r: r.update(mean=math.nan), "its evaluation's mean = nan is not a finite number"),
                         (lambda r: r.pop("n_episodes"), "its evaluation has n_episodes = None"),
                         (lambda r: r.update(sem="x"), "its evaluation's sem = 'x' is not a finite number"),
                         (lambda r: r.update(failures=4), "its evaluation has failures = 4, not a count in [0, 3]")):
        spoilt_initial = json.loads(initial)
        spoil(spoilt_initial["result"])
        (tmp_path / "initial_evaluation.json").write_text(json.dumps(spoilt_initial))
        with pytest.raises(ValueError, match=f"initial_evaluation.json: {re.escape(words)}.*delete it, or run"):
            run_experiment(3, 3, seed=7, runner=counting, resume=True, **kept)
    (tmp_path / "initial_evaluation.json").write_text(initial)
    (tmp_path / "trial_seed9.json").write_text("{half a fi")
    with pytest.raises(ValueError, match="trial_seed9.json: it is not a result this package kept"):
        run_experiment(3, 3, seed=7, runner=counting, resume=True, **kept)
    assert calls == []
    # A run without resume starts over: it replaces what the folder keeps for its seeds (and only for those).
    run_experiment(1, 3, seed=7, runner=synthetic_handover, **other)
    kept_7 = json.loads((tmp_path / "trial_seed7.json").read_text(encoding="utf-8"))
    assert kept_7["made_with"]["settings"]["epsilon"] == 1.5
    assert (tmp_path / "trial_seed9.json").read_text(encoding="utf-8") == "{half a fi"


def test_a_run_stopped_half_way_leaves_the_earlier_runs_trials_as_they_were(tmp_path):
    kept = {"settings": SHORT, "out_dir": str(tmp_path)}
    run_experiment(2, 3, seed=7, runner=synthetic_handover, **kept)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    assert {"trial_seed7.json", "trial_seed8.json", "feedback_seed7.jsonl", "feedback_seed8.jsonl"} <= set(before)

    class Stopped(Exception):
        pass

    def stops_in_trial_8(episode_id, context, omega, seed):
        started.extend([seed] if episode_id == 0 else [])
        if episode_id == 5 and len(started) == 2:
            raise Stopped
        return synthetic_handover(episode_id, context, omega, seed)

    # Without resume and with other settings: trial 7 runs to the end, trial 8 stops after five episodes.
    started = []
    other = replace(SHORT, epsilon=1.5)
    with pytest.raises(Stopped):
        run_experiment(2, 3, seed=7, runner=stops_in_trial_8, out_dir=str(tmp_path), settings=other)
    # The finished trial replaced its kept result and its log; the stopped one left trial 8's as they were,
    # and its own few answers stay beside them under the running name.
    kept_7 = json.loads((tmp_path / "trial_seed7.json").read_text(encoding="utf-8"))
    assert kept_7["made_with"]["settings"]["epsilon"] == 1.5
    assert (tmp_path / "feedback_seed7.jsonl").read_bytes() != before["feedback_seed7.jsonl"]
    for name in ("trial_seed8.json", "feedback_seed8.jsonl"):
        assert (tmp_path / name).read_bytes() == before[name], name
    assert len(FeedbackLog(tmp_path / "feedback_seed8.jsonl.running", create=False).episodes) == 5
    # A resumed run with the first settings still reuses trial 8, and refuses trial 7, naming why.
    with pytest.raises(ValueError, match=r"trial_seed7.json: it was made with other settings \(epsilon 1.5 there"):
        run_experiment(2, 3, seed=7, runner=synthetic_handover, resume=True, **kept)
    assert finished_results(tmp_path, [8], made_with(SHORT))[0][8].seed == 8
    # The next run of trial 8 starts its log afresh.
    run_experiment(1, 3, seed=8, runner=synthetic_handover, **kept)
    assert not (tmp_path / "feedback_seed8.jsonl.running").exists()
    assert (tmp_path / "feedback_seed8.jsonl").read_bytes() == before["feedback_seed8.jsonl"]


@pytest.mark.parametrize("seed", [-1, 1.5, True, "3"])
def test_a_bad_seed_is_refused_before_anything_is_written(tmp_path, seed):
    run_experiment(1, 3, seed=0, runner=synthetic_handover, settings=SHORT, out_dir=str(tmp_path))
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    with pytest.raises(ValueError, match=rf"seed = {seed!r} must be an integer >= 0"):
        run_experiment(1, 3, seed=seed, runner=synthetic_handover, settings=SHORT, out_dir=str(tmp_path))
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before
    with pytest.raises(ValueError, match=r"seed = -1 must be an integer >= 0"):
        evaluate_policy(LinearGaussianPolicy.initial(), 2, seed=-1, runner=synthetic_handover)
    with pytest.raises(ValueError, match=r"n_trials = 0 must be an integer >= 1"):
        run_experiment(0, 3, runner=synthetic_handover, settings=SHORT)


def test_the_initial_std_reaches_the_trials_the_summary_and_the_table():
    summary = run_experiment(1, 2, seed=3, settings=SHORT, runner=synthetic_handover, initial_std="authors",
                             evaluation_episodes=2)
    assert summary["settings"]["initial_std"] == "authors"
    first_policy = np.array(summary["trials"][0]["policies"][0]["Sigma"])
    np.testing.assert_array_equal(np.diag(first_policy), P.AUTHORS_INITIAL_STD**2)
    table = format_table(summary)
    assert table.splitlines()[0] == f"initial std = authors: {P.INITIAL_STD_DESCRIPTIONS['authors']}"
    assert "moved at 0.55 m/s (the paper's initial std)" in table
    plain = format_table(run_experiment(1, 2, seed=3, settings=SHORT, runner=synthetic_handover))
    assert "initial std =" not in plain and "moved at 0.55 m/s (initial std)" in plain
    with pytest.raises(ValueError, match="initial std = 'wide' is not one of"):
        run_experiment(1, 2, settings=SHORT, runner=synthetic_handover, initial_std="wide")


def test_figures_are_written(tmp_path):
    from handover_tutorial import plots

    summary = run_experiment(2, 2, seed=0, settings=SHORT, runner=synthetic_handover)
    written = plots.save_experiment_figures(summary, tmp_path)
    assert [p.name for p in written] == ["learning_curve.png", "policy_parameters.png", "gp_length_scales.png"]
    for path in written:
        assert path.stat().st_size > 10_000
    # A summary from before the GP's choices were recorded still gets the other two figures.
    for trial in summary["trials"]:
        del trial["gp_hyperparameters"]
    (tmp_path / "older").mkdir()
    written = plots.save_experiment_figures(summary, tmp_path / "older")
    assert [p.name for p in written] == ["learning_curve.png", "policy_parameters.png"]


def test_confidence_band():
    from handover_tutorial.plots import confidence_band

    mean, low, high = confidence_band(np.array([[1.0, 2.0], [3.0, 4.0], [2.0, 3.0]]))
    np.testing.assert_allclose(mean, [2.0, 3.0])
    half = 4.302652729911275 * 1.0 / math.sqrt(3)  # t(0.975, 2) * std / sqrt(n)
    np.testing.assert_allclose(high - mean, half)
    np.testing.assert_allclose(mean - low, half)
    single = confidence_band(np.array([[1.0, 2.0]]))
    np.testing.assert_allclose(single[1], single[2])
    # A trial without a value at a point (NaN) does not count there: the band is that of the trials that have one.
    curves = np.array([[2.0, 1.0, np.nan], [3.0, np.nan, np.nan], [np.nan, 5.0, np.nan], [5.0, 7.0, 4.0],
                       [6.0, 8.0, np.nan]])
    mean, low, high = confidence_band(curves)
    for j in range(2):
        values = curves[:, j][np.isfinite(curves[:, j])]
        half = stats.t.ppf(0.975, len(values) - 1) * values.std(ddof=1) / math.sqrt(len(values))
        np.testing.assert_allclose([mean[j], low[j], high[j]], values.mean() + np.array([0.0, -half, half]))
    assert mean[2] == low[2] == high[2] == 4.0  # one trial: no band, as for a single trial
    with pytest.raises(ValueError, match="n_trials"):
        confidence_band(np.array([1.0, 2.0]))


def test_the_summary_counts_the_trials_that_reached_about_8(monkeypatch):
    summary = run_experiment(3, 3, seed=40, settings=SHORT, runner=synthetic_handover, evaluation_episodes=6)
    goal, trials = summary["goal"], summary["trials"]
    assert goal["threshold"] == P.ABOUT_PAPER_FINAL_REWARD == 7.8
    assert goal["expected_reward"] == sum(t["expected_reward"][-1] >= 7.8 for t in trials)
    assert goal["true_quality"] == sum(t["true_quality"][-1] >= 7.8 for t in trials)
    assert goal["learned_policy"] == sum(t["learned_policy_evaluation"]["mean"] >= 7.8 for t in trials)
    assert format_table(summary).splitlines()[-1] == (
        f"trials that reached about 8 (7.8 or more) after learning, of 3: GP estimate {goal['expected_reward']}, "
        f"newest batch's true quality {goal['true_quality']}, learned policy evaluated {goal['learned_policy']}")
    # With the threshold between the trials' lowest and highest GP estimate, some count and some do not.
    last = sorted(t["expected_reward"][-1] for t in trials)
    assert last[0] < last[-1]
    middle = 0.5 * (last[0] + last[-1])
    monkeypatch.setattr(experiment, "ABOUT_PAPER_FINAL_REWARD", middle)
    unevaluated = summarize([one_trial(40 + k, settings=SHORT, runner=synthetic_handover) for k in range(3)], SHORT)
    assert 0 < unevaluated["goal"]["expected_reward"] == sum(v >= middle for v in last) < 3
    assert unevaluated["goal"]["learned_policy"] is None  # not evaluated: not known
    assert "learned policy evaluated" not in format_table(unevaluated).splitlines()[-1]


def test_one_average_person_can_take_every_handover():
    # The real simulated handover, 10 episodes: with the average person the same parameters at the same hand
    # speed score far more alike from one seed to the next than with the people the seeds draw.
    speed, omega = np.array([0.3]), P.INITIAL_MEAN
    spread = {}
    for person in P.PERSON_KINDS:
        results = [simulate(seed, speed, omega, seed, person=person) for seed in range(5)]
        spread[person] = np.std([true_quality(r["metrics"], r["speed"]) for r in results])
    assert spread["average"] < 0.5 * spread["varied"]
    with pytest.raises(ValueError, match="person = 'tall' is not one of varied, average"):
        simulate(0, speed, omega, 0, person="tall")


def test_the_person_kind_reaches_the_summary_and_the_table():
    results = [one_trial(50, settings=SHORT, runner=synthetic_handover)]
    summary = summarize(results, SHORT, person="average")
    assert summary["settings"]["person"] == "average"
    assert format_table(summary).splitlines()[0] == f"person = average: {P.PERSON_DESCRIPTIONS['average']}"
    assert not format_table(summarize(results, SHORT)).startswith("person")
    with pytest.raises(ValueError, match="person = 'tall' is not one of"):
        run_experiment(1, 2, settings=SHORT, runner=synthetic_handover, person="tall")
    with pytest.raises(ValueError, match="another runner brings its own"):
        run_experiment(1, 2, settings=SHORT, runner=synthetic_handover, person="average")


def test_example_handovers_run_the_initial_and_the_learned_mean_at_two_speeds():
    # A learned policy whose mean leaves the safe range at 0.9 m/s: the example runs it clipped, as a sample is.
    learned_a = P.as_array(finger_slope=1.0, d_max=700.0)
    learned_A = P.as_array(stiffness_rot=0.0, stiffness_x=0.0, stiffness_y=0.0, stiffness_z=0.0, finger_slope=0.0,
                           d_min=0.0, d_max=200.0)
    summary = {"learned_mean": learned_a.tolist(), "learned_A": learned_A.tolist(), "settings": {"person": "average"}}
    examples = experiment.example_handovers(summary)
    assert list(examples) == ["initial, static", "learned, static", "initial, dynamic", "learned, dynamic"]
    for label, episode in examples.items():
        speed = 0.15 if "static" in label else 0.9
        assert episode.speed == speed
        wanted = P.INITIAL_MEAN if label.startswith("initial") else P.clip_to_bounds(learned_a + learned_A * speed)
        np.testing.assert_allclose(P.as_array(episode.params), wanted)
    assert examples["learned, dynamic"].params["d_max"] == P.UPPER[P.NAMES.index("d_max")]  # 880 mm before clipping
    assert examples["learned, static"].params["finger_slope"] == 1.0
    # Over several trials the learned policy shown is their mean, which no single trial learned: its label says so.
    several = experiment.example_handovers({**summary, "trials": [{}] * 5}, static_speed=0.5, dynamic_speed=0.6)
    assert list(several) == ["initial, static", "learned (mean of 5 trials), static", "initial, dynamic",
                             "learned (mean of 5 trials), dynamic"]


def test_an_evaluation_size_or_a_resume_switch_that_is_not_what_it_seems_is_refused(tmp_path):
    policy = LinearGaussianPolicy.initial()
    for n in (2.5, "3", True, 0):
        with pytest.raises(ValueError, match=re.escape(f"n_episodes = {n!r} must be a whole number of episodes")):
            experiment.evaluate_policy(policy, n, runner=synthetic_handover)
    with pytest.raises(ValueError, match="resume = 'no' must be True or False"):
        run_experiment(1, 3, settings=SHORT, runner=synthetic_handover, out_dir=str(tmp_path), resume="no")
    assert list(tmp_path.iterdir()) == []


def test_a_trial_whose_log_another_run_replaced_keeps_nothing(tmp_path):
    # Another process starting the same trial in the same folder (outside run_experiment, which holds the folder)
    # replaces the growing log while this trial evaluates its policy: the trial must not keep its result beside a
    # log that is not its own.
    running = tmp_path / "feedback_seed4.jsonl.running"
    calls = []

    def replaced_during_the_evaluation(episode_id, context, omega, seed):
        calls.append(episode_id)
        if len(calls) == SHORT.total_episodes + 1:
            running.unlink()
            FeedbackLog(running, metadata={"another": "run"})
        return synthetic_handover(episode_id, context, omega, seed)

    with pytest.raises(RuntimeError, match="is no longer this trial's feedback log: another run writing to"):
        one_trial(4, settings=SHORT, out_dir=str(tmp_path), runner=replaced_during_the_evaluation,
                  evaluation_episodes=3, kept_with={"any": "record"})
    assert not (tmp_path / "feedback_seed4.jsonl").exists() and not (tmp_path / "trial_seed4.json").exists()


@needs_folder_lock
def test_a_second_experiment_on_a_held_folder_stops_before_it_writes(tmp_path):
    with held_by_another_process(tmp_path), pytest.raises(FolderInUse, match="another run is writing to"):
        run_experiment(1, 3, settings=SHORT, runner=synthetic_handover, out_dir=str(tmp_path))
    assert sorted(p.name for p in tmp_path.iterdir()) == [LOCK_FILE]
    run_experiment(1, 3, settings=SHORT, runner=synthetic_handover, out_dir=str(tmp_path))  # free again
    assert (tmp_path / "trial_seed0.json").exists()


def test_the_table_of_one_update_does_not_call_the_initial_policy_learned():
    # After one update no rated batch has run a learned policy: the last point of the curve is the first.
    summary = run_experiment(1, 1, seed=3, settings=SHORT, runner=synthetic_handover, evaluation_episodes=3)
    table = format_table(summary)
    assert "one update: every rated batch ran the initial policy" in table
    after = [line for line in table.splitlines() if line.startswith("  after learning")]
    assert len(after) == 2 and all(line.split()[2] == "-" for line in after)
    assert "rose in every one" not in table
    assert "learned policy evaluated better than the initial one" in table
    assert "after learning, of 1: learned policy evaluated" in table
    assert "one update" not in format_table(run_experiment(1, 2, seed=3, settings=SHORT, runner=synthetic_handover))


def test_a_kept_trial_beside_a_log_it_did_not_write_runs_again_on_resume(tmp_path):
    kept = {"settings": SHORT, "out_dir": str(tmp_path)}
    first = run_experiment(1, 3, seed=5, runner=synthetic_handover, **kept)
    log, trial = tmp_path / "feedback_seed5.jsonl", tmp_path / "trial_seed5.json"
    assert json.loads(trial.read_text(encoding="utf-8"))["feedback_log"] == experiment.log_fingerprint(log)
    original, kept_trial = log.read_bytes(), trial.read_bytes()
    calls = []

    def counting(episode_id, context, omega, seed):
        calls.append(seed)
        return synthetic_handover(episode_id, context, omega, seed)

    # A log cut short (a copy that stopped half-way), and one with the same length but another content.
    for spoilt, why in ((original[:len(original) // 2], f"{len(original) // 2} bytes, the trial's log had "
                                                          f"{len(original)}"),
                        (original.replace(b'"context":0.', b'"context":1.', 1), "another content")):
        assert spoilt != original
        log.write_bytes(spoilt)
        assert experiment.trials_beside_another_log(tmp_path, [5, 6]) == {5: why}
        assert finished_results(tmp_path, [5], made_with(SHORT))[0] == {}  # not reused
        calls.clear()
        again = run_experiment(1, 3, seed=5, runner=counting, resume=True, **kept)
        # It ran again, which gave the same trial and wrote its log back.
        assert len(calls) == SHORT.total_episodes and json.dumps(again) == json.dumps(first)
        assert log.read_bytes() == original and trial.read_bytes() == kept_trial
    # A trial kept before the package recorded its log's fingerprint is reused as before.
    older = json.loads(kept_trial)
    del older["feedback_log"]
    trial.write_text(json.dumps(older), encoding="utf-8")
    log.write_bytes(original[:100])
    assert experiment.trials_beside_another_log(tmp_path, [5]) == {}
    assert finished_results(tmp_path, [5], made_with(SHORT))[0][5].seed == 5


def test_a_trial_whose_result_cannot_be_written_leaves_the_earlier_trial_and_log(tmp_path, monkeypatch):
    # A full disk while the result is written: the earlier run's trial and its log stay together, as they were.
    kept = {"settings": SHORT, "out_dir": str(tmp_path)}
    run_experiment(1, 3, seed=5, runner=synthetic_handover, **kept)
    before = {name: (tmp_path / name).read_bytes() for name in ("trial_seed5.json", "feedback_seed5.jsonl")}

    def full(path, *args, **kwargs):
        raise OSError(28, "No space left on device", str(path))

    monkeypatch.setattr(experiment, "_keep", full)
    with pytest.raises(OSError, match="No space left"):
        run_experiment(1, 3, seed=5, runner=synthetic_handover, out_dir=str(tmp_path),
                       settings=replace(SHORT, epsilon=1.5))
    assert {name: (tmp_path / name).read_bytes() for name in before} == before
    monkeypatch.undo()
    assert finished_results(tmp_path, [5], made_with(SHORT))[0][5].seed == 5
