"""Information gain's own lane and the comparison with the paper, on hand-made episode tables with known answers."""
import math
from pathlib import Path

import pandas as pd
import pytest

from avlib.metrics import comparison as C
from avlib.metrics import paper as P
from avlib.metrics.figures import figure10
from avlib.metrics.tables import PAPER_CLASSES, average_steps, per_object_bfs_ratios, policy_bfs_ratios, success_curves


def ep(obj, policy, ok, steps, eff=None):
    """One episode; effective_steps defaults to 0.995 per compass move (a 20-degree chord is < one arc)."""
    return {"object": obj, "policy": policy, "success": ok, "steps": steps,
            "effective_steps": 0.995 * steps if eff is None else eff}


def frame(rows):
    return pd.DataFrame(rows)


def lane_table():
    """Object a: BFS solves all 4 poses in 1 move; information gain solves 3 in one jump each but travels
    2.3, 0.9 and 3.5 steps' worth of distance, and fails one after 5 jumps (12 effective steps)."""
    rows = [ep("a", "bfs", True, 1) for _ in range(4)]
    rows += [ep("a", "random", True, 1), ep("a", "random", True, 2), ep("a", "random", False, 5),
             ep("a", "random", True, 3)]
    rows += [ep("a", "infogain", True, 1, 2.3), ep("a", "infogain", True, 1, 0.9), ep("a", "infogain", True, 1, 3.5),
             ep("a", "infogain", False, 5, 12.0)]
    return frame(rows)


def test_infogain_curve_is_over_effective_steps():
    c = success_curves(lane_table())
    ig = c[c["policy"] == "infogain"].set_index("step")
    assert ig["fraction"].tolist() == [0.0, 0.25, 0.25, 0.5, 0.75, 0.75]  # effective steps 0.9, 2.3, 3.5; a failure
    assert set(ig["unit"]) == {"effective steps"}
    r = c[c["policy"] == "random"].set_index("step")
    assert r["fraction"].tolist() == [0.0, 0.25, 0.5, 0.75, 0.75, 0.75] and set(r["unit"]) == {"moves"}
    moves = success_curves(lane_table(), measure="moves")  # the old behaviour: one jump = one step
    assert moves[moves["policy"] == "infogain"].set_index("step")["fraction"].tolist() == [0, .75, .75, .75, .75, .75]


def test_infogain_average_over_effective_steps():
    a = average_steps(lane_table()).set_index("policy")
    assert a.loc["infogain", "average_steps"] == pytest.approx((2.3 + 0.9 + 3.5 + 6) / 4)  # failure = 6
    assert a.loc["infogain", "unit"] == "effective steps" and a.loc["random", "unit"] == "moves"
    assert a.loc["random", "average_steps"] == pytest.approx((1 + 2 + 6 + 3) / 4)
    m = average_steps(lane_table(), measure="moves").set_index("policy")
    assert m.loc["infogain", "average_steps"] == pytest.approx((1 + 1 + 1 + 6) / 4)


def test_figure10_draws_infogain_dashed_over_effective_steps(tmp_path):
    fig = figure10(lane_table(), tmp_path / "f.png")
    lines = {ln.get_label(): ln for ln in fig.axes[0].get_lines()}
    assert set(lines) == {"bfs (1.0)", "random (3.0)", "infogain (effective steps) (3.2)"}
    ig = lines["infogain (effective steps) (3.2)"]
    assert ig.get_linestyle() == "--"
    assert [round(v, 6) for v in ig.get_ydata()] == [0.0, 0.25, 0.25, 0.5, 0.75, 0.75]
    assert lines["bfs (1.0)"].get_linestyle() == "-" and lines["random (3.0)"].get_linestyle() == "-"


def test_infogain_needs_effective_steps():
    with pytest.raises(ValueError, match="effective_steps"):
        success_curves(lane_table().drop(columns="effective_steps"))
    # without information gain the column is not needed
    assert len(success_curves(lane_table().drop(columns="effective_steps")[lambda d: d.policy != "infogain"]))


def test_figure11_has_no_infogain_row():
    df = lane_table()
    assert set(per_object_bfs_ratios(df)["policy"]) == {"random"}
    r = policy_bfs_ratios(df, classes={"a": "easy"})
    assert set(r["policy"]) == {"random"}
    assert r.set_index("step").loc[1, "ratio"] == pytest.approx(0.25)
    assert set(C.fig11_comparison(df, classes={"a": "easy"})["policy"]) == {"random"}


