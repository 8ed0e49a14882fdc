"""Compiled per-pixel kernel of the open3d renderer's table box (avlib.jit; None without numba).

`table_depth` is `clip_depth(_ray_box_top_first(o, dw, lo, hi))` of avlib.sim.scene in one loop over the pixels:
the same float32 operations in the same order per pixel (ray direction R (x, y, 1), top-face hit, slab test of the
box for the rays from above that miss the top, clipping to [near, far]), so the depth is bit for bit the numpy one
(without fast-math, so vector instructions do each lane's IEEE operations as the scalar code would).
"""
from __future__ import annotations

import numpy as np

from avlib.jit import njit


def _slab_py(o_k, lo_k, hi_k, dk, tmin, tmax):
    """One axis of _ray_box of avlib.sim.scene (float32): (tmin, tmax) after the slab [lo_k, hi_k] for the ray
    coordinate o_k + t dk; np.fmin/np.fmax ignore NaN, np.maximum/np.minimum propagate it. Selects only, no
    branches, so that the pixel loop below compiles to vector instructions."""
    inv = np.float32(1.0) / dk
    t1 = (lo_k - o_k) * inv
    t2 = (hi_k - o_k) * inv
    n1 = t1 != t1
    n2 = t2 != t2
    mn = t2 if n1 else (t1 if n2 else (t1 if t1 <= t2 else t2))
    mx = t2 if n1 else (t1 if n2 else (t1 if t1 >= t2 else t2))
    tmin_new = mn if mn > tmin else tmin
    tmax_new = mx if mx < tmax else tmax
    nan = np.float32(np.nan)
    return (nan if (tmin != tmin) | (mn != mn) else tmin_new), (nan if (tmax != tmax) | (mx != mx) else tmax_new)


_slab = njit(_slab_py) or _slab_py


def _table_depth_py(xs, ys, R, o, lo, hi, near, far):
    """(H*W,) float32 clipped z-depth of the box [lo, hi] alone, row-major. xs (W,), ys (H,): the camera ray's x per
    column and y per row; R (3,3), o, lo, hi (3,), near, far: all float32. Every pixel computes both the top-face
    hit and the slab test and selects one as _ray_box_top_first does (branch-free: about 4x quicker than
    testing only the rays that miss the top, as the numpy code does). From straight above the box only the top face
    can be hit, and the slab tests are skipped (about 3x quicker again; about half the generator's views)."""
    W = xs.shape[0]
    H = ys.shape[0]
    out = np.empty(H * W, np.float32)
    inf = np.float32(np.inf)
    nan = np.float32(np.nan)
    zero = np.float32(0.0)
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R[0, 0], R[0, 1], R[0, 2], R[1, 0], R[1, 1], R[1, 2], R[2, 0], \
        R[2, 1], R[2, 2]
    o0, o1, o2, lo0, lo1, lo2, hi0, hi1, hi2 = o[0], o[1], o[2], lo[0], lo[1], lo[2], hi[0], hi[1], hi[2]
    above = o2 > hi2
    side = not (lo0 <= o0 and o0 <= hi0 and lo1 <= o1 and o1 <= hi1)  # not straight above: a side may be hit
    num = hi2 - o2
    top_only = above and not side  # straight above the box: a ray meets the top face or nothing
    for r in range(H):
        a0 = r01 * ys[r]
        a1 = r11 * ys[r]
        a2 = r21 * ys[r]
        base = r * W
        for c in range(W):
            dx = (r00 * xs[c] + a0) + r02
            dy = (r10 * xs[c] + a1) + r12
            dz = (r20 * xs[c] + a2) + r22
            t = num / dz  # from above: the top face
            x = o0 + t * dx
            y = o1 + t * dy
            top = (t > 0) & (x >= lo0) & (x <= hi0) & (y >= lo1) & (y <= hi1)
            if top_only:  # side is False: the formula below gives inf wherever the top is missed
                d = t if top else inf
            else:
                tmin, tmax = _slab(o0, lo0, hi0, dx, zero, inf)  # the slab test (the rays that miss the top)
                tmin, tmax = _slab(o1, lo1, hi1, dy, tmin, tmax)
                tmin, tmax = _slab(o2, lo2, hi2, dz, tmin, tmax)
                slab = tmin if (tmax >= tmin) & (tmin > 0) else inf
                if above:  # a ray from above that misses the top meets a side only going down, not from over the box
                    d = t if top else (slab if (dz < 0) & side else inf)
                else:
                    d = slab
            out[base + c] = d if (d >= near) & (d <= far) else nan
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


