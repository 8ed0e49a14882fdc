"""Metrics on hand-made episode tables with known answers."""
import math

import numpy as np
import pandas as pd
import pytest

from avlib.metrics.tables import (
    average_steps,
    classify_ratio,
    difficulty_classes,
    paper_class,
    per_object_bfs_ratios,
    policy_bfs_ratios,
    steps_ratio_interval,
    success_curves,
    table1,
    table2_sim,
)


def table():
    rows = [("a", "random", True, 0), ("a", "random", True, 2), ("a", "random", False, 5), ("a", "random", True, 5),
            ("a", "bfs", True, 1), ("a", "bfs", True, 1), ("a", "bfs", True, 2), ("a", "bfs", True, 1)]
    return pd.DataFrame(rows, columns=["object", "policy", "success", "steps"])


def test_success_curve_fractions():
    c = success_curves(table())
    r = c[c.policy == "random"].set_index("step")["fraction"]
    assert r.tolist() == [0.25, 0.25, 0.5, 0.5, 0.5, 0.75]
    b = c[c.policy == "bfs"].set_index("step")["fraction"]
    assert b.tolist() == [0.0, 0.75, 1.0, 1.0, 1.0, 1.0]
    assert set(c["n"]) == {4}


def test_failures_count_as_six():
    a = average_steps(table()).set_index("policy")
    assert a.loc["random", "average_steps"] == pytest.approx((0 + 2 + 6 + 5) / 4)
    assert a.loc["random", "success_rate"] == pytest.approx(0.75)
    assert a.loc["bfs", "average_steps"] == pytest.approx(1.25)


def test_missing_columns_error():
    with pytest.raises(ValueError, match="lacks column"):
        success_curves(pd.DataFrame({"object": ["a"]}))



def episodes(obj, policy, n, solved_at):
    """n episodes of obj/policy: the first len(solved_at) succeed after those steps, the rest fail (steps 5)."""
    rows = [(obj, policy, True, s) for s in solved_at]
    rows += [(obj, policy, False, 5)] * (n - len(solved_at))
    return rows


def frame(*groups):
    return pd.DataFrame([r for g in groups for r in g], columns=["object", "policy", "success", "steps"])


def test_classify_ratio_boundaries():
    assert classify_ratio(0.40) == "hard"
    assert classify_ratio(0.28 / 0.7) == "hard"  # 0.4000000000000001 in floating point
    assert classify_ratio(0.405) == "medium"  # the paper's gap 0.40-0.41 belongs to medium
    assert classify_ratio(0.41) == "medium"
    assert classify_ratio(0.80) == "medium"
    assert classify_ratio(0.81) == "easy"
    assert classify_ratio(1.3) == "easy"
    assert classify_ratio(float("nan")) == "undefined (BFS solved none by step 2)"


def test_difficulty_classes_boundary_objects():
    df = frame(episodes("a", "bfs", 10, [1] * 10), episodes("a", "random", 10, [2] * 4 + [3]),   # 0.40 -> hard
               episodes("b", "bfs", 10, [1] * 10), episodes("b", "random", 10, [1] * 8),          # 0.80 -> medium
               episodes("c", "bfs", 100, [2] * 100), episodes("c", "random", 100, [0] * 81),     # 0.81 -> easy
               episodes("d", "bfs", 10, [2] * 7), episodes("d", "random", 25, [1] * 7))          # 0.28/0.7 -> hard
    c = difficulty_classes(df).set_index("object")
    assert list(c.columns) == ["random_step2", "bfs_step2", "ratio", "class", "paper_class", "agrees"]
    assert c["agrees"].isna().all()  # none of a-d is a paper object
    assert c.loc["a", "ratio"] == pytest.approx(0.40) and c.loc["a", "class"] == "hard"
    assert c.loc["b", "ratio"] == pytest.approx(0.80) and c.loc["b", "class"] == "medium"
    assert c.loc["c", "ratio"] == pytest.approx(0.81) and c.loc["c", "class"] == "easy"
    assert c.loc["d", "random_step2"] == pytest.approx(0.28) and c.loc["d", "class"] == "hard"


