"""What single-point ("thin") grasp candidates cost and buy (issue 12 item 2; no assertions).

For the first --poses poses of each object's 100 study poses (pose numbers 0, 1, ...), BFS runs twice from the
benchmark start: with the paper's synthesiser and with `GraspConfig(thin_candidates=False)`. Each found grasp is
checked against the true mesh (avlib.grasp.truth: 20 000 surface samples, 6.5 mm tolerance). Prints, per object
and setting, the poses solved, BFS's average steps (failures = 6) and the grasps that cut the true surface.
Measured (--poses 20, 2 workers, 3 min): before the swept first-view column (docs/choices.md C3) paper 1.838
average steps and 4 cutting grasps (all thin), without thin candidates 1.888 and none; with it, 1.888 and no cutting
grasp either way (no thin candidate is chosen on these objects: their solid insides stay unexplored). Every pose
solved in all four runs.

Usage: AVLIB_YCB_ROOT=../shared/ycb python benchmarks/thin_candidates.py [--objects 003_cracker_box,...]
       [--poses 10] [--workers 2]
"""
from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor

import pandas as pd

SETTINGS = ("paper", "no_thin")


def _unit(args: tuple[str, int]) -> list[dict]:
    obj, number = args
    from avlib.config import MAX_MOVES
    from avlib.episode.bfs import run_bfs_episode
    from avlib.grasp.synthesis import GraspConfig
    from avlib.grasp.truth import collides_with_truth, surface_samples
    from avlib.sim.scene import Scene
    from avlib.study.tasks import pose_set

    ps = next(p for p in pose_set(obj, 100) if p.pose_number == number)  # the study's poses
    rows = []
    with Scene(obj, yaw_deg=ps.yaw_deg, pose_index=ps.pose_index) as scene:
        samples = surface_samples(scene.mesh.vertices, scene.mesh.faces, scene.object_pose)
        for name in SETTINGS:
            cfg = GraspConfig() if name == "paper" else GraspConfig(thin_candidates=False)
            rec = run_bfs_episode(scene, grasp_config=cfg)
            cut = bool(rec.success and collides_with_truth(rec.grasp, samples, config=cfg))
            rows.append({"object": obj, "pose": number, "setting": name, "success": bool(rec.success),
                         "steps": rec.steps if rec.success else MAX_MOVES + 1, "cut": cut,
                         "thin": bool(rec.success and rec.grasp.is_thin)})
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--objects", default="003_cracker_box,008_pudding_box,010_potted_meat_can,072-a_toy_airplane")
    p.add_argument("--poses", type=int, default=10)
    p.add_argument("--workers", type=int, default=2)
    args = p.parse_args()
    units = [(o, k) for o in args.objects.split(",") for k in range(args.poses)]
    with ProcessPoolExecutor(args.workers) as ex:
        df = pd.DataFrame([r for rows in ex.map(_unit, units) for r in rows])
    t = df.groupby(["object", "setting"]).agg(poses=("success", "size"), solved=("success", "sum"),
                                             avg_steps=("steps", "mean"), cutting=("cut", "sum"), thin=("thin", "sum"))
    print(t.round(2).to_string())
    print("\nall objects:")
    print(df.groupby("setting").agg(solved=("success", "mean"), avg_steps=("steps", "mean"),
                                    cutting=("cut", "sum")).round(3).to_string())


if __name__ == "__main__":
    main()
