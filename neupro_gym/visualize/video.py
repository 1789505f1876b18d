"""MP4 videos from BGR frames, through OpenCV's ``mp4v`` codec (MPEG-4 Part 2: desktop players
such as VLC, mpv or QuickTime play it; browsers want H.264, which OpenCV's wheels do not ship).

>>> import numpy as np
>>> frames = [np.full((64, 64, 3), k * 20, np.uint8) for k in range(10)]
>>> write_video("/tmp/neupro_doctest.mp4", frames, fps=5)
10
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import cv2
import numpy as np


def write_video(path: str | Path, frames: Iterable[np.ndarray], fps: float = 10.0) -> int:
    """Write ``frames`` (BGR uint8, all of the first frame's size; any iterable, so a long
    episode can stream) to the MP4 at ``path``; returns the number of frames written. An odd
    width or height is padded by one edge pixel (the codec needs even sizes).

    Raises ``ValueError`` naming the first frame of another shape or type, or when there is
    no frame, and ``OSError`` when OpenCV cannot open the file for writing.
    """
    path = Path(path)
    if fps <= 0:
        raise ValueError(f"fps must be positive, got {fps}")
    writer, shape, count = None, None, 0
    try:
        for k, frame in enumerate(frames):
            frame = np.asarray(frame)
            if shape is None:
                if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
                    raise ValueError(
                        f"frame 0: need (H, W, 3) uint8 BGR, got {frame.shape} {frame.dtype}"
                    )
                shape = frame.shape
                path.parent.mkdir(parents=True, exist_ok=True)
                size = (shape[1] + shape[1] % 2, shape[0] + shape[0] % 2)
                writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
                if not writer.isOpened():
                    raise OSError(f"{path}: OpenCV cannot write an mp4v video here")
            elif frame.shape != shape or frame.dtype != np.uint8:
                raise ValueError(
                    f"frame {k}: shape {frame.shape} {frame.dtype}, but frame 0 is {shape} uint8"
                )
            pad = ((0, shape[0] % 2), (0, shape[1] % 2), (0, 0))
            writer.write(np.ascontiguousarray(np.pad(frame, pad, mode="edge")))
            count += 1
    finally:
        if writer is not None:
            writer.release()
    if count == 0:
        raise ValueError(f"{path}: no frames to write")
    return count
