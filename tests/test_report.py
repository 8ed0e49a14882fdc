"""Figures and the `report` command on small hand-made result folders."""
from __future__ import annotations

import pandas as pd
import pytest

from avlib.cli import main
from avlib.metrics.figures import figure10, figure11, table_figure
from avlib.metrics.report import to_markdown
from avlib.metrics.tables import policy_bfs_ratios

PNG = b"\x89PNG\r\n\x1a\n"
START = [180.0, 25.714286]


def ep(obj, policy, pose, ok, steps):
    path = [START] + [[180.0 + 20.0 * (i + 1), 25.714286] for i in range(steps)]
    return {"key": f"{obj}|{pose}|{policy}", "object": obj, "pose_index": 0, "pose_number": pose,
            "yaw_deg": 45.0 * pose, "policy": policy, "seed": pose, "success": ok, "steps": steps, "path": path,
            "grasp_quality": 160.0 if ok else float("nan"), "effective_steps": 0.99 * steps,
            "render_s": [0.01] * (steps + 1), "perception_s": [0.02] * (steps + 1), "grasp_s": [0.03] * (steps + 1),
            "policy_s": [0.1] * steps, "error": ""}


def episodes(policies=("random", "bfs", "heuristic3d", "infogain"),
             objects=("003_cracker_box", "025_mug", "035_power_drill")) -> pd.DataFrame:
    plan = {  # steps of the 4 poses, None = failure (recorded with 5 steps)
        "003_cracker_box": {"bfs": [1, 2, 2, 2], "random": [2, None, None, 4], "heuristic3d": [2, 2, 3, None],
                            "infogain": [1, 1, 2, 2]},
        "025_mug": {"bfs": [1, 1, 1, 1], "random": [1, 1, 1, 2], "heuristic3d": [1, 1, 1, 1],
                    "infogain": [1, 1, 1, 1]},
        "035_power_drill": {"bfs": [1, 1, 2, 2], "random": [1, 2, 3, None], "heuristic3d": [1, 2, 2, 3],
                            "infogain": [1, 1, 1, 2]},
    }
    rows = [ep(o, p, i, s is not None, 5 if s is None else s)
            for o in objects for p in policies for i, s in enumerate(plan[o][p])]
    return pd.DataFrame(rows)


def write_results(d, df):
    d.mkdir(parents=True, exist_ok=True)
    df.to_parquet(d / "part-0000.parquet")
    return d


def trials():
    return pd.DataFrame({"object": ["025_mug"] * 3, "pose_label": ["1"] * 3, "policy": ["heuristic3d"] * 3,
                         "seed": [0, 1, 2], "success": [True, True, False], "steps": [1, 2, 6],
                         "grasp_quality": [180.0, 170.0, float("nan")], "lift": [True, True, None],
                         "rotate": [True, False, None], "shake": [True, False, None],
                         "failed_stage": [None, "rotate", None]})


def is_png(p):
    return p.is_file() and p.stat().st_size > 1000 and p.read_bytes()[:8] == PNG


def test_figure10_panels_and_legend(tmp_path):
    df = episodes()
    fig = figure10(df, tmp_path / "f10.png", ncols=2)  # 3 objects on a 2x2 grid: the spare axes are removed
    assert len(fig.axes) == 3
    assert is_png(tmp_path / "f10.png")
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    # 003, failures = 6; information gain over effective steps (0.99 per jump here: (2 x 0.99 + 2 x 1.98) / 4)
    assert labels == ["bfs (1.8)", "random (4.5)", "heuristic3d (3.2)", "infogain (effective steps) (1.5)"]
    assert [ln.get_linestyle() for ln in fig.axes[0].get_lines()] == ["-", "-", "-", "--"]
    colours = {ax.get_lines()[1].get_color() for ax in fig.axes}  # random is the same colour in every panel
    assert len(colours) == 1
    lines = fig.axes[1].get_lines()
    assert [round(v, 6) for v in lines[0].get_ydata()] == [0.0, 1.0, 1.0, 1.0, 1.0, 1.0]  # 025 BFS


def test_figure11_two_step_panels(tmp_path):
    r = policy_bfs_ratios(episodes(), (1, 3), classes="paper")
    fig = figure11(r, tmp_path / "f11.png")
    assert len(fig.axes) == 2
    assert [ax.get_title() for ax in fig.axes] == ["Step 1", "Step 3"]
    # 3 classes x 2 step-wise non-BFS policies (random, heuristic3d) per panel: information gain has no bars
    assert all(len(ax.patches) == 6 for ax in fig.axes)
    assert "infogain" not in set(r["policy"])
    assert [t.get_text() for t in fig.axes[-1].get_legend().get_texts()] == ["random", "heuristic3d"]
    assert is_png(tmp_path / "f11.png")
    with pytest.raises(ValueError, match="missing column"):
        figure11(pd.DataFrame({"class": ["hard"]}))


