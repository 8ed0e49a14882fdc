"""Antipodal parallel-jaw grasp synthesis on a fused cloud (paper 3.3; docs/method.md M3).

    state (object cloud, unexplored lattice, table height)
      -> normals + curvature (k = 10 covariance)             3.1
      -> object centroid (unexplored + object in the bbox)   3.2
      -> contact filter: curvature, contact patch, height    3.3
      -> pairs within the gripper width, quality >= 150      3.4 (+ single-point "thin" candidates)
      -> sort with the comparator of Algorithm 2             3.5
      -> gripper pose and box collision model per candidate  3.6, 3.7
      -> the first candidate that passes is the grasp        3.8
    Most searches that find nothing end before the patch test, with the same None (`_axis_blocks_all`; M3.7).

World frame, metres, degrees for angles. Hand frame: z = approach (palm -> fingertips), y = closing axis,
origin 0.1031 m (= finger_z_offset 0.0584 + 0.0447) behind the grasp centre along the approach.

Where we differ from the original on purpose (each is a config switch or documented at its function):
- normals point OUT of the object (unexplored-behind evidence, else away from the 3.2 centroid), not towards
  the robot base (`normal_orientation="origin"` restores that); quality and patch test ignore the sign;
- the contact-patch test is the exact continuous inscribed-circle question instead of a 1 mm raster and an
  OpenCV 5x5 distance transform (`avlib.grasp.patch.patch_ok`);
- the approach pitches are the paper's 22.5 deg steps, not the code's typos (`ORIGINAL_PITCHES_DEG`);
- a closing axis within ~0.06 deg of vertical has no gripper frame (3.6 degenerates): such candidates are
  skipped (they count in n_candidates; top-face thin candidates are the usual case);
- the sort feeds a deterministic numpy pre-order to Python's sort with the comparator (`sort_candidates`).
The collision test is exact (same verdict as transforming every point into every box; tested), only faster.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from functools import cmp_to_key
from typing import Callable, Literal, NamedTuple, Protocol

import numpy as np

from avlib.geometry import column_bounds, in_bounds
from avlib.grasp import kernels
from avlib.grasp.collision import (
    AXIS_BOX_HALF,
    Box,
    GripperChecker,
    axis_box_centres,
    base_frames,
    basic_finger_boxes,
    gripper_model_boxes,
    hand_pose,
    reach_radius,
)
from avlib.grasp.patch import PatchParams, patch_ok
from avlib.perception.normals import (
    NearPoints,
    any_near,
    kdtree,
    neighbour_offset,
    normals_and_curvature,
    orient_normals,
)

__all__ = ["FUNNEL_STAGES", "GraspConfig", "GraspInput", "Grasp", "Candidate", "synthesize", "grasp_before",
           "compare_candidates", "sort_candidates", "gripper_boxes", "points_in_gripper", "object_centroid",
           "contact_normals"]

# where "no grasp" comes from, in test order: too few object points; no point passes the height and curvature
# filter; none passes the contact-patch test; no antipodal pair and no thin candidate; no candidate has a gripper
# frame (closing axis vertical); every candidate is blocked by the two axis-check boxes beside its contacts; every
# remaining one collides with the gripper model at every approach pitch; the `accept` callback refused the rest
FUNNEL_STAGES: tuple[str, ...] = ("points", "height_curvature", "contact_patch", "pairs", "frame", "axis_boxes",
                                  "gripper_boxes", "accept")

PLANAR_AXIS_LIFT = 0.0125  # m: a planar pinch's 25 mm axis-check cubes start at the contact height
# the paper's intended list (-90 first, then alternating tilts in 22.5 deg steps); the original code has
# [-90, -68, -122, -45, -135, -22, -157] (typos: -68 for -67.5, -122 for -112.5, -22/-157 for -22.5/-157.5)
PAPER_PITCHES_DEG: tuple[float, ...] = (-90.0, -67.5, -112.5, -45.0, -135.0, -22.5, -157.5)
ORIGINAL_PITCHES_DEG: tuple[float, ...] = (-90.0, -68.0, -122.0, -45.0, -135.0, -22.0, -157.0)


class GraspInput(Protocol):
    """What `synthesize` reads; an `avlib.perception.EnvironmentState` is one, so is any simple object.

    object_points: (N,3) world m, the fused (voxelised) object cloud.
    unexplored_points: (M,3) world m, unexplored lattice points INCLUDING the layers below the table top
        (they are the table in the collision check).
    table_height: m, the table-top height (unexplored points below it count as table, not as unseen space).
    """

    object_points: np.ndarray
    unexplored_points: np.ndarray
    table_height: float


@dataclass(frozen=True)
class GraspConfig:
    """Grasp-synthesis settings; defaults are the paper's (docs/method.md M0.2, M3.3-M3.7)."""

    voxel: float = 0.0075  # m; added to contact distances (width) and the thin candidates' width
    k_normals: int = 10
    max_width: float = 0.08  # m
    min_quality: float = 150.0  # deg, GQ = 180 - (A + B)
    curvature_filter: bool = True
    curvature_factor: float = 2.0  # usable iff curvature <= factor x mean curvature
    patch_filter: bool = True
    patch_half_thickness: float = 0.005  # m, patch box half extent along the normal
    patch_half_size: float = 0.030  # m, patch box half extent in the tangent plane
    patch_disc_radius: float = 0.018  # m, int(13 sqrt 2) px at 1 mm/px
    patch_min_radius: float = 0.026 / 1.9  # m, inscribed circle needed (26 mm pad): 13.68 mm
    min_height: float = 0.01  # m above the object's lowest point
    # not in the paper: reject contacts whose k_normals nearest neighbours have their centroid farther than this
    # (m) from the point in its tangent plane; such one-sided neighbourhoods (the edge of the seen part of a
    # curved surface) tilt the normal by 10-20 deg (docs/method.md M3.3). None = off (the paper).
    max_neighbour_offset: float | None = None
    finger_z_offset: float = 0.0584  # m, hand origin -> finger base along the approach
    centre_beyond_finger_base: float = 0.0447  # m, finger base -> grasp centre (9.2 mm short of the tips)
    thin_candidates: bool = True
    # not in the paper (the robust preset): top-down pinches of the outline of the object's parts lower than
    # planar_max_height (m) above its lowest point, after the pairs (avlib.grasp.planar; docs/method.md M3.12)
    planar_candidates: bool = False
    planar_max_height: float = 0.03
    approach_pitches_deg: tuple[float, ...] = PAPER_PITCHES_DEG
    finger_allowance: int = 5  # points a finger box may contain
    normal_orientation: Literal["outward", "centroid", "origin"] = "outward"
    sort_line_tol: float = 0.01  # m (Algorithm 2 thresholds)
    sort_z_tol: float = 0.06  # m
    sort_distance_tol: float = 0.01  # m
    check_reachability: bool = False  # reachability is not done here: pass `accept=` to synthesize

    def __post_init__(self) -> None:  # checked here: a state proved grasp-less never reaches the orientation
        if self.normal_orientation not in ("outward", "centroid", "origin"):
            raise ValueError(f"unknown normal_orientation {self.normal_orientation!r}; use outward, centroid or origin")

    @property
    def standoff(self) -> float:
        """Hand origin -> grasp centre along the approach (0.1031 m)."""
        return self.finger_z_offset + self.centre_beyond_finger_base

    @property
    def patch(self) -> PatchParams:
        return PatchParams(self.patch_half_thickness, self.patch_half_size, self.patch_disc_radius,
                           self.patch_min_radius)


