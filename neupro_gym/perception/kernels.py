"""Compiled loops behind :mod:`neupro_gym.perception.features` (numba, which robosuite needs).

The features were first computed by numpy code (matrix products through OpenBLAS, reductions,
element-wise steps), and the shipped model and every cached feature table hold its numbers.
Each loop here computes the same numbers in the same order of operations, with OpenBLAS's fused
multiply-adds where that code took a matrix product (:func:`_gemm3` for a product of two
matrices, :func:`_gemv3` for a matrix and one vector), so the features are the same to the last
bit; only the end widths and thicknesses (weighted sums, which BLAS adds in an order of its
own) may differ from them, in their last bit. One call does one camera's pixels, or all of a
frame's objects or pairs: no Python loop over objects or pairs.

>>> import numpy as np
>>> counts = np.zeros(2, np.int64)
>>> runs, row_starts = label_runs(np.array([[0, 1, 1], [2, 2, 1]], np.int32), counts)
>>> runs.tolist(), row_starts.tolist(), counts.tolist()
([[0, 1, 0], [1, 3, 1], [0, 2, 2], [2, 3, 1]], [0, 2, 4], [3, 2])
"""

from __future__ import annotations

import numpy as np
from numba import njit, types
from numba.extending import intrinsic

CACHE = True  # compiled once per machine, beside this file


@intrinsic
def _fma(typingctx, a, b, c):
    """``a * b + c`` rounded once (the fused multiply-add BLAS kernels use)."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        return builder.fma(*args)

    return sig, codegen


@njit(cache=CACHE, inline="always")
def _gemm3(x0, x1, x2, y0, y1, y2):
    """One entry of a matrix product over 3 coordinates, as OpenBLAS's gemm computes it."""
    return _fma(x2, y2, _fma(x1, y1, x0 * y0))


@njit(cache=CACHE, inline="always")
def _gemv3(x0, x1, x2, y0, y1, y2):
    """One entry of a matrix-vector product over 3 coordinates, as OpenBLAS's gemv computes it."""
    return _fma(x2, y2, _fma(x0, y0, x1 * y1))


@njit(cache=CACHE)
def label_runs(mask, counts):
    """The runs of equal labels of each row of ``mask``: ``(runs, row_starts)``, runs (R, 3)
    ``column, end column, label`` row after row, row ``r``'s from ``row_starts[r]`` to
    ``row_starts[r + 1]``. Adds each label's pixel count (label ``k`` to ``counts[k - 1]``;
    labels above ``len(counts)`` are not counted); the largest label is ``runs[:, 2].max()``."""
    height, width = mask.shape
    runs = np.empty((height * width, 3), np.int64)
    row_starts = np.empty(height + 1, np.int64)
    n, total = counts.shape[0], 0
    for r in range(height):
        row_starts[r] = total
        start = 0
        for c in range(1, width + 1):
            if c < width and mask[r, c] == mask[r, start]:
                continue
            label = mask[r, start]
            runs[total, 0], runs[total, 1], runs[total, 2] = start, c, label
            total += 1
            if 0 < label <= n:
                counts[label - 1] += c - start
            start = c
    row_starts[height] = total
    return runs[:total], row_starts


@njit(cache=CACHE)
def back_project(runs, depth, k, e, cursor, points, depths):
    """World points and depths of one camera's labelled pixels (row after row; the
    :func:`label_runs` of its mask), written per object at ``cursor`` (advanced). False if
    some labelled depth is not finite and positive."""
    fx, fy, cx, cy = k[0, 0], k[1, 1], k[0, 2], k[1, 2]
    ok = True
    row_starts = runs[1]
    for r in range(row_starts.shape[0] - 1):
        for run in range(row_starts[r], row_starts[r + 1]):
            start, stop, label = runs[0][run, 0], runs[0][run, 1], runs[0][run, 2]
            if label <= 0:
                continue
            at = cursor[label - 1]
            cursor[label - 1] = at + stop - start
            for c in range(start, stop):
                z = np.float64(depth[r, c])
                ok &= np.isfinite(z) and z > 0
                u = (c + 0.5 - cx) * z / fx
                v = (r + 0.5 - cy) * z / fy
                points[at, 0] = _gemm3(u, v, z, e[0, 0], e[0, 1], e[0, 2]) + e[0, 3]
                points[at, 1] = _gemm3(u, v, z, e[1, 0], e[1, 1], e[1, 2]) + e[1, 3]
                points[at, 2] = _gemm3(u, v, z, e[2, 0], e[2, 1], e[2, 2]) + e[2, 3]
                depths[at] = z
                at += 1
    return ok


