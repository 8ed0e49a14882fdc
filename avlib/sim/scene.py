"""pybullet world: table, object placement and settling, and the depth camera (two renderers).

World frame: z up, robot base at the origin; the table top is the face z = table.centre[2].
Depth images are metric z-depth in the camera optical frame (x right, y down, z forward), NaN where there is
no return or the depth lies outside [near, far]. Pixel (u, v) centres are at integer coordinates:
u = fx X / Z + cx, v = fy Y / Z + cy.
"""
from __future__ import annotations

import functools
import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from avlib.config import AvConfig, CameraConfig, paper
from avlib.geometry import Viewpoint, camera_pose, check_valid, euler_zyx, invert
from avlib.sim.client import PybulletOwner
from avlib.sim.kernels import convex_merge, pixel_rays, polygon_pixels, scatter_clipped, table_depth
from avlib.sim.objects import (
    ObjectError,
    ObjectSpec,
    centre_of_mass,
    get_object,
    load_mesh,
)


class SettleError(RuntimeError):
    """The object did not come to rest on the table."""


def camera_rays(cam: CameraConfig) -> np.ndarray:
    """(H, W, 3) camera-frame ray directions with unit z component (so hit distance along it = z-depth)."""
    u = np.arange(cam.width, dtype=np.float64)
    v = np.arange(cam.height, dtype=np.float64)
    uu, vv = np.meshgrid(u, v)
    return np.stack([(uu - cam.cx) / cam.fx, (vv - cam.cy) / cam.fy, np.ones_like(uu)], axis=-1)


@functools.lru_cache(maxsize=4)
def _camera_dirs32(cam: CameraConfig) -> np.ndarray:
    """camera_rays(cam) as (H*W, 3) float32, read-only, built once per camera (7 ms each; one renderer per scene)."""
    d = camera_rays(cam).reshape(-1, 3).astype(np.float32)
    d.flags.writeable = False
    return d


def clip_depth(depth: np.ndarray, cam: CameraConfig) -> np.ndarray:
    """Set depth outside [near, far] (and non-finite) to NaN, in place; returns float32."""
    depth = depth.astype(np.float32, copy=False)
    bad = ~np.isfinite(depth) | (depth < cam.near) | (depth > cam.far)
    depth[bad] = np.nan
    return depth


