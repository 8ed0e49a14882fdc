"""Median grasp-synthesis time (avlib.grasp.synthesize) on fused YCB states; falls back to procedural objects
without a YCB root. One thread everywhere (as the benchmark workers run). Prints medians; no assertions.

States: per object (yaw 30 deg) four view sets, fused: the start view alone; start + NE; start + NE + E;
and views all around (the start view, a ring at polar 45 deg every 45 deg, the top). Rendering and fusion are
not timed. Each state is synthesised `--repeats` times; its time is the median of those.

`--funnel`: instead of timing, the grasp funnel (issue 12) over every available object (or --objects) at yaws
0, 90, 180, 270 from views all around (the start view, 8 views at polar 45, 8 at polar 70 and the top): per
state the counts after each stage (object points -> height/curvature filter -> contact patch -> antipodal pairs
+ thin candidates -> with a gripper frame -> past the axis-check boxes -> past the gripper model) and the stage
that removed the last candidate when there is no grasp (avlib.grasp.synthesis.FUNNEL_STAGES), then how often
each stage ends the funnel per object.

`--normals`: per object (yaw 30, views all around) the median angle between the estimated normals of the fused
cloud (k = 10 as synthesis uses, and k = 20) and the true mesh normals at the nearest surface points (all points,
and the points the curvature filter keeps), the cloud's median distance to the surface, and the chosen grasp's
reported quality against its quality with the true normals.

`--quality`: per object (4 yaws x 2 view sets, start + NE and a ring at polar 45) the chosen grasp's reported
quality against its quality with the true mesh normals, for the paper's synthesiser and with the one-sided
neighbourhood test (GraspConfig.max_neighbour_offset 3 and 2 mm): the median and largest gap and how many exceed
10 deg. Measured (all objects, 3 min): 4 of 72 grasps above 10 deg with the paper's synthesiser (mustard 18.9 at
the shoulder, bowl, mug x 2), 4 of 71 with 3 mm (the mustard's gone, 003 12.2 new), 7 of 70 with 2 mm.

`--truth`: per object, yaw (0, 90, 180, 270) and view set (start; start + NE; start + a ring at polar 45; views all
around), the chosen grasp's boxes (fingers, palm, camera, the two axis-check boxes) against 20 000 samples of the
true mesh: samples deeper inside a box than a voxel's half diagonal (6.5 mm) are violations; prints each and the
count. `--allowance N` sets the points a finger box may hold (the paper's 5). Measured over all 21 shared objects (336
states; 022_windex_bottle lying down, its first pose that settles): 0 of 129 grasps cut the true surface; with
--allowance 0, 0 of 123 (docs/choices.md C26).

Usage: AVLIB_YCB_ROOT=../shared/ycb python benchmarks/grasp.py [--objects a,b|paper12|all] [--repeats N] [--stages]
       [--funnel | --normals | --truth [--allowance N] | --quality]
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from avlib.geometry import Viewpoint, move
from avlib.grasp import truth
from avlib.grasp.synthesis import GraspConfig, synthesize
from avlib.perception.capture import capture
from avlib.sim.objects import PAPER12, ycb_ids
from avlib.sim.scene import Scene, SettleError

START = Viewpoint(180.0, 180.0 / 7.0)
DEFAULT_YCB = ["003_cracker_box", "006_mustard_bottle", "010_potted_meat_can", "025_mug", "035_power_drill",
               "055_baseball"]
PROCEDURAL = ["prism_6x6x6", "prism_10x8x4", "prism_20x6x5"]
STAGES = ("t_normals", "t_patch", "t_pairs", "t_sort", "t_collision")


def view_sets() -> dict[str, list[Viewpoint]]:
    ne = move(START, "NE")
    return {"start": [START], "start+NE": [START, ne], "start+NE+E": [START, ne, move(ne, "E")],
            "all-around": [START] + [Viewpoint(a, 45.0) for a in range(0, 360, 45)] + [Viewpoint(0.0, 0.0)]}


def open_scene(obj: str, yaw: float) -> Scene | None:
    """The scene in the first listed pose that settles (a novel object's scanned pose may fall over: the next
    ones are its resting poses, avlib.sim.objects.novel_poses), or None after saying why."""
    from avlib.sim.scene import first_settled_scene

    try:
        return first_settled_scene(obj, yaw)
    except SettleError as exc:
        print(f"  {obj} yaw {yaw:.0f}: {exc}")
        return None


def all_around() -> list[Viewpoint]:
    """The start view, 8 views at polar 45, 8 at polar 70 and the top: the object is fully seen."""
    return ([START] + [Viewpoint(a, 45.0) for a in range(0, 360, 45)] + [Viewpoint(a, 70.0) for a in range(0, 360, 45)]
            + [Viewpoint(0.0, 0.0)])


def truth_view_sets() -> dict[str, list[Viewpoint]]:
    """The view sets of --truth (and, without the first and last, --quality): start only; start + NE; start + a
    ring at polar 45; views all around."""
    return {"start": [START], "start+NE": [START, move(START, "NE")],
            "ring45": [START] + [Viewpoint(a, 45.0) for a in range(0, 360, 45)], "all-around": all_around()}


def funnel(objects: list[str], yaws=(0.0, 90.0, 180.0, 270.0)) -> None:
    """Print the grasp funnel of every (object, yaw) from views all around (module docstring)."""
    from collections import Counter

    from avlib.grasp.synthesis import FUNNEL_STAGES

    cols = ("n_points", "n_curvature_height_ok", "n_usable", "n_candidates", "n_frame_ok")
    print(f"{'object':26s} {'yaw':>4s} {'points':>6s} {'h/curv':>6s} {'patch':>6s} {'cands':>6s} {'frame':>6s} "
          f"{'axis-':>6s} {'grip-':>6s} {'stage':>14s}")
    ends: dict[str, Counter] = {}
    for obj in objects:
        for yaw in yaws:
            scene = open_scene(obj, yaw)
            if scene is None:
                ends.setdefault(obj, Counter())["no scene"] += 1
                continue
            with scene:
                state = capture(scene, all_around()).state
            info: dict = {}
            synthesize(state, GraspConfig(), info=info)
            ends.setdefault(obj, Counter())[info["stage"]] += 1
            print(f"{obj:26s} {yaw:4.0f} " + " ".join(f"{info[c]:6d}" for c in cols)
                  + f" {info['n_axis_blocked']:6d} {info['n_gripper_blocked']:6d} {info['stage']:>14s}")
    print("\nwhere the funnel ends, per object (chosen = a grasp):")
    for obj, c in ends.items():
        print(f"  {obj:26s} " + ", ".join(f"{s} {c[s]}" for s in ("chosen",) + FUNNEL_STAGES + ("no scene",) if c[s]))
    total = sum(ends.values(), Counter())
    print(f"  {'all':26s} " + ", ".join(f"{s} {total[s]}" for s in ("chosen",) + FUNNEL_STAGES + ("no scene",)
                                        if total[s]))


def true_normals(scene: Scene, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(unit face normals, distances) of the true mesh (world frame) at the surface points nearest `points`."""
    return truth.true_normals(scene.mesh.vertices, scene.mesh.faces, scene.object_pose, points)


