"""The robot hand's fingers: from a Robotiq count to a finger force (chapter 3, "The grip-release law").

The Robotiq 3-finger hand is position controlled: a count 0 (open) ... 255 (closed) sets where the fingers
go, and the motor current limit caps how hard they press. Here the fingers are one slide
(``urdf/robotiq_hand.urdf``) pushed by a spring-damper towards the commanded position: once the pads touch the
bottle, the grip force grows with how far the command lies beyond the contact (the pads' and the linkage's
compliance) and saturates at the current limit. The command moves at most as fast as the real fingers (about
110 mm/s).

Everything the grip-release law needs from the physics lives here: where the pads first touch the bottle
(CONTACT_POSITION), and HOLD_POSITION, the closure that just holds the bottle against its weight -- calibrated
in the simulator, because the slip force of a friction grasp in PyBullet is not the textbook 2 μ N. The
grip-release law's f_min (in counts) is mapped onto HOLD_POSITION.
"""

from __future__ import annotations

import numpy as np

#: Finger travel (m) from fully open (count 0) to fully closed (count 255).
FINGER_TRAVEL = 0.10
#: Opening between the palm and an open pad (m) and the bottle's width across the grasp (m).
OPEN_GAP = 0.1375
BOTTLE_WIDTH = 0.085
#: Stiffness (N/m) and damping (N s/m) of the finger drive; its force limit (N), the current limit. The two
#: fingers on one carrier press together: the palm takes the sum.
FINGER_STIFFNESS = 1200.0
FINGER_DAMPING = 20.0
FINGER_FORCE_LIMIT = 60.0
#: Fastest finger motion (m/s), the Robotiq 3-finger hand's top closing speed.
FINGER_SPEED = 0.11
#: How far beyond the pads' first touch the finger target must sit (m) for the grasp to just hold the 1.54 kg
#: bottle still in a static hold: found in the simulator by lowering the grip until the bottle slid
#: (:func:`handover_tutorial.sim.scene.calibrate_hold_squeeze` finds 6.7 mm at 600 Hz physics; rounded up:
#: the bottle creeps less than 1 mm in 1 s at 7.0 mm and slides away at 6.0 mm, checked by
#: tests/test_world.py). That is a grip of 8.4 N, about 0.55 times the bottle's weight: the ~7-8 N that a
#: friction grasp at μ = 1 needs.
HOLD_SQUEEZE = 0.007
CONTACT_POSITION = OPEN_GAP - BOTTLE_WIDTH
HOLD_POSITION = CONTACT_POSITION + HOLD_SQUEEZE


def counts_to_position(counts: float, f_min: float) -> float:
    """Finger slide target (m) for a command in counts (0 open ... 255 closed).

    The count scale is the grip-release law's: ``f_min`` counts is the closure that just holds the bottle
    (HOLD_POSITION), 255 full closure, 0 fully open, linear in between on either side of f_min.
    """
    c = min(max(float(counts), 0.0), 255.0)
    if c <= f_min:
        return c / f_min * HOLD_POSITION
    return HOLD_POSITION + (c - f_min) / (255.0 - f_min) * (FINGER_TRAVEL - HOLD_POSITION)


def static_grip_force(position: float) -> float:
    """Grip force (N) of the settled fingers (both pads together) whose target is ``position`` (m)."""
    return float(np.clip(FINGER_STIFFNESS * (position - CONTACT_POSITION), 0.0, FINGER_FORCE_LIMIT))


class FingerDrive:
    """The fingers' motor: a rate-limited position target and a force-limited spring-damper on the slide.

    dt: control period in s; f_min: the law's f_min in counts (see :func:`counts_to_position`); position: the
    starting target in m. :meth:`force` gives the finger joint's force in N.
    """

    def __init__(self, dt: float, f_min: float, position: float):
        self.dt = float(dt)
        self.f_min = float(f_min)
        self.target = float(position)
        self.hold_target: float | None = None  # set to pin the target (m), ignoring the counts (calibration)

    def force(self, counts: float, q: float, dq: float) -> float:
        """The finger joint force (N) for a command in counts, at slide position q (m), velocity dq (m/s)."""
        if self.hold_target is not None:
            self.target = self.hold_target
        else:
            goal = counts_to_position(counts, self.f_min)
            step = FINGER_SPEED * self.dt
            self.target += min(max(goal - self.target, -step), step)
        force = FINGER_STIFFNESS * (self.target - q) - FINGER_DAMPING * dq
        return min(max(force, -FINGER_FORCE_LIMIT), FINGER_FORCE_LIMIT)
