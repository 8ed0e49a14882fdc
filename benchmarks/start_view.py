"""Why no pose is solved at the start view (issue 10 item 4; no assertions).

Per benchmark object, over the first --poses poses of its fixed pose set: does the start state (one view) have a
grasp (a) with the study's rules, (b) with the original's first-view rule (no column kept behind tall objects,
first_view_column_margin=None), (c) with also the original's lattice extent, (d) with the start at polar 10 or
45 deg instead of 180/7, (e) with the unexplored points above the table ignored (only the table layers
kept: what the object cloud alone would allow), and (f) with the grazing-angle depth model (pixels seen at
70-90 deg dropped: a NaN pixel frees the lattice points behind it)?

Usage: AVLIB_YCB_ROOT=../shared/ycb python benchmarks/start_view.py [--objects paper12] [--poses 5]
"""
from __future__ import annotations

import argparse
import dataclasses
from types import SimpleNamespace

from avlib.config import paper
from avlib.episode.engine import ViewCache, default_synthesizer
from avlib.geometry import Viewpoint
from avlib.sim.objects import resolve_objects
from avlib.sim.scene import Scene
from avlib.study.tasks import pose_set


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--objects", default="paper12")
    p.add_argument("--poses", type=int, default=5)
    args = p.parse_args()
    base = paper()
    pc = base.perception
    variants = {
        "study rules": (base, None, False),
        "original first-view rule": (base.with_(perception=dataclasses.replace(pc, first_view_column_margin=None)),
                                     None, False),
        "+ original extent": (base.with_(perception=dataclasses.replace(pc, first_view_column_margin=None,
                                                                        lattice_margin=None)), None, False),
        "start polar 10": (base, 10.0, False),
        "start polar 45": (base, 45.0, False),
        "unexplored above table ignored": (base, None, True),
        "grazing-angle dropouts": (base.with_(noise=dataclasses.replace(base.noise, models=("grazing",))), None,
                                   False),
    }
    synth = default_synthesizer()
    total = {k: 0 for k in variants}
    n = 0
    for obj in resolve_objects(args.objects):
        counts = {k: 0 for k in variants}
        poses = pose_set(obj, 100)[:args.poses]
        for ps in poses:
            with Scene(obj, yaw_deg=ps.yaw_deg, pose_index=ps.pose_index) as sc:
                for name, (cfg, polar, drop) in variants.items():
                    start = Viewpoint(cfg.viewsphere.start[0], polar if polar is not None else cfg.viewsphere.start[1])
                    st = ViewCache(sc, cfg).start_state(start)
                    if drop:
                        U = st.unexplored_points
                        st = SimpleNamespace(object_points=st.object_points, table_height=st.table_height,
                                             unexplored_points=U[U[:, 2] < st.table_height])
                    counts[name] += synth(st) is not None
        n += len(poses)
        for k, v in counts.items():
            total[k] += v
        print(f"{obj:22s} " + "  ".join(f"{k}: {v}/{len(poses)}" for k, v in counts.items()), flush=True)
    print("all: " + "  ".join(f"{k}: {v}/{n}" for k, v in total.items()))


if __name__ == "__main__":
    main()