class Open3DRenderer:
    """Depth by ray casting (open3d RaycastingScene / Embree) against the scene's triangle meshes.

    Fast path when the scene is an axis-aligned box (the table) plus meshes: every pixel's depth is first the
    analytic ray-box hit, then only the pixels inside the image rectangle that bounds the projected mesh AABB
    are cast through Embree (against box + meshes, so occlusion stays exact). Rays outside that rectangle
    cannot meet the meshes, so the result equals casting every ray (`render_full`).

    convex=True (the renderer "convex"): when the meshes are one closed convex mesh, the rectangle's pixels take
    the nearer of the table box's analytic hit and the entry point into the mesh's face planes (float64, one
    rounding to float32), and nothing is cast. Embree's float32 triangle test differs from that by up to a few
    float32 steps on faces and more at silhouette edges (docs/method.md M2.1, choices.md C32), so this path does
    not give the bits the committed results were made with; it is 3-5x quicker per prism view. Other meshes
    render as without it.
    """

    name = "open3d"

    def __init__(self, meshes: list[tuple[np.ndarray, np.ndarray]], cam: CameraConfig, nthreads: int = 1,
                 box: tuple[np.ndarray, np.ndarray] | None = None, convex: bool = False):
        import open3d as o3d

        self._o3d = o3d
        self.cam = cam
        self.nthreads = nthreads  # 1: one core per worker process (the benchmark runs one scene per core)
        self.scene = o3d.t.geometry.RaycastingScene()
        all_meshes = list(meshes)
        self.box = None
        if box is not None:
            import trimesh

            lo, hi = (np.asarray(b, float) for b in box)
            tb = trimesh.creation.box(extents=hi - lo)
            tb.apply_translation((lo + hi) / 2)
            all_meshes.append((np.asarray(tb.vertices), np.asarray(tb.faces)))
            self.box = (lo.astype(np.float32), hi.astype(np.float32))
        for verts, faces in all_meshes:
            self.scene.add_triangles(o3d.core.Tensor(np.ascontiguousarray(verts, np.float32)),
                                     o3d.core.Tensor(np.ascontiguousarray(faces, np.uint32)))
        if meshes:
            v = np.concatenate([np.asarray(m[0], float) for m in meshes])
            lo, hi = v.min(0), v.max(0)
            self._corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                                      for z in (lo[2], hi[2])])
            self._hull = _hull_points(v)
        else:
            self._corners = None
            self._hull = None
        # convex: one closed convex mesh (the training prisms) is hit where its face planes say, without Embree
        self._planes = convex_planes(*meshes[0]) if convex and len(meshes) == 1 and box is not None else None
        if convex:
            self.name = "convex"
        self._dirs = _camera_dirs32(cam)
        # the x factor depends only on the column, the y factor only on the row (float32, as in _dirs)
        self._xs = np.ascontiguousarray(self._dirs[:cam.width, 0])
        self._ys = np.ascontiguousarray(self._dirs[::cam.width, 1])
        self._dmax = float(np.sqrt(1.0 + np.max(self._xs.astype(float) ** 2) + np.max(self._ys.astype(float) ** 2)))

    def _cast(self, origin: np.ndarray, dirs_w: np.ndarray) -> np.ndarray:
        rays = np.empty((len(dirs_w), 6), np.float32)
        rays[:, :3] = origin
        rays[:, 3:] = dirs_w
        return self._cast_rays(rays)

    def _cast_rays(self, rays: np.ndarray) -> np.ndarray:
        """Hit distance (units of the direction) of each (n,6) float32 ray (origin, direction); inf on a miss."""
        hit = self.scene.cast_rays(self._o3d.core.Tensor.from_numpy(rays), nthreads=self.nthreads)
        return hit["t_hit"].numpy()

    def _world_dirs(self, R: np.ndarray, d: np.ndarray) -> np.ndarray:
        out = np.empty_like(d)
        for k in range(3):
            out[:, k] = R[k, 0] * d[:, 0] + R[k, 1] * d[:, 1] + R[k, 2] * d[:, 2]
        return out

    def render_full(self, T_wc: np.ndarray) -> np.ndarray:
        """(H, W) float32 z-depth, every ray cast through Embree (reference path)."""
        R = np.asarray(T_wc[:3, :3], np.float32)
        depth = self._cast(np.asarray(T_wc[:3, 3], np.float32), self._world_dirs(R, self._dirs))
        return clip_depth(depth.reshape(self.cam.height, self.cam.width), self.cam)

    def render(self, T_wc: np.ndarray) -> np.ndarray:
        """(H, W) float32 z-depth for a world-from-camera pose."""
        cam = self.cam
        if self.box is None or self._corners is None:
            return self.render_full(T_wc)
        Tinv = invert(T_wc)
        pc = self._corners @ Tinv[:3, :3].T + Tinv[:3, 3]
        if pc[:, 2].min() <= 1e-3:  # mesh box reaches behind the camera: no bounding rectangle
            return self.render_full(T_wc)
        u = cam.fx * pc[:, 0] / pc[:, 2] + cam.cx
        v = cam.fy * pc[:, 1] / pc[:, 2] + cam.cy
        u0, u1 = max(0, int(np.floor(u.min())) - 1), min(cam.width - 1, int(np.ceil(u.max())) + 1)
        v0, v1 = max(0, int(np.floor(v.min())) - 1), min(cam.height - 1, int(np.ceil(v.max())) + 1)
        R = np.asarray(T_wc[:3, :3], np.float32)
        o = np.asarray(T_wc[:3, 3], np.float32)
        xs, ys = self._xs, self._ys
        # the kernels' clip limits; far at most float32's largest: `d <= far` then also rejects an infinite depth,
        # as clip_depth does
        near, far = np.float32(cam.near), np.float32(min(cam.far, float(np.finfo(np.float32).max)))
        convex = self._planes is not None
        # the convex path compares the polyhedron's hits with the table's unclipped ones; the clipped depth serves
        # unless a table hit can lie nearer than `near`: a hit at distance s lies at z-depth >= s / |d|, with |d|
        # at most the image corners' _dmax, and s >= the camera's distance to the box
        gap = np.linalg.norm(np.maximum(np.maximum(self.box[0] - o, o - self.box[1]), 0.0)) if convex else 0.0
        need_raw = convex and not gap > 1.001 * cam.near * self._dmax
        if table_depth is not None:  # compiled: the box's clipped depth in one pass
            depth = table_depth(xs, ys, R, o, *self.box, near, far)
            raw = table_depth(xs, ys, R, o, *self.box, np.float32(0), np.finfo(np.float32).max) if need_raw else depth
        else:  # world ray directions R (x, y, 1), the products taken once per column and per row
            dw = [((R[k, 0] * xs)[None, :] + (R[k, 1] * ys)[:, None] + R[k, 2]).reshape(-1) for k in range(3)]
            raw = _ray_box_top_first(o, dw, *self.box)
            depth = clip_depth(raw.copy() if need_raw else raw, cam)
            raw = raw if need_raw else depth
        if convex:  # the polyhedron's entry points over the table in the rectangle, nothing cast
            (convex_merge or _convex_merge_np)(depth, raw, xs, ys, R, o, self._planes, u0, u1, v0, v1, near, far)
        elif u0 <= u1 and v0 <= v1:  # the pixels whose rays may meet the meshes, cast through Embree
            idx = self._hull_pixels(Tinv, u0, u1, v0, v1)
            if idx is None:  # no usable hull: every pixel of the rectangle
                idx = (np.arange(v0, v1 + 1)[:, None] * cam.width + np.arange(u0, u1 + 1)).reshape(-1)
            if len(idx) and pixel_rays is not None:  # compiled: the rays, then the clipped hits written back
                t = self._cast_rays(pixel_rays(idx, xs, ys, R, o, cam.width))
                scatter_clipped(depth, idx, t, near, far)
            elif len(idx):
                r, c = np.divmod(idx, cam.width)
                # the same float32 products and sums per pixel as dw above: R[k, 0] * x + R[k, 1] * y + R[k, 2]
                dirs = np.stack([(R[k, 0] * xs[c] + R[k, 1] * ys[r]) + R[k, 2] for k in range(3)], 1)
                depth[idx] = clip_depth(self._cast(o, dirs), cam)
        return depth.reshape(cam.height, cam.width)

    def _hull_pixels(self, Tinv: np.ndarray, u0: int, u1: int, v0: int, v1: int) -> np.ndarray | None:
        """Flat indices of the pixels of rectangle [u0,u1] x [v0,v1] whose rays may meet the meshes: the pixel
        centres within one pixel of the projected convex hull of the mesh vertices (a ray through a pixel
        centre outside that polygon misses the hull, hence every mesh; the margin absorbs rounding). None when
        the hull is unusable (degenerate); then the caller casts the whole rectangle."""
        from scipy.spatial import ConvexHull, QhullError

        cam = self.cam
        pc = self._hull @ Tinv[:3, :3].T + Tinv[:3, 3]
        uv = np.stack([cam.fx * pc[:, 0] / pc[:, 2] + cam.cx, cam.fy * pc[:, 1] / pc[:, 2] + cam.cy], 1)
        try:
            poly = uv[ConvexHull(uv).vertices]
        except QhullError:
            return None
        if polygon_pixels is not None:  # compiled: the same arithmetic as _polygon_pixels
            idx, ok = polygon_pixels(np.ascontiguousarray(poly, float), u0, u1, v0, v1, cam.width)
            return idx if ok else None
        return _polygon_pixels(poly, u0, u1, v0, v1, cam.width)


