"""The same seed gives the same episode bit for bit; another seed gives another person."""

import dataclasses

import numpy as np

from handover_tutorial import params as PARAMS
from handover_tutorial.sim import run_episode

ARRAYS = (
    "time",
    "robot_hand_pos",
    "robot_hand_orn",
    "human_hand_pos",
    "bottle_pos",
    "bottle_orn",
    "wrist_force",
    "wrist_torque",
    "finger_command",
    "joint_positions",
    "finger_positions",
)


def test_same_seed_gives_bit_identical_episodes_in_one_process():
    first = run_episode(speed=0.8, seed=11)
    run_episode(speed=0.3, seed=5)  # something else in between must not leak into the next episode
    second = run_episode(speed=0.8, seed=11)
    for name in ARRAYS:
        a, b = getattr(first, name), getattr(second, name)
        assert a.shape == b.shape and np.array_equal(a, b), name
    assert dataclasses.asdict(first.metrics) == dataclasses.asdict(second.metrics)


def test_different_seeds_give_different_people_and_episodes():
    a = run_episode(speed=0.8, seed=11)
    b = run_episode(speed=0.8, seed=12)
    assert a.extra["person"] != b.extra["person"]
    n = min(a.time.shape[0], b.time.shape[0])
    assert not np.array_equal(a.human_hand_pos[:n], b.human_hand_pos[:n])


def test_one_bit_of_one_parameter_gives_another_episode():
    # Why the learning loop pins its linear algebra to one BLAS thread (learn/loop.py): the contact physics
    # amplifies a change in the last bit of ω, so bit-identical trials need bit-identical policies.
    omega = PARAMS.INITIAL_MEAN.copy()
    nudged = omega.copy()
    nudged[1] = np.nextafter(omega[1], np.inf)
    a = run_episode(omega, speed=0.5, seed=3)
    b = run_episode(nudged, speed=0.5, seed=3)
    n = min(len(a.time), len(b.time))
    assert np.abs(a.wrist_force[:n] - b.wrist_force[:n]).max() > 0.1  # N: not a rounding error any more