@njit(cache=CACHE)
def moments(points, depths, bounds, sums, second, depth_sum, low, high):
    """Per object ``i`` (its points from ``bounds[0, i]``, camera ``c``'s up to ``bounds[c + 1,
    i]``): the sums of its points' coordinates (``sums`` (n, 3)), of their products
    (``second`` (n, 6), upper triangle row by row) and per camera of depth (``depth_sum``), in
    the points' order, and its box (``low``, ``high``; zero without points)."""
    for i in range(sums.shape[0]):
        s0 = s1 = s2 = q0 = q1 = q2 = q3 = q4 = q5 = 0.0
        l0 = l1 = l2 = np.inf
        h0 = h1 = h2 = -np.inf
        for c in range(bounds.shape[0] - 1):
            zs = 0.0
            for at in range(bounds[c, i], bounds[c + 1, i]):
                p0, p1, p2 = points[at, 0], points[at, 1], points[at, 2]
                s0, s1, s2 = s0 + p0, s1 + p1, s2 + p2
                q0, q1, q2 = q0 + p0 * p0, q1 + p0 * p1, q2 + p0 * p2
                q3, q4, q5 = q3 + p1 * p1, q4 + p1 * p2, q5 + p2 * p2
                l0, l1, l2 = min(l0, p0), min(l1, p1), min(l2, p2)
                h0, h1, h2 = max(h0, p0), max(h1, p1), max(h2, p2)
                zs += depths[at]
            depth_sum[i, c] = zs
        sums[i, 0], sums[i, 1], sums[i, 2] = s0, s1, s2
        second[i, 0], second[i, 1], second[i, 2] = q0, q1, q2
        second[i, 3], second[i, 4], second[i, 5] = q3, q4, q5
        if bounds[-1, i] == bounds[0, i]:
            l0 = l1 = l2 = h0 = h1 = h2 = 0.0
        low[i, 0], low[i, 1], low[i, 2] = l0, l1, l2
        high[i, 0], high[i, 1], high[i, 2] = h0, h1, h2


@njit(cache=CACHE)
def covariance(count, sums, second, symmetric, centroid, cov):
    """Per object of ``count`` points: its centroid and the covariance of its points (plus
    ``1e-12`` on the diagonal, for the eigen-decomposition), from the sums of
    :func:`moments` (``symmetric[3 * a + b]``: the column of ``second`` of entry ``(a, b)``)."""
    for i in range(count.shape[0]):
        safe = max(count[i], 1)
        for a in range(3):
            centroid[i, a] = sums[i, a] / safe
        for a in range(3):
            for b in range(3):
                moment = second[i, symmetric[3 * a + b]] / safe
                cov[i, a, b] = (moment - centroid[i, a] * centroid[i, b]) + (
                    1e-12 if a == b else 0.0
                )


@njit(cache=CACHE)
def principal(eigval, eigvec, spread, axis):
    """Per object: the standard deviations along its principal axes, largest first, and its
    major axis, signed so that its largest component is positive."""
    for i in range(eigval.shape[0]):
        for m in range(3):
            spread[i, m] = np.sqrt(max(eigval[i, 2 - m], 0.0))
        top = 0
        for a in range(1, 3):
            if abs(eigvec[i, a, 2]) > abs(eigvec[i, top, 2]):
                top = a
        sign = -1.0 if eigvec[i, top, 2] < 0 else 1.0
        for a in range(3):
            axis[i, a] = eigvec[i, a, 2] * sign


