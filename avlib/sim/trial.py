"""Physics grasp trial: a free-floating Franka Panda hand approaches, closes, lifts, rotates and shakes the object.

`try_grasp(scene, grasp)` rebuilds the scene in a FRESH pybullet DIRECT client (the scene's own client is never
touched): the same static table box, and the object as a DYNAMIC body at `scene.object_pose` with its real mass
and centre of mass, colliding through a convex decomposition of its mesh (procedural objects: their exact convex
part files; other meshes: pybullet's V-HACD, cached under <assets>/vhacd/<object id>.obj with a sidecar
<object id>.json holding the cache key = sha256 of the mesh file bytes + the V-HACD parameters).

Hand model and collision shapes: avlib.sim.hand.

Script (240 Hz, every stage has a fixed step budget so a trial never runs away):
  settle 0.1 s with the hand at the pre-grasp pose (10 cm behind the grasp pose along the approach, fingers
  open to min(width + 2 cm, 0.08)) -> approach at 0.1 m/s (fails on any hand/finger contact with the table, or
  if the hand pushes the object more than 2 cm) -> close both fingers (velocity control, `force` N per finger,
  squeeze kept on) -> both fingers must touch the object -> lift `lift` m in 1 s + 0.5 s hold (pass iff the
  object rose within 2 cm of the hand's rise and both fingers still touch it) -> rotate `rotate_deg` about the
  approach axis and back (1 s each way) + 0.25 s hold -> shake `shake_amp` m at `shake_hz` for `shake_s` s along
  the approach axis ("approach", default) or a horizontal axis (smooth envelope) + 0.25 s hold. Rotate/shake pass
  iff both fingers still touch the object and its centre moved < 2 cm in the hand frame over the stage.
A stage is only attempted when the previous one passed.

Seed: seed 0 is the nominal trial; any other seed scales the object's friction by a factor drawn uniformly
from [0.9, 1.1] (numpy default_rng(seed)). The same inputs always give the same result (pybullet is
deterministic in a fresh client).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

import numpy as np

from avlib.sim.client import PybulletOwner
from avlib.sim.hand import LEFT, MAX_OPENING, RIGHT, collision_files, hand_urdf

if TYPE_CHECKING:
    from avlib.sim.scene import Scene

DT = 1.0 / 240.0
OPEN_MARGIN = 0.02  # m, opening = width + margin (capped)
PREGRASP_BACKOFF = 0.10  # m along the approach
SLIP_TOL = 0.02  # m
PUSH_TOL = 0.02  # m, object pushed on approach
BLOCK_TOL = 0.01  # m, hand lagging behind its scripted approach (blocked)
HAND_MAX_FORCE = 500.0  # N, the fixed constraint that carries the hand
MAX_SIM_SECONDS = 60.0  # hard cap on simulated time per trial (the default script uses ~7.5-9 s)



class GraspPose(Protocol):
    """What a trial reads of a grasp (an avlib.grasp.Grasp is one): `hand_pose`, the 4x4 world-from-hand matrix
    (z approach, y closing axis, origin 0.1031 m behind the grasp centre), and `width` (m; missing or not finite:
    the hand opens fully)."""

    @property
    def hand_pose(self) -> np.ndarray: ...

    @property
    def width(self) -> float: ...


# ---- result -----------------------------------------------------------------------------------------------------
@dataclass
class TrialResult:
    """Outcome of one physics trial.

    lift / rotate / shake: stage passed. reason: "ok" or why the first failing stage failed. failed_stage:
    None, "start", "approach", "close", "lift", "rotate", "shake" or "sim". object_displacement: how far (m) the
    object's centre of mass moved in the world during approach and closing (before the lift). sim_seconds:
    simulated time. details: per-stage numbers (drop, slip, finger openings, friction used, ...).
    """

    lift: bool
    rotate: bool
    shake: bool
    reason: str
    failed_stage: str | None
    object_displacement: float
    sim_seconds: float
    details: dict = field(default_factory=dict)

    @property
    def success(self) -> bool:
        return self.lift and self.rotate and self.shake

    def to_json(self) -> dict:
        return {"lift": bool(self.lift), "rotate": bool(self.rotate), "shake": bool(self.shake),
                "reason": str(self.reason)}


class _Abort(Exception):
    def __init__(self, stage: str, reason: str):
        super().__init__(reason)
        self.stage, self.reason = stage, reason


# ---- helpers ----------------------------------------------------------------------------------------------------
def _quat(R: np.ndarray) -> list[float]:
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(R).as_quat().tolist()


def _rot_z(theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    return T


def _trans(v) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = v
    return T


def _smooth(u: float) -> float:
    """Cosine ease 0 -> 1 on u in [0, 1] (zero velocity at both ends)."""
    u = min(max(u, 0.0), 1.0)
    return 0.5 - 0.5 * math.cos(math.pi * u)


def _check_grasp(grasp: GraspPose) -> np.ndarray:
    T = np.asarray(grasp.hand_pose, float)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise ValueError("grasp.hand_pose must be a finite 4x4 world-from-hand matrix")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-4) or np.linalg.det(R) < 0:
        raise ValueError("grasp.hand_pose rotation is not a proper rotation matrix")
    return T


class _Trial(PybulletOwner):
    """One trial in its own pybullet DIRECT client (PybulletOwner closes it)."""

    def __init__(self, scene: Scene, grasp: GraspPose, seed: int, force: float, gui: bool):
        import pybullet as pb

        self.pb, self.scene, self.gui = pb, scene, gui
        self.T_grasp = _check_grasp(grasp)
        width = getattr(grasp, "width", None)
        self.width = MAX_OPENING if width is None or not math.isfinite(float(width)) else float(width)
        self.force = float(force)
        self.steps = 0
        rng = np.random.default_rng(seed)
        self.friction_scale = 1.0 if seed == 0 else float(rng.uniform(0.9, 1.1))
        self.c = pb.connect(pb.GUI if gui else pb.DIRECT)
        if self.c < 0:
            raise RuntimeError("could not start a pybullet client" + (" (gui=True needs a display)" if gui else ""))
        self._pb, self.client, self._closed = pb, self.c, False
        try:
            self._build()
        except BaseException:
            self.close()
            raise

    # -- world --
    def _build(self) -> None:
        pb, c, scene = self.pb, self.c, self.scene
        cfg = scene.config
        pb.setGravity(0, 0, cfg.sim.gravity, physicsClientId=c)
        pb.setPhysicsEngineParameter(fixedTimeStep=DT, numSolverIterations=100, physicsClientId=c)
        half = np.asarray(scene.table_half_extents, float)
        tc = np.asarray(scene.table_centre, float)
        col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half.tolist(), physicsClientId=c)
        vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=half.tolist(), rgbaColor=[0.07, 0.53, 0.0, 1],
                                   physicsClientId=c) if self.gui else -1
        self.table = pb.createMultiBody(0, col, vis, (tc - [0, 0, half[2]]).tolist(), physicsClientId=c)
        pb.changeDynamics(self.table, -1, lateralFriction=cfg.sim.friction, physicsClientId=c)

        spec, com = scene.spec, np.asarray(scene.com, float)
        files = collision_files(spec)
        n = len(files)
        col = pb.createCollisionShapeArray([pb.GEOM_MESH] * n, fileNames=[str(p) for p in files],
                                           meshScales=[[1, 1, 1]] * n,
                                           collisionFramePositions=[(-com).tolist()] * n, physicsClientId=c)
        vis = -1
        if self.gui:
            m = scene.mesh
            vis = pb.createVisualShape(pb.GEOM_MESH, vertices=np.asarray(m.vertices).tolist(),
                                       indices=np.asarray(m.faces).reshape(-1).astype(int).tolist(),
                                       visualFramePosition=(-com).tolist(), rgbaColor=[1, 0, 0, 1],
                                       physicsClientId=c)
        if col < 0:
            raise RuntimeError(f"pybullet could not build the collision shape of {spec.id} from {files}")
        T_wb = np.asarray(scene.object_pose, float) @ _trans(com)  # body frame at the COM, mesh orientation
        self.obj = pb.createMultiBody(spec.mass, col, vis, T_wb[:3, 3].tolist(), _quat(T_wb[:3, :3]),
                                      physicsClientId=c)
        pb.changeDynamics(self.obj, -1, lateralFriction=cfg.sim.friction * self.friction_scale,
                          spinningFriction=0.001, rollingFriction=0.0005, physicsClientId=c)

        # hand at the pre-grasp pose, fingers open
        self.T_pre = self.T_grasp @ _trans([0, 0, -PREGRASP_BACKOFF])
        self.hand = pb.loadURDF(str(hand_urdf()), self.T_pre[:3, 3].tolist(), _quat(self.T_pre[:3, :3]),
                                useFixedBase=False, physicsClientId=c)
        self.q_open = min(MAX_OPENING, max(self.width, 0.0) + OPEN_MARGIN) / 2
        for j in (LEFT, RIGHT):
            pb.resetJointState(self.hand, j, self.q_open, physicsClientId=c)
            pb.changeDynamics(self.hand, j, lateralFriction=1.0, spinningFriction=0.003, frictionAnchor=1,
                              physicsClientId=c)
        pb.changeDynamics(self.hand, -1, lateralFriction=1.0, linearDamping=0, angularDamping=0,
                          physicsClientId=c)
        self._fingers_position(self.q_open)
        self.cid = pb.createConstraint(self.hand, -1, -1, -1, pb.JOINT_FIXED, [0, 0, 0], [0, 0, 0],
                                       self.T_pre[:3, 3].tolist(), childFrameOrientation=_quat(self.T_pre[:3, :3]),
                                       physicsClientId=c)
        pb.changeConstraint(self.cid, maxForce=HAND_MAX_FORCE, physicsClientId=c)

    # -- control --
    def _fingers_position(self, q: float) -> None:
        for j in (LEFT, RIGHT):
            self.pb.setJointMotorControl2(self.hand, j, self.pb.POSITION_CONTROL, targetPosition=q,
                                          force=self.force, maxVelocity=0.2, physicsClientId=self.c)

    def _fingers_squeeze(self, speed: float = 0.1) -> None:
        for j in (LEFT, RIGHT):
            self.pb.setJointMotorControl2(self.hand, j, self.pb.VELOCITY_CONTROL, targetVelocity=-speed,
                                          force=self.force, physicsClientId=self.c)

    def _move(self, T: np.ndarray) -> None:
        self.pb.changeConstraint(self.cid, T[:3, 3].tolist(), jointChildFrameOrientation=_quat(T[:3, :3]),
                                 maxForce=HAND_MAX_FORCE, physicsClientId=self.c)

    def step(self, stage: str) -> None:
        self.pb.stepSimulation(physicsClientId=self.c)
        self.steps += 1
        if self.steps * DT > MAX_SIM_SECONDS:
            raise _Abort("sim", f"step cap reached during {stage} ({MAX_SIM_SECONDS:.0f} s of simulated time)")
        if self.gui:
            time.sleep(DT)
        if self.steps % 8 == 0:
            p = self.obj_pos()
            if not np.isfinite(p).all() or np.linalg.norm(p - self.obj_start) > 2.0:
                raise _Abort("sim", f"simulation became unstable during {stage} (object ejected)")

    # -- state --
    def obj_pos(self) -> np.ndarray:
        return np.asarray(self.pb.getBasePositionAndOrientation(self.obj, physicsClientId=self.c)[0])

    def hand_T(self) -> np.ndarray:
        pos, q = self.pb.getBasePositionAndOrientation(self.hand, physicsClientId=self.c)
        T = np.eye(4)
        T[:3, :3] = np.asarray(self.pb.getMatrixFromQuaternion(q)).reshape(3, 3)
        T[:3, 3] = pos
        return T

    def obj_in_hand(self) -> np.ndarray:
        T = self.hand_T()
        return T[:3, :3].T @ (self.obj_pos() - T[:3, 3])

    def finger_q(self) -> tuple[float, float]:
        return tuple(float(self.pb.getJointState(self.hand, j, physicsClientId=self.c)[0]) for j in (LEFT, RIGHT))

    def touching(self, link: int) -> bool:
        return len(self.pb.getContactPoints(self.hand, self.obj, linkIndexA=link, physicsClientId=self.c)) > 0

    def both_touch(self) -> bool:
        return self.touching(LEFT) and self.touching(RIGHT)

    def table_contacts(self, distance: float = 0.0) -> set[int]:
        pts = self.pb.getClosestPoints(self.hand, self.table, distance, physicsClientId=self.c)
        return {int(p[3]) for p in pts}

    def _obj_part(self) -> str:
        links = {int(p[3]) for p in self.pb.getContactPoints(self.hand, self.obj, physicsClientId=self.c)}
        return self._part_name(links) if links else "hand"

    @staticmethod
    def _part_name(links: set[int]) -> str:
        return "fingers" if links and all(k in (LEFT, RIGHT) for k in links) else "hand"

    # -- stages --
    def run(self, lift: float, rotate_deg: float, shake_hz: float, shake_amp: float, shake_s: float,
            shake_axis: str) -> TrialResult:
        """The script of the module docstring, stage by stage; the first failing stage ends it."""
        d: dict = {"friction_scale": self.friction_scale, "opening": 2 * self.q_open}
        passed = {"lift": False, "rotate": False, "shake": False}
        self.obj_start = self.obj_pos()
        displacement = 0.0
        try:
            self._check_start()
            self._settle()
            self._approach(d)
            displacement = self._close(d)
            self._check_closed(d)
            T0 = self._lift(lift, d)
            passed["lift"] = True
            T1 = _trans([0, 0, lift]) @ T0
            self._rotate(T1, rotate_deg, d)
            passed["rotate"] = True
            self._shake(T1, shake_axis, shake_hz, shake_amp, shake_s, d)
            passed["shake"] = True
            reason, stage = "ok", None
        except _Abort as a:
            reason, stage = a.reason, a.stage
        if stage in ("start", "approach", "sim") and displacement == 0.0:
            try:
                displacement = float(np.linalg.norm(self.obj_pos() - self.obj_start))
            except Exception:
                displacement = float("nan")
        d["steps"] = self.steps
        return TrialResult(passed["lift"], passed["rotate"], passed["shake"], reason, stage,
                           round(displacement, 6), round(self.steps * DT, 6), d)

    def _check_start(self) -> None:
        """Start: the hand at the pre-grasp pose must touch neither the table nor the object (no stepping)."""
        pb, c = self.pb, self.c
        pb.performCollisionDetection(physicsClientId=c)
        hit = self.table_contacts()
        if hit:
            part = self._part_name(hit)
            raise _Abort("start", f"{part} {'intersect' if part == 'fingers' else 'intersects'} the table at "
                         f"the pre-grasp pose "
                         f"({PREGRASP_BACKOFF * 100:.0f} cm back along the approach): the approach goes "
                         "through the table")
        if pb.getClosestPoints(self.hand, self.obj, 0.0, physicsClientId=c):
            raise _Abort("start", "hand collides with the object at the pre-grasp pose "
                         f"({PREGRASP_BACKOFF * 100:.0f} cm back along the approach)")

    def _settle(self) -> None:
        """24 steps (0.1 s) for the (re-meshed) object to settle on the table; its position then is obj_start."""
        for _ in range(24):  # let the (re-meshed) object settle on the table
            self.step("settle")
        self.obj_start = self.obj_pos()

    def _approach(self, d: dict) -> None:
        """Approach: the hand moves from the pre-grasp pose to the grasp pose at 0.1 m/s along its z axis, then
        12 steps to arrive. Aborts on a table contact, the object pushed more than PUSH_TOL (m), or the hand
        lagging more than BLOCK_TOL (m) behind its target (world frame). Records approach_error (m)."""
        pb, c = self.pb, self.c
        n = int(round(PREGRASP_BACKOFF / 0.1 / DT))
        for i in range(1, n + 1):
            target = self.T_grasp @ _trans([0, 0, -PREGRASP_BACKOFF * (1 - i / n)])
            self._move(target)
            self.step("approach")
            hit = {int(p[3]) for p in pb.getContactPoints(self.hand, self.table, physicsClientId=c)}
            if hit:
                raise _Abort("approach", f"{self._part_name(hit)} collided with the table on approach "
                             f"({(1 - i / n) * PREGRASP_BACKOFF * 100:.1f} cm before the grasp pose)")
            moved = float(np.linalg.norm(self.obj_pos() - self.obj_start))
            if moved > PUSH_TOL:
                raise _Abort("approach", f"{self._obj_part()} pushed the object on approach "
                             f"(moved {moved * 100:.1f} cm)")
            lag = float(np.linalg.norm(self.hand_T()[:3, 3] - target[:3, 3]))
            if lag > BLOCK_TOL:
                raise _Abort("approach", f"{self._obj_part()} collided with the object on approach (blocked "
                             f"{(1 - i / n) * PREGRASP_BACKOFF * 100 + lag * 100:.1f} cm before the grasp pose)")
        for _ in range(12):
            self.step("approach")
        err = float(np.linalg.norm(self.hand_T()[:3, 3] - self.T_grasp[:3, 3]))
        d["approach_error"] = err
        if err > BLOCK_TOL:
            raise _Abort("approach", f"{self._obj_part()} collided with the object on approach (blocked "
                         f"{err * 100:.1f} cm short of the grasp pose)")

    def _close(self, d: dict) -> float:
        """Close: squeeze both fingers (velocity control, self.force N) until they are still (at most 1.5 s), then
        0.25 s more. Records closed_width (m); returns how far (m, world) the object moved since obj_start."""
        pb, c = self.pb, self.c
        self._fingers_squeeze()
        still = 0
        for i in range(int(1.5 / DT)):
            self.step("close")
            v = [abs(pb.getJointState(self.hand, j, physicsClientId=c)[1]) for j in (LEFT, RIGHT)]
            still = still + 1 if max(v) < 2e-3 else 0
            if i > 24 and still >= 12:
                break
        for _ in range(int(0.25 / DT)):
            self.step("close")
        q = self.finger_q()
        d["closed_width"] = q[0] + q[1]
        return float(np.linalg.norm(self.obj_pos() - self.obj_start))

    def _check_closed(self, d: dict) -> None:
        """After closing both fingers must touch the object; notes fingers_on_table_at_close."""
        left, right = self.touching(LEFT), self.touching(RIGHT)
        if not (left or right):
            raise _Abort("close", "fingers closed on nothing (no contact with the object)")
        if not (left and right):
            raise _Abort("close", f"only the {'left' if left else 'right'} finger touches the object after "
                         "closing (no contact on the other finger)")
        hit = self.table_contacts()
        if hit & {LEFT, RIGHT}:
            d["fingers_on_table_at_close"] = True

    def _lift(self, lift: float, d: dict) -> np.ndarray:
        """Lift: raise the hand `lift` m (world z) in lift / 0.1 m/s (smooth), hold 0.5 s. Passes iff the object
        rose within SLIP_TOL (m) of the hand (records lift_drop, m) and both fingers still touch it. Returns the
        world-from-hand pose T0 the lift started from (the grasp's orientation)."""
        T0 = self.hand_T()
        T0[:3, :3] = self.T_grasp[:3, :3]
        z_obj0, z_hand0 = self.obj_pos()[2], T0[2, 3]
        n = int(round(max(lift, 0.0) / 0.1 / DT)) or 1
        for i in range(1, n + 1):
            self._move(_trans([0, 0, lift * _smooth(i / n)]) @ T0)
            self.step("lift")
        for _ in range(int(0.5 / DT)):
            self.step("lift")
        rise_hand = self.hand_T()[2, 3] - z_hand0
        rise_obj = self.obj_pos()[2] - z_obj0
        drop = float(rise_hand - rise_obj)
        d["lift_drop"] = drop
        if drop > SLIP_TOL:
            raise _Abort("lift", f"object slipped during lift (dropped {drop * 100:.1f} cm)")
        if not self.both_touch():
            raise _Abort("lift", "object lost contact with the fingers during lift")
        return T0

    def _rotate(self, T1: np.ndarray, rotate_deg: float, d: dict) -> None:
        """Rotate: turn the hand (at the lifted pose T1, world-from-hand) `rotate_deg` about its approach axis and
        back (1 s each way), hold 0.25 s. Passes iff both fingers touch the object and it moved less than
        SLIP_TOL (m) in the hand frame (records rotate_slip, m)."""
        p0 = self.obj_in_hand()
        n = max(int(round(1.0 / DT)), 1)
        th = math.radians(rotate_deg)
        for k in range(2 * n):
            u = (k + 1) / n
            ang = th * (_smooth(u) if k < n else 1 - _smooth(u - 1))
            self._move(T1 @ _rot_z(ang))
            self.step("rotate")
        self._hold_and_check_slip("rotate", "rotation", p0, d)

    def _shake(self, T1: np.ndarray, shake_axis: str, shake_hz: float, shake_amp: float, shake_s: float,
               d: dict) -> None:
        """Shake: oscillate the hand about T1 (world-from-hand) by shake_amp m at shake_hz Hz for shake_s s along
        the approach axis or a horizontal axis (world), with a smooth envelope, then hold 0.25 s. Passes iff both
        fingers touch the object and it moved less than SLIP_TOL (m) in the hand frame (records shake_slip, m)."""
        if shake_axis == "approach":
            axis = T1[:3, 2]
        elif shake_axis == "horizontal":
            axis = np.cross(T1[:3, 1], [0.0, 0.0, 1.0])
            axis = axis / np.linalg.norm(axis) if np.linalg.norm(axis) > 1e-6 else np.array([1.0, 0.0, 0.0])
        else:
            raise ValueError(f"shake_axis must be 'approach' or 'horizontal', got {shake_axis!r}")
        p0 = self.obj_in_hand()
        n = int(round(shake_s / DT))
        ramp = min(0.25, shake_s / 4) if shake_s > 0 else 1.0
        for k in range(1, n + 1):
            t = k * DT
            env = min(1.0, t / ramp, max(shake_s - t, 0.0) / ramp)
            self._move(_trans(axis * shake_amp * env * math.sin(2 * math.pi * shake_hz * t)) @ T1)
            self.step("shake")
        self._move(T1)
        self._hold_and_check_slip("shake", "shaking", p0, d)

    def _hold_and_check_slip(self, stage: str, during: str, p0: np.ndarray, d: dict) -> None:
        """Hold 0.25 s, record `<stage>_slip` (m: how far the object moved in the hand frame since p0) and pass
        iff both fingers still touch the object and the slip is below SLIP_TOL."""
        for _ in range(int(0.25 / DT)):
            self.step(stage)
        slip = float(np.linalg.norm(self.obj_in_hand() - p0))
        d[f"{stage}_slip"] = slip
        if not self.both_touch():
            raise _Abort(stage, f"object fell out of the hand during {during}")
        if slip > SLIP_TOL:
            raise _Abort(stage, f"object slipped in the hand during {during} (moved {slip * 100:.1f} cm)")


def try_grasp(scene: Scene, grasp: GraspPose, seed: int = 0, *, lift: float = 0.10, rotate_deg: float = 90,
              shake_hz: float = 2, shake_amp: float = 0.05, shake_s: float = 2.0, gui: bool = False,
              force: float = 40.0, shake_axis: str = "approach") -> TrialResult:
    """Physics trial of one grasp on the scene's object (see the module docstring for the script).

    grasp: any object with `hand_pose` (4x4 world-from-hand: z approach, y closing axis, origin 0.1031 m behind
    the grasp centre) and `width` (m). force: closing force per finger (N). Never touches scene.client.
    """
    trial = _Trial(scene, grasp, int(seed), force, gui)
    try:
        return trial.run(float(lift), float(rotate_deg), float(shake_hz), float(shake_amp), float(shake_s),
                         shake_axis)
    finally:
        trial.close()
