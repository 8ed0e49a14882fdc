"""Compiled kernels of grasp synthesis (avlib.jit; None without numba): the no-grasp proof's pair test, the
contact-patch test's box neighbours, sector maxima and hull rounds, the candidates' base frames and the collision
pre-test's witness dedup (bit for bit the numpy code of avlib.grasp.patch's _box_neighbours, _sector_farthest and
_convex_hull, and of avlib.grasp.collision's base_frames and GripperChecker._add_witnesses)."""
from __future__ import annotations

import math

import numpy as np

from avlib.jit import njit

QUALITY_MARGIN_DEG = 1e-6  # far above the rounding of two arccos of the same argument (about 1e-13 deg)
COSINE_MARGIN = 1e-12  # added to each |cos|: far above the rounding of a dot product of unit-scale vectors (1e-15),
# which arccos near 1 would magnify (one ulp below 1 is already 8.5e-7 deg)
WIDTH_MARGIN = 1e-9  # m, far above the rounding of a distance below 0.1 m (about 1e-17 m)


def _pair_may_exist_py(P, N, radius, voxel, max_width, min_quality):
    """Whether some pair of the points P (n,3) with unit normals N (n,3) (world m) may be an antipodal pair of
    `_antipodal_pairs` (distance <= radius, distance + voxel <= max_width, quality 180 - (A + B) >= min_quality
    deg). Every pair is tested in float64, with margins that cover the rounding of the numpy computation: radius
    and width up by WIDTH_MARGIN (and the radius by a 1e-9 fraction), each |cos| up by COSINE_MARGIN, the quality
    limit down by QUALITY_MARGIN_DEG. So False means that `_antipodal_pairs` finds no pair; True only that it may."""
    n = P.shape[0]
    r = radius * (1.0 + 1e-9) + WIDTH_MARGIN
    r2 = r * r
    # both angles <= 180 - min_quality: |d . n| >= cos(that) |d| for either normal (a margin of 1e-3 on the square);
    # no pre-filter when that angle is near 90 deg or more (its cosine would drown in the dot product's rounding)
    c = math.cos(math.radians(min(90.0, max(0.0, 180.0 - min_quality))))
    c2 = c * c * (1.0 - 1e-3) if c > 1e-6 else 0.0
    w_max = max_width + WIDTH_MARGIN
    q_min = min_quality - QUALITY_MARGIN_DEG
    for i in range(n):
        for j in range(i + 1, n):
            dx = P[j, 0] - P[i, 0]
            dy = P[j, 1] - P[i, 1]
            dz = P[j, 2] - P[i, 2]
            d2 = dx * dx + dy * dy + dz * dz
            if d2 > r2 or d2 == 0.0:
                continue
            ca = dx * N[i, 0] + dy * N[i, 1] + dz * N[i, 2]
            if ca * ca < c2 * d2:
                continue
            cb = dx * N[j, 0] + dy * N[j, 1] + dz * N[j, 2]
            if cb * cb < c2 * d2:
                continue
            dist = math.sqrt(d2)
            if dist + voxel > w_max:
                continue
            a = min(1.0, abs(ca) / dist + COSINE_MARGIN)  # never below the numpy search's cosine: angles never above
            b = min(1.0, abs(cb) / dist + COSINE_MARGIN)
            if 180.0 - (math.degrees(math.acos(a)) + math.degrees(math.acos(b))) >= q_min:
                return True
    return False


pair_may_exist = njit(_pair_may_exist_py)


def _box_neighbours_py(pairs, row_of, P32, F0, F1, F2, ht, hs):
    """The loop of avlib.grasp.patch._box_neighbours: for each point pair (a, b) of `pairs` (K,2) whose a is a
    candidate row (row_of[a] >= 0), then for each whose b is, the neighbour's tangent coordinates about the
    row's point, kept when inside the patch box. P32 (3,N) float32 points by coordinate; F0, F1, F2 (3,nc) float32:
    each row's normal and tangent axes by coordinate; ht, hs float32 half extents. The same float32 operations
    in numpy's order per pair (d = p_b - p_a; ((d0 f0 + d1 f1) + d2 f2), times -1 for the b rows) and float32
    comparisons (numpy compares a float32 array with a Python float in float32). Returns (rows, y, z)."""
    K = pairs.shape[0]
    rows = np.empty(2 * K, np.int64)
    ys = np.empty(2 * K)
    zs = np.empty(2 * K)
    n = 0
    neg = np.float32(-1.0)
    for side in range(2):
        for k in range(K):
            a = pairs[k, 0]
            b = pairs[k, 1]
            r = row_of[a] if side == 0 else row_of[b]
            if r < 0:
                continue
            d0 = P32[0, b] - P32[0, a]
            d1 = P32[1, b] - P32[1, a]
            d2 = P32[2, b] - P32[2, a]
            x = (d0 * F0[0, r] + d1 * F0[1, r]) + d2 * F0[2, r]
            if not abs(x) <= ht:
                continue
            y = (d0 * F1[0, r] + d1 * F1[1, r]) + d2 * F1[2, r]
            z = (d0 * F2[0, r] + d1 * F2[1, r]) + d2 * F2[2, r]
            if side == 1:
                y = y * neg
                z = z * neg
            if abs(y) <= hs and abs(z) <= hs:
                rows[n] = r
                ys[n] = np.float64(y)
                zs[n] = np.float64(z)
                n += 1
    return rows[:n], ys[:n], zs[:n]


