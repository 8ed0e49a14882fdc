"""Compiled per-point kernels of perception (avlib.jit; each is None without numba).

Each kernel is one loop doing, per pixel or point, the operations of the numpy expression it replaces in
avlib.perception.cloud (and state.py's keep mask, which compares depths in float32 as numpy does), in the same
order and precision, and keeping the rows in their order; so its output is bit for bit the numpy one
(tests/test_kernels.py). One exception: `rectangle_inside_support` (extract_object's shortcut) picks the extreme
points by its own float64 products where numpy's matrix product may round differently; both tests are sound (a True
is proven either way), so extract_object's output is the same. A second: `plane_fit` (the table's least-squares
plane) sums the centred moments in row order where numpy's sums and LAPACK's lstsq round otherwise; the planes agree
to 3.7e-15 at most on 68 refits of real views (benchmarks/table_plane.py; the tests check 1e-12), and a full
`reproduce` gives the committed results. World frame, metres. `grid_build` and `near_status` are the uniform grid of
avlib.perception.normals.NearPoints ("within r" counts that a k-d tree would give, ambiguous queries marked).
"""
from __future__ import annotations

import numpy as np

from avlib.jit import njit


def _heights_table_py(flat, u, v, t20, t21, t22, t23, table_z, search):
    """World height of every pixel, zw = depth * ((t20 u + t21 v) + t22) + t23 (NaN where the depth is), and the
    flat indices of the pixels with |zw - table_z| <= search (row-major). flat (H*W,) float32; u (W,), v (H,)."""
    W = u.shape[0]
    H = v.shape[0]
    zw = np.empty(H * W)
    for r in range(H):  # the heights first: a loop that compiles to vector instructions
        b = t21 * v[r]
        base = r * W
        for c in range(W):
            zw[base + c] = np.float64(flat[base + c]) * ((t20 * u[c] + b) + t22) + t23
    idx = np.empty(H * W, np.int64)
    n = 0
    for i in range(H * W):
        idx[n] = i
        n += abs(zw[i] - table_z) <= search
    return zw, idx[:n]


def _indices_above_py(values, threshold):
    """Indices of values > threshold, in order (np.flatnonzero(values > threshold))."""
    idx = np.empty(values.shape[0], np.int64)
    n = 0
    for i in range(values.shape[0]):
        idx[n] = i
        n += values[i] > threshold
    return idx[:n]


def _world_crop_py(flat, u, v, idx, T, cx, cy, hx, hy, zlo, zhi):
    """World points of the flat pixel indices idx (depth flat, row-major; ray factors u per column, v per row, i.e.
    xf = u and yf = v of the pixel) seen from world-from-camera T, kept when |x - cx| <= hx, |y - cy| <= hy and
    zlo <= z <= zhi: crop_box(apply_transform(T, camera points))."""
    out = np.empty((idx.shape[0], 3))
    W = u.shape[0]
    n = 0
    for j in range(idx.shape[0]):
        i = idx[j]
        r = i // W
        z = np.float64(flat[i])
        x = u[i - r * W] * z
        y = v[r] * z
        wx = ((T[0, 0] * x + T[0, 1] * y) + T[0, 2] * z) + T[0, 3]
        wy = ((T[1, 0] * x + T[1, 1] * y) + T[1, 2] * z) + T[1, 3]
        wz = ((T[2, 0] * x + T[2, 1] * y) + T[2, 2] * z) + T[2, 3]
        out[n, 0] = wx
        out[n, 1] = wy
        out[n, 2] = wz
        n += (abs(wx - cx) <= hx) & (abs(wy - cy) <= hy) & (wz >= zlo) & (wz <= zhi)
    return out[:n]


def _plane_band_py(pts, a, b, c, lo, hi, cx, cy, hx, hy, zlo, zhi):
    """Rows of pts (n,3) with lo < h <= hi for h = z - ((a x + b y) + c) (TablePlane.height) that also lie in the
    box |x - cx| <= hx, |y - cy| <= hy, zlo <= z <= zhi (extract_object's height band and object crop)."""
    out = np.empty_like(pts)
    n = 0
    for i in range(pts.shape[0]):
        x = pts[i, 0]
        y = pts[i, 1]
        z = pts[i, 2]
        out[n, 0] = x
        out[n, 1] = y
        out[n, 2] = z
        h = z - ((a * x + b * y) + c)
        n += (h > lo) & (h <= hi) & (abs(x - cx) <= hx) & (abs(y - cy) <= hy) & (z >= zlo) & (z <= zhi)
    return out[:n]


