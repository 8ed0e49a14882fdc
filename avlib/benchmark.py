"""Benchmark: pose sets, the task grid, executors and a resumable, crash-safe result store.

Pose sets (original_system.md 6.1). The original ran 100 yaws per *stable pose*; we run ``n`` per *object*,
split evenly over its stable poses, the remainder going to the first ones (prism_20x6x5, n = 100: 34, 33, 33).
For each stable pose: the deterministic grid yawMin, yawMin + 45, ... while < yawMax, then seeded random integer
yaws in [yawMin, yawMax] (numpy Generator seeded from (seed, crc32(object id), pose index)) until the pose has
its share. Pose sets do not depend on the policy, so every policy sees the same scenes.

Task grid. One Task per (object, pose number, policy); its episode seed is derived from
(seed, object, pose number, policy), and ``task.key`` = "object|pose_number|policy" identifies its row.

Result store (``out_dir``):
  * ``part-<uuid>.parquet`` chunks, one row per finished episode. Only the parent process writes, each task is
    submitted once per run, and a run first skips every key already stored, so no key can be written twice.
    Chunks are written to a hidden temp file in the same folder, fsynced, then ``os.replace``d (atomic): a run
    killed at any moment (SIGKILL included) leaves only whole chunks; a restart redoes the unflushed episodes.
    At the end of a complete run the chunks are merged into one (the merged file names the chunks it replaces,
    so a kill during the merge cannot duplicate rows either). ``load_results`` still checks: exact duplicates are
    dropped with a warning, differing duplicates raise DuplicateResultsError.
  * row format: the task fields (key, object, pose_index, pose_number, yaw_deg, policy, seed), then whatever
    flat dict the episode function returned, then ``error`` ("" when none). Scalars are stored natively; lists,
    tuples, dicts and arrays are stored as JSON strings (robust to ragged values, all-null chunks and schema drift
    between small chunks) and the chunk metadata names those columns, so ``load_results`` decodes them back to
    Python lists/dicts (``decode=False`` keeps the JSON text). An episode that raises becomes a failure row
    (success False, steps 6, error "Type: message", traceback) and the run carries on.
  * ``manifest.json``: configuration, grid (seed, n_poses, objects, policies), episode function, code and
    package versions, host, and one entry per run (start/finish times, executor, counts). A run whose
    configuration, grid seed, n_poses or episode function differs from the manifest is refused (IncompatibleResults
    Error; ``force=True`` mixes anyway and records it). Adding objects or policies to a folder is allowed: rows are
    keyed, and the same (seed, n_poses) give the same pose sets.
  * ``.lock``: an flock held by the running process; a second concurrent run into the same folder is refused.
"""
from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
import importlib
import json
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

if TYPE_CHECKING:  # pandas/pyarrow are imported lazily: worker processes never need them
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
    """One benchmark scene: stable pose ``pose_index`` of ``object`` turned by ``yaw_deg`` (pose_number 0..n-1)."""

    object: str
    pose_index: int
    pose_number: int
    yaw_deg: float


def _crc(s: str) -> int:
    return zlib.crc32(s.encode("utf-8"))


def _object_poses(object_id: str):
    from .objects import get_object

    return get_object(object_id).poses


