"""Self-supervised training data and the PCA+LDA / PCA+LR policies (paper 4.3.1; docs/method.md M4.8, M5).

Data generation, per random object pose (one benchmark task, policy "ssl"):
  * the pose: pose number i of object o draws (stable pose, integer yaw in that pose's range) from a numpy
    Generator seeded with (seed, crc32(o), i), so poses do not depend on how many are generated;
  * home poses: the D2 tree from the start viewpoint. We use the benchmark start (azimuth 180, polar 180/7) of
    docs/method.md M1.2 (one start for every policy); the original collected its data from (180, 45). Node 0 = start,
    nodes 1..8 = one step in direction 0..7, nodes 9..16 = a second step in the same direction (tree "d2"; "d1"
    drops the grandchildren, "d0" keeps only the start). A node is the fused state of the views along its
    path. Nodes whose state already has a grasp are dropped, with their descendants; invalid moves too;
  * each home pose, deepest first: one step in each of the 8 directions (seeded random order; the first grasp
    is the one-step solution, and the remaining directions are still checked, only to record which work); if none, `rounds` (3) rounds of random walks of up to `max_walk` (4) moves from each one-step
    child (each move uniform among the valid directions; stop at a grasp), the walk budget shrinking to beat
    the best path found so far; a child home pose's solution (one step more) counts too. Shortest path wins
    (ties: higher grasp quality). Rows are kept for 1..max_steps (5) moves;
  * row = HAF vector (avlib.policies.haf, 52 long) of the home pose's state seen from the home viewpoint, label
    = first direction (0..7) taken from the home pose, steps, path, grasp quality, and `known_steps`: per first
    direction the fewest moves to a grasp found along a path starting with it (every one-step grasp, the first
    direction of each successful walk, a child home pose's solution; 0 = none found). It is a lower bound of the
    set of directions that work (a direction a walk never tried may work too); the label is unchanged by it.
Every viewpoint of a scene is rendered once (ViewCache) and grasp synthesis is memoised by the set of views, both
shared between the poses of one scene (object, stable pose, yaw; `generate_task`). The scenes are rendered with
`training_config()`: the paper's configuration with the renderer "convex" (docs/choices.md C32), which hits the
closed convex training prisms by their face planes (float64) instead of casting them through Embree, 3-5x faster per
view; any other mesh renders as "open3d", bit for bit.

Storage (``out`` = results/models/ssl by default):
  gen/            the resumable benchmark store (avlib.study.run_benchmark): one row per pose with its rows
                  as JSON; gen/ssl_params.json records the generation parameters (a mismatch is refused)
  data.parquet    the flat training table (one row per home pose: ids, label, steps, s00..s51)
  pca_lda.joblib, pca_lr.joblib + pca_lda.json, pca_lr.json (metadata)

Fitting the PCA pipelines on this table: avlib.learning.fitting.
"""
from __future__ import annotations

import dataclasses
import functools
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

import numpy as np

from avlib.files import atomic_write
from avlib.policies.models import SSL_TRAIN_HINT, ssl_model_dir
from avlib.study.presets import TRAIN_PRISMS
from avlib.study.tasks import name_crc

if TYPE_CHECKING:
    import pandas as pd

    from avlib.config import AvConfig
    from avlib.episode.engine import ViewCache
    from avlib.episode.memo import GraspMemo, Synthesizer
    from avlib.geometry import Viewpoint
    from avlib.grasp.synthesis import Grasp
    from avlib.perception.state import EnvironmentState
    from avlib.study.tasks import Task

TRAINING_RENDERER = "convex"  # the renderer of the training scenes (docs/choices.md C32)
DATA_FILE = "data.parquet"
GEN_DIR = "gen"
PARAMS_FILE = "ssl_params.json"
STATE_LEN = 52
STATE_COLUMNS = tuple(f"s{i:02d}" for i in range(STATE_LEN))
# per first direction 0..7 (N..NW): the fewest moves to a grasp the generator found from the home pose along a
# path starting with it (0 = none found); -1 in every column for data generated before this was recorded
KNOWN_COLUMNS = tuple(f"known{d}" for d in range(8))
POLICY = "ssl"
N_POSES_OPEN = 0  # Task.n_poses of the ssl grid: poses are seeded one by one, so the grid has no fixed size


class SSLError(RuntimeError):
    """Bad generation/training input (too little data, mixed parameters, ...); the message says what to do."""



