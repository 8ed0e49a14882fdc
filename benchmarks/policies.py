"""Median decision times of the step-wise policies, BFS time per pose, and an estimate of the whole paper
study's wall time (12 objects x 100 poses x 9 policies) with 2 workers. Prints medians; no assertions.

Usage: AVLIB_YCB_ROOT=../shared/ycb python benchmarks/policies.py [--objects a,b] [--poses N]
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from avlib.episode.bfs import run_bfs_episode
from avlib.episode.engine import ViewCache, run_episode
from avlib.policies import make_policy
from avlib.sim.objects import PAPER12, ycb_ids
from avlib.sim.scene import Scene
from avlib.study.tasks import pose_set

STEPWISE = ("random", "brick", "heuristic2d", "heuristic3d", "infogain")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--objects", default=None)
    p.add_argument("--poses", type=int, default=2)
    args = p.parse_args()
    if args.objects:
        objs = args.objects.split(",")
    elif ycb_ids():
        objs = ["003_cracker_box", "025_mug", "035_power_drill"]
    else:
        print("no YCB root: using procedural objects")
        objs = ["prism_10x8x4", "door_handle", "lego_l_assembly"]
    decision: dict[str, list[float]] = {k: [] for k in STEPWISE}
    episode_s: dict[str, list[float]] = {k: [] for k in STEPWISE + ("bfs",)}
    bfs_evals = []
    for obj in objs:
        for ps in pose_set(obj, args.poses):
            with Scene(obj, yaw_deg=ps.yaw_deg, pose_index=ps.pose_index) as scene:
                cache = ViewCache(scene)
                t0 = time.perf_counter()
                rec = run_bfs_episode(scene, cache=cache)
                episode_s["bfs"].append(time.perf_counter() - t0)
                bfs_evals.append(rec.extra["bfs_evaluations"])
                print(f"{obj:20s} yaw {ps.yaw_deg:5.0f}  bfs: {rec.steps if rec.success else 'fail'} "
                      f"({episode_s['bfs'][-1]:.1f} s, {rec.extra['bfs_evaluations']} syntheses)")
                for name in STEPWISE:
                    pol = make_policy(name)
                    t0 = time.perf_counter()
                    r = run_episode(scene, pol, seed=1, cache=ViewCache(scene))
                    episode_s[name].append(time.perf_counter() - t0)
                    decision[name] += r.timings["policy_s"]
    print("\nmedian decision time per step (ms):")
    for name, ts in decision.items():
        print(f"  {name:12s} {np.median(ts) * 1e3 if ts else float('nan'):8.1f}  (n={len(ts)})")
    print("median wall time per episode (s), views rendered fresh:")
    for name, ts in episode_s.items():
        print(f"  {name:12s} {np.median(ts):8.2f}")
    print(f"BFS: median {np.median(episode_s['bfs']):.1f} s per pose, median {np.median(bfs_evals):.0f} syntheses")
    # whole study: 12 objects x 100 poses; per pose all policies share the rendered views in the runner, so
    # the sum of per-episode medians (views rendered fresh) is an upper bound
    per_pose = sum(np.median(ts) for ts in episode_s.values())
    per_pose_9 = per_pose + 3 * np.median(episode_s["heuristic3d"])  # pca_lda, pca_lr, dqn ~ a cheap policy
    est_h = len(PAPER12) * 100 * per_pose_9 / 2 / 3600
    print(f"estimated paper study (12 x 100 x 9 policies, 2 workers): {est_h:.1f} h "
          f"({per_pose_9:.1f} s of episodes per pose)")


if __name__ == "__main__":
    main()