def true_quality(scene: Scene, contacts: np.ndarray) -> float:
    """180 - (A + B) with the true mesh normals at the two contacts (deg, sign ignored as in synthesis)."""
    return truth.true_quality(scene.mesh.vertices, scene.mesh.faces, scene.object_pose, contacts)


def normals_report(objects: list[str], ks=(10, 20), yaw: float = 30.0) -> None:
    """Per object, from views all around: the median angle (deg, sign ignored) between the estimated normals of
    the fused cloud (k nearest neighbours, as synthesis computes them) and the true mesh normals at the nearest
    surface points, the median distance of the cloud to the surface, and the chosen grasp's reported quality
    against its quality with the true normals."""
    from avlib.perception.normals import normals_and_curvature

    print(f"{'object':26s} {'points':>6s} {'dist mm':>7s} " + " ".join(f"{'k=' + str(k) + ' deg':>9s}" for k in ks)
          + f" {'curv<=2m':>8s} {'GQ rep':>7s} {'GQ true':>7s}")
    for obj in objects:
        scene = open_scene(obj, yaw)
        if scene is None:
            continue
        with scene:
            state = capture(scene, all_around()).state
            P = state.object_points
            nt, dist = true_normals(scene, P)
            angles = []
            for k in ks:
                ne, curv = normals_and_curvature(P, k)
                ang = np.degrees(np.arccos(np.clip(np.abs(np.einsum("ij,ij->i", ne, nt)), 0, 1)))
                angles.append(float(np.median(ang)))
                if k == 10:
                    flat = curv <= 2 * curv.mean()  # the points the contact filter keeps
                    ang_flat = float(np.median(ang[flat]))
            g = synthesize(state, GraspConfig())
            rep, tru = (g.quality, true_quality(scene, g.contacts)) if g is not None else (float("nan"),) * 2
        print(f"{obj:26s} {len(P):6d} {1e3 * float(np.median(dist)):7.2f} " + " ".join(f"{a:9.1f}" for a in angles)
              + f" {ang_flat:8.1f} {rep:7.1f} {tru:7.1f}")


