"""The simulated person: walks in at hand speed s, grasps the bottle, takes it and carries it on (chapter 4).

The person's hand (``urdf/human_hand.urdf``) is a free body driven by the person's arm, modelled as an
impedance around a reference that the person moves: stiffness 350-450 N/m and a damping ratio of 0.8 (the
range measured for human arm endpoint stiffness in reaching), plus the arm's own weight compensation. A stiff
or kinematic hand would make the contact forces rise at kN/s; the compliant arm lands them in the hundreds of
N/s that the authors' real trials show. The hand's surface is compliant too (``SKIN_STIFFNESS``, about 10 N/mm
like a loaded finger pad): a rigid box would still strike the bottle with short spikes at each touch.

The script of one approach, all along world +y (the hand frame's -x):

1. The hand starts just beyond d_max from the bottle's grasp point and moves at the context speed s, aiming
   (x, z) at the lower half of the bottle with a small personal offset. Over the last 12 cm between the hand
   and the bottle it brakes, as a reaching hand does before it touches: its reference closes in on the bottle
   at 15 % of s, and a bottle that the robot brings towards the hand is met by a reference that slows down by
   as much, down to standing still (a person does not walk backwards). A slow person's palm lands at that
   15 %; from about 0.5 m/s on the robot still brings the bottle forward (at 0.3-0.45 m/s), the person's hand
   has stopped (its compliant arm springs back a little, at up to 0.1 m/s), and the two meet at the speed of
   the robot's hand (0.25-0.4 m/s at 0.5 and 1 m/s, seeds 0 and 1). The distance braked on is the hand's own,
   not its reference's: while it brakes, the compliant arm carries the hand up to 2.5 cm ahead of its
   reference at 1 m/s, so braking on the reference would come late (an earlier version of this person did,
   and struck the bottle: an impact that a 50 Hz sensor read as 960-1250 N/s).
2. When the palm touches the bottle, the person freezes their aim and the fingers close (0.3 m/s, pressing
   lightly); once they touch, the grip force ramps up over 0.1-0.2 s. Half way through that ramp the hand
   has wrapped the bottle (a power grasp): from then on it holds the bottle in a fixed constraint that slips
   once the pull on it exceeds what friction on both sides of the hand carries. Without it the box hand
   pinches the bottle on one axis only; the bottle then pivots between thumb and fingers, tips under the
   person's own pull, and a person who aimed a few millimetres off its axis lost it (6-9 % of the initial
   policy's episodes; ``run_episode(..., firm_grasp=False)`` still shows it).
3. Half way through that ramp, the person starts to take the weight: an anticipatory lifting force that
   ramps to the bottle's weight over 0.2 s, and a lift of the reference by 6 cm over 0.35 s.
4. The hand moves on along +y at s (at least 0.5 m/s once grasped, and at most 0.8 m past the point of
   contact: the arm's reach): a dynamic handover drags the bottle out of the robot's fingers; a slow one lifts
   it and pulls it out with a deliberate motion.

Randomness (a numpy Generator, drawn once per episode): height and lateral offset of the aim, start delay,
closing time, grip force and arm stiffness.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .bullet import import_pybullet
from .world import GRAVITY, World

p = import_pybullet()

#: Mass (kg) of the person's hand body (palm + fingers), standing for the hand and the part of the arm moving
#: with it. Must match urdf/human_hand.urdf.
HAND_MASS = 1.35
#: How far the grasp centre sits below the bottle's centre (m): the person takes the lower half.
GRASP_BELOW_CENTRE = 0.08
LIFT_HEIGHT = 0.06  # m
LIFT_TIME = 0.35  # s
LOAD_TIME = 0.2  # s
AIM_TIME_CONSTANT = 0.1  # s: how fast the person corrects their aim at the bottle
#: Once grasped, the hand moves on at the walking speed, but at least this fast (m/s): someone who came slowly
#: still takes the bottle with a deliberate motion.
TAKE_SPEED = 0.5
#: How far (m) past the point of first contact the arm can pull before the person stops walking on.
ARM_REACH = 0.8
FINGER_SPEED = 0.3  # m/s, how fast the person's fingers close
TOUCH_FORCE = 2.0  # N, how hard the closing fingers press before the grip builds
#: Reach-to-grasp: over the last SLOW_DISTANCE before the bottle the hand's closing speed on the bottle falls to
#: CONTACT_FRACTION of s (people brake the hand before they touch what they grasp, also in passing). After the
#: touch the hand starts its take from that speed.
SLOW_DISTANCE = 0.12  # m
CONTACT_FRACTION = 0.15
#: The person sees the bottle's velocity smoothed over this time (s).
BOTTLE_WATCH_TIME = 0.05
#: A closing human hand wraps the bottle (a power grasp): from HOLD_AFTER of the grip's ramp on, the hand holds
#: it without pivoting or sliding (a fixed constraint) until the pull on it exceeds what friction on both sides
#: of the hand can carry, 2·GRASP_FRICTION·grip. Two box fingers alone pinch it on one axis, about which the
#: bottle pivots and tips out of the hand under the person's own pull.
HOLD_AFTER = 0.5
GRASP_FRICTION = 1.0  # skin on the bottle
ROT_STIFFNESS = 8.0  # Nm/rad, the person's wrist
ROT_DAMPING = 0.35  # Nm s/rad
#: The hand's skin and soft tissue: a compliant contact (PyBullet's contact stiffness and damping) instead of
#: a rigid box. A loaded finger pad or palm gives about 10 N/mm; the damping makes the contact about 0.85 of
#: critically damped for the hand's mass. A rigid hand strikes the bottle with a few kN/s at every touch and
#: catch, and which 50 Hz bin such a spike lands in varies from episode to episode: episodes with the same
#: parameters and hand speed then agree less from one person to the next (bench/feedback_value.py measures it).
#: None makes the hand rigid (PyBullet's default contact), for comparison: that benchmark runs both.
SKIN_STIFFNESS: float | None = 1.0e4  # N/m
SKIN_DAMPING = 200.0  # N s/m


#: How people differ (SI units): the aim error's standard deviations in height and across the walk (the
#: lateral one clipped at twice its σ), and the ranges of the uniform draws of the rest.
HEIGHT_OFFSET_STD = 0.01  # m
LATERAL_OFFSET_STD = 0.004  # m
START_DELAY_RANGE = (0.0, 0.1)  # s
CLOSE_TIME_RANGE = (0.1, 0.2)  # s
GRIP_FORCE_RANGE = (22.0, 28.0)  # N
ARM_STIFFNESS_RANGE = (350.0, 450.0)  # N/m


@dataclass(frozen=True)
class Person:
    """One person's draw of the random variation (SI units)."""

    height_offset: float  # m, aim error in height
    lateral_offset: float  # m, aim error across the walk (world x)
    start_delay: float  # s
    close_time: float  # s, how long the grip takes to build
    grip_force: float  # N, the person's final grip force
    arm_stiffness: float  # N/m

    def __post_init__(self):
        # A person of one's own making (run_episode(..., person=...)) is checked as the draw's ranges describe
        # people: an offset may take either sign, the start may be at once; the grip takes time to build, with a
        # force, on an arm.
        for name in ("height_offset", "lateral_offset", "start_delay", "close_time", "grip_force", "arm_stiffness"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating) \
                    or not math.isfinite(value):
                raise ValueError(f"Person.{name} = {value!r} must be a finite number")
        if self.start_delay < 0:
            raise ValueError(f"Person.start_delay = {self.start_delay!r} s must be >= 0")
        for name, unit in (("close_time", "s"), ("grip_force", "N"), ("arm_stiffness", "N/m")):
            if getattr(self, name) <= 0:
                raise ValueError(f"Person.{name} = {getattr(self, name)!r} {unit} must be > 0")

    @classmethod
    def draw(cls, rng: np.random.Generator) -> Person:
        """Draw a person: rng is a numpy Generator (the episode's seed decides everything)."""
        return cls(
            height_offset=float(rng.normal(0.0, HEIGHT_OFFSET_STD)),
            lateral_offset=float(np.clip(rng.normal(0.0, LATERAL_OFFSET_STD), -2 * LATERAL_OFFSET_STD,
                                         2 * LATERAL_OFFSET_STD)),
            start_delay=float(rng.uniform(*START_DELAY_RANGE)),
            close_time=float(rng.uniform(*CLOSE_TIME_RANGE)),
            grip_force=float(rng.uniform(*GRIP_FORCE_RANGE)),
            arm_stiffness=float(rng.uniform(*ARM_STIFFNESS_RANGE)),
        )

    @classmethod
    def average(cls) -> Person:
        """The middle of :meth:`draw`'s variation: no aim error, and the mean start delay, closing time, grip and
        arm. Handing every episode to this person removes the person-to-person variation the learner meets."""
        return cls(
            height_offset=0.0,
            lateral_offset=0.0,
            start_delay=float(np.mean(START_DELAY_RANGE)),
            close_time=float(np.mean(CLOSE_TIME_RANGE)),
            grip_force=float(np.mean(GRIP_FORCE_RANGE)),
            arm_stiffness=float(np.mean(ARM_STIFFNESS_RANGE)),
        )


