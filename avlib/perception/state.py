"""The unexplored lattice, its occlusion update, and the fused environment state (docs/method.md M2.6-M2.8).

An `EnvironmentState` is a lattice (made once, from the episode's first view) plus a set of views: its object
cloud is the voxel grid of the union of the views' object points and its unexplored set is the lattice points
that every view keeps. Both depend only on the set of views, never on their order, so states compose (BFS can
build them from cached views). World frame, metres.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from avlib.config import AvConfig, CameraConfig, PerceptionConfig, ViewsphereConfig, paper
from avlib.geometry import Viewpoint, camera_pose, invert
from avlib.perception import kernels
from avlib.perception.cloud import (
    NoObjectError,
    View,
    VoxelSums,
    apply_transform,
    merge_voxel_sums,
)

# ---------------------------------------------------------------------------------------------------------
# unexplored lattice


@dataclass(frozen=True, eq=False)
class Lattice:
    """Regular unexplored lattice (2.6): origin (min corner, m), shape (nx,ny,nz), spacing (m).

    `table_z`: lattice points below it are never removed (they stand in for the table).
    `candidates`: (M,3) lattice points kept by the reference view (everything else is explored from then on).
    """

    origin: np.ndarray
    shape: tuple[int, int, int]
    spacing: float
    table_z: float
    candidates: np.ndarray
    reference: Viewpoint

    def all_points(self) -> np.ndarray:
        """All lattice points (N,3), x fastest-varying last (C order over (ix, iy, iz))."""
        axes = [self.origin[k] + self.spacing * np.arange(self.shape[k]) for k in range(3)]
        g = np.meshgrid(*axes, indexing="ij")
        return np.stack([a.reshape(-1) for a in g], axis=1)


def lattice_extent(obj_min: np.ndarray, obj_max: np.ndarray, table_centre: np.ndarray,
                   cfg: PerceptionConfig) -> tuple[np.ndarray, np.ndarray]:
    """Min and max corners (m) of the original's unexplored lattice from the first view's object bbox (2.6):
    margin max((scale - 1) size / 2, min margin) per axis, from just below the table top."""
    size = obj_max - obj_min
    m = np.maximum((cfg.unexplored_scale - 1) * size / 2,
                   [cfg.unexplored_min_margin_xy, cfg.unexplored_min_margin_xy, cfg.unexplored_min_margin_z])
    lo = np.array([obj_min[0] - m[0], obj_min[1] - m[1], table_centre[2] - cfg.unexplored_below_table])
    hi = np.array([obj_max[0] + m[0], obj_max[1] + m[1], obj_max[2] + m[2]])
    return lo, hi


def lattice_grid(obj_min: np.ndarray, obj_max: np.ndarray, table_centre: np.ndarray,
                 cfg: PerceptionConfig) -> tuple[np.ndarray, tuple[int, int, int]]:
    """Origin (m) and shape of the lattice: the original's grid (`lattice_extent`, spacing from its min corner),
    cut to the nodes within `cfg.lattice_margin` of the object bbox in x, y and up when that is set. The cut
    keeps the original's node positions, so the bounded lattice is a subset of the original one."""
    lo, hi = lattice_extent(obj_min, obj_max, table_centre, cfg)
    sp = cfg.unexplored_spacing
    shape = np.array([int(max(1, math.ceil((hi[k] - lo[k]) / sp - 1e-9))) for k in range(3)])
    first = np.zeros(3, int)
    if cfg.lattice_margin is not None:
        bmin, bmax = np.asarray(obj_min, float) - cfg.lattice_margin, np.asarray(obj_max, float) + cfg.lattice_margin
        first[:2] = np.clip(np.ceil((bmin[:2] - lo[:2]) / sp - 1e-9), 0, shape[:2] - 1).astype(int)
        last = np.clip(np.floor((bmax - lo) / sp + 1e-9), 0, shape - 1).astype(int)
        shape = np.maximum(last - first + 1, 1)
    return lo + sp * first, (int(shape[0]), int(shape[1]), int(shape[2]))


