"""Visibility of unexplored points from a candidate camera (3-D heuristic and information gain,
docs/method.md M4.5): ray casting against a local surface instead of the original's image patches.

World frame, metres. A `VisibilityModel` is built once per decision from the fused state and answers
"which of these unexplored points would a camera at C see?" for any number of candidate cameras:

* Stage 1, the object surface: every object point carries a square patch (side `patch` voxels, default
  2 v = 1.5 cm) in its tangent plane (k = 10 covariance normal); the overlapping patches form a closed local
  surface about 1 v wider than the points at the silhouette. A point P is object-clear iff the segment from
  P to the camera centre meets no patch (Embree any-hit query; one open3d RaycastingScene per decision).
  The original collected the object points whose tangent disc (radius 2.5 v) that segment meets and called
  P occluded iff the convex hull of their projections covers >= 33 % of a disc of radius 1.1 v around P's
  projection. Against a literal restatement of that rule (`image_patch_visible`) a 2 v patch balances the
  two kinds of disagreement (smaller patches leak between points, larger ones widen the silhouette).
* Stage 2, mutual occlusion, as the original: the occupied voxels (unexplored or object points, the full
  unexplored set) in front of P - within 2.5 v along the line of sight, 2 v across it and < 75 deg off it -
  hide P iff they surround its line of sight (>= 3 of them and no angular gap >= 180 deg around it). The
  original measured this as their projected hull covering >= 50 % of P's disc. So only the camera-facing
  boundary layer of the unexplored volume counts, at any viewing angle below grazing. (A ray traversal of
  the same slab through whole voxels would hide every boundary face seen more than 45 deg off its normal,
  3-70 times fewer points than the original counts; that is why stage 2 is not a ray cast.)

A point counts only if it projects inside the candidate's image (`in_image`, the occlusion update's own test):
the update keeps points outside a view's image, so crediting them (the original's rule, which deleted such
points; `credit_outside_image=True` in the policies) makes the heuristics chase points no move can free.
`zbuffer_visible` is a plain image-based reference for stage 1 (z-buffer of splatted object points) and
`image_patch_visible` restates the original's two image tests; both are slow and exist for validation.
"""
from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from avlib.config import CameraConfig
from avlib.geometry import column_bounds, in_bounds, invert

# shared with grasp synthesis: k-NN covariance normals (3.1) and calcTfFromNormal frames
from avlib.perception.normals import kdtree, normals_and_curvature, tangent_frames
from avlib.perception.state import image_pixels


def estimate_normals(points: np.ndarray, k: int = 10) -> np.ndarray:
    """Unoriented unit normals from the covariance of each point's k nearest neighbours (itself included).

    The sign does not matter to the heuristics (boxes and patches are symmetric about the surface)."""
    return normals_and_curvature(np.asarray(points, float).reshape(-1, 3), k=k)[0]


def round_half_up(x):
    """C++ std::round for non-negative values (numpy's rint rounds halves to even)."""
    return np.floor(np.asarray(x, float) + 0.5)


def sample_stride(n: int, target: int) -> int:
    """The original's subsampling stride max(1, round(n / target)) (halves round up, as C++ round)."""
    return max(1, int(round_half_up(n / target)))


# ---------------------------------------------------------------------------------------------------------
# 4.5.1 useful unexplored points