def smoothstep(x: float) -> float:
    """0 for x <= 0, 1 for x >= 1, a smooth cubic in between."""
    x = min(max(x, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


class Human:
    """The person's hand in a world.

    speed: the context s in m/s; bottle_grasp: (3,) m, where the person means to grasp (the bottle's lower
    half at the start); start_distance: m along -y from there; bottle_mass: kg (for the anticipatory lift);
    bottle_body: the bottle's PyBullet body, which the closed hand holds firmly (None: the hand only pinches it).
    """

    def __init__(
        self,
        world: World,
        speed: float,
        bottle_grasp: np.ndarray,
        start_distance: float,
        person: Person,
        bottle_mass: float,
        bottle_body: int | None = None,
    ):
        self.world = world
        self.bottle_body = bottle_body
        self.hold: int | None = None  # the firm grasp (a PyBullet constraint), once the person has closed the hand
        self.speed = float(speed)
        self.person = person
        self.bottle_mass = float(bottle_mass)
        start = np.asarray(bottle_grasp, dtype=float) + np.array(
            [person.lateral_offset, -start_distance, person.height_offset]
        )
        self.start = start
        self.body = world.load_urdf("human_hand.urdf", pos=start.tolist())
        c = world.client
        self.finger = 0
        skin = {} if SKIN_STIFFNESS is None else {"contactStiffness": SKIN_STIFFNESS, "contactDamping": SKIN_DAMPING}
        for link in (-1, 0):
            p.changeDynamics(
                self.body, link, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0, physicsClientId=c, **skin
            )
        p.setJointMotorControl2(self.body, self.finger, p.VELOCITY_CONTROL, force=0.0, physicsClientId=c)
        self.aim = start.copy()
        self.contact_time: float | None = None  # s, the palm's first touch
        self.grip_time: float | None = None  # s, the fingers' first touch: the grip builds from here
        self.contact_walk = 0.0
        self.walk = 0.0  # m walked along +y since the start
        self.frozen_aim: np.ndarray | None = None
        self.stiffness = person.arm_stiffness
        self.damping = 2.0 * 0.8 * np.sqrt(person.arm_stiffness * HAND_MASS)
        self.grip = 0.0
        self._last_grasp_y: float | None = None
        self._bottle_vy = 0.0  # m/s, the bottle's velocity along the walk as the person sees it

    def pose(self) -> tuple[tuple, tuple, tuple, tuple]:
        """Grasp-centre position (m), orientation (x, y, z, w), linear (m/s) and angular (rad/s) velocity."""
        c = self.world.client
        pos, orn = p.getBasePositionAndOrientation(self.body, physicsClientId=c)
        lin, ang = p.getBaseVelocity(self.body, physicsClientId=c)
        return pos, orn, lin, ang

    def _hold_bottle(self) -> int:
        """Close the hand around the bottle where it is now: a fixed constraint at the current relative pose."""
        c = self.world.client
        hand_pos, hand_orn = p.getBasePositionAndOrientation(self.body, physicsClientId=c)
        bottle_pos, bottle_orn = p.getBasePositionAndOrientation(self.bottle_body, physicsClientId=c)
        inv_pos, inv_orn = p.invertTransform(hand_pos, hand_orn)
        rel_pos, rel_orn = p.multiplyTransforms(inv_pos, inv_orn, bottle_pos, bottle_orn)
        return p.createConstraint(
            self.body, -1, self.bottle_body, -1, p.JOINT_FIXED, (0, 0, 0), rel_pos, (0, 0, 0), rel_orn,
            (0, 0, 0, 1), physicsClientId=c,
        )

    def reference(self, t: float, bottle_grasp, hand) -> tuple[tuple, tuple]:
        """The arm's reference position (x, y, z) in m and velocity (x, y, z) in m/s at time t (s).

        bottle_grasp: (3,) m, the point of the bottle the person aims at (used until the first touch).
        hand: (3,) m, where the hand is now: the person brakes on its distance to the bottle.
        """
        vz = 0.0
        if self.contact_time is None:
            vy = 0.0
            # The person watches the bottle: its velocity along the walk, smoothed over BOTTLE_WATCH_TIME.
            if self._last_grasp_y is not None:
                seen = (float(bottle_grasp[1]) - self._last_grasp_y) / self.world.time_step
                self._bottle_vy += min(1.0, self.world.time_step / BOTTLE_WATCH_TIME) * (seen - self._bottle_vy)
            self._last_grasp_y = float(bottle_grasp[1])
            if t > self.person.start_delay:
                ahead = bottle_grasp[1] - float(hand[1])
                closeness = min(max(ahead / SLOW_DISTANCE, 0.0), 1.0)
                # Braking: the closing speed on the bottle falls to CONTACT_FRACTION of s; a bottle coming
                # towards the hand (negative velocity) is met by a hand that slows down by as much, down to
                # standing still.
                closing = self.speed * (CONTACT_FRACTION + (1.0 - CONTACT_FRACTION) * closeness)
                vy = max(0.0, closing + (1.0 - closeness) * min(self._bottle_vy, 0.0))
                self.walk += vy * self.world.time_step
            walk = self.walk
            # The person corrects their aim at the bottle with a first-order lag (dt / time constant).
            gain = min(1.0, self.world.time_step / AIM_TIME_CONSTANT)
            self.aim[0] += gain * (bottle_grasp[0] + self.person.lateral_offset - self.aim[0])
            self.aim[2] += gain * (bottle_grasp[2] + self.person.height_offset - self.aim[2])
            x, z = float(self.aim[0]), float(self.aim[2])
        else:
            # After contact the hand speeds up smoothly from its contact speed to the take speed (at least the
            # walking speed), until the arm's reach is used up.
            since = t - self.contact_time
            slow = CONTACT_FRACTION * self.speed
            take = max(self.speed, TAKE_SPEED)
            ramp = min(since / 0.2, 1.0)
            vy = slow + (take - slow) * ramp
            walk = (
                self.contact_walk
                + slow * since
                + (take - slow) * (0.1 * ramp * ramp if since < 0.2 else since - 0.1)
            )
            if walk - self.contact_walk >= ARM_REACH:
                walk, vy = self.contact_walk + ARM_REACH, 0.0
            x, z = float(self.frozen_aim[0]), float(self.frozen_aim[2])
            if self.grip_time is not None:
                lift = (t - self.grip_time - 0.5 * self.person.close_time) / LIFT_TIME
                z += LIFT_HEIGHT * smoothstep(lift)
                if 0.0 < lift < 1.0:
                    vz = LIFT_HEIGHT * 6.0 * lift * (1.0 - lift) / LIFT_TIME
        return (x, float(self.start[1]) + walk, z), (0.0, vy, vz)

    def control(
        self, t: float, bottle_grasp, palm_touch: bool, finger_touch: bool = False, pose=None
    ) -> None:
        """Apply the arm's force and torque and the fingers' drive for the next control period.

        t: time in s; bottle_grasp: (3,) m, the bottle's lower-half point the person aims at; palm_touch and
        finger_touch: whether the palm / the fingers touch the bottle now (the first palm touch starts the
        closing, the first finger touch the grip); pose: this period's :meth:`pose` if the caller has it.
        """
        c = self.world.client
        if palm_touch and self.contact_time is None:
            self.contact_time = t
            self.contact_walk = self.walk
            self.frozen_aim = self.aim.copy()
        if finger_touch and self.contact_time is not None and self.grip_time is None:
            self.grip_time = t
        pos, orn, lin, ang = self.pose() if pose is None else pose
        ref, vel_ref = self.reference(t, bottle_grasp, pos)
        load = 0.0
        if self.grip_time is not None:
            since = t - self.grip_time
            ramp = smoothstep(since / self.person.close_time)
            self.grip = TOUCH_FORCE + (self.person.grip_force - TOUCH_FORCE) * ramp
            load = self.bottle_mass * GRAVITY * smoothstep((since - 0.5 * self.person.close_time) / LOAD_TIME)
            if self.bottle_body is not None:
                if self.hold is None and since >= HOLD_AFTER * self.person.close_time:
                    self.hold = self._hold_bottle()
                # What the closed hand can carry before the bottle slips in it: friction on both sides. Set while
                # the grip still builds; once it has, the limit stays.
                if self.hold is not None and since <= self.person.close_time + self.world.time_step:
                    p.changeConstraint(self.hold, maxForce=2.0 * GRASP_FRICTION * self.grip, physicsClientId=c)
        elif self.contact_time is not None:
            self.grip = TOUCH_FORCE
        k, d = self.stiffness, self.damping
        force = [k * (ref[i] - pos[i]) + d * (vel_ref[i] - lin[i]) for i in range(3)]
        force[2] += HAND_MASS * GRAVITY + load
        # The wrist keeps the hand upright: the rotation vector back to the identity, minus damping.
        qx, qy, qz, qw = orn
        if qw < 0.0:
            qx, qy, qz, qw = -qx, -qy, -qz, -qw
        sine = math.sqrt(qx * qx + qy * qy + qz * qz)
        scale = -2.0 * math.atan2(sine, qw) / sine if sine > 1e-12 else -2.0
        torque = [
            ROT_STIFFNESS * scale * qx - ROT_DAMPING * ang[0],
            ROT_STIFFNESS * scale * qy - ROT_DAMPING * ang[1],
            ROT_STIFFNESS * scale * qz - ROT_DAMPING * ang[2],
        ]
        p.applyExternalForce(self.body, -1, force, tuple(pos), p.WORLD_FRAME, physicsClientId=c)
        p.applyExternalTorque(self.body, -1, torque, p.WORLD_FRAME, physicsClientId=c)
        # The fingers close at a human speed with a force that can only grow as fast as the grip builds: a
        # velocity motor (solved implicitly, so stable at any step) whose force limit is the grip force.
        if self.contact_time is None:
            p.setJointMotorControl2(
                self.body,
                self.finger,
                p.VELOCITY_CONTROL,
                targetVelocity=-FINGER_SPEED,
                force=5.0,
                physicsClientId=c,
            )
        else:
            p.setJointMotorControl2(
                self.body,
                self.finger,
                p.VELOCITY_CONTROL,
                targetVelocity=FINGER_SPEED,
                force=max(self.grip, 1e-3),
                physicsClientId=c,
            )
