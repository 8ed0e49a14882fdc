"""Compiled per-pixel kernel of the open3d renderer's table box (avlib.jit; None without numba).

`table_depth` is `clip_depth(_ray_box_top_first(o, dw, lo, hi))` of avlib.sim.scene in one loop over the pixels:
the same float32 operations in the same order per pixel (ray direction R (x, y, 1), top-face hit, slab test of the
box for the rays from above that miss the top, clipping to [near, far]), so the depth is bit for bit the numpy one.
"""
from __future__ import annotations

import numpy as np

from avlib.jit import njit


def _box_entry_py(dx, dy, dz, o, lo, hi):
    """Entry distance of the ray o + t (dx, dy, dz) into the box [lo, hi] (float32), inf on a miss: _ray_box of
    avlib.sim.scene for one ray (np.fmin/np.fmax ignore NaN, np.maximum/np.minimum propagate it)."""
    inf = np.float32(np.inf)
    nan = np.float32(np.nan)
    tmin = np.float32(0.0)
    tmax = inf
    for k in range(3):
        dk = dx if k == 0 else (dy if k == 1 else dz)
        inv = np.float32(1.0) / dk
        t1 = (lo[k] - o[k]) * inv
        t2 = (hi[k] - o[k]) * inv
        if t1 != t1:
            mn = t2
            mx = t2
        elif t2 != t2:
            mn = t1
            mx = t1
        else:
            mn = t1 if t1 <= t2 else t2
            mx = t1 if t1 >= t2 else t2
        if tmin != tmin or mn != mn:
            tmin = nan
        elif mn > tmin:
            tmin = mn
        if tmax != tmax or mx != mx:
            tmax = nan
        elif mx < tmax:
            tmax = mx
    return tmin if (tmax >= tmin and tmin > 0) else inf


_box_entry = njit(_box_entry_py)


def _table_depth_py(xs, ys, R, o, lo, hi, near, far):
    """(H*W,) float32 clipped z-depth of the box [lo, hi] alone, row-major. xs (W,), ys (H,): the camera ray's x per
    column and y per row; R (3,3), o, lo, hi (3,), near, far: all float32."""
    W = xs.shape[0]
    H = ys.shape[0]
    out = np.empty(H * W, np.float32)
    inf = np.float32(np.inf)
    nan = np.float32(np.nan)
    above = o[2] > hi[2]
    over = lo[0] <= o[0] and o[0] <= hi[0] and lo[1] <= o[1] and o[1] <= hi[1]
    num = hi[2] - o[2]
    rest = np.zeros(W, np.bool_)
    for r in range(H):
        a0 = R[0, 1] * ys[r]
        a1 = R[1, 1] * ys[r]
        a2 = R[2, 1] * ys[r]
        base = r * W
        n_rest = 0
        if above:  # branch-free (vectorised) top face; the rays that may meet a side are marked for the slab test
            for c in range(W):
                dx = (R[0, 0] * xs[c] + a0) + R[0, 2]
                dy = (R[1, 0] * xs[c] + a1) + R[1, 2]
                dz = (R[2, 0] * xs[c] + a2) + R[2, 2]
                t = num / dz
                x = o[0] + t * dx
                y = o[1] + t * dy
                top = (t > 0) & (x >= lo[0]) & (x <= hi[0]) & (y >= lo[1]) & (y <= hi[1])
                d = t if top else inf
                out[base + c] = d if ((d >= near) & (d <= far)) else nan
                m = (not top) & (dz < 0) & (not over)
                rest[c] = m
                n_rest += m
        if not above or n_rest:
            for c in range(W):
                if above and not rest[c]:
                    continue
                dx = (R[0, 0] * xs[c] + a0) + R[0, 2]
                dy = (R[1, 0] * xs[c] + a1) + R[1, 2]
                dz = (R[2, 0] * xs[c] + a2) + R[2, 2]
                d = _box_entry(dx, dy, dz, o, lo, hi)
                out[base + c] = d if ((d >= near) & (d <= far)) else nan
    return out


table_depth = njit(_table_depth_py)


def _polygon_pixels_py(poly, u0, u1, v0, v1, width):
    """Flat indices (row-major, image width `width`) of the pixels of rectangle [u0,u1] x [v0,v1] within one pixel
    of the convex polygon poly (n,2) (pixel coordinates, in order): Open3DRenderer._hull_pixels after its hull, with
    the same float64 operations per row and edge. An empty (0,) array with ok False when a row meets no edge."""
    n = poly.shape[0]
    rows = v1 - v0 + 1
    lo_y = poly[0, 1]
    hi_y = poly[0, 1]
    for i in range(1, n):
        lo_y = min(lo_y, poly[i, 1])
        hi_y = max(hi_y, poly[i, 1])
    left = np.empty(rows)
    right = np.empty(rows)
    nan = np.nan
    for r in range(rows):
        y = np.float64(v0 + r)
        y = lo_y if y < lo_y else (hi_y if y > hi_y else y)  # np.clip
        lmin = nan  # nanmin of the edge crossings, then of the on-vertex xs; fmin of the two
        rmax = nan
        vmin = nan
        vmax = nan
        for i in range(n):
            px = poly[i, 0]
            py = poly[i, 1]
            j = i + 1 if i + 1 < n else 0
            dy = poly[j, 1] - py
            t = (y - py) / dy
            x = px + t * (poly[j, 0] - px)
            if (t >= 0) & (t <= 1) & (dy != 0):  # x is finite here
                if lmin != lmin or x < lmin:
                    lmin = x
                if rmax != rmax or x > rmax:
                    rmax = x
            if abs(y - py) <= 1e-9:
                if vmin != vmin or px < vmin:
                    vmin = px
                if vmax != vmax or px > vmax:
                    vmax = px
        left[r] = vmin if lmin != lmin else (lmin if vmin != vmin else min(lmin, vmin))
        right[r] = vmax if rmax != rmax else (rmax if vmax != vmax else max(rmax, vmax))
        if not (np.isfinite(left[r]) and np.isfinite(right[r])):
            return np.zeros(0, np.int64), False
    out = np.empty(rows * (u1 - u0 + 1), np.int64)
    m = 0
    for r in range(rows):
        lo = left[r]
        hi = right[r]
        if r > 0:
            lo = min(lo, left[r - 1])
            hi = max(hi, right[r - 1])
        if r + 1 < rows:
            lo = min(lo, left[r + 1])
            hi = max(hi, right[r + 1])
        lo = lo - 1.0
        hi = hi + 1.0
        base = (r + v0) * width
        for c in range(u0, u1 + 1):
            cf = np.float64(c)
            if cf >= lo and cf <= hi:
                out[m] = base + c
                m += 1
    return out[:m], True


polygon_pixels = njit(_polygon_pixels_py)
