"""avlib.study.table2: the simulated Table 2 trial runner."""
from __future__ import annotations

import pandas as pd

from avlib.metrics import tables
from avlib.study import table2 as T


def test_object_list():
    labels = [t.label for t in T.TABLE2_OBJECTS]
    assert labels[:2] == ["008 pose 1", "008 pose 2"]
    ids = [t.object_id for t in T.TABLE2_OBJECTS]
    for want in ("006_mustard_bottle", "025_mug", "005_tomato_soup_can", "057_racquetball", "035_power_drill",
                 "lego_2x4_stack", "lego_l_assembly"):
        assert want in ids
    p2 = T.TABLE2_OBJECTS[1]
    assert p2.pose_index == 1 and p2.extra_pose.roll == 0 and p2.extra_pose.pitch == 0


def test_pudding_second_pose(ycb_root):
    spec = T.TABLE2_OBJECTS[1].spec()
    assert len(spec.poses) == 2 and spec.pose(1) == T.PUDDING_POSE_2


def test_tiny_run(tmp_path):
    df = T.run_table2(["lego_2x4_stack"], policies=("brick",), trials=1, seed=0, out=tmp_path, progress=False)
    assert len(df) == 1
    for c in T.TRIAL_ROWS:
        assert c in df.columns
    r = df.iloc[0]
    assert r["failed_stage"] in ("search", "", "start", "approach", "close", "lift", "rotate", "shake", "sim")
    if not r["success"]:
        assert r["failed_stage"] == "search"
    assert 0 <= r["yaw_deg"] <= 179
    t2 = tables.table2_sim(df)
    assert len(t2) == 1 and t2["n_trials"].iat[0] == 1
    back = pd.read_parquet(tmp_path / T.TRIALS_FILE)
    assert list(back["object"]) == ["lego_2x4_stack"]
    # same seed, same yaw (seeded)
    df2 = T.run_table2(["lego_2x4_stack"], policies=("brick",), trials=1, seed=0, progress=False)
    assert df2["yaw_deg"].iat[0] == df["yaw_deg"].iat[0]


def test_failing_trial_is_a_row():
    df = T.run_table2(["lego_2x4_stack"], policies=("no_such_policy",), trials=1, progress=False)
    assert len(df) == 1 and not df["success"].iat[0]
    assert df["failed_stage"].iat[0] == "search" and "error" in df["reason"].iat[0]
    tables.table2_sim(df)


def test_missing_object_skipped(capsys):
    df = T.run_table2(["no_such_object"], policies=("brick",), trials=1, progress=False)
    assert len(df) == 0
    assert "skipping" in capsys.readouterr().err
