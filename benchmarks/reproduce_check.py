"""Compare a full-size `python -m avlib reproduce --out DIR` run with the committed results, stage by stage.

A fresh full run from a clean clone should give what the repository holds: the same training rows
(results/models/ssl/data.parquet), the same fitted pipelines (their predictions on every committed state), the
same Q-network training (learning curve and weights), the same benchmark rows for the policies it ran
(results/paper12) and the same Table 2 trials. This script counts what agrees, prints the wall seconds per stage
recorded in DIR/reproduce.json (all of a resumed stage's segments) and ends with a verdict: exit 0 when every
stage finished and agrees on every row and column, 1 otherwise. It reads files only (under a minute of CPU).

Rows are matched by key, never by position: training rows by (object, pose_number, home_node), benchmark rows by
(object, pose_number, policy), trials by (object, pose_label, policy, seed). Numbers agree to 1e-9, also inside a
stored grasp (contacts, hand pose): the last bits of a float can differ between CPUs (numpy picks its vector code
at run time). A run at 8d34cc8 on another machine than the one that made the committed rows (AMD EPYC, family 26)
gave 60 of 10 800 benchmark grasps that differ by at most 2.8e-14, every other column the same. "identical_bitwise"
counts the rows equal without any tolerance.

A resumed stage's "seconds" add up its segments ("segments" of them; runs from before that record existed kept
only the last segment's). The data stage's poses also carry their own seconds (`time_s`, per worker process: their
sum over the workers is about the stage's wall time).

Usage: python benchmarks/reproduce_check.py DIR [--committed-models results/models] [--committed-bench
       results/paper12]
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Iterable

import numpy as np

from avlib.reproduce import describe_machine

if TYPE_CHECKING:
    import pandas as pd

KEY_DATA = ["object", "pose_number", "home_node"]
KEY_BENCH = ["object", "pose_number", "policy"]
KEY_TRIALS = ["object", "pose_label", "policy", "seed"]  # three seeded trials per pose and policy


def _plain(x: object) -> object:
    return x.tolist() if isinstance(x, np.ndarray) else x


def _number(x: object) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, (bool, np.bool_))


def _agree(x: object, y: object, tol: float) -> bool:
    """x and y equal, numbers within `tol` at any depth (NaN == NaN, inf == inf): lists and tuples item by item,
    dicts key by key, anything else by value."""
    if _number(x) and _number(y):
        fx, fy = float(x), float(y)
        return (np.isnan(fx) and np.isnan(fy)) or fx == fy or abs(fx - fy) <= tol
    if isinstance(x, (list, tuple)) and isinstance(y, (list, tuple)):
        return len(x) == len(y) and all(_agree(_plain(u), _plain(v), tol) for u, v in zip(x, y))
    if isinstance(x, dict) and isinstance(y, dict):
        return x.keys() == y.keys() and all(_agree(_plain(x[k]), _plain(y[k]), tol) for k in x)
    if _number(x) or _number(y) or isinstance(x, (list, tuple, dict)) or isinstance(y, (list, tuple, dict)):
        return False
    return json.dumps(x, default=str, sort_keys=True) == json.dumps(y, default=str, sort_keys=True)


def same(a: Iterable, b: Iterable, tol: float = 1e-9) -> np.ndarray:
    """Elementwise agreement of two columns: numbers to `tol` (1e-9; NaN == NaN, inf == inf), also inside lists,
    arrays and dicts (a stored grasp: contacts, hand pose, ...), anything else (strings) by value. `tol=0` asks for
    the same numbers exactly."""
    a, b = [_plain(x) for x in a], [_plain(x) for x in b]
    return np.array([_agree(x, y, tol) for x, y in zip(a, b)], bool)


def compare(new: pd.DataFrame, old: pd.DataFrame, key: list[str], columns: list[str]) -> dict:
    """Rows of `new` matched with `old` by `key` (unique on both sides), per column how many of those agree, how
    many agree on every column (a column missing on either side makes none identical), and the keys only one side
    has."""
    m = new.merge(old, on=key, how="outer", suffixes=("", "_old"), indicator=True, validate="one_to_one")
    both = m[m["_merge"] == "both"]
    missing = [c for c in columns if c not in new or c not in old]
    masks = {c: same(both[c], both[c + "_old"]) for c in columns if c not in missing}
    agree = {c: int(ok.sum()) for c, ok in masks.items()}
    all_ok = np.full(len(both), not missing)
    exact = np.full(len(both), not missing)
    for c, ok in masks.items():
        all_ok &= ok
        exact &= ok & same(both[c], both[c + "_old"], tol=0.0)
    return {"new": int(len(new)), "old": int(len(old)), "matched": int(len(both)),
            "only_new": int((m["_merge"] == "left_only").sum()), "only_old": int((m["_merge"] == "right_only").sum()),
            "identical": int(all_ok.sum()), "identical_bitwise": int(exact.sum()), "per_column": agree,
            "missing_columns": missing}


def agrees(res: dict) -> bool:
    """Whether a `compare` result holds the same rows on both sides, identical in every column."""
    return (not res["missing_columns"] and res["only_new"] == 0 and res["only_old"] == 0
            and res["identical"] == res["matched"] == res["new"] == res["old"])


def check_data(new_models: Path, old_models: Path) -> dict:
    """The training table (models/ssl/data.parquet): every row and column."""
    import pandas as pd

    from avlib.learning.selfsup import KNOWN_COLUMNS, STATE_COLUMNS

    new = pd.read_parquet(new_models / "ssl" / "data.parquet")
    old = pd.read_parquet(old_models / "ssl" / "data.parquet")
    cols = ["pose_index", "yaw_deg", "home_depth", "label", "steps", "quality", "home_path", "path_dirs",
            *KNOWN_COLUMNS, *STATE_COLUMNS]
    res = compare(new, old, KEY_DATA, cols)
    return {**res, "ok": agrees(res)}


def check_fit(new_models: Path, old_models: Path) -> dict:
    """Per pipeline: its predictions on every committed training state, new model against committed model."""
    import pandas as pd

    from avlib.learning.selfsup import STATE_COLUMNS
    from avlib.policies.models import load_ssl_model

    X = pd.read_parquet(old_models / "ssl" / "data.parquet")[list(STATE_COLUMNS)].to_numpy()
    out: dict = {"ok": True}
    for kind in ("pca_lda", "pca_lr"):
        a, b = new_models / "ssl" / f"{kind}.joblib", old_models / "ssl" / f"{kind}.joblib"
        if not a.is_file():
            out[kind], out["ok"] = "missing in the run", False
            continue
        same_pred = int((load_ssl_model(kind, a).predict(X) == load_ssl_model(kind, b).predict(X)).sum())
        acc = [json.loads(p.with_suffix(".json").read_text()).get("held_out_accuracy") for p in (a, b)]
        out[kind] = {"states": int(len(X)), "same_prediction": same_pred, "held_out_accuracy": acc}
        out["ok"] &= same_pred == len(X) and acc[0] == acc[1]
    return out


def check_dqn(new_models: Path, old_models: Path) -> dict:
    """The Q-network's training: its learning curve episode by episode (wall times aside) and its weights."""
    import pandas as pd

    from avlib.files import file_sha256

    a, b = new_models / "dqn", old_models / "dqn"
    if not (a / "dqn.pt").is_file():
        return {"status": "missing in the run", "ok": False}
    ca, cb = pd.read_csv(a / "learning_curve.csv"), pd.read_csv(b / "learning_curve.csv")
    cols = ["return", "steps", "success", "object", "epsilon", "loss"]
    missing = [c for c in cols if c not in ca or c not in cb]
    n = min(len(ca), len(cb))
    agree = np.full(n, not missing)
    for c in cols:
        if c not in missing:
            agree &= same(ca[c][:n], cb[c][:n])
    first = int(np.argmin(agree)) + 1 if not agree.all() else (n + 1 if len(ca) != len(cb) else None)
    weights = same_weights(a / "dqn.pt", b / "dqn.pt")
    return {"episodes": [int(len(ca)), int(len(cb))], "same_episodes": int(agree.sum()),
            "first_differing_episode": first, "missing_columns": missing, "same_weights": weights,
            "same_file": file_sha256(a / "dqn.pt") == file_sha256(b / "dqn.pt"), "ok": first is None and weights}


