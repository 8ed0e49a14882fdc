"""Geometry helpers of the antipodal grasp synthesiser (original_system.md 3.1, 3.3, 3.6, 3.7).

Everything is in metres, world frame (z up, robot base at the origin) unless a name says otherwise.
Nothing here knows about candidates or sorting; `avlib.grasp` builds on these functions.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Sequence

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


@dataclass(frozen=True)
class PatchParams:
    half_thickness: float = 0.005  # box half extent along the normal
    half_size: float = 0.030  # box half extent in the tangent plane
    disc_radius: float = 0.018  # int(13 sqrt 2) px at 1 mm/px
    min_radius: float = 0.026 / 1.9  # inscribed-circle radius needed (13.68 mm)
    sectors: int = 64  # angular sectors of the hull summary (5.6 deg)


def _segment_distance(ay, az, by, bz) -> np.ndarray:
    """Distance from the origin to the segments a-b (arrays of any common shape)."""
    dy, dz = by - ay, bz - az
    L2 = dy * dy + dz * dz
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.clip(np.where(L2 > 0, -(ay * dy + az * dz) / L2, 0.0), 0.0, 1.0)
    return np.hypot(ay + t * dy, az + t * dz)


def _segments(row: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """For items sorted by row: cyclic (prev, next) within each row, segment starts, and each item's segment."""
    n = len(row)
    starts = np.flatnonzero(np.r_[True, row[1:] != row[:-1]]) if n else np.zeros(0, np.int64)
    counts = np.diff(np.r_[starts, n])
    seg = np.repeat(np.arange(len(starts)), counts)
    pos = np.arange(n)
    first = starts[seg]
    last = first + counts[seg] - 1
    return np.where(pos == first, last, pos - 1), np.where(pos == last, first, pos + 1), starts, seg


def _pad_rows(seg: np.ndarray, n_rows: int, *cols: np.ndarray, fill: float = 0.0) -> list[np.ndarray]:
    """Scatter ragged columns (items sorted by segment id) into (n_rows, max_count) arrays (+ a validity mask)."""
    counts = np.bincount(seg, minlength=n_rows)
    H = int(counts.max()) if len(counts) else 0
    starts = np.r_[0, np.cumsum(counts)[:-1]]
    col = np.arange(len(seg)) - starts[seg]
    out = []
    for c in cols:
        a = np.full((n_rows, max(H, 1)), fill)
        a[seg, col] = c
        out.append(a)
    m = np.zeros((n_rows, max(H, 1)), bool)
    m[seg, col] = True
    return out + [m]


def _disc_meets_eroded(off: np.ndarray, ny: np.ndarray, nz: np.ndarray, rel: np.ndarray, r: float,
                       s: float) -> np.ndarray:
    """Per row: is there a c with |c| <= s and off_k - n_k . c >= r for every edge k with rel[k]?

    Exact: the point of the eroded polygon {c: n_k . c <= off_k - r} closest to the origin is the projection of
    the origin on one of its lines or the intersection of two of them; we test all those candidates.
    """
    e = np.where(rel, off - r, 1e9)  # unused slots: n = 0, e huge -> never violated
    ny, nz = np.where(rel, ny, 0.0), np.where(rel, nz, 0.0)
    H = off.shape[1]
    cy, cz, cv = [e * ny], [e * nz], [rel]  # projections of the origin on each eroded line
    if H >= 2:
        k, l = np.triu_indices(H, 1)
        det = ny[:, k] * nz[:, l] - nz[:, k] * ny[:, l]
        ok = rel[:, k] & rel[:, l] & (np.abs(det) > 1e-12)
        det = np.where(ok, det, 1.0)
        cy.append(np.where(ok, (nz[:, l] * e[:, k] - nz[:, k] * e[:, l]) / det, 0.0))
        cz.append(np.where(ok, (ny[:, k] * e[:, l] - ny[:, l] * e[:, k]) / det, 0.0))
        cv.append(ok)
    cy, cz, cv = (np.concatenate(x, axis=1) for x in (cy, cz, cv))  # (n, C)
    viol = ny[:, None, :] * cy[:, :, None] + nz[:, None, :] * cz[:, :, None] - e[:, None, :]
    feas = cv & np.all(viol <= 1e-12, axis=2)
    dist = np.where(feas, np.hypot(cy, cz), np.inf)
    return dist.min(axis=1) <= s + 1e-12


