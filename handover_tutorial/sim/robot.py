"""The iiwa with the hand at its flange, under torque control (chapters 1 and 2).

The arm comes from ``pybullet_data`` (``kuka_iiwa/model.urdf``, the iiwa 14 R820's geometry); the hand is the
project's ``urdf/robotiq_hand.urdf``. They are joined into one URDF at the flange (written to a temporary file
once per process), so that PyBullet's mass matrix, Jacobian and inverse dynamics include the hand. The arm's
collision meshes are dropped: nothing in the scene may touch the arm, and its convex hulls are the most costly
shapes to collide. Its joint damping of 0.5 Nm s/rad is set to zero: the impedance law is the only damping.

Joint indices. The Jacobian, mass matrix and inverse dynamics take arrays over the movable joints only (7 arm
joints and the finger joint, in that order); sensors and links use PyBullet's link indices.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import xml.etree.ElementTree as ET
from functools import cache
from pathlib import Path

import numpy as np

from .bullet import import_pybullet, pybullet_data_path, stdout_to_stderr, urdf_path
from .world import World

p = import_pybullet()

#: Hand frame of the paper in world coordinates (columns): x towards the approaching person (the person comes
#: from world -y), y up (carries the bottle's weight), z back towards the robot.
HAND_AXES_WORLD = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
#: The same rotation as a quaternion (x, y, z, w).
HAND_ORN_WORLD = (0.5, -0.5, -0.5, 0.5)
#: Where the arm's base sits: on top of the 0.5 m pedestal (``urdf/table.urdf``).
BASE_POS = (0.0, 0.0, 0.5)
#: Tool centre point: the bottle's centre in the palm frame (m); the impedance law acts here.
TCP_IN_PALM = np.array([0.0, -0.07, -0.2025])
#: Home pose of the tool centre point in the world (m): where the bottle is presented.
HOME_POS = np.array([0.80, 0.0, 1.05])
#: A comfortable elbow-up posture (rad) used as the rest posture of the null-space term and the IK seed.
REST_POSTURE = np.array([0.0, 0.55, 0.0, -1.35, 0.0, 0.85, 0.0])
#: Distance (m) from the last arm link's frame to the flange face (where the hand is bolted).
FLANGE_OFFSET = 0.045
N_ARM = 7


@cache
def robot_urdf() -> Path:
    """Write (once per process) and return the URDF of the iiwa with the hand bolted to its flange."""
    arm_file = pybullet_data_path() / "kuka_iiwa" / "model.urdf"
    hand_file = urdf_path("robotiq_hand.urdf")
    arm = ET.parse(arm_file).getroot()
    hand = ET.parse(hand_file).getroot()
    mesh_dir = arm_file.parent
    for link in arm.findall("link"):
        for collision in link.findall("collision"):
            link.remove(collision)
        for mesh in link.iter("mesh"):
            mesh.set("filename", str((mesh_dir / mesh.get("filename")).resolve()))
    for joint in arm.findall("joint"):
        for dynamics in joint.findall("dynamics"):
            dynamics.set("damping", "0")
    # The hand frame is the flange frame turned by π about x: hand z points back along the flange's -z.
    flange = ET.SubElement(arm, "joint", name="flange", type="fixed")
    ET.SubElement(flange, "parent", link="lbr_iiwa_link_7")
    ET.SubElement(flange, "child", link="hand_mount")
    ET.SubElement(flange, "origin", xyz=f"0 0 {FLANGE_OFFSET}", rpy=f"{np.pi} 0 0")
    for element in hand:
        arm.append(element)
    text = ET.tostring(arm, encoding="unicode")
    digest = hashlib.sha1(text.encode()).hexdigest()[:12]
    path = Path(tempfile.gettempdir()) / f"handover_tutorial_robot_{digest}.urdf"
    if not path.exists():
        tmp = path.with_suffix(f".{os.getpid()}.tmp")  # one per process: workers that start together each write
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(path)
    return path


class Robot:
    """The iiwa + hand in one world: joint bookkeeping, state queries and the torque-control command.

    ``q``/``dq`` arrays are over the movable joints (7 arm joints, then the finger joint). visuals=False skips
    the arm's visual meshes (loading them is 95 % of the load time; only the GUI and replays need them).
    """

    def __init__(self, world: World, visuals: bool = True):
        self.world = world
        c = world.client
        flags = p.URDF_USE_INERTIA_FROM_FILE | (0 if visuals else p.URDF_IGNORE_VISUAL_SHAPES)
        with stdout_to_stderr():
            self.body = p.loadURDF(
                str(robot_urdf()), basePosition=BASE_POS, useFixedBase=True, flags=flags, physicsClientId=c
            )
        names = {}
        movable = []
        for j in range(p.getNumJoints(self.body, physicsClientId=c)):
            info = p.getJointInfo(self.body, j, physicsClientId=c)
            names[info[1].decode()] = j
            if info[2] != p.JOINT_FIXED:
                movable.append(j)
        self.joint_index = names
        self.movable = movable
        self.arm_joints = movable[:N_ARM]
        self.finger_joints = [names["fingers"]]
        if movable[N_ARM:] != self.finger_joints:
            raise RuntimeError(f"unexpected joint order in the robot URDF: {movable}")
        self.palm = names["wrist_ft"]  # the palm is the child link of the sensor joint
        self.wrist_sensor = names["wrist_ft"]
        self.hand_links = [self.palm, *self.finger_joints]
        self.n = len(movable)
        self._frames = [*self.arm_joints, self.palm]
        for link in range(-1, p.getNumJoints(self.body, physicsClientId=c)):
            p.changeDynamics(
                self.body, link, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0, physicsClientId=c
            )
        for link in self.hand_links:
            p.changeDynamics(
                self.body,
                link,
                lateralFriction=1.0,
                spinningFriction=0.001,
                rollingFriction=0.0,
                physicsClientId=c,
            )
        # Disable the default velocity motors, or they would hold every joint against our torques.
        p.setJointMotorControlArray(
            self.body, movable, p.VELOCITY_CONTROL, forces=[0.0] * self.n, physicsClientId=c
        )
        p.enableJointForceTorqueSensor(self.body, self.wrist_sensor, 1, physicsClientId=c)
        self._zeros = [0.0] * self.n
        self._query = [*movable, self.wrist_sensor]

    # --- state ---------------------------------------------------------------------------------------------

    def reset(self, q_arm: np.ndarray, q_fingers: np.ndarray) -> None:
        """Place the joints at rest: q_arm (7,) in rad, q_fingers (1,) the finger slide in m."""
        c = self.world.client
        for j, v in zip(self.arm_joints, q_arm, strict=True):
            p.resetJointState(self.body, j, float(v), 0.0, physicsClientId=c)
        for j, v in zip(self.finger_joints, q_fingers, strict=True):
            p.resetJointState(self.body, j, float(v), 0.0, physicsClientId=c)

    def read(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One query for all joints: q (n,), dq (n,) and the wrist reading (6,) [N, Nm] in the palm frame."""
        states = p.getJointStates(self.body, self._query, physicsClientId=self.world.client)
        q = np.array([s[0] for s in states[:-1]])
        dq = np.array([s[1] for s in states[:-1]])
        return q, dq, np.asarray(states[-1][2], dtype=float)

    def palm_pose(self) -> tuple[np.ndarray, tuple]:
        """Palm frame position (3,) m and orientation (x, y, z, w) in the world."""
        state = p.getLinkState(
            self.body, self.palm, computeForwardKinematics=1, physicsClientId=self.world.client
        )
        return np.asarray(state[4]), state[5]

    def tcp_pose(self) -> tuple[np.ndarray, tuple, np.ndarray]:
        """Tool centre point position (3,) m, hand orientation (x, y, z, w) and its rotation matrix (3, 3)."""
        pos, orn = self.palm_pose()
        rot = np.asarray(p.getMatrixFromQuaternion(orn)).reshape(3, 3)
        return pos + rot @ TCP_IN_PALM, orn, rot

    def kinematics(self) -> tuple[np.ndarray, tuple, np.ndarray, np.ndarray]:
        """One forward-kinematics query: TCP position (3,) m, orientation, rotation (3, 3), Jacobian (6, 7).

        The Jacobian [linear; angular] (world frame) over the 7 arm joints is assembled from the joint frames,
        J_i = [z_i × (p − o_i); z_i] (every iiwa joint turns about its frame's z axis). The same query that
        gives the TCP pose gives the joint frames, so this saves a calculateJacobian call per step and
        sidesteps its ambiguous ``localPosition`` convention (link frame vs. centre of mass);
        tests/test_world.py checks J q̇ against PyBullet's own link velocities.
        """
        states = p.getLinkStates(
            self.body, self._frames, computeForwardKinematics=1, physicsClientId=self.world.client
        )
        palm = states[-1]
        rot = np.array(p.getMatrixFromQuaternion(palm[5])).reshape(3, 3)
        px, py, pz = (rot @ TCP_IN_PALM).tolist()
        ox, oy, oz = palm[4]
        px, py, pz = px + ox, py + oy, pz + oz
        rows = []
        # Plain floats: for seven 3-vectors, Python arithmetic is several times faster than numpy calls.
        for state in states[:-1]:
            x, y, z, w = state[5]
            # Each joint turns about its frame's z axis: the third column of the frame's rotation matrix.
            ax, ay, az = 2.0 * (x * z + y * w), 2.0 * (y * z - x * w), 1.0 - 2.0 * (x * x + y * y)
            ox, oy, oz = state[4]
            rx, ry, rz = px - ox, py - oy, pz - oz
            rows.append((ay * rz - az * ry, az * rx - ax * rz, ax * ry - ay * rx, ax, ay, az))
        jac = np.array(rows).T
        pos = np.array((px, py, pz))
        return pos, palm[5], rot, jac

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Joint-space mass matrix M(q) (n, n), hand included."""
        return np.asarray(p.calculateMassMatrix(self.body, q.tolist(), physicsClientId=self.world.client))

    def gravity_coriolis(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """τ_ff (n,) in Nm: inverse dynamics at zero acceleration: gravity and Coriolis (hand included)."""
        return np.asarray(
            p.calculateInverseDynamics(
                self.body, q.tolist(), dq.tolist(), self._zeros, physicsClientId=self.world.client
            )
        )

    # --- command -------------------------------------------------------------------------------------------

    def command(self, tau: np.ndarray) -> None:
        """Apply joint torques/forces (n,) in Nm and N for the next step (TORQUE_CONTROL)."""
        p.setJointMotorControlArray(
            self.body, self.movable, p.TORQUE_CONTROL, forces=tau.tolist(), physicsClientId=self.world.client
        )


@cache
def home_posture() -> tuple[float, ...]:
    """Arm joint angles (7,) in rad that put the tool centre point at HOME_POS with the paper's hand frame.

    Solved once per process with PyBullet's damped-least-squares IK (deterministic), seeded at REST_POSTURE.
    """
    with World() as world:
        robot = Robot(world, visuals=False)
        q = np.concatenate([REST_POSTURE, np.zeros(1)])
        c = world.client
        lower = [-2.96, -2.09, -2.96, -2.09, -2.96, -2.09, -3.05, 0.0]
        upper = [2.96, 2.09, 2.96, 2.09, 2.96, 2.09, 3.05, 0.1]
        for _ in range(20):
            robot.reset(q[:N_ARM], q[N_ARM:])
            pos, orn, rot = robot.tcp_pose()
            palm_target = (
                HOME_POS - np.asarray(p.getMatrixFromQuaternion(HAND_ORN_WORLD)).reshape(3, 3) @ TCP_IN_PALM
            )
            sol = p.calculateInverseKinematics(
                robot.body,
                robot.palm,
                palm_target.tolist(),
                HAND_ORN_WORLD,
                lowerLimits=lower,
                upperLimits=upper,
                jointRanges=[u - lo for u, lo in zip(upper, lower, strict=True)],
                restPoses=q.tolist(),
                maxNumIterations=200,
                residualThreshold=1e-9,
                physicsClientId=c,
            )
            q = np.asarray(sol)
            q[N_ARM:] = 0.0
        robot.reset(q[:N_ARM], q[N_ARM:])
        pos, _, _ = robot.tcp_pose()
        if np.linalg.norm(pos - HOME_POS) > 1e-3:
            raise RuntimeError(
                f"inverse kinematics missed the home pose by {np.linalg.norm(pos - HOME_POS):.4f} m"
            )
        return tuple(float(v) for v in q[:N_ARM])
