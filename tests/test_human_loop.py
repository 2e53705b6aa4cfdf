"""The human-in-the-loop session with a fast fake runner (toy episodes, no PyBullet), answered in code."""

from __future__ import annotations

import io
import json
import math
import re

import numpy as np
import pytest
from PIL import Image as PILImage
from test_widgets import synthetic_episode, synthetic_frames

from handover_tutorial import params
from handover_tutorial.feedback.log import FeedbackLog
from handover_tutorial.feedback.records import Rating
from handover_tutorial.human_loop import HumanLoopSession, episode_seed, live_curve_png, plot_live_curve
from handover_tutorial.learn.loop import LoopSettings

SETTINGS = LoopSettings(first_batch=3, batch=2, n_updates=3, n_artificial=40, gp_restarts=1)


class ToyRunner:
    """Made-up episodes whose handover gets quicker as the stiffness along x drops; counts its calls."""

    def __init__(self):
        self.calls: list[tuple[np.ndarray, float, int]] = []

    def __call__(self, omega, speed, seed):
        self.calls.append((np.array(omega), speed, seed))
        episode = synthetic_episode(speed, seed)
        x = params.unit_box(omega)[params.NAMES.index("stiffness_x")]
        episode.params = params.as_dict(omega)
        episode.metrics = type(episode.metrics)(
            **{**episode.metrics.__dict__, "handover_time": 0.4 + 1.2 * x}
        )
        return episode


def toy_answer(session: HumanLoopSession, step: int) -> list:
    """A person who prefers quick handovers: rates clear cases, compares the rest with the previous one."""
    t = session.current_episode.metrics.handover_time
    if session.current.previous_id is None or t < 0.6 or t > 1.4:
        return session.answer(rating=int(np.clip(round(10 - 6 * (t - 0.4)), 1, 10)))
    if step % 5 == 4:
        return session.answer(skip=True)
    previous = session.log.episode(session.current.previous_id).metrics["handover_time"]
    return session.answer(preference="better" if t < previous else "worse")


def make(tmp_path, name="log.jsonl", **kwargs):
    kwargs.setdefault("settings", SETTINGS)
    kwargs.setdefault("runner", ToyRunner())
    kwargs.setdefault("render", False)
    return HumanLoopSession(tmp_path / name, seed=kwargs.pop("seed", 4), **kwargs)


def same_policy(a, b) -> bool:
    return all(np.array_equal(getattr(a, k), getattr(b, k)) for k in ("a", "A", "Sigma"))


def test_a_batch_of_answers_makes_a_policy_update(tmp_path):
    session = make(tmp_path)
    start = session.policy.copy()
    assert session.current.episode_id == 0 and session.current.previous_id is None
    for step in range(SETTINGS.first_batch):
        assert session.history == []
        toy_answer(session, step)
    assert len(session.history) == 1
    update = session.history[0]
    assert update.n_episodes == SETTINGS.first_batch
    assert 1.0 <= update.expected_reward <= 10.0
    assert not same_policy(session.policy, start)
    # The next batch has started: episode 3 is on show and compares with episode 2.
    assert session.current.episode_id == 3 and session.current.previous_id == 2
    logged = FeedbackLog(session.log.path)
    assert [e.episode_id for e in logged.episodes] == [0, 1, 2, 3]
    assert len(logged.feedback) == 3


def test_every_episode_is_logged_before_it_is_shown_with_its_seed(tmp_path):
    runner = ToyRunner()
    session = make(tmp_path, runner=runner)
    logged = FeedbackLog(session.log.path).episodes
    assert len(logged) == 1
    omega, speed, seed = runner.calls[0]
    assert logged[0].extra["seed"] == seed == episode_seed(4, 0)
    np.testing.assert_array_equal(logged[0].omega_array, omega)
    assert logged[0].context == speed
    assert params.SPEED_MIN <= speed <= params.SPEED_MAX


def test_restart_from_the_log_reproduces_the_same_policy(tmp_path):
    reference = make(tmp_path, "reference.jsonl")
    for step in range(5):
        toy_answer(reference, step)
    assert len(reference.history) == 2

    first = make(tmp_path, "restarted.jsonl")
    for step in range(4):
        toy_answer(first, step)
    resumed = make(tmp_path, "restarted.jsonl")  # the kernel restarted: a new session on the same file
    assert resumed.resumed == 5
    assert len(resumed.history) == 1
    assert same_policy(resumed.policy, first.policy)
    assert resumed.current.episode_id == first.current.episode_id == 4
    toy_answer(resumed, 4)
    assert len(resumed.history) == 2
    assert same_policy(resumed.policy, reference.policy)
    assert [u.expected_reward for u in resumed.history] == [u.expected_reward for u in reference.history]
    assert resumed.current.omega == reference.current.omega