@dataclass(frozen=True, eq=False)
class Grasp:
    """A collision-free parallel-jaw grasp (world frame, m, deg)."""

    contacts: np.ndarray  # (2,3): p1, p2; the closing axis is unit(p1 - p2) up to the 3.6 sign flips
    width: float  # |p1 - p2| + voxel
    quality: float  # deg, 180 - (A + B)
    approach_pitch_deg: float  # alpha of 3.6
    hand_pose: np.ndarray  # (4,4) world-from-hand
    centre: np.ndarray  # (3,) (p1 + p2) / 2
    n_candidates: int  # candidates in the sorted list (pairs, planar pinches, thin)
    rank: int  # index of this candidate in that list
    axis_lift: float = 0.0  # m: its axis-check boxes' centre above the grasp centre (planar pinches, M3.12)

    @property
    def approach(self) -> np.ndarray:
        """Unit approach direction (palm -> fingertips)."""
        return self.hand_pose[:3, 2].copy()

    @property
    def closing_axis(self) -> np.ndarray:
        return self.hand_pose[:3, 1].copy()

    @property
    def is_thin(self) -> bool:
        """A single-point candidate (width = one voxel)."""
        return bool(self.quality == 180.0 and np.isclose(self.width, np.linalg.norm(
            self.contacts[0] - self.contacts[1]), atol=1e-12))

    def to_json(self) -> dict:
        return {"contacts": np.asarray(self.contacts, float).tolist(), "width": float(self.width),
                "quality": float(self.quality), "hand_pose": np.asarray(self.hand_pose, float).tolist(),
                "approach_pitch_deg": float(self.approach_pitch_deg), "n_candidates": int(self.n_candidates),
                "rank": int(self.rank), "centre": np.asarray(self.centre, float).tolist(),
                **({"axis_lift": float(self.axis_lift)} if self.axis_lift else {})}