def _z_band_py(pts, z0, tol):
    """Rows of pts (n,3) with |z - z0| <= tol."""
    out = np.empty_like(pts)
    n = 0
    for i in range(pts.shape[0]):
        out[n, 0] = pts[i, 0]
        out[n, 1] = pts[i, 1]
        out[n, 2] = pts[i, 2]
        n += abs(pts[i, 2] - z0) <= tol
    return out[:n]


def _plane_solve_py(n, mx, my, mz, sxx, sxy, syy, sxz, syz):
    """(a, b, c, ok) of the plane z = a x + b y + c from the means and the centred second moments of n points
    (metres). ok is False, and a, b, c NaN, when the plane is not well posed: x and y (nearly) collinear
    (det = Sxx Syy - Sxy^2 <= 1e-8 Sxx Syy), or x or y (nearly) constant (a spread of at most 1e-6 of the
    coordinates' mean: the centred values are then rounding, and the plane would be wrong)."""
    det = sxx * syy - sxy * sxy
    ok = (det > 1e-8 * (sxx * syy)) & (sxx > 1e-12 * n * (mx * mx)) & (syy > 1e-12 * n * (my * my))
    if not ok:
        return np.nan, np.nan, np.nan, False
    a = (sxz * syy - syz * sxy) / det
    b = (syz * sxx - sxz * sxy) / det
    return a, b, (mz - a * mx) - b * my, True


_plane_solve = njit(_plane_solve_py) or _plane_solve_py


def _plane_fit_py(pts):
    """Least-squares plane z = a x + b y + c through finite pts (n,3), m, by the centred normal equations: the
    means, then the centred second moments, one pass each in row order, then `_plane_solve` (a, b, c, ok). Not
    bit for bit numpy's lstsq (module docstring)."""
    n = pts.shape[0]
    mx = 0.0
    my = 0.0
    mz = 0.0
    for i in range(n):
        mx += pts[i, 0]
        my += pts[i, 1]
        mz += pts[i, 2]
    mx /= n
    my /= n
    mz /= n
    sxx = 0.0
    sxy = 0.0
    syy = 0.0
    sxz = 0.0
    syz = 0.0
    for i in range(n):
        x = pts[i, 0] - mx
        y = pts[i, 1] - my
        z = pts[i, 2] - mz
        sxx += x * x
        sxy += x * y
        syy += y * y
        sxz += x * z
        syz += y * z
    return _plane_solve(n, mx, my, mz, sxx, sxy, syy, sxz, syz)


def _new_table_py(n):
    """An empty voxel hash for up to n voxels: (table (slots, -1 = free; a power of two >= 2 n), mask = slots - 1,
    keys (n,), sums (n,3) zeros, counts (n,) zeros)."""
    size = 16
    while size < 2 * n:
        size *= 2
    return np.full(size, -1, np.int64), size - 1, np.empty(n, np.int64), np.zeros((n, 3)), np.zeros(n, np.int64)


def _slot_py(table, mask, vkeys, key, m):
    """Voxel number of packed `key` in the open-addressing hash `table` (slot -> voxel number, -1 free; size mask+1,
    a power of two over twice the voxels): (j, m) with m the voxel count after adding `key` if it is new."""
    h = (key * np.int64(-7046029254386353131)) >> 20 & mask  # Fibonacci hashing (wrapping multiply)
    while True:
        j = table[h]
        if j < 0:
            table[h] = m
            vkeys[m] = key
            return m, m + 1
        if vkeys[j] == key:
            return j, m
        h = (h + 1) & mask


def _by_key_py(vkeys, sums, counts, m):
    """The first m voxels (keys, (m,3) sums, counts) reordered by ascending key."""
    order = np.argsort(vkeys[:m])
    out_keys = np.empty(m, np.int64)
    out_sums = np.empty((m, 3))
    out_counts = np.empty(m, np.int64)
    for r in range(m):
        j = order[r]
        out_keys[r] = vkeys[j]
        out_sums[r, 0] = sums[j, 0]
        out_sums[r, 1] = sums[j, 1]
        out_sums[r, 2] = sums[j, 2]
        out_counts[r] = counts[j]
    return out_keys, out_sums, out_counts


_new_table = njit(_new_table_py) or _new_table_py
_slot = njit(_slot_py) or _slot_py
_by_key = njit(_by_key_py) or _by_key_py


