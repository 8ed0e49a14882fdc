"""Median decision time of the 2-D heuristic, the 3-D heuristic and information gain on fused YCB states
(falls back to procedural objects without a YCB root). One thread everywhere. Prints medians; no assertions.

States: per object (yaw 30 deg) the start view alone, start + NE, and start + NE + E (fused).

--fidelity also compares, per state and 20 deg direction, the 3-D heuristic's visible counts with a literal
restatement of the original's image-patch tests (avlib.policies.visibility.image_patch_visible; slow, about
30 s per state) and says whether the direction choice agrees.

Usage: AVLIB_YCB_ROOT=../shared/ycb python benchmarks/heuristics.py [--objects a,b] [--repeats N] [--fidelity]
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from avlib.geometry import Viewpoint, camera_pose, move
from avlib.perception.capture import capture
from avlib.policies.heuristics import Heuristic2D, Heuristic3D, InfoGain, sort_directions
from avlib.policies.visibility import image_patch_visible, round_half_up
from avlib.sim.objects import ycb_ids
from avlib.sim.scene import Scene

START = Viewpoint(180.0, 180.0 / 7.0)


def view_sets() -> list[list[Viewpoint]]:
    ne = move(START, 1)
    return [[START], [START, ne], [START, ne, move(ne, 2)]]


def make_states(objects: list[str]) -> list[tuple[str, list[Viewpoint], object]]:
    out = []
    for obj in objects:
        with Scene(obj, yaw_deg=30.0) as scene:
            for views in view_sets():
                out.append((obj, views, capture(scene, views).state))
    return out


def time_policy(policy, state, path, repeats: int) -> float:
    policy.choose(state, path)  # warm-up (open3d/Embree initialisation, table caches)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        policy.choose(state, path)
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def choice_from_counts(counts: np.ndarray, valid: np.ndarray) -> int:
    M = counts.max()
    norm = round_half_up(100.0 * counts / M) if M > 0 else np.where(valid, 100.0, 0.0)
    return next(d for d in sort_directions(norm) if valid[d])


def fidelity(states) -> None:
    print("\nfidelity of the 3-D heuristic's visibility vs the original's image-patch rule (20 deg moves, no "
          "look-ahead)")
    agree_n = 0
    for obj, views, st in states:
        h = Heuristic3D()
        path = views
        tr = h.scores(st, path[-1])
        uv = h.visibility(st)
        ref = np.zeros(8)
        point_agree = []
        for d in range(8):
            if not tr.valid[d]:
                continue
            vp = tr.candidates[d]
            r = image_patch_visible(uv.samples, st.object_points, st.unexplored_points, camera_pose(vp),
                                    st.config.camera, st.config.perception.voxel)
            ours = uv.visible(vp)
            ref[d] = r.sum()
            point_agree.append(float((r == ours).mean()))
        c_ref, c_ours = choice_from_counts(ref, tr.valid), choice_from_counts(tr.raw_step, tr.valid)
        agree_n += c_ref == c_ours
        print(f"{obj:20s} {len(views)} views  original {ref.astype(int).tolist()}  ours "
              f"{tr.raw_step.astype(int).tolist()}  per-point agreement {np.mean(point_agree):.3f}  "
              f"choice {c_ref} vs {c_ours}")
    print(f"direction choice agrees on {agree_n}/{len(states)} states")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--objects", default=None)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--fidelity", action="store_true")
    args = p.parse_args()
    ycb = ycb_ids()
    if args.objects:
        objs = args.objects.split(",")
    elif ycb:
        objs = [o for o in ("003_cracker_box", "025_mug", "035_power_drill", "006_mustard_bottle", "011_banana")
                if o in ycb]
    else:
        print("no YCB root (AVLIB_YCB_ROOT): timing procedural objects instead")
        objs = ["prism_10x8x4", "door_handle", "lego_l_assembly"]
    states = make_states(objs)
    print(f"{len(states)} fused states ({', '.join(objs)}; 1, 2 and 3 views), {args.repeats} repeats, 1 thread")
    medians: dict[str, list[float]] = {}
    for obj, views, st in states:
        row = []
        for policy in (Heuristic2D(), Heuristic3D(), InfoGain()):
            t = time_policy(policy, st, views, args.repeats)
            medians.setdefault(policy.name, []).append(t)
            row.append(f"{policy.name} {t * 1e3:6.1f} ms")
        print(f"{obj:20s} {len(views)} views  objects {len(st.object_points):5d}  unexplored "
              f"{len(st.unexplored_points):6d}  " + "  ".join(row))
    for name, ts in medians.items():
        print(f"median decision time {name:12s} {np.median(ts) * 1e3:7.1f} ms  (max {np.max(ts) * 1e3:.1f} ms)")
    if args.fidelity:
        fidelity(states)


if __name__ == "__main__":
    main()
