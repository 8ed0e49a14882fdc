"""Benchmark: pose sets, the task grid, executors and a resumable, crash-safe result store.

Pose sets (docs/method.md M6.1). The original ran 100 yaws per *stable pose*; we run ``n`` per *object*,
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
    versions, host, start/finish times and one entry per run (with the path and sha256 of each learned policy's
    model file). A run whose configuration, grid seed, n_poses, episode function or a learned policy's model file
    differs is refused (IncompatibleResultsError; ``force=True`` mixes anyway, recorded). Adding objects or
    policies is allowed: rows are keyed, and equal (seed, n_poses) give equal pose sets.
  * ``.lock``: an flock held while a run writes; a second concurrent run into the folder is refused.
"""
from __future__ import annotations

import contextlib
import datetime as _dt
import json
import math
import os
import platform
import subprocess
import uuid
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from avlib.files import atomic_write, file_sha256, fsync_dir
from avlib.study.tasks import Task

if TYPE_CHECKING:  # pandas/pyarrow are imported lazily: worker processes never need pandas
    import pandas as pd

TASK_COLUMNS = ("key", "object", "pose_index", "pose_number", "yaw_deg", "policy", "seed")
EPISODE_COLUMNS = ("success", "steps", "path", "grasp_quality", "grasp_width", "grasp", "effective_steps", "render_s",
                   "perception_s", "grasp_s", "policy_s", "versions", "error", "traceback")
MANIFEST = "manifest.json"
# episode functions recorded by avlib 0.1.0 before the package was layered: the same functions under new names
LEGACY_EPISODE_FNS = {"avlib.episode:run_task": "avlib.study.dispatch:run_task",
                      "partial(avlib.ssl:generate_task)": "partial(avlib.learning.selfsup:generate_task)",
                      "partial(__main__:generate_task)": "partial(avlib.learning.selfsup:generate_task)"}
_META_JSON, _META_REPLACES = b"avlib.json_columns", b"avlib.replaces"


class BenchmarkError(RuntimeError):
    """Base class of the benchmark's errors; messages say what to do."""


class IncompatibleResultsError(BenchmarkError):
    """The output folder holds results of a different configuration or grid."""


class DuplicateResultsError(BenchmarkError):
    """The store holds two different rows for one task key."""


class ResultsLockedError(BenchmarkError):
    """Another run is writing to the same output folder."""


class SetupError(BenchmarkError):
    """A problem of the setup (object, mesh, model, configuration) met while running a task: it stops the run and
    never becomes an episode row (the rows saved before it are kept)."""


class DamagedResultsError(BenchmarkError):
    """A file of the result folder cannot be read or fails its checksum; the message names it and what to do."""


class BenchmarkInterrupted(KeyboardInterrupt):
    """Ctrl-C during a run, after the rows finished so far were saved: `saved` of `total` tasks are stored."""

    def __init__(self, saved: int, total: int):
        super().__init__(f"{saved} of {total} episodes saved")
        self.saved, self.total = saved, total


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
    """Write a chunk atomically, with parquet page checksums, and record its sha256 in the manifest (when there is
    one: the runner writes it first)."""
    import pyarrow.parquet as pq
    path = out_dir / f"part-{uuid.uuid4().hex}.parquet"
    atomic_write(path, lambda fh: pq.write_table(table, fh, write_page_checksum=True), durable=True)
    _note_part(out_dir, path, table.num_rows)
    return path


def _note_part(out_dir: Path, path: Path, rows: int) -> None:
    """Record a chunk's sha256 and row count in manifest.json (parts), if the folder has a manifest."""
    man = read_manifest(out_dir)
    if man is not None:
        man.setdefault("parts", {})[path.name] = {"sha256": file_sha256(path), "rows": int(rows)}
        _write_manifest(out_dir, man)


def _damaged(p: Path, what: str, rows: int | None = None) -> DamagedResultsError:
    held = f"the {rows} episodes it held" if rows is not None else "the episodes it held"
    return DamagedResultsError(f"result file {p} {what} (move it out of the folder, e.g. into {p.parent / 'damaged'}/, "
                               f"and rerun the same bench command: {held} are run again)")


