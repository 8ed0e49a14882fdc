"""Self-supervised training data and the PCA+LDA / PCA+LR policies (paper 4.3.1; original_system.md 4.8, 5).

Data generation, per random object pose (one benchmark task, policy "ssl"):
  * the pose: pose number i of object o draws (stable pose, integer yaw in that pose's range) from a numpy
    Generator seeded with (seed, crc32(o), i), so poses do not depend on how many are generated;
  * home poses: the D2 tree from the start viewpoint. We use the benchmark start (azimuth 180, polar 180/7) of
    design.md (one start for every policy); the original collected its data from (180, 45). Node 0 = start,
    nodes 1..8 = one step in direction 0..7, nodes 9..16 = a second step in the same direction (tree "d2"; "d1"
    drops the grandchildren, "d0" keeps only the start). A node is the fused state of the views along its
    path. Nodes whose state already has a grasp are dropped, with their descendants; invalid moves too;
  * each home pose, deepest first: one step in each of the 8 directions (seeded random order, stop at the
    first grasp); if none, `rounds` (3) rounds of random walks of up to `max_walk` (4) moves from each one-step
    child (each move uniform among the valid directions; stop at a grasp), the walk budget shrinking to beat
    the best path found so far; a child home pose's solution (one step more) counts too. Shortest path wins
    (ties: higher grasp quality). Rows are kept for 1..max_steps (5) moves;
  * row = HAF vector (avlib.policies.haf, 52 long) of the home pose's state seen from the home viewpoint, label
    = first direction (0..7) taken from the home pose, steps, path, grasp quality.
Every viewpoint of a pose is rendered once (ViewCache) and grasp synthesis is memoised by the set of views.

Storage (``out`` = results/models/ssl by default):
  gen/            the resumable benchmark store (avlib.benchmark.run_benchmark): one row per pose with its rows
                  as JSON; gen/ssl_params.json records the generation parameters (a mismatch is refused)
  data.parquet    the flat training table (one row per home pose: ids, label, steps, s00..s51)
  pca_lda.joblib, pca_lr.joblib + pca_lda.json, pca_lr.json (metadata)

Training: StandardScaler -> PCA(n_components) -> LinearDiscriminantAnalysis() / one-vs-rest
LogisticRegression(solver='liblinear'). n_components 26 (paper) or a float in (0, 1) = variance kept (the
original code: 0.85).
"""
from __future__ import annotations

import argparse
import dataclasses
import datetime as _dt
import functools
import json
import os
import sys
import time
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from .files import atomic_write, file_sha256
from .objects import REPO_ROOT

TRAIN_PRISMS: tuple[str, ...] = ("prism_10x8x4", "prism_20x6x5")
KINDS: tuple[str, ...] = ("pca_lda", "pca_lr")
MODEL_DIR_ENV = "AVLIB_SSL_DIR"
DEFAULT_DIR = REPO_ROOT / "results" / "models" / "ssl"
DATA_FILE = "data.parquet"
GEN_DIR = "gen"
PARAMS_FILE = "ssl_params.json"
STATE_LEN = 52
STATE_COLUMNS = tuple(f"s{i:02d}" for i in range(STATE_LEN))
POLICY = "ssl"
N_POSES_OPEN = 0  # Task.n_poses of the ssl grid: poses are seeded one by one, so the grid has no fixed size
TRAIN_HINT = "python -m avlib train ssl --poses 1000"


class SSLError(RuntimeError):
    """Bad generation/training input (too little data, mixed parameters, ...); the message says what to do."""


def model_dir(path: str | Path | None = None) -> Path:
    """Where models live: `path`, else $AVLIB_SSL_DIR, else <repo>/results/models/ssl."""
    if path is not None:
        return Path(path)
    return Path(os.environ.get(MODEL_DIR_ENV) or DEFAULT_DIR)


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


def _crc(s: str) -> int:
    return zlib.crc32(s.encode("utf-8"))


def random_pose(object_id: str, pose_number: int, seed: int = 0) -> tuple[int, float]:
    """(stable pose index, integer yaw in its range) of pose number `pose_number`, seeded per pose."""
    from .objects import get_object

    poses = get_object(object_id).poses
    rng = np.random.default_rng([seed, _crc(object_id), pose_number])
    p = int(rng.integers(len(poses)))
    yaw = int(rng.integers(int(poses[p].yaw_min), int(poses[p].yaw_max), endpoint=True))
    return p, float(yaw)


