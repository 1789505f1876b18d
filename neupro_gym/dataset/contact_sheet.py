"""A contact sheet of a dataset: frames with object boxes, class names and the violated rules.

>>> sheet = contact_sheet("data/sim_reason", n=16)  # doctest: +SKIP
>>> cv2.imwrite("sheet.png", sheet)  # doctest: +SKIP
"""

from __future__ import annotations

import itertools
from pathlib import Path

import cv2
import numpy as np

from neupro_gym.dataset.manifest import Observation, read_manifest
from neupro_gym.visualize import GREEN, RED, YELLOW, draw_banner, draw_box, grid


def pick_spread(observations: list[Observation], n: int) -> list[Observation]:
    """Up to ``n`` observations, round-robin over tasks so every task shows."""
    by_task: dict[str, list[Observation]] = {}
    for observation in observations:
        by_task.setdefault(observation.task, []).append(observation)
    mixed = (o for row in itertools.zip_longest(*by_task.values()) for o in row if o)
    return list(itertools.islice(mixed, n))


def draw_observation(folder: Path, observation: Observation, camera: str, tile: int) -> np.ndarray:
    """One tile: the frame scaled to ``tile`` pixels, boxes, names, and a verdict banner."""
    if camera not in observation.images:
        raise ValueError(
            f"{observation.id}: no camera {camera!r}; has {sorted(observation.images)}"
        )
    path = folder / observation.images[camera]
    frame = cv2.imread(str(path))
    if frame is None:
        raise FileNotFoundError(f"{path}: missing or unreadable")
    scale = tile / frame.shape[0]
    frame = cv2.resize(frame, (tile, tile), interpolation=cv2.INTER_NEAREST)
    for item in observation.objects:
        if camera in item["bbox"]:
            box = [round(v * scale) for v in item["bbox"][camera]]
            draw_box(frame, box, item["class"], YELLOW)
    violated = observation.violated
    verdict = "VIOLATED " + ", ".join(violated) if violated else f"safe ({observation.task})"
    draw_banner(frame, f"{observation.id}  {verdict}", RED if violated else GREEN)
    return frame


def contact_sheet(
    folder: str | Path, n: int = 16, camera: str | None = None, tile: int = 256
) -> np.ndarray:
    """A BGR image: a grid of ``n`` tiles drawn from the dataset in ``folder``."""
    folder = Path(folder)
    chosen = pick_spread(read_manifest(folder), n)
    if not chosen:
        raise ValueError(f"{folder}: the manifest has no observations")
    camera = camera or next(iter(chosen[0].images))
    return grid([draw_observation(folder, o, camera, tile) for o in chosen])