# ---------------------------------------------------------------------------------------------------------
# 3.5 comparator


class Candidate(NamedTuple):
    """The four values Algorithm 2 looks at (m, m, m, deg) and the candidate's index."""

    line_distance: float  # horizontal distance grasp centre -> object centroid
    z: float  # grasp-centre height
    distance: float  # 3-D distance grasp centre -> object centroid
    quality: float
    index: int = -1


def grasp_before(a, b, line_tol: float = 0.01, z_tol: float = 0.06, dist_tol: float = 0.01) -> bool:
    """Algorithm 2 ("Approach 2" of compareGrasp): True iff candidate a goes before b."""
    if abs(a.line_distance - b.line_distance) <= line_tol:
        if abs(a.z - b.z) <= z_tol:
            if abs(a.distance - b.distance) <= dist_tol:
                return a.quality > b.quality
            return a.distance < b.distance
        return a.z > b.z
    return a.line_distance < b.line_distance


def compare_candidates(a, b, line_tol: float = 0.01, z_tol: float = 0.06, dist_tol: float = 0.01) -> int:
    """cmp-style wrapper of `grasp_before` for functools.cmp_to_key (-1: a first, 1: b first, 0: neither)."""
    return -1 if grasp_before(a, b, line_tol, z_tol, dist_tol) else int(grasp_before(b, a, line_tol, z_tol, dist_tol))


def _before_vec(L1, z1, d1, q1, L2, z2, d2, q2, lt, zt, dt) -> np.ndarray:
    """Vectorised grasp_before(1, 2) with the same float64 comparisons."""
    same_l = np.abs(L1 - L2) <= lt
    same_z = np.abs(z1 - z2) <= zt
    same_d = np.abs(d1 - d2) <= dt
    inner = np.where(same_d, q1 > q2, d1 < d2)
    mid = np.where(same_z, inner, z1 > z2)
    return np.where(same_l, mid, L1 < L2)


def sort_candidates(line_distance: np.ndarray, z: np.ndarray, distance: np.ndarray, quality: np.ndarray,
                    config: GraspConfig | None = None) -> np.ndarray:
    """Order (indices) of the candidates sorted with Algorithm 2 via functools.cmp_to_key.

    The comparator is not a strict weak ordering (its tolerances make "ties" intransitive), so the result of
    a comparison sort depends on the input order (the original's std::sort output cannot be reproduced,
    docs/method.md M3.5). We feed Python's sort a deterministic numpy pre-order (bucketed lexicographic:
    line distance in 1 cm steps, height in 6 cm steps descending, distance in 1 cm steps, quality descending)
    that the comparator mostly agrees with. The result is exactly
    sorted(pre-order, key=cmp_to_key(compare_candidates)); when no adjacent pair of the pre-order is inverted
    by the comparator (checked in numpy), CPython's sort would return the pre-order unchanged (one ascending
    run), so it is returned without calling it.
    """
    cfg = config or GraspConfig()
    lt, zt, dt = cfg.sort_line_tol, cfg.sort_z_tol, cfg.sort_distance_tol
    L, Z, D, Q = (np.asarray(a, float) for a in (line_distance, z, distance, quality))
    n = len(L)
    if n <= 1:
        return np.arange(n)
    pre = np.lexsort((-Q, np.floor(D / dt), -np.floor(Z / zt), np.floor(L / lt)))
    Ls, Zs, Ds, Qs = L[pre], Z[pre], D[pre], Q[pre]
    inv = _before_vec(Ls[1:], Zs[1:], Ds[1:], Qs[1:], Ls[:-1], Zs[:-1], Ds[:-1], Qs[:-1], lt, zt, dt)
    if not inv.any():
        return pre
    key = cmp_to_key(_index_cmp(L, Z, D, Q, lt, zt, dt))
    return np.fromiter(sorted(pre.tolist(), key=key), np.int64, n)