def make_ssl_tasks(objects: Sequence[str] = TRAIN_PRISMS, n_poses: int = 1000, seed: int = 0) -> list:
    """One benchmark Task per (object, pose number 0..n_poses-1), policy "ssl"."""
    from .benchmark import Task, episode_seed

    if n_poses < 0 or seed < 0:
        raise ValueError(f"need n_poses >= 0 and seed >= 0 (got {n_poses}, {seed})")
    out = []
    for o in objects:
        for i in range(n_poses):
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


def generate_pose(cache, seed: int, params: GenParams = GenParams(), start=None,
                  synthesizer: Callable | None = None) -> dict:
    """Training rows of one scene (module docstring). Returns {"rows": [...], stats...}."""
    from .episode import default_synthesizer
    from .geometry import Viewpoint, is_valid, move
    from .policies.haf import state_vector

    t0 = time.perf_counter()
    synth = synthesizer or default_synthesizer()
    vcfg = cache.config.viewsphere
    start = start or Viewpoint(*vcfg.start)
    rng = np.random.default_rng(seed)
    base = cache.start_state(start)
    memo: dict[frozenset, Any] = {}

    def grasp(keys: frozenset, st):
        if keys not in memo:
            memo[keys] = synth(st)
        return memo[keys]

    def extend(st, keys: frozenset, vp):
        return cache.add(st, vp), keys | {vp.key()}

    def quality(g) -> float:
        return float(getattr(g, "quality", 0.0))

    # home poses in index order; a node with a grasp is dropped with its descendants
    home: dict[int, dict] = {}
    dropped: set[int] = set()
    n_grasp = n_invalid = 0
    for nid, parent, dirs in _tree(params.tree):
        if parent is not None and parent not in home:
            dropped.add(nid)
            continue
        if parent is None:
            vp, st, keys = start, base, frozenset({start.key()})
            path = [start]
        else:
            ph = home[parent]
            vp = move(ph["path"][-1], dirs[-1], vcfg.step_deg)
            if not is_valid(vp, vcfg):
                n_invalid += 1
                dropped.add(nid)
                continue
            st, keys = extend(ph["state"], ph["keys"], vp)
            path = ph["path"] + [vp]
        if grasp(keys, st) is not None:
            n_grasp += 1
            dropped.add(nid)
            continue
        home[nid] = {"id": nid, "parent": parent, "dirs": dirs, "path": path, "state": st, "keys": keys,
                     "solution": None}

    rows = []
    n_no_object = 0
    for nid in sorted(home, key=lambda k: (-len(home[k]["dirs"]), k)):  # deepest first
        h = home[nid]
        cur, st_h, keys_h = h["path"][-1], h["state"], h["keys"]
        best: tuple | None = None  # (steps, -quality, dirs)

        def offer(dirs: list[int], q: float) -> None:
            nonlocal best
            cand = (len(dirs), -q, dirs)
            if best is None or cand[:2] < best[:2]:
                best = cand

        for c in home.values():  # a child home pose's solution, one step more
            if c["parent"] == nid and c["solution"] is not None:
                offer([c["dirs"][-1]] + c["solution"][2], -c["solution"][1])
        children = []
        for d in rng.permutation(8):
            d = int(d)
            vp = move(cur, d, vcfg.step_deg)
            if not is_valid(vp, vcfg):
                continue
            st, keys = extend(st_h, keys_h, vp)
            g = grasp(keys, st)
            if g is not None:
                offer([d], quality(g))
                break
            children.append((d, vp, st, keys))
        if best is None or best[0] > 1:
            limit = params.max_walk if best is None else min(params.max_walk, best[0] - 2)
            for _ in range(params.rounds):
                for d, vp, st, keys in children:
                    if limit < 1:
                        break
                    pos, st_w, keys_w, dirs = vp, st, keys, [d]
                    for _step in range(limit):
                        valid = [(dd, nv) for dd in range(8)
                                 if is_valid(nv := move(pos, dd, vcfg.step_deg), vcfg)]
                        if not valid:
                            break
                        dd, pos = valid[int(rng.integers(len(valid)))]
                        st_w, keys_w = extend(st_w, keys_w, pos)
                        dirs = dirs + [dd]
                        g = grasp(keys_w, st_w)
                        if g is not None:
                            offer(dirs, quality(g))
                            limit = min(limit, best[0] - 2)
                            break
        h["solution"] = best
        if best is None or not 1 <= best[0] <= params.max_steps:
            continue
        try:
            x = state_vector(st_h, cur)
        except ValueError:  # no object points in the home state: no HAF vector
            n_no_object += 1
            continue
        rows.append({"home_node": nid, "home_depth": len(h["dirs"]),
                     "home_path": [[round(v.azimuth, 6), round(v.polar, 6)] for v in h["path"]],
                     "label": int(best[2][0]), "steps": int(best[0]), "path_dirs": [int(d) for d in best[2]],
                     "quality": float(-best[1]), "state": [round(float(v), 6) for v in x]})
    rows.sort(key=lambda r: r["home_node"])
    return {"rows": rows, "n_home": len(home), "n_home_with_grasp": n_grasp, "n_invalid": n_invalid,
            "n_no_object": n_no_object, "n_syntheses": len(memo), "n_views": len(cache.views),
            "gen_s": time.perf_counter() - t0}


