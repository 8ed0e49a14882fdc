"""Wall time, episodes per second by policy and peak memory per worker of a (sub-)study run by the runner.

Runs `run_benchmark` (the code behind `python -m avlib bench`) on objects x poses x policies into a fresh
folder, with an episode function that wraps avlib.study.dispatch.run_task and adds to each row the task's wall
time, the worker's pid and the worker's peak RSS so far (getrusage ru_maxrss, as benchmarks/memory.py measures
it). Prints the wall time of the run, episodes per second overall (per wall second) and per policy (per second
of its own tasks, one core), the tasks' seconds by object, and peak RSS per worker. The default is smoke-sized
(3 objects x 2 poses); `--full` is the paper's study (paper12 x 100 poses x the nine policies, about 20-40
minutes on 2 cores). The machine may be shared, so times are indicative.

`--schedule given` runs the tasks one at a time in grid order (no pose groups), for comparison with the
default pose groups, costliest first (avlib.study.schedule); rows are the same either way.

Usage: python benchmarks/study.py [--objects 025_mug,035_power_drill,072-a_toy_airplane] [--poses 2]
       [--policies random,...] [--workers 2] [--executor process] [--schedule cost] [--out DIR] [--full]
"""
from __future__ import annotations

import argparse
import inspect
import os
import resource
import shutil
import tempfile
import time
from pathlib import Path

ALL_POLICIES = "random,brick,bfs,heuristic2d,heuristic3d,infogain,pca_lda,pca_lr,dqn"


def measured_task(task, config=None) -> dict:
    """avlib.study.dispatch.run_task plus task_wall_s, worker_pid and worker_peak_rss_mb (Linux: ru_maxrss is KB)."""
    from avlib.study.dispatch import run_task

    t0 = time.perf_counter()
    row = run_task(task, config)
    row["task_wall_s"] = time.perf_counter() - t0
    row["worker_pid"] = os.getpid()
    row["worker_peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return row


def report(df, wall: float) -> None:
    import pandas as pd

    n = len(df)
    print(f"{n} episodes in {wall:.1f} s wall: {n / wall:.2f} episodes/s; errors {int((df.error != '').sum())}")
    busy = df["task_wall_s"].sum()
    print(f"task seconds {busy:.1f} (sum over workers); workers busy {busy / wall:.2f} cores on average")
    g = df.groupby("policy", sort=False)["task_wall_s"]
    by_policy = pd.DataFrame({"episodes": g.size(), "task_s": g.sum(), "median_s": g.median(), "max_s": g.max()})
    by_policy["episodes_per_s"] = by_policy["episodes"] / by_policy["task_s"]
    print("by policy (episodes per second of the policy's own tasks, one core):")
    print(by_policy.sort_values("task_s", ascending=False).round(3).to_string())
    print("task seconds by object:")
    print(df.groupby("object")["task_wall_s"].agg(["sum", "max"]).sort_values("sum", ascending=False).round(2)
          .to_string())
    rss = df.groupby("worker_pid")["worker_peak_rss_mb"].max()
    print("peak RSS per worker (MB): " + ", ".join(f"{int(v)}" for v in sorted(rss, reverse=True)))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--objects", default="025_mug,035_power_drill,072-a_toy_airplane")
    p.add_argument("--poses", type=int, default=2)
    p.add_argument("--policies", default=ALL_POLICIES)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--executor", default="process", choices=("serial", "process", "ray"))
    p.add_argument("--schedule", default="cost", choices=("cost", "given"))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", help="result folder (must not exist; default: a temporary folder, removed after)")
    p.add_argument("--full", action="store_true", help="the paper's study: paper12 x 100 poses x nine policies")
    args = p.parse_args()
    if args.full:
        args.objects, args.poses, args.policies = "paper12", 100, ALL_POLICIES

    from avlib.study.runner import run_benchmark
    from avlib.study.tasks import make_tasks

    tasks = make_tasks(args.objects, args.poses, args.policies, seed=args.seed)
    kw = {}
    if "schedule" in inspect.signature(run_benchmark).parameters:  # an older runner has no schedule
        kw["schedule"] = args.schedule
    elif args.schedule != "given":
        print("note: this runner has no schedule option (it runs the tasks in grid order)")
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="avlib-study-bench-")) / "out"
    if out.exists():
        raise SystemExit(f"{out} exists: the benchmark times a fresh run, pass a new --out folder")
    print(f"{len(tasks)} tasks ({args.objects} x {args.poses} poses x {args.policies}), {args.executor} x "
          f"{args.workers}, schedule {kw.get('schedule', 'given (runner default)')}")
    try:
        t0 = time.perf_counter()
        df = run_benchmark(tasks, out, executor=args.executor, workers=args.workers, episode_fn=measured_task,
                           progress=False, **kw)
        wall = time.perf_counter() - t0
        report(df, wall)
    finally:
        if not args.out:
            shutil.rmtree(out.parent, ignore_errors=True)
    if args.executor == "ray":
        import ray
        ray.shutdown()


if __name__ == "__main__":
    main()
