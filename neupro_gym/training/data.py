"""A generated dataset as frames and as a cached feature table, ready for batched training.

:func:`record_frame` rebuilds the :class:`~neupro_gym.perception.pipeline.Frame` of one
manifest record (metric depth and labels from the PNGs, camera matrices from
``dataset.json``), the very input a live env gives. :func:`feature_table` runs the model's
detector and feature code on every record once and caches the result in
``DIR/features/<spec>.safetensors``, so an epoch is a few tensor gathers. A cache made for
another feature spec, or for another manifest, is rebuilt. For a model that reads RGB crops the
table also holds every object's crops, cached beside it (``<detector>-crops<size>-...``), so the
geometry cache serves both kinds of model.

>>> table = feature_table("data/sim_reason", model)  # doctest: +SKIP
>>> table.unary.shape[1] == model.spec.unary_dim  # doctest: +SKIP
True
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np
import torch
from torch import Tensor
from tqdm import tqdm

from neupro_gym.dataset import Observation, read_manifest
from neupro_gym.dataset.manifest import dataset_file
from neupro_gym.perception.crops import object_crops
from neupro_gym.perception.features import FeatureSpec, all_pairs, geometry, pair_features
from neupro_gym.perception.frames import CameraView
from neupro_gym.perception.pipeline import Frame

CACHE_DIR = "features"


class DataError(ValueError):
    """A dataset that cannot feed this model (missing files, cameras, sizes)."""


@dataclass(frozen=True)
class Dataset:
    """A dataset folder: its ``dataset.json`` and its manifest records."""

    folder: Path
    meta: dict
    records: list[Observation]

    @classmethod
    def open(cls, folder: str | Path) -> Dataset:
        folder = Path(folder)
        config = folder / "dataset.json"
        if not config.is_file():
            raise DataError(f"{config}: no such file (is {folder} a generated dataset?)")
        meta = json.loads(config.read_text())
        return cls(folder, meta, read_manifest(folder))

    def check_cameras(self, spec: FeatureSpec) -> None:
        cameras = self.meta.get("cameras", {})
        missing = [c for c in spec.cameras if c not in cameras]
        if missing:
            raise DataError(
                f"{self.folder}: the model needs camera(s) {', '.join(missing)}; the dataset "
                f"has {', '.join(cameras) or 'none'}"
            )
        sizes = {c: tuple(cameras[c]["size"]) for c in spec.cameras}
        wrong = {c: s for c, s in sizes.items() if s != (spec.size, spec.size)}
        if wrong:
            raise DataError(f"{self.folder}: the model needs {spec.size} px views; got {wrong}")
        if self.passes != spec.passes:
            raise DataError(
                f"{self.folder}: its depth and segmentation come from {self.passes!r} passes; "
                f"the model reads {spec.passes!r} passes (generate with --passes {spec.passes})"
            )

    @property
    def passes(self) -> str:
        """What the dataset's depth and segmentation passes drew (``"visual"`` before the
        option was recorded)."""
        return str(self.meta.get("passes", "visual"))


def _read_png(path: Path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise DataError(f"{path}: missing or not a readable PNG")
    return image


def record_frame(
    dataset: Dataset, record: Observation, cameras: tuple[str, ...], rgb: bool = False
) -> Frame:
    """The frame of ``record`` for ``cameras``: depth in metres, labels, camera matrices."""
    views = {}
    for camera in cameras:
        if camera not in record.depth or camera not in record.segmentation:
            raise DataError(f"{record.id}: no depth or segmentation of camera {camera!r}")
        params = dataset.meta["cameras"][camera]
        depth = (
            _read_png(dataset_file(dataset.folder, record.depth[camera])).astype(np.float32)
            / 1000.0
        )
        labels = _read_png(dataset_file(dataset.folder, record.segmentation[camera])).astype(
            np.int32
        )
        colour = None
        if rgb:
            colour = _read_png(dataset_file(dataset.folder, record.images[camera]))[
                ..., ::-1
            ].copy()
        views[camera] = CameraView(
            depth=depth,
            labels=labels,
            rgb=colour,
            intrinsics=np.asarray(params["intrinsics"], dtype=np.float64),
            extrinsics=np.asarray(params["extrinsics"], dtype=np.float64),
            passes=dataset.passes,
        )
    objects = {o["name"]: o["class"] for o in record.objects}
    return Frame(views=views, objects=objects)


@dataclass(frozen=True)
class FeatureTable:
    """Per record ``r``: object features ``unary[unary_start[r] : ... + count[r]]`` (in record
    order) and the pair features of objects ``(i, j)`` at row ``pair_start[r] + i * count[r] +
    j`` of ``pair`` (the diagonal rows are zero); ``crops``, rows as ``unary``, for a model that
    reads RGB crops (``None`` otherwise)."""

    ids: list[str]
    count: Tensor
    unary_start: Tensor
    pair_start: Tensor
    unary: Tensor
    pair: Tensor
    crops: Tensor | None = None


def _digest(folder: Path, records: list[Observation], spec: FeatureSpec) -> str:
    """A key of the features' inputs: the spec, every record's id, objects and files, and each
    depth and segmentation PNG's size and modification time (a rewritten PNG is a new key)."""
    h = hashlib.sha256(spec.key().encode())
    for record in records:
        h.update(record.id.encode())
        h.update(json.dumps([record.depth, record.segmentation], sort_keys=True).encode())
        h.update(json.dumps([o["name"] for o in record.objects]).encode())
        for path in (*record.depth.values(), *record.segmentation.values()):
            try:
                stat = (folder / path).stat()
                h.update(f"{stat.st_size}:{stat.st_mtime_ns}".encode())
            except OSError:
                h.update(b"missing")
    return h.hexdigest()[:16]


