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

>>> import numpy as np
>>> spec = FeatureSpec(cameras=("cam",))
>>> len(spec.unary_names()) == spec.unary_dim, spec.pair_dim
(True, 31)
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import asdict, dataclass

import numpy as np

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
_CORNERS = np.array(list(np.ndindex(2, 2, 2)), bool)  # a box's corners: low or high per axis
_UPPER = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))  # a symmetric 3 x 3 matrix's entries
_SYMMETRIC = np.array([0, 1, 2, 1, 3, 4, 2, 4, 5])  # where each of its 9 entries is in _UPPER
END = 0.25  # the share of an object's length at either end of its axis that describes the end


class FeatureError(ValueError):
    """A frame whose views cannot give features (a missing camera, wrong shapes, bad depth)."""


@dataclass(frozen=True)
class FeatureSpec:
    """Which cameras the features pool, in order, and how many points sample each object.

    Recorded in checkpoints: a model only runs on features of its own spec.
    ``detector_features``: the width of the detector's own features appended to each object's
    (0 for the segmentation detector; a Grounding DINO query's hidden state and box).
    """

    cameras: tuple[str, ...]
    size: int = 128
    points: int = 48
    version: int = FEATURE_VERSION
    detector_features: int = 0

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


def _points(view, mask: np.ndarray, camera: str, spec: FeatureSpec):
    """World points and 0-based labels of every masked pixel of one camera."""
    depth = np.asarray(view.depth)
    if depth.shape != mask.shape:
        raise FeatureError(
            f"camera {camera!r}: depth {depth.shape} and mask {mask.shape} differ in shape"
        )
    flat = mask.ravel()
    sel = np.flatnonzero(flat)
    z = depth.ravel()[sel].astype(np.float64)
    if z.size and not (np.isfinite(z).all() and (z > 0).all()):
        raise FeatureError(f"camera {camera!r}: depth is not finite and positive on the objects")
    rows, cols = np.divmod(sel, mask.shape[1])
    k = np.asarray(view.intrinsics, dtype=np.float64)
    e = np.asarray(view.extrinsics, dtype=np.float64)
    cam = np.stack(
        [(cols + 0.5 - k[0, 2]) * z / k[0, 0], (rows + 0.5 - k[1, 2]) * z / k[1, 1], z], 1
    )
    return cam @ e[:3, :3].T + e[:3, 3], flat[sel].astype(np.int64) - 1, z


def _project_boxes(low, high, view, shape) -> np.ndarray:
    """(n, 4) pixel rectangles of the objects' world boxes seen by one camera, clipped."""
    n = len(low)
    corners = np.where(_CORNERS, high[:, None], low[:, None])  # (n, 8, 3)
    e = np.asarray(view.extrinsics, dtype=np.float64)
    k = np.asarray(view.intrinsics, dtype=np.float64)
    cam = (corners - e[:3, 3]) @ e[:3, :3]
    z = np.maximum(cam[..., 2], 1e-3)
    u = k[0, 0] * cam[..., 0] / z + k[0, 2]
    v = k[1, 1] * cam[..., 1] / z + k[1, 2]
    height, width = shape
    rect = np.stack([u.min(1), v.min(1), u.max(1), v.max(1)], 1)
    rect = np.floor(rect + np.array([0, 0, 1, 1])).astype(np.int64)
    rect[:, [0, 2]] = rect[:, [0, 2]].clip(0, width)
    rect[:, [1, 3]] = rect[:, [1, 3]].clip(0, height)
    return rect.reshape(n, 4)