def quality_report(objects: list[str], offsets=(None, 0.003, 0.002)) -> None:
    """Reported vs true antipodal quality (deg) of the chosen grasp, per object over 4 yaws (0, 22, 45, 66, inside
    the object's yaw range) x 2 view sets (start + NE; a ring at polar 45 + start), for the paper's synthesiser
    and with GraspConfig.max_neighbour_offset (m): grasps found, median and largest gap (reported - true) and
    how many gaps exceed 10 deg."""
    from avlib.sim.objects import get_object

    sets = {k: v for k, v in truth_view_sets().items() if k in ("start+NE", "ring45")}
    cfgs = {off: GraspConfig(max_neighbour_offset=off) for off in offsets}
    label = {off: "paper" if off is None else f"offset<={1e3 * off:.0f}mm" for off in offsets}
    print(f"{'object':26s} {'setting':13s} {'grasps':>6s} {'med gap':>7s} {'max gap':>7s} {'>10 deg':>7s}")
    tot = {off: [0, 0, 0] for off in offsets}
    for obj in objects:
        hi = get_object(obj).poses[0].yaw_max
        gaps = {off: [] for off in offsets}
        n_states = 0
        for yaw in (0.0, 22.0, 45.0, 66.0):
            if yaw > hi:
                continue
            scene = open_scene(obj, yaw)
            if scene is None:
                continue
            with scene:
                for views in sets.values():
                    st = capture(scene, views).state
                    n_states += 1
                    for off, cfg in cfgs.items():
                        g = synthesize(st, cfg)
                        if g is not None:
                            gaps[off].append(g.quality - true_quality(scene, g.contacts))
        for off in offsets:
            a = np.asarray(gaps[off])
            tot[off][0] += len(a)
            tot[off][1] += int((a > 10).sum())
            tot[off][2] += n_states
            print(f"{obj:26s} {label[off]:13s} {len(a):6d} {np.median(a) if len(a) else float('nan'):7.1f} "
                  f"{a.max() if len(a) else float('nan'):7.1f} {int((a > 10).sum()):7d}")
    for off in offsets:
        g, b, n = tot[off]
        print(f"all: {label[off]:13s} {g} grasps in {n} states, {b} with a quality gap > 10 deg")