def test_an_unanswered_episode_is_shown_again_after_restart(tmp_path):
    runner = ToyRunner()
    first = make(tmp_path, runner=runner)
    first.answer(rating=6)
    shown = first.current
    again_runner = ToyRunner()
    again = make(tmp_path, runner=again_runner)
    assert again.current.episode_id == shown.episode_id == 1
    assert again.current.omega == shown.omega and again.current.context == shown.context
    assert again.current.previous_id == 0
    # It was simulated again with its own seed; nothing new went into the log.
    assert again_runner.calls[0][2] == runner.calls[1][2]
    assert [e.episode_id for e in FeedbackLog(again.log.path).episodes] == [0, 1]
    again.answer(preference="worse")
    assert [e.episode_id for e in FeedbackLog(again.log.path).episodes] == [0, 1, 2]


def test_an_answer_logged_just_before_a_crash_still_triggers_its_update(tmp_path):
    reference = make(tmp_path, "reference.jsonl")
    for step in range(3):
        toy_answer(reference, step)

    crashed = make(tmp_path, "crashed.jsonl")
    for step in range(2):
        toy_answer(crashed, step)
    # The third answer reached the file, then the kernel died before the policy update.
    ref_answer = FeedbackLog(reference.log.path).feedback[2]
    crashed.log.append(ref_answer)
    resumed = make(tmp_path, "crashed.jsonl")
    assert len(resumed.history) == 1
    assert same_policy(resumed.policy, reference.policy)
    assert resumed.current.episode_id == 3


def test_the_session_finishes_and_refuses_more_answers(tmp_path):
    session = make(tmp_path)
    for step in range(session.total_episodes):
        toy_answer(session, step)
    assert session.done and session.current is None
    assert len(session.history) == SETTINGS.n_updates
    with pytest.raises(ValueError, match="finished"):
        session.answer(rating=5)
    # Reopening a finished log shows nothing more and makes the same updates.
    reopened = make(tmp_path)
    assert reopened.done and reopened.current is None
    assert same_policy(reopened.policy, session.policy)


def test_bad_answers_raise_and_log_nothing(tmp_path):
    session = make(tmp_path)
    before = session.log.path.read_bytes()
    for kwargs, words in (({"rating": 0}, "rating value 0 is out of range"),
                          ({"rating": 7.5}, "rating value 7.5 is invalid"),
                          ({"preference": "better"}, "the first episode has nothing to compare with"),
                          ({}, "no answer for episode 0")):
        with pytest.raises(ValueError, match=re.escape(words)):
            session.answer(**kwargs)
    assert session.log.path.read_bytes() == before
    assert session.current.episode_id == 0


def test_a_log_from_other_settings_is_refused(tmp_path):
    make(tmp_path).answer(rating=5)
    with pytest.raises(ValueError, match="another log_path"):
        make(tmp_path, settings=LoopSettings(first_batch=4, batch=2, n_updates=3, n_artificial=40))
    with pytest.raises(ValueError, match="seed"):
        make(tmp_path, seed=5)
    with pytest.raises(ValueError, match="seed"):
        make(tmp_path, name="other.jsonl", seed=-1)
    # A bad picture setting is refused before the log exists, so the same call with it mended starts afresh.
    # A size the renderer would refuse at the first episode is refused here already.
    for kwargs, words in (({"frame_size": (0, 0)}, "frame_size = (0, 0): width = 0, height = 0 pixels"),
                          ({"frame_size": (2000, 1500)}, "each must be a whole number in [16, 1920]"),
                          ({"frame_size": 320}, "frame_size = 320 must be (width, height)"),
                          ({"fps": -5}, "fps = -5 must be"), ({"fps": math.nan}, "fps = nan must be"),
                          ({"fps": 90}, "in (0, 50]")):
        with pytest.raises(ValueError, match=re.escape(words)):
            make(tmp_path, name="fresh.jsonl", **kwargs)
        assert not (tmp_path / "fresh.jsonl").exists()


