"""Median time of the table plane's least-squares refit on real views: `avlib.perception.cloud.fit_plane` (centred
normal equations, compiled) against numpy's lstsq (LAPACK, an SVD solve), on the inliers that the refits of
`fit_table_plane` see when the 17 views of benchmarks/perception.py are observed for the paper's two training
prisms (two refits per view). Prints both medians, their ratio and the largest difference of the coefficients.
No assertions (machines are shared and noisy).

Usage: python benchmarks/table_plane.py [--objects prism_10x8x4,prism_20x6x5] [--repeats N]
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from perception import views  # noqa: E402

import avlib.perception.cloud as cloud  # noqa: E402
from avlib.perception.capture import capture  # noqa: E402
from avlib.sim.scene import Scene  # noqa: E402


def inlier_sets(objects: list[str]) -> list[np.ndarray]:
    """The point sets (n,3, world, m) that fit_table_plane's refits receive on the views of every object."""
    seen: list[np.ndarray] = []
    fit = cloud.fit_plane

    def record(pts):
        seen.append(np.array(pts))
        return fit(pts)

    cloud.fit_plane = record
    try:
        for obj in objects:
            with Scene(obj, yaw_deg=30.0) as scene:
                capture(scene, views())
    finally:
        cloud.fit_plane = fit
    return seen


def median_ms(fn, sets: list[np.ndarray], repeats: int) -> float:
    times = []
    for pts in sets:
        t0 = time.perf_counter()
        for _ in range(repeats):
            fn(pts)
        times.append((time.perf_counter() - t0) / repeats)
    return float(np.median(times)) * 1e3


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--objects", default="prism_10x8x4,prism_20x6x5")
    p.add_argument("--repeats", type=int, default=20)
    args = p.parse_args()
    sets = inlier_sets(args.objects.split(","))
    cloud.fit_plane(sets[0])  # compile
    sizes = [len(s) for s in sets]
    diff = max(float(np.abs(np.subtract(cloud.fit_plane(s), cloud._fit_plane_lstsq(s))).max()) for s in sets)
    t_new = median_ms(cloud.fit_plane, sets, args.repeats)
    t_old = median_ms(cloud._fit_plane_lstsq, sets, args.repeats)
    print(f"{len(sets)} refits ({min(sizes)}-{max(sizes)} inliers, median {int(np.median(sizes))}), "
          f"{args.repeats} repeats each")
    print(f"median per refit: lstsq {t_old:.3f} ms, fit_plane {t_new:.3f} ms ({t_old / t_new:.1f}x); "
          f"largest coefficient difference {diff:.1e}")


if __name__ == "__main__":
    main()