def generate_task(task, config=None, params: GenParams = GenParams()) -> dict:
    """avlib.benchmark episode function: the training rows of one (object, pose_index, yaw) in one row."""
    from .config import paper
    from .episode import ViewCache
    from .sim import Scene

    cfg = config or paper()
    t0 = time.perf_counter()
    with Scene(task.object, yaw_deg=task.yaw_deg, pose_index=task.pose_index, config=cfg) as scene:
        out = generate_pose(ViewCache(scene, cfg), task.seed, params)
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
             config=None, progress: bool = True, force: bool = False) -> "Any":
    """Generate (resumably) the rows of poses 0..n_poses-1 of each object into <out>/gen and write the flat
    <out>/data.parquet of every pose stored there. Returns the flat DataFrame."""
    from .benchmark import run_benchmark

    out = model_dir(out)
    gen_dir = out / GEN_DIR
    _check_params(gen_dir, params, objects, force)
    tasks = make_ssl_tasks(objects, n_poses, seed)
    executor = executor or ("serial" if workers == 1 else "process")
    run_benchmark(tasks, gen_dir, config=config, executor=executor, workers=workers,
                  episode_fn=functools.partial(generate_task, params=params), chunk_size=4, progress=progress,
                  force=force)
    df = load_generated(gen_dir)
    write_data(df, out / DATA_FILE)
    return df


def load_generated(gen_dir: str | Path):
    """Flat training table (one row per home pose) of a generation store, sorted by (object, pose, node)."""
    import pandas as pd

    from .benchmark import load_results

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
                         **dict(zip(STATE_COLUMNS, (float(v) for v in st)))})
    cols = ["object", "pose_number", "pose_index", "yaw_deg", "home_node", "home_depth", "label", "steps",
            "quality", "home_path", "path_dirs", *STATE_COLUMNS]
    df = pd.DataFrame(recs, columns=cols)
    return df.sort_values(["object", "pose_number", "home_node"], kind="stable").reset_index(drop=True)


def generation_stats(gen_dir: str | Path) -> dict:
    """Per-pose timing and counts of a generation store."""
    from .benchmark import load_results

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


def write_data(df, path: str | Path) -> Path:
    return atomic_write(path, lambda fh: df.to_parquet(fh, index=False, compression="zstd"))


def load_data(path: str | Path | None = None):
    """The flat training table (default <model dir>/data.parquet)."""
    import pandas as pd

    p = Path(path) if path is not None else model_dir() / DATA_FILE
    if p.is_dir():
        p = p / DATA_FILE
    if not p.is_file():
        raise SSLError(f"no training data at {p}: generate it with `{TRAIN_HINT}`")
    return pd.read_parquet(p)


# -------------------------------------------------------------------------------------------------- training
def parse_components(value: str | float | int) -> int | float:
    """26 -> 26 (components), 0.85 -> 0.85 (variance fraction)."""
    v = float(value)
    if v >= 1 and v == int(v):
        return int(v)
    if 0 < v < 1:
        return v
    raise ValueError(f"n_components must be an integer >= 1 or a variance fraction in (0, 1), got {value!r}")


