"""One simulated handover: every field of the record, the validation of inputs, and reported blow-ups."""

import dataclasses
import math
import re

import numpy as np
import pytest

from handover_tutorial import params
from handover_tutorial.sim import episode as episode_module
from handover_tutorial.sim import human, run_episode
from handover_tutorial.sim.episode import CONTACT_STOP
from handover_tutorial.sim.fidelity import FAILURES
from handover_tutorial.sim.grip import FingerLaw
from handover_tutorial.sim.hand import counts_to_position
from handover_tutorial.sim.human import SLOW_DISTANCE, Person
from handover_tutorial.sim.metrics import premature_slip
from handover_tutorial.sim.record import OUTCOMES, Episode
from handover_tutorial.sim.scene import BOTTLE_WEIGHT, ArmControl, Scene, static_hold
from handover_tutorial.sim.world import World


@pytest.fixture(scope="module")
def episodes():
    return [run_episode(speed=s, seed=3) for s in (0.1, 0.55, 1.0)]


def test_episodes_across_contexts_fill_every_field_consistently(episodes):
    for ep in episodes:
        assert isinstance(ep, Episode)
        n = ep.time.shape[0]
        assert n > 100 and np.all(np.diff(ep.time) > 0)
        for name, width in (
            ("robot_hand_pos", 3),
            ("robot_hand_orn", 4),
            ("human_hand_pos", 3),
            ("bottle_pos", 3),
            ("bottle_orn", 4),
            ("wrist_force", 3),
            ("wrist_torque", 3),
            ("joint_positions", 7),
            ("finger_positions", 1),
        ):
            value = getattr(ep, name)
            assert value.shape == (n, width), name
            assert np.all(np.isfinite(value)), name
        assert ep.finger_command.shape == (n,)
        assert np.all((ep.finger_command >= 0) & (ep.finger_command <= 255))
        np.testing.assert_allclose(np.linalg.norm(ep.robot_hand_orn, axis=1), 1.0, atol=1e-6)
        assert ep.params == params.as_dict(params.INITIAL_MEAN)
        assert ep.outcome in OUTCOMES
        assert ep.metrics.peak_force > 0
        # The static hold is subtracted: nothing touches the bottle at the start, so the force starts near 0.
        assert np.linalg.norm(ep.wrist_force[0]) < 1.0


def test_the_person_walks_in_along_the_hand_frames_x_at_the_context_speed(episodes):
    for ep in episodes:
        contact = ep.extra["contact_time"]
        assert contact is not None and contact > 0.1
        before = ep.time < contact - 0.05
        late = before & (ep.time > ep.extra["person"]["start_delay"] + 0.1)
        # Walking, not yet braking: the hand is more than the braking distance away from the bottle.
        walking = late & (ep.bottle_pos[:, 1] - ep.human_hand_pos[:, 1] > SLOW_DISTANCE + 0.02)
        vel = np.gradient(ep.human_hand_pos[walking], ep.time[walking], axis=0)
        # Walking along world +y, which is the hand frame's -x (the person comes from +x of the hand frame).
        np.testing.assert_allclose(np.median(vel[:, 1]), ep.speed, rtol=0.1)
        assert ep.human_hand_pos[0, 1] < ep.bottle_pos[0, 1] - params.to_si(params.INITIAL_MEAN)["d_max"]


def test_a_successful_episode_ends_with_the_person_holding_the_bottle_away_from_the_robot(episodes):
    ep = next(e for e in episodes if e.outcome == "success")
    release = ep.extra["release_time"]
    assert release is not None and ep.time[-1] >= release
    # After the release the bottle moves with the person's hand, not with the robot's.
    gap_person = np.linalg.norm(ep.bottle_pos[-1] - ep.human_hand_pos[-1])
    gap_robot = np.linalg.norm(ep.bottle_pos[-1] - ep.robot_hand_pos[-1])
    assert gap_person < 0.15 < gap_robot
    # Timed from the first |F| > 5 N, which comes after the person's first touch (give or take a sample).
    assert 0.0 < ep.metrics.handover_time < release - ep.extra["contact_time"] + 0.05