# ------------------------------------------------------------------------------------------------ generation
@dataclass(frozen=True)
class GenParams:
    """Data-generation settings (module docstring)."""

    tree: str = "d2"  # d0: start only; d1: + the 8 one-step poses; d2: + their same-direction grandchildren
    rounds: int = 3  # random-walk rounds
    max_walk: int = 4  # moves per random walk (from a one-step child)
    max_steps: int = 5  # rows kept for 1..max_steps moves

    def __post_init__(self) -> None:
        if self.tree not in ("d0", "d1", "d2"):
            raise ValueError(f"tree must be d0, d1 or d2, got {self.tree!r}")
        if self.rounds < 0 or self.max_walk < 0 or self.max_steps < 1:
            raise ValueError(f"bad generation parameters {self}")




def random_pose(object_id: str, pose_number: int, seed: int = 0) -> tuple[int, float]:
    """(stable pose index, integer yaw in its range) of pose number `pose_number`, seeded per pose."""
    from avlib.sim.objects import get_object

    poses = get_object(object_id).poses
    rng = np.random.default_rng([seed, name_crc(object_id), pose_number])
    p = int(rng.integers(len(poses)))
    yaw = int(rng.integers(int(poses[p].yaw_min), int(poses[p].yaw_max), endpoint=True))
    return p, float(yaw)


def make_ssl_tasks(objects: Sequence[str] = TRAIN_PRISMS, n_poses: int = 1000, seed: int = 0) -> list[Task]:
    """One benchmark Task per (object, pose number 0..n_poses-1), policy "ssl", in the order pose 0 of every
    object, pose 1 of every object, ..."""
    from avlib.study.tasks import Task, episode_seed

    if n_poses < 0 or seed < 0:
        raise ValueError(f"need n_poses >= 0 and seed >= 0 (got {n_poses}, {seed})")
    out = []
    for i in range(n_poses):  # pose by pose across the objects: an interrupted run has every object alike
        for o in objects:
            p, yaw = random_pose(o, i, seed)
            out.append(Task(o, p, i, yaw, POLICY, episode_seed(seed, o, i, POLICY), seed, N_POSES_OPEN))
    return out


def _tree(tree: str) -> list[tuple[int, int | None, list[int]]]:
    """(node id, parent id, directions from the start) of the D2 tree, original numbering."""
    nodes: list[tuple[int, int | None, list[int]]] = [(0, None, [])]
    if tree in ("d1", "d2"):
        nodes += [(1 + d, 0, [d]) for d in range(8)]
    if tree == "d2":
        nodes += [(9 + d, 1 + d, [d, d]) for d in range(8)]
    return nodes


def generate_pose(cache: ViewCache, seed: int, params: GenParams = GenParams(), start: Viewpoint | None = None,
                  synthesizer: Synthesizer | None = None) -> dict:
    """Training rows of one scene (module docstring). Returns {"rows": [...], stats...}."""
    from avlib.episode.engine import default_synthesizer
    from avlib.episode.memo import GraspMemo
    from avlib.geometry import Viewpoint

    t0 = time.perf_counter()
    synth = synthesizer or default_synthesizer()
    vcfg = cache.config.viewsphere
    start = start or Viewpoint(*vcfg.start)
    rng = np.random.default_rng(seed)
    n_views = len(cache.views)  # a shared cache may hold earlier poses' views and syntheses
    base = cache.start_state(start)
    memo = cache.grasp_memo(synth) if cache.share_grasps else GraspMemo(synth)
    n_memo = len(memo)
    home, n_grasp, n_invalid = _home_poses(cache, memo, base, start, params.tree)

    rows = []
    n_no_object = 0
    for nid in sorted(home, key=lambda k: (-len(home[k].dirs), k)):  # deepest first
        h = home[nid]
        best = _solve_home(cache, memo, home, h, rng, params)
        h.solution = best
        if best is None or not 1 <= best[0] <= params.max_steps:
            continue
        if len(h.state.object_points) == 0:  # no object points in the home state: no HAF vector
            n_no_object += 1
            continue
        rows.append(_training_row(h, best))
    rows.sort(key=lambda r: r["home_node"])
    return {"rows": rows, "n_home": len(home), "n_home_with_grasp": n_grasp, "n_invalid": n_invalid,
            "n_no_object": n_no_object, "n_syntheses": len(memo) - n_memo, "n_views": len(cache.views) - n_views,
            "gen_s": time.perf_counter() - t0}


# (steps, -quality, directions): the best path found from a home pose; smaller (steps, -quality) is better
_Solution = tuple[int, float, list[int]]


