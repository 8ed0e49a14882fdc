"""How many of a study's grasps cut the true object (issue 12 item 2; no assertions).

Every episode of a results folder that found a grasp is checked against the true mesh of its scene
(avlib.study.robustness.check_against_truth: 20 000 surface samples, a gripper box holding samples deeper than
half a voxel's diagonal, 6.5 mm, cuts the object). Prints the share of cutting grasps per object, per policy and
how many of them are single-point ("thin") candidates; the object groups are split over --workers processes.
Measured on results/paper12 (35 s, 2 workers): at 8c5e75b (footprint-only first-view column) 315 of 12 925 grasps
(2.4 %) cut the true surface, 314 of them single-point candidates, all on 003 and 072-a; at 791197c (the column
swept 10 cm away from the camera, docs/choices.md C3) 0 of 12 498.

Usage: AVLIB_YCB_ROOT=../shared/ycb python benchmarks/truth_study.py [results/paper12] [--workers 2]
"""
from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor

import pandas as pd


def _check(args: tuple[str, list[str]]) -> pd.DataFrame:
    folder, objects = args
    from avlib.grasp.truth import grasp_from_json
    from avlib.study.robustness import check_against_truth
    from avlib.study.store import load_results

    df = load_results(folder)
    df = check_against_truth(df[df["object"].isin(objects)], progress=False)
    thin = [bool(grasp_from_json(g).is_thin) if isinstance(g, dict) else False for g in df["grasp"]]
    return df[["key", "object", "policy", "success", "grasp_collides"]].assign(thin=thin)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("folder", nargs="?", default="results/paper12")
    p.add_argument("--workers", type=int, default=2)
    args = p.parse_args()
    from avlib.study.store import load_results

    objects = sorted(load_results(args.folder)["object"].unique())
    chunks = [objects[i::args.workers] for i in range(args.workers)]
    with ProcessPoolExecutor(args.workers) as ex:
        df = pd.concat(ex.map(_check, [(args.folder, c) for c in chunks if c]), ignore_index=True)
    g = df[df["grasp_collides"].notna()].assign(cut=lambda d: d["grasp_collides"].astype(bool))
    for by in ("object", "policy"):
        t = g.groupby(by).agg(grasps=("cut", "size"), cutting=("cut", "sum"), share=("cut", "mean"))
        print(t.round(3).to_string(), "\n")
    cut = g[g["cut"]]
    print(f"{len(cut)} of {len(g)} grasps ({len(cut) / max(1, len(g)):.1%}) cut the true surface; "
          f"{int(cut['thin'].sum())} of them are single-point (thin) candidates")


if __name__ == "__main__":
    main()
