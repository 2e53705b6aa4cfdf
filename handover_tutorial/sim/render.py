"""Replays of a recorded episode as images (chapter 4, and the rating widget of chapter 9).

:func:`render_frames` rebuilds the scene in a fresh ``p.DIRECT`` world, puts every body at its recorded pose
(joint angles, finger position, bottle pose, the person's hand) and draws it with PyBullet's software renderer
(``ER_TINY_RENDERER``: no GPU, no display). :func:`save_gif` writes the frames as an animated GIF with Pillow.
Nothing is simulated here: a replay shows exactly what the episode recorded.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..files import write_whole
from ..replay import check_fps, check_frame_size, frames_to_gif
from .bullet import import_pybullet
from .record import Episode
from .scene import Scene
from .world import World

p = import_pybullet()

#: Camera: looking at the handover point from the person's side and a little above (m, degrees).
CAMERA_TARGET = (0.8, 0.0, 1.0)
CAMERA_DISTANCE = 0.9
CAMERA_YAW = 110.0
CAMERA_PITCH = -15.0


def render_frames(
    episode: Episode, width: int = 320, height: int = 240, fps: float = 15.0
) -> list[np.ndarray]:
    """Images (H, W, 3) uint8 of the episode at ``fps`` frames per second of simulated time.

    episode: a recorded :class:`~handover_tutorial.sim.record.Episode`; width, height: pixels (16-1920,
    :mod:`handover_tutorial.replay`); fps: frames per simulated second (0 < fps <= 50). Returns at least one
    frame.
    """
    width, height = check_frame_size(width, height)
    fps = check_fps(fps)
    time = np.asarray(episode.time)
    if time.size == 0:
        raise ValueError("the episode has no samples to replay")
    times = np.arange(time[0], time[-1] + 1e-9, 1.0 / fps)
    rows = np.searchsorted(time, times, side="left").clip(0, time.size - 1)
    frames = []
    with World() as world:
        c = world.client
        scene = Scene(world)
        human = world.load_urdf("human_hand.urdf", pos=episode.human_hand_pos[0].tolist())
        plane = p.loadURDF("plane.urdf", physicsClientId=c)
        p.changeVisualShape(plane, -1, rgbaColor=(0.85, 0.85, 0.82, 1.0), physicsClientId=c)
        view = p.computeViewMatrixFromYawPitchRoll(
            CAMERA_TARGET, CAMERA_DISTANCE, CAMERA_YAW, CAMERA_PITCH, 0.0, 2, physicsClientId=c
        )
        proj = p.computeProjectionMatrixFOV(50.0, width / height, 0.05, 10.0, physicsClientId=c)
        robot = scene.robot
        for row in rows:
            robot.reset(episode.joint_positions[row], episode.finger_positions[row])
            p.resetBasePositionAndOrientation(
                scene.bottle,
                episode.bottle_pos[row].tolist(),
                episode.bottle_orn[row].tolist(),
                physicsClientId=c,
            )
            p.resetBasePositionAndOrientation(
                human, episode.human_hand_pos[row].tolist(), _human_orn(episode, row), physicsClientId=c
            )
            _, _, rgba, _, _ = p.getCameraImage(
                int(width), int(height), view, proj, renderer=p.ER_TINY_RENDERER, physicsClientId=c
            )
            frames.append(
                np.asarray(rgba, dtype=np.uint8).reshape(int(height), int(width), 4)[:, :, :3].copy()
            )
    return frames


def _human_orn(episode: Episode, row: int):
    orn = episode.extra.get("human_hand_orn")
    return (0.0, 0.0, 0.0, 1.0) if orn is None else tuple(float(v) for v in orn[row])


def save_gif(frames: list[np.ndarray], path, fps: float = 15.0) -> Path:
    """Write frames (each (H, W, 3) uint8) as an animated GIF at ``fps`` frames a second (0 < fps <= 50),
    whole or not at all; returns the path."""
    fps = check_fps(fps)
    path = Path(path)
    if path.suffix.lower() != ".gif":
        raise ValueError(f"path = {str(path)!r} must be a file name ending in .gif")
    gif = frames_to_gif([np.asarray(f, dtype=np.uint8) for f in frames], fps)
    write_whole(path, lambda part: part.write_bytes(gif))
    return path