def _index_cmp(L, Z, D, Q, lt, zt, dt):
    """compare_candidates over candidate indices, inlined (one Python call per comparison)."""
    L, Z, D, Q = L.tolist(), Z.tolist(), D.tolist(), Q.tolist()

    def cmp(i: int, j: int) -> int:
        li, lj = L[i], L[j]
        if abs(li - lj) <= lt:
            zi, zj = Z[i], Z[j]
            if abs(zi - zj) <= zt:
                di, dj = D[i], D[j]
                if abs(di - dj) <= dt:
                    qi, qj = Q[i], Q[j]
                    return -1 if qi > qj else (1 if qj > qi else 0)
                return -1 if di < dj else (1 if dj < di else 0)
            return -1 if zi > zj else (1 if zj > zi else 0)
        return -1 if li < lj else (1 if lj < li else 0)

    return cmp


# ---------------------------------------------------------------------------------------------------------
# 3.1-3.2


def object_centroid(object_points: np.ndarray, unexplored_points: np.ndarray) -> np.ndarray:
    """Centroid of the (unexplored + object) points inside the object cloud's axis-aligned bbox (3.2)."""
    P = np.asarray(object_points, float)
    U = np.asarray(unexplored_points, float).reshape(-1, 3)
    lo, hi = column_bounds(P)
    inside = in_bounds(U, lo, hi)
    return np.concatenate([P, np.compress(inside, U, axis=0)]).mean(axis=0)


