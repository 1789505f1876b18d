"""MP4 videos from BGR frames: H.264 in yuv420p with the index at the front (``+faststart``),
which browsers, chat and wiki previews play, through the ffmpeg that the ``imageio-ffmpeg``
wheel ships (no system ffmpeg needed).

>>> import numpy as np
>>> frames = [np.full((64, 64, 3), k * 20, np.uint8) for k in range(10)]
>>> write_video("/tmp/neupro_doctest.mp4", frames, fps=5)
10
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np

QUALITY = 7  # imageio-ffmpeg's 0-10 scale (x264's crf about 20): sharp text at small sizes


def write_video(path: str | Path, frames: Iterable[np.ndarray], fps: float = 10.0) -> int:
    """Write ``frames`` (BGR uint8, all of the first frame's size; any iterable, so a long
    episode can stream) to the H.264 MP4 at ``path``; returns the number of frames written. An
    odd width or height is padded by one edge pixel (yuv420p needs even sizes).

    Raises ``ValueError`` naming the first frame of another shape or type, or when there is
    no frame, and ``OSError`` when ffmpeg cannot write the file.
    """
    import imageio_ffmpeg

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
                writer = imageio_ffmpeg.write_frames(
                    str(path), size, fps=fps, codec="libx264", pix_fmt_out="yuv420p",
                    quality=QUALITY, macro_block_size=1, ffmpeg_log_level="error",
                    output_params=["-movflags", "+faststart"],
                )  # fmt: skip
                writer.send(None)  # start ffmpeg
            elif frame.shape != shape or frame.dtype != np.uint8:
                raise ValueError(
                    f"frame {k}: shape {frame.shape} {frame.dtype}, but frame 0 is {shape} uint8"
                )
            pad = ((0, shape[0] % 2), (0, shape[1] % 2), (0, 0))
            rgb = np.pad(frame[..., ::-1], pad, mode="edge")
            try:
                writer.send(np.ascontiguousarray(rgb))
            except OSError as error:
                raise OSError(f"{path}: ffmpeg could not write frame {k}: {error}") from None
            count += 1
    finally:
        if writer is not None:
            try:
                writer.close()
            except (OSError, RuntimeError) as error:
                raise OSError(f"{path}: ffmpeg could not finish the video: {error}") from None
    if count == 0:
        raise ValueError(f"{path}: no frames to write")
    return count