def ranked_table():
    """Objects 025_mug and 072-a_toy_airplane, 2 poses each; averages (failures = 6) by policy:
    bfs 1, heuristic3d (1 + 2 + 2 + 3) / 4 = 2, heuristic2d 2.5, brick (1 + 1 + 6 + 6) / 4 = 3.5, random 4.5,
    infogain in effective steps 1.2 (never ranked)."""
    plan = {"bfs": {"025_mug": [1, 1], "072-a_toy_airplane": [1, 1]},
            "heuristic3d": {"025_mug": [1, 2], "072-a_toy_airplane": [2, 3]},
            "heuristic2d": {"025_mug": [1, 1], "072-a_toy_airplane": [4, 4]},
            "brick": {"025_mug": [1, 1], "072-a_toy_airplane": [None, None]},
            "random": {"025_mug": [2, 4], "072-a_toy_airplane": [None, None]}}
    rows = [ep(o, p, s is not None, 5 if s is None else s) for p, d in plan.items() for o, ss in d.items() for s in ss]
    rows += [ep(o, "infogain", True, 1, 1.2) for o in ("025_mug", "072-a_toy_airplane") for _ in range(2)]
    return frame(rows)


def test_stepwise_ranking_leaves_out_infogain():
    rk = C.stepwise_ranking(ranked_table())
    assert list(rk["policy"]) == ["bfs", "heuristic3d", "heuristic2d", "brick", "random"]
    assert list(rk["average_steps"]) == pytest.approx([1.0, 2.0, 2.5, 3.5, 4.5])
    assert pd.isna(rk["rank"].iloc[0]) and list(rk["rank"].iloc[1:]) == [1, 2, 3, 4]
    assert list(rk["paper_place"].fillna("none")) == ["bound (oracle)", "1", "4", "none", "last (all beat it)"]


def test_average_steps_comparison_has_a_separate_effective_steps_lane():
    a = C.average_steps_comparison(ranked_table(), paper={("025", "heuristic3d"): 1.1})
    ig = a[a["policy"] == "infogain"]
    assert set(ig["unit"]) == {"effective steps"} and list(ig["average_steps"]) == pytest.approx([1.2, 1.2, 1.2])
    allo = a[a["object"] == C.ALL_OBJECTS].set_index("policy")
    assert allo.loc["brick", "average_steps"] == pytest.approx(3.5)
    p = a.set_index(["object", "policy"])["paper_average_steps"]
    assert p[("025_mug", "heuristic3d")] == 1.1 and math.isnan(p[("025_mug", "brick")])
    md = C.comparison_markdown(ranked_table())
    assert "| object | bfs | random | brick | heuristic2d | heuristic3d | infogain (effective steps) |" in md
    assert "| infogain |" not in md  # no ranking row, no Figure 11 row


def test_ranking_checks_state_what_holds():
    c = C.ranking_checks(ranked_table())["holds"].tolist()
    # 3D best; 3D (2.0) before 2D (2.5); all beat random; brick fails only 072-a; 3D best on 072-a and not on 025;
    # the table has no pose numbers, so the BFS bound cannot be checked
    assert c == ["yes", "yes", "yes", "yes", "yes", "n/a"]
    b = C.best_per_object(ranked_table()).set_index("object")
    assert b.loc["025_mug", "best"] == "brick,heuristic2d" and not b.loc["025_mug", "heuristic3d_best"]
    assert b.loc["072-a_toy_airplane", "heuristic3d_best"] and b["agrees"].all()
    # brick failing the mug (average 6 > random's 4.5) and heuristic2d solving the airplane in 1 move (average 1)
    df = ranked_table()
    df.loc[(df.policy == "brick") & (df.object == "025_mug"), "success"] = False
    df.loc[(df.policy == "heuristic2d") & (df.object == "072-a_toy_airplane"), "steps"] = 1
    c2 = C.ranking_checks(df)
    assert list(c2["holds"]) == ["no", "no", "no", "no", "no", "n/a"]
    assert c2["ours"].iloc[0].startswith("fewest: heuristic2d 1.00; heuristic3d 2.00 (rank 2 of 4)")
    assert "brick overall (6.00 vs 4.50)" in c2["ours"].iloc[2]
    assert "025_mug 0 %" in c2["ours"].iloc[3]
    assert "072-a_toy_airplane: ours best heuristic2d" in c2["ours"].iloc[4]


