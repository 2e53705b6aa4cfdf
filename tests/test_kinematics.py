"""Forward kinematics and the Jacobian from a URDF's numbers (sim.kinematics) against PyBullet's own."""

from __future__ import annotations

import math

import numpy as np
import pytest

from handover_tutorial.exercises import ch01
from handover_tutorial.sim import bullet, kinematics
from handover_tutorial.sim import robot as robot_module
from handover_tutorial.sim.kinematics import Joint
from handover_tutorial.sim.world import World

p = bullet.import_pybullet()
IIWA = bullet.pybullet_data_path() / "kuka_iiwa" / "model.urdf"


def test_the_iiwa_chain_is_read_from_its_urdf():
    chain = kinematics.urdf_chain(IIWA)
    assert [joint.name for joint in chain] == [f"lbr_iiwa_joint_{i}" for i in range(1, 8)]
    assert all(joint.kind == "revolute" and joint.axis == (0.0, 0.0, 1.0) for joint in chain)
    assert chain[1].xyz == (0.0, 0.0, 0.2025) and chain[1].rpy[0] == pytest.approx(math.pi / 2)
    assert chain[0].lower == pytest.approx(math.radians(-170), abs=1e-6)
    assert chain[-1].upper == pytest.approx(math.radians(175), abs=1e-6)


@pytest.mark.parametrize("seed", range(3))
def test_the_iiwa_with_its_hand_matches_the_robot_s_palm_pose_and_jacobian(seed):
    """Through the flange's and the sensor's fixed joints: the palm's pose and the tool centre point's Jacobian
    that the controllers use (``Robot.kinematics``) come out of the URDF's numbers alone."""
    rng = np.random.default_rng(seed)
    chain = kinematics.urdf_chain(robot_module.robot_urdf(), "palm")
    assert [joint.kind for joint in chain].count("fixed") == 2
    q = rng.uniform(-2.0, 2.0, 7)
    with World() as world:
        robot = robot_module.Robot(world, visuals=False)
        robot.reset(q, [0.01])
        position, orientation = robot.palm_pose()
        _, _, _, jacobian = robot.kinematics()
    frame = kinematics.forward_kinematics(chain, q, robot_module.BASE_POS)
    np.testing.assert_allclose(frame[:3, 3], position, atol=1e-6)
    np.testing.assert_allclose(frame[:3, :3], np.reshape(p.getMatrixFromQuaternion(orientation), (3, 3)), atol=1e-6)
    tcp = kinematics.position_jacobian(chain, q, robot_module.BASE_POS, point=robot_module.TCP_IN_PALM)
    np.testing.assert_allclose(tcp, jacobian[:3], atol=1e-6)


def _mixed_chain(rng):
    """Joints of every kind, with random origins and axes, and what PyBullet calls each kind."""
    kinds = ["revolute", "prismatic", "fixed", "continuous", "revolute", "prismatic"]
    chain = []
    for i, kind in enumerate(kinds):
        base = ch01._random_joint(rng, f"joint_{i + 1}", f"link_{i}", f"link_{i + 1}")
        chain.append(Joint(base.name, kind, base.parent, base.child, base.xyz, base.rpy, base.axis,
                           *((-0.3, 0.3) if kind == "prismatic" else (base.lower, base.upper))))
    return chain


@pytest.mark.parametrize("seed", range(4))
def test_every_joint_kind_matches_pybullet(seed):
    rng = np.random.default_rng(100 + seed)
    chain = _mixed_chain(rng)
    text = ch01._urdf_text(chain)
    moving = [joint for joint in chain if joint.moves]
    q = np.array([rng.uniform(-0.3, 0.3) if j.kind == "prismatic" else rng.uniform(-2.5, 2.5) for j in moving])
    base = rng.uniform(-1, 1, 3)
    pose, jacobian = ch01.pybullet_kinematics(text, q, base)
    np.testing.assert_allclose(kinematics.forward_kinematics(chain, q, base), pose, atol=1e-6)
    np.testing.assert_allclose(kinematics.position_jacobian(chain, q, base), jacobian, atol=1e-9)


def test_a_base_orientation_turns_the_whole_arm():
    chain = kinematics.urdf_chain(IIWA)
    q = np.linspace(-1, 1, 7)
    quarter = (0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4))  # 90 degrees about z
    turned = kinematics.forward_kinematics(chain, q, (0.1, 0.2, 0.3), quarter)
    upright = kinematics.forward_kinematics(chain, q)
    x, y, z = upright[:3, 3]
    np.testing.assert_allclose(turned[:3, 3], (0.1 - y, 0.2 + x, 0.3 + z), atol=1e-12)


