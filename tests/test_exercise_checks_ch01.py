"""The checks of chapter 1's exercises pass right answers and name the mistake in wrong ones."""

from __future__ import annotations

import math
import types

import numpy as np
import pytest

from handover_tutorial.exercises import ch01
from handover_tutorial.sim import kinematics


def rot(axis, angle):
    c, s = math.cos(angle), math.sin(angle)
    return {"x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]), "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
            "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])}[axis]


def about(axis, q):
    k = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    cross = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(q) * cross + (1 - np.cos(q)) * cross @ cross


def pose(rotation, translation):
    t = np.eye(4)
    t[:3, :3], t[:3, 3] = rotation, translation
    return t


def joint_transform(xyz, rpy, axis, q):
    # Chapter 1's solution.
    roll, pitch, yaw = rpy
    return pose(rot("z", yaw) @ rot("y", pitch) @ rot("x", roll) @ about(axis, q), xyz)


def with_scipy(xyz, rpy, axis, q):
    # Right too: scipy's extrinsic "xyz" Euler angles are URDF's rpy.
    from scipy.spatial.transform import Rotation
    turn = Rotation.from_rotvec(q * np.asarray(axis) / np.linalg.norm(axis))
    return pose((Rotation.from_euler("xyz", rpy) * turn).as_matrix(), xyz)


def forward_kinematics(joints, q, base_position):
    transform = pose(np.eye(3), base_position)
    for joint, angle in zip(joints, q, strict=True):
        transform = transform @ joint_transform(joint.xyz, joint.rpy, joint.axis, angle)
    return transform


def position_jacobian(joints, q, base_position):
    frames = kinematics.link_frames(joints, q, base_position)
    p = frames[-1][:3, 3]
    return np.array([np.cross(f[:3, :3] @ j.axis, p - f[:3, 3]) for j, f in zip(joints, frames, strict=True)]).T


def by_differences(joints, q, base_position):
    # Right too: central differences of the forward kinematics (error ~1e-12 at this step).
    return kinematics.jacobian_by_differences(lambda x: forward_kinematics(joints, x, base_position)[:3, 3], q)


def test_right_answers_pass():
    for seed in (None, 4, 11):
        ch01.check_joint_transform(joint_transform, seed=seed)
        ch01.check_joint_transform(with_scipy, seed=seed)
        ch01.check_forward_kinematics(forward_kinematics, seed=seed)
        ch01.check_position_jacobian(position_jacobian, seed=seed)
        ch01.check_position_jacobian(by_differences, seed=seed)


def test_the_checks_find_the_function_in_the_callers_namespace():
    ch01.check_joint_transform()  # looks joint_transform up in this module's globals


TRANSFORM_MISTAKES = {
    "rpy in the wrong order": (lambda xyz, rpy, axis, q: pose(
        rot("x", rpy[0]) @ rot("y", rpy[1]) @ rot("z", rpy[2]) @ about(axis, q), xyz), "wrong order.*Rz\\(yaw\\)"),
    "motion before the origin": (lambda xyz, rpy, axis, q: pose(about(axis, q), np.zeros(3)) @ pose(
        kinematics.rpy_matrix(rpy), xyz), "turns before the origin"),
    "axis in the parent frame": (lambda xyz, rpy, axis, q: pose(
        about(axis, q) @ kinematics.rpy_matrix(rpy), xyz), "axis is taken in the parent's frame"),
    "translation turned": (lambda xyz, rpy, axis, q: pose(
        kinematics.rpy_matrix(rpy) @ about(axis, q), kinematics.rpy_matrix(rpy) @ np.asarray(xyz)),
        "translation is turned by its rpy"),
    "minus q": (lambda xyz, rpy, axis, q: joint_transform(xyz, rpy, axis, -q), "turns by −q"),
    "always about z": (lambda xyz, rpy, axis, q: joint_transform(xyz, rpy, (0, 0, 1), q), "about the z axis"),
    "last row": (lambda xyz, rpy, axis, q: joint_transform(xyz, rpy, axis, q) * np.array([1, 1, 1, 0])[:, None],
                 "last row of a homogeneous transform"),
    "transposed": (lambda xyz, rpy, axis, q: joint_transform(xyz, rpy, axis, q).T, "transpose of the answer"),
    "a 3 x 3 rotation": (lambda xyz, rpy, axis, q: joint_transform(xyz, rpy, axis, q)[:3, :3],
                         "expected shape \\(4, 4\\), got shape \\(3, 3\\)"),
    "degrees": (lambda xyz, rpy, axis, q: joint_transform(xyz, np.degrees(rpy), axis, q), "the transform"),
}


@pytest.mark.parametrize("name", list(TRANSFORM_MISTAKES))
def test_joint_transform_mistakes_are_named(name):
    wrong, message = TRANSFORM_MISTAKES[name]
    with pytest.raises(AssertionError, match=message):
        ch01.check_joint_transform(wrong)


def test_a_missing_return_and_an_unfinished_function_are_named():
    with pytest.raises(AssertionError, match="returned None"):
        ch01.check_joint_transform(lambda xyz, rpy, axis, q: None)

    def joint_transform(xyz, rpy, axis, q):
        raise NotImplementedError

    with pytest.raises(AssertionError, match="not implemented yet"):
        ch01.check_joint_transform(joint_transform)


def _reversed_product(joints, q, base_position):
    transform = pose(np.eye(3), base_position)
    for joint, angle in reversed(list(zip(joints, q, strict=True))):
        transform = transform @ joint_transform(joint.xyz, joint.rpy, joint.axis, angle)
    return transform


FK_MISTAKES = {
    "no base": (lambda joints, q, base: forward_kinematics(joints, q, np.zeros(3)), "base position is left out"),
    "reversed product": (_reversed_product, "multiplied in the wrong order"),
    "one joint short": (lambda joints, q, base: forward_kinematics(joints[:-1], q[:-1], base),
                        "last link's parent"),
    "left product": (lambda joints, q, base: _left_product(joints, q, base), "multiplies the pose from the left"),
}


def _left_product(joints, q, base_position):
    transform = pose(np.eye(3), base_position)
    for joint, angle in zip(joints, q, strict=True):
        transform = joint_transform(joint.xyz, joint.rpy, joint.axis, angle) @ transform
    return transform


def in_degrees(joints, q, base_position):
    transform = pose(np.eye(3), base_position)
    for joint, angle in zip(joints, q, strict=True):
        transform = transform @ joint_transform(joint.xyz, joint.rpy, joint.axis, np.degrees(angle))
    return transform


def test_a_chain_that_is_wrong_otherwise_is_told_where_to_look():
    """A student's chain that calls joint_transform runs with the package's: the message says that the mistake
    is in the chain. One that does its own maths inline is not told so."""
    with pytest.raises(AssertionError, match="mm away from where PyBullet puts it.*in the chain itself"):
        ch01.check_forward_kinematics(in_degrees)

    def inline(joints, q, base_position):
        transform = pose(np.eye(3), base_position)
        for joint, angle in zip(joints, q, strict=True):
            roll, pitch, yaw = joint.rpy
            transform = transform @ pose(rot("z", yaw) @ rot("y", pitch) @ rot("x", roll) @ about(joint.axis, -angle),
                                         joint.xyz)
        return transform

    with pytest.raises(AssertionError, match="mm away from where PyBullet puts it") as caught:
        ch01.check_forward_kinematics(inline)
    assert "in place of yours" not in str(caught.value)


@pytest.mark.parametrize("name", list(FK_MISTAKES))
def test_forward_kinematics_mistakes_are_named(name):
    wrong, message = FK_MISTAKES[name]
    with pytest.raises(AssertionError, match=message):
        ch01.check_forward_kinematics(wrong)


def test_a_mistake_in_exercise_1_costs_exercise_2_nothing():
    """The student's forward_kinematics calls their joint_transform by name; while it is checked, the package's
    stands in, and the student's is back afterwards."""
    wrong = TRANSFORM_MISTAKES["minus q"][0]
    notebook = {**globals(), "joint_transform": wrong}
    students = types.FunctionType(forward_kinematics.__code__, notebook)
    ch01.check_forward_kinematics(students)
    assert notebook["joint_transform"] is wrong
    with pytest.raises(AssertionError, match="turns by −q"):
        ch01.check_joint_transform(notebook["joint_transform"])


def _frames(joints, q, base):
    return kinematics.link_frames(joints, q, base)


def _columns(joints, q, base, column):
    frames = _frames(joints, q, base)
    parents = [kinematics.base_transform(base), *frames[:-1]]
    p = frames[-1][:3, 3]
    return np.column_stack([column(j, f, parent, p) for j, f, parent in zip(joints, frames, parents, strict=True)])


JACOBIAN_MISTAKES = {
    "sign": (lambda joints, q, base: -position_jacobian(joints, q, base), "wrong sign"),
    "z axis": (lambda joints, q, base: _columns(joints, q, base, lambda j, f, parent, p: np.cross(
        f[:3, 2], p - f[:3, 3])), "their frame's z axis"),
    "parent's rotation": (lambda joints, q, base: _columns(joints, q, base, lambda j, f, parent, p: np.cross(
        parent[:3, :3] @ j.axis, p - f[:3, 3])), "parent link's rotation"),
    "both from the parent (textbook DH)": (lambda joints, q, base: _columns(joints, q, base, lambda j, f, parent, p:
                                            np.cross(parent[:3, :3] @ j.axis, p - parent[:3, 3])),
                                            "Denavit–Hartenberg"),
    "parent's origin": (lambda joints, q, base: _columns(joints, q, base, lambda j, f, parent, p: np.cross(
        f[:3, :3] @ j.axis, p - parent[:3, 3])), "through its parent link's origin"),
    "axis not turned": (lambda joints, q, base: _columns(joints, q, base, lambda j, f, parent, p: np.cross(
        np.asarray(j.axis), p - f[:3, 3])), "taken as it is, as if it were given in the world frame"),
    "transposed": (lambda joints, q, base: position_jacobian(joints, q, base).T, "one row per coordinate"),
    "with the rotation's rows": (lambda joints, q, base: np.vstack([
        position_jacobian(joints, q, base), np.zeros((3, len(joints)))]), "Only the position's rows"),
    "forward differences, large step": (lambda joints, q, base: np.column_stack([
        (forward_kinematics(joints, q + 1e-3 * np.eye(len(q))[i], base)[:3, 3]
         - forward_kinematics(joints, q, base)[:3, 3]) / 1e-3 for i in range(len(q))]), "the Jacobian \\(m/rad\\)"),
}


@pytest.mark.parametrize("name", list(JACOBIAN_MISTAKES))
def test_position_jacobian_mistakes_are_named(name):
    wrong, message = JACOBIAN_MISTAKES[name]
    with pytest.raises(AssertionError, match=message):
        ch01.check_position_jacobian(wrong)


def test_the_checks_give_the_same_verdict_on_every_run():
    messages = []
    for _ in range(2):
        with pytest.raises(AssertionError) as caught:
            ch01.check_forward_kinematics(in_degrees)
        messages.append(str(caught.value))
    assert messages[0] == messages[1]


def test_a_jacobian_built_on_a_wrong_forward_kinematics_gets_the_packages_in_its_place():
    # Exercise 2 wrong (each transform multiplied from the left), exercise 3 by central differences of it: while
    # exercise 3's check runs, the package's forward_kinematics stands in, so the Jacobian passes; afterwards the
    # notebook's own function is back.
    namespace = {"np": np, "kinematics": kinematics}
    exec(
        "def forward_kinematics(joints, q, base_position):\n"
        "    pose = np.eye(4)\n"
        "    pose[:3, 3] = base_position\n"
        "    for joint, angle in zip(joints, q):\n"
        "        pose = kinematics.joint_transform(joint.xyz, joint.rpy, joint.axis, angle) @ pose\n"
        "    return pose\n"
        "def position_jacobian(joints, q, base_position):\n"
        "    return kinematics.jacobian_by_differences(\n"
        "        lambda x: forward_kinematics(joints, x, base_position)[:3, 3], q)\n",
        namespace,
    )
    own = namespace["forward_kinematics"]
    with pytest.raises(AssertionError, match="multiplies the pose from the left"):
        ch01.check_forward_kinematics(own)
    ch01.check_position_jacobian(namespace["position_jacobian"])
    assert namespace["forward_kinematics"] is own