def contact_normals(state: GraspInput, config: GraspConfig | None = None
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(normals oriented as config.normal_orientation, curvature, object centroid) of the object cloud."""
    cfg = config or GraspConfig()
    P = np.asarray(state.object_points, float).reshape(-1, 3)
    U = np.asarray(state.unexplored_points, float).reshape(-1, 3)
    n, curv = normals_and_curvature(P, cfg.k_normals)
    centroid = object_centroid(P, U)
    return _orient(P, n, U, float(state.table_height), centroid, cfg), curv, centroid


def _orient(P, n, U, table_height, centroid, cfg: GraspConfig, near_u: NearPoints | None = None) -> np.ndarray:
    mode = cfg.normal_orientation
    if mode == "origin":  # the original (PCL default viewpoint): towards the robot base
        flip = np.einsum("ij,ij->i", n, -P) < 0
        n = n.copy()
        n[flip] *= -1
        return n
    if mode == "centroid":
        return orient_normals(P, n, centroid, None, cfg.voxel)
    if mode == "outward":
        near = near_u if near_u is not None else NearPoints(U, 1.5 * cfg.voxel)
        return orient_normals(P, n, centroid, near, cfg.voxel, zmin=table_height)  # the points of U above the table
    raise ValueError(f"unknown normal_orientation {mode!r}; use 'outward', 'centroid' or 'origin'")


# ---------------------------------------------------------------------------------------------------------
# synthesis


def synthesize(state: GraspInput, config: GraspConfig | None = None,
               accept: Callable[[Grasp], bool] | None = None, info: dict | None = None) -> Grasp | None:
    """The first candidate (in Algorithm 2 order: pairs, then outline pinches when `planar_candidates` is on, then
    thin candidates) with a collision-free gripper
    pose, or None. `accept(grasp)` (e.g. a reachability check) is consulted for each collision-free
    (candidate, pitch) before it is accepted; False moves on to the next pitch, then the next candidate.
    `info`, if given, is filled with counts and stage timings (s), and `info["stage"]`: "chosen" when a grasp is
    returned, else the stage that removed the last candidates (FUNNEL_STAGES, in test order). With `info` a
    failed search also runs the exact axis-box test of the candidates the pre-tests rejected at every pitch, so
    that each is counted where the documented test order removes it (the grasp is the same either way)."""
    cfg = config or GraspConfig()
    if cfg.check_reachability and accept is None:
        raise ValueError("GraspConfig.check_reachability is set but grasp synthesis does no reachability "
                         "check itself: pass accept=<callable(Grasp) -> bool> (e.g. a Panda IK test)")
    t0 = time.perf_counter()
    funnel = info is not None  # the caller reads the funnel: classify every blocked candidate exactly
    info = info if info is not None else {}
    P = np.asarray(state.object_points, float).reshape(-1, 3)
    U = np.asarray(state.unexplored_points, float).reshape(-1, 3)
    info.update(n_points=len(P), n_curvature_height_ok=0, n_usable=0, n_pairs=0, n_planar=0, n_thin=0,
                n_candidates=0, n_frame_ok=0, n_axis_blocked=0, n_gripper_blocked=0, n_rejected=0, n_checked=0, rank=-1,
                stage="points")
    if len(P) < max(3, cfg.k_normals // 2):
        info["t_total"] = time.perf_counter() - t0
        return None
    th = float(state.table_height)

    # 3.1, the height and curvature filter of 3.3 and the no-grasp proof: none depends on the normals' signs
    normals, curv = normals_and_curvature(P, cfg.k_normals)
    near_u = NearPoints(U, 1.5 * cfg.voxel)  # the orientation's counts and the proof's axis-cube test
    ok = _height_curvature_ok(P, normals, curv, cfg)
    info["n_curvature_height_ok"] = int(ok.sum())
    if (not funnel and cfg.patch_filter and not cfg.planar_candidates
            and _axis_blocks_all(P, U, normals, ok, cfg, near_u)):
        info["stage"] = "axis_boxes"  # proved without the contact-patch test (`_axis_blocks_all`)
        info["t_total"] = time.perf_counter() - t0
        return None
    centroid = object_centroid(P, U)  # 3.2, and the orientation (skipped by a proved "no grasp")
    normals = _orient(P, normals, U, th, centroid, cfg, near_u)
    t1 = time.perf_counter()
    # 3.3, the contact-patch test
    usable = _usable_contacts(P, normals, ok, cfg)
    info["n_usable"] = len(usable)
    t2 = time.perf_counter()

    # 3.4 pairs
    p1s, p2s, ws, qs = _antipodal_pairs(P, normals, usable, cfg)
    n_pairs = len(qs)
    t3 = time.perf_counter()
    # 3.5 sort, then the thin candidates
    p1s, p2s, ws, qs = _sorted_pairs(p1s, p2s, ws, qs, centroid, cfg)
    n_planar = 0
    if cfg.planar_candidates:
        from avlib.grasp.planar import planar_pairs

        pl = _sorted_pairs(*planar_pairs(P, cfg.voxel, cfg.max_width, cfg.min_quality, cfg.min_height,
                                         cfg.planar_max_height), centroid, cfg)
        n_planar = len(pl[3])
        p1s, p2s, ws, qs = (np.concatenate([a, b]) for a, b in zip((p1s, p2s, ws, qs), pl))
    if cfg.thin_candidates and len(usable):
        p1s, p2s, ws, qs = _append_thin_candidates(p1s, p2s, ws, qs, P[usable], normals[usable], cfg.voxel)
    n_cand = len(qs)
    info.update(n_pairs=n_pairs, n_planar=n_planar, n_thin=n_cand - n_pairs - n_planar, n_candidates=n_cand)
    lift = None
    if n_planar:  # the planar pinches' axis-check boxes sit beside and above their contacts
        lift = np.zeros(n_cand)
        lift[n_pairs:n_pairs + n_planar] = PLANAR_AXIS_LIFT
    t4 = time.perf_counter()
    info.update(t_normals=t1 - t0, t_patch=t2 - t1, t_pairs=t3 - t2, t_sort=t4 - t3)
    if n_cand == 0:
        info["stage"] = ("height_curvature" if info["n_curvature_height_ok"] == 0 else
                         "contact_patch" if info["n_usable"] == 0 else "pairs")
        info["t_collision"] = 0.0
        info["t_total"] = time.perf_counter() - t0
        return None

    # 3.6-3.7
    grasp = _first_collision_free(P, U, p1s, p2s, ws, qs, cfg, accept, info, th, funnel, lift)
    t5 = time.perf_counter()
    info.update(t_collision=t5 - t4, t_total=t5 - t0)
    return grasp


# a candidate list: contacts p1s (n,3) and p2s (n,3) world m, widths (n,) m, qualities (n,) deg
CandidateArrays = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def _height_curvature_ok(P: np.ndarray, normals: np.ndarray, curv: np.ndarray, cfg: GraspConfig) -> np.ndarray:
    """3.3 before the contact-patch test: a mask over the object cloud P (world m) of the points at least
    cfg.min_height above its lowest point with curvature <= curvature_factor x the mean (and, with
    max_neighbour_offset, a centred neighbourhood). The same mask bit for bit whatever the normals' signs."""
    ok = P[:, 2] >= P[:, 2].min() + cfg.min_height
    if cfg.curvature_filter:
        ok &= curv <= cfg.curvature_factor * curv.mean()
    if cfg.max_neighbour_offset is not None and ok.any():
        idx = np.flatnonzero(ok)
        ok[idx] = neighbour_offset(P, normals, idx, cfg.k_normals) <= cfg.max_neighbour_offset
    return ok


def _usable_contacts(P: np.ndarray, normals: np.ndarray, ok: np.ndarray, cfg: GraspConfig) -> np.ndarray:
    """3.3: indices of the usable contact points: those of the mask `ok` (`_height_curvature_ok`) that pass the
    contact-patch test (when cfg.patch_filter is on)."""
    ok = ok.copy()
    if cfg.patch_filter and ok.any():
        pp = cfg.patch
        r = math.sqrt(pp.half_thickness ** 2 + 2 * pp.half_size ** 2)
        idx = np.flatnonzero(ok)
        ok[idx] = patch_ok(P, normals, idx, pp, pairs=kdtree(P).query_pairs(r, output_type="ndarray"))
    return np.flatnonzero(ok)


def _axis_blocks_all(P: np.ndarray, U: np.ndarray, normals: np.ndarray, ok: np.ndarray, cfg: GraspConfig,
                     near_u: NearPoints | None = None) -> bool:
    """True when no candidate can pass its axis-box test, proved before the contact-patch test: the points of
    `ok` (a superset of the usable contacts) form no antipodal pair, and each of their thin candidates (those
    with a gripper frame) has a point of the collision cloud (unexplored U + object P, world m) within the
    inscribed ball of one of its two axis-check cubes. The usable contacts' candidates are then some of these
    thin candidates (a pair of usable points would be a pair of `ok` points; a thin candidate depends only on its
    point), and each is blocked in `GripperChecker.iter_free` by the same ball test, so synthesis finds no grasp:
    the same None as the full search, without the patch test. False when that cannot be shown (most often: a
    pair exists), and then the full search runs. Not used with planar candidates (they come from P alone).
    The normals' signs do not matter (docs/method.md M3.7): `synthesize` asks before orienting them."""
    H = np.flatnonzero(ok)
    if kernels.pair_may_exist is not None:  # compiled: every pair, with margins (False: the call below finds none)
        if len(H) >= 2 and kernels.pair_may_exist(P[H], normals[H], cfg.max_width - cfg.voxel + 1e-9, cfg.voxel,
                                                  cfg.max_width, cfg.min_quality):
            return False
    elif len(_antipodal_pairs(P, normals, H, cfg, slack=1e-9)[3]):
        return False
    if not cfg.thin_candidates or len(H) == 0:
        return True
    p1s, p2s, ws, _ = _append_thin_candidates(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0), P[H],
                                              normals[H], cfg.voxel)
    R, valid = base_frames(p1s, p2s)
    if not valid.any():
        return True
    side = axis_box_centres(R[valid], 0.5 * (p1s + p2s)[valid], ws[valid])  # (K, 2, 3)
    r_in = AXIS_BOX_HALF * (1 - 1e-9)
    centres = side.reshape(-1, 3)
    hit = any_near((near_u if near_u is not None else NearPoints(U, 1.5 * cfg.voxel), NearPoints(P, r_in)),
                   centres, r_in)  # the grids give the k-d tree's answer below, or None
    if hit is not None:
        return bool(hit.reshape(-1, 2).any(axis=1).all())
    cloud = np.concatenate([U, P])
    lo, hi = column_bounds(centres)
    cloud = cloud[in_bounds(cloud, lo - r_in, hi + r_in)]  # every point within r_in of a cube centre
    if len(cloud) == 0:
        return False
    d, _ = kdtree(cloud).query(centres, k=[1], distance_upper_bound=r_in)
    return bool((d[:, 0] < r_in).reshape(-1, 2).any(axis=1).all())


