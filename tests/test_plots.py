"""The figures the chapters and the main job show, drawn headless on real data."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from handover_tutorial import plots  # noqa: E402
from handover_tutorial.sim.episode import run_episode  # noqa: E402


def test_force_rate_is_measured_at_50_hz_like_the_real_log():
    t = np.arange(0, 1, 0.005)
    force = np.zeros((len(t), 3))
    force[:, 1] = 120.0 * t  # a ramp of 120 N/s
    force[::7, 1] += 3.0  # sensor spikes that a 200 Hz derivative would turn into ±600 N/s
    times, rates = plots.force_rate(t, force)
    assert np.all(np.diff(times) > 0.015)  # 50 Hz bins
    assert abs(np.median(rates) - 120.0) < 15.0
    assert np.max(np.abs(rates)) < 300.0


def test_handover_forces_of_a_static_and_a_dynamic_handover():
    episodes = {"static": run_episode(None, 0.15, seed=0), "dynamic": run_episode(None, 0.9, seed=0)}
    fig = plots.handover_forces(episodes)
    axes = fig.axes
    assert len(axes) == 4
    force_axis = axes[0]
    peak = max(np.max(line.get_ydata()) for line in force_axis.get_lines())
    assert peak == pytest.approx(episodes["static"].metrics.peak_force, rel=1e-9)  # the metric's own force
    assert "static" in force_axis.get_title() and "dynamic" in axes[1].get_title()
    # The time axis is the time from contact: the force is still below the contact threshold before 0 s.
    times = force_axis.get_lines()[-1].get_xdata()
    assert times[0] == pytest.approx(-0.1, abs=0.021) and axes[2].get_xlabel() == "time from contact [s]"
    before = force_axis.get_lines()[-1].get_ydata()[times < -0.02]
    assert np.all(before < 5.0)  # N, the metrics' contact threshold
    # The rate panels are the metrics' own 50 Hz rates: their peaks are the episodes' peak force rates.
    for rate_axis, episode in zip(axes[2:], episodes.values(), strict=True):
        drawn = max(np.max(line.get_ydata()) for line in rate_axis.get_lines())
        assert abs(drawn - episode.metrics.peak_force_rate) < 1e-6
    # One scale per row: the dynamic handover's larger forces show as larger.
    assert axes[0].get_ylim() == axes[1].get_ylim() and axes[2].get_ylim() == axes[3].get_ylim()
    assert axes[1].get_ylim()[1] >= episodes["dynamic"].metrics.peak_force
    # One time axis per column: a force and its rate below it stand at the same place.
    assert axes[0].get_xlim() == axes[2].get_xlim() and axes[1].get_xlim() == axes[3].get_xlim()
    plt.close(fig)


def _summary_with_length_scales():
    """Two trials of three updates with known length scales (only what gp_length_scales reads)."""
    names = ["hand_speed", "stiffness_rot", "stiffness_x", "stiffness_y", "stiffness_z", "finger_slope", "d_min",
             "d_max"]
    trials = []
    for seed in (3, 4):
        ells = [[0.3 + 0.1 * seed + 0.01 * k + u for k in range(8)] for u in range(3)]
        trials.append({"seed": seed, "episodes": [40, 50, 60],
                       "gp_hyperparameters": [{"lengthscales": e, "signal_var": 1.0, "sigma_p": 0.5,
                                               "sigma_r": 0.7} for e in ells]})
    return {"gp_inputs": names, "parameter_names": names[1:], "trials": trials}


def test_gp_length_scales_draws_every_trials_choice_per_input():
    summary = _summary_with_length_scales()
    fig = plots.gp_length_scales(summary, bounds=(0.3, 20.0))
    axes = [ax for ax in fig.axes if ax.get_visible() and ax.get_title()]
    assert [ax.get_title() for ax in axes] == summary["gp_inputs"]
    for k, ax in enumerate(axes):
        assert ax.get_yscale() == "log"
        drawn = [line for line in ax.get_lines() if line.get_label().startswith("trial")]
        assert [line.get_label() for line in drawn] == ["trial 3", "trial 4"]
        for line, trial in zip(drawn, summary["trials"], strict=True):
            np.testing.assert_allclose(line.get_xdata(), trial["episodes"])
            np.testing.assert_allclose(line.get_ydata(), [h["lengthscales"][k] for h in trial["gp_hyperparameters"]])
        levels = sorted(line.get_ydata()[0] for line in ax.get_lines() if line.get_linestyle() == "--")
        assert levels == [0.3, 20.0]
    # The trials are named once, beside the panels.
    assert [text.get_text() for text in fig.legends[0].get_texts()] == ["trial 3", "trial 4"]
    plt.close(fig)


def test_gp_length_scales_refuses_a_summary_without_them():
    summary = _summary_with_length_scales()
    del summary["trials"][1]["gp_hyperparameters"]
    with pytest.raises(ValueError, match="no GP hyperparameters per update"):
        plots.gp_length_scales(summary)
    summary = _summary_with_length_scales()
    summary["trials"][0]["gp_hyperparameters"][1]["lengthscales"] = [1.0] * 7
    with pytest.raises(ValueError, match="8 length scales"):
        plots.gp_length_scales(summary)


def test_policy_parameters_draws_the_means_against_speed_and_each_safe_range():
    from handover_tutorial import params as P

    initial = {"a": P.INITIAL_MEAN.tolist(), "A": np.zeros((P.DIM, 1)).tolist()}
    rng = np.random.default_rng(3)
    learned = [{"a": (P.INITIAL_MEAN + rng.normal(0, 1, P.DIM) * P.INITIAL_STD).tolist(),
                "A": (rng.normal(0, 1, (P.DIM, 1)) * P.INITIAL_STD[:, None]).tolist()} for _ in range(3)]
    fig = plots.policy_parameters(initial, learned)
    k = P.NAMES.index("finger_slope")
    ax = fig.axes[k]
    lines = {line.get_label(): line for line in ax.get_lines()}
    speeds = lines["initial"].get_xdata()
    assert np.allclose(lines["initial"].get_ydata(), P.INITIAL_MEAN[k])
    expected = np.mean([np.array(p["a"])[k] + speeds * np.array(p["A"])[k, 0] for p in learned], axis=0)
    assert np.allclose(lines["learned (mean of trials)"].get_ydata(), expected)
    paper = P.PAPER_LEARNED_MEAN["finger_slope"] + speeds * P.PAPER_LEARNED_SLOPE["finger_slope"]
    assert np.allclose(lines["paper"].get_ydata(), paper)
    # The shaded band is the slope's safe range, named in the legend.
    (band,) = ax.patches
    ys = band.get_transform().transform(band.get_path().vertices)[:, 1]
    low, high = ax.transData.inverted().transform([[0, ys.min()], [0, ys.max()]])[:, 1]
    assert low == pytest.approx(P.parameter("finger_slope").low, abs=1e-6)
    assert high == pytest.approx(P.parameter("finger_slope").high, abs=1e-6)
    # One legend, in the empty eighth panel, names every kind of line, the approximate paper figures included.
    (legend,) = [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
    assert legend.axes is fig.axes[-1]
    assert [t.get_text() for t in legend.get_texts()] == [
        "initial", "learned (mean of trials)", "paper", "safe range (samples clipped to it)", "paper (about)"]
    plt.close(fig)


def test_a_confidence_level_in_percent_is_refused():
    with pytest.raises(ValueError, match=r"level = 95 must be a probability in \(0, 1\)"):
        plots.confidence_band(np.ones((3, 4)), level=95)


def test_figures_and_the_table_say_what_is_wrong_with_a_summary_that_is_not_one(tmp_path):
    from handover_tutorial.experiment import format_table

    for call in (lambda s: plots.learning_curve(s), lambda s: plots.gp_length_scales(s),
                 lambda s: plots.save_experiment_figures(s, tmp_path), format_table):
        with pytest.raises(ValueError, match="it is not what run_experiment returns"):
            call({"curves": []})
        with pytest.raises(ValueError, match="must be the dict that run_experiment returns .* got a list"):
            call([{"trials": []}])
        with pytest.raises(ValueError, match=r"summary\['trials'\] must list at least one trial"):
            call({"settings": {}, "trials": []})
    plt.close("all")
    assert list(tmp_path.iterdir()) == []


def _drawn_style(handle) -> tuple:
    """What tells a legend entry apart without its colour: line style and marker (a width alone is too little)."""
    if isinstance(handle, matplotlib.container.ErrorbarContainer):
        handle = handle.lines[0]
    if isinstance(handle, matplotlib.lines.Line2D):
        # The dash pattern itself: get_linestyle() calls every custom pattern "--".
        dashes = getattr(handle, "_unscaled_dash_pattern", handle.get_linestyle())
        return ("line", str(dashes), handle.get_marker())
    return ("area", type(handle).__name__)  # a shaded range: one per figure


def _assert_apart_without_colour(fig, where: str) -> None:
    handles = []
    for legend in [ax.get_legend() for ax in fig.axes if ax.get_legend()] + list(fig.legends):
        handles += [(text.get_text(), handle) for text, handle in zip(legend.get_texts(), legend.legend_handles,
                                                                     strict=True)]
    assert len(handles) >= 2, where
    styles = {}
    for label, handle in handles:
        styles.setdefault(_drawn_style(handle), []).append(label)
    alike = [labels for labels in styles.values() if len(labels) > 1]
    assert not alike, f"{where}: entries told apart by colour alone: {alike}"


def test_every_series_of_the_experiment_s_figures_is_told_apart_without_colour():
    """A reader who cannot tell the colours apart (about one man in twelve) can still read every legend."""
    from handover_tutorial import params as P
    from handover_tutorial.experiment import run_experiment
    from handover_tutorial.learn.loop import LoopSettings

    def handover(episode_id, context, omega, seed):  # a smooth synthetic quality: only the figures matter here
        slope = float(omega[P.NAMES.index("finger_slope")])
        return {"speed": float(context[0]),
                "metrics": {"handover_time": 0.45 + 0.05 * slope, "peak_force": 25 + 4 * slope, "peak_torque": 3.0,
                            "peak_force_rate": 150 + 20 * slope, "time_to_peak_force": 0.2, "outcome": "success"}}

    settings = LoopSettings(n_updates=2, first_batch=8, batch=4, n_artificial=60, gp_restarts=1,
                            optimize_hyperparameters=True)
    summary = run_experiment(5, 2, seed=0, settings=settings, runner=handover, evaluation_episodes=3)
    many = {**summary, "trials": [{**t, "seed": k} for k in range(40) for t in summary["trials"][:1]]}
    figures = {"learning_curve": plots.learning_curve(summary).figure,
               "gp_length_scales": plots.gp_length_scales(summary),
               "gp_length_scales of 40 trials": plots.gp_length_scales(many),
               "handover_forces": plots.handover_forces({"static": run_episode(None, 0.15, seed=0)})}
    initial = {"a": summary["initial_mean"], "A": [[0.0]] * P.DIM}
    figures["policy_parameters"] = plots.policy_parameters(initial, [t["policies"][-1] for t in summary["trials"]])
    for name, fig in figures.items():
        _assert_apart_without_colour(fig, name)
        plt.close(fig)
    # The learning curve's legend stands below its axes: inside, it hid the ends of the bands.
    fig = plots.learning_curve(summary).figure
    fig.canvas.draw()
    ax = fig.axes[0]
    legend, frame = ax.get_legend().get_window_extent(), ax.get_window_extent()
    assert legend.y1 <= frame.y0, (legend, frame)
    assert any("learned 95% band over the trials" in t.get_text() for t in ax.get_legend().get_texts())
    plt.close(fig)
