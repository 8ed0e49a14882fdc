"""Average steps (failures = 6) of the 3-D heuristic's visibility variants against BFS and brick on hard objects
(issue 10 item 1; no assertions). Variants: default (points inside the candidate image only, slab rule), the
original's rule (credit_outside_image=True) and no slab (mutual=False). Writes the episodes to --out (resumable).

Usage: AVLIB_YCB_ROOT=../shared/ycb python benchmarks/heuristic_variants.py [--objects a,b] [--poses 10]
       [--out /tmp/heuristic_variants]   (5 objects x 10 poses: about 3 minutes on one core)
"""
from __future__ import annotations

import argparse

import numpy as np

from avlib.config import FAILED_STEPS
from avlib.policies import register_policy
from avlib.policies.heuristics import Heuristic3D
from avlib.study.runner import run_benchmark
from avlib.study.store import load_results
from avlib.study.tasks import make_tasks


def credit_outside(config=None, **kw) -> Heuristic3D:
    return Heuristic3D(config, credit_outside_image=True)


def no_slab(config=None, **kw) -> Heuristic3D:
    return Heuristic3D(config, mutual=False)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--objects", default="035_power_drill,021_bleach_cleanser,006_mustard_bottle,003_cracker_box,"
                                        "072-a_toy_airplane")
    p.add_argument("--poses", type=int, default=10)
    p.add_argument("--out", default="/tmp/heuristic_variants")
    args = p.parse_args()
    register_policy("h3_credit_outside_image", credit_outside, replace=True)
    register_policy("h3_no_slab", no_slab, replace=True)
    pols = ["bfs", "brick", "heuristic3d", "h3_credit_outside_image", "h3_no_slab"]
    run_benchmark(make_tasks(args.objects.split(","), args.poses, pols, seed=0), args.out, progress=True)
    df = load_results(args.out)
    df["s"] = np.where(df["success"], df["steps"], FAILED_STEPS)
    print(df.pivot_table(index="object", columns="policy", values="s", aggfunc="mean").round(2).to_string())
    print("all objects:", df.groupby("policy")["s"].mean().round(3).to_dict())


if __name__ == "__main__":
    main()
