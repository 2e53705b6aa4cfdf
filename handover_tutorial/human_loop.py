"""The paper's learning loop with a person as the rater: simulate, show, wait for the answer, learn, resume.

Chapter 9 ("Rate it yourself") runs it. A :class:`HumanLoopSession` drives a
:class:`~handover_tutorial.learn.loop.LearningLoop` one episode at a time: it draws the next episode from the
policy, runs it in the simulator, renders a replay, logs the episode and shows it in the rating panel of
:mod:`handover_tutorial.feedback.widgets`. Nothing blocks: the session returns to the notebook and the next
step happens inside the panel's button callbacks (or :meth:`HumanLoopSession.answer` in tests), so the kernel
stays responsive. After the last answer of a batch of L episodes it fits the GP latent reward to every answer
so far and updates the policy with C-REPS, then redraws the learning curve.

Resuming: everything the session knows is in its feedback log. A new session on the same log replays the
logged episodes and answers into a fresh loop with the same seed. The loop draws the same random numbers in
the same order, so the policy updates come out exactly as before the restart, and an episode that was logged
but not yet answered is simulated again (the same seed gives the same episode) and shown again.

ipywidgets is imported only when a panel is built, so this module imports without Jupyter.
"""

from __future__ import annotations

import os
import weakref
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import asdict
from typing import Any

import numpy as np

from handover_tutorial import TEST_MODE, params
from handover_tutorial.experiment import gp_inputs
from handover_tutorial.feedback.log import FeedbackLog, LoggedEpisode, OtherMetadata
from handover_tutorial.feedback.records import Preference, Rating, Record, Same, Skip
from handover_tutorial.learn.loop import LearningLoop, LoopSettings, UpdateRecord
from handover_tutorial.learn.policy import LinearGaussianPolicy
from handover_tutorial.plots import live_curve_png, plot_live_curve  # noqa: F401  (the live curve of chapter 9)
from handover_tutorial.replay import check_fps, check_frame_size

#: Batches a person can rate in about ten minutes: 6 episodes before the first update, then 4 before each of
#: the other 4 updates (22 episodes in all), with Q = 300 artificial samples per update.
HUMAN_SETTINGS = LoopSettings(first_batch=6, batch=4, n_updates=5, n_artificial=300)
#: The settings under test (``HANDOVER_TUTORIAL_TEST=1``): 2 + 2 episodes, 2 updates, small Q, and the GP's
#: default hyperparameters (maximising the evidence of two answers only says "no signal" and costs time).
TEST_SETTINGS = LoopSettings(
    first_batch=2, batch=2, n_updates=2, n_artificial=50, gp_restarts=1, optimize_hyperparameters=False
)
#: The log a chapter writes when not told otherwise: a file in the working directory.
DEFAULT_LOG = "feedback_log_mine.jsonl"

#: runner(omega (7,) paper's units, speed m/s, seed) -> an Episode (``sim.episode.run_episode`` by default).
Runner = Callable[[np.ndarray, float, int], Any]
#: renderer(episode) -> frames, a list of (H, W, 3) uint8 images.
Renderer = Callable[[Any], Sequence[np.ndarray]]


# The live session of each log file in this process: a newer session on the same file retires the older one,
# so that two panels (say, after the cell was run twice) never write answers for different episodes into one
# log.
_LIVE: dict[str, weakref.ref] = {}


def default_settings() -> LoopSettings:
    """:data:`HUMAN_SETTINGS`, or :data:`TEST_SETTINGS` under test mode."""
    return TEST_SETTINGS if TEST_MODE else HUMAN_SETTINGS


def episode_seed(seed: int, episode_id: int) -> int:
    """The simulator seed of episode ``episode_id`` in a session seeded with ``seed`` (the same on resume)."""
    return int(np.random.SeedSequence([int(seed), int(episode_id)]).generate_state(1)[0] >> 1)


def total_episodes(settings: LoopSettings) -> int:
    """L before the first update plus L before each later one (:attr:`LoopSettings.total_episodes`)."""
    return settings.total_episodes


#: How the status line counts each kind of answer.
_ANSWER_KINDS = {Rating: "rating", Preference: "comparison", Same: "comparison", Skip: "skip"}


def answered_episode(record: Record) -> int:
    """The episode an answer was given for: the newer of the two in a comparison with the previous one."""
    return max(record.episode_ids)


def _default_runner(omega: np.ndarray, speed: float, seed: int):
    from handover_tutorial.sim.episode import run_episode

    return run_episode(omega, speed, seed=seed)


def _frame_size(value) -> tuple[int, int]:
    try:
        width, height = value
    except (TypeError, ValueError):
        raise ValueError(f"frame_size = {value!r} must be (width, height) in whole pixels") from None
    try:
        return check_frame_size(width, height)
    except ValueError as error:
        raise ValueError(f"frame_size = {value!r}: {error}") from None


