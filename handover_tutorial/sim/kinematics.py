"""Forward kinematics and the Jacobian read straight from a URDF (chapter 1), in numpy alone.

PyBullet computes where every link is (``getLinkState``) and the Jacobian (``calculateJacobian``); this module
computes them from the URDF's numbers, so that a chapter can show where they come from and a test can hold the two
side by side. The robot never runs on it: the controllers ask PyBullet. Where the two differ:

- this module scales every ``<axis>`` to length 1, as the URDF specification says it is; PyBullet moves a
  prismatic joint with an axis of length 5 by 5 q (its Jacobian, by q);
- :func:`position_jacobian` is in the world frame; PyBullet's ``calculateJacobian`` is in the base's frame, which
  is the world frame only for a base that is not turned (the iiwa's is not): Rᵀ times this one for a base turned
  by R.

A URDF joint places its child link's frame in its parent link's frame: first the fixed ``<origin>`` (a
translation ``xyz``, then a rotation ``rpy``), then the joint's own motion along or about its ``<axis>``, which
is given in the child frame. So the child frame in the parent frame is

    T = Trans(xyz) · Rot(rpy) · Rot(axis, q)      (revolute, continuous)
    T = Trans(xyz) · Rot(rpy) · Trans(q · axis)   (prismatic)

with ``Rot(rpy) = Rz(yaw) · Ry(pitch) · Rx(roll)``: roll about x, then pitch about y, then yaw about z, each
about the parent's fixed axes. The pose of a link in the world is the base pose times the T of every joint on
the way to it.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: The joint types of the URDF specification that this module follows (``floating`` and ``planar`` joints
#: have more than one coordinate each).
KINDS = ("revolute", "continuous", "prismatic", "fixed")
MOVING = ("revolute", "continuous", "prismatic")


@dataclass(frozen=True)
class Joint:
    """One URDF joint: the child link's frame in the parent link's frame (see the module's docstring).

    name, kind (one of :data:`KINDS`), parent and child link names; xyz (3,) m and rpy (3,) rad of its
    ``<origin>``; axis (3,), a unit vector in the child frame; lower and upper: the ``<limit>`` in rad or m
    (None where the URDF gives none).
    """

    name: str
    kind: str
    parent: str
    child: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    axis: tuple[float, float, float] = (1.0, 0.0, 0.0)
    lower: float | None = None
    upper: float | None = None

    def __post_init__(self):
        # Plain floats, and an axis of length 1 (a fixed joint has no motion, so any axis will do for it).
        for name in ("xyz", "rpy", "axis"):
            values = np.asarray(getattr(self, name), dtype=float)
            if values.shape != (3,) or not np.all(np.isfinite(values)):
                raise ValueError(f"joint {self.name!r}: {name} = {getattr(self, name)!r}, expected three finite "
                                 "numbers")
            object.__setattr__(self, name, tuple(float(v) for v in values))
        if self.kind != "fixed":
            object.__setattr__(self, "axis", tuple(float(v) for v in unit_axis(self.axis, f"{self.name}'s axis")))

    @property
    def moves(self) -> bool:
        """Whether the joint has a coordinate of its own (every kind but ``fixed``)."""
        return self.kind in MOVING


def _numbers(text: str | None, default: tuple[float, float, float], what: str) -> tuple[float, float, float]:
    if text is None:
        return default
    parts = text.split()
    try:
        values = tuple(float(v) for v in parts)
    except ValueError:
        values = ()
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise ValueError(f"{what} = {text!r}: expected three finite numbers")
    return values  # type: ignore[return-value]


def unit_axis(axis: Sequence[float], what: str = "axis") -> np.ndarray:
    """``axis`` (3,) scaled to length 1; ValueError naming it when it is not three finite numbers or is 0."""
    a = np.asarray(axis, dtype=float)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{what} = {axis!r}: expected three finite numbers")
    norm = float(np.linalg.norm(a))
    if norm < 1e-12:
        raise ValueError(f"{what} = {axis!r} has length 0: a joint needs a direction to turn about or slide along")
    return a / norm


def _limit(limit: ET.Element | None, which: str, joint: str) -> float | None:
    text = limit.get(which) if limit is not None else None
    if text is None:
        return None
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"joint {joint!r}: limit {which} = {text!r} is not a number") from None


def urdf_chain(path: str | Path, tip: str | None = None) -> list[Joint]:
    """The joints from a URDF's root link to the link ``tip``, in order (fixed joints included).

    path: the URDF file; tip: a link name, or None for the URDF's only leaf (the end of a serial chain). A mimic
    joint counts as a coordinate of its own, as in PyBullet without a gear constraint. ValueError names an
    unknown tip, a URDF without exactly one root, a link with two parents, a tip that is ambiguous, or a joint
    of a kind not in :data:`KINDS` on the way.
    """
    root = ET.parse(path).getroot()
    links = [link.get("name") for link in root.findall("link")]
    joints = {}
    for element in root.findall("joint"):
        parent, child = element.find("parent"), element.find("child")
        if parent is None or child is None:
            raise ValueError(f"joint {element.get('name')!r} of {Path(path).name} has no parent or no child link")
        origin = element.find("origin")
        axis = element.find("axis")
        limit = element.find("limit")
        name = element.get("name", "")
        child_link = child.get("link", "")
        if child_link in joints:
            raise ValueError(f"link {child_link!r} of {Path(path).name} is the child of two joints, "
                             f"{joints[child_link].name!r} and {name!r}: a robot's links form a tree")
        joints[child_link] = Joint(
            name=name,
            kind=element.get("type", ""),
            parent=parent.get("link", ""),
            child=child_link,
            xyz=_numbers(origin.get("xyz") if origin is not None else None, (0.0, 0.0, 0.0), f"{name}'s xyz"),
            rpy=_numbers(origin.get("rpy") if origin is not None else None, (0.0, 0.0, 0.0), f"{name}'s rpy"),
            axis=_numbers(axis.get("xyz") if axis is not None else None, (1.0, 0.0, 0.0), f"{name}'s axis"),
            lower=_limit(limit, "lower", name),
            upper=_limit(limit, "upper", name),
        )
    roots = [link for link in links if link not in joints]
    if len(roots) != 1:
        raise ValueError(f"{Path(path).name} has {len(roots)} root links ({roots}); a robot has exactly one")
    if tip is None:
        parents = {joint.parent for joint in joints.values()}
        leaves = [link for link in links if link not in parents]
        if len(leaves) != 1:
            raise ValueError(f"{Path(path).name} branches into the leaves {leaves}: name the tip link")
        tip = leaves[0]
    if tip not in links:
        raise ValueError(f"tip = {tip!r} is not a link of {Path(path).name}; its links are {links}")
    chain = []
    link = tip
    while link in joints:
        if len(chain) > len(joints):  # the tip lies on a loop of links, beside the tree from the root
            raise ValueError(f"the joints of {Path(path).name} form a loop above {tip!r}")
        chain.append(joints[link])
        link = joints[link].parent
    chain.reverse()
    for joint in chain:
        if joint.kind not in KINDS:
            raise ValueError(f"joint {joint.name!r} is of type {joint.kind!r}; this module follows {KINDS}")
    return chain


def rpy_matrix(rpy: Sequence[float]) -> np.ndarray:
    """The rotation (3, 3) of a URDF ``rpy``: Rz(yaw) · Ry(pitch) · Rx(roll), about the parent's fixed axes."""
    roll, pitch, yaw = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch), math.cos(yaw),
                              math.sin(yaw))
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def axis_angle_matrix(axis: Sequence[float], angle: float) -> np.ndarray:
    """The rotation (3, 3) by ``angle`` rad about the unit vector ``axis`` (Rodrigues' formula)."""
    k = np.asarray(axis, dtype=float)
    cross = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle) * cross + (1.0 - math.cos(angle)) * cross @ cross