@dataclass
class _HomePose:
    """A node of the home-pose tree: its parent node, the directions and viewpoints (start first) that reach it,
    the fused state of those views and their view-set key, and the best path found from it (once solved)."""

    id: int
    parent: int | None
    dirs: list[int]
    path: list[Viewpoint]
    state: EnvironmentState
    keys: frozenset
    solution: _Solution | None = None
    known: list[int] = dataclasses.field(default_factory=lambda: [0] * 8)  # per first direction: fewest steps found

    def know(self, d: int, steps: int) -> None:
        """Record that a path starting with direction d reached a grasp in `steps` moves."""
        if self.known[d] == 0 or steps < self.known[d]:
            self.known[d] = int(steps)


def _extend(cache: ViewCache, state: EnvironmentState, keys: frozenset, vp: Viewpoint
            ) -> tuple[EnvironmentState, frozenset]:
    """The state and view-set key after adding the view at `vp`."""
    return cache.add(state, vp), keys | {vp.key()}


def _quality(grasp: Grasp) -> float:
    return float(getattr(grasp, "quality", 0.0))


def _home_poses(cache: ViewCache, memo: GraspMemo, base: EnvironmentState, start: Viewpoint,
                tree: str) -> tuple[dict[int, _HomePose], int, int]:
    """The home poses of the tree (`_tree`) in node order: a node whose state already has a grasp is dropped
    with its descendants, and so is a node reached by an invalid move. Returns (home poses by node id, number
    dropped for a grasp, number dropped as invalid)."""
    from avlib.geometry import is_valid, move

    vcfg = cache.config.viewsphere
    home: dict[int, _HomePose] = {}
    n_grasp = n_invalid = 0
    for nid, parent, dirs in _tree(tree):
        if parent is not None and parent not in home:
            continue
        if parent is None:
            vp, st, keys = start, base, frozenset({start.key()})
            path = [start]
        else:
            ph = home[parent]
            vp = move(ph.path[-1], dirs[-1], vcfg.step_deg)
            if not is_valid(vp, vcfg):
                n_invalid += 1
                continue
            st, keys = _extend(cache, ph.state, ph.keys, vp)
            path = ph.path + [vp]
        if memo.grasp(keys, st) is not None:
            n_grasp += 1
            continue
        home[nid] = _HomePose(nid, parent, dirs, path, st, keys)
    return home, n_grasp, n_invalid


class _Best:
    """The best solution offered so far: fewest steps, then the higher grasp quality (the first offer on ties)."""

    def __init__(self) -> None:
        self.solution: _Solution | None = None

    def offer(self, dirs: list[int], q: float) -> None:
        cand = (len(dirs), -q, dirs)
        if self.solution is None or cand[:2] < self.solution[:2]:
            self.solution = cand


def _solve_home(cache: ViewCache, memo: GraspMemo, home: dict[int, _HomePose], h: _HomePose,
                rng: np.random.Generator, params: GenParams) -> _Solution | None:
    """The shortest path to a grasp from home pose `h`: a solved child home pose's solution (one step more),
    one step in each direction (random order, stop at the first grasp), then random walks if no one-step
    solution was found."""
    best = _Best()
    for c in home.values():  # a child home pose's solution, one step more
        if c.parent == h.id and c.solution is not None:
            best.offer([c.dirs[-1]] + c.solution[2], -c.solution[1])
            h.know(c.dirs[-1], 1 + c.solution[0])
    children = _one_step(cache, memo, h, rng, best)
    if best.solution is None or best.solution[0] > 1:
        _random_walks(cache, memo, children, rng, params, best, h)
    return best.solution


def _one_step(cache: ViewCache, memo: GraspMemo, h: _HomePose, rng: np.random.Generator,
              best: _Best) -> list[tuple[int, Viewpoint, EnvironmentState, frozenset]]:
    """One step from the home pose in each of the 8 directions in a seeded random order; offers the first that
    has a grasp and stops there. Returns the (direction, viewpoint, state, key) of the grasp-less valid steps."""
    from avlib.geometry import is_valid, move

    vcfg = cache.config.viewsphere
    cur = h.path[-1]
    children = []
    found = False
    for d in rng.permutation(8):
        d = int(d)
        vp = move(cur, d, vcfg.step_deg)
        if not is_valid(vp, vcfg):
            continue
        st, keys = _extend(cache, h.state, h.keys, vp)
        g = memo.grasp(keys, st)
        if g is not None:
            h.know(d, 1)
            if not found:  # the label: the first one-step grasp in the seeded order
                best.offer([d], _quality(g))
                found = True
            continue  # the remaining directions are checked only to record which ones work
        if not found:
            children.append((d, vp, st, keys))
    return children


