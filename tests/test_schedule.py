"""The runner's schedule (avlib.study.schedule): pose groups, costliest first; rows do not depend on it."""
from __future__ import annotations

import _fake_episode as fe
import pandas as pd
import pytest

from avlib.sim.objects import PAPER12
from avlib.study import schedule, store
from avlib.study.runner import run_benchmark
from avlib.study.schedule import group_key, pose_groups, prior_cost, task_cost
from avlib.study.tasks import Task, make_tasks

POLICIES = ("random", "brick", "bfs", "heuristic2d", "heuristic3d", "infogain", "pca_lda", "pca_lr", "dqn")
AIRPLANE = "072-a_toy_airplane"


def _grid(n_poses=3):
    """A paper12-shaped grid of tasks without touching the object files (yaws are made up)."""
    return [Task(o, 0, n, float(37 * n), p, seed=n, n_poses=n_poses) for o in PAPER12 for n in range(n_poses)
            for p in POLICIES]


def test_pose_groups_hold_every_task_once_one_scene_per_group():
    tasks = _grid()
    units = pose_groups(tasks)
    flat = [t for u in units for t in u]
    assert sorted(flat, key=lambda t: t.key) == sorted(tasks, key=lambda t: t.key)
    assert all(len({group_key(t) for t in u}) == 1 for u in units)  # a unit is one scene
    assert len({group_key(u[0]) for u in units}) == len(units) == 12 * 3  # a scene is one unit
    assert all(len(u) == len(POLICIES) for u in units)


def test_the_airplane_and_bfs_go_first():
    """Under the static model the toy airplane's BFS is the costliest task: its pose groups come first, every
    group starts with its BFS task, and every airplane BFS task starts before any random task of another object."""
    assert max(((o, p) for o in PAPER12 for p in POLICIES), key=lambda op: prior_cost(*op)) == (AIRPLANE, "bfs")
    units = pose_groups(_grid())
    assert [u[0].object for u in units[:3]] == [AIRPLANE] * 3
    assert all(u[0].policy == "bfs" for u in units)
    flat = [t for u in units for t in u]
    pos = {t.key: i for i, t in enumerate(flat)}
    last_airplane_bfs = max(pos[t.key] for t in flat if t.object == AIRPLANE and t.policy == "bfs")
    first_other_random = min(pos[t.key] for t in flat if t.object != AIRPLANE and t.policy == "random")
    assert last_airplane_bfs < first_other_random
    costs = [sum(task_cost(t) for t in u) for u in units]
    assert costs == sorted(costs, reverse=True)


def test_measured_costs_replace_the_static_model_once_there_are_enough():
    tasks = _grid(2)
    few = {("025_mug", "random"): (1000.0, schedule.MIN_MEASURED - 1)}
    assert pose_groups(tasks, few)[0][0].object == AIRPLANE
    enough = {("025_mug", "random"): (1000.0, schedule.MIN_MEASURED)}
    units = pose_groups(tasks, enough)
    assert [u[0].object for u in units[:2]] == ["025_mug"] * 2 and units[0][0].policy == "random"


def test_unknown_objects_and_policies_get_a_cost():
    t = Task("prism_6x6x6", 0, 0, 0.0, "my_policy", 0)
    assert task_cost(t) > 0 and task_cost(Task("prism_6x6x6", 0, 0, 0.0, "bfs", 0)) > task_cost(t)


def test_stored_costs_are_the_mean_of_the_stored_timers(tmp_path):
    tasks = make_tasks("prism_6x6x6,prism_20x6x5", 4, "random,brick")
    df = run_benchmark(tasks, tmp_path, episode_fn=fe.flaky_episode, progress=False)
    got = store.stored_costs(tmp_path)
    ok = df[df.error == ""]
    secs = [sum(r) + sum(p) for r, p in zip(ok.render_s, ok.policy_s)]
    want = pd.Series(secs, index=ok.index).groupby([ok.object, ok.policy]).agg(["mean", "size"])
    assert set(got) == set(want.index)
    for k, (m, n) in got.items():
        assert m == pytest.approx(want.loc[k, "mean"]) and n == want.loc[k, "size"]


def test_rows_do_not_depend_on_the_schedule_fake_episodes(tmp_path):
    tasks = make_tasks("prism_6x6x6,prism_20x6x5", 5, "random,brick,bfs")
    a = run_benchmark(tasks, tmp_path / "given", episode_fn=fe.flaky_episode, progress=False, schedule="given")
    b = run_benchmark(tasks, tmp_path / "cost", episode_fn=fe.flaky_episode, executor="process", workers=2,
                      progress=False)
    pd.testing.assert_frame_equal(a.drop(columns="traceback"), b.drop(columns="traceback"))
    with pytest.raises(ValueError, match="unknown schedule"):
        run_benchmark(tasks, tmp_path / "x", episode_fn=fe.fake_episode, progress=False, schedule="random")


@pytest.mark.slow
def test_rows_do_not_depend_on_the_schedule_real_study(tmp_path):
    """A small real study run twice: serially in the given order (random before BFS on each pose, so BFS finds
    views and syntheses of the random episode in the shared cache) and in pose groups on 2 processes (BFS first).
    Every row is the same, bfs_views and bfs_evaluations included (they count what BFS needed)."""
    tasks = make_tasks("prism_10x8x4", 2, "random,bfs,heuristic3d", seed=0)
    run_benchmark(tasks, tmp_path / "given", progress=False, schedule="given")
    run_benchmark(tasks, tmp_path / "cost", executor="process", workers=2, progress=False)
    rows = store.load_results(tmp_path / "cost")
    assert len(rows) == len(tasks) and (rows["error"] == "").all() and "bfs_new_views" not in rows
    assert (rows.loc[rows.policy == "bfs", "bfs_views"] > 0).all()
    assert store.compare_results(tmp_path / "given", tmp_path / "cost").empty