@njit(cache=CACHE)
def unary_rows(centroid, low, high, axis, spread, pixels, log_pixels, rects, area, out):
    """Each object's row of ``features.UNARY_BASE`` and, per camera, ``UNARY_CAMERA`` columns
    into ``out``, the base ones zero for an object no camera shows; ``area[i, c]``: the
    pixels of its projected box ``rects[i, c]`` (at least 1)."""
    for i in range(centroid.shape[0]):
        seen = 0.0
        for c in range(pixels.shape[1]):
            seen += pixels[i, c]
        for a in range(3):
            if seen > 0:
                out[i, a], out[i, 3 + a], out[i, 6 + a] = centroid[i, a], low[i, a], high[i, a]
                out[i, 9 + a], out[i, 12 + a] = high[i, a] - low[i, a], abs(axis[i, a])
                out[i, 15 + a] = spread[i, a]
            else:
                out[i, a] = out[i, 3 + a] = out[i, 6 + a] = out[i, 9 + a] = 0.0
                out[i, 12 + a] = out[i, 15 + a] = 0.0
        for c in range(pixels.shape[1]):
            box = (rects[i, c, 2] - rects[i, c, 0]) * (rects[i, c, 3] - rects[i, c, 1])
            area[i, c] = max(box, 1)
            at = 18 + 3 * c
            out[i, at] = log_pixels[i, c]
            out[i, at + 1] = 1.0 if pixels[i, c] > 0 else 0.0
            out[i, at + 2] = min(pixels[i, c] / area[i, c], 1.0)


@njit(cache=CACHE)
def spread(points, starts, ends, grid, out):
    """``out[i]``: ``len(grid)`` points of object ``i``'s segment of ``points``, at the
    fractions ``grid`` of it (``np.linspace(0, 1, k)``; repeated when fewer), zero for an
    object without points."""
    last = points.shape[0] - 1
    for i in range(starts.shape[0]):
        if ends[i] <= starts[i]:
            out[i] = 0.0
            continue
        length = np.float64(max(ends[i] - starts[i] - 1, 0))
        for j in range(grid.shape[0]):
            pick = min(starts[i] + np.int64(np.floor(grid[j] * length)), last)
            out[i, j, 0], out[i, j, 1], out[i, j, 2] = (
                points[pick, 0],
                points[pick, 1],
                points[pick, 2],
            )


@njit(cache=CACHE)
def project_boxes(low, high, k, e, height, width, camera, rects):
    """``rects[i, camera]``: the pixel rectangle (x0, y0, x1, y1, clipped to the image) of the
    projection of object ``i``'s world box ``low``..``high`` by one camera."""
    fx, fy, cx, cy = k[0, 0], k[1, 1], k[0, 2], k[1, 2]
    for i in range(low.shape[0]):
        u_min = v_min = np.inf
        u_max = v_max = -np.inf
        for corner in range(8):
            d0 = (high[i, 0] if corner & 4 else low[i, 0]) - e[0, 3]
            d1 = (high[i, 1] if corner & 2 else low[i, 1]) - e[1, 3]
            d2 = (high[i, 2] if corner & 1 else low[i, 2]) - e[2, 3]
            c0 = _gemm3(d0, d1, d2, e[0, 0], e[1, 0], e[2, 0])
            c1 = _gemm3(d0, d1, d2, e[0, 1], e[1, 1], e[2, 1])
            z = max(_gemm3(d0, d1, d2, e[0, 2], e[1, 2], e[2, 2]), 1e-3)
            u = fx * c0 / z + cx
            v = fy * c1 / z + cy
            u_min, u_max = min(u_min, u), max(u_max, u)
            v_min, v_max = min(v_min, v), max(v_max, v)
        rects[i, camera, 0] = min(max(np.int64(np.floor(u_min)), 0), width)
        rects[i, camera, 1] = min(max(np.int64(np.floor(v_min)), 0), height)
        rects[i, camera, 2] = min(max(np.int64(np.floor(u_max + 1)), 0), width)
        rects[i, camera, 3] = min(max(np.int64(np.floor(v_max + 1)), 0), height)