def useful_unexplored(object_points: np.ndarray, normals: np.ndarray, unexplored: np.ndarray,
                      table_height: float, half_extents: tuple[float, float, float] = (0.08, 0.015, 0.015),
                      table_margin: float = 0.01, segments: int = 6) -> np.ndarray:
    """Boolean mask over `unexplored`: inside at least one object point's box and z >= table + margin.

    The box of object point p has its frame from `tangent_frames` (x = normal, y = unit(n x z), z = x cross y)
    and extents x in [-hx, hx], y in [-hy, hy], z in [-hz, hz] (default 2 x 8 cm gripper width, 3 x 3 cm).
    Exact box tests on candidates from ball queries: each box is covered by `segments` balls centred along its
    axis; balls are processed centre-first and points already inside a box leave the candidate set.
    """
    U = np.asarray(unexplored, float).reshape(-1, 3)
    P = np.asarray(object_points, float).reshape(-1, 3)
    mask = np.zeros(len(U), bool)
    if len(U) == 0 or len(P) == 0:
        return mask
    hx, hy, hz = (float(h) for h in half_extents)
    reach = math.sqrt(hx * hx + hy * hy + hz * hz)
    lo, hi = column_bounds(P)
    cand = np.flatnonzero((U[:, 2] >= table_height + table_margin) & in_bounds(U, lo - reach, hi + reach))
    if len(cand) == 0:
        return mask
    N = np.asarray(normals, float).reshape(-1, 3)
    e1, e2 = tangent_frames(N)
    seg = hx / segments
    radius = math.sqrt(seg * seg + hy * hy + hz * hz) * (1 + 1e-9) + 1e-12
    t = -hx + seg * (2 * np.arange(segments) + 1)  # ball centres along the normal
    Uc = U[cand]
    cols = [np.ascontiguousarray(Uc[:, a]) for a in range(3)]
    # per axis (e1, e2, n): the frame components and p . axis, so that (u - p) . axis needs 1-D gathers only
    tests = [([np.ascontiguousarray(E[:, a]) for a in range(3)], np.einsum("ij,ij->i", P, E), lim)
             for E, lim in ((e1, hy), (e2, hz), (N, hx))]
    inside = np.zeros(len(Uc), bool)
    rest = np.arange(len(Uc))
    for s in np.argsort(np.abs(t), kind="stable"):
        if len(rest) == 0:
            break
        pairs = kdtree(P + t[s] * N).sparse_distance_matrix(kdtree(Uc[rest]), radius, output_type="ndarray")
        if len(pairs) == 0:
            continue
        i = pairs["i"].astype(np.intp)
        j = rest[pairs["j"].astype(np.intp)]
        ok = np.ones(len(i), bool)
        n_axes = 3 if abs(t[s]) + radius > hx else 2  # balls inside the box's length need no axial test
        for (E, c, lim) in tests[:n_axes]:
            ok &= np.abs(cols[0][j] * E[0][i] + cols[1][j] * E[1][i] + cols[2][j] * E[2][i] - c[i]) <= lim
        inside[j[ok]] = True
        rest = rest[~inside[rest]]
    mask[cand[inside]] = True
    return mask


# ---------------------------------------------------------------------------------------------------------
# 4.5.2 visibility


# stage-2 neighbourhood (4.5.2): in front of P within SLAB_ALONG voxels along the line of sight, SLAB_ACROSS
# voxels across it and less than SLAB_MAX_ANGLE off it
SLAB_ALONG, SLAB_ACROSS, SLAB_MAX_ANGLE_DEG = 2.5, 2.0, 75.0
_GAP_BINS = 32  # angular bins of the "surrounded" test (11.25 deg each)


def _stencil() -> np.ndarray:
    """Integer voxel offsets that can satisfy the stage-2 conditions (|o| <= sqrt(along^2 + across^2))."""
    r = math.sqrt(SLAB_ALONG ** 2 + SLAB_ACROSS ** 2)
    g = np.arange(-math.ceil(r), math.ceil(r) + 1)
    o = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    n2 = (o ** 2).sum(1)
    return o[(n2 > 0) & (n2 <= r * r + 1e-9)]


_STENCIL = _stencil()
_STENCIL_F = _STENCIL.astype(np.float32)
_STENCIL_NORM = np.sqrt((_STENCIL_F ** 2).sum(1))


def _rotl32(x: np.ndarray, k: int) -> np.ndarray:
    return (x << np.uint32(k)) | (x >> np.uint32(32 - k))


class _Occupancy:
    """Voxels of edge v centred on the unexplored lattice points (anchor = one lattice point), padded by the
    stencil radius so that stencil look-ups around grid points need no bounds check."""

    def __init__(self, points: np.ndarray, anchor: np.ndarray, v: float):
        self.anchor, self.v = np.asarray(anchor, float), float(v)
        self.pad = int(np.abs(_STENCIL).max())
        idx = self.index(points)
        lo = idx.min(0) if len(idx) else np.zeros(3, np.int64)
        hi = idx.max(0) if len(idx) else np.zeros(3, np.int64)
        self.lo = lo - self.pad
        shape = tuple(int(x) for x in hi - lo + 1 + 2 * self.pad)
        if np.prod(shape, dtype=np.float64) > 64e6:
            raise ValueError(f"occupancy grid {shape} too large: are the points in metres and the voxel "
                             f"({v} m) right?")
        self.grid = np.zeros(shape, bool)
        k = idx - self.lo
        self.grid[k[:, 0], k[:, 1], k[:, 2]] = True
        self.flat = self.grid.ravel()
        self.strides = np.array([shape[1] * shape[2], shape[2], 1], np.int64)
        self.offsets = _STENCIL @ self.strides

    def index(self, points: np.ndarray) -> np.ndarray:
        return np.floor((np.asarray(points, float).reshape(-1, 3) - self.anchor) / self.v + 0.5).astype(np.int64)

    def neighbours(self, points: np.ndarray) -> np.ndarray:
        """(n, len(_STENCIL)) bool: which stencil voxels around each point's voxel are occupied."""
        k = self.index(points) - self.lo
        out = np.zeros((len(k), len(_STENCIL)), bool)
        inner = np.all((k >= self.pad) & (k < np.array(self.grid.shape) - self.pad), axis=1)
        if inner.any():
            out[inner] = self.flat[(k[inner] @ self.strides)[:, None] + self.offsets[None, :]]
        for r in np.flatnonzero(~inner):  # points away from the grid: bounds-checked
            c = k[r] + _STENCIL
            ok = np.all((c >= 0) & (c < self.grid.shape), axis=1)
            out[r, ok] = self.grid[c[ok, 0], c[ok, 1], c[ok, 2]]
        return out


