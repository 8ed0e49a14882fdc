"""benchmarks/reproduce_check.py: the stage-by-stage comparison of a reproduce run with the committed results."""
from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest
from _benchmarks import load_benchmark

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def rc():
    return load_benchmark("reproduce_check")


def test_compare_matches_by_key_and_finds_each_difference(rc):
    old = pd.DataFrame({"k": [1, 2, 3, 4], "label": [0, 1, 2, 3], "q": [1.0, 2.0, float("nan"), 4.0],
                        "path": [[1, 2], [3], [], [5]]})
    new = old.iloc[[3, 2, 1, 0]].copy()  # another order: rows are matched by key, not position
    new.loc[new["k"] == 2, "q"] = 2.0 + 1e-6  # over the 1e-9 tolerance
    new.loc[new["k"] == 4, "path"] = pd.Series([[5, 6]], index=new.index[new["k"] == 4])
    new = pd.concat([new[new["k"] != 1], pd.DataFrame({"k": [9], "label": [0], "q": [0.0], "path": [[0]]})])
    res = rc.compare(new, old, ["k"], ["label", "q", "path"])
    assert (res["matched"], res["only_new"], res["only_old"]) == (3, 1, 1)
    assert res["per_column"] == {"label": 3, "q": 2, "path": 2}  # NaN == NaN; k=2's q and k=4's path differ
    assert res["identical"] == 1 and not rc.agrees(res)  # k=3 only
    same = rc.compare(old, old.copy(), ["k"], ["label", "q", "path"])
    assert rc.agrees(same) and same["identical"] == 4
    gone = rc.compare(old, old.drop(columns="path"), ["k"], ["label", "q", "path"])
    assert gone["missing_columns"] == ["path"] and gone["identical"] == 0 and not rc.agrees(gone)
    with pytest.raises(pd.errors.MergeError):  # a duplicated key would pair rows many to many
        rc.compare(pd.concat([old, old]), old, ["k"], ["label"])


def test_same_compares_arrays_by_value_and_numbers_to_1e9(rc):
    import numpy as np

    a = [np.arange(2000.0), np.array([1.0, 2.0]), 1.0, float("inf"), float("nan"), "x", 3]
    b = [np.r_[np.arange(1999.0), 5.0], np.array([1.0, 2.0]), 1.0 + 1e-12, float("inf"), 1.0, [1], 3.0]
    # a difference hidden in the middle of a long array (numpy's str would print "...") is found
    assert rc.same(a, b).tolist() == [False, True, True, True, False, False, True]
    # numbers inside a stored grasp (dict of lists) agree to 1e-9 too; tol=0 still sees their last bits
    g = {"contacts": [[0.1, 0.2, 0.3]], "hand_pose": np.eye(2), "rank": 3, "kind": "pair"}
    near = {**g, "contacts": [[0.1, 0.2 + 2.8e-14, 0.3]]}
    far = {**g, "contacts": [[0.1, 0.2 + 1e-6, 0.3]]}
    other = [{**g, "kind": "thin"}, {**g, "rank": 4}, {k: v for k, v in g.items() if k != "rank"},
             {**g, "contacts": [[0.1, 0.2]]}, {**g, "rank": "3"}]
    assert rc.same([g, g, g, *[g] * len(other)], [near, far, g, *other]).tolist() == [True, False, True] + \
        [False] * len(other)
    assert rc.same([g, g], [near, {**g, "hand_pose": np.eye(2).tolist()}], tol=0.0).tolist() == [False, True]


def test_committed_results_agree_with_themselves(rc, tmp_path):
    """A 'run' that is the committed results themselves agrees on every row of every stage."""
    run = tmp_path / "run"
    run.mkdir()
    (run / "models").symlink_to(ROOT / "results" / "models")
    (run / "paper12").symlink_to(ROOT / "results" / "paper12")
    models, bench = ROOT / "results" / "models", ROOT / "results" / "paper12"
    data = rc.check_data(run / "models", models)
    assert data["matched"] == data["identical"] == data["old"] > 20000 and data["only_new"] == 0
    fit = rc.check_fit(run / "models", models)
    assert all(fit[k]["same_prediction"] == fit[k]["states"] > 20000 for k in ("pca_lda", "pca_lr"))
    dqn = rc.check_dqn(run / "models", models)
    assert dqn["same_weights"] and dqn["first_differing_episode"] is None
    trials = rc.check_trials(run / "paper12", bench)
    assert trials["ok"] and trials["matched"] == trials["identical"] == 54
    assert data["ok"] and fit["ok"] and dqn["ok"]
    assert not rc.same_weights(models / "dqn" / "dqn.pt", models / "dqn_double" / "dqn.pt")
    rows = rc.check_bench(run / "paper12", bench)
    assert rows["ok"] and rows["matched"] == rows["identical"] == 12 * 100 * 9
    assert rc.check_bench(run / "paper12", bench, policies=["bfs", "no_such_policy"])["policies_missing_in_run"] \
        == ["no_such_policy"]


def test_refuses_a_folder_without_a_reproduce_record(rc, tmp_path, capsys):
    assert rc.main([str(tmp_path)]) == 2
    assert "reproduce.json not found" in capsys.readouterr().err
    (tmp_path / "reproduce.json").write_text(json.dumps({"stages": {}}))
    assert rc.main([str(tmp_path)]) == 1  # nothing finished: no agreement to report
    assert "not finished in this run" in capsys.readouterr().out
