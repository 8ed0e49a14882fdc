"""Top-down pinches of flat parts from the object's outline (the robust preset, docs/method.md M3.12).

A flat tool lying on the table (a spatula, a wrench: 1-2 cm thick, parts one or two voxels wide) has almost no
horizontal normals in its cloud: estimated normals on parts one or two voxels thick point anywhere (M3.3), so no
antipodal pair across the handle exists. Its outline seen from above does have them. Here the object points
(world m) are binned into a top-view grid of voxel-sized cells (four grids, turned 0, 22.5, 45 and 67.5 deg from
the principal axis of the low parts, their candidates pooled: one grid's outline normals depend on how it lies
against the edges, and the clamp got pinches at 2 of 4 yaws from the world-aligned grid alone); the outline cells (occupied cells with a free
4-neighbour) get the normal of a line fit (PCA) through the outline cells within 2 voxels on the same side (outward
directions less than 90 deg apart, so the two sides of a part one or two cells wide are fitted apart), turned
outward (against the gradient of the occupancy smoothed by a one-cell Gaussian); a cell whose fit bends (curvature
lambda_min / (lambda_min + lambda_max) above 0.02: a corner within reach) is dropped, the 2-D analogue of the
paper's curvature filter. On the outlines of flat boxes (tests/test_grasp_presets.py) the quality computed with
these normals never exceeds the one computed with the true side normals. Two outline cells form a candidate when
their normals point away from each other along the line between them with the paper's quality 180 - (A + B) >=
min_quality, where A, B are the angles between that line and either normal, and their distance
+ one voxel is within the opening. Only cells whose points all lie within `max_height` of the object's lowest point
(the low, flat parts) are used. Each contact is the mean x, y of its cell's points at the pair's height: the lower
of the two cells' mid-heights (the middle of the seen side), at least min_height above the lowest point, and within
both cells' height ranges. The gripper frames and the collision test are the synthesiser's own (M3.6-M3.7), so a
candidate is only returned where the fingers fit, which for these is the top-down approach.
"""
from __future__ import annotations

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

Candidates = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]  # p1s (n,3), p2s (n,3), widths (n,), qualities
CURVATURE_MAX = 0.02  # an outline cell is used iff its line fit has curvature <= this (no corner in reach)


