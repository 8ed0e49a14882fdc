"""Exact breadth-first search over move sequences (the optimal baseline, docs/method.md M4.3, made exact).

Level by level from the start viewpoint: level k holds every node reachable with k valid 20 deg moves, a node
being (current viewpoint, set of viewpoints visited). The fused state depends only on that set, so grasp
synthesis is memoised by the set and each (object, pose, viewpoint) is rendered once (ViewCache). The search
stops at the first level where some node has a grasp and returns the minimal number of moves and the first
such path in its evaluation order. Invalid moves (polar > 85) are not expanded: every valid move is some
direction's direct move, so this covers every path a policy with the fallback rule can take.

The order within a level decides only which optimal path is returned and how many view sets are evaluated
before the first grasp, never the number of moves (every node of every earlier level has been evaluated and
failed). `order="visibility"` (the default) evaluates a level's nodes by the 3-D heuristic's prediction from
the parent's state: the number of useful unexplored points the move would free (M4.5), most first, ties in
generation order (parent by parent, each parent's children N..NW). `order="directions"` evaluates them in
generation order, as earlier versions did. A level with more than RANK_MAX_NODES new nodes, or one that would
not fit in the evaluation budget, is evaluated in generation order under either option. With the budget the
two orders can end differently: one may find a grasp before the budget runs out where the other does not.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable

from avlib.config import MAX_MOVES, AvConfig
from avlib.episode.engine import (
    EpisodeRecord,
    ViewCache,
    default_synthesizer,
    effective_steps,
)
from avlib.episode.memo import GraspMemo, Synthesizer
from avlib.geometry import Viewpoint, is_valid, move
from avlib.grasp.synthesis import Grasp, GraspConfig
from avlib.perception.state import EnvironmentState

if TYPE_CHECKING:
    from avlib.sim.scene import Scene


@dataclass
class BfsResult:
    """Outcome of an exact BFS: steps = minimal number of moves (None when no grasp within max_moves)."""

    success: bool
    steps: int | None
    path: list[Viewpoint]
    grasp: Grasp | None
    evaluations: int  # distinct view sets the search evaluated (synthesised, or found in a shared memo)
    views: int  # distinct viewpoints in those view sets (rendered, or found in the view cache)
    nodes_per_level: list[int] = field(default_factory=list)
    budget_exhausted: bool = False
    time_s: float = 0.0


BFS_ORDERS = ("visibility", "directions")
# a level with more new nodes than this is evaluated in generation order: scoring costs about 50 ms per parent
# (a 5-move level from the start has thousands), more than the evaluations it could save
RANK_MAX_NODES = 1000


def _visibility_ranker(config: AvConfig) -> Callable[[EnvironmentState, list[Viewpoint]], list[float]]:
    """scores(parent_state, moves): the 3-D heuristic's predicted count of useful unexplored points (sampled
    count x stride) each viewpoint in `moves` would free, as seen from the parent's fused state."""
    from avlib.policies.heuristics import Heuristic3D

    h = Heuristic3D(config)

    def scores(state: EnvironmentState, moves: list[Viewpoint]) -> list[float]:
        uv = h.visibility(state)
        return [float(uv.visible(v).sum()) * uv.stride for v in moves]

    return scores


