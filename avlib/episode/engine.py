"""One active-vision episode: capture, fuse, synthesise; while no grasp and fewer than 5 moves, ask the policy
for a direction (invalid moves go through the fallback order), move, capture again.

Records hold success, steps (moves made), the path (start first), the grasp, per-stage timings and the seed.
A failed episode is a record too (success False); metrics count failures as 6 steps (docs/method.md M6.3).
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from avlib.config import MAX_MOVES, AvConfig
from avlib.geometry import Viewpoint, check_valid, effective_steps, move_with_fallback
from avlib.perception.cloud import View, observe
from avlib.perception.state import EnvironmentState

if TYPE_CHECKING:
    from avlib.episode.memo import GraspMemo, Synthesizer
    from avlib.grasp.synthesis import Grasp, GraspConfig
    from avlib.policies.base import Policy
    from avlib.sim.scene import Scene


class ViewCache:
    """Renders and perceives each viewpoint of one scene once; builds states from sets of cached views.

    The lattice comes from the first view requested through `start_state` (the episode's start view), and
    each later view's keep mask over it is computed once, so any set of views composes into a state cheaply.
    `keep_depth=False` drops each view's depth image (640 x 480 float) once its keep mask exists, which is all
    the depth is needed for: BFS on a hard pose renders thousands of views. A mask needed again (another start
    view) re-renders the depth, which is deterministic; recordings need the depth, so they need keep_depth=True.

    `share_grasps=True` also shares grasp synthesis between the episodes that use the cache: `grasp_memo(synth)`
    gives every caller with the same synthesiser object one GraspMemo (the result of each view set, computed
    once), so a policy episode reuses what BFS synthesised on the same view sets (the fused state, hence the
    grasp, depends only on the view set and the lattice). Off by default: a synthesiser that is not a pure
    function of the state (a test oracle that counts calls) would see fewer calls.
    """

    def __init__(self, scene: Scene, config: AvConfig | None = None, renderer: str | None = None, *,
                 keep_depth: bool = True, share_grasps: bool = False):
        self.scene = scene
        self.keep_depth = keep_depth
        self.share_grasps = share_grasps
        self._memos: dict[int, GraspMemo] = {}
        self.config = config or scene.config
        self.renderer = renderer
        self.views: dict[tuple[float, float], View] = {}
        self.render_s: dict[tuple[float, float], float] = {}
        self.masks: dict[tuple[float, float], np.ndarray] = {}
        self.base: EnvironmentState | None = None

    def view(self, vp: Viewpoint) -> View:
        """The View of a viewpoint (rendered and perceived on first use)."""
        k = vp.key()
        if k not in self.views:
            t0 = time.perf_counter()
            depth, T = self.scene.render(vp, self.renderer)
            self.render_s[k] = time.perf_counter() - t0
            hint = self.base.views[0].plane if self.base is not None else None
            self.views[k] = observe(depth, T, vp, self.config, table_hint=hint)
        return self.views[k]

    def _with_depth(self, v: View) -> View:
        """`v` with its depth image (rendered again when it was dropped; the render is deterministic)."""
        if v.depth is not None:
            return v
        depth, _ = self.scene.render(v.viewpoint, self.renderer)
        return dataclasses.replace(v, depth=depth)

    def _drop_depth(self, k: tuple[float, float]) -> None:
        if not self.keep_depth and self.views[k].depth is not None:
            self.views[k] = dataclasses.replace(self.views[k], depth=None)

    def start_state(self, start: Viewpoint) -> EnvironmentState:
        """The state after the start view alone (defines the lattice)."""
        if self.base is None or self.base.lattice.reference.key() != start.key():
            self.base = EnvironmentState.start(self._with_depth(self.view(start)), self.config)
            self.masks = {start.key(): self.base.masks[0]}
            self._memos = {}  # view sets of another lattice
            self._drop_depth(start.key())
        return self.base

    def add(self, state: EnvironmentState, vp: Viewpoint) -> EnvironmentState:
        """`state` plus the view at `vp`, reusing the view's cached keep mask."""
        v = self.view(vp)
        k = vp.key()
        if k not in self.masks:
            self.masks[k] = state.view_mask(self._with_depth(v))
            self._drop_depth(k)
            v = self.views[k]
        return state.add(v, self.masks[k])

    def grasp_memo(self, synthesizer: Synthesizer) -> GraspMemo:
        """The GraspMemo of `synthesizer` over the current start state's lattice: shared by every caller passing
        the same synthesiser object when share_grasps is on (reset when the start view changes), else a new one."""
        from avlib.episode.memo import GraspMemo

        if not self.share_grasps:
            return GraspMemo(synthesizer)
        memo = self._memos.get(id(synthesizer))
        if memo is None or memo.synthesizer is not synthesizer:
            memo = self._memos[id(synthesizer)] = GraspMemo(synthesizer)
        return memo


@dataclass
class EpisodeRecord:
    """The outcome of one episode (angles in degrees, poses world-from-X 4x4)."""

    object: str
    yaw_deg: float
    pose_index: int
    policy: str
    seed: int
    success: bool
    steps: int  # moves made
    path: list[Viewpoint]
    grasp: Grasp | None = None
    object_pose: np.ndarray | None = None
    mesh_path: str = ""
    timings: dict[str, list[float]] = field(default_factory=lambda: {"render_s": [], "perception_s": [],
                                                                     "grasp_s": [], "policy_s": []})
    effective_steps: float = 0.0
    error: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    final_state: EnvironmentState | None = field(default=None, repr=False)  # at the end (not serialised)
    states: list[EnvironmentState] = field(default_factory=list, repr=False)  # after each view (not serialised)
    views: list[View] = field(default_factory=list, repr=False)  # the View of each path entry (not serialised)

    def to_json(self) -> dict:
        """The `python -m avlib episode --json` object of docs/method.md M9.1."""
        return {
            "object": self.object, "yaw_deg": self.yaw_deg, "pose_index": self.pose_index, "policy": self.policy,
            "seed": self.seed, "success": bool(self.success), "steps": int(self.steps),
            "path": [[float(v.azimuth), float(v.polar)] for v in self.path],
            "grasp": None if self.grasp is None else self.grasp.to_json(),
            "object_pose": None if self.object_pose is None else np.asarray(self.object_pose).tolist(),
            "mesh_path": self.mesh_path,
            "timings": {k: [float(t) for t in v] for k, v in self.timings.items()},
            "effective_steps": float(self.effective_steps), "error": self.error, **self.extra,
        }


def default_synthesizer(grasp_config: GraspConfig | None = None) -> Synthesizer:
    """avlib.grasp.synthesize with a fixed config, as a one-argument function of the state."""
    from avlib.grasp.synthesis import synthesize

    if grasp_config is None:
        return synthesize
    return lambda state: synthesize(state, grasp_config)


def run_episode(scene: Scene, policy: Policy, seed: int = 0, config: AvConfig | None = None, *,
                start: Viewpoint | None = None, max_moves: int = MAX_MOVES, grasp_config: GraspConfig | None = None,
                renderer: str | None = None, cache: ViewCache | None = None,
                synthesizer: Synthesizer | None = None) -> EpisodeRecord:
    """Run one episode of `policy` (avlib.policies.Policy) in `scene` from the start viewpoint.

    `synthesizer(state) -> grasp or None` defaults to avlib.grasp.synthesize with `grasp_config`."""
    synth = synthesizer or default_synthesizer(grasp_config)
    cfg = config or scene.config
    start = start or Viewpoint(*cfg.viewsphere.start)
    cache = cache or ViewCache(scene, cfg, renderer)
    policy.reset(seed)
    rec = EpisodeRecord(scene.spec.id, scene.yaw_deg, scene.pose_index, policy.name, seed, False, 0, [start],
                        object_pose=scene.object_pose.copy(), mesh_path=str(scene.spec.mesh_path))
    tm = rec.timings

    def capture(state: EnvironmentState | None, vp: Viewpoint) -> EnvironmentState:
        cached = vp.key() in cache.views
        t0 = time.perf_counter()
        st = cache.start_state(vp) if state is None else cache.add(state, vp)
        _ = st.object_points, st.unexplored_points  # fusion + occlusion update happen here (cached properties)
        total = time.perf_counter() - t0
        render = 0.0 if cached else cache.render_s[vp.key()]
        tm["render_s"].append(render)
        tm["perception_s"].append(total - render)
        rec.states.append(st)
        rec.views.append(cache.view(vp))
        return st

    def grasp_of(st: EnvironmentState) -> Grasp | None:
        t0 = time.perf_counter()
        g = synth(st) if memo is None else memo.grasp(frozenset(v.key for v in st.views), st)
        tm["grasp_s"].append(time.perf_counter() - t0)
        return g

    state = capture(None, start)
    memo = cache.grasp_memo(synth) if cache.share_grasps else None  # after start_state: the memo of its lattice
    grasp = grasp_of(state)
    while grasp is None and rec.steps < max_moves:
        t0 = time.perf_counter()
        decision = policy.choose(state, list(rec.path))
        tm["policy_s"].append(time.perf_counter() - t0)
        if isinstance(decision, Viewpoint):
            nxt = check_valid(decision, cfg.viewsphere)
        else:
            nxt, _ = move_with_fallback(rec.path[-1], int(decision), cfg.viewsphere)
        rec.path.append(nxt)
        rec.steps += 1
        state = capture(state, nxt)
        grasp = grasp_of(state)
    rec.success = grasp is not None
    rec.grasp = grasp
    rec.effective_steps = effective_steps(rec.path, cfg)
    rec.final_state = state
    return rec


def save_episode_rrd(rec: EpisodeRecord, path: str) -> str:
    """Rerun recording of an episode: camera path, each view's depth, fused cloud and unexplored region per
    step, and the final grasp's gripper boxes."""
    from avlib.viz import RrdBox, RrdView, write_views_rrd

    cam = rec.states[0].config.camera
    if any(v.depth is None for v in rec.views):
        raise ValueError("this episode's views hold no depth images (run with a ViewCache(keep_depth=True), the "
                         "default, to record it)")
    views = [RrdView(label=f"step {k} {v.viewpoint}", camera_pose=v.camera_pose, K=cam.K, width=cam.width,
                     height=cam.height, depth=v.depth, object_points=s.object_points,
                     unexplored_points=s.unexplored_points)
             for k, (v, s) in enumerate(zip(rec.views, rec.states))]
    boxes = []
    if rec.grasp is not None:
        from avlib.grasp.synthesis import gripper_boxes

        boxes = [RrdBox(name, T, np.asarray(lo), np.asarray(hi)) for name, T, lo, hi in gripper_boxes(rec.grasp)]
    return str(write_views_rrd(path, views, boxes=boxes))


def record_to_row(rec: EpisodeRecord) -> dict:
    """Flat row for the benchmark table (lists stay lists; the grasp as its main numbers + JSON)."""
    g = rec.grasp
    return {
        "object": rec.object, "pose_index": rec.pose_index, "yaw_deg": float(rec.yaw_deg), "policy": rec.policy,
        "seed": int(rec.seed), "success": bool(rec.success), "steps": int(rec.steps),
        "path": [[round(v.azimuth, 6), round(v.polar, 6)] for v in rec.path],
        "grasp_quality": float(g.quality) if g is not None else float("nan"),
        "grasp_width": float(g.width) if g is not None else float("nan"),
        "grasp": g.to_json() if g is not None else None,
        "effective_steps": float(rec.effective_steps),
        **{k: [float(t) for t in v] for k, v in rec.timings.items()},
        "error": rec.error or "",
        **{k: v for k, v in rec.extra.items() if isinstance(v, (bool, int, float, str))},
    }
