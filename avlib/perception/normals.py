"""Cloud helpers shared by grasp synthesis and the heuristics: k-d trees, covariance normals and curvature,
outward orientation and tangent frames. World frame, metres.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def kdtree(points: np.ndarray) -> cKDTree:
    """cKDTree built the fast way (unbalanced, uncompacted: about 3x quicker to build, queries as fast here)."""
    return cKDTree(np.asarray(points, float).reshape(-1, 3), balanced_tree=False, compact_nodes=False)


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


def orient_normals(points: np.ndarray, normals: np.ndarray, centroid: np.ndarray,
                   unexplored_tree: cKDTree | None, voxel: float) -> np.ndarray:
    """Flip normals so that they point OUT of the object.

    Evidence first: a fused cloud is a surface seen from outside, so the space in front of it was explored and
    the space behind it (the object's inside) stays unexplored. For each point we count (up to 4) the
    unexplored points (above the table top: pass a tree of those only) within 1.5 voxels of p + 2 v n and of p - 2 v n;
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
    if unexplored_tree is not None and unexplored_tree.n > 0:
        d, r, kmax = 2.0 * voxel, 1.5 * voxel, 4

        def count(q: np.ndarray) -> np.ndarray:  # unexplored points within r of q, capped at kmax
            dist, _ = unexplored_tree.query(q, k=kmax, distance_upper_bound=r)
            return np.isfinite(dist.reshape(len(q), -1)).sum(axis=1)

        score = (count(points - d * n) - count(points + d * n)).astype(float)  # > 0: inside is behind n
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
    y = np.cross(n, [0.0, 0.0, 1.0])
    ny = np.linalg.norm(y, axis=1)
    bad = ny < 1e-6
    if bad.any():
        y[bad] = np.cross(n[bad], [1.0, 0.0, 0.0])
        ny[bad] = np.linalg.norm(y[bad], axis=1)
    y /= ny[:, None]
    z = np.cross(n, y)
    return y, z
