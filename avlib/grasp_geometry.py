"""Geometry helpers of the antipodal grasp synthesiser (original_system.md 3.1, 3.3, 3.6, 3.7).

Everything is in metres, world frame (z up, robot base at the origin) unless a name says otherwise.
Nothing here knows about candidates or sorting; `avlib.grasp` builds on these functions.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from scipy.spatial import cKDTree


def kdtree(points: np.ndarray) -> cKDTree:
    """cKDTree built the fast way (unbalanced, uncompacted: about 3x quicker to build, queries as fast here)."""
    return cKDTree(np.asarray(points, float).reshape(-1, 3), balanced_tree=False, compact_nodes=False)


# ---------------------------------------------------------------------------------------------------------
# 3.1 normals and curvature


def _sym3_eigh(C: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(trace, smallest eigenvalue, its unit eigenvector) of (N,3,3) symmetric PSD matrices.

    numpy's batched eigh costs ~1.3 us per 3x3 matrix here; that is fine for the 10^2-10^3 points of a
    7.5 mm object cloud, so we use it (exact, robust to repeated eigenvalues).
    """
    w, v = np.linalg.eigh(C)
    return w.sum(axis=1), w[:, 0], v[:, :, 0]


def normals_and_curvature(points: np.ndarray, k: int = 10, tree: cKDTree | None = None
                          ) -> tuple[np.ndarray, np.ndarray]:
    """Unoriented unit normals and curvature = lambda_min / (l0 + l1 + l2) from the covariance of each point's
    k nearest neighbours (the point itself included, as PCL's nearestKSearch does)."""
    P = np.asarray(points, float)
    n = len(P)
    if n == 0:
        return np.zeros((0, 3)), np.zeros(0)
    k = min(k, n)
    tree = tree or kdtree(P)
    _, nn = tree.query(P, k=k)
    nn = nn.reshape(n, k)
    X = P[nn]
    X = X - X.mean(axis=1, keepdims=True)
    C = np.matmul(X.transpose(0, 2, 1), X) / k
    tr, lmin, normal = _sym3_eigh(C)
    with np.errstate(invalid="ignore", divide="ignore"):
        curv = np.where(tr > 0, np.maximum(lmin, 0.0) / tr, 0.0)
    return normal, curv


def orient_normals(points: np.ndarray, normals: np.ndarray, centroid: np.ndarray,
                   unexplored_tree: cKDTree | None, voxel: float) -> np.ndarray:
    """Flip normals so that they point OUT of the object.

    Evidence first: a fused cloud is a surface seen from outside, so the space in front of it was explored and
    the space behind it (the object's inside) stays unexplored. For each point we count the unexplored
    points (above the table top: pass a tree of those only) within 1.5 voxels of p + 2 v n and of p - 2 v n;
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
        d, r = 2.0 * voxel, 1.5 * voxel
        front = unexplored_tree.query_ball_point(points + d * n, r, return_length=True)
        back = unexplored_tree.query_ball_point(points - d * n, r, return_length=True)
        score = back.astype(float) - front.astype(float)  # > 0: the inside is behind -> n is outward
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


def _prev_next_valid(valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For an (N,M) boolean mask: cyclic index of the previous / next True entry of each row (-1: none)."""
    N, M = valid.shape
    ar = np.arange(2 * M)
    v2 = np.concatenate([valid, valid], axis=1)
    last = np.maximum.accumulate(np.where(v2, ar, -1), axis=1)  # last valid at or before column j
    prev = last[:, M - 1:2 * M - 1]
    prev = np.where(prev < 0, -1, prev % M)
    first = np.minimum.accumulate(np.where(v2, ar, 4 * M)[:, ::-1], axis=1)[:, ::-1]  # first valid at/after j
    nxt = np.where(first[:, 1:M + 1] < 4 * M, first[:, 1:M + 1] % M, -1)
    return prev, nxt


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


