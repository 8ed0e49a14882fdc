"""The benchmark study (paper §4): pose sets and the task grid, the one dispatch that runs BFS or a named policy,
the crash-safe parquet result store with its manifest, the serial / process / ray executors, the resumable
runner, Table 2 trials in simulation, and the presets (smoke and full sizes) that notebooks, the demo and the
README share. May import avlib.episode and every layer below it.
"""
from __future__ import annotations

from avlib.exports import lazy_exports

# public name -> the submodule that defines it (imported on first use: avlib/exports.py)
_EXPORTS = {
    "PoseSpec": "tasks", "Task": "tasks", "make_tasks": "tasks", "pose_set": "tasks", "episode_seed": "tasks",
    "derive_seed": "tasks",
    "BenchmarkError": "store", "IncompatibleResultsError": "store", "DuplicateResultsError": "store",
    "ResultsLockedError": "store", "load_results": "store", "pending_tasks": "store", "read_manifest": "store",
    "worker_cache": "executors",
    "run_named_episode": "dispatch", "run_task": "dispatch",
    "run_benchmark": "runner", "progress_summary": "runner",
    "run_table2": "table2", "run_trial": "table2",
}
__all__ = list(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
