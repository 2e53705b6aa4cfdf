"""What a replay of an episode may be, and its animated GIF (chapters 4 and 9), without PyBullet.

:func:`handover_tutorial.sim.render.render_frames` draws the frames; the rating panel of chapter 9 and
``python -m handover_tutorial episode --gif`` show them as a GIF made here. The limits live in one place, so
that a size or a rate the chapter 9 session accepts is one the renderer accepts too.
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence

import numpy as np

from handover_tutorial import params

#: Width and height of a rendered frame in pixels: the software renderer's cost grows with the area.
FRAME_PIXELS_MIN = 16
FRAME_PIXELS_MAX = 1920
#: Rendered frames per simulated second: (0, FPS_MAX].
FPS_MAX = 60.0
#: A GIF stores its delays in hundredths of a second, so it cannot play faster than this (frames a second).
GIF_FPS_MAX = 100.0


def check_frame_size(width, height) -> tuple[int, int]:
    """(width, height) as whole pixels in [FRAME_PIXELS_MIN, FRAME_PIXELS_MAX]; ValueError naming them if not."""
    try:
        ok = all(
            not isinstance(v, bool) and int(v) == v and FRAME_PIXELS_MIN <= v <= FRAME_PIXELS_MAX
            for v in (width, height)
        )
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ValueError(
            f"width = {width!r}, height = {height!r} pixels: each must be a whole number in "
            f"[{FRAME_PIXELS_MIN}, {FRAME_PIXELS_MAX}]"
        )
    return int(width), int(height)


def check_fps(fps, limit: float = FPS_MAX) -> float:
    """fps as a float in (0, limit] frames per second; ValueError naming it if not."""
    number = params.as_real(fps)
    if number is None or not (math.isfinite(number) and 0 < number <= limit):
        raise ValueError(f"fps = {fps!r} must be a number of frames per second in (0, {limit:g}]")
    return number


def frames_to_gif(frames: Sequence[np.ndarray], fps: float = 15.0) -> bytes:
    """An endlessly looping animated GIF of ``frames``: (H, W, 3) uint8 RGB images, all the same size; fps in
    Hz.

    Raises ValueError for no frames, a wrong shape or dtype, mixed sizes, or fps outside (0, 100].
    """
    from PIL import Image

    fps = check_fps(fps, GIF_FPS_MAX)
    if len(frames) == 0:
        raise ValueError("frames is empty: an animation needs at least one (H, W, 3) uint8 frame")
    first = np.asarray(frames[0])
    images = []
    for i, frame in enumerate(frames):
        frame = np.asarray(frame)
        if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
            raise ValueError(
                f"frame {i} has shape {frame.shape} and dtype {frame.dtype}; expected (H, W, 3) uint8"
            )
        if frame.shape != first.shape:
            raise ValueError(f"frame {i} has shape {frame.shape}, frame 0 has {first.shape}; all must match")
        images.append(Image.fromarray(frame, "RGB"))
    buffer = io.BytesIO()
    # GIF delays are whole hundredths of a second; PIL rounds the millisecond value itself.
    images[0].save(
        buffer, format="GIF", save_all=True, append_images=images[1:], duration=1000.0 / fps, loop=0
    )
    return buffer.getvalue()