def _antipodal_pairs(P: np.ndarray, normals: np.ndarray, usable: np.ndarray, cfg: GraspConfig,
                     slack: float = 0.0) -> CandidateArrays:
    """3.4: the antipodal pairs of usable points (world m): distance + voxel <= max_width and quality
    GQ = 180 - (A + B) >= min_quality (deg; A, B = angles between the pair axis and either normal, sign ignored).

    Returns (p1s, p2s, widths = distance + voxel (m), qualities (deg)), in k-d tree pair order (unsorted).
    `slack` (m) widens the k-d tree's search radius (the exact width test after it is unchanged), so that the
    result holds every pair the unwidened search of any subset of `usable` could return.
    """
    v = cfg.voxel
    p1s, p2s, ws, qs = np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0)
    if len(usable) < 2:
        return p1s, p2s, ws, qs
    Pu, Nu = P[usable], normals[usable]
    pr = kdtree(Pu).query_pairs(cfg.max_width - v + slack, output_type="ndarray")
    if not len(pr):
        return p1s, p2s, ws, qs
    i, j = pr[:, 0], pr[:, 1]
    # float32 pre-filter with a generous margin (both angles <= 180 - min_quality), exact float64 after
    c2 = math.cos(math.radians(min(90.0, max(0.0, 180.0 - cfg.min_quality)))) ** 2 * (1 - 1e-3)
    P32 = np.ascontiguousarray(Pu.T, dtype=np.float32)
    N32 = np.ascontiguousarray(Nu.T, dtype=np.float32)
    d = [np.take(P32[k], j) - np.take(P32[k], i) for k in range(3)]
    d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
    ca = d[0] * np.take(N32[0], i) + d[1] * np.take(N32[1], i) + d[2] * np.take(N32[2], i)
    keep = ca * ca >= c2 * d2
    i, j, d, d2 = i[keep], j[keep], [x[keep] for x in d], d2[keep]
    cb = d[0] * np.take(N32[0], j) + d[1] * np.take(N32[1], j) + d[2] * np.take(N32[2], j)
    keep = cb * cb >= c2 * d2
    i, j = i[keep], j[keep]
    d = Pu[j] - Pu[i]
    dist = np.sqrt(np.einsum("ij,ij->i", d, d))
    keep = (dist > 0) & (dist + v <= cfg.max_width)
    i, j, d, dist = i[keep], j[keep], d[keep], dist[keep]
    ca = np.abs(np.einsum("ij,ij->i", d, Nu[i])) / dist
    cb = np.abs(np.einsum("ij,ij->i", d, Nu[j])) / dist
    A = np.degrees(np.arccos(np.clip(ca, 0.0, 1.0)))
    B = np.degrees(np.arccos(np.clip(cb, 0.0, 1.0)))
    q = 180.0 - (A + B)
    keep = q >= cfg.min_quality
    return Pu[i[keep]], Pu[j[keep]], dist[keep] + v, q[keep]