def test_the_panel_drives_the_session_and_the_curve_grows(tmp_path):
    session = make(tmp_path, render=True, renderer=lambda episode: synthetic_frames(3))
    panel = session.panel
    assert PILImage.open(io.BytesIO(panel.replay.value)).n_frames == 3
    assert "1 of 7 episodes" in panel.label.value
    curve_before = session.curve.outputs[0]["data"]["image/png"]
    def click(description):  # each episode has its own buttons
        [button] = [b for b in panel.buttons if b.description == description]
        button.click()
        return button

    eight = click("8")
    assert "episode 1" in panel.label.value
    eight.click()  # a double click's second click comes after the panel moved on: it rates nothing
    assert len(FeedbackLog(session.log.path).feedback) == 1 and panel.view.episode_id == 1
    click("better")
    click("about the same")
    assert len(session.history) == 1
    lines = [json.loads(line) for line in session.log.path.read_text(encoding="utf-8").splitlines()]
    kinds = [line["kind"] for line in lines if line["kind"] not in ("header", "episode")]
    assert kinds == ["rating", "preference", "same"]
    assert "rated" not in panel.status.value and "episode 2 about the same as episode 1" in panel.status.value
    curve_after = session.curve.outputs[0]["data"]["image/png"]
    assert len(session.curve.outputs) == 1 and curve_after != curve_before
    # session.answer goes through the same panel, so panel and session never disagree.
    session.answer(rating=3)
    assert FeedbackLog(session.log.path).feedback[-1] == Rating(3, 3)
    assert session.panel.view.episode_id == 4


