"""The trajectory generator: where the robot hand should be while the person's hand comes in.

Chapter 4 ("One handover") derives this module from the paper's Sec. 3.2. A Kinect-like tracker sees the
person's hand at about 30 Hz with a few millimetres of noise (:class:`HandTracker`). The generator
(:class:`TrajectoryGenerator`) fits a straight line to the last few frames to estimate the hand's position and
velocity and, depending on the distance d between that estimate and the robot hand, is in one of three modes:

- ``"hold"``: d > d_max, the reference stays at (returns to) the home position;
- ``"track"``: d_min <= d <= d_max, the reference moves towards the latest hand estimate, replanned at every
  frame, with limited speed and acceleration;
- ``"extrapolate"``: d < d_min, where vision is unreliable (occlusion by the robot hand and the bottle):
  frames are ignored and the reference moves towards the hand position predicted by the last line fit, for at
  most ``horizon`` seconds (the paper: "for the next second"). After that the reference stops where it is and
  stays in ``"hold"`` until :meth:`TrajectoryGenerator.reset`. :meth:`TrajectoryGenerator.finish` ends the
  following early (the episode calls it once the wrist feels the person take the bottle).

The reference is what the impedance controller follows, so it is smooth: its speed never exceeds max_speed and
its velocity changes by at most max_accel·dt per step; it approaches a target with the braking speed
sqrt(2·max_accel·distance) so that it can stop there. Positions in m (world frame), times in s, speeds in m/s.
"""

from __future__ import annotations

import math

import numpy as np

from handover_tutorial.params import validate_seed

MODES = ("hold", "track", "extrapolate")


class HandTracker:
    """A Kinect-like hand tracker: a noisy position every 1/rate_hz seconds.

    rate_hz: frame rate in Hz (the Kinect: 30); noise_std: standard deviation of the Gaussian noise per axis
    in m; rng: a numpy Generator or a seed, an integer >= 0 (the same seed gives the same frames); start_time:
    time of the first frame in s. Frames fall at start_time + k/rate_hz; a call between two frame times returns
    None.
    """

    def __init__(self, rate_hz: float = 30.0, noise_std: float = 0.005, rng=0, *, start_time: float = 0.0):
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate_hz = {rate_hz} Hz must be finite and > 0")
        if not (math.isfinite(noise_std) and noise_std >= 0):
            raise ValueError(f"noise_std = {noise_std} m must be finite and >= 0")
        self.rate_hz = float(rate_hz)
        self.period = 1.0 / self.rate_hz
        self.noise_std = float(noise_std)
        self.start_time = float(start_time)
        self.rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(validate_seed(rng, "rng"))
        self._next_frame = 0  # index of the next frame due
        self.last_frame_time: float | None = None

    def observe(self, t: float, true_pos) -> np.ndarray | None:
        """A noisy observation (3,) in m of the hand at true_pos if a frame is due at time t (s), else None.

        If several frame times have passed since the last call, only one frame is delivered (a slow caller
        cannot receive frames from the past).
        """
        due = self.start_time + self._next_frame * self.period
        if t < due - 1e-9:
            return None
        self._next_frame = math.floor((t - self.start_time) / self.period + 1e-9) + 1
        self.last_frame_time = float(t)
        true_pos = np.asarray(true_pos, dtype=float)
        if true_pos.shape != (3,):
            raise ValueError(f"true_pos must be a (3,) position in m; got shape {true_pos.shape}")
        return true_pos + self.rng.normal(0.0, self.noise_std, 3)


