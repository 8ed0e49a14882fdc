"""The grasp presets (avlib.grasp.presets) against issue 12's robust-preset target (no assertions).

Target (issue 12 item 3): from views all around, every development-set and benchmark object has a collision-free
grasp at >= 3 of 4 yaws, and the physics trial (lift, rotation, shaking; avlib.sim.trial) holds >= 80 % of them.
For each shared object (first listed pose that settles) at yaws 0, 90, 180, 270 this fuses views all around (the
start view, 8 at polar 45, 8 at polar 70, the top), synthesises with each setting, checks the grasp against the
true mesh (avlib.grasp.truth) and runs the physics trial (seed 0). Prints per object and setting the yaws with a
grasp, with a grasp the trial holds, and with a grasp that cuts the true surface; then per setting the objects
meeting the target, and the antipodal quality where the fingers really touch the true mesh (closing along the
axis, avlib.grasp.truth.closing_quality) against the reported one. Settings: the presets `paper` and `robust`;
with `--variants` also robust plus one change each (`max_neighbour_offset=0.003`, a centre 9.3 mm deeper, a 140
deg quality threshold, no outline pinches).

Measured (21 objects, 2 workers, 3 min 7 s, plus 3 min the first time to build the trial's V-HACD shapes;
docs/choices.md C27, C28):
- paper: 15 of 21 objects with a grasp at >= 3 of 4 yaws, 14 with a grasp the trial holds at >= 3 yaws; 60 grasps,
  57 held (95 %); quality where the fingers touch >= 150 deg for 56 of 60;
- robust: 20 of 21 with a grasp, 20 with a held grasp at >= 3 yaws; 79 grasps, 76 held (96 %); 10 outline pinches
  (spatula, wrench, clamp), all held, quality where the fingers touch 103-155 deg (the clamp's two: no hit at the
  contact height); >= 150 deg for 61 of 79 grasps;
- no grasp of either cuts the true surface. Short with robust: 007 (8.55 cm across, wider than the 8 cm opening:
  no grasp exists lying flat). With the trial's old 1e5-voxel V-HACD shapes 022 lying down (4 grasps) and 003 (2
  of 4) were blocked on approach; with one world-aligned outline grid the clamp had pinches at 2 yaws.

Usage: AVLIB_YCB_ROOT=../shared/ycb python benchmarks/grasp_presets.py [--objects a,b] [--workers 2] [--variants]
       [--csv FILE]
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402

YAWS = (0.0, 90.0, 180.0, 270.0)


def settings(variants: bool) -> dict[str, dict]:
    """name -> GraspConfig keyword arguments."""
    from avlib.grasp.presets import GRASP_PRESETS

    out = {name: dict(kw) for name, kw in GRASP_PRESETS.items()}
    if variants:
        r = GRASP_PRESETS["robust"]
        out.update({"robust+offset3mm": {**r, "max_neighbour_offset": 0.003},
                    "robust+deeper": {**r, "centre_beyond_finger_base": 0.0540},
                    "robust+q140": {**r, "min_quality": 140.0},
                    "robust-planar": {**r, "planar_candidates": False}})
    return out


def _object(job: tuple[str, dict[str, dict]]) -> list[dict]:
    obj, SETTINGS = job
    from grasp import all_around  # benchmarks/grasp.py: the start view, 8 at polar 45, 8 at polar 70, the top

    from avlib.grasp import truth
    from avlib.grasp.synthesis import GraspConfig, synthesize
    from avlib.perception.capture import capture
    from avlib.sim.scene import SettleError, first_settled_scene
    from avlib.sim.trial import try_grasp

    views = all_around()
    rows = []
    for yaw in YAWS:
        try:
            scene = first_settled_scene(obj, yaw)
        except SettleError:
            rows += [{"object": obj, "yaw": yaw, "setting": s, "grasp": False, "held": False, "cut": False,
                      "planar": False, "quality": float("nan"), "closing_quality": float("nan")} for s in SETTINGS]
            continue
        with scene:
            state = capture(scene, views).state
            samples = truth.surface_samples(scene.mesh.vertices, scene.mesh.faces, scene.object_pose)
            for name, kw in SETTINGS.items():
                cfg = GraspConfig(**kw)
                g = synthesize(state, cfg)
                held = cut = False
                closing = float("nan")
                if g is not None:
                    cut = truth.collides_with_truth(g, samples, config=cfg)
                    closing = truth.closing_quality(scene.mesh.vertices, scene.mesh.faces, scene.object_pose,
                                                    g.contacts)
                    r = try_grasp(scene, g, seed=0)
                    held = bool(r.lift and r.rotate and r.shake)
                rows.append({"object": obj, "yaw": yaw, "setting": name, "grasp": g is not None, "held": held,
                             "cut": cut, "planar": bool(g is not None and g.axis_lift > 0),
                             "quality": g.quality if g is not None else float("nan"), "closing_quality": closing})
    return rows


def main() -> None:
    import pandas as pd

    from avlib.sim.objects import ycb_ids

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--objects", default="", help="comma-separated ids (default: every object of the YCB root)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--variants", action="store_true", help="also robust plus one change each (docs/choices.md C27)")
    p.add_argument("--csv", help="also write every (object, yaw, setting) row here")
    args = p.parse_args()
    SETTINGS = settings(args.variants)
    objs = [o.strip() for o in args.objects.split(",") if o.strip()] or ycb_ids()
    if not objs:
        raise SystemExit("no objects: set AVLIB_YCB_ROOT=../shared/ycb or pass --objects")
    with ProcessPoolExecutor(max(1, args.workers)) as ex:
        df = pd.DataFrame([r for rows in ex.map(_object, [(o, SETTINGS) for o in objs]) for r in rows])
    if args.csv:
        df.to_csv(args.csv, index=False)
    t = df.groupby(["object", "setting"]).agg(yaws_with_grasp=("grasp", "sum"), yaws_held=("held", "sum"),
                                             yaws_cutting=("cut", "sum"))
    print(t.to_string())
    print()
    for name in SETTINGS:
        s = t.xs(name, level="setting")
        found = int(s["yaws_with_grasp"].sum())
        held = int(s["yaws_held"].sum())
        ok = int((s["yaws_with_grasp"] >= 3).sum())
        print(f"{name:10s}: {ok} of {len(s)} objects with a grasp at >= 3 of 4 yaws; {found} grasps, {held} held "
              f"by the trial ({held / max(1, found):.0%}), {int(s['yaws_cutting'].sum())} cutting the true surface")
        d = df[(df["setting"] == name) & df["grasp"]]
        gap = d["quality"] - d["closing_quality"]
        pl = d[d["planar"]]
        print(f"{'':10s}  quality where the fingers touch (avlib.grasp.truth.closing_quality): >= 150 deg for "
              f"{int((d['closing_quality'] >= 150).sum())} of {len(d)}; reported minus it: median {gap.median():.1f}, "
              f"max {gap.max():.1f} deg; {len(pl)} outline pinches, {int(pl['held'].sum())} held")
    print()
    print("objects with a grasp at < 3 of 4 yaws:",
          {name: sorted(t.xs(name, level="setting").query("yaws_with_grasp < 3").index) for name in SETTINGS})


if __name__ == "__main__":
    main()