def test_live_curve_draws_one_point_per_update(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    session = make(tmp_path)
    for step in range(5):
        toy_answer(session, step)
    ax = Figure().add_subplot()
    plot_live_curve(session.history, ax)
    xs, ys = ax.lines[-1].get_data()
    assert list(xs) == [3, 5]
    assert list(ys) == [u.expected_reward for u in session.history]
    empty = Figure().add_subplot()
    plot_live_curve([], empty, first_batch=3)
    assert any("first 3 answers" in t.get_text() for t in empty.texts)
    assert live_curve_png(session.history)[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_person_who_likes_quick_handovers_teaches_a_softer_x(seed, tmp_path):
    # The toy episodes are quicker with a lower stiffness along x; the paper's learned policy also went
    # softer.
    settings = LoopSettings(
        first_batch=6, batch=4, n_updates=5, n_artificial=300, optimize_hyperparameters=False
    )
    session = make(tmp_path, settings=settings, seed=seed)
    for step in range(session.total_episodes):
        toy_answer(session, step)
    initial_x = params.parameter("stiffness_x").initial_mean
    assert session.policy_mean(0.5)["stiffness_x"] < initial_x - 50
    assert session.history[-1].expected_reward > session.history[0].expected_reward


def test_running_the_cell_twice_retires_the_older_panel(tmp_path):
    older = make(tmp_path)
    older_panel = older.panel
    newer = make(tmp_path)
    assert all(b.disabled for b in older_panel.buttons)
    assert "retired" in older_panel.label.value
    before = newer.log.path.read_bytes()
    with pytest.raises(ValueError, match="retired"):
        older.answer(rating=5)
    assert newer.log.path.read_bytes() == before
    newer.answer(rating=5)
    assert FeedbackLog(newer.log.path).feedback == (Rating(0, 5),)
    with pytest.raises(ValueError, match="retired"):  # a click already on its way to the old panel
        older_panel.submit(rating=4)


@pytest.mark.parametrize("failure", [KeyboardInterrupt, np.linalg.LinAlgError])
@pytest.mark.parametrize("with_panel", [False, True])
def test_an_update_cut_short_stops_the_session_and_a_new_one_resumes_exactly(tmp_path, monkeypatch, failure,
                                                                           with_panel):
    reference = make(tmp_path, "reference.jsonl")
    for step in range(4):
        toy_answer(reference, step)

    session = make(tmp_path)
    panel = session.panel if with_panel else None
    for step in range(2):
        toy_answer(session, step)
    from handover_tutorial.learn import loop

    real_update = loop.creps_update

    def cut_short(*args, **kwargs):
        raise failure("cut short")

    monkeypatch.setattr(loop, "creps_update", cut_short)
    with pytest.raises(failure):  # the batch's last answer: its update fails (Ctrl-C, or an error)
        toy_answer(session, 2)
    monkeypatch.setattr(loop, "creps_update", real_update)
    saved = session.log.path.read_bytes()
    # The episode on show is answered: a second answer about it is refused, from code and from the panel.
    with pytest.raises(ValueError, match="run the cell again"):
        session.answer(rating=9)
    if with_panel:
        assert "saved" in panel.error.value and all(b.disabled for b in panel.buttons)
        with pytest.raises(ValueError, match="run the cell again"):
            panel.submit(rating=9)
    assert session.log.path.read_bytes() == saved
    resumed = make(tmp_path)
    assert len(resumed.history) == 1 and resumed.current.episode_id == 3
    toy_answer(resumed, 3)
    assert same_policy(resumed.policy, reference.policy)


def test_answers_written_behind_the_sessions_back_stop_it(tmp_path):
    # rate() on the session's own log adds an answer the running loop never learnt from; the session stops
    # rather than learn something other than what a resumed session would read from the log.
    from handover_tutorial.feedback.widgets import rate

    session = make(tmp_path)
    toy_answer(session, 0)
    rate(session.log, 0, rating=1)
    with pytest.raises(RuntimeError, match="did not give"):
        session.answer(rating=5)
    with pytest.raises(ValueError, match="run the cell again"):
        session.answer(rating=5)
    resumed = make(tmp_path)
    assert resumed.current.episode_id == 2 and FeedbackLog(resumed.log.path).feedback[-1] == Rating(1, 5)


def test_chapter_9_settings_are_short_under_test_mode_only(monkeypatch):
    import handover_tutorial.human_loop as human_loop

    monkeypatch.setattr(human_loop, "TEST_MODE", False)
    assert human_loop.default_settings() == human_loop.HUMAN_SETTINGS
    monkeypatch.setattr(human_loop, "TEST_MODE", True)
    assert human_loop.default_settings() == human_loop.TEST_SETTINGS
    assert human_loop.TEST_SETTINGS.total_episodes < human_loop.HUMAN_SETTINGS.total_episodes


def test_a_runner_that_is_not_a_function_is_refused_before_the_log_exists(tmp_path):
    for kwargs, words in (({"runner": 5}, "runner = 5 must be a function"),
                          ({"renderer": "tiny"}, "renderer = 'tiny' must be a function"),
                          ({"render": "no"}, "render = 'no' must be True or False")):
        with pytest.raises(ValueError, match=re.escape(words)):
            make(tmp_path, name="fresh.jsonl", **kwargs)
        assert not (tmp_path / "fresh.jsonl").exists()


def test_a_session_whose_log_another_kernel_writes_to_stops_and_says_run_the_cell_again(tmp_path):
    # The same chapter open in two kernels: the other one answers first. This session's click writes nothing,
    # its panel closes and says how to go on (not "open the log again", which is for scripts).
    session = make(tmp_path)
    panel = session.panel
    other_kernel = FeedbackLog(session.log.path)
    other_kernel.append(Rating(0, 2))
    before = session.log.path.read_bytes()
    [eight] = [b for b in panel.buttons if b.description == "8"]
    eight.click()
    assert session.log.path.read_bytes() == before
    assert "not recorded" in panel.error.value and "Run the session cell again" in panel.error.value
    assert "FeedbackLog(path)" not in panel.error.value
    assert panel.finished and all(button.disabled for button in panel.buttons)
    with pytest.raises(ValueError, match="Run the session cell again"):
        session.answer(rating=8)
    resumed = make(tmp_path)  # the new session reads both kernels' answers
    assert resumed.current.episode_id == 1 and list(FeedbackLog(resumed.log.path).feedback) == [Rating(0, 2)]


def test_a_session_without_its_panel_says_the_same_when_its_log_changed(tmp_path):
    session = make(tmp_path)
    FeedbackLog(session.log.path).append(Rating(0, 2))
    with pytest.raises(RuntimeError, match="changed on disk since this session last wrote to it.*Run the session"):
        session.answer(rating=8)
    with pytest.raises(ValueError, match="Run the session cell again"):
        session.answer(rating=8)


@pytest.mark.parametrize("answer", [{"skip": True}, {"rating": 10}, {"rating": 1}])
def test_answers_that_tell_no_handover_apart_keep_the_policy_and_say_so(tmp_path, answer):
    session = make(tmp_path)
    panel = session.panel  # the answers go through the rating panel, as the buttons' do
    start = session.policy.copy()
    for _ in range(SETTINGS.first_batch + SETTINGS.batch):
        session.answer(**answer)
    assert [u.kept_policy for u in session.history] == [True, True]
    assert all(u.kl == 0.0 and u.eta is None for u in session.history)
    assert same_policy(session.policy, start)  # C-REPS would have spent ε on thousandths of a point
    assert "tells the handovers apart by less than a hundredth of a point, so the policy stays" in panel.status.value
    assert "update 2 of 3" in panel.status.value
    n, kind = SETTINGS.batch, "skip" if "skip" in answer else "rating"  # the second batch's answers alone
    assert f"(this batch: {n} {kind}{'s' if n > 1 else ''})" in panel.status.value
    session.answer(**answer)  # an answer within a batch says only what was recorded
    assert "update" not in panel.status.value


def test_one_rating_among_skips_moves_the_policy_and_the_panel_says_it_was_updated(tmp_path):
    session = make(tmp_path)
    panel = session.panel
    session.answer(rating=8)
    for _ in range(SETTINGS.first_batch - 1):
        session.answer(skip=True)
    (update,) = session.history
    assert not update.kept_policy and update.kl == pytest.approx(SETTINGS.epsilon, rel=0.01)
    assert "update 1 of 3 made: the next handovers come from the updated policy" in panel.status.value
    # The status line says what the batch was answered with: the student sees how little one rating is.
    skips = SETTINGS.first_batch - 1
    assert f"(this batch: 1 rating, {skips} skip{'s' if skips > 1 else ''})" in panel.status.value
    # Quick handovers rated high, slow ones low: the GP sees the stiffness along x matter.
    for _ in range(SETTINGS.batch * 2):
        session.answer(rating=int(np.clip(round(11 - 6 * session.current_episode.metrics.handover_time), 1, 10)))
    assert session.current is None and "update 3 of 3 made, the last one" in panel.status.value


def test_the_policy_mean_shown_is_the_one_the_robot_runs_inside_the_safe_bounds(tmp_path):
    session = make(tmp_path)
    session.loop.policy.a[params.NAMES.index("d_max")] = 900.0  # a mean beyond the 800 mm bound
    shown = session.policy_mean(0.5)
    assert shown["d_max"] == 800.0
    assert all(params.LOWER[k] <= shown[n] <= params.UPPER[k] for k, n in enumerate(params.NAMES))


def test_the_live_curve_marks_an_update_that_kept_the_policy(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    session = make(tmp_path)
    for _ in range(SETTINGS.first_batch):
        session.answer(skip=True)
    fig, ax = plt.subplots()
    plot_live_curve(session.history, ax, first_batch=SETTINGS.first_batch)
    labels = [text.get_text() for text in ax.get_legend().get_texts()]
    plt.close(fig)
    assert "no information in the answers: policy kept" in labels
    assert ax.get_xlabel() == "episodes before the update (answered or skipped), E"


def test_the_status_line_counts_comparisons_of_every_kind(tmp_path):
    session = make(tmp_path)
    panel = session.panel  # the answers go through the panel
    session.answer(rating=6)
    session.answer(preference="better")
    session.answer(preference="same")  # SETTINGS.first_batch = 3: the first update follows
    assert "update 1 of 3" in panel.status.value
    assert panel.status.value.endswith("(this batch: 1 rating, 2 comparisons)</div>")


def test_a_late_answer_about_an_earlier_episode_counts_where_it_stands_on_resume(tmp_path):
    # rate() on the log by hand after update 1 (about episode 0): resumed, it must not change update 1, which
    # drew the episodes after it, but count from where it stands, as the live session would have.
    from handover_tutorial.feedback.widgets import rate

    sessions = {}
    for name, late in (("late.jsonl", True), ("plain.jsonl", False)):
        live = make(tmp_path, name)
        for step in range(SETTINGS.first_batch):
            toy_answer(live, step)
        if late:
            rate(live.log, 0, rating=1)
        resumed = make(tmp_path, name)
        assert resumed.loop.history[0].policy_after == live.loop.history[0].policy_after  # update 1 as it was
        for step in (3, 4):
            toy_answer(resumed, step)
        assert len(resumed.history) == 2
        sessions[name] = resumed
    # The late answer went into update 2.
    assert not same_policy(sessions["late.jsonl"].policy, sessions["plain.jsonl"].policy)


def test_a_rating_and_a_comparison_of_one_answer_reach_the_log_in_one_write(tmp_path, monkeypatch):
    session = make(tmp_path)
    toy_answer(session, 0)
    writes = []
    original = FeedbackLog._write

    def counted(self, *entries):
        writes.append(len(entries))
        return original(self, *entries)

    monkeypatch.setattr(FeedbackLog, "_write", counted)
    session.answer(rating=4, preference="worse")
    assert writes[0] == 2  # both records in the first write, before the next episode's
    assert [type(r).__name__ for r in FeedbackLog(session.log.path).feedback[-2:]] == ["Rating", "Preference"]