def concat_tables(tables: Sequence[FeatureTable]) -> FeatureTable:
    """One table of the records of ``tables``, in order (each table's rows offset)."""
    if len(tables) == 1:
        return tables[0]
    count = torch.cat([t.count for t in tables])
    squares = count * count
    crops = [t.crops for t in tables]
    return FeatureTable(
        ids=[i for t in tables for i in t.ids],
        count=count,
        unary_start=torch.cumsum(count, 0) - count,
        pair_start=torch.cumsum(squares, 0) - squares,
        unary=torch.cat([t.unary for t in tables]),
        pair=torch.cat([t.pair for t in tables]),
        crops=None if any(c is None for c in crops) else torch.cat(crops),
    )


def compute_features(
    dataset: Dataset, model, records: list[Observation], progress: bool = True
) -> FeatureTable:
    """Run ``model``'s detector and feature code on ``records`` (no cache)."""
    spec = model.spec
    dataset.check_cameras(spec)
    rgb = "rgb" in model.detector.needs
    unary, pair, counts = [], [], []
    bar = tqdm(records, desc="features", unit="obs", disable=not progress, leave=False)
    # a detector that finds its own objects (Grounding DINO) is matched to the records' objects
    detect = getattr(model.detector, "detect_labelled", model.detector.detect)
    for record in bar:
        frame = record_frame(dataset, record, spec.cameras, rgb)
        found = detect([frame])[0]
        g = geometry(found, frame.views, spec)
        n = g.n
        square = np.zeros((n * n, spec.pair_dim), np.float32)
        pairs = all_pairs(n)
        if len(pairs):
            square[pairs[:, 0] * n + pairs[:, 1]] = pair_features(g, pairs)
        unary.append(g.unary)
        pair.append(square)
        counts.append(n)
    count = torch.tensor(counts, dtype=torch.long)
    squares = count * count
    return FeatureTable(
        ids=[r.id for r in records],
        count=count,
        unary_start=torch.cumsum(count, 0) - count,
        pair_start=torch.cumsum(squares, 0) - squares,
        unary=torch.from_numpy(np.concatenate(unary)) if unary else torch.zeros(0, spec.unary_dim),
        pair=torch.from_numpy(np.concatenate(pair)) if pair else torch.zeros(0, spec.pair_dim),
    )