def _read_schema(p: Path):
    """The schema of a chunk, with its avlib metadata checked; DamagedResultsError naming the file."""
    import pyarrow.parquet as pq
    try:
        schema = pq.read_schema(p)
    except FileNotFoundError:
        raise
    except Exception as exc:  # noqa: BLE001 - pyarrow raises several kinds on a damaged file
        raise _damaged(p, f"cannot be read ({type(exc).__name__}: {exc})") from None
    if "key" not in schema.names:
        raise DamagedResultsError(f"{p} is not an avlib result chunk (no 'key' column; columns: "
                                  f"{', '.join(schema.names[:8])}): move it out of {p.parent}, which holds only the "
                                  "part-*.parquet files of `bench`")
    for key in (_META_JSON, _META_REPLACES):
        try:
            if not isinstance(_meta(schema, key), list):
                raise ValueError("not a list")
        except ValueError as exc:
            raise _damaged(p, f"has garbled metadata {key.decode()} ({exc})") from None
    return schema


def _read_part(p: Path, columns: list[str] | None = None):
    """A chunk (or some of its columns), verifying its page checksums; DamagedResultsError naming the file."""
    import pyarrow.parquet as pq
    _read_schema(p)
    try:
        return pq.read_table(p, columns=columns, page_checksum_verification=True)
    except FileNotFoundError:
        raise
    except Exception as exc:  # noqa: BLE001
        raise _damaged(p, f"cannot be read ({type(exc).__name__}: {exc})") from None


def verify_parts(out_dir: str | Path) -> int:
    """Check every live chunk against the sha256 recorded in manifest.json when it was written; DamagedResultsError
    naming the first that differs. Returns the number of chunks checked (chunks written before checksums were
    recorded are not)."""
    out_dir = Path(out_dir)
    recorded = (read_manifest(out_dir) or {}).get("parts") or {}
    n = 0
    for p in _live_parts(out_dir)[0]:
        rec = recorded.get(p.name)
        if isinstance(rec, dict) and rec.get("sha256"):
            n += 1
            if file_sha256(p) != rec["sha256"]:
                raise _damaged(p, "was changed after it was written (its sha256 differs from the one in "
                                  f"{MANIFEST})", rec.get("rows"))
    return n


def _meta(schema, key: bytes) -> list:
    return json.loads((schema.metadata or {}).get(key, b"[]"))


def _live_parts(out_dir: Path) -> tuple[list[Path], list[Path]]:
    """(live chunks, chunks superseded by a merged file); reads only the parquet footers."""
    parts = sorted(Path(out_dir).glob("part-*.parquet"))
    replaced = {n for p in parts for n in _meta(_read_schema(p), _META_REPLACES)}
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


def _decode_cell(v: Any, column: str, key: str, parts: list[Path]) -> Any:
    try:
        return _decode(v)
    except ValueError as exc:
        where = next((p for p in parts if key in _read_part(p, ["key"])["key"].to_pylist()), None)
        raise _damaged(where or Path(parts[0]).parent / "part-?.parquet",
                       f"holds a garbled {column!r} value in the row of {key} ({exc})") from None


def load_results(out_dir: str | Path, *, decode: bool = True, strict: bool = True) -> "pd.DataFrame":
    """All rows of a result folder, sorted by (object, pose_number, policy).

    decode: JSON-stored columns back to Python lists/dicts (missing: None). Duplicate keys cannot arise from
    run_benchmark's writes; defensively, exact duplicates are dropped with a warning and differing rows for one key
    raise DuplicateResultsError (strict=False keeps the first, with a warning).
    """
    import pandas as pd
    for attempt in range(3):  # a concurrent merge may delete a chunk between listing and reading: list again
        try:
            verify_parts(out_dir)
            parts = _live_parts(Path(out_dir))[0]
            tables = [_read_part(p) for p in parts]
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
            df[c] = pd.Series([_decode_cell(v, c, k, parts) for v, k in zip(df[c], df["key"])], index=df.index,
                              dtype=object)
    first = [c for c in (*TASK_COLUMNS, *EPISODE_COLUMNS) if c in df.columns]
    df = df[first + sorted(c for c in df.columns if c not in first)]
    return df.sort_values(["object", "pose_number", "policy"], kind="stable").reset_index(drop=True)


TIMING_COLUMNS = ("render_s", "perception_s", "grasp_s", "policy_s", "traceback")