box_neighbours = njit(_box_neighbours_py)


def _hull_links_py(vy, vz, prev, nxt, rounds):
    """The rounds of avlib.grasp.patch._convex_hull in one loop: each round marks every live vertex whose turn
    (prev -> it -> next, the same float64 cross product) is <= 1e-14 as reflex, drops them all, and re-links each
    live vertex's prev and next pointers past the dropped ones; stops after a round with none. prev and nxt (n,)
    are updated in place. Returns the live vertex indices in increasing order (nxt is valid at them)."""
    n = vy.shape[0]
    alive = np.ones(n, np.bool_)
    live = np.arange(n)
    m = n
    reflex = np.zeros(n, np.bool_)
    for _ in range(rounds):
        any_reflex = False
        for j in range(m):
            i = live[j]
            p = prev[i]
            q = nxt[i]
            y0 = vy[i]
            z0 = vz[i]
            cross = (y0 - vy[p]) * (vz[q] - z0) - (z0 - vz[p]) * (vy[q] - y0)
            reflex[j] = cross <= 1e-14
            any_reflex |= reflex[j]
        if not any_reflex:
            break
        k = 0
        for j in range(m):
            if reflex[j]:
                alive[live[j]] = False
            else:
                live[k] = live[j]
                k += 1
        m = k
        for j in range(m):  # a dropped vertex keeps its pointers, so chasing them is numpy's ptr[t] jumps
            i = live[j]
            t = prev[i]
            while not alive[t]:
                t = prev[t]
            prev[i] = t
        for j in range(m):
            i = live[j]
            t = nxt[i]
            while not alive[t]:
                t = nxt[t]
            nxt[i] = t
    return live[:m].copy()


hull_links = njit(_hull_links_py)


def _scatter_max_py(out, key, values):
    """np.maximum.at(out, key, values) (out (m,) float64 updated in place): NaN propagates, and a tie takes the
    incoming value, as np.maximum's (which tells +0.0 from -0.0 only that way)."""
    for i in range(key.shape[0]):
        k = key[i]
        a = out[k]
        b = values[i]
        if a == a and (b != b or b >= a):
            out[k] = b


scatter_max = njit(_scatter_max_py)


def _base_frames_py(p1, p2):
    """avlib.grasp.collision.base_frames in one loop over the pairs p1, p2 (K,3) float64: the same float64
    operations per pair in numpy's order (y = p1 - p2 over sqrt((y0^2 + y1^2) + y2^2), np.cross's products and
    differences with (0, 0, 1) written out, the flips as products with -1), so the same bits, signed zeros
    included. Returns ((K,3,3) rotations, columns x, y, z; (K,) validity)."""
    K = p1.shape[0]
    R = np.empty((K, 3, 3))
    ok = np.empty(K, np.bool_)
    for k in range(K):
        y0 = p1[k, 0] - p2[k, 0]
        y1 = p1[k, 1] - p2[k, 1]
        y2 = p1[k, 2] - p2[k, 2]
        n = math.sqrt((y0 * y0 + y1 * y1) + y2 * y2)
        y0 = y0 / n
        y1 = y1 / n
        y2 = y2 / n
        z0 = y1 * 1.0 - y2 * 0.0  # cross(y, (0, 0, 1))
        z1 = y2 * 0.0 - y0 * 1.0
        z2 = y0 * 0.0 - y1 * 0.0
        nz = math.sqrt((z0 * z0 + z1 * z1) + z2 * z2)
        good = nz > 1e-3
        d = nz if good else 1.0
        z0 = z0 / d
        z1 = z1 / d
        z2 = z2 / d
        x0 = y1 * z2 - y2 * z1  # cross(y, z)
        x1 = y2 * z0 - y0 * z2
        x2 = y0 * z1 - y1 * z0
        if z0 < 0:
            x0, x1, x2 = x0 * -1.0, x1 * -1.0, x2 * -1.0
            z0, z1, z2 = z0 * -1.0, z1 * -1.0, z2 * -1.0
        if x2 < 0:
            x0, x1, x2 = x0 * -1.0, x1 * -1.0, x2 * -1.0
            y0, y1, y2 = y0 * -1.0, y1 * -1.0, y2 * -1.0
        R[k, 0, 0] = x0
        R[k, 1, 0] = x1
        R[k, 2, 0] = x2
        R[k, 0, 1] = y0
        R[k, 1, 1] = y1
        R[k, 2, 1] = y2
        R[k, 0, 2] = z0
        R[k, 1, 2] = z1
        R[k, 2, 2] = z2
        ok[k] = good
    return R, ok


base_frames = njit(_base_frames_py)


def _first_distinct_py(w, cap):
    """Indices of the first `cap` distinct rows of w (n,3) float64 in order of first occurrence, rows compared by
    value (-0.0 equals 0.0; a row holding NaN equals none): np.sort(np.unique(w, axis=0, return_index=True)[1])
    [:cap] for finite rows."""
    n = w.shape[0]
    keep = np.empty(min(n, cap), np.int64)
    m = 0
    for i in range(n):
        if m == cap:
            break
        new = True
        for j in range(m):
            k = keep[j]
            if w[i, 0] == w[k, 0] and w[i, 1] == w[k, 1] and w[i, 2] == w[k, 2]:
                new = False
                break
        if new:
            keep[m] = i
            m += 1
    return keep[:m]


first_distinct = njit(_first_distinct_py)
