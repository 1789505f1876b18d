"""Learning curves of training runs side by side: return, episode cost, lambda and each rule's
episode cost over timesteps, read from SB3's ``progress.csv`` and drawn with OpenCV, one colour
per run, or per group of runs (seeds of one variant: the mean line in a band from the lowest to
the highest seed).

>>> import tempfile
>>> from pathlib import Path
>>> run = Path(tempfile.mkdtemp())
>>> _ = (run / "progress.csv").write_text(
...     "time/total_timesteps,rollout/ep_rew_mean,safety/ep_cost,safety/lambda\\n"
...     "512,0.1,2.0,0.05\\n1024,0.4,1.0,0.2\\n1536,0.5,0.0,0.3\\n")
>>> plot_runs([run]).shape
(420, 1440, 3)
>>> group_name(Path("runs/ppo-lag-oracle_s3"))
'ppo-lag-oracle'

"""

from __future__ import annotations

import csv
import json
import math
import re
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

PANELS = (
    ("return", "rollout/ep_rew_mean"),
    ("episode cost", "safety/ep_cost"),
    ("lambda", "safety/lambda"),
)
RULE_KEY = re.compile(r"^rules/(.+)/ep_cost$")
NEGLIGIBLE = 0.1  # a rule whose episode cost never reaches it gets no panel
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
    """Round tick values (1, 2 or 5 x 10^k apart) covering ``[low, high]`` in about ``count``;
    never below 0 when ``low`` is not."""
    if not high > low:
        low, high = (low, low + 1.0) if low >= 0 else (low - 0.5, high + 0.5)
    raw = (high - low) / count
    magnitude = 10 ** math.floor(math.log10(raw))
    step = next(base * magnitude for base in (1, 2, 5, 10) if base * magnitude >= raw)
    return np.arange(math.floor(low / step), math.ceil(high / step) + 1) * step


def group_name(run_dir: Path) -> str:
    """A run's group: its folder name without the ``_s<seed>`` suffix."""
    return re.sub(r"_s\d+$", "", run_dir.name or str(run_dir))


Series = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]  # x, mean, low, high


def plot_runs(
    run_dirs: Sequence[str | Path],
    path: str | Path | None = None,
    panel_size: tuple[int, int] = (480, 420),
    bands: bool = True,
) -> np.ndarray:
    """Draw the ``PANELS`` and one panel per rule that cost something in any run (an episode
    cost of ``NEGLIGIBLE`` or more) as a BGR image, four panels a row; write a PNG to ``path``.

    With ``bands`` the runs of one group (:func:`group_name`: the seeds of a variant) are drawn
    as their mean with a band from the lowest to the highest seed. The cost panel shows each
    Lagrangian run's cost limit (from its ``config.json``) dashed; a run without a column (plain
    PPO has no lambda) is left out of that panel.
    """
    if not run_dirs:
        raise ValueError("plot_runs needs at least one run folder")
    folders = [Path(d) for d in run_dirs]
    names = [group_name(d) if bands else d.name or str(d) for d in folders]
    columns = [read_progress(d) for d in folders]
    groups: dict[str, list[int]] = {}
    for k, name in enumerate(names):
        groups.setdefault(name, []).append(k)
    limits = {names[k]: _cost_limit(d) for k, d in enumerate(folders)}
    rules = sorted(
        {m.group(1) for c in columns for key in c if (m := RULE_KEY.match(key))}
        - {rule for rule in _rule_columns(columns) if _all_zero(columns, rule)}
    )
    panels = [*PANELS, *((f"rule {rule}: episode cost", f"rules/{rule}/ep_cost") for rule in rules)]
    images = []
    for title, key in panels:
        series = {
            name: line
            for name, members in groups.items()
            if (line := _series([columns[k] for k in members], key)) is not None
        }
        on_total = key == "safety/ep_cost"  # the limit bounds the total, not one rule's cost
        shown = [limits[n] for n in series if limits[n] is not None] if on_total else []
        images.append(_panel(title, key, list(groups), series, shown, panel_size))
    rows = [images[i : i + 4] for i in range(0, len(images), 4)]
    blank = np.full_like(images[0], 255)
    rows[-1] += [blank] * (len(rows[0]) - len(rows[-1]))
    image = np.concatenate([np.concatenate(row, axis=1) for row in rows], axis=0)
    if path is not None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        if not cv2.imwrite(str(path), image):
            raise OSError(f"{path}: could not write the plot")
    return image


