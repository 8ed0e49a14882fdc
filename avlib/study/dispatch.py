"""The one place that runs a named episode: "bfs" runs the exact search, any other name the registered policy.

`run_task` is the benchmark's default episode function (avlib.study.runner.run_benchmark): one task -> one flat
row. The scene and its view cache stay in the worker's cache while consecutive tasks share (object, stable pose,
yaw), and the runner hands a worker every task of a pose in a row (avlib.study.schedule), so every episode on a
pose reuses the views rendered and the view sets synthesised by the ones before it (ViewCache(share_grasps=True)).
Rows do not depend on that sharing (states and grasps depend only on the view set); the timing columns do: a
view found in the cache has render_s 0, a view set synthesised before has grasp_s ~0.

Grasp presets (avlib.grasp.presets): `run_task` synthesises with the paper preset, `run_task_robust` with the
robust one; `episode_fn_for(preset)` names the episode function of a preset. The function is recorded in a
result folder's manifest, so rows of two presets are never mixed in one folder.
"""
from __future__ import annotations

import contextlib
import functools
from typing import Callable, Iterator, Sequence

from avlib.config import AvConfig, paper
from avlib.episode.bfs import run_bfs_episode
from avlib.episode.engine import EpisodeRecord, ViewCache, default_synthesizer, record_to_row, run_episode
from avlib.episode.memo import Synthesizer
from avlib.grasp.presets import grasp_preset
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


@functools.lru_cache(maxsize=None)
def preset_synthesizer(preset: str) -> Synthesizer | None:
    """The synthesiser of a grasp preset, one object per preset and process (so that episodes on a shared
    ViewCache share its syntheses); None for "paper" (the episode's default, avlib.grasp.synthesize)."""
    return None if preset == "paper" else default_synthesizer(grasp_preset(preset))


def run_named_episode(scene: Scene, name: str, seed: int = 0, config: AvConfig | None = None,
                      cache: ViewCache | None = None, grasp_preset: str = "paper") -> EpisodeRecord:
    """One episode of `name` in `scene`: BFS ("bfs", the optimum) or the registered policy of that name, with the
    grasp synthesiser of `grasp_preset` ("paper" or "robust")."""
    cfg = config or scene.config
    synth = preset_synthesizer(grasp_preset)
    if name == BFS:
        return run_bfs_episode(scene, seed=seed, config=cfg, cache=cache, synthesizer=synth)
    return run_episode(scene, make_policy(name, cfg), seed=seed, config=cfg, cache=cache, synthesizer=synth)


def episode_fn_for(preset: str) -> Callable[[Task, AvConfig | None], dict]:
    """The benchmark's episode function for a grasp preset: run_task ("paper") or run_task_robust ("robust")."""
    fns = {"paper": run_task, "robust": run_task_robust}
    if preset not in fns:
        grasp_preset(preset)  # the clear error for an unknown name
        raise ValueError(f"grasp preset {preset!r} has no study episode function; use one of: {', '.join(fns)}")
    return fns[preset]


def run_task_robust(task: Task, config: AvConfig | None = None) -> dict:
    """run_task with the robust grasp preset (avlib.grasp.presets)."""
    return _run_task(task, config, "robust")


def run_task(task: Task, config: AvConfig | None = None) -> dict:
    """One benchmark task -> one flat row, with the paper's grasp synthesiser (see _run_task)."""
    return _run_task(task, config, "paper")


@functools.lru_cache(maxsize=1)
def default_config() -> AvConfig:
    """The paper configuration, one object per process (the scene cache is keyed by the config object)."""
    return paper()


def pose_scene(task: Task, config: AvConfig) -> tuple[Scene, ViewCache]:
    """The scene of a task's (object, stable pose, yaw) and its view cache (no depth images kept, grasps shared),
    kept in the worker's cache while consecutive tasks share them (module docstring). A scene that cannot be built
    (object, mesh, configuration) raises SetupError (the run stops: no row); one that does not settle,
    SettleError (a failure row)."""
    wc = worker_cache()
    key = (task.object, task.pose_index, round(float(task.yaw_deg), 6), id(config))
    if wc.get("scene_key") != key:
        drop_pose_scene()
        try:
            wc["scene"] = Scene(task.object, yaw_deg=task.yaw_deg, pose_index=task.pose_index, config=config)
        except SettleError:
            raise
        except (ObjectError, ValueError) as exc:
            raise setup_error(task, exc) from None
        wc["view_cache"] = ViewCache(wc["scene"], config, keep_depth=False, share_grasps=True)
        wc["scene_key"] = key
    return wc["scene"], wc["view_cache"]


def drop_pose_scene() -> None:
    """Close and forget the worker's cached scene (the next task builds a fresh one)."""
    wc = worker_cache()
    old = wc.pop("scene", None)
    wc["scene_key"] = None
    wc.pop("view_cache", None)
    if old is not None:
        old.close()


@contextlib.contextmanager
def dropping_scene_on_error() -> Iterator[None]:
    """Around work on the cached scene: if it raises, the scene is dropped, not reused by the next task."""
    try:
        yield
    except BaseException:
        drop_pose_scene()
        raise


def _run_task(task: Task, config: AvConfig | None, preset: str) -> dict:
    """One benchmark task -> one flat row (avlib.episode.engine.record_to_row). A scene that cannot be built (object,
    mesh, configuration; not an object that fails to settle) or a policy that cannot be made (unknown name, missing
    model) raises SetupError: no row."""
    cfg = config or default_config()
    scene, cache = pose_scene(task, cfg)
    synth = preset_synthesizer(preset)
    if task.policy == BFS:
        with dropping_scene_on_error():
            rec = run_bfs_episode(scene, seed=task.seed, config=cfg, cache=cache, synthesizer=synth)
    else:
        try:
            policy = make_policy(task.policy, cfg)
        except PolicyError as exc:
            raise setup_error(task, exc) from None
        with dropping_scene_on_error():
            rec = run_episode(scene, policy, seed=task.seed, config=cfg, cache=cache, synthesizer=synth)
    return record_to_row(rec)
