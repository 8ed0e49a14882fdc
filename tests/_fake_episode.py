"""Fake episode functions for tests/test_benchmark.py (importable by spawned worker processes)."""
from __future__ import annotations

import multiprocessing
import os
import time

import numpy as np


def fake_episode(task, config) -> dict:
    """Deterministic in the task: a row shaped like avlib.episode.run_task's."""
    rng = np.random.default_rng(task.seed)
    steps = int(rng.integers(0, 7))
    success = steps <= 5
    path = [[180.0, 180.0 / 7.0]] + [[float(a), float(p)] for a, p in rng.uniform(0, 80, size=(min(steps, 5), 2))]
    return {"success": success, "steps": steps, "path": path,
            "grasp_quality": float(rng.uniform(150, 300)) if success else float("nan"),
            "effective_steps": float(steps), "render_s": rng.uniform(0, 0.1, size=len(path)),
            "policy_s": [0.001] * max(0, len(path) - 1), "versions": {"fake": "1"}, "n_views": np.int64(len(path)),
            "radius": config.viewsphere.radius}


def slow_episode(task, config) -> dict:
    time.sleep(float(os.environ.get("AVLIB_FAKE_SLEEP", "0.05")))
    return fake_episode(task, config)


def flaky_episode(task, config) -> dict:
    if task.pose_number % 3 == 0:
        raise ValueError(f"boom on {task.key}")
    return fake_episode(task, config)


def pid_episode(task, config) -> dict:
    from avlib.study.executors import worker_cache

    cache = worker_cache()
    cache["calls"] = cache.get("calls", 0) + 1
    return {"success": True, "steps": 0, "pid": os.getpid(), "calls": cache["calls"],
            "omp": os.environ.get("OMP_NUM_THREADS", "")}


def crash_episode(task, config) -> dict:
    """Kills its worker process on pose 1 (only inside a worker: never kills the test process)."""
    if task.pose_number == 1 and multiprocessing.parent_process() is not None:
        os._exit(3)
    return fake_episode(task, config)


def not_a_dict(task, config):
    return 42