@njit(cache=CACHE)
def rect_counts(runs, rects, camera, out):
    """``out[i, camera, k]``: pixels of label ``k`` in object ``i``'s rectangle ``rects[i,
    camera]`` (x0, y0, x1, y1, clipped to the image), from the :func:`label_runs` of the
    camera's mask."""
    top = out.shape[2]
    spans, row_starts = runs
    for i in range(rects.shape[0]):
        x0, y0, x1, y1 = rects[i, camera]
        for r in range(y0, y1):
            for run in range(row_starts[r], row_starts[r + 1]):
                start, stop, label = spans[run, 0], spans[run, 1], spans[run, 2]
                if stop <= x0:
                    continue
                if start >= x1:
                    break
                if 0 <= label < top:
                    out[i, camera, label] += min(stop, x1) - max(start, x0)


@njit(cache=CACHE, fastmath={"reassoc", "nnan", "nsz"})
def _weighted_spread(weight, values):
    """The standard deviation of ``values`` under ``weight`` (summing 1), its sums on vectors
    (OpenBLAS sums them in an order of its own: they differ from numpy's in the last bits)."""
    mean = 0.0
    for j in range(values.shape[0]):
        mean += weight[j] * values[j]
    spread = 0.0
    for j in range(values.shape[0]):
        spread += weight[j] * (values[j] - mean) * (values[j] - mean)
    return np.sqrt(spread)


@njit(cache=CACHE)
def ends(fine, centroid, eigvec, axis, share, reach, shape):
    """Per object, how far its ``fine`` points reach along ``+axis`` and ``-axis``
    (``reach`` (n, 2)) and the width and thickness (spreads along the middle and minor
    principal axes) of the points in the last ``share`` of its length at either end
    (``shape`` (n, 2, 2))."""
    n, count = fine.shape[0], fine.shape[1]
    along, weight = np.empty(count), np.empty(count)
    across = np.empty((2, count))
    for i in range(n):
        top, bottom = -np.inf, np.inf
        for j in range(count):
            d0 = fine[i, j, 0] - centroid[i, 0]
            d1 = fine[i, j, 1] - centroid[i, 1]
            d2 = fine[i, j, 2] - centroid[i, 2]
            along[j] = _gemv3(d0, d1, d2, axis[i, 0], axis[i, 1], axis[i, 2])
            top = max(top, along[j])
            bottom = min(bottom, along[j])
            for m in range(2):  # the middle axis, then the minor one
                col = 1 - m
                s = 0.0 + fine[i, j, 0] * eigvec[i, 0, col]
                s += fine[i, j, 1] * eigvec[i, 1, col]
                across[m, j] = s + fine[i, j, 2] * eigvec[i, 2, col]
        reach[i, 0], reach[i, 1] = top, -bottom
        cut = share * (top - bottom)
        for side in range(2):  # weights 1 / members on the end's points, 0 elsewhere
            members = 0
            for j in range(count):
                member = (along[j] >= top - cut) if side == 0 else (along[j] <= bottom + cut)
                weight[j] = member
                members += member
            scale = 1.0 / max(members, 1)
            for j in range(count):
                weight[j] *= scale
            for m in range(2):
                shape[i, side, m] = _weighted_spread(weight, across[m])


@njit(cache=CACHE)
def _least(values, count, width, out):
    """The ``width`` smallest of the first ``count`` of ``values`` into ``out``, ascending (all
    of them when fewer)."""
    filled = 0
    for j in range(count):
        v = values[j]
        if filled == width and not v < out[width - 1]:
            continue
        at = filled if filled < width else width - 1
        while at > 0 and out[at - 1] > v:
            out[at] = out[at - 1]
            at -= 1
        out[at] = v
        filled = min(filled + 1, width)


