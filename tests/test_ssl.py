"""Self-supervised data generation and the PCA+LDA / PCA+LR policies (avlib.learning.selfsup, avlib.policies.learned)."""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from avlib.cli import main
from avlib.episode.engine import ViewCache
from avlib.geometry import Viewpoint, chord_distance, is_valid, move
from avlib.grasp.synthesis import synthesize
from avlib.learning import fitting, selfsup
from avlib.policies import PolicyError, make_policy, models
from avlib.policies.haf import state_vector
from avlib.policies.learned import PCAPolicy
from avlib.sim.scene import Scene
from avlib.study import presets
from avlib.study.dispatch import drop_pose_scene
from avlib.study.store import code_commit, load_results, read_manifest

OBJ = ("prism_10x8x4",)
LIGHT = selfsup.GenParams(tree="d1", rounds=0)  # start + 8 one-step home poses, one-step search only: fast
START = Viewpoint(180.0, 180.0 / 7.0)  # the start of every generation (docs/method.md M1.2)


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    """2 poses, then 3 poses (resumed) into one folder, for real with the simulator."""
    out = tmp_path_factory.mktemp("ssl")
    df2 = selfsup.generate(2, out, objects=OBJ, params=LIGHT, progress=False)
    df3 = selfsup.generate(3, out, objects=OBJ, params=LIGHT, progress=False)
    return out, df2, df3


@pytest.mark.slow
def test_generation_resumable_and_reproducible(generated):
    out, df2, df3 = generated
    res = load_results(out / selfsup.GEN_DIR)
    assert sorted(res["pose_number"]) == [0, 1, 2]  # three poses, none doubled
    assert not res["key"].duplicated().any() and (res["error"] == "").all()
    man = read_manifest(out / selfsup.GEN_DIR)
    assert [r["already_done"] for r in man["runs"]] == [0, 2]  # the second run only generated pose 2
    assert sorted(set(df3["pose_number"])) == sorted(set(df2["pose_number"]) | {2})
    pd.testing.assert_frame_equal(df3[df3["pose_number"] < 2].reset_index(drop=True), df2)
    assert not df3.duplicated(["object", "pose_number", "home_node"]).any()
    # the stored data file is the flat table
    pd.testing.assert_frame_equal(selfsup.load_data(out), df3)
    # reproducible: same tasks from the seed, and regenerating a pose gives the stored rows
    assert selfsup.make_ssl_tasks(OBJ, 3, 0) == selfsup.make_ssl_tasks(OBJ, 3, 0)
    assert selfsup.make_ssl_tasks(OBJ, 2, 0) == selfsup.make_ssl_tasks(OBJ, 3, 0)[:2]
    assert selfsup.make_ssl_tasks(OBJ, 3, 1) != selfsup.make_ssl_tasks(OBJ, 3, 0)
    task = selfsup.make_ssl_tasks(OBJ, 3, 0)[2]
    again = selfsup.generate_task(task, params=LIGHT)["rows"]
    stored = res.loc[res["pose_number"] == 2, "rows"].iloc[0]
    assert json.loads(json.dumps(again)) == stored


def test_different_parameters_refused(generated):
    out, _, _ = generated
    with pytest.raises(selfsup.SSLError, match="another --out"):
        selfsup.generate(3, out, objects=OBJ, params=selfsup.GenParams(tree="d2"), progress=False)


def test_random_pose_in_range():
    from avlib.sim.objects import get_object

    for obj in presets.TRAIN_PRISMS:
        poses = get_object(obj).poses
        seen = set()
        for i in range(60):
            p, yaw = selfsup.random_pose(obj, i, 0)
            assert 0 <= p < len(poses) and poses[p].yaw_min <= yaw <= poses[p].yaw_max and yaw == int(yaw)
            seen.add(p)
        assert seen == set(range(len(poses)))