def make_pipeline(kind: str, n_components: int | float = 26, seed: int = 0):
    """StandardScaler -> PCA(n_components) -> LDA() (pca_lda) or one-vs-rest liblinear LR (pca_lr)."""
    from sklearn.decomposition import PCA
    from sklearn.discriminant_analysis import LinearDiscriminantAnalysis
    from sklearn.linear_model import LogisticRegression
    from sklearn.multiclass import OneVsRestClassifier
    from sklearn.pipeline import Pipeline
    from sklearn.preprocessing import StandardScaler

    if kind == "pca_lda":
        clf = LinearDiscriminantAnalysis()
    elif kind == "pca_lr":  # liblinear is binary only in sklearn >= 1.7: one-vs-rest made explicit
        clf = OneVsRestClassifier(LogisticRegression(solver="liblinear"))
    else:
        raise ValueError(f"unknown model kind {kind!r}: {', '.join(KINDS)}")
    return Pipeline([("scale", StandardScaler()), ("pca", PCA(n_components=n_components, random_state=seed)),
                     ("clf", clf)])


def _xy(df) -> tuple[np.ndarray, np.ndarray]:
    return df[list(STATE_COLUMNS)].to_numpy(float), df["label"].to_numpy(int)


def fit(kind: str, X: np.ndarray, y: np.ndarray, n_components: int | float = 26, seed: int = 0):
    """Fit a pipeline; an integer n_components is capped at min(rows, features) (small data sets)."""
    X, y = np.asarray(X, float), np.asarray(y, int)
    if len(np.unique(y)) < 2:
        raise SSLError(f"training needs at least two direction labels; the data has {np.unique(y).tolist()} "
                       f"({len(y)} rows): generate more poses (`{TRAIN_HINT}`)")
    nc = parse_components(n_components)
    if isinstance(nc, int):
        nc = min(nc, X.shape[0], X.shape[1])
    return make_pipeline(kind, nc, seed).fit(X, y)


def _groups(df) -> np.ndarray:
    return (df["object"].astype(str) + "|" + df["pose_number"].astype(str)).to_numpy()


def train(df, kind: str, n_components: int | float = 26, seed: int = 0, held_out: float = 0.2) -> tuple[Any, dict]:
    """Fit `kind` on the whole table; metrics: accuracy on a pose-grouped held-out split (model fitted on the
    rest) and training accuracy of the final model. Returns (pipeline, metrics)."""
    from sklearn.model_selection import GroupShuffleSplit

    X, y = _xy(df)
    groups = _groups(df)
    m: dict[str, Any] = {}
    if held_out > 0 and len(np.unique(groups)) >= 5:
        tr, te = next(GroupShuffleSplit(n_splits=1, test_size=held_out, random_state=seed).split(X, y, groups))
        if len(np.unique(y[tr])) >= 2:
            part = fit(kind, X[tr], y[tr], n_components, seed)
            m.update(held_out_accuracy=float((part.predict(X[te]) == y[te]).mean()),
                     held_out_train_accuracy=float((part.predict(X[tr]) == y[tr]).mean()),
                     held_out_rows=int(len(te)), held_out_poses=int(len(np.unique(groups[te]))),
                     held_out_majority_accuracy=float((y[te] == np.bincount(y[tr]).argmax()).mean()))
    model = fit(kind, X, y, n_components, seed)
    pca = model.named_steps["pca"]
    m.update(train_accuracy=float((model.predict(X) == y).mean()), n_components_fitted=int(pca.n_components_),
             explained_variance=float(pca.explained_variance_ratio_.sum()))
    return model, m


def _display(path: Path) -> str:
    """A path relative to the repository when inside it (portable metadata)."""
    try:
        return str(Path(path).resolve().relative_to(REPO_ROOT))
    except ValueError:
        return str(path)


