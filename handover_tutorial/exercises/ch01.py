"""Checks for the exercises of chapter 1 (PyBullet and the iiwa): a joint's transform, forward kinematics and
the position Jacobian, read from a URDF.

The student's ``joint_transform`` is compared with :func:`handover_tutorial.sim.kinematics.joint_transform` on
joints drawn here. ``forward_kinematics`` and ``position_jacobian`` are compared with PyBullet itself: the iiwa of
``pybullet_data`` and serial arms with joints at random angles about random axes, written to a URDF, loaded into
a PyBullet world at random joint angles and asked ``getLinkState`` and ``calculateJacobian``.
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from handover_tutorial.exercises.common import (
    assert_close,
    assert_shape,
    call_student,
    check,
    check_rng,
    in_place_of,
    lookup,
    passed,
)
from handover_tutorial.sim import bullet, kinematics
from handover_tutorial.sim.kinematics import Joint

#: How far an answer may be from the exact one (m, m/rad, and entries of a rotation matrix): loose enough for
#: any correct way to compute it, tight enough for every mistake the checks name (off by 1e-4 or more).
_TOLERANCE = 1e-6
#: How far PyBullet's link poses may be from the URDF's exact numbers. ``getLinkState`` gives them to within a
#: few 1e-7 (at most 3.5e-7 over the checks' arms with 30 seeds); its ``calculateJacobian`` to within 1e-15.
_PYBULLET_TOLERANCE = 1e-5
#: The package's functions that do an exercise's whole job: a student's function that calls one is refused.
_ANSWERS = {
    "joint_transform": (kinematics.joint_transform, kinematics.link_frames, kinematics.forward_kinematics),
    "forward_kinematics": (kinematics.forward_kinematics, kinematics.link_frames),
    # (kinematics.jacobian_by_differences is a tool like scipy's: it differentiates the function it is given.)
    "position_jacobian": (kinematics.position_jacobian,),
}


def _unit(rng: np.random.Generator) -> tuple[float, float, float]:
    v = rng.normal(size=3)
    return tuple(float(x) for x in v / np.linalg.norm(v))


def _random_joint(rng: np.random.Generator, name: str = "j", parent: str = "a", child: str = "b") -> Joint:
    """A revolute joint with an origin of up to 0.3 m, any rpy and an axis in any direction."""
    return Joint(name=name, kind="revolute", parent=parent, child=child,
                 xyz=tuple(float(x) for x in rng.uniform(-0.3, 0.3, 3)),
                 rpy=tuple(float(x) for x in rng.uniform(-math.pi, math.pi, 3)),
                 axis=_unit(rng), lower=-2.9, upper=2.9)


def _random_chain(rng: np.random.Generator, n: int) -> list[Joint]:
    return [_random_joint(rng, f"joint_{i + 1}", f"link_{i}", f"link_{i + 1}") for i in range(n)]


def _urdf_text(chain: list[Joint]) -> str:
    """A URDF of the serial chain, with a small mass on every link (PyBullet needs one to move a link)."""
    def link(name: str) -> str:
        return (f'<link name="{name}"><inertial><mass value="0.5"/><inertia ixx="0.01" ixy="0" ixz="0" '
                f'iyy="0.01" iyz="0" izz="0.01"/></inertial></link>')

    def numbers(values) -> str:
        return " ".join(repr(float(v)) for v in values)

    parts = ['<?xml version="1.0"?>', '<robot name="chain">', link(chain[0].parent)]
    for joint in chain:
        parts.append(link(joint.child))
        parts.append(
            f'<joint name="{joint.name}" type="{joint.kind}"><parent link="{joint.parent}"/>'
            f'<child link="{joint.child}"/><origin xyz="{numbers(joint.xyz)}" rpy="{numbers(joint.rpy)}"/>'
            f'<axis xyz="{numbers(joint.axis)}"/>'
            f'<limit lower="{joint.lower}" upper="{joint.upper}" effort="100" velocity="10"/></joint>')
    parts.append("</robot>")
    return "\n".join(parts)


def _iiwa() -> tuple[Path, list[Joint]]:
    path = bullet.pybullet_data_path() / "kuka_iiwa" / "model.urdf"
    return path, kinematics.urdf_chain(path)


def _cases(seed: int | None, offset: int) -> list[tuple[str, Path | str, list[Joint], np.ndarray, np.ndarray]]:
    """(label, URDF file or text, chain, q, base position): the iiwa at three postures, two random arms."""
    rng = check_rng(seed, offset)
    path, chain = _iiwa()
    cases = []
    for k in range(3):
        q = rng.uniform([j.lower for j in chain], [j.upper for j in chain])
        base = np.array([0.0, 0.0, 0.5]) if k == 0 else rng.uniform(-1.0, 1.0, 3)
        cases.append((f"the iiwa at posture {k + 1}", path, chain, q, base))
    for k in range(2):
        arm = _random_chain(rng, 5)
        q = rng.uniform(-2.5, 2.5, len(arm))
        cases.append((f"random arm {k + 1} (5 joints, axes and rpy at random)", _urdf_text(arm), arm, q,
                      rng.uniform(-1.0, 1.0, 3)))
    return cases


def pybullet_kinematics(urdf: Path | str, q: np.ndarray, base_position: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """What PyBullet says of the last link of a serial arm at joint coordinates q (one per moving joint): its
    frame's pose (4, 4) in the world (``getLinkState``) and the Jacobian (3, n) of that frame's origin
    (``calculateJacobian``, one column per moving joint).

    urdf: a URDF file, or its text (written to a temporary file for loading). The arm's base is fixed at
    base_position with no rotation.
    """
    from handover_tutorial.sim.world import World

    p = bullet.import_pybullet()
    # Inside a graded cell any line PyBullet wrote on stderr (a warning about a URDF) would cost the points.
    with tempfile.TemporaryDirectory() as folder, bullet.silenced():
        if isinstance(urdf, str):
            file = Path(folder) / "chain.urdf"
            file.write_text(urdf, encoding="utf-8")
        else:
            file = Path(urdf)
        with World() as world:
            c = world.client
            body = p.loadURDF(str(file), basePosition=[float(v) for v in base_position], useFixedBase=True,
                              flags=p.URDF_IGNORE_VISUAL_SHAPES, physicsClientId=c)
            n = p.getNumJoints(body, physicsClientId=c)
            moving = [j for j in range(n) if p.getJointInfo(body, j, physicsClientId=c)[2] != p.JOINT_FIXED]
            if len(q) != len(moving):
                raise ValueError(f"q has {len(q)} values; the arm has {len(moving)} moving joints")
            for j, value in zip(moving, q, strict=True):
                p.resetJointState(body, j, float(value), 0.0, physicsClientId=c)
            state = p.getLinkState(body, n - 1, computeForwardKinematics=1, physicsClientId=c)
            pose = np.eye(4)
            pose[:3, :3] = np.asarray(p.getMatrixFromQuaternion(state[5])).reshape(3, 3)
            pose[:3, 3] = state[4]
            # localPosition is in the link's URDF frame: its origin is (0, 0, 0). The joint arrays run over the
            # moving joints only.
            zeros = [0.0] * len(moving)
            linear, _ = p.calculateJacobian(body, n - 1, [0.0, 0.0, 0.0], [float(v) for v in q], zeros, zeros,
                                            physicsClientId=c)
    return pose, np.asarray(linear, dtype=float)


# --- exercise 1 -----------------------------------------------------------------------------------------------


def _pose(rotation: np.ndarray, translation) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3] = rotation
    pose[:3, 3] = translation
    return pose


def _transform_mistakes(xyz, rpy, axis, q) -> dict[str, np.ndarray]:
    """What the usual mistakes give for one joint, with what to say about each."""
    roll, pitch, yaw = rpy
    origin = kinematics.rpy_matrix(rpy)
    turn = kinematics.axis_angle_matrix(axis, q)
    xyz = np.asarray(xyz, dtype=float)
    x, y, z = np.eye(3)
    reversed_rpy = (kinematics.axis_angle_matrix(x, roll) @ kinematics.axis_angle_matrix(y, pitch)
                    @ kinematics.axis_angle_matrix(z, yaw))
    return {
        "the rpy rotations are multiplied in the wrong order. URDF's rpy turns about the parent's fixed axes, "
        "roll about x first, then pitch about y, then yaw about z: R = Rz(yaw) · Ry(pitch) · Rx(roll)":
            _pose(reversed_rpy @ turn, xyz),
        "the joint turns before the origin places its frame. The origin comes first, then the motion about the "
        "axis in the child frame: T = Trans(xyz) · Rot(rpy) · Rot(axis, q)":
            _pose(turn, np.zeros(3)) @ _pose(origin, xyz),
        "the axis is taken in the parent's frame. It is given in the child frame, after the origin's rotation: "
        "Rot(rpy) · Rot(axis, q), not Rot(axis, q) · Rot(rpy)":
            _pose(turn @ origin, xyz),
        "the origin's translation is turned by its rpy. xyz is measured in the parent's frame: the translation "
        "comes before the rotation, T = Trans(xyz) · Rot(rpy) · …":
            _pose(origin @ turn, origin @ xyz),
        "the joint turns by −q. A positive q turns the child frame counter-clockwise about the axis (the right-"
        "hand rule)":
            _pose(origin @ turn.T, xyz),
        "the joint turns about the z axis whatever its axis. Turn about the unit vector `axis` (Rodrigues' "
        "formula, R = I + sin q K + (1 − cos q) K², K the cross-product matrix of the axis)":
            _pose(origin @ kinematics.axis_angle_matrix(z, q), xyz),
    }


@check
def check_joint_transform(student: Callable | None = None, seed: int | None = None) -> None:
    """Check ``joint_transform(xyz, rpy, axis, q) -> (4, 4)``: the child link's frame in the parent link's
    frame for a revolute joint with origin (xyz, rpy), unit axis ``axis`` (in the child frame) at angle q."""
    student = lookup(student, "joint_transform", _ANSWERS["joint_transform"])
    rng = check_rng(seed, 100)
    _, iiwa = _iiwa()
    # Joints drawn at random first: in them every mistake below gives its own transform.
    joints = [(f"a joint drawn at random ({k + 1})", _random_joint(rng), float(rng.uniform(-2.5, 2.5)))
              for k in range(6)]
    joints += [(f"the iiwa's {joint.name}", joint, float(rng.uniform(-2.5, 2.5))) for joint in iiwa[1:3]]
    for label, joint, q in joints:
        expected = kinematics.joint_transform(joint.xyz, joint.rpy, joint.axis, q)
        result = call_student(student, joint.xyz, joint.rpy, joint.axis, q, what="joint_transform")
        transform = assert_shape(result, (4, 4), f"{label}: the transform")
        if not np.allclose(transform, expected, rtol=0, atol=_TOLERANCE):
            if not np.allclose(transform[3], [0.0, 0.0, 0.0, 1.0], rtol=0, atol=_TOLERANCE):
                transposed = (" (it is the transpose of the answer: the rotation's columns are the child's axes, "
                              "and xyz goes into the last column)"
                              if np.allclose(transform.T, expected, rtol=0, atol=_TOLERANCE) else "")
                raise AssertionError(f"{label}: the last row of a homogeneous transform is (0, 0, 0, 1), got "
                                     f"{np.round(transform[3], 6).tolist()}{transposed}")
            for mistake, wrong in _transform_mistakes(joint.xyz, joint.rpy, joint.axis, q).items():
                if np.allclose(transform, wrong, rtol=0, atol=_TOLERANCE):
                    raise AssertionError(f"{label}: {mistake}")
        assert_close(transform, expected, rtol=0, atol=_TOLERANCE,
                     what=f"{label} (xyz {np.round(joint.xyz, 3).tolist()}, rpy {np.round(joint.rpy, 3).tolist()}, "
                          f"axis {np.round(joint.axis, 3).tolist()}, q = {q:.3f} rad): the transform")
    passed(f"joint_transform matches the package on {len(joints)} joints, the iiwa's and random ones")


# --- exercise 2 -----------------------------------------------------------------------------------------------


@check
def check_forward_kinematics(student: Callable | None = None, seed: int | None = None) -> None:
    """Check ``forward_kinematics(joints, q, base_position) -> (4, 4)``: the world pose of the last link's frame
    of a serial chain of revolute joints (``kinematics.Joint``) at angles q, the root link at base_position."""
    student = lookup(student, "forward_kinematics", _ANSWERS["forward_kinematics"])
    # The student's forward kinematics calls joint_transform by name: the package's (a revolute joint unless told
    # otherwise) stands in for exercise 1's.
    with in_place_of(student, "joint_transform", kinematics.joint_transform):
        _check_forward_kinematics(student, seed)
    passed("forward_kinematics matches PyBullet on 5 arms: the iiwa at 3 postures and 2 random arms")


def _check_forward_kinematics(student: Callable, seed: int | None) -> None:
    calls_exercise_1 = "joint_transform" in getattr(getattr(student, "__code__", None), "co_names", ())
    cases = _cases(seed, 110)
    for label, urdf, chain, q, base in cases:
        reported, _ = pybullet_kinematics(urdf, q, base)
        expected = kinematics.forward_kinematics(chain, q, base)
        if not np.allclose(expected, reported, rtol=0, atol=_PYBULLET_TOLERANCE):
            raise RuntimeError(f"{label}: the package's forward kinematics and PyBullet's disagree")
        result = call_student(student, list(chain), q, base, what="forward_kinematics")
        pose = assert_shape(result, (4, 4), f"{label}: the pose of the last link")
        if np.allclose(pose, expected, rtol=0, atol=_TOLERANCE):
            continue
        frames = kinematics.link_frames(chain, q, base)
        transforms = [kinematics.joint_transform(j.xyz, j.rpy, j.axis, v) for j, v in zip(chain, q, strict=True)]
        reversed_product = _pose(np.eye(3), base)
        for transform in reversed(transforms):
            reversed_product = reversed_product @ transform
        left_product = _pose(np.eye(3), base)
        for transform in transforms:
            left_product = transform @ left_product
        mistakes = {
            "each joint's transform multiplies the pose from the left (`pose = T @ pose`). A joint's transform is "
            "taken in the frame reached so far, so it multiplies from the right: pose = pose @ T, which gives "
            "T_base · T_1 · … · T_n": left_product,
            "the base position is left out: the root link stands at base_position, so the chain starts from "
            "Trans(base_position), not from the identity": kinematics.forward_kinematics(chain, q),
            "the joints' transforms are multiplied in the wrong order. Each joint places its child in its "
            "parent's frame, so the world pose is T_base · T_1 · T_2 · … · T_n, from the root outwards":
                reversed_product,
            "this is the pose of the last link's parent: the chain has one joint more": frames[-2],
        }
        for mistake, wrong in mistakes.items():
            if np.allclose(pose, wrong, rtol=0, atol=_TOLERANCE):
                raise AssertionError(f"{label}: {mistake}")
        position_error = float(np.linalg.norm(pose[:3, 3] - reported[:3, 3]))
        where = (" This check runs your forward_kinematics with the package's joint_transform in place of yours, so "
                 "the difference is in the chain itself: where it starts, the order of the product, or which joints "
                 "it takes" if calls_exercise_1 else "")
        raise AssertionError(
            f"{label}: your last link's frame is {1e3 * position_error:.3g} mm away from where PyBullet puts it, at "
            f"{np.round(pose[:3, 3], 4).tolist()} m against {np.round(reported[:3, 3], 4).tolist()} m (rotations "
            f"differ by up to {float(np.abs(pose[:3, :3] - reported[:3, :3]).max()):.3g}).{where}")


# --- exercise 3 -----------------------------------------------------------------------------------------------


@check
def check_position_jacobian(student: Callable | None = None, seed: int | None = None) -> None:
    """Check ``position_jacobian(joints, q, base_position) -> (3, n)``: how fast the last link's frame origin
    moves in the world per rad of each joint, against PyBullet's ``calculateJacobian``."""
    student = lookup(student, "position_jacobian", _ANSWERS["position_jacobian"])
    # A Jacobian built on the student's exercises 1 and 2 (by differences of forward_kinematics, say) gets the
    # package's in their place, as exercise 2's check does with exercise 1.
    with (in_place_of(student, "joint_transform", kinematics.joint_transform),
          in_place_of(student, "forward_kinematics", kinematics.forward_kinematics)):
        n_cases = _check_position_jacobian(student, seed)
    passed(f"position_jacobian matches PyBullet's calculateJacobian on {n_cases} arms")