def _sorted_pairs(p1s: np.ndarray, p2s: np.ndarray, ws: np.ndarray, qs: np.ndarray, centroid: np.ndarray,
                  cfg: GraspConfig) -> CandidateArrays:
    """3.5: the pairs in Algorithm 2 order (`sort_candidates`) of their centres' horizontal distance, height and
    3-D distance to the object centroid (world m) and their quality; empty (0,3)/(0,) arrays if there are none."""
    if not len(qs):
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0)
    c = 0.5 * (p1s + p2s)
    L = np.hypot(c[:, 0] - centroid[0], c[:, 1] - centroid[1])
    D = np.linalg.norm(c - centroid, axis=1)
    order = sort_candidates(L, c[:, 2], D, qs, cfg)
    return p1s[order], p2s[order], ws[order], qs[order]


def _append_thin_candidates(p1s: np.ndarray, p2s: np.ndarray, ws: np.ndarray, qs: np.ndarray, points: np.ndarray,
                            normals: np.ndarray, voxel: float) -> CandidateArrays:
    """The single-point "thin" candidates after the pairs: each usable point (world m) as a pair half a voxel
    either side of it along its normal, width one voxel (m), quality 180 deg."""
    p1s = np.concatenate([p1s, points + 0.5 * voxel * normals])
    p2s = np.concatenate([p2s, points - 0.5 * voxel * normals])
    ws = np.concatenate([ws, np.full(len(points), voxel)])
    qs = np.concatenate([qs, np.full(len(points), 180.0)])
    return p1s, p2s, ws, qs


