"""The resumable benchmark runner: run every task not stored yet, with progress, into a result folder.

``run_benchmark(tasks, out_dir, episode_fn=...)``: the episode function maps (task, config) to a flat row dict
(avlib.study.dispatch.run_task runs BFS or a policy). Rows are buffered in the parent and flushed as atomic
parquet chunks; a run killed at any moment resumes without losing or doubling rows (avlib.study.store). The
pending tasks go to the executors in pose groups, costliest first (avlib.study.schedule); rows do not depend
on that order.
"""
from __future__ import annotations

import dataclasses
import json
import pickle
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Sequence

from avlib.policies.models import model_files
from avlib.study.dispatch import run_task
from avlib.study.executors import _run_process, _run_ray, _Sink, fn_ref, run_one
from avlib.study.schedule import given_order, pose_groups
from avlib.study.store import (
    BenchmarkInterrupted,
    SetupError,
    _cleanup,
    _locked,
    _now,
    _open_manifest,
    _plain,
    _write_manifest,
    compact,
    drop_rows,
    error_keys,
    load_results,
    stored_costs,
    verify_parts,
)
from avlib.study.tasks import Task

if TYPE_CHECKING:  # pandas/pyarrow are imported lazily: worker processes never need pandas
    import pandas as pd

    from avlib.config import AvConfig

# ------------------------------------------------------------------------------------------------------- runner


def run_benchmark(tasks: Sequence[Task], out_dir: str | Path, config: "AvConfig | None" = None,
                  executor: str = "serial", workers: int = 1, episode_fn: Callable | None = None,
                  chunk_size: int = 8, progress: bool = True, *, force: bool = False, flush_s: float = 5.0,
                  compact_at_end: bool = True, schedule: str = "cost", retry_errors: bool = False) -> "pd.DataFrame":
    """Run every task not yet stored in out_dir; return all its rows (load_results).

    executor: "serial" (this process), "process" (`workers` spawned processes that keep their state across tasks)
    or "ray". episode_fn(task, config) -> flat dict, default avlib.study.dispatch.run_task; it must be
    module-level for "process"/"ray". Rows do not depend on the executor, the worker count or the schedule.
    schedule: "cost" (pose groups, costliest first: avlib.study.schedule.pose_groups, timed by the rows already
    stored when there are enough) or "given" (the tasks in the given order, one at a time: no grouping).
    retry_errors: run again the tasks whose stored row records an error (their rows are replaced).
    A setup error (SetupError: object, mesh, model) stops the run and leaves no row for its task; Ctrl-C raises
    BenchmarkInterrupted (a KeyboardInterrupt) after saving the rows finished so far.
    """
    from avlib.config import paper
    if executor not in ("serial", "process", "ray"):
        raise ValueError(f"unknown executor {executor!r}: serial, process or ray")
    if schedule not in ("cost", "given"):
        raise ValueError(f"unknown schedule {schedule!r}: cost or given")
    if workers < 1:
        raise ValueError(f"workers must be >= 1 (got {workers})")
    if episode_fn is None:
        episode_fn = run_task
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
    meshes, ycb = _mesh_record(tasks)
    with _locked(out_dir):
        _cleanup(out_dir)
        verify_parts(out_dir)  # a damaged chunk is named before anything runs
        run: dict = {"executor": executor, "workers": workers, "status": "running", "ycb_root": ycb}
        cfg = json.loads(json.dumps(dataclasses.asdict(config), default=_plain))
        retry = error_keys(out_dir) & {t.key for t in tasks} if retry_errors else set()
        man, done = _open_manifest(out_dir, tasks, cfg, ref, force, run, meshes=meshes, retry=retry,
                                   models=model_files(t.policy for t in tasks))
        if retry:
            drop_rows(out_dir, retry)
        todo = [t for t in tasks if t.key not in done]
        units = pose_groups(todo, stored_costs(out_dir) if done else None) if schedule == "cost" else given_order(todo)

        from tqdm.auto import tqdm
        bar = tqdm(total=len(tasks), initial=len(tasks) - len(todo), desc=f"bench {executor}x{workers}", unit="ep",
                   disable=not progress, dynamic_ncols=True, smoothing=0.05)
        sink = _Sink(out_dir, chunk_size, flush_s, bar)
        stopped: BaseException | None = None
        try:
            if executor == "serial":
                for t in (t for u in units for t in u):
                    sink.add(run_one(episode_fn, config, t))
            elif units:
                (_run_process if executor == "process" else _run_ray)(units, fn_bytes, pickle.dumps(config), workers,
                                                                      sink)
            run["status"] = "complete"
        except SetupError as exc:
            run["status"], run["setup_error"], stopped = "setup error", str(exc), exc
        except KeyboardInterrupt as exc:
            stopped = exc
        finally:
            sink.flush()
            bar.close()
            run.update(finished=_now(), status=run["status"] if run["status"] in ("complete", "setup error")
                       else "interrupted", new_rows=sink.n_new, failed=sink.n_failed, errors=sink.n_errors)
            man["finished"] = run["finished"]
            _write_manifest(out_dir, man)
        saved = len(tasks) - len(todo) + sink.n_new
        if isinstance(stopped, SetupError):
            raise SetupError(f"{stopped} (fix it and rerun the same command; the {saved} of {len(tasks)} episodes "
                             "saved so far are kept)") from None
        if isinstance(stopped, KeyboardInterrupt):
            raise BenchmarkInterrupted(saved, len(tasks)) from None
        if compact_at_end:
            compact(out_dir)
    return load_results(out_dir)


def _mesh_record(tasks: Sequence[Task]) -> tuple[dict, str | None]:
    """({object: {"source", "path", "sha256"}} for the tasks' objects that are catalogue objects, the YCB root in
    use or None); what the manifest records so that a rerun with another mesh is refused."""
    from avlib.sim.objects import ObjectError, get_object, mesh_digest, ycb_root

    out: dict[str, dict] = {}
    for o in dict.fromkeys(t.object for t in tasks):
        try:
            spec = get_object(o)
            out[o] = {"source": spec.source, "path": str(spec.mesh_path), "sha256": mesh_digest(spec)}
        except (ObjectError, OSError):  # not a catalogue object (a custom episode function), or no mesh yet
            continue
    try:
        root = ycb_root()
    except ObjectError:
        root = None
    return out, None if root is None else str(root.resolve())


def progress_summary(df: "pd.DataFrame", tasks: Sequence[Task] | None = None) -> "pd.DataFrame":
    """Per policy: episodes done, successes, success rate, errors (plus total and remaining when tasks are given)."""
    import pandas as pd
    if tasks is not None and "key" in df:  # count only this grid's rows: remaining is never negative
        df = df[df["key"].isin({t.key for t in tasks})]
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