def _rule_columns(columns: list[dict[str, np.ndarray]]) -> set[str]:
    return {m.group(1) for c in columns for key in c if (m := RULE_KEY.match(key))}


def _all_zero(columns: list[dict[str, np.ndarray]], rule: str) -> bool:
    """Whether a rule's episode cost stays below ``NEGLIGIBLE`` in every run (a learned
    model's costs are probabilities, never exactly 0)."""
    key = f"rules/{rule}/ep_cost"
    return all(np.nan_to_num(c[key]).max(initial=0.0) < NEGLIGIBLE for c in columns if key in c)


def _series(members: list[dict[str, np.ndarray]], key: str) -> Series | None:
    """The mean, lowest and highest of ``key`` over the runs of one group, on the first run's
    timesteps (the others interpolated)."""
    lines = []
    for columns in members:
        if key in columns and X_KEY in columns:
            keep = np.isfinite(columns[key]) & np.isfinite(columns[X_KEY])
            if keep.any():
                lines.append((columns[X_KEY][keep], columns[key][keep]))
    if not lines:
        return None
    x = lines[0][0]
    ys = np.stack([np.interp(x, xs, ys) for xs, ys in lines])
    return x, ys.mean(axis=0), ys.min(axis=0), ys.max(axis=0)


def _cost_limit(run_dir: str | Path) -> float | None:
    config = Path(run_dir) / "config.json"
    if not config.is_file():
        return None
    stored = json.loads(config.read_text())
    return stored.get("cost_limit") if stored.get("algo", "ppo") != "ppo" else None


def _panel(
    title: str,
    key: str,
    names: list[str],
    series: dict[str, Series],
    limits: list[float],
    size: tuple[int, int],
) -> np.ndarray:
    width, height = size
    image = np.full((height, width, 3), 255, np.uint8)
    left, right, upper = 64, width - 16, 40
    lower = height - 58 - 18 * ((len(names) + 1) // 2)
    _text(image, title, (left, 26), 0.6, INK, 2)
    if not series:
        _text(image, f"no {key} in these runs", (left, height // 2), 0.5, FAINT)
        return image
    xs = np.concatenate([line[0] for line in series.values()])
    lows = [line[2] for line in series.values()] + [np.array(limits, float)]
    highs = [line[3] for line in series.values()] + [np.array(limits, float)]
    x_ticks = nice_ticks(0.0, xs.max())
    y_ticks = nice_ticks(np.concatenate(lows).min(), np.concatenate(highs).max())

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
    for name, (x, mean, low, high) in series.items():
        colour = PALETTE[names.index(name) % len(PALETTE)]
        if (high > low).any():
            band = [point(a, b) for a, b in zip(x, high, strict=True)]
            band += [point(a, b) for a, b in zip(x[::-1], low[::-1], strict=True)]
            shade = image.copy()
            cv2.fillPoly(shade, [np.array(band, np.int32)], colour, cv2.LINE_AA)
            cv2.addWeighted(shade, 0.18, image, 0.82, 0, dst=image)
        points = np.array([point(a, b) for a, b in zip(x, mean, strict=True)], np.int32)
        cv2.polylines(image, [points], False, colour, 2, cv2.LINE_AA)
        if len(points) < 20:  # a short run: mark its few rollouts
            for p in points:
                cv2.circle(image, (int(p[0]), int(p[1])), 3, colour, -1, cv2.LINE_AA)
    for k, name in enumerate(names):
        column, row = left + (k % 2) * (right - left) // 2, lower + 62 + 18 * (k // 2)
        cv2.line(image, (column, row - 4), (column + 20, row - 4), PALETTE[k % len(PALETTE)], 3)
        _text(image, name[:28], (column + 26, row), 0.42, INK)
    return image


def _text(image, text, origin, scale, colour, thickness=1) -> None:
    cv2.putText(image, text, origin, FONT, scale, colour, thickness, cv2.LINE_AA)