def _check_position_jacobian(student: Callable, seed: int | None) -> int:
    cases = _cases(seed, 120)
    for label, urdf, chain, q, base in cases:
        _, expected = pybullet_kinematics(urdf, q, base)
        if not np.allclose(kinematics.position_jacobian(chain, q, base), expected, rtol=0,
                           atol=_TOLERANCE):
            raise RuntimeError(f"{label}: the package's Jacobian and PyBullet's disagree")
        n = len(chain)
        result = call_student(student, list(chain), q, base, what="position_jacobian")
        shape = np.shape(result) if result is not None else None
        if shape == (n, 3):
            raise AssertionError(f"{label}: got shape ({n}, 3). The Jacobian has one row per coordinate of the "
                                 f"position and one column per joint: (3, {n}), so that ṗ = J q̇")
        if shape == (6, n):
            raise AssertionError(f"{label}: got shape (6, {n}). Only the position's rows are asked for, (3, {n}); "
                                 "the rotation's three rows are not")
        jacobian = assert_shape(result, (3, n), f"{label}: the Jacobian")
        if np.allclose(jacobian, expected, rtol=0, atol=_TOLERANCE):
            continue
        frames = kinematics.link_frames(chain, q, base)
        p = frames[-1][:3, 3]
        axes = [frame[:3, :3] @ np.asarray(joint.axis) for joint, frame in zip(chain, frames, strict=True)]
        origins = [frame[:3, 3] for frame in frames]
        parents = [kinematics.base_transform(base), *frames[:-1]]
        mistakes = {
            "every column has the wrong sign: a joint turning about z_i through o_i moves p at z_i × (p − o_i), "
            "not z_i × (o_i − p) or (p − o_i) × z_i": -expected,
            "the joints are taken to turn about their frame's z axis. Each turns about its own `axis`, given in "
            "its frame: in the world, z_i = R_i · axis_i (R_i the rotation of link_frames[i])":
                np.column_stack([np.cross(f[:3, 2], p - f[:3, 3]) for f in frames]),
            "the axis is turned into the world by the parent link's rotation. It is given in the joint's own frame "
            "(the child link's, after the origin's rpy): z_i = R_i · axis_i, with R_i from link_frames[i]":
                np.column_stack([np.cross(parent[:3, :3] @ np.asarray(joint.axis), p - o)
                                 for joint, parent, o in zip(chain, parents, origins, strict=True)]),
            "each joint's axis and origin are taken from its parent link's frame (z_{i−1} and o_{i−1}, as in the "
            "Denavit–Hartenberg convention of textbooks). In a URDF a joint's frame is its child link's frame, "
            "link_frames[i]: z_i = R_i · axis_i through its origin o_i":
                np.column_stack([np.cross(parent[:3, :3] @ np.asarray(joint.axis), p - parent[:3, 3])
                                 for joint, parent in zip(chain, parents, strict=True)]),
            "each joint's `axis` is taken as it is, as if it were given in the world frame. It is given in the "
            "joint's own frame: turn it into the world, z_i = R_i · axis_i (R_i the rotation of link_frames[i])":
                np.column_stack([np.cross(np.asarray(joint.axis, dtype=float), p - o)
                                 for joint, o in zip(chain, origins, strict=True)]),
            "each joint's axis is taken through its parent link's origin. It passes through the joint's own "
            "frame origin o_i, where the joint's <origin> puts it":
                np.column_stack([np.cross(z, p - parent[:3, 3]) for z, parent in zip(axes, parents, strict=True)]),
        }
        for mistake, wrong in mistakes.items():
            if np.allclose(jacobian, wrong, rtol=0, atol=_TOLERANCE):
                raise AssertionError(f"{label}: {mistake}")
        assert_close(jacobian, expected, rtol=0, atol=_TOLERANCE, what=f"{label}: the Jacobian (m/rad)")
    return len(cases)