def train_all(out: str | Path | None = None, n_components: int | float = 26, seed: int = 0,
              kinds: Sequence[str] = KINDS, data: str | Path | None = None) -> dict[str, dict]:
    """Train each kind on <out>/data.parquet (or `data`); save <out>/<kind>.joblib + <kind>.json."""
    import joblib
    import sklearn

    from .geometry import DIRECTIONS

    out = model_dir(out)
    data_path = Path(data) if data is not None else out / DATA_FILE
    df = load_data(data_path)
    if len(df) == 0:
        raise SSLError(f"{data_path} has no rows: generate more poses (`{TRAIN_HINT}`)")
    counts = np.bincount(df["label"].to_numpy(int), minlength=8)
    params_p = out / GEN_DIR / PARAMS_FILE
    gen = json.loads(params_p.read_text()) if params_p.is_file() else None
    res = {}
    for kind in kinds:
        model, m = train(df, kind, n_components, seed)
        mp = out / f"{kind}.joblib"
        atomic_write(mp, lambda fh: joblib.dump(model, fh, compress=3))
        meta = {"kind": kind, "model_file": mp.name, "data_file": _display(data_path),
                "data_sha256": file_sha256(data_path),
                "n_rows": int(len(df)), "n_poses": int(len(np.unique(_groups(df)))),
                "objects": sorted(df["object"].unique().tolist()),
                "label_counts": {DIRECTIONS[i]: int(c) for i, c in enumerate(counts)},
                "steps_counts": {str(k): int(v) for k, v in sorted(df["steps"].value_counts().items())},
                "n_components": parse_components(n_components), **m, "seed": seed,
                "generation": gen, "sklearn_version": sklearn.__version__, "numpy_version": np.__version__,
                "python": sys.version.split()[0],
                "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")}
        (out / f"{kind}.json").write_text(json.dumps(meta, indent=2))
        res[kind] = meta
    return res


def model_path(kind: str, directory: str | Path | None = None) -> Path:
    return model_dir(directory) / f"{kind}.joblib"


def load_model(kind: str, path: str | Path | None = None):
    """A saved pipeline: `path` (a .joblib file or a model folder), else <model dir>/<kind>.joblib.
    Missing -> PolicyError saying how to train it and where it looked."""
    import joblib

    from .policies.base import PolicyError

    if kind not in KINDS:
        raise PolicyError(f"unknown self-supervised model {kind!r}: {', '.join(KINDS)}")
    p = Path(path) if path is not None else model_path(kind)
    if p.is_dir():
        p = p / f"{kind}.joblib"
    if not p.is_file():
        raise PolicyError(f"no trained {kind} model at {p}: train it with `{TRAIN_HINT}` (writes "
                          f"{model_dir()}; ${MODEL_DIR_ENV} or model=PATH selects another folder/file)")
    return joblib.load(p)


# --------------------------------------------------------------------------------------------------------- CLI
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m avlib train ssl",
                                description="generate self-supervised training data (resumable) and fit the "
                                            "pca_lda and pca_lr policies")
    p.add_argument("--poses", type=int, default=1000, help="random poses per training prism (paper: 1000)")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--executor", choices=("serial", "process", "ray"), default=None,
                   help="default: serial for 1 worker, process otherwise")
    p.add_argument("--out", default=None, help=f"model folder (default ${MODEL_DIR_ENV} or {DEFAULT_DIR})")
    p.add_argument("--components", default="26",
                   help="PCA components (26, the paper) or a variance fraction (0.85, the original code)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--objects", default=",".join(TRAIN_PRISMS), help="comma-separated training objects")
    p.add_argument("--tree", choices=("d0", "d1", "d2"), default="d2", help="home-pose tree (default d2)")
    p.add_argument("--train-only", action="store_true", help="skip generation; fit on the stored data")
    p.add_argument("--no-progress", action="store_true")
    return p


def train_ssl_main(argv: Sequence[str] | None = None) -> int:
    """`python -m avlib train ssl [--poses N] [--workers W] [--out DIR] [--components 26] [--seed S]`."""
    args = build_parser().parse_args(argv)
    try:
        nc = parse_components(args.components)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out = model_dir(args.out)
    t0 = time.perf_counter()
    try:
        if not args.train_only:
            objs = [o.strip() for o in args.objects.split(",") if o.strip()]
            generate(args.poses, out, objects=objs, seed=args.seed, workers=args.workers, executor=args.executor,
                     params=GenParams(tree=args.tree), progress=not args.no_progress)
        elif (out / GEN_DIR / PARAMS_FILE).is_file():  # e.g. after an interrupted generation: rebuild the table
            write_data(load_generated(out / GEN_DIR), out / DATA_FILE)
        gen_s = time.perf_counter() - t0
        meta = train_all(out, nc, args.seed)
    except SSLError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    summary = {"out": str(out), "generation_s": round(gen_s, 1),
               **({"generation": generation_stats(out / GEN_DIR)} if (out / GEN_DIR).is_dir() else {}),
               **{k: {f: v.get(f) for f in ("n_rows", "n_poses", "label_counts", "n_components_fitted",
                                             "train_accuracy", "held_out_accuracy")} for k, v in meta.items()}}
    print(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(train_ssl_main())
