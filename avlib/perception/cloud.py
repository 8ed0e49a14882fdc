"""Depth frame -> world cloud, PCL-style voxel grid, table/object segmentation, the unexplored lattice and
its occlusion update, and the fused environment state (docs/method.md M2.4-M2.7).

All points are in the world frame, metres. A `View` is one depth frame reduced to what fusion needs (the
object points as voxel sums, the table plane). An `EnvironmentState` is a lattice (made once, from the
episode's first view) plus a set of views: its object cloud is the voxel grid of the union of the views'
object points and its unexplored set is the lattice points that every view keeps. Both depend only on the
set of views, never on their order, so states compose (BFS can build them from cached views).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from avlib.config import AvConfig, CameraConfig, PerceptionConfig, paper
from avlib.geometry import Viewpoint, column_bounds
from avlib.perception import kernels


class PerceptionError(RuntimeError):
    """A frame that cannot be used (empty depth, no table, no object); the message says what to check."""


class EmptyDepthError(PerceptionError):
    """The depth image has no valid pixel."""


class NoObjectError(PerceptionError):
    """A view (needed to build the unexplored lattice) sees no object points."""


# ---------------------------------------------------------------------------------------------------------
# clouds and voxels


@lru_cache(maxsize=8)
def _pixel_axes(cam: CameraConfig) -> tuple[np.ndarray, np.ndarray]:
    """(u - cx)/fx per column (W,) and (v - cy)/fy per row (H,)."""
    return (np.arange(cam.width) - cam.cx) / cam.fx, (np.arange(cam.height) - cam.cy) / cam.fy


@lru_cache(maxsize=8)
def _pixel_factors(cam: CameraConfig) -> tuple[np.ndarray, np.ndarray]:
    """Flattened (u - cx)/fx and (v - cy)/fy per pixel (row-major)."""
    u, v = _pixel_axes(cam)
    return np.tile(u, cam.height), np.repeat(v, cam.width)


def depth_to_camera(depth: np.ndarray, cam: CameraConfig) -> np.ndarray:
    """(N,3) camera-frame points of the valid pixels (row-major pixel order)."""
    depth = np.asarray(depth)
    if depth.shape != (cam.height, cam.width):
        raise ValueError(f"depth image must be {cam.height}x{cam.width}, got {depth.shape}")
    flat = depth.reshape(-1)
    idx = np.flatnonzero(np.isfinite(flat))
    z = flat[idx].astype(np.float64)
    xf, yf = _pixel_factors(cam)
    return np.stack([xf[idx] * z, yf[idx] * z, z], axis=1)


def apply_transform(T: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """T (4x4) applied to (N,3) points, written out per coordinate (faster than BLAS for 3x3 here)."""
    x, y, z = pts[:, 0], pts[:, 1], pts[:, 2]
    out = np.empty((len(pts), 3))
    for k in range(3):
        out[:, k] = T[k, 0] * x + T[k, 1] * y + T[k, 2] * z + T[k, 3]
    return out


def depth_to_world(depth: np.ndarray, T_wc: np.ndarray, cam: CameraConfig) -> np.ndarray:
    """(N,3) world points of the valid pixels of a z-depth image taken from world-from-camera T_wc."""
    return apply_transform(np.asarray(T_wc, float), depth_to_camera(depth, cam))


@dataclass(frozen=True)
class VoxelSums:
    """Per-voxel point sums: integer voxel keys (n,3), coordinate sums (n,3), point counts (n,)."""

    keys: np.ndarray
    sums: np.ndarray
    counts: np.ndarray

    @staticmethod
    def empty() -> "VoxelSums":
        return VoxelSums(np.zeros((0, 3), np.int64), np.zeros((0, 3)), np.zeros(0, np.int64))

    @property
    def centroids(self) -> np.ndarray:
        """(n,3) voxel centroids, m."""
        return self.sums / self.counts[:, None] if len(self.counts) else np.zeros((0, 3))


def _pack(keys: np.ndarray) -> np.ndarray:
    """Voxel index triples -> one sortable int64 (indices must lie within +-2**20)."""
    off = keys + (1 << 20)
    return (off[:, 0] << 42) | (off[:, 1] << 21) | off[:, 2]


def _unpack(packed: np.ndarray) -> np.ndarray:
    mask = (1 << 21) - 1
    return np.stack([(packed >> 42) & mask, (packed >> 21) & mask, packed & mask], axis=1) - (1 << 20)


def voxel_sums(points: np.ndarray, leaf: float) -> VoxelSums:
    """PCL VoxelGrid bookkeeping: voxel = floor(p / leaf); voxels sorted by key (deterministic)."""
    points = np.asarray(points, float)
    if len(points) == 0:
        return VoxelSums.empty()
    if _compiled(kernels.voxel_sums_packed, points) and leaf > 0 and np.isfinite(points).all():
        packed, sums, counts = kernels.voxel_sums_packed(points, float(leaf))
        return VoxelSums(_unpack(packed), sums, counts)
    keys = np.floor(points / leaf).astype(np.int64)
    uniq, inv = np.unique(_pack(keys), return_inverse=True)
    sums = np.stack([np.bincount(inv, weights=points[:, k], minlength=len(uniq)) for k in range(3)], axis=1)
    counts = np.bincount(inv, minlength=len(uniq)).astype(np.int64)
    return VoxelSums(_unpack(uniq), sums, counts)


def merge_voxel_sums(parts: list[VoxelSums]) -> VoxelSums:
    """Voxel sums of the union of the clouds behind `parts` (sums added in the order given)."""
    parts = [p for p in parts if len(p.counts)]
    if not parts:
        return VoxelSums.empty()
    if len(parts) == 1:
        return parts[0]
    if kernels.merge_voxel_sums_packed is not None and all(p.keys.dtype == np.int64 and p.sums.dtype == np.float64
                                                           and p.counts.dtype == np.int64 for p in parts):
        packed, sums, counts = kernels.merge_voxel_sums_packed(np.concatenate([p.keys for p in parts]),
                                                               np.concatenate([p.sums for p in parts]),
                                                               np.concatenate([p.counts for p in parts]))
        return VoxelSums(_unpack(packed), sums, counts)
    keys = np.concatenate([_pack(p.keys) for p in parts])
    uniq, inv = np.unique(keys, return_inverse=True)
    sums = np.zeros((len(uniq), 3))
    counts = np.zeros(len(uniq), np.int64)
    start = 0
    for p in parts:  # fixed part order => bit-identical sums
        idx = inv[start:start + len(p.counts)]
        sums[idx] += p.sums  # keys are unique within a part, so no repeated index here
        counts[idx] += p.counts
        start += len(p.counts)
    return VoxelSums(_unpack(uniq), sums, counts)


def voxel_downsample(points: np.ndarray, leaf: float = 0.0075) -> np.ndarray:
    """PCL-style voxel grid: one point per occupied voxel at the centroid of its points."""
    return voxel_sums(points, leaf).centroids


# ---------------------------------------------------------------------------------------------------------
# table and object


@dataclass(frozen=True)
class TablePlane:
    """Plane z = a x + b y + c fitted to the table top; `z0` is the mean height of its inliers (m)."""

    a: float
    b: float
    c: float
    z0: float
    n_inliers: int

    def height(self, pts: np.ndarray) -> np.ndarray:
        """Signed height of points above the plane (m, approximately: vertical distance)."""
        return pts[:, 2] - (self.a * pts[:, 0] + self.b * pts[:, 1] + self.c)

    @property
    def tilt_deg(self) -> float:
        """Angle between the plane normal and +z (deg)."""
        return math.degrees(math.atan(math.hypot(self.a, self.b)))


def _compiled(kernel, *points: np.ndarray) -> bool:
    """Use `kernel` (not None) on these (n,3) float64 point arrays? (float32 input keeps the numpy path: its
    arithmetic is float32 there, the kernels' float64.)"""
    return kernel is not None and all(isinstance(p, np.ndarray) and p.dtype == np.float64 and p.ndim == 2
                                      and p.shape[1] == 3 for p in points)


def _fit_plane_lstsq(pts: np.ndarray) -> tuple[float, float, float]:
    A = np.column_stack([pts[:, 0], pts[:, 1], np.ones(len(pts))])
    sol, *_ = np.linalg.lstsq(A, pts[:, 2], rcond=None)
    return float(sol[0]), float(sol[1]), float(sol[2])


def fit_plane(pts: np.ndarray) -> tuple[float, float, float]:
    """(a, b, c) of the least-squares plane z = a x + b y + c through pts (n,3), world m: the centred normal
    equations (kernels.plane_fit, compiled; numpy's sums without numba, the same solve), which agree with numpy's
    lstsq to its last digits and are several times faster (measured: avlib.perception.kernels, docs/method.md
    M2.5); lstsq when the plane is not well posed (x, y nearly collinear or one of them nearly constant;
    kernels._plane_solve_py), fewer than 3 points or a non-finite one."""
    pts = np.asarray(pts, float)
    if len(pts) >= 3 and np.isfinite(pts).all():
        if _compiled(kernels.plane_fit, pts):
            a, b, c, ok = kernels.plane_fit(pts)
        else:
            with np.errstate(all="ignore"):
                m = pts.mean(axis=0)
                x, y, z = (pts[:, k] - m[k] for k in range(3))
                a, b, c, ok = kernels._plane_solve(len(pts), *(float(v) for v in m),
                                                   *(float(u @ v) for u, v in ((x, x), (x, y), (y, y), (x, z), (y, z))))
        if ok:
            return float(a), float(b), float(c)
    return _fit_plane_lstsq(pts)


def fit_table_plane(points: np.ndarray, table_z: float, cfg: PerceptionConfig,
                    rng: np.random.Generator | None = None) -> TablePlane:
    """Find the table plane (normal within `ransac_max_tilt_deg` of +z) near the configured height.

    "histogram": the densest 2.5 mm height slab within +-table_search of table_z, then a least-squares refit on
    its inliers. "ransac": seeded RANSAC over 3-point samples (a PCL SACMODEL_PERPENDICULAR_PLANE analogue).
    """
    if _compiled(kernels.z_band, points):
        near = kernels.z_band(points, table_z, cfg.table_search)
    else:
        near = points[np.abs(points[:, 2] - table_z) <= cfg.table_search]
    min_inliers = 200
    if len(near) < min_inliers:
        raise PerceptionError(f"no table plane found: only {len(near)} points lie within {cfg.table_search} m "
                              f"of the table height {table_z} m; check the viewpoint looks at the table")
    step = max(1, len(near) // 20000)
    sample = near[::step]
    if cfg.table_method == "histogram":
        bins = np.arange(table_z - cfg.table_search, table_z + cfg.table_search + 1e-9, 0.0025)
        if _compiled(kernels.z_histogram, sample):
            hist, edges = kernels.z_histogram(sample, bins), bins  # np.histogram's counts, without its sort
        else:
            hist, edges = np.histogram(sample[:, 2], bins=bins)
        k = int(np.argmax(hist))
        zc = 0.5 * (edges[k] + edges[k + 1])
        a, b, c = 0.0, 0.0, zc
    elif cfg.table_method == "ransac":
        rng = rng or np.random.default_rng(cfg.seed)
        best, best_n = (0.0, 0.0, table_z), -1
        max_tilt = math.tan(math.radians(cfg.ransac_max_tilt_deg))
        for _ in range(cfg.ransac_iterations):
            tri = sample[rng.choice(len(sample), 3, replace=False)]
            n = np.cross(tri[1] - tri[0], tri[2] - tri[0])
            if abs(n[2]) < 1e-12:
                continue
            a_, b_ = -n[0] / n[2], -n[1] / n[2]
            if math.hypot(a_, b_) > max_tilt:
                continue
            c_ = tri[0, 2] - a_ * tri[0, 0] - b_ * tri[0, 1]
            cnt = int(np.count_nonzero(np.abs(sample[:, 2] - (a_ * sample[:, 0] + b_ * sample[:, 1] + c_))
                                       <= cfg.table_inlier))
            if cnt > best_n:
                best, best_n = (a_, b_, c_), cnt
        a, b, c = best
    else:
        raise ValueError(f"unknown table method {cfg.table_method!r}; use 'histogram' or 'ransac'")
    for _ in range(2):  # refine on the inliers of the current plane
        if _compiled(kernels.abs_band, sample):
            inl = kernels.abs_band(sample, a, b, c, cfg.table_inlier)
        else:
            inl = sample[np.abs(sample[:, 2] - (a * sample[:, 0] + b * sample[:, 1] + c)) <= cfg.table_inlier]
        if len(inl) < min_inliers // 4:
            raise PerceptionError("no table plane found: too few points on a horizontal plane near the table "
                                  "height; check the viewpoint looks at the table")
        a, b, c = fit_plane(inl)
    plane = TablePlane(a, b, c, float(inl[:, 2].mean()), len(inl) * step)
    if plane.tilt_deg > cfg.ransac_max_tilt_deg:
        raise PerceptionError(f"table plane tilted {plane.tilt_deg:.1f} deg from horizontal (limit "
                              f"{cfg.ransac_max_tilt_deg}); the scene does not look like an object on a table")
    return plane


def crop_box(points: np.ndarray, centre: np.ndarray, half_xy: tuple[float, float],
             z_range: tuple[float, float]) -> np.ndarray:
    """Boolean mask of points with |x-cx|<=hx, |y-cy|<=hy and cz+z0 <= z <= cz+z1."""
    return ((np.abs(points[:, 0] - centre[0]) <= half_xy[0]) & (np.abs(points[:, 1] - centre[1]) <= half_xy[1])
            & (points[:, 2] >= centre[2] + z_range[0]) & (points[:, 2] <= centre[2] + z_range[1]))


def _crop_bounds(centre: np.ndarray, half_xy: tuple[float, float],
                 z_range: tuple[float, float]) -> tuple[float, float, float, float, float, float]:
    """crop_box's box as the kernels take it: (cx, cy, hx, hy, zlo, zhi), with its z bounds computed as there."""
    return centre[0], centre[1], half_xy[0], half_xy[1], centre[2] + z_range[0], centre[2] + z_range[1]


def extract_object(points: np.ndarray, plane: TablePlane, table_centre: np.ndarray,
                   cfg: PerceptionConfig, table_points: np.ndarray | None = None) -> np.ndarray:
    """Points above the table plane by object_min_height..object_max_height, within the object crop and over
    the 2-D convex hull of the table's inliers (docs/method.md M2.5)."""
    tp = points if table_points is None else table_points
    if _compiled(kernels.plane_band, points, tp):
        cand = kernels.plane_band(points, plane.a, plane.b, plane.c, cfg.object_min_height, cfg.object_max_height,
                                  *_crop_bounds(np.asarray(table_centre, float), cfg.object_half_xy, (-1.0, 10.0)))
        if len(cand) == 0:
            return cand
        inl = kernels.abs_band(tp, plane.a, plane.b, plane.c, cfg.table_inlier)
    else:
        h = plane.height(points)
        keep = (h > cfg.object_min_height) & (h <= cfg.object_max_height)
        keep &= crop_box(points, table_centre, cfg.object_half_xy, (-1.0, 10.0))
        cand = points[keep]
        if len(cand) == 0:
            return cand
        inl = tp[np.abs(plane.height(tp)) <= cfg.table_inlier]
    if len(inl) >= 3:
        from scipy.spatial import ConvexHull, QhullError

        sub = inl[:: max(1, len(inl) // 2000), :2]
        if _rectangle_inside_hull(sub, *column_bounds(cand[:, :2])):
            return cand  # the hull test below would keep every candidate
        try:
            hull = ConvexHull(sub)
            eq = hull.equations  # a x + b y + c <= 0 inside
            x, y = cand[:, 0], cand[:, 1]
            lo, hi = column_bounds(cand[:, :2])
            corners = np.array([[lo[0], lo[1]], [lo[0], hi[1]], [hi[0], lo[1]], [hi[0], hi[1]]])
            # the hull is convex: when the candidates' bounding rectangle lies inside it, so does every point
            if not (corners @ eq[:, :2].T + eq[:, 2] <= 1e-9).all():
                inside = np.ones(len(cand), bool)
                for a, b, c in eq:
                    inside &= a * x + b * y + c <= 1e-9
                cand = cand[inside]
        except QhullError:
            pass  # degenerate table view: keep the crop result
    return cand


_SUPPORT_DIRS = np.stack([np.cos(np.arange(16) * np.pi / 8), np.sin(np.arange(16) * np.pi / 8)])  # (2, 16)


def _rectangle_inside_hull(xy: np.ndarray, lo: np.ndarray, hi: np.ndarray, margin: float = 1e-7) -> bool:
    """True if the rectangle [lo, hi] (2-D, m) lies inside the convex hull of the points xy (n,2), by at least
    `margin` (m), shown on the polygon of the extreme points of xy in 16 directions (in that order, a convex
    polygon inside the hull). False means only "not shown"."""
    if len(xy) < 3:
        return False
    if kernels.rectangle_inside_support is not None and xy.dtype == np.float64:  # compiled: equally sound
        return bool(kernels.rectangle_inside_support(np.ascontiguousarray(xy), _SUPPORT_DIRS, float(lo[0]),
                                                     float(lo[1]), float(hi[0]), float(hi[1]), margin))
    v = xy[np.argmax(xy @ _SUPPORT_DIRS, axis=0)]
    v = v[np.r_[True, np.any(v[1:] != v[:-1], axis=1)]]
    if len(v) >= 2 and np.array_equal(v[0], v[-1]):
        v = v[:-1]
    if len(v) < 3:
        return False
    e = np.roll(v, -1, axis=0) - v
    corners = np.array([[lo[0], lo[1]], [lo[0], hi[1]], [hi[0], lo[1]], [hi[0], hi[1]]])
    rel = corners[:, None, :] - v[None]  # (4, V, 2)
    cross = e[None, :, 0] * rel[..., 1] - e[None, :, 1] * rel[..., 0]
    return bool((cross >= margin * np.hypot(e[:, 0], e[:, 1])[None]).all())


# ---------------------------------------------------------------------------------------------------------
# one view


@dataclass(frozen=True, eq=False)
class View:
    """One depth frame reduced for fusion. Points world frame, m."""

    viewpoint: Viewpoint
    camera_pose: np.ndarray  # (4,4) world-from-camera
    depth: np.ndarray | None  # (H,W) z-depth, m, NaN = no return; None once dropped (ViewCache(keep_depth=False))
    plane: TablePlane
    object_voxels: VoxelSums
    n_object_points: int
    time_s: float = 0.0  # cloud + segmentation seconds

    @property
    def key(self) -> tuple[float, float]:
        return self.viewpoint.key()


def observe(depth: np.ndarray, T_wc: np.ndarray, viewpoint: Viewpoint, config: AvConfig | None = None,
            table_hint: TablePlane | None = None) -> View:
    """Depth frame -> View: world cloud, pass-through crop, table plane, object points, voxel sums.

    `table_hint`: the plane to use when this frame shows too little table to fit one (e.g. a close view of a
    large object filling the image); episodes pass the start view's plane. Without a hint that is an error."""
    t0 = time.perf_counter()
    cfg = config or paper()
    pc = cfg.perception
    depth = np.asarray(depth, np.float32)
    if depth.ndim != 2 or not np.isfinite(depth).any():
        raise EmptyDepthError(f"the depth image at {viewpoint} has no valid pixel (nothing within "
                              f"{cfg.camera.near}-{cfg.camera.far} m): check the viewpoint aims at the table")
    tc = np.asarray(cfg.table.centre, float)
    T = np.asarray(T_wc, float)
    cam = cfg.camera
    if depth.shape != (cam.height, cam.width):
        raise ValueError(f"depth image must be {cam.height}x{cam.width}, got {depth.shape}")
    flat = depth.reshape(-1)
    xf, yf = _pixel_factors(cam)
    u, v = _pixel_axes(cam)  # xf = u per column, yf = v per row: the same factors per pixel

    def world_cropped(idx: np.ndarray) -> np.ndarray:
        """World points of pixels idx inside the pass-through crop."""
        if kernels.world_crop is not None:
            return kernels.world_crop(flat, u, v, idx, T, *_crop_bounds(tc, pc.crop_half_xy, pc.crop_z))
        z = flat[idx].astype(np.float64)
        pts = apply_transform(T, np.stack([xf[idx] * z, yf[idx] * z, z], axis=1))
        return pts[crop_box(pts, tc, pc.crop_half_xy, pc.crop_z)]

    # world height of every pixel first (one row of T); most pixels are table and only a strided sample of
    # them is needed for the plane, and only pixels above it become points
    if kernels.heights_table is not None:
        zw, table_idx = kernels.heights_table(flat, u, v, T[2, 0], T[2, 1], T[2, 2], T[2, 3], float(tc[2]),
                                              pc.table_search)
    else:
        with np.errstate(invalid="ignore"):
            zw = flat * ((T[2, 0] * u)[None, :] + (T[2, 1] * v)[:, None] + T[2, 2]).reshape(-1) + T[2, 3]
            table_idx = np.flatnonzero(np.abs(zw - tc[2]) <= pc.table_search)
    table_pts = world_cropped(table_idx[:: max(1, len(table_idx) // 20000)])
    try:
        plane = fit_table_plane(table_pts, float(tc[2]), pc)
        plane = TablePlane(plane.a, plane.b, plane.c, plane.z0,
                           int(plane.n_inliers * len(table_idx) / max(1, len(table_pts))))
    except PerceptionError:
        if table_hint is None:
            raise
        plane = TablePlane(table_hint.a, table_hint.b, table_hint.c, table_hint.z0, 0)
    # lowest plane height over the crop, so that the pre-selection by world z keeps every object point
    reach = (abs(plane.a) + abs(plane.b)) * (max(pc.crop_half_xy) + np.abs(tc[:2]).max())
    z_floor = plane.c + plane.a * tc[0] + plane.b * tc[1] - reach + pc.object_min_height
    if kernels.indices_above is not None:
        obj_idx = kernels.indices_above(zw, z_floor - 1e-6)
    else:
        with np.errstate(invalid="ignore"):
            obj_idx = np.flatnonzero(zw > z_floor - 1e-6)
    pts = world_cropped(obj_idx)
    obj = extract_object(pts, plane, tc, pc, table_pts)
    return View(viewpoint, np.asarray(T_wc, float), depth, plane, voxel_sums(obj, pc.voxel), len(obj),
                time.perf_counter() - t0)