def geometry(detection: Detection, views: Mapping, spec: FeatureSpec) -> Geometry:
    """Back-project every object of ``detection`` from ``views`` and describe it.

    Objects that no camera shows get zero geometry and ``seen = 0``.
    """
    n, cams = len(detection.names), spec.cameras
    pts, labs, zs, cam_of = [], [], [], []
    masks = []
    for c, camera in enumerate(cams):
        if camera not in views or camera not in detection.masks:
            raise FeatureError(
                f"no view of camera {camera!r}; the features need {', '.join(cams)} "
                f"(got {', '.join(views) or 'none'})"
            )
        mask = np.asarray(detection.masks[camera])
        p, lab, z = _points(views[camera], mask, camera, spec)
        pts.append(p)
        labs.append(lab)
        zs.append(z)
        cam_of.append(np.full(len(lab), c))
        masks.append(mask)
    p, lab, z, cam_of = (np.concatenate(x) for x in (pts, labs, zs, cam_of))
    C = len(cams)
    pixels = np.bincount(lab * C + cam_of, minlength=n * C).reshape(n, C).astype(np.float64)
    depth_sum = np.bincount(lab * C + cam_of, weights=z, minlength=n * C).reshape(n, C)
    mean_depth = depth_sum / np.maximum(pixels, 1)
    count = pixels.sum(1)
    safe = np.maximum(count, 1)[:, None]
    seen = count > 0
    centroid = np.stack([np.bincount(lab, weights=p[:, i], minlength=n) for i in range(3)], 1)
    centroid = centroid / safe  # a float even when no object has a pixel
    upper = [np.bincount(lab, weights=p[:, i] * p[:, j], minlength=n) for i, j in _UPPER]
    second = np.stack(upper, 1)[:, _SYMMETRIC].reshape(n, 3, 3) / safe[..., None]
    order = np.argsort(lab.astype(np.int16) if n < 2**15 else lab, kind="stable")
    sp, sl = p[order], lab[order]
    starts = np.searchsorted(sl, np.arange(n))
    ends = np.searchsorted(sl, np.arange(n), side="right")
    low, high = np.zeros((n, 3)), np.zeros((n, 3))
    if seen.any():
        # unseen objects have empty segments, so each reduction runs to its object's end
        low[seen] = np.minimum.reduceat(sp, starts[seen])
        high[seen] = np.maximum.reduceat(sp, starts[seen])
    cov = second - centroid[:, :, None] * centroid[:, None, :]
    eigval, eigvec = np.linalg.eigh(cov + 1e-12 * np.eye(3))
    spread = np.sqrt(np.clip(eigval[:, ::-1], 0, None))
    axis = eigvec[:, :, 2]
    axis = axis * np.where(axis[np.arange(n), np.abs(axis).argmax(1)] < 0, -1.0, 1.0)[:, None]
    samples = _spread(sp, starts, ends, spec.points)
    fine = _spread(sp, starts, ends, FINE)
    samples[~seen], fine[~seen] = 0.0, 0.0
    reach, end_shape = _ends(fine, centroid, eigvec, axis)
    rects = np.stack(
        [_project_boxes(low, high, views[cam], masks[c].shape) for c, cam in enumerate(cams)], 1
    )
    area = np.maximum((rects[..., 2] - rects[..., 0]) * (rects[..., 3] - rects[..., 1]), 1)
    # per object and camera, how many pixels of each label its projected box holds
    rect_counts = np.zeros((n, C, n + 1))
    for c in range(C):
        for i in range(n):
            x0, y0, x1, y1 = rects[i, c]
            window = masks[c][y0:y1, x0:x1]
            rect_counts[i, c] = np.bincount(window.ravel(), minlength=n + 1)[: n + 1]
    unary = np.concatenate(
        [
            centroid,
            low,
            high,
            high - low,
            np.abs(axis),
            spread,
            np.stack(
                [np.log1p(pixels), (pixels > 0).astype(float), np.minimum(pixels / area, 1.0)], 2
            ).reshape(n, 3 * C),
        ],
        1,
    )
    unary[~seen, : len(UNARY_BASE)] = 0.0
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
        mean_depth=mean_depth,
        rects=rects,
        samples=samples,
        fine=fine,
        rect_area=area,
        rect_counts=rect_counts,
        points=sp,
        segments=np.stack([starts, ends], 1),
        masks=tuple(masks),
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
    a, b = pairs[:, 0], pairs[:, 1]
    ca, cb = g.centroid[a], g.centroid[b]
    offset = cb - ca
    distance = np.linalg.norm(offset, axis=1)
    lo_a, hi_a, lo_b, hi_b = g.low[a], g.high[a], g.low[b], g.high[b]
    gap = np.maximum(lo_b - hi_a, lo_a - hi_b)
    box_distance = np.linalg.norm(np.maximum(gap, 0.0), axis=1)
    samples = g.samples.transpose(0, 2, 1)  # (n, 3, K): one row per coordinate
    sa, sb = samples[a], samples[b]  # (P, 3, K)
    surface, surface_q10, contact = _surface_gaps(g, a, b)
    inter = np.prod(np.maximum(np.minimum(hi_a, hi_b) - np.maximum(lo_a, lo_b), 0.0), axis=1)
    vol_a = np.prod(np.maximum(hi_a - lo_a, 1e-3), axis=1)
    vol_b = np.prod(np.maximum(hi_b - lo_b, 1e-3), axis=1)
    margin = 0.01
    inside = (sa >= lo_b[..., None] - margin) & (sa <= hi_b[..., None] + margin)
    in_b = (inside[:, 0] & inside[:, 1] & inside[:, 2]).mean(1)
    footprint = np.minimum(ca[:, :2] - lo_b[:, :2], hi_b[:, :2] - ca[:, :2])
    # the top of b's surface right under a's footprint (b's top where nothing lies under a)
    over = (sb[:, :2] >= lo_a[:, :2, None]) & (sb[:, :2] <= hi_a[:, :2, None])  # (P, 2, K)
    top = np.where(over[:, 0] & over[:, 1], sb[:, 2], -np.inf).max(1)
    top = np.where(np.isfinite(top), top, hi_b[:, 2])
    rise = lo_a[:, 2] - top
    rise_box = lo_a[:, 2] - hi_b[:, 2]
    # a's principal axis, turned towards b; a cone from either end of a along it
    towards = (g.axis[a] * offset).sum(1) >= 0
    axis = g.axis[a] * np.where(towards, 1.0, -1.0)[:, None]
    point_cos_centre = (offset * axis).sum(1) / np.maximum(distance, 1e-6)
    front = np.where(towards, 0, 1)  # which of a's ends (+axis, -axis) faces b
    front_cos, front_miss = _pointing(g, sb, a, b, axis, g.reach[a, front])
    back_cos, back_miss = _pointing(g, sb, a, b, -axis, g.reach[a, 1 - front])
    front_shape, back_shape = g.ends[a, front], g.ends[a, 1 - front]
    columns = [
        offset,
        distance[:, None],
        gap,
        box_distance[:, None],
        surface[:, None],
        surface_q10[:, None],
        contact[:, None],
        (inter / vol_a)[:, None],
        (inter / vol_b)[:, None],
        in_b[:, None],
        footprint,
        rise[:, None],
        rise_box[:, None],
        point_cos_centre[:, None],
        front_cos[:, None],
        front_miss[:, None],
        front_shape,
        back_cos[:, None],
        back_miss[:, None],
        back_shape,
    ]
    for c in range(len(g.masks)):
        area = g.rect_area[a, c]
        covers = g.rect_counts[a, c, b + 1] / area
        fills = g.rect_counts[a, c, a + 1] / area
        both = (g.pixels[a, c] > 0) & (g.pixels[b, c] > 0)
        order = np.where(both, g.mean_depth[a, c] - g.mean_depth[b, c], 0.0)
        columns += [covers[:, None], fills[:, None], order[:, None], both[:, None]]
    out = np.concatenate(columns, 1)
    unseen = (g.pixels[a].sum(1) == 0) | (g.pixels[b].sum(1) == 0)
    out[unseen] = 0.0
    return out.astype(np.float32)