@pytest.mark.slow
def test_generated_rows_and_training(generated, tmp_path):
    out, _, df = generated
    assert len(df) >= 5
    assert df["steps"].between(1, 5).all()
    X = df[list(selfsup.STATE_COLUMNS)].to_numpy()
    assert X.shape[1] == 52 and np.isfinite(X).all()
    assert (df["home_node"] == 0).any()
    known = df[list(selfsup.KNOWN_COLUMNS)].to_numpy()  # the flat table carries known_steps as known0..known7
    assert (known[np.arange(len(df)), df["label"].to_numpy()] == df["steps"].to_numpy()).all()
    # label = the first move of the path found from the home pose: a valid move from the home viewpoint, and
    # path_dirs (steps moves) starts with it; the home path is the home node's moves from the start
    for r in df.itertuples(index=False):
        home, dirs = home_viewpoints(json.loads(r.home_path)), json.loads(r.path_dirs)
        assert len(home) == r.home_depth + 1
        assert dirs[0] == r.label and len(dirs) == r.steps and is_valid(move(home[-1], r.label))
    meta = fitting.train_all(out, n_components=26)
    for kind in models.SSL_KINDS:
        m = meta[kind]
        assert m["n_rows"] == len(df) and m["n_components_fitted"] <= min(26, len(df))
        assert 0 <= m["train_accuracy"] <= 1 and sum(m["label_counts"].values()) == len(df)
        assert json.loads((out / f"{kind}.json").read_text())["data_sha256"] == m["data_sha256"]
        pol = PCAPolicy(kind, model=out)
        pred = pol.model.predict(X)
        assert set(pred) <= set(range(8))
        assert np.array_equal(pol.predict(X), pred)  # the policy predicts exactly like the pipeline ...
        clf = pol.model.steps[-1][1]
        coef = (np.vstack([e.coef_.reshape(1, -1) for e in clf.estimators_]) if hasattr(clf, "estimators_")
                else clf.coef_)  # as affine_form reads LDA and one-vs-rest LR
        if len(set(df["label"])) >= 3 and np.abs(coef).max() <= 1e8:
            assert pol._affine is not None  # ... through the folded affine form when the fit is not degenerate


def home_viewpoints(home_path) -> list[Viewpoint]:
    """The home path (stored rounded to 1e-6 deg) as the exact viewpoints of its moves from the start viewpoint;
    fails unless it begins at the start and each entry is one valid compass move from the previous one."""
    vps = [START]
    assert Viewpoint(*home_path[0]).key() == START.key()
    for az, polar in home_path[1:]:
        nxt = [nv for d in range(8) if is_valid(nv := move(vps[-1], d))
               and chord_distance(nv, Viewpoint(az, polar)) < 1e-7]
        assert len(nxt) == 1, (vps[-1], az, polar)
        vps.append(nxt[0])
    return vps


@pytest.mark.slow
def test_labels_start_paths_that_replay_to_a_grasp():
    """A row's label is the first move of the shortest path found from its home pose (one-step search from each
    home pose, plus a child's solution one step further). Replaying path_dirs on the home pose's views gives a
    grasp of the stored quality after exactly `steps` moves and none before (the home pose itself has none);
    a 2-move row means that no single valid move from its home pose gives a grasp."""
    task = selfsup.make_ssl_tasks(OBJ, 1, 0)[0]
    with Scene(task.object, yaw_deg=task.yaw_deg, pose_index=task.pose_index) as scene:
        cache = ViewCache(scene)
        rows = selfsup.generate_pose(cache, task.seed, LIGHT)["rows"]
        assert rows and any(r["steps"] >= 2 for r in rows)  # both kinds of row occur on this pose
        for r in rows:
            home = home_viewpoints(r["home_path"])
            state = cache.start_state(home[0])
            for vp in home[1:]:
                state = cache.add(state, vp)
            assert synthesize(state) is None
            home_state, cur = state, home[-1]
            assert r["path_dirs"][0] == r["label"] and len(r["path_dirs"]) == r["steps"]
            for k, d in enumerate(r["path_dirs"], start=1):
                cur = move(cur, d)
                assert is_valid(cur)
                state = cache.add(state, cur)
                g = synthesize(state)
                assert (g is not None) == (k == r["steps"]), (r["home_node"], k)
            assert g.quality == pytest.approx(r["quality"], abs=1e-9)
            if r["steps"] >= 2:
                for d in range(8):
                    nv = move(home[-1], d)
                    if is_valid(nv):
                        assert synthesize(cache.add(home_state, nv)) is None, (r["home_node"], d)


