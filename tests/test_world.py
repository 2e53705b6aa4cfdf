"""The PyBullet world, the robot under torque control, the wrist sensor and the friction grasp."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from handover_tutorial.sim import hand
from handover_tutorial.sim.bullet import import_pybullet, urdf_path
from handover_tutorial.sim.grip import FingerLaw
from handover_tutorial.sim.impedance import IIWA14_TORQUE_LIMITS
from handover_tutorial.sim.metrics import TORQUE_POINT_FROM_WRIST_JOINT, torque_about_wrist_joint
from handover_tutorial.sim.robot import HAND_AXES_WORLD, HOME_POS, N_ARM, TCP_IN_PALM, Robot, home_posture
from handover_tutorial.sim.scene import (
    BOTTLE_WEIGHT,
    ArmControl,
    Scene,
    WristSensor,
    slip_in_static_hold,
    static_hold,
)
from handover_tutorial.sim.world import World

p = import_pybullet()
PAPER_STIFFNESS = ((275.0, 450.0, 275.0), 2.75)


def test_world_connects_and_always_disconnects():
    with World() as world:
        client = world.client
        assert world.is_open
        assert world.physics_rate == pytest.approx(600.0)
    assert not p.isConnected(physicsClientId=client)
    with pytest.raises(RuntimeError, match="boom"), World() as world:
        client = world.client
        raise RuntimeError("boom")
    assert not p.isConnected(physicsClientId=client)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the window needs X on Linux only")
def test_a_window_without_a_display_is_refused_instead_of_ending_the_process(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    world = World(gui=True)
    with pytest.raises(RuntimeError, match="gui=True needs a display, and DISPLAY is not set"):
        world.open()
    assert not world.is_open


def test_world_rejects_bad_settings():
    with pytest.raises(ValueError, match="0.5"):
        World(time_step=0.5)
    with pytest.raises(ValueError, match="substeps = 0"):
        World(substeps=0)


def test_urdfs_are_found_and_unknown_names_are_refused():
    for name in ("robotiq_hand.urdf", "bottle.urdf", "human_hand.urdf", "table.urdf"):
        assert urdf_path(name).is_file()
    with pytest.raises(ValueError, match="nothing.urdf.*bottle.urdf"):
        urdf_path("nothing.urdf")


def test_an_installed_package_finds_and_lists_its_own_urdfs(tmp_path):
    # As a wheel lays it out: the URDFs inside the package (handover_tutorial/urdf/), no source tree around it.
    import shutil

    import handover_tutorial

    package = Path(handover_tutorial.__file__).parent
    shutil.copytree(package, tmp_path / "handover_tutorial", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(package.parent / "urdf", tmp_path / "handover_tutorial" / "urdf")
    script = ("from handover_tutorial.sim.bullet import urdf_path\n"
              "print(urdf_path('bottle.urdf'))\n"
              "try:\n    urdf_path('nothing.urdf')\nexcept ValueError as error:\n    print(error)\n")
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60, cwd=tmp_path,
                         env={**os.environ, "PYTHONPATH": str(tmp_path)}, check=True).stdout.splitlines()
    assert out[0] == str(tmp_path / "handover_tutorial" / "urdf" / "bottle.urdf")
    assert out[1] == ("no URDF named 'nothing.urdf'; the project's URDFs are: bottle.urdf, human_hand.urdf, "
                      "robotiq_hand.urdf, table.urdf")


def test_importing_the_simulator_keeps_stdout_clean():
    out = subprocess.run(
        [sys.executable, "-c", "import handover_tutorial.sim.episode"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert out.stdout == ""


def test_home_pose_puts_the_hand_frame_as_in_the_paper():
    with World() as world:
        robot = Robot(world, visuals=False)
        robot.reset(np.array(home_posture()), [0.0])
        pos, _, rot, _ = robot.kinematics()
    np.testing.assert_allclose(pos, HOME_POS, atol=1e-3)
    np.testing.assert_allclose(rot, HAND_AXES_WORLD, atol=1e-3)
    assert rot[:, 1] @ np.array([0.0, 0.0, 1.0]) > 0.999  # y carries the weight: it points up


def test_jacobian_matches_pybullets_own_link_velocities():
    with World() as world:
        robot = Robot(world, visuals=False)
        q = np.array(home_posture()) + np.array([0.1, -0.2, 0.15, 0.2, -0.1, 0.3, 0.2])
        dq = np.array([0.3, -0.2, 0.5, 0.1, -0.4, 0.2, 0.6])
        for j, qj, dqj in zip(robot.arm_joints, q, dq, strict=True):
            p.resetJointState(robot.body, j, qj, dqj, physicsClientId=world.client)
        pos, _, _, jac = robot.kinematics()
        state = p.getLinkState(
            robot.body,
            robot.palm,
            computeLinkVelocity=1,
            computeForwardKinematics=1,
            physicsClientId=world.client,
        )
    lin_com, ang = np.array(state[6]), np.array(state[7])
    lin_tcp = lin_com + np.cross(ang, pos - np.array(state[0]))
    np.testing.assert_allclose(jac @ dq, np.concatenate([lin_tcp, ang]), atol=1e-6)


def test_gravity_compensated_torque_control_holds_the_home_pose():
    with World() as world:
        scene = Scene(world, visuals=False)
        p.resetBasePositionAndOrientation(
            scene.bottle, (3.0, 3.0, 0.1), (0, 0, 0, 1), physicsClientId=world.client
        )
        control = ArmControl(scene, *PAPER_STIFFNESS, 200.0, 0.0)
        control.payload = 0.0
        static_hold(scene, control, 1.0, 0.0)
        pos, _, rot, _ = scene.robot.kinematics()
    # With a 275 N/m spring, 1 mm of error would mean 0.3 N of uncompensated gravity.
    np.testing.assert_allclose(pos, HOME_POS, atol=1e-3)
    np.testing.assert_allclose(rot, HAND_AXES_WORLD, atol=1e-3)


def test_torque_limits_are_enforced_in_the_simulation_loop():
    with World() as world:
        scene = Scene(world, visuals=False)
        control = ArmControl(scene, *PAPER_STIFFNESS, 200.0, hand.HOLD_POSITION)
        control.extra_wrench = np.array([5000.0, -5000.0, 5000.0, 500.0, 500.0, 500.0])
        sent = []
        command = scene.robot.command
        scene.robot.command = lambda tau: (sent.append(np.array(tau[:N_ARM])), command(tau))
        for _ in range(3):
            control.step(HOME_POS, np.zeros(3), 255.0)
            world.step()
            applied = sent[-1]  # what went to setJointMotorControlArray(TORQUE_CONTROL)
            unclipped = control.impedance.last_unclipped
            assert np.all(np.abs(applied) <= IIWA14_TORQUE_LIMITS + 1e-9)
            assert np.any(np.abs(unclipped) > IIWA14_TORQUE_LIMITS)  # the wrench did ask for more
            saturated = np.abs(unclipped) > IIWA14_TORQUE_LIMITS
            np.testing.assert_allclose(np.abs(applied[saturated]), IIWA14_TORQUE_LIMITS[saturated])


def _hold(world, duration, counts, with_bottle=True):
    scene = Scene(world, visuals=False)
    if not with_bottle:
        p.resetBasePositionAndOrientation(
            scene.bottle, (3.0, 3.0, 0.1), (0, 0, 0, 1), physicsClientId=world.client
        )
    law = FingerLaw.calibrated(2.5, weight=BOTTLE_WEIGHT)
    control = ArmControl(scene, *PAPER_STIFFNESS, law.f_min, hand.counts_to_position(counts, law.f_min))
    scene.robot.reset(scene.q_home, [hand.HOLD_POSITION if with_bottle else 0.0])
    if not with_bottle:
        control.payload = 0.0
    readings = static_hold(scene, control, duration, counts if with_bottle else 0.0)
    return scene, control, readings


def test_wrist_sensor_reads_the_bottles_weight_in_a_static_hold():
    with World() as world:
        scene, _, with_bottle = _hold(world, 0.3, 255.0)
        rot = scene.robot.kinematics()[2]
    with World() as world:
        _, _, without = _hold(world, 0.3, 0.0, with_bottle=False)
    # The sensor reports in the palm (hand) frame; in the world frame the difference is the bottle's weight.
    delta = rot @ (with_bottle[-25:, :3].mean(axis=0) - without[-25:, :3].mean(axis=0))
    np.testing.assert_allclose(np.abs(delta[2]), BOTTLE_WEIGHT, rtol=0.01)
    assert np.linalg.norm(delta[:2]) < 0.05 * BOTTLE_WEIGHT


def test_interaction_wrench_is_zero_in_the_hold_and_counts_a_lift():
    with World() as world:
        scene, control, readings = _hold(world, 0.4, 255.0)
        sensor = WristSensor()
        rot = scene.robot.kinematics()[2]
        sensor.calibrate(readings[-25:], rot)
        assert np.linalg.norm(sensor.interaction(readings[-1], rot)[:3]) < 0.2
        # Someone lifting the bottle with 6 N: the interaction force points up with about 6 N.
        for _ in range(100):
            bottle_pos = scene.bottle_pose()[0]
            p.applyExternalForce(
                scene.bottle,
                -1,
                (0.0, 0.0, 6.0),
                bottle_pos.tolist(),
                p.WORLD_FRAME,
                physicsClientId=world.client,
            )
            _, _, reading, _, _, rot = control.step(HOME_POS, np.zeros(3), 255.0)
            world.step()
        force_world = rot @ sensor.interaction(reading, rot)[:3]
    np.testing.assert_allclose(force_world, [0.0, 0.0, 6.0], atol=0.6)


def test_the_wrist_torque_is_taken_about_the_palms_centre_and_moved_to_the_wrist_joint_by_its_lever():
    # PyBullet reports the sensor joint's wrench about the palm's centre of mass; the metrics' torque is there,
    # and torque_about_wrist_joint moves it to the joint. A 10 N push towards the person at the bottle's centre
    # must then read as that push's moment about each point.
    with World() as world:
        scene, control, readings = _hold(world, 0.4, 255.0)
        inertial = p.getDynamicsInfo(scene.robot.body, scene.robot.palm, physicsClientId=world.client)[3]
        np.testing.assert_allclose(inertial, TORQUE_POINT_FROM_WRIST_JOINT, atol=1e-9)
        sensor = WristSensor()
        sensor.calibrate(readings[-25:], scene.robot.kinematics()[2])
        push_hand = np.array([10.0, 0.0, 0.0])  # hand x: towards the person
        wrenches = []
        for _ in range(200):
            rot = scene.robot.kinematics()[2]
            p.applyExternalForce(scene.bottle, -1, (rot @ push_hand).tolist(), scene.bottle_pose()[0].tolist(),
                                 p.WORLD_FRAME, physicsClientId=world.client)
            _, _, reading, _, _, rot = control.step(HOME_POS, np.zeros(3), 255.0)
            world.step()
            wrenches.append(sensor.interaction(reading, rot))
    force, torque = np.mean(wrenches[-50:], axis=0).reshape(2, 3)
    np.testing.assert_allclose(force, push_hand, atol=0.3)
    lever = TCP_IN_PALM  # the bottle's centre from the wrist joint, in the hand frame
    about_centre = np.cross(lever - np.array(TORQUE_POINT_FROM_WRIST_JOINT), force)
    about_joint = np.cross(lever, force)
    np.testing.assert_allclose(torque, about_centre, atol=0.05 * np.linalg.norm(about_centre))
    moved = torque_about_wrist_joint(force[None], torque[None])[0]
    np.testing.assert_allclose(moved, about_joint, atol=0.05 * np.linalg.norm(about_joint))
    assert np.linalg.norm(moved) > 1.4 * np.linalg.norm(torque)  # 80 mm more lever on a 123 mm one


def test_the_damping_is_critical_for_the_arm_and_less_with_the_bottle_held_rigidly():
    # What scene.py states: D is computed from the robot's own inertia; the bottle's mass and inertia (a body
    # of its own) would lower the damping ratios of the fastest modes if the bottle were part of the hand.
    from handover_tutorial import params
    from handover_tutorial.sim import impedance

    si = params.to_si(params.INITIAL_MEAN)
    with World() as world:
        scene = Scene(world, visuals=False)
        robot = scene.robot
        _, _, rot, jac = robot.kinematics()
        mass = robot.mass_matrix(robot.read()[0])[:N_ARM, :N_ARM]
        bottle_mass, _, inertia_local = p.getDynamicsInfo(scene.bottle, -1, physicsClientId=world.client)[:3]
        bottle_rot = np.array(p.getMatrixFromQuaternion(scene.bottle_pose()[1])).reshape(3, 3)
    task = impedance.task_inertia(jac, mass)
    stiffness = impedance.rotate_gains(
        impedance.stiffness_matrix([si["stiffness_x"], si["stiffness_y"], si["stiffness_z"]], si["stiffness_rot"]),
        rot)
    damping = impedance.critical_damping(stiffness, task)
    held = task.copy()
    held[:3, :3] += bottle_mass * np.eye(3)
    held[3:, 3:] += bottle_rot @ np.diag(inertia_local) @ bottle_rot.T

    def modes(inertia):  # (frequency in Hz, damping ratio) of each mode of Λ ë + D ė + P e = 0, slowest first
        a = np.block([[np.zeros((6, 6)), np.eye(6)],
                      [-np.linalg.solve(inertia, stiffness), -np.linalg.solve(inertia, damping)]])
        poles = np.linalg.eigvals(a)
        poles = poles[np.argsort(np.abs(poles))][::2]  # one of each (nearly) repeated or conjugate pair
        return np.abs(poles) / (2 * np.pi), -poles.real / np.abs(poles)

    _, alone = modes(task)
    np.testing.assert_allclose(alone, 1.0, atol=1e-3)
    frequency, ratio = modes(held)
    assert np.all(ratio[:3] > 0.93) and np.all(frequency[3:] > 1.2)
    np.testing.assert_allclose(np.sort(ratio[3:]), [0.43, 0.66, 0.81], atol=0.02)


def test_static_hold_does_not_slip_for_five_seconds_at_the_hold_command():
    law = FingerLaw.calibrated(2.5, weight=BOTTLE_WEIGHT)
    counts = law.command(BOTTLE_WEIGHT)  # what the law commands while the robot carries the whole weight
    with World() as world:
        scene, _, _ = _hold(world, 0.2, counts)
        start = scene.bottle_pose()[0] - scene.robot.kinematics()[0]
    with World() as world:
        scene, control, _ = _hold(world, 5.0, counts)
        end = scene.bottle_pose()[0] - scene.robot.kinematics()[0]
    assert np.linalg.norm(end - start) < 5e-4  # the bottle stays put in the hand: no slip within 0.5 mm


def test_f_min_is_the_closure_that_just_holds():
    # The calibrated squeeze holds (creeps less than 1 mm in a second); 1 mm less lets the bottle slide away.
    assert slip_in_static_hold(hand.HOLD_SQUEEZE, 1.0) < 1e-3
    assert slip_in_static_hold(hand.HOLD_SQUEEZE - 1e-3, 1.0) > 0.05


def test_grip_force_grows_with_the_command_beyond_the_touch_and_saturates():
    law = FingerLaw.calibrated(2.5, weight=BOTTLE_WEIGHT)
    at = [
        hand.static_grip_force(hand.counts_to_position(c, law.f_min)) for c in (0.0, law.f_min, 230.0, 255.0)
    ]
    assert at[0] == 0.0  # open: no grip
    assert at[1] == pytest.approx(hand.FINGER_STIFFNESS * hand.HOLD_SQUEEZE)  # f_min: the calibrated hold
    assert at[1] < at[2] <= at[3] <= hand.FINGER_FORCE_LIMIT


def test_the_installed_pybullet_weighs_a_payload_held_by_a_torque_controlled_hinge_right():
    from handover_tutorial.sim.bullet import weigh_a_held_payload

    reading, weight = weigh_a_held_payload()
    assert reading == pytest.approx(weight, rel=1e-6)


def test_a_pybullet_that_reads_joint_forces_wrong_is_refused_with_what_to_install(monkeypatch, capsys):
    from handover_tutorial import cli
    from handover_tutorial.sim import bullet

    # What pybullet 3.2.6 reads in the check: the hinge's motor torque counted into the payload's joint too.
    monkeypatch.setattr(bullet, "weigh_a_held_payload", lambda: (28.80, 14.715))
    bullet.check_joint_reaction_forces.cache_clear()
    try:
        with pytest.raises(bullet.FaultyPyBullet, match=r"weighed 28.80 N instead of 14.71 N.*pybullet>=3.2.7"):
            World().open()
        assert cli.main(["episode", "--speed", "0.5"]) == 1
        shown = capsys.readouterr().err.strip().splitlines()
        assert len(shown) == 1 and shown[0].startswith("error: pybullet ") and "3.2.7" in shown[0]
    finally:
        bullet.check_joint_reaction_forces.cache_clear()
