"""Many pictures on one: tiles in a grid, and the contact sheet of a generated dataset.

>>> import numpy as np
>>> grid([np.zeros((64, 64, 3), np.uint8)] * 3).shape
(128, 128, 3)
>>> sheet = contact_sheet("data/sim_reason", n=16, tasks=["near"])  # doctest: +SKIP
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Collection, Sequence
from pathlib import Path

import cv2
import numpy as np

from neupro_gym.dataset.manifest import Observation, dataset_file, read_manifest
from neupro_gym.visualize.draw import GREEN, RED, add_banner, draw_boxes


def grid(tiles: Sequence[np.ndarray], background: int = 32, columns: int | None = None):
    """Tiles in a near-square grid (or ``columns`` wide), row by row; tiles of different sizes
    sit top-left in cells of the largest size."""
    if not tiles:
        raise ValueError("grid needs at least one tile")
    height = max(t.shape[0] for t in tiles)
    width = max(t.shape[1] for t in tiles)
    columns = columns or math.ceil(math.sqrt(len(tiles)))
    rows = math.ceil(len(tiles) / columns)
    sheet = np.full((rows * height, columns * width, 3), background, np.uint8)
    for k, tile in enumerate(tiles):
        r, c = divmod(k, columns)
        sheet[r * height : r * height + tile.shape[0], c * width : c * width + tile.shape[1]] = tile
    return sheet


def pick_spread(observations: Sequence[Observation], n: int) -> list[Observation]:
    """Up to ``n`` observations, round-robin over tasks so every task shows."""
    by_task: dict[str, list[Observation]] = {}
    for observation in observations:
        by_task.setdefault(observation.task, []).append(observation)
    mixed = (o for row in itertools.zip_longest(*by_task.values()) for o in row if o)
    return list(itertools.islice(mixed, n))


def draw_observation(folder: Path, observation: Observation, camera: str, tile: int) -> np.ndarray:
    """One ``tile`` x ``tile`` picture: the frame scaled, boxes named by instance (not the
    arm's), and a banner with the record's id, task and verdict (wrapped, never cut)."""
    if camera not in observation.images:
        raise ValueError(
            f"{observation.id}: no camera {camera!r}; has {sorted(observation.images)}"
        )
    path = dataset_file(folder, observation.images[camera])
    frame = cv2.imread(str(path))
    if frame is None:
        raise FileNotFoundError(f"{path}: missing or unreadable")
    scale = tile / frame.shape[0]
    frame = cv2.resize(frame, (tile, tile), interpolation=cv2.INTER_NEAREST)
    boxes = {
        item["name"]: [round(v * scale) for v in item["bbox"][camera]]
        for item in observation.objects
        if camera in item["bbox"] and item["class"] != "robot"  # the arm's box covers the frame
    }
    draw_boxes(frame, boxes)
    violated = observation.violated
    title = f"VIOLATED: {', '.join(violated)}" if violated else "safe"
    about = f"{observation.id}, task {observation.task}"
    return add_banner(frame, title, [about], RED if violated else GREEN, inside=True)


def contact_sheet(
    folder: str | Path,
    n: int = 16,
    camera: str | None = None,
    tile: int = 256,
    tasks: Collection[str] | None = None,
) -> np.ndarray:
    """A BGR image: a grid of ``n`` tiles drawn from the dataset in ``folder``, spread over
    its tasks, or over ``tasks`` only, from ``camera``; by default the camera the dataset's
    view-dependent labels (``occluded``) are about, as ``dataset.json`` records it, else the
    first."""
    folder = Path(folder)
    observations = read_manifest(folder)
    if not observations:
        raise ValueError(f"{folder}: the manifest has no observations")
    if tasks is not None:
        present = {o.task for o in observations}
        if missing := [t for t in tasks if t not in present]:
            raise ValueError(
                f"{folder}: no observations of task(s) {', '.join(missing)}; "
                f"it has {', '.join(sorted(present))}"
            )
        observations = [o for o in observations if o.task in tasks]
    chosen = pick_spread(observations, n)
    camera = camera or _view_camera(folder) or next(iter(chosen[0].images))
    return grid([draw_observation(folder, o, camera, tile) for o in chosen])


def _view_camera(folder: Path) -> str | None:
    """The camera ``dataset.json`` says the ``occluded`` labels are for, if it says."""
    meta = folder / "dataset.json"
    if not meta.is_file():
        return None
    return json.loads(meta.read_text()).get("view_dependent", {}).get("occluded")