def _ends(fine: np.ndarray, centroid: np.ndarray, eigvec: np.ndarray, axis: np.ndarray):
    """Per object: how far its points reach along ``+axis`` and ``-axis`` (n, 2), and the
    width and thickness (spreads along the middle and minor principal axes) of the points in
    the last ``END`` of its length at either end (n, 2, 2)."""
    along = ((fine - centroid[:, None]) @ axis[:, :, None])[..., 0]  # (n, FINE)
    top, bottom = along.max(1), along.min(1)
    cut = END * (top - bottom)
    across = fine @ eigvec[:, :, 1::-1]  # (n, FINE, 2): middle, minor axis
    shape = []
    for at_end in (along >= (top - cut)[:, None], along <= (bottom + cut)[:, None]):
        weight = (at_end / np.maximum(at_end.sum(1, keepdims=True), 1))[:, None]  # (n, 1, FINE)
        mean = weight @ across
        shape.append(np.sqrt((weight @ (across - mean) ** 2)[:, 0]))
    return np.stack([top, -bottom], 1), np.stack(shape, 1)


def _cone(v: np.ndarray, axis: np.ndarray):
    """Cosine to ``axis`` of directions ``v`` from an end (coordinates first: ``v[0]`` the
    x components, ...) and, for points ahead of the end, the squared distance from the axis
    line (1 behind it)."""
    along = v[0] * axis[0] + v[1] * axis[1] + v[2] * axis[2]
    length = np.maximum(np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]), 1e-6)
    return along / length, np.where(along > 0, np.maximum(length**2 - along**2, 0.0), 1.0)


