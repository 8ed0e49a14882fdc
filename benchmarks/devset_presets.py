"""How the step-wise policies rank on the novel-object development set with each grasp preset (issue 12 item 3).

Reads two result folders of the same grid run with `--grasp-preset paper` and `--grasp-preset robust`, e.g.

    python -m avlib bench --objects devset --poses 25 --policies random,brick,heuristic2d,heuristic3d,pca_lda,dqn \\
        --workers 2 --out results/devset_paper
    python -m avlib bench ... --grasp-preset robust --out results/devset_robust

(no BFS: on an object where a preset finds no grasp at all, the exact search would evaluate every view set of 5
moves), checks that both hold the same tasks, and prints per preset and policy the average steps over all objects
(failures = 6), the success rate and the rank, then the average steps per object and policy side by side, and the
rows whose episode raised (an object pose that does not settle is such a row). No assertions.

Usage: python benchmarks/devset_presets.py [PAPER_DIR] [ROBUST_DIR]   (default results/devset_paper, _robust)
"""
from __future__ import annotations

import argparse


def main() -> None:
    import pandas as pd

    from avlib.metrics.tables import average_steps
    from avlib.study.store import load_results

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("paper", nargs="?", default="results/devset_paper")
    p.add_argument("robust", nargs="?", default="results/devset_robust")
    args = p.parse_args()
    dfs = {name: load_results(d) for name, d in (("paper", args.paper), ("robust", args.robust))}
    keys = {name: set(df["key"]) for name, df in dfs.items()}
    if keys["paper"] != keys["robust"]:
        raise SystemExit(f"the folders hold different tasks ({len(keys['paper'] ^ keys['robust'])} differ): run "
                         "the same grid into both")
    ranks, per = [], []
    for name, df in dfs.items():
        errors = df[df["error"].notna() & (df["error"].astype(str) != "")]
        if len(errors):
            print(f"{name}: {len(errors)} rows raised, left out: "
                  f"{errors.groupby('object').size().to_dict()} (e.g. {str(errors['error'].iloc[0])[:120]})")
        ok = df.drop(errors.index)
        per.append(average_steps(ok).assign(preset=name))
        a = average_steps(ok, by=("policy",)).sort_values("average_steps").reset_index(drop=True)
        a["rank"] = range(1, len(a) + 1)
        ranks.append(a.assign(preset=name))
    t = pd.concat(ranks).pivot(index="policy", columns="preset", values=["average_steps", "success_rate", "rank"])
    print("Average steps over the development set (failures = 6), success rate and rank per preset:")
    print(t.sort_values(("average_steps", "robust")).round(3).to_string())
    print("\nAverage steps per object, policy and preset:")
    print(pd.concat(per).pivot_table(index=["object", "policy"], columns="preset", values="average_steps").round(2).to_string())


if __name__ == "__main__":
    main()