def pose_shares(n_stable: int, n: int) -> list[int]:
    """n split evenly over n_stable stable poses, the remainder to the first ones."""
    return [n // n_stable + (1 if i < n % n_stable else 0) for i in range(n_stable)]


def pose_set(object_id: str, n: int = 100, seed: int = 0) -> list[PoseSpec]:
    """The n benchmark poses of an object (see the module docstring); identical for every policy."""
    if n < 0 or seed < 0:
        raise ValueError(f"pose_set needs n >= 0 and seed >= 0 (got n={n}, seed={seed})")
    poses = _object_poses(object_id)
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
    """One episode to run. ``seed`` is the episode's seed; grid_seed and n_poses record the grid it came from."""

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
        return {"key": self.key, "object": self.object, "pose_index": self.pose_index,
                "pose_number": self.pose_number, "yaw_deg": float(self.yaw_deg), "policy": self.policy,
                "seed": int(self.seed)}


def episode_seed(seed: int, object_id: str, pose_number: int, policy: str) -> int:
    """Seed of one episode, derived from (seed, object, pose number, policy); fits in int64."""
    ss = np.random.SeedSequence([seed, _crc(object_id), pose_number, _crc(policy)])
    return int(ss.generate_state(1, np.uint64)[0] >> np.uint64(1))


def _names(x: str | Iterable[str], what: str) -> list[str]:
    items = [t.strip() for t in x.split(",")] if isinstance(x, str) else [str(t).strip() for t in x]
    out = list(dict.fromkeys(t for t in items if t))  # de-duplicated, order kept
    bad = [t for t in out if "|" in t]
    if bad or not out:
        raise ValueError(f"bad {what} list {x!r}: need at least one name, and no '|' in names")
    return out


def make_tasks(objects: str | Iterable[str], n_poses: int, policies: str | Iterable[str], seed: int = 0) -> list[Task]:
    """Every (object, pose number, policy), object-major. ``objects`` may be a spec such as "paper12" or "a,b"."""
    if isinstance(objects, str):
        from .objects import resolve_objects

        objects = resolve_objects(objects)
    objs, pols = _names(objects, "object"), _names(policies, "policy")
    tasks = []
    for o in objs:
        for ps in pose_set(o, n_poses, seed):
            tasks += [Task(o, ps.pose_index, ps.pose_number, ps.yaw_deg, p, episode_seed(seed, o, ps.pose_number, p),
                           seed, n_poses) for p in pols]
    return tasks


# ------------------------------------------------------------------------------------------- running one episode
class _Json(str):
    """A value stored as JSON text (lists, tuples, dicts, arrays)."""


def _plain(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, Path):
        return str(v)
    raise TypeError(f"value of type {type(v).__name__} is not JSON serialisable")


def _cell(v: Any) -> Any:
    if v is None or isinstance(v, (bool, int, float, str)):
        return v
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, Path):
        return str(v)
    if isinstance(v, (list, tuple, dict, np.ndarray)):
        return _Json(json.dumps(v, default=_plain))
    raise TypeError(f"row values must be scalars, strings, lists or dicts; got {type(v).__name__}")


def failure_fields(exc: BaseException) -> dict:
    """Row fields of an episode that raised: a failure (steps 6) with the error text."""
    return {"success": False, "steps": FAILED_STEPS, "error": f"{type(exc).__name__}: {exc}",
            "traceback": "".join(traceback.format_exception(exc))[-2000:]}


def run_one(episode_fn: Callable, config: "AvConfig", task: Task) -> dict:
    """Run one episode and return its normalised row (task fields first); exceptions become failure rows."""
    try:
        out = episode_fn(task, config)
        if not isinstance(out, Mapping):
            raise TypeError(f"the episode function returned {type(out).__name__}, expected a dict")
        row = {str(k): _cell(v) for k, v in out.items() if k not in TASK_COLUMNS}
    except Exception as exc:  # noqa: BLE001 - a long run records the failed episode and carries on
        row = failure_fields(exc)
    row.setdefault("error", "")
    return {**task.fields(), **row}


_WORKER: dict[str, Any] = {}
_CACHE: dict[Any, Any] = {}


def worker_cache() -> dict:
    """A per-process dict that episode functions may use to keep state (scenes, models) across tasks."""
    return _CACHE


def fn_ref(fn: Callable) -> str:
    """"module:qualname" of an importable function (needed by the process and ray executors)."""
    return f"{getattr(fn, '__module__', '?')}:{getattr(fn, '__qualname__', repr(fn))}"


def resolve_fn(ref: str) -> Callable:
    mod, _, name = ref.partition(":")
    obj: Any = importlib.import_module(mod)
    for part in name.split("."):
        obj = getattr(obj, part)
    return obj