def truth_report(objects: list[str], yaws=(0.0, 90.0, 180.0, 270.0), n_samples: int = 20000,
                 allowance: int | None = None) -> None:
    """Per object, yaw and view set (start only, start + NE, a ring at polar 45 + start, views all around): does the
    chosen grasp's finger, palm or camera box hold true-surface samples deeper than a voxel's half diagonal?
    `allowance` overrides the finger boxes' point allowance (GraspConfig.finger_allowance, 5)."""
    cfg = GraspConfig() if allowance is None else GraspConfig(finger_allowance=allowance)
    tol = truth.default_tolerance(cfg)
    sets = truth_view_sets()
    n_grasps = n_bad = 0
    print(f"true-surface samples deeper than {1e3 * tol:.1f} mm inside a gripper box ({n_samples} samples per mesh)")
    for obj in objects:
        for yaw in yaws:
            scene = open_scene(obj, yaw)
            if scene is None:
                continue
            with scene:
                samples = truth.surface_samples(scene.mesh.vertices, scene.mesh.faces, scene.object_pose, n_samples)
                for name, views in sets.items():
                    g = synthesize(capture(scene, views).state, cfg)
                    if g is None:
                        continue
                    n_grasps += 1
                    v = {k: c for k, c in truth.box_intrusions(g, samples, tol, cfg).items() if c}
                    if v:
                        n_bad += 1
                        print(f"  {obj:26s} yaw {yaw:4.0f} {name:10s}: " + ", ".join(f"{k} {c}" for k, c in v.items()))
    print(f"{n_bad} of {n_grasps} grasps have true-surface samples inside a box (finger allowance "
          f"{cfg.finger_allowance} points)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--objects", default="", help="comma-separated ids, 'paper12' or 'all' (default: six YCB "
                                                  "objects; --funnel: all)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--stages", action="store_true", help="also print the median time of each stage")
    ap.add_argument("--funnel", action="store_true", help="the grasp funnel instead of timings (module docstring)")
    ap.add_argument("--normals", action="store_true", help="estimated vs true normals per object (module docstring)")
    ap.add_argument("--truth", action="store_true", help="gripper boxes against the true mesh (module docstring)")
    ap.add_argument("--quality", action="store_true", help="reported vs true grasp quality (module docstring)")
    ap.add_argument("--allowance", type=int, default=None, help="--truth: points a finger box may hold (default 5)")
    args = ap.parse_args()

    ycb = ycb_ids()
    if args.funnel or args.normals or args.truth or args.quality:
        objs = (ycb or PROCEDURAL) if args.objects in ("", "all") else (
            [o for o in PAPER12 if o in ycb] if args.objects == "paper12" else
            [o.strip() for o in args.objects.split(",") if o.strip()])
        if args.truth:
            truth_report(list(objs), allowance=args.allowance)
        elif args.quality:
            quality_report(list(objs))
        else:
            (funnel if args.funnel else normals_report)(list(objs))
        return
    if args.objects == "paper12":
        objects = [o for o in PAPER12 if o in ycb]
    elif args.objects:
        objects = [o.strip() for o in args.objects.split(",") if o.strip()]
    elif ycb:
        objects = [o for o in DEFAULT_YCB if o in ycb]
    else:
        print("no YCB root (AVLIB_YCB_ROOT): timing procedural objects instead")
        objects = PROCEDURAL

    cfg = GraspConfig()
    rows = []
    print(f"{'object':22s} {'views':11s} {'points':>6s} {'usable':>6s} {'cands':>6s} {'rank':>6s} {'grasp':>5s} "
          f"{'ms':>7s}")
    for obj in objects:
        with Scene(obj, yaw_deg=30.0) as scene:
            for name, views in view_sets().items():
                state = capture(scene, views).state
                synthesize(state, cfg)  # warm-up (imports, open3d initialisation)
                times, info = [], {}
                for _ in range(max(1, args.repeats)):
                    info = {}
                    t0 = time.perf_counter()
                    g = synthesize(state, cfg, info=info)
                    times.append(time.perf_counter() - t0)
                t = float(np.median(times))
                rows.append((obj, name, t, info, g is not None))
                print(f"{obj:22s} {name:11s} {info['n_points']:6d} {info['n_usable']:6d} {info['n_candidates']:6d} "
                      f"{info['rank']:6d} {'yes' if g is not None else 'no':>5s} {1e3 * t:7.1f}")
    times = np.array([r[2] for r in rows])
    cands = np.array([r[3]["n_candidates"] for r in rows])
    print(f"\n{len(rows)} states ({len(objects)} objects x {len(view_sets())} view sets), "
          f"{sum(r[4] for r in rows)} with a grasp")
    print(f"median synthesis time: {1e3 * np.median(times):.1f} ms  (mean {1e3 * times.mean():.1f}, "
          f"max {1e3 * times.max():.1f}; target <= 40 ms)")
    print(f"median candidate count: {int(np.median(cands))}")
    for name in view_sets():
        sel = [r[2] for r in rows if r[1] == name]
        if sel:
            print(f"  {name:11s} median {1e3 * np.median(sel):6.1f} ms")
    if args.stages:
        print("median stage times (ms): " + ", ".join(
            f"{s[2:]} {1e3 * np.median([r[3].get(s, 0.0) for r in rows]):.1f}" for s in STAGES))


if __name__ == "__main__":
    main()