def _stencil_bits(dirs: np.ndarray) -> np.ndarray:
    """(n, len(_STENCIL)) uint32: for lines of sight along unit `dirs`, the angular bin bit of each stencil
    offset that lies in the stage-2 neighbourhood (0 for offsets outside it)."""
    d = np.asarray(dirs, float).reshape(-1, 3)
    e1, e2 = tangent_frames(d)
    along = d.astype(np.float32) @ _STENCIL_F.T
    cos_max = np.float32(math.cos(math.radians(SLAB_MAX_ANGLE_DEG)))
    inside = ((along <= SLAB_ALONG) & (along > cos_max * _STENCIL_NORM)
              & (_STENCIL_NORM ** 2 - along ** 2 <= SLAB_ACROSS ** 2))
    theta = np.arctan2(e2.astype(np.float32) @ _STENCIL_F.T, e1.astype(np.float32) @ _STENCIL_F.T)
    b = ((theta + np.float32(math.pi)) * np.float32(_GAP_BINS / (2 * math.pi))).astype(np.uint32) & (_GAP_BINS - 1)
    return np.where(inside, np.uint32(1) << b, np.uint32(0)).astype(np.uint32)


_CUBE_RES = 32  # lines of sight are quantised to a cube map of 6 x 32 x 32 directions (<= ~2 deg off)


def _cube_index(d: np.ndarray) -> np.ndarray:
    a = np.argmax(np.abs(d), axis=1)
    rows = np.arange(len(d))
    m = d[rows, a]
    uv = np.stack([d[rows, (a + 1) % 3], d[rows, (a + 2) % 3]], 1) / np.abs(m)[:, None]
    iuv = np.clip(np.floor((uv + 1) * 0.5 * _CUBE_RES).astype(np.int64), 0, _CUBE_RES - 1)
    return ((2 * a + (m > 0)) * _CUBE_RES + iuv[:, 0]) * _CUBE_RES + iuv[:, 1]


@lru_cache(maxsize=1)
def _bits_table() -> np.ndarray:
    """Stencil bits of every cube-map direction (6 R^2 x len(_STENCIL) uint32, built once per process)."""
    R = _CUBE_RES
    c = -1 + (np.arange(R) + 0.5) * 2 / R
    dirs = np.empty((6, R, R, 3))
    for face in range(6):
        a, sign = face // 2, (1.0 if face % 2 else -1.0)
        dirs[face, :, :, a] = sign
        dirs[face, :, :, (a + 1) % 3] = c[:, None]
        dirs[face, :, :, (a + 2) % 3] = c[None, :]
    dirs = dirs.reshape(-1, 3)
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    return _stencil_bits(dirs)


def _hidden_by(bits: np.ndarray) -> np.ndarray:
    """Rows of occupied-neighbour bits -> surrounded: >= 3 neighbours and no run of >= 16 free bins."""
    occupied_bins = np.bitwise_or.reduce(bits, axis=1)
    free = ~occupied_bins.astype(np.uint32)
    run = free & _rotl32(free, 1)  # bit i set iff bins i, i+1 are free; doubled up to 16 consecutive bins
    run &= _rotl32(run, 2)
    run &= _rotl32(run, 4)
    run &= _rotl32(run, 8)
    return (run == 0) & (np.count_nonzero(bits, axis=1) >= 3)


