"""What a view frees, predicted vs rendered, and the lattice's stray points (issue 10 items 1-2; no assertions).

1. Agreement: for each object at yaws 30 and 120, from the start state and the start + S state, for each valid
   20 deg move: the points the 3-D heuristic ("grasp": its useful samples) and information gain ("all": every
   unexplored point >= table + 1 cm) predict the view frees, against the occlusion update of the rendered view.
   Variants: default (inside the candidate image, slab for unexplored-unexplored occlusion), the original's rule
   (credit_outside_image), and no slab (mutual=False). Prints agreement, precision, recall.
2. Lattice: candidates of the original and of the bounded lattice, and the stray fraction of the unexplored points
   above the table (> 8 cm from the object's bbox, or never inside any of the views' images) at the start view
   and after views all around (8 at polar 45 plus the top).

Usage: AVLIB_YCB_ROOT=../shared/ycb python benchmarks/view_update.py [--objects a,b]
"""
from __future__ import annotations

import argparse
import dataclasses

import numpy as np

from avlib.config import paper
from avlib.episode.engine import ViewCache
from avlib.geometry import Viewpoint, camera_pose, is_valid, move
from avlib.perception.state import image_pixels, keep_mask
from avlib.policies.heuristics import UsefulVisibility
from avlib.sim.objects import ycb_ids
from avlib.sim.scene import Scene

VARIANTS = {"default": {}, "original rule (credit_outside_image)": {"credit_outside_image": True},
            "no slab (mutual=False)": {"mutual": False}}


def agreement(objs: list[str]) -> None:
    cfg = paper()
    start = Viewpoint(*cfg.viewsphere.start)
    tally: dict = {}
    for obj in objs:
        for yaw in (30.0, 120.0):
            with Scene(obj, yaw_deg=yaw) as sc:
                cache = ViewCache(sc, cfg)
                s0 = cache.start_state(start)
                for st in (s0, cache.add(s0, move(start, 4))):
                    for mode in ("grasp", "all"):
                        for name, kw in VARIANTS.items():
                            uv = UsefulVisibility(st, cfg, mode, 1000 if mode == "grasp" else 2000, **kw)
                            for d in range(8):
                                vp = move(start, d)
                                if not is_valid(vp):
                                    continue
                                pred = uv.visible(vp)
                                view = cache._with_depth(cache.view(vp))
                                freed = ~keep_mask(uv.samples, view, st.lattice.table_z, cfg.camera,
                                                   cfg.perception.occlusion_factor, keep_outside=True)
                                t = tally.setdefault((mode, name), np.zeros(4))
                                t += [(pred & freed).sum(), (pred & ~freed).sum(), (~pred & freed).sum(),
                                      (~pred & ~freed).sum()]
    print(f"prediction vs rendered update ({len(objs)} objects x 2 yaws x 2 states x valid moves)")
    for (mode, name), (tp, fp, fn, tn) in tally.items():
        n = tp + fp + fn + tn
        print(f"  {'3-D heuristic' if mode == 'grasp' else 'information gain':16s} {name:38s} agreement "
              f"{(tp + tn) / n:.3f}  precision {tp / max(tp + fp, 1):.3f}  recall {tp / max(tp + fn, 1):.3f}  "
              f"(n = {int(n)})")


def strays(objs: list[str]) -> None:
    base = paper()
    wide = base.with_(perception=dataclasses.replace(base.perception, lattice_margin=None))
    start = Viewpoint(*base.viewsphere.start)
    around = [Viewpoint(float(a), 45.0) for a in range(0, 360, 45)] + [Viewpoint(0.0, 0.0)]
    print("lattice: candidates and stray unexplored points above the table (> 8 cm from the object bbox, or never"
          " inside an image)")
    for obj in objs:
        for label, cfg in (("original extent", wide), ("bounded", base)):
            with Scene(obj, yaw_deg=30.0) as sc:
                cache = ViewCache(sc, cfg)
                st = cache.start_state(start)
                out = []
                for when, vps in (("start", []), ("all around", around)):
                    s = st
                    for vp in vps:
                        s = cache.add(s, vp)
                    U = s.unexplored_points
                    U = U[U[:, 2] >= s.table_height]
                    lo, hi = s.object_points.min(0), s.object_points.max(0)
                    far = np.linalg.norm(np.maximum(0, np.maximum(lo - U, U - hi)), axis=1) > 0.08
                    seen = np.zeros(len(U), bool)
                    for vp in [start] + vps:
                        seen |= image_pixels(U, camera_pose(vp, cfg.viewsphere), cfg.camera)[3]
                    stray = far | ~seen
                    out.append(f"{when}: {len(U)} above table, stray {stray.mean() * 100:.1f} % "
                               f"(far {far.mean() * 100:.1f} %, never in an image {(~seen).mean() * 100:.1f} %)")
            print(f"  {obj:22s} {label:16s} {len(st.lattice.candidates):6d} candidates | " + " | ".join(out))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--objects", default=None)
    args = p.parse_args()
    ycb = ycb_ids()
    if args.objects:
        objs = args.objects.split(",")
    elif ycb:
        objs = [o for o in ("003_cracker_box", "035_power_drill", "025_mug", "006_mustard_bottle") if o in ycb]
    else:
        print("no YCB root (AVLIB_YCB_ROOT): procedural objects instead")
        objs = ["prism_10x8x4", "door_handle", "lego_l_assembly"]
    agreement(objs)
    strays(objs)


if __name__ == "__main__":
    main()