class HumanLoopSession:
    """C-REPS with a GP latent reward, taught by a person through the rating panel.

    log_path: the feedback log (created, or resumed when it exists; its header stores seed and settings, and a
        log written with other ones raises ValueError);
    settings: batch sizes etc. (None: :func:`default_settings`);
    seed: draws contexts, parameters and artificial samples, and seeds each episode's simulation;
    runner(omega (7,), speed m/s, seed) -> Episode (None: the PyBullet simulator); render: make a replay of
    each episode; renderer(episode) -> frames (None: PyBullet's TinyRenderer at ``frame_size`` (W, H) pixels
    and ``fps`` Hz).

    Show ``session.widget`` (or just ``session``) in a notebook; answer with its buttons, or with
    :meth:`answer` without a browser.
    """

    def __init__(
        self,
        log_path: str | os.PathLike = DEFAULT_LOG,
        *,
        settings: LoopSettings | None = None,
        seed: int = 0,
        runner: Runner | None = None,
        render: bool = True,
        renderer: Renderer | None = None,
        frame_size: tuple[int, int] | None = None,
        fps: float | None = None,
    ):
        params.validate_seed(seed)
        self.settings = settings if settings is not None else default_settings()
        if not isinstance(self.settings, LoopSettings):
            raise ValueError(f"settings = {self.settings!r} must be a LoopSettings")
        self.seed = int(seed)
        # Checked before the log is opened: a mistake here must not leave a new log behind.
        for name, value in (("runner", runner), ("renderer", renderer)):
            if value is not None and not callable(value):
                raise ValueError(f"{name} = {value!r} must be a function (or None for the package's own)")
        if not isinstance(render, bool | np.bool_):
            raise ValueError(f"render = {render!r} must be True or False")
        self.runner = runner or _default_runner
        self.render = bool(render)
        self.frame_size = _frame_size(frame_size) if frame_size is not None else (
            (160, 120) if TEST_MODE else (320, 240))
        self.fps = check_fps(fps) if fps is not None else (8.0 if TEST_MODE else 15.0)
        self.renderer = renderer
        metadata = {"session": "human_loop", "seed": self.seed, "settings": asdict(self.settings)}
        try:
            self.log = FeedbackLog(log_path, metadata=metadata)
        except OtherMetadata as exc:  # (a damaged line says what it says: the seed is not the problem there)
            raise ValueError(
                f"{exc}. Resume with the seed and settings stored in the log, or choose another "
                "log_path to start afresh"
            ) from None
        key = str(self.log.path.resolve())
        older = _LIVE.get(key, lambda: None)()
        if older is not None:
            older.retire()
        _LIVE[key] = weakref.ref(self)
        self.retired = False
        self.loop = LearningLoop(
            LinearGaussianPolicy.initial(), self.settings, self.seed, input_scaling=gp_inputs
        )
        self._answered: set[int] = set()
        self._panel = None
        self._curve = None
        self._widget = None
        self.current = None  # the EpisodeView on show (None when finished)
        self.current_episode = None  # the simulated Episode on show
        #: Why the session takes no more answers after a failure (see :meth:`answer`), or None.
        self.stopped: str | None = None
        self.resumed = self._replay()
        self.current = self._next_view()

    # -- where we are ----------------------------------------------------------------------------------------
    @property
    def history(self) -> list[UpdateRecord]:
        """The loop's policy updates so far (the points of the learning curve)."""
        return self.loop.history

    @property
    def policy(self) -> LinearGaussianPolicy:
        return self.loop.policy

    @property
    def done(self) -> bool:
        return self.loop.done

    @property
    def total_episodes(self) -> int:
        return total_episodes(self.settings)

    def progress(self) -> str:
        """A line such as "3 of 22 episodes · answer 3 of 6 before policy update 1 of 5 · hand speed 0.42
        m/s"."""
        if self.current is None:
            return f"finished: {self.loop.update_index} policy updates from {self.loop.n_episodes} episodes"
        h = self.loop.update_index
        in_batch = self.current.episode_id - self.loop._batch_start + 1
        return (
            f"{self.current.episode_id + 1} of {self.total_episodes} episodes · answer {in_batch} of "
            f"{self.settings.batch_size(h)} before policy update {h + 1} of {self.settings.n_updates} · hand "
            f"speed {self.current.context:.2f} m/s"
        )

    def retire(self) -> None:
        """Stop taking answers (a newer session on the same log took over); its panel says so."""
        self.retired = True
        if self._panel is not None:
            message = "this panel is retired: a newer session on the same log took over; answer there"
            self._panel.finish(message, reason=message)

    # -- resuming --------------------------------------------------------------------------------------------
    def _replay(self) -> int:
        """Feed the logged episodes and answers into the loop in the order they happened; returns how many
        episodes were restored. Updates happen where they happened live: once a batch is complete, with the
        answers that the log holds before the next episode (the update came before that episode was drawn).
        An answer logged later, about an earlier episode (``rate()`` on the log by hand), counts from where it
        stands, as it would have live: it does not change an update that came before it."""
        episodes = self.log.episodes
        ids = [e.episode_id for e in episodes]
        if ids != list(range(len(ids))):
            raise ValueError(
                f"{self.log.path} holds episodes {ids[:10]}...; a session log numbers its episodes "
                "0, 1, 2, ... in order"
            )
        pending: list[Record] = []
        for entry in self.log.entries:
            if not isinstance(entry, LoggedEpisode):
                pending.append(entry)
                continue
            if self.loop.batch_complete:
                self._take(pending)
                pending = []
                self.loop.update()
                if self.loop.done:
                    raise ValueError(
                        f"{self.log.path} holds {len(episodes)} episodes, more than the "
                        f"{self.total_episodes} these settings run"
                    )
            self.loop.restore_episode([entry.context], entry.omega_array)
        self._take(pending)
        self._update_if_due()
        return len(episodes)

    def _take(self, records: Sequence[Record]) -> None:
        self.loop.add_feedback(records)
        self._answered.update(answered_episode(r) for r in records)

    def _update_if_due(self) -> UpdateRecord | None:
        last = self.loop.n_episodes - 1
        if self.loop.done or not self.loop.batch_complete or last not in self._answered:
            return None
        record = self.loop.update()
        self._redraw_curve()
        if self._panel is not None:
            update = f"update {record.update} of {self.loop.settings.n_updates}"
            if record.kept_policy:
                note = (f"{update}: the GP, fitted to all your answers so far, tells the handovers apart by less "
                        "than a hundredth of a point, so the policy stays as it was")
            elif self.loop.done:
                note = f"{update} made, the last one"
            else:
                note = f"{update} made: the next handovers come from the updated policy"
            self._panel.note = f"{note} ({self._batch_answers(record)})"
        return record

    def _batch_answers(self, record: UpdateRecord) -> str:
        """What the batch before ``record`` was answered with, e.g. "this batch: 2 ratings, 3 comparisons, 1
        skip": a batch of skips or of "about the same" tells the GP little, and the student sees which it was."""
        first = record.n_episodes - self.loop.settings.batch_size(record.update - 1)
        counts = Counter(_ANSWER_KINDS[type(r)] for r in self.log.feedback if answered_episode(r) >= first)
        parts = [f"{counts[kind]} {kind if counts[kind] == 1 else plural}"
                 for kind, plural in (("rating", "ratings"), ("comparison", "comparisons"), ("skip", "skips"))
                 if counts[kind]]
        return "this batch: " + ", ".join(parts)

    # -- the next episode ------------------------------------------------------------------------------------
    def _next_view(self):
        """Run (or re-run, after a restart) the episode to show next; None when all updates are made."""
        if self.loop.done:
            return None
        last = self.loop.n_episodes - 1
        if last >= 0 and last not in self._answered:
            logged = self.log.episode(last)
            episode = self.runner(logged.omega_array, logged.context, episode_seed(self.seed, last))
        else:
            proposal = self.loop.propose()
            speed = float(proposal.context[0])
            seed = episode_seed(self.seed, proposal.episode_id)
            episode = self.runner(np.array(proposal.omega), speed, seed)
            logged = self.log.add_episode(
                proposal.episode_id, speed, proposal.omega, episode.metrics, {"seed": seed}
            )
            self.loop.record_episode(proposal)
        return self._view(logged, episode)

    def _view(self, logged: LoggedEpisode, episode):
        from handover_tutorial.feedback.widgets import EpisodeView

        self.current_episode = episode
        frames = self._frames(episode) if self.render else []
        view = EpisodeView(
            logged.episode_id,
            episode.metrics,
            logged.context,
            list(frames),
            self.fps,
            logged.episode_id - 1 if logged.episode_id > 0 else None,
            dict(logged.omega),
        )
        self.current = view
        view.progress = self.progress()
        return view

    def _frames(self, episode) -> Sequence[np.ndarray]:
        if self.renderer is not None:
            return self.renderer(episode)
        from handover_tutorial.sim.render import render_frames

        width, height = self.frame_size
        return render_frames(episode, width=width, height=height, fps=self.fps)

    # -- answering -------------------------------------------------------------------------------------------
    def _after_answer(self, records: list[Record]):
        """The panel's callback: the answer is logged; learn if the batch is complete, then show the next.

        If that fails half-way (an error, or a Ctrl-C in the policy update) the session stops taking answers:
        the episode on show is answered, and an update cut short has drawn random numbers that a finished one
        would not have. A new session on the log (running the cell again) resumes exactly where the log is.
        """
        try:
            # Every answer in the log but this one's records must already be the loop's.
            unknown = len(self.log.feedback) - len(records) - len(self.loop.records)
            if unknown:
                raise RuntimeError(
                    f"{self.log.path} holds {unknown} answer(s) that this session did not "
                    "give (written with rate() or by another program); the session would no longer learn what "
                    "the log says"
                )
            self._take(records)
            self._update_if_due()
            self.current = self._next_view()
        except BaseException as exc:
            what = "interrupted" if isinstance(exc, KeyboardInterrupt) else f"{type(exc).__name__}: {exc}"
            self.stopped = (f"the session stopped after your answer about episode {answered_episode(records[-1])} "
                            f"({what}); your answers are saved: run the cell again (a new session on "
                            f"{self.log.path}) to resume from the log")
            raise
        return self.current

    def answer(self, *, rating: int | None = None, preference: str | None = None, skip: bool = False) -> list:
        """Answer about the episode on show, as the panel's buttons do: a rating 1-10, a preference "better",
        "worse" or "same" (this episode against the previous one), or skip=True. Returns the logged records;
        ValueError (nothing logged) for a bad answer, when the session is finished, or when it has stopped
        (:attr:`stopped`: an earlier answer's update failed or was interrupted; a new session resumes)."""
        if self.retired:
            raise ValueError(f"this session is retired: a newer session on {self.log.path} took over")
        if self.stopped:
            raise ValueError(self.stopped)
        if self._panel is not None:
            return self._panel.submit(rating=rating, preference=preference, skip=skip)
        if self.current is None:
            raise ValueError("the session is finished: every policy update has been made")
        from handover_tutorial.feedback.widgets import rate

        try:
            records = rate(
                self.log,
                self.current.episode_id,
                rating=rating,
                preference=preference,
                previous_id=self.current.previous_id,
                skip=skip,
            )
        except RuntimeError as exc:  # the log changed on disk: another session writes to it
            raise RuntimeError(self._log_changed(exc)) from exc
        self._after_answer(records)
        return records

    def _log_changed(self, error: RuntimeError) -> str:
        """Another session, notebook or process wrote to the log: this one stops taking answers (its view of the
        log is out of date) and says how to go on. Returns the message."""
        self.stopped = (f"{self.log.path} changed on disk since this session last wrote to it: another session, "
                        "notebook or process writes to it, and your answer was not saved. Run the session cell "
                        "again (a new session reads the log as it is now) and answer there")
        if self._panel is not None:
            self._panel.finish("this session stopped: another session writes to its log", reason=self.stopped)
        return self.stopped

    # -- the widget ------------------------------------------------------------------------------------------
    @property
    def panel(self):
        """The :class:`~handover_tutorial.feedback.widgets.RatingPanel` (built on first use)."""
        if self._panel is None:
            from handover_tutorial.feedback.widgets import RatingPanel

            self._panel = RatingPanel(self.log, on_answer=self._after_answer, on_log_changed=self._log_changed)
            if self.retired:
                self.retire()
            elif self.current is None:
                self._panel.finish(self.progress())
            else:
                self._panel.show(self.current)
        return self._panel

    @property
    def curve(self):
        """An ipywidgets.Output holding the learning curve, redrawn after every policy update."""
        if self._curve is None:
            import ipywidgets

            self._curve = ipywidgets.Output()
            self._curve.add_class("handover-curve")
            self._redraw_curve()
        return self._curve

    def _redraw_curve(self) -> None:
        if self._curve is None:
            return
        from IPython.display import Image

        # Replacing the outputs directly (not `with output:`) works from a button callback and outside a
        # kernel.
        self._curve.outputs = ()
        self._curve.append_display_data(
            Image(data=live_curve_png(self.history, first_batch=self.settings.first_batch))
        )

    @property
    def widget(self):
        """The whole session: the rating panel above the learning curve."""
        if self._widget is None:
            import ipywidgets

            self._widget = ipywidgets.VBox([self.panel.widget, self.curve])
        return self._widget

    def _repr_mimebundle_(self, **kwargs):
        return self.widget._repr_mimebundle_(**kwargs)

    def policy_mean(self, speed: float) -> dict[str, float]:
        """The current policy's mean ω by name (paper's units) at hand speed ``speed`` in m/s, as the robot
        would run it: clipped to the safe bounds (the mean a + A s itself may lie beyond them)."""
        speed = params.validate_speed(speed)
        return params.as_dict(params.clip_to_bounds(self.policy.mean(np.array([[speed]]))[0]))
