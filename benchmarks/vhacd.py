"""How far the physics trial's collision shapes stick out of the true meshes, per V-HACD voxel resolution.

The trial (avlib.sim.trial) collides YCB objects through a V-HACD convex decomposition (avlib.sim.hand). A
convex part fills the concavities it spans, so a finger can be blocked on approach by a part surface that lies
outside the true mesh, a grasp that fits the object failing for the trial's geometry alone. For each object
and resolution this decomposes the mesh (into a scratch folder, not the cache), samples 20 000 points over the
parts' surfaces and prints the time, the number of parts and the 99th percentile and maximum distance of those
points outside the true mesh (`avlib.sim.hand.collision_outside`), then the medians over the objects.

Measured (21 objects, 2 workers, 2 min 37 s; docs/choices.md C28): at 1e5 voxels (the old setting) the median
object's parts reach 6.7 mm outside its mesh (99th percentile 5.2 mm), the worst 23.0 mm (the toy airplane); the
spray bottle 022's 17.3 mm (14.5 mm) blocked its grasps on approach. At 1e6 (pybullet.vhacd's default, now ours) 5.0 mm
(3.3 mm), the worst 13.2 mm, the bottle 11.4 mm (6.6 mm), and the bottle's grasps hold (grasp_presets.py).

Usage: AVLIB_YCB_ROOT=../shared/ycb python benchmarks/vhacd.py [--objects a,b] [--resolutions 100000,1000000]
       [--workers 2]
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import statistics  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402


def _one(job: tuple[str, int, str]) -> dict:
    obj, res, scratch = job
    import numpy as np

    from avlib.sim import hand
    from avlib.sim.objects import get_object

    os.environ["AVLIB_ASSETS"] = os.path.join(scratch, str(res))  # the decomposition goes here, not the cache
    spec = get_object(obj)
    t0 = time.perf_counter()
    path = hand.vhacd_decomposition(spec, params={**hand.VHACD_PARAMS, "resolution": res}, force=True)
    secs = time.perf_counter() - t0
    d = hand.collision_outside(spec, [path]) * 1000
    return {"object": obj, "resolution": res, "seconds": secs, "parts": len(hand.obj_parts(path)),
            "p99_mm": float(np.percentile(d, 99)), "max_mm": float(d.max())}


def main() -> None:
    from avlib.sim.objects import ycb_ids

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--objects", default="", help="comma-separated ids (default: every object of the YCB root)")
    p.add_argument("--resolutions", default="100000,1000000")
    p.add_argument("--workers", type=int, default=2)
    a = p.parse_args()
    objs = [o.strip() for o in a.objects.split(",") if o.strip()] or ycb_ids()
    if not objs:
        raise SystemExit("no objects: set AVLIB_YCB_ROOT=../shared/ycb or pass --objects")
    res = [int(r) for r in a.resolutions.split(",")]
    with tempfile.TemporaryDirectory() as scratch, ProcessPoolExecutor(max(1, a.workers)) as ex:
        rows = list(ex.map(_one, [(o, r, scratch) for o in objs for r in res]))
    print(f"{'object':28s} {'voxels':>8s} {'s':>6s} {'parts':>5s} {'p99 mm':>7s} {'max mm':>7s}")
    for r in rows:
        print(f"{r['object']:28s} {r['resolution']:8d} {r['seconds']:6.1f} {r['parts']:5d} {r['p99_mm']:7.1f} "
              f"{r['max_mm']:7.1f}")
    for v in res:
        rs = [r for r in rows if r["resolution"] == v]
        print(f"resolution {v}: median over {len(rs)} objects: {statistics.median(r['seconds'] for r in rs):.1f} s, "
              f"{statistics.median(r['parts'] for r in rs):.0f} parts, outside p99 "
              f"{statistics.median(r['p99_mm'] for r in rs):.1f} mm, max {statistics.median(r['max_mm'] for r in rs):.1f} mm "
              f"(worst max {max(r['max_mm'] for r in rs):.1f} mm, {max(rs, key=lambda r: r['max_mm'])['object']})")


if __name__ == "__main__":
    main()