def surrounded(neighbours: np.ndarray, points: np.ndarray, camera: np.ndarray, exact: bool = False) -> np.ndarray:
    """Stage 2: True where the occupied stencil voxels in front of the point (within 2.5 v along the line of
    sight, 2 v across it, < 75 deg off it) surround the line of sight: at least 3 of them, and no angular gap
    of 180 deg or more between their directions across it (32 bins of 11.25 deg). The original measured the
    same thing as the area of their projected convex hull inside a disc around the point's projection
    (>= 50 % hidden), which is about "the projection lies inside the hull".

    Lines of sight are quantised to a 6 x 32 x 32 cube map (a precomputed table) unless `exact`."""
    if len(points) == 0:
        return np.zeros(0, bool)
    r = np.asarray(camera, float) - np.asarray(points, float)
    r /= np.maximum(np.linalg.norm(r, axis=1, keepdims=True), 1e-12)
    geo = _stencil_bits(r) if exact else _bits_table()[_cube_index(r)]
    return _hidden_by(np.where(neighbours, geo, np.uint32(0)))


class VisibilityModel:
    """Stage-1 object-surface patches (one RaycastingScene) + stage-2 voxel neighbourhoods, built once per
    decision.

    object_points (N,3), normals (N,3) (unoriented is fine), unexplored (M,3) = the FULL unexplored set
    (mutual occlusion uses all of it, including the layers below the table); voxel = lattice spacing;
    patch = side of each object point's square patch in voxels (0: no stage 1); mutual = run stage 2.
    """

    def __init__(self, object_points: np.ndarray, normals: np.ndarray, unexplored: np.ndarray, voxel: float,
                 patch: float = 2.0, mutual: bool = True, nthreads: int = 1):
        import open3d as o3d

        self._o3d = o3d
        self.voxel, self.nthreads = float(voxel), nthreads
        P = np.asarray(object_points, float).reshape(-1, 3)
        U = np.asarray(unexplored, float).reshape(-1, 3)
        self.scene = None
        if len(P) and patch > 0:
            e1, e2 = tangent_frames(np.asarray(normals, float).reshape(-1, 3))
            h = 0.5 * patch * voxel
            corners = np.stack([P + h * (a * e1 + b * e2) for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))], 1)
            base = 4 * np.arange(len(P), dtype=np.uint32)[:, None]
            tris = np.concatenate([base + np.array([0, 1, 2], np.uint32), base + np.array([0, 2, 3], np.uint32)])
            self.scene = o3d.t.geometry.RaycastingScene()
            self.scene.add_triangles(o3d.core.Tensor(np.ascontiguousarray(corners.reshape(-1, 3), np.float32)),
                                     o3d.core.Tensor(np.ascontiguousarray(tris, np.uint32)))
        anchor = U[0] if len(U) else (P[0] if len(P) else np.zeros(3))
        self.occupancy = _Occupancy(np.concatenate([U, P]), anchor, voxel) if mutual else None
        self._cache: tuple[np.ndarray, np.ndarray] | None = None

    def object_clear(self, points: np.ndarray, camera: np.ndarray) -> np.ndarray:
        """Stage 1: True where the segment from the point to the camera centre meets no object patch."""
        pts = np.asarray(points, float).reshape(-1, 3)
        if self.scene is None or len(pts) == 0:
            return np.ones(len(pts), bool)
        rays = np.empty((len(pts), 6), np.float32)
        rays[:, :3] = pts
        rays[:, 3:] = np.asarray(camera, float) - pts  # unnormalised: t = 1 at the camera
        occ = self.scene.test_occlusions(self._o3d.core.Tensor.from_numpy(rays), tnear=0.0, tfar=1.0,
                                         nthreads=self.nthreads)
        return ~occ.numpy().astype(bool)

    def neighbours(self, points: np.ndarray) -> np.ndarray:
        """Occupied stencil voxels around each point (cached for the last array passed: the samples)."""
        if self._cache is not None and self._cache[0] is points:
            return self._cache[1]
        nb = self.occupancy.neighbours(points)
        self._cache = (points, nb)
        return nb

    def boundary(self, points: np.ndarray, camera: np.ndarray) -> np.ndarray:
        """Stage 2: True where the point's own unexplored neighbourhood does not surround its line of sight."""
        pts = np.asarray(points, float).reshape(-1, 3)
        if self.occupancy is None or len(pts) == 0:
            return np.ones(len(pts), bool)
        return ~surrounded(self.neighbours(points), pts, camera)

    def visible(self, points: np.ndarray, camera: np.ndarray, frustum: tuple[np.ndarray, CameraConfig] | None = None
                ) -> np.ndarray:
        """Stage 1 and stage 2 (and, if `frustum` = (world-from-camera pose, camera) is given, inside the image)."""
        pts = np.asarray(points, float).reshape(-1, 3)
        vis = self.object_clear(pts, camera)
        if frustum is not None:
            vis &= in_image(pts, *frustum)
        if self.occupancy is not None and vis.any():
            idx = np.flatnonzero(vis)
            nb = self.neighbours(points)
            vis[idx] = ~surrounded(nb[idx], pts[idx], camera)
        return vis


