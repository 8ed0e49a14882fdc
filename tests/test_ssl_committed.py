"""The generator gives the committed paper-size training rows (results/models/ssl/data.parquet) on seeded poses:
issue 11's "the same labels as the old generator on a seeded set", as a test. With the generator's configuration
(`selfsup.training_config()`, the renderer "convex", docs/choices.md C32) the rows are the committed ones (numbers to
1e-9, the tolerance of benchmarks/reproduce_check.py: last bits may differ between CPUs); with Embree ("open3d",
the renderer the data was generated with before C32) the labels, steps, paths and known steps are the committed
ones and the state vectors differ in their last bits."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pandas as pd
import pytest

from avlib.config import paper
from avlib.learning import selfsup
from avlib.paths import RESULTS_DIR
from avlib.study.dispatch import drop_pose_scene

DATA = RESULTS_DIR / "models" / "ssl" / "data.parquet"
POSES = (("prism_10x8x4", 9), ("prism_20x6x5", 7))  # two of the 20 seeded poses of benchmarks/ssl_generator.py


def _generated(obj: str, k: int, renderer: str | None) -> list[dict]:
    task = next(t for t in selfsup.make_ssl_tasks((obj,), k + 1) if t.pose_number == k)
    cfg = None  # the generator's default, selfsup.training_config()
    if renderer is not None:
        cfg = paper()
        cfg = cfg.with_(sim=dataclasses.replace(cfg.sim, renderer=renderer))
    drop_pose_scene()
    try:
        rows = selfsup.generate_task(task, config=cfg)["rows"]
    finally:
        drop_pose_scene()
    return sorted(rows, key=lambda r: r["home_node"])


def test_the_training_configuration_is_the_paper_one_with_the_convex_renderer():
    cfg = selfsup.training_config()
    assert cfg.sim == dataclasses.replace(paper().sim, renderer="convex") and cfg.with_(sim=paper().sim) == paper()
    assert selfsup.training_config() is cfg  # one object: the worker's scene cache is keyed by it


@pytest.mark.parametrize("renderer", [None, "open3d"])
def test_seeded_poses_give_the_committed_training_rows(renderer):
    data = pd.read_parquet(DATA)
    n_rows = 0
    differ = 0
    for obj, k in POSES:
        want = data[(data["object"] == obj) & (data["pose_number"] == k)].sort_values("home_node")
        got = _generated(obj, k, renderer)
        assert len(want) >= 5 and len(got) == len(want), (obj, k)
        for r, (_, w) in zip(got, want.iterrows()):
            where = (obj, k, r["home_node"])
            assert (r["home_node"], r["label"], r["steps"]) == (w["home_node"], w["label"], w["steps"]), where
            assert json.dumps(r["path_dirs"]) == w["path_dirs"], where
            assert list(r["known_steps"]) == [int(w[c]) for c in selfsup.KNOWN_COLUMNS], where
            state = np.asarray(r["state"], float)
            committed = w[list(selfsup.STATE_COLUMNS)].to_numpy(float)
            if renderer is None:
                assert np.allclose(state, committed, rtol=0, atol=1e-9), where
                assert r["quality"] == pytest.approx(w["quality"], abs=1e-9), where
            differ += int(not np.array_equal(state, committed))
            n_rows += 1
    assert n_rows >= 10
    if renderer == "open3d":
        assert differ > 0  # Embree renders other bits: the check above is on labels, not on a copy of convex
