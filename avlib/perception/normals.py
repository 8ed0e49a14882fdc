"""Cloud helpers shared by grasp synthesis and the heuristics: k-d trees, covariance normals and curvature,
outward orientation and tangent frames. World frame, metres.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from avlib.geometry import E_X, E_Z, cross
from avlib.perception import kernels


def kdtree(points: np.ndarray) -> cKDTree:
    """cKDTree built the fast way (unbalanced, uncompacted: about 3x quicker to build, queries as fast here)."""
    return cKDTree(np.asarray(points, float).reshape(-1, 3), balanced_tree=False, compact_nodes=False)


class NearPoints:
    """Points (n,3, world m) for "how many lie within r of q" queries, with the answers of a k-d tree over them
    (`kdtree(points).query(q, k, distance_upper_bound=r)`: the points at squared distance below r^2).

    With numba (avlib.jit) a uniform grid of cell edge `cell` (m; best about r) answers them: it computes each
    squared distance as the tree does, up to a few ulps, and leaves to the tree the queries with a point within
    a 1e-12 fraction of r^2, so the answers are the tree's (tests/test_kernels.py). Without numba, or for non-finite
    input (or a spread that overflows to inf), the tree answers all."""

    def __init__(self, points: np.ndarray, cell: float):
        self.points = np.asarray(points, float).reshape(-1, 3)
        self._grid = None
        if kernels.grid_build is not None and len(self.points) and cell > 0:
            lo, hi, ok = kernels.point_bounds(self.points)
            if ok:  # a finite spread: finite points, finitely many cells
                self._grid = kernels.grid_build(self.points, float(cell), lo, hi)
        self._trees: dict[float, cKDTree] = {}

    def __len__(self) -> int:
        return len(self.points)

    def tree(self, zmin: float = -np.inf) -> cKDTree:
        """The k-d tree of the points with z >= zmin (built once per zmin)."""
        if zmin not in self._trees:
            P = self.points
            self._trees[zmin] = kdtree(P if zmin == -np.inf else P[P[:, 2] >= zmin])
        return self._trees[zmin]

    def status(self, q: np.ndarray, r: float, cap: int, zmin: float = -np.inf
               ) -> tuple[np.ndarray, np.ndarray] | None:
        """The grid's (counts capped at cap, ambiguous mask) per query row (see class doc), or None without a grid
        (or for non-finite queries)."""
        q = np.asarray(q, float).reshape(-1, 3)
        if self._grid is None or not np.isfinite(q).all():
            return None
        return kernels.near_status(*self._grid, q, float(r), int(cap), float(zmin))

    def count(self, q: np.ndarray, r: float, cap: int, zmin: float = -np.inf) -> np.ndarray:
        """Per query row of q (m,3): how many of the points with z >= zmin lie within r of it, capped at cap:
        `np.isfinite(tree(zmin).query(q, k=cap, distance_upper_bound=r)[0]).sum(axis=1)`."""
        q = np.asarray(q, float).reshape(-1, 3)
        st = self.status(q, r, cap, zmin)
        if st is not None and not st[1].any():
            return st[0]
        rows = np.arange(len(q)) if st is None else np.flatnonzero(st[1])
        counts = np.zeros(len(q), np.int64) if st is None else st[0].copy()
        if len(rows) and self.tree(zmin).n:
            dist, _ = self.tree(zmin).query(q[rows], k=cap, distance_upper_bound=r)
            counts[rows] = np.isfinite(dist.reshape(len(rows), -1)).sum(axis=1)
        return counts


def any_near(clouds: tuple[NearPoints, ...], q: np.ndarray, r: float) -> np.ndarray | None:
    """Per query row of q (m,3): whether a point of one of the clouds lies within r of it (what
    `kdtree(union).query(q, k=1, distance_upper_bound=r)[0] < r` answers), from the grids; None when a grid is
    missing or a query ambiguous (then ask the tree)."""
    st = [c.status(q, r, 1) for c in clouds]
    if any(s is None for s in st):
        return None
    hit = np.logical_or.reduce([s[0] > 0 for s in st])
    return None if (~hit & np.logical_or.reduce([s[1] for s in st])).any() else hit

# ---------------------------------------------------------------------------------------------------------
# 3.1 normals and curvature


def normals_and_curvature(points: np.ndarray, k: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """Unoriented unit normals and curvature = lambda_min / (l0 + l1 + l2) of the covariance of each point's
    k nearest neighbours (the point itself included, as PCL's nearestKSearch does).

    open3d computes the k-NN covariances and their smallest eigenvectors in C++ (about 3x faster than
    cKDTree + numpy eigh here, same results to 1e-6 deg); lambda_min = n^T C n.
    """
    import open3d as o3d

    P = np.asarray(points, float).reshape(-1, 3)
    n = len(P)
    if n == 0:
        return np.zeros((0, 3)), np.zeros(0)
    if n < 3:
        return np.tile([0.0, 0.0, 1.0], (n, 1)), np.zeros(n)
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(P))
    param = o3d.geometry.KDTreeSearchParamKNN(min(k, n))
    pc.estimate_covariances(param)
    pc.estimate_normals(param, fast_normal_computation=False)  # reuses the covariances
    C = np.asarray(pc.covariances)
    N = np.asarray(pc.normals).copy()
    tr = C[:, 0, 0] + C[:, 1, 1] + C[:, 2, 2]
    lmin = np.einsum("ni,nij,nj->n", N, C, N)
    with np.errstate(invalid="ignore", divide="ignore"):
        curv = np.where(tr > 0, np.maximum(lmin, 0.0) / tr, 0.0)
    return N, curv


def neighbour_offset(P: np.ndarray, normals: np.ndarray, idx: np.ndarray, k: int) -> np.ndarray:
    """For the points P[idx] (world m): the distance (m), in the tangent plane of each point's normal, from the
    point to the centroid of its k nearest neighbours in P (the point included, as in the normal estimate)."""
    _, nb = kdtree(P).query(P[idx], k=min(k, len(P)))
    off = P[np.asarray(nb).reshape(len(idx), -1)].mean(axis=1) - P[idx]
    n = normals[idx]
    off -= np.einsum("ij,ij->i", off, n)[:, None] * n
    return np.linalg.norm(off, axis=1)


def orient_normals(points: np.ndarray, normals: np.ndarray, centroid: np.ndarray,
                   unexplored: cKDTree | NearPoints | None, voxel: float, zmin: float = -np.inf) -> np.ndarray:
    """Flip normals so that they point OUT of the object.

    Evidence first: a fused cloud is a surface seen from outside, so the space in front of it was explored and
    the space behind it (the object's inside) stays unexplored. For each point we count (up to 4) the
    unexplored points above the table top (z >= zmin; or pass a k-d tree of those only) within 1.5 voxels of
    p + 2 v n and of p - 2 v n;
    the normal points towards the side with fewer. Where the counts tie (a thin wall, a hand-made cloud
    without an unexplored interior) the normal points away from `centroid` (the 3.2 object centroid).
    The original oriented normals towards the world origin (the robot base), i.e. inwards on the far side of
    the object; the grasp quality and the patch test do not depend on the sign, the single-point candidates'
    contact order and any consumer of the normals do.
    """
    n = np.array(normals, float, copy=True)
    if len(n) == 0:
        return n
    away = np.einsum("ij,ij->i", n, points - centroid)
    score = np.zeros(len(n))
    if isinstance(unexplored, cKDTree):  # its points, asked as NearPoints (the same answers)
        unexplored = NearPoints(unexplored.data, 1.5 * voxel)
    if unexplored is not None and len(unexplored) > 0:
        d, r, kmax = 2.0 * voxel, 1.5 * voxel, 4  # unexplored points within r of p -+ d n, capped at kmax
        score = (unexplored.count(points - d * n, r, kmax, zmin)
                 - unexplored.count(points + d * n, r, kmax, zmin)).astype(float)  # > 0: inside is behind n
    flip = (score < 0) | ((score == 0) & (away < 0))
    n[flip] *= -1.0
    return n


# ---------------------------------------------------------------------------------------------------------
# 3.3 step 2: contact patch


def tangent_frames(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Local frame of `calcTfFromNormal`: x = n, y = unit(n x z_world), z = x cross y.

    For a (near-)vertical normal the original's fallback degenerates; we use y = unit(n x x_world) there.
    """
    n = np.asarray(normals, float)
    y = cross(n, E_Z)
    ny = np.linalg.norm(y, axis=1)
    bad = ny < 1e-6
    if bad.any():
        y[bad] = cross(n[bad], E_X)
        ny[bad] = np.linalg.norm(y[bad], axis=1)
    y /= ny[:, None]
    z = cross(n, y)
    return y, z
