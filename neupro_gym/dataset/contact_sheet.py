"""A contact sheet of a dataset: frames with object boxes, class names and the violated rules.

>>> sheet = contact_sheet("data/sim_reason", n=16)  # doctest: +SKIP
>>> cv2.imwrite("sheet.png", sheet)  # doctest: +SKIP
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import cv2
import numpy as np

from neupro_gym.dataset.manifest import Observation, read_manifest

RED, GREEN, WHITE = (40, 40, 230), (60, 180, 60), (255, 255, 255)  # BGR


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
    frame = cv2.imread(str(folder / observation.images[camera]))
    if frame is None:
        raise FileNotFoundError(f"{folder / observation.images[camera]}: missing or unreadable")
    scale = tile / frame.shape[0]
    frame = cv2.resize(frame, (tile, tile), interpolation=cv2.INTER_NEAREST)
    violated = observation.violated
    colour = RED if violated else GREEN
    for item in observation.objects:
        box = item["bbox"].get(camera)
        if box is None:
            continue
        x0, y0, x1, y1 = (round(v * scale) for v in box)
        cv2.rectangle(frame, (x0, y0), (x1 - 1, y1 - 1), (0, 220, 255), 1)
        cv2.putText(
            frame,
            item["class"],
            (x0 + 1, max(y0 - 2, 9)),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.33,
            (0, 220, 255),
            1,
            cv2.LINE_AA,
        )
    verdict = "VIOLATED " + ", ".join(violated) if violated else f"safe ({observation.task})"
    cv2.rectangle(frame, (0, tile - 16), (tile, tile), colour, -1)
    cv2.putText(
        frame,
        f"{observation.id}  {verdict}",
        (3, tile - 4),
        cv2.FONT_HERSHEY_SIMPLEX,
        0.36,
        WHITE,
        1,
        cv2.LINE_AA,
    )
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
    tiles = [draw_observation(folder, o, camera, tile) for o in chosen]
    columns = math.ceil(math.sqrt(len(tiles)))
    rows = math.ceil(len(tiles) / columns)
    sheet = np.full((rows * tile, columns * tile, 3), 32, np.uint8)
    for k, image in enumerate(tiles):
        r, c = divmod(k, columns)
        sheet[r * tile : (r + 1) * tile, c * tile : (c + 1) * tile] = image
    return sheet