def test_table_figure(tmp_path):
    fig = table_figure(pd.DataFrame({"a": [1.234, float("nan")], "b": ["x", None]}), "T", tmp_path / "t.png")
    assert is_png(tmp_path / "t.png") and len(fig.axes) == 1


def test_markdown():
    md = to_markdown(pd.DataFrame({"a": [1.0, float("nan")], "b": ["x|y", None]}))
    assert md.splitlines() == ["| a | b |", "|---|---|", "| 1.00 | x\\|y |", "| – | – |"]


def test_report_writes_everything(tmp_path, capsys):
    d = write_results(tmp_path / "res", episodes())
    trials().to_parquet(d / "trials.parquet")
    figs = tmp_path / "figs"
    assert main(["report", str(d), "--figures", str(figs)]) == 0
    out = capsys.readouterr().out
    for name in ("success_curves", "classes", "table1", "table2", "fig11_ratios", "average_steps"):
        assert (d / f"{name}.csv").stat().st_size > 0 and (d / f"{name}.md").read_text().count("|") > 4, name
    for name in ("fig10", "fig11", "classes", "table1", "table2"):
        assert is_png(figs / f"{name}.png"), name
    assert "infogain" not in set(pd.read_csv(d / "fig11_ratios.csv")["policy"])
    assert (d / "comparison.md").read_text().startswith("# Results vs the paper")
    assert str(figs) in out and str(d) in out
    c = pd.read_csv(d / "success_curves.csv")
    assert list(c.columns) == ["object", "policy", "step", "fraction", "unit"] and len(c) == 3 * 4 * 6
    assert set(c.loc[c["policy"] == "infogain", "unit"]) == {"effective steps"}
    assert set(c.loc[c["policy"] != "infogain", "unit"]) == {"moves"}
    k = pd.read_csv(d / "classes.csv").set_index("object")
    assert list(k.columns) == ["random_step2", "bfs_step2", "ratio", "class", "paper_class", "agrees"]
    assert list(k["agrees"]) == [True, True, True]  # 003 hard, 025 easy, 035 medium: as in the paper
    assert k.loc["003_cracker_box", "ratio"] == pytest.approx(0.25 / 1.0)
    assert k.loc["003_cracker_box", "class"] == "hard" and k.loc["025_mug", "class"] == "easy"
    assert k.loc["035_power_drill", "class"] == "medium"  # 0.5 / 1.0
    t1 = pd.read_csv(d / "table1.csv")
    assert list(t1["object"]) == ["003_cracker_box", "025_mug", "035_power_drill", "Average"]
    t2 = pd.read_csv(d / "table2.csv")
    assert t2["success_pct"].iloc[0] == pytest.approx(200 / 3) and t2["most_common_failure"].iloc[0] == "rotate"


def test_report_without_bfs_skips_fig11(tmp_path, capsys):
    d = write_results(tmp_path / "res", episodes(policies=("random", "heuristic3d")))
    assert main(["report", str(d), "--figures", str(tmp_path / "figs")]) == 0
    out = capsys.readouterr().out
    assert "fig11.png skipped" in out and "classes.csv skipped" in out and "table1 skipped" in out
    assert is_png(tmp_path / "figs" / "fig10.png") and not (tmp_path / "figs" / "fig11.png").exists()
    assert not (d / "classes.csv").exists() and not (d / "table1.csv").exists()


def test_report_paper_classes_need_only_bfs(tmp_path, capsys):
    d = write_results(tmp_path / "res", episodes(policies=("bfs", "heuristic3d")))
    assert main(["report", str(d), "--figures", str(tmp_path / "f"), "--classes", "paper"]) == 0
    assert is_png(tmp_path / "f" / "fig11.png")


@pytest.mark.parametrize("case", ["missing", "empty", "columns", "trials"])
def test_report_errors_exit_2_without_traceback(tmp_path, capsys, case):
    d = tmp_path / "res"
    if case == "empty":
        d.mkdir()
    elif case == "columns":
        write_results(d, episodes().drop(columns=["success"]))
    elif case == "trials":
        write_results(d, episodes())
        trials().drop(columns=["lift"]).to_parquet(d / "trials.parquet")
    assert main(["report", str(d), "--figures", str(tmp_path / "f")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and "Traceback" not in err
    assert {"missing": "does not exist", "empty": "no episode results", "columns": "success",
            "trials": "lift"}[case] in err


def test_report_usage_error_returns_2(capsys):
    assert main(["report"]) == 2
    assert main(["report", "--help"]) == 0