def _random_walks(cache: ViewCache, memo: GraspMemo, children: list[tuple[int, Viewpoint, EnvironmentState, frozenset]],
                  rng: np.random.Generator, params: GenParams, best: _Best, home: _HomePose | None = None) -> None:
    """`params.rounds` rounds of one random walk from each one-step child; the walk budget (moves after the
    first) starts at max_walk and shrinks so that a walk can only beat the best solution so far."""
    limit = params.max_walk if best.solution is None else min(params.max_walk, best.solution[0] - 2)
    for _ in range(params.rounds):
        for d, vp, st, keys in children:
            if limit < 1:
                break
            found = _random_walk(cache, memo, vp, st, keys, [d], limit, rng)
            if found is not None:
                best.offer(found[0], _quality(found[1]))
                if home is not None:
                    home.know(found[0][0], len(found[0]))
                limit = min(limit, best.solution[0] - 2)


def _random_walk(cache: ViewCache, memo: GraspMemo, pos: Viewpoint, state: EnvironmentState, keys: frozenset,
                 dirs: list[int], limit: int, rng: np.random.Generator) -> tuple[list[int], Grasp] | None:
    """Up to `limit` moves, each uniform among the valid directions from the current viewpoint; stops at the
    first state with a grasp and returns (all directions from the home pose, grasp), else None."""
    from avlib.geometry import is_valid, move, moves_all_valid

    vcfg = cache.config.viewsphere
    for _step in range(limit):
        if moves_all_valid(pos, vcfg.step_deg, vcfg):  # the same draw, without the 7 moves not taken
            dd = int(rng.integers(8))
            pos = move(pos, dd, vcfg.step_deg)
        else:
            valid = [(dd, nv) for dd in range(8) if is_valid(nv := move(pos, dd, vcfg.step_deg), vcfg)]
            if not valid:
                return None
            dd, pos = valid[int(rng.integers(len(valid)))]
        state, keys = _extend(cache, state, keys, pos)
        dirs = dirs + [dd]
        g = memo.grasp(keys, state)
        if g is not None:
            return dirs, g
    return None


def _training_row(h: _HomePose, best: _Solution) -> dict:
    """The stored row of a solved home pose: its HAF vector from the home viewpoint (rounded to 1e-6), label =
    the first direction of the best path, steps, path directions, grasp quality (deg)."""
    from avlib.policies.haf import state_vector

    x = state_vector(h.state, h.path[-1])
    return {"home_node": h.id, "home_depth": len(h.dirs),
            "home_path": [[round(v.azimuth, 6), round(v.polar, 6)] for v in h.path],
            "label": int(best[2][0]), "steps": int(best[0]), "path_dirs": [int(d) for d in best[2]],
            "quality": float(-best[1]), "known_steps": [int(k) for k in h.known],
            "state": [round(float(v), 6) for v in x]}


@functools.lru_cache(maxsize=1)
def training_config() -> AvConfig:
    """The configuration of the training scenes: `paper()` with sim.renderer = TRAINING_RENDERER ("convex"). One
    object per process, as the scene cache is keyed by the configuration object."""
    from avlib.config import paper

    cfg = paper()
    return cfg.with_(sim=dataclasses.replace(cfg.sim, renderer=TRAINING_RENDERER))


def generate_task(task: Task, config: AvConfig | None = None, params: GenParams = GenParams()) -> dict:
    """avlib.study episode function: the training rows of one (object, pose_index, yaw) in one row.

    The scene, its rendered views and the grasp of every view set stay in the worker between consecutive poses of
    the same (object, stable pose, yaw) (avlib.study.dispatch.pose_scene; the runner hands a worker every pose of a
    scene in a row): 2000 training poses hold about 800 distinct scenes. Rows do not depend on it (a fused state
    and its grasp depend only on the view set); n_views and n_syntheses count what this pose added."""
    from avlib.study.dispatch import dropping_scene_on_error, pose_scene

    cfg = config or training_config()
    t0 = time.perf_counter()
    _, cache = pose_scene(task, cfg)
    with dropping_scene_on_error():
        out = generate_pose(cache, task.seed, params)
    return {"success": True, "n_rows": len(out["rows"]), **out,
            "time_s": time.perf_counter() - t0}


def _check_params(gen_dir: Path, params: GenParams, objects: Sequence[str], force: bool) -> None:
    p = gen_dir / PARAMS_FILE
    want = {"params": dataclasses.asdict(params)}
    if p.is_file():
        have = json.loads(p.read_text())
        if have.get("params") != want["params"] and not force:
            raise SSLError(f"{gen_dir} holds data generated with {have.get('params')}, not {want['params']}: "
                           "use another --out folder (or force=True to mix)")
        objs = list(dict.fromkeys([*have.get("objects", []), *objects]))
    else:
        objs = list(objects)
    gen_dir.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps({**want, "objects": objs}, indent=2))


