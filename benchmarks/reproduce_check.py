"""Compare a full-size `python -m avlib reproduce --out DIR` run with the committed results, stage by stage.

A fresh full run from a clean clone should give what the repository holds: the same training rows
(results/models/ssl/data.parquet), the same fitted pipelines (their predictions on every committed state), the
same Q-network training (learning curve and weights), the same benchmark rows for the policies it ran
(results/paper12) and the same Table 2 trials. This script counts what agrees and prints the seconds per stage
recorded in DIR/reproduce.json. It reads files only (a few seconds of CPU).

Rows are matched by key, never by position: training rows by (object, pose_number, home_node), benchmark rows by
(object, pose_number, policy), trials by (object, pose_label, policy, seed). Floats agree to 1e-9.

A stage that was interrupted and resumed records only the seconds of its last segment in reproduce.json; the data
stage's poses also carry their own seconds (`time_s`, summed here per core: divide by the workers for wall time).

Usage: python benchmarks/reproduce_check.py DIR [--committed-models results/models] [--committed-bench
       results/paper12]
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

KEY_DATA = ["object", "pose_number", "home_node"]
KEY_BENCH = ["object", "pose_number", "policy"]
KEY_TRIALS = ["object", "pose_label", "policy", "seed"]  # three seeded trials per pose and policy


def same(a, b) -> np.ndarray:
    """Elementwise agreement of two columns: floats to 1e-9 (NaN == NaN), anything else by value (lists too)."""
    a, b = list(a), list(b)
    out = np.zeros(len(a), bool)
    for i, (x, y) in enumerate(zip(a, b)):
        if isinstance(x, float) or isinstance(y, float):
            try:
                out[i] = (np.isnan(x) and np.isnan(y)) or abs(float(x) - float(y)) <= 1e-9
            except TypeError:
                out[i] = False
        else:
            out[i] = json.dumps(x, default=str, sort_keys=True) == json.dumps(y, default=str, sort_keys=True)
    return out


def compare(new, old, key: list[str], columns: list[str]) -> dict:
    """Rows of `new` found in `old` by `key`, and per column how many of those agree; the keys only one side has."""
    m = new.merge(old, on=key, how="outer", suffixes=("", "_old"), indicator=True)
    both = m[m["_merge"] == "both"]
    agree = {c: int(same(both[c], both[c + "_old"]).sum()) for c in columns if c in new and c in old}
    all_ok = np.ones(len(both), bool)
    for c in agree:
        all_ok &= same(both[c], both[c + "_old"])
    return {"new": int(len(new)), "old": int(len(old)), "matched": int(len(both)),
            "only_new": int((m["_merge"] == "left_only").sum()), "only_old": int((m["_merge"] == "right_only").sum()),
            "identical": int(all_ok.sum()), "per_column": agree}


def check_data(new_models: Path, old_models: Path) -> dict:
    import pandas as pd

    from avlib.learning.selfsup import KNOWN_COLUMNS, STATE_COLUMNS

    new = pd.read_parquet(new_models / "ssl" / "data.parquet")
    old = pd.read_parquet(old_models / "ssl" / "data.parquet")
    cols = ["pose_index", "yaw_deg", "home_depth", "label", "steps", "quality", "home_path", "path_dirs",
            *KNOWN_COLUMNS, *STATE_COLUMNS]
    return compare(new, old, KEY_DATA, cols)


def check_fit(new_models: Path, old_models: Path) -> dict:
    """Per pipeline: its predictions on every committed training state, new model against committed model."""
    import pandas as pd

    from avlib.learning.selfsup import STATE_COLUMNS
    from avlib.policies.models import load_ssl_model

    X = pd.read_parquet(old_models / "ssl" / "data.parquet")[list(STATE_COLUMNS)].to_numpy()
    out = {}
    for kind in ("pca_lda", "pca_lr"):
        a, b = new_models / "ssl" / f"{kind}.joblib", old_models / "ssl" / f"{kind}.joblib"
        if not a.is_file():
            out[kind] = "missing in the run"
            continue
        pa, pb = load_ssl_model(kind, a), load_ssl_model(kind, b)
        ma = json.loads((a.with_suffix(".json")).read_text())
        mb = json.loads((b.with_suffix(".json")).read_text())
        out[kind] = {"states": int(len(X)), "same_prediction": int((pa.predict(X) == pb.predict(X)).sum()),
                     "held_out_accuracy": [ma.get("held_out_accuracy"), mb.get("held_out_accuracy")]}
    return out


def check_dqn(new_models: Path, old_models: Path) -> dict:
    import pandas as pd

    from avlib.files import file_sha256

    a, b = new_models / "dqn", old_models / "dqn"
    if not (a / "dqn.pt").is_file():
        return {"status": "missing in the run"}
    ca, cb = pd.read_csv(a / "learning_curve.csv"), pd.read_csv(b / "learning_curve.csv")
    cols = [c for c in ("return", "steps", "success", "object", "epsilon", "loss") if c in ca and c in cb]
    n = min(len(ca), len(cb))
    agree = np.ones(n, bool)
    for c in cols:
        agree &= same(ca[c][:n], cb[c][:n])
    first = int(np.argmin(agree)) + 1 if not agree.all() else None
    return {"episodes": [int(len(ca)), int(len(cb))], "same_episodes": int(agree.sum()),
            "first_differing_episode": first,
            "same_weights_file": file_sha256(a / "dqn.pt") == file_sha256(b / "dqn.pt")}


def check_bench(new_bench: Path, old_bench: Path) -> dict:
    from avlib.study.store import load_results

    new, old = load_results(new_bench), load_results(old_bench)
    old = old[old["policy"].isin(set(new["policy"]))]
    cols = ["success", "steps", "path", "grasp_quality", "error"]
    res = compare(new, old, KEY_BENCH, cols)
    res["policies"] = sorted(set(new["policy"]))
    return res


def check_trials(new_bench: Path, old_bench: Path) -> dict:
    import pandas as pd

    a, b = new_bench / "trials.parquet", old_bench / "trials.parquet"
    if not a.is_file():
        return {"status": "missing in the run"}
    cols = ["yaw_deg", "success", "steps", "grasp_quality", "lift", "rotate", "shake", "failed_stage"]
    return compare(pd.read_parquet(a), pd.read_parquet(b), KEY_TRIALS, cols)


def data_seconds(new_models: Path) -> dict:
    """The data stage's poses: count and their summed seconds (per core) from the generation store."""
    from avlib.study.store import load_results

    gen = new_models / "ssl" / "gen"
    if not gen.is_dir():
        return {}
    df = load_results(gen, decode=False)
    return {"poses": int(len(df)), "pose_seconds_sum": round(float(df["time_s"].astype(float).sum()), 1),
            "pose_seconds_median": round(float(df["time_s"].astype(float).median()), 2)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=Path, help="the --out folder of a full-size reproduce run")
    ap.add_argument("--committed-models", type=Path, default=Path("results/models"))
    ap.add_argument("--committed-bench", type=Path, default=Path("results/paper12"))
    a = ap.parse_args(argv)
    state_file = a.run / "reproduce.json"
    if not state_file.is_file():
        print(f"error: {state_file} not found: give the --out folder of a `python -m avlib reproduce` run",
              file=sys.stderr)
        return 2
    state = json.loads(state_file.read_text())
    models, bench = a.run / "models", a.run / "paper12"
    print("seconds per stage (reproduce.json; a resumed stage: its last segment only):")
    for stage, rec in state.get("stages", {}).items():
        print(f"  {stage:7s} {rec.get('seconds', float('nan')):8.1f} s  finished {rec.get('finished', '?')}")
    print("data stage poses:", data_seconds(models))
    checks = {"data": lambda: check_data(models, a.committed_models),
              "fit": lambda: check_fit(models, a.committed_models),
              "dqn": lambda: check_dqn(models, a.committed_models),
              "bench": lambda: check_bench(bench, a.committed_bench),
              "table2": lambda: check_trials(bench, a.committed_bench)}
    for name, fn in checks.items():
        if name not in state.get("stages", {}):
            print(f"{name}: not finished in this run, skipped")
            continue
        print(f"{name}:", json.dumps(fn(), default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
