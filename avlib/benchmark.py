"""Benchmark: pose sets, the task grid, executors and a resumable, crash-safe result store.

Pose sets (original_system.md 6.1). The original ran 100 yaws per *stable pose*; we run ``n`` per *object*,
split evenly over its stable poses, the remainder to the first ones (prism_20x6x5, n = 100: 34, 33, 33). Per
stable pose: the grid yawMin, yawMin + 45, ... while < yawMax, then seeded random integer yaws in [yawMin, yawMax]
(numpy Generator seeded from (seed, crc32(object id), pose index)) up to the pose's share. Pose sets do not depend
on the policy. A Task is one (object, pose number, policy); its episode seed derives from (seed, object, pose
number, policy) and ``task.key`` = "object|pose_number|policy" identifies its row.

Result store (``out_dir``):
  * ``part-<uuid>.parquet`` chunks. Only the parent process writes; a run skips the keys already stored and
    submits each task once, so no key is written twice. Chunks go to a hidden temp file, fsync, ``os.replace``:
    a run killed at any moment (SIGKILL too) leaves whole chunks only; a restart redoes the unflushed episodes. A
    complete run merges the chunks into one file that names the chunks it replaces (kill-safe too).
  * rows: the task fields (key, object, pose_index, pose_number, yaw_deg, policy, seed), the episode function's
    flat dict, and ``error`` ("" when none). Scalars are stored natively; lists, tuples, dicts and arrays as JSON
    text (robust to ragged values, all-null chunks and schema drift between chunks); the chunk metadata names
    those columns and ``load_results`` decodes them back to lists/dicts (``decode=False`` keeps the text). An
    episode that raises gives a failure row (success False, steps 6, error "Type: message", traceback); the run
    carries on. A worker process that dies is retried alone once, then recorded as error "WorkerCrash: ...".
  * ``manifest.json``: configuration, grid (seed, n_poses, objects, policies), episode function, code and package
    versions, host, start/finish times and one entry per run. A run whose configuration, grid seed, n_poses or
    episode function differs is refused (IncompatibleResultsError; ``force=True`` mixes anyway, recorded). Adding
    objects or policies is allowed: rows are keyed, and equal (seed, n_poses) give equal pose sets.
  * ``.lock``: an flock held while a run writes; a second concurrent run into the folder is refused.
"""
from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
import functools
import json
import math
import os
import pickle
import platform
import subprocess
import sys
import time
import traceback
import uuid
import warnings
import zlib
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from .files import atomic_write, fsync_dir

if TYPE_CHECKING:  # pandas/pyarrow are imported lazily: worker processes never need pandas
    import pandas as pd

    from .config import AvConfig
MAX_STEPS = 5
FAILED_STEPS = MAX_STEPS + 1  # "failed = 6" (original_system.md 6.3)
YAW_GRID_STEP = 45
TASK_COLUMNS = ("key", "object", "pose_index", "pose_number", "yaw_deg", "policy", "seed")
EPISODE_COLUMNS = ("success", "steps", "path", "grasp_quality", "grasp_width", "grasp", "effective_steps", "render_s",
                   "perception_s", "grasp_s", "policy_s", "versions", "error", "traceback")
MANIFEST = "manifest.json"
THREAD_ENV = {v: "1" for v in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS",
                               "VECLIB_MAXIMUM_THREADS")}
_META_JSON, _META_REPLACES = b"avlib.json_columns", b"avlib.replaces"


class BenchmarkError(RuntimeError):
    """Base class of the benchmark's errors; messages say what to do."""


class IncompatibleResultsError(BenchmarkError):
    """The output folder holds results of a different configuration or grid."""


class DuplicateResultsError(BenchmarkError):
    """The store holds two different rows for one task key."""


class ResultsLockedError(BenchmarkError):
    """Another run is writing to the same output folder."""


# ----------------------------------------------------------------------------------------------- pose sets, tasks
@dataclass(frozen=True)
class PoseSpec:
    """One scene: stable pose ``pose_index`` of ``object`` turned by ``yaw_deg``; pose_number 0..n-1."""

    object: str
    pose_index: int
    pose_number: int
    yaw_deg: float


def _crc(s: str) -> int:
    return zlib.crc32(s.encode("utf-8"))


