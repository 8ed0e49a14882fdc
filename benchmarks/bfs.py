"""Wall time of the exact BFS per object (median and maximum over poses) and where it goes.

For each object and benchmark pose (avlib.study.tasks.pose_set, pose numbers 0..n-1) this runs one BFS episode
on a fresh scene and view cache (ViewCache(keep_depth=False), as the study does) and splits its wall time into
rendering (sim: ray casting), perception (observe: cloud, table plane, object voxels), grasp synthesis, and the
rest (keep masks, fusion of states, the search itself). Prints per object the median and maximum BFS seconds,
views and syntheses, and the shares of the four parts. Scene construction is not counted.

Before/after: `--json FILE` saves every pose's numbers; run the script again on other code or another order
(e.g. `python benchmarks/bfs.py --order directions --json before.json`, then `--json after.json --against
before.json`) and `--against` prints both side by side and checks that every pose gives the same steps (and
counts the poses whose returned path differs: the order within a level picks which optimal path). The machine
may be shared, so times are indicative (one run per pose: BFS is deterministic).

`--study DIR` instead reads a result folder (e.g. results/paper12) and prints BFS's seconds (the rows' policy_s,
measured inside the study with its workers) and view sets per object: median, maximum, sum, poses over 20 s.

Usage: python benchmarks/bfs.py [--objects 072-a_toy_airplane,035_power_drill,...] [--poses 5]
       [--order visibility|directions] [--first N] [--json FILE] [--against FILE]
       python benchmarks/bfs.py --study results/paper12
"""
from __future__ import annotations

import argparse
import json
import statistics
import time

DEFAULT_OBJECTS = "072-a_toy_airplane,035_power_drill,003_cracker_box,010_potted_meat_can"


def run_pose(object_id: str, n_poses: int, pose_number: int, order: str = "visibility") -> dict:
    from avlib.config import paper
    from avlib.episode.bfs import run_bfs_episode
    from avlib.episode.engine import ViewCache
    from avlib.grasp.synthesis import synthesize
    from avlib.sim.scene import Scene
    from avlib.study.tasks import pose_set

    ps = pose_set(object_id, n_poses)[pose_number]
    synth_s = [0.0]

    def timed(state):
        t0 = time.perf_counter()
        try:
            return synthesize(state)
        finally:
            synth_s[0] += time.perf_counter() - t0

    with Scene(object_id, yaw_deg=ps.yaw_deg, pose_index=ps.pose_index, config=paper()) as scene:
        cache = ViewCache(scene, scene.config, keep_depth=False)
        t0 = time.perf_counter()
        rec = run_bfs_episode(scene, cache=cache, synthesizer=timed, order=order)
        wall = time.perf_counter() - t0
    render = sum(cache.render_s.values())
    perceive = sum(v.time_s for v in cache.views.values())
    return {"object": object_id, "pose_number": pose_number, "yaw_deg": ps.yaw_deg, "wall_s": wall,
            "render_s": render, "perception_s": perceive, "synthesis_s": synth_s[0],
            "other_s": wall - render - perceive - synth_s[0], "steps": rec.steps, "success": rec.success,
            "order": order, "path": [list(v.key()) for v in rec.path], "views": rec.extra["bfs_views"],
            "evaluations": rec.extra["bfs_evaluations"]}


def summary(rows: list[dict]) -> dict[str, dict]:
    out = {}
    for obj in dict.fromkeys(r["object"] for r in rows):
        rs = [r for r in rows if r["object"] == obj]
        wall = [r["wall_s"] for r in rs]
        tot = sum(wall)
        out[obj] = {"n": len(rs), "median_s": statistics.median(wall), "max_s": max(wall),
                    "median_views": statistics.median(r["views"] for r in rs), "max_views": max(r["views"] for r in rs),
                    "max_evals": max(r["evaluations"] for r in rs),
                    **{k: sum(r[k] for r in rs) / tot for k in ("render_s", "perception_s", "synthesis_s", "other_s")}}
    return out