def in_image(points: np.ndarray, T_wc: np.ndarray, cam: CameraConfig) -> np.ndarray:
    """True where the point projects inside the image: the occlusion update's own test
    (`avlib.perception.state.image_pixels`), so a prediction never credits a point the update cannot free."""
    return image_pixels(points, T_wc, cam)[3]


def zbuffer_visible(points: np.ndarray, object_points: np.ndarray, T_wc: np.ndarray, cam: CameraConfig,
                    half_size: float) -> np.ndarray:
    """Image-based reference for stage 1: splat every object point as a camera-facing square of half-size
    `half_size` m into a z-buffer (nearest depth per pixel); a point is visible iff its pixel is empty or
    nearer than the z-buffer there. Points outside the image count as visible (no frustum test)."""
    Tcw = invert(T_wc)
    O = np.asarray(object_points, float).reshape(-1, 3) @ Tcw[:3, :3].T + Tcw[:3, 3]
    Q = np.asarray(points, float).reshape(-1, 3) @ Tcw[:3, :3].T + Tcw[:3, 3]
    zbuf = np.full((cam.height, cam.width), np.inf)
    for X, Y, Z in O[O[:, 2] > 1e-9]:
        u0, u1 = cam.fx * (X - half_size) / Z + cam.cx, cam.fx * (X + half_size) / Z + cam.cx
        v0, v1 = cam.fy * (Y - half_size) / Z + cam.cy, cam.fy * (Y + half_size) / Z + cam.cy
        cu0, cu1 = max(0, int(math.ceil(u0))), min(cam.width - 1, int(math.floor(u1)))
        cv0, cv1 = max(0, int(math.ceil(v0))), min(cam.height - 1, int(math.floor(v1)))
        if cu0 <= cu1 and cv0 <= cv1:
            np.minimum(zbuf[cv0:cv1 + 1, cu0:cu1 + 1], Z, out=zbuf[cv0:cv1 + 1, cu0:cu1 + 1])
    vis = np.ones(len(Q), bool)
    Z = Q[:, 2]
    ok = Z > 1e-9
    u = np.full(len(Q), -1)
    v = np.full(len(Q), -1)
    u[ok] = round_half_up(cam.fx * Q[ok, 0] / Z[ok] + cam.cx).astype(int)
    v[ok] = round_half_up(cam.fy * Q[ok, 1] / Z[ok] + cam.cy).astype(int)
    inside = ok & (u >= 0) & (u < cam.width) & (v >= 0) & (v < cam.height)
    vis[inside] = zbuf[v[inside], u[inside]] >= Z[inside]
    return vis


# ---------------------------------------------------------------------------------------------------------
# the original's image-patch tests, restated from docs/method.md M4.5 (slow; for validation only)


