"""Choose a Q-network among several trainings (seeds, options) without looking at the benchmark (issue 11 item 3).

A DQN's greedy policy on the benchmark objects changes a lot from one training seed to the next, while the
learning curves do not tell which seed moves best (success over the last 100 episodes 0.56-0.67 for
the committed candidates, and the best curve is not the best policy). Picking the seed with the best
benchmark score would tune on the test set. This script scores each candidate on a validation grid of the
*training* objects instead (the six of `train dqn`, fixed poses from another grid seed than the benchmark's) and
names the best one; `--objects paper12` then reports, for the record, how every candidate does on the benchmark.

For each candidate folder (holding dqn.pt and dqn.json, written by `python -m avlib train dqn --out DIR`) it runs

    AVLIB_MODELS=<tmp> python -m avlib bench --objects OBJECTS --poses N --policies dqn --seed SEED --out OUT/<name>

with <tmp>/dqn a link to the candidate (resumable: a rerun skips stored episodes), and prints per candidate the
learning curve's last 100 episodes, the average steps (failures = 6 moves), the success rate, the average steps
per object, and the candidate with the fewest average steps (ties: higher success). No assertions.

Usage: python benchmarks/dqn_seeds.py [DIR ...] [--objects train] [--poses 50] [--seed 7] [--workers 1]
       [--out /tmp/avlib_dqn_seeds]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path


def main() -> None:
    import pandas as pd

    from avlib.metrics.tables import average_steps
    from avlib.study.store import load_results

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("models", nargs="*", help="folders holding a dqn.pt (default: the committed dqn and dqn_double, "
                                             "so that `make bench` runs it)")
    p.add_argument("--objects", default="train", help="validation objects (default: the six training objects)")
    p.add_argument("--poses", type=int, default=50)
    p.add_argument("--seed", type=int, default=7, help="grid seed (the benchmark's is 0)")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--out", default=str(Path(tempfile.gettempdir()) / "avlib_dqn_seeds"))
    args = p.parse_args()
    if not args.models:
        from avlib.paths import models_dir

        args.models = [str(models_dir("dqn")), str(models_dir("dqn_double"))]
    rows, per = [], []
    for m in args.models:
        d = Path(m).resolve()
        if not (d / "dqn.pt").is_file():
            raise SystemExit(f"{d} holds no dqn.pt: train one with `python -m avlib train dqn --out {m}`")
        meta = json.loads((d / "dqn.json").read_text())
        name = f"{d.parent.name}_{d.name}" if d.name in ("dqn", "dqn_double") else d.name
        out = Path(args.out) / f"{args.objects}_s{args.seed}_p{args.poses}" / name
        with tempfile.TemporaryDirectory() as tmp:
            (Path(tmp) / "dqn").symlink_to(d)
            cmd = [sys.executable, "-m", "avlib", "bench", "--objects", args.objects, "--poses", str(args.poses),
                   "--policies", "dqn", "--seed", str(args.seed), "--workers", str(args.workers), "--out", str(out)]
            r = subprocess.run(cmd, env={**os.environ, "AVLIB_MODELS": tmp}, stdout=subprocess.DEVNULL)
        if r.returncode != 0:
            raise SystemExit(f"the bench for {d} exited with {r.returncode}: {' '.join(cmd)}")
        df = load_results(out)
        a = average_steps(df, by=("policy",)).iloc[0]
        per.append(average_steps(df, by=("object",)).assign(candidate=name))
        s = meta.get("settings", {})
        last = meta.get("last_100", {})
        rows.append({"candidate": name, "seed": meta.get("seed"), "loss": s.get("loss"),
                     "target_sync": s.get("target_sync"), "double": s.get("double"),
                     "curve_success": last.get("success_rate"), "curve_return": last.get("mean_return"),
                     "average_steps": round(float(a["average_steps"]), 3),
                     "success_rate": round(float(a["success_rate"]), 3), "n": int(a["n"])})
    t = pd.DataFrame(rows).sort_values(["average_steps", "success_rate"], ascending=[True, False])
    print(f"Greedy Q-networks on {args.objects} x {args.poses} poses (grid seed {args.seed}; failures = 6 moves):")
    print(t.to_string(index=False))
    print("\nAverage steps per object:")
    print(pd.concat(per).pivot(index="object", columns="candidate", values="average_steps").round(2).to_string())
    print(f"fewest average steps: {t.iloc[0]['candidate']}")


if __name__ == "__main__":
    main()