def study_report(folder: str) -> None:
    """BFS's per-pose seconds and view sets in a result folder, per object and over all."""
    from avlib.metrics.tables import search_time
    from avlib.study.store import load_results

    df = load_results(folder)
    b = df[df["policy"] == "bfs"].copy()
    b["s"] = search_time(b)
    print(f"BFS in {folder} ({len(b)} poses; seconds = the rows' policy_s):")
    print(f"{'object':22s} {'median':>7s} {'max':>7s} {'sum':>7s} {'>20 s':>5s} {'view sets':>9s}")
    for obj, g in list(b.groupby("object")) + [("all objects", b)]:
        print(f"{obj:22s} {g['s'].median():7.2f} {g['s'].max():7.2f} {g['s'].sum():7.0f} {int((g['s'] > 20).sum()):5d} "
              f"{int(g['bfs_evaluations'].sum()):9d}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--objects", default=DEFAULT_OBJECTS)
    p.add_argument("--poses", type=int, default=5, help="pose numbers 0..n-1 of the n-pose set of each object")
    p.add_argument("--order", default="visibility", choices=("visibility", "directions"),
                   help="BFS evaluation order within a level (avlib.episode.bfs)")
    p.add_argument("--first", type=int, help="run only pose numbers 0..N-1 of the --poses set")
    p.add_argument("--json", help="write every pose's numbers here")
    p.add_argument("--study", metavar="DIR", help="report BFS's times in a result folder instead of running")
    p.add_argument("--against", help="a --json file of another run: print both and compare steps and paths")
    args = p.parse_args()
    if args.study:
        study_report(args.study)
        return
    rows = []
    for obj in [o.strip() for o in args.objects.split(",") if o.strip()]:
        for k in range(min(args.poses, args.first or args.poses)):
            rows.append(run_pose(obj, args.poses, k, args.order))
            r = rows[-1]
            print(f"  {obj} pose {k} (yaw {r['yaw_deg']:.0f}): {r['wall_s']:.2f} s, steps {r['steps']}, "
                  f"{r['views']} views, {r['evaluations']} syntheses", flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh)
    now = summary(rows)
    print(f"BFS (order {args.order}) wall time per object (s), and its parts (share of the BFS seconds):")
    print(f"{'object':22s} {'n':>3s} {'median':>7s} {'max':>7s} {'views med/max':>13s} {'max syn':>7s} "
          f"{'render':>6s} {'percep':>6s} {'synth':>6s} {'other':>6s}")
    for obj, s in now.items():
        print(f"{obj:22s} {s['n']:3d} {s['median_s']:7.2f} {s['max_s']:7.2f} {s['median_views']:6.0f}/{s['max_views']:<6d} "
              f"{s['max_evals']:7d} {s['render_s']:6.0%} {s['perception_s']:6.0%} {s['synthesis_s']:6.0%} "
              f"{s['other_s']:6.0%}")
    if args.against:
        with open(args.against) as fh:
            before = json.load(fh)
        old = summary(before)
        print(f"before ({args.against}) -> now: median / max BFS seconds per object")
        for obj, s in now.items():
            if obj in old:
                o = old[obj]
                print(f"  {obj:22s} median {o['median_s']:6.2f} -> {s['median_s']:6.2f}   max {o['max_s']:6.2f} -> "
                      f"{s['max_s']:6.2f}")
        key = {(r["object"], r["pose_number"]): (r["steps"], r["path"]) for r in before}
        both = [(key[(r["object"], r["pose_number"])], (r["steps"], r["path"])) for r in rows
                if (r["object"], r["pose_number"]) in key]
        print(f"same steps on {sum(a[0] == b[0] for a, b in both)} of {len(both)} poses run by both "
              f"(same path on {sum(a == b for a, b in both)})")
        if both:
            ev = {(r["object"], r["pose_number"]): r["evaluations"] for r in before}
            ratio = statistics.median(r["evaluations"] / ev[(r["object"], r["pose_number"])] for r in rows
                                      if (r["object"], r["pose_number"]) in ev)
            print(f"median ratio of view sets evaluated (now / before): {ratio:.2f}")


if __name__ == "__main__":
    main()
