"""The record of one handover episode: its time series and its metrics. Plain data, no PyBullet.

Chapter 4 ("One handover") reads these; the rater and the learning loop see only ``Episode.metrics``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

#: The outcomes of an episode. ``no_release`` is the paper's time-out failure; ``unstable`` means the physics
#: blew up (reported, never raised).
OUTCOMES = ("success", "drop", "no_release", "unstable")
#: The SI unit of each number in :class:`Metrics`, for tables and labels.
METRIC_UNITS = {
    "handover_time": "s",
    "peak_force": "N",
    "peak_torque": "Nm",
    "peak_force_rate": "N/s",
    "time_to_peak_force": "s",
    "premature_slip": "m",
}


@dataclass(frozen=True)
class Metrics:
    """What the authors measured on the real robot (44 trials at 50 Hz, timing from |F| > 5 N).

    All in SI units. The timings are NaN when there is nothing to time (no contact, no release, a release before
    the touch; :mod:`handover_tutorial.sim.metrics`). A drop or an unstable episode can still have finite
    timings, read off its record as for a success (a bottle knocked out of the hand has a handover time of a
    few milliseconds); the rater scores failures by their outcome alone.
    """

    handover_time: float  # s, from contact start (the stretch above 5 N that holds the force peak) to the release
    peak_force: float  # N, peak magnitude of the interaction force measured at the wrist
    peak_torque: float  # Nm, peak magnitude of the interaction torque at the wrist
    peak_force_rate: float  # N/s, peak of d|F|/dt (the paper's "jerk")
    time_to_peak_force: float  # s, from contact start to the force peak
    outcome: str  # one of OUTCOMES
    #: m, how far the bottle slid in the robot's fingers from the person's first touch until their grip had built
    #: (sim.metrics.premature_slip). Not one of the paper's metrics: only a rater who minds it uses it. NaN when
    #: unknown (no touch, an unstable episode, or a record written before it was measured).
    premature_slip: float = math.nan

    def __post_init__(self):
        if self.outcome not in OUTCOMES:
            raise ValueError(f"outcome {self.outcome!r} is not one of {OUTCOMES}")

    @property
    def success(self) -> bool:
        return self.outcome == "success"

    def to_dict(self) -> dict:
        """JSON-ready: NaN becomes None."""
        return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in asdict(self).items()}


@dataclass
class Episode:
    """One simulated handover.

    ``params`` is ω by name in the paper's units; ``speed`` the context s in m/s. Time series share the time
    axis ``time`` (T,) in s; positions in m in the world frame, orientations as quaternions (x, y, z, w).
    """

    params: dict[str, float]
    speed: float
    seed: int
    metrics: Metrics
    time: np.ndarray  # (T,) s
    robot_hand_pos: np.ndarray  # (T, 3) m
    robot_hand_orn: np.ndarray  # (T, 4)
    human_hand_pos: np.ndarray  # (T, 3) m
    bottle_pos: np.ndarray  # (T, 3) m
    bottle_orn: np.ndarray  # (T, 4)
    wrist_force: np.ndarray  # (T, 3) N, in the hand frame, static hold subtracted
    wrist_torque: np.ndarray  # (T, 3) Nm, in the hand frame, static hold subtracted
    finger_command: np.ndarray  # (T,) Robotiq counts (0 open ... 255 closed)
    joint_positions: np.ndarray  # (T, 7) rad, for replays
    finger_positions: np.ndarray  # (T, n_finger_joints), for replays
    extra: dict = field(default_factory=dict)  # anything else a chapter may plot (documented where produced)

    @property
    def outcome(self) -> str:
        return self.metrics.outcome

    @property
    def duration(self) -> float:
        return float(self.time[-1] - self.time[0]) if len(self.time) else 0.0