def _voxel_sums_py(points, leaf):
    """PCL voxel grid sums of points (n,3): (packed keys sorted, coordinate sums, counts) where a point's key is
    _pack(floor(p / leaf)) of avlib.perception.cloud. Each voxel's sums add its points in their order, starting
    from 0.0, as np.bincount does; the voxels are found by an open-addressing hash table, then sorted by key."""
    n = points.shape[0]
    table, mask, vkeys, sums, counts = _new_table(n)
    m = 0
    off = np.int64(1 << 20)
    last = np.int64(0)  # the previous point's key and voxel j: neighbouring pixels mostly share a voxel
    j = 0
    for i in range(n):
        k0 = np.int64(np.floor(points[i, 0] / leaf)) + off
        k1 = np.int64(np.floor(points[i, 1] / leaf)) + off
        k2 = np.int64(np.floor(points[i, 2] / leaf)) + off
        key = (k0 << 42) | (k1 << 21) | k2
        if i == 0 or key != last:
            j, m = _slot(table, mask, vkeys, key, m)
            last = key
        sums[j, 0] += points[i, 0]
        sums[j, 1] += points[i, 1]
        sums[j, 2] += points[i, 2]
        counts[j] += 1
    return _by_key(vkeys, sums, counts, m)


def _point_bounds_py(pts):
    """(lo (3,), hi (3,), ok) of the points pts (n,3), n >= 1: each axis's minimum and maximum, and whether every
    coordinate and each spread hi - lo is finite (what np.isfinite(np.ptp(pts, axis=0)).all() says; np.ptp's
    strided column reductions took 0.3 ms on 20 000 points). lo and hi mean nothing when ok is False."""
    lo = np.empty(3)
    hi = np.empty(3)
    for k in range(3):
        lo[k] = pts[0, k]
        hi[k] = pts[0, k]
    for i in range(pts.shape[0]):
        for k in range(3):
            v = pts[i, k]
            if not np.isfinite(v):
                return lo, hi, False
            if v < lo[k]:
                lo[k] = v
            if v > hi[k]:
                hi[k] = v
    for k in range(3):
        if not np.isfinite(hi[k] - lo[k]):
            return lo, hi, False
    return lo, hi, True


def _grid_build_py(pts, h, lo, hi):
    """A uniform grid over the points pts (n,3), n >= 1, of bounds lo, hi (3,) (point_bounds, ok), with cells of
    edge about h (m, grown when the points' box would need more than 8 n + 64 cells): (lo, h, dims (3,), start
    (cells + 1,), cell-sorted copy of pts (n,3)); the points of cell c are rows start[c]:start[c+1], in their order
    in pts."""
    n = pts.shape[0]
    while True:  # (finite points only)
        cells_f = 1.0
        for k in range(3):
            cells_f *= np.floor((hi[k] - lo[k]) / h) + 1.0
        if cells_f <= 8.0 * n + 64.0:
            break
        h *= 2.0
    dims = np.empty(3, np.int64)
    cells = 1
    for k in range(3):
        dims[k] = np.int64((hi[k] - lo[k]) / h) + 1
        cells *= dims[k]
    cell = np.empty(n, np.int64)
    start = np.zeros(cells + 1, np.int64)
    for i in range(n):
        c = 0
        for k in range(3):
            ck = np.int64((pts[i, k] - lo[k]) / h)
            if ck > dims[k] - 1:
                ck = dims[k] - 1
            c = c * dims[k] + ck
        cell[i] = c
        start[c + 1] += 1
    for c in range(cells):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    out = np.empty((n, 3))
    for i in range(n):
        j = fill[cell[i]]
        fill[cell[i]] += 1
        out[j, 0] = pts[i, 0]
        out[j, 1] = pts[i, 1]
        out[j, 2] = pts[i, 2]
    return lo, h, dims, start, out


def _cell_range_py(x, R, lo, h, dim):
    """First and last cell index along one axis that points within R of coordinate x may fall in (last < first:
    none)."""
    f0 = (x - R - lo) / h
    f1 = (x + R - lo) / h
    if not (f1 >= 0.0) or not (f0 < dim):
        return 0, -1
    c0 = 0 if f0 < 0.0 else np.int64(f0)
    c1 = dim - 1 if f1 >= dim - 1 else np.int64(f1)
    return c0, c1


_cell_range = njit(_cell_range_py) or _cell_range_py