def _separable(n=400, seed=0):
    rng = np.random.default_rng(seed)
    centres = rng.normal(0, 6, (8, 52))
    y = rng.integers(0, 8, n)
    X = centres[y] + rng.normal(0, 1, (n, 52))
    return X, y


@pytest.mark.parametrize("kind", models.SSL_KINDS)
@pytest.mark.parametrize("components", [26, 0.85])
def test_separable_structure_is_learnt(kind, components):
    X, y = _separable()
    model = fitting.fit(kind, X[:300], y[:300], components)
    assert (model.predict(X[300:]) == y[300:]).mean() > 0.9
    steps = [name for name, _ in model.steps]
    assert steps == ["scale", "pca", "clf"]
    if components == 26:
        assert model.named_steps["pca"].n_components_ == 26
    else:
        assert model.named_steps["pca"].explained_variance_ratio_.sum() >= 0.85


def _synthetic_store(tmp_path, n_poses=30):
    X, y = _separable(n_poses * 5)
    df = pd.DataFrame({"object": "prism_10x8x4", "pose_number": np.repeat(np.arange(n_poses), 5),
                       "pose_index": 0, "yaw_deg": 0.0, "home_node": np.tile(np.arange(5), n_poses),
                       "home_depth": 1, "label": y, "steps": 1, "quality": 1.0, "home_path": "[]",
                       "path_dirs": "[]"})
    df = pd.concat([df, pd.DataFrame(X, columns=list(selfsup.STATE_COLUMNS))], axis=1)
    selfsup.write_data(df, tmp_path / selfsup.DATA_FILE)
    return df


def test_save_load_round_trip(tmp_path):
    df = _synthetic_store(tmp_path)
    meta = fitting.train_all(tmp_path, n_components=26)
    X = df[list(selfsup.STATE_COLUMNS)].to_numpy()
    for kind in models.SSL_KINDS:
        assert meta[kind]["held_out_accuracy"] > 0.9 and meta[kind]["train_accuracy"] > 0.9
        fitted = fitting.fit(kind, X, df["label"].to_numpy(), 26)
        loaded = models.load_ssl_model(kind, tmp_path)
        assert np.array_equal(loaded.predict(X), fitted.predict(X))
        assert np.array_equal(models.load_ssl_model(kind, tmp_path / f"{kind}.joblib").predict(X), fitted.predict(X))
        m = json.loads((tmp_path / f"{kind}.json").read_text())
        for k in ("data_sha256", "n_rows", "label_counts", "n_components", "train_accuracy", "held_out_accuracy",
                  "sklearn_version", "date"):
            assert k in m
        assert m["git"] == code_commit()  # the commit that fitted it ("unknown" outside a git checkout)
    # the registry builds the policy from a folder; its folded affine form predicts like the pipeline
    rng = np.random.default_rng(3)
    Xr = np.vstack([X, rng.normal(0, 8, (500, 52))])
    for kind in models.SSL_KINDS:
        pol = make_policy(kind, model=tmp_path)
        assert pol.name == kind and pol._affine is not None
        assert np.array_equal(pol.predict(Xr), pol.model.predict(Xr))


def test_missing_model_error(tmp_path, monkeypatch):
    monkeypatch.setenv("AVLIB_MODELS", str(tmp_path / "nowhere"))
    for kind in models.SSL_KINDS:
        with pytest.raises(PolicyError, match=r"python -m avlib train ssl --poses 1000") as e:
            make_policy(kind)
        assert str(tmp_path / "nowhere" / "ssl") in str(e.value) and "AVLIB_MODELS" in str(e.value)
    with pytest.raises(PolicyError, match="unknown"):
        PCAPolicy("pca_xyz")


def test_too_few_labels():
    X, _ = _separable(20)
    with pytest.raises(selfsup.SSLError, match="two direction labels"):
        fitting.fit("pca_lda", X, np.zeros(20, int))


def test_parse_components():
    assert fitting.parse_components("26") == 26 and fitting.parse_components("0.85") == 0.85
    with pytest.raises(ValueError):
        fitting.parse_components("1.5")


