"""One simulated handover: ``run_episode(params, speed, seed) -> Episode`` (chapter 4, "One handover").

The control loop runs at 200 Hz (``world.TIME_STEP``), each period three physics steps of 1/600 s. At every
period:

1. the robot reads its joints and wrist sensor once; the wrist reading becomes the interaction wrench (static
   hold subtracted, hand frame), low-passed at 15 Hz: its magnitude is F_h, the force the person exerts on the
   bottle (a pull counts as much as a lift), and F_l = W − F_h is the load the robot still carries;
2. the grip-release law (:class:`~handover_tutorial.sim.grip.FingerLaw`, slope m from ω) turns F_l into a
   finger command; the finger drive presses the bottle accordingly;
3. the tracker sees the person's hand at 30 Hz, the trajectory generator (d_min, d_max from ω) moves the
   impedance reference, and the impedance law (stiffnesses from ω) gives the arm's torques; once the wrist
   feels 20 N (``CONTACT_STOP``, more than the bottle's 15.1 N: the person has taken it and pulls) the
   reference brakes and stays, so the person's pull
   loads the arm's springs instead of dragging the reference along;
4. the person's arm, hand and grip act (:class:`~handover_tutorial.sim.human.Human`), and the world steps.

The robot lets go only through the physics: as the fingers open, the friction they can hold drops below what
the person pulls, and the bottle slides out. Outcomes: ``success`` (the robot let go and the person holds the
bottle), ``drop`` (nobody holds it), ``no_release`` (the person pulled for ``patience`` seconds and the robot
still holds on, or time ran out), ``unstable`` (non-finite or absurd velocities, or deep penetration: the
episode ends there and says so).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

import numpy as np

from handover_tutorial import params as skill

from .bullet import import_pybullet
from .grip import FingerLaw, LowPass
from .hand import HOLD_POSITION, counts_to_position
from .human import CONTACT_FRACTION, GRASP_BELOW_CENTRE, SLOW_DISTANCE, Human, Person
from .metrics import compute_metrics, premature_slip, samples_until_release
from .record import Episode
from .robot import HOME_POS, N_ARM
from .scene import BOTTLE_MASS, BOTTLE_WEIGHT, PAYLOAD_FADE, ArmControl, Scene, WristSensor, static_hold
from .trajectory import HandTracker, TrajectoryGenerator
from .world import TIME_STEP, World

p = import_pybullet()

#: Cut-off of the wrist force low-pass (Hz): removes the arm's own swing after a load change.
WRIST_CUTOFF = 15.0
#: Settling time of the static hold before the person appears (s), and the part of it averaged for the hold.
SETTLE_TIME = 0.2
#: Where each episode starts the robot's finger slide. A known defect, not yet mended (README, "A known defect of
#: the minimal grip"): this is where the finger drive aims at the hold, 7 mm past the bottle's face, and not the
#: face itself (``hand.CONTACT_POSITION``). PyBullet pushes finger and bottle apart in the first steps; a finger
#: slope of 0.1 counts/N or more takes that jolt, but the minimal grip (slope 0) lets the bottle slide about a
#: centimetre in the hand before the person arrives. Mending it moves the last bits of every episode, so every
#: quoted figure has to be measured again with it (``make figures``); tests/test_episode.py keeps the defect in
#: sight with a test that is expected to fail until then.
FINGER_START = HOLD_POSITION
HOLD_AVERAGE = 0.05
#: The person starts this far beyond d_max from the bottle (m), so the first frames see them outside d_max.
START_MARGIN = 0.05
#: Kinect-like tracker noise (m per axis) and the trajectory generator's limits.
TRACKER_NOISE = 0.005
MAX_SPEED = 0.5  # m/s
MAX_ACCEL = 1.0  # m/s²
MAX_REACH = 0.3  # m from home
#: How long (s) the bottle must stay free of the robot's fingers to count as released, and free of everybody
#: to count as dropped; how long the record goes on after a release (s).
RELEASE_CONFIRM = 0.05
DROP_CONFIRM = 0.1
AFTER_RELEASE = 0.25
#: How long (s) after the first touch the person keeps pulling before the handover counts as no release.
PATIENCE = 3.0
#: Limits beyond which the physics is declared unstable.
MAX_JOINT_SPEED = 20.0  # rad/s
MAX_BODY_SPEED = 10.0  # m/s
MAX_PENETRATION = 0.02  # m
UNSTABLE_CHECK = 5  # control periods between checks (25 ms: a blow-up is caught within a few samples)
#: The trajectory generator (and the 30 Hz tracker behind it) is updated every this many control periods
#: (100 Hz, still three updates per camera frame).
GENERATOR_EVERY = 2
#: Once the wrist feels this much interaction force (N, more than the bottle's 15.1 N weight: the person has
#: taken it and pulls), the trajectory generator stops following: the reference brakes and stays, and the arm holds the
#: handover point with its impedance. Extrapolating on would drag the reference along with the person's pull,
#: so the pull would load the arm's springs slowly and the fingers would open late (mid-speed handovers of
#: about 1 s instead of the real 0.4-0.6 s).
CONTACT_STOP = 20.0


def run_episode(
    params: Mapping[str, float] | np.ndarray | None = None,
    speed: float = 0.5,
    seed: int = 0,
    *,
    gui: bool = False,
    max_time: float | None = None,
    patience: float = PATIENCE,
    time_step: float = TIME_STEP,
    person: Person | None = None,
    contact_stop: float | None = CONTACT_STOP,
    firm_grasp: bool = True,
) -> Episode:
    """Simulate one handover and return its record.

    params: ω in the paper's units, a mapping by name or an array of 7 (None: the paper's initial mean);
        validated by :func:`handover_tutorial.params.validate` (ValueError naming the value and range).
    speed: the context s, the person's hand speed in m/s, in [0.1, 1.0].
    seed: decides the person's variation and the tracker noise; the same seed gives a bit-identical episode.
    gui: show the PyBullet GUI. max_time: cap on the simulated time in s (default: the person's approach time
        plus ``patience`` plus 1 s).
    patience: s the person pulls after the first touch before the episode counts as ``no_release``.
    time_step: control period in s, each split into three physics steps (the default, 5 ms, is the tested one;
        a coarse step shows how the physics fails).
    person: a :class:`~handover_tutorial.sim.human.Person` to use instead of the one the seed draws (the seed
        still decides the tracker noise), e.g. to show what a weak grip does.
    contact_stop: the wrist force in N at which the reference stops following the person (None: the
        generator extrapolates on for its full horizon, dragged along by the pull).
    firm_grasp: the person wraps the bottle once their hand has closed (see :mod:`.human`); False: they only
        pinch it between thumb and fingers, about which it can pivot and tip out (the drop of
        ``sim.fidelity.FAILURES["drop"]``).
    Returns an :class:`~handover_tutorial.sim.record.Episode` with all time series (T samples at 200 Hz, time
    0 when the person starts walking, after a 0.2 s settling of the static hold) and its metrics, computed on
    the record up to the release. ``extra`` holds: ``release_time``, ``contact_time`` (the person's palm
    touches the bottle) and ``grip_time`` (their fingers do) in s or None, ``tracker_mode`` (T,) of the
    trajectory generator, ``human_hand_orn`` (T, 4), ``human_force`` (T,) |F| in N, ``person`` (the drawn
    variation), ``time_step`` and ``settle_time`` in s, and ``unstable_reason`` (None unless the outcome is
    ``unstable``).
    """
    omega = skill.validate(params if params is not None else skill.INITIAL_MEAN)
    speed = skill.validate_speed(speed)
    patience = _positive("patience", patience, "s")
    max_time = None if max_time is None else _positive("max_time", max_time, "s")
    contact_stop = None if contact_stop is None else _positive("contact_stop", contact_stop, "N", "(or None)")
    time_step = _positive("time_step", time_step, "s")
    if person is not None and not isinstance(person, Person):
        raise ValueError(f"person = {person!r} must be a sim.human.Person (e.g. Person.average(), or one that "
                         "Person.draw(rng) gives) or None for the person the seed draws")
    for name, flag in (("gui", gui), ("firm_grasp", firm_grasp)):
        if not isinstance(flag, bool | np.bool_):  # bool("no") is True: a text would switch it on
            raise ValueError(f"{name} = {flag!r} must be True or False")
    seed_value = skill.validate_seed(seed)
    si = skill.to_si(omega)
    rng = np.random.default_rng(seed_value)
    drawn = Person.draw(rng)
    person = drawn if person is None else person
    tracker_rng = np.random.default_rng(rng.integers(2**63))
    with World(gui=gui, time_step=time_step) as world:
        return _simulate(
            world,
            omega,
            si,
            speed,
            seed_value,
            person,
            tracker_rng,
            max_time,
            float(patience),
            None if contact_stop is None else float(contact_stop),
            bool(firm_grasp),
        )


def _positive(name: str, value, unit: str, alternative: str = "") -> float:
    """A finite number > 0, else ValueError naming it (``unit`` for the message)."""
    number = skill.as_real(value)
    if number is None or not (math.isfinite(number) and number > 0):
        raise ValueError(f"{name} = {value!r} {unit} must be a finite number > 0 {alternative}".rstrip())
    return number


def _simulate(
    world: World, omega, si, speed, seed, person, tracker_rng, max_time, patience, contact_stop,
    firm_grasp,
):
    dt = world.time_step
    law = FingerLaw.calibrated(si["finger_slope"], weight=BOTTLE_WEIGHT)
    scene = Scene(world, visuals=world.gui)
    robot = scene.robot
    hold_counts = law.command(BOTTLE_WEIGHT)
    control = ArmControl(
        scene,
        (si["stiffness_x"], si["stiffness_y"], si["stiffness_z"]),
        si["stiffness_rot"],
        law.f_min,
        counts_to_position(hold_counts, law.f_min),
    )
    robot.reset(scene.q_home, [FINGER_START])

    # The static hold: settle, then learn what the wrist reads while nobody touches the bottle.
    readings = static_hold(scene, control, SETTLE_TIME, hold_counts)
    sensor = WristSensor()
    _, _, rot = robot.tcp_pose()
    sensor.calibrate(readings[-int(round(HOLD_AVERAGE / dt)) :], rot)
    t0 = world.t

    grasp_offset = np.array([0.0, 0.0, GRASP_BELOW_CENTRE])
    bottle_pos, _ = scene.bottle_pose()
    start_distance = si["d_max"] + START_MARGIN
    human = Human(
        world, speed, bottle_pos - grasp_offset, start_distance, person, BOTTLE_MASS,
        scene.bottle if firm_grasp else None,
    )
    scene.human = human
    tracker = HandTracker(rate_hz=30.0, noise_std=TRACKER_NOISE, rng=tracker_rng, start_time=0.0)
    generator = TrajectoryGenerator(
        HOME_POS,
        si["d_min"],
        si["d_max"],
        max_speed=MAX_SPEED,
        max_accel=MAX_ACCEL,
        target_offset=grasp_offset,
        max_reach=MAX_REACH,
    )
    wrist_filter = LowPass(WRIST_CUTOFF, dt, initial=np.zeros(6))

    # Walking in (the robot comes at most MAX_REACH towards the person) and braking before the touch.
    approach = (start_distance - MAX_REACH) / speed + SLOW_DISTANCE / (CONTACT_FRACTION * speed)
    t_end = max_time if max_time is not None else approach + patience + 1.0
    n_max = int(math.ceil(t_end / dt))
    rec = _Recorder()

    outcome = None
    release_time = None
    free_of_robot_since = None
    free_of_all_since = None
    touching_human = touching_robot = ()
    unstable = None
    counts = hold_counts
    ref_pos, ref_vel = HOME_POS.copy(), np.zeros(3)
    ox, oy, oz = grasp_offset.tolist()
    weight = BOTTLE_WEIGHT
    for i in range(n_max):
        t = i * dt
        # The control step uses the finger command and reference computed from the last period's sensing: a
        # one-period (5 ms) sensing delay, as on the real robot.
        q, dq, reading, tcp, orn, rot = control.step(ref_pos, ref_vel, counts)
        wrench = sensor.interaction(reading, rot)
        fx, fy, fz = wrist_filter(wrench)[:3].tolist()
        human_force = math.sqrt(fx * fx + fy * fy + fz * fz)  # F_h; the robot still carries F_l = W − F_h
        counts = law.command(weight - human_force)
        if contact_stop is not None and human_force > contact_stop and not generator.finished:
            generator.finish()
        pose = human.pose()
        hand_pos = pose[0]
        if i % GENERATOR_EVERY == 0:
            ref_pos, ref_vel = generator.update(t, tracker.observe(t, hand_pos), tcp - grasp_offset)
        else:
            ref_pos = ref_pos + ref_vel * dt  # between updates the reference moves on at its own velocity

        bottle_pos, bottle_orn = scene.bottle_pose()
        bx, by, bz = bottle_pos.tolist()
        touching_human = scene.contacts_with(human.body)
        # Before the person's first touch only a slipping grasp could end the hold: look every few periods.
        if human.contact_time is not None or i % UNSTABLE_CHECK == 0:
            touching_robot = scene.contacts_with(robot.body)
        palm = fingers = False
        for cp in touching_human:
            if cp[3] == -1:
                palm = True
            else:
                fingers = True
        human.control(t, (bx - ox, by - oy, bz - oz), palm, fingers, pose)
        if release_time is not None:
            control.payload = max(0.0, 1.0 - (t - release_time) / PAYLOAD_FADE)

        rec.add(t, tcp, orn, hand_pos, pose[1], bottle_pos, bottle_orn, wrench, counts, q, generator.mode)

        if i % UNSTABLE_CHECK == 0:
            unstable = _unstable(q, dq, pose[2], scene, touching_robot, touching_human)
            if unstable:
                outcome = "unstable"
                break
        if touching_robot:
            free_of_robot_since = None
        elif free_of_robot_since is None:
            free_of_robot_since = t
        if touching_robot or touching_human:
            free_of_all_since = None
        elif free_of_all_since is None:
            free_of_all_since = t
        if (
            release_time is None
            and free_of_robot_since is not None
            and t - free_of_robot_since >= RELEASE_CONFIRM
        ):
            release_time = free_of_robot_since
        if free_of_all_since is not None and t - free_of_all_since >= DROP_CONFIRM:
            outcome = "drop"
            break
        if release_time is not None and t - release_time >= AFTER_RELEASE:
            outcome = "success" if touching_human else "drop"
            break
        if release_time is None and human.contact_time is not None and t - human.contact_time >= patience:
            outcome = "no_release"
            break
        world.step()
    else:
        outcome = "no_release" if release_time is None else ("success" if touching_human else "drop")

    data = rec.arrays()
    force, torque = data["wrench"][:, :3], data["wrench"][:, 3:]
    if release_time is not None and release_time > data["time"][-1]:
        release_time = float(data["time"][-1])
    # The metrics see the record up to the release (the paper's records end when the handover is finished).
    end = samples_until_release(data["time"], release_time)
    metrics = compute_metrics(data["time"][:end], force[:end], torque[:end], release_time, outcome)
    episode = Episode(
        params=skill.as_dict(omega),
        speed=float(speed),
        seed=seed,
        metrics=metrics,
        time=data["time"],
        robot_hand_pos=data["tcp"],
        robot_hand_orn=data["orn"],
        human_hand_pos=data["human"],
        bottle_pos=data["bottle"],
        bottle_orn=data["bottle_orn"],
        wrist_force=force,
        wrist_torque=torque,
        finger_command=data["counts"],
        joint_positions=data["q"][:, :N_ARM],
        finger_positions=data["q"][:, N_ARM:],
        extra={
            "release_time": release_time,
            "contact_time": None if human.contact_time is None else float(human.contact_time),
            "grip_time": None if human.grip_time is None else float(human.grip_time),
            "tracker_mode": data["mode"],
            "human_hand_orn": data["human_orn"],
            "time_step": dt,
            "settle_time": t0,
            "person": person.__dict__.copy(),
            "human_force": np.linalg.norm(force, axis=1),
            "unstable_reason": unstable,
        },
    )
    if outcome != "unstable":  # an unstable record may not be finite
        episode.metrics = dataclasses.replace(metrics, premature_slip=premature_slip(episode))
    return episode


def _unstable(q, dq, hand_vel, scene: Scene, touching_robot, touching_human) -> str | None:
    """Has the physics blown up? The reason (non-finite state, absurd speed, deep penetration), or None."""
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(dq)) and np.all(np.isfinite(hand_vel))):
        return "non-finite state"
    if np.abs(dq[:N_ARM]).max() > MAX_JOINT_SPEED:
        return f"joint speed {np.abs(dq[:N_ARM]).max():.1f} rad/s > {MAX_JOINT_SPEED} rad/s"
    for name, vel in (("person's hand", np.asarray(hand_vel)), ("bottle", scene.bottle_velocity())):
        speed = float(np.linalg.norm(vel))
        if not speed <= MAX_BODY_SPEED:
            return f"{name} speed {speed:.1f} m/s > {MAX_BODY_SPEED} m/s"
    for cp in (*touching_robot, *touching_human):
        if cp[8] < -MAX_PENETRATION:
            return f"penetration {-cp[8] * 1000:.0f} mm > {MAX_PENETRATION * 1000:.0f} mm"
    return None


class _Recorder:
    """The time series of one episode, appended row by row (plain tuples: cheaper than numpy row writes)."""

    def __init__(self):
        self.rows = []
        self.q = []
        self.mode = []

    def add(self, t, tcp, orn, human, human_orn, bottle, bottle_orn, wrench, counts, q, mode) -> None:
        self.rows.append((t, *tcp, *orn, *human, *human_orn, *bottle, *bottle_orn, *wrench, counts))
        self.q.append(q)
        self.mode.append(mode)

    def arrays(self) -> dict:
        table = np.array(self.rows, dtype=float).reshape(len(self.rows), -1)
        out = {}
        start = 0
        for name, width in (
            ("time", 1),
            ("tcp", 3),
            ("orn", 4),
            ("human", 3),
            ("human_orn", 4),
            ("bottle", 3),
            ("bottle_orn", 4),
            ("wrench", 6),
            ("counts", 1),
        ):
            block = table[:, start : start + width]
            out[name] = block[:, 0].copy() if width == 1 else block.copy()
            start += width
        out["q"] = np.array(self.q, dtype=float)
        out["mode"] = np.array(self.mode)
        return out
