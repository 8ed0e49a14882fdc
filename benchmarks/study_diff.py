"""Compare two benchmark stores episode by episode, per policy: how many keep their steps, success and path, and
how far each policy's average steps moved (failures = 6, moves; avlib.metrics.tables.average_steps).

Episodes are matched by (object, pose_number, policy); a policy or episode held by one store only is counted, not
compared. Reads files only (seconds).

Usage: python benchmarks/study_diff.py OLD_DIR NEW_DIR
(e.g. `git worktree add /tmp/old 721234c`, then `python benchmarks/study_diff.py /tmp/old/results/paper12
results/paper12`: the study before and after the training data was regenerated with the renderer `convex`).
"""
from __future__ import annotations

import argparse
import json

import pandas as pd

from avlib.metrics.tables import average_steps
from avlib.study.store import load_results

KEY = ["object", "pose_number", "policy"]


def _path(p: object) -> str:
    return p if isinstance(p, str) else json.dumps(p if isinstance(p, list) else list(p), default=float)


def compare(old: pd.DataFrame, new: pd.DataFrame) -> pd.DataFrame:
    """One row per policy: episodes matched, the same steps/success/path, old and new average steps."""
    m = old.merge(new, on=KEY, suffixes=("_o", "_n"))
    same = ((m["steps_o"] == m["steps_n"]) & (m["success_o"] == m["success_n"])
            & (m["path_o"].map(_path) == m["path_n"].map(_path)))
    out = m.assign(same=same).groupby("policy").agg(matched=("same", "size"), same=("same", "sum"))
    avg = {tag: average_steps(df, by=("policy",), measure="moves").set_index("policy")["average_steps"]
           for tag, df in (("old", old), ("new", new))}
    out["avg_old"], out["avg_new"] = avg["old"].reindex(out.index), avg["new"].reindex(out.index)
    out["avg_change"] = out["avg_new"] - out["avg_old"]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("old")
    ap.add_argument("new")
    a = ap.parse_args(argv)
    old, new = load_results(a.old), load_results(a.new)
    res = compare(old, new)
    print(res.round(3).to_string())
    print(f"all policies: {int(res['same'].sum())} of {int(res['matched'].sum())} matched episodes keep their steps, "
          f"success and path ({len(old)} old rows, {len(new)} new)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
