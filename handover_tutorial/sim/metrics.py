"""The metrics of one handover, computed the way the authors measured them on the real robot.

Chapter 4 ("One handover") derives this module. The real trials logged the wrist force/torque sensor at 50 Hz
and timed everything from the first sample with |F| > 5 N. A simulation steps much faster, so the signal is
first brought to the sensor's rate by averaging within each 1/50 s bin (what a sensor's anti-aliasing does),
and each bin is stamped with the mean time of its samples: for a signal that is linear within a bin the
average is then exactly its value at that time, so no bin-width delay enters the timings.

From the 50 Hz series (whole bins only: a last bin that the end of the record cuts short is left out, see
:func:`complete_bins`):

- contact start: the first bin of the stretch of bins with |F| > contact_threshold that holds the force peak
  (the contact itself). A reading above the threshold that falls back below it before the peak is the arm's
  own motion (the payload's inertia, the hand tilting under the bottle), not the person's touch: counting it
  would add the gap between that blip and the touch to the handover time;
- handover time: release time − contact start;
- peak force and peak torque: the largest |F| and |τ| over the whole record. The torque is the one PyBullet
  reports, about the centre of mass of the sensor joint's child link (the palm), 80 mm in front of the joint
  (:data:`TORQUE_POINT_FROM_WRIST_JOINT`); a wrist sensor's own reading, about the joint, is
  :func:`torque_about_wrist_joint` (the paper does not say about which point its torques were taken);
- peak force rate (the paper's "jerk"): the largest rise of |F| per second between consecutive bins; the fall
  at the release is not counted;
- time to peak force: from contact start to the bin with the largest |F|.

Timings are NaN when they are undefined: no contact, no release (``release_time`` None or NaN), or a release
before contact (the bottle was let go before the person touched it, e.g. a drop). The peaks are always
defined, except for an ``"unstable"`` episode whose record is not finite from its first sample: an unstable
record is cut at its first sample that is not finite (any other outcome with such samples raises ValueError).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from handover_tutorial.sim.record import Metrics

#: The real sensor log's rate and the contact threshold of the authors' real trials.
SAMPLE_RATE = 50.0  # Hz
CONTACT_THRESHOLD = 5.0  # N
#: The point about which the episodes' wrist torque is taken, from the wrist sensor's joint, in the hand frame
#: (m): PyBullet reports a joint's reaction wrench about its child link's centre of mass, here the palm's
#: (``urdf/robotiq_hand.urdf``; a test reads it back from PyBullet). It lies 80 mm towards the bottle.
TORQUE_POINT_FROM_WRIST_JOINT = (0.0, 0.0, -0.08)


def resample(time, values, sample_rate: float = SAMPLE_RATE) -> tuple[np.ndarray, np.ndarray]:
    """Average a signal within bins of 1/sample_rate s starting at time[0].

    time: (T,) strictly increasing, in s; values: (T,) or (T, k). Returns (bin_times (B,), bin_values (B,) or
    (B, k)), one row per non-empty bin, each stamped with the mean time of its samples. A signal already
    slower than sample_rate comes back unchanged.
    """
    bin_times, bin_values, _ = _bins(time, values, sample_rate)
    return bin_times, bin_values


def complete_bins(time, values, sample_rate: float = SAMPLE_RATE) -> tuple[np.ndarray, np.ndarray]:
    """:func:`resample`, without a last bin that the end of the record cuts short.

    A sensor's reading averages a whole period. When a record ends inside a bin (the metrics' record ends at the
    release), that bin averages only the samples before the end: one sample of the release's jolt could then
    count as a whole reading and set the peak force rate. It is left out, unless it is the only bin.
    """
    bin_times, bin_values, counts = _bins(time, values, sample_rate)
    if counts.shape[0] > 1 and counts[-1] < counts.max():
        return bin_times[:-1], bin_values[:-1]
    return bin_times, bin_values


def _bins(time, values, sample_rate: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`resample`'s bins and how many samples each holds."""
    time = _check_time(time)
    values = np.asarray(values, dtype=float)
    if values.shape[:1] != time.shape:
        raise ValueError(f"values must have {time.shape[0]} rows to match time; got shape {values.shape}")
    if not (math.isfinite(sample_rate) and sample_rate > 0):
        raise ValueError(f"sample_rate = {sample_rate} Hz must be finite and > 0")
    # Bin index of each sample; the tiny shift keeps a sample exactly on a bin edge in the later bin.
    index = np.floor((time - time[0]) * sample_rate + 1e-9).astype(np.int64)
    starts = np.flatnonzero(np.r_[True, index[1:] != index[:-1]])
    counts = np.diff(np.r_[starts, time.shape[0]])
    bin_times = np.add.reduceat(time, starts) / counts
    shape = (-1,) + (1,) * (values.ndim - 1)
    bin_values = np.add.reduceat(values, starts, axis=0) / counts.reshape(shape)
    return bin_times, bin_values, counts