def compare_results(a: str | Path, b: str | Path, ignore: Sequence[str] = TIMING_COLUMNS) -> "pd.DataFrame":
    """Every difference between the rows of two result folders, one row per (key, column): columns key, column,
    a, b. Timings (and any column ending in "_s") are ignored; a key stored in only one folder is reported with
    column "<row>". Empty when the folders hold the same episodes with the same results, e.g. before and after a
    refactoring (`python -m avlib bench` with the same arguments into two folders)."""
    import pandas as pd
    da, db = load_results(a).set_index("key"), load_results(b).set_index("key")
    skip = set(ignore)
    cols = sorted(c for c in set(da.columns) | set(db.columns) if c not in skip and not c.endswith("_s"))
    out = [(k, "<row>", k in da.index, k in db.index) for k in sorted(set(da.index) ^ set(db.index))]
    for k in sorted(set(da.index) & set(db.index)):
        for c in cols:
            x, y = (d.at[k, c] if c in d.columns else None for d in (da, db))
            x, y = (None if isinstance(v, float) and math.isnan(v) else v for v in (x, y))
            if json.dumps(x, sort_keys=True, default=_plain) != json.dumps(y, sort_keys=True, default=_plain):
                out.append((k, c, x, y))
    return pd.DataFrame(out, columns=["key", "column", "a", "b"])


MAX_PART_BYTES = 4_000_000  # a merged chunk stays below this, so committed result folders keep files under 5 MB


def compact(out_dir: str | Path, max_bytes: int = MAX_PART_BYTES) -> list[Path]:
    """Merge the chunks into as few files as fit `max_bytes` each (consecutive chunks whose files add up to at
    most that; a larger chunk stays as it is); kill-safe (each merged file lists exactly the chunks it replaces).
    Hold the lock. Returns the merged files written."""
    out_dir = Path(out_dir)
    live, _ = _live_parts(out_dir)
    batches: list[list[Path]] = []
    size = 0
    for p in live:
        n = p.stat().st_size
        if not batches or size + n > max_bytes:
            batches.append([])
            size = 0
        batches[-1].append(p)
        size += n
    written = []
    for batch in batches:
        if len(batch) < 2:
            continue
        tables = [_read_part(p) for p in batch]
        table, _ = _concat(tables)
        if table is None:
            continue
        meta = {_META_JSON: json.dumps(sorted({c for t in tables for c in _meta(t.schema, _META_JSON)})),
                _META_REPLACES: json.dumps([p.name for p in batch])}
        written.append(_write_table(out_dir, table.replace_schema_metadata(meta)))
    if written:
        _cleanup(out_dir)
    return written


def _cleanup(out_dir: Path) -> None:
    """Remove temp files of killed writes and the chunks superseded by a merged file."""
    for p in [*out_dir.glob(".*.tmp"), *_live_parts(out_dir)[1]]:
        p.unlink(missing_ok=True)
    fsync_dir(out_dir)
    man = read_manifest(out_dir)
    if man is not None and any(not (out_dir / n).is_file() for n in man.get("parts") or {}):
        _write_manifest(out_dir, man)  # forget the checksums of the chunks removed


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
    out: dict[str, tuple] = {}
    for p in _live_parts(out_dir)[0]:
        cols = _read_part(p, ["key", "pose_index", "yaw_deg", "seed"]).to_pydict()
        out.update((k, (i, float(y), int(s))) for k, i, y, s in zip(*cols.values()))
    return out


def stored_costs(out_dir: str | Path) -> dict[tuple[str, str], tuple[float, int]]:
    """(object, policy) -> (mean seconds per episode, rows) of the stored rows without an error: the sum of their
    render_s, perception_s, grasp_s and policy_s (what avlib.study.schedule orders a resumed run by)."""
    timers = ("render_s", "perception_s", "grasp_s", "policy_s")
    tot: dict[tuple[str, str], list[float]] = {}
    for p in _live_parts(Path(out_dir))[0]:
        names = set(_read_schema(p).names)
        cols = [c for c in ("object", "policy", "error", *timers) if c in names]
        if not {"object", "policy"} <= set(cols):
            continue
        d = _read_part(p, cols).to_pydict()
        for i, key in enumerate(zip(d["object"], d["policy"])):
            if "error" in d and d["error"][i]:
                continue
            secs = 0.0
            for c in timers:
                v = _decode(d[c][i]) if c in d else None
                secs += float(np.sum(v)) if isinstance(v, list) else float(v or 0.0)
            tot.setdefault(key, []).append(secs)
    return {k: (float(np.mean(v)), len(v)) for k, v in tot.items()}


def error_keys(out_dir: str | Path) -> set[str]:
    """Keys of the stored rows whose episode raised (non-empty `error`)."""
    out: set[str] = set()
    for p in _live_parts(Path(out_dir))[0]:
        if "error" in _read_schema(p).names:
            d = _read_part(p, ["key", "error"]).to_pydict()
            out.update(k for k, e in zip(d["key"], d["error"]) if e)
    return out