def _pixel_rays_py(idx, xs, ys, R, o, width):
    """(n,6) float32 rays (origin o, world direction) of the flat pixel indices idx (row-major, image `width`): the
    direction (R[k,0] x + R[k,1] y) + R[k,2] per world axis k, as Open3DRenderer.render computes it in numpy."""
    n = idx.shape[0]
    out = np.empty((n, 6), np.float32)
    for i in range(n):
        r = idx[i] // width
        c = idx[i] - r * width
        x = xs[c]
        y = ys[r]
        out[i, 0] = o[0]
        out[i, 1] = o[1]
        out[i, 2] = o[2]
        for k in range(3):
            out[i, 3 + k] = (R[k, 0] * x + R[k, 1] * y) + R[k, 2]
    return out


def _scatter_clipped_py(depth, idx, t, near, far):
    """depth[idx] = t clipped as clip_depth of avlib.sim.scene does (NaN outside [near, far] or non-finite), in
    place; depth, t, near, far float32."""
    nan = np.float32(np.nan)
    for i in range(idx.shape[0]):
        v = t[i]
        depth[idx[i]] = v if (v >= near) & (v <= far) else nan


pixel_rays = njit(_pixel_rays_py)
scatter_clipped = njit(_scatter_clipped_py)


def _convex_merge_py(depth, raw, xs, ys, R, o, planes, u0, u1, v0, v1, near, far):
    """In place on depth (H*W,) float32, row-major, the table box's clipped z-depth (table_depth): each pixel of
    the rectangle [u0,u1] x [v0,v1] whose ray enters the convex polyhedron `planes` (k,4 float64, world: unit
    outward normal n, offset h, inside n.p <= h) before the table's hit `raw` (H*W,) (unclipped, NaN or inf on a
    miss; `depth` itself when no table hit can lie nearer than `near`) takes that entry distance, clipped to
    [near, far] (NaN outside). The ray is o + t d, d = R (x, y, 1); per plane n.d = (A x + B y) + C with A, B, C
    the plane normal's products with R's columns, all float64, and t = (h - n.o) / (n.d), rounded to float32
    once. The plane loop runs over a row's pixels (so that it vectorises); avlib.sim.scene._convex_merge_np is
    the same operations in numpy, bit for bit."""
    W = xs.shape[0]
    k = planes.shape[0]
    if u0 > u1 or v0 > v1 or k == 0:
        return
    m = u1 - u0 + 1
    o0 = np.float64(o[0])
    o1 = np.float64(o[1])
    o2 = np.float64(o[2])
    A = np.empty(k)
    B = np.empty(k)
    C = np.empty(k)
    num = np.empty(k)
    for i in range(k):
        n0 = planes[i, 0]
        n1 = planes[i, 1]
        n2 = planes[i, 2]
        A[i] = (n0 * np.float64(R[0, 0]) + n1 * np.float64(R[1, 0])) + n2 * np.float64(R[2, 0])
        B[i] = (n0 * np.float64(R[0, 1]) + n1 * np.float64(R[1, 1])) + n2 * np.float64(R[2, 1])
        C[i] = (n0 * np.float64(R[0, 2]) + n1 * np.float64(R[1, 2])) + n2 * np.float64(R[2, 2])
        num[i] = planes[i, 3] - ((n0 * o0 + n1 * o1) + n2 * o2)
    x = np.empty(m)
    for j in range(m):
        x[j] = np.float64(xs[u0 + j])
    tin = np.empty(m)
    tout = np.empty(m)
    inf = np.inf
    nan = np.float32(np.nan)
    for r in range(v0, v1 + 1):
        y = np.float64(ys[r])
        for j in range(m):
            tin[j] = -inf
            tout[j] = inf
        for i in range(k):
            a = A[i]
            cb = B[i] * y + C[i]
            q = num[i]
            par = -inf if q < 0.0 else inf  # a ray parallel to the plane: it misses when outside it (q < 0)
            for j in range(m):
                nd = a * x[j] + cb
                t = q / nd
                tin[j] = t if (nd < 0.0) & (t > tin[j]) else tin[j]
                tout[j] = t if (nd > 0.0) & (t < tout[j]) else (min(tout[j], par) if (nd == 0.0) | (nd != nd)
                                                                else tout[j])
        base = r * W + u0
        for j in range(m):
            if (tin[j] <= tout[j]) & (tout[j] > 0.0):
                t32 = np.float32(tin[j] if tin[j] > 0.0 else tout[j])
                if not (raw[base + j] <= t32):  # the table is farther, or missed
                    depth[base + j] = t32 if (t32 >= near) & (t32 <= far) else nan


convex_merge = njit(_convex_merge_py)
