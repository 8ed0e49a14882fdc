"""Milliseconds per depth image of the open3d renderer: the fast path (`Open3DRenderer.render`: analytic table,
rays cast only within one pixel of the mesh's projected convex hull) against casting every ray (`render_full`).

For each object at yaw 37 it renders 84 viewpoints (azimuth 0..330 step 30 x polar 0, 20, 40, 45, 60, 70, 85),
prints the median milliseconds of both paths and the largest depth difference between them (the fast path must
equal casting every ray to float32 rounding). `--save FILE.npz` keeps the fast images, so that a run on other
code (`PYTHONPATH=/path/to/checkout python benchmarks/render.py --against FILE.npz`) can check image by image that
a change leaves them bit-identical. The machine may be shared, so times are indicative.

`--convex` also times the renderer "convex" (a closed convex mesh, e.g. the prisms, hit by its face planes
instead of Embree) and prints its median ms, its speed against the fast path, the pixels where one of the two hits
and the other does not, and the largest and the 99.9th-percentile depth difference where both hit (for other
meshes it is the fast path: 0 everywhere).

Usage: python benchmarks/render.py [--objects 072-a_toy_airplane,003_cracker_box,...] [--save F] [--against F]
       [--convex]
"""
from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

DEFAULT = "072-a_toy_airplane,003_cracker_box,024_bowl,025_mug,035_power_drill,006_mustard_bottle,prism_10x8x4"


def main() -> None:
    from avlib.config import paper
    from avlib.geometry import Viewpoint, camera_pose
    from avlib.sim.objects import available_objects
    from avlib.sim.scene import Scene

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--objects", default=DEFAULT)
    ap.add_argument("--save", default=None)
    ap.add_argument("--against", default=None)
    ap.add_argument("--convex", action="store_true", help="also time and compare the renderer \"convex\"")
    a = ap.parse_args()
    cfg = paper()
    have = set(available_objects())
    images: dict[str, np.ndarray] = {}
    print(f"{'object':22s} {'fast ms':>8s} {'full ms':>8s} {'ratio':>6s} {'max |diff| m':>13s}"
          + (f" {'convex ms':>9s} {'ratio':>6s} {'hit/miss':>8s} {'max |diff|':>10s} {'99.9 %':>8s}" if a.convex
             else ""))
    for obj in (o.strip() for o in a.objects.split(",") if o.strip()):
        if obj not in have:
            print(f"{obj:22s} skipped (not available: set AVLIB_YCB_ROOT for YCB objects)")
            continue
        fast_ms, full_ms, diff = [], [], 0.0
        conv_ms, flips, devs = [], 0, [np.zeros(1)]
        with Scene(obj, yaw_deg=37.0, config=cfg) as s:
            r = s.renderer("open3d")
            rc = s.renderer("convex") if a.convex else None
            for az in range(0, 360, 30):
                for pol in (0, 20, 40, 45, 60, 70, 85):
                    T = camera_pose(Viewpoint(az, pol))
                    t0 = time.perf_counter()
                    fast = r.render(T)
                    t1 = time.perf_counter()
                    full = r.render_full(T)
                    t2 = time.perf_counter()
                    fast_ms.append(1000 * (t1 - t0))
                    full_ms.append(1000 * (t2 - t1))
                    if not np.array_equal(np.isfinite(fast), np.isfinite(full)):
                        diff = float("inf")
                    elif np.isfinite(fast).any():
                        diff = max(diff, float(np.nanmax(np.abs(fast - full))))
                    images[f"{obj}|{az}|{pol}"] = fast
                    if rc is not None:
                        t0 = time.perf_counter()
                        conv = rc.render(T)
                        conv_ms.append(1000 * (time.perf_counter() - t0))
                        flips += int((np.isfinite(conv) != np.isfinite(fast)).sum())
                        both = np.isfinite(conv) & np.isfinite(fast)
                        devs.append(np.abs(conv[both] - fast[both]))
        mf, mu = statistics.median(fast_ms), statistics.median(full_ms)
        line = f"{obj:22s} {mf:8.1f} {mu:8.1f} {mu / mf:6.2f} {diff:13.2e}"
        if rc is not None:
            mc, dev = statistics.median(conv_ms), np.concatenate(devs)
            line += f" {mc:9.2f} {mf / mc:6.2f} {flips:8d} {dev.max():10.2e} {np.quantile(dev, 0.999):8.1e}"
        print(line)
    if a.save:
        np.savez_compressed(a.save, **images)
    if a.against:
        old = np.load(a.against)
        common = [k for k in images if k in old.files]
        same = sum(np.array_equal(images[k], old[k], equal_nan=True) for k in common)
        print(f"bit-identical to {a.against} on {same} of {len(common)} images")


if __name__ == "__main__":
    main()