class _State:
    def __init__(self, obj, unexp):
        self.object_points, self.unexplored_points = obj, unexp


def test_policy_choose(tmp_path):
    """The decision is the direction label the fitted model predicts for the HAF vector of the state seen from
    the current (last) viewpoint; with no object points too (all-zero height maps plus the angles)."""
    df = _synthetic_store(tmp_path)
    fitting.train_all(tmp_path)
    rng = np.random.default_rng(1)
    obj = rng.uniform([0.40, -0.05, 0.125], [0.50, 0.05, 0.20], (200, 3))
    unexp = rng.uniform([0.2, -0.3, 0.1], [0.7, 0.3, 0.3], (2000, 3))
    path = [START, move(START, "E")]
    for kind in models.SSL_KINDS:
        pol = make_policy(kind, model=tmp_path / f"{kind}.joblib")
        pol.reset(0)
        for state in (_State(obj, unexp), _State(np.zeros((0, 3)), unexp)):
            d = pol.choose(state, path)
            want = pol.model.predict(state_vector(state, path[-1])[None, :])[0]
            assert isinstance(d, int) and d == want and d in set(df["label"])


def test_cli_train_only(tmp_path, capsys):
    _synthetic_store(tmp_path)
    assert main(["train", "ssl", "--out", str(tmp_path), "--train-only", "--components", "0.85"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["pca_lda"]["n_rows"] == 150
    assert (tmp_path / "pca_lda.joblib").is_file() and (tmp_path / "pca_lr.joblib").is_file()
    assert main(["train", "ssl", "--out", str(tmp_path / "empty"), "--train-only"]) == 2
    assert "train ssl" in capsys.readouterr().err


def test_the_older_ssl_dir_variable_still_selects_the_model_folder(tmp_path, monkeypatch):
    """AVLIB_SSL_DIR (avlib 0.1.0) wins over AVLIB_MODELS for the ssl folder; unset, AVLIB_MODELS/ssl is used."""
    from avlib.paths import models_dir

    monkeypatch.setenv("AVLIB_MODELS", str(tmp_path / "models"))
    monkeypatch.delenv("AVLIB_SSL_DIR", raising=False)
    assert models_dir("ssl") == tmp_path / "models" / "ssl" and models_dir("dqn") == tmp_path / "models" / "dqn"
    monkeypatch.setenv("AVLIB_SSL_DIR", str(tmp_path / "old_ssl"))
    assert models_dir("ssl") == tmp_path / "old_ssl" and models_dir("dqn") == tmp_path / "models" / "dqn"
    with pytest.raises(PolicyError, match="AVLIB_SSL_DIR") as e:
        make_policy("pca_lda")
    assert str(tmp_path / "old_ssl") in str(e.value)


@pytest.mark.slow
def test_known_steps_hold_the_label_and_every_one_step_grasp():
    """known_steps[d] = the fewest moves to a grasp found along a path that starts with direction d. The label's
    entry is the row's steps and no direction is known to be faster; a direction known to work in one move does
    give a grasp in one move, and every direction that does (all 8 are tried) is known; a 2+-move row has no
    direction known to work in one move."""
    task = selfsup.make_ssl_tasks(OBJ, 2, 0)[1]
    with Scene(task.object, yaw_deg=task.yaw_deg, pose_index=task.pose_index) as scene:
        cache = ViewCache(scene)
        rows = selfsup.generate_pose(cache, task.seed, selfsup.GenParams(tree="d1", rounds=1))["rows"]
        assert rows
        for r in rows:
            known = r["known_steps"]
            # a child home pose's solution (<= 5 moves) is one move more from its parent: at most 6
            assert len(known) == 8 and all(0 <= k <= 6 for k in known)
            assert known[r["label"]] == r["steps"] and min(k for k in known if k) == r["steps"]
            home = home_viewpoints(r["home_path"])
            state = cache.start_state(home[0])
            for vp in home[1:]:
                state = cache.add(state, vp)
            for d in range(8):
                nv = move(home[-1], d)
                one = is_valid(nv) and synthesize(cache.add(state, nv)) is not None
                assert one == (known[d] == 1), (r["home_node"], d, known)


def _known_table():
    """Three home poses: depth 0 with N in 1 move and E in 3; depth 3 (2 moves left) with N in 3 and S in 2;
    depth 4 (1 move left) with only NW in 2 moves (too late)."""
    base = {c: 0.0 for c in selfsup.STATE_COLUMNS}
    rows = [dict(base, object="p", pose_number=0, home_depth=0, label=0, steps=1,
                 **dict(zip(selfsup.KNOWN_COLUMNS, [1, 0, 3, 0, 0, 0, 0, 0]))),
            dict(base, object="p", pose_number=1, home_depth=3, label=4, steps=2,
                 **dict(zip(selfsup.KNOWN_COLUMNS, [3, 0, 0, 0, 2, 0, 0, 0]))),
            dict(base, object="p", pose_number=2, home_depth=4, label=7, steps=2,
                 **dict(zip(selfsup.KNOWN_COLUMNS, [0, 0, 0, 0, 0, 0, 0, 2])))]
    return pd.DataFrame(rows)


def test_good_directions_count_only_paths_within_the_remaining_moves():
    df = _known_table()
    good = fitting.good_directions(df)
    assert good[0].tolist() == [True, False, True] + [False] * 5  # 5 moves left: N (1) and E (3)
    assert np.flatnonzero(good[1]).tolist() == [4]  # 2 moves left: S (2) yes, N (3) no
    assert not good[2].any()  # 1 move left, the only known path needs 2
    multi = fitting.expand_multilabel(df)
    assert sorted(multi.groupby("pose_number")["label"].apply(list).to_dict().items()) == [
        (0, [0, 2]), (1, [4]), (2, [7])]  # a row without a good direction keeps its label
    m = fitting.direction_metrics(np.array([2, 0, 7]), df)
    assert m == {"good_rate": pytest.approx(1 / 3), "label_good_rate": pytest.approx(2 / 3),
                 "any_good_rate": pytest.approx(2 / 3)}
    old = df.drop(columns=list(selfsup.KNOWN_COLUMNS))  # data generated before known_steps: label only
    assert fitting.direction_metrics(np.array([0, 4, 7]), old) == {}
    assert (fitting.good_directions(old).sum(axis=1) == 1).all()


@pytest.mark.slow
def test_poses_of_one_scene_share_views_and_syntheses_without_changing_a_row():
    """Pose numbers 30 and 51 of the 10x8x4 prism are the same scene (stable pose 1, yaw 112) with different seeds:
    generated after pose 30 (its views and view-set grasps reused), pose 51 gives the rows it gives alone."""
    params = selfsup.GenParams(tree="d1", rounds=1, max_walk=2)
    tasks = {t.pose_number: t for t in selfsup.make_ssl_tasks(OBJ, 52)}
    a, b = tasks[30], tasks[51]
    assert (a.pose_index, a.yaw_deg) == (b.pose_index, b.yaw_deg) and a.seed != b.seed
    try:
        drop_pose_scene()
        alone = selfsup.generate_task(b, params=params)
        drop_pose_scene()
        selfsup.generate_task(a, params=params)  # the scene's first pose
        after = selfsup.generate_task(b, params=params)
    finally:
        drop_pose_scene()
    assert after["rows"] == alone["rows"] and len(alone["rows"]) > 0
    # it did reuse: fewer views rendered and view sets synthesised for the second pose of the scene
    assert after["n_views"] < alone["n_views"] and after["n_syntheses"] < alone["n_syntheses"]


def test_a_scene_the_generation_failed_in_is_not_reused(monkeypatch):
    from avlib.study.executors import worker_cache

    task = selfsup.make_ssl_tasks(OBJ, 1)[0]

    def broken(*args, **kwargs):
        raise RuntimeError("renderer fault")

    drop_pose_scene()
    monkeypatch.setattr(selfsup, "generate_pose", broken)
    with pytest.raises(RuntimeError, match="renderer fault"):
        selfsup.generate_task(task, params=LIGHT)
    assert worker_cache().get("scene") is None and worker_cache().get("scene_key") is None
