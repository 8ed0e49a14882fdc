"""Rigid transforms, viewsphere coordinates and the 8 compass moves (docs/method.md M1).

A viewpoint is (azimuth, polar) in degrees on a sphere of radius r centred on the table-top centre:
position = centre + r * (sin(polar) cos(az), sin(polar) sin(az), cos(polar)); polar is measured from +z
(0 = straight above), azimuth in the xy plane from +x (180 = on the robot side).
Camera frame (optical): x right (= increasing azimuth, "East"), y down (= increasing polar, "South"),
z forward, looking exactly at the viewsphere centre.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from avlib.config import ViewsphereConfig

DIRECTIONS: tuple[str, ...] = ("N", "NE", "E", "SE", "S", "SW", "W", "NW")
"""Compass directions; index 0..7 = the original's direction code 1..8 minus one."""

# rotation-axis weights (a, b) on the move frame axes (x, y) per direction (section 1.3)
_AXIS_WEIGHTS = np.array(
    [(1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1), (0, 1), (1, 1)], dtype=float
)


E_X = np.array([1.0, 0.0, 0.0])  # world x (read only, as E_Z)
E_Z = np.array([0.0, 0.0, 1.0])  # world up
E_X.setflags(write=False)
E_Z.setflags(write=False)


class InvalidViewpointError(ValueError):
    """A viewpoint outside the valid part of the viewsphere."""


@dataclass(frozen=True, order=True)
class Viewpoint:
    """A point on the viewsphere: azimuth and polar angle in degrees."""

    azimuth: float
    polar: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.azimuth) and math.isfinite(self.polar)):
            raise InvalidViewpointError(f"viewpoint angles must be finite numbers, got {self}")
        if not 0.0 <= self.polar <= 180.0:
            raise InvalidViewpointError(
                f"polar angle {self.polar} deg is outside [0, 180]; polar is measured from straight above"
            )

    def key(self, decimals: int = 6) -> tuple[float, float]:
        """Hashable rounded key for caches (azimuth wrapped into [0, 360); any azimuth at the pole is 0)."""
        az = round(self.azimuth % 360.0, decimals) % 360.0
        pol = round(self.polar, decimals)
        if pol == 0.0:
            az = 0.0
        return (az + 0.0, pol + 0.0)

    def __str__(self) -> str:
        return f"(az {self.azimuth:.2f}, polar {self.polar:.2f})"


def parse_direction(direction: int | str) -> int:
    """Direction index 0..7 from an index or a compass name ("N", "ne", ...)."""
    if isinstance(direction, str):
        name = direction.strip().upper()
        if name not in DIRECTIONS:
            raise ValueError(f"unknown direction {direction!r}; use one of {', '.join(DIRECTIONS)} or 0..7")
        return DIRECTIONS.index(name)
    d = int(direction)
    if not 0 <= d < 8:
        raise ValueError(f"direction index {direction} is outside 0..7 ({', '.join(DIRECTIONS)})")
    return d


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """np.cross of (..., 3) arrays, broadcast. Where the result is float64 it does np.cross's products and
    differences in the same order, so the same bits (signed zeros, inf and NaN included), without its generic
    set-up (about 5x quicker on the small arrays of the moves and grasp frames); other dtypes and shapes go to
    np.cross."""
    a, b = np.asarray(a), np.asarray(b)
    if np.result_type(a, b) != np.float64 or a.shape[-1:] != (3,) or b.shape[-1:] != (3,):
        return np.cross(a, b)
    if a.shape == b.shape == (3,):  # Python floats round each product and difference as numpy does
        (a0, a1, a2), (b0, b1, b2) = a.tolist(), b.tolist()
        return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])
    a0, a1, a2, b0, b1, b2 = a[..., 0], a[..., 1], a[..., 2], b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def unit_vector_from_angles(azimuth_deg: float, polar_deg: float) -> np.ndarray:
    """Unit radial vector e_r of a viewpoint (world frame)."""
    a, p = math.radians(azimuth_deg), math.radians(polar_deg)
    return np.array([math.sin(p) * math.cos(a), math.sin(p) * math.sin(a), math.cos(p)])


def angles_from_vector(v: np.ndarray) -> Viewpoint:
    """Viewpoint of a vector from the sphere centre (azimuth wrapped into [0, 360))."""
    dx, dy, dz = (float(c) for c in v)
    az = math.degrees(math.atan2(dy, dx)) % 360.0
    pol = math.degrees(math.atan2(math.hypot(dx, dy), dz))
    return Viewpoint(az, pol)


