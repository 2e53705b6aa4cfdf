"""The rating panel and rate() without a browser: clicks are the buttons' own click handlers."""

from __future__ import annotations

import errno
import io
import json

import numpy as np
import pytest
from PIL import Image as PILImage

from handover_tutorial import params
from handover_tutorial.feedback.log import FeedbackLog
from handover_tutorial.feedback.records import Preference, Rating, Same, Skip
from handover_tutorial.feedback.widgets import (
    EpisodeView,
    RatingPanel,
    frames_to_gif,
    metrics_table_html,
    rate,
)
from handover_tutorial.sim.record import Episode, Metrics


def synthetic_episode(speed: float, seed: int, outcome: str = "success") -> Episode:
    """A small made-up episode: a straight-line hand approach and a force bump, no simulator."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 2.0, 21)
    force = np.outer(np.exp(-(((t - 1.0) / 0.2) ** 2)), [0.0, 30.0, 0.0])
    metrics = Metrics(
        handover_time=float(rng.uniform(0.4, 2.0)),
        peak_force=float(rng.uniform(20, 75)),
        peak_torque=float(rng.uniform(4, 8)),
        peak_force_rate=float(rng.uniform(116, 412)),
        time_to_peak_force=float(rng.uniform(0.16, 0.46)),
        outcome=outcome,
    )
    n = len(t)
    return Episode(
        params=params.as_dict(params.INITIAL_MEAN),
        speed=speed,
        seed=seed,
        metrics=metrics,
        time=t,
        robot_hand_pos=np.zeros((n, 3)),
        robot_hand_orn=np.tile([0, 0, 0, 1.0], (n, 1)),
        human_hand_pos=np.outer(1.0 - speed * t, [1.0, 0, 0]),
        bottle_pos=np.zeros((n, 3)),
        bottle_orn=np.tile([0, 0, 0, 1.0], (n, 1)),
        wrist_force=force,
        wrist_torque=0.1 * force,
        finger_command=np.full(n, 150.0),
        joint_positions=np.zeros((n, 7)),
        finger_positions=np.zeros((n, 2)),
    )


def synthetic_frames(n: int = 4, h: int = 24, w: int = 32) -> list[np.ndarray]:
    """Frames whose brightness changes, so the GIF really has n distinct frames."""
    return [np.full((h, w, 3), 40 * i, dtype=np.uint8) for i in range(n)]


def log_lines(path) -> list[dict]:
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line.strip()]


class Chain:
    """A stand-in for a session: logs synthetic episodes and hands the panel the next one after each
    answer."""

    def __init__(self, log: FeedbackLog, n_episodes: int = 4):
        self.log = log
        self.n_episodes = n_episodes
        self.answers: list[list] = []

    def view(self, episode_id: int) -> EpisodeView:
        episode = synthetic_episode(0.1 + 0.2 * episode_id, seed=episode_id)
        self.log.add_episode(episode_id, episode.speed, episode.params, episode.metrics)
        return EpisodeView.from_episode(
            episode_id,
            episode,
            synthetic_frames(),
            previous_id=episode_id - 1 if episode_id else None,
            progress=f"episode {episode_id + 1} of {self.n_episodes}",
        )

    def __call__(self, records):
        self.answers.append(records)
        following = self.log.next_episode_id()
        return self.view(following) if following < self.n_episodes else None


@pytest.fixture
def chain(tmp_path):
    log = FeedbackLog(tmp_path / "feedback.jsonl")
    chain = Chain(log)
    panel = RatingPanel(log, on_answer=chain)
    panel.show(chain.view(0))
    return chain, panel


def button(panel: RatingPanel, description: str):
    matches = [b for b in panel.buttons if b.description == description]
    assert len(matches) == 1, f"no unique button {description!r}"
    return matches[0]


def test_rating_click_reaches_the_file_at_once_and_moves_on(chain):
    chain, panel = chain
    assert "episode 0" in panel.label.value
    button(panel, "7").click()
    lines = log_lines(chain.log.path)
    assert {"kind": "rating", "episode_id": 0, "value": 7} in lines
    # A fresh reader of the file sees it too: nothing waits in a buffer.
    assert FeedbackLog(chain.log.path).feedback == (Rating(0, 7),)
    assert panel.view.episode_id == 1
    assert "episode 1" in panel.label.value
    assert "rated episode 0: 7/10" in panel.status.value
    assert panel.error.value == ""


def test_first_episode_cannot_be_compared(chain):
    chain, panel = chain
    assert all(b.disabled for b in panel.preference_buttons.values())
    assert panel.preference_row.layout.display == "none"
    assert not any(b.disabled for b in panel.rating_buttons)
    before = chain.log.path.read_bytes()
    button(panel, "better").click()  # a click that slips through a disabled button must not log anything
    assert chain.log.path.read_bytes() == before
    assert "previous" in panel.error.value
    assert panel.view.episode_id == 0


@pytest.mark.parametrize(
    "description, expected",
    [
        ("better", Preference(better=1, worse=0)),
        ("worse", Preference(better=0, worse=1)),
        ("about the same", Same(first=0, second=1)),
    ],
)
def test_comparison_buttons_on_the_second_episode(chain, description, expected):
    chain, panel = chain
    button(panel, "skip").click()
    assert not any(b.disabled for b in panel.preference_buttons.values())
    assert "episode 0" in panel.compare_label.value
    button(panel, description).click()
    assert FeedbackLog(chain.log.path).feedback == (Skip(0), expected)
    assert panel.view.episode_id == 2


def test_every_button_has_a_stable_identity(chain):
    _, panel = chain
    descriptions = [b.description for b in panel.buttons]
    assert descriptions == [str(v) for v in range(1, 11)] + ["better", "worse", "about the same", "skip"]
    classes = [c for b in panel.buttons for c in b._dom_classes]
    for v in range(1, 11):
        assert f"handover-rate-{v}" in classes
    for name in ("handover-better", "handover-worse", "handover-same", "handover-skip"):
        assert name in classes
    assert "handover-panel" in panel.widget._dom_classes


def test_replay_is_an_animated_gif_of_the_frames(chain):
    _, panel = chain
    gif = PILImage.open(io.BytesIO(panel.replay.value))
    assert gif.format == "GIF"
    assert gif.n_frames == 4
    assert gif.size == (32, 24)
    assert panel.replay.layout.display is None


def test_the_replay_plays_once_and_play_again_plays_it_once_more(chain):
    """Moving content that starts by itself must stop or be stoppable: the panel's GIF has no loop count, so a
    browser plays it once; "play again" sends the same frames as new bytes, which the browser plays from the
    start."""
    _, panel = chain
    first = panel.replay.value
    with PILImage.open(io.BytesIO(first)) as gif:
        assert "loop" not in gif.info  # no NETSCAPE2.0 extension: played once
    assert panel.play_again.layout.display is None
    panel.play_again.click()
    again = panel.replay.value
    assert again != first
    with PILImage.open(io.BytesIO(first)) as a, PILImage.open(io.BytesIO(again)) as b:
        assert "loop" not in b.info and a.n_frames == b.n_frames
        for k in range(a.n_frames):
            a.seek(k)
            b.seek(k)
            assert np.array_equal(np.asarray(a.convert("RGB")), np.asarray(b.convert("RGB")))
            assert a.info["duration"] == b.info["duration"]
    panel.play_again.click()
    assert panel.replay.value not in (first, again)  # every play is new to the browser
    panel.show(EpisodeView(1, panel.view.metrics, 0.3, frames=[]))  # no replay: nothing to play again
    assert panel.play_again.layout.display == "none"
    panel.replay_again()
    assert panel.replay.value == b""


def test_a_gif_written_to_keep_loops_and_a_comment_leaves_the_frames_alone():
    frames = synthetic_frames()
    with PILImage.open(io.BytesIO(frames_to_gif(frames, 10.0))) as gif:
        assert gif.info["loop"] == 0  # for ever
    plain, commented = frames_to_gif(frames, 10.0, loop=False), frames_to_gif(frames, 10.0, loop=False, comment=b"x")
    with PILImage.open(io.BytesIO(commented)) as gif:
        assert gif.info["comment"] == b"x"
    assert plain != commented


def test_metrics_table_has_units(chain):
    _, panel = chain
    table = panel.metrics.value
    for text in ("handover time", "peak interaction force", "N/s", "m/s", "stiffness_y", "N/m"):
        assert text in table


def test_finishes_after_the_last_episode(chain):
    chain, panel = chain
    for v in ("3", "5", "8", "10"):
        button(panel, v).click()
    assert panel.finished
    assert all(b.disabled for b in panel.buttons)
    assert [r.value for r in FeedbackLog(chain.log.path).feedback] == [3, 5, 8, 10]
    with pytest.raises(ValueError, match="finished"):
        panel.submit(rating=5)


def test_a_panel_shown_again_after_it_finished_has_its_buttons_back(chain):
    chain, panel = chain
    for v in ("3", "5", "8", "10"):
        button(panel, v).click()
    assert panel.finished and panel.answer_box.layout.display == "none"
    chain.n_episodes = 5
    panel.show(chain.view(4))
    assert not panel.finished and panel.answer_box.layout.display is None
    button(panel, "7").click()
    assert [r.value for r in FeedbackLog(chain.log.path).feedback] == [3, 5, 8, 10, 7]


def test_a_failing_next_episode_keeps_the_answer_and_shows_the_error(tmp_path):
    log = FeedbackLog(tmp_path / "feedback.jsonl")
    chain = Chain(log)

    def broken(records):
        raise RuntimeError("the simulator fell over")

    panel = RatingPanel(log, on_answer=broken, first=chain.view(0))
    button(panel, "4").click()  # must not raise out of the click handler
    assert FeedbackLog(log.path).feedback == (Rating(0, 4),)
    assert "the simulator fell over" in panel.error.value
    assert "saved" in panel.error.value
    assert all(b.disabled for b in panel.buttons)


def test_panel_without_frames_says_there_is_no_replay(tmp_path):
    log = FeedbackLog(tmp_path / "feedback.jsonl")
    episode = synthetic_episode(0.5, 1, outcome="no_release")
    log.add_episode(0, episode.speed, episode.params, episode.metrics)
    panel = RatingPanel(log, first=EpisodeView.from_episode(0, episode))
    assert panel.replay.layout.display == "none"
    assert panel.no_replay.layout.display is None
    assert "no release" in panel.metrics.value
    button(panel, "2").click()  # no callback: it records and stays
    assert FeedbackLog(log.path).feedback == (Rating(0, 2),)


# -- rate() without a panel ----------------------------------------------------------------------------------


@pytest.fixture
def two_logged(tmp_path):
    log = FeedbackLog(tmp_path / "feedback.jsonl")
    for i in range(2):
        episode = synthetic_episode(0.3 + 0.4 * i, seed=i)
        log.add_episode(i, episode.speed, episode.params, episode.metrics)
    return log


def test_rate_writes_what_it_returns(two_logged):
    records = rate(two_logged, 1, rating=9, preference="better", previous_id=0)
    assert records == [Rating(1, 9), Preference(1, 0)]
    assert FeedbackLog(two_logged.path).feedback == tuple(records)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"rating": 0}, "1 to 10"),
        ({"rating": 11}, "1 to 10"),
        ({"rating": 7.5}, "7.5"),
        ({"rating": float("nan")}, "nan"),
        ({"rating": True}, "True"),
        ({"preference": "much better", "previous_id": 0}, "much better"),
        ({"preference": ["better"], "previous_id": 0}, r"\['better'\] is not one of"),
        ({"preference": "better", "previous_id": [0]}, r"\[0\] is not an episode id"),
        ({"preference": "better"}, "previous_id"),
        ({"preference": "better", "previous_id": 1}, "itself"),
        ({"preference": "worse", "previous_id": 5}, "5"),
        ({}, "no answer"),
        ({"skip": True, "rating": 5}, "skip"),
        ({"skip": "yes"}, "skip"),
        (
            {"rating": 8, "preference": "sideways", "previous_id": 0},
            "sideways",
        ),  # the valid rating is not kept
    ],
)
def test_rate_rejects_bad_answers_and_leaves_the_file_alone(two_logged, kwargs, message):
    before = two_logged.path.read_bytes()
    with pytest.raises(ValueError, match=message):
        rate(two_logged, 1, **kwargs)
    assert two_logged.path.read_bytes() == before


def test_rate_takes_numpys_true_for_a_skip_as_the_session_does_for_render(two_logged):
    (record,) = rate(two_logged, 1, skip=np.True_)
    assert record == Skip(1) and FeedbackLog(two_logged.path).feedback == (Skip(1),)


def test_rate_rejects_an_unknown_episode(two_logged):
    before = two_logged.path.read_bytes()
    with pytest.raises(ValueError, match="7"):
        rate(two_logged, 7, rating=5)
    assert two_logged.path.read_bytes() == before


def test_invalid_answer_in_the_panel_is_shown_not_logged(chain):
    chain, panel = chain
    before = chain.log.path.read_bytes()
    with pytest.raises(ValueError):
        panel.submit(rating=12)
    assert chain.log.path.read_bytes() == before
    assert "12" in panel.error.value and "not recorded" in panel.error.value
    assert panel.view.episode_id == 0
    button(panel, "6").click()  # the panel still works, and the error line clears
    assert panel.error.value == ""
    assert panel.view.episode_id == 1


def test_gif_rejects_bad_frames():
    with pytest.raises(ValueError, match="empty"):
        frames_to_gif([])
    with pytest.raises(ValueError, match="float64"):
        frames_to_gif([np.zeros((4, 4, 3))])
    with pytest.raises(ValueError, match="frame 1"):
        frames_to_gif([np.zeros((4, 4, 3), np.uint8), np.zeros((5, 4, 3), np.uint8)])
    with pytest.raises(ValueError, match="fps"):
        frames_to_gif(synthetic_frames(), fps=0)


@pytest.mark.parametrize("fps", [8.0, 15.0, 30.0, 50.0])
def test_gif_replay_keeps_the_episodes_pace(fps):
    n = 22  # 1.47 s of episode at 15 frames a second
    frames = [np.full((4, 4, 3), 10 * i, np.uint8) for i in range(n)]  # all different: none merged
    with PILImage.open(io.BytesIO(frames_to_gif(frames, fps))) as gif:
        delays = []
        for k in range(gif.n_frames):
            gif.seek(k)
            delays.append(gif.info["duration"])
    assert len(delays) == n
    # each frame ends at k/fps to the nearest hundredth of a second, so the whole replay lasts n/fps
    assert np.allclose(np.cumsum(delays), 1000.0 * np.arange(1, n + 1) / fps, atol=5.0 + 1e-9)
    assert min(delays) >= 20  # browsers show shorter delays as 100 ms


def test_gif_refuses_a_rate_it_cannot_play():
    with pytest.raises(ValueError, match=r"fps = 60 must be .* in \(0, 50\]"):
        frames_to_gif(synthetic_frames(), fps=60)


def test_metrics_table_shows_missing_values_as_a_dash():
    metrics = Metrics(float("nan"), 50.0, 5.0, 200.0, float("nan"), "drop")  # premature slip unknown too
    table = metrics_table_html(metrics, 0.4)
    assert table.count("–") == 3
    assert "drop" in table and "0.40" in table


def test_a_log_that_cannot_be_written_is_named_in_the_panel(tmp_path):
    # A full disk or a read-only log: the click writes nothing, and the panel says so instead of staying silent.
    log = FeedbackLog(tmp_path / "feedback.jsonl")
    chain = Chain(log)
    panel = RatingPanel(log, on_answer=chain, first=chain.view(0))
    before = log.path.read_bytes()

    def full_disk(entry):
        raise OSError(errno.ENOSPC, "No space left on device")

    log._write = full_disk
    button(panel, "8").click()
    assert log.path.read_bytes() == before
    assert "not recorded" in panel.error.value and "No space left on device" in panel.error.value
    assert str(log.path) in panel.error.value
    assert panel.view.episode_id == 0 and "recorded" not in panel.status.value


def test_a_log_left_unmended_says_why_in_the_panel(tmp_path):
    # A read-only log that ends in an unfinished line is read, but the panel cannot add to it, and says why.
    log = FeedbackLog(tmp_path / "feedback.jsonl")
    chain = Chain(log)
    panel = RatingPanel(log, on_answer=chain, first=chain.view(0))
    log.unrepaired = "its last line is unfinished and could not be cut away (Permission denied)"
    before = log.path.read_bytes()
    button(panel, "8").click()
    assert log.path.read_bytes() == before
    assert "not recorded" in panel.error.value and "make the file writable" in panel.error.value
    assert panel.error.value.count(str(log.path)) == 1 and panel.view.episode_id == 0


def test_a_second_writer_on_the_log_is_named_in_the_panel(tmp_path):
    # The same log open in two notebooks: the panel's click writes nothing and says why.
    log = FeedbackLog(tmp_path / "feedback.jsonl")
    chain = Chain(log)
    panel = RatingPanel(log, on_answer=chain, first=chain.view(0))
    other = FeedbackLog(log.path)
    other.append(Rating(0, 3))
    before = log.path.read_bytes()
    button(panel, "8").click()
    assert log.path.read_bytes() == before
    assert "not recorded" in panel.error.value and "changed on disk" in panel.error.value
    assert panel.view.episode_id == 0


# -- for a student who uses the keyboard, a screen reader or a large zoom -----------------------------------


def test_each_button_says_what_its_answer_means(chain):
    chain, panel = chain
    assert button(panel, "7").tooltip == "rate this handover 7 of 10 (1 worst, 10 best)"
    assert "no answer" in button(panel, "skip").tooltip
    button(panel, "7").click()
    # From the second episode on, a comparison names the episode it is compared with.
    assert button(panel, "better").tooltip == "this handover was better than the previous one, episode 0"
    assert button(panel, "worse").tooltip == "this handover was worse than the previous one, episode 0"
    assert button(panel, "about the same").tooltip == ("this handover was about the same as the previous one, "
                                                        "episode 0")


def test_focus_goes_on_from_the_answer_just_given(chain, monkeypatch):
    # The buttons are new for each episode: without this the browser's focus would be lost to the page.
    import ipywidgets

    focused = []
    monkeypatch.setattr(ipywidgets.Button, "focus", lambda self: focused.append(self))
    chain, panel = chain
    button(panel, "7").click()
    assert focused == [button(panel, "7")] and panel.view.episode_id == 1
    button(panel, "better").click()
    assert focused[-1] is button(panel, "better") and panel.view.episode_id == 2
    # An answer typed in a cell leaves the focus where the student types.
    panel.submit(rating=3)
    assert len(focused) == 2 and panel.view.episode_id == 3
    button(panel, "skip").click()  # the last episode: the panel is finished, nothing to focus
    assert panel.finished and len(focused) == 2


def test_the_status_and_error_lines_are_announced(chain):
    chain, panel = chain
    button(panel, "7").click()
    assert panel.status.value.startswith("<div role='status' aria-live='polite'>recorded: rated episode 0: 7/10")
    with pytest.raises(ValueError):
        panel.submit(rating=11)
    assert panel.error.value.startswith("<div role='alert'") and "not recorded" in panel.error.value


def test_the_metrics_table_is_a_data_table(chain):
    from html.parser import HTMLParser

    class Cells(HTMLParser):
        def __init__(self):
            super().__init__()
            self.tags, self.captions, self._in_caption = [], [], False

        def handle_starttag(self, tag, attrs):
            self.tags.append((tag, dict(attrs).get("scope")))
            self._in_caption = tag == "caption"

        def handle_data(self, data):
            if self._in_caption:
                self.captions.append(data)
                self._in_caption = False

    chain, panel = chain
    cells = Cells()
    cells.feed(panel.metrics.value)
    assert cells.captions == ["the episode's metrics", "the controller parameters ω"]
    assert cells.tags.count(("th", "col")) == 6  # metric, value, unit in both tables
    rows = cells.tags.count(("tr", None)) - 2  # less the two header rows
    assert cells.tags.count(("th", "row")) == rows == 2 + 6 + params.DIM  # speed, outcome, 6 metrics; 7 parameters


def test_the_rows_wrap_instead_of_cutting_the_buttons_text(chain):
    _, panel = chain
    rows = [panel._rating_row, panel.preference_row, panel._skip_row, panel.widget.children[1]]
    assert all(row.layout.flex_flow == "row wrap" for row in rows)
    assert all(b.layout.flex == "0 0 auto" and b.layout.width == "auto" for b in panel.buttons)


def test_the_replay_has_a_caption_in_place_of_alternative_text(chain):
    chain, panel = chain
    assert "replay of episode 0, hand speed 0.10 m/s" in panel.replay_caption.value
    panel.show(EpisodeView(1, panel.view.metrics, 0.3, frames=[]))  # no replay: no caption either
    assert panel.replay_caption.value == ""