def bfs_search(cache: ViewCache, start: Viewpoint, max_moves: int = MAX_MOVES,
               grasp_config: GraspConfig | None = None, max_evaluations: int | None = 20000,
               synthesizer: Synthesizer | None = None, order: str = "visibility") -> BfsResult:
    """Exact BFS (see module doc). `max_evaluations` caps the view sets evaluated; when it is hit the search
    stops and reports a failure with budget_exhausted=True (not a proven optimum). `order` ("visibility" or
    "directions", module doc) is the evaluation order within a level; a stand-in cache whose states carry no
    cloud (a view-set oracle) needs "directions".

    `evaluations` and `views` count what the search itself needed, so they do not depend on what the cache
    held before (another episode of the same pose may have rendered views or, with
    ViewCache(share_grasps=True), synthesised view sets already)."""
    if order not in BFS_ORDERS:
        raise ValueError(f"unknown BFS order {order!r}; use one of {', '.join(BFS_ORDERS)}")
    t0 = time.perf_counter()
    synth = synthesizer or default_synthesizer(grasp_config)
    rank = _visibility_ranker(cache.config) if order == "visibility" else None
    cfg = cache.config.viewsphere
    base = cache.start_state(start)
    memo = getattr(cache, "grasp_memo", GraspMemo)(synth)  # a stand-in cache (tests) may have no memo
    vps: dict[tuple[float, float], Viewpoint] = {start.key(): start}
    evaluated: set[frozenset] = set()

    def state_of(keys: frozenset) -> EnvironmentState:
        st = base
        for k in sorted(keys - {start.key()}):
            st = cache.add(st, vps[k])
        return st

    def grasp_for(keys: frozenset) -> Grasp | None:
        evaluated.add(keys)
        return memo.grasp(keys, lambda: state_of(keys))

    def result(success: bool, steps: int | None, path: list[Viewpoint], grasp: Grasp | None, levels: list[int],
               exhausted: bool = False) -> BfsResult:
        views = len(frozenset().union(*evaluated))
        return BfsResult(success, steps, path, grasp, len(evaluated), views, levels, exhausted,
                         time.perf_counter() - t0)

    root = frozenset({start.key()})
    g = grasp_for(root)
    if g is not None:
        return result(True, 0, [start], g, [1])
    frontier: list[tuple[list[Viewpoint], frozenset]] = [([start], root)]
    seen = {(start.key(), root)}
    levels = [1]
    for level in range(1, max_moves + 1):
        nodes: list[tuple[list[Viewpoint], frozenset]] = []  # this level's new nodes, parent by parent N..NW
        parents: list[tuple[frozenset, int, int]] = []  # (parent view set, first node, end) per parent
        for path, keys in frontier:
            cur = path[-1]
            first = len(nodes)
            for d in range(8):
                nv = move(cur, d, cfg.step_deg)
                if not is_valid(nv, cfg):
                    continue
                k = nv.key()
                vps.setdefault(k, nv)
                nkeys = keys | {k}
                node = (k, nkeys)
                if node in seen:
                    continue
                seen.add(node)
                nodes.append((path + [nv], nkeys))
            if len(nodes) > first:
                parents.append((keys, first, len(nodes)))
        fits = max_evaluations is None or len(evaluated) + len(nodes) <= max_evaluations
        if rank is not None and len(nodes) <= RANK_MAX_NODES and fits:
            score = [0.0] * len(nodes)
            for keys, a, b in parents:
                todo = [i for i in range(a, b) if nodes[i][1] not in evaluated]
                if todo:
                    for i, v in zip(todo, rank(state_of(keys), [nodes[i][0][-1] for i in todo])):
                        score[i] = v
            # most predicted points first; stable, so ties keep the generation order
            nodes = [nodes[i] for i in sorted(range(len(nodes)), key=lambda i: -score[i])]
        nxt_frontier = []
        for npath, nkeys in nodes:
            if nkeys not in evaluated and max_evaluations is not None and len(evaluated) >= max_evaluations:
                return result(False, None, [start], None, levels + [len(nxt_frontier)], True)
            g = grasp_for(nkeys)
            if g is not None:
                return result(True, level, npath, g, levels + [len(nxt_frontier) + 1])
            nxt_frontier.append((npath, nkeys))
        levels.append(len(nxt_frontier))
        frontier = nxt_frontier
    return result(False, None, [start], None, levels)


def run_bfs_episode(scene: Scene, seed: int = 0, config: AvConfig | None = None, *, start: Viewpoint | None = None,
                    max_moves: int = MAX_MOVES, grasp_config: GraspConfig | None = None,
                    renderer: str | None = None, max_evaluations: int | None = 20000,
                    synthesizer: Synthesizer | None = None,
                    cache: ViewCache | None = None, order: str = "visibility") -> EpisodeRecord:
    """BFS as an episode record (policy "bfs"): steps = the optimum, path = one optimal path."""
    cfg = config or scene.config
    start = start or Viewpoint(*cfg.viewsphere.start)
    cache = cache or ViewCache(scene, cfg, renderer)
    res = bfs_search(cache, start, max_moves, grasp_config, max_evaluations, synthesizer, order)
    rec = EpisodeRecord(scene.spec.id, scene.yaw_deg, scene.pose_index, "bfs", seed, res.success,
                        res.steps if res.success else max_moves, res.path, res.grasp,
                        object_pose=scene.object_pose.copy(), mesh_path=str(scene.spec.mesh_path))
    rec.timings = {"render_s": [], "perception_s": [], "grasp_s": [], "policy_s": [res.time_s]}
    rec.effective_steps = effective_steps(rec.path, cfg)
    rec.extra = {"bfs_evaluations": res.evaluations, "bfs_views": res.views,
                 "bfs_budget_exhausted": res.budget_exhausted}
    return rec
