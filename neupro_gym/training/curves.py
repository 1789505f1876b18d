"""Loss and accuracy curves of a training run as one PNG (two panels, train and validation).

>>> from neupro_gym.training.train import History
>>> history = History([0.7, 0.4, 0.3], [0.5, 0.8, 0.9], [0.6, 0.5, 0.45], [0.55, 0.75, 0.8])
>>> draw_curves(history).shape
(300, 800, 3)
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

BLUE, ORANGE, GREY, BLACK = (200, 110, 30), (20, 130, 240), (200, 200, 200), (40, 40, 40)
FONT = cv2.FONT_HERSHEY_SIMPLEX


def _panel(
    series: dict[str, Sequence[float]], title: str, size=(400, 300), best=None, legend="top"
):
    width, height = size
    img = np.full((height, width, 3), 255, np.uint8)
    left, right, top, bottom = 48, 12, 26, 34
    values = [v for s in series.values() for v in s]
    lo, hi = (min(values), max(values)) if values else (0.0, 1.0)
    if hi - lo < 1e-6:
        lo, hi = lo - 0.5, hi + 0.5
    n = max(len(s) for s in series.values()) if series else 1

    def xy(i: int, v: float) -> tuple[int, int]:
        x = left + (width - left - right) * (i / max(n - 1, 1))
        y = top + (height - top - bottom) * (1 - (v - lo) / (hi - lo))
        return round(x), round(y)

    digits = _digits((hi - lo) / 4)
    for k in range(5):
        v = lo + (hi - lo) * k / 4
        y = xy(0, v)[1]
        cv2.line(img, (left, y), (width - right, y), GREY, 1)
        cv2.putText(img, f"{v:.{digits}f}", (4, y + 4), FONT, 0.35, BLACK, 1, cv2.LINE_AA)
    for k in range(0, n, max(n // 5, 1)):
        x = xy(k, lo)[0]
        cv2.putText(img, str(k + 1), (x - 4, height - 18), FONT, 0.35, BLACK, 1, cv2.LINE_AA)
    cv2.putText(img, "epoch", (width // 2 - 16, height - 4), FONT, 0.38, BLACK, 1, cv2.LINE_AA)
    cv2.putText(img, title, (left, 16), FONT, 0.45, BLACK, 1, cv2.LINE_AA)
    if best is not None and n > 1:
        x = xy(best, lo)[0]
        cv2.line(img, (x, top), (x, height - bottom), (120, 120, 120), 1, cv2.LINE_4)
    for k, ((name, s), colour) in enumerate(zip(series.items(), (BLUE, ORANGE), strict=False)):
        points = np.array([xy(i, v) for i, v in enumerate(s)], np.int32)
        if len(points) > 1:
            cv2.polylines(img, [points], False, colour, 2, cv2.LINE_AA)
        elif len(points):
            cv2.circle(img, tuple(points[0]), 3, colour, -1)
        y = top + 14 + 14 * k if legend == "top" else height - bottom - 8 - 14 * (1 - k)
        cv2.line(img, (width - 110, y - 4), (width - 90, y - 4), colour, 2)
        cv2.putText(img, name, (width - 86, y), FONT, 0.38, BLACK, 1, cv2.LINE_AA)
    return img


def _digits(step: float) -> int:
    """Decimals that tell grid lines ``step`` apart (two at least).

    >>> _digits(0.25), _digits(0.0013)
    (2, 4)
    """
    return max(2, int(np.ceil(-np.log10(step))) + 1) if step > 0 else 2


def draw_curves(history) -> np.ndarray:
    """The two panels side by side (BGR): masked BCE loss and rule accuracy per epoch."""
    loss = {"train": history.train_loss}
    accuracy = {"train": history.train_accuracy}
    if history.val_loss:
        loss["validation"], accuracy["validation"] = history.val_loss, history.val_accuracy
    best = history.best_epoch if history.val_loss else None
    return np.hstack(
        [
            _panel(loss, "loss (train: + atom and sparsity terms)", best=best),
            _panel(accuracy, "rule accuracy (active rules)", best=best, legend="bottom"),
        ]
    )


def save_curves(history, path: str | Path) -> Path:
    """Write :func:`draw_curves` to ``path`` (PNG)."""
    path = Path(path)
    cv2.imwrite(str(path), draw_curves(history))
    return path
