"""The one place that runs a named episode: "bfs" runs the exact search, any other name the registered policy.

`run_task` is the benchmark's default episode function (avlib.study.runner.run_benchmark): one task -> one flat
row. The scene and its view cache stay in the worker's cache while consecutive tasks share (object, stable pose,
yaw), and the runner hands a worker every task of a pose in a row (avlib.study.schedule), so every episode on a
pose reuses the views rendered and the view sets synthesised by the ones before it (ViewCache(share_grasps=True)).
Rows do not depend on that sharing (states and grasps depend only on the view set); the timing columns do: a
view found in the cache has render_s 0, a view set synthesised before has grasp_s ~0.
"""
from __future__ import annotations

from typing import Sequence

from avlib.config import AvConfig, paper
from avlib.episode.bfs import run_bfs_episode
from avlib.episode.engine import EpisodeRecord, ViewCache, record_to_row, run_episode
from avlib.policies import PolicyError, make_policy
from avlib.sim.objects import ObjectError
from avlib.sim.scene import Scene, SettleError
from avlib.study.executors import setup_error, worker_cache
from avlib.study.tasks import Task

BFS = "bfs"


def check_episode_names(names: Sequence[str], config: AvConfig | None = None) -> None:
    """Raise the registry's clear error for an unknown or unavailable policy (e.g. a missing model), early."""
    for name in names:
        if name != BFS:
            make_policy(name, config)


def run_named_episode(scene: Scene, name: str, seed: int = 0, config: AvConfig | None = None,
                      cache: ViewCache | None = None) -> EpisodeRecord:
    """One episode of `name` in `scene`: BFS ("bfs", the optimum) or the registered policy of that name."""
    cfg = config or scene.config
    if name == BFS:
        return run_bfs_episode(scene, seed=seed, config=cfg, cache=cache)
    return run_episode(scene, make_policy(name, cfg), seed=seed, config=cfg, cache=cache)


def run_task(task: Task, config: AvConfig | None = None) -> dict:
    """One benchmark task -> one flat row (avlib.episode.engine.record_to_row). A scene that cannot be built (object,
    mesh, configuration; not an object that fails to settle) or a policy that cannot be made (unknown name, missing
    model) raises SetupError: no row."""
    cfg = config or paper()
    wc = worker_cache()
    key = (task.object, task.pose_index, round(float(task.yaw_deg), 6), id(cfg))
    if wc.get("scene_key") != key:
        old = wc.pop("scene", None)
        if old is not None:
            old.close()
        wc["scene_key"] = None
        try:
            wc["scene"] = Scene(task.object, yaw_deg=task.yaw_deg, pose_index=task.pose_index, config=cfg)
        except SettleError:
            raise
        except (ObjectError, ValueError) as exc:
            raise setup_error(task, exc) from None
        # rows need no depth images; grasps are shared between the episodes of the pose
        wc["view_cache"] = ViewCache(wc["scene"], cfg, keep_depth=False, share_grasps=True)
        wc["scene_key"] = key
    if task.policy == BFS:
        rec = run_bfs_episode(wc["scene"], seed=task.seed, config=cfg, cache=wc["view_cache"])
    else:
        try:
            policy = make_policy(task.policy, cfg)
        except PolicyError as exc:
            raise setup_error(task, exc) from None
        rec = run_episode(wc["scene"], policy, seed=task.seed, config=cfg, cache=wc["view_cache"])
    return record_to_row(rec)
