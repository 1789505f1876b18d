r"""Object-centric geometry from depth and masks, fused over cameras, and pair features.

Every pixel of an object's mask is back-projected with its camera's intrinsics ``K`` and
camera-to-world pose ``E`` (OpenCV axes: x right, y down, z forward; rows top first)::

    p_cam   = z * [(u + 0.5 - cx) / fx, (v + 0.5 - cy) / fy, 1]
    p_world = E[:3, :3] @ p_cam + E[:3, 3]

and the points of all cameras are pooled per object. From them, per object (the *unary*
features): centroid, box corners and extent, principal axis and spreads (PCA), and per camera the
pixel count and the share of its projected box the object fills. Per ordered pair ``(a, b)``
(the *pair* features): centroid offset, box gaps, the surface gap between the two point clouds,
box overlap and containment, the rise of ``a`` over ``b``'s surface right under it, how well
each end of ``a``'s axis points at ``b`` and how wide and thick that end is (a blade is thinner
than a handle), and per camera how much of ``a``'s projected box ``b`` covers and which of the
two is nearer (depth order). They are what the eight predicates need, and none
names a class, so a head trained on cups works on mugs.

The loops over pixels, points, objects and pairs run compiled
(:mod:`~neupro_gym.perception.kernels`); this module checks the views, holds the constants and
lays the results out.

>>> import numpy as np
>>> spec = FeatureSpec(cameras=("cam",))
>>> len(spec.unary_names()) == spec.unary_dim, spec.pair_dim
(True, 31)
"""

from __future__ import annotations

import functools
import json
from collections.abc import Mapping
from dataclasses import asdict, dataclass

import numpy as np

from neupro_gym.perception import kernels
from neupro_gym.perception.detector import Detection

FEATURE_VERSION = 5
UNARY_BASE = (
    *(f"centroid_{a}" for a in "xyz"),
    *(f"low_{a}" for a in "xyz"),
    *(f"high_{a}" for a in "xyz"),
    *(f"extent_{a}" for a in "xyz"),
    *(f"axis_{a}" for a in "xyz"),
    "spread_major",
    "spread_middle",
    "spread_minor",
)
UNARY_CAMERA = ("log_pixels", "seen", "fill")
PAIR_BASE = (
    *(f"offset_{a}" for a in "xyz"),
    "centre_distance",
    *(f"box_gap_{a}" for a in "xyz"),
    "box_distance",
    "surface_gap",
    "surface_gap_q10",
    "contact_share",
    "overlap_a",
    "overlap_b",
    "points_in_b",
    "footprint_x",
    "footprint_y",
    "rise",
    "rise_box",
    "point_cos_centre",
    *(f"{end}_{m}" for end in ("front", "back") for m in ("cos", "miss", "width", "thickness")),
)
PAIR_CAMERA = ("b_covers_a", "a_fills_box", "depth_order", "both_seen")


CONTACT = 0.008  # metres: points this close to the other object count as touching
FINE = 512  # fine samples per object, of which ...
NEAR = 64  # ... this many near the other object measure a pair's surface gap
_SHUFFLE = np.random.default_rng(0).permutation(FINE)
REFINE_COS = 0.8  # a pair whose coarse pointing cosine passes this is measured on every point
# where each entry of a symmetric 3 x 3 matrix is in its upper triangle, read row by row
_SYMMETRIC = np.array([0, 1, 2, 1, 3, 4, 2, 4, 5])
END = 0.25  # the share of an object's length at either end of its axis that describes the end
_SURFACE = slice(PAIR_BASE.index("surface_gap"), PAIR_BASE.index("contact_share") + 1)
_POINTING = slice(PAIR_BASE.index("point_cos_centre"), len(PAIR_BASE))


class FeatureError(ValueError):
    """A frame whose views cannot give features (a missing camera, wrong shapes, bad depth)."""


@dataclass(frozen=True)
class FeatureSpec:
    """Which cameras the features pool, in order, and how many points sample each object.

    Recorded in checkpoints: a model only runs on features of its own spec.
    ``detector_features``: the width of the detector's own features appended to each object's
    (0 for the segmentation detector; a Grounding DINO query's hidden state and box).
    ``passes``: what the segmentation + depth passes draw (``neupro_gym.envs.rendering``'s
    ``PASS_GROUPS``): ``"collision"`` geoms, or robosuite's ``"visual"`` meshes (specs saved
    before the option).
    """

    cameras: tuple[str, ...]
    size: int = 128
    points: int = 48
    version: int = FEATURE_VERSION
    detector_features: int = 0
    passes: str = "collision"

    def unary_names(self) -> list[str]:
        per_camera = [f"{c}.{n}" for c in self.cameras for n in UNARY_CAMERA]
        detector = [f"detector.{i}" for i in range(self.detector_features)]
        return [*UNARY_BASE, *per_camera, *detector]

    def pair_names(self) -> list[str]:
        per_camera = [f"{c}.{n}" for c in self.cameras for n in PAIR_CAMERA]
        return [*PAIR_BASE, *per_camera]

    @property
    def unary_dim(self) -> int:
        return len(UNARY_BASE) + len(UNARY_CAMERA) * len(self.cameras) + self.detector_features

    @property
    def pair_dim(self) -> int:
        return len(PAIR_BASE) + len(PAIR_CAMERA) * len(self.cameras)

    def to_json(self) -> dict:
        data = asdict(self)
        data["cameras"] = list(self.cameras)
        if not self.detector_features:  # specs without them keep their keys (and caches)
            del data["detector_features"]
        data["unary"], data["pair"] = self.unary_names(), self.pair_names()
        return data

    @classmethod
    def from_json(cls, data: Mapping) -> FeatureSpec:
        return cls(
            cameras=tuple(data["cameras"]),
            size=int(data["size"]),
            points=int(data["points"]),
            version=int(data["version"]),
            detector_features=int(data.get("detector_features", 0)),
            passes=str(data.get("passes", "visual")),
        )

    def key(self) -> str:
        """A short stable text naming this spec (for feature caches)."""
        return json.dumps(self.to_json(), sort_keys=True)


