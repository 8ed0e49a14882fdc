"""Where a grasp-synthesiser setting stands against issue 12's robust-preset target (no assertions).

Target (issue 12 item 3): from views all around, every development-set and benchmark object has a collision-free
grasp at >= 3 of 4 yaws, and the physics trial (lift, rotation, shaking; avlib.sim.trial) holds >= 80 % of them.
For each shared object (first listed pose that settles) at yaws 0, 90, 180, 270 this fuses views all around (the
start view, 8 at polar 45, 8 at polar 70, the top), synthesises with each setting, checks the grasp against the
true mesh (avlib.grasp.truth) and runs the physics trial (seed 0). Prints per object and setting the yaws with a
grasp, with a grasp the trial holds, and with a grasp that cuts the true surface; then the objects meeting the
target per setting. Settings: `paper` (the default synthesiser) and `candidate` (the tweaks measured so far for
novel shapes: a 3 mm height rule, a 7 mm contact pad, a 1 cm thick patch box and a 2.5 mm deeper grasp centre;
not a shipped preset).

Measured (21 objects, 2 workers, 54 s): paper 15 of 21 objects with a grasp at >= 3 of 4 yaws, 60 grasps, 50 held
(83 %); candidate 17 of 21, 69 grasps, 62 held (90 %); no grasp cuts the true surface. Short of the target: 007 (8.4 cm
across, wider than the 8 cm opening), 033, 042 (no grasp), 050 (1 yaw); 022 lying down: 4 grasps, none held.

Usage: AVLIB_YCB_ROOT=../shared/ycb python benchmarks/grasp_presets.py [--objects a,b] [--workers 2]
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402

YAWS = (0.0, 90.0, 180.0, 270.0)
SETTINGS = {
    "paper": {},
    "candidate": {"min_height": 0.003, "patch_min_radius": 0.007, "patch_half_thickness": 0.01,
                  "centre_beyond_finger_base": 0.0499},
}


def _object(obj: str) -> list[dict]:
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
            rows += [{"object": obj, "yaw": yaw, "setting": s, "grasp": False, "held": False, "cut": False}
                     for s in SETTINGS]
            continue
        with scene:
            state = capture(scene, views).state
            samples = truth.surface_samples(scene.mesh.vertices, scene.mesh.faces, scene.object_pose)
            for name, kw in SETTINGS.items():
                cfg = GraspConfig(**kw)
                g = synthesize(state, cfg)
                held = cut = False
                if g is not None:
                    cut = truth.collides_with_truth(g, samples, config=cfg)
                    r = try_grasp(scene, g, seed=0)
                    held = bool(r.lift and r.rotate and r.shake)
                rows.append({"object": obj, "yaw": yaw, "setting": name, "grasp": g is not None, "held": held,
                             "cut": cut})
    return rows


def main() -> None:
    import pandas as pd

    from avlib.sim.objects import ycb_ids

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--objects", default="", help="comma-separated ids (default: every object of the YCB root)")
    p.add_argument("--workers", type=int, default=2)
    args = p.parse_args()
    objs = [o.strip() for o in args.objects.split(",") if o.strip()] or ycb_ids()
    if not objs:
        raise SystemExit("no objects: set AVLIB_YCB_ROOT=../shared/ycb or pass --objects")
    with ProcessPoolExecutor(max(1, args.workers)) as ex:
        df = pd.DataFrame([r for rows in ex.map(_object, objs) for r in rows])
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


if __name__ == "__main__":
    main()
