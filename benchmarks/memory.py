"""Peak memory and wall time of one BFS episode with and without the view cache's depth images.

BFS on a hard pose renders every viewpoint it reaches; each view's 640 x 480 depth image is needed only until
its keep mask over the lattice exists. This runs the same BFS episode twice, each in a fresh process (so peak RSS
is the episode's own): `ViewCache(keep_depth=True)` (every depth image kept, the default) and
`keep_depth=False` (what the benchmark runner uses), checks that both give the same result, and prints peak RSS,
views rendered and wall time. Default: door_handle stable pose of pose number 1 (~1100 views). Prints, no
assertions (one run per mode: the episode is deterministic; the machine is shared, so times are indicative).

Usage: python benchmarks/memory.py [--object door_handle] [--pose-number 1]
"""
from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time


def child(object_id: str, pose_number: int, keep_depth: bool) -> None:
    from avlib.config import paper
    from avlib.episode.bfs import run_bfs_episode
    from avlib.episode.engine import ViewCache
    from avlib.sim.scene import Scene
    from avlib.study.tasks import pose_set

    ps = pose_set(object_id, max(pose_number + 1, 2))[pose_number]
    t0 = time.perf_counter()
    with Scene(object_id, yaw_deg=ps.yaw_deg, pose_index=ps.pose_index, config=paper()) as scene:
        cache = ViewCache(scene, scene.config, keep_depth=keep_depth)
        rec = run_bfs_episode(scene, cache=cache)
    wall = time.perf_counter() - t0
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # Linux: kilobytes
    print(json.dumps({"keep_depth": keep_depth, "success": rec.success, "steps": rec.steps,
                      "path": [[v.azimuth, v.polar] for v in rec.path], "views": rec.extra["bfs_views"],
                      "wall_s": round(wall, 1), "peak_rss_mb": round(peak_mb)}))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--object", default="door_handle")
    p.add_argument("--pose-number", type=int, default=1)
    p.add_argument("--child", choices=("keep", "drop"), help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.child:
        child(args.object, args.pose_number, args.child == "keep")
        return
    out = {}
    for mode in ("drop", "keep"):
        r = subprocess.run([sys.executable, __file__, "--object", args.object, "--pose-number", str(args.pose_number),
                            "--child", mode], capture_output=True, text=True, check=True)
        out[mode] = json.loads(r.stdout.strip().splitlines()[-1])
    same = {k: out["drop"][k] for k in ("success", "steps", "path")} == {k: out["keep"][k] for k in
                                                                          ("success", "steps", "path")}
    print(f"BFS on {args.object} pose number {args.pose_number}: {out['keep']['views']} views, "
          f"steps {out['keep']['steps']}, same result with and without depth images: {same}")
    for mode in ("keep", "drop"):
        o = out[mode]
        print(f"  keep_depth={o['keep_depth']!s:5}: peak RSS {o['peak_rss_mb']:6d} MB, wall {o['wall_s']:6.1f} s")
    print(f"  peak RSS ratio keep/drop: {out['keep']['peak_rss_mb'] / out['drop']['peak_rss_mb']:.2f}")


if __name__ == "__main__":
    main()