def _near_status_py(lo, h, dims, start, pts, q, r, cap, zmin):
    """For each query q[i] (m,3): (count, ambiguous) of the grid's points p with p_z >= zmin whose squared distance
    d2 = dx^2 + dy^2 + dz^2 is below r^2, counted up to `cap`; d2 within a 1e-12 fraction of r^2 counts as neither
    and marks the query ambiguous (unless `cap` points are certainly below). A k-d tree's `d2 < r^2` (cKDTree.query
    with distance_upper_bound r) gives the same count wherever the query is not ambiguous: its d2 differs from
    this one by a few ulps at most."""
    m = q.shape[0]
    r2 = r * r
    r2lo = r2 * (1.0 - 1e-12)
    r2hi = r2 * (1.0 + 1e-12)
    R = r * (1.0 + 1e-6) + 1e-12  # the cells searched cover every point within R along each axis
    counts = np.zeros(m, np.int64)
    amb = np.zeros(m, np.bool_)
    ny = dims[1]
    nz = dims[2]
    for i in range(m):
        qx = q[i, 0]
        qy = q[i, 1]
        qz = q[i, 2]
        x0, x1 = _cell_range(qx, R, lo[0], h, dims[0])
        y0, y1 = _cell_range(qy, R, lo[1], h, ny)
        z0, z1 = _cell_range(qz, R, lo[2], h, nz)
        cnt = 0
        unsure = False
        for cx in range(x0, x1 + 1):
            for cy in range(y0, y1 + 1):
                base = (cx * ny + cy) * nz
                for j in range(start[base + z0], start[base + z1 + 1] if z1 >= z0 else start[base + z0]):
                    if not (pts[j, 2] >= zmin):
                        continue
                    dx = qx - pts[j, 0]
                    dy = qy - pts[j, 1]
                    dz = qz - pts[j, 2]
                    d2 = dx * dx + dy * dy + dz * dz
                    if d2 < r2lo:
                        cnt += 1
                        if cnt >= cap:
                            break
                    elif d2 <= r2hi:
                        unsure = True
                if cnt >= cap:
                    break
            if cnt >= cap:
                break
        counts[i] = cnt
        amb[i] = unsure and cnt < cap
    return counts, amb


def _keep_mask_py(points, Ti, depth, fx, fy, cx, cy, near, factor, table_z, outside):
    """The occlusion update of avlib.perception.state.keep_mask for points (n,3) (world m): Ti the camera-from-
    world 4x4, depth (H,W) float32, near float32; outside (n,) bool: keep the point when it falls outside the
    image. The camera point as apply_transform computes it, the pixel (u, v) = rint(fx X / Z + cx), rint(fy Y / Z +
    cy) and the tests of image_pixels and keep_mask in their order and precision (d > near in float32)."""
    n = points.shape[0]
    H = depth.shape[0]
    W = depth.shape[1]
    keep = np.empty(n, np.bool_)
    for i in range(n):
        x = points[i, 0]
        y = points[i, 1]
        z = points[i, 2]
        X = ((Ti[0, 0] * x + Ti[0, 1] * y) + Ti[0, 2] * z) + Ti[0, 3]
        Y = ((Ti[1, 0] * x + Ti[1, 1] * y) + Ti[1, 2] * z) + Ti[1, 3]
        Z = ((Ti[2, 0] * x + Ti[2, 1] * y) + Ti[2, 2] * z) + Ti[2, 3]
        u = np.rint(fx * X / Z + cx)
        v = np.rint(fy * Y / Z + cy)
        inside = (Z > 1e-9) & (u >= 0) & (u <= W - 1) & (v >= 0) & (v <= H - 1)
        k = (z < table_z) | (outside[i] & (not inside))
        if inside and not k:
            d = depth[np.int64(v), np.int64(u)]
            k = (d > near) & (d <= factor * Z)
        keep[i] = k
    return keep


