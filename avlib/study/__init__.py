"""The benchmark study (paper §4): pose sets and the task grid, the one dispatch that runs BFS or a named policy,
the crash-safe parquet result store with its manifest, the serial / process / ray executors, the resumable
runner, Table 2 trials in simulation, and the presets (smoke and full sizes) that notebooks, the demo and the
README share. May import avlib.episode and every layer below it.
"""
from __future__ import annotations

from avlib.study.dispatch import run_named_episode, run_task
from avlib.study.executors import worker_cache
from avlib.study.runner import progress_summary, run_benchmark
from avlib.study.store import (
    BenchmarkError,
    DuplicateResultsError,
    IncompatibleResultsError,
    ResultsLockedError,
    load_results,
    pending_tasks,
    read_manifest,
)
from avlib.study.table2 import run_table2, run_trial
from avlib.study.tasks import PoseSpec, Task, derive_seed, episode_seed, make_tasks, pose_set

__all__ = ["PoseSpec", "Task", "make_tasks", "pose_set", "episode_seed", "derive_seed", "BenchmarkError", "IncompatibleResultsError", "DuplicateResultsError", "ResultsLockedError", "load_results", "pending_tasks", "read_manifest", "worker_cache", "run_named_episode", "run_task", "run_benchmark", "progress_summary", "run_table2", "run_trial"]
