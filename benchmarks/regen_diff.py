"""What a regeneration changed: two training tables (`data`) or two benchmark stores (`study`), row by row.

Made for the renderer change of docs/choices.md C32 (the generator's scenes rendered with `convex` instead of
Embree, d347598), for any later change that regenerates committed results. Reads files only (seconds).

Usage:
  python benchmarks/regen_diff.py data OLD.parquet NEW.parquet
  python benchmarks/regen_diff.py study OLD_DIR NEW_DIR
e.g. with `git worktree add /tmp/old 721234c` (the Embree-era results): `data /tmp/old/results/models/ssl/data.parquet
results/models/ssl/data.parquet` and `study /tmp/old/results/paper12 results/paper12`.

data: the same poses and home poses, matched by (object, pose_number, home_node). For every row whose label, steps
or path differ it says why, as far as the tables tell:

  tie          same steps, other label, and each table knows the other's label to reach a grasp in those steps
               (known0..known7): two equally short directions, told apart by grasp quality, which moved
  other label  same steps, other label, at least one table does not know the other's label at those steps: a view
               set on the way got another grasp answer, so the seeded walks went elsewhere
  other path   same label and steps, other path after the first move
  steps a->b   another number of steps

State vectors (s00..s51, stored rounded to 1e-6) are counted by how far they moved.

study: episodes matched by (object, pose_number, policy), per policy: how many keep their steps, success and path,
and how far its average steps moved (failures = 6, moves; avlib.metrics.tables.average_steps). A policy or episode
held by one store only is not compared.
"""
from __future__ import annotations

import argparse
import json
from collections import Counter

import numpy as np
import pandas as pd

from avlib.learning.selfsup import KNOWN_COLUMNS, STATE_COLUMNS

KEY = ["object", "pose_number", "home_node"]
STUDY_KEY = ["object", "pose_number", "policy"]


def why(r: pd.Series) -> str:
    """The kind of difference of one merged row (columns suffixed _o and _n)."""
    if r["steps_o"] != r["steps_n"]:
        return f"steps {r['steps_o']}->{r['steps_n']}"
    if r["label_o"] == r["label_n"]:
        return "other path"
    ko = [int(r[c + "_o"]) for c in KNOWN_COLUMNS]
    kn = [int(r[c + "_n"]) for c in KNOWN_COLUMNS]
    if ko[int(r["label_n"])] == r["steps_o"] and kn[int(r["label_o"])] == r["steps_n"]:
        return "tie"
    return "other label"


def compare_data(old: pd.DataFrame, new: pd.DataFrame) -> dict:
    """Counts of what agrees and of each kind of difference (module docstring)."""
    m = old.merge(new, on=KEY, how="outer", suffixes=("_o", "_n"), indicator=True)
    b = m[m["_merge"] == "both"]
    out: dict = {"old": len(old), "new": len(new), "matched": len(b),
                 "poses": int(b[["object", "pose_number"]].drop_duplicates().shape[0])}
    for c in ["label", "steps", "path_dirs", "home_path", *KNOWN_COLUMNS]:
        out[f"same_{c}"] = int((b[c + "_o"] == b[c + "_n"]).sum())
    diff = b[(b["label_o"] != b["label_n"]) | (b["steps_o"] != b["steps_n"]) | (b["path_dirs_o"] != b["path_dirs_n"])]
    out["rows_differing"] = len(diff)
    out["poses_differing"] = int(diff[["object", "pose_number"]].drop_duplicates().shape[0])
    out["kinds"] = dict(Counter(why(r) for _, r in diff.iterrows()).most_common())
    so = b[[c + "_o" for c in STATE_COLUMNS]].to_numpy(float)
    sn = b[[c + "_n" for c in STATE_COLUMNS]].to_numpy(float)
    d = np.abs(so - sn)
    out["state_rows_identical"] = int((d.max(axis=1) == 0).sum()) if len(d) else 0
    out["state_entries"] = int(d.size)
    out["state_entries_over"] = {f"{t:g}": int((d > t).sum()) for t in (0, 1e-6, 1e-5, 1e-3, 1e-1, 1)}
    q = np.abs(b["quality_o"] - b["quality_n"])
    out["quality_within_1e-6_deg"] = int((q <= 1e-6).sum())
    return out


def print_data(res: dict) -> None:
    n = res["matched"]
    print(f"rows: {res['old']} old, {res['new']} new, {n} matched ({res['poses']} poses)")
    for c in ["label", "steps", "path_dirs", "home_path", *KNOWN_COLUMNS]:
        print(f"  same {c:<10} {res['same_' + c]:>6} of {n}")
    print(f"label, steps or path differ in {res['rows_differing']} rows of {res['poses_differing']} poses:")
    for k, v in res["kinds"].items():
        print(f"  {v:>5}  {k}")
    over = ", ".join(f"> {t}: {v}" for t, v in res["state_entries_over"].items())
    print(f"state vectors: {res['state_rows_identical']} rows identical; of {res['state_entries']} entries {over}")
    print(f"grasp quality within 1e-6 deg: {res['quality_within_1e-6_deg']} of {n}")


def _path(p: object) -> str:
    return p if isinstance(p, str) else json.dumps(p if isinstance(p, list) else list(p), default=float)


def compare_study(old: pd.DataFrame, new: pd.DataFrame) -> pd.DataFrame:
    """One row per policy: episodes matched, the same steps/success/path, old and new average steps."""
    m = old.merge(new, on=STUDY_KEY, suffixes=("_o", "_n"))
    same = ((m["steps_o"] == m["steps_n"]) & (m["success_o"] == m["success_n"])
            & (m["path_o"].map(_path) == m["path_n"].map(_path)))
    out = m.assign(same=same).groupby("policy").agg(matched=("same", "size"), same=("same", "sum"))
    from avlib.metrics.tables import average_steps

    avg = {tag: average_steps(df, by=("policy",), measure="moves").set_index("policy")["average_steps"]
           for tag, df in (("old", old), ("new", new))}
    out["avg_old"], out["avg_new"] = avg["old"].reindex(out.index), avg["new"].reindex(out.index)
    out["avg_change"] = out["avg_new"] - out["avg_old"]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("kind", choices=("data", "study"), help="data: two data.parquet files; study: two benchmark stores")
    ap.add_argument("old")
    ap.add_argument("new")
    a = ap.parse_args(argv)
    if a.kind == "data":
        print_data(compare_data(pd.read_parquet(a.old), pd.read_parquet(a.new)))
        return 0
    from avlib.study.store import load_results

    old, new = load_results(a.old), load_results(a.new)
    res = compare_study(old, new)
    print(res.round(3).to_string())
    print(f"all policies: {int(res['same'].sum())} of {int(res['matched'].sum())} matched episodes keep their steps, "
          f"success and path ({len(old)} old rows, {len(new)} new)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