@pytest.mark.parametrize(
    ("kwargs", "value"),
    [
        ({"speed": 1.5}, "1.5"),
        ({"params": {"stiffness_x": -10.0}}, "-10"),
        ({"params": {"d_min": 400.0, "d_max": 300.0}}, "400"),
        ({"params": {"stiffness_q": 1.0}}, "stiffness_q"),
        ({"params": np.ones(5)}, r"7 values .*got shape \(5,\)"),
        ({"contact_stop": -1.0}, "contact_stop = -1"),
        ({"seed": -1}, "seed = -1 must be an integer >= 0"),
        ({"seed": 0.5}, "seed = 0.5 must be an integer >= 0"),
        ({"patience": "3"}, "patience = '3' s must be a finite number > 0"),
        ({"time_step": "x"}, "time_step = 'x' s must be a finite number > 0"),
        ({"speed": None}, "speed = None is not a number"),
        ({"person": "average"}, "person = 'average' must be a sim.human.Person"),
        ({"firm_grasp": "no"}, "firm_grasp = 'no' must be True or False"),  # bool("no") would be True
        ({"gui": "False"}, "gui = 'False' must be True or False"),
    ],
)
def test_bad_inputs_raise_value_error_naming_the_value(kwargs, value):
    with pytest.raises(ValueError, match=value):
        run_episode(**kwargs)


@pytest.mark.xfail(strict=True, reason="known defect: episodes start the finger slide 7 mm inside the bottle "
                   "(sim.episode.FINGER_START); mending it moves every figure, see the README")
def test_the_minimal_grip_holds_the_bottle_still_from_the_episodes_start():
    # An episode's start: the hold command of the minimal grip (slope 0) with the finger where episodes put it.
    # The bottle should stay where it is in the hand until the person comes, as it does for any slope from 0.1.
    law = FingerLaw.calibrated(0.0, weight=BOTTLE_WEIGHT)
    counts = law.command(BOTTLE_WEIGHT)
    with World() as world:
        scene = Scene(world, visuals=False)
        control = ArmControl(scene, (275.0, 450.0, 275.0), 2.75, law.f_min, counts_to_position(counts, law.f_min))
        scene.robot.reset(scene.q_home, [episode_module.FINGER_START])
        start = scene.bottle_pose()[0] - scene.robot.kinematics()[0]
        static_hold(scene, control, 0.35, counts)
        moved = np.linalg.norm(scene.bottle_pose()[0] - scene.robot.kinematics()[0] - start)
    assert moved < 1e-3, f"the bottle moved {moved * 1000:.1f} mm in the hand"


@pytest.mark.parametrize("seed", [3, 4])
def test_once_the_wrist_feels_the_person_the_arm_holds_its_ground_and_releases_sooner(seed):
    held = run_episode(speed=0.55, seed=seed)
    dragged = run_episode(speed=0.55, seed=seed, contact_stop=None)
    above = np.linalg.norm(held.wrist_force, axis=1) > CONTACT_STOP
    # Sustained for 25 ms (5 periods): a contact transient of a step or two is not a felt pull.
    felt = np.convolve(above, np.ones(5), mode="full")[4:] == 5
    first = int(np.argmax(felt))
    # The stop acts on the low-passed force (15 Hz): within a few periods of the raw force's crossing.
    later = np.searchsorted(held.time, held.time[first] + 0.05)
    assert felt.any() and set(held.extra["tracker_mode"][later:]) == {"hold"}

    def travel_along_the_walk(ep):  # how far the robot hand went along world +y until the release
        end = np.searchsorted(ep.time, ep.extra["release_time"])
        return ep.robot_hand_pos[end, 1] - ep.robot_hand_pos[first, 1]

    assert held.outcome == dragged.outcome == "success"
    assert travel_along_the_walk(held) < travel_along_the_walk(dragged) - 0.02
    assert held.metrics.handover_time < dragged.metrics.handover_time


def test_a_blow_up_is_reported_as_unstable_and_does_not_raise():
    # Very stiff gains with a 20 ms control period (physics at 150 Hz) are far too coarse for the arm.
    case = FAILURES["unstable"]
    for seed in case["seeds"]:
        ep = run_episode(case["params"], speed=case["speed"], seed=seed, **case["run"])
        assert ep.outcome == "unstable"
        assert ep.extra["unstable_reason"]
        assert ep.time.shape[0] == ep.wrist_force.shape[0]
        assert ep.metrics.outcome == "unstable"