def test_difficulty_classes_zero_bfs_is_undefined():
    # BFS solves nothing by step 2 (successes at step 3 and a failure); random solved one at step 2
    df = frame(episodes("e", "bfs", 3, [3, 3]), episodes("e", "random", 3, [2]),
               episodes("f", "bfs", 2, []), episodes("f", "random", 2, []))
    c = difficulty_classes(df).set_index("object")
    for obj in "ef":
        assert c.loc[obj, "bfs_step2"] == 0.0
        assert math.isnan(c.loc[obj, "ratio"])
        assert c.loc[obj, "class"] == "undefined (BFS solved none by step 2)"
    assert c.loc["e", "random_step2"] == pytest.approx(1 / 3)


def test_difficulty_classes_needs_random_and_bfs():
    with pytest.raises(ValueError, match="random"):
        difficulty_classes(frame(episodes("a", "bfs", 2, [1, 1])))
    df = frame(episodes("a", "bfs", 2, [1, 1]), episodes("a", "random", 2, [1]), episodes("b", "bfs", 2, [1]))
    c = difficulty_classes(df).set_index("object")
    assert c.loc["b", "class"] == "undefined (no random episodes)" and math.isnan(c.loc["b", "ratio"])


def test_paper_class_ids():
    assert paper_class("003_cracker_box") == "hard"
    assert paper_class("072-a_toy_airplane") == "hard"
    assert paper_class("025_mug") == "easy"
    assert paper_class("035_power_drill") == "medium"
    assert paper_class("prism_10x8x4") is None
    assert paper_class("057_racquetball") is None


def test_failure_never_counts_as_success_whatever_its_steps():
    df = frame([("a", "p", False, 0), ("a", "p", False, 1), ("a", "p", True, 1), ("a", "p", True, 3)])
    c = success_curves(df).set_index("step")["fraction"]
    assert c.tolist() == [0.0, 0.25, 0.25, 0.5, 0.5, 0.5]
    assert average_steps(df)["average_steps"].iloc[0] == pytest.approx((6 + 6 + 1 + 3) / 4)


def test_policy_bfs_ratios_mean_of_object_ratios():
    df = frame(episodes("h1", "bfs", 4, [1, 1, 2, 2]), episodes("h1", "p", 4, [1, 3, 3]),       # step1 .25/.5
               episodes("h2", "bfs", 2, [1, 1]), episodes("h2", "p", 2, [1, 1]),                 # step1 1/1
               episodes("h3", "bfs", 2, [2, 2]), episodes("h3", "p", 2, [1]),                    # BFS 0 at step 1
               episodes("e1", "bfs", 2, [1, 1]), episodes("e1", "p", 2, [1]))                    # easy .5
    classes = {"h1": "hard", "h2": "hard", "h3": "hard", "e1": "easy"}
    r = policy_bfs_ratios(df, (1, 3), classes=classes)
    assert list(r["class"].unique()) == ["easy", "hard"]  # class order easy, medium, hard
    h = r[(r["class"] == "hard") & (r["step"] == 1)].iloc[0]
    assert h["ratio"] == pytest.approx((0.5 + 1.0) / 2)
    assert h["ratio_of_means"] == pytest.approx(((0.25 + 1.0) / 2) / ((0.5 + 1.0) / 2))
    assert h["n_objects"] == 2 and h["n_undefined"] == 1 and h["objects"] == "h1,h2"
    h3 = r[(r["class"] == "hard") & (r["step"] == 3)].iloc[0]
    assert h3["ratio"] == pytest.approx((0.75 + 1.0 + 0.5) / 3) and h3["n_undefined"] == 0
    assert r[(r["class"] == "easy") & (r["step"] == 1)]["ratio"].iloc[0] == pytest.approx(0.5)
    assert "bfs" not in set(r["policy"])
    po = per_object_bfs_ratios(df, (1,))
    assert math.isnan(po[po.object == "h3"]["ratio"].iloc[0])


def test_policy_bfs_ratios_computed_classes_leave_out_undefined():
    df = frame(episodes("a", "bfs", 2, [1, 1]), episodes("a", "random", 2, [1, 1]),   # easy
               episodes("z", "bfs", 2, [3, 3]), episodes("z", "random", 2, [3]))      # undefined at step 2
    r = policy_bfs_ratios(df)
    assert set(r["class"]) == {"easy"} and set(r["objects"]) == {"a"}
    with pytest.raises(ValueError, match="bfs"):
        policy_bfs_ratios(frame(episodes("a", "random", 2, [1])))