def _pointing(g: Geometry, sb: np.ndarray, a: np.ndarray, b: np.ndarray, axis: np.ndarray, reach):
    """Per pair, from the end of a that ``axis`` leads to (``reach`` from a's centroid): the
    largest cosine between the axis and the direction to a point of b, and the smallest
    distance of a point of b ahead of that end from the axis line. b's coarse samples first
    (``sb``, (P, 3, K)); a pair near the cone is measured on every point of b, all such pairs
    in one pass."""
    tip = g.centroid[a] + axis * reach[:, None]
    cos, miss = _cone((sb - tip[..., None]).transpose(1, 0, 2), axis.T[..., None])
    cos, miss = cos.max(1), miss.min(1)
    refine = np.flatnonzero(cos > REFINE_COS)
    for other in np.unique(b[refine]):  # every point of b against all its pairs at once
        rows = refine[b[refine] == other]
        points = g.points[g.segments[other, 0] : g.segments[other, 1]]
        if not len(points):  # b without points keeps the coarse one
            continue
        along = points @ axis[rows].T - (tip[rows] * axis[rows]).sum(1)  # (N, R)
        squared = (points**2).sum(1)[:, None] + (tip[rows] ** 2).sum(1)
        squared += points @ (-2 * tip[rows]).T
        squared = np.maximum(squared, 1e-12)
        every_miss = np.where(along > 0, np.maximum(squared - along**2, 0.0), 1.0)
        cos[rows] = np.maximum(cos[rows], (along / np.sqrt(squared)).max(0))
        miss[rows] = np.minimum(miss[rows], every_miss.min(0))
    return cos, np.sqrt(miss)


def _spread(points: np.ndarray, starts: np.ndarray, ends: np.ndarray, k: int) -> np.ndarray:
    """(n, k, 3): ``k`` points of each object's segment, evenly spread (repeated when fewer)."""
    n = len(starts)
    if not len(points):
        return np.zeros((n, k, 3))
    picks = starts[:, None] + np.floor(
        np.linspace(0, 1, k)[None] * np.maximum(ends - starts - 1, 0)[:, None]
    ).astype(np.int64)
    return points[np.minimum(picks, len(points) - 1)]


def _squared_distances(x: np.ndarray, y: np.ndarray, x_ok=None, y_ok=None) -> np.ndarray:
    """(P, I, J) squared Euclidean distances of two batches of point sets (one batched
    product; clip at 0 and take the square root after reducing), ``inf`` on the rows of ``x``
    not ``x_ok`` and the columns of ``y`` not ``y_ok``."""
    xx, yy = (x**2).sum(-1), (y**2).sum(-1)
    if x_ok is not None:
        xx, yy = np.where(x_ok, xx, np.inf), np.where(y_ok, yy, np.inf)
    squared = xx[:, :, None] + yy[:, None, :]
    squared += x @ (-2 * y).transpose(0, 2, 1)
    return squared


def _nearest(squared: np.ndarray, axis: int) -> np.ndarray:
    """Distances to the nearest point, from :func:`_squared_distances` reduced over ``axis``."""
    return np.sqrt(np.maximum(squared.min(axis), 0.0))