def samples_until_release(time, release_time: float | None) -> int:
    """How many samples of a record the metrics see: those up to and including the release (all of them
    without one). The paper's force records run "until the handover is finished"; after the release nobody
    touches the robot, and the arm springing back is no interaction force. The episode and its force figure
    cut the record here, so that the figure's rates are the metrics' own."""
    time = np.asarray(time, dtype=float)
    if release_time is None or math.isnan(release_time):
        return int(time.shape[0])
    return int(np.searchsorted(time, release_time, side="right"))


def compute_metrics(
    time,
    interaction_force,
    interaction_torque,
    release_time: float | None,
    outcome: str,
    sample_rate: float = SAMPLE_RATE,
    contact_threshold: float = CONTACT_THRESHOLD,
) -> Metrics:
    """The handover metrics of one episode (see the module docstring).

    time: (T,) strictly increasing, in s; interaction_force: (T, 3) in N and interaction_torque: (T, 3) in Nm,
    the wrist reading with the static hold subtracted (any frame: only magnitudes are used); release_time: s,
    when the robot let go, or None; outcome: one of ``record.OUTCOMES``; sample_rate: Hz of the sensor log;
    contact_threshold: N. Returns :class:`~handover_tutorial.sim.record.Metrics` in SI units.
    Raises ValueError on mismatched shapes, unsorted time, non-finite samples (allowed only for an
    ``"unstable"`` outcome), or a release time outside the record.
    """
    time = _check_time(time)
    force = _check_series(interaction_force, time, "interaction_force", allow_nonfinite=outcome == "unstable")
    torque = _check_series(
        interaction_torque, time, "interaction_torque", allow_nonfinite=outcome == "unstable"
    )
    if outcome == "unstable":
        # The physics blew up: keep the record up to the first sample that is not finite.
        finite = np.all(np.isfinite(force), axis=1) & np.all(np.isfinite(torque), axis=1)
        keep = int(np.argmin(finite)) if not finite.all() else time.shape[0]
        if keep == 0:
            nan = math.nan
            return Metrics(nan, nan, nan, nan, nan, outcome)
        time, force, torque = time[:keep], force[:keep], torque[:keep]
        if release_time is not None and not math.isnan(release_time) and release_time > time[-1]:
            release_time = None
    if not (math.isfinite(contact_threshold) and contact_threshold >= 0):
        raise ValueError(f"contact_threshold = {contact_threshold} N must be finite and >= 0")
    if release_time is not None and not math.isnan(release_time):
        if not (time[0] <= release_time <= time[-1]):
            raise ValueError(
                f"release_time = {release_time} s is outside the record [{time[0]:g}, {time[-1]:g}] s"
            )

    bin_times, bins = complete_bins(time, np.hstack([force, torque]), sample_rate)
    force_mag = np.linalg.norm(bins[:, :3], axis=1)
    torque_mag = np.linalg.norm(bins[:, 3:], axis=1)
    peak = int(np.argmax(force_mag))
    peak_force_rate = peak_rate(bin_times, force_mag)

    nan = math.nan
    start = contact_start_bin(force_mag, peak, contact_threshold)
    if start is None:
        contact_start, time_to_peak = nan, nan
    else:
        contact_start = float(bin_times[start])
        time_to_peak = float(bin_times[peak]) - contact_start
    released = release_time is not None and not math.isnan(release_time)
    if not released or math.isnan(contact_start) or release_time < contact_start:
        handover_time = nan
    else:
        handover_time = float(release_time) - contact_start

    return Metrics(
        handover_time=handover_time,
        peak_force=float(force_mag[peak]),
        peak_torque=float(torque_mag.max()),
        peak_force_rate=peak_force_rate,
        time_to_peak_force=time_to_peak,
        outcome=outcome,
    )