@njit(cache=CACHE)
def _quantile_10(least, count):
    """The 10th percentile of ``count`` values (``np.quantile``'s linear method, as it computes)
    from the smallest of them, ascending (at least ``count // 10 + 2``, or all)."""
    virtual = (count - 1) * 0.1
    below = int(np.floor(virtual))
    above = min(below + 1, count - 1)
    t = virtual - below
    low, high = least[below], least[above]
    if t >= 0.5:
        return high - (high - low) * (1 - t)
    return low + (high - low) * t


@njit(cache=CACHE)
def _near_picks(fine, centre, half, margin, picks):
    """Count the ``fine`` points (coordinates first, (3, m)) inside the box ``centre +- (half
    + margin)`` and copy the first ``picks.shape[1]`` of them to ``picks``; return how many lie
    inside and how many were picked."""
    h0, h1, h2 = half[0] + margin, half[1] + margin, half[2] + margin
    c0, c1, c2 = centre[0], centre[1], centre[2]
    flagged = 0
    for j in range(fine.shape[1]):  # a count on vectors, then the picks up to the first few
        flagged += (
            (abs(fine[0, j] - c0) <= h0)
            & (abs(fine[1, j] - c1) <= h1)
            & (abs(fine[2, j] - c2) <= h2)
        )
    picked = 0
    for j in range(fine.shape[1]):
        if picked == picks.shape[1]:
            break
        p0, p1, p2 = fine[0, j], fine[1, j], fine[2, j]
        if abs(p0 - c0) <= h0 and abs(p1 - c1) <= h1 and abs(p2 - c2) <= h2:
            picks[0, picked], picks[1, picked], picks[2, picked] = p0, p1, p2
            picked += 1
    return flagged, picked


@njit(cache=CACHE)
def _squared_norm(x0, x1, x2):
    return x0 * x0 + x1 * x1 + x2 * x2


@njit(cache=CACHE)
def _operands(points, count, x, y):
    """The two operands of :func:`_nearest_both` for the first ``count`` of ``points``
    (coordinates first, (3, m)): the coordinates with the squared norms (``x`` (4, m)), and
    the same doubled and negated (``y`` (4, m))."""
    for j in range(count):
        p0, p1, p2 = points[0, j], points[1, j], points[2, j]
        x[0, j], x[1, j], x[2, j] = p0, p1, p2
        x[3, j] = y[3, j] = _squared_norm(p0, p1, p2)
        y[0, j], y[1, j], y[2, j] = -2 * p0, -2 * p1, -2 * p2


@njit(cache=CACHE, fastmath={"nnan", "nsz"})
def _smallest(values, count):
    """The smallest of the first ``count`` values (none is NaN; the order does not matter)."""
    best = np.inf
    for j in range(count):
        best = min(best, values[j])
    return best


@njit(cache=CACHE)
def _nearest_both(x, y, count_x, count_y, rows, cols, scratch):
    """Squared distance from each of the first ``count_x`` points of ``x`` to the nearest of
    the first ``count_y`` of ``y`` into ``rows``, and from each of those of ``y`` to the nearest
    of ``x`` into ``cols`` (operands from :func:`_operands`; numpy's ``|x|^2 + |y|^2 - 2 x.y``
    with the BLAS product); clip at 0 and take the root after. One loop per step, so that each
    runs on vectors."""
    cols[:count_y] = np.inf
    for i in range(count_x):
        x0, x1, x2, xx = x[0, i], x[1, i], x[2, i], x[3, i]
        for j in range(count_y):
            scratch[j] = (xx + y[3, j]) + _gemm3(x0, x1, x2, y[0, j], y[1, j], y[2, j])
        for j in range(count_y):
            cols[j] = min(cols[j], scratch[j])
        rows[i] = _smallest(scratch, count_y)


@njit(cache=CACHE)
def _fine_side(d, valid, coarse_min, coarse_q10, share, contact_distance, least):
    """A pair's surface gap, 10th percentile and contact share from ``a``'s side: ``d`` the
    exact squared distances of its ``valid`` points near ``b``, on top of the coarse ones."""
    if valid == 0:
        return coarse_min, coarse_q10, 0.0
    touching = 0
    for j in range(valid):
        d[j] = np.sqrt(max(d[j], 0.0))
        touching += d[j] < contact_distance
    at = max(int(np.floor(0.1 * (valid - 1))), 0)
    _least(d, valid, at + 1, least)
    contact = touching / max(valid, 1) * share
    return min(coarse_min, least[0]), min(coarse_q10, least[at]), contact