def drop_rows(out_dir: str | Path, keys: set[str]) -> int:
    """Remove the stored rows of `keys` (e.g. episodes that raised, to run them again); kill-safe: each chunk that
    holds some is rewritten without them (the new file names the chunk it replaces) or, when none is left, deleted.
    Hold the lock. Returns the number of rows removed."""
    import pyarrow as pa
    import pyarrow.compute as pc
    out_dir, n = Path(out_dir), 0
    for p in _live_parts(out_dir)[0]:
        table = _read_part(p)
        drop = pc.is_in(table["key"], value_set=pa.array(sorted(keys), pa.string()))
        k = int(pc.sum(drop).as_py() or 0)
        if not k:
            continue
        n += k
        kept = table.filter(pc.invert(drop))
        if len(kept):
            meta = dict(table.schema.metadata or {})
            meta[_META_REPLACES] = json.dumps([*_meta(table.schema, _META_REPLACES), p.name])
            _write_table(out_dir, kept.replace_schema_metadata(meta))
        else:
            p.unlink()
    _cleanup(out_dir)
    return n


def pending_tasks(tasks: Sequence[Task], out_dir: str | Path) -> list[Task]:
    """The tasks whose rows are not stored in out_dir yet."""
    done = _stored_tasks(Path(out_dir))
    return [t for t in tasks if t.key not in done]