def pose_shares(n_stable: int, n: int) -> list[int]:
    """n split evenly over n_stable stable poses, the remainder to the first ones."""
    return [n // n_stable + (1 if i < n % n_stable else 0) for i in range(n_stable)]


def pose_set(object_id: str, n: int = 100, seed: int = 0) -> list[PoseSpec]:
    """The n benchmark poses of an object (module docstring); identical for every policy."""
    from .objects import get_object
    if n < 0 or seed < 0:
        raise ValueError(f"pose_set needs n >= 0 and seed >= 0 (got n={n}, seed={seed})")
    poses = get_object(object_id).poses
    out: list[PoseSpec] = []
    for p, (sp, share) in enumerate(zip(poses, pose_shares(len(poses), n))):
        lo, hi = int(sp.yaw_min), int(sp.yaw_max)
        yaws = [float(y) for y in range(lo, hi, YAW_GRID_STEP)][:share]
        if len(yaws) < share:
            rng = np.random.default_rng([seed, _crc(object_id), p])
            yaws += [float(y) for y in rng.integers(lo, hi, size=share - len(yaws), endpoint=True)]
        out += [PoseSpec(object_id, p, len(out) + i, y) for i, y in enumerate(yaws)]
    return out


@dataclass(frozen=True)
class Task:
    """One episode. ``seed`` is the episode's seed; grid_seed and n_poses record the grid it belongs to."""

    object: str
    pose_index: int
    pose_number: int
    yaw_deg: float
    policy: str
    seed: int
    grid_seed: int = 0
    n_poses: int = 100

    @property
    def key(self) -> str:
        """Stable identifier of the task's row."""
        return f"{self.object}|{self.pose_number}|{self.policy}"

    def fields(self) -> dict:
        """The task columns of its row."""
        return {"key": self.key, "object": self.object, "pose_index": int(self.pose_index),
                "pose_number": int(self.pose_number), "yaw_deg": float(self.yaw_deg), "policy": self.policy,
                "seed": int(self.seed)}


def episode_seed(seed: int, object_id: str, pose_number: int, policy: str) -> int:
    """Seed of one episode, derived from (seed, object, pose number, policy); fits in int64."""
    ss = np.random.SeedSequence([seed, _crc(object_id), pose_number, _crc(policy)])
    return int(ss.generate_state(1, np.uint64)[0] >> np.uint64(1))


def _names(x: str | Iterable[str], what: str) -> list[str]:
    items = [t.strip() for t in x.split(",")] if isinstance(x, str) else [str(t).strip() for t in x]
    out = list(dict.fromkeys(t for t in items if t))  # de-duplicated, order kept
    if not out or any("|" in t for t in out):
        raise ValueError(f"bad {what} list {x!r}: need at least one name, and no '|' in names")
    return out


def make_tasks(objects: str | Iterable[str], n_poses: int, policies: str | Iterable[str], seed: int = 0) -> list[Task]:
    """Every (object, pose number, policy), object-major. ``objects`` may be a spec ("paper12", "train", "a,b")."""
    if isinstance(objects, str):
        from .objects import resolve_objects
        objects = resolve_objects(objects)
    pols = _names(policies, "policy")
    return [Task(o, ps.pose_index, ps.pose_number, ps.yaw_deg, p, episode_seed(seed, o, ps.pose_number, p), seed,
                 n_poses) for o in _names(objects, "object") for ps in pose_set(o, n_poses, seed) for p in pols]


# ------------------------------------------------------------------------------------------- running one episode
class _Json(str):
    """A value stored as JSON text (lists, tuples, dicts, arrays)."""


def _plain(v: Any) -> Any:
    if isinstance(v, (np.ndarray, np.generic)):
        return v.tolist()
    if isinstance(v, Path):
        return str(v)
    raise TypeError(f"row values must be scalars, strings, lists or dicts; got {type(v).__name__}")


def _cell(v: Any) -> Any:
    if v is None or isinstance(v, (bool, int, float, str)):
        return v
    return _Json(json.dumps(v, default=_plain)) if isinstance(v, (list, tuple, dict, np.ndarray)) else _plain(v)


def failure_fields(exc: BaseException) -> dict:
    """Row fields of an episode that raised: a failure (steps 6) with the error text."""
    return {"success": False, "steps": FAILED_STEPS, "error": f"{type(exc).__name__}: {exc}",
            "traceback": "".join(traceback.format_exception(exc))[-2000:]}


def run_one(episode_fn: Callable, config: "AvConfig", task: Task) -> dict:
    """Run one episode; return its normalised row (task fields first). Exceptions become failure rows."""
    try:
        out = episode_fn(task, config)
        if not isinstance(out, Mapping):
            raise TypeError(f"the episode function returned {type(out).__name__}, expected a dict")
        row = {str(k): _cell(v) for k, v in out.items() if k not in TASK_COLUMNS}  # the task's fields win
    except Exception as exc:  # noqa: BLE001 - a long run records the failed episode and carries on
        row = failure_fields(exc)
    row.setdefault("error", "")
    return {**task.fields(), **row}


_WORKER: dict[str, Any] = {}
_CACHE: dict[Any, Any] = {}


def worker_cache() -> dict:
    """A per-process dict where episode functions may keep state (scenes, models) across tasks."""
    return _CACHE


def fn_ref(fn: Callable) -> str:
    """"module:qualname" naming an episode function in the manifest (stable across runs)."""
    if isinstance(fn, functools.partial):
        return f"partial({fn_ref(fn.func)})"
    target = fn if hasattr(fn, "__qualname__") else type(fn)
    return f"{target.__module__}:{target.__qualname__}"


def _worker_init(fn_bytes: bytes, config_bytes: bytes) -> None:
    """Worker initializer: one BLAS/OpenMP thread, then load the episode function and the config once."""
    os.environ.update(THREAD_ENV)
    with contextlib.suppress(Exception):
        from threadpoolctl import threadpool_limits
        threadpool_limits(1)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)
    _WORKER.update(fn=pickle.loads(fn_bytes), config=pickle.loads(config_bytes), key=(fn_bytes, config_bytes))