@njit(cache=CACHE)
def surface_gaps(a, b, low, high, samples, fine, shuffle, near_count, contact_distance, out):
    """For each pair ``(a[p], b[p])``: the surface gap, the 10th percentile of the distances
    from a's points to b and the share of a's points in contact (``out[p]``). A coarse pass
    over the ``samples``; then up to ``near_count`` of each object's ``fine`` points (in
    ``shuffle`` order) that lie near the other's box (``low``, ``high``) are compared exactly.
    Both orders of two objects share one pass, read by rows for one and by columns for the
    other."""
    n, k, total = samples.shape[0], samples.shape[1], shuffle.shape[0]
    width = max(k, near_count)
    rows, cols, scratch = np.empty(width), np.empty(width), np.empty(width)
    least = np.empty(width)
    coarse_x, coarse_y = np.empty((n, 4, k)), np.empty((n, 4, k))
    shuffled = np.empty((n, 3, total))
    for i in range(n):
        _operands(samples[i].T, k, coarse_x[i], coarse_y[i])
        for j in range(total):
            for s in range(3):
                shuffled[i, s, j] = fine[i, shuffle[j], s]
    picks_u, picks_v = np.empty((3, near_count)), np.empty((3, near_count))
    fine_x, fine_y = np.empty((4, near_count)), np.empty((4, near_count))
    unused = np.empty((4, near_count))
    keep = min(int(np.floor((k - 1) * 0.1)) + 2, k)  # the smallest coarse distances q10 reads
    centre, half = (high + low) / 2, (high - low) / 2
    slot = np.full((n, n), -1, np.int64)  # where each unordered pair's results are
    done = np.empty((a.shape[0], 2, 3))  # from the smaller object's side, then the other's
    count = 0
    for q in range(a.shape[0]):
        u, v = min(a[q], b[q]), max(a[q], b[q])
        if slot[u, v] < 0:
            slot[u, v], pair = count, done[count]
            count += 1
            _nearest_both(coarse_x[u], coarse_y[v], k, k, rows, cols, scratch)
            for side in range(2):
                d = rows if side == 0 else cols
                for j in range(k):
                    d[j] = np.sqrt(max(d[j], 0.0))
                _least(d, k, keep, least)
                pair[side, 0], pair[side, 1] = least[0], _quantile_10(least, k)
            margin = pair[0, 0] + 0.01
            flagged_u, m_u = _near_picks(shuffled[u], centre[v], half[v], margin, picks_u)
            flagged_v, m_v = _near_picks(shuffled[v], centre[u], half[u], margin, picks_v)
            if m_u and m_v:
                _operands(picks_u, m_u, fine_x, unused)
                _operands(picks_v, m_v, unused, fine_y)
                _nearest_both(fine_x, fine_y, m_u, m_v, rows, cols, scratch)
            else:
                m_u = m_v = 0
            for side in range(2):
                pair[side] = _fine_side(
                    rows if side == 0 else cols,
                    m_u if side == 0 else m_v,
                    pair[side, 0],
                    pair[side, 1],
                    (flagged_u if side == 0 else flagged_v) / total,
                    contact_distance,
                    least,
                )
        out[q] = done[slot[u, v], 1 if a[q] > b[q] else 0]


@njit(cache=CACHE)
def _cone(samples, tip, axis, cos, miss):
    """The largest cosine to ``axis`` of the directions from ``tip`` to ``samples`` and, of the
    samples ahead of the tip, the smallest squared distance from the axis line (1 if none);
    ``cos`` and ``miss`` are scratch."""
    for j in range(samples.shape[0]):
        v0 = samples[j, 0] - tip[0]
        v1 = samples[j, 1] - tip[1]
        v2 = samples[j, 2] - tip[2]
        along = v0 * axis[0] + v1 * axis[1] + v2 * axis[2]
        length = max(np.sqrt(v0 * v0 + v1 * v1 + v2 * v2), 1e-6)
        cos[j] = along / length
        miss[j] = max(length**2 - along**2, 0.0) if along > 0 else 1.0
    return _largest(cos, samples.shape[0]), _smallest(miss, samples.shape[0])


