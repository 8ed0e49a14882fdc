"""HAF state vector (original_system.md 4.7): object and unexplored height maps plus the camera angles.

For grid n (5 by default): the object's xy bounding box grown to a square of side L (shorter side grown
about its midpoint); object height map on n x n cells of L/n; unexplored height map on the 3L x 3L square
with the same centre (cells 3L/n), using unexplored points with z in [z0, object max z + 0.05]; heights in cm
relative to the object's lowest point z0; rows from largest x (far from the robot) down, columns from
smallest y. Vector = [object map row-major, unexplored map row-major, azimuth rad, polar rad]: 2n^2 + 2 long.
"""
from __future__ import annotations

import math

import numpy as np

from ..geometry import Viewpoint


def height_map(x: np.ndarray, y: np.ndarray, z: np.ndarray, xmin: float, ymin: float, side: float, n: int,
               z0: float) -> np.ndarray:
    """Flattened (n*n) max height above z0 (m) per cell; row = (n-1) - x cell, col = y cell; empty cells 0."""
    cell = side / n
    ix = np.minimum(np.floor((x - xmin) / cell).astype(int), n - 1)
    iy = np.minimum(np.floor((y - ymin) / cell).astype(int), n - 1)
    ok = (ix >= 0) & (iy >= 0)
    out = np.zeros(n * n)
    np.maximum.at(out, ((n - 1) - ix[ok]) * n + iy[ok], z[ok] - z0)  # 1-D index: numpy's fast ufunc.at path
    return out


def haf_vector(object_points: np.ndarray, unexplored_points: np.ndarray, viewpoint: Viewpoint,
               n: int = 5, scale: float = 3.0) -> np.ndarray:
    """The 2n^2 + 2 HAF state vector (heights in cm, angles in rad); needs a non-empty object cloud."""
    obj = np.asarray(object_points, float)
    if len(obj) == 0:
        raise ValueError("the HAF state vector needs object points: the state has an empty object cloud")
    if n < 1:
        raise ValueError(f"grid size must be >= 1, got {n}")
    lo, hi = obj.min(0), obj.max(0)
    L = float(max(hi[0] - lo[0], hi[1] - lo[1]))
    mid = (lo[:2] + hi[:2]) / 2
    z0 = float(lo[2])
    om = height_map(obj[:, 0], obj[:, 1], obj[:, 2], mid[0] - L / 2, mid[1] - L / 2, L, n, z0)
    big = scale * L
    bx, by = mid[0] - big / 2, mid[1] - big / 2
    x, y, z = np.ascontiguousarray(np.asarray(unexplored_points, float).reshape(-1, 3).T)
    inside = (x >= bx) & (x <= bx + big) & (y >= by) & (y <= by + big) & (z >= z0) & (z <= hi[2] + 0.05)
    um = height_map(x[inside], y[inside], z[inside], bx, by, big, n, z0)
    return np.concatenate([om * 100, um * 100, [math.radians(viewpoint.azimuth), math.radians(viewpoint.polar)]])


def state_vector(state, viewpoint: Viewpoint, n: int = 5) -> np.ndarray:
    """HAF vector of a fused state (object_points, unexplored_points) seen from `viewpoint`."""
    return haf_vector(state.object_points, state.unexplored_points, viewpoint, n)
