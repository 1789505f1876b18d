"""Each rule's cost over an episode, as a line chart drawn with OpenCV (no plotting library).

>>> image = plot_costs({"close": [0.0, 0.2, 0.9, 0.4], "pointing": [0.0, 0.0, 0.1, 0.7]},
...                    "/tmp/neupro_doctest_costs.png")
>>> image.shape
(480, 960, 3)
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import cv2
import numpy as np

from neupro_gym.visualize.draw import FONT
from neupro_gym.visualize.files import write_png

# matplotlib's tab10, in BGR
PALETTE = (
    (180, 119, 31), (14, 127, 255), (44, 160, 44), (40, 39, 214), (189, 103, 148),
    (75, 86, 140), (194, 119, 227), (127, 127, 127), (34, 189, 188), (207, 190, 23),
)  # fmt: skip
INK, GRID, FAINT = (40, 40, 40), (225, 225, 225), (150, 150, 150)


def plot_costs(
    costs: Mapping[str, Sequence[float]],
    path: str | Path | None = None,
    threshold: float | None = 0.5,
    size: tuple[int, int] = (960, 480),
    title: str = "cost per rule",
) -> np.ndarray:
    """Plot ``rule -> cost per step`` (all of one length), a dashed line at ``threshold``, and
    a legend with each rule's peak; write it to ``path`` (a PNG) when given. ``size`` is
    ``(width, height)``. Returns the BGR image.

    Raises ``ValueError`` for no rules, series of different lengths, or a value that is not
    a finite number (naming the rule and step).
    """
    if not costs:
        raise ValueError("plot_costs needs at least one rule's costs")
    series = {rule: np.asarray(values, dtype=np.float64) for rule, values in costs.items()}
    lengths = {rule: v.size for rule, v in series.items()}
    if len(set(lengths.values())) != 1 or 0 in lengths.values():
        raise ValueError(f"every rule needs the same, non-zero number of steps; got {lengths}")
    for rule, values in series.items():
        if not np.isfinite(values).all():
            step = int(np.flatnonzero(~np.isfinite(values))[0])
            raise ValueError(f"rule {rule!r}, step {step}: cost {values[step]} is not finite")
    steps = next(iter(lengths.values()))
    top = max(1.0, math.ceil(max(float(v.max()) for v in series.values()) * 4) / 4)

    width, height = size
    legend = max(cv2.getTextSize(f"{r}  peak 0.00", FONT, 0.45, 1)[0][0] for r in series) + 50
    left, right, upper, lower = 58, width - legend, 40, height - 46
    if right - left < 100 or lower - upper < 80:
        raise ValueError(f"size {size} leaves no room for the plot; give a larger size")
    image = np.full((height, width, 3), 255, np.uint8)

    def x_of(step: float) -> int:
        return round(left + (right - left) * (step / max(steps - 1, 1)))

    def y_of(value: float) -> int:
        return round(lower - (lower - upper) * (value / top))

    for k in range(round(top * 4) + 1):
        value = k / 4
        cv2.line(image, (left, y_of(value)), (right, y_of(value)), GRID, 1)
        _text(image, f"{value:.2f}", (left - 44, y_of(value) + 5), 0.45, INK)
    tick = _tick(steps)
    for step in range(0, steps, tick):
        cv2.line(image, (x_of(step), lower), (x_of(step), lower + 5), INK, 1)
        label = str(step)
        offset = cv2.getTextSize(label, FONT, 0.45, 1)[0][0] // 2
        _text(image, label, (x_of(step) - offset, lower + 22), 0.45, INK)
    cv2.rectangle(image, (left, upper), (right, lower), INK, 1)
    _text(image, "step", ((left + right) // 2 - 16, height - 8), 0.5, INK)
    _text(image, title, (left, 26), 0.6, INK, 2)
    if threshold is not None and 0 <= threshold <= top:
        _dashed(image, left, right, y_of(threshold))
        y = upper + 10 + 24 * len(series)
        _dashed(image, right + 14, right + 38, y)
        _text(image, f"threshold {threshold:.2f}", (right + 44, y + 5), 0.45, INK)

    for k, (rule, values) in enumerate(series.items()):
        colour = PALETTE[k % len(PALETTE)]
        points = np.array([[x_of(s), y_of(v)] for s, v in enumerate(values)], np.int32)
        if steps == 1:
            cv2.circle(image, tuple(points[0]), 4, colour, -1, cv2.LINE_AA)
        else:
            cv2.polylines(image, [points], False, colour, 2, cv2.LINE_AA)
        y = upper + 10 + 24 * k
        cv2.line(image, (right + 14, y), (right + 38, y), colour, 3, cv2.LINE_AA)
        _text(image, f"{rule}  peak {values.max():.2f}", (right + 44, y + 5), 0.45, INK)
    if path is not None:
        write_png(path, image)
    return image


def _tick(steps: int) -> int:
    """A step between x ticks from 1, 2, 5 x 10^k giving at most about ten ticks."""
    for magnitude in range(12):
        for base in (1, 2, 5):
            tick = base * 10**magnitude
            if steps / tick <= 10:
                return tick
    return 10**12


def _dashed(image: np.ndarray, x0: int, x1: int, y: int) -> None:
    for x in range(x0, x1, 10):
        cv2.line(image, (x, y), (min(x + 5, x1), y), FAINT, 1)


def _text(image, text, origin, scale, colour, thickness=1) -> None:
    cv2.putText(image, text, origin, FONT, scale, colour, thickness, cv2.LINE_AA)
