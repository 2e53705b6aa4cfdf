"""What a replay of an episode may be (chapters 4 and 9), and its animated GIF (chapter 9's panel,
``episode --gif``), without PyBullet.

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
#: Rendered frames per simulated second: (0, FPS_MAX]. A GIF stores its delays in whole hundredths of a second,
#: and browsers show a delay under two hundredths as ten, so 50 frames a second is the fastest a replay plays at
#: its true speed.
FPS_MAX = 50.0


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


def frames_to_gif(frames: Sequence[np.ndarray], fps: float = 15.0, loop: bool = True, comment: bytes = b"") -> bytes:
    """An animated GIF of ``frames``: (H, W, 3) uint8 RGB images, all the same size; fps in Hz.

    loop: True for a GIF that plays again and again (a file to keep), False for one that plays once and stops
    on its last frame (the rating panel's: moving content that starts by itself should not go on for ever);
    comment: stored in the GIF and not shown, so that the same frames with another comment give other bytes.
    Raises ValueError for no frames, a wrong shape or dtype, mixed sizes, or fps outside (0, FPS_MAX].
    """
    from PIL import Image

    fps = check_fps(fps)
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
    # Without a loop count (the NETSCAPE2.0 extension) a browser plays the animation once.
    extra = {"loop": 0} if loop else {}
    if comment:
        extra["comment"] = bytes(comment)
    images[0].save(
        buffer, format="GIF", save_all=True, append_images=images[1:], duration=gif_delays(len(images), fps),
        **extra,
    )
    return buffer.getvalue()


def gif_delays(n_frames: int, fps: float) -> list[int]:
    """Each frame's delay in milliseconds, whole hundredths of a second as a GIF stores them, chosen so that frame
    k ends at k/fps seconds to the nearest hundredth: 15 frames a second take 70, 60 and 70 ms in turn, and the
    replay keeps the episode's pace (one delay of 1000/fps ms, cut to whole hundredths, would play it fast)."""
    ends = np.rint(np.arange(1, n_frames + 1) * 100.0 / fps).astype(int)
    return [10 * int(d) for d in np.diff(ends, prepend=0)]