def _beam_frames(P: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """calcTfFromNormal of -P (camera frame): x from P towards the camera, y = unit(x cross z), z = x cross y."""
    x = -P / np.linalg.norm(P, axis=1, keepdims=True)
    y, z = tangent_frames(x)
    return x, y, z


def _patch_area(offsets: np.ndarray, r_m: int, size: int = 149) -> float:
    """Area of (filled convex hull of the centre + offsets) AND (disc of radius r_m) in a size x size image
    centred at (75, 75): pixel count minus half the boundary pixels (what an external contour's m00 measures)."""
    from scipy.spatial import ConvexHull, QhullError

    c = size // 2 + 1 if size == 149 else size // 2
    pts = np.vstack([[c, c], offsets + c])
    pts = pts[(pts >= 0).all(1) & (pts < size + 1).all(1)]
    if len(pts) <= 3:
        return 0.0
    try:
        hull = ConvexHull(pts)
    except QhullError:  # collinear: a line has no area
        return 0.0
    yy, xx = np.mgrid[0:size, 0:size]
    g = np.stack([xx.ravel(), yy.ravel()], 1).astype(float)
    eq = hull.equations  # a x + b y + c <= 0 inside
    inside = (g @ eq[:, :2].T + eq[:, 2] <= 0.5 * np.linalg.norm(eq[:, :2], axis=1)).all(1)
    inside &= ((g - c) ** 2).sum(1) <= r_m * r_m
    m = inside.reshape(size, size)
    if not m.any():
        return 0.0
    inner = m[1:-1, 1:-1] & m[:-2, 1:-1] & m[2:, 1:-1] & m[1:-1, :-2] & m[1:-1, 2:]
    boundary = m.sum() - inner.sum()
    return float(m.sum() - 0.5 * boundary)


def image_patch_visible(points: np.ndarray, object_points: np.ndarray, unexplored: np.ndarray, T_wc: np.ndarray,
                        cam: CameraConfig, voxel: float = 0.0075, k_normals: int = 10,
                        stages: tuple[int, ...] = (1, 2)) -> np.ndarray:
    """Visibility of `points` from the camera T_wc by the original's two image-patch tests (4.5.2), restated
    from the specification: stage 1 (object occluders whose tangent disc of radius 2.5 v the line of sight
    meets; occluded iff their projected hull covers >= 33 % of the 1.1 v disc around the point) and stage 2
    (unexplored/object neighbours in the 2.5 v slab in front; hidden iff they cover >= 50 %). Slow (Python
    loop over points); used to check `VisibilityModel` against the original's rule. `stages` selects the tests."""
    v = float(voxel)
    Tcw = invert(T_wc)
    tf = lambda a: np.asarray(a, float).reshape(-1, 3) @ Tcw[:3, :3].T + Tcw[:3, 3]  # noqa: E731
    S, O, U = tf(points), tf(object_points), tf(unexplored)
    nO = estimate_normals(O, k_normals) if len(O) else np.zeros((0, 3))
    OU = np.vstack([U, O])
    bx, by, bz = _beam_frames(S) if len(S) else (np.zeros((0, 3)),) * 3
    out = np.zeros(len(S), bool)
    proj = lambda Q: np.stack([cam.fx * Q[:, 0] / Q[:, 2] + cam.cx, cam.fy * Q[:, 1] / Q[:, 2] + cam.cy], 1)  # noqa
    for k, P in enumerate(S):
        if P[2] <= 1e-9:
            continue
        cP = proj(P[None])[0]
        r_m = int(round_half_up(2 * cam.fx * 1.1 * v / P[2]))
        full = np.pi * (r_m - 0.5) ** 2
        # stage 1
        d = O - P
        lx, ly, lz = d @ bx[k], d @ by[k], d @ bz[k]
        sel = (lx >= -0.01) & (lx <= np.linalg.norm(P)) & (np.abs(ly) <= 2.5 * v) & (np.abs(lz) <= 2.5 * v)
        Q, nQ = O[sel], nO[sel]
        if len(Q):
            den = nQ @ (-P)
            with np.errstate(divide="ignore", invalid="ignore"):
                t = np.where(np.abs(den) > 1e-12, np.einsum("ij,ij->i", nQ, Q - P) / den, 999.0)
            hit = P + t[:, None] * (-P)
            occ = (t > 0) & (np.linalg.norm(hit - Q, axis=1) <= 2.5 * v)
            Q = Q[occ]
        if 1 in stages and len(Q) and _patch_area(2 * (proj(Q) - cP), r_m) >= 0.33 * full + 1:
            continue
        # stage 2
        d = OU - P
        lx, ly, lz = d @ bx[k], d @ by[k], d @ bz[k]
        sel = (lx >= -0.01) & (lx <= 2.5 * v) & (np.abs(ly) <= 2.5 * v) & (np.abs(lz) <= 2.5 * v)
        Q = OU[sel]
        dq = Q - P
        dist = np.linalg.norm(dq, axis=1)
        cam_dir = -P / np.linalg.norm(P)
        with np.errstate(divide="ignore", invalid="ignore"):
            cosg = np.where(dist > 0, dq @ cam_dir / dist, 1.0)
        sing = np.sqrt(np.maximum(0.0, 1 - cosg ** 2))
        cnt = (dist * cosg <= 2 * v * math.sqrt(2)) & (dist * sing <= 2 * v) & (cosg > math.cos(math.radians(75)))
        Q = Q[cnt & (dist > 0)]
        if 2 in stages and len(Q) and _patch_area(2 * (proj(Q) - cP), r_m) >= 0.5 * full + 1:
            continue
        out[k] = True
    return out