def viewpoint_position(vp: Viewpoint, cfg: ViewsphereConfig | None = None) -> np.ndarray:
    """Camera position (world, m)."""
    cfg = cfg or ViewsphereConfig()
    return np.asarray(cfg.centre, float) + cfg.radius * unit_vector_from_angles(vp.azimuth, vp.polar)


def camera_pose(vp: Viewpoint, cfg: ViewsphereConfig | None = None) -> np.ndarray:
    """World-from-camera transform (4x4); camera x = e_azimuth, y = e_polar, z = -e_r (looks at the centre)."""
    cfg = cfg or ViewsphereConfig()
    a, p = math.radians(vp.azimuth), math.radians(vp.polar)
    x = np.array([-math.sin(a), math.cos(a), 0.0])
    y = np.array([math.cos(p) * math.cos(a), math.cos(p) * math.sin(a), -math.sin(p)])
    z = -unit_vector_from_angles(vp.azimuth, vp.polar)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2] = x, y, z
    T[:3, 3] = viewpoint_position(vp, cfg)
    return T


def viewpoint_from_pose(T: np.ndarray, cfg: ViewsphereConfig | None = None) -> Viewpoint:
    """Viewpoint of a camera position (ignores orientation)."""
    cfg = cfg or ViewsphereConfig()
    return angles_from_vector(np.asarray(T)[:3, 3] - np.asarray(cfg.centre, float))