def test_an_axis_of_any_length_is_taken_as_its_direction():
    """The URDF specification gives unit axes; a joint built by hand with a longer one turns and moves as with
    the unit vector, in the forward kinematics and in the Jacobian alike."""
    long = [Joint("a", "revolute", "l0", "l1", (0.1, 0, 0.2), (0.3, 0, 0), (0, 0, 2.0)),
            Joint("b", "prismatic", "l1", "l2", (0, 0.2, 0), (0, 0.5, 0), (3.0, 0, 4.0))]
    unit = [Joint("a", "revolute", "l0", "l1", (0.1, 0, 0.2), (0.3, 0, 0), (0, 0, 1.0)),
            Joint("b", "prismatic", "l1", "l2", (0, 0.2, 0), (0, 0.5, 0), (0.6, 0, 0.8))]
    assert long[1].axis == pytest.approx((0.6, 0.0, 0.8))
    q = [0.7, 0.25]
    np.testing.assert_allclose(kinematics.forward_kinematics(long, q), kinematics.forward_kinematics(unit, q))
    exact = kinematics.position_jacobian(long, q)
    numeric = kinematics.jacobian_by_differences(lambda x: kinematics.forward_kinematics(long, x)[:3, 3], q)
    np.testing.assert_allclose(exact, numeric, atol=1e-9)
    with pytest.raises(ValueError, match="a's axis = .* has length 0"):
        Joint("a", "revolute", "l0", "l1", (0, 0, 0), (0, 0, 0), (0, 0, 0))
    assert Joint("f", "fixed", "l0", "l1", (0, 0, 0), (0, 0, 0), (0, 0, 0)).axis == (0.0, 0.0, 0.0)


def test_a_turned_base_turns_pybullet_s_jacobian_into_the_base_frame():
    """What the module's docstring says of calculateJacobian: for a turned base it is Rᵀ times ours."""
    chain = kinematics.urdf_chain(IIWA)
    quat = (0.0, math.sin(0.2), math.sin(0.3), 1.0)
    quat = tuple(np.asarray(quat) / np.linalg.norm(quat))
    q = np.linspace(-1, 1, 7)
    with World() as world:
        c = world.client
        body = p.loadURDF(str(IIWA), basePosition=(0.1, 0.2, 0.3), baseOrientation=quat, useFixedBase=True,
                          physicsClientId=c)
        for j, v in enumerate(q):
            p.resetJointState(body, j, v, physicsClientId=c)
        state = p.getLinkState(body, 6, computeForwardKinematics=1, physicsClientId=c)
        linear, _ = p.calculateJacobian(body, 6, [0, 0, 0], q.tolist(), [0.0] * 7, [0.0] * 7, physicsClientId=c)
    np.testing.assert_allclose(kinematics.forward_kinematics(chain, q, (0.1, 0.2, 0.3), quat)[:3, 3], state[4],
                               atol=1e-6)
    turn = kinematics.base_transform((0, 0, 0), quat)[:3, :3]
    ours = kinematics.position_jacobian(chain, q, (0.1, 0.2, 0.3), quat)
    np.testing.assert_allclose(np.asarray(linear), turn.T @ ours, atol=1e-12)
    assert np.abs(np.asarray(linear) - ours).max() > 0.1


def test_the_jacobian_is_the_derivative_of_the_forward_kinematics():
    chain = kinematics.urdf_chain(IIWA)
    q = np.random.default_rng(5).uniform(-2, 2, 7)
    exact = kinematics.position_jacobian(chain, q, robot_module.BASE_POS)
    numeric = kinematics.jacobian_by_differences(
        lambda x: kinematics.forward_kinematics(chain, x, robot_module.BASE_POS)[:3, 3], q)
    np.testing.assert_allclose(numeric, exact, atol=1e-9)