@njit(cache=CACHE, fastmath={"nnan", "nsz"})
def _largest(values, count):
    """The largest of the first ``count`` values (none is NaN; the order does not matter)."""
    best = -np.inf
    for j in range(count):
        best = max(best, values[j])
    return best


@njit(cache=CACHE)
def _cone_exact(points, tip, axis, many, best_cos, best_miss):
    """:func:`_cone` over every point of an object, raising ``best_cos`` and lowering
    ``best_miss`` (a BLAS product, gemm when ``many`` pairs shared it, gemv otherwise)."""
    tip_along = tip[0] * axis[0] + tip[1] * axis[1] + tip[2] * axis[2]
    tip_squared = _squared_norm(tip[0], tip[1], tip[2])
    for j in range(points.shape[0]):
        p0, p1, p2 = points[j, 0], points[j, 1], points[j, 2]
        if many:
            along = _gemm3(p0, p1, p2, axis[0], axis[1], axis[2])
            dot = _gemm3(p0, p1, p2, -2 * tip[0], -2 * tip[1], -2 * tip[2])
        else:
            along = _gemv3(p0, p1, p2, axis[0], axis[1], axis[2])
            dot = _gemv3(p0, p1, p2, -2 * tip[0], -2 * tip[1], -2 * tip[2])
        along -= tip_along
        squared = max((_squared_norm(p0, p1, p2) + tip_squared) + dot, 1e-12)
        best_cos = max(best_cos, along / np.sqrt(squared))
        best_miss = min(best_miss, max(squared - along**2, 0.0) if along > 0 else 1.0)
    return best_cos, best_miss


@njit(cache=CACHE)
def pointing(a, b, centroid, axis, reach, ends, samples, points, segments, refine_cos, out):
    """Per pair ``(a[p], b[p])``: the cosine between a's axis turned towards b and the centres'
    offset (``out[p, 0]``), then for a's end facing b and its other end (``out[p, 1:5]`` and
    ``out[p, 5:9]``): the largest cosine between a's axis out of that end and the direction to a
    point of b, the smallest distance from that axis line of a point of b ahead of the end, and
    the end's width and thickness (``ends``). b's coarse ``samples`` first; a pair whose cosine
    passes ``refine_cos`` is measured on every point of b."""
    count, n = a.shape[0], centroid.shape[0]
    cos, miss = np.empty(samples.shape[1]), np.empty(samples.shape[1])
    turned = np.empty((count, 3))
    tips = np.empty((count, 2, 3))
    for p in range(count):
        i, j = a[p], b[p]
        o0 = centroid[j, 0] - centroid[i, 0]
        o1 = centroid[j, 1] - centroid[i, 1]
        o2 = centroid[j, 2] - centroid[i, 2]
        towards = axis[i, 0] * o0 + axis[i, 1] * o1 + axis[i, 2] * o2 >= 0
        sign = 1.0 if towards else -1.0
        front = 0 if towards else 1
        for s in range(3):
            turned[p, s] = axis[i, s] * sign
        distance = np.sqrt(o0 * o0 + o1 * o1 + o2 * o2)
        along = o0 * turned[p, 0] + o1 * turned[p, 1] + o2 * turned[p, 2]
        out[p, 0] = along / max(distance, 1e-6)
        for end in range(2):
            ahead = turned[p] if end == 0 else -turned[p]
            length = reach[i, front if end == 0 else 1 - front]
            for s in range(3):
                tips[p, end, s] = centroid[i, s] + ahead[s] * length
            at = 1 + 4 * end
            out[p, at], out[p, at + 1] = _cone(samples[j], tips[p, end], ahead, cos, miss)
            out[p, at + 2 : at + 4] = ends[i, front if end == 0 else 1 - front]
    for end in range(2):  # how many pairs share each b's exact pass decides BLAS's kernel
        at = 1 + 4 * end
        sharing = np.zeros(n, np.int64)
        for p in range(count):
            if out[p, at] > refine_cos:
                sharing[b[p]] += 1
        for p in range(count):
            j = b[p]
            if out[p, at] > refine_cos and segments[j, 1] > segments[j, 0]:
                ahead = turned[p] if end == 0 else -turned[p]
                out[p, at], out[p, at + 1] = _cone_exact(
                    points[segments[j, 0] : segments[j, 1]],
                    tips[p, end],
                    ahead,
                    sharing[j] > 1,
                    out[p, at],
                    out[p, at + 1],
                )
            out[p, at + 1] = np.sqrt(out[p, at + 1])