def test_ranking_checks_missing_policies_are_na():
    df = ranked_table()[lambda d: d.policy.isin(["bfs", "random"])]
    assert list(C.ranking_checks(df)["holds"]) == ["n/a", "n/a", "n/a", "n/a", "n/a", "n/a"]


def test_fig11_checks_hardest_object():
    df = ranked_table()
    c = C.fig11_checks(df).set_index("claim")
    # step 5: on 072-a random and brick solve 0 of BFS's 2, heuristic2d and heuristic3d all: 2 of 4 below 0.8 is
    # not "most"; on the mug nobody is below
    assert c["holds"].iloc[0] == "no" and "none" in c["ours"].iloc[0]
    assert c["holds"].iloc[1] == "yes"  # random/BFS at step 5: mug 1.0, airplane 0.0
    df.loc[(df.policy == "heuristic2d") & (df.object == "072-a_toy_airplane"), "success"] = False
    assert C.fig11_checks(df)["holds"].iloc[0] == "yes"  # now 3 of 4 are below 0.8 on 072-a only


def test_class_comparison_counts_agreement():
    rows = [ep(o, "bfs", True, 1) for o in ("003_cracker_box", "025_mug", "prism_6x6x6") for _ in range(2)]
    rows += [ep("003_cracker_box", "random", True, 1), ep("003_cracker_box", "random", True, 1),   # easy, paper hard
             ep("025_mug", "random", True, 1), ep("025_mug", "random", True, 2),                   # easy = paper
             ep("prism_6x6x6", "random", False, 5), ep("prism_6x6x6", "random", False, 5)]         # no paper class
    c = C.class_comparison(frame(rows)).set_index("object")
    assert c.loc["003_cracker_box", "agrees"] is False and c.loc["025_mug", "agrees"] is True
    assert c.loc["prism_6x6x6", "agrees"] is None and c.loc["prism_6x6x6", "class"] == "hard"
    assert C.agreement_line(c) == "1 of 2 agree"


def t1_table():
    """005 (in the paper's Table 1) and 003 (not): information gain eff 2.0 and 3.0; 3D heuristic 1 and 2 steps."""
    def row(obj, pol, steps, eff):
        return {**ep(obj, pol, True, steps, eff), "path": [[180.0, 25.7]] * (steps + 1), "policy_s": [1.0] * steps}
    return frame([row("005_tomato_soup_can", "infogain", 1, 2.0), row("005_tomato_soup_can", "heuristic3d", 1, 1.0),
                  row("003_cracker_box", "infogain", 1, 3.0), row("003_cracker_box", "heuristic3d", 2, 2.0)])


def test_table1_comparison_against_the_paper():
    t = C.table1_comparison(t1_table()).set_index("object")
    assert list(t.index) == ["003_cracker_box", "005_tomato_soup_can", "Average", "Average (paper's objects)"]
    a = t.loc["005_tomato_soup_can"]
    assert (a["nEffSteps"], a["paper_nEffSteps"], a["nSteps"], a["paper_nSteps"]) == (2.0, 2.3, 1.0, 1.0)
    assert a["steps_reduction_pct"] == pytest.approx(50.0) and a["paper_steps_reduction_pct"] == 57
    assert math.isnan(t.loc["003_cracker_box", "paper_nSteps"])
    assert t.loc["Average", "steps_reduction_pct"] == pytest.approx((50 + 100 / 3) / 2)
    assert t.loc["Average", "paper_steps_reduction_pct"] == 41 and t.loc["Average", "paper_time_reduction_pct"] == 73
    assert t.loc["Average (paper's objects)", "steps_reduction_pct"] == pytest.approx(50.0)
    assert t.loc["Average (paper's objects)", "paper_steps_reduction_pct"] == 57  # the paper's 005 alone
    chk = C.table1_checks(t.reset_index())
    assert chk["holds"].iloc[0] == "yes" and chk["ours"].iloc[0].startswith("on 2 of 2 objects, 42 %")