def test_replay_frames_show_the_recorded_motion_and_save_as_a_gif(episodes, tmp_path):
    from PIL import Image

    from handover_tutorial.sim.render import render_frames, save_gif

    ep = episodes[-1]
    frames = render_frames(ep, width=64, height=48, fps=4)
    assert len(frames) == int(np.floor(ep.duration * 4 + 1e-9)) + 1
    assert all(f.shape == (48, 64, 3) and f.dtype == np.uint8 for f in frames)
    assert not np.array_equal(frames[0], frames[-1])  # the person and the bottle have moved
    path = save_gif(frames, tmp_path / "episode.gif", fps=4)
    with Image.open(path) as gif:
        assert gif.n_frames == len(frames)
    with pytest.raises(ValueError, match="width = 8"):
        render_frames(ep, width=8, height=48)
    # A GIF that cannot be written leaves the earlier one as it was and no part file behind.
    before = path.read_bytes()
    with pytest.raises(ValueError, match="frame 1"):
        save_gif([frames[0], frames[0][:10]], path, fps=4)
    assert path.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["episode.gif"]
    with pytest.raises(ValueError, match=re.escape("in (0, 50]")):
        save_gif(frames, path, fps=90)


@pytest.mark.parametrize("speed", [0.7, 1.0])
def test_a_fast_hand_lands_on_the_bottle_without_an_impact(speed):
    # A person who braked on the reference of their compliant arm struck the bottle in these episodes, and the
    # 50 Hz log read 960-1250 N/s. Braking on the hand's own distance keeps them near the real 116-412 N/s.
    rates = [run_episode(None, speed, seed=seed).metrics.peak_force_rate for seed in range(5, 11)]
    assert max(rates) < 600.0, rates


def test_the_persons_skin_softens_the_touch_of_a_fast_hand(monkeypatch):
    # A rigid box for a hand strikes the bottle with short spikes; the skin's compliance (sim/human.py) lands the
    # same fast handovers with a gentler rise of the force, as a real hand does.
    def mean_peak_rate():
        return np.mean([run_episode(None, 1.0, seed=seed).metrics.peak_force_rate for seed in range(5, 11)])

    skin = mean_peak_rate()
    monkeypatch.setattr(human, "SKIN_STIFFNESS", None)
    rigid = mean_peak_rate()
    assert skin < 0.9 * rigid, (skin, rigid)


def test_a_person_who_aims_off_centre_still_takes_the_bottle_with_a_firm_grasp():
    # Aimed 6 mm off the bottle's axis, away from the robot: pinched between thumb and fingers only, the
    # bottle pivots in the person's hand and tips out under their own pull, and the handover never ends.
    # Wrapped by the closing hand, it comes along.
    firm, pinched = [], []
    for seed in (6, 11, 12):
        person = dataclasses.replace(Person.draw(np.random.default_rng(seed)), lateral_offset=0.006)
        firm.append(run_episode(None, 0.55, seed=seed, person=person).outcome)
        pinched.append(run_episode(None, 0.55, seed=seed, person=person, firm_grasp=False).outcome)
    assert firm == ["success"] * 3
    assert pinched.count("no_release") >= 2, pinched


def test_a_minimal_grip_lets_the_bottle_slide_through_the_fingers_before_a_fast_persons_grip_has_built():
    # What the rater does not see (README, "What a gentle finger law does to the bottle"): with slope 0 the
    # fingers keep the minimal grip, and a fast person's palm, closing fingers and first pull move the bottle
    # centimetres through them before the person's own grip has built; the paper's initial slope holds it.
    omega = params.INITIAL_MEAN.copy()
    initial = premature_slip(run_episode(omega, speed=0.9, seed=3))
    omega[params.NAMES.index("finger_slope")] = 0.0
    minimal = premature_slip(run_episode(omega, speed=0.9, seed=3))
    assert minimal > 0.03 and initial < 0.005, (minimal, initial)


def test_the_average_person_is_the_middle_of_the_people_the_seeds_draw():
    people = [Person.draw(np.random.default_rng(seed)) for seed in range(4000)]
    average = Person.average()
    for field in dataclasses.fields(Person):
        values = np.array([getattr(p, field.name) for p in people])
        standard_error = values.std() / np.sqrt(len(values))
        assert abs(values.mean() - getattr(average, field.name)) < 4 * standard_error, field.name


@pytest.mark.parametrize(("field", "value", "words"), [
    ("grip_force", math.nan, "Person.grip_force = nan must be a finite number"),
    ("arm_stiffness", -400.0, "Person.arm_stiffness = -400.0 N/m must be > 0"),
    ("close_time", 0.0, "Person.close_time = 0.0 s must be > 0"),
    ("start_delay", -0.1, "Person.start_delay = -0.1 s must be >= 0"),
    ("height_offset", "high", "Person.height_offset = 'high' must be a finite number"),
])
def test_a_person_of_ones_own_making_is_checked(field, value, words):
    with pytest.raises(ValueError, match=re.escape(words)):
        dataclasses.replace(Person.average(), **{field: value})