def t1_rows():
    """Paper's 005 row (nEffSteps 2.3, nSteps 1 -> 57 %; 22 s vs 3 s -> 86 %) and a row with a 3D failure."""
    def ep(obj, pol, ok, steps, eff, pol_s, other=0.0):
        path = [[180.0, 25.7]] + [[float(i), 45.0] for i in range(steps)]
        return {"object": obj, "policy": pol, "success": ok, "steps": steps, "path": path, "effective_steps": eff,
                "policy_s": pol_s, "render_s": [other], "perception_s": [other], "grasp_s": [other]}
    return pd.DataFrame([
        ep("005", "infogain", True, 1, 2.0, [10.0]), ep("005", "infogain", True, 1, 2.6, [30.0, 4.0]),
        ep("005", "infogain", False, 6, 9.0, [100.0] * 6),          # left out: the original wrote successes only
        ep("005", "heuristic3d", True, 1, 1.0, [1.0, 2.0], 1.0), ep("005", "heuristic3d", True, 1, 1.0, [3.0], 1.0),
        ep("006", "infogain", True, 2, 2.1, [35.0]), ep("006", "infogain", True, 0, 0.0, [1.0]),
        ep("006", "heuristic3d", True, 1, 1.0, [5.0]), ep("006", "heuristic3d", False, 3, 3.0, [5.0, 5.0, 5.0]),
        ep("007", "infogain", True, 1, 1.0, [1.0]),                 # no heuristic3d: not in Table 1
    ])


def test_table1_numbers():
    t = table1(t1_rows()).set_index("object")
    assert list(t.index) == ["005", "006", "Average"]
    a = t.loc["005"]
    assert a["infogain_nVPs"] == pytest.approx(1.0)
    assert a["infogain_nEffSteps"] == pytest.approx(2.3)
    assert a["heuristic3d_nSteps"] == pytest.approx(1.0)
    assert a["steps_reduction_pct"] == pytest.approx(100 * (1 - 1 / 2.3))  # 56.5 -> the paper's 57
    assert a["infogain_time_s"] == pytest.approx(22.0) and a["heuristic3d_time_s"] == pytest.approx(3.0)
    assert a["time_reduction_pct"] == pytest.approx(100 * (1 - 3 / 22))  # 86.4 -> the paper's 86
    assert a["infogain_success_rate"] == pytest.approx(2 / 3) and a["infogain_n"] == 3
    b = t.loc["006"]
    assert b["infogain_nVPs"] == pytest.approx(1.0)  # (2 + 0) / 2
    assert b["infogain_nEffSteps"] == pytest.approx(1.05)
    assert b["heuristic3d_nSteps"] == pytest.approx((1 + 6) / 2)  # the failure counts as 6
    assert b["heuristic3d_time_s"] == pytest.approx((5 + 15) / 2)
    assert b["heuristic3d_success_rate"] == pytest.approx(0.5)
    avg = t.loc["Average"]
    assert avg["steps_reduction_pct"] == pytest.approx((100 * (1 - 1 / 2.3) + 100 * (1 - 3.5 / 1.05)) / 2)
    assert pd.isna(avg["infogain_nVPs"]) and pd.isna(avg["infogain_n"])


def test_table1_total_time_and_errors():
    t = table1(t1_rows(), time="total", average_row=False).set_index("object")
    assert "Average" not in t.index
    assert t.loc["005", "heuristic3d_time_s"] == pytest.approx((3 + 3) / 2 + 3.0)  # + render/perception/grasp
    with pytest.raises(ValueError, match="heuristic3d"):
        table1(t1_rows()[lambda d: d.policy != "heuristic3d"])
    with pytest.raises(ValueError, match="effective_steps"):
        table1(t1_rows().drop(columns="effective_steps"))
    with pytest.raises(ValueError, match="time"):
        table1(t1_rows(), time="wall")


def trials():
    cols = ["object", "pose_label", "policy", "seed", "success", "steps", "grasp_quality", "lift", "rotate", "shake",
            "failed_stage"]
    rows = [("008", "1", "heuristic3d", 0, True, 3, 160.0, True, True, True, None),
            ("008", "1", "heuristic3d", 1, True, 2, 170.0, True, False, False, "rotate"),
            ("008", "1", "heuristic3d", 2, False, 6, float("nan"), None, None, None, None),
            ("008", "1", "heuristic3d", 3, True, 4, 150.0, False, False, False, "lift"),
            ("008", "1", "heuristic3d", 4, True, 3, 160.0, True, False, False, "rotate"),
            ("008", "1", "dqn", 0, False, 6, float("nan"), None, None, None, None),
            ("008", "1", "dqn", 1, False, 6, float("nan"), None, None, None, None)]
    return pd.DataFrame(rows, columns=cols)