def joint_transform(xyz: Sequence[float], rpy: Sequence[float], axis: Sequence[float], q: float,
                    kind: str = "revolute") -> np.ndarray:
    """The child frame in the parent frame (4, 4) of a joint at coordinate q (rad, or m for a prismatic joint).

    xyz, rpy: the joint's ``<origin>``; axis: its ``<axis>`` in the child frame (scaled to length 1 here);
    kind: one of :data:`KINDS` (a fixed joint ignores q and axis).
    """
    if kind not in KINDS:
        raise ValueError(f"kind = {kind!r} is not one of {KINDS}")
    transform = np.eye(4)
    transform[:3, :3] = rpy_matrix(rpy)
    transform[:3, 3] = np.asarray(xyz, dtype=float)
    if kind == "fixed":
        return transform
    value = np.asarray(q, dtype=float)
    if value.shape != () or not math.isfinite(value):
        raise ValueError(f"q = {q!r}: a joint coordinate must be one finite number")
    q = float(value)
    k = unit_axis(axis)
    motion = np.eye(4)
    if kind == "prismatic":
        motion[:3, 3] = q * k
    else:
        motion[:3, :3] = axis_angle_matrix(k, q)
    return transform @ motion


def base_transform(base_position: Sequence[float] = (0.0, 0.0, 0.0),
                   base_orientation: Sequence[float] = (0.0, 0.0, 0.0, 1.0)) -> np.ndarray:
    """The root link's pose (4, 4) in the world: a position (3,) m and a quaternion (x, y, z, w)."""
    position = np.asarray(base_position, dtype=float)
    x, y, z, w = unit_quaternion(base_orientation)
    transform = np.eye(4)
    transform[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    if position.shape != (3,) or not np.all(np.isfinite(position)):
        raise ValueError(f"base_position = {base_position!r}: expected three finite numbers (m)")
    transform[:3, 3] = position
    return transform


def unit_quaternion(quaternion: Sequence[float]) -> np.ndarray:
    """``quaternion`` (x, y, z, w) scaled to length 1; ValueError naming it when it cannot be."""
    quat = np.asarray(quaternion, dtype=float)
    if quat.shape != (4,) or not np.all(np.isfinite(quat)) or np.linalg.norm(quat) < 1e-12:
        raise ValueError(f"base_orientation = {quaternion!r}: expected a quaternion (x, y, z, w) of length > 0")
    return quat / np.linalg.norm(quat)


def _coordinates(chain: Sequence[Joint], q: Sequence[float]) -> np.ndarray:
    moving = sum(joint.moves for joint in chain)
    values = np.asarray(q, dtype=float)
    if values.shape != (moving,):
        raise ValueError(f"q has shape {values.shape}; the chain has {moving} moving joints, so q needs shape "
                         f"({moving},)")
    if not np.all(np.isfinite(values)):
        raise ValueError(f"q = {np.asarray(q).tolist()} holds a value that is not a finite number")
    return values


def link_frames(chain: Sequence[Joint], q: Sequence[float], base_position: Sequence[float] = (0.0, 0.0, 0.0),
                base_orientation: Sequence[float] = (0.0, 0.0, 0.0, 1.0)) -> np.ndarray:
    """The world pose (4, 4) of every joint's child link frame: an array (len(chain), 4, 4).

    chain: from :func:`urdf_chain`; q: one coordinate per moving joint, in the chain's order (rad or m);
    base_position, base_orientation: where the root link is (PyBullet's ``basePosition``/``baseOrientation``).
    The joint's axis in the world is its frame's rotation times ``joint.axis``; its origin the frame's origin.
    """
    values = iter(_coordinates(chain, q))
    pose = base_transform(base_position, base_orientation)
    frames = []
    for joint in chain:
        coordinate = next(values) if joint.moves else 0.0
        pose = pose @ joint_transform(joint.xyz, joint.rpy, joint.axis, coordinate, joint.kind)
        frames.append(pose)
    return np.array(frames).reshape(len(chain), 4, 4)


def forward_kinematics(chain: Sequence[Joint], q: Sequence[float],
                       base_position: Sequence[float] = (0.0, 0.0, 0.0),
                       base_orientation: Sequence[float] = (0.0, 0.0, 0.0, 1.0)) -> np.ndarray:
    """The world pose (4, 4) of the chain's last link frame (see :func:`link_frames`)."""
    if not chain:
        return base_transform(base_position, base_orientation)
    return link_frames(chain, q, base_position, base_orientation)[-1]


def position_jacobian(chain: Sequence[Joint], q: Sequence[float],
                      base_position: Sequence[float] = (0.0, 0.0, 0.0),
                      base_orientation: Sequence[float] = (0.0, 0.0, 0.0, 1.0),
                      point: Sequence[float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    """∂p/∂q (3, n) of a point fixed to the last link: n moving joints, m per rad (or m per m).

    point: where on the last link, in that link's frame (its origin by default). A revolute joint i that turns
    about the unit vector z_i through o_i (both in the world) moves p at z_i × (p − o_i) per rad; a prismatic
    one moves it along z_i. ``robot.Robot.kinematics`` assembles the arm's Jacobian the same way. The rows are
    the world's x, y and z (PyBullet's ``calculateJacobian`` gives the base's; see the module's docstring).
    """
    frames = link_frames(chain, q, base_position, base_orientation)
    if frames.shape[0]:
        tip = frames[-1]
    else:
        tip = base_transform(base_position, base_orientation)
    p = tip[:3, :3] @ np.asarray(point, dtype=float) + tip[:3, 3]
    columns = []
    for joint, frame in zip(chain, frames, strict=True):
        if not joint.moves:
            continue
        z = frame[:3, :3] @ np.asarray(joint.axis)
        columns.append(z if joint.kind == "prismatic" else np.cross(z, p - frame[:3, 3]))
    return np.array(columns).T.reshape(3, len(columns))


def jacobian_by_differences(position: Callable[[np.ndarray], np.ndarray], q: Sequence[float],
                            step: float = 1e-6) -> np.ndarray:
    """The Jacobian (3, n) of ``position(q) -> (3,)`` by central differences of ``step`` in each coordinate.

    Its error is of order step² times the third derivative: about 1e-12 m per rad for an arm at step = 1e-6,
    against 1e-10 of rounding.
    """
    if not (step > 0 and math.isfinite(step)):
        raise ValueError(f"step = {step!r}: expected a finite number > 0")
    values = np.asarray(q, dtype=float)
    columns = []
    for i in range(values.size):
        up, down = values.copy(), values.copy()
        up[i] += step
        down[i] -= step
        columns.append((np.asarray(position(up), dtype=float) - np.asarray(position(down), dtype=float))
                       / (2 * step))
    return np.array(columns).T.reshape(3, values.size)
