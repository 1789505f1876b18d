"""Learning curves of training runs side by side: return, episode cost and lambda over timesteps,
read from SB3's ``progress.csv`` and drawn with OpenCV, one colour per run.

>>> import tempfile
>>> from pathlib import Path
>>> run = Path(tempfile.mkdtemp())
>>> _ = (run / "progress.csv").write_text(
...     "time/total_timesteps,rollout/ep_rew_mean,safety/ep_cost,safety/lambda\\n"
...     "512,0.1,2.0,0.05\\n1024,0.4,1.0,0.2\\n1536,0.5,0.0,0.3\\n")
>>> plot_runs([run]).shape
(420, 1440, 3)
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

PANELS = (
    ("return", "rollout/ep_rew_mean"),
    ("episode cost", "safety/ep_cost"),
    ("lambda", "safety/lambda"),
)
X_KEY = "time/total_timesteps"
# matplotlib's tab10, in BGR
PALETTE = (
    (180, 119, 31), (14, 127, 255), (44, 160, 44), (40, 39, 214), (189, 103, 148),
    (75, 86, 140), (194, 119, 227), (127, 127, 127), (34, 189, 188), (207, 190, 23),
)  # fmt: skip
INK, GRID, FAINT = (40, 40, 40), (225, 225, 225), (150, 150, 150)
FONT = cv2.FONT_HERSHEY_SIMPLEX


def read_progress(run_dir: str | Path) -> dict[str, np.ndarray]:
    """The columns of a run's ``progress.csv`` as float arrays (nan where a row has no value)."""
    path = Path(run_dir) / "progress.csv"
    if not path.is_file():
        raise FileNotFoundError(f"{run_dir}: no progress.csv (is it a training run folder?)")
    with open(path, newline="", encoding="utf-8") as file:
        rows = list(csv.DictReader(file))
    if not rows:
        raise ValueError(f"{path}: no rows yet (the run has not finished a rollout)")

    def number(text: str | None) -> float:
        try:
            return float(text) if text not in (None, "") else math.nan
        except ValueError:
            return math.nan

    return {key: np.array([number(row.get(key)) for row in rows]) for key in rows[0]}


def nice_ticks(low: float, high: float, count: int = 5) -> np.ndarray:
    """Round tick values (1, 2 or 5 x 10^k apart) covering ``[low, high]`` in about ``count``."""
    if not high > low:
        low, high = low - 0.5, high + 0.5
    raw = (high - low) / count
    magnitude = 10 ** math.floor(math.log10(raw))
    step = next(base * magnitude for base in (1, 2, 5, 10) if base * magnitude >= raw)
    return np.arange(math.floor(low / step), math.ceil(high / step) + 1) * step


def plot_runs(
    run_dirs: Sequence[str | Path],
    path: str | Path | None = None,
    panel_size: tuple[int, int] = (480, 420),
) -> np.ndarray:
    """Draw the ``PANELS`` of every run side by side (BGR image); write a PNG to ``path``.

    The cost panel shows each Lagrangian run's cost limit (from its ``config.json``) dashed;
    a run without a column (plain PPO has no lambda) is left out of that panel.
    """
    if not run_dirs:
        raise ValueError("plot_runs needs at least one run folder")
    runs = [(Path(d).name or str(d), read_progress(d), _cost_limit(d)) for d in run_dirs]
    panels = [_panel(title, key, runs, panel_size) for title, key in PANELS]
    image = np.concatenate(panels, axis=1)
    if path is not None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        if not cv2.imwrite(str(path), image):
            raise OSError(f"{path}: could not write the plot")
    return image


def _cost_limit(run_dir: str | Path) -> float | None:
    config = Path(run_dir) / "config.json"
    if not config.is_file():
        return None
    stored = json.loads(config.read_text())
    return stored.get("cost_limit") if stored.get("algo", "ppo") != "ppo" else None


def _panel(
    title: str,
    key: str,
    runs: list[tuple[str, dict[str, np.ndarray], float | None]],
    size: tuple[int, int],
) -> np.ndarray:
    width, height = size
    image = np.full((height, width, 3), 255, np.uint8)
    left, right, upper = 64, width - 16, 40
    lower = height - 58 - 18 * ((len(runs) + 1) // 2)
    _text(image, title, (left, 26), 0.6, INK, 2)
    series = []
    for k, (name, columns, _) in enumerate(runs):
        if key in columns and X_KEY in columns:
            keep = np.isfinite(columns[key]) & np.isfinite(columns[X_KEY])
            if keep.any():
                series.append((k, name, columns[X_KEY][keep], columns[key][keep]))
    limits = [limit for _, _, limit in runs if limit is not None] if key == "safety/ep_cost" else []
    if not series:
        _text(image, f"no {key} in these runs", (left, height // 2), 0.5, FAINT)
        return image
    xs = np.concatenate([x for *_, x, _ in series])
    ys = np.concatenate([y for *_, y in series] + [np.array(limits, float)])
    x_ticks, y_ticks = nice_ticks(0.0, xs.max()), nice_ticks(ys.min(), ys.max())

    def point(x: float, y: float) -> tuple[int, int]:
        u = (x - x_ticks[0]) / (x_ticks[-1] - x_ticks[0])
        v = (y - y_ticks[0]) / (y_ticks[-1] - y_ticks[0])
        return round(left + u * (right - left)), round(lower - v * (lower - upper))

    for y in y_ticks:
        row = point(x_ticks[0], y)[1]
        cv2.line(image, (left, row), (right, row), GRID, 1)
        _text(image, f"{y:.4g}", (4, row + 5), 0.42, INK)
    for x in x_ticks[:: max(1, len(x_ticks) // 5)]:
        column = point(x, y_ticks[0])[0]
        cv2.line(image, (column, lower), (column, lower + 5), INK, 1)
        label = f"{x / 1000:g}k" if x_ticks[-1] >= 10_000 and x else f"{x:g}"
        _text(image, label, (column - 4 * len(label), lower + 20), 0.42, INK)
    cv2.rectangle(image, (left, upper), (right, lower), INK, 1)
    _text(image, "timesteps", ((left + right) // 2 - 36, lower + 40), 0.45, INK)
    for limit in sorted(set(limits)):
        row = point(0, limit)[1]
        for x in range(left, right, 12):
            cv2.line(image, (x, row), (min(x + 6, right), row), FAINT, 1)
        _text(image, f"limit {limit:g}", (right - 80, row - 5), 0.4, FAINT)
    for k, _, x, y in series:
        colour = PALETTE[k % len(PALETTE)]
        points = np.array([point(a, b) for a, b in zip(x, y, strict=True)], np.int32)
        cv2.polylines(image, [points], False, colour, 2, cv2.LINE_AA)
        if len(points) == 1:
            cv2.circle(image, tuple(int(c) for c in points[0]), 3, colour, -1, cv2.LINE_AA)
    for k, (name, _, _) in enumerate(runs):
        column, row = left + (k % 2) * (right - left) // 2, lower + 62 + 18 * (k // 2)
        cv2.line(image, (column, row - 4), (column + 20, row - 4), PALETTE[k % len(PALETTE)], 3)
        _text(image, name[:28], (column + 26, row), 0.42, INK)
    return image


def _text(image, text, origin, scale, colour, thickness=1) -> None:
    cv2.putText(image, text, origin, FONT, scale, colour, thickness, cv2.LINE_AA)