def test_table2_sim():
    t = table2_sim(trials()).set_index("policy")
    assert list(t.index) == ["heuristic3d", "dqn"]
    h = t.loc["heuristic3d"]
    assert h["n_trials"] == 5 and h["success_pct"] == pytest.approx(80.0)
    assert h["avg_steps"] == pytest.approx(3.0) and h["avg_grasp_quality"] == pytest.approx(160.0)
    assert h["lift_pct"] == pytest.approx(75.0)
    assert h["rotation_pct"] == pytest.approx(25.0) and h["shaking_pct"] == pytest.approx(25.0)
    assert h["most_common_failure"] == "rotate" and h["failures"] == "rotate:2, lift:1"
    d = t.loc["dqn"]
    assert d["success_pct"] == 0.0 and np.isnan(d["avg_steps"]) and np.isnan(d["lift_pct"])
    assert pd.isna(d["most_common_failure"]) and d["failures"] == ""


def test_table2_missing_columns():
    with pytest.raises(ValueError, match=r"\['lift', 'shake'\]"):
        table2_sim(trials().drop(columns=["lift", "shake"]))


def _pair_table(ref_steps: dict, pol_steps: dict) -> pd.DataFrame:
    """Episodes of "ref" and "pol": {object: [steps per pose]} (0 = failure)."""
    rows = []
    for name, table in (("ref", ref_steps), ("pol", pol_steps)):
        for obj, steps in table.items():
            rows += [{"object": obj, "pose_number": i, "policy": name, "success": s > 0, "steps": s}
                     for i, s in enumerate(steps)]
    return pd.DataFrame(rows)


def test_steps_ratio_interval_is_the_ratio_of_per_object_means():
    # ref: 1 step everywhere; pol: a failure (6) on object a's second pose, 2 steps elsewhere;
    # object b has 4 poses, a has 2: the average is over objects, not episodes
    ref = {"a": [1, 1], "b": [1, 1, 1, 1]}
    pol = {"a": [2, 0], "b": [2, 2, 2, 2]}
    ratio, lo, hi = steps_ratio_interval(_pair_table(ref, pol), "pol", "ref", n_boot=500)
    assert ratio == pytest.approx(((2 + 6) / 2 + 2) / 2 / 1.0)
    assert 2.0 <= lo < ratio < hi <= 4.0  # a resample of a holds 0, 1 or 2 failures


def test_steps_ratio_interval_pairs_the_policies_and_resamples_within_objects():
    # pol takes twice ref's steps on every pose while ref varies between poses: a paired resample always gives
    # exactly 2, an unpaired one would not
    assert steps_ratio_interval(_pair_table({"a": [1, 2, 1, 2, 1]}, {"a": [2, 4, 2, 4, 2]}), "pol", "ref"
                                ) == pytest.approx((2.0, 2.0, 2.0))
    # every pose of an object alike, objects unlike: resampled within objects there is nothing to vary (pooled
    # over objects, the share of a and b would)
    t = _pair_table({"a": [1] * 4, "b": [1] * 4}, {"a": [1] * 4, "b": [3] * 4})
    assert steps_ratio_interval(t, "pol", "ref") == pytest.approx((2.0, 2.0, 2.0))


def test_steps_ratio_interval_refuses_what_it_cannot_compare():
    t = _pair_table({"a": [1], "b": [1]}, {"a": [2], "b": [2]})
    with pytest.raises(ValueError, match="both"):
        steps_ratio_interval(t, "other", "ref")
    with pytest.raises(ValueError, match="pose_number"):
        steps_ratio_interval(t.drop(columns="pose_number"), "pol", "ref")
    with pytest.raises(ValueError, match="different objects.*b"):
        steps_ratio_interval(t[~((t["policy"] == "pol") & (t["object"] == "b"))], "pol", "ref")
    with pytest.raises(ValueError, match="jumps"):
        steps_ratio_interval(t.replace({"policy": {"pol": "infogain"}}), "infogain", "ref")
    with pytest.raises(ValueError, match="level"):
        steps_ratio_interval(t, "pol", "ref", level=95)