def _limit_threads() -> None:
    os.environ.update(THREAD_ENV)
    with contextlib.suppress(Exception):
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
    if "torch" in sys.modules:
        with contextlib.suppress(Exception):
            sys.modules["torch"].set_num_threads(1)


def _worker_init(ref: str, config_bytes: bytes) -> None:
    """Process-pool initializer: one thread per worker, then load the episode function and config once."""
    _limit_threads()
    _WORKER["fn"], _WORKER["config"] = resolve_fn(ref), pickle.loads(config_bytes)


def _worker_run(task: Task) -> dict:
    return run_one(_WORKER["fn"], _WORKER["config"], task)


def _ray_run(ref: str, config_bytes: bytes, task: Task) -> dict:
    if _WORKER.get("ref") != ref:
        _worker_init(ref, config_bytes)
        _WORKER["ref"] = ref
    return _worker_run(task)


# ------------------------------------------------------------------------------------------------- result store
def _fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _atomic_write(path: Path, write: Callable[[Any], None]) -> None:
    tmp = path.parent / f".{path.name}.{uuid.uuid4().hex[:8]}.tmp"
    try:
        with open(tmp, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
    _fsync_dir(path.parent)


def _rows_table(rows: Sequence[dict]):
    import pyarrow as pa

    cols = list(dict.fromkeys(k for r in rows for k in r))
    arrays, json_cols = [], []
    for c in cols:
        vals = [r.get(c) for r in rows]
        arr = None
        if not any(isinstance(v, _Json) for v in vals):
            try:
                arr = pa.array(vals)
            except (pa.ArrowException, OverflowError, TypeError, ValueError):
                arr = None
        if arr is None:  # lists/dicts, or mixed types: JSON text
            json_cols.append(c)
            arr = pa.array([None if v is None else str(v) if isinstance(v, _Json) else json.dumps(v, default=_plain)
                            for v in vals], pa.string())
        arrays.append(arr)
    return pa.table(dict(zip(cols, arrays))).replace_schema_metadata({_META_JSON: json.dumps(json_cols)})


def _write_table(out_dir: Path, table) -> Path:
    import pyarrow.parquet as pq

    path = out_dir / f"part-{uuid.uuid4().hex}.parquet"
    _atomic_write(path, lambda fh: pq.write_table(table, fh))
    return path


def _read_parts(out_dir: Path) -> list[tuple[Path, Any]]:
    """Live chunks (path, table), skipping chunks superseded by a merged file."""
    import pyarrow.parquet as pq

    parts = [(p, pq.read_table(p)) for p in sorted(Path(out_dir).glob("part-*.parquet"))]
    replaced = {n for _, t in parts for n in json.loads((t.schema.metadata or {}).get(_META_REPLACES, b"[]"))}
    return [(p, t) for p, t in parts if p.name not in replaced]


def _concat(tables: list):
    import pyarrow as pa

    try:
        return pa.concat_tables(tables, promote_options="permissive"), None
    except (pa.ArrowException, TypeError, ValueError):  # incompatible types between chunks: pandas' object columns
        import pandas as pd

        return None, pd.concat([t.to_pandas() for t in tables], ignore_index=True)


def _order_columns(cols: Iterable[str]) -> list[str]:
    cols = list(cols)
    first = [c for c in (*TASK_COLUMNS, *EPISODE_COLUMNS) if c in cols]
    return first + sorted(c for c in cols if c not in first)


def load_results(out_dir: str | Path, *, decode: bool = True, strict: bool = True) -> "pd.DataFrame":
    """All rows of a result folder, sorted by (object, pose_number, policy).

    decode: JSON-stored columns back to Python lists/dicts. strict: differing rows with one key raise
    DuplicateResultsError (otherwise the first is kept with a warning); exact duplicates are always dropped
    (with a warning) -- they cannot arise from run_benchmark's writes, this is a defensive check.
    """
    import pandas as pd

    parts = _read_parts(Path(out_dir))
    if not parts:
        return pd.DataFrame({c: pd.Series(dtype=object) for c in TASK_COLUMNS})
    tables = [t for _, t in parts]
    json_cols = {c for t in tables for c in json.loads((t.schema.metadata or {}).get(_META_JSON, b"[]"))}
    table, df = _concat(tables)
    if df is None:
        df = table.replace_schema_metadata(None).to_pandas()
    dup = df["key"].duplicated(keep=False)
    if dup.any():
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
            df[c] = pd.Series([json.loads(v) if isinstance(v, str) else v for v in df[c]], index=df.index, dtype=object)
    df = df[_order_columns(df.columns)]
    return df.sort_values(["object", "pose_number", "policy"], kind="stable").reset_index(drop=True)


def compact(out_dir: str | Path) -> Path | None:
    """Merge all chunks into one (kill-safe: the merged file lists the chunks it replaces). Hold the lock."""
    out_dir = Path(out_dir)
    parts = _read_parts(out_dir)
    if len(parts) < 2:
        return None
    tables = [t for _, t in parts]
    table, _ = _concat(tables)
    if table is None:
        return None
    json_cols = sorted({c for t in tables for c in json.loads((t.schema.metadata or {}).get(_META_JSON, b"[]"))})
    names = sorted(p.name for p in Path(out_dir).glob("part-*.parquet"))
    table = table.replace_schema_metadata({_META_JSON: json.dumps(json_cols), _META_REPLACES: json.dumps(names)})
    path = _write_table(out_dir, table)
    _cleanup(out_dir)
    return path


def _cleanup(out_dir: Path) -> None:
    """Remove temp files of killed writes and chunks superseded by a merged file."""
    for tmp in out_dir.glob(".*.tmp"):
        tmp.unlink(missing_ok=True)
    live = {p.name for p, _ in _read_parts(out_dir)}
    for p in out_dir.glob("part-*.parquet"):
        if p.name not in live:
            p.unlink(missing_ok=True)
    _fsync_dir(out_dir)


@contextlib.contextmanager
def _locked(out_dir: Path):
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX: no lock
        yield
        return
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


# ----------------------------------------------------------------------------------------------------- manifest
def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def _git_describe() -> str:
    try:
        r = subprocess.run(["git", "describe", "--always", "--dirty"], cwd=Path(__file__).resolve().parent,
                           capture_output=True, text=True, timeout=10)
        return r.stdout.strip() if r.returncode == 0 and r.stdout.strip() else "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def environment_info() -> dict:
    """Code version, package versions and host (for the manifest)."""
    from importlib import metadata

    from . import __version__

    pkgs = {}
    for name in ("numpy", "pandas", "pyarrow", "pybullet", "open3d", "scipy", "torch"):
        try:
            pkgs[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pkgs[name] = None
    return {"code_version": {"avlib": __version__, "git": _git_describe()}, "packages": pkgs,
            "python": platform.python_version(),
            "host": {"node": platform.node(), "cpu_count": os.cpu_count(), "platform": platform.platform()}}


def _jsonable(x: Any) -> Any:
    return json.loads(json.dumps(x, default=_plain))


def _grid_of(tasks: Sequence[Task]) -> dict:
    seeds, ns = {t.grid_seed for t in tasks}, {t.n_poses for t in tasks}
    if len(seeds) > 1 or len(ns) > 1:
        raise ValueError(f"the tasks come from several grids (seeds {sorted(seeds)}, n_poses {sorted(ns)}); "
                         "run each grid into its own folder")
    return {"seed": seeds.pop(), "n_poses": ns.pop(), "objects": list(dict.fromkeys(t.object for t in tasks)),
            "policies": list(dict.fromkeys(t.policy for t in tasks))}


def read_manifest(out_dir: str | Path) -> dict | None:
    p = Path(out_dir) / MANIFEST
    return json.loads(p.read_text()) if p.is_file() else None


def _write_manifest(out_dir: Path, man: dict) -> None:
    data = json.dumps(man, indent=2, default=_plain).encode()
    _atomic_write(out_dir / MANIFEST, lambda fh: fh.write(data))


def _check_compatible(old: dict, new: dict, out_dir: Path) -> list[str]:
    diffs = []
    if old.get("config") != new["config"]:
        keys = sorted({k for k in set(old.get("config") or {}) | set(new["config"])
                       if (old.get("config") or {}).get(k) != new["config"].get(k)})
        diffs.append(f"configuration differs (sections: {', '.join(keys) or '?'})")
    for k in ("seed", "n_poses"):
        if old.get("grid", {}).get(k) != new["grid"][k]:
            diffs.append(f"grid {k} {old.get('grid', {}).get(k)!r} != {new['grid'][k]!r}")
    if old.get("episode_fn") != new["episode_fn"]:
        diffs.append(f"episode function {old.get('episode_fn')!r} != {new['episode_fn']!r}")
    return diffs


def _incompatible(out_dir: Path, why: list[str]) -> IncompatibleResultsError:
    return IncompatibleResultsError(f"{out_dir} holds results of a different run: {'; '.join(why)}. Refusing to mix "
                                    "them: use a new --out folder (or force=True to mix anyway)")


# ------------------------------------------------------------------------------------------------------- runner
class _Sink:
    """Buffers rows in the parent and flushes them as atomic chunks every chunk_size rows or flush_s seconds."""

    def __init__(self, out_dir: Path, chunk_size: int, flush_s: float, bar):
        self.out_dir, self.chunk_size, self.flush_s, self.bar = out_dir, max(1, chunk_size), flush_s, bar
        self.buf: list[dict] = []
        self.t0 = time.monotonic()
        self.n_new = self.n_failed = self.n_errors = 0

    def add(self, row: dict) -> None:
        if not self.buf:
            self.t0 = time.monotonic()
        self.buf.append(row)
        self.n_new += 1
        self.n_failed += not bool(row.get("success"))
        self.n_errors += bool(row.get("error"))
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


def _crash_row(task: Task, msg: str) -> dict:
    return {**task.fields(), "success": False, "steps": FAILED_STEPS, "error": f"WorkerCrash: {msg}"}


@contextlib.contextmanager
def _thread_env():
    """Spawned workers inherit these variables before they import numpy (the initializer sets them again)."""
    saved = {k: os.environ.get(k) for k in THREAD_ENV}
    os.environ.update(THREAD_ENV)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _run_process(todo: list[Task], ref: str, cfg_bytes: bytes, workers: int, sink: _Sink) -> None:
    """Process pool with a bounded in-flight window. A worker crash (segfault, OOM kill) breaks the pool: the tasks
    in flight are retried one at a time in a fresh pool, and a task that crashes a worker alone is a failure row."""
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    def new_pool():
        return ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                                   initializer=_worker_init, initargs=(ref, cfg_bytes))

    queue, suspects, window = deque(todo), set(), 2 * workers
    inflight: dict = {}
    with _thread_env():
        pool = new_pool()
        try:
            while queue or inflight:
                while queue and len(inflight) < window:
                    alone = queue[0].key in suspects
                    if alone and inflight:
                        break
                    t = queue.popleft()
                    inflight[pool.submit(_worker_run, t)] = t
                    if alone:
                        break
                done, _ = wait(list(inflight), timeout=sink.flush_s, return_when=FIRST_COMPLETED)
                if any(isinstance(f.exception(), BrokenProcessPool) for f in done):
                    wait(list(inflight))  # a broken pool fails every pending future at once
                    done = set(inflight)
                crashed = []
                for f in done:
                    t = inflight.pop(f)
                    exc = f.exception()
                    if exc is None:
                        sink.add(f.result())
                    elif isinstance(exc, BrokenProcessPool):
                        crashed.append(t)
                    else:  # e.g. a result that cannot be pickled
                        sink.add({**t.fields(), **failure_fields(exc)})
                sink.tick()
                if crashed:
                    pool.shutdown(wait=True, cancel_futures=True)
                    if len(crashed) == 1 and crashed[0].key in suspects:
                        sink.add(_crash_row(crashed[0], "the worker process died while running this task alone"))
                    else:
                        suspects.update(t.key for t in crashed)
                        queue.extendleft(sorted(crashed, key=lambda t: todo.index(t), reverse=True))
                    pool = new_pool()
        finally:
            pool.shutdown(wait=not inflight, cancel_futures=True)


def _run_ray(todo: list[Task], ref: str, cfg_bytes: bytes, workers: int, sink: _Sink) -> None:
    try:
        import ray
    except ImportError:
        raise BenchmarkError("executor 'ray' needs ray: pip install 'avlib[ray]' (or use --executor process)") from None
    if not ray.is_initialized():  # call ray.init(address=...) yourself first to use a cluster
        ray.init(num_cpus=max(1, workers), include_dashboard=False, ignore_reinit_error=True,
                 runtime_env={"env_vars": dict(THREAD_ENV)}, log_to_driver=False)
    remote = ray.remote(num_cpus=1)(_ray_run)
    queue, inflight = deque(todo), {}
    while queue or inflight:
        while queue and len(inflight) < 2 * max(1, workers):
            t = queue.popleft()
            inflight[remote.remote(ref, cfg_bytes, t)] = t
        done, _ = ray.wait(list(inflight), num_returns=1, timeout=sink.flush_s)
        for ref_ in done:
            t = inflight.pop(ref_)
            try:
                sink.add(ray.get(ref_))
            except Exception as exc:  # noqa: BLE001 - e.g. the worker died: record and carry on
                sink.add({**t.fields(), **failure_fields(exc)})
        sink.tick()


def run_benchmark(tasks: Sequence[Task], out_dir: str | Path, config: "AvConfig | None" = None,
                  executor: str = "serial", workers: int = 1, episode_fn: Callable | None = None,
                  chunk_size: int = 8, progress: bool = True, *, force: bool = False, flush_s: float = 5.0,
                  compact_at_end: bool = True) -> "pd.DataFrame":
    """Run every task not yet stored in out_dir and return all rows (load_results).

    executor: "serial" (in process), "process" (spawned ProcessPoolExecutor, `workers` processes that keep their
    state across tasks) or "ray". episode_fn(task, config) -> flat dict; default avlib.episode.run_task. Rows do
    not depend on the executor or worker count. See the module docstring for the store and the manifest.
    """
    from .config import paper

    if executor not in ("serial", "process", "ray"):
        raise ValueError(f"unknown executor {executor!r}: serial, process or ray")
    if workers < 1:
        raise ValueError(f"workers must be >= 1 (got {workers})")
    if episode_fn is None:
        from .episode import run_task as episode_fn  # lazily: the benchmark does not import the simulator
    config = paper() if config is None else config
    ref = fn_ref(episode_fn)
    if executor != "serial":
        try:
            ok = resolve_fn(ref) is episode_fn
        except (ImportError, AttributeError):
            ok = False
        if not ok:
            raise ValueError(f"executor {executor!r} needs a module-level (importable) episode function; got {ref}")
    unique: dict[str, Task] = {}
    for t in tasks:
        if unique.setdefault(t.key, t) != t:
            raise ValueError(f"two different tasks share the key {t.key!r}")
    tasks = list(unique.values())
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    cfg_dict = _jsonable(dataclasses.asdict(config))
    with _locked(out_dir):
        _cleanup(out_dir)
        new = {"config": cfg_dict, "grid": _grid_of(tasks) if tasks else {"seed": None, "n_poses": None},
               "episode_fn": ref}
        old = read_manifest(out_dir)
        existing = _read_parts(out_dir)
        if old is None and existing and not force:
            raise _incompatible(out_dir, ["it has result chunks but no manifest.json"])
        why = _check_compatible(old, new, out_dir) if old is not None and tasks else []
        done = _stored_tasks(existing)
        why += [f"task {t.key} is stored with different fields (pose_index, yaw_deg, seed) {done[t.key]}"
                for t in tasks if t.key in done and done[t.key] != (t.pose_index, float(t.yaw_deg), int(t.seed))][:3]
        if why and not force:
            raise _incompatible(out_dir, why)
        todo = [t for t in tasks if t.key not in done]
        info = environment_info()
        man = old if old is not None else {"format": "avlib-bench/1", **new, "created": _now()}
        if tasks:
            grid = man.setdefault("grid", new["grid"])
            for k in ("objects", "policies"):
                grid[k] = list(dict.fromkeys([*grid.get(k, []), *new["grid"][k]]))
        run = {"started": _now(), "finished": None, "executor": executor, "workers": workers,
               "n_tasks": len(tasks), "already_done": len(tasks) - len(todo), "forced": bool(why), **info}
        man.update(info, started=run["started"], finished=None)
        man.setdefault("runs", []).append(run)
        _write_manifest(out_dir, man)

        from tqdm.auto import tqdm

        bar = tqdm(total=len(tasks), initial=len(tasks) - len(todo), desc=f"bench {executor}x{workers}", unit="ep",
                   disable=not progress, dynamic_ncols=True, smoothing=0.05)
        sink = _Sink(out_dir, chunk_size, flush_s, bar)
        status = "interrupted"
        try:
            if executor == "serial" and todo:
                for t in todo:
                    sink.add(run_one(episode_fn, config, t))
            elif executor == "process" and todo:
                _run_process(todo, ref, pickle.dumps(config), workers, sink)
            elif todo:
                _run_ray(todo, ref, pickle.dumps(config), workers, sink)
            status = "complete"
        finally:
            sink.flush()
            bar.close()
            run.update(finished=_now(), status=status, new_rows=sink.n_new, failed=sink.n_failed, errors=sink.n_errors)
            man["finished"] = run["finished"]
            _write_manifest(out_dir, man)
        if compact_at_end:
            compact(out_dir)
    return load_results(out_dir)


def _stored_tasks(parts: list) -> dict[str, tuple]:
    """key -> (pose_index, yaw_deg, seed) of the stored rows."""
    out: dict[str, tuple] = {}
    for _, t in parts:
        cols = t.select(["key", "pose_index", "yaw_deg", "seed"]).to_pydict()
        for k, p, y, s in zip(cols["key"], cols["pose_index"], cols["yaw_deg"], cols["seed"]):
            out[k] = (p, float(y), int(s))
    return out


def pending_tasks(tasks: Sequence[Task], out_dir: str | Path) -> list[Task]:
    """The tasks whose rows are not stored in out_dir yet."""
    done = _stored_tasks(_read_parts(Path(out_dir))) if Path(out_dir).is_dir() else {}
    return [t for t in tasks if t.key not in done]


def progress_summary(df: "pd.DataFrame", tasks: Sequence[Task] | None = None) -> "pd.DataFrame":
    """Per policy: episodes done, successes, success rate, errors (and total / remaining when tasks are given)."""
    import pandas as pd

    if len(df) == 0:
        out = pd.DataFrame(columns=["done", "success", "success_rate", "errors"])
    else:
        ok = df["success"].fillna(False).astype(bool) if "success" in df else pd.Series(False, index=df.index)
        err = df["error"].fillna("").astype(str).ne("") if "error" in df else pd.Series(False, index=df.index)
        g = pd.DataFrame({"policy": df["policy"], "ok": ok, "err": err}).groupby("policy", sort=False)
        out = pd.DataFrame({"done": g.size(), "success": g["ok"].sum(), "errors": g["err"].sum()})
        out.insert(2, "success_rate", out["success"] / out["done"])
    if tasks is not None:
        total = pd.Series([t.policy for t in tasks]).value_counts(sort=False)
        out = out.reindex(list(dict.fromkeys([*total.index, *out.index]))).fillna({"done": 0, "success": 0,
                                                                                    "errors": 0})
        out["total"] = total.reindex(out.index).fillna(0).astype(int)
        out["remaining"] = out["total"] - out["done"].astype(int)
    out.index.name = "policy"
    return out
