"""Writing pictures: a PNG whose folder is made first, and an error when OpenCV cannot write it.

>>> import numpy as np
>>> write_png("/tmp/neupro_doctest/tile.png", np.zeros((8, 8, 3), np.uint8))
PosixPath('/tmp/neupro_doctest/tile.png')
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np


def write_png(path: str | Path, image: np.ndarray) -> Path:
    """Write the BGR (or grey) ``image`` to ``path``, making its folder; returns the path.
    Raises ``OSError`` naming the path when the file cannot be written."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), image):
        raise OSError(f"{path}: could not write the image")
    return path
