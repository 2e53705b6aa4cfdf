"""The rating panel: a person watches a handover, reads its metrics, answers; each answer is logged at once.

Chapter 9 ("Rate it yourself") uses it; chapter 5 ("Feedback") derives the records it writes. The panel shows an
episode's replay (an animated GIF made from rendered frames, which JupyterLab 4 and VS Code both display in an
``ipywidgets.Image``; it plays once, and "play again" plays it once more), a small table of its metrics with units,
ten rating buttons (1 worst ... 10 best), three buttons comparing it with the previous episode ("better", "worse",
"about the same"; disabled and hidden when there is no previous episode) and "skip".

Nothing here runs a simulator: the panel displays an :class:`EpisodeView` it is given and hands every answer to a
callback, which returns the next view. :func:`rate` is the same answer without a browser: tests call it
directly, and the panel's buttons call it too, so the two can never disagree.

For a student without a mouse or with a screen reader: every answer can be given from the keyboard, and after a
click the focus is on the same answer of the next episode (the buttons are new for each episode); each button's
tooltip says what its answer means; the error line is an alert and the status line a polite live region (an HTML
widget replaces its content element on each change, so a screen reader may not read every status out); the metrics
table has a caption and headers; the replay has a caption in place of alternative text (an ipywidgets Image has
none); the replay stops by itself after one play (a looping one could not be paused); and the rows wrap in a narrow
window or at a large zoom instead of cutting their buttons' text.

Every button carries a stable identity for browser tests: its ``description`` ("1".."10", "better", "worse", "about
the same", "skip") and a CSS class (``handover-rate-7``, ``handover-better``, ``handover-worse``,
``handover-same``, ``handover-skip``; the replay's button ``handover-play-again``). The panel itself has the class
``handover-panel``, its episode label ``handover-episode-label``, its status line ``handover-status`` and its error
line ``handover-error``.
"""

from __future__ import annotations

import html
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import ipywidgets as widgets
import numpy as np

from handover_tutorial import params
from handover_tutorial.feedback.log import FeedbackLog
from handover_tutorial.feedback.records import RATING_MAX, RATING_MIN, Preference, Rating, Record, Same, Skip
from handover_tutorial.replay import frames_to_gif
from handover_tutorial.sim.record import METRIC_UNITS, Episode, Metrics

#: The comparisons with the previous episode that :func:`rate` accepts, and the button text of each.
PREFERENCES: dict[str, str] = {"better": "better", "worse": "worse", "same": "about the same"}

# Metric name, label, unit and format for the panel's table; SI units, as in Metrics.
_METRIC_ROWS: tuple[tuple[str, str, str, str], ...] = tuple(
    (name, label, METRIC_UNITS[name], fmt) for name, label, fmt in (
        ("handover_time", "handover time", "{:.2f}"),
        ("peak_force", "peak interaction force", "{:.1f}"),
        ("peak_torque", "peak interaction torque", "{:.2f}"),
        ("peak_force_rate", "peak force rate (jerk)", "{:.0f}"),
        ("time_to_peak_force", "time to force peak", "{:.2f}"),
        ("premature_slip", "slip in the robot's hand before the person's grip", "{:.4f}"),
    )
)


def rate(
    log: FeedbackLog,
    episode_id: int,
    *,
    rating: int | None = None,
    preference: str | None = None,
    previous_id: int | None = None,
    skip: bool = False,
) -> list[Record]:
    """Record a person's answer about episode ``episode_id`` in ``log``; return the records written.

    rating: an absolute rating, an integer from 1 (worst) to 10 (best);
    preference: "better", "worse" or "same" -- this episode compared with episode ``previous_id``;
    skip: no answer (the episode still counts as seen); cannot be combined with a rating or a preference.
    A rating and a preference may be given together (the paper allows both for one sample).

    Every value is checked before anything is written: on a ValueError the log file is unchanged.
    """
    if not isinstance(skip, bool | np.bool_):
        raise ValueError(f"skip = {skip!r} must be True or False")
    skip = bool(skip)
    log.episode(episode_id)  # ValueError naming the logged ids when the episode is unknown
    if skip and (rating is not None or preference is not None):
        raise ValueError(
            f"skip=True means no answer, but rating={rating!r} and preference={preference!r} were "
            "given; give either a skip or an answer"
        )
    if not skip and rating is None and preference is None:
        raise ValueError(
            f"no answer for episode {episode_id}: give a rating ({RATING_MIN}-{RATING_MAX}), a "
            f"preference ({', '.join(map(repr, PREFERENCES))}) relative to previous_id, or skip=True"
        )
    records: list[Record] = []
    if skip:
        records.append(Skip(episode_id))
    if rating is not None:
        records.append(Rating(episode_id, rating))
    if preference is not None:
        if not isinstance(preference, str) or preference not in PREFERENCES:
            raise ValueError(f"preference = {preference!r} is not one of {', '.join(map(repr, PREFERENCES))}")
        if previous_id is None:
            raise ValueError(
                f"preference = {preference!r} compares with the previous episode, but previous_id "
                "is None (the first episode has nothing to compare with)"
            )
        log.episode(previous_id)
        if preference == "better":
            records.append(Preference(better=episode_id, worse=previous_id))
        elif preference == "worse":
            records.append(Preference(better=previous_id, worse=episode_id))
        else:
            records.append(Same(first=previous_id, second=episode_id))
    log.append_all(records)  # one write: a rating and a preference of one answer reach the log together
    return records


