"""The figures of the experiment, which ``make run`` writes and the chapters show. Each function draws on axes it
is given (or makes them), so chapters, the command line and headless tests (Agg) share one implementation; the
drawing functions return the figure, but :func:`plot_live_curve`, which redraws the axes it is given.

Chapter 4 uses :func:`handover_forces`; chapter 9 :func:`plot_live_curve`; chapter 8 :func:`learning_curve`,
:func:`policy_parameters`, :func:`gp_length_scales`, :func:`handover_forces` and :func:`confidence_band` (its
exercise is checked against it); ``python -m handover_tutorial learn`` writes all four figures with
:func:`save_experiment_figures`. The chapters draw their one-off explorations
(a spring's step response, a sweep of one parameter) in their own cells, where the student can change them.
"""

from __future__ import annotations

import io
import math
import pathlib
from collections.abc import Mapping, Sequence

import matplotlib.colors as mcolors
import matplotlib.pyplot as plt
import numpy as np
from scipy import stats

from handover_tutorial import params as P
from handover_tutorial.files import write_whole
from handover_tutorial.params import PAPER_FINAL_REWARD, PAPER_INITIAL_REWARD

#: The colours of the experiment's figures, by what they show: the Okabe-Ito palette, which stays apart under
#: the common colour-vision deficiencies. Every figure also tells its series apart by line style or marker, so
#: that none needs colour to be read.
COLORS = {
    "gp": "#0072B2",  # blue: the GP's estimate, the learned policy
    "true_quality": "#D55E00",  # vermillion: the simulated person's true quality
    "evaluation": "black",  # the unrated episodes that measure a policy
    "paper": "0.45",  # grey: the paper's figures
    "rate": "#CC79A7",  # reddish purple: the force rate
}
#: Fx, Fy, Fz of the wrist force: colour and line style each (|F| is the solid black line).
FORCE_STYLES = (("#0072B2", "-."), ("#E69F00", "--"), ("#009E73", ":"))
#: One marker per trial; after ten trials the markers repeat with another line style.
TRIAL_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*", "<", ">")
TRIAL_LINES = ("-", "--", ":", "-.")