@dataclass(frozen=True)
class Geometry:
    """The objects of one frame as geometry (``n`` objects, ``C`` cameras, ``K`` samples)."""

    centroid: np.ndarray  # (n, 3)
    low: np.ndarray  # (n, 3)
    high: np.ndarray  # (n, 3)
    axis: np.ndarray  # (n, 3) unit principal axis
    reach: np.ndarray  # (n, 2) how far the points reach from the centroid along +axis and -axis
    ends: np.ndarray  # (n, 2, 2) width and thickness of the +axis end and the -axis end
    spread: np.ndarray  # (n, 3) standard deviations along the principal axes, largest first
    pixels: np.ndarray  # (n, C)
    mean_depth: np.ndarray  # (n, C)
    rects: np.ndarray  # (n, C, 4) projected 3-d box per camera, clipped to the image
    samples: np.ndarray  # (n, K, 3) a coarse spread of each object's points
    fine: np.ndarray  # (n, FINE, 3) a fine spread of them
    rect_area: np.ndarray  # (n, C) pixels of each projected box
    rect_counts: np.ndarray  # (n, C, n + 1) pixels of each label inside each projected box
    points: np.ndarray  # (N, 3) every back-projected point, object after object
    segments: np.ndarray  # (n, 2) start and end of each object's points
    masks: tuple[np.ndarray, ...]  # per camera (H, W) labels, 1-based
    unary: np.ndarray  # (n, unary_dim)

    @property
    def n(self) -> int:
        return len(self.centroid)


def _camera_arrays(detection: Detection, views: Mapping, spec: FeatureSpec):
    """Per camera of ``spec``: the mask, the depth and the float64 intrinsics and extrinsics,
    checked."""
    cameras = []
    for camera in spec.cameras:
        if camera not in views or camera not in detection.masks:
            raise FeatureError(
                f"no view of camera {camera!r}; the features need {', '.join(spec.cameras)} "
                f"(got {', '.join(views) or 'none'})"
            )
        view = views[camera]
        mask, depth = np.asarray(detection.masks[camera]), np.asarray(view.depth)
        if depth.shape != mask.shape or mask.ndim != 2:
            raise FeatureError(
                f"camera {camera!r}: depth {depth.shape} and mask {mask.shape} differ in shape"
            )
        k = np.asarray(view.intrinsics, dtype=np.float64)
        e = np.asarray(view.extrinsics, dtype=np.float64)
        cameras.append((camera, mask, depth, k, e))
    return cameras