def test_rpy_is_roll_then_pitch_then_yaw_about_the_fixed_axes():
    # A quarter roll takes y to z; the pitch that follows turns about the fixed y axis, not the rolled one.
    r = kinematics.rpy_matrix((math.pi / 2, math.pi / 2, 0.0))
    np.testing.assert_allclose(r @ [0, 1, 0], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(kinematics.rpy_matrix((0.3, -0.2, 1.1)) @ kinematics.rpy_matrix((0.3, -0.2, 1.1)).T,
                               np.eye(3), atol=1e-12)


def test_bad_input_is_refused_with_its_value_named(tmp_path):
    chain = kinematics.urdf_chain(IIWA)
    with pytest.raises(ValueError, match=r"q has shape \(6,\); the chain has 7 moving joints"):
        kinematics.forward_kinematics(chain, np.zeros(6))
    with pytest.raises(ValueError, match="not a finite number"):
        kinematics.forward_kinematics(chain, [0, 0, math.nan, 0, 0, 0, 0])
    with pytest.raises(ValueError, match="has length 0"):
        kinematics.joint_transform((0, 0, 0), (0, 0, 0), (0, 0, 0), 0.5)
    with pytest.raises(ValueError, match="kind = 'planar'"):
        kinematics.joint_transform((0, 0, 0), (0, 0, 0), (0, 0, 1), 0.5, kind="planar")
    with pytest.raises(ValueError, match="base_orientation"):
        kinematics.forward_kinematics(chain, np.zeros(7), base_orientation=(0, 0, 0, 0))
    with pytest.raises(ValueError, match="base_position"):
        kinematics.forward_kinematics(chain, np.zeros(7), base_position=(0, 0))
    with pytest.raises(ValueError, match="tip = 'hand' is not a link"):
        kinematics.urdf_chain(IIWA, "hand")
    assert kinematics.urdf_chain(robot_module.robot_urdf())[-1].child == "fingers"  # the only leaf
    branching = tmp_path / "two_fingers.urdf"
    branching.write_text('<robot name="r"><link name="palm"/><link name="left"/><link name="right"/>'
                         '<joint name="l" type="fixed"><parent link="palm"/><child link="left"/></joint>'
                         '<joint name="r" type="fixed"><parent link="palm"/><child link="right"/></joint></robot>')
    with pytest.raises(ValueError, match=r"branches into the leaves \['left', 'right'\]: name the tip link"):
        kinematics.urdf_chain(branching)
    with pytest.raises(ValueError, match="step"):
        kinematics.jacobian_by_differences(lambda x: x[:3], np.zeros(3), step=0.0)
    loop = tmp_path / "loop.urdf"
    loop.write_text('<robot name="r"><link name="base"/><link name="b"/><link name="c"/>'
                    '<joint name="bc" type="fixed"><parent link="b"/><child link="c"/></joint>'
                    '<joint name="cb" type="fixed"><parent link="c"/><child link="b"/></joint></robot>')
    with pytest.raises(ValueError, match="form a loop above 'b'"):
        kinematics.urdf_chain(loop, "b")
    twice = tmp_path / "twice.urdf"
    twice.write_text('<robot name="r"><link name="a"/><link name="b"/><link name="c"/>'
                     '<joint name="ab" type="fixed"><parent link="a"/><child link="b"/></joint>'
                     '<joint name="cb" type="fixed"><parent link="c"/><child link="b"/></joint></robot>')
    with pytest.raises(ValueError, match="link 'b' of twice.urdf is the child of two joints, 'ab' and 'cb'"):
        kinematics.urdf_chain(twice)
    limit = tmp_path / "limit.urdf"
    limit.write_text('<robot name="r"><link name="a"/><link name="b"/><joint name="j" type="revolute">'
                     '<parent link="a"/><child link="b"/><limit lower="-1" upper="one"/></joint></robot>')
    with pytest.raises(ValueError, match="joint 'j': limit upper = 'one' is not a number"):
        kinematics.urdf_chain(limit)
    with pytest.raises(ValueError, match="q = array.*one finite number"):
        kinematics.joint_transform((0, 0, 0), (0, 0, 0), (0, 0, 1), np.array([0.1, 0.2]))
    # A fixed joint has no coordinate: whatever q is, it is not read.
    np.testing.assert_array_equal(kinematics.joint_transform((1, 2, 3), (0, 0, 0), (0, 0, 0), math.nan, "fixed")[:3, 3],
                                  [1, 2, 3])
    bad = tmp_path / "bad.urdf"
    bad.write_text('<robot name="r"><link name="a"/><link name="b"/><joint name="j" type="revolute">'
                   '<parent link="a"/><child link="b"/><origin xyz="0 0 x"/></joint></robot>')
    with pytest.raises(ValueError, match="j's xyz = '0 0 x': expected three finite numbers"):
        kinematics.urdf_chain(bad)