def _first_collision_free(P, U, p1s, p2s, ws, qs, cfg: GraspConfig, accept, info: dict,
                          low_z: float, classify: bool = False, axis_lift: np.ndarray | None = None) -> Grasp | None:
    n_cand = len(qs)
    centres = 0.5 * (p1s + p2s)
    sz, fz = cfg.standoff, cfg.finger_z_offset
    reach = reach_radius(list(basic_finger_boxes(cfg.max_width, sz)) +
                         list(gripper_model_boxes(cfg.max_width, fz, 0)), sz) + 1e-6
    cloud = np.concatenate([U, P])
    lo, hi = column_bounds(centres)
    lo, hi = lo - reach, hi + reach
    cloud = np.compress(in_bounds(cloud, lo, hi), cloud, axis=0)  # cloud[mask], quicker for tall arrays
    checker = GripperChecker(cloud, sz, fz, cfg.finger_allowance, cfg.approach_pitches_deg, low_z)
    checker.classify = classify
    R_all, valid = base_frames(p1s, p2s)
    n_rejected = 0

    def funnel(stage: str) -> None:
        info.update(n_frame_ok=int(valid.sum()), n_axis_blocked=checker.n_axis_blocked,
                    n_gripper_blocked=checker.n_gripper_blocked, n_rejected=n_rejected, n_checked=checker.n_exact,
                    n_box_tests=checker.cloud.n_box_tests, stage=stage)

    for k, alpha, T in checker.iter_free(R_all, centres, ws, np.flatnonzero(valid), axis_lift=axis_lift):
        g = Grasp(np.stack([p1s[k], p2s[k]]), float(ws[k]), float(qs[k]), alpha, T, centres[k].copy(), n_cand, k,
                  0.0 if axis_lift is None else float(axis_lift[k]))
        if accept is None or accept(g):
            funnel("chosen")
            info["rank"] = k
            return g
        n_rejected += 1
    # no grasp: the stage that removed the last candidates, in test order
    n_valid = int(valid.sum())
    funnel("frame" if n_valid == 0 else "axis_boxes" if checker.n_axis_blocked >= n_valid else
           "gripper_boxes" if checker.n_axis_blocked + checker.n_gripper_blocked >= n_valid else "accept")
    return None


# ---------------------------------------------------------------------------------------------------------
# visualisation / checking helpers


def gripper_boxes(grasp: Grasp, config: GraspConfig | None = None, include_basic: bool = False
                  ) -> list[tuple[str, np.ndarray, np.ndarray, np.ndarray]]:
    """(name, world_from_box 4x4, min, max) of the collision boxes at the grasp's pose (hand frame bounds).

    include_basic adds the two axis-check boxes, whose frame is the alpha = 0 hand frame.
    """
    cfg = config or GraspConfig()
    T = np.asarray(grasp.hand_pose, float)
    out = [(b.name, T.copy(), np.asarray(b.lo), np.asarray(b.hi))
           for b in gripper_model_boxes(grasp.width, cfg.finger_z_offset, cfg.finger_allowance)]
    if include_basic:
        from avlib.grasp.collision import rot_y

        sz = cfg.standoff
        Rb = T[:3, :3] @ rot_y(math.radians(grasp.approach_pitch_deg)).T
        T0 = hand_pose(Rb, np.asarray(grasp.centre, float) + grasp.axis_lift * Rb[:, 0], 0.0, sz)
        out += [(b.name, T0, np.asarray(b.lo), np.asarray(b.hi)) for b in basic_finger_boxes(grasp.width, sz)]
    return out


def points_in_gripper(grasp: Grasp, points: np.ndarray, config: GraspConfig | None = None,
                      include_basic: bool = False, shrink: float = 0.0) -> dict[str, int]:
    """Number of `points` (world, m) inside each collision box of the grasp, every box shrunk by `shrink` (m) on
    each side (a point must lie deeper than `shrink` inside a box to count)."""
    pts = np.asarray(points, float).reshape(-1, 3)
    out = {}
    for name, T, lo, hi in gripper_boxes(grasp, config, include_basic):
        local = (pts - T[:3, 3]) @ T[:3, :3]
        box = Box(name, tuple(np.asarray(lo) + shrink), tuple(np.asarray(hi) - shrink))
        out[name] = int(np.count_nonzero(box.contains(local)))
    return out