def confidence_band(curves: np.ndarray, level: float = 0.95) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and a Student-t confidence band over trials.

    curves: (n_trials, n_points); NaN marks a trial without a value at that point, and each point's band counts
    the trials that have one. Returns (mean, low, high), each (n_points,); where only one trial has a value the
    band is empty (low = high = mean), since a single trial says nothing about the spread (NaN where none has).
    """
    if P.as_real(level) is None or not 0.0 < P.as_real(level) < 1.0:
        raise ValueError(f"level = {level!r} must be a probability in (0, 1), e.g. 0.95 for a 95% band")
    curves = np.asarray(curves, dtype=float)
    if curves.ndim != 2 or curves.shape[0] < 1:
        raise ValueError(f"curves must be (n_trials, n_points) with at least one trial; got {curves.shape}")
    n = np.sum(np.isfinite(curves), axis=0)
    mean = np.full(curves.shape[1], np.nan)
    half = np.zeros(curves.shape[1])
    some, spread = n >= 1, n >= 2
    mean[some] = np.nanmean(curves[:, some], axis=0)
    if spread.any():
        m = n[spread]
        half[spread] = (stats.t.ppf(0.5 + level / 2, df=m - 1) * np.nanstd(curves[:, spread], axis=0, ddof=1)
                        / np.sqrt(m))
    return mean, mean - half, mean + half


def learning_curve(summary: Mapping, ax=None, *, paper: bool = True):
    """The expected latent reward (GP) and the rater's true quality against E, mean with 95% bands over trials.

    summary: the dict of :func:`handover_tutorial.experiment.summarize` (``trials[k]["episodes"]``,
    ``["expected_reward"]``, ``["true_quality"]``).
    """
    from handover_tutorial.experiment import check_summary

    trials = check_summary(summary, ("trials",))["trials"]
    if ax is None:
        _, ax = plt.subplots(figsize=(6, 4))
    E = np.asarray(trials[0]["episodes"])
    for key, label, color, style in (("expected_reward", "GP expected latent reward", COLORS["gp"], "-o"),
                                     ("true_quality", "true quality (simulated rater)", COLORS["true_quality"],
                                      "--^")):
        values = [t[key] for t in trials]
        if any(v is None for curve in values for v in curve):
            continue
        mean, low, high = confidence_band(np.array(values, dtype=float))
        ax.plot(E, mean, style, color=color, label=label, ms=3.5)
        # The band's edges in the line's own style, so that two overlapping bands can be told apart.
        ax.fill_between(E, low, high, facecolor=mcolors.to_rgba(color, 0.15), edgecolor=color, lw=0.6,
                        ls=style[:-1])
    evaluation = summary.get("evaluation")
    if evaluation:
        # The initial policy ran the first batch; the learned one would run the batch after the last update.
        # Bars: ±1.96 standard errors of the initial policy's episodes; the learned policies' 95% band over the
        # trials, or with one trial its own episodes' ±1.96 standard errors. The learned bar stands at the E of
        # the batch that would come next.
        initial = evaluation["initial_policy"]
        learned = [t["learned_policy_evaluation"] for t in trials]
        after = E[-1] + summary.get("settings", {}).get("batch", 0)
        ax.errorbar([E[0]], [initial["mean"]], yerr=[[1.96 * (initial["sem"] or 0.0)]], fmt="s",
                    color=COLORS["evaluation"], ms=5, capsize=3)
        if len(learned) == 1:
            mean = np.array([learned[0]["mean"]])
            yerr = [[1.96 * (learned[0].get("sem") or 0.0)]]
            learned_bar = "±1.96 s.e."
        else:
            mean, low, high = confidence_band(np.array([[e["mean"]] for e in learned]))
            yerr = np.vstack([mean - low, high - mean])  # (2, 1): numpy before 2.4 warns on a list of arrays
            learned_bar = "95% band over the trials"
        ax.errorbar([after], mean, yerr=yerr, fmt="s", color=COLORS["evaluation"], ms=5, capsize=3,
                    label=f"true quality on {evaluation['n_episodes']} unrated episodes:\n"
                          f"initial policy ±1.96 s.e., learned {learned_bar}")
    if paper:
        initial_level = summary.get("paper", {}).get("initial_reward", PAPER_INITIAL_REWARD)
        final_level = summary.get("paper", {}).get("final_reward", PAPER_FINAL_REWARD)
        ax.axhline(initial_level, color=COLORS["paper"], ls=":", lw=1, label=f"paper: initial, {initial_level:g}")
        ax.axhline(final_level, color=COLORS["paper"], ls="-.", lw=1, label=f"paper: after learning, ~{final_level:g}")
    ax.set_xlabel("episodes used for the update, E")
    ax.set_ylabel("reward (1-10)")
    ax.set_title("learning in one trial" if len(trials) == 1 else
                 f"learning over {len(trials)} trials, mean and 95% band")
    # Below the axes: inside, it hid the ends of the bands wherever it stood.
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.15), fontsize=8, ncol=2, frameon=False)
    return ax.figure


def _mean_line(policy: Mapping, speeds: np.ndarray) -> np.ndarray:
    a = np.asarray(policy["a"], dtype=float)
    A = np.asarray(policy["A"], dtype=float).reshape(len(a), -1)
    return a[None, :] + speeds[:, None] * A[:, 0][None, :]


def policy_parameters(initial: Mapping, learned: Sequence[Mapping], fig=None, *, paper: bool = True):
    """The policy mean a + A s of each parameter against the context s, initial vs learned (like the paper's
    parameter figure: rotational stiffness and x-y-z stiffness on top, slope, d_min and d_max below).

    initial: a policy dict (``a``, ``A``); learned: the final policy dict of each trial.
    The shaded band is each parameter's safe range. A linear mean may leave it at some speeds: the policy's
    samples are clipped to it, so such a stretch says that the policy pushes against a bound there.
    """
    speeds = np.linspace(P.SPEED_MIN, P.SPEED_MAX, 50)
    if fig is None:
        fig = plt.figure(figsize=(12, 5.5))
    axes = fig.subplots(2, 4).ravel()
    init = _mean_line(initial, speeds)
    lines = np.array([_mean_line(p, speeds) for p in learned])
    for k, p in enumerate(P.PARAMETERS):
        ax = axes[k]
        ax.plot(speeds, init[:, k], color="grey", ls="--", label="initial")
        for line in lines:
            ax.plot(speeds, line[:, k], color=COLORS["gp"], alpha=0.3, lw=1)
        ax.plot(speeds, lines[:, :, k].mean(axis=0), color=COLORS["gp"], lw=2, label="learned (mean of trials)")
        if paper:
            ref = P.PAPER_LEARNED_MEAN[p.name] + speeds * P.PAPER_LEARNED_SLOPE[p.name]
            about = p.name in P.PAPER_LEARNED_APPROXIMATE  # "almost 100 N/m lower": no exact figure
            ax.plot(speeds, ref, color="C3", ls=(0, (1, 4)) if about else ":",  # sparser dots: approximate
                    label="paper (about)" if about else "paper")
        ax.set_title(f"{p.name} [{p.unit}]", fontsize=9)
        ax.set_xlabel("hand speed s [m/s]", fontsize=8)
        ax.axhspan(p.low, p.high, color="0.9", zorder=-1, label="safe range (samples clipped to it)")
    # One legend for all panels, in the eighth, empty one ("paper (about)" appears only on some panels).
    entries = {}
    for ax in axes[:-1]:
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            entries.setdefault(label, handle)
    axes[-1].axis("off")
    axes[-1].legend(entries.values(), entries.keys(), loc="center", fontsize=8)
    fig.tight_layout()
    return fig


def force_rate(time: np.ndarray, force: np.ndarray, sample_rate: float = 50.0) -> tuple[np.ndarray, np.ndarray]:
    """d|F|/dt of a (T, 3) force series on time (T,), in N/s, the way the metrics measure it: the force averaged
    in bins of 1/sample_rate s (the authors' sensor log ran at 50 Hz), then |F| differenced between bins.
    Returns (times (B-1,), rates (B-1,)), each rate stamped midway between its two bins."""
    from handover_tutorial.sim.metrics import resample, rise_rates

    t, f = resample(np.asarray(time, dtype=float), np.asarray(force, dtype=float), sample_rate)
    return rise_rates(t, np.linalg.norm(f, axis=1))


def handover_forces(episodes: Mapping[str, object], fig=None, *, window: float = 2.0):
    """Interaction force |F| and its rate during handovers (the paper's force figures), one column per episode.

    episodes: label -> :class:`handover_tutorial.sim.record.Episode`. Each plot starts shortly before contact
    and ends 50 ms after the release (``episode.extra["release_time"]``, when known) or after ``window`` s.
    Forces are drawn from the 50 Hz log (:mod:`handover_tutorial.sim.metrics`), so a contact transient of a few
    simulation steps shows as such a sensor reads it. The contact and the rates are the metrics' own: they come
    from the record up to the release, binned as the metrics bin it, so the rate panel's peak is the episode's
    peak force rate.
    """
    from handover_tutorial.sim.metrics import (
        complete_bins,
        contact_start_bin,
        resample,
        rise_rates,
        samples_until_release,
    )

    labels = list(episodes)
    if fig is None:
        fig = plt.figure(figsize=(3.2 * max(len(labels), 1), 5))
    # One force scale and one rate scale for all columns, so that static and dynamic, initial and learned
    # compare at a glance (the paper: dynamic forces and jerks are "significantly higher").
    axes = fig.subplots(2, max(len(labels), 1), squeeze=False, sharey="row", sharex="col")  # force above its rate
    for k, label in enumerate(labels):
        ep = episodes[label]
        time, force = np.asarray(ep.time), np.asarray(ep.wrist_force)
        t_log, force_log = resample(time, force)
        magnitude = np.linalg.norm(force_log, axis=1)
        release = getattr(ep, "extra", {}).get("release_time")
        # The contact and the rates come from the record the metrics see: cut at the release, in whole bins of
        # its own. The force panel goes on 50 ms past the release.
        seen = samples_until_release(time, release)
        start = rate = None
        if seen:
            t_seen, force_seen = complete_bins(time[:seen], force[:seen])
            magnitude_seen = np.linalg.norm(force_seen, axis=1)
            start = contact_start_bin(magnitude_seen, int(np.argmax(magnitude_seen)))
            t_rate, rate = rise_rates(t_seen, magnitude_seen)
        # Time runs from the contact (0 s), shown from 0.1 s before it; without a contact, from the record's start.
        origin = t_seen[start] if start is not None else t_log[0]
        t0 = origin - 0.1 if start is not None else origin
        t_end = min(t0 + window, release + 0.05) if release is not None else t0 + window
        keep = (t_log >= t0) & (t_log <= t_end)
        ax_f, ax_r = axes[0, k], axes[1, k]
        for axis, (name, (color, style)) in enumerate(zip("xyz", FORCE_STYLES, strict=True)):
            ax_f.plot(t_log[keep] - origin, force_log[keep, axis], color=color, ls=style, lw=1.2, label=f"F{name}")
        ax_f.plot(t_log[keep] - origin, magnitude[keep], color="k", lw=1.5, label="|F|")
        ax_f.set_title(f"{label}\n{ep.metrics.outcome}, s = {ep.speed:.2f} m/s", fontsize=9)
        if rate is not None:
            shown = (t_rate >= t0) & (t_rate <= t_end)
            ax_r.plot(t_rate[shown] - origin, rate[shown], color=COLORS["rate"], lw=1.2)
        ax_r.set_xlabel("time from contact [s]" if start is not None else "time [s]")
    axes[0, 0].set_ylabel("force [N]")
    axes[1, 0].set_ylabel("d|F|/dt [N/s]")
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    return fig


def gp_length_scales(summary: Mapping, fig=None, *, bounds: tuple[float, float] | None = None):
    """The GP's ARD length scale of every input at every update, one line per trial.

    A short length scale means that the evidence found the reward changing along that input; one at the ceiling
    means the GP has switched the input off, so C-REPS sees no reward for moving it. Length scales are in units
    of the unit box: the hand speed's range 0.1-1 m/s, each parameter's safe range.

    summary: the dict of :func:`handover_tutorial.experiment.summarize` (``trials[k]["gp_hyperparameters"]``,
    ``trials[k]["episodes"]``, ``gp_inputs``); bounds: (floor, ceiling) drawn as dashed lines, by default the
    GP's :data:`~handover_tutorial.learn.gp.DEFAULT_BOUNDS`.
    """
    from handover_tutorial.experiment import check_summary, length_scales_per_update

    trials = check_summary(summary, ("trials",))["trials"]
    names, scales = length_scales_per_update(summary)
    if bounds is None:
        from handover_tutorial.learn.gp import DEFAULT_BOUNDS

        bounds = DEFAULT_BOUNDS["lengthscales"]
    if fig is None:
        fig = plt.figure(figsize=(12, 5.5))
    columns = (len(names) + 1) // 2
    axes = fig.subplots(2, columns, sharex=True, sharey=True).ravel()
    # One marker and one colour per trial: up to ten trials the colour-blind-safe cycle, then 20 distinct colours,
    # then a colour ramp; the markers repeat after ten, with another line style (up to 40 trials stay apart).
    n = len(trials)
    if n <= 10:
        colors = plt.style.library["tableau-colorblind10"]["axes.prop_cycle"].by_key()["color"][:n]
    else:
        palette = plt.get_cmap("tab20" if n <= 20 else "viridis")
        colors = [palette(i) for i in range(n)] if n <= 20 else [palette(i / (n - 1)) for i in range(n)]
    markers = [TRIAL_MARKERS[i % len(TRIAL_MARKERS)] for i in range(n)]
    lines = [TRIAL_LINES[i // len(TRIAL_MARKERS) % len(TRIAL_LINES)] for i in range(n)]
    for k, name in enumerate(names):
        ax = axes[k]
        for trial, ell, color, marker, line in zip(trials, scales, colors, markers, lines, strict=True):
            ax.plot(trial["episodes"], ell[:, k], ls=line, marker=marker, ms=3.5, lw=1, color=color,
                    label=f"trial {trial['seed']}")
        for level in bounds:
            ax.axhline(level, color="grey", ls="--", lw=0.8)
        ax.set_yscale("log")
        ax.set_title(name, fontsize=9)
    for ax in axes[len(names):]:
        ax.axis("off")
    for ax in axes[-columns:]:
        ax.set_xlabel("episodes used for the update, E", fontsize=8)
    for ax in axes[::columns]:
        ax.set_ylabel("length scale (unit box)", fontsize=8)
    fig.suptitle("the GP's length scales: short = the reward changes along this input; at the dashed ceiling = "
                 "switched off", fontsize=10)
    fig.tight_layout()
    # Beside the panels, so that many trials do not cover them.
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=8,
               ncol=max(1, math.ceil(n / 20)))
    return fig


#: The figures :func:`save_experiment_figures` writes, by file name.
FIGURE_FILES = ("learning_curve.png", "policy_parameters.png", "gp_length_scales.png", "handover_forces.png")


def save_experiment_figures(summary: Mapping, out: str | pathlib.Path, examples: Mapping | None = None) -> list:
    """Write learning_curve.png, policy_parameters.png, gp_length_scales.png (when the summary has the GP's
    hyperparameters) and handover_forces.png (with ``examples``) to ``out`` (created if missing); returns the paths
    written."""
    from handover_tutorial.experiment import check_summary

    check_summary(summary)
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []

    def save(fig, name):
        assert name in FIGURE_FILES, name
        written.append(out / name)
        try:  # each figure whole or not at all, like the summary
            write_whole(written[-1], lambda part: fig.savefig(part, format="png", dpi=120, bbox_inches="tight"))
        finally:
            plt.close(fig)

    save(learning_curve(summary), "learning_curve.png")
    initial = {"a": summary["initial_mean"], "A": [[0.0]] * P.DIM}
    learned = [t["policies"][-1] for t in summary["trials"]]
    save(policy_parameters(initial, learned), "policy_parameters.png")
    if all(t.get("gp_hyperparameters") for t in summary["trials"]):
        save(gp_length_scales(summary), "gp_length_scales.png")
    if examples:
        save(handover_forces(examples), "handover_forces.png")
    return written


def plot_live_curve(history: Sequence, ax, *, first_batch: int | None = None) -> None:
    """Draw the learning curve so far on a matplotlib Axes: the GP's expected latent reward of each batch
    (mean ± std over its L episodes, on the 1-10 scale) against E, the episodes before that update (skipped ones
    too), with the paper's figures (about 6.8 initially, about 8 after learning) for reference; a point is hollow
    where the answers carried no information and the policy was kept. Chapter 9 shows it live.

    history: the loop's UpdateRecords; first_batch: L of the first batch, to say when the first point appears.
    """
    ax.clear()
    ax.axhline(PAPER_INITIAL_REWARD, color="0.6", ls=":", lw=1)
    ax.axhline(PAPER_FINAL_REWARD, color="0.6", ls="-.", lw=1)
    marks = ((PAPER_INITIAL_REWARD, " paper: initial policy"), (PAPER_FINAL_REWARD, " paper: after learning"))
    for level, label in marks:
        ax.text(0.01, level, label, transform=ax.get_yaxis_transform(), va="bottom", fontsize=8, color="0.4")
    if history:
        e = np.array([u.n_episodes for u in history], dtype=float)
        mean = np.array([u.expected_reward for u in history])
        std = np.array([u.expected_reward_std for u in history])
        ax.fill_between(e, mean - std, mean + std, color="C0", alpha=0.2, lw=0)
        ax.plot(e, mean, "o-", color="C0", label="your latent reward (GP), ± std of the batch")
        kept = np.array([u.kept_policy for u in history])
        if kept.any():  # the answers told the batch's handovers apart no better than a hundredth of a point
            ax.plot(e[kept], mean[kept], "o", color="white", mec="C0", ms=7,
                    label="no information in the answers: policy kept")
        ax.set_xlim(0, max(e.max() * 1.1, 1))
        ax.legend(loc="lower right", fontsize=8)
    else:
        when = f" after your first {first_batch} answers" if first_batch else " after the first batch"
        ax.text(0.5, 0.5, "the curve appears" + when, transform=ax.transAxes, ha="center", va="center")
        ax.set_xlim(0, first_batch or 1)
    ax.set_ylim(1, 10)
    ax.set_xlabel("episodes before the update (answered or skipped), E")
    ax.set_ylabel("expected latent reward (1-10)")
    ax.set_title("learning from your feedback")


def live_curve_png(
    history: Sequence, *, first_batch: int | None = None, dpi: int = 80
) -> bytes:
    """:func:`plot_live_curve` rendered to PNG bytes (no pyplot: works under any backend, also headless)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6, 3.2), dpi=dpi, layout="constrained")
    FigureCanvasAgg(fig)
    plot_live_curve(history, fig.add_subplot(), first_batch=first_batch)
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png")
    return buffer.getvalue()
