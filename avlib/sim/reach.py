"""Franka Panda reachability of grasp poses (docs/method.md M3.9; off by default in the paper's simulation).

`PandaReach` loads pybullet_data's `franka_panda/panda.urdf` with a fixed base at the world origin (base frame =
world frame; the table-top centre is at (0.45, 0, 0.125)) in its own pybullet DIRECT client and answers
"is there a collision-free IK solution that puts the hand at this pose?".

Frame mapping (identity): our hand frame (z = approach, y = closing axis, origin = hand origin, 0.1031 m behind
the grasp centre) IS the URDF's `panda_hand` link frame (link index 8: the flange `panda_link8` rotated -45 deg
about z; the fingers slide along its y axis from z = 0.0584, the tips reach z = 0.1123). IK targets that link's
URDF frame (getLinkState's worldLinkFramePosition/Orientation, not its inertial frame). A parallel-jaw hand is
symmetric under a 180 deg turn about the approach axis, so with `symmetric=True` (default) the pose rotated by
180 deg about hand z is tried too (the Panda's joint 7 cannot turn a full circle).

IK: pybullet's damped-least-squares `calculateInverseKinematics` on the hand link with position + orientation,
iterated from several seeds (the Panda "ready" pose, then random configurations from a fixed-seed generator,
so answers are deterministic), clamped to the Panda's soft joint limits, then checked by forward kinematics
against tol_pos / tol_rot_deg. A solution also has to be collision-free: links 1-7 and the hand (not the
fingers) against the table box and the mounting plane z = 0 (the robot stands on it: anything below is
unreachable), and non-adjacent arm links against each other.
`check_grasp` checks the grasp pose and the pre-grasp 10 cm back along the approach (seeded from the grasp
solution so both lie on the same arm branch).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from avlib.config import TableConfig
from avlib.sim.client import PybulletOwner

if TYPE_CHECKING:
    from avlib.sim.trial import GraspPose

ARM_JOINTS = tuple(range(7))
HAND_LINK = 8  # panda_hand
FINGER_LINKS = (9, 10)
# the Panda's (soft) joint limits, rad (franka_panda/panda.urdf safety_controller)
LOWER = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
UPPER = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
READY = np.array([0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4])
PREGRASP_BACKOFF = 0.10
# link pairs never checked against each other (adjacent in the chain; link 7 = panda_link8 has no geometry)
_ADJACENT = {(-1, 0), (0, 1), (1, 2), (2, 3), (3, 4), (4, 5), (5, 6), (6, 8), (8, 9), (8, 10), (9, 10),
             (6, 9), (6, 10), (-1, 1), (4, 6)}
_COLLIDE_LINKS = tuple(range(7)) + (HAND_LINK,)


def _mat(pos, quat) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(quat).as_matrix()
    T[:3, 3] = pos
    return T


def _quat(R: np.ndarray) -> list[float]:
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(R).as_quat().tolist()


def _rot_err_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    c = (np.trace(Ra.T @ Rb) - 1.0) / 2.0
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))


class PandaReach(PybulletOwner):
    """Panda IK reachability checker in its own pybullet DIRECT client. Use as a context manager or close()."""

    def __init__(self, table: TableConfig | None = TableConfig(), floor_z: float | None = 0.0, restarts: int = 8,
                 seed: int = 0, symmetric: bool = True, self_collision: bool = True):
        import pybullet as pb
        import pybullet_data

        self._pb = pb
        self.restarts, self.seed, self.symmetric = int(restarts), int(seed), bool(symmetric)
        self.self_collision = self_collision
        urdf = Path(pybullet_data.getDataPath()) / "franka_panda" / "panda.urdf"
        if not urdf.is_file():
            raise RuntimeError(f"{urdf} is missing; reinstall pybullet (pip install --force-reinstall pybullet)")
        self.client = pb.connect(pb.DIRECT)
        self._closed = False
        c = self.client
        self.robot = pb.loadURDF(str(urdf), [0, 0, 0], [0, 0, 0, 1], useFixedBase=True, physicsClientId=c)
        self.obstacles: list[tuple[str, int]] = []
        if table is not None:
            half = np.asarray(table.size, float) / 2
            centre = np.asarray(table.centre, float) - [0, 0, half[2]]
            col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half.tolist(), physicsClientId=c)
            self.obstacles.append(("table", pb.createMultiBody(0, col, -1, centre.tolist(), physicsClientId=c)))
        if floor_z is not None:
            col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[3, 3, 0.5], physicsClientId=c)
            self.obstacles.append(("floor", pb.createMultiBody(0, col, -1, [0, 0, floor_z - 0.5],
                                                               physicsClientId=c)))
        self._n_dof = sum(1 for j in range(pb.getNumJoints(self.robot, physicsClientId=c))
                          if pb.getJointInfo(self.robot, j, physicsClientId=c)[2] != pb.JOINT_FIXED)
        self._pairs = [(a, b) for a in (-1,) + _COLLIDE_LINKS for b in _COLLIDE_LINKS
                       if a < b and (a, b) not in _ADJACENT]
        extra = self._n_dof - 7  # the two finger joints
        self._ll = LOWER.tolist() + [0.0] * extra
        self._ul = UPPER.tolist() + [0.04] * extra
        self._jr = (UPPER - LOWER).tolist() + [0.04] * extra
        self.last_q: np.ndarray | None = None
        self.last_reason = ""

    # ---- kinematics -----------------------------------------------------------------------------------------
    def set_q(self, q: np.ndarray) -> None:
        for j, v in zip(ARM_JOINTS, q):
            self._pb.resetJointState(self.robot, j, float(v), physicsClientId=self.client)
        for j in FINGER_LINKS:
            self._pb.resetJointState(self.robot, j, 0.04, physicsClientId=self.client)

    def fk(self, q: np.ndarray) -> np.ndarray:
        """World-from-hand (4x4) for arm joints q (7,)."""
        self.set_q(q)
        st = self._pb.getLinkState(self.robot, HAND_LINK, computeForwardKinematics=True,
                                   physicsClientId=self.client)
        return _mat(st[4], st[5])

    def _collision(self) -> str:
        pb, c = self._pb, self.client
        pb.performCollisionDetection(physicsClientId=c)
        for name, body in self.obstacles:
            for link in _COLLIDE_LINKS:
                if pb.getClosestPoints(self.robot, body, 0.0, linkIndexA=link, physicsClientId=c):
                    part = "hand" if link == HAND_LINK else f"link {link + 1}"
                    return f"arm ({part}) collides with the {name}"
        if self.self_collision:
            for a, b in self._pairs:
                if pb.getClosestPoints(self.robot, self.robot, 0.0, linkIndexA=a, linkIndexB=b,
                                       physicsClientId=c):
                    return f"arm self-collision (links {a + 1} and {b + 1})"
        return ""

    def _solve_from(self, q0: np.ndarray, T: np.ndarray, tol_pos: float, tol_rot: float):
        """pybullet null-space IK (joint limits, rest pose = the seed), iterated from seed q0; best (q, ep, er)."""
        pb, c = self._pb, self.client
        pos, quat = T[:3, 3].tolist(), _quat(T[:3, :3])
        q = np.clip(q0, LOWER, UPPER)
        best = (math.inf, q, math.inf, math.inf)
        for _ in range(6):
            self.set_q(q)
            sol = pb.calculateInverseKinematics(self.robot, HAND_LINK, pos, quat, lowerLimits=self._ll,
                                                upperLimits=self._ul, jointRanges=self._jr,
                                                restPoses=list(q) + [0.04] * (self._n_dof - 7),
                                                maxNumIterations=100, residualThreshold=1e-6, physicsClientId=c)
            q = np.clip(np.asarray(sol[:7], float), LOWER, UPPER)
            Tq = self.fk(q)
            ep, er = float(np.linalg.norm(Tq[:3, 3] - T[:3, 3])), _rot_err_deg(Tq[:3, :3], T[:3, :3])
            score = ep / tol_pos + er / tol_rot
            if score < best[0]:
                best = (score, q.copy(), ep, er)
            if ep <= tol_pos * 0.1 and er <= tol_rot * 0.1:
                break
        _, q, ep, er = best
        return q, ep, er

    def ik(self, hand_pose: np.ndarray, tol_pos: float = 0.01, tol_rot_deg: float = 5.0,
           seeds: list[np.ndarray] | None = None) -> np.ndarray | None:
        """Collision-free arm joints (7,) reaching hand_pose exactly as given (no symmetric flip), else None."""
        T = np.asarray(hand_pose, float)
        rng = np.random.default_rng(self.seed)
        cands = list(seeds or []) + [READY] + [rng.uniform(LOWER, UPPER) for _ in range(self.restarts)]
        reason = "no IK solution"
        for q0 in cands:
            q, ep, er = self._solve_from(np.asarray(q0, float), T, tol_pos, tol_rot_deg)
            if ep > tol_pos or er > tol_rot_deg:
                continue
            self.set_q(q)
            col = self._collision()
            if col:
                reason = col
                continue
            self.last_reason = ""
            return q
        self.last_reason = reason
        return None

    # ---- public ---------------------------------------------------------------------------------------------
    def _variants(self, T: np.ndarray) -> list[np.ndarray]:
        if not self.symmetric:
            return [T]
        flip = np.diag([-1.0, -1.0, 1.0, 1.0])  # 180 deg about hand z
        return [T, T @ flip]

    def check_pose(self, hand_pose: np.ndarray, tol_pos: float = 0.01, tol_rot_deg: float = 5.0,
                   pregrasp: bool = True) -> tuple[bool, str]:
        """(ok, reason) for a hand pose and (pregrasp=True) the pose 10 cm back along its approach."""
        T = np.asarray(hand_pose, float)
        if T.shape != (4, 4) or not np.isfinite(T).all():
            raise ValueError("hand_pose must be a finite 4x4 world-from-hand matrix")
        dist = float(np.linalg.norm(T[:3, 3]))
        if dist > 1.3:  # the Panda reaches ~0.855 m from joint 2 (0.333 m above the base) plus the hand
            return False, f"grasp pose unreachable ({dist:.2f} m from the robot base)"
        reasons = []
        for V in self._variants(T):
            q = self.ik(V, tol_pos, tol_rot_deg)
            if q is None:
                reasons.append(f"grasp pose unreachable ({self.last_reason})")
                continue
            if pregrasp:
                qp = self.ik(V @ _back(PREGRASP_BACKOFF), tol_pos, tol_rot_deg, seeds=[q])
                if qp is None:
                    reasons.append(f"pre-grasp pose unreachable ({self.last_reason})")
                    continue
            self.last_q = q
            return True, "ok"
        return False, "; ".join(dict.fromkeys(reasons))

    def reachable(self, hand_pose: np.ndarray, tol_pos: float = 0.01, tol_rot_deg: float = 5.0) -> bool:
        """True iff both the hand pose and the pre-grasp 10 cm back along the approach have collision-free IK."""
        return self.check_pose(hand_pose, tol_pos, tol_rot_deg)[0]

    def check_grasp(self, grasp: GraspPose, tol_pos: float = 0.01, tol_rot_deg: float = 5.0) -> tuple[bool, str]:
        """(ok, reason) for a grasp object with `hand_pose` (world-from-hand 4x4)."""
        return self.check_pose(grasp.hand_pose, tol_pos, tol_rot_deg)



def _back(d: float) -> np.ndarray:
    T = np.eye(4)
    T[2, 3] = -d
    return T
