"""The compiled feature loops agree with plain numpy on what they count, select and project."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from neupro_gym.perception import kernels

LABELS = arrays(
    np.int32, st.tuples(st.integers(1, 9), st.integers(1, 9)), elements=st.integers(0, 4)
)


@settings(max_examples=30, deadline=None)
@given(LABELS)
def test_label_runs_rebuild_the_mask_and_count_each_label(mask):
    counts = np.zeros(3, np.int64)  # label 4 lies above the objects counted
    runs, row_starts = kernels.label_runs(mask, counts)
    rebuilt = np.full(mask.shape, -1)
    for r in range(mask.shape[0]):
        for start, stop, label in runs[row_starts[r] : row_starts[r + 1]]:
            assert start < stop and (rebuilt[r, start:stop] == -1).all()
            rebuilt[r, start:stop] = label
    np.testing.assert_array_equal(rebuilt, mask)
    assert counts.tolist() == np.bincount(mask.ravel(), minlength=5)[1:4].tolist()


@settings(max_examples=30, deadline=None)
@given(LABELS, st.data())
def test_box_counts_are_each_windows_label_counts(mask, data):
    height, width = mask.shape
    n = 4
    rects = np.zeros((n, 1, 4), np.int64)
    for i in range(n):
        x0, x1 = sorted(data.draw(st.tuples(st.integers(0, width), st.integers(0, width))))
        y0, y1 = sorted(data.draw(st.tuples(st.integers(0, height), st.integers(0, height))))
        rects[i, 0] = x0, y0, x1, y1
    out = np.zeros((n, 1, n + 1))
    kernels.rect_counts(kernels.label_runs(mask, np.zeros(n, np.int64)), rects, 0, out)
    for i, (x0, y0, x1, y1) in enumerate(rects[:, 0]):
        window = mask[y0:y1, x0:x1].ravel()
        np.testing.assert_array_equal(out[i, 0], np.bincount(window, minlength=n + 1))


@settings(max_examples=30, deadline=None)
@given(
    arrays(np.float64, st.integers(1, 70), elements=st.floats(0, 10, allow_nan=False)),
    st.integers(1, 8),
)
def test_the_smallest_values_come_out_in_order(values, width):
    least = np.empty(width)
    kernels._least(values, len(values), width, least)
    keep = min(width, len(values))
    np.testing.assert_array_equal(least[:keep], np.sort(values)[:keep])


def test_spread_picks_evenly_and_zeroes_objects_without_points():
    points = np.arange(30, dtype=np.float64).reshape(10, 3)
    starts, ends = np.array([0, 4, 4]), np.array([4, 4, 10])
    out = np.empty((3, 5, 3))
    kernels.spread(points, starts, ends, np.linspace(0, 1, 5), out)
    assert out[0, :, 0].tolist() == [0, 0, 3, 6, 9]  # 4 points over 5 picks: one repeats
    assert (out[1] == 0).all()
    assert out[2, :, 0].tolist() == [12, 15, 18, 21, 27]