def compute_crops(
    dataset: Dataset, model, records: list[Observation], progress: bool = True
) -> Tensor:
    """The RGB crops of every object of ``records`` (in :func:`compute_features`' rows) for
    ``model`` (no cache)."""
    spec = model.spec
    dataset.check_cameras(spec)
    missing = [r.id for r in records if any(c not in r.images for c in spec.cameras)]
    if missing:
        raise DataError(f"{dataset.folder}: record {missing[0]!r} has no RGB image of a camera")
    detect = getattr(model.detector, "detect_labelled", model.detector.detect)
    rows = []
    bar = tqdm(records, desc="crops", unit="obs", disable=not progress, leave=False)
    for record in bar:
        frame = record_frame(dataset, record, spec.cameras, rgb=True)
        rgb = {c: frame.views[c].rgb for c in spec.cameras}
        rows.append(object_crops(detect([frame])[0], rgb, spec.cameras, model.crop))
    shape = (0, len(spec.cameras), 3, model.crop, model.crop)
    return torch.from_numpy(np.concatenate(rows) if rows else np.zeros(shape, np.uint8))


def _cached(
    path: Path, keys: tuple[str, ...], compute: Callable[[], dict[str, Tensor]]
) -> dict[str, Tensor]:
    """The tensors ``keys`` cached in ``path``, or ``compute()`` (then cached; a read-only
    dataset is simply not cached, a damaged cache is rebuilt, never trusted)."""
    from safetensors.torch import load_file, save_file

    if path.is_file():
        try:
            tensors = load_file(str(path))
            if set(keys) <= set(tensors):
                return tensors
        except Exception:
            pass
        path.unlink(missing_ok=True)
    tensors = {k: v.contiguous() for k, v in compute().items()}
    try:
        path.parent.mkdir(exist_ok=True)
        save_file(tensors, str(path))
    except OSError:
        pass
    return tensors


def feature_table(
    dataset: Dataset, model, records: list[Observation] | None = None, progress: bool = True
) -> FeatureTable:
    """The features of every record of ``dataset`` (and, for a model with ``rgb``, its
    objects' crops), from the cache when current; computed and cached otherwise. One table
    serves every subset (split) of the dataset: a
    :class:`~neupro_gym.training.batches.Batcher` finds ``records`` in it by id, so each must be
    a record of the dataset."""
    if records is not None:
        known = {r.id for r in dataset.records}
        if missing := [r.id for r in records if r.id not in known]:
            raise DataError(f"{dataset.folder}: record {missing[0]!r} is not in this dataset")
    records = dataset.records
    tag = getattr(model.detector, "cache_tag", model.detector.name)
    digest = _digest(dataset.folder, records, model.spec)
    fields = ("count", "unary_start", "pair_start", "unary", "pair")

    def geometry() -> dict[str, Tensor]:
        table = compute_features(dataset, model, records, progress)
        return {k: getattr(table, k) for k in fields}

    t = _cached(dataset.folder / CACHE_DIR / f"{tag}-{digest}.safetensors", fields, geometry)
    table = FeatureTable([r.id for r in records], *(t[k] for k in fields))
    if not getattr(model, "rgb", False):
        return table
    path = dataset.folder / CACHE_DIR / f"{tag}-crops{model.crop}-{digest}.safetensors"
    crops = _cached(
        path, ("crops",), lambda: {"crops": compute_crops(dataset, model, records, progress)}
    )["crops"]
    if len(crops) != len(table.unary):
        raise DataError(f"{path}: {len(crops)} crops for {len(table.unary)} objects")
    return replace(table, crops=crops)