def _worker_run(task: Task, fn_bytes: bytes | None = None, config_bytes: bytes = b"") -> dict:
    """Run a task in a worker; ray passes (function, config) with every task and the worker loads them once."""
    if fn_bytes is not None and _WORKER.get("key") != (fn_bytes, config_bytes):
        _worker_init(fn_bytes, config_bytes)
    return run_one(_WORKER["fn"], _WORKER["config"], task)


# ------------------------------------------------------------------------------------------------- result store
def _rows_table(rows: Sequence[dict]):
    import pyarrow as pa
    cols = list(dict.fromkeys(k for r in rows for k in r))
    arrays, json_cols = {}, []
    for c in cols:
        vals = [r.get(c) for r in rows]
        if not any(isinstance(v, _Json) for v in vals):
            with contextlib.suppress(pa.ArrowException, OverflowError, TypeError, ValueError):
                arrays[c] = pa.array(vals)
                continue
        json_cols.append(c)  # lists/dicts, or mixed types: JSON text
        arrays[c] = pa.array([None if v is None else str(v) if isinstance(v, _Json) else json.dumps(v, default=_plain)
                              for v in vals], pa.string())
    return pa.table(arrays).replace_schema_metadata({_META_JSON: json.dumps(json_cols)})


def _write_table(out_dir: Path, table) -> Path:
    import pyarrow.parquet as pq
    path = out_dir / f"part-{uuid.uuid4().hex}.parquet"
    atomic_write(path, lambda fh: pq.write_table(table, fh), durable=True)
    return path


def _meta(schema, key: bytes) -> list:
    return json.loads((schema.metadata or {}).get(key, b"[]"))


def _live_parts(out_dir: Path) -> tuple[list[Path], list[Path]]:
    """(live chunks, chunks superseded by a merged file); reads only the parquet footers."""
    import pyarrow.parquet as pq
    parts = sorted(Path(out_dir).glob("part-*.parquet"))
    replaced = {n for p in parts for n in _meta(pq.read_schema(p), _META_REPLACES)}
    return [p for p in parts if p.name not in replaced], [p for p in parts if p.name in replaced]


def _concat(tables: list):
    """(arrow table, None), or (None, DataFrame) when the chunks' types cannot be unified."""
    import pyarrow as pa
    try:
        return pa.concat_tables(tables, promote_options="permissive"), None
    except (pa.ArrowException, TypeError, ValueError):
        import pandas as pd
        return None, pd.concat([t.to_pandas() for t in tables], ignore_index=True)


def _decode(v: Any) -> Any:
    if isinstance(v, str):
        return json.loads(v)
    return None if v is None or (isinstance(v, float) and math.isnan(v)) else v


