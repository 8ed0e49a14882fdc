"""Decision time of the learned policies (pca_lda, pca_lr and, if results/models/dqn/dqn.pt exists, dqn) on real
states, and optionally a small evaluation of pca_lda / pca_lr / random / brick. Prints numbers; no assertions.

Decision time = one `policy.choose(state, path)` call built with avlib.policies.make_policy (HAF vector + model
prediction), median over ~200 states collected from random-policy episodes on the training prisms. Target:
<= 5 ms per decision.

Usage:
  python benchmarks/learned.py [--states 200]
  python benchmarks/learned.py --evaluate [--train-poses 10] [--ycb-poses 10] [--workers 2] [--out DIR]
      runs the benchmark episodes (avlib.study, resumable) of prism_10x8x4 + prism_20x6x5 (train-poses each)
      and, if AVLIB_YCB_ROOT is usable, 003_cracker_box, 025_mug, 035_power_drill (ycb-poses each), then prints
      average steps (failures = 6).
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from avlib.episode.engine import ViewCache, run_episode
from avlib.learning.selfsup import TRAIN_PRISMS
from avlib.policies import PolicyError, make_policy
from avlib.sim.objects import REPO_ROOT
from avlib.sim.scene import Scene
from avlib.study.tasks import pose_set

YCB3 = ("003_cracker_box", "025_mug", "035_power_drill")
EVAL_POLICIES = ("pca_lda", "pca_lr", "random", "brick")


def collect_states(n: int = 200, seed: int = 0) -> list[tuple]:
    """(state, path) pairs from random-policy episodes on the training prisms (benchmark poses)."""
    out: list[tuple] = []
    poses = [ps for o in TRAIN_PRISMS for ps in pose_set(o, 40, seed)]
    for k, ps in enumerate(poses):
        with Scene(ps.object, yaw_deg=ps.yaw_deg, pose_index=ps.pose_index) as scene:
            rec = run_episode(scene, make_policy("random"), seed=seed + k, cache=ViewCache(scene))
        out += [(st, rec.path[:i + 1]) for i, st in enumerate(rec.states) if len(st.object_points)]
        if len(out) >= n:
            break
    return out[:n]


def decision_times(states: list[tuple], names) -> dict[str, np.ndarray]:
    res = {}
    for name in names:
        try:
            pol = make_policy(name)
        except PolicyError as e:
            print(f"  {name}: skipped ({e})")
            continue
        pol.reset(0)
        pol.choose(*states[0])  # warm-up (imports, first-call overheads)
        ts = []
        for st, path in states:
            t0 = time.perf_counter()
            d = pol.choose(st, path)
            ts.append(time.perf_counter() - t0)
            assert 0 <= int(d) < 8
        res[name] = np.asarray(ts)
    return res


def evaluate(out: Path, train_poses: int, ycb_poses: int, workers: int) -> None:
    import pandas as pd

    from avlib.metrics.tables import average_steps
    from avlib.sim.objects import ycb_ids
    from avlib.study.runner import run_benchmark
    from avlib.study.store import load_results
    from avlib.study.tasks import make_tasks

    groups = {"train": list(TRAIN_PRISMS)}
    ycb = [o for o in YCB3 if o in ycb_ids()]
    if ycb and ycb_poses > 0:
        groups["ycb"] = ycb
    else:
        print("YCB objects not available (set AVLIB_YCB_ROOT): training objects only")
    frames = []
    for g, objs in groups.items():
        n = train_poses if g == "train" else ycb_poses
        tasks = make_tasks(objs, n, EVAL_POLICIES, seed=0)
        ex = "serial" if workers == 1 else "process"
        t0 = time.perf_counter()
        run_benchmark(tasks, out / g, executor=ex, workers=workers, progress=False)
        print(f"{g}: {len(tasks)} episodes in {time.perf_counter() - t0:.0f} s")
        df = load_results(out / g)
        frames.append(df[df["policy"].isin(EVAL_POLICIES) & df["object"].isin(objs)].assign(group=g))
    df = pd.concat(frames, ignore_index=True)
    err = df["error"].fillna("").astype(str) != ""
    if err.any():
        print(f"{int(err.sum())} episode(s) raised: {df.loc[err, 'error'].iloc[0]}")
    pd.set_option("display.width", 160)
    print("\naverage steps (failures = 6) per group and policy:")
    print(average_steps(df, by=("group", "policy")).to_string(index=False))
    print("\nper object:")
    print(average_steps(df, by=("object", "policy")).pivot(index="object", columns="policy",
                                                              values="average_steps").round(2).to_string())


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--states", type=int, default=200)
    p.add_argument("--evaluate", action="store_true")
    p.add_argument("--train-poses", type=int, default=10, help="benchmark poses per training prism")
    p.add_argument("--ycb-poses", type=int, default=10)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", default="/tmp/avlib_ssl_eval", help="episode store (resumable)")
    args = p.parse_args()
    if args.evaluate:
        evaluate(Path(args.out), args.train_poses, args.ycb_poses, args.workers)
        return
    names = ["pca_lda", "pca_lr"]
    if (REPO_ROOT / "results" / "models" / "dqn" / "dqn.pt").is_file():
        names.append("dqn")
    t0 = time.perf_counter()
    states = collect_states(args.states)
    print(f"{len(states)} real states collected in {time.perf_counter() - t0:.0f} s")
    print("median decision time per choose() (ms), target <= 5:")
    for name, ts in decision_times(states, names).items():
        print(f"  {name:8s} median {np.median(ts) * 1e3:6.3f}  p95 {np.percentile(ts, 95) * 1e3:6.3f}  "
              f"(n={len(ts)})")


if __name__ == "__main__":
    main()