def geometry(detection: Detection, views: Mapping, spec: FeatureSpec) -> Geometry:
    """Back-project every object of ``detection`` from ``views`` and describe it.

    Objects that no camera shows get zero geometry and ``seen = 0``.
    """
    n = len(detection.names)
    cameras = _camera_arrays(detection, views, spec)
    C = len(cameras)
    counts = np.zeros((C, n), np.int64)
    runs = [kernels.label_runs(mask, counts[c]) for c, (_, mask, *_) in enumerate(cameras)]
    for (camera, *_), (spans, _) in zip(cameras, runs, strict=True):
        if len(spans) and (top := spans[:, 2].max()) > n:
            raise FeatureError(f"camera {camera!r}: label {top} in the mask, but {n} objects")
    pixels = counts.T.astype(np.float64)
    count = counts.sum(0)
    ends = np.cumsum(count)
    starts = ends - count
    sp, z = np.empty((int(ends[-1]) if n else 0, 3)), np.empty(int(ends[-1]) if n else 0)
    bounds = np.empty((C + 1, n), np.int64)  # where each camera's points of each object end
    bounds[0] = starts
    for c, (camera, _, depth, k, e) in enumerate(cameras):
        bounds[c + 1] = bounds[c]
        if not kernels.back_project(runs[c], depth, k, e, bounds[c + 1], sp, z):
            raise FeatureError(
                f"camera {camera!r}: depth is not finite and positive on the objects"
            )
    sums, second, depth_sum = np.empty((n, 3)), np.empty((n, 6)), np.empty((n, C))
    low, high = np.empty((n, 3)), np.empty((n, 3))
    kernels.moments(sp, z, bounds, sums, second, depth_sum, low, high)
    centroid, cov = np.empty((n, 3)), np.empty((n, 3, 3))
    kernels.covariance(count, sums, second, _SYMMETRIC, centroid, cov)
    eigval, eigvec = np.linalg.eigh(cov)
    spread, axis = np.empty((n, 3)), np.empty((n, 3))
    kernels.principal(eigval, eigvec, spread, axis)
    samples = _spread(sp, starts, ends, spec.points)
    fine = _spread(sp, starts, ends, FINE)
    reach, end_shape = np.empty((n, 2)), np.empty((n, 2, 2))
    kernels.ends(fine, centroid, eigvec, axis, END, reach, end_shape)
    rects = np.empty((n, C, 4), np.int64)
    for c, (_, mask, _, k, e) in enumerate(cameras):
        kernels.project_boxes(low, high, k, e, *mask.shape, c, rects)
    # per object and camera, how many pixels of each label its projected box holds
    rect_counts = np.zeros((n, C, n + 1))
    for c in range(C):
        kernels.rect_counts(runs[c], rects, c, rect_counts)
    unary, area = np.empty((n, len(UNARY_BASE) + len(UNARY_CAMERA) * C)), np.empty((n, C))
    args = (centroid, low, high, axis, spread, pixels, np.log1p(pixels), rects, area, unary)
    kernels.unary_rows(*args)
    if spec.detector_features:
        own = np.asarray(detection.features, np.float32)
        if own.shape != (n, spec.detector_features):
            raise FeatureError(
                f"detector features of shape {own.shape}; the spec needs "
                f"({n}, {spec.detector_features})"
            )
        unary = np.concatenate([unary, own], 1)
    return Geometry(
        centroid=centroid,
        low=low,
        high=high,
        axis=axis,
        reach=reach,
        ends=end_shape,
        spread=spread,
        pixels=pixels,
        mean_depth=depth_sum / np.maximum(pixels, 1),
        rects=rects,
        samples=samples,
        fine=fine,
        rect_area=area,
        rect_counts=rect_counts,
        points=sp,
        segments=np.stack([starts, ends], 1),
        masks=tuple(mask for _, mask, *_ in cameras),
        unary=unary.astype(np.float32),
    )


def pair_features(g: Geometry, pairs: np.ndarray) -> np.ndarray:
    """(P, pair_dim) features of the ordered pairs ``pairs[:, 0] -> pairs[:, 1]``."""
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    keys, inverse = np.unique(pairs[:, 0] * max(g.n, 1) + pairs[:, 1], return_inverse=True)
    if len(keys) < len(pairs):  # each distinct pair once (atoms of several predicates share)
        return _pair_features(g, np.stack(np.divmod(keys, g.n), 1))[inverse.reshape(-1)]
    return _pair_features(g, pairs)


def _pair_features(g: Geometry, pairs: np.ndarray) -> np.ndarray:
    a, b = np.ascontiguousarray(pairs[:, 0]), np.ascontiguousarray(pairs[:, 1])
    out = np.empty((len(pairs), len(PAIR_BASE) + len(PAIR_CAMERA) * len(g.masks)))
    kernels.surface_gaps(
        a, b, g.low, g.high, g.samples, g.fine, _SHUFFLE, NEAR, CONTACT, out[:, _SURFACE]
    )
    kernels.pointing(
        a,
        b,
        g.centroid,
        g.axis,
        g.reach,
        g.ends,
        g.samples,
        g.points,
        g.segments,
        REFINE_COS,
        out[:, _POINTING],
    )
    kernels.pair_rows(
        a,
        b,
        g.low,
        g.high,
        g.centroid,
        g.samples,
        g.pixels,
        g.mean_depth,
        g.rect_area,
        g.rect_counts,
        out,
    )
    return out.astype(np.float32)


def _spread(points: np.ndarray, starts: np.ndarray, ends: np.ndarray, k: int) -> np.ndarray:
    """(n, k, 3): ``k`` points of each object's segment, evenly spread (repeated when fewer;
    zero for an object without points)."""
    out = np.empty((len(starts), k, 3))
    kernels.spread(points, starts, ends, _grid(k), out)
    return out


@functools.cache
def _grid(k: int) -> np.ndarray:
    return np.linspace(0, 1, k)


def all_pairs(n: int) -> np.ndarray:
    """Every ordered pair of distinct indices below ``n``, row-major ((0, 1), (0, 2), ...).

    >>> all_pairs(3).tolist()
    [[0, 1], [0, 2], [1, 0], [1, 2], [2, 0], [2, 1]]
    """
    a, b = np.divmod(np.arange(n * n), n)
    keep = a != b
    return np.stack([a[keep], b[keep]], 1)
