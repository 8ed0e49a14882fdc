"""The order in which the runner hands tasks to the executors: pose groups, longest expected first.

A pose group is every pending task of one scene (object, stable pose, yaw). The runner hands a whole group to
one worker, which runs its tasks one after the other with one scene, view cache and grasp memo
(avlib.study.dispatch): BFS renders and synthesises most of the views and view sets the policies need on that
pose, so they are computed once per pose instead of once per worker that happened to get one of its tasks.

Groups go out in decreasing expected cost (LPT list scheduling): every worker takes the next group when it is
free, so the run ends at most one group after the work runs out, instead of one worker grinding through the toy
airplane's BFS poses at the end while the other idles. Within a group the costliest task (BFS) runs first.
Rows do not depend on the order (tests/test_schedule.py; `avlib.study.store.compare_results`).

Expected cost of a task, seconds on one core: the mean measured over the rows already stored for its (object,
policy) when the result folder holds at least MIN_MEASURED of them (`avlib.study.store.stored_costs`), else the
static model `prior_cost`: per object, BFS seconds and the seconds of a policy episode, times a per-policy
factor. The static numbers were measured on paper12 x 5 poses x the nine policies (2 workers, pose groups,
shared grasps, on 85ee491 + this schedule); an unknown object or policy gets the median. Only the order depends
on them, never a row.
"""
from __future__ import annotations

import statistics
from typing import Mapping, Sequence

from avlib.study.tasks import Task

BFS = "bfs"
# seconds of one BFS episode (it runs first on its pose, so it renders and synthesises first): means over
# 5 poses per object, rounded; the airplane's between its 5 grid poses (16 s) and a 20-pose scan (6 s)
BFS_PRIOR_S: dict[str, float] = {
    "003_cracker_box": 1.8, "005_tomato_soup_can": 0.3, "006_mustard_bottle": 0.5, "008_pudding_box": 0.8,
    "010_potted_meat_can": 0.8, "013_apple": 0.4, "021_bleach_cleanser": 0.5, "024_bowl": 0.4, "025_mug": 0.15,
    "035_power_drill": 0.5, "055_baseball": 0.3, "072-a_toy_airplane": 10.0,
}
# seconds of a policy episode after BFS on the same pose (its decisions plus what BFS did not compute)
EPISODE_PRIOR_S: dict[str, float] = {
    "003_cracker_box": 0.45, "005_tomato_soup_can": 0.05, "006_mustard_bottle": 0.12, "008_pudding_box": 0.12,
    "010_potted_meat_can": 0.06, "013_apple": 0.06, "021_bleach_cleanser": 0.12, "024_bowl": 0.2, "025_mug": 0.03,
    "035_power_drill": 0.12, "055_baseball": 0.05, "072-a_toy_airplane": 1.1,
}
# the policies that spend time deciding (about 0.08 s per decision) cost more than the others
POLICY_FACTOR: dict[str, float] = {
    "random": 1.0, "brick": 1.0, "heuristic2d": 1.3, "heuristic3d": 1.3, "infogain": 1.5, "pca_lda": 1.0,
    "pca_lr": 1.0, "dqn": 1.0,
}
MIN_MEASURED = 3  # stored rows of an (object, policy) before their mean replaces the static model


def prior_cost(object_id: str, policy: str) -> float:
    """The static model's expected seconds of one task (module docstring)."""
    if policy == BFS:
        return BFS_PRIOR_S.get(object_id, statistics.median(BFS_PRIOR_S.values()))
    return (EPISODE_PRIOR_S.get(object_id, statistics.median(EPISODE_PRIOR_S.values()))
            * POLICY_FACTOR.get(policy, statistics.median(POLICY_FACTOR.values())))


def task_cost(task: Task, measured: Mapping[tuple[str, str], tuple[float, int]] | None = None) -> float:
    """Expected seconds of a task: the measured mean of its (object, policy) when `measured` holds at least
    MIN_MEASURED rows of it ((object, policy) -> (mean seconds, rows)), else `prior_cost`."""
    m = (measured or {}).get((task.object, task.policy))
    if m is not None and m[1] >= MIN_MEASURED:
        return float(m[0])
    return prior_cost(task.object, task.policy)


def group_key(task: Task) -> tuple:
    """The scene a task runs in (what avlib.study.dispatch.run_task keeps in the worker between tasks)."""
    return (task.object, task.pose_index, round(float(task.yaw_deg), 6))


def pose_groups(tasks: Sequence[Task], measured: Mapping[tuple[str, str], tuple[float, int]] | None = None
                ) -> list[list[Task]]:
    """The tasks in pose groups (one per scene), costliest group first and the costliest task first within a
    group (module docstring); ties keep the given order. Every task appears exactly once."""
    groups: dict[tuple, list[tuple[float, int, Task]]] = {}
    for i, t in enumerate(tasks):
        groups.setdefault(group_key(t), []).append((task_cost(t, measured), i, t))
    ordered = sorted(groups.values(), key=lambda g: (-sum(c for c, _, _ in g), g[0][1]))
    return [[t for _, _, t in sorted(g, key=lambda x: (-x[0], x[1]))] for g in ordered]


def given_order(tasks: Sequence[Task]) -> list[list[Task]]:
    """The tasks in the given order, one per unit (no grouping: what the runner did before pose groups)."""
    return [[t] for t in tasks]
