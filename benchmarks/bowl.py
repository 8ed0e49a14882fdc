"""Why brick (always NE) fails the bowl (issue 10; no assertions).

024_bowl at --yaw: the brick episode's path, then BFS's grasp tested in brick's final state: how many unexplored
(above the table) and object points fall inside each collision box of that grasp, and whether brick's state has
a grasp once the unexplored points above the table are ignored. Then, from results/paper12 if present, random's
bowl episodes split by whether their first two moves went lower than the start, with the share solved by step 2.

Usage: AVLIB_YCB_ROOT=../shared/ycb python benchmarks/bowl.py [--yaw 0]
"""
from __future__ import annotations

import argparse
from types import SimpleNamespace

import numpy as np

from avlib.config import paper
from avlib.episode.engine import ViewCache, default_synthesizer
from avlib.grasp.collision import gripper_model_boxes
from avlib.grasp.synthesis import GraspConfig
from avlib.sim.scene import Scene
from avlib.study.dispatch import run_named_episode


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--yaw", type=float, default=0.0)
    args = p.parse_args()
    cfg, gc, synth = paper(), GraspConfig(), default_synthesizer()
    with Scene("024_bowl", yaw_deg=args.yaw) as sc:
        recs = {name: run_named_episode(sc, name, seed=0, config=cfg) for name in ("brick", "bfs")}
        cache = ViewCache(sc, cfg)
        states = {}
        for name, rec in recs.items():
            st = cache.start_state(rec.path[0])
            for vp in rec.path[1:]:
                st = cache.add(st, vp)
            states[name] = st
            print(f"{name:5s} success {rec.success} steps {rec.steps} path (azimuth, polar) "
                  f"{[(round(v.azimuth), round(v.polar)) for v in rec.path]}")
    g = recs["bfs"].grasp
    print(f"BFS grasp: contacts {np.round(g.contacts, 3).tolist()} (m), width {g.width * 100:.1f} cm, "
          f"height above table {g.centre[2] - states['bfs'].table_height:.3f} m, pitch {g.approach_pitch_deg}")
    st = states["brick"]
    Tinv = np.linalg.inv(g.hand_pose)
    U = st.unexplored_points
    for label, pts in (("unexplored above table", U[U[:, 2] >= st.table_height]), ("object", st.object_points)):
        ph = pts @ Tinv[:3, :3].T + Tinv[:3, 3]
        for b in gripper_model_boxes(g.width, gc.finger_z_offset, 0):
            n = int(b.contains(ph).sum())
            print(f"  in brick's final state: {n:4d} {label} points inside the {b.name} box")
    free = SimpleNamespace(object_points=st.object_points, table_height=st.table_height,
                           unexplored_points=U[U[:, 2] < st.table_height])
    print(f"brick's final state: grasp {synth(st) is not None}; with the unexplored points above the table "
          f"ignored: grasp {synth(free) is not None}; lowest camera polar on brick's path "
          f"{max(v.polar for v in recs['brick'].path):.1f} deg")


def random_on_the_bowl(results: str = "results/paper12") -> None:
    """From a results folder: random's bowl episodes by whether their first two moves ever went lower (larger
    polar angle) than the start, and the share solved by step 2 in each group."""
    from pathlib import Path

    from avlib.study.store import load_results

    if not Path(results).is_dir():
        print(f"({results} not found: skipping the random-policy breakdown)")
        return
    df = load_results(results)
    d = df[(df["object"] == "024_bowl") & (df["policy"] == "random")]
    start = paper().viewsphere.start[1]
    lower = d["path"].map(lambda p: any(float(v[1]) > start + 1e-6 for v in list(p)[1:3]))
    solved = d["success"].astype(bool) & (d["steps"] <= 2)
    for flag, name in ((True, "went lower than the start"), (False, "stayed at or above the start")):
        sel = lower == flag
        print(f"random on 024_bowl, first two moves {name}: {int(sel.sum())} episodes, solved by step 2: "
              f"{solved[sel].mean() * 100 if sel.any() else float('nan'):.0f} %")


if __name__ == "__main__":
    main()
    random_on_the_bowl()