def same_weights(a: Path, b: Path) -> bool:
    """Whether two saved Q-networks hold bit-identical tensors (the files also hold their training's wall time and
    date, so their bytes differ between runs)."""
    import torch

    sa, sb = (torch.load(p, map_location="cpu", weights_only=False)["state_dict"] for p in (a, b))
    return sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


def check_bench(new_bench: Path, old_bench: Path, policies: Iterable[str] | None = None) -> dict:
    """Benchmark rows of `policies` (default: those `reproduce` runs at full size) in the run against the committed
    rows of the same policies; a policy the run lacks is reported (and fails), other policies in it are listed."""
    from avlib.study.store import load_results

    if policies is None:
        from avlib.study import presets

        policies = presets.benchmark(False).policies
    want = set(policies)
    new, old = load_results(new_bench), load_results(old_bench)
    extra = sorted(set(new["policy"]) - want)  # added to the run's store by hand: not compared
    new, old = new[new["policy"].isin(want)], old[old["policy"].isin(want)]
    cols = ["pose_index", "yaw_deg", "seed", "success", "steps", "path", "effective_steps", "grasp_quality",
            "grasp_width", "grasp", "error"]
    res = compare(new, old, KEY_BENCH, cols)
    res["policies_missing_in_run"] = sorted(want - set(new["policy"]))
    res["policies_not_compared"] = extra
    return {**res, "ok": agrees(res) and not res["policies_missing_in_run"]}


