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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--probe", type=int, default=3, help="probe pose numbers 0..k-1 per prism (default 3)")
    ap.add_argument("--filler", type=int, default=40, help="poses run between the two probe passes (default 40)")
    a = ap.parse_args()
    if a.probe < 1 or a.filler < 0:
        raise SystemExit("need --probe >= 1 and --filler >= 0")
    from ssl_generator import run  # the sibling benchmark (this script's folder is on the path)

    from avlib import geometry
    from avlib.learning.selfsup import make_ssl_tasks
    from avlib.study.dispatch import drop_pose_scene
    from avlib.study.presets import TRAIN_PRISMS
    from avlib.study.schedule import pose_groups

    probe = make_ssl_tasks(n_poses=a.probe)
    n_filler_poses = -(-a.filler // len(TRAIN_PRISMS))
    filler = [t for t in make_ssl_tasks(n_poses=100 + n_filler_poses) if t.pose_number >= 100][:a.filler]
    filler = [t for g in pose_groups(filler) for t in g]

    def alone(tasks: list, desc: str) -> list[dict]:
        geometry._move.cache_clear()  # both passes start without the memoised moves of earlier poses
        out = run(tasks, alone=True, desc=desc)
        drop_pose_scene()  # the next pass starts on a fresh scene too
        return out

    alone(make_ssl_tasks(n_poses=100 + n_filler_poses + 1)[-1:], "warm-up")  # imports and first-call costs
    before = alone(probe, "probe (before)")
    filler_s = sum(r["wall_s"] for r in run(filler, desc="filler"))  # with scene sharing, as a worker runs them
    drop_pose_scene()
    after = alone(probe, "probe (after)")
    tb, ta = [x["wall_s"] for x in before], [x["wall_s"] for x in after]
    same = sum(b["rows"] == x["rows"] for b, x in zip(before, after))
    print(f"probe poses: {len(probe)}; before {sum(tb):.1f} s in all (median {statistics.median(tb):.2f}), after "
          f"{sum(ta):.1f} s (median {statistics.median(ta):.2f}): after / before = {sum(ta) / sum(tb):.3f}")
    print(f"same rows before and after on {same} of {len(probe)} probe poses")
    if filler:
        print(f"filler: {len(filler)} poses, {filler_s:.1f} s ({filler_s / len(filler):.2f} s per pose)")
    print(f"peak memory (max RSS) {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")


if __name__ == "__main__":
    main()