def seeable_mask(points: np.ndarray, viewsphere: ViewsphereConfig, cam: CameraConfig) -> np.ndarray:
    """True for world points (N,3) that some viewsphere camera (polar <= max_polar_deg, any azimuth) has inside
    its image (`image_pixels`), ignoring occlusion.

    A point at a polar angle <= max from the viewsphere centre and inside the sphere lies on the optical axis
    of the camera in its direction. Any other point (low near the table, or outside the sphere) is tested
    against a grid of cameras: azimuth every 5 deg, polar angle every 2.5 deg from the limit up, stopping as
    soon as every point is seen.
    """
    P = np.asarray(points, float).reshape(-1, 3)
    q = P - np.asarray(viewsphere.centre, float)
    r = np.linalg.norm(q, axis=1)
    polar = np.degrees(np.arccos(np.clip(q[:, 2] / np.maximum(r, 1e-12), -1.0, 1.0)))
    ok = (polar <= viewsphere.max_polar_deg) & (r < viewsphere.radius)
    rest = np.flatnonzero(~ok)
    for p in np.arange(viewsphere.max_polar_deg, -1e-9, -2.5):
        for a in range(0, 360, 5):
            if len(rest) == 0:
                return ok
            seen = image_pixels(P[rest], camera_pose(Viewpoint(float(a), float(p)), viewsphere), cam)[3]
            ok[rest[seen]] = True
            rest = rest[~seen]
    return ok


