"""HAF state vector (docs/method.md M4.7): object and unexplored height maps plus the camera angles.

For grid n (5 by default): the object's xy bounding box grown to a square of side L (shorter side grown
about its midpoint); object height map on n x n cells of L/n; unexplored height map on the 3L x 3L square
with the same centre (cells 3L/n), using unexplored points with z in [z0, object max z + 0.05]; heights in cm
relative to the object's lowest point z0; rows from largest x (far from the robot) down, columns from
smallest y. Vector = [object map row-major, unexplored map row-major, azimuth rad, polar rad]: 2n^2 + 2 long.
"""
from __future__ import annotations

import math

import numpy as np

from avlib.geometry import Viewpoint
from avlib.perception.state import EnvironmentState

HAF_GRID = 5  # grid size n of the paper
OBS_DIM = 2 * HAF_GRID * HAF_GRID + 2  # 52
N_ACTIONS = 8  # the compass directions N..NW
MAX_HEIGHT_CM = 100.0  # observation bound for the height cells (perception keeps objects below 0.30 m)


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


def state_vector(state: EnvironmentState, viewpoint: Viewpoint, n: int = HAF_GRID) -> np.ndarray:
    """HAF vector of a fused state seen from `viewpoint`; a state with an empty object cloud (nothing segmented)
    gives all-zero height maps plus the angles, so a policy can still decide."""
    if len(state.object_points) == 0:
        v = np.zeros(2 * n * n + 2)
        v[-2:] = math.radians(viewpoint.azimuth), math.radians(viewpoint.polar)
        return v
    return haf_vector(state.object_points, state.unexplored_points, viewpoint, n)


def observation_bounds() -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of the float32 observation: heights in [0, 100] cm, azimuth in [0, 2 pi], polar in [0, pi]."""
    n2 = HAF_GRID * HAF_GRID
    low = np.zeros(OBS_DIM, np.float32)
    high = np.full(OBS_DIM, MAX_HEIGHT_CM, np.float32)
    high[2 * n2] = np.float32(2 * math.pi)
    high[2 * n2 + 1] = np.float32(math.pi)
    return low, high


def haf_observation(state: EnvironmentState, viewpoint: Viewpoint, n: int = HAF_GRID) -> np.ndarray:
    """The HAF vector of `state` from `viewpoint` as the float32 observation of the DQN (docs/method.md M4.7).

    Shared by the gymnasium environment and the DQN policy so that training and test inputs are identical: the
    azimuth is wrapped into [0, 360) deg before conversion, heights are clipped to [0, 100] cm, and an empty
    object cloud gives all-zero height maps (state_vector)."""
    vp = Viewpoint(float(viewpoint.azimuth) % 360.0, float(viewpoint.polar))
    v = state_vector(state, vp, n).astype(np.float32)
    v[:-2] = np.clip(v[:-2], 0.0, MAX_HEIGHT_CM)
    v[-2] = min(v[-2], np.float32(2 * math.pi))
    return v