def _nearest_first(points: np.ndarray, near: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Per row, the first ``k`` of the points flagged ``near`` (then unflagged ones, when
    fewer are), in no particular order, and their flags; ``points`` (P, 3, FINE) and ``near``
    in the fixed shuffled order of :func:`_surface_gaps`."""
    rank = np.where(near, 0, FINE) + np.arange(FINE)
    index = np.argpartition(rank, k - 1, axis=1)[:, :k]
    picked = np.take_along_axis(points, index[:, None, :], 2).transpose(0, 2, 1)
    return picked, np.take_along_axis(near, index, 1)


def _near_box(points: np.ndarray, centre: np.ndarray, half: np.ndarray) -> np.ndarray:
    """(P, FINE) whether each of ``points`` (P, 3, FINE) lies in the box ``centre +- half``."""
    inside = np.abs(points - centre[..., None]) <= half[..., None]
    return inside[:, 0] & inside[:, 1] & inside[:, 2]


def _quantile_10(values: np.ndarray) -> np.ndarray:
    """Per row, the 10th percentile (``np.quantile``'s linear method, computed as it does)."""
    virtual = (values.shape[1] - 1) * 0.1
    below = int(np.floor(virtual))
    above = min(below + 1, values.shape[1] - 1)
    t = virtual - below
    part = np.partition(values, (below, above), axis=1)
    low, high = part[:, below], part[:, above]
    if t >= 0.5:
        return high - (high - low) * (1 - t)
    return low + (high - low) * t


def _surface_gaps(g: Geometry, a: np.ndarray, b: np.ndarray):
    """Per pair: the smallest distance between the two point clouds, the 10th percentile of
    a's points' distances to b, and the share of a's points within ``CONTACT`` of b.

    A coarse pass over each object's ``K`` samples bounds the gap; then, for each object, up to
    ``NEAR`` of its ``FINE`` samples that lie near the other's box are compared exactly (one
    batched distance computation for all pairs). Both orders of two objects share one distance
    matrix, read by rows for one and by columns for the other."""
    n = max(g.n, 1)
    keys, which = np.unique(np.minimum(a, b) * n + np.maximum(a, b), return_inverse=True)
    which, flip = which.reshape(-1), a > b  # pair i reads unordered pair which[i], transposed?
    u, v = np.divmod(keys, n)

    def by_pair(rows: np.ndarray, columns: np.ndarray) -> np.ndarray:
        return np.where(flip[:, None], columns[which], rows[which])

    coarse_squared = _squared_distances(g.samples[u], g.samples[v])  # (U, K, K)
    coarse = by_pair(_nearest(coarse_squared, 2), _nearest(coarse_squared, 1))  # (P, K)
    surface = coarse.min(1)
    q10 = _quantile_10(coarse)
    # each unordered pair's fine samples near the other's box (coordinates first, shuffled)
    margin = _nearest(coarse_squared, 2).min(1) + 0.01
    fine = g.fine[:, _SHUFFLE].transpose(0, 2, 1)  # (n, 3, FINE)
    centre, half = (g.high + g.low) / 2, (g.high - g.low) / 2
    fu, fv = fine[u], fine[v]
    near_u = _near_box(fu, centre[v], half[v] + margin[:, None])
    near_v = _near_box(fv, centre[u], half[u] + margin[:, None])
    pu, ok_u = _nearest_first(fu, near_u, NEAR)
    pv, ok_v = _nearest_first(fv, near_v, NEAR)
    squared = _squared_distances(pu, pv, ok_u, ok_v)  # (U, NEAR, NEAR)
    d = by_pair(_nearest(squared, 2), _nearest(squared, 1))  # (P, NEAR), inf where not near
    valid = np.isfinite(d).sum(1)
    refined = d.min(1)
    surface = np.minimum(surface, refined)
    ranked = np.sort(d, axis=1)
    at = np.clip(np.floor(0.1 * (valid - 1)).astype(np.int64), 0, NEAR - 1)
    q10 = np.where(
        valid > 0, np.minimum(q10, np.take_along_axis(ranked, at[:, None], 1)[:, 0]), q10
    )
    share = by_pair(near_u.mean(1)[:, None], near_v.mean(1)[:, None])[:, 0]  # of a's points
    contact = np.where(valid > 0, (d < CONTACT).sum(1) / np.maximum(valid, 1) * share, 0.0)
    return surface, q10, contact


def all_pairs(n: int) -> np.ndarray:
    """Every ordered pair of distinct indices below ``n``, row-major ((0, 1), (0, 2), ...).

    >>> all_pairs(3).tolist()
    [[0, 1], [0, 2], [1, 0], [1, 2], [2, 0], [2, 1]]
    """
    a, b = np.divmod(np.arange(n * n), n)
    keep = a != b
    return np.stack([a[keep], b[keep]], 1)