def image_pixels(points: np.ndarray, T_wc: np.ndarray, cam: CameraConfig
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Where world points (N,3) fall in the image of a camera at world-from-camera pose T_wc.

    Returns pixel columns u and rows v (float; pixel centres at integers, u = round(fx X / Z + cx), halves to
    even), the camera-frame depth Z (m) and `inside`: Z > 0 and (u, v) a pixel of the image. This is the one
    definition of "inside the image" of the occlusion update and of every visibility prediction.
    """
    pc = apply_transform(invert(T_wc), np.asarray(points, float).reshape(-1, 3))
    Z = pc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.rint(cam.fx * pc[:, 0] / Z + cam.cx)
        v = np.rint(cam.fy * pc[:, 1] / Z + cam.cy)
    inside = (Z > 1e-9) & (u >= 0) & (u <= cam.width - 1) & (v >= 0) & (v <= cam.height - 1)
    return u, v, Z, inside


def near_as_numpy_compares(near: float) -> float:
    """The near limit as numpy compares it with a float32 depth: a Python float in float32 (NEP 50), a numpy
    float in its own precision."""
    return near if isinstance(near, np.floating) else np.float32(near)


def keep_mask(points: np.ndarray, view: View, table_z: float, cam: CameraConfig,
              occlusion_factor: float = 0.99, keep_outside: bool | np.ndarray = False) -> np.ndarray:
    """Occlusion update of one view (2.7): True for points the view cannot show to be free.

    Kept: points below table_z, and points whose pixel holds a valid depth d with near < d <= factor * Z.
    Deleted: points in front of the measured surface or on a pixel without return (NaN). Points outside the
    image (`image_pixels`; or behind the camera) are deleted when keep_outside is False (the original's rule,
    which we apply to the first view: it bounds the region of interest) and kept otherwise (later views did not
    see them); a boolean mask keeps exactly the outside points where it is True.
    """
    if view.depth is None:
        raise ValueError(f"the view at {view.viewpoint} holds no depth image (dropped by ViewCache(keep_depth=False)): "
                         "render it again to compute its keep mask")
    P = np.asarray(points)
    if np.ndim(keep_outside) != 0:
        keep_outside = np.asarray(keep_outside, bool)
        if keep_outside.shape != (len(P),):
            raise ValueError(f"keep_outside holds {keep_outside.shape} values for {len(P)} points: give one bool, or "
                             "one per point")
    depth = view.depth
    if (kernels.keep_mask is not None and P.dtype == np.float64 and P.ndim == 2 and P.shape[1] == 3
            and isinstance(depth, np.ndarray) and depth.dtype == np.float32
            and depth.shape == (cam.height, cam.width)):  # compiled (the renderers' depth images; else numpy)
        out = np.broadcast_to(np.asarray(keep_outside, bool), len(P))
        return kernels.keep_mask(P, invert(view.camera_pose), depth, cam.fx, cam.fy, cam.cx, cam.cy,
                                 near_as_numpy_compares(cam.near), float(occlusion_factor), float(table_z), out)
    u, v, Z, inside = image_pixels(points, view.camera_pose, cam)
    keep = P[:, 2] < table_z
    if isinstance(keep_outside, np.ndarray):
        keep |= keep_outside & ~inside
    elif keep_outside:
        keep |= ~inside
    idx = np.nonzero(inside & ~keep)[0]
    d = view.depth[v[idx].astype(np.int64), u[idx].astype(np.int64)]
    occluded = (d > cam.near) & (d <= occlusion_factor * Z[idx])  # NaN compares False -> deleted
    keep[idx[occluded]] = True
    return keep


def column_mask(xy: np.ndarray, lo: np.ndarray, hi: np.ndarray, camera_xy: np.ndarray, depth: float) -> np.ndarray:
    """True for the horizontal positions xy (N,2; world m) in the rectangle [lo, hi] swept `depth` (m) along the
    horizontal direction from camera_xy to the rectangle's centre: a point x is inside iff x - s d lies in the
    rectangle for some s in [0, depth]. A camera above the rectangle's centre (within 1 mm) has no direction: the
    rectangle alone."""
    xy = np.asarray(xy, float).reshape(-1, 2)
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    cam = np.asarray(camera_xy, float)
    d = 0.5 * (lo + hi) - cam
    n = float(np.hypot(*d))
    d = d / n if n > 1e-3 and depth > 0 else np.zeros(2)
    s_lo, s_hi = np.zeros(len(xy)), np.full(len(xy), max(depth, 0.0))
    for i in range(2):
        if abs(d[i]) < 1e-12:  # no motion along this axis: the coordinate itself must be in range
            out = (xy[:, i] < lo[i]) | (xy[:, i] > hi[i])
            s_hi[out] = -1.0
            continue
        a, b = (xy[:, i] - hi[i]) / d[i], (xy[:, i] - lo[i]) / d[i]  # s range putting x_i - s d_i in [lo, hi]
        s_lo = np.maximum(s_lo, np.minimum(a, b))
        s_hi = np.minimum(s_hi, np.maximum(a, b))
    return s_lo <= s_hi


def make_lattice(reference: View, config: AvConfig | None = None) -> Lattice:
    """Build the unexplored lattice from the reference (first) view's object bbox; needs object points."""
    cfg = config or paper()
    pc = cfg.perception
    obj = reference.object_voxels.centroids
    if len(obj) == 0:
        raise NoObjectError(f"the view at {reference.viewpoint} sees no object points above the table: "
                            "is the object on the table and inside the camera's field of view?")
    tc = np.asarray(cfg.table.centre, float)
    lo, shape = lattice_grid(obj.min(0), obj.max(0), tc, pc)
    sp = pc.unexplored_spacing
    lat = Lattice(lo, shape, sp, reference.plane.z0, np.zeros((0, 3)), reference.viewpoint)
    pts = lat.all_points()
    keep_outside: bool | np.ndarray = not pc.first_view_bounds
    if pc.first_view_bounds and pc.first_view_column_margin is not None:
        # the far side of tall objects' interior projects outside the start image: points outside the image
        # within the object's footprint (grown by the margin), up to its visible top + column height, stay
        # unexplored, so the interior is never declared free
        m = pc.first_view_column_margin
        omin, omax = obj.min(0), obj.max(0)
        cam = reference.camera_pose[:2, 3]
        # a first camera above the seen footprint looks down on the object: nothing hides behind it, no sweep
        # (the study's start camera stays >= 1.5 cm outside every benchmark object's footprint)
        above = bool(np.all((cam >= omin[:2]) & (cam <= omax[:2])))
        keep_outside = (column_mask(pts[:, :2], omin[:2] - m, omax[:2] + m, cam,
                                    0.0 if above else (pc.first_view_column_depth or 0.0))
                        & (pts[:, 2] <= omax[2] + pc.first_view_column_height))
    keep = keep_mask(pts, reference, lat.table_z, cfg.camera, pc.occlusion_factor, keep_outside=keep_outside)
    if pc.drop_unseeable:
        above = np.flatnonzero(keep & (pts[:, 2] >= lat.table_z))
        keep[above] = seeable_mask(pts[above], cfg.viewsphere, cfg.camera)
    return Lattice(lo, shape, sp, reference.plane.z0, pts[keep], reference.viewpoint)


# ---------------------------------------------------------------------------------------------------------
# fused state


@dataclass(frozen=True, eq=False)
class EnvironmentState:
    """Lattice + a set of views (kept in canonical viewpoint order). Immutable; `add` returns a new state."""

    lattice: Lattice
    views: tuple[View, ...]
    masks: tuple[np.ndarray, ...]  # keep mask over lattice.candidates, one per view
    config: AvConfig = field(default_factory=paper)

    @staticmethod
    def start(first: View, config: AvConfig | None = None) -> "EnvironmentState":
        """A state from the episode's first view (which also defines the lattice)."""
        cfg = config or paper()
        lat = make_lattice(first, cfg)
        return EnvironmentState(lat, (), (), cfg).add(first)

    def add(self, view: View, mask: np.ndarray | None = None) -> "EnvironmentState":
        """State after also integrating `view` (a view already in the state changes nothing)."""
        if any(v.key == view.key for v in self.views):
            return self
        if mask is None:
            mask = self.view_mask(view)
        items = sorted(zip(self.views + (view,), self.masks + (mask,)), key=lambda vm: vm[0].key)
        return EnvironmentState(self.lattice, tuple(v for v, _ in items), tuple(m for _, m in items),
                                self.config)

    def view_mask(self, view: View) -> np.ndarray:
        """The keep mask of `view` over lattice.candidates (depends only on the lattice and the view)."""
        pc = self.config.perception
        return keep_mask(self.lattice.candidates, view, self.lattice.table_z, self.config.camera,
                         pc.occlusion_factor, keep_outside=not pc.delete_outside_image)

    @property
    def viewpoints(self) -> list[Viewpoint]:
        return [v.viewpoint for v in self.views]

    @cached_property
    def object_voxels(self) -> VoxelSums:
        return merge_voxel_sums([v.object_voxels for v in self.views])

    @cached_property
    def object_points(self) -> np.ndarray:
        """(N,3) fused object cloud (voxel centroids of the union of the views' object points), world m."""
        return self.object_voxels.centroids

    @cached_property
    def unexplored_mask(self) -> np.ndarray:
        """Boolean mask over lattice.candidates of the points no view has shown to be free."""
        m = np.ones(len(self.lattice.candidates), bool)
        for k in self.masks:
            m &= k
        return m

    @cached_property
    def unexplored_points(self) -> np.ndarray:
        """(M,3) unexplored lattice points (including the layers below the table), world m."""
        return np.compress(self.unexplored_mask, self.lattice.candidates, axis=0)  # = candidates[mask], 4x quicker

    @property
    def table_height(self) -> float:
        """Table-top height from the reference view's plane (m)."""
        return self.lattice.table_z

    def same_as(self, other: "EnvironmentState") -> bool:
        """True iff both states have bit-identical object clouds and unexplored sets."""
        return (np.array_equal(self.object_points, other.object_points)
                and np.array_equal(self.unexplored_points, other.unexplored_points))
