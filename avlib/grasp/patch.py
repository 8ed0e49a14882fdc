"""The contact-patch test of the grasp synthesiser (docs/method.md M3.3): can a disc of the gripper pad's size fit
inside the convex hull of a candidate point's neighbours in its tangent plane? World frame, metres.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from avlib.grasp import kernels
from avlib.perception.normals import kdtree, tangent_frames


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
    2b. fast accept: the star polygon through the farthest points of 16 coarse sectors lies inside the hull;
       if it surrounds the point at >= 13.68 mm the patch passes (most points of flat faces);
    3. a gap over 180 deg between consecutive sector points means the point lies on its patch's boundary
       (inscribed radius 0 there, so no circle within 4.32 mm of it can reach 13.68 mm): reject;
    4. exact hull of the sector points: drop reflex vertices until none is left (all rows at once, ragged
       arrays with prev/next pointers);
    5. f(c) = min over hull edges of the distance from c to the edge line (exact for a convex polygon):
       accept if f(0) >= r, reject if f(0) < r - 4.32 mm (f is 1-Lipschitz), otherwise decide exactly whether
       the hull eroded by r meets the 4.32 mm disc; only edges closer than r + 4.32 mm can matter.
    Each step is one helper below (`_box_neighbours`, `_sector_farthest`, `_star_accept`, `_surrounded_rows`,
    `_convex_hull`, `_circle_fits`).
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
    M = params.sectors
    rows, yl, zl = _box_neighbours(P, normals, cand, pairs, params)  # 1.
    rmax, VY, VZ = _sector_farthest(rows, yl, zl, nc, M)  # 2.
    accepted = _star_accept(rmax, VY, VZ, nc, M, r_need)  # 2b.
    out[accepted] = True
    rmax.reshape(nc, M)[accepted] = 0.0  # accepted rows leave the exact path
    flat = np.flatnonzero(rmax > 0)
    if len(flat) == 0:
        return out
    vy, vz, vrow = _surrounded_rows(VY[flat], VZ[flat], flat // M)  # 3.
    if len(vrow) == 0:
        return out
    live, nxt = _convex_hull(vy, vz, vrow, M)  # 4.
    urows, res = _circle_fits(vy, vz, vrow, live, nxt, nc, r_need, slack)  # 5.
    out[urows] = res
    return out


def _box_neighbours(P: np.ndarray, normals: np.ndarray, cand: np.ndarray, pairs: np.ndarray,
                    params: PatchParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Step 1: every neighbour of each candidate inside its patch box, in the candidate's tangent frame.

    P: (N,3) world m; normals: (N,3); cand: candidate point indices (row r = cand[r]); pairs: (K,2) point index
    pairs within the box's circumradius. Tangent frame of a row: x = its normal, (y, z) = tangent_frames(normal).
    Returns (row, y, z) per kept directed edge row -> neighbour, y and z in m (float32 products cast to float64;
    errors ~1e-7 m), for neighbours with |x| <= half_thickness and |y|, |z| <= half_size.
    """
    ht, hs = params.half_thickness, params.half_size
    nc = len(cand)
    row_of = np.full(len(P), -1)
    row_of[cand] = np.arange(nc)
    # points and each row's frame (normal, tangent y, z) by coordinate, float32 (errors ~1e-7 m)
    P32 = np.ascontiguousarray(P.T, dtype=np.float32)
    n = np.asarray(normals, float)[cand]
    ey, ez = tangent_frames(n)
    F = [np.ascontiguousarray(f.T, dtype=np.float32) for f in (n, ey, ez)]
    if (kernels.box_neighbours is not None and pairs.dtype == np.int64 and pairs.ndim == 2 and pairs.shape[1] == 2
            and type(ht) is float and type(hs) is float):  # Python floats: numpy compares float32 with them in float32
        return kernels.box_neighbours(pairs, row_of, P32, *F, np.float32(ht),
                                      np.float32(hs))  # compiled: the loop below, bit for bit
    # directed edges (row -> neighbour) in the row's tangent frame
    pa, pb = pairs[:, 0], pairs[:, 1]
    ra, rb = np.take(row_of, pa), np.take(row_of, pb)
    use = (ra >= 0) | (rb >= 0)
    pa, pb, ra, rb = pa[use], pb[use], ra[use], rb[use]
    d = [np.take(P32[k], pb) - np.take(P32[k], pa) for k in range(3)]  # a -> b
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
    return rows, yl, zl