def rotation_about_axis(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """Rodrigues rotation matrix about a unit axis."""
    k = np.asarray(axis, float)
    k = k / np.linalg.norm(k)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return c * np.eye(3) + s * K + (1 - c) * np.outer(k, k)


def move(vp: Viewpoint, direction: int | str, step_deg: float = 20.0) -> Viewpoint:
    """One compass move: a great-circle arc of `step_deg` (cameraMode 2, section 1.3). No validity check."""
    az, pol = float(vp.azimuth), float(vp.polar)
    # the signs too: -0.0 == 0.0 (one cache key) but may move differently in the last bits
    return _move(az, pol, parse_direction(direction), step_deg, math.copysign(1.0, az),
                 math.copysign(1.0, pol))


@lru_cache(maxsize=1 << 16)
def _move(azimuth: float, polar: float, d: int, step_deg: float, _az_sign: float, _pol_sign: float) -> Viewpoint:
    """`move`, memoised on the exact angles (a pure function of them: the walks and searches of every pose
    start from the same viewpoint, so they repeat the same moves)."""
    vp = Viewpoint(azimuth, polar)
    p = unit_vector_from_angles(vp.azimuth, vp.polar)
    z = p
    x = cross(z, E_Z)
    if np.linalg.norm(x) < 1e-12:  # exactly at a pole: use the stored azimuth
        a = math.radians(vp.azimuth)
        x = np.array([math.sin(a), -math.cos(a), 0.0])
    x = x / np.linalg.norm(x)
    y = cross(z, x)
    wa, wb = _AXIS_WEIGHTS[d]
    k = wa * x + wb * y
    q = rotation_about_axis(k / np.linalg.norm(k), math.radians(step_deg)) @ p
    return angles_from_vector(q)


def is_valid(vp: Viewpoint, cfg: ViewsphereConfig | None = None) -> bool:
    """A viewpoint is valid iff its polar angle is <= the limit (85 deg, inclusive); no lower limit."""
    cfg = cfg or ViewsphereConfig()
    return vp.polar <= cfg.max_polar_deg + 1e-9


def moves_all_valid(vp: Viewpoint, step_deg: float, cfg: ViewsphereConfig | None = None) -> bool:
    """True when every compass move of `step_deg` from vp is valid, known without computing them: a move is an
    arc of |step_deg|, so the polar angle grows by at most that much (by the triangle inequality on the sphere;
    a 1e-6 deg margin covers the rounding of the move). False says only that some move may be invalid."""
    cfg = cfg or ViewsphereConfig()
    return vp.polar + abs(step_deg) + 1e-6 <= cfg.max_polar_deg


def check_valid(vp: Viewpoint, cfg: ViewsphereConfig | None = None) -> Viewpoint:
    """Return `vp` or raise InvalidViewpointError with what to do."""
    cfg = cfg or ViewsphereConfig()
    if not is_valid(vp, cfg):
        raise InvalidViewpointError(
            f"viewpoint {vp} is invalid: polar angle must be <= {cfg.max_polar_deg} deg "
            "(the camera would look from below the table top); choose a smaller polar angle"
        )
    return vp


def fallback_order(direction: int | str) -> list[int]:
    """Directions tried when a move is invalid: d, d+1, d-1, d+2, d-2, d+3, d-3, d+4 (cyclic)."""
    d = parse_direction(direction)
    return [(d + o) % 8 for o in (0, 1, -1, 2, -2, 3, -3, 4)]


def move_with_fallback(
    vp: Viewpoint, direction: int | str, cfg: ViewsphereConfig | None = None
) -> tuple[Viewpoint, int]:
    """Apply the first valid move of the fallback order; returns (new viewpoint, direction taken)."""
    cfg = cfg or ViewsphereConfig()
    for d in fallback_order(direction):
        nxt = move(vp, d, cfg.step_deg)
        if is_valid(nxt, cfg):
            return nxt, d
    raise InvalidViewpointError(f"no valid move from {vp}: every direction leaves the valid viewsphere")


def chord_distance(a: Viewpoint, b: Viewpoint, radius: float = 0.40) -> float:
    """Straight-line distance between two viewpoints on the sphere (m)."""
    return float(radius * np.linalg.norm(
        unit_vector_from_angles(a.azimuth, a.polar) - unit_vector_from_angles(b.azimuth, b.polar)))


def step_arc_length(cfg: ViewsphereConfig | None = None) -> float:
    """Arc length of one compass step (m): r * step (rad) = 0.1396 m by default."""
    cfg = cfg or ViewsphereConfig()
    return cfg.radius * math.radians(cfg.step_deg)


def effective_steps(path, cfg=None) -> float:
    """Table 1's "nEffSteps": summed chord distances between consecutive viewpoints / one step's arc length.

    `cfg`: a ViewsphereConfig or an AvConfig (its viewsphere is used); default the paper preset."""
    cfg = getattr(cfg, "viewsphere", cfg) or ViewsphereConfig()
    d = sum(chord_distance(a, b, cfg.radius) for a, b in zip(path[:-1], path[1:]))
    return float(d / step_arc_length(cfg))


def invert(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4x4 transform."""
    R, t = T[:3, :3], T[:3, 3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ t
    return out


def transform_points(T: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Apply a 4x4 transform to (N,3) points."""
    pts = np.asarray(pts, dtype=float)
    return pts @ T[:3, :3].T + T[:3, 3]


def column_bounds(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi): the per-column minimum and maximum of an (n, d) array with n >= 1, equal to points.min(0) and
    points.max(0) up to the sign of a zero bound (-0.0 vs 0.0, which compare equal). Reducing column by column is
    10-20x faster than along axis 0 of a tall, narrow array."""
    P = np.asarray(points)
    if P.ndim != 2 or len(P) == 0:
        raise ValueError(f"column_bounds needs a non-empty (n, d) array, got shape {P.shape}")
    cols = range(P.shape[1])
    return np.array([P[:, k].min() for k in cols], P.dtype), np.array([P[:, k].max() for k in cols], P.dtype)


def in_bounds(points: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Boolean mask of the rows p of an (n, d) array with lo <= p <= hi in every column (inclusive), equal to
    np.all((points >= lo) & (points <= hi), axis=1) for bound arrays of shape (d,) but computed column by column
    (several times faster)."""
    P, lo, hi = np.asarray(points), np.asarray(lo), np.asarray(hi)
    if P.ndim != 2 or lo.shape != (P.shape[1],) or hi.shape != (P.shape[1],):
        raise ValueError(f"in_bounds needs (n, d) points and d bounds, got shapes {P.shape}, {lo.shape}, {hi.shape}")
    m = np.ones(len(P), bool)
    for k in range(P.shape[1]):
        m &= P[:, k] >= lo[k]
        m &= P[:, k] <= hi[k]
    return m


def euler_zyx(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll), angles in radians (tf setEulerYPR)."""
    cz, sz = math.cos(yaw), math.sin(yaw)
    cy, sy = math.cos(pitch), math.sin(pitch)
    cx, sx = math.cos(roll), math.sin(roll)
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    return Rz @ Ry @ Rx


def parse_views(text: str) -> list[Viewpoint]:
    """Parse "PHI,THETA;PHI,THETA" (degrees) into viewpoints, with a clear error on bad input."""
    views = []
    for chunk in (c for c in text.split(";") if c.strip()):
        parts = chunk.split(",")
        if len(parts) != 2:
            raise ValueError(f"bad view {chunk!r}: write each view as AZIMUTH,POLAR in degrees, "
                             "views separated by ';' (e.g. \"180,25.7;200,45\")")
        try:
            views.append(Viewpoint(float(parts[0]), float(parts[1])))
        except ValueError as exc:
            raise ValueError(f"bad view {chunk!r}: {exc}") from None
    if not views:
        raise ValueError("no views given: use --views \"AZIMUTH,POLAR;AZIMUTH,POLAR\" in degrees")
    return views