def describe(records: Sequence[Record]) -> str:
    """One line saying what was recorded, e.g. "rated episode 3: 7/10"."""
    parts = []
    for r in records:
        if isinstance(r, Rating):
            parts.append(f"rated episode {r.episode_id}: {r.value}/{RATING_MAX}")
        elif isinstance(r, Preference):
            parts.append(f"episode {r.better} better than episode {r.worse}")
        elif isinstance(r, Same):
            parts.append(f"episode {r.second} about the same as episode {r.first}")
        elif isinstance(r, Skip):
            parts.append(f"skipped episode {r.episode_id}")
    return "; ".join(parts) if parts else "nothing recorded"


def metrics_table_html(
    metrics: Metrics | Mapping, context: float | None = None, omega: Mapping[str, float] | None = None
) -> str:
    """A small HTML table of an episode's metrics (SI units), its hand speed (m/s) and, when given, the 7
    controller parameters ω by name in the paper's units. Missing or NaN metrics show as "–"."""
    values = metrics.to_dict() if isinstance(metrics, Metrics) else dict(metrics)
    rows = []
    if context is not None:
        rows.append(("hand speed s", f"{float(context):.2f}", "m/s"))
    outcome = values.get("outcome")
    if outcome is not None:
        rows.append(("outcome", html.escape(str(outcome).replace("_", " ")), ""))
    for key, label, unit, fmt in _METRIC_ROWS:
        v = values.get(key)
        text = "–" if v is None or (isinstance(v, float) and math.isnan(v)) else fmt.format(float(v))
        rows.append((label, text, unit))
    table = _data_table("the episode's metrics", ("metric", "value", "unit"), rows, "handover-metrics")
    if omega:
        prows = [(p.name, f"{float(omega[p.name]):.3g}", p.unit) for p in params.PARAMETERS if p.name in omega]
        table += ("<details><summary>controller parameters ω</summary>"
                  f"{_data_table('the controller parameters ω', ('parameter', 'value', 'unit'), prows)}</details>")
    return table


def _data_table(caption: str, header: tuple[str, str, str], rows, css_class: str = "") -> str:
    """A table that assistive technology reads as one: a caption, column headers, and each row's first cell as
    its header. The values are right-aligned; the caption is shown small, above the table."""
    head = "".join(f"<th scope='col' style='text-align:{align}'>{name}</th>"
                   for name, align in zip(header, ("left", "right", "left"), strict=True))
    body = "".join(
        f"<tr><th scope='row' style='text-align:left;font-weight:normal'>{label}</th>"
        f"<td style='text-align:right'>{value}</td><td>{unit}</td></tr>"
        for label, value, unit in rows
    )
    class_attribute = f" class='{css_class}'" if css_class else ""
    return (f"<table{class_attribute}><caption style='text-align:left;font-size:smaller'>{caption}</caption>"
            f"<thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>")