def _sector_farthest(rows: np.ndarray, yl: np.ndarray, zl: np.ndarray, nc: int,
                     M: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Step 2: the farthest neighbour of each row in each of M angular sectors about the point (tangent frame).

    Returns flat (nc * M,) arrays indexed row * M + sector: rmax = squared radius (m^2, 0 = empty sector) and
    VY, VZ = the tangent coordinates (m) of that farthest neighbour.
    """
    rho2 = yl * yl + zl * zl  # squared radius: same farthest point, no sqrt
    sec = np.minimum(((np.arctan2(zl, yl) + math.pi) * (M / (2 * math.pi))).astype(np.int64), M - 1)
    key = rows * M + sec
    rmax = np.zeros(nc * M)
    if kernels.scatter_max is not None and key.dtype == np.int64 and rho2.dtype == np.float64:
        kernels.scatter_max(rmax, key, rho2)  # compiled np.maximum.at (which takes 1-2 ms here)
    else:
        np.maximum.at(rmax, key, rho2)
    win = np.flatnonzero((rho2 > 0) & (rho2 == np.take(rmax, key)))
    VY = np.zeros(nc * M)
    VZ = np.zeros(nc * M)
    kw = np.take(key, win)
    np.put(VY, kw, np.take(yl, win))
    np.put(VZ, kw, np.take(zl, win))
    return rmax, VY, VZ


def _star_accept(rmax: np.ndarray, VY: np.ndarray, VZ: np.ndarray, nc: int, M: int, r_need: float) -> np.ndarray:
    """Step 2b, fast accept (most points of flat faces): rows whose star polygon through the farthest point of
    each of 16 coarse sectors (groups of 4 sectors; M sectors if M is not a multiple of 4) lies inside the hull
    and surrounds the origin at >= r_need (m) everywhere. Returns the accepted row indices.
    """
    g = 4 if M % 4 == 0 else 1
    rm = rmax.reshape(nc, M // g, g)
    pick = (rm.argmax(axis=2) + np.arange(0, M, g)).reshape(-1) + np.repeat(np.arange(nc) * M, M // g)
    cflat = np.flatnonzero(rm.max(axis=2).reshape(-1) > 0)
    if not len(cflat):
        return np.zeros(0, np.int64)
    cy, cz, crow = VY[pick[cflat]], VZ[pick[cflat]], cflat // (M // g)
    _, cn, cst, _ = _segments(crow)
    cang = np.arctan2(cz, cy)
    cgap = np.where(cn == np.arange(len(cn)), 2 * math.pi, (cang[cn] - cang) % (2 * math.pi))
    cdist = _segment_distance(cy, cz, cy[cn], cz[cn])
    urow = crow[cst]
    acc = (np.maximum.reduceat(cgap, cst) < math.pi - 1e-9) & (np.minimum.reduceat(cdist, cst) >= r_need)
    return urow[acc]


def _surrounded_rows(vy: np.ndarray, vz: np.ndarray, vrow: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Step 3: keep the sector points (tangent m, sorted by row then sector) of rows whose point is surrounded:
    at least 3 sector points and no angular gap of 180 deg or more between consecutive ones (a point on its
    patch's boundary has inscribed radius 0 there). Returns the kept (vy, vz, vrow).
    """
    prev, nxt, starts, seg = _segments(vrow)
    ang = np.arctan2(vz, vy)
    gap = np.where(nxt == np.arange(len(nxt)), 2 * math.pi, (ang[nxt] - ang) % (2 * math.pi))
    seg_ok = (np.maximum.reduceat(gap, starts) < math.pi - 1e-9) & (np.diff(np.r_[starts, len(vrow)]) >= 3)
    keepv = seg_ok[seg]
    return vy[keepv], vz[keepv], vrow[keepv]


def _convex_hull(vy: np.ndarray, vz: np.ndarray, vrow: np.ndarray, M: int) -> tuple[np.ndarray, np.ndarray]:
    """Step 4: the exact convex hull of each row's sector points (tangent m, CCW by sector), all rows at once.

    Drops reflex (or straight) vertices for up to M rounds until none is left, re-linking the cyclic prev/next
    pointers by jumping over dropped vertices. Returns (live: the hull vertices, nxt: next-vertex pointers, valid
    at live vertices).
    """
    prev, nxt, _, _ = _segments(vrow)
    if kernels.hull_links is not None and vy.dtype == np.float64 and vz.dtype == np.float64:
        return kernels.hull_links(vy, vz, prev, nxt, M), nxt  # compiled: the rounds below, the same hulls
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
    return live, nxt


def _circle_fits(vy: np.ndarray, vz: np.ndarray, vrow: np.ndarray, live: np.ndarray, nxt: np.ndarray, nc: int,
                 r_need: float, slack: float) -> tuple[np.ndarray, np.ndarray]:
    """Step 5: per hull row, does a circle of radius r_need (m) centred within `slack` (m) of the point fit in
    the hull? Hull edges live -> nxt[live] (tangent m). Returns (rows, verdict per row).

    f(c) = min over edges of the distance from c to the edge line: accept if f(0) >= r_need, reject if
    f(0) < r_need - slack (f is 1-Lipschitz), otherwise decide exactly (`_decide_ambiguous`).
    """
    # hull edges live -> nxt[live], outward normals (CCW), distances from the origin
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
        _decide_ambiguous(res, amb, urows, erow, off, ny_, nz_, nc, r_need, slack)
    return urows, res


def _decide_ambiguous(res: np.ndarray, amb: np.ndarray, urows: np.ndarray, erow: np.ndarray, off: np.ndarray,
                      ny: np.ndarray, nz: np.ndarray, nc: int, r_need: float, slack: float) -> None:
    """Exact verdict (written into `res`) for the ambiguous rows `amb`: does the hull eroded by r_need meet the
    disc of radius `slack` about the point? Edges: row erow, offset off (m), unit outward normal (ny, nz).

    Only edges closer than r_need + slack can bind inside the disc; rows are grouped by their count of such
    edges so that each group is padded to a small common width.
    """
    amb_rows = np.flatnonzero(amb)
    amb_id = np.full(nc, -1)
    amb_id[urows[amb_rows]] = np.arange(len(amb_rows))
    sel = (amb_id[erow] >= 0) & (off < r_need + slack)
    eid = amb_id[erow[sel]]
    o_s, y_s, z_s = off[sel], ny[sel], nz[sel]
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
