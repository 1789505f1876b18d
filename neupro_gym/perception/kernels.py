"""Compiled loops behind :mod:`neupro_gym.perception.features` (numba, which robosuite needs).

The features are defined by numpy code: matrix products through OpenBLAS, reductions and
element-wise steps. Each loop here computes the same numbers in the same order of operations,
with OpenBLAS's fused multiply-adds where the numpy code took a matrix product (:func:`_gemm3`
for a product of two matrices, :func:`_gemv3` for a matrix and one vector), so a frame's
features do not depend on which code computed them; only the weighted means of an end's
width and thickness (long BLAS sums) may differ in their last bit. One call does one frame's
pixels of one camera, or all of a frame's objects or pairs: no Python loop over objects or
pairs remains.

>>> import numpy as np
>>> mask = np.array([[0, 1], [2, 1]], np.int32)
>>> counts = np.zeros(2, np.int64)
>>> int(label_counts(mask, counts)), counts.tolist()
(2, [2, 1])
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
def label_counts(mask, counts):
    """Add each label's pixel count (label ``k`` to ``counts[k - 1]``; labels above
    ``len(counts)`` are not counted) and return the largest label."""
    top = 0
    n = counts.shape[0]
    for r in range(mask.shape[0]):
        for c in range(mask.shape[1]):
            k = mask[r, c]
            if k > top:
                top = k
            if 0 < k <= n:
                counts[k - 1] += 1
    return top


@njit(cache=CACHE)
def back_project(mask, depth, k, e, camera, cursor, points, sums, second, depth_sum, low, high):
    """World points of one camera's masked pixels (row after row), written per object at
    ``cursor`` (advanced), with each object's sums of coordinates (``sums`` (n, 3)), of their
    products (``second`` (n, 6), upper triangle row by row) and of depth (``depth_sum[:,
    camera]``), and its box (``low``, ``high``). False if some masked depth is not finite and
    positive."""
    fx, fy, cx, cy = k[0, 0], k[1, 1], k[0, 2], k[1, 2]
    ok = True
    for r in range(mask.shape[0]):
        for c in range(mask.shape[1]):
            label = mask[r, c]
            if label <= 0:
                continue
            i = label - 1
            z = np.float64(depth[r, c])
            if not (np.isfinite(z) and z > 0):
                ok = False
            q0 = (c + 0.5 - cx) * z / fx
            q1 = (r + 0.5 - cy) * z / fy
            at = cursor[i]
            cursor[i] += 1
            for a in range(3):
                p = _gemm3(q0, q1, z, e[a, 0], e[a, 1], e[a, 2]) + e[a, 3]
                points[at, a] = p
                sums[i, a] += p
                low[i, a] = min(low[i, a], p)
                high[i, a] = max(high[i, a], p)
            p0, p1, p2 = points[at, 0], points[at, 1], points[at, 2]
            second[i, 0] += p0 * p0
            second[i, 1] += p0 * p1
            second[i, 2] += p0 * p2
            second[i, 3] += p1 * p1
            second[i, 4] += p1 * p2
            second[i, 5] += p2 * p2
            depth_sum[i, camera] += z
    return ok


@njit(cache=CACHE)
def rect_counts(mask, rects, camera, out):
    """``out[i, camera, k]``: pixels of label ``k`` in object ``i``'s rectangle ``rects[i]``
    (x0, y0, x1, y1, already clipped to the image)."""
    top = out.shape[2]
    for i in range(rects.shape[0]):
        for r in range(rects[i, 1], rects[i, 3]):
            for c in range(rects[i, 0], rects[i, 2]):
                k = mask[r, c]
                if k < top:
                    out[i, camera, k] += 1


@njit(cache=CACHE)
def ends(fine, centroid, eigvec, axis, share, reach, shape):
    """Per object, how far its ``fine`` points reach along ``+axis`` and ``-axis``
    (``reach`` (n, 2)) and the width and thickness (spreads along the middle and minor
    principal axes) of the points in the last ``share`` of its length at either end
    (``shape`` (n, 2, 2))."""
    n, count = fine.shape[0], fine.shape[1]
    along = np.empty(count)
    across = np.empty((count, 2))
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
                across[j, m] = s + fine[i, j, 2] * eigvec[i, 2, col]
        reach[i, 0], reach[i, 1] = top, -bottom
        cut = share * (top - bottom)
        for side in range(2):
            members = 0
            for j in range(count):
                if (along[j] >= top - cut) if side == 0 else (along[j] <= bottom + cut):
                    members += 1
            weight = 1.0 / max(members, 1)
            for m in range(2):
                mean = 0.0
                for j in range(count):
                    if (along[j] >= top - cut) if side == 0 else (along[j] <= bottom + cut):
                        mean += weight * across[j, m]
                spread = 0.0
                for j in range(count):
                    if (along[j] >= top - cut) if side == 0 else (along[j] <= bottom + cut):
                        spread += weight * (across[j, m] - mean) ** 2
                shape[i, side, m] = np.sqrt(spread)


@njit(cache=CACHE)
def _quantile_10(sorted_values):
    """The 10th percentile of sorted values (``np.quantile``'s linear method, as it computes)."""
    count = sorted_values.shape[0]
    virtual = (count - 1) * 0.1
    below = int(np.floor(virtual))
    above = min(below + 1, count - 1)
    t = virtual - below
    low, high = sorted_values[below], sorted_values[above]
    if t >= 0.5:
        return high - (high - low) * (1 - t)
    return low + (high - low) * t


@njit(cache=CACHE)
def _near_picks(fine, shuffle, centre, half, margin, near, picks):
    """Flag the ``fine`` points (in ``shuffle`` order) inside the box ``centre +- (half +
    margin)`` in ``near`` and write the first ``len(picks)`` flagged ones' indices to
    ``picks``; return how many are flagged and how many were picked."""
    flagged, picked = 0, 0
    for j in range(shuffle.shape[0]):
        s = shuffle[j]
        inside = True
        for a in range(3):
            if not abs(fine[s, a] - centre[a]) <= half[a] + margin:
                inside = False
        near[j] = inside
        if inside:
            flagged += 1
            if picked < picks.shape[0]:
                picks[picked] = s
                picked += 1
    return flagged, picked


@njit(cache=CACHE)
def _squared_norm(x0, x1, x2):
    return x0 * x0 + x1 * x1 + x2 * x2


@njit(cache=CACHE)
def _operands(points, x, y):
    """The two operands of :func:`_nearest_both` for ``points`` (m, 3): coordinates first,
    with the squared norms (``x`` (4, m)), and the same doubled and negated (``y`` (4, m))."""
    for j in range(points.shape[0]):
        p0, p1, p2 = points[j, 0], points[j, 1], points[j, 2]
        x[0, j], x[1, j], x[2, j] = p0, p1, p2
        x[3, j] = y[3, j] = _squared_norm(p0, p1, p2)
        y[0, j], y[1, j], y[2, j] = -2 * p0, -2 * p1, -2 * p2


@njit(cache=CACHE)
def _nearest_both(x, y, count_x, count_y, rows, cols):
    """Squared distance from each of the first ``count_x`` points of ``x`` to the nearest of
    the first ``count_y`` of ``y`` into ``rows``, and from each of those of ``y`` to the nearest
    of ``x`` into ``cols`` (operands from :func:`_operands`; numpy's ``|x|^2 + |y|^2 - 2 x.y``
    with the BLAS product); clip at 0 and take the root after."""
    cols[:count_y] = np.inf
    for i in range(count_x):
        x0, x1, x2, xx = x[0, i], x[1, i], x[2, i], x[3, i]
        best = np.inf
        for j in range(count_y):
            d = (xx + y[3, j]) + _gemm3(x0, x1, x2, y[0, j], y[1, j], y[2, j])
            best = min(best, d)
            cols[j] = min(cols[j], d)
        rows[i] = best


@njit(cache=CACHE)
def _fine_side(d, valid, coarse_min, coarse_q10, share, contact_distance):
    """A pair's surface gap, 10th percentile and contact share from ``a``'s side: ``d`` the
    exact squared distances of its ``valid`` points near ``b``, on top of the coarse ones."""
    if valid == 0:
        return coarse_min, coarse_q10, 0.0
    dist = np.sqrt(np.maximum(d[:valid], 0.0))
    ranked = np.sort(dist)
    at = max(int(np.floor(0.1 * (valid - 1))), 0)
    touching = 0
    for v in dist:
        if v < contact_distance:
            touching += 1
    contact = touching / max(valid, 1) * share
    return min(coarse_min, ranked[0]), min(coarse_q10, ranked[at]), contact


@njit(cache=CACHE)
def surface_gaps(u, v, samples, fine, shuffle, centre, half, near_count, contact_distance, out):
    """For each unordered pair ``(u[p], v[p])``, from both sides (``out[p, 0]`` for u's points
    to v, ``out[p, 1]`` for v's to u): the surface gap, the 10th percentile of the distances and
    the contact share. A coarse pass over the ``samples``; then up to ``near_count`` of each
    object's ``fine`` points (in ``shuffle`` order) that lie near the other's box are
    compared exactly."""
    n, k, total = samples.shape[0], samples.shape[1], shuffle.shape[0]
    rows, cols = np.empty(max(k, near_count)), np.empty(max(k, near_count))
    near = np.empty(total, np.bool_)
    picks_u, picks_v = np.empty(near_count, np.int64), np.empty(near_count, np.int64)
    coarse_x, coarse_y = np.empty((n, 4, k)), np.empty((n, 4, k))
    for i in range(n):
        _operands(samples[i], coarse_x[i], coarse_y[i])
    fine_x, fine_y = np.empty((4, near_count)), np.empty((4, near_count))
    scratch = np.empty((4, near_count))
    for p in range(u.shape[0]):
        a, b = u[p], v[p]
        _nearest_both(coarse_x[a], coarse_y[b], k, k, rows, cols)
        coarse_u = np.sort(np.sqrt(np.maximum(rows[:k], 0.0)))
        coarse_v = np.sort(np.sqrt(np.maximum(cols[:k], 0.0)))
        margin = coarse_u[0] + 0.01
        flagged_u, m_u = _near_picks(fine[a], shuffle, centre[b], half[b], margin, near, picks_u)
        flagged_v, m_v = _near_picks(fine[b], shuffle, centre[a], half[a], margin, near, picks_v)
        if m_u and m_v:
            _operands(fine[a][picks_u[:m_u]], fine_x, scratch)
            _operands(fine[b][picks_v[:m_v]], scratch, fine_y)
            _nearest_both(fine_x, fine_y, m_u, m_v, rows, cols)
        else:
            m_u = m_v = 0
        out[p, 0] = _fine_side(
            rows, m_u, coarse_u[0], _quantile_10(coarse_u), flagged_u / total, contact_distance
        )
        out[p, 1] = _fine_side(
            cols, m_v, coarse_v[0], _quantile_10(coarse_v), flagged_v / total, contact_distance
        )


@njit(cache=CACHE)
def _cone(samples, tip, axis):
    """The largest cosine to ``axis`` of the directions from ``tip`` to ``samples`` and, of the
    samples ahead of the tip, the smallest squared distance from the axis line (1 if none)."""
    best_cos, best_miss = -np.inf, np.inf
    for j in range(samples.shape[0]):
        v0 = samples[j, 0] - tip[0]
        v1 = samples[j, 1] - tip[1]
        v2 = samples[j, 2] - tip[2]
        along = v0 * axis[0] + v1 * axis[1] + v2 * axis[2]
        length = max(np.sqrt(v0 * v0 + v1 * v1 + v2 * v2), 1e-6)
        best_cos = max(best_cos, along / length)
        best_miss = min(best_miss, max(length**2 - along**2, 0.0) if along > 0 else 1.0)
    return best_cos, best_miss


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
            out[p, at], out[p, at + 1] = _cone(samples[j], tips[p, end], ahead)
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