def load_results(out_dir: str | Path, *, decode: bool = True, strict: bool = True) -> "pd.DataFrame":
    """All rows of a result folder, sorted by (object, pose_number, policy).

    decode: JSON-stored columns back to Python lists/dicts (missing: None). Duplicate keys cannot arise from
    run_benchmark's writes; defensively, exact duplicates are dropped with a warning and differing rows for one key
    raise DuplicateResultsError (strict=False keeps the first, with a warning).
    """
    import pandas as pd
    import pyarrow.parquet as pq
    for attempt in range(3):  # a concurrent merge may delete a chunk between listing and reading: list again
        try:
            tables = [pq.read_table(p) for p in _live_parts(Path(out_dir))[0]]
            break
        except FileNotFoundError:
            if attempt == 2:
                raise
    if not tables:
        return pd.DataFrame({c: pd.Series(dtype=object) for c in TASK_COLUMNS})
    json_cols = {c for t in tables for c in _meta(t.schema, _META_JSON)}
    table, df = _concat(tables)
    if df is None:
        df = table.replace_schema_metadata(None).to_pandas()
    if df["key"].duplicated().any():
        exact = df.duplicated(keep="first")
        df = df[~exact]
        still = df["key"].duplicated(keep="first")
        if still.any():
            keys = sorted(set(df.loc[still, "key"]))
            msg = f"{len(keys)} task key(s) have differing rows in {out_dir}: {keys[:5]}"
            if strict:
                raise DuplicateResultsError(msg + " (load_results(..., strict=False) keeps the first)")
            warnings.warn(msg + "; keeping the first", stacklevel=2)
            df = df[~still]
        if exact.any():
            warnings.warn(f"dropped {int(exact.sum())} exact duplicate row(s) in {out_dir}", stacklevel=2)
    if decode:
        for c in json_cols & set(df.columns):
            df[c] = pd.Series([_decode(v) for v in df[c]], index=df.index, dtype=object)
    first = [c for c in (*TASK_COLUMNS, *EPISODE_COLUMNS) if c in df.columns]
    df = df[first + sorted(c for c in df.columns if c not in first)]
    return df.sort_values(["object", "pose_number", "policy"], kind="stable").reset_index(drop=True)


def compact(out_dir: str | Path) -> Path | None:
    """Merge all chunks into one; kill-safe (the merged file lists the chunks it replaces). Hold the lock."""
    import pyarrow.parquet as pq
    out_dir = Path(out_dir)
    live, _ = _live_parts(out_dir)
    tables = [pq.read_table(p) for p in live]
    if len(tables) < 2:
        return None
    table, _ = _concat(tables)
    if table is None:
        return None
    meta = {_META_JSON: json.dumps(sorted({c for t in tables for c in _meta(t.schema, _META_JSON)})),
            _META_REPLACES: json.dumps([p.name for p in live])}
    path = _write_table(out_dir, table.replace_schema_metadata(meta))
    _cleanup(out_dir)
    return path


def _cleanup(out_dir: Path) -> None:
    """Remove temp files of killed writes and the chunks superseded by a merged file."""
    for p in [*out_dir.glob(".*.tmp"), *_live_parts(out_dir)[1]]:
        p.unlink(missing_ok=True)
    fsync_dir(out_dir)


