"""Work the feature code shares between pairs, objects and frames does not change any value."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from neupro_gym.perception.detector import SegmentationDetector, label_boxes
from neupro_gym.perception.features import FeatureSpec, all_pairs, geometry, pair_features
from neupro_gym.perception.frames import CameraView
from neupro_gym.perception.kernels import _quantile_10
from neupro_gym.perception.pipeline import Frame


def _frame(reverse: bool = False) -> Frame:
    """One 32 px camera at the origin looking along +z at three slanted patches (``reverse``:
    the same objects listed in the opposite order)."""
    labels = np.zeros((32, 32), np.int32)
    depth = np.full((32, 32), 3.0, np.float32)
    rows, cols = np.mgrid[:32, :32]
    for k, (r0, r1, c0, c1, z) in enumerate(
        [(5, 15, 4, 12, 1.0), (10, 25, 14, 28, 1.1), (20, 30, 2, 10, 0.9)], 1
    ):
        labels[r0:r1, c0:c1] = 4 - k if reverse else k
        depth[r0:r1, c0:c1] = z + 0.01 * (rows - cols)[r0:r1, c0:c1]
    intrinsics = np.array([[30.0, 0, 16], [0, 30.0, 16], [0, 0, 1]])
    view = CameraView(depth, labels, None, intrinsics, np.eye(4))
    objects = {"mug0": "mug", "cube": "cube", "Milk": "milk"}
    if reverse:
        objects = dict(reversed(objects.items()))
    return Frame(views={"cam": view}, objects=objects)


def _geometry(frame: Frame):
    found = SegmentationDetector().detect([frame])[0]
    return geometry(found, frame.views, FeatureSpec(cameras=("cam",), size=32))


def test_a_pairs_features_do_not_depend_on_the_pairs_asked_with_it_or_the_objects_order():
    g = _geometry(_frame())
    pairs = all_pairs(g.n)
    together = pair_features(g, pairs)
    assert np.abs(together).sum(1).min() > 0
    alone = np.concatenate([pair_features(g, p[None]) for p in pairs])
    np.testing.assert_array_equal(together, alone)
    repeated = pairs[[3, 0, 3, 5, 0]]  # duplicates are computed once and copied back
    np.testing.assert_array_equal(pair_features(g, repeated), together[[3, 0, 3, 5, 0]])
    # listed the other way round, (a, b) reads the distances (b, a) shares by the other axis
    flipped = pair_features(_geometry(_frame(reverse=True)), g.n - 1 - pairs)
    np.testing.assert_allclose(flipped, together, rtol=0, atol=1e-6)


@settings(max_examples=25, deadline=None)
@given(
    arrays(np.int32, st.tuples(st.integers(1, 9), st.integers(1, 9)), elements=st.integers(0, 4))
)
def test_label_boxes_bound_each_labels_pixels(labels):
    boxes = label_boxes(labels, 5)
    for k in range(1, 6):
        ys, xs = np.nonzero(labels == k)
        expected = [xs.min(), ys.min(), xs.max() + 1, ys.max() + 1] if len(xs) else [-1] * 4
        assert boxes[k - 1].tolist() == expected


@settings(max_examples=25, deadline=None)
@given(
    arrays(
        np.float64,
        st.tuples(st.integers(1, 4), st.integers(1, 60)),
        elements=st.floats(0, 10, allow_nan=False),
    )
)
def test_the_tenth_percentile_is_numpys(values):
    ours = [_quantile_10(np.sort(row), len(row)) for row in values]
    np.testing.assert_array_equal(ours, np.quantile(values, 0.1, axis=1))
