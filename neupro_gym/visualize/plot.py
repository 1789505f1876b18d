"""Each rule's cost over an episode, one strip per rule on a shared step axis, drawn with OpenCV
(no plotting library): rules whose costs coincide (crisp 0/1 costs often do) stay readable.

>>> image = plot_costs({"close": [0.0, 0.2, 0.9, 0.4], "pointing": [0.0, 0.0, 0.1, 0.7]},
...                    "/tmp/neupro_doctest_costs.png")
>>> image.shape
(212, 960, 3)
"""

from __future__ import annotations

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
TOP, BOTTOM = 44, 48  # pixels above the first strip (title) and below the last (step axis)


def plot_costs(
    costs: Mapping[str, Sequence[float]],
    path: str | Path | None = None,
    threshold: float | None = 0.5,
    width: int = 960,
    strip: int = 60,
    title: str = "cost per rule",
) -> np.ndarray:
    """Plot ``rule -> cost per step`` (all of one length): one ``strip`` pixels high band per
    rule with its name and peak, the cost filled under its line, a dashed line at
    ``threshold``; one step axis below. Writes a PNG to ``path`` when given; returns the BGR
    image (``width`` wide).

    Costs above 1 (a summed aggregate) scale every strip to the largest cost. Raises
    ``ValueError`` for no rules, series of different lengths, or a value that is not a
    finite number (naming the rule and step).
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
    top = max(1.0, max(float(v.max()) for v in series.values()))
    name_width = max(cv2.getTextSize(rule, FONT, 0.5, 1)[0][0] for rule in series)
    left, right = name_width + 20, width - 110
    if right - left < 100 or strip < 24:
        raise ValueError(f"width {width} or strip {strip} leaves no room; give larger ones")
    height = TOP + strip * len(series) + BOTTOM
    image = np.full((height, width, 3), 255, np.uint8)

    def x_of(step: float) -> int:
        return round(left + (right - left) * (step / max(steps - 1, 1)))

    _text(image, title, (left, 28), 0.6, INK, 2)
    for k, (rule, values) in enumerate(series.items()):
        colour = PALETTE[k % len(PALETTE)]
        lower, upper = TOP + strip * (k + 1) - 6, TOP + strip * k + 6

        def y_of(value: float, lower=lower, upper=upper) -> int:
            return round(lower - (lower - upper) * (value / top))

        cv2.rectangle(image, (left, upper), (right, lower), GRID, 1)
        if threshold is not None and 0 <= threshold <= top:
            _dashed(image, left, right, y_of(threshold))
        points = np.array([[x_of(s), y_of(v)] for s, v in enumerate(values)], np.int32)
        if steps == 1:
            cv2.circle(image, tuple(points[0]), 4, colour, -1, cv2.LINE_AA)
        else:
            area = np.vstack([points, [[points[-1][0], lower], [points[0][0], lower]]])
            fill = image.copy()
            cv2.fillPoly(fill, [area], colour)
            cv2.addWeighted(fill, 0.25, image, 0.75, 0, dst=image)
            cv2.polylines(image, [points], False, colour, 2, cv2.LINE_AA)
        middle = (upper + lower) // 2 + 5
        _text(image, rule, (10, middle), 0.5, INK)
        _text(image, f"peak {values.max():.2f}", (right + 10, middle), 0.45, INK)
    axis = TOP + strip * len(series)
    for step in range(0, steps, _tick(steps)):
        cv2.line(image, (x_of(step), axis - 6), (x_of(step), axis), INK, 1)
        label = str(step)
        offset = cv2.getTextSize(label, FONT, 0.45, 1)[0][0] // 2
        _text(image, label, (x_of(step) - offset, axis + 16), 0.45, INK)
    caption = f"step   (each strip: cost 0 to {top:g}"
    caption += ")" if threshold is None else f"; dashed: threshold {threshold:g})"
    _text(image, caption, (left, height - 10), 0.45, INK)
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