def _disc_meets_eroded(off: np.ndarray, ny: np.ndarray, nz: np.ndarray, r: float, s: float,
                       max_edges: int = 16) -> np.ndarray:
    """Per row: is there a c with |c| <= s and off_k - n_k . c >= r for every edge k (inf off = no edge)?

    Exact: only edges with off_k < r + s can bind inside the disc; the point of the eroded polygon
    {c: n_k . c <= off_k - r} closest to the origin is the projection of the origin on one of its lines or the
    intersection of two of them, so we test those candidates (feasible ones) for |c| <= s.
    """
    n_rel = int((off < r + s).sum(axis=1).max()) if len(off) else 0
    order = np.argsort(off, axis=1)[:, :max(1, min(max_edges, n_rel))]
    R = np.arange(len(off))[:, None]
    b, ny, nz = off[R, order], ny[R, order], nz[R, order]
    rel = b < r + s
    e = np.where(rel, b - r, 1e9)  # irrelevant edges: n = 0, e huge -> never violated
    ny, nz = np.where(rel, ny, 0.0), np.where(rel, nz, 0.0)
    H = b.shape[1]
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

    Fast equivalent (vectorised over all points, no raster, no per-point Python):
    1. neighbours: every object point within the box (from one radius-0.0427 pair list), in tangent coordinates;
    2. hull summary: in each of `sectors` angular sectors about the point keep the farthest neighbour (the hull
       of those is the patch hull up to slivers within one 5.6 deg sector at the far rim);
    3. a sector gap over 180 deg means the point is on its patch's boundary: reject;
    4. the star polygon through those points (in angular order) lies inside the hull: if the origin is
       >= 13.68 mm from it, accept (most points of flat faces stop here);
    5. otherwise take the exact hull (drop reflex vertices until none is left, all rows at once);
       f(c) = min over hull edges of the distance from c to the edge line; accept if f(0) >= r, reject if
       f(0) < r - 4.32 mm (f is 1-Lipschitz), else decide exactly whether the hull eroded by r meets the
       4.32 mm disc (`_disc_meets_eroded`).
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
    # 1. directed edges (row, neighbour) from each candidate, in the candidate's tangent frame
    pa, pb = pairs[:, 0], pairs[:, 1]
    ra, rb = np.take(row_of, pa), np.take(row_of, pb)
    ma, mb = ra >= 0, rb >= 0
    rows = np.concatenate([ra[ma], rb[mb]])
    dst = np.concatenate([pb[ma], pa[mb]])
    n = np.asarray(normals, float)[cand]
    ey, ez = tangent_frames(n)
    Pc = P[cand]
    d = [np.take(np.ascontiguousarray(P[:, k]), dst) - np.take(np.ascontiguousarray(Pc[:, k]), rows)
         for k in range(3)]

    def dot(frame: np.ndarray, r: np.ndarray, dd: list[np.ndarray]) -> np.ndarray:
        f = frame.T
        return dd[0] * np.take(f[0], r) + dd[1] * np.take(f[1], r) + dd[2] * np.take(f[2], r)

    nT, eyT, ezT = np.ascontiguousarray(n), np.ascontiguousarray(ey), np.ascontiguousarray(ez)
    keep = np.abs(dot(nT, rows, d)) <= ht
    rows = rows[keep]
    d = [x[keep] for x in d]
    yl, zl = dot(eyT, rows, d), dot(ezT, rows, d)
    keep = (np.abs(yl) <= hs) & (np.abs(zl) <= hs)
    rows, yl, zl = rows[keep], yl[keep], zl[keep]
    # 2. farthest neighbour per sector
    rho = np.hypot(yl, zl)
    M = params.sectors
    sec = np.minimum(((np.arctan2(zl, yl) + math.pi) * (M / (2 * math.pi))).astype(np.int64), M - 1)
    key = rows * M + sec
    rmax = np.zeros(nc * M)
    np.maximum.at(rmax, key, rho)
    win = (rho > 0) & (rho == np.take(rmax, key))
    VY = np.zeros(nc * M)
    VZ = np.zeros(nc * M)
    VY[key[win]], VZ[key[win]] = yl[win], zl[win]
    VY, VZ = VY.reshape(nc, M), VZ.reshape(nc, M)
    valid = rmax.reshape(nc, M) > 0
    # 3. angular gaps (sectors are in angular order; a gap is measured between actual point angles)
    cnt = valid.sum(axis=1)
    rows_ok = np.flatnonzero(cnt >= 3)
    if len(rows_ok) == 0:
        return out
    VY, VZ, valid = VY[rows_ok], VZ[rows_ok], valid[rows_ok]
    R = np.arange(len(rows_ok))[:, None]
    ang = np.arctan2(VZ, VY)
    _, nxt = _prev_next_valid(valid)
    gap = np.where(valid, (ang[R, nxt] - ang) % (2 * math.pi), 0.0)
    gap = np.where(valid & (nxt == np.arange(M)), 2 * math.pi, gap)
    keep = gap.max(axis=1) < math.pi - 1e-9
    rows_ok, VY, VZ, valid, nxt = rows_ok[keep], VY[keep], VZ[keep], valid[keep], nxt[keep]
    if len(rows_ok) == 0:
        return out
    # 4. star polygon fast accept, on coarse sectors (4 fine ones each) so that every sector reaches the rim
    g = 4 if M % 4 == 0 else 1
    rm = np.where(valid, np.hypot(VY, VZ), 0.0).reshape(len(rows_ok), M // g, g)
    pick = rm.argmax(axis=2) + np.arange(0, M, g)
    Rc = np.arange(len(rows_ok))[:, None]
    cy, cz, cvalid = VY[Rc, pick], VZ[Rc, pick], rm.max(axis=2) > 0
    _, cn = _prev_next_valid(cvalid)
    dstar = np.where(cvalid, _segment_distance(cy, cz, cy[Rc, cn], cz[Rc, cn]), np.inf).min(axis=1)
    acc = dstar >= r_need
    out[rows_ok[acc]] = True
    rest = ~acc
    rows_ok, VY, VZ, valid = rows_ok[rest], VY[rest], VZ[rest], valid[rest].copy()
    if len(rows_ok) == 0:
        return out
    # 5. exact hull: drop reflex (or straight) vertices until none is left; prev/next pointers are kept as
    # flat indices and re-linked past removed vertices by pointer jumping
    nr = len(rows_ok)
    base = (np.arange(nr) * M)[:, None]
    fy, fz = VY.reshape(-1), VZ.reshape(-1)
    prev, nxt = _prev_next_valid(valid)
    prev, nxt = (base + prev).reshape(-1), (base + nxt).reshape(-1)
    alive = valid.reshape(-1).copy()
    live = np.flatnonzero(alive)
    for _ in range(M):
        pl, nl = prev[live], nxt[live]
        vy, vz = fy[live], fz[live]
        cross = (vy - fy[pl]) * (fz[nl] - vz) - (vz - fz[pl]) * (fy[nl] - vy)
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
    valid = alive.reshape(nr, M)
    nxt = nxt.reshape(nr, M)
    ey_, ez_ = np.take(fy, nxt) - VY, np.take(fz, nxt) - VZ
    L = np.hypot(ey_, ez_)
    ok_edge = valid & (L > 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        ny_, nz_ = np.where(ok_edge, ez_ / L, 0.0), np.where(ok_edge, -ey_ / L, 0.0)  # outward (CCW)
    off = np.where(ok_edge, ny_ * VY + nz_ * VZ, np.inf)  # f(c) = min_k (off_k - n_k . c)
    f0 = off.min(axis=1)
    res = f0 >= r_need
    amb = np.flatnonzero(~res & (f0 >= r_need - slack))
    if len(amb):
        res[amb] = _disc_meets_eroded(off[amb], ny_[amb], nz_[amb], r_need, slack)
    out[rows_ok] = res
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

    def contains(self, pts_hand: np.ndarray) -> np.ndarray:
        """Inclusive point-in-box mask (points in the hand frame)."""
        lo, hi = self.lo, self.hi
        p = pts_hand
        return ((p[:, 0] >= lo[0]) & (p[:, 0] <= hi[0]) & (p[:, 1] >= lo[1]) & (p[:, 1] <= hi[1])
                & (p[:, 2] >= lo[2]) & (p[:, 2] <= hi[2]))


def basic_finger_boxes(width: float, centre_z: float) -> tuple[Box, Box]:
    """The two axis-check boxes (tested at alpha = 0): 25 mm cubes just outside the contacts."""
    h = 0.0125
    return (Box("basic_left_finger", (-h, width / 2, centre_z - h), (h, width / 2 + 0.025, centre_z + h)),
            Box("basic_right_finger", (-h, -width / 2 - 0.025, centre_z - h), (h, -width / 2, centre_z + h)))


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

    def count_in_box(self, T_world_hand: np.ndarray, box: Box, limit: int) -> int:
        """Number of points inside `box` (hand frame of T_world_hand), counted up to limit + 1."""
        self.n_box_tests += 1
        R, o = T_world_hand[:3, :3], T_world_hand[:3, 3]
        lo, hi = np.asarray(box.lo), np.asarray(box.hi)
        cw = o + R @ ((lo + hi) / 2)
        zlow = cw[2] - 0.5 * float(np.abs(R[2]) @ (hi - lo))
        obb = None
        total = 0
        for pts, vec, zmax in self.parts:
            if zlow > zmax + 1e-9:
                continue
            if obb is None:
                obb = self._o3d.geometry.OrientedBoundingBox(cw, np.ascontiguousarray(R), (hi - lo) + 2e-6)
            idx = obb.get_point_indices_within_bounding_box(vec)
            if not idx:
                continue
            total += int(np.count_nonzero(box.contains((pts[idx] - o) @ R)))
            if total > limit:
                break
        return total

    def box_collides(self, T_world_hand: np.ndarray, box: Box) -> bool:
        return self.count_in_box(T_world_hand, box, box.allowed) > box.allowed


def reach_radius(boxes: list[Box], centre_z: float) -> float:
    """Largest distance from the grasp centre (0, 0, centre_z) in the hand frame to any box corner."""
    r = 0.0
    for b in boxes:
        for cx in (b.lo[0], b.hi[0]):
            for cy in (b.lo[1], b.hi[1]):
                for cz in (b.lo[2], b.hi[2]):
                    r = max(r, math.sqrt(cx * cx + cy * cy + (cz - centre_z) ** 2))
    return r


def inscribed_balls(box: Box) -> tuple[np.ndarray, float]:
    """Centres (hand frame) and common radius of balls inside `box` spaced <= one radius apart along its
    long axes: a point in any of them is in the box."""
    lo, hi = np.asarray(box.lo), np.asarray(box.hi)
    half = (hi - lo) / 2
    r = float(half.min())
    axes = []
    for k in range(3):
        span = 2 * half[k] - 2 * r
        n = int(math.ceil(span / r - 1e-9)) + 1 if span > 1e-12 else 1
        axes.append(np.linspace(lo[k] + r, hi[k] - r, n) if n > 1 else np.array([(lo[k] + hi[k]) / 2]))
    g = np.meshgrid(*axes, indexing="ij")
    return np.stack([a.reshape(-1) for a in g], axis=1), r * (1 - 1e-9)


class GripperChecker:
    """Collision model of 3.7 against a point cloud, evaluated in growing batches of candidates.

    A (candidate, pitch) is free iff its two axis-check boxes at pitch 0 and its camera, finger and hand boxes
    at that pitch hold no more points than allowed. The outcome does not depend on the order in which boxes
    are tested, so we first drop, for a whole batch at once, every (candidate, pitch) that has a point in a
    ball inscribed in one of its boxes (one vectorised KD-tree count per ball set), then run the exact box
    test (points of the box's circumscribed ball, transformed to the hand frame) on what is left, in
    candidate order then pitch order.
    """

    def __init__(self, points: np.ndarray, standoff: float, finger_z: float, allowance: int,
                 pitches_deg: Sequence[float], low_z: float = -np.inf):
        self.cloud = CollisionCloud(points, low_z)
        self.standoff, self.finger_z, self.allowance = standoff, finger_z, allowance
        self.pitches = [float(a) for a in pitches_deg]
        self.rot = np.stack([rot_y(math.radians(a)) for a in self.pitches])  # (A,3,3)
        self.n_exact = 0

    def _count_any(self, centres: np.ndarray, r: float, limit: int) -> np.ndarray:
        """(...,) True where the ball at a centre holds more than `limit` points."""
        shp = centres.shape[:-1]
        flat = centres.reshape(-1, 3)
        if len(flat) == 0:
            return np.zeros(shp, bool)
        # (limit+1)-th nearest neighbour within r  <=>  more than `limit` points in the ball (cheaper than counting)
        d, _ = self.cloud.tree.query(flat, k=[limit + 1], distance_upper_bound=r)
        return np.isfinite(d[:, 0]).reshape(shp)

    def iter_free(self, R_base: np.ndarray, centres: np.ndarray, widths: np.ndarray, order: np.ndarray,
                  first_batch: int = 8, max_batch: int = 256):
        """Yield (candidate index, pitch deg, world-from-hand 4x4) of the free (candidate, pitch) pairs, in the
        order of `order` then of the pitches."""
        cc, sz, fz = self.cloud, self.standoff, self.finger_z
        if cc.tree is None:
            for k in order:
                for a in self.pitches:
                    yield int(k), a, hand_pose(R_base[k], centres[k], a, sz)
            return
        pos, B = 0, first_batch
        A = len(self.pitches)
        while pos < len(order):
            ks = np.asarray(order[pos:pos + B])
            pos += B
            B = min(2 * B, max_batch)
            Rb, c, w = R_base[ks], centres[ks], widths[ks]
            # axis-check boxes (pitch 0): the point-in-inscribed-ball test, one 12.5 mm ball per box
            side = Rb[:, :, 1]
            hit = np.zeros(len(ks), bool)
            for sgn in (1.0, -1.0):
                hit |= self._count_any(c + side * (sgn * (w / 2 + 0.0125))[:, None], 0.0125 * (1 - 1e-9), 0)
            live = np.flatnonzero(~hit)
            if len(live) == 0:
                continue
            ks, Rb, c, w = ks[live], Rb[live], c[live], w[live]
            Rh = np.einsum("kij,ajl->kail", Rb, self.rot)  # (K,A,3,3) hand rotations
            o = c[:, None, :] - sz * Rh[:, :, :, 2]  # (K,A,3) hand origins
            bad = np.zeros((len(ks), A), bool)
            for i, k in enumerate(ks):
                if bad[i].all():
                    continue
                wk = float(w[i])
                T0 = hand_pose(Rb[i], c[i], 0.0, sz)
                self.n_exact += 1
                if any(cc.box_collides(T0, b) for b in basic_finger_boxes(wk, sz)):
                    continue
                boxes = gripper_model_boxes(wk, fz, self.allowance)
                for a_i in np.flatnonzero(~bad[i]):
                    T = np.eye(4)
                    T[:3, :3] = Rh[i, a_i]
                    T[:3, 3] = o[i, a_i]
                    if not any(cc.box_collides(T, b) for b in boxes):
                        yield int(k), self.pitches[a_i], T
