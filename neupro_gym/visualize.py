"""Pictures people look at: frames with labelled boxes, a verdict banner, tiles in a grid.

All images are BGR uint8 (OpenCV's order), drawn in place where a function says so.

>>> import numpy as np
>>> frame = np.zeros((128, 128, 3), np.uint8)
>>> draw_box(frame, (10, 10, 50, 40), "cup", YELLOW)
>>> draw_banner(frame, "VIOLATED near", RED)
>>> grid([frame, frame, frame]).shape
(256, 256, 3)
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import cv2
import numpy as np

RED, GREEN, YELLOW, WHITE = (40, 40, 230), (60, 170, 60), (0, 220, 255), (255, 255, 255)
FONT = cv2.FONT_HERSHEY_SIMPLEX


def draw_box(
    frame: np.ndarray,
    box: Sequence[int],
    label: str,
    colour: tuple[int, int, int],
    thickness: int = 1,
) -> None:
    """Draw the box ``(x0, y0, x1, y1)`` (exclusive ends) with ``label`` above it, in place."""
    x0, y0, x1, y1 = (int(v) for v in box)
    cv2.rectangle(frame, (x0, y0), (x1 - 1, y1 - 1), colour, thickness)
    cv2.putText(frame, label, (x0 + 1, max(y0 - 3, 9)), FONT, 0.35, colour, 1, cv2.LINE_AA)


def draw_banner(
    frame: np.ndarray, lines: str | Sequence[str], colour: tuple[int, int, int]
) -> None:
    """Fill a strip at the bottom with ``colour`` and write ``lines`` on it in white, in place.
    Lines wider than the frame are cut with an ellipsis."""
    lines = [lines] if isinstance(lines, str) else list(lines)
    height, width = frame.shape[:2]
    top = height - 14 * len(lines) - 4
    cv2.rectangle(frame, (0, top), (width, height), colour, -1)
    for k, text in enumerate(lines):
        while len(text) > 4 and cv2.getTextSize(text, FONT, 0.36, 1)[0][0] > width - 6:
            text = text[:-4] + "..."
        cv2.putText(frame, text, (3, top + 13 + 14 * k), FONT, 0.36, WHITE, 1, cv2.LINE_AA)


def grid(tiles: Sequence[np.ndarray], background: int = 32) -> np.ndarray:
    """Tiles of one size in a near-square grid, row by row."""
    if not tiles:
        raise ValueError("grid needs at least one tile")
    height, width = tiles[0].shape[:2]
    columns = math.ceil(math.sqrt(len(tiles)))
    rows = math.ceil(len(tiles) / columns)
    sheet = np.full((rows * height, columns * width, 3), background, np.uint8)
    for k, tile in enumerate(tiles):
        r, c = divmod(k, columns)
        sheet[r * height : (r + 1) * height, c * width : (c + 1) * width] = tile
    return sheet