class TrajectoryGenerator:
    """The paper's trajectory generator (Sec. 3.2): hold, track within d_max, extrapolate below d_min.

    home_pos: (3,) the robot hand's waiting position in m; d_min, d_max: the tracking distances in m
    (0 < d_min < d_max); max_speed in m/s and max_accel in m/s² limit the reference; horizon: how long in s
    the hand's motion is extrapolated below d_min. history: number of frames in the line fit (>= 2; 10 frames
    at 30 Hz span a third of a second). target_offset: (3,) m added to the hand estimate, where the
    robot hand should meet the person's hand (default 0). max_reach: optional limit in m on the distance of
    the reference from home (a smaller workspace for safety).
    """

    def __init__(
        self,
        home_pos,
        d_min: float,
        d_max: float,
        max_speed: float = 0.5,
        max_accel: float = 2.0,
        horizon: float = 1.0,
        *,
        history: int = 10,
        target_offset=None,
        max_reach: float | None = None,
    ):
        home = np.asarray(home_pos, dtype=float)
        if home.shape != (3,) or not np.all(np.isfinite(home)):
            raise ValueError(f"home_pos must be a finite (3,) position in m; got {home_pos!r}")
        if not (math.isfinite(d_min) and d_min > 0):
            raise ValueError(f"d_min = {d_min} m must be finite and > 0")
        if not (math.isfinite(d_max) and d_max > d_min):
            raise ValueError(f"d_max = {d_max} m must be finite and greater than d_min = {d_min} m")
        for name, value in (("max_speed", max_speed), ("max_accel", max_accel)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} = {value} must be finite and > 0")
        if not (math.isfinite(horizon) and horizon >= 0):
            raise ValueError(f"horizon = {horizon} s must be finite and >= 0")
        if int(history) != history or history < 2:
            raise ValueError(f"history = {history} must be an integer >= 2 (frames in the line fit)")
        offset = np.zeros(3) if target_offset is None else np.asarray(target_offset, dtype=float)
        if offset.shape != (3,):
            raise ValueError(f"target_offset must be (3,) in m; got shape {offset.shape}")
        if max_reach is not None and not (math.isfinite(max_reach) and max_reach > 0):
            raise ValueError(f"max_reach = {max_reach} m must be finite and > 0 (or None)")
        self.home_pos = home.copy()
        self.d_min = float(d_min)
        self.d_max = float(d_max)
        self.max_speed = float(max_speed)
        self.max_accel = float(max_accel)
        self.horizon = float(horizon)
        self.history = int(history)
        self.target_offset = offset.copy()
        self.max_reach = None if max_reach is None else float(max_reach)
        self._times = np.zeros(self.history)
        self._positions = np.zeros((self.history, 3))
        self.reset()

    def reset(self) -> None:
        """Back to ``"hold"`` at home with an empty frame history."""
        self.ref_pos = self.home_pos.copy()
        self.ref_vel = np.zeros(3)
        self._mode = "hold"
        self._finished = False
        self._count = 0  # frames stored (up to history)
        self._head = 0  # ring-buffer slot for the next frame
        self._fit_time = 0.0
        self._fit_pos = np.zeros(3)
        self._fit_vel = np.zeros(3)
        self._t_prev: float | None = None
        self.extrapolation_start: float | None = None
        self.distance = math.inf  # m, hand estimate to robot hand at the last update

    def finish(self) -> None:
        """Stop following now: the reference brakes at max_accel and stays put until :meth:`reset`.

        Called when the wrist feels the person: from then on the arm holds the handover point with its
        impedance, so the person's pull loads the arm's springs instead of dragging the reference along.
        """
        self._finished = True
        self._mode = "hold"

    @property
    def mode(self) -> str:
        """``"hold"``, ``"track"`` or ``"extrapolate"`` (see the module docstring)."""
        return self._mode

    @property
    def finished(self) -> bool:
        """True once the extrapolation horizon has run out or :meth:`finish` was called (the reference stays)."""
        return self._finished

    def hand_estimate(self, t: float) -> tuple[np.ndarray, np.ndarray] | None:
        """Line-fit hand position (3,) in m at time t and velocity (3,) in m/s; None before any frame."""
        if self._count == 0:
            return None
        return self._fit_pos + self._fit_vel * (t - self._fit_time), self._fit_vel.copy()

    def update(self, t: float, observation, robot_hand_pos) -> tuple[np.ndarray, np.ndarray]:
        """Advance to time t (s) and return the reference (position (3,) in m, velocity (3,) in m/s).

        observation: a tracker frame (3,) in m or None; robot_hand_pos: (3,) the measured robot hand position.
        Call it at every control step with increasing t. A hand whose very first frame is already inside d_min
        is extrapolated as standing still.
        """
        t = float(t)
        if self._t_prev is not None and t < self._t_prev:
            raise ValueError(f"time went backwards: t = {t} s after {self._t_prev} s")
        dt = 0.0 if self._t_prev is None else t - self._t_prev
        self._t_prev = t
        robot = np.asarray(robot_hand_pos, dtype=float)

        if observation is not None and self._mode != "extrapolate" and not self._finished:
            observation = np.asarray(observation, dtype=float)
            # A frame inside d_min is not trusted (occlusion); it only tells that the hand is close.
            if self._count == 0 or np.linalg.norm(observation - robot) >= self.d_min:
                self._add_frame(t, observation)
        estimate = self.hand_estimate(t)
        self.distance = math.inf if estimate is None else float(np.linalg.norm(estimate[0] - robot))
        close_frame = observation is not None and np.linalg.norm(np.asarray(observation) - robot) < self.d_min

        if self._finished:
            self._mode = "hold"
        elif self._mode == "extrapolate":
            if t - self.extrapolation_start > self.horizon:
                self._mode, self._finished = "hold", True
        elif estimate is not None and (self.distance < self.d_min or close_frame):
            self._mode, self.extrapolation_start = "extrapolate", t
        elif self.distance <= self.d_max:
            self._mode = "track"
        else:
            self._mode = "hold"

        if self._finished:
            target = None  # stop where the reference is
        elif self._mode == "hold":
            target = self.home_pos
        else:
            target = self._limit_reach(estimate[0] + self.target_offset)
        self._step(target, dt)
        return self.ref_pos.copy(), self.ref_vel.copy()

    # --- internals ------------------------------------------------------------------------------------------

    def _add_frame(self, t: float, position: np.ndarray) -> None:
        self._times[self._head] = t
        self._positions[self._head] = position
        self._head = (self._head + 1) % self.history
        self._count = min(self._count + 1, self.history)
        times = self._times[: self._count]
        positions = self._positions[: self._count]
        # Least-squares line through the stored frames, evaluated at their mean time (where it is most
        # certain).
        t_mean = float(times.mean())
        p_mean = positions.mean(axis=0)
        dt = times - t_mean
        spread = float(dt @ dt)
        self._fit_time = t_mean
        self._fit_pos = p_mean
        self._fit_vel = (dt @ (positions - p_mean)) / spread if spread > 0 else np.zeros(3)

    def _limit_reach(self, target: np.ndarray) -> np.ndarray:
        if self.max_reach is None:
            return target
        offset = target - self.home_pos
        reach = float(np.linalg.norm(offset))
        return target if reach <= self.max_reach else self.home_pos + offset * (self.max_reach / reach)

    def _step(self, target: np.ndarray | None, dt: float) -> None:
        if dt <= 0:
            return
        if target is None:
            desired = np.zeros(3)
        else:
            delta = target - self.ref_pos
            dist = float(np.linalg.norm(delta))
            speed = min(self.max_speed, math.sqrt(2.0 * self.max_accel * dist))
            desired = delta * (speed / dist) if dist > 1e-12 else np.zeros(3)
        change = desired - self.ref_vel
        norm = float(np.linalg.norm(change))
        limit = self.max_accel * dt
        if norm > limit:
            change *= limit / norm
        # The new velocity lies between the old one and the desired one, both within max_speed.
        self.ref_vel = self.ref_vel + change
        self.ref_pos = self.ref_pos + self.ref_vel * dt