@njit(cache=CACHE)
def pair_rows(a, b, low, high, centroid, samples, pixels, mean_depth, area, counts, out):
    """The box, overlap, support and per-camera columns of each pair's row of ``out`` (the
    surface, pointing and centre-cosine columns are :func:`surface_gaps`' and
    :func:`pointing`'s); the row of a pair with an unseen object stays zero. Columns in
    ``features.PAIR_BASE`` order, then ``PAIR_CAMERA`` per camera."""
    k = samples.shape[1]
    for p in range(a.shape[0]):
        i, j = a[p], b[p]
        seen_i = seen_j = 0.0
        for c in range(pixels.shape[1]):
            seen_i += pixels[i, c]
            seen_j += pixels[j, c]
        if seen_i == 0 or seen_j == 0:
            out[p] = 0.0
            continue
        row = out[p]
        distance = 0.0
        box = 0.0
        inter, vol_i, vol_j = 1.0, 1.0, 1.0
        for s in range(3):
            row[s] = centroid[j, s] - centroid[i, s]
            distance += row[s] * row[s]
            gap = max(low[j, s] - high[i, s], low[i, s] - high[j, s])
            row[4 + s] = gap
            box += max(gap, 0.0) ** 2
            inter *= max(min(high[i, s], high[j, s]) - max(low[i, s], low[j, s]), 0.0)
            vol_i *= max(high[i, s] - low[i, s], 1e-3)
            vol_j *= max(high[j, s] - low[j, s], 1e-3)
        row[3], row[7] = np.sqrt(distance), np.sqrt(box)
        row[11], row[12] = inter / vol_i, inter / vol_j
        inside = 0
        top = -np.inf
        for m in range(k):
            inside += (
                samples[i, m, 0] >= low[j, 0] - 0.01
                and samples[i, m, 0] <= high[j, 0] + 0.01
                and samples[i, m, 1] >= low[j, 1] - 0.01
                and samples[i, m, 1] <= high[j, 1] + 0.01
                and samples[i, m, 2] >= low[j, 2] - 0.01
                and samples[i, m, 2] <= high[j, 2] + 0.01
            )
            over = (
                low[i, 0] <= samples[j, m, 0] <= high[i, 0]
                and low[i, 1] <= samples[j, m, 1] <= high[i, 1]
            )
            if over:
                top = max(top, samples[j, m, 2])
        row[13] = inside / k
        for s in range(2):
            row[14 + s] = min(centroid[i, s] - low[j, s], high[j, s] - centroid[i, s])
        row[16] = low[i, 2] - (top if np.isfinite(top) else high[j, 2])
        row[17] = low[i, 2] - high[j, 2]
        for c in range(pixels.shape[1]):
            at = 27 + 4 * c
            row[at] = counts[i, c, j + 1] / area[i, c]
            row[at + 1] = counts[i, c, i + 1] / area[i, c]
            both = pixels[i, c] > 0 and pixels[j, c] > 0
            row[at + 2] = mean_depth[i, c] - mean_depth[j, c] if both else 0.0
            row[at + 3] = 1.0 if both else 0.0