@dataclass
class EpisodeView:
    """What the panel shows for one episode.

    episode_id: the logged episode being rated; metrics: its Metrics (or their dict); context: hand speed in
    m/s;
    frames: the replay, (H, W, 3) uint8 images (empty: no replay); fps: replay rate in Hz; previous_id: the
    episode it is compared with (None for the first); omega: ω by name (paper's units) for the table;
    progress: a line such as "episode 3 of 22", shown under the title.
    """

    episode_id: int
    metrics: Metrics | Mapping
    context: float | None = None
    frames: Sequence[np.ndarray] = field(default_factory=list)
    fps: float = 15.0
    previous_id: int | None = None
    omega: Mapping[str, float] | None = None
    progress: str = ""

    @classmethod
    def from_episode(
        cls,
        episode_id: int,
        episode: Episode,
        frames: Sequence[np.ndarray] = (),
        *,
        fps: float = 15.0,
        previous_id: int | None = None,
        progress: str = "",
    ) -> EpisodeView:
        """The view of a simulated :class:`Episode` (its metrics, hand speed and parameters) with its
        frames."""
        return cls(
            episode_id,
            episode.metrics,
            episode.speed,
            list(frames),
            fps,
            previous_id,
            dict(episode.params),
            progress,
        )


#: The callback the panel calls after a logged answer: it gets the records and returns the next view, or None
#: when there is nothing more to rate.
OnAnswer = Callable[[list[Record]], "EpisodeView | None"]


