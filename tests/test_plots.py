"""The figures the chapters and the main job show, drawn headless on real data."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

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
    assert abs(peak - episodes["static"].metrics.peak_force) < 0.35 * episodes["static"].metrics.peak_force
    assert "static" in force_axis.get_title() and "dynamic" in axes[1].get_title()
    # The rate panels are the metrics' own 50 Hz rates: their peaks are the episodes' peak force rates.
    for rate_axis, episode in zip(axes[2:], episodes.values(), strict=True):
        drawn = max(np.max(line.get_ydata()) for line in rate_axis.get_lines())
        assert abs(drawn - episode.metrics.peak_force_rate) < 1e-6
    plt.close(fig)
