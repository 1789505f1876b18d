"""Detectors: the views of a frame in, the objects it shows out (name, class, boxes, masks).

A :class:`Detector` sees the :class:`~neupro_gym.perception.frames.CameraView` s of a batch of
frames and returns one :class:`Detection` per frame: for each object its instance name, its
class (``None`` when the class map does not know it), and per camera its pixel box and mask,
plus an optional feature vector of the detector's own (an RGB detector's embedding; the
segmentation detector has none and leaves a width-0 array). The geometry of each object is
computed from the masks and depth afterwards (``neupro_gym.perception.features``), so a detector
that sees RGB only needs to give boxes and masks, nothing the simulator alone knows.

:class:`SegmentationDetector` reads the simulator's instance segmentation
(``CameraView.labels``, which index into ``list(frame.objects)``).

>>> import numpy as np
>>> from neupro_gym.perception.frames import CameraView
>>> from neupro_gym.perception.pipeline import Frame
>>> labels = np.zeros((4, 4), np.int32); labels[1:3, 0:2] = 1; labels[0, 3] = 2
>>> view = CameraView(np.ones((4, 4), np.float32), labels, None, np.eye(3), np.eye(4))
>>> frame = Frame(views={"cam": view}, objects={"cube": "cube", "Milk": "milk"})
>>> found = SegmentationDetector().detect([frame])[0]
>>> found.names, found.classes, found.boxes["cam"].tolist()
(('cube', 'Milk'), ('cube', 'milk'), [[0, 1, 2, 3], [3, 0, 4, 1]])
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from neupro_gym.perception.classes import ClassMap
from neupro_gym.perception.pipeline import Frame

NO_BOX = (-1, -1, -1, -1)


@dataclass(frozen=True)
class Detection:
    """The objects of one frame, in a fixed order.

    ``boxes[camera]``: (n, 4) int ``x0, y0, x1, y1`` (inclusive-exclusive), ``-1`` where the
    object does not show; ``masks[camera]``: (H, W) int32, ``k`` on the pixels of object
    ``k - 1``, 0 elsewhere; ``features``: (n, D) float32, the detector's own features.
    """

    names: tuple[str, ...]
    classes: tuple[str | None, ...]
    boxes: Mapping[str, np.ndarray]
    masks: Mapping[str, np.ndarray]
    features: np.ndarray

    def known(self) -> dict[str, str]:
        """``name -> class`` of the objects whose class is known, in detection order."""
        return {n: c for n, c in zip(self.names, self.classes, strict=True) if c is not None}


@runtime_checkable
class Detector(Protocol):
    """Views in, :class:`Detection` s out, batched over frames.

    ``name`` identifies the backend in checkpoints; ``needs`` the render passes it reads
    (a subset of ``{"rgb", "depth", "labels"}``); ``feature_dim`` the width of its features.
    """

    name: str
    needs: frozenset[str]
    feature_dim: int

    def detect(self, frames: Sequence[Frame]) -> list[Detection]: ...


def label_boxes(labels: np.ndarray, n: int) -> np.ndarray:
    """(n, 4) pixel boxes of labels 1..n of an (H, W) label image, ``-1`` rows for absent ones.

    >>> label_boxes(np.array([[0, 1], [0, 1]]), 2).tolist()
    [[1, 0, 2, 2], [-1, -1, -1, -1]]
    """
    boxes = np.full((n, 4), -1, np.int64)
    if n == 0:
        return boxes
    height, width = labels.shape
    # which rows and which columns each label (0: background) occupies
    flat = labels.astype(np.int64).ravel()
    rows = np.bincount(
        flat * height + np.repeat(np.arange(height), width), minlength=(n + 1) * height
    )
    cols = np.bincount(flat * width + np.tile(np.arange(width), height), minlength=(n + 1) * width)
    rows, cols = rows.reshape(-1, height)[1 : n + 1] > 0, cols.reshape(-1, width)[1 : n + 1] > 0
    present = rows.any(1)
    y0 = rows.argmax(1)
    y1 = height - rows[:, ::-1].argmax(1)
    x0 = cols.argmax(1)
    x1 = width - cols[:, ::-1].argmax(1)
    boxes[present] = np.stack([x0, y0, x1, y1], 1)[present]
    return boxes


class LabelBoxes(Mapping):
    """``camera -> label_boxes(masks[camera], n)``, each computed when first read (features
    need only the masks).

    >>> boxes = LabelBoxes({"cam": np.array([[0, 1], [0, 1]])}, 2)
    >>> list(boxes), boxes["cam"].tolist()
    (['cam'], [[1, 0, 2, 2], [-1, -1, -1, -1]])
    """

    def __init__(self, masks: Mapping[str, np.ndarray], n: int) -> None:
        self._masks, self._n, self._boxes = masks, n, {}

    def __getitem__(self, camera: str) -> np.ndarray:
        if camera not in self._boxes:
            self._boxes[camera] = label_boxes(self._masks[camera], self._n)
        return self._boxes[camera]

    def __iter__(self):
        return iter(self._masks)

    def __len__(self) -> int:
        return len(self._masks)


class SegmentationDetector:
    """The simulator's instance segmentation as a detector: exact masks, classes by name.

    Each frame must carry ``objects`` (instance -> category, the order of its label images) and
    ``labels`` in every view. ``class_map`` (a :class:`ClassMap` or a dict of overrides) turns
    names into classes. See the module docstring for an example.
    """

    name = "segmentation"
    needs = frozenset({"depth", "labels"})
    feature_dim = 0

    def __init__(self, class_map: ClassMap | Mapping[str, str] | None = None) -> None:
        self.class_map = class_map if isinstance(class_map, ClassMap) else ClassMap(class_map)

    def detect(self, frames: Sequence[Frame]) -> list[Detection]:
        return [self._detect(i, frame) for i, frame in enumerate(frames)]

    def _detect(self, i: int, frame: Frame) -> Detection:
        if frame.objects is None:
            raise ValueError(
                f"frame {i}: the segmentation detector needs Frame.objects "
                "(the instances its label images index)"
            )
        if not frame.views:
            raise ValueError(f"frame {i}: no camera views to detect objects in")
        names = tuple(frame.objects)
        classes = tuple(self.class_map(n, c) for n, c in frame.objects.items())
        masks = {}
        for camera, view in frame.views.items():
            if view.labels is None:
                raise ValueError(f"frame {i}, camera {camera!r}: no segmentation labels")
            top = int(view.labels.max(initial=0))
            if top > len(names):
                raise ValueError(
                    f"frame {i}, camera {camera!r}: label {top} but only {len(names)} objects"
                )
            masks[camera] = view.labels
        boxes = LabelBoxes(masks, len(names))
        return Detection(names, classes, boxes, masks, np.zeros((len(names), 0), np.float32))