def rise_rates(bin_times: np.ndarray, force_mag: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """d|F|/dt between consecutive bins of the log, in N/s, stamped midway between them: (times (B-1,), rates).

    bin_times (B,) and force_mag (B,) as :func:`resample` and the norm of its force bins give them; the peak
    force rate is the largest of these rates.
    """
    return 0.5 * (bin_times[1:] + bin_times[:-1]), np.diff(force_mag) / np.diff(bin_times)


def peak_rate(bin_times: np.ndarray, force_mag: np.ndarray) -> float:
    """The peak force rate in N/s: the largest of :func:`rise_rates`. 0 when |F| never rises (its fall at the
    release is no jerk), NaN with fewer than two bins."""
    _, rates = rise_rates(bin_times, force_mag)
    return max(0.0, float(rates.max())) if rates.size else math.nan


def contact_start_bin(force_mag: np.ndarray, peak: int, threshold: float = CONTACT_THRESHOLD) -> int | None:
    """Index of the first bin of the run above ``threshold`` that contains bin ``peak``, or None."""
    if not force_mag[peak] > threshold:
        return None
    below = np.flatnonzero(force_mag[:peak] <= threshold)
    return int(below[-1]) + 1 if below.size else 0


def slip_in_hand(time, hand_pos, hand_orn, bottle_pos, start: float | None, end: float | None) -> float:
    """How far (m) the bottle moved in the robot's hand between two times: the largest distance, in the hand's
    own frame, between the bottle's centre at the last sample before ``start`` and at any later sample up to the
    first one at or after ``end``.

    time (T,) s; hand_pos (T, 3) m and hand_orn (T, 4) PyBullet quaternions (x, y, z, w) of the robot hand;
    bottle_pos (T, 3) m. NaN when ``start`` or ``end`` is None or NaN (no touch). Not one of the paper's
    metrics, and the simulated rater does not use it: :func:`premature_slip` measures with it how far the bottle
    slides through the robot's fingers before the person's grip has built.
    """
    time = _check_time(time)
    hand_pos = _check_series(hand_pos, time, "hand_pos")
    bottle_pos = _check_series(bottle_pos, time, "bottle_pos")
    hand_orn = np.asarray(hand_orn, dtype=float)
    if hand_orn.shape != (time.shape[0], 4) or not np.all(np.isfinite(hand_orn)):
        raise ValueError(f"hand_orn must be finite quaternions of shape ({time.shape[0]}, 4); got {hand_orn.shape}")
    if start is None or end is None or not (math.isfinite(start) and math.isfinite(end)):
        return float("nan")
    if end < start:
        raise ValueError(f"end = {end} s must not come before start = {start} s")
    first = max(int(np.searchsorted(time, start)) - 1, 0)
    last = min(int(np.searchsorted(time, end)), time.shape[0] - 1)
    window = slice(first, last + 1)
    in_hand = Rotation.from_quat(hand_orn[window]).inv().apply(bottle_pos[window] - hand_pos[window])
    return float(np.max(np.linalg.norm(in_hand - in_hand[0], axis=1)))


def premature_slip(episode) -> float:
    """How far (m) the bottle slid in the robot's fingers from the person's first touch until their grip had
    built (their fingers' touch plus the person's closing time). Their palm's push, their closing fingers and
    their first pull (which starts half-way through the grip's build-up) all move it, as far as the robot's
    fingers let them. NaN without a touch; from the touch to the end of the record when the fingers never
    touched. episode: an :class:`~handover_tutorial.sim.record.Episode` from ``run_episode``.
    """
    extra = episode.extra
    touch, grip = extra.get("contact_time"), extra.get("grip_time")
    end = episode.time[-1] if grip is None else min(grip + extra["person"]["close_time"], episode.time[-1])
    return slip_in_hand(episode.time, episode.robot_hand_pos, episode.robot_hand_orn, episode.bottle_pos,
                        touch, None if touch is None else end)


def _check_time(time) -> np.ndarray:
    time = np.asarray(time, dtype=float)
    if time.ndim != 1 or time.size == 0:
        raise ValueError(f"time must be a non-empty 1-D array in s; got shape {time.shape}")
    if not np.all(np.isfinite(time)):
        raise ValueError("time contains values that are not finite")
    steps = np.diff(time)
    if np.any(steps <= 0):
        i = int(np.flatnonzero(steps <= 0)[0])
        raise ValueError(
            f"time must be strictly increasing; time[{i}] = {time[i]} s, time[{i + 1}] = {time[i + 1]} s"
        )
    return time


def _check_series(values, time: np.ndarray, name: str, allow_nonfinite: bool = False) -> np.ndarray:
    values = np.asarray(values, dtype=float)
    if values.shape != (time.shape[0], 3):
        raise ValueError(f"{name} must have shape ({time.shape[0]}, 3) to match time; got {values.shape}")
    if not allow_nonfinite and not np.all(np.isfinite(values)):
        raise ValueError(f"{name} contains values that are not finite")
    return values


def torque_about_wrist_joint(force, torque) -> np.ndarray:
    """The wrist torque (T, 3) about the sensor's joint, as a wrist-mounted sensor reads it (Nm, hand frame).

    force, torque: (T, 3) an episode's ``wrist_force`` and ``wrist_torque`` (about
    :data:`TORQUE_POINT_FROM_WRIST_JOINT`). Moving the reference point by c adds c × F: τ_joint = τ + c × F.
    """
    force = np.asarray(force, dtype=float)
    torque = np.asarray(torque, dtype=float)
    if force.ndim != 2 or force.shape[1] != 3 or torque.shape != force.shape:
        raise ValueError(f"force and torque must be (T, 3) series of one length; got {force.shape} and "
                         f"{torque.shape}")
    return torque + np.cross(np.asarray(TORQUE_POINT_FROM_WRIST_JOINT), force)