def _polygon_pixels(poly: np.ndarray, u0: int, u1: int, v0: int, v1: int, width: int) -> np.ndarray | None:
    """Flat indices (row-major, image `width`) of the pixels of rectangle [u0,u1] x [v0,v1] within one pixel of the
    convex polygon poly (n,2, pixel coordinates, in order); None when a row meets no edge (degenerate polygon)."""
    rows = np.arange(v0, v1 + 1, dtype=float)
    lo_y, hi_y = poly[:, 1].min(), poly[:, 1].max()
    y = np.clip(rows, lo_y, hi_y)[:, None]  # rows beyond the polygon take its nearest extent (margin only)
    p, q = poly, np.roll(poly, -1, axis=0)
    dy = q[:, 1] - p[:, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (y - p[:, 1]) / dy
        x = p[:, 0] + t * (q[:, 0] - p[:, 0])
    on = (t >= 0) & (t <= 1) & (dy != 0)
    on_vertex = np.abs(y - p[:, 1]) <= 1e-9  # horizontal edges and extreme vertices
    xs = np.where(on, x, np.nan)
    xv = np.where(on_vertex, p[:, 0], np.nan)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN rows are handled below
        left = np.fmin(np.nanmin(xs, axis=1), np.nanmin(xv, axis=1))
        right = np.fmax(np.nanmax(xs, axis=1), np.nanmax(xv, axis=1))
    if not (np.isfinite(left).all() and np.isfinite(right).all()):
        return None
    # one pixel of margin on every side: neighbouring rows' extents and one column
    left = np.minimum.reduce([left, np.r_[left[:1], left[:-1]], np.r_[left[1:], left[-1:]]]) - 1.0
    right = np.maximum.reduce([right, np.r_[right[:1], right[:-1]], np.r_[right[1:], right[-1:]]]) + 1.0
    cols = np.arange(u0, u1 + 1, dtype=float)
    inside = (cols[None, :] >= left[:, None]) & (cols[None, :] <= right[:, None])
    r, c = np.nonzero(inside)
    return (r + v0) * width + (c + u0)


def convex_planes(verts: np.ndarray, faces: np.ndarray, tol: float = 1e-9) -> np.ndarray | None:
    """(k,4) float64 face planes (unit outward normal n, offset h; inside n.p <= h, coplanar faces once) of a
    closed, consistently oriented convex triangle mesh, or None when the mesh is not one (open, a degenerate
    face, no volume, or a vertex more than tol x its extent outside a face plane; a box whose vertices carry
    float32 rounding fails that test, and the caller then casts through Embree)."""
    v = np.asarray(verts, float)
    f = np.asarray(faces, np.int64)
    if f.ndim != 2 or f.shape[1] != 3 or len(f) < 4:
        return None
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    fwd = {tuple(x) for x in e.tolist()}
    if len(fwd) != len(e) or fwd != {(b, a) for a, b in fwd}:  # every edge once each way: closed, oriented
        return None
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    n = np.cross(b - a, c - a)
    size = float(np.ptp(v, axis=0).max())
    norm = np.linalg.norm(n, axis=1)
    if size <= 0 or norm.min() <= 1e-12 * size * size:
        return None
    n /= norm[:, None]
    volume = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0
    if abs(volume) <= 1e-6 * size ** 3:  # flat (e.g. a two-sided card): its planes bound no solid
        return None
    if volume < 0:  # inward-facing: flip
        n = -n
    h = np.einsum("ij,ij->i", n, a)
    if (v @ n.T - h).max() > tol * size:
        return None
    _, first = np.unique(np.round(np.column_stack([n, h / size]), 9), axis=0, return_index=True)
    return np.column_stack([n, h])[np.sort(first)]


def _convex_merge_np(depth: np.ndarray, raw: np.ndarray, xs, ys, R, o, planes, u0: int, u1: int, v0: int, v1: int,
                     near, far) -> None:
    """avlib.sim.kernels._convex_merge_py in numpy (depth (H*W,) float32 in place; raw (H*W,) the table's
    unclipped hits, inf or NaN on a miss): the same float64 plane arithmetic and clipping, bit for bit."""
    if u0 > u1 or v0 > v1 or len(planes) == 0:
        return
    x = xs[u0:u1 + 1].astype(np.float64)[None, :]
    y = ys[v0:v1 + 1].astype(np.float64)[:, None]
    o0, o1, o2 = (np.float64(q) for q in o)
    Rd = np.asarray(R, np.float64)
    tin = np.full((len(y), x.shape[1]), -np.inf)
    tout = np.full_like(tin, np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        for n0, n1, n2, h in planes:
            a, b, c = ((n0 * Rd[0, col] + n1 * Rd[1, col]) + n2 * Rd[2, col] for col in range(3))
            q = h - ((n0 * o0 + n1 * o1) + n2 * o2)
            nd = a * x + (b * y + c)
            t = q / nd
            tin = np.where((nd < 0) & (t > tin), t, tin)
            par = -np.inf if q < 0 else np.inf  # a ray parallel to the plane: it misses when outside it (q < 0)
            tout = np.where((nd > 0) & (t < tout), t, np.where((nd == 0) | (nd != nd), np.minimum(tout, par), tout))
    t32 = np.where(tin > 0, tin, tout).astype(np.float32)
    block = depth.reshape(len(ys), len(xs))[v0:v1 + 1, u0:u1 + 1]
    upd = (tin <= tout) & (tout > 0) & ~(raw.reshape(len(ys), len(xs))[v0:v1 + 1, u0:u1 + 1] <= t32)
    block[upd] = np.where((t32 >= near) & (t32 <= far), t32, np.float32(np.nan))[upd]


def _hull_points(v: np.ndarray) -> np.ndarray | None:
    """The vertices of the convex hull of points v (n,3) (all of v when qhull cannot build one)."""
    from scipy.spatial import ConvexHull, QhullError

    try:
        return np.asarray(v[ConvexHull(v).vertices], float)
    except QhullError:
        return np.asarray(v, float)


def _ray_box_top_first(o: np.ndarray, dw: list[np.ndarray], lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Ray-box entry distance with a fast path for rays from above entering through the top face."""
    dx, dy, dz = dw
    if o[2] > hi[2]:
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (hi[2] - o[2]) / dz
        x = o[0] + t * dx
        y = o[1] + t * dy
        top = t > 0
        top &= x >= lo[0]
        top &= x <= hi[0]
        top &= y >= lo[1]
        top &= y <= hi[1]
        depth = np.where(top, t, np.float32(np.inf))
        if lo[0] <= o[0] <= hi[0] and lo[1] <= o[1] <= hi[1]:
            rest = np.zeros(0, np.int64)  # straight above the box: only the top face can be hit
        else:
            rest = np.flatnonzero(~top & (dz < 0))  # from above, a ray going up meets nothing
    else:
        depth = np.full(dx.shape, np.inf, np.float32)
        rest = np.arange(dx.shape[0])
    if len(rest):
        d = np.stack([dx[rest], dy[rest], dz[rest]], axis=1)
        depth[rest] = _ray_box(o, d, lo, hi)
    return depth


def _ray_box(o: np.ndarray, d: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Entry distance (units of d) of rays o + t d into an axis-aligned box; inf on a miss (float32)."""
    tmin = np.zeros(len(d), np.float32)
    tmax = np.full(len(d), np.inf, np.float32)
    with np.errstate(divide="ignore", invalid="ignore"):
        for k in range(3):
            inv = 1.0 / d[:, k]
            t1 = (lo[k] - o[k]) * inv
            t2 = (hi[k] - o[k]) * inv
            np.maximum(tmin, np.fmin(t1, t2), out=tmin)
            np.minimum(tmax, np.fmax(t1, t2), out=tmax)
    hit = (tmax >= tmin) & (tmin > 0)
    return np.where(hit, tmin, np.float32(np.inf)).astype(np.float32)


def opengl_projection(cam: CameraConfig, near: float, far: float) -> np.ndarray:
    """OpenGL projection matrix (4x4, row-major) matching the pinhole K with integer pixel centres."""
    W, H = cam.width, cam.height
    P = np.zeros((4, 4))
    P[0, 0] = 2 * cam.fx / W
    P[0, 2] = 1 - 2 * (cam.cx + 0.5) / W
    P[1, 1] = 2 * cam.fy / H
    P[1, 2] = 2 * (cam.cy + 0.5) / H - 1
    P[2, 2] = -(far + near) / (far - near)
    P[2, 3] = -2 * far * near / (far - near)
    P[3, 2] = -1
    return P


class PybulletRenderer:
    """Depth from pybullet's TinyRenderer (CPU rasteriser) of the scene's visual shapes."""

    name = "pybullet"

    def __init__(self, client: int, cam: CameraConfig, near: float = 0.05, far: float = 4.0):
        import pybullet as pb

        self._pb = pb
        self.client = client
        self.cam = cam
        self.near, self.far = near, far
        self._proj = opengl_projection(cam, near, far).T.flatten().tolist()

    def render(self, T_wc: np.ndarray) -> np.ndarray:
        """(H, W) float32 z-depth for a world-from-camera pose."""
        pb = self._pb
        view = np.diag([1.0, -1.0, -1.0, 1.0]) @ invert(T_wc)  # OpenGL eye: x right, y up, looks along -z
        _, _, _, zbuf, _ = pb.getCameraImage(
            self.cam.width, self.cam.height, viewMatrix=view.T.flatten().tolist(), projectionMatrix=self._proj,
            renderer=pb.ER_TINY_RENDERER, flags=pb.ER_NO_SEGMENTATION_MASK, physicsClientId=self.client)
        zbuf = np.asarray(zbuf, np.float64).reshape(self.cam.height, self.cam.width)
        depth = self.far * self.near / (self.far - (self.far - self.near) * zbuf)
        depth[zbuf >= 1.0 - 1e-7] = np.nan
        return clip_depth(depth, self.cam)


@dataclass(frozen=True)
class Placement:
    """Where an object ended up: world-from-mesh (4x4), the stable pose index and yaw (deg) requested."""

    object_pose: np.ndarray
    pose_index: int
    yaw_deg: float




_MESH_LISTS: dict[bytes, tuple[list, list]] = {}
_MESH_LISTS_MAX = 32


def mesh_lists(mesh) -> tuple[list, list]:
    """The mesh's vertices and flat face indices as the Python lists pybullet's shape calls take, made once per
    distinct mesh (content hash). pybullet keeps a reference to every element of the lists it is given, so
    fresh lists per scene grew a worker by ~8 MB per scene (025_mug); the same lists again cost nothing new."""
    import hashlib

    V = np.ascontiguousarray(mesh.vertices, float)
    F = np.ascontiguousarray(mesh.faces).reshape(-1).astype(np.int64)
    key = hashlib.blake2b(V.tobytes() + F.tobytes(), digest_size=16).digest()
    if key not in _MESH_LISTS:
        if len(_MESH_LISTS) >= _MESH_LISTS_MAX:
            _MESH_LISTS.pop(next(iter(_MESH_LISTS)))
        _MESH_LISTS[key] = (V.tolist(), F.tolist())
    return _MESH_LISTS[key]


class Scene(PybulletOwner):
    """One pybullet client (DIRECT) with the table and one object placed, settled and frozen.

    `object_pose` is the world-from-mesh transform after settling (exact: the renderers draw the mesh with it).
    Use as a context manager or call close().
    """

    def __init__(self, obj: ObjectSpec | str, yaw_deg: float = 0.0, pose_index: int = 0,
                 config: AvConfig | None = None, ycb_root: str | Path | None = None):
        import pybullet as pb

        self._pb = pb
        self.config = config or paper()
        self.spec = get_object(obj, ycb_root) if isinstance(obj, str) else obj
        self.pose_index, self.yaw_deg = pose_index, float(yaw_deg)
        if not math.isfinite(self.yaw_deg):
            raise ValueError(f"yaw must be a finite number of degrees, got {yaw_deg}")
        self.mesh = load_mesh(self.spec)
        self.com = centre_of_mass(self.spec, self.mesh)
        self.client = pb.connect(pb.DIRECT)
        self._closed = False
        try:
            self._build()
        except BaseException:
            self.close()
            raise
        self._renderers: dict[str, object] = {}

    # ---- construction -------------------------------------------------------------------------------------
    def _build(self) -> None:
        pb, c, cfg = self._pb, self.client, self.config
        pb.setGravity(0, 0, cfg.sim.gravity, physicsClientId=c)
        pb.setPhysicsEngineParameter(fixedTimeStep=1.0 / 240.0, physicsClientId=c)
        tc = np.asarray(cfg.table.centre, float)
        half = np.asarray(cfg.table.size, float) / 2
        self.table_centre = tc
        self.table_half_extents = half
        table_pos = tc - np.array([0.0, 0.0, half[2]])
        col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half.tolist(), physicsClientId=c)
        vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=half.tolist(), rgbaColor=[0.07, 0.53, 0.0, 1],
                                   physicsClientId=c)
        self.table_id = pb.createMultiBody(0, col, vis, table_pos.tolist(), physicsClientId=c)
        pb.changeDynamics(self.table_id, -1, lateralFriction=cfg.sim.friction, physicsClientId=c)

        spec, com = self.spec, self.com
        verts, indices = mesh_lists(self.mesh)
        if spec.part_paths:
            n = len(spec.part_paths)  # convex parts: pybullet uses each OBJ's convex hull, exact here
            col = pb.createCollisionShapeArray(
                [pb.GEOM_MESH] * n, fileNames=[str(p) for p in spec.part_paths], meshScales=[[1, 1, 1]] * n,
                collisionFramePositions=[(-com).tolist()] * n, physicsClientId=c)
        else:  # dynamic mesh bodies collide with the convex hull of the vertices
            col = pb.createCollisionShape(pb.GEOM_MESH, vertices=verts,
                                          collisionFramePosition=(-com).tolist(), physicsClientId=c)
        vis = pb.createVisualShape(pb.GEOM_MESH, vertices=verts, indices=indices,
                                   visualFramePosition=(-com).tolist(), rgbaColor=[1, 0, 0, 1], physicsClientId=c)
        if col < 0 or vis < 0:
            raise ObjectError(f"pybullet could not build a shape from {spec.mesh_path}; the mesh may be corrupt")
        pose = spec.pose(self.pose_index)
        R = euler_zyx(math.radians(self.yaw_deg), pose.pitch, pose.roll)
        # drop the object so that its lowest vertex is 2 mm above the table, COM over the table centre
        verts_w = (np.asarray(self.mesh.vertices) - com) @ R.T
        start = np.array([tc[0], tc[1], tc[2] + 0.002 - verts_w[:, 2].min()])
        quat = _quat_from_matrix(R)
        self.object_id = pb.createMultiBody(spec.mass, col, vis, start.tolist(), quat,
                                            physicsClientId=c)
        pb.changeDynamics(self.object_id, -1, lateralFriction=cfg.sim.friction, spinningFriction=0.001,
                          rollingFriction=0.0005, physicsClientId=c)
        self._settle(start)

    def _settle(self, start: np.ndarray) -> None:
        pb, c = self._pb, self.client
        still = 0
        for i in range(self.config.sim.settle_steps * 4):
            pb.stepSimulation(physicsClientId=c)
            lin, ang = pb.getBaseVelocity(self.object_id, physicsClientId=c)
            if i >= 60 and np.linalg.norm(lin) < 2e-3 and np.linalg.norm(ang) < 2e-2:
                still += 1
                if still >= 30 and i >= self.config.sim.settle_steps // 4:
                    break
            else:
                still = 0
        pos, quat = pb.getBasePositionAndOrientation(self.object_id, physicsClientId=c)
        # freeze: mass 0 makes the body static; nothing moves again
        pb.changeDynamics(self.object_id, -1, mass=0, physicsClientId=c)
        T_wb = np.eye(4)
        T_wb[:3, :3] = np.asarray(pb.getMatrixFromQuaternion(quat)).reshape(3, 3)
        T_wb[:3, 3] = pos
        T_bm = np.eye(4)
        T_bm[:3, 3] = -self.com
        self.object_pose = T_wb @ T_bm
        verts = self.object_vertices_world()
        tz = self.table_centre[2]
        if np.linalg.norm(np.asarray(pos[:2]) - start[:2]) > 0.10 or verts[:, 2].min() < tz - 0.01:
            raise SettleError(f"{self.spec.id} (pose {self.pose_index}, yaw {self.yaw_deg}) did not come to rest "
                              f"on the table (COM moved to {np.round(pos, 3).tolist()}); try another stable pose")

    # ---- queries ------------------------------------------------------------------------------------------
    def object_vertices_world(self) -> np.ndarray:
        """Mesh vertices in the world frame (m)."""
        T = self.object_pose
        return np.asarray(self.mesh.vertices) @ T[:3, :3].T + T[:3, 3]

    def table_mesh_world(self) -> tuple[np.ndarray, np.ndarray]:
        """(vertices, faces) of the table box in the world frame."""
        import trimesh

        box = trimesh.creation.box(extents=2 * self.table_half_extents)
        box.apply_translation(self.table_centre - np.array([0, 0, self.table_half_extents[2]]))
        return np.asarray(box.vertices), np.asarray(box.faces)

    def renderer(self, name: str | None = None):
        """The named renderer ("open3d", "convex" or "pybullet"), built once per scene."""
        name = name or self.config.sim.renderer
        if name not in self._renderers:
            cam = self.config.camera
            if name in ("open3d", "convex"):
                top = self.table_centre
                box = (top - np.array([*self.table_half_extents[:2], 2 * self.table_half_extents[2]]),
                       top + np.array([*self.table_half_extents[:2], 0.0]))
                self._renderers[name] = Open3DRenderer(
                    [(self.object_vertices_world(), np.asarray(self.mesh.faces))], cam, box=box,
                    convex=name == "convex")
            elif name == "pybullet":
                self._renderers[name] = PybulletRenderer(self.client, cam)
            else:
                raise ValueError(f"unknown renderer {name!r}; use 'open3d' (fast), 'convex' (open3d, convex meshes "
                                 "without Embree) or 'pybullet' (TinyRenderer)")
        return self._renderers[name]

    def render(self, vp: Viewpoint, renderer: str | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Depth image (H, W) in m and the world-from-camera pose for a valid viewpoint.

        With noise models configured (config.noise.models) the depth is corrupted reproducibly: the noise
        generator is seeded from (noise seed, object yaw, viewpoint), so a view rendered twice is identical.
        """
        check_valid(vp, self.config.viewsphere)
        T = camera_pose(vp, self.config.viewsphere)
        depth = self.renderer(renderer).render(T)
        ncfg = self.config.noise
        if ncfg.models and any(m != "none" for m in ncfg.models):
            from avlib.sim.noise import apply_noise

            az, pol = vp.key(4)
            rng = np.random.default_rng([ncfg.seed, int(round(self.yaw_deg * 1e4)) % (2**32),
                                         int(az * 1e4), int(pol * 1e4)])
            depth = clip_depth(apply_noise(depth, self.config.camera.K, ncfg, rng), self.config.camera)
        return depth, T



def _quat_from_matrix(R: np.ndarray) -> list[float]:
    """(x, y, z, w) quaternion of a rotation matrix."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(R).as_quat().tolist()


def first_settled_scene(obj: ObjectSpec | str, yaw_deg: float = 0.0, config: AvConfig | None = None,
                        ycb_root: str | Path | None = None) -> Scene:
    """The Scene of `obj` at `yaw_deg` in the first of its listed poses that settles (a novel object's scanned
    pose may fall over; its next poses are resting poses, avlib.sim.objects.novel_poses). Raises SettleError
    naming every pose tried when none settles."""
    spec = get_object(obj, ycb_root) if isinstance(obj, str) else obj
    errors = []
    for k in range(len(spec.poses)):
        try:
            return Scene(spec, yaw_deg=yaw_deg, pose_index=k, config=config)
        except SettleError as exc:
            errors.append(str(exc))
    raise SettleError(f"no listed pose of {spec.id} settles at yaw {yaw_deg}: " + "; ".join(errors))