class RatingPanel:
    """An ipywidgets panel that rates one episode at a time; ``panel.widget`` is the box to display.

    log: where every answer goes (through :func:`rate`); on_answer(records) -> the next EpisodeView or None
    (then the panel says it is finished); first: the view to show at once (or call :meth:`show` later);
    on_log_changed(error) -> the message to show when another writer changed the log (see the attribute).
    """

    def __init__(self, log: FeedbackLog, on_answer: OnAnswer | None = None, first: EpisodeView | None = None, *,
                 on_log_changed: Callable[[RuntimeError], str] | None = None):
        self.log = log
        self.on_answer = on_answer
        self.view: EpisodeView | None = None
        self.finished = False
        #: Why the panel takes no answer now (finished, retired, or stopped by an error), or None.
        self.closed_reason: str | None = None
        #: on_log_changed(error) -> the message to show when the log changed on disk under this panel (another
        #: notebook writes to it); by default the log's own, which tells a script to open the log again.
        self.on_log_changed = on_log_changed
        #: What on_answer has to add to the status line after an answer (e.g. that the policy was updated);
        #: cleared before each on_answer call.
        self.note = ""

        self.label = widgets.HTML(value="")
        self.label.add_class("handover-episode-label")
        self.replay = widgets.Image(format="gif", layout=widgets.Layout(max_width="480px"))
        self.replay.add_class("handover-replay")
        # An image widget has no alternative text: the caption under it says what it shows.
        self.replay_caption = widgets.HTML(value="")
        self.replay_caption.add_class("handover-replay-caption")
        # The replay plays once: "play again" shows it once more (a GIF that loops for ever cannot be paused).
        self.play_again = widgets.Button(description="play again", icon="play", tooltip="play this handover's "
                                         "replay once more", layout=widgets.Layout(width="auto"))
        self.play_again.add_class("handover-play-again")
        self.play_again.on_click(lambda _: self.replay_again())
        self._plays = 0
        self._replay_source = None
        self.no_replay = widgets.HTML(value="<i>no replay (rendering is switched off)</i>")
        self.metrics = widgets.HTML(value="")
        self.compare_label = widgets.HTML(value="")
        self.status = widgets.HTML(value="")
        self.status.add_class("handover-status")
        self.error = widgets.HTML(value="")
        self.error.add_class("handover-error")

        self._rating_row = widgets.HBox(layout=_wrapping())
        self.preference_row = widgets.HBox(layout=_wrapping())
        self._skip_row = widgets.HBox(layout=_wrapping())
        self._new_buttons()
        self.answer_box = widgets.VBox([self._rating_row, self.preference_row, self._skip_row])
        self.widget = widgets.VBox(
            [
                self.label,
                widgets.HBox([widgets.VBox([self.replay, self.replay_caption, self.play_again, self.no_replay]),
                              self.metrics],
                             layout=_wrapping()),
                self.answer_box,
                self.status,
                self.error,
            ]
        )
        self.widget.add_class("handover-panel")
        if first is not None:
            self.show(first)

    def _new_buttons(self) -> None:
        """Put a fresh set of answer buttons in the rows (and close the old set).

        Each episode gets its own buttons. A click the browser sent before the panel moved on (the second
        click of a quick double click) reaches the kernel only after the next episode is on show: it then
        belongs to a closed button of the episode before, and rates nothing.
        """
        old = self.buttons if hasattr(self, "skip_button") else []
        self.rating_buttons = [
            self._button(str(v), f"handover-rate-{v}", rating=v) for v in range(RATING_MIN, RATING_MAX + 1)
        ]
        self.preference_buttons = {
            key: self._button(text, f"handover-{key}", preference=key) for key, text in PREFERENCES.items()
        }
        self.skip_button = self._button("skip", "handover-skip", skip=True)
        self._rating_row.children = [widgets.HTML("<b>rate it</b> (1 worst … 10 best):"), *self.rating_buttons]
        self.preference_row.children = [self.compare_label, *self.preference_buttons.values()]
        self._skip_row.children = [self.skip_button]
        for button in old:
            button.close()

    def _button(self, description: str, css_class: str, **answer) -> widgets.Button:
        # The tooltip is what a screen reader says about the button beside its text ("7"): what the answer means.
        if "rating" in answer:
            tooltip = f"rate this handover {answer['rating']} of {RATING_MAX} ({RATING_MIN} worst, {RATING_MAX} best)"
        elif "preference" in answer:
            tooltip = _comparison_tooltip(answer["preference"])
        else:
            tooltip = "skip: no answer about this handover (it still counts as seen)"
        button = widgets.Button(
            description=description, layout=widgets.Layout(width="auto", flex="0 0 auto"), tooltip=tooltip
        )
        button.add_class(css_class)
        button.on_click(lambda clicked: self._click(clicked, **answer))
        return button

    # -- showing ---------------------------------------------------------------------------------------------
    @property
    def buttons(self) -> list[widgets.Button]:
        """All answer buttons: ten ratings, three comparisons, skip."""
        return [*self.rating_buttons, *self.preference_buttons.values(), self.skip_button]

    def show(self, view: EpisodeView) -> None:
        """Display ``view`` with a fresh set of buttons, enabled where they apply (no comparison for the first
        episode)."""
        gif = frames_to_gif(view.frames, view.fps, loop=False) if len(view.frames) else b""
        self._plays = 1
        self._replay_source = (view.frames, view.fps) if gif else None
        self._new_buttons()
        self.view = view
        self.finished = False
        self.closed_reason = None
        self.answer_box.layout.display = None  # finish() hid the buttons: a panel shown again answers again
        title = f"<b>episode {view.episode_id}</b>"
        self.replay_caption.value = (f"<small>replay of episode {view.episode_id}"
                                     + (f", hand speed {float(view.context):.2f} m/s" if view.context is not None
                                        else "") + "</small>") if gif else ""
        if view.progress:
            title += f" &nbsp;·&nbsp; {html.escape(view.progress)}"
        self.label.value = title
        self.replay.value = gif
        self.replay.layout.display = None if gif else "none"
        self.play_again.layout.display = None if gif else "none"
        self.no_replay.layout.display = "none" if gif else None
        self.metrics.value = metrics_table_html(view.metrics, view.context, view.omega)
        has_previous = view.previous_id is not None
        self.compare_label.value = (
            f"compared with the previous one (episode {view.previous_id}), this was:" if has_previous else ""
        )
        self.preference_row.layout.display = None if has_previous else "none"
        for button in self.rating_buttons:
            button.disabled = False
        for key, button in self.preference_buttons.items():
            button.disabled = not has_previous
            if has_previous:
                button.tooltip = _comparison_tooltip(key, view.previous_id)
        self.skip_button.disabled = False

    def finish(self, message: str = "all done: thank you for your answers", *,
               reason: str = "the session is finished") -> None:
        """No more episodes: disable every button and say so (``message``); a later answer is refused with
        ``reason``."""
        self.view = None
        self.finished = True
        self.closed_reason = reason
        for button in self.buttons:
            button.disabled = True
        self.answer_box.layout.display = "none"
        self.label.value = f"<b>{html.escape(message)}</b>"

    def replay_again(self) -> None:
        """Play the replay on show once more (what "play again" does); nothing when there is none.

        The same frames with another comment make other bytes: the browser gets a new image and plays it from
        its first frame (the same bytes again would not reach it)."""
        if self._replay_source is None:
            return
        frames, fps = self._replay_source
        self._plays += 1
        self.replay.value = frames_to_gif(frames, fps, loop=False, comment=f"play {self._plays}".encode())

    # -- answering -------------------------------------------------------------------------------------------
    def submit(self, *, rating: int | None = None, preference: str | None = None, skip: bool = False) -> list:
        """Answer about the episode on show: log it with :func:`rate`, then move on to the view the callback
        returns. Errors are shown in the panel's error line and raised (the buttons swallow them after
        showing).
        """
        if self.view is None:
            message = "nothing to rate: " + (self.closed_reason or "no episode is shown")
            self.error.value = _error_html(message)
            raise ValueError(message)
        view = self.view
        try:
            records = rate(
                self.log,
                view.episode_id,
                rating=rating,
                preference=preference,
                previous_id=view.previous_id,
                skip=skip,
            )
        except (ValueError, RuntimeError) as exc:  # RuntimeError: the log changed on disk (another writer)
            told = self.on_log_changed(exc) if isinstance(exc, RuntimeError) and self.on_log_changed else exc
            self.error.value = _error_html(f"not recorded: {told}")
            raise
        except OSError as exc:  # a read-only log, a full disk: the answer is not in the log, and the panel says so
            self.error.value = _error_html(f"not recorded: cannot write to the log {self.log.path} "
                                           f"({exc.strerror or exc}); the same episode is still on show")
            raise
        self.error.value = ""
        said = describe(records)
        self.status.value = _status_html(f"recorded: {html.escape(said)}")
        if self.on_answer is None:
            return records
        for button in self.buttons:  # a second click while the next episode is prepared would rate it blind
            button.disabled = True
        self.status.value = _status_html(f"recorded: {html.escape(said)} &nbsp;–&nbsp; preparing the next episode …")
        self.note = ""
        try:
            following = self.on_answer(records)
        except BaseException as exc:  # a Ctrl-C (KeyboardInterrupt) too: the panel must not be left half-way
            self.status.value = _status_html(f"recorded: {html.escape(said)}")
            what = "interrupted" if isinstance(exc, KeyboardInterrupt) else f"{type(exc).__name__}: {exc}"
            self.error.value = _error_html(
                f"your answer is saved, but the next episode could not be prepared ({what}). "
                "Run the cell again to resume from the log."
            )
            # The episode on show is answered: no further answer may be logged about it.
            self.view = None
            self.closed_reason = "your last answer is saved; run the cell again to resume from the log"
            raise
        self.status.value = _status_html(f"recorded: {html.escape(said)}"
                                         + (f" &nbsp;–&nbsp; {html.escape(self.note)}" if self.note else ""))
        if following is None:
            self.finish()
        else:
            self.show(following)
        return records

    def _click(self, button: widgets.Button, **answer) -> None:
        if button not in self.buttons:  # a button of an episode no longer on show (a double click's second)
            return
        # A button has nobody to raise to: the error is already on show in the panel.
        position = self.buttons.index(button)
        try:
            self.submit(**answer)
        except Exception:  # noqa: BLE001 - shown in the panel by submit()
            pass
        # The buttons are new for each episode, so the browser's focus went with the old one. A keyboard or
        # screen-reader user goes on from the same answer of the next episode (only after a click: an answer
        # typed in a cell keeps the focus in the cell).
        if self.view is not None:
            following = self.buttons[position]
            (following if not following.disabled else self.rating_buttons[0]).focus()


def _comparison_tooltip(key: str, previous_id: int | None = None) -> str:
    """What a comparison button means: "this handover was better than the previous one, episode 3"."""
    relation = "about the same as" if key == "same" else f"{PREFERENCES[key]} than"
    return f"this handover was {relation} the previous one" + ("" if previous_id is None else
                                                               f", episode {previous_id}")


def _error_html(message: str) -> str:
    # role=alert: a screen reader reads the error out as soon as it appears.
    return f"<div role='alert' style='color:#b00020'>{html.escape(message)}</div>"


def _status_html(text: str) -> str:
    """The status line (already escaped HTML) as a polite live region: read out when the reader is idle."""
    return f"<div role='status' aria-live='polite'>{text}</div>"


def _wrapping() -> widgets.Layout:
    """A row that wraps onto a second line when the panel is narrow (a small window, 200% zoom), where a plain
    HBox squeezes its buttons until their text is cut off."""
    return widgets.Layout(flex_flow="row wrap", align_items="center")