def generate(n_poses: int, out: str | Path | None = None, *, objects: Sequence[str] = TRAIN_PRISMS,
             seed: int = 0, workers: int = 1, executor: str | None = None, params: GenParams = GenParams(),
             config: AvConfig | None = None, progress: bool = True, force: bool = False) -> pd.DataFrame:
    """Generate (resumably) the rows of poses 0..n_poses-1 of each object into <out>/gen and write the flat
    <out>/data.parquet of every pose stored there. Returns the flat DataFrame. `config` defaults to
    `training_config()`; a store refuses to mix rows of another configuration."""
    from avlib.study.runner import run_benchmark

    config = training_config() if config is None else config
    out = ssl_model_dir(out)
    gen_dir = out / GEN_DIR
    _check_params(gen_dir, params, objects, force)
    tasks = make_ssl_tasks(objects, n_poses, seed)
    executor = executor or ("serial" if workers == 1 else "process")
    run_benchmark(tasks, gen_dir, config=config, executor=executor, workers=workers,
                  episode_fn=functools.partial(generate_task, params=params), chunk_size=4, progress=progress,
                  force=force, retry_errors=True)
    df = load_generated(gen_dir)
    write_data(df, out / DATA_FILE)
    return df


def load_generated(gen_dir: str | Path) -> pd.DataFrame:
    """Flat training table (one row per home pose) of a generation store, sorted by (object, pose, node)."""
    import pandas as pd

    from avlib.study.store import load_results

    res = load_results(gen_dir)
    recs = []
    for r in res.itertuples(index=False):
        if getattr(r, "error", "") or not isinstance(getattr(r, "rows", None), list):
            continue
        for row in r.rows:
            st = row["state"]
            recs.append({"object": r.object, "pose_number": int(r.pose_number), "pose_index": int(r.pose_index),
                         "yaw_deg": float(r.yaw_deg), "home_node": int(row["home_node"]),
                         "home_depth": int(row["home_depth"]), "label": int(row["label"]),
                         "steps": int(row["steps"]), "quality": float(row["quality"]),
                         "home_path": json.dumps(row["home_path"]), "path_dirs": json.dumps(row["path_dirs"]),
                         **dict(zip(KNOWN_COLUMNS, _known(row))),
                         **dict(zip(STATE_COLUMNS, (float(v) for v in st)))})
    cols = ["object", "pose_number", "pose_index", "yaw_deg", "home_node", "home_depth", "label", "steps",
            "quality", "home_path", "path_dirs", *KNOWN_COLUMNS, *STATE_COLUMNS]
    df = pd.DataFrame(recs, columns=cols)
    return df.sort_values(["object", "pose_number", "home_node"], kind="stable").reset_index(drop=True)


def generation_stats(gen_dir: str | Path) -> dict:
    """Per-pose timing and counts of a generation store (views and syntheses: what each pose added; poses of one
    scene share them since the views are shared, before that each pose's own)."""
    from avlib.study.store import load_results

    res = load_results(gen_dir)
    ok = res[res["error"].fillna("").astype(str) == ""] if len(res) else res
    t = ok["time_s"].astype(float) if "time_s" in ok else None
    return {"poses": int(len(res)), "poses_ok": int(len(ok)),
            "errors": int(len(res) - len(ok)),
            "rows": int(ok["n_rows"].sum()) if len(ok) else 0,
            "time_s_median": float(t.median()) if t is not None and len(t) else None,
            "time_s_mean": float(t.mean()) if t is not None and len(t) else None,
            "syntheses_median": float(ok["n_syntheses"].median()) if len(ok) else None,
            "views_median": float(ok["n_views"].median()) if len(ok) else None}


def _known(row: dict) -> list[int]:
    k = row.get("known_steps")
    return [int(v) for v in k] if isinstance(k, list) and len(k) == 8 else [-1] * 8


def write_data(df: pd.DataFrame, path: str | Path) -> Path:
    return atomic_write(path, lambda fh: df.to_parquet(fh, index=False, compression="zstd"))


def load_data(path: str | Path | None = None) -> pd.DataFrame:
    """The flat training table (default <model dir>/data.parquet)."""
    import pandas as pd

    p = Path(path) if path is not None else ssl_model_dir() / DATA_FILE
    if p.is_dir():
        p = p / DATA_FILE
    if not p.is_file():
        raise SSLError(f"no training data at {p}: generate it with `{SSL_TRAIN_HINT}`")
    return pd.read_parquet(p)