@contextlib.contextmanager
def _locked(out_dir: Path):
    import fcntl  # POSIX (the project targets Linux)
    fd = os.open(out_dir / ".lock", os.O_CREAT | os.O_RDWR, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise ResultsLockedError(f"another avlib bench run is writing to {out_dir}; wait for it to finish or "
                                     "use another --out folder") from None
        yield
    finally:
        os.close(fd)


def _stored_tasks(out_dir: Path) -> dict[str, tuple]:
    """key -> (pose_index, yaw_deg, seed) of the stored rows."""
    import pyarrow.parquet as pq
    out: dict[str, tuple] = {}
    for p in _live_parts(out_dir)[0]:
        cols = pq.read_table(p, columns=["key", "pose_index", "yaw_deg", "seed"]).to_pydict()
        out.update((k, (i, float(y), int(s))) for k, i, y, s in zip(*cols.values()))
    return out


def pending_tasks(tasks: Sequence[Task], out_dir: str | Path) -> list[Task]:
    """The tasks whose rows are not stored in out_dir yet."""
    done = _stored_tasks(Path(out_dir))
    return [t for t in tasks if t.key not in done]


# ----------------------------------------------------------------------------------------------------- manifest
def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def environment_info() -> dict:
    """Code version (avlib.__version__, `git describe --always --dirty` or "unknown"), package versions, host."""
    from importlib import metadata

    from . import __version__
    git, pkgs = "unknown", {}
    with contextlib.suppress(OSError, subprocess.SubprocessError):
        r = subprocess.run(["git", "describe", "--always", "--dirty"], cwd=Path(__file__).resolve().parent,
                           capture_output=True, text=True, timeout=10)
        git = r.stdout.strip() if r.returncode == 0 and r.stdout.strip() else git
    for name in ("numpy", "pandas", "pyarrow", "pybullet", "open3d", "scipy", "torch"):
        try:
            pkgs[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pkgs[name] = None
    return {"code_version": {"avlib": __version__, "git": git}, "packages": pkgs,
            "python": platform.python_version(),
            "host": {"node": platform.node(), "cpu_count": os.cpu_count(), "platform": platform.platform()}}


def read_manifest(out_dir: str | Path) -> dict | None:
    p = Path(out_dir) / MANIFEST
    return json.loads(p.read_text()) if p.is_file() else None


def _write_manifest(out_dir: Path, man: dict) -> None:
    data = json.dumps(man, indent=2, default=_plain).encode()
    atomic_write(out_dir / MANIFEST, lambda fh: fh.write(data), durable=True)


def _open_manifest(out_dir: Path, tasks: list[Task], cfg: dict, ref: str, force: bool, run: dict) -> tuple[dict, set]:
    """Check the folder against this run (refuse to mix) and record the run; returns (manifest, stored keys)."""
    seeds, ns = {t.grid_seed for t in tasks}, {t.n_poses for t in tasks}
    if len(seeds) > 1 or len(ns) > 1:
        raise ValueError(f"the tasks come from several grids (seeds {sorted(seeds)}, n_poses {sorted(ns)}); "
                         "run each grid into its own folder")
    grid = {"seed": seeds.pop(), "n_poses": ns.pop(), "objects": list(dict.fromkeys(t.object for t in tasks)),
            "policies": list(dict.fromkeys(t.policy for t in tasks))}
    old, done, new = read_manifest(out_dir), _stored_tasks(out_dir), {"config": cfg, "grid": grid, "episode_fn": ref}
    why = ["it has result chunks but no manifest.json"] if old is None and done else []
    if old is not None:
        oc, og = old.get("config") or {}, old.get("grid", {})
        diff = sorted(k for k in {*oc, *cfg} if oc.get(k) != cfg.get(k))
        why += [f"configuration differs (sections: {', '.join(diff)})"] if diff else []
        why += [f"grid {k} {og.get(k)!r} != {grid[k]!r}" for k in ("seed", "n_poses") if og.get(k) != grid[k]]
        why += [f"episode function {old.get('episode_fn')!r} != {ref!r}"] if old.get("episode_fn") != ref else []
    why += [f"task {t.key} is stored with other (pose_index, yaw_deg, seed) {done[t.key]}" for t in tasks
            if t.key in done and done[t.key] != (t.pose_index, float(t.yaw_deg), int(t.seed))][:3]
    if why and not force:
        raise IncompatibleResultsError(f"{out_dir} holds results of a different run: {'; '.join(why)}. Refusing to "
                                       "mix them: use a new --out folder (or force=True to mix anyway)")
    man = old if old is not None else {"format": "avlib-bench/1", **new, "created": _now()}
    mg = man.setdefault("grid", grid)
    for k in ("objects", "policies"):
        mg[k] = list(dict.fromkeys([*mg.get(k, []), *grid[k]]))
    run.update(started=_now(), finished=None, n_tasks=len(tasks), already_done=sum(t.key in done for t in tasks),
               forced=bool(why), **({"forced_why": why, "config": cfg} if why else {}), **environment_info())
    man.update({k: run[k] for k in ("code_version", "packages", "python", "host", "started", "finished")})
    man.setdefault("runs", []).append(run)
    _write_manifest(out_dir, man)
    return man, set(done)


# ------------------------------------------------------------------------------------------------------- runner
class _Sink:
    """Buffers rows in the parent; flushes them as atomic chunks every chunk_size rows or flush_s seconds."""

    def __init__(self, out_dir: Path, chunk_size: int, flush_s: float, bar):
        self.out_dir, self.chunk_size, self.flush_s, self.bar = out_dir, max(1, chunk_size), flush_s, bar
        self.buf: list[dict] = []
        self.t0 = time.monotonic()
        self.n_new = self.n_failed = self.n_errors = 0

    def add(self, row: dict) -> None:
        self.t0 = time.monotonic() if not self.buf else self.t0
        self.buf.append(row)
        self.n_new, self.n_failed, self.n_errors = (self.n_new + 1, self.n_failed + (not row.get("success")),
                                                    self.n_errors + bool(row.get("error")))
        self.bar.update(1)
        self.bar.set_postfix(failed=self.n_failed, errors=self.n_errors, refresh=False)
        self.tick()

    def tick(self) -> None:
        if len(self.buf) >= self.chunk_size or (self.buf and time.monotonic() - self.t0 >= self.flush_s):
            self.flush()

    def flush(self) -> None:
        if self.buf:
            _write_table(self.out_dir, _rows_table(self.buf))
            self.buf = []


def _run_process(todo: list[Task], fn_bytes: bytes, cfg_bytes: bytes, workers: int, sink: _Sink) -> None:
    """Spawned process pool, bounded in-flight window. A dead worker (segfault, OOM kill) breaks the pool: the tasks
    in flight are retried one at a time in a fresh pool; a task that kills a worker alone is a failure row."""
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    def new_pool():
        return ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                                   initializer=_worker_init, initargs=(fn_bytes, cfg_bytes))

    order = {t.key: i for i, t in enumerate(todo)}
    queue, suspects, inflight = deque(todo), set(), {}
    saved = {k: os.environ.get(k) for k in THREAD_ENV}
    os.environ.update(THREAD_ENV)  # spawned workers inherit it before they import numpy; restored below
    pool = new_pool()
    try:
        while queue or inflight:
            while queue and len(inflight) < 2 * workers and not (queue[0].key in suspects and inflight):
                t = queue.popleft()
                inflight[pool.submit(_worker_run, t)] = t
                if t.key in suspects:
                    break  # suspects run alone
            done, _ = wait(list(inflight), timeout=sink.flush_s, return_when=FIRST_COMPLETED)
            if any(isinstance(f.exception(), BrokenProcessPool) for f in done):
                wait(list(inflight))  # a broken pool fails every pending future
                done = set(inflight)
            crashed = []
            for f in sorted(done, key=lambda f: order[inflight[f].key]):
                t, exc = inflight.pop(f), f.exception()
                if exc is None:
                    sink.add(f.result())
                elif isinstance(exc, BrokenProcessPool):
                    crashed.append(t)
                elif isinstance(exc, Exception):  # e.g. a result that cannot be pickled
                    sink.add({**t.fields(), **failure_fields(exc)})
                # KeyboardInterrupt/SystemExit inside a worker: not recorded, the task stays pending
            sink.tick()
            if crashed:
                pool.shutdown(wait=True, cancel_futures=True)
                if len(crashed) == 1 and crashed[0].key in suspects:
                    sink.add({**crashed[0].fields(), "success": False, "steps": FAILED_STEPS,
                              "error": "WorkerCrash: the worker process died while running this task alone"})
                else:
                    suspects.update(t.key for t in crashed)
                    queue.extendleft(reversed(crashed))
                pool = new_pool()
    finally:
        pool.shutdown(wait=not inflight, cancel_futures=True)
        for k, v in saved.items():
            os.environ.pop(k, None) if v is None else os.environ.__setitem__(k, v)


def _run_ray(todo: list[Task], fn_bytes: bytes, cfg_bytes: bytes, workers: int, sink: _Sink) -> None:
    try:
        import ray
    except ImportError:
        raise BenchmarkError("executor 'ray' needs ray: pip install 'avlib[ray]' (or use executor 'process')") from None
    if not ray.is_initialized():  # call ray.init(address=...) first to use a cluster
        ray.init(num_cpus=workers, include_dashboard=False, runtime_env={"env_vars": dict(THREAD_ENV)})
    remote = ray.remote(num_cpus=1)(_worker_run)
    queue, inflight = deque(todo), {}
    while queue or inflight:
        while queue and len(inflight) < 2 * workers:
            t = queue.popleft()
            inflight[remote.remote(t, fn_bytes, cfg_bytes)] = t
        done, _ = ray.wait(list(inflight), num_returns=1, timeout=sink.flush_s)
        for obj in done:
            t = inflight.pop(obj)
            try:
                sink.add(ray.get(obj))
            except Exception as exc:  # noqa: BLE001 - e.g. the worker died: record it and carry on
                sink.add({**t.fields(), **failure_fields(exc)})
        sink.tick()


def run_benchmark(tasks: Sequence[Task], out_dir: str | Path, config: "AvConfig | None" = None,
                  executor: str = "serial", workers: int = 1, episode_fn: Callable | None = None,
                  chunk_size: int = 8, progress: bool = True, *, force: bool = False, flush_s: float = 5.0,
                  compact_at_end: bool = True) -> "pd.DataFrame":
    """Run every task not yet stored in out_dir; return all its rows (load_results).

    executor: "serial" (this process), "process" (`workers` spawned processes that keep their state across tasks)
    or "ray". episode_fn(task, config) -> flat dict, default avlib.episode.run_task (resolved lazily); it must be
    module-level for "process"/"ray". Rows do not depend on the executor or the worker count.
    """
    from .config import paper
    if executor not in ("serial", "process", "ray"):
        raise ValueError(f"unknown executor {executor!r}: serial, process or ray")
    if workers < 1:
        raise ValueError(f"workers must be >= 1 (got {workers})")
    if episode_fn is None:
        from .episode import run_task as episode_fn
    config = paper() if config is None else config
    ref = fn_ref(episode_fn)
    fn_bytes = b""
    if executor != "serial":
        try:  # module-level functions pickle by reference; workers unpickle after limiting their threads
            fn_bytes = pickle.dumps(episode_fn)
        except (pickle.PicklingError, AttributeError, TypeError) as e:
            raise ValueError(f"executor {executor!r} needs a picklable (module-level) episode function; got {ref} "
                             f"({e})") from None
    unique: dict[str, Task] = {}
    for t in tasks:
        if unique.setdefault(t.key, t) != t:
            raise ValueError(f"two different tasks share the key {t.key!r}")
    tasks = list(unique.values())
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if not tasks:
        return load_results(out_dir)
    with _locked(out_dir):
        _cleanup(out_dir)
        run: dict = {"executor": executor, "workers": workers, "status": "running"}
        cfg = json.loads(json.dumps(dataclasses.asdict(config), default=_plain))
        man, done = _open_manifest(out_dir, tasks, cfg, ref, force, run)
        todo = [t for t in tasks if t.key not in done]

        from tqdm.auto import tqdm
        bar = tqdm(total=len(tasks), initial=len(tasks) - len(todo), desc=f"bench {executor}x{workers}", unit="ep",
                   disable=not progress, dynamic_ncols=True, smoothing=0.05)
        sink = _Sink(out_dir, chunk_size, flush_s, bar)
        try:
            if executor == "serial":
                for t in todo:
                    sink.add(run_one(episode_fn, config, t))
            elif todo:
                (_run_process if executor == "process" else _run_ray)(todo, fn_bytes, pickle.dumps(config), workers, sink)
            run["status"] = "complete"
        finally:
            sink.flush()
            bar.close()
            run.update(finished=_now(), status=run["status"] if run["status"] == "complete" else "interrupted",
                       new_rows=sink.n_new, failed=sink.n_failed, errors=sink.n_errors)
            man["finished"] = run["finished"]
            _write_manifest(out_dir, man)
        if compact_at_end:
            compact(out_dir)
    return load_results(out_dir)


def progress_summary(df: "pd.DataFrame", tasks: Sequence[Task] | None = None) -> "pd.DataFrame":
    """Per policy: episodes done, successes, success rate, errors (plus total and remaining when tasks are given)."""
    import pandas as pd
    ok = df["success"].fillna(False).astype(bool) if "success" in df else pd.Series(False, index=df.index)
    err = df["error"].fillna("").astype(str).ne("") if "error" in df else pd.Series(False, index=df.index)
    g = pd.DataFrame({"ok": ok, "err": err}).groupby(df["policy"], sort=False)
    out = pd.DataFrame({"done": g.size(), "success": g["ok"].sum(), "errors": g["err"].sum()}).astype(int)
    if tasks is not None:
        total = pd.Series([t.policy for t in tasks]).value_counts(sort=False)
        out = out.reindex(list(dict.fromkeys([*total.index, *out.index]))).fillna(0).astype(int)
        out["total"] = total.reindex(out.index).fillna(0).astype(int)
        out["remaining"] = out["total"] - out["done"]
    out.insert(2, "success_rate", out["success"] / out["done"].where(out["done"] > 0))
    out.index.name = "policy"
    return out