def check_trials(new_bench: Path, old_bench: Path) -> dict:
    """Table 2's trials (trials.parquet) by (object, pose, policy, seed), their times aside."""
    import pandas as pd

    a, b = new_bench / "trials.parquet", old_bench / "trials.parquet"
    if not a.is_file():
        return {"status": "missing in the run", "ok": False}
    cols = ["yaw_deg", "success", "steps", "grasp_quality", "lift", "rotate", "shake", "failed_stage", "reason"]
    res = compare(pd.read_parquet(a), pd.read_parquet(b), KEY_TRIALS, cols)
    return {**res, "ok": agrees(res)}


def data_seconds(new_models: Path) -> dict:
    """The data stage's poses: their count, and the sum and median of their seconds (per worker process)."""
    from avlib.study.store import load_results

    gen = new_models / "ssl" / "gen"
    if not gen.is_dir():
        return {}
    t = load_results(gen, decode=False)["time_s"].astype(float)
    return {"poses": int(len(t)), "pose_seconds_sum": round(float(t.sum()), 1),
            "pose_seconds_median": round(float(t.median()), 2)}


def main(argv: list[str] | None = None) -> int:
    """Print the stage times and each stage's comparison; 0 when all agree, 1 when any differs, 2 on bad input."""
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
    stages = state.get("stages", {})
    models, bench = a.run / "models", a.run / "paper12"
    print("wall seconds per stage (reproduce.json; a resumed stage: all its segments):")
    for stage, rec in stages.items():
        print(f"  {stage:7s} {rec.get('seconds', float('nan')):8.1f} s in {rec.get('segments', '?')} segment(s), "
              f"finished {rec.get('finished', '?')}")
    print(f"  in all  {sum(float(r.get('seconds', 0)) for r in stages.values()):8.1f} s")
    machines = {describe_machine(r["machine"]) for r in stages.values() if isinstance(r.get("machine"), dict)}
    print("  machine:", "; ".join(sorted(machines)) if machines else "not recorded (a run before the record held it)")
    for stage, rec in (state.get("running") or {}).items():
        print(f"  {stage:7s} begun, not finished ({rec.get('seconds')} s in its last segment)")
    print("data stage poses:", data_seconds(models))
    checks = {"data": lambda: check_data(models, a.committed_models),
              "fit": lambda: check_fit(models, a.committed_models),
              "dqn": lambda: check_dqn(models, a.committed_models),
              "bench": lambda: check_bench(bench, a.committed_bench),
              "table2": lambda: check_trials(bench, a.committed_bench)}
    ok = True
    for name, fn in checks.items():
        if name not in stages:
            print(f"{name}: not finished in this run")
            ok = False
            continue
        res = fn()
        ok &= bool(res["ok"])
        print(f"{name}:", json.dumps(res, default=str))
    print("verdict:", "the run agrees with the committed results on every stage" if ok else
          "the run differs from the committed results, or has not finished (above)")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