def test_paper_table1_reductions_follow_from_its_columns():
    # the paper's reductions are 1 - nSteps / nEffSteps and 1 - t_3D / t_IG, rounded; its averages 41 and 73
    for pre, (_, eff, n3, red, t_ig, t_3d, tred) in P.PAPER_TABLE1.items():
        assert abs(100 * (1 - n3 / eff) - red) < 1.0, pre
        assert abs(100 * (1 - t_3d / t_ig) - tred) < 1.0, pre
    assert round(sum(v[3] for v in P.PAPER_TABLE1.values()) / 9) == P.PAPER_TABLE1_AVERAGE["steps_reduction_pct"]
    assert round(sum(v[6] for v in P.PAPER_TABLE1.values()) / 9) == P.PAPER_TABLE1_AVERAGE["time_reduction_pct"]
    assert sorted(P.PAPER_3D_BEST + P.PAPER_3D_NOT_BEST) == sorted(PAPER_CLASSES)  # the 12 objects, once each


def test_manifest_commits_and_provenance():
    man = {"code_version": {"git": "bbb"}, "runs": [{"code_version": {"git": "aaa"}, "new_rows": 10},
                                                    {"code_version": {"git": "bbb"}, "new_rows": 0}]}
    assert C.manifest_commits(man) == ["aaa"]  # the second run wrote no rows
    man["runs"][1]["new_rows"] = 3
    assert C.manifest_commits(man) == ["aaa", "bbb"]
    assert C.manifest_commits(None) == []
    line = C.provenance(ranked_table(), "results/x", man)
    assert "`results/x`" in line and "commits `aaa`, `bbb` (rows from several commits)" in line
    assert "24 episodes: 2 objects x 6 policies" in line
    assert "commit unknown (no manifest.json)" in C.provenance(ranked_table(), "r", None)


def test_docs_list_the_encoded_table1():
    """docs/method.md M7.5 prints the paper's Table 1 as encoded in avlib.metrics.paper."""
    text = (Path(__file__).resolve().parents[1] / "docs" / "method.md").read_text()
    m75 = text[text.index("### M7.5"):]
    for pre, vals in P.PAPER_TABLE1.items():
        row = f"| {pre} | " + " | ".join(f"{v:g}" for v in vals) + " |"
        assert row in m75, row


def test_class_ratio_interval_is_the_sampling_noise_of_the_poses():
    """BFS solves all 100 poses by step 2; random solves exactly the even poses: ratio 0.5, and a 95 % bootstrap
    over poses spans about +-2 binomial standard errors (0.05), so it crosses the 0.40 boundary: hard/medium."""
    from avlib.metrics.tables import class_ratio_interval

    rows = []
    for k in range(100):
        rows.append({**ep("a", "bfs", True, 1), "pose_number": k})
        rows.append({**ep("a", "random", k % 2 == 0, 2 if k % 2 == 0 else 5), "pose_number": k})
    df = frame(rows)
    lo, hi = class_ratio_interval(df, "a")
    assert 0.38 <= lo <= 0.42 and 0.58 <= hi <= 0.62
    ivs, spans = C.class_intervals(df, C.class_comparison(df))
    assert spans == ["hard/medium"]
    same = frame([{**ep("b", p, True, 1), "pose_number": k} for k in range(20) for p in ("bfs", "random")])
    assert class_ratio_interval(same, "b") == (1.0, 1.0)
    assert math.isnan(class_ratio_interval(same, "nope")[0])


def test_bfs_bound_check_finds_the_pose_a_policy_beat():
    rows = [{**ep("a", "bfs", True, 2), "pose_number": 0}, {**ep("a", "random", True, 2), "pose_number": 0},
            {**ep("a", "bfs", True, 1), "pose_number": 1}, {**ep("a", "random", False, 5), "pose_number": 1},
            {**ep("a", "infogain", True, 1), "pose_number": 1}]  # information gain is not bounded by BFS
    claim, ours, holds = C.bfs_bound_check(frame(rows))
    assert holds == "yes" and ours.startswith("on 0 of 2 poses")
    rows[1] = {**ep("a", "random", True, 1), "pose_number": 0}
    claim, ours, holds = C.bfs_bound_check(frame(rows))
    assert holds == "no" and "a pose 0" in ours
    assert C.bfs_bound_check(frame([ep("a", "random", True, 1)]))[2] == "n/a"