# ----------------------------------------------------------------------------------------------------- manifest
def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def code_commit() -> str:
    """The commit of the avlib checkout (`git rev-parse --short HEAD`), with "-dirty" when the code (avlib/,
    pyproject.toml) has uncommitted changes: results and models written into the tree do not count. "unknown"
    for an installed copy without git."""
    def git(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run(["git", *args], cwd=Path(__file__).resolve().parent, capture_output=True, text=True,
                              timeout=10)

    with contextlib.suppress(OSError, subprocess.SubprocessError):
        head = git("rev-parse", "--short", "HEAD")
        if head.returncode == 0 and head.stdout.strip():
            top = git("rev-parse", "--show-toplevel").stdout.strip()
            st = git("-C", top, "status", "--porcelain", "--untracked-files=no", "--", "avlib", "pyproject.toml")
            return head.stdout.strip() + ("-dirty" if st.returncode == 0 and st.stdout.strip() else "")
    return "unknown"


def environment_info() -> dict:
    """Code version (avlib.__version__, code_commit()), package versions, host."""
    from importlib import metadata

    from avlib import __version__
    git, pkgs = code_commit(), {}
    for name in ("numpy", "pandas", "pyarrow", "pybullet", "open3d", "scipy", "torch"):
        try:
            pkgs[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pkgs[name] = None
    return {"code_version": {"avlib": __version__, "git": git}, "packages": pkgs,
            "python": platform.python_version(),
            "host": host_info()}


def host_info() -> dict:
    """The machine: node name, logical CPUs in all ("cpu_count") and usable by this process ("cpus_usable"),
    platform, the processor's model name ("cpu": Linux /proc/cpuinfo, else platform.processor(), else "unknown")
    and its x86 family, model and stepping numbers ("cpu_id", e.g. "family 26 model 2 stepping 1"; empty when not
    listed), which tell apart processors sold under one name. Float results of ray casting and normal estimation
    can differ in their last bits between processors, which a few episodes amplify; wall times depend on it too."""
    cpu: dict[str, str] = {}
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, val = line.partition(":")
            key = key.strip().lower()
            if not key:  # the end of the first processor's entry
                break
            if key in ("model name", "cpu family", "model", "stepping"):
                cpu.setdefault(key, val.strip())
    try:
        usable = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        usable = os.cpu_count() or 0
    ident = " ".join(f"{k.split()[-1]} {cpu[k]}" for k in ("cpu family", "model", "stepping") if k in cpu)
    return {"node": platform.node(), "cpu_count": os.cpu_count(), "cpus_usable": usable,
            "platform": platform.platform(), "cpu": cpu.get("model name") or platform.processor() or "unknown",
            "cpu_id": ident}


def read_manifest(out_dir: str | Path) -> dict | None:
    """The folder's manifest.json (None if there is none); DamagedResultsError naming it when it is not JSON."""
    p = Path(out_dir) / MANIFEST
    if not p.is_file():
        return None
    try:
        man = json.loads(p.read_text())
        if not isinstance(man, dict):
            raise ValueError(f"a JSON {type(man).__name__}, not an object")
    except (ValueError, UnicodeDecodeError) as exc:
        raise DamagedResultsError(f"{p} is damaged ({exc}); restore it from a backup, or move it aside and rerun "
                                  "the same bench command with --force to write a new one (the stored rows are "
                                  "kept)") from None
    return man


def _write_manifest(out_dir: Path, man: dict) -> None:
    """Write manifest.json atomically; the chunk checksums recorded on disk are kept (pruned to existing files)."""
    old = {}
    with contextlib.suppress(BenchmarkError, OSError):
        old = (read_manifest(out_dir) or {}).get("parts") or {}
    parts = {**old, **(man.get("parts") or {})}
    if parts or "parts" in man:
        man["parts"] = {n: v for n, v in parts.items() if (out_dir / n).is_file()}
    data = json.dumps(man, indent=2, default=_plain).encode()
    atomic_write(out_dir / MANIFEST, lambda fh: fh.write(data), durable=True)


def _open_manifest(out_dir: Path, tasks: list[Task], cfg: dict, ref: str, force: bool, run: dict,
                   meshes: dict | None = None, retry: set | None = None,
                   models: dict | None = None) -> tuple[dict, set]:
    """Check the folder against this run (refuse to mix) and record the run; returns (manifest, stored keys).
    meshes: object -> {"source", "path", "sha256"} of this run (a YCB mesh whose digest differs from the recorded
    one is refused); retry: stored keys that are run again (their rows were dropped); models: policy -> {"path",
    "sha256"} of the trained models in use (rows of a policy made with another model file are refused)."""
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
        old_ref = LEGACY_EPISODE_FNS.get(old.get("episode_fn"), old.get("episode_fn"))
        why += [f"episode function {old.get('episode_fn')!r} != {ref!r}"] if old_ref != ref else []
    why += [f"task {t.key} is stored with other (pose_index, yaw_deg, seed) {done[t.key]}" for t in tasks
            if t.key in done and done[t.key] != (t.pose_index, float(t.yaw_deg), int(t.seed))][:3]
    old_meshes = (old or {}).get("meshes") or {}
    why += [f"the mesh of {o} differs from the one its rows were made with (sha256 {old_meshes[o].get('sha256', '')[:12]}"
            f" != {m['sha256'][:12]}, {m['path']})" for o, m in (meshes or {}).items()
            if m.get("source") == "ycb" and o in old_meshes and old_meshes[o].get("sha256") != m["sha256"]
            and any(k.split("|", 1)[0] == o for k in done)]
    recorded: dict = {}  # policy -> the model file its rows were made with (the latest run that recorded one)
    for r in (old or {}).get("runs") or []:
        recorded.update(r.get("models") or {})
    stored = {k.rsplit("|", 1)[-1] for k in done if k not in (retry or ())}  # policies with rows kept
    why += [f"the {k} rows were made with another model (sha256 {m.get('sha256', '')[:12]} != "
            f"{models[k]['sha256'][:12]}, {models[k]['path']})" for k, m in recorded.items()
            if k in (models or {}) and k in stored and m.get("sha256") != models[k]["sha256"]]
    if why and not force:
        raise IncompatibleResultsError(f"{out_dir} holds results of a different run: {'; '.join(why)}. Refusing to "
                                       "mix them: use a new --out folder (or --force, in Python force=True, to mix "
                                       "anyway)")
    man = old if old is not None else {"format": "avlib-bench/1", **new, "created": _now()}
    if meshes:
        man["meshes"] = {**(man.get("meshes") or {}), **meshes}
        run["meshes"] = {o: m["sha256"] for o, m in meshes.items()}
    if models:
        run["models"] = models
    if retry:
        run["retried_errors"] = len(retry)
    mg = man.setdefault("grid", grid)
    for k in ("objects", "policies"):
        mg[k] = list(dict.fromkeys([*mg.get(k, []), *grid[k]]))
    done = {k: v for k, v in done.items() if k not in (retry or ())}
    run.update(objects=grid["objects"], policies=grid["policies"])
    run.update(started=_now(), finished=None, n_tasks=len(tasks), already_done=sum(t.key in done for t in tasks),
               forced=bool(why), **({"forced_why": why, "config": cfg} if why else {}), **environment_info())
    man.update({k: run[k] for k in ("code_version", "packages", "python", "host", "started", "finished")})
    if "ycb_root" in run:
        man["ycb_root"] = run["ycb_root"]
    man.setdefault("runs", []).append(run)
    _write_manifest(out_dir, man)
    return man, set(done)
