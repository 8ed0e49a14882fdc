"""Median per-view time of the perception pipeline (render + cloud + segmentation + fusion + unexplored update)
for three YCB objects with each renderer. Prints medians; no assertions (machines are shared and noisy).

Usage: AVLIB_YCB_ROOT=../shared/ycb python benchmarks/perception.py [--objects a,b,c] [--repeats N]
"""
from __future__ import annotations

import argparse

import numpy as np

from avlib.geometry import Viewpoint, move
from avlib.perception.capture import capture
from avlib.sim.objects import ycb_ids
from avlib.sim.scene import Scene


def views() -> list[Viewpoint]:
    start = Viewpoint(180.0, 180.0 / 7.0)
    return [start] + [move(start, d) for d in range(8)] + [Viewpoint(a, 45.0) for a in range(0, 360, 45)]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--objects", default=None)
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args()
    ycb = ycb_ids()
    if args.objects:
        objs = args.objects.split(",")
    elif ycb:
        objs = [o for o in ("003_cracker_box", "025_mug", "035_power_drill") if o in ycb]
    else:
        print("no YCB root (AVLIB_YCB_ROOT): timing procedural objects instead")
        objs = ["prism_10x8x4", "door_handle", "lego_l_assembly"]
    vps = views()
    print(f"{len(vps)} views per object (start, its 8 neighbours, ring at polar 45), 640x480, 1 thread")
    summary = {}
    for renderer in ("open3d", "pybullet"):
        for obj in objs:
            with Scene(obj, yaw_deg=30.0) as scene:
                capture(scene, vps[:2], renderer=renderer)  # warm-up: BVH build, caches
                times, renders, obs = [], [], []
                for _ in range(args.repeats):
                    cap = capture(scene, vps, renderer=renderer)
                    times += cap.view_times_s[1:]  # the first view also builds the lattice: reported apart
                    renders += cap.render_s[1:]
                    obs += [v.time_s for v in cap.views[1:]]
                first = cap.view_times_s[0]
            med = float(np.median(times))
            summary.setdefault(renderer, []).append(med)
            print(f"{renderer:8s} {obj:22s} per view median {med * 1e3:6.1f} ms  (render {np.median(renders) * 1e3:5.1f}"
                  f", cloud+segmentation {np.median(obs) * 1e3:5.1f}, fusion+update "
                  f"{(med - np.median(renders) - np.median(obs)) * 1e3:5.1f}; first view incl. lattice "
                  f"{first * 1e3:6.1f} ms)")
    for renderer, meds in summary.items():
        print(f"median over objects, {renderer}: {np.median(meds) * 1e3:.1f} ms per view")
    if len(summary) == 2:
        print(f"ratio pybullet/open3d: {np.median(summary['pybullet']) / np.median(summary['open3d']):.1f}x")


if __name__ == "__main__":
    main()
