"""Does the self-supervised generator slow down over a long run in one process?

Runs one warm-up pose, then `--probe` poses (pose numbers 0..k-1 of each training prism, each on a fresh scene, the
memoised compass moves cleared), then `--filler` poses of the paper-size set (pose numbers from 100 on, in pose
groups with scene sharing, as a worker of the full run does), then the same probe poses again, each on a fresh
scene, all in one process on one core. Prints the probe poses' seconds before and after (their sum and the ratio),
the filler's seconds per pose and the process's peak memory, and checks that each probe pose gives the same rows
both times. A ratio near 1 means a worker does not get slower as it works through poses; a long full run's time per
pose then follows from the one-core samples of benchmarks/ssl_generator.py.

Usage: python benchmarks/ssl_drift.py [--probe 3] [--filler 40]
"""
from __future__ import annotations

import argparse
import resource
import statistics
import time


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--probe", type=int, default=3, help="probe pose numbers 0..k-1 per prism (default 3)")
    ap.add_argument("--filler", type=int, default=40, help="poses run between the two probe passes (default 40)")
    a = ap.parse_args()
    if a.probe < 1 or a.filler < 0:
        raise SystemExit("need --probe >= 1 and --filler >= 0")
    from tqdm import tqdm

    from avlib import geometry
    from avlib.learning.selfsup import generate_task, make_ssl_tasks
    from avlib.study.dispatch import drop_pose_scene
    from avlib.study.presets import TRAIN_PRISMS
    from avlib.study.schedule import pose_groups

    probe = make_ssl_tasks(n_poses=a.probe)
    n_filler_poses = -(-a.filler // len(TRAIN_PRISMS))
    filler = [t for t in make_ssl_tasks(n_poses=100 + n_filler_poses) if t.pose_number >= 100][:a.filler]
    filler = [t for g in pose_groups(filler) for t in g]

    def alone(tasks: list, desc: str) -> list[tuple[float, list]]:
        geometry._move.cache_clear()  # both passes start without the memoised moves of earlier poses
        out = []
        for t in tqdm(tasks, desc=desc, unit="pose"):
            drop_pose_scene()
            t0 = time.perf_counter()
            res = generate_task(t)
            out.append((time.perf_counter() - t0, [(r["home_node"], r["label"], r["steps"], r["path_dirs"],
                                                    r["quality"], r["state"]) for r in res["rows"]]))
        drop_pose_scene()
        return out

    alone(make_ssl_tasks(n_poses=100 + n_filler_poses + 1)[-1:], "warm-up")  # imports and first-call costs
    before = alone(probe, "probe (before)")
    t0 = time.perf_counter()
    for t in tqdm(filler, desc="filler", unit="pose"):
        generate_task(t)
    filler_s = time.perf_counter() - t0
    after = alone(probe, "probe (after)")
    tb, ta = [x[0] for x in before], [x[0] for x in after]
    same = sum(b[1] == x[1] for b, x in zip(before, after))
    print(f"probe poses: {len(probe)}; before {sum(tb):.1f} s in all (median {statistics.median(tb):.2f}), after "
          f"{sum(ta):.1f} s (median {statistics.median(ta):.2f}): after / before = {sum(ta) / sum(tb):.3f}")
    print(f"same rows before and after on {same} of {len(probe)} probe poses")
    if filler:
        print(f"filler: {len(filler)} poses, {filler_s:.1f} s ({filler_s / len(filler):.2f} s per pose)")
    print(f"peak memory (max RSS) {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")


if __name__ == "__main__":
    main()