def _rectangle_inside_support_py(xy, dirs, lo0, lo1, hi0, hi1, margin):
    """avlib.perception.cloud._rectangle_inside_hull in one loop: the points of xy (n,2) extreme in the directions
    dirs (2, D) (the first maximum of x c + y s), consecutive repeats dropped, form a convex polygon inside the hull
    of xy; True when every corner of the rectangle [lo, hi] lies inside each of its edges by margin x the edge
    length. Sound whatever the rounding of x c + y s (the polygon's vertices are points of xy)."""
    n = xy.shape[0]
    D = dirs.shape[1]
    if n < 3:
        return False
    vx = np.empty(D)
    vy = np.empty(D)
    m = 0
    for k in range(D):
        c = dirs[0, k]
        s = dirs[1, k]
        best = 0
        bv = xy[0, 0] * c + xy[0, 1] * s
        for i in range(1, n):
            val = xy[i, 0] * c + xy[i, 1] * s
            if val > bv:
                bv = val
                best = i
        x = xy[best, 0]
        y = xy[best, 1]
        if m == 0 or x != vx[m - 1] or y != vy[m - 1]:
            vx[m] = x
            vy[m] = y
            m += 1
    if m >= 2 and vx[0] == vx[m - 1] and vy[0] == vy[m - 1]:
        m -= 1
    if m < 3:
        return False
    for k in range(m):
        j = k + 1 if k + 1 < m else 0
        ex = vx[j] - vx[k]
        ey = vy[j] - vy[k]
        lim = margin * np.hypot(ex, ey)
        for cx, cy in ((lo0, lo1), (lo0, hi1), (hi0, lo1), (hi0, hi1)):
            if not (ex * (cy - vy[k]) - ey * (cx - vx[k]) >= lim):
                return False
    return True


def _merge_voxel_sums_py(keys, sums, counts):
    """Voxel sums of the union of parts (avlib.perception.cloud.merge_voxel_sums), the parts' rows concatenated in
    part order: keys (n,3) int64 (unique within a part), sums (n,3), counts (n,). Returns (packed keys sorted, sums,
    counts); each voxel's sums start from 0.0 and add its parts' sums in part order, as the numpy code does."""
    n = keys.shape[0]
    table, mask, vkeys, out_s, out_c = _new_table(n)
    m = 0
    off = np.int64(1 << 20)
    for i in range(n):
        key = ((keys[i, 0] + off) << 42) | ((keys[i, 1] + off) << 21) | (keys[i, 2] + off)  # _pack
        j, m = _slot(table, mask, vkeys, key, m)
        out_s[j, 0] += sums[i, 0]
        out_s[j, 1] += sums[i, 1]
        out_s[j, 2] += sums[i, 2]
        out_c[j] += counts[i]
    return _by_key(vkeys, out_s, out_c, m)


def _z_histogram_py(pts, edges):
    """np.histogram(pts[:, 2], bins=edges)[0] for increasing edges (m + 1,): per bin i the points with
    edges[i] <= z < edges[i + 1], the last bin closed on the right (the counts numpy's sort and searchsorted give;
    only comparisons, so the same counts; NaN and infinite z fall outside, as there). pts (n,3) float64."""
    m = edges.shape[0] - 1
    out = np.zeros(max(m, 0), np.int64)
    if m < 1:
        return out
    lo = edges[0]
    hi = edges[m]
    for i in range(pts.shape[0]):
        z = pts[i, 2]
        if not (z >= lo and z <= hi):
            continue
        a = 0  # the last edge index a with edges[a] <= z (edges[0] <= z holds), by bisection over [0, m]
        b = m
        while b - a > 1:
            h = (a + b) // 2
            if edges[h] <= z:
                a = h
            else:
                b = h
        out[a] += 1  # a < m: z equal to the last edge falls in the last bin, closed on the right
    return out


heights_table = njit(_heights_table_py)
z_histogram = njit(_z_histogram_py)
merge_voxel_sums_packed = njit(_merge_voxel_sums_py)
rectangle_inside_support = njit(_rectangle_inside_support_py)
keep_mask = njit(_keep_mask_py)
indices_above = njit(_indices_above_py)
world_crop = njit(_world_crop_py)
plane_band = njit(_plane_band_py)
plane_fit = njit(_plane_fit_py)


def _abs_band(pts, a, b, c, tol):
    """Rows of pts (n,3) with |z - ((a x + b y) + c)| <= tol, the inliers of plane z = a x + b y + c: `plane_band`
    with -tol <= h (h > the float below -tol) and no box (|x - 0| <= inf holds for every finite x)."""
    return plane_band(pts, a, b, c, np.nextafter(-tol, -np.inf), tol, 0.0, 0.0, np.inf, np.inf, -np.inf, np.inf)


abs_band = None if plane_band is None else _abs_band
z_band = njit(_z_band_py)
voxel_sums_packed = njit(_voxel_sums_py)
point_bounds = njit(_point_bounds_py)
grid_build = njit(_grid_build_py)
near_status = njit(_near_status_py)