def _outline_normals(xy: np.ndarray, outward: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Unit 2-D normals (n,2) of outline points xy (m) from the line fit (PCA) of the outline points within
    `radius` on the same side (outward directions less than 90 deg apart), turned to agree with `outward`, and
    their curvature lambda_min / (lambda_min + lambda_max)."""
    tree = cKDTree(xy)
    n = outward.copy()
    curv = np.zeros(len(xy))
    for k, nb in enumerate(tree.query_ball_point(xy, radius)):
        nb = [m for m in nb if outward[m] @ outward[k] > 0]  # this side only: a part 1-2 cells wide has two
        if len(nb) < 3:
            curv[k] = 0.5  # an isolated cell: no line through it
            continue
        q = xy[nb] - xy[nb].mean(axis=0)
        lam, vec = np.linalg.eigh(q.T @ q)
        v = vec[:, 0]
        n[k] = v if v @ outward[k] >= 0 else -v
        curv[k] = lam[0] / max(lam.sum(), 1e-300)
    return n, curv


GRID_ANGLES_DEG = (0.0, 22.5, 45.0, 67.5)  # top-view grids, turned from the low parts' principal axis


def _no_candidates() -> Candidates:
    return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0)


def _turn(P: np.ndarray, theta: float) -> np.ndarray:
    """P (n,3) turned by theta (rad) about the vertical axis through the origin."""
    c, s = np.cos(theta), np.sin(theta)
    out = P.copy()
    out[:, 0] = c * P[:, 0] - s * P[:, 1]
    out[:, 1] = s * P[:, 0] + c * P[:, 1]
    return out


def planar_pairs(P: np.ndarray, voxel: float, max_width: float, min_quality: float, min_height: float,
                 max_height: float) -> Candidates:
    """Outline pinch candidates of the object cloud P (world m): (p1s, p2s, widths = distance + voxel, qualities
    in deg), unsorted; empty arrays when there are none (see the module doc). The outline is taken on top-view
    grids at GRID_ANGLES_DEG from the principal axis of the low parts' points (the candidates of all of them):
    the outline normals of a voxel grid depend on how the grid lies against the part's edges, and a grid tied to
    the part makes the candidates independent of the object's yaw."""
    P = np.asarray(P, float).reshape(-1, 3)
    if len(P) < 3:
        return _no_candidates()
    low = P[P[:, 2] <= P[:, 2].min() + max_height, :2]
    q = low - low.mean(axis=0)
    _, vec = np.linalg.eigh(q.T @ q)
    axis = float(np.arctan2(vec[1, 1], vec[0, 1]))  # the major axis's direction (rad)
    out = []
    for a in GRID_ANGLES_DEG:
        theta = axis + np.radians(a)
        p1, p2, w, qual = _grid_pairs(_turn(P, -theta), voxel, max_width, min_quality, min_height, max_height)
        out.append((_turn(p1, theta), _turn(p2, theta), w, qual))
    return tuple(np.concatenate(parts) for parts in zip(*out))  # type: ignore[return-value]


def _grid_pairs(P: np.ndarray, voxel: float, max_width: float, min_quality: float, min_height: float,
                max_height: float) -> Candidates:
    """planar_pairs on the axis-aligned top-view grid of P (world m)."""
    empty = _no_candidates()
    z0 = float(P[:, 2].min())
    lo = P[:, :2].min(axis=0) - 2 * voxel
    cell = np.floor((P[:, :2] - lo) / voxel).astype(np.int64)
    shape = tuple(cell.max(axis=0) + 3)
    flat = np.ravel_multi_index((cell[:, 0], cell[:, 1]), shape)
    occ = np.zeros(shape, bool)
    occ.flat[flat] = True
    outline = occ & ~ndimage.binary_erosion(occ, structure=ndimage.generate_binary_structure(2, 1))
    smooth = ndimage.gaussian_filter(occ.astype(float), 1.0)
    gx, gy = np.gradient(smooth)
    # per-cell statistics of the points: mean x, y and the height range
    order = np.argsort(flat, kind="stable")
    ids, start, count = np.unique(flat[order], return_index=True, return_counts=True)
    mean_xy = np.add.reduceat(P[order, :2], start, axis=0) / count[:, None]
    zlo = np.minimum.reduceat(P[order, 2], start)
    zhi = np.maximum.reduceat(P[order, 2], start)
    keep = outline.flat[ids] & (zhi <= z0 + max_height)
    n = -np.stack([gx.flat[ids], gy.flat[ids]], axis=1)
    nn = np.linalg.norm(n, axis=1)
    keep &= nn > 1e-6
    if keep.sum() < 2:
        return empty
    xy, zlo, zhi, g = mean_xy[keep], zlo[keep], zhi[keep], n[keep] / nn[keep, None]
    n, curv = _outline_normals(xy, g, 2.0 * voxel)
    ok = curv <= CURVATURE_MAX  # no corner within the fit: the 2-D analogue of the curvature filter
    xy, zlo, zhi, n = xy[ok], zlo[ok], zhi[ok], n[ok]
    if len(xy) < 2:
        return empty
    pr = cKDTree(xy).query_pairs(max_width - voxel, output_type="ndarray")
    if not len(pr):
        return empty
    i, j = pr[:, 0], pr[:, 1]
    d = xy[j] - xy[i]
    dist = np.linalg.norm(d, axis=1)
    ok = dist > 0
    i, j, d, dist = i[ok], j[ok], d[ok], dist[ok]
    u = d / dist[:, None]
    ci = -np.einsum("ij,ij->i", u, n[i])  # > 0: i's outward normal points away from j
    cj = np.einsum("ij,ij->i", u, n[j])
    A = np.degrees(np.arccos(np.clip(ci, -1.0, 1.0)))
    B = np.degrees(np.arccos(np.clip(cj, -1.0, 1.0)))
    q = 180.0 - (A + B)
    z = np.maximum(np.minimum(0.5 * (zlo[i] + zhi[i]), 0.5 * (zlo[j] + zhi[j])), z0 + min_height)
    ok = ((ci > 0) & (cj > 0) & (q >= min_quality) & (dist + voxel <= max_width)
          & (z >= zlo[i]) & (z <= zhi[i]) & (z >= zlo[j]) & (z <= zhi[j]))
    i, j, z, dist, q = i[ok], j[ok], z[ok], dist[ok], q[ok]
    p1 = np.column_stack([xy[i], z])
    p2 = np.column_stack([xy[j], z])
    return p1, p2, dist + voxel, q
