"""Geometry helpers of the antipodal grasp synthesiser (docs/method.md M3.1, M3.3, M3.6, M3.7).

Everything is in metres, world frame (z up, robot base at the origin) unless a name says otherwise.
Nothing here knows about candidates or sorting; `avlib.grasp` builds on these functions.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Sequence

import numpy as np

from avlib.geometry import E_Z, cross
from avlib.grasp import kernels
from avlib.perception.normals import kdtree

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
    if (kernels.base_frames is not None and p1.shape == p2.shape and p1.ndim == 2 and p1.shape[1] == 3
            and p1.dtype == p2.dtype == np.float64):  # compiled: the numpy below, bit for bit
        return kernels.base_frames(np.ascontiguousarray(p1), np.ascontiguousarray(p2))
    y = p1 - p2
    y = y / np.linalg.norm(y, axis=1, keepdims=True)
    z = cross(y, E_Z)
    nz = np.linalg.norm(z, axis=1)
    ok = nz > 1e-3
    z = z / np.where(ok, nz, 1.0)[:, None]
    x = cross(y, z)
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


AXIS_BOX_HALF = 0.0125  # m: half the edge of the two axis-check cubes beside the contacts


@lru_cache(maxsize=4096)
def basic_finger_boxes(width: float, centre_z: float) -> tuple[Box, Box]:
    """The two axis-check boxes (tested at alpha = 0): 25 mm cubes just outside the contacts."""
    h = AXIS_BOX_HALF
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
            pts = np.compress(sel, self.points, axis=0)  # points[sel], contiguous, quicker for tall arrays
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


def axis_box_centres(R_base: np.ndarray, centres: np.ndarray, widths: np.ndarray) -> np.ndarray:
    """(K, 2, 3) world centres (m) of the two axis-check cubes at pitch 0 of K candidates: beside the contacts,
    along the closing axis (base frame y of R_base, (K,3,3)) at +-(width/2 + AXIS_BOX_HALF) from the centres."""
    return np.stack([centres + R_base[:, :, 1] * (s * (widths / 2 + AXIS_BOX_HALF))[:, None] for s in (1.0, -1.0)], 1)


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
        # the grasp funnel (complete when no candidate is free): candidates stopped by the two axis-check boxes
        # beside the contacts, and candidates whose every pitch collides with the gripper model
        self.n_axis_blocked = 0
        self.n_gripper_blocked = 0
        # candidates the pre-tests rejected at every pitch before their exact axis-box test: classified (axis or
        # gripper) once the search ends without a grasp, if `classify` is set (costs exact tests; off in episodes)
        self.classify = False
        self._deferred: list[tuple[np.ndarray, np.ndarray, float, np.ndarray]] = []
        self._n_deferred = 0  # deferred while `classify` is off: counted as gripper-blocked at the end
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
        # float32, rows grouped by coordinate: (3*B*A, 3), the x rows of every (box, pitch), then y, then z
        self._Mt = np.ascontiguousarray(np.transpose(rotT[None] / self._half[:, None, :, None], (2, 0, 1, 3))
                                        .reshape(-1, 3).astype(np.float32))

    # ---- helpers ----------------------------------------------------------------------------------------
    def _add_witnesses(self, pts: np.ndarray) -> None:
        """Most recent first, no duplicates (the finger allowance counts distinct points)."""
        w = np.concatenate([pts, self._wit])
        if kernels.first_distinct is not None and w.dtype == np.float64 and np.isfinite(w).all():
            self._wit = w[kernels.first_distinct(w, self.max_witnesses)]  # compiled: the same rows
            return
        _, first = np.unique(w, axis=0, return_index=True)
        self._wit = w[np.sort(first)[:self.max_witnesses]]

    def _witness_bad(self, Rb: np.ndarray, c: np.ndarray, w: np.ndarray) -> np.ndarray:
        """(K, A): some box of the pitch holds more than its allowance of witnesses. A pre-test, in float32: a
        witness counts only when inside by a margin of 1e-4 in box coordinates (u in [-1, 1]: 1 um on a 2 cm
        finger). A witness near a box lies within the reach (0.17 m) of the grasp centre, and 1/half <= 95 per m, so
        the terms of its u stay below 17 and their float32 rounding below 1e-5: a True is a true collision, and
        the exact tests decide the rest."""
        W = self._wit
        K, A, B = len(c), len(self.pitches), len(self._half)
        if len(W) == 0 or K == 0:
            return np.zeros((K, A), bool)
        lb = np.matmul(W[None] - c[:, None], Rb).astype(np.float32)  # (K, W, 3) base frame about the centre
        ctr = self._c0[None] + w[:, None, None] * self._c1[None]  # (K, B, 3)
        t = (np.array([0.0, 0.0, self.standoff]) - ctr) / self._half  # (K, B, 3)
        t = np.transpose(np.broadcast_to(t[:, :, None, :], (K, B, A, 3)), (0, 3, 1, 2)).reshape(K, 1, -1)
        u = np.abs(np.matmul(lb, self._Mt.T) + t.astype(np.float32))  # (K, W, 3*B*A): x of all, then y, z
        n = B * A
        m = np.float32(1.0 - 1e-4)
        inside = (u[..., :n] <= m) & (u[..., n:2 * n] <= m) & (u[..., 2 * n:] <= m)  # (K, W, B*A)
        counts = inside.sum(axis=1).reshape(K, B, A)
        return (counts > self._allowed[None, :, None]).any(axis=1)

    def _ball_status(self, centres: np.ndarray, r_in: float, r_out: float, allowed: int
                     ) -> tuple[np.ndarray, np.ndarray]:
        """(collides, free) for boxes of one kind with these centres (..., 3) (m), inscribed and circumscribed ball
        radii r_in, r_out (m) and point allowance `allowed`: the (allowed+1)-th nearest point lies within the
        inscribed ball / beyond the circumscribed ball. One k-NN query."""
        shp = centres.shape[:-1]
        d, _ = self.cloud.tree.query(centres.reshape(-1, 3), k=[int(allowed) + 1], distance_upper_bound=float(r_out))
        d = d[:, 0]
        return (d < r_in).reshape(shp), (d > r_out).reshape(shp)

    # ---- main loop ----------------------------------------------------------------------------------------
    def iter_free(self, R_base: np.ndarray, centres: np.ndarray, widths: np.ndarray, order: np.ndarray,
                  first_batch: int = 8, max_batch: int = 64, axis_lift: np.ndarray | None = None):
        """Yield (candidate index, pitch deg, world-from-hand 4x4) of the free (candidate, pitch) pairs, in the
        order of `order` then of the pitches. `axis_lift` (m per candidate, default 0) raises a candidate's two
        axis-check boxes along its base frame's x (up) above the contacts: a top-down pinch of a flat part
        (avlib.grasp.planar) needs the space beside and above its contacts free, not the space below them, which
        is the table."""
        cc, sz, fz = self.cloud, self.standoff, self.finger_z
        if cc.tree is None:  # nothing to collide with
            for k in order:
                for a in self.pitches:
                    yield int(k), a, hand_pose(R_base[k], centres[k], a, sz)
            return
        pos, nb = 0, first_batch
        r_b_in, r_b_out = AXIS_BOX_HALF * (1 - 1e-9), AXIS_BOX_HALF * math.sqrt(3) * (1 + 1e-9)
        while pos < len(order):
            ks = np.asarray(order[pos:pos + nb])
            pos += nb
            nb = min(2 * nb, max_batch)
            Rb, c, w = R_base[ks], centres[ks], widths[ks]
            ca = c if axis_lift is None else c + Rb[:, :, 0] * axis_lift[ks][:, None]  # axis boxes' centre
            side = axis_box_centres(Rb, ca, w)
            b_coll, b_free = self._ball_status(side, r_b_in, r_b_out, 0)
            live = np.flatnonzero(~b_coll.any(axis=1))
            self.n_axis_blocked += int(len(ks) - len(live))
            if len(live) == 0:
                continue
            ks, Rb, c, ca, w, b_free = ks[live], Rb[live], c[live], ca[live], w[live], b_free[live]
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
            # candidates the pre-tests reject at every pitch are only counted, in candidate order up to each
            # candidate that reaches the exact tests (the counts are read when a grasp is yielded)
            all_bad = bad.all(axis=1)
            axis_free = b_free.all(axis=1)
            blocked = np.r_[0, np.cumsum(all_bad & axis_free)]  # blocked[i]: among rows < i
            deferred = all_bad & ~axis_free
            n_deferred = np.r_[0, np.cumsum(deferred)]
            done = 0
            for i in [*np.flatnonzero(~all_bad).tolist(), len(ks)]:
                self.n_gripper_blocked += int(blocked[i] - blocked[done])
                if n_deferred[i] > n_deferred[done]:  # their exact axis test never ran: decided at the end
                    if self.classify:
                        self._deferred.extend((Rb[r], ca[r], float(w[r]), b_free[r])
                                              for r in done + np.flatnonzero(deferred[done:i]))
                    else:
                        self._n_deferred += int(n_deferred[i] - n_deferred[done])
                done = i + 1
                if i == len(ks):
                    break
                k = ks[i]
                wk = float(w[i])
                self.n_exact += 1
                if self._axis_collides(Rb[i], ca[i], wk, b_free[i]):
                    self.n_axis_blocked += 1
                    continue
                boxes = gripper_model_boxes(wk, fz, self.allowance)
                any_free = False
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
                        any_free = True
                        yield int(k), self.pitches[a_i], T
                if not any_free:
                    self.n_gripper_blocked += 1
        self._classify_deferred()

    def _classify_deferred(self) -> None:
        """Count the deferred candidates as axis- or gripper-blocked (exact axis-box test; `classify` only)."""
        for Rb, c, w, known_free in self._deferred:
            if self.classify and self._axis_collides(Rb, c, w, known_free):
                self.n_axis_blocked += 1
            else:
                self.n_gripper_blocked += 1
        self.n_gripper_blocked += self._n_deferred
        self._deferred = []
        self._n_deferred = 0

    def _axis_collides(self, Rb: np.ndarray, c: np.ndarray, w: float, known_free: np.ndarray) -> bool:
        """The exact test of the two axis-check boxes at alpha = 0 (base frame Rb, grasp centre c, width w in m),
        skipping the boxes the ball bounds already showed free (`known_free`, 2 bools)."""
        if known_free.all():
            return False
        T0 = hand_pose(Rb, c, 0.0, self.standoff)
        basic = basic_finger_boxes(w, self.standoff)
        return any(not known_free[j] and self.cloud.box_collides(T0, basic[j]) for j in range(2))