def patch_ok(points: np.ndarray, normals: np.ndarray, candidates: np.ndarray, params: PatchParams,
             pairs: np.ndarray | None = None, tree: cKDTree | None = None) -> np.ndarray:
    """Contact-patch test of 3.3 step 2 for the points `candidates` (indices); returns a boolean per candidate.

    The original rasterises the object points within the box |x| <= 5 mm, |y|, |z| <= 30 mm of the point's
    tangent frame at 1 mm/px, fills their convex hull, intersects it with an 18 mm disc about the point and
    asks whether an OpenCV 5x5 distance transform reaches 13.68 px. We answer the same question in continuous
    geometry: does a circle of radius 13.68 mm fit inside hull(points) AND inside the 18 mm disc? That is:
    is there a centre c with |c| <= 18 - 13.68 = 4.32 mm and dist(c, hull boundary) >= 13.68 mm?

    Fast equivalent (vectorised over all points at once, no raster, no per-point Python):
    1. neighbours: every object point within the box (from one radius-0.0427 pair list), in tangent coordinates;
    2. hull summary: in each of `sectors` angular sectors about the point keep the farthest neighbour (the hull
       of those is the patch hull up to slivers within one 5.6 deg sector; it agreed with a per-point
       scipy ConvexHull + linprog reference on every sampled point of the YCB clouds we tried);
    3. a gap over 180 deg between consecutive sector points means the point lies on its patch's boundary
       (inscribed radius 0 there, so no circle within 4.32 mm of it can reach 13.68 mm): reject;
    3b. fast accept: the star polygon through the farthest points of 16 coarse sectors lies inside the hull;
       if it surrounds the point at >= 13.68 mm the patch passes (most points of flat faces);
    4. exact hull of the sector points: drop reflex vertices until none is left (all rows at once, ragged
       arrays with prev/next pointers);
    5. f(c) = min over hull edges of the distance from c to the edge line (exact for a convex polygon):
       accept if f(0) >= r, reject if f(0) < r - 4.32 mm (f is 1-Lipschitz), otherwise decide exactly whether
       the hull eroded by r meets the 4.32 mm disc; only edges closer than r + 4.32 mm can matter.
    """
    P = np.asarray(points, float)
    cand = np.asarray(candidates, np.int64)
    nc = len(cand)
    out = np.zeros(nc, bool)
    if nc == 0 or len(P) < 3:
        return out
    ht, hs = params.half_thickness, params.half_size
    r_need = params.min_radius
    slack = params.disc_radius - r_need
    if slack < 0:
        return out
    if pairs is None:
        tree = tree or kdtree(P)
        pairs = tree.query_pairs(math.sqrt(ht * ht + 2 * hs * hs), output_type="ndarray")
    row_of = np.full(len(P), -1)
    row_of[cand] = np.arange(nc)
    # 1. directed edges (row -> neighbour) in the row's tangent frame; float32 (errors ~1e-7 m)
    pa, pb = pairs[:, 0], pairs[:, 1]
    ra, rb = np.take(row_of, pa), np.take(row_of, pb)
    use = (ra >= 0) | (rb >= 0)
    pa, pb, ra, rb = pa[use], pb[use], ra[use], rb[use]
    P32 = np.ascontiguousarray(P.T, dtype=np.float32)
    d = [np.take(P32[k], pb) - np.take(P32[k], pa) for k in range(3)]  # a -> b
    n = np.asarray(normals, float)[cand]
    ey, ez = tangent_frames(n)
    F = [np.ascontiguousarray(f.T, dtype=np.float32) for f in (n, ey, ez)]
    rows_l, yl_l, zl_l = [], [], []
    for r_, sgn in ((ra, 1.0), (rb, -1.0)):
        m = r_ >= 0
        rr = r_[m]
        dd = [x[m] for x in d]
        xl = dd[0] * np.take(F[0][0], rr) + dd[1] * np.take(F[0][1], rr) + dd[2] * np.take(F[0][2], rr)
        k2 = np.abs(xl) <= ht
        rr = rr[k2]
        dd = [x[k2] for x in dd]
        y_ = (dd[0] * np.take(F[1][0], rr) + dd[1] * np.take(F[1][1], rr) + dd[2] * np.take(F[1][2], rr)) * sgn
        z_ = (dd[0] * np.take(F[2][0], rr) + dd[1] * np.take(F[2][1], rr) + dd[2] * np.take(F[2][2], rr)) * sgn
        k3 = (np.abs(y_) <= hs) & (np.abs(z_) <= hs)
        rows_l.append(rr[k3])
        yl_l.append(y_[k3])
        zl_l.append(z_[k3])
    rows = np.concatenate(rows_l)
    yl = np.concatenate(yl_l).astype(float)
    zl = np.concatenate(zl_l).astype(float)
    # 2. farthest neighbour per sector -> ragged vertex lists sorted by (row, sector)
    rho2 = yl * yl + zl * zl  # squared radius: same farthest point, no sqrt
    M = params.sectors
    sec = np.minimum(((np.arctan2(zl, yl) + math.pi) * (M / (2 * math.pi))).astype(np.int64), M - 1)
    key = rows * M + sec
    rmax = np.zeros(nc * M)
    np.maximum.at(rmax, key, rho2)
    win = np.flatnonzero((rho2 > 0) & (rho2 == np.take(rmax, key)))
    VY = np.zeros(nc * M)
    VZ = np.zeros(nc * M)
    kw = np.take(key, win)
    np.put(VY, kw, np.take(yl, win))
    np.put(VZ, kw, np.take(zl, win))
    # 2b. fast accept (most points of flat faces): the star polygon through the farthest point of each of
    # 16 coarse sectors lies inside the hull; if it surrounds the origin at >= r, the patch is fine
    g = 4 if M % 4 == 0 else 1
    rm = rmax.reshape(nc, M // g, g)
    pick = (rm.argmax(axis=2) + np.arange(0, M, g)).reshape(-1) + np.repeat(np.arange(nc) * M, M // g)
    cflat = np.flatnonzero(rm.max(axis=2).reshape(-1) > 0)
    if len(cflat):
        cy, cz, crow = VY[pick[cflat]], VZ[pick[cflat]], cflat // (M // g)
        _, cn, cst, _ = _segments(crow)
        cang = np.arctan2(cz, cy)
        cgap = np.where(cn == np.arange(len(cn)), 2 * math.pi, (cang[cn] - cang) % (2 * math.pi))
        cdist = _segment_distance(cy, cz, cy[cn], cz[cn])
        urow = crow[cst]
        acc = (np.maximum.reduceat(cgap, cst) < math.pi - 1e-9) & (np.minimum.reduceat(cdist, cst) >= r_need)
        out[urow[acc]] = True
        rmax.reshape(nc, M)[urow[acc]] = 0.0  # accepted rows leave the exact path
    flat = np.flatnonzero(rmax > 0)
    if len(flat) == 0:
        return out
    vy, vz, vrow = VY[flat], VZ[flat], flat // M
    # 3. angular gaps between consecutive sector points
    prev, nxt, starts, seg = _segments(vrow)
    ang = np.arctan2(vz, vy)
    gap = np.where(nxt == np.arange(len(nxt)), 2 * math.pi, (ang[nxt] - ang) % (2 * math.pi))
    seg_ok = (np.maximum.reduceat(gap, starts) < math.pi - 1e-9) & (np.diff(np.r_[starts, len(vrow)]) >= 3)
    keepv = seg_ok[seg]
    vy, vz, vrow = vy[keepv], vz[keepv], vrow[keepv]
    if len(vrow) == 0:
        return out
    # 4. exact hull: drop reflex (or straight) vertices until none is left; pointers re-linked by jumping
    prev, nxt, _, _ = _segments(vrow)
    alive = np.ones(len(vrow), bool)
    live = np.arange(len(vrow))
    for _ in range(M):
        pl, nl = prev[live], nxt[live]
        y0, z0 = vy[live], vz[live]
        cross = (y0 - vy[pl]) * (vz[nl] - z0) - (z0 - vz[pl]) * (vy[nl] - y0)
        reflex = cross <= 1e-14
        if not reflex.any():
            break
        alive[live[reflex]] = False
        live = live[~reflex]
        for ptr in (prev, nxt):
            t = ptr[live]
            dead = ~alive[t]
            while dead.any():
                t[dead] = ptr[t[dead]]
                dead = ~alive[t]
            ptr[live] = t
    # 5. hull edges live -> nxt[live], outward normals (CCW), distances from the origin
    ny_, nz_ = vz[nxt[live]] - vz[live], -(vy[nxt[live]] - vy[live])
    L = np.hypot(ny_, nz_)
    good = L > 0
    live, ny_, nz_ = live[good], ny_[good] / L[good], nz_[good] / L[good]
    off = ny_ * vy[live] + nz_ * vz[live]
    erow = vrow[live]
    urows, estart = np.unique(erow, return_index=True)
    f0 = np.minimum.reduceat(off, estart)
    res = f0 >= r_need
    amb = ~res & (f0 >= r_need - slack)
    if amb.any():
        # only edges closer than r + slack can bind inside the disc; rows grouped by their count of such edges
        amb_rows = np.flatnonzero(amb)
        amb_id = np.full(nc, -1)
        amb_id[urows[amb_rows]] = np.arange(len(amb_rows))
        sel = (amb_id[erow] >= 0) & (off < r_need + slack)
        eid = amb_id[erow[sel]]
        o_s, y_s, z_s = off[sel], ny_[sel], nz_[sel]
        cnt = np.bincount(eid, minlength=len(amb_rows))
        for lo_, hi_ in ((0, 3), (4, 5), (6, 8), (9, 10 ** 9)):
            grp = np.flatnonzero((cnt >= lo_) & (cnt <= hi_))
            if len(grp) == 0:
                continue
            gid = np.full(len(amb_rows), -1)
            gid[grp] = np.arange(len(grp))
            es = gid[eid] >= 0
            o_, y_, z_, m_ = _pad_rows(gid[eid[es]], len(grp), o_s[es], y_s[es], z_s[es], fill=np.inf)
            res[amb_rows[grp]] = _disc_meets_eroded(o_, y_, z_, m_, r_need, slack)
    out[urows] = res
    return out


# ---------------------------------------------------------------------------------------------------------
# 3.6 gripper pose


def base_frames(p1: np.ndarray, p2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(K,3,3) base rotations (columns x, y, z) at the grasp centres of contact pairs, and a validity mask.

    y = unit(p1 - p2) (closing axis), z = unit(y x z_world), x = y x z; then z is made to point away from the
    robot (non-negative world x; else rotate 180 deg about y) and x up (else rotate 180 deg about z).
    Invalid (False) where the closing axis is within ~0.06 deg of vertical (z undefined; the original then
    produced a degenerate frame).
    """
    p1, p2 = np.atleast_2d(p1), np.atleast_2d(p2)
    y = p1 - p2
    y = y / np.linalg.norm(y, axis=1, keepdims=True)
    z = np.cross(y, [0.0, 0.0, 1.0])
    nz = np.linalg.norm(z, axis=1)
    ok = nz > 1e-3
    z = z / np.where(ok, nz, 1.0)[:, None]
    x = np.cross(y, z)
    f1 = z[:, 0] < 0
    x[f1] *= -1
    z[f1] *= -1
    f2 = x[:, 2] < 0
    x[f2] *= -1
    y[f2] *= -1
    return np.stack([x, y, z], axis=2), ok


def rot_y(alpha_rad: float) -> np.ndarray:
    c, s = math.cos(alpha_rad), math.sin(alpha_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def hand_pose(R_base: np.ndarray, centre: np.ndarray, alpha_deg: float, standoff: float) -> np.ndarray:
    """World-from-hand 4x4: T(c, R_base) RotY(alpha) Trans(0, 0, -standoff)."""
    R = R_base @ rot_y(math.radians(alpha_deg))
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = centre - standoff * R[:, 2]
    return T


# ---------------------------------------------------------------------------------------------------------
# 3.7 collision boxes (hand frame, metres)


@dataclass(frozen=True)
class Box:
    """An axis-aligned box in the hand frame with the number of collision points it may contain."""

    name: str
    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    allowed: int = 0

    def __post_init__(self) -> None:
        lo, hi = np.asarray(self.lo, float), np.asarray(self.hi, float)
        object.__setattr__(self, "_centre", (lo + hi) / 2)
        object.__setattr__(self, "_extent", hi - lo)

    def contains(self, pts_hand: np.ndarray) -> np.ndarray:
        """Inclusive point-in-box mask (points in the hand frame)."""
        lo, hi = self.lo, self.hi
        p = pts_hand
        return ((p[:, 0] >= lo[0]) & (p[:, 0] <= hi[0]) & (p[:, 1] >= lo[1]) & (p[:, 1] <= hi[1])
                & (p[:, 2] >= lo[2]) & (p[:, 2] <= hi[2]))


@lru_cache(maxsize=4096)
def basic_finger_boxes(width: float, centre_z: float) -> tuple[Box, Box]:
    """The two axis-check boxes (tested at alpha = 0): 25 mm cubes just outside the contacts."""
    h = 0.0125
    return (Box("basic_left_finger", (-h, width / 2, centre_z - h), (h, width / 2 + 0.025, centre_z + h)),
            Box("basic_right_finger", (-h, -width / 2 - 0.025, centre_z - h), (h, -width / 2, centre_z + h)))


@lru_cache(maxsize=4096)
def gripper_model_boxes(width: float, finger_z: float, allowance: int) -> tuple[Box, ...]:
    """Camera, right finger, left finger, hand, in the original's test order (3.7 table)."""
    return (
        Box("camera", (0.0175, -0.045, 0.045), (0.0475, 0.045, 0.075)),
        Box("right_finger", (-0.0105, -width / 2 - 0.02635, finger_z + 0.0001),
            (0.0105, -width / 2 + 0.00008, finger_z + 0.0539), allowance),
        Box("left_finger", (-0.0105, width / 2 - 0.00008, finger_z + 0.0001),
            (0.0105, width / 2 + 0.02635, finger_z + 0.0539), allowance),
        Box("hand", (-0.03152, -0.10395, -0.02595), (0.03153, 0.10057, 0.066)),
    )


class CollisionCloud:
    """The collision points (unexplored + object) and the exact oriented-box test.

    Points below `low_z` (the unexplored layers under the table top) are kept apart: a box is tested against
    them only when its lowest corner reaches down to them. Candidate points come from open3d's oriented-box
    crop (C++, a few ns per point) on a box enlarged by 1 um; the exact inclusive test T^-1 p in [lo, hi] is
    then applied to those in numpy.
    """

    def __init__(self, points: np.ndarray, low_z: float = -np.inf):
        import open3d as o3d

        self._o3d = o3d
        self.points = np.asarray(points, float).reshape(-1, 3)
        self.tree = kdtree(self.points) if len(self.points) else None
        low = self.points[:, 2] < low_z
        self.parts = []
        for sel in (~low, low):
            pts = np.ascontiguousarray(self.points[sel])
            if len(pts):
                self.parts.append((pts, o3d.utility.Vector3dVector(pts), float(pts[:, 2].max())))
        self.n_box_tests = 0

    def exceeds(self, T_world_hand: np.ndarray, box: Box, limit: int) -> bool:
        """True iff more than `limit` points lie inside `box` (inclusive, hand frame of T_world_hand).

        open3d crops with the box grown by 1 um (a superset) and, if that holds too many, with the box shrunk
        by 1 um (a subset); only when they disagree is the exact hand-frame test run on the superset.
        On a collision, `self.last_inside` holds some of the points found inside (world frame).
        """
        self.n_box_tests += 1
        R, o = T_world_hand[:3, :3], T_world_hand[:3, 3]
        ext = box._extent
        cw = o + R @ box._centre
        zlow = cw[2] - 0.5 * float(np.abs(R[2]) @ ext)
        OBB = self._o3d.geometry.OrientedBoundingBox
        total = 0
        found = []
        for pts, vec, zmax in self.parts:
            if zlow > zmax + 1e-9:
                continue
            idx = OBB(cw, R, ext + 2e-6).get_point_indices_within_bounding_box(vec)
            n = len(idx)
            if n == 0:
                continue
            if total + n > limit:
                inner = OBB(cw, R, np.maximum(ext - 2e-6, 0.0)).get_point_indices_within_bounding_box(vec)
                if total + len(inner) > limit:
                    found.append(pts[inner[:8]])
                    self.last_inside = np.concatenate(found)
                    return True
                inside = np.flatnonzero(box.contains((pts[idx] - o) @ R))
                n = len(inside)
                found.append(pts[np.asarray(idx)[inside[:8]]])
            total += n
            if total > limit:
                self.last_inside = np.concatenate(found)
                return True
        return False

    def box_collides(self, T_world_hand: np.ndarray, box: Box) -> bool:
        return self.exceeds(T_world_hand, box, box.allowed)


def reach_radius(boxes: list[Box], centre_z: float) -> float:
    """Largest distance from the grasp centre (0, 0, centre_z) in the hand frame to any box corner."""
    r = 0.0
    for b in boxes:
        for cx in (b.lo[0], b.hi[0]):
            for cy in (b.lo[1], b.hi[1]):
                for cz in (b.lo[2], b.hi[2]):
                    r = max(r, math.sqrt(cx * cx + cy * cy + (cz - centre_z) ** 2))
    return r


class GripperChecker:
    """Collision model of 3.7 against a point cloud, evaluated in growing batches of candidates.

    A (candidate, pitch) is free iff its two axis-check boxes at pitch 0 and its camera, finger and hand boxes
    at that pitch hold no more points than allowed. The verdict does not depend on the order in which the
    boxes are tested, which lets us settle most boxes for a whole batch at once, exactly:
    - one KD-tree k-NN query at each box centre: the box holds too many points if its inscribed ball does,
      and is free if its circumscribed ball holds no more than allowed;
    - witness points (points found inside a box of an earlier candidate) transformed into every box of
      every pitch: consecutive candidates are alike, so one witness inside settles a collision;
    and only then run the exact box test (`CollisionCloud.exceeds`) on the undecided boxes, in candidate
    order then pitch order, testing first the box that failed most often so far.
    """

    def __init__(self, points: np.ndarray, standoff: float, finger_z: float, allowance: int,
                 pitches_deg: Sequence[float], low_z: float = -np.inf, max_witnesses: int = 96):
        self.cloud = CollisionCloud(points, low_z)
        self.standoff, self.finger_z, self.allowance = standoff, finger_z, allowance
        self.pitches = [float(a) for a in pitches_deg]
        self.rot = np.stack([rot_y(math.radians(a)) for a in self.pitches])  # (A,3,3)
        self.n_exact = 0  # candidates that reached the exact tests
        self.max_witnesses = max_witnesses
        self._wit = np.zeros((0, 3))
        self._box_order = [0, 1, 2, 3]  # camera, right finger, left finger, hand (the original's order)
        self._fails = [0, 0, 0, 0]
        # model boxes: half extents do not depend on the width, centres are linear in it
        b0, b1 = gripper_model_boxes(0.0, finger_z, allowance), gripper_model_boxes(1.0, finger_z, allowance)
        self._half = np.array([b._extent for b in b0]) / 2  # (B,3)
        self._c0 = np.array([b._centre for b in b0])
        self._c1 = np.array([b._centre for b in b1]) - self._c0
        self._allowed = np.array([b.allowed for b in b0])
        self._r_in = self._half.min(axis=1) * (1 - 1e-9)
        self._r_out = np.linalg.norm(self._half, axis=1) * (1 + 1e-9)
        # witness maps: u = (RotY(a)^T lb + (0, 0, standoff) - centre) / half; inside iff |u| <= 1
        rotT = np.transpose(self.rot, (0, 2, 1))
        self._Mt = (rotT[None] / self._half[:, None, :, None]).reshape(-1, 3)  # (B*A*3, 3)

    # ---- helpers ----------------------------------------------------------------------------------------
    def _add_witnesses(self, pts: np.ndarray) -> None:
        """Most recent first, no duplicates (the finger allowance counts distinct points)."""
        w = np.concatenate([pts, self._wit])
        _, first = np.unique(w, axis=0, return_index=True)
        self._wit = w[np.sort(first)[:self.max_witnesses]]

    def _witness_bad(self, Rb: np.ndarray, c: np.ndarray, w: np.ndarray) -> np.ndarray:
        """(K, A): some box of the pitch holds more than its allowance of witnesses (each inside by a relative
        margin of 1e-9, so that rounding cannot put it there)."""
        W = self._wit
        K, A, B = len(c), len(self.pitches), len(self._half)
        if len(W) == 0 or K == 0:
            return np.zeros((K, A), bool)
        lb = np.matmul(W[None] - c[:, None], Rb)  # (K, W, 3) base frame about the centre
        ctr = self._c0[None] + w[:, None, None] * self._c1[None]  # (K, B, 3)
        t = (np.array([0.0, 0.0, self.standoff]) - ctr) / self._half  # (K, B, 3)
        t = np.broadcast_to(t[:, :, None, :], (K, B, A, 3)).reshape(K, 1, -1)
        u = np.abs(np.matmul(lb, self._Mt.T) + t).reshape(K, len(W), B * A, 3)
        m = 1.0 - 1e-9
        inside = (u[..., 0] <= m) & (u[..., 1] <= m) & (u[..., 2] <= m)  # (K, W, B*A)
        counts = inside.sum(axis=1).reshape(K, B, A)
        return (counts > self._allowed[None, :, None]).any(axis=1)

    def _ball_status(self, centres: np.ndarray, r_in: np.ndarray, r_out: np.ndarray, allowed: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
        """(collides, free) for boxes with these centres (..., 3), radii and allowances (broadcast over the
        last axis of centres[..., 0]): the (allowed+1)-th nearest point lies within the inscribed ball /
        beyond the circumscribed ball."""
        shp = centres.shape[:-1]
        flat = centres.reshape(-1, 3)
        r_in, r_out, allowed = (np.broadcast_to(x, shp).reshape(-1) for x in (r_in, r_out, allowed))
        coll = np.zeros(len(flat), bool)
        free = np.zeros(len(flat), bool)
        for k in np.unique(allowed):
            sel = np.flatnonzero(allowed == k)
            d, _ = self.cloud.tree.query(flat[sel], k=[int(k) + 1], distance_upper_bound=float(r_out[sel].max()))
            d = d[:, 0]
            coll[sel] = d < r_in[sel]
            free[sel] = d > r_out[sel]
        return coll.reshape(shp), free.reshape(shp)

    # ---- main loop ----------------------------------------------------------------------------------------
    def iter_free(self, R_base: np.ndarray, centres: np.ndarray, widths: np.ndarray, order: np.ndarray,
                  first_batch: int = 8, max_batch: int = 64):
        """Yield (candidate index, pitch deg, world-from-hand 4x4) of the free (candidate, pitch) pairs, in the
        order of `order` then of the pitches."""
        cc, sz, fz = self.cloud, self.standoff, self.finger_z
        if cc.tree is None:  # nothing to collide with
            for k in order:
                for a in self.pitches:
                    yield int(k), a, hand_pose(R_base[k], centres[k], a, sz)
            return
        pos, nb = 0, first_batch
        r_b_in, r_b_out = 0.0125 * (1 - 1e-9), 0.0125 * math.sqrt(3) * (1 + 1e-9)
        while pos < len(order):
            ks = np.asarray(order[pos:pos + nb])
            pos += nb
            nb = min(2 * nb, max_batch)
            Rb, c, w = R_base[ks], centres[ks], widths[ks]
            # axis-check boxes at pitch 0 (25 mm cubes beside the contacts)
            side = np.stack([c + Rb[:, :, 1] * (s_ * (w / 2 + 0.0125))[:, None] for s_ in (1.0, -1.0)], 1)
            b_coll, b_free = self._ball_status(side, r_b_in, r_b_out, 0)
            live = np.flatnonzero(~b_coll.any(axis=1))
            if len(live) == 0:
                continue
            ks, Rb, c, w, b_free = ks[live], Rb[live], c[live], w[live], b_free[live]
            Rh = np.matmul(Rb[:, None], self.rot[None])  # (K,A,3,3) hand rotations
            o = c[:, None, :] - sz * Rh[:, :, :, 2]  # (K,A,3) hand origins
            ctr = self._c0[None] + w[:, None, None] * self._c1[None]  # (K,B,3) box centres, hand frame
            wc = o[:, :, None, :] + np.matmul(ctr[:, None], np.swapaxes(Rh, 2, 3))  # (K,A,B,3) world
            bad = self._witness_bad(Rb, c, w)
            m_free = np.zeros(wc.shape[:3], bool)
            for j in (0, 3, 1, 2):  # camera, hand, fingers: ball tests only where still undecided
                sel = ~bad
                if not sel.any():
                    break
                coll, free = self._ball_status(wc[:, :, j][sel], self._r_in[j], self._r_out[j], self._allowed[j])
                bad[sel] |= coll
                m_free[:, :, j][sel] = free
            for i, k in enumerate(ks):
                if bad[i].all():
                    continue
                wk = float(w[i])
                self.n_exact += 1
                if not b_free[i].all():
                    T0 = hand_pose(Rb[i], c[i], 0.0, sz)
                    basic = basic_finger_boxes(wk, sz)
                    if any(not b_free[i, j] and cc.box_collides(T0, basic[j]) for j in range(2)):
                        continue
                boxes = gripper_model_boxes(wk, fz, self.allowance)
                for a_i in np.flatnonzero(~bad[i]):
                    T = np.eye(4)
                    T[:3, :3] = Rh[i, a_i]
                    T[:3, 3] = o[i, a_i]
                    for j in self._box_order:
                        if m_free[i, a_i, j]:
                            continue
                        if cc.box_collides(T, boxes[j]):
                            self._add_witnesses(cc.last_inside)
                            self._fails[j] += 1
                            if j != self._box_order[0] and self._fails[j] > self._fails[self._box_order[0]]:
                                self._box_order.sort(key=lambda m: -self._fails[m])
                            break
                    else:
                        yield int(k), self.pitches[a_i], T
